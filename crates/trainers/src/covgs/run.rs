//! A CoVGS-IL run from demo videos (feature `io`): one directory (or file) of videos per
//! object, the features of every video extracted alike, [`CovgsRunConfig`] saved as the
//! run's `run.json` (`"algo": "covgs-il"`: the graph run's fields, which every VGS-IL loader
//! reads, and the CoVGS-IL parameters beside them), training by [`train_covgs`] and
//! `report.json`.

use std::path::{Path, PathBuf};

use super::{CovgsParams, CovgsTrainReport, train_covgs};
use crate::error::{Error, Result};
use crate::run::{Algo, RunConfig, RunDir, TrainOptions};
use crate::video::{load_video, video_sources};

/// The version of a CoVGS-IL `run.json` this build writes and reads (that of its graph run
/// fields, [`crate::run::RUN_VERSION`]).
pub const COVGS_RUN_VERSION: u32 = crate::run::RUN_VERSION;

/// A CoVGS-IL run's `run.json`: the algorithm, the graph run's configuration (features, the
/// task function's sizes, the VGS-IL parameters of the `N1` steps, the seed) and the
/// CoVGS-IL parameters.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CovgsRunConfig {
    /// Always [`Algo::CovgsIl`].
    pub algo: Algo,
    /// The graph run's settings (`version`, `features`, `model`, `training`).
    #[serde(flatten)]
    pub run: RunConfig,
    /// Algorithm 4's own parameters.
    pub covgs: CovgsParams,
}

impl CovgsRunConfig {
    /// The CoVGS-IL run of the graph run `run` with `covgs`.
    pub fn new(run: RunConfig, covgs: CovgsParams) -> Self {
        Self {
            algo: Algo::CovgsIl,
            run,
            covgs,
        }
    }

    /// Checks the algorithm, the graph run's settings and the CoVGS-IL parameters.
    pub fn validate(&self) -> Result<()> {
        if self.algo != Algo::CovgsIl {
            return Err(Error::Invalid {
                what: "CoVGS-IL run config",
                detail: format!("algo {} is not covgs-il", self.algo.name()),
            });
        }
        self.run.validate()?;
        self.covgs.validate()
    }
}

/// What [`train_covgs_run`] reports (also the run's `report.json`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CovgsRunReport {
    /// The objects' data, in order.
    pub objects: Vec<PathBuf>,
    /// Demo videos per object.
    pub videos: Vec<usize>,
    /// How many videos came from the features cache.
    pub cached: usize,
    /// The run directory the model was initialised from, if any.
    pub init: Option<PathBuf>,
    /// The training loop's report.
    pub train: CovgsTrainReport,
}

/// Whether `dir` holds any video: a file or a rosbag2 folder itself, or a directory with an
/// `.mcap` / `.db3` / bag inside, or image frames (a folder of frames is one video).
fn holds_videos(dir: &Path) -> Result<bool> {
    if dir.is_file() || geotask_dataset::is_bag_dir(dir) {
        return Ok(true);
    }
    let entries = std::fs::read_dir(dir).map_err(|e| crate::error::io_err(dir, e))?;
    Ok(entries.filter_map(|e| e.ok().map(|e| e.path())).any(|p| {
        geotask_dataset::is_bag_dir(&p)
            || p.extension().and_then(|x| x.to_str()).is_some_and(|x| {
                ["mcap", "db3", "png", "jpg", "jpeg"].contains(&x.to_ascii_lowercase().as_str())
            })
    }))
}

/// Trains `config` by CoVGS-IL on `objects` (one directory or file of demo videos per
/// object, at least two) into `run`: loads each video's features through [`crate::video`]
/// (the cache under `options.cache`), writes `run.json` (resolved against the data), trains
/// ([`train_covgs`]) and writes `report.json`. Refuses fewer than two objects
/// ([`Error::TooFewObjects`]), an object without videos ([`Error::EmptyObject`]) and, through
/// the training, videos of other feature settings ([`Error::ObjectFeatures`]); the probe and
/// the oracle score (VGS-IL's ground-truth diagnostics) are not offered.
pub fn train_covgs_run(
    config: &CovgsRunConfig,
    objects: &[PathBuf],
    run: &RunDir,
    options: &TrainOptions,
) -> Result<CovgsRunReport> {
    if objects.len() < 2 {
        return Err(Error::TooFewObjects {
            found: objects.len(),
        });
    }
    if options.probe {
        return Err(Error::Invalid {
            what: "CoVGS-IL",
            detail: "the probe is a VGS-IL diagnostic (train --algo vgs-il --probe)".to_owned(),
        });
    }
    config.covgs.validate()?;
    // Every object's data checked before any video is read.
    for (object, dir) in objects.iter().enumerate() {
        if !holds_videos(dir)? {
            return Err(Error::EmptyObject {
                object,
                source_name: dir.display().to_string(),
            });
        }
    }
    let mut demos = Vec::with_capacity(objects.len());
    let mut cached = 0;
    for (object, dir) in objects.iter().enumerate() {
        let mut these = Vec::new();
        for (path, cache_dir) in video_sources(std::slice::from_ref(dir), options.cache.as_deref())?
        {
            if options.progress {
                eprintln!("features (object {object}): {}", path.display());
            }
            let v = load_video(&path, &config.run.features, &cache_dir)?;
            cached += usize::from(v.cached);
            these.push(v.demo);
        }
        demos.push(these);
    }
    let dim = demos
        .iter()
        .flatten()
        .find_map(|d| d.frames.first())
        .map(|f| f.rows.dim)
        .ok_or_else(|| Error::Invalid {
            what: "demos",
            detail: "no frames in the demo set".to_owned(),
        })?;
    let resolved = CovgsRunConfig {
        run: config.run.resolved(dim)?,
        ..config.clone()
    };
    resolved.validate()?;
    let run = RunDir::create(run.path())?;
    run.save_covgs_config(&resolved)?;
    let train = train_covgs(
        &demos,
        resolved.run.model.clone(),
        &resolved.run.training,
        &resolved.covgs,
        &options.run_options(run.path()),
    )?;
    let report = CovgsRunReport {
        objects: objects.to_vec(),
        videos: demos.iter().map(Vec::len).collect(),
        cached,
        init: options.init.clone(),
        train,
    };
    run.save_covgs_report(&report)?;
    Ok(report)
}
