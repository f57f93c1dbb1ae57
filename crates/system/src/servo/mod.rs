//! The closed loop of issue "uvs" (DECISIONS §25-§29): per step at 30 Hz, render the camera
//! image for the arm's state -> feature provider -> stacked task error -> controller -> arm.
//!
//! Each trial builds the task's world (seeded), attaches the Gen3 with a random grasp offset,
//! picks a random reachable start pose ([`StartProtocol`]) from which every task-relevant part
//! is visible and the tool is above the table, and runs until success, a controller stop, or
//! [`ServoConfig::max_steps`].
//!
//! **Success** (DECISIONS §25): the simulator's 3D condition holds *and* the image error is
//! below 20 px at 580x580, i.e. `290 * |E_i| < 20` for every constraint `i` of the task, with
//! `|E_i|` the norm of its error in normalised coordinates (eq. 7.1, resolution-free), both
//! holding for [`ServoConfig::success_hold_frames`] consecutive observed frames. For LL
//! (a sine) this is the same bound read as an angle: `|sin| < 0.069`, about 4 degrees.

use crate::baseline::PolicyData;
use crate::baseline::replay::ReplayMode;
use crate::error::{Error, Result};
use crate::learned::LearnedModels;
use crate::lstt::LsttParams;
use crate::provider::{
    Annotations, Faults, Provider, ProviderKind, task_from_points, truth_points,
};
use geotask_geometry::{ImageSize, Task};
use geotask_kinova::{SimArm, SimArmConfig};
use geotask_sim::raster::RgbFrame;
use geotask_sim::task::{Body, ConstraintSpec, ObjectVariant, TaskName};
use geotask_sim::truth::FrameTruth;
use geotask_sim::video::RobotScene;
use geotask_sim::world::{Variation, World, WorldConfig};
use geotask_uvs::{Command, Mode, Objective, Observation, Telemetry, UvsController, UvsParams};
use nalgebra::{DMatrix, Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Joint order of the automatic joint choice (0-based): shoulder, elbow, wrist, base.
pub const AUTO_JOINTS: [usize; 4] = [1, 3, 5, 0];
/// The automatic joints (0-based) of the three-row tasks (hammering, insertion, screwdriver,
/// plug-in-6dof): base, shoulder, upper-arm roll (joints 1, 2, 3). Joints 2, 4, 6 turn about parallel axes and move the tool
/// in the arm's vertical plane, which nearly contains the camera (the base stands behind the
/// target, facing it); PP and LL are both blind to a translation along the camera ray at
/// fixed orientation, which those joints nearly make, so the image Jacobian's smallest
/// singular value at the goal is small (insertion 0.06, plug-in-6dof 0.08). These tasks'
/// errors are not zero at the 3D goal (an LL of vertical edges is not parallel under
/// perspective: 14.7 px insertion, 12.6 px screwdriver), and their zero then lies 27 cm, 3 cm
/// and 2 cm along the ray. With joints 1, 2, 3 the smallest singular value is 0.54-0.67 and
/// the zero lies within 0.5 cm and 0.05 rad of the goal (docs/UVS.md, "Which joints").
/// Hammering's zero is near its goal on either set, but its smallest singular value is 0.21
/// on joints 2, 4, 6 against 0.73 on 1, 2, 3, and feature noise is amplified by its inverse:
/// under 2 px noise 55% of trials succeed on 2, 4, 6, 100% on 1, 2, 3 (docs/UVS.md "Faults").
pub const OUT_OF_PLANE_JOINTS: [usize; 3] = [0, 1, 2];

/// How a trial's start configuration is drawn (the goal is always the IK of the task's goal
/// pose; only the controlled joints are displaced, so the goal stays reachable). Either way a
/// start is kept only when every task part is in the image, the task is not already solved,
/// and the tool's task parts are above the table top.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum StartProtocol {
    /// The goal displaced in the row space of the true image Jacobian at the goal (random,
    /// at least 0.12 rad): no displacement the image cannot see (the default; the figures of
    /// docs/UVS.md).
    #[default]
    #[cfg_attr(feature = "clap", value(name = "row-space"))]
    RowSpace,
    /// The thesis's random start (Table 7.4): every controlled joint displaced independently
    /// (the same draw, uniform in +-0.45 rad, at least 0.12 rad in all), null-space part
    /// included. With as many joints as rows the row space is everything and the two
    /// protocols give the same starts; they differ with more joints than rows.
    #[cfg_attr(feature = "clap", value(name = "random-pose"))]
    RandomPose,
    /// Every trial starts where the replayed demo began, holding the tool as it did (the
    /// recording's first joint positions and grasp: the thesis's first replay trial, "when
    /// the initial robot pose exactly matches the human teaching pose"). Replay only.
    #[cfg_attr(feature = "clap", value(name = "taught"))]
    Taught,
}

impl StartProtocol {
    /// The name on the command line and in files.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::RowSpace => "row-space",
            Self::RandomPose => "random-pose",
            Self::Taught => "taught",
        }
    }
}
/// Image-error success bound: 20 px at 580x580 (DECISIONS §25).
pub const SUCCESS_PX_AT_580: f64 = 20.0;
/// Pixels per normalised unit at 580x580 (half the side).
pub const PX_PER_UNIT_AT_580: f64 = 290.0;

/// Settings of a servo run. [`ServoConfig::new`] documents the defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ServoConfig {
    /// The task.
    pub task: TaskName,
    /// The feature provider.
    pub provider: ProviderKind,
    /// Number of trials (default 20).
    pub trials: usize,
    /// Seed of every random choice (default 0).
    pub seed: u64,
    /// Environmental variation (default none).
    pub variation: Option<Variation>,
    /// Injected faults (default none; [`crate::faults`]).
    pub faults: Faults,
    /// A trial fails after this many control steps (default 450: 15 s at 30 Hz).
    pub max_steps: usize,
    /// Controller parameters (default [`UvsParams::new`]). An empty `uvs.joints` (the
    /// default) means: as many joints as the task has error rows, taken in the order
    /// shoulder, elbow, wrist, base (joints 2, 4, 6, 1; indices 1, 3, 5, 0), so the image
    /// Jacobian is square; the three-row tasks (hammering, insertion, screwdriver,
    /// plug-in-6dof) take [`OUT_OF_PLANE_JOINTS`] instead. The thesis used four joints for hammering's three
    /// rows; with one camera the extra joint's null-space motion is not observable in the
    /// image and left trials 1-2 cm from the 3D goal (docs/UVS.md).
    pub uvs: UvsParams,
    /// How the start configuration is drawn (default [`StartProtocol::RowSpace`]).
    #[serde(default)]
    pub start: StartProtocol,
    /// Camera image size for the servo run (default 320x240: the loop renders every step;
    /// the error is in normalised coordinates, so the bound does not depend on it). The
    /// learned provider detects on this image: give it the width its runs were trained on
    /// (the simulator's demos are 640 wide).
    pub image_width_px: u32,
    /// Trained runs of the learned provider, one per servoed constraint (default none).
    #[serde(default)]
    pub models: Vec<std::path::PathBuf>,
    /// The learned provider's tracker (default [`LsttParams::default`]).
    #[serde(default)]
    pub lstt: LsttParams,
    /// Servo only these of the task's constraints (0-based, in the task's order; default
    /// empty: all of them, or with the learned provider the ones its runs cover).
    #[serde(default)]
    pub constraints: Vec<usize>,
    /// A trial succeeds when the success condition has held in this many consecutive
    /// observed frames (default 10, 1/3 s at 30 Hz: a tool passing through the goal is not a
    /// success; DECISIONS §25).
    #[serde(default = "default_hold_frames")]
    pub success_hold_frames: usize,
    /// The kinesthetic demo the `replay` baseline plays (default none; `--data`).
    #[serde(default)]
    pub demo: Option<std::path::PathBuf>,
    /// How `replay` plays it (default [`ReplayMode::Relative`]).
    #[serde(default)]
    pub replay: ReplayMode,
    /// The object the arm holds (hammers A-D of Ch. 6; default A). Left out of the
    /// serialisation when A, so the stored configurations (a campaign's cell keys, a trial
    /// store's) of every earlier run stay valid.
    #[serde(default, skip_serializing_if = "is_default_object")]
    pub object: ObjectVariant,
}

fn default_hold_frames() -> usize {
    10
}

fn is_default_object(o: &ObjectVariant) -> bool {
    *o == ObjectVariant::A
}

impl ServoConfig {
    /// Defaults (see each field) for a task and provider.
    pub fn new(task: TaskName, provider: ProviderKind) -> Self {
        Self {
            task,
            provider,
            trials: 20,
            seed: 0,
            variation: None,
            faults: Faults::default(),
            max_steps: 450,
            uvs: UvsParams::new(Vec::new()),
            start: StartProtocol::RowSpace,
            image_width_px: 320,
            models: Vec::new(),
            lstt: LsttParams::default(),
            constraints: Vec::new(),
            success_hold_frames: default_hold_frames(),
            demo: None,
            replay: ReplayMode::default(),
            object: ObjectVariant::A,
        }
    }

    /// The camera of the run: the task's camera scaled to [`image_width_px`](Self::image_width_px)
    /// (principal point in the pixel-centre convention, no distortion), as every trial renders.
    pub fn intrinsics(&self) -> Result<geotask_sim::camera::Intrinsics> {
        let k = WorldConfig::new(self.task).intrinsics;
        let scale = f64::from(self.image_width_px) / f64::from(k.width);
        Ok(geotask_sim::camera::Intrinsics::new(
            self.image_width_px,
            (f64::from(k.height) * scale).round() as u32,
            k.fx * scale,
            k.fy * scale,
            (k.cx + 0.5) * scale - 0.5,
            (k.cy + 0.5) * scale - 0.5,
        )?)
    }

    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        if !self.task.has_robot() {
            return Err(Error::NoRobot { task: self.task });
        }
        if self.trials == 0 {
            return Err(Error::InvalidParam {
                field: "trials",
                reason: "must be at least 1".into(),
            });
        }
        if self.max_steps == 0 {
            return Err(Error::InvalidParam {
                field: "max_steps",
                reason: "must be at least 1".into(),
            });
        }
        if self.success_hold_frames == 0 {
            return Err(Error::InvalidParam {
                field: "success_hold_frames",
                reason: "must be at least 1".into(),
            });
        }
        if !(32..=1920).contains(&self.image_width_px) || !self.image_width_px.is_multiple_of(4) {
            return Err(Error::InvalidParam {
                field: "image_width_px",
                reason: format!("{} not a multiple of 4 in 32..=1920", self.image_width_px),
            });
        }
        self.faults.validate()?;
        self.uvs_for(3).validate(7)?;
        self.lstt.validate()?;
        if self.provider.needs_models() == self.models.is_empty() {
            return Err(Error::InvalidParam {
                field: "models",
                reason: if self.models.is_empty() {
                    format!(
                        "the {} provider needs at least one trained run",
                        self.provider.as_str()
                    )
                } else {
                    format!(
                        "trained runs are only used by the learned and pixel providers, not {}",
                        self.provider.as_str()
                    )
                },
            });
        }
        if matches!(self.provider, ProviderKind::Pixel | ProviderKind::Bc) && self.models.len() != 1
        {
            return Err(Error::InvalidParam {
                field: "models",
                reason: format!(
                    "the {} provider takes one trained run, not {}",
                    self.provider.as_str(),
                    self.models.len()
                ),
            });
        }
        if (self.provider == ProviderKind::Replay) != self.demo.is_some() {
            return Err(Error::InvalidParam {
                field: "demo",
                reason: if self.demo.is_none() {
                    "the replay provider needs a kinesthetic demo".into()
                } else {
                    format!(
                        "a demo is replayed only by replay, not {}",
                        self.provider.as_str()
                    )
                },
            });
        }
        if self.start == StartProtocol::Taught && self.provider != ProviderKind::Replay {
            return Err(Error::InvalidParam {
                field: "start",
                reason: "the taught start is a replay's (its demo's first pose and grasp)".into(),
            });
        }
        let f = &self.faults;
        let point_faults = f.noise_px > 0.0
            || f.drop_rate > 0.0
            || f.lost_steps.is_some()
            || f.non_finite_rate > 0.0
            || f.exploration_noise_px > 0.0;
        if self.provider.is_policy() && point_faults {
            return Err(Error::InvalidParam {
                field: "faults",
                reason: "the baseline policies see no feature points: point faults do not apply \
                         (camera and arm faults do)"
                    .into(),
            });
        }
        Ok(())
    }

    /// The controller parameters for a task with `rows` error rows (resolving automatic joints).
    pub fn uvs_for(&self, rows: usize) -> UvsParams {
        let mut p = self.uvs.clone();
        if p.joints.is_empty() {
            let order: &[usize] = match self.task {
                TaskName::Hammering
                | TaskName::Insertion
                | TaskName::Screwdriver
                | TaskName::PlugIn6Dof
                    if rows == OUT_OF_PLANE_JOINTS.len() =>
                {
                    &OUT_OF_PLANE_JOINTS
                }
                _ => &AUTO_JOINTS,
            };
            p.joints = order
                .iter()
                .copied()
                .take(rows.clamp(1, order.len()))
                .collect();
        }
        p
    }
}

/// One control step, for plots and logs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// The controller's telemetry.
    pub telemetry: Telemetry,
    /// Per-constraint image error in px at 580x580 (empty when the features were lost).
    pub image_error_px: Vec<f64>,
    /// Joint positions after the step (rad).
    pub q_rad: Vec<f64>,
}

/// The outcome of one trial (the `trials` entries of `servo --json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialResult {
    /// 3D condition and image error bound both met.
    pub success: bool,
    /// Control steps run.
    pub steps: usize,
    /// Largest per-constraint image error at the end, px at 580x580 (from ground truth;
    /// infinite, written `null` in JSON, when the last frame gave none).
    #[serde(deserialize_with = "null_is_infinite")]
    pub final_image_error_px: f64,
    /// 3D position error at the end, metres (infinite / `null` without ground truth).
    #[serde(deserialize_with = "null_is_infinite")]
    pub final_position_error_m: f64,
    /// 3D angle error at the end, radians (infinite / `null` without ground truth).
    #[serde(deserialize_with = "null_is_infinite")]
    pub final_angle_error_rad: f64,
    /// Largest absolute joint speed actually sent, rad/s.
    pub max_joint_speed: f64,
    /// Jacobian re-estimations.
    pub reestimations: usize,
    /// Whether the simulated arm ever had to clamp a command (speed or position).
    pub arm_clamped: bool,
    /// Whether any joint ever left its position limits (must always be false).
    pub limit_violated: bool,
    /// The controller's final mode.
    pub final_mode: Mode,
    /// Share of the servo steps in which the provider gave every point (Table 7.5's
    /// "frames tracked"; 1 for the oracle without dropouts). For the relevance providers:
    /// the share of control steps with a relevance.
    #[serde(default)]
    pub features_share: f64,
    /// Share of those steps in which every point was correct by the simulator's rule for a
    /// keypoint or segment (`sim::truth::Tolerances`: the selection the judge would accept).
    /// For the relevance providers: the share of the control steps whose mean relevance has
    /// the sign of the true error norm's fall (of the steps in which it fell or rose).
    #[serde(default)]
    pub correct_share: f64,
    /// Commands sent with a joint speed beyond its limit (must be 0).
    #[serde(default)]
    pub speed_violations: usize,
    /// Steps that ended with a joint beyond a position limit (must be 0).
    #[serde(default)]
    pub limit_violations: usize,
    /// Non-finite commands the controller produced (must be 0; the loop sends zero instead).
    #[serde(default)]
    pub non_finite_commands: usize,
    /// A failed trial that ended farther than 5 cm beyond its start's 3D position error
    /// (stopped or not: a wrong zero servoed to rest counts too).
    #[serde(default)]
    pub ended_farther: bool,
    /// A failed trial that ended farther (see [`ended_farther`](Self::ended_farther)) without
    /// a controller stop: it drove away until the step budget ended it, rather than being
    /// brought to rest by the controller (converged, diverged, the excursion envelope,...).
    #[serde(default)]
    pub runaway: bool,
    /// The controlled joints' largest distance from their start positions over the trial
    /// (rad): what the excursion envelope (`UvsParams::max_excursion_rad`) bounds.
    #[serde(default)]
    pub max_excursion_rad: f64,
}

/// Reads back what serde_json writes for a non-finite `f64` (`null`) as infinity, the value
/// the loop gives an error it could not measure, so a written trial reads back.
fn null_is_infinite<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
}

/// A whole run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ServoReport {
    /// Share of successful trials.
    pub success_rate: f64,
    /// Median steps of the successful trials (None without any).
    pub median_steps_success: Option<f64>,
    /// Every trial.
    pub trials: Vec<TrialResult>,
}

/// What a trial observer sees each step: the rendered frame, its truth, the record.
pub struct StepView<'a> {
    /// Trial index.
    pub trial: usize,
    /// The frame the controller acted on.
    pub frame: &'a RgbFrame,
    /// Its ground truth (simulated cameras only).
    pub truth: Option<&'a FrameTruth>,
    /// The provider's points (pixels), if any.
    pub points_px: Option<&'a [[f64; 2]]>,
    /// What the provider saw (candidates, tracked state).
    pub annotations: &'a Annotations,
    /// The step's record.
    pub record: &'a StepRecord,
}

/// Runs every trial, one after another. `observe` is called once per step (for logs and
/// plots).
pub fn run(
    config: &ServoConfig,
    observe: impl FnMut(&StepView<'_>) -> Result<()>,
    progress: impl FnMut(usize),
) -> Result<ServoReport> {
    let plan = Plan {
        store: None,
        observed: config.trials,
        threads: 1,
    };
    Ok(run_stored(config, plan, observe, progress)?.0)
}

/// How [`run_stored`] runs a config's trials.
#[derive(Debug, Clone, Copy)]
pub struct Plan<'a> {
    /// Where finished trials are kept and read back from (none: every trial runs).
    pub store: Option<&'a TrialStore>,
    /// The first `observed` trials run on the calling thread, in order, and `observe` sees
    /// their steps (a log or a plot of the first trials); they run even when stored (each
    /// trial is seeded by its index, so the re-run gives the stored outcome again).
    pub observed: usize,
    /// Threads for the other trials (each loads its own copy of the learned runs); 1 runs
    /// them here. The report does not depend on it.
    pub threads: usize,
}

/// [`run`] by a [`Plan`]: finished trials kept in and reused from its store (the report then
/// equals an uninterrupted run's), the unobserved trials spread over its threads. Returns
/// the report and how many trials were read back instead of run. `progress(done)` after
/// each trial, counting the ones read back.
///
/// # Errors
/// As [`run`] (the first failing trial's error), and [`Error::Io`] if a trial's file cannot
/// be written.
pub fn run_stored(
    config: &ServoConfig,
    plan: Plan<'_>,
    mut observe: impl FnMut(&StepView<'_>) -> Result<()>,
    mut progress: impl FnMut(usize),
) -> Result<(ServoReport, usize)> {
    config.validate()?;
    let load = || -> Result<Option<LearnedModels>> {
        match config.provider {
            ProviderKind::Learned => {
                let scene = geotask_sim::task::TaskScene::new(config.task, Default::default(), 0)?;
                Ok(Some(LearnedModels::load(
                    &config.models,
                    &scene.constraints,
                )?))
            }
            _ => Ok(None),
        }
    };
    let models = load()?;
    let policy = PolicyData::load(config)?;
    let observed = plan.observed.min(config.trials);
    let keep = |t: usize, r: TrialResult| match plan.store {
        Some(store) => store.save(t, r),
        None => Ok(r),
    };
    let mut slots: Vec<Option<TrialResult>> = vec![None; config.trials];
    let mut reused = 0;
    if let Some(store) = plan.store {
        for (t, slot) in slots.iter_mut().enumerate().skip(observed) {
            *slot = store.load(t);
            reused += usize::from(slot.is_some());
        }
    }
    let mut done = reused;
    for (t, slot) in slots.iter_mut().enumerate().take(observed) {
        *slot = Some(keep(
            t,
            run_trial(config, t, models.as_ref(), policy.as_ref(), &mut observe)?,
        )?);
        done += 1;
        progress(done);
    }
    let pending: Vec<usize> = (0..config.trials).filter(|&t| slots[t].is_none()).collect();
    if plan.threads <= 1 || pending.len() <= 1 {
        for &t in &pending {
            let r = run_trial(config, t, models.as_ref(), policy.as_ref(), &mut |_| Ok(()))?;
            slots[t] = Some(keep(t, r)?);
            done += 1;
            progress(done);
        }
    } else {
        let next = std::sync::atomic::AtomicUsize::new(0);
        let (tx, rx) = std::sync::mpsc::channel::<(usize, Result<TrialResult>)>();
        std::thread::scope(|scope| -> Result<()> {
            for _ in 0..plan.threads.min(pending.len()) {
                let (tx, next, pending, load) = (tx.clone(), &next, &pending, &load);
                scope.spawn(move || {
                    let (models, policy) =
                        match load().and_then(|m| Ok((m, PolicyData::load(config)?))) {
                            Ok(m) => m,
                            Err(e) => {
                                // The index is not read for an error.
                                let _ = tx.send((0, Err(e)));
                                return;
                            }
                        };
                    loop {
                        let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(&t) = pending.get(k) else { break };
                        let r =
                            run_trial(config, t, models.as_ref(), policy.as_ref(), &mut |_| Ok(()));
                        let failed = r.is_err();
                        if tx.send((t, r)).is_err() || failed {
                            break;
                        }
                    }
                });
            }
            drop(tx);
            for (t, r) in rx {
                match r.and_then(|r| keep(t, r)) {
                    Ok(r) => slots[t] = Some(r),
                    Err(e) => {
                        // The workers stop at their next trial.
                        next.store(pending.len(), std::sync::atomic::Ordering::Relaxed);
                        return Err(e);
                    }
                }
                done += 1;
                progress(done);
            }
            Ok(())
        })?;
    }
    let trials: Vec<TrialResult> = slots.into_iter().flatten().collect();
    if trials.len() != config.trials {
        return Err(Error::InvalidParam {
            field: "trials",
            reason: format!("{} of {} trials finished", trials.len(), config.trials),
        });
    }
    let ok: Vec<f64> = trials
        .iter()
        .filter(|t| t.success)
        .map(|t| t.steps as f64)
        .collect();
    Ok((
        ServoReport {
            success_rate: ok.len() as f64 / trials.len() as f64,
            median_steps_success: median(ok),
            trials,
        },
        reused,
    ))
}

/// The median of the finite values (`None` when there are none).
pub fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// Per-constraint error norms in px at 580x580.
fn image_errors_px(task: &Task) -> Result<Vec<f64>> {
    task.constraints
        .iter()
        .map(|c| Ok(PX_PER_UNIT_AT_580 * c.error_norm()?))
        .collect()
}

mod jacobian;
mod policy;
mod setup;
mod store;
#[cfg(test)]
mod tests;
mod trial;

pub use setup::{RELEVANCE_MAX_STEPS, RELEVANCE_STEP_FRAMES, RELEVANCE_THRESHOLD};
pub use store::{TrialStore, settings_key};

pub use trial::{Judge, LoopSetup, Reference, drive, run_trial};
