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
//! `|E_i|` the norm of its error in normalised coordinates (eq. 7.1, resolution-free). For LL
//! (a sine) this is the same bound read as an angle: `|sin| < 0.069`, about 4 degrees.

use crate::error::{Error, Result};
use crate::learned::LearnedModels;
use crate::lstt::LsttParams;
use crate::provider::{
    Annotations, Faults, Provider, ProviderKind, task_from_points, truth_points,
};
use geotask_geometry::{ImageSize, Task};
use geotask_kinova::{SimArm, SimArmConfig};
use geotask_sim::raster::RgbFrame;
use geotask_sim::task::{Body, ConstraintSpec, TaskName};
use geotask_sim::truth::FrameTruth;
use geotask_sim::video::RobotScene;
use geotask_sim::world::{Variation, World, WorldConfig};
use geotask_uvs::{ArmLimits, Mode, Observation, Telemetry, UvsController, UvsParams};
use nalgebra::{DMatrix, Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Joint order of the automatic joint choice (0-based): shoulder, elbow, wrist, base.
pub const AUTO_JOINTS: [usize; 4] = [1, 3, 5, 0];
/// The automatic joints (0-based) of insertion, screwdriver and plug-in-6dof: base, shoulder,
/// upper-arm roll (joints 1, 2, 3). Joints 2, 4, 6 turn about parallel axes and move the tool
/// in the arm's vertical plane, which nearly contains the camera (the base stands behind the
/// target, facing it); PP and LL are both blind to a translation along the camera ray at
/// fixed orientation, which those joints nearly make, so the image Jacobian's smallest
/// singular value at the goal is small (insertion 0.06, plug-in-6dof 0.08). These tasks'
/// errors are not zero at the 3D goal (an LL of vertical edges is not parallel under
/// perspective: 14.7 px insertion, 12.6 px screwdriver), and their zero then lies 27 cm, 3 cm
/// and 2 cm along the ray. With joints 1, 2, 3 the smallest singular value is 0.54-0.67 and
/// the zero lies within 0.5 cm and 0.05 rad of the goal (docs/UVS.md, "Which joints").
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
}

impl StartProtocol {
    /// The name on the command line and in files.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::RowSpace => "row-space",
            Self::RandomPose => "random-pose",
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
    /// Pixel noise and dropped frames (default none).
    pub faults: Faults,
    /// A trial fails after this many control steps (default 450: 15 s at 30 Hz).
    pub max_steps: usize,
    /// Controller parameters (default [`UvsParams::new`]). An empty `uvs.joints` (the
    /// default) means: as many joints as the task has error rows, taken in the order
    /// shoulder, elbow, wrist, base (joints 2, 4, 6, 1; indices 1, 3, 5, 0), so the image
    /// Jacobian is square; insertion, screwdriver and plug-in-6dof take
    /// [`OUT_OF_PLANE_JOINTS`] instead. The thesis used four joints for hammering's three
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
            faults: Faults {
                noise_px: 0.0,
                drop_rate: 0.0,
            },
            max_steps: 450,
            uvs: UvsParams::new(Vec::new()),
            start: StartProtocol::RowSpace,
            image_width_px: 320,
            models: Vec::new(),
            lstt: LsttParams::default(),
            constraints: Vec::new(),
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
        if !(32..=1920).contains(&self.image_width_px) || !self.image_width_px.is_multiple_of(4) {
            return Err(Error::InvalidParam {
                field: "image_width_px",
                reason: format!("{} not a multiple of 4 in 32..=1920", self.image_width_px),
            });
        }
        Faults::new(self.faults.noise_px, self.faults.drop_rate)?;
        self.uvs_for(3).validate(7)?;
        self.lstt.validate()?;
        if (self.provider == ProviderKind::Learned) == self.models.is_empty() {
            return Err(Error::InvalidParam {
                field: "models",
                reason: if self.models.is_empty() {
                    "the learned provider needs at least one trained run".into()
                } else {
                    format!("trained runs are only used by the learned provider, not {}", self.provider.as_str())
                },
            });
        }
        Ok(())
    }

    /// The controller parameters for a task with `rows` error rows (resolving automatic joints).
    pub fn uvs_for(&self, rows: usize) -> UvsParams {
        let mut p = self.uvs.clone();
        if p.joints.is_empty() {
            let order: &[usize] = match self.task {
                TaskName::Insertion | TaskName::Screwdriver | TaskName::PlugIn6Dof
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
    /// Largest per-constraint image error at the end, px at 580x580 (from ground truth).
    pub final_image_error_px: f64,
    /// 3D position error at the end, metres.
    pub final_position_error_m: f64,
    /// 3D angle error at the end, radians.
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
    /// "frames tracked"; 1 for the oracle without dropouts).
    #[serde(default)]
    pub features_share: f64,
    /// Share of those steps in which every point was correct by the simulator's rule for a
    /// keypoint or segment (`sim::truth::Tolerances`: the selection the judge would accept).
    #[serde(default)]
    pub correct_share: f64,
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
    /// Its ground truth.
    pub truth: &'a FrameTruth,
    /// The provider's points (pixels), if any.
    pub points_px: Option<&'a [[f64; 2]]>,
    /// What the provider saw (candidates, tracked state).
    pub annotations: &'a Annotations,
    /// The step's record.
    pub record: &'a StepRecord,
}

/// Runs every trial. `observe` is called once per step (for logs and plots).
pub fn run(
    config: &ServoConfig,
    mut observe: impl FnMut(&StepView<'_>) -> Result<()>,
    mut progress: impl FnMut(usize),
) -> Result<ServoReport> {
    config.validate()?;
    let models = match config.provider {
        ProviderKind::Learned => {
            let scene = geotask_sim::task::TaskScene::new(config.task, Default::default(), 0)?;
            Some(LearnedModels::load(&config.models, &scene.constraints)?)
        }
        _ => None,
    };
    let mut trials = Vec::with_capacity(config.trials);
    for t in 0..config.trials {
        trials.push(run_trial(config, t, models.as_ref(), &mut observe)?);
        progress(t + 1);
    }
    let ok: Vec<f64> = trials
        .iter()
        .filter(|t| t.success)
        .map(|t| t.steps as f64)
        .collect();
    let median = (!ok.is_empty()).then(|| {
        let mut s = ok.clone();
        s.sort_by(f64::total_cmp);
        let n = s.len();
        if n % 2 == 1 {
            s[n / 2]
        } else {
            0.5 * (s[n / 2 - 1] + s[n / 2])
        }
    });
    Ok(ServoReport {
        success_rate: ok.len() as f64 / trials.len() as f64,
        median_steps_success: median,
        trials,
    })
}

/// Per-constraint error norms in px at 580x580.
fn image_errors_px(task: &Task) -> Result<Vec<f64>> {
    task.constraints
        .iter()
        .map(|c| Ok(PX_PER_UNIT_AT_580 * c.error_norm()?))
        .collect()
}

/// A random rotation of at most `max_rad` about a random axis.
fn small_rotation(rng: &mut impl Rng, max_rad: f64) -> UnitQuaternion<f64> {
    let axis = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    );
    let axis = if axis.norm() < 1e-6 {
        Vector3::z()
    } else {
        axis.normalize()
    };
    UnitQuaternion::from_scaled_axis(axis * rng.random_range(-max_rad..max_rad))
}

struct Trial {
    uvs: UvsParams,
    scene: RobotScene,
    arm: SimArm,
    specs: Vec<ConstraintSpec>,
    size: ImageSize,
    /// The goal configuration (IK of the task's goal pose), for the tests of the start.
    #[cfg(test)]
    q_goal: Vec<f64>,
}

/// The task's constraints `servoed`, in order.
fn servoed_specs(all: &[ConstraintSpec], servoed: &[usize]) -> Result<Vec<ConstraintSpec>> {
    servoed
        .iter()
        .map(|&i| {
            all.get(i).cloned().ok_or(Error::InvalidParam {
                field: "constraints",
                reason: format!("constraint {i} of a task with {}", all.len()),
            })
        })
        .collect()
}

/// Builds a trial: world, grasp offset, and a reachable start pose with every part visible,
/// servoing the task's constraints `servoed` (indices in the task's order).
fn setup_trial(config: &ServoConfig, trial: usize, servoed: &[usize]) -> Result<Trial> {
    let seed = config
        .seed
        .wrapping_mul(1_000_003)
        .wrapping_add(trial as u64);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0053_4552_564f);
    let mut wc = WorldConfig::new(config.task);
    wc.seed = seed;
    wc.variation = config.variation;
    wc.intrinsics = config.intrinsics()?;
    let size = ImageSize::new(wc.intrinsics.width, wc.intrinsics.height)?;
    let grasp = Isometry3::from_parts(
        Translation3::new(
            rng.random_range(-0.01..0.01),
            rng.random_range(-0.01..0.01),
            rng.random_range(-0.01..0.01),
        ),
        small_rotation(&mut rng, 5f64.to_radians()),
    );
    let mut scene = RobotScene::new(wc, grasp)?;
    let specs = servoed_specs(&scene.world.task.constraints, servoed)?;
    let (chain, effector_from_tool) = {
        let rig = scene.world.robot().ok_or(Error::InvalidParam {
            field: "robot",
            reason: "not attached".into(),
        })?;
        (rig.arm.chain.clone(), rig.effector_from_tool)
    };
    let goal_tool = scene.world.task.goal_pose(&scene.world.world_from_target);
    let q_goal = scene.configuration_for(&goal_tool, seed)?;
    let goal_arm = SimArm::new(chain.clone(), &q_goal, SimArmConfig::default())?;
    let (_frame, goal_truth) = scene.render(&q_goal)?;
    let goal_points = truth_points(&specs, &goal_truth, size)?
        .ok_or(Error::NoStartPose { trial, attempts: 0 })?;
    let goal_task = task_from_points(&specs, &goal_points, size)?;
    // The image error of the task's constraints fixes only as many degrees of freedom as it
    // has rows (projective ambiguity, thesis 2.8): motions in the null space of the image
    // Jacobian change the 3D pose without changing the error. UVS (like any pseudo-inverse
    // law) leaves the null-space component of `q - q_goal` unchanged to first order, so a
    // start pose displaced along the null space could never reach the 3D goal. The start is
    // therefore the goal displaced in the row space of the true image Jacobian at the goal:
    // a random, image-observable displacement. (The controller never sees this Jacobian.)
    // `StartProtocol::RandomPose` skips the projection: the thesis's random start.
    let uvs = config.uvs_for(goal_task.dim());
    let joints = &uvs.joints;
    let row_space = match config.start {
        StartProtocol::RowSpace => {
            let j_goal = true_jacobian(&scene.world, &goal_arm, &specs, &goal_task, joints, size)?;
            let pinv = geotask_uvs::linalg::damped_pinv(&j_goal, 0.0)?;
            &pinv * &j_goal
        }
        StartProtocol::RandomPose => DMatrix::identity(joints.len(), joints.len()),
    };
    let (lo, hi) = (chain.lower_limits(), chain.upper_limits());
    const ATTEMPTS: usize = 40;
    for _attempt in 0..ATTEMPTS {
        let raw = nalgebra::DVector::from_fn(joints.len(), |_, _| rng.random_range(-0.45..0.45));
        let delta = &row_space * raw;
        if delta.norm() < 0.12 {
            continue;
        }
        let mut q = q_goal.clone();
        for (k, &j) in joints.iter().enumerate() {
            q[j] = (q[j] + delta[k]).clamp(lo[j], hi[j]);
        }
        let mut arm = SimArm::new(chain.clone(), &q, SimArmConfig::default())?;
        arm.set_grasp(effector_from_tool)?;
        if !tool_above_table(&scene.world, arm.q())? {
            continue;
        }
        let (_frame, truth) = scene.render(arm.q())?;
        if truth_points(&specs, &truth, size)?.is_some() && !truth.success {
            return Ok(Trial {
                scene,
                arm,
                specs,
                size,
                uvs,
                #[cfg(test)]
                q_goal,
            });
        }
    }
    Err(Error::NoStartPose {
        trial,
        attempts: ATTEMPTS,
    })
}

/// Whether every point of the tool's task parts is above the table top (world z = 0) with
/// the arm at `q`: a start below it would be a tool through the table, and the image (one
/// camera looking down at the target) has a zero of the task error down the camera ray
/// beyond the target, which such a start reaches (screwdriver: 0.63 m off, under the table).
fn tool_above_table(world: &World, q: &[f64]) -> Result<bool> {
    let world_from_tool = world.robot_tool_pose(q)?;
    let task = &world.task;
    let tool_points = task
        .points
        .iter()
        .filter(|p| p.body == Body::Tool)
        .flat_map(|p| p.points_m.iter().copied())
        .chain(
            task.edges
                .iter()
                .filter(|e| e.body == Body::Tool)
                .flat_map(|e| e.segments_m.iter().flat_map(|s| s.iter().copied())),
        );
    Ok(tool_points
        .map(|p| world_from_tool * Point3::from(p))
        .all(|p| p.z >= 0.0))
}

fn arm_limits(arm: &SimArm) -> Result<ArmLimits> {
    let c = arm.chain();
    let (lo, hi, v) = (c.lower_limits(), c.upper_limits(), c.velocity_limits());
    let position = lo
        .iter()
        .zip(&hi)
        .map(|(&l, &h)| (l.is_finite() && h.is_finite()).then_some([l, h]))
        .collect();
    Ok(ArmLimits::new(position, v)?)
}

/// Runs one trial.
///
/// The servoed constraints are the task's, or with `models` the ones its runs cover. When
/// they leave out a constraint that fixes the tool's orientation (PL or LL), success is the
/// position part of the 3D condition and the image bound of the servoed constraints.
pub fn run_trial(
    config: &ServoConfig,
    trial: usize,
    models: Option<&LearnedModels>,
    observe: &mut impl FnMut(&StepView<'_>) -> Result<()>,
) -> Result<TrialResult> {
    let all = geotask_sim::task::TaskScene::new(config.task, Default::default(), 0)?.constraints;
    let servoed: Vec<usize> = match models {
        Some(m) => m.covered(),
        None if !config.constraints.is_empty() => config.constraints.clone(),
        None => (0..all.len()).collect(),
    };
    let position_only = all
        .iter()
        .enumerate()
        .any(|(i, s)| !servoed.contains(&i) && s.kind() != geotask_geometry::ConstraintKind::PointToPoint);
    let Trial {
        mut scene,
        mut arm,
        specs,
        size,
        uvs,
        ..
    } = setup_trial(config, trial, &servoed)?;
    let max_position_error_m = scene.world.task.success.max_position_error_m;
    let limits = arm_limits(&arm)?;
    let mut controller = UvsController::new(uvs.clone(), limits)?;
    let mut provider = Provider::new(config.provider, models, &config.lstt, size.width())?;
    let mut rng =
        ChaCha8Rng::seed_from_u64(config.seed ^ (trial as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let (lo, hi) = (arm.chain().lower_limits(), arm.chain().upper_limits());
    let mut max_speed: f64 = 0.0;
    let mut clamped = false;
    let mut violated = false;
    let mut last_truth = None;
    let mut steps = 0;
    let mut success = false;
    let mut first_step = 0;
    let (mut with_points, mut correct, mut servo_steps) = (0usize, 0usize, 0usize);
    let tolerances = geotask_sim::truth::Tolerances::default();
    if provider.wants_probe(&config.lstt) {
        // The motion probe (crate::lstt): each controlled joint out and back, observed.
        let n = arm.q().len();
        let speed = config.lstt.probe_speed_rad_per_sec;
        let mut moves = Vec::new();
        for &j in &uvs.joints {
            for sign in [1.0, -1.0] {
                for _ in 0..config.lstt.probe_steps_per_joint {
                    let mut qd = vec![0.0; n];
                    qd[j] = sign * speed;
                    moves.push(qd);
                }
            }
        }
        moves.push(vec![0.0; n]);
        for qd in moves.iter().take(config.max_steps) {
            let (frame, _truth) =
                scene.render_step(arm.q(), u32::try_from(first_step).unwrap_or(u32::MAX))?;
            provider.probe(&frame, models)?;
            let report = arm.step(qd)?;
            clamped |= report.clamped();
            max_speed = qd.iter().fold(max_speed, |m, v| m.max(v.abs()));
            first_step += 1;
        }
    }
    for step in first_step..config.max_steps {
        // The step drives the run's events (the occlusion variation's occluder).
        let (frame, truth) = scene.render_step(arm.q(), u32::try_from(step).unwrap_or(u32::MAX))?;
        let provided =
            provider.points(&specs, &frame, &truth, size, config.faults, models, &mut rng)?;
        let (points, annotations) = (provided.points_px, provided.annotations);
        servo_steps += 1;
        if let Some(p) = &points {
            with_points += 1;
            correct += usize::from(points_correct(&specs, &servoed, &truth, p, &tolerances));
        }
        // Success is judged on the ground truth, not on what the provider believes.
        let truth_task = truth_points(&specs, &truth, size)?
            .map(|p| task_from_points(&specs, &p, size))
            .transpose()?;
        let truth_px = truth_task.as_ref().map(image_errors_px).transpose()?;
        let solved_3d = if position_only {
            truth.position_error_m <= max_position_error_m
        } else {
            truth.success
        };
        if solved_3d
            && truth_px
                .as_ref()
                .is_some_and(|e| e.iter().all(|&x| x < SUCCESS_PX_AT_580))
        {
            success = true;
            last_truth = Some((truth, truth_px));
            break;
        }
        let task = points
            .as_ref()
            .map(|p| task_from_points(&specs, p, size))
            .transpose()?;
        let error = task.as_ref().map(Task::error).transpose()?;
        let obs = Observation {
            q_rad: arm.q(),
            value: error.as_deref(),
        };
        let command = match config.provider {
            ProviderKind::CalibratedIbvs => {
                let jacobian = match &task {
                    Some(task) => {
                        true_jacobian(&scene.world, &arm, &specs, task, &uvs.joints, size)?
                    }
                    None => DMatrix::zeros(3, uvs.joints.len()),
                };
                controller.step_calibrated(obs, &jacobian)?
            }
            _ => controller.step(obs)?,
        };
        let report = arm.step(&command.q_dot_rad_per_sec)?;
        clamped |= report.clamped();
        max_speed = command
            .q_dot_rad_per_sec
            .iter()
            .fold(max_speed, |m, v| m.max(v.abs()));
        violated |= arm
            .q()
            .iter()
            .zip(lo.iter().zip(&hi))
            .any(|(q, (l, h))| q < l || q > h);
        let record = StepRecord {
            image_error_px: task
                .as_ref()
                .map(image_errors_px)
                .transpose()?
                .unwrap_or_default(),
            telemetry: command.telemetry,
            q_rad: arm.q().to_vec(),
        };
        observe(&StepView {
            trial,
            frame: &frame,
            truth: &truth,
            points_px: points.as_deref(),
            annotations: &annotations,
            record: &record,
        })?;
        steps = step + 1;
        last_truth = Some((truth, truth_px));
        if matches!(controller.mode(), Mode::Stopped(_)) {
            break;
        }
    }
    let (final_px, pos, ang) = match &last_truth {
        Some((t, px)) => (
            px.as_ref()
                .map_or(f64::INFINITY, |e| e.iter().copied().fold(0.0, f64::max)),
            t.position_error_m,
            t.angle_error_rad,
        ),
        None => (f64::INFINITY, f64::INFINITY, f64::INFINITY),
    };
    Ok(TrialResult {
        success,
        steps,
        final_image_error_px: final_px,
        final_position_error_m: pos,
        final_angle_error_rad: ang,
        max_joint_speed: max_speed,
        reestimations: controller.reestimations(),
        arm_clamped: clamped,
        limit_violated: violated,
        final_mode: controller.mode(),
        features_share: with_points as f64 / servo_steps.max(1) as f64,
        correct_share: correct as f64 / with_points.max(1) as f64,
    })
}

/// Whether every servoed constraint's points (pixels, [`truth_points`] order) are correct by
/// the simulator's rule; `servoed[k]` is spec `k`'s index among the task's constraints.
fn points_correct(
    specs: &[ConstraintSpec],
    servoed: &[usize],
    truth: &FrameTruth,
    points: &[[f64; 2]],
    tol: &geotask_sim::truth::Tolerances,
) -> bool {
    let mut k = 0;
    specs.iter().zip(servoed).all(|(spec, &index)| {
        let p = |i: usize| points.get(k + i).copied().unwrap_or([f64::NAN; 2]);
        let ok = match spec {
            ConstraintSpec::PointToPoint { .. } => tol.point_pair_correct(truth, index, p(0), p(1)),
            ConstraintSpec::PointToLine { tool, target } => {
                tol.keypoint_correct(truth, tool, p(0)[0], p(0)[1])
                    && tol.segment_correct(truth, target, p(1), p(2))
            }
            ConstraintSpec::LineToLine { .. } => {
                tol.line_pair_correct(truth, index, [p(0), p(1)], [p(2), p(3)])
            }
        };
        k += match spec {
            ConstraintSpec::PointToPoint { .. } => 2,
            ConstraintSpec::PointToLine { .. } => 3,
            ConstraintSpec::LineToLine { .. } => 4,
        };
        ok
    })
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The true `dE/dq` (columns = controlled joints) from the camera model, the true depths and the
/// arm's kinematics: the calibrated IBVS reference.
fn true_jacobian(
    world: &World,
    arm: &SimArm,
    specs: &[ConstraintSpec],
    task: &Task,
    joints: &[usize],
    size: ImageSize,
) -> Result<DMatrix<f64>> {
    let rig = world.robot().ok_or(Error::InvalidParam {
        field: "robot",
        reason: "not attached".into(),
    })?;
    let q = arm.q();
    let base_from_effector = arm.chain().base_from_effector(q)?;
    let j6 = arm.chain().jacobian(q)?;
    let world_from_tool = world.robot_tool_pose(q)?;
    let camera = world.camera;
    let k = camera.intrinsics;
    let camera_from_world = camera.world_from_camera.inverse();
    let r_cam_base = (camera_from_world.rotation * rig.world_from_base.rotation)
        .to_rotation_matrix()
        .into_inner();
    // Points of the task's parts in order: (body, point in the body frame).
    let mut parts: Vec<(Body, Point3<f64>)> = Vec::new();
    let scene = &world.task;
    let point_of = |name: &str| {
        scene
            .point_part(name)
            .and_then(|p| p.points_m.first().map(|m| (p.body, Point3::from(*m))))
    };
    let segment_of = |name: &str| {
        scene.edge_part(name).and_then(|e| {
            e.segments_m
                .first()
                .map(|s| (e.body, [Point3::from(s[0]), Point3::from(s[1])]))
        })
    };
    let missing = |name: &str| Error::MissingPart { part: name.into() };
    for spec in specs {
        match spec {
            ConstraintSpec::PointToPoint { tool, target } => {
                parts.push(point_of(tool).ok_or_else(|| missing(tool))?);
                parts.push(point_of(target).ok_or_else(|| missing(target))?);
            }
            ConstraintSpec::PointToLine { tool, target } => {
                parts.push(point_of(tool).ok_or_else(|| missing(tool))?);
                let (b, s) = segment_of(target).ok_or_else(|| missing(target))?;
                parts.extend([(b, s[0]), (b, s[1])]);
            }
            ConstraintSpec::LineToLine { tool, target } => {
                for name in [tool, target] {
                    let (b, s) = segment_of(name).ok_or_else(|| missing(name))?;
                    parts.extend([(b, s[0]), (b, s[1])]);
                }
            }
        }
    }
    let effector_origin = base_from_effector.translation.vector;
    let mut point_jacobians = Vec::with_capacity(parts.len());
    for (body, p_body) in parts {
        if body == Body::Target {
            point_jacobians.push(DMatrix::zeros(2, joints.len()));
            continue;
        }
        let p_world = world_from_tool * p_body;
        let p_base = rig.world_from_base.inverse() * p_world;
        let r = p_base.coords - effector_origin;
        let p_cam = camera_from_world * p_world;
        let m = geotask_uvs::ibvs::moving_point_jacobian(
            p_cam.x / p_cam.z,
            p_cam.y / p_cam.z,
            p_cam.z,
        )?;
        // d(eq. 7.1 coords)/d(normalised camera coords): 2 f / size.
        let scale = nalgebra::Matrix2::new(
            2.0 * k.fx / f64::from(size.width()),
            0.0,
            0.0,
            2.0 * k.fy / f64::from(size.height()),
        );
        let mut jp = DMatrix::zeros(2, joints.len());
        for (c, &j) in joints.iter().enumerate() {
            let v = Vector3::new(j6[(0, j)], j6[(1, j)], j6[(2, j)]);
            let w = Vector3::new(j6[(3, j)], j6[(4, j)], j6[(5, j)]);
            let v_point_base = v - skew(&r) * w;
            let img = scale * (m * (r_cam_base * v_point_base));
            jp[(0, c)] = img[0];
            jp[(1, c)] = img[1];
        }
        point_jacobians.push(jp);
    }
    Ok(geotask_uvs::ibvs::task_jacobian(task, &point_jacobians)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn task_constraints(task: TaskName) -> usize {
        geotask_sim::task::TaskScene::new(task, Default::default(), 0)
            .unwrap()
            .constraints
            .len()
    }

    fn small(task: TaskName, provider: ProviderKind) -> ServoConfig {
        let mut c = ServoConfig::new(task, provider);
        c.trials = 1;
        c.image_width_px = 160;
        c.max_steps = 200;
        c
    }

    #[test]
    fn oracle_servo_converges_on_an_easy_hammering_trial() {
        let mut steps = 0;
        let report = run(
            &small(TaskName::Hammering, ProviderKind::Oracle),
            |v| {
                steps += 1;
                // Safety on every step: within the speed limit, finite.
                assert!(
                    v.record
                        .telemetry
                        .applied_rad_per_sec
                        .iter()
                        .all(|x| x.is_finite() && x.abs() <= 0.8727 + 1e-9)
                );
                Ok(())
            },
            |_| {},
        )
        .unwrap();
        let t = &report.trials[0];
        assert!(t.success, "{t:?}");
        assert!(!t.limit_violated);
        assert_eq!(t.steps, steps);
        assert!(t.final_image_error_px < SUCCESS_PX_AT_580);
    }

    #[test]
    fn calibrated_reference_converges_without_exploring() {
        let report = run(
            &small(TaskName::Sorting, ProviderKind::CalibratedIbvs),
            |v| {
                assert!(
                    !v.record
                        .telemetry
                        .events
                        .iter()
                        .any(|e| matches!(e, geotask_uvs::Event::Explore { .. }))
                );
                Ok(())
            },
            |_| {},
        )
        .unwrap();
        assert!(report.trials[0].success, "{:?}", report.trials[0]);
    }

    /// The measurement behind [`OUT_OF_PLANE_JOINTS`] (docs/UVS.md, "Which joints"): per task
    /// and joint triple, the smallest singular value of the true image Jacobian at the goal and
    /// the 3D error at the zero of the task error that Newton's method on the true Jacobian
    /// reaches from the goal. `cargo test -p geotask-system --lib -- --ignored --nocapture
    /// zero_of_the_task_error`
    #[test]
    #[ignore = "a measurement (about 10 s), not a check"]
    fn zero_of_the_task_error_per_joint_choice() {
        let tasks = [
            TaskName::Insertion,
            TaskName::Screwdriver,
            TaskName::PlugIn6Dof,
            TaskName::Hammering,
        ];
        for task in tasks {
            let mut c = ServoConfig::new(task, ProviderKind::Oracle);
            c.seed = 4711;
            let all: Vec<usize> = (0..task_constraints(task)).collect();
            let mut t = setup_trial(&c, 0, &all).unwrap();
            let chain = t.arm.chain().clone();
            let (_f, goal) = t.scene.render(&t.q_goal).unwrap();
            let p = truth_points(&t.specs, &goal, t.size).unwrap().unwrap();
            let residual =
                image_errors_px(&task_from_points(&t.specs, &p, t.size).unwrap()).unwrap();
            println!("{task}: error at the 3D goal {residual:.1?} px@580");
            for joints in [
                [1, 3, 5],
                [0, 1, 2],
                [0, 1, 4],
                [0, 4, 5],
                [2, 4, 5],
                [2, 3, 4],
            ] {
                let mut q = t.q_goal.clone();
                let mut s_min = f64::NAN;
                for it in 0..30 {
                    let (_f, truth) = t.scene.render(&q).unwrap();
                    let p = truth_points(&t.specs, &truth, t.size).unwrap().unwrap();
                    let task = task_from_points(&t.specs, &p, t.size).unwrap();
                    let e = nalgebra::DVector::from_vec(task.error().unwrap());
                    let arm = SimArm::new(chain.clone(), &q, SimArmConfig::default()).unwrap();
                    let j = true_jacobian(&t.scene.world, &arm, &t.specs, &task, &joints, t.size)
                        .unwrap();
                    if it == 0 {
                        s_min = j.clone().svd(false, false).singular_values.min();
                    }
                    let dq = geotask_uvs::linalg::damped_pinv(&j, 0.0).unwrap() * e;
                    for (k, &jj) in joints.iter().enumerate() {
                        q[jj] -= dq[k].clamp(-0.2, 0.2);
                    }
                }
                let (_f, end) = t.scene.render(&q).unwrap();
                println!(
                    "  joints {:?}: s_min {s_min:.3}, zero {:.1} cm / {:.2} rad from the goal",
                    joints.map(|j| j + 1),
                    100.0 * end.position_error_m,
                    end.angle_error_rad
                );
            }
        }
    }

    #[test]
    fn insertion_servos_to_its_3d_goal_on_the_out_of_plane_joints() {
        let c = small(TaskName::Insertion, ProviderKind::Oracle);
        assert_eq!(c.uvs_for(3).joints, OUT_OF_PLANE_JOINTS);
        assert_eq!(
            small(TaskName::Hammering, ProviderKind::Oracle)
                .uvs_for(3)
                .joints,
            [1, 3, 5]
        );
        let report = run(&c, |_| Ok(()), |_| {}).unwrap();
        assert!(report.trials[0].success, "{:?}", report.trials[0]);
    }

    #[test]
    fn a_random_pose_start_moves_only_controlled_joints_with_the_tool_above_the_table() {
        let mut c = small(TaskName::Screwdriver, ProviderKind::Oracle);
        c.start = StartProtocol::RandomPose;
        let t = setup_trial(&c, 0, &[0, 1]).unwrap();
        let q = t.arm.q();
        for (j, (a, b)) in q.iter().zip(&t.q_goal).enumerate() {
            if !t.uvs.joints.contains(&j) {
                assert_eq!(a, b, "joint {j} is not controlled");
            }
        }
        assert!(q.iter().zip(&t.q_goal).any(|(a, b)| (a - b).abs() > 1e-3));
        assert!(tool_above_table(&t.scene.world, q).unwrap());
        // Configs written before the protocol existed read as the default.
        let mut v = serde_json::to_value(&c).unwrap();
        v.as_object_mut().unwrap().remove("start");
        let back: ServoConfig = serde_json::from_value(v).unwrap();
        assert_eq!(back.start, StartProtocol::RowSpace);
    }

    #[test]
    fn folding_is_refused_as_a_task_without_a_robot() {
        let c = small(TaskName::Folding, ProviderKind::Oracle);
        let e = run(&c, |_| Ok(()), |_| {}).unwrap_err();
        assert!(
            matches!(
                e,
                Error::NoRobot {
                    task: TaskName::Folding
                }
            ),
            "{e}"
        );
        assert_eq!(e.to_string(), "task folding has no robot (human-only task)");
    }

    #[test]
    fn bad_settings_are_refused() {
        let mut c = small(TaskName::Sorting, ProviderKind::Oracle);
        c.trials = 0;
        assert!(matches!(
            c.validate(),
            Err(Error::InvalidParam {
                field: "trials",
                ..
            })
        ));
        let mut c = small(TaskName::Sorting, ProviderKind::Oracle);
        c.image_width_px = 30;
        assert!(c.validate().is_err());
        let mut c = small(TaskName::Sorting, ProviderKind::Oracle);
        c.uvs.joints = vec![9];
        assert!(c.validate().is_err());
    }
}
