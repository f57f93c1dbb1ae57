//! Trajectory replay (thesis 7.3's first baseline): the joint trajectory of one kinesthetic
//! demonstration, taught from one initial pose, played back open loop (docs/UVS.md,
//! "Baselines").
//!
//! What is replayed is the recorded *joint motion*: with [`ReplayMode::Relative`] (the
//! default) the arm is commanded along `q_start + (q_rec(t) - q_rec(0))` from the trial's own
//! start, the recording's joint increments one period at a time; from the taught start this
//! is the recording itself. [`ReplayMode::Absolute`] commands the recorded positions
//! `q_rec(t)` themselves (a joint-position controller playing the file: from another start
//! the arm first runs at its speed limits towards the recording, then follows it). Either way
//! nothing is observed but the arm's own joint positions: the camera is not used.

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use super::Policy;
use crate::error::{Error, Result};
use geotask_sim::raster::RgbFrame;
use geotask_sim::task::TaskName;
use geotask_sim::truth::PoseTruth;

/// A time this close to a sample, as a fraction of the interval, is that sample: the
/// recording's stamps are whole nanoseconds (`i / 30` s rounded: up to 1.5e-8 of a 1/30 s
/// interval off), and a control period of the recording's frame rate must play its samples
/// exactly, not a blend 1e-8 of the way to the next.
pub const SNAP: f64 = 1e-6;

/// How the recorded trajectory is played from a trial's start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ReplayMode {
    /// The recorded joint motion from the trial's own start: `q_start + (q_rec(t) -
    /// q_rec(0))` (the default; the thesis's replay from a random start).
    #[default]
    #[cfg_attr(feature = "clap", value(name = "relative"))]
    Relative,
    /// The recorded joint positions `q_rec(t)` themselves.
    #[cfg_attr(feature = "clap", value(name = "absolute"))]
    Absolute,
}

impl ReplayMode {
    /// The name on the command line and in files.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Relative => "relative",
            Self::Absolute => "absolute",
        }
    }
}

/// The taught start of a recording: where the demonstrator began and how the tool was held.
#[derive(Debug, Clone, PartialEq)]
pub struct TaughtStart {
    /// The recording's first joint positions, rad.
    pub q_rad: Vec<f64>,
    /// The recording's grasp: the tool's pose in the arm's effector frame.
    pub effector_from_tool: Isometry3<f64>,
}

/// A recorded joint trajectory (a kinesthetic video's joint states).
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// The video it was read from.
    pub path: PathBuf,
    /// Sample times, seconds from the first (increasing).
    pub times_secs: Vec<f64>,
    /// Joint positions at each time, rad (one length, the arm's joints).
    pub q_rad: Vec<Vec<f64>>,
    /// The task the video shows, when its metadata names one.
    pub task: Option<TaskName>,
    /// The grasp the video's metadata records (simulated videos).
    pub effector_from_tool: Option<Isometry3<f64>>,
}

impl Recording {
    /// Reads the joint trajectory of the video at `path` (every frame's ground truth must
    /// carry joint positions: `gen --kind kinesthetic`), its task and grasp from the metadata.
    pub fn load(path: &Path) -> Result<Self> {
        let run_err = |source| Error::Run {
            path: path.to_owned(),
            source,
        };
        let t = geotask_trainers::bc::load_joint_trajectory(path).map_err(run_err)?;
        let meta = t.metadata.as_ref();
        let task = meta
            .and_then(|m| m.get("task"))
            .and_then(|v| serde_json::from_value::<TaskName>(v.clone()).ok());
        let effector_from_tool = meta
            .and_then(|m| m.get("robot"))
            .and_then(|r| r.get("effector_from_tool"))
            .and_then(|v| serde_json::from_value::<PoseTruth>(v.clone()).ok())
            .map(|p| p.to_isometry());
        Ok(Self {
            path: path.to_owned(),
            times_secs: t.times_secs,
            q_rad: t.q_rad,
            task,
            effector_from_tool,
        })
    }

    /// The recording's length in seconds.
    pub fn duration_secs(&self) -> f64 {
        self.times_secs.last().copied().unwrap_or(0.0)
    }

    /// The sample at or before `time_secs` and, between two samples, the next one's index
    /// and the fraction of the way to it.
    fn bracket(&self, time_secs: f64) -> (&[f64], Option<(usize, f64)>) {
        let last = self.q_rad.len() - 1;
        if time_secs <= 0.0 {
            return (&self.q_rad[0], None);
        }
        let k = self.times_secs.partition_point(|&t| t <= time_secs);
        if k > last {
            return (&self.q_rad[last], None);
        }
        let (a, b) = (self.times_secs[k - 1], self.times_secs[k]);
        let s = (time_secs - a) / (b - a);
        if s < SNAP {
            (&self.q_rad[k - 1], None)
        } else if s > 1.0 - SNAP {
            (&self.q_rad[k], None)
        } else {
            (&self.q_rad[k - 1], Some((k, s)))
        }
    }

    /// The joint positions at `time_secs` (clamped to the recording), linear between
    /// samples; a time within [`SNAP`] of a sample (as a fraction of the interval) gives that
    /// sample exactly.
    pub fn sample(&self, time_secs: f64) -> Vec<f64> {
        match self.bracket(time_secs) {
            (q, None) => q.to_vec(),
            (a, Some((k, s))) => a
                .iter()
                .zip(&self.q_rad[k])
                .map(|(x, y)| x + (y - x) * s)
                .collect(),
        }
    }

    /// The taught start, when the metadata records the grasp.
    pub fn taught_start(&self) -> Result<TaughtStart> {
        let effector_from_tool = self.effector_from_tool.ok_or_else(|| Error::InvalidParam {
            field: "demo",
            reason: format!(
                "{}: the metadata records no grasp (robot.effector_from_tool), so the taught start is unknown",
                self.path.display()
            ),
        })?;
        Ok(TaughtStart {
            q_rad: self.q_rad[0].clone(),
            effector_from_tool,
        })
    }
}

/// The replay policy of one trial.
pub struct ReplayPolicy<'a> {
    recording: &'a Recording,
    /// Added to every recorded sample: `q_start - q_rec(0)` (relative) or zero (absolute).
    offset: Vec<f64>,
    step: usize,
}

impl<'a> ReplayPolicy<'a> {
    /// The policy for a trial starting at `q_start_rad`.
    ///
    /// # Errors
    /// [`Error::InvalidParam`] when the recording's joints are not the arm's.
    pub fn new(recording: &'a Recording, mode: ReplayMode, q_start_rad: &[f64]) -> Result<Self> {
        let q0 = &recording.q_rad[0];
        if q0.len() != q_start_rad.len() {
            return Err(Error::InvalidParam {
                field: "demo",
                reason: format!(
                    "{}: {} joints recorded, the arm has {}",
                    recording.path.display(),
                    q0.len(),
                    q_start_rad.len()
                ),
            });
        }
        let offset = match mode {
            ReplayMode::Relative => q_start_rad.iter().zip(q0).map(|(s, r)| s - r).collect(),
            ReplayMode::Absolute => vec![0.0; q0.len()],
        };
        Ok(Self {
            recording,
            offset,
            step: 0,
        })
    }

    /// The joint positions commanded for the end of control period `step` (rad): the
    /// recording at `(step + 1) dt`, plus the offset.
    pub fn target(&self, step: usize, dt_secs: f64) -> Vec<f64> {
        let q = self.recording.sample((step + 1) as f64 * dt_secs);
        q.iter().zip(&self.offset).map(|(q, o)| q + o).collect()
    }
}

impl Policy for ReplayPolicy<'_> {
    fn command(
        &mut self,
        _frame: &RgbFrame,
        q_rad: &[f64],
        dt_secs: f64,
    ) -> Result<Option<Vec<f64>>> {
        // The recording has been played once its last sample was the target.
        if self.step as f64 * dt_secs >= self.recording.duration_secs() - 1e-9 {
            return Ok(None);
        }
        let target = self.target(self.step, dt_secs);
        self.step += 1;
        Ok(Some(
            target
                .iter()
                .zip(q_rad)
                .map(|(t, q)| (t - q) / dt_secs)
                .collect(),
        ))
    }
}
