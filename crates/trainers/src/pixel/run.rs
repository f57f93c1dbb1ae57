//! A pixel run from demo videos (feature `io`): every frame of every video read through the
//! dataset crate, turned grey (`geotask_features::to_gray`) and downscaled once
//! ([`load_pixel_demo`]), then [`super::train_pixel`] into a run directory whose `run.json`
//! is the [`PixelRunConfig`] ([`train_pixel_run`]).

use std::path::{Path, PathBuf};

use geotask_dataset::{Video, VideoOptions};
use geotask_taskfn::DeviceChoice;

use super::params::PixelRunConfig;
use super::train::{PixelDemo, PixelTrainReport, train_pixel};
use crate::demo_run::{DemoRunReport, DemoTrainer, train_demo_run};
use crate::epochs::LoopOptions;
use crate::error::{Error, Result};
use crate::run::RunDir;
use crate::video::frames_of;

/// What [`train_pixel_run`] reports (also the run's `report.json`).
pub type PixelRunReport = DemoRunReport<PixelTrainReport>;

/// Every frame of the video at `path` (MCAP, `.db3`, bag or frame folder), grey and
/// downscaled to `side x side` by area averaging; the full-size frames are not kept.
pub fn load_pixel_demo(path: &Path, side: usize) -> Result<PixelDemo> {
    let video = Video::open(path, &VideoOptions::default()).map_err(|e| Error::Invalid {
        what: "video",
        detail: format!("{}: {e}", path.display()),
    })?;
    let mut frames = Vec::with_capacity(video.len());
    for frame in frames_of(&video)? {
        let grey = geotask_features::to_gray(&frame?.image)?;
        frames.push(geotask_taskfn::pixel::downscale(&grey, side)?);
    }
    Ok(PixelDemo { side, frames })
}

impl DemoTrainer for PixelRunConfig {
    type Demo = PixelDemo;
    type Report = PixelTrainReport;
    fn load_demo(&self, path: &Path) -> Result<PixelDemo> {
        load_pixel_demo(path, self.model.input_side)
    }
    fn frames(demo: &PixelDemo) -> usize {
        demo.frames.len()
    }
    fn save_config(&self, run: &RunDir) -> Result<()> {
        run.save_pixel_config(self)
    }
    fn train(&self, demos: &[PixelDemo], options: &LoopOptions) -> Result<PixelTrainReport> {
        train_pixel(demos, self, options)
    }
    fn save_report(run: &RunDir, report: &PixelRunReport) -> Result<()> {
        run.save_pixel_report(report)
    }
}

/// Trains `config` on every video of `data` (directories or files, as
/// [`crate::video::list_videos`]) into `run`: writes `run.json`, trains
/// ([`train_pixel`]: the model `pixel.json` + `pixel.bpk`, checkpoints, curves) and writes
/// `report.json`. With `resume`, continues the run's last checkpoint.
pub fn train_pixel_run(
    config: &PixelRunConfig,
    data: &[PathBuf],
    run: &RunDir,
    resume: bool,
    progress: bool,
    device: DeviceChoice,
) -> Result<PixelRunReport> {
    config.validate()?;
    train_demo_run(config, data, run, resume, progress, device)
}
