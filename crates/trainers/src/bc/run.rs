//! A behaviour-cloning run from kinesthetic videos (feature `io`): each frame read through
//! the dataset crate, downscaled once to the network's RGB input, paired with the joint
//! positions its ground truth records ([`load_bc_demo`]); the joint trajectory alone
//! ([`load_joint_trajectory`], also the replay baseline's input); then [`super::train_bc`]
//! into a run directory whose `run.json` is the [`BcRunConfig`] ([`train_bc_run`]).

use std::path::{Path, PathBuf};

use geotask_dataset::{Video, VideoOptions};
use geotask_taskfn::DeviceChoice;
use geotask_taskfn::bc::downscale_rgb;

use super::params::BcRunConfig;
use super::train::{BcDemo, BcTrainReport, train_bc};
use crate::demo_run::{DemoRunReport, DemoTrainer, train_demo_run};
use crate::epochs::LoopOptions;
use crate::error::{Error, Result};
use crate::run::RunDir;
use crate::video::frames_of;

/// What [`train_bc_run`] reports (also the run's `report.json`).
pub type BcRunReport = DemoRunReport<BcTrainReport>;

/// A recorded joint trajectory: the robot's joint positions at each frame of a video.
#[derive(Debug, Clone, PartialEq)]
pub struct JointTrajectory {
    /// Frame times, seconds from the first frame.
    pub times_secs: Vec<f64>,
    /// Joint positions at each time, rad.
    pub q_rad: Vec<Vec<f64>>,
    /// The video's metadata object (the simulator's: task, kind, robot grasp), if any.
    pub metadata: Option<serde_json::Value>,
}

fn open(path: &Path) -> Result<Video> {
    Video::open(path, &VideoOptions::default()).map_err(|e| Error::Invalid {
        what: "video",
        detail: format!("{}: {e}", path.display()),
    })
}

/// The joint positions of one ground-truth message (`joint_positions_rad`, rad).
fn joints_of(path: &Path, truth: Option<&serde_json::Value>, at_nanos: u64) -> Result<Vec<f64>> {
    let missing = || Error::Invalid {
        what: "kinesthetic video",
        detail: format!(
            "{}: no joint states at {at_nanos} ns (generate it with `gen --kind kinesthetic`)",
            path.display()
        ),
    };
    let q = truth
        .and_then(|t| t.get("joint_positions_rad"))
        .and_then(serde_json::Value::as_array)
        .ok_or_else(missing)?;
    q.iter()
        .map(|v| v.as_f64().filter(|x| x.is_finite()).ok_or_else(missing))
        .collect()
}

/// The joint trajectory recorded in the video at `path`: the joint positions of every
/// frame's ground truth (the simulator's `kinesthetic` and `robot-random` videos record
/// them), by the frames' log times. Every frame must have them, all of one length.
pub fn load_joint_trajectory(path: &Path) -> Result<JointTrajectory> {
    let video = open(path)?;
    let truths = video.ground_truth();
    let first = truths.first().map_or(0, |t| t.time_nanos);
    let mut times_secs = Vec::with_capacity(truths.len());
    let mut q_rad = Vec::with_capacity(truths.len());
    for t in truths {
        times_secs.push((t.time_nanos - first) as f64 * 1e-9);
        q_rad.push(joints_of(path, Some(&t.value), t.time_nanos)?);
    }
    check_trajectory(path, &times_secs, &q_rad)?;
    Ok(JointTrajectory {
        times_secs,
        q_rad,
        metadata: video.metadata().cloned(),
    })
}

fn check_trajectory(path: &Path, times: &[f64], q: &[Vec<f64>]) -> Result<()> {
    let bad = |detail: String| Error::Invalid {
        what: "kinesthetic video",
        detail: format!("{}: {detail}", path.display()),
    };
    let Some(first) = q.first() else {
        return Err(bad("no frame with joint states".to_owned()));
    };
    if q.iter().any(|x| x.len() != first.len() || x.is_empty()) {
        return Err(bad("joint states of different lengths".to_owned()));
    }
    if times.windows(2).any(|w| w[1] <= w[0]) {
        return Err(bad("frame times not increasing".to_owned()));
    }
    Ok(())
}

/// Every frame of the video at `path`, downscaled to `config`'s input, with its joint
/// positions (the ground truth logged at the frame's time) and time.
pub fn load_bc_demo(path: &Path, config: &BcRunConfig) -> Result<BcDemo> {
    let video = open(path)?;
    let (w, h) = (config.model.input_width, config.model.input_height);
    let mut demo = BcDemo {
        frames: Vec::with_capacity(video.len()),
        q_rad: Vec::with_capacity(video.len()),
        times_secs: Vec::with_capacity(video.len()),
    };
    let mut first = None;
    for frame in frames_of(&video)? {
        let frame = frame?;
        let t0 = *first.get_or_insert(frame.time_nanos);
        let q = joints_of(
            path,
            video.ground_truth_at(frame.time_nanos),
            frame.time_nanos,
        )?;
        demo.frames
            .push(downscale_rgb(&frame.image.to_rgb8(), w, h)?);
        demo.q_rad.push(q);
        demo.times_secs
            .push(frame.time_nanos.saturating_sub(t0) as f64 * 1e-9);
    }
    check_trajectory(path, &demo.times_secs, &demo.q_rad)?;
    Ok(demo)
}

impl DemoTrainer for BcRunConfig {
    type Demo = BcDemo;
    type Report = BcTrainReport;
    fn load_demo(&self, path: &Path) -> Result<BcDemo> {
        load_bc_demo(path, self)
    }
    fn frames(demo: &BcDemo) -> usize {
        demo.frames.len()
    }
    fn save_config(&self, run: &RunDir) -> Result<()> {
        run.save_bc_config(self)
    }
    fn train(&self, demos: &[BcDemo], options: &LoopOptions) -> Result<BcTrainReport> {
        train_bc(demos, self, options)
    }
    fn save_report(run: &RunDir, report: &BcRunReport) -> Result<()> {
        run.save_bc_report(report)
    }
}

/// Trains `config` on every video of `data` (directories or files, in order; the last
/// `validation_demos` are held out) into `run`: writes `run.json`, trains ([`train_bc`]: the
/// model `bc.json` + `bc.bpk`, checkpoints, curves) and writes `report.json`. With `resume`,
/// continues the run's last checkpoint.
pub fn train_bc_run(
    config: &BcRunConfig,
    data: &[PathBuf],
    run: &RunDir,
    resume: bool,
    progress: bool,
    device: DeviceChoice,
) -> Result<BcRunReport> {
    config.validate()?;
    train_demo_run(config, data, run, resume, progress, device)
}
