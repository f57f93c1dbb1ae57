//! What the pixel and the behaviour-cloning runs from demo videos share (feature `io`): each
//! video of the data read into a trainer's demo, `run.json`, the training into the run
//! directory and `report.json` ([`train_demo_run`], reporting a [`DemoRunReport`]).

use std::path::{Path, PathBuf};

use geotask_taskfn::DeviceChoice;

use crate::epochs::LoopOptions;
use crate::error::Result;
use crate::run::RunDir;
use crate::video::list_videos;

/// What a run from demo videos reports (also the run's `report.json`):
/// [`crate::pixel::PixelRunReport`], [`crate::bc::BcRunReport`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DemoRunReport<T> {
    /// Demo videos trained on (held-out ones included).
    pub videos: usize,
    /// Frames read from them (for behaviour cloning, image / joint pairs).
    pub frames: usize,
    /// Seconds spent reading and downscaling the videos.
    pub load_secs: f64,
    /// The training loop's report.
    pub train: T,
}

/// A trainer's run configuration as [`train_demo_run`] drives it.
pub(crate) trait DemoTrainer {
    /// One video as the trainer sees it.
    type Demo;
    /// The training loop's report.
    type Report;
    /// Reads the video at `path`.
    fn load_demo(&self, path: &Path) -> Result<Self::Demo>;
    /// The frames of `demo`.
    fn frames(demo: &Self::Demo) -> usize;
    /// Writes the run's `run.json`.
    fn save_config(&self, run: &RunDir) -> Result<()>;
    /// Trains on `demos`.
    fn train(&self, demos: &[Self::Demo], options: &LoopOptions) -> Result<Self::Report>;
    /// Writes the run's `report.json`.
    fn save_report(run: &RunDir, report: &DemoRunReport<Self::Report>) -> Result<()>;
}

/// Trains `config` on every video of `data` (directories or files, in order, as
/// [`list_videos`]) into `run`: reads them all (naming each on stderr with `progress`), then
/// writes `run.json`, trains (the model, checkpoints, curves; with `resume` from the run's
/// last checkpoint) and writes `report.json`.
pub(crate) fn train_demo_run<C: DemoTrainer>(
    config: &C,
    data: &[PathBuf],
    run: &RunDir,
    resume: bool,
    progress: bool,
    device: DeviceChoice,
) -> Result<DemoRunReport<C::Report>> {
    let started = std::time::Instant::now();
    let mut demos = Vec::new();
    for dir in data {
        for path in list_videos(dir)? {
            if progress {
                eprintln!("frames: {}", path.display());
            }
            demos.push(config.load_demo(&path)?);
        }
    }
    let load_secs = started.elapsed().as_secs_f64();
    let run = RunDir::create(run.path())?;
    config.save_config(&run)?;
    let train = config.train(
        &demos,
        &LoopOptions {
            out: run.path().to_owned(),
            resume,
            progress,
            device,
            stop_after: None,
        },
    )?;
    let report = DemoRunReport {
        videos: demos.len(),
        frames: demos.iter().map(C::frames).sum(),
        load_secs,
        train,
    };
    C::save_report(&run, &report)?;
    Ok(report)
}
