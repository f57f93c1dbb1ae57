//! Finished trials kept on disk, one file each, so that an interrupted run of trials
//! (`teach` killed mid-way) continues at the first trial it had not finished and gives the
//! same report as an uninterrupted run.
//!
//! A trial is recognised by its index and [`settings_key`] of its config with the trial count
//! left out (every trial is seeded by `(config.seed, index)` alone, so asking for more trials
//! later reuses the earlier ones). Every outcome, freshly run or not, is taken
//! as read back from its file, so a resumed run's figures equal an uninterrupted one's to the
//! last bit (serde_json's default float parsing is not always the shortest round trip, so the
//! value written is not always the value computed; both runs see the written one).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{ServoConfig, TrialResult};
use crate::error::{Error, Result};

/// The key finished work of `config` is recognised by (a stored trial, a campaign cell): its
/// serialisation and the FNV-1a hash of each model's weights file (and of the replayed demo),
/// so a run retrained in place is not taken for the one the work ran on.
///
/// # Errors
/// [`Error::Run`] for a model that is not a run, [`Error::Io`] if its weights cannot be read.
pub fn settings_key(config: &ServoConfig) -> Result<String> {
    let mut key = serde_json::to_string(config).map_err(|e| Error::Io {
        path: PathBuf::new(),
        source: std::io::Error::other(e),
    })?;
    for model in &config.models {
        let weights = geotask_trainers::run::RunDir::new(model)
            .trained_weights_path()
            .map_err(|source| Error::Run {
                path: model.clone(),
                source,
            })?;
        let bytes = std::fs::read(&weights).map_err(|source| Error::Io {
            path: weights.clone(),
            source,
        })?;
        key.push_str(&format!(" {:016x}", geotask_trainers::cache::fnv1a(&bytes)));
    }
    // The replayed demo's bytes, so a demo regenerated in place is not taken for the old one.
    if let Some(demo) = &config.demo {
        let bytes = std::fs::read(demo).map_err(|source| Error::Io {
            path: demo.clone(),
            source,
        })?;
        key.push_str(&format!(
            " demo {:016x}",
            geotask_trainers::cache::fnv1a(&bytes)
        ));
    }
    Ok(key)
}

/// A directory of finished trials of one config.
#[derive(Debug, Clone)]
pub struct TrialStore {
    dir: PathBuf,
    key: String,
}

/// One file: the trial, the config it belongs to, and its outcome.
#[derive(Debug, Serialize, Deserialize)]
struct StoredTrial {
    config_key: String,
    trial: usize,
    result: TrialResult,
}

impl TrialStore {
    /// The store in `dir` (created if missing) for `config`'s trials.
    ///
    /// # Errors
    /// [`Error::Io`] if the directory cannot be created or a model's weights read.
    pub fn open(dir: impl Into<PathBuf>, config: &ServoConfig) -> Result<Self> {
        let dir = dir.into();
        std::fs::create_dir_all(&dir).map_err(|source| Error::Io {
            path: dir.clone(),
            source,
        })?;
        let mut keyed = config.clone();
        keyed.trials = 0;
        let key = settings_key(&keyed)?;
        Ok(Self { dir, key })
    }

    /// The store's directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The file of trial `t`.
    pub fn path(&self, t: usize) -> PathBuf {
        self.dir.join(format!("trial-{t:04}.json"))
    }

    /// Trial `t`'s outcome if a file of this config holds it; a missing, unreadable or
    /// foreign file (another config, another index) is `None`: the trial is run again.
    pub fn load(&self, t: usize) -> Option<TrialResult> {
        let bytes = std::fs::read(self.path(t)).ok()?;
        let stored: StoredTrial = serde_json::from_slice(&bytes).ok()?;
        (stored.config_key == self.key && stored.trial == t).then_some(stored.result)
    }

    /// Writes trial `t`'s outcome atomically and returns it as read back from the bytes.
    ///
    /// # Errors
    /// [`Error::Io`] if the file cannot be written.
    pub fn save(&self, t: usize, result: TrialResult) -> Result<TrialResult> {
        let path = self.path(t);
        let io = |source: std::io::Error| Error::Io {
            path: path.clone(),
            source,
        };
        let stored = StoredTrial {
            config_key: self.key.clone(),
            trial: t,
            result,
        };
        let bytes = serde_json::to_vec_pretty(&stored).map_err(|e| io(std::io::Error::other(e)))?;
        geotask_atomic::write(&path, &bytes).map_err(io)?;
        let back: StoredTrial =
            serde_json::from_slice(&bytes).map_err(|e| io(std::io::Error::other(e)))?;
        Ok(back.result)
    }
}
