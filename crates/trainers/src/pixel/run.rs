//! A pixel run from demo videos (feature `io`): every frame of every video read through the
//! dataset crate, turned grey (`geotask_features::to_gray`) and downscaled once
//! ([`load_pixel_demo`]), then [`super::train_pixel`] into a run directory whose `run.json`
//! is the [`PixelRunConfig`] ([`train_pixel_run`]).

use std::path::{Path, PathBuf};

use geotask_dataset::{Video, VideoOptions};
use geotask_taskfn::DeviceChoice;

use super::params::PixelRunConfig;
use super::train::{PixelDemo, PixelOptions, PixelTrainReport, train_pixel};
use crate::error::{Error, Result};
use crate::run::RunDir;
use crate::video::{frames_of, list_videos};

/// What [`train_pixel_run`] reports (also the run's `report.json`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PixelRunReport {
    /// Demo videos trained on.
    pub videos: usize,
    /// Frames read from them.
    pub frames: usize,
    /// Seconds spent reading and downscaling the videos.
    pub load_secs: f64,
    /// The training loop's report.
    pub train: PixelTrainReport,
}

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
    let started = std::time::Instant::now();
    let mut demos = Vec::new();
    for dir in data {
        for path in list_videos(dir)? {
            if progress {
                eprintln!("frames: {}", path.display());
            }
            demos.push(load_pixel_demo(&path, config.model.input_side)?);
        }
    }
    let load_secs = started.elapsed().as_secs_f64();
    let run = RunDir::create(run.path())?;
    run.save_pixel_config(config)?;
    let train = train_pixel(
        &demos,
        config,
        &PixelOptions {
            out: run.path().to_owned(),
            resume,
            progress,
            device,
            stop_after: None,
        },
    )?;
    let report = PixelRunReport {
        videos: demos.len(),
        frames: demos.iter().map(|d| d.frames.len()).sum(),
        load_secs,
        train,
    };
    run.save_pixel_report(&report)?;
    Ok(report)
}
