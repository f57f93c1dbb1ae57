//! Behaviour cloning in the closed loop (thesis 7.3's third baseline): each camera frame
//! through the trained regressor (`geotask_taskfn::bc`, a run of `train --algo bc`) to the
//! joint values the demonstrator's arm had `h` frames later, and the arm commanded towards
//! them (or, for a velocity run, the regressed joint velocities sent as they are), within
//! the speed and position limits (docs/UVS.md, "Baselines").

use std::path::{Path, PathBuf};

use geotask_taskfn::{BcRegressor, DeviceChoice};
use geotask_trainers::bc::BcTarget;
use geotask_trainers::run::RunDir;

use super::Policy;
use crate::error::{Error, Result};
use geotask_sim::raster::RgbFrame;

/// A trained behaviour-cloning run, loaded.
pub struct BcRun {
    /// The run directory.
    pub path: PathBuf,
    /// What it regresses.
    pub target: BcTarget,
    /// How many demo frames ahead its labels are.
    pub horizon_frames: usize,
    regressor: BcRegressor,
}

impl BcRun {
    /// Loads the run at `path` (its `run.json` must say `"algo": "bc"`).
    pub fn load(path: &Path) -> Result<Self> {
        let run_err = |source| Error::Run {
            path: path.to_owned(),
            source,
        };
        let dir = RunDir::new(path);
        let config = dir.load_bc_config().map_err(run_err)?;
        let regressor = dir.load_bc_regressor(DeviceChoice::Flex).map_err(run_err)?;
        Ok(Self {
            path: path.to_owned(),
            target: config.target,
            horizon_frames: config.training.horizon_frames,
            regressor,
        })
    }

    /// The regressed values of a frame.
    pub fn predict(&self, frame: &RgbFrame) -> Result<Vec<f64>> {
        self.regressor
            .predict(&frame.to_image())
            .map_err(|source| Error::Rank {
                path: self.path.clone(),
                source,
            })
    }
}

/// The behaviour-cloning policy of one trial (stateless: every frame is regressed afresh).
pub struct BcPolicy<'a> {
    run: &'a BcRun,
}

impl<'a> BcPolicy<'a> {
    /// The policy of `run`.
    pub fn new(run: &'a BcRun) -> Self {
        Self { run }
    }
}

impl Policy for BcPolicy<'_> {
    fn command(
        &mut self,
        frame: &RgbFrame,
        q_rad: &[f64],
        dt_secs: f64,
    ) -> Result<Option<Vec<f64>>> {
        let y = self.run.predict(frame)?;
        if y.len() != q_rad.len() {
            return Err(Error::RunSettings {
                path: self.run.path.clone(),
                reason: format!(
                    "the network regresses {} values, the arm has {} joints",
                    y.len(),
                    q_rad.len()
                ),
            });
        }
        Ok(Some(match self.run.target {
            // Towards the regressed joints, to arrive in the label's horizon.
            BcTarget::Position => {
                let horizon = self.run.horizon_frames.max(1) as f64 * dt_secs;
                y.iter()
                    .zip(q_rad)
                    .map(|(t, q)| (t - q) / horizon)
                    .collect()
            }
            BcTarget::Velocity => y,
        }))
    }
}
