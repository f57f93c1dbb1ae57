//! Demonstration and robot videos: the kinds `human` (a hand moves the tool from a random
//! start to the goal, an imperfect expert with tremor, hesitations and small reversals),
//! `human-random` (the same hand moves the tool about at random without doing the task:
//! [`human_random`]),
//! `robot-random` (the Gen3 holds the tool with a random grasp offset and moves at random),
//! `kinesthetic` (the Gen3 driven to the goal along IK waypoints, with joint states), and the
//! closed-loop API ([`RobotScene`]): render the scene for a given arm configuration.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, invalid};
use crate::raster::RgbFrame;
use crate::task::{Motion, TaskName, TaskScene};
use crate::truth::FrameTruth;
use crate::world::{FrameState, Holder, Variation, World, WorldConfig};

pub mod human_random;

/// Who performs the task in a video.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum VideoKind {
    /// A person's hand (demonstrations).
    #[cfg_attr(feature = "clap", value(name = "human"))]
    Human,
    /// A person's hand moving the tool at random without doing the task (the thesis's
    /// evaluation videos of Table 5.1, 5.5.1).
    #[cfg_attr(feature = "clap", value(name = "human-random"))]
    HumanRandom,
    /// The Gen3 moving at random with the tool (evaluation videos, 5.5 / 6.5).
    #[cfg_attr(feature = "clap", value(name = "robot-random"))]
    RobotRandom,
    /// The Gen3 moved to the goal along IK trajectories (behaviour cloning, replay).
    #[cfg_attr(feature = "clap", value(name = "kinesthetic"))]
    Kinesthetic,
}

impl VideoKind {
    /// All kinds.
    pub const ALL: [VideoKind; 4] = [
        Self::Human,
        Self::HumanRandom,
        Self::RobotRandom,
        Self::Kinesthetic,
    ];

    /// The command-line name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Human => "human",
            Self::HumanRandom => "human-random",
            Self::RobotRandom => "robot-random",
            Self::Kinesthetic => "kinesthetic",
        }
    }
}

/// A video to generate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VideoSpec {
    /// The world (task, object, variation, clutter, seed).
    pub world: WorldConfig,
    /// Who performs.
    pub kind: VideoKind,
    /// Number of frames (default 400: about 13 s at 30 fps, as in the thesis).
    pub frames: u32,
    /// Frame rate (default 30).
    pub fps: f64,
}

impl VideoSpec {
    /// Defaults: 400 frames at 30 fps.
    pub fn new(world: WorldConfig, kind: VideoKind) -> Self {
        Self {
            world,
            kind,
            frames: 400,
            fps: 30.0,
        }
    }

    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        self.world.validate()?;
        if !(2..=100_000).contains(&self.frames) {
            return Err(invalid(
                "frames",
                format!("{} not in 2..=100000", self.frames),
            ));
        }
        if !(self.fps.is_finite() && self.fps > 0.0 && self.fps <= 1000.0) {
            return Err(invalid("fps", "must be in (0, 1000]"));
        }
        Ok(())
    }
}

/// A video: its world and every frame's state, rendered on demand.
#[derive(Debug)]
pub struct Video {
    /// The spec it was made from.
    pub spec: VideoSpec,
    /// The world.
    pub world: World,
    states: Vec<FrameState>,
    /// The task progress of each frame in `[-0.1, 1]`: the share of the planned path to the
    /// goal (human and kinesthetic videos); 0 for robot-random and human-random, which do not
    /// perform the task (how far the tool is from its goal is in each frame's ground truth).
    pub progress: Vec<f64>,
}

/// Bell-shaped progress with hesitations (dips in speed) and reversals (negative lobes),
/// normalised to run from 0 to 1 over `n` samples.
fn progress_profile(n: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let hes: Vec<(f64, f64)> = (0..rng.random_range(2..4))
        .map(|_| (rng.random_range(0.15..0.85), rng.random_range(0.02..0.05)))
        .collect();
    let rev: Vec<(f64, f64)> = (0..rng.random_range(1..3))
        .map(|_| (rng.random_range(0.2..0.8), rng.random_range(0.015..0.03)))
        .collect();
    let mut s = Vec::with_capacity(n);
    let mut acc = 0.0;
    for i in 0..n {
        let t = (i as f64 + 0.5) / n as f64;
        let bell = (std::f64::consts::PI * t).sin().powi(2);
        let mut v = bell;
        for &(c, w) in &hes {
            v *= 1.0 - 0.92 * (-((t - c) / w).powi(2)).exp();
        }
        for &(c, w) in &rev {
            v -= 2.2 * bell * (-((t - c) / w).powi(2)).exp();
        }
        acc += v;
        s.push(acc);
    }
    let end = s.last().copied().unwrap_or(1.0);
    let end = if end.abs() < 1e-9 { 1.0 } else { end };
    s.iter_mut().for_each(|x| *x /= end);
    s
}

/// Smooth tremor: a sum of three sinusoids per axis with random phases.
struct Tremor {
    phases: [[f64; 3]; 6],
}

impl Tremor {
    fn new(rng: &mut ChaCha8Rng) -> Self {
        let mut phases = [[0.0; 3]; 6];
        for p in phases.iter_mut().flatten() {
            *p = rng.random_range(0.0..std::f64::consts::TAU);
        }
        Self { phases }
    }

    fn at(&self, axis: usize, t: f64) -> f64 {
        let f = [0.35, 0.9, 2.1];
        let a = [0.55, 0.3, 0.15];
        (0..3)
            .map(|k| a[k] * (std::f64::consts::TAU * f[k] * t + self.phases[axis][k]).sin())
            .sum()
    }
}

/// A unit axis drawn from three uniform coordinates in `[-1, 1)` (`z` for a near-zero draw).
fn random_axis(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    let axis = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    );
    if axis.norm() < 1e-3 {
        Vector3::z()
    } else {
        axis.normalize()
    }
}

fn cubic_bezier(p: [Vector3<f64>; 4], s: f64) -> Vector3<f64> {
    let u = 1.0 - s;
    p[0] * (u * u * u) + p[1] * (3.0 * u * u * s) + p[2] * (3.0 * u * s * s) + p[3] * (s * s * s)
}

impl Video {
    /// Plans a video (trajectory, variation events); frames are rendered by [`Video::frame`].
    pub fn new(spec: VideoSpec) -> Result<Self> {
        spec.validate()?;
        let mut world = World::new(spec.world.clone())?;
        let mut rng = ChaCha8Rng::seed_from_u64(
            spec.world
                .seed
                .wrapping_mul(0x2545_F491)
                .wrapping_add(0x5649_4445),
        );
        let n = spec.frames as usize;
        let dt = 1.0 / spec.fps;
        let variation = spec.world.variation;
        let (poses, holders, progress) = match spec.kind {
            VideoKind::Human => {
                let (poses, progress) = human_path(&world, n, dt, variation, &mut rng);
                (poses, vec![Holder::Hand; n], progress)
            }
            VideoKind::HumanRandom => {
                let poses = human_random::human_random_path(&world, n, dt, variation, &mut rng);
                (poses, vec![Holder::Hand; n], vec![0.0; n])
            }
            VideoKind::RobotRandom | VideoKind::Kinesthetic => {
                if matches!(world.task.motion, Motion::Hinge { .. }) {
                    return Err(Error::Unsupported {
                        what: format!("{} videos of {}", spec.kind.as_str(), world.task.name),
                    });
                }
                // A grasp offset the arm cannot carry through the path is re-drawn from the
                // same stream (at most `GRASP_DRAWS` draws): a video whose first draw works is
                // the same bytes as before the re-draw existed (docs/SIM.md "The robot").
                let mut draw = 0;
                let qs = loop {
                    draw += 1;
                    let offset = Isometry3::from_parts(
                        Translation3::new(
                            rng.random_range(-0.01..0.01),
                            rng.random_range(-0.01..0.01),
                            rng.random_range(-0.01..0.01),
                        ),
                        UnitQuaternion::from_scaled_axis(Vector3::new(
                            rng.random_range(-0.08..0.08),
                            rng.random_range(-0.08..0.08),
                            rng.random_range(-0.15..0.15),
                        )),
                    );
                    world.attach_robot(offset)?;
                    let path = if spec.kind == VideoKind::Kinesthetic {
                        kinesthetic_path(&world, n, &mut rng)
                    } else {
                        random_robot_path(&world, n, dt, &mut rng)
                    };
                    match path {
                        Err(Error::Unreachable { .. }) if draw < GRASP_DRAWS => continue,
                        other => break other?,
                    }
                };
                let mut poses = Vec::with_capacity(n);
                for q in &qs {
                    poses.push(world.robot_tool_pose(q)?);
                }
                let progress = if spec.kind == VideoKind::Kinesthetic {
                    (0..n)
                        .map(|i| (i as f64 / (n as f64 * 0.85)).min(1.0))
                        .collect()
                } else {
                    vec![0.0; n]
                };
                (poses, qs.into_iter().map(Holder::Robot).collect(), progress)
            }
        };
        let states = poses
            .into_iter()
            .zip(holders)
            .enumerate()
            .map(|(i, (pose, holder))| {
                let phase = i as f64 / n as f64;
                let world_from_occluder = (OCCLUSION_PHASES.contains(&phase))
                    .then(|| {
                        world.occluder_pose(
                            (phase - OCCLUSION_PHASES.start)
                                / (OCCLUSION_PHASES.end - OCCLUSION_PHASES.start),
                        )
                    })
                    .flatten();
                FrameState {
                    frame_index: i as u32,
                    time_secs: i as f64 * dt,
                    world_from_tool: pose,
                    holder,
                    world_from_occluder,
                    spotlight_on: variation == Some(Variation::Illumination) && phase >= 0.4,
                }
            })
            .collect();
        Ok(Self {
            spec,
            world,
            states,
            progress,
        })
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// Whether the video has no frames (never, once built).
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// The planned state of frame `index`.
    pub fn state(&self, index: usize) -> Option<&FrameState> {
        self.states.get(index)
    }

    /// Renders frame `index` with its ground truth.
    pub fn frame(&mut self, index: usize) -> Result<(RgbFrame, FrameTruth)> {
        let state = self
            .states
            .get(index)
            .cloned()
            .ok_or_else(|| invalid("frame", format!("{index} >= {}", self.states.len())))?;
        self.world.render(&state)
    }

    /// The video's metadata (JSON object written to the dataset's metadata topic).
    pub fn metadata(&self) -> serde_json::Value {
        serde_json::json!({
            "producer": "geotask-sim",
            "truth_schema_version": crate::truth::TRUTH_SCHEMA_VERSION,
            "task": self.spec.world.task.as_str(),
            "object": format!("{:?}", self.spec.world.variant),
            "kind": self.spec.kind.as_str(),
            "variation": self.spec.world.variation.map(|v| v.as_str()),
            "clutter": self.spec.world.clutter,
            "seed": self.spec.world.seed,
            "frames": self.spec.frames,
            "fps": self.spec.fps,
            "intrinsics": self.spec.world.intrinsics,
            "constraints": self.world.task.constraints,
            "points": self.world.task.points,
            "edges": self.world.task.edges,
            "success": self.world.task.success,
            "tolerances": crate::truth::Tolerances::for_width(self.spec.world.intrinsics.width).ok(),
            "robot": self.world.robot().map(|r| serde_json::json!({
                "world_from_base": crate::truth::PoseTruth::from(&r.world_from_base),
                "effector_from_tool": crate::truth::PoseTruth::from(&r.effector_from_tool),
            })),
        })
    }
}

/// The hand's path: random start, optional out-of-view detour, approach, goal; tremor that
/// shrinks near the goal; progress with hesitations and reversals. Returns poses and progress.
fn human_path(
    world: &World,
    n: usize,
    dt: f64,
    variation: Option<Variation>,
    rng: &mut ChaCha8Rng,
) -> (Vec<Isometry3<f64>>, Vec<f64>) {
    let task = &world.task;
    let target = world.world_from_target;
    let moving = ((n as f64) * 0.85).round().max(2.0) as usize;
    let prof = progress_profile(moving, rng);
    let tremor = Tremor::new(rng);
    let (pos_amp, rot_amp) = (0.004, 0.025);
    let mut progress: Vec<f64> = prof.clone();
    progress.resize(n, 1.0);
    let poses = match task.motion {
        Motion::Hinge { goal_rad } => {
            let start = rng.random_range(0.0..0.25);
            progress
                .iter()
                .enumerate()
                .map(|(i, &s)| {
                    let t = i as f64 * dt;
                    let fade = 1.0 - 0.85 * s.clamp(0.0, 1.0);
                    let angle = start + (goal_rad - start) * s + 0.05 * fade * tremor.at(0, t);
                    let lift =
                        0.004 + 0.02 * (std::f64::consts::PI * s.clamp(0.0, 1.0)).sin() * fade;
                    TaskScene::hinge_pose(&target, angle, lift)
                })
                .collect()
        }
        Motion::Free { approach_m } => {
            let goal = task.goal_pose(&target);
            let g = goal.translation.vector;
            let start_t = g + Vector3::new(
                rng.random_range(-0.15..0.15),
                rng.random_range(-0.04..0.10),
                rng.random_range(0.10..0.18),
            );
            let axis = random_axis(rng);
            let start_r =
                UnitQuaternion::from_scaled_axis(axis * rng.random_range(0.3..0.7)) * goal.rotation;
            let pre = g + Vector3::new(0.0, 0.0, approach_m);
            // The curve ends at the approach waypoint, arriving from above, where the
            // vertical approach takes over (it used to end at the goal, so the tool reached
            // the goal at 85% progress and jumped back up to the waypoint in one frame).
            let mut ctrl = [
                start_t,
                start_t + (pre - start_t) * 0.5 + Vector3::new(0.0, 0.0, 0.04),
                pre + Vector3::new(0.0, 0.0, 0.03),
                pre,
            ];
            if variation == Some(Variation::OutOfView) {
                // Swing far to the side (outside the frustum) mid-way.
                let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                ctrl[1] = Vector3::new(side * 0.9, start_t.y + 0.1, start_t.z + 0.1);
                ctrl[2] = Vector3::new(side * 0.6, pre.y, pre.z + 0.1);
            }
            progress
                .iter()
                .enumerate()
                .map(|(i, &s)| {
                    let t = i as f64 * dt;
                    let sc = s.clamp(-0.1, 1.0);
                    let fade = 1.0 - 0.9 * sc.clamp(0.0, 1.0);
                    // Past the approach waypoint the last 15% of progress is the vertical approach.
                    let p = if sc < 0.85 {
                        cubic_bezier(ctrl, (sc / 0.85).max(0.0))
                    } else {
                        pre + (g - pre) * ((sc - 0.85) / 0.15)
                    };
                    let p = if sc < 0.0 {
                        ctrl[0] + (ctrl[0] - ctrl[1]).normalize() * (-sc) * 0.1
                    } else {
                        p
                    };
                    let r = start_r.slerp(&goal.rotation, (sc / 0.8).clamp(0.0, 1.0));
                    let jitter = Vector3::new(tremor.at(0, t), tremor.at(1, t), tremor.at(2, t))
                        * (pos_amp * fade);
                    let wobble = UnitQuaternion::from_scaled_axis(
                        Vector3::new(tremor.at(3, t), tremor.at(4, t), tremor.at(5, t))
                            * (rot_amp * fade),
                    );
                    Isometry3::from_parts(Translation3::from(p + jitter), wobble * r)
                })
                .collect()
        }
    };
    (poses, progress)
}

/// The part of a video (as a fraction of its frames) during which the occlusion variation's
/// occluder crosses between the camera and the target.
pub const OCCLUSION_PHASES: std::ops::Range<f64> = 0.35..0.7;

/// The steps of a closed-loop run ([`RobotScene::render_step`]) during which the occlusion
/// variation's occluder crosses (1/3 s to 1.5 s at 30 fps: early, while the arm still moves;
/// the oracle servo succeeds after a median of about 55 steps).
pub const OCCLUSION_RUN_STEPS: std::ops::Range<u32> = 10..45;

/// Grasp offsets drawn for a robot video before its IK failure is reported.
pub const GRASP_DRAWS: usize = 8;

/// The nominal Gen3 configuration the IK starts from (arm bent over the table).
pub const GEN3_HOME_RAD: [f64; 7] = [0.0, 0.35, 0.0, 2.0, 0.0, 0.8, 0.0];

fn solve_ik(
    world: &World,
    world_from_tool: &Isometry3<f64>,
    initial: &[f64],
    seed: u64,
) -> Result<Vec<f64>> {
    let rig = world.robot().ok_or_else(|| Error::Unsupported {
        what: "IK without a robot".into(),
    })?;
    let base_from_effector =
        rig.world_from_base.inverse() * world_from_tool * rig.effector_from_tool.inverse();
    let cfg = geotask_kinova::IkConfig {
        seed,
        ..Default::default()
    };
    let sol = rig
        .arm
        .chain
        .inverse(
            &geotask_kinova::IkTarget::Pose(base_from_effector),
            Some(initial),
            &cfg,
        )
        .map_err(|e| Error::Unsupported {
            what: format!("IK: {e}"),
        })?;
    if !(sol.position_error_m < 2e-3 && sol.rotation_error_rad < 2e-2) {
        return Err(Error::Unreachable {
            position_error_mm: sol.position_error_m * 1e3,
            rotation_error_rad: sol.rotation_error_rad,
        });
    }
    Ok(sol.q)
}

/// Kinesthetic: IK at a random start, the approach waypoint and the goal; minimum-jerk
/// joint interpolation between them; hold at the goal for the last 15%.
fn kinesthetic_path(world: &World, n: usize, rng: &mut ChaCha8Rng) -> Result<Vec<Vec<f64>>> {
    let goal = world.task.goal_pose(&world.world_from_target);
    let approach = match world.task.motion {
        Motion::Free { approach_m } => approach_m,
        Motion::Hinge { .. } => 0.05,
    };
    let pre = Isometry3::from_parts(
        Translation3::from(goal.translation.vector + Vector3::new(0.0, 0.0, approach)),
        goal.rotation,
    );
    let start = Isometry3::from_parts(
        Translation3::from(
            goal.translation.vector
                + Vector3::new(
                    rng.random_range(-0.12..0.12),
                    rng.random_range(-0.05..0.05),
                    rng.random_range(0.12..0.2),
                ),
        ),
        UnitQuaternion::from_scaled_axis(Vector3::new(
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.4..0.4),
        )) * goal.rotation,
    );
    let seed = rng.random();
    let q_goal = solve_ik(world, &goal, &GEN3_HOME_RAD, seed)?;
    let q_pre = solve_ik(world, &pre, &q_goal, seed)?;
    let q_start = solve_ik(world, &start, &q_pre, seed)?;
    let moving = (n as f64 * 0.85) as usize;
    let split = moving * 3 / 4;
    let mj = |s: f64| s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
    Ok((0..n)
        .map(|i| {
            let (a, b, s) = if i < split {
                (&q_start, &q_pre, i as f64 / split.max(1) as f64)
            } else if i < moving {
                (
                    &q_pre,
                    &q_goal,
                    (i - split) as f64 / (moving - split).max(1) as f64,
                )
            } else {
                (&q_goal, &q_goal, 1.0)
            };
            a.iter().zip(b).map(|(x, y)| x + (y - x) * mj(s)).collect()
        })
        .collect())
}

/// Robot-random: around an IK configuration above the target, each joint follows a sum of
/// sinusoids with random phases (amplitude 0.25 rad), clamped to the joint limits.
fn random_robot_path(
    world: &World,
    n: usize,
    dt: f64,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Vec<f64>>> {
    let goal = world.task.goal_pose(&world.world_from_target);
    let centre = Isometry3::from_parts(
        Translation3::from(goal.translation.vector + Vector3::new(0.0, 0.0, 0.1)),
        goal.rotation,
    );
    let q0 = solve_ik(world, &centre, &GEN3_HOME_RAD, rng.random())?;
    let rig = world.robot().ok_or_else(|| Error::Unsupported {
        what: "robot".into(),
    })?;
    let joints = rig.arm.chain.joints().to_vec();
    let waves: Vec<[(f64, f64, f64); 2]> = (0..q0.len())
        .map(|_| {
            [
                (
                    rng.random_range(0.05..0.2),
                    rng.random_range(0.0..std::f64::consts::TAU),
                    rng.random_range(0.1..0.25),
                ),
                (
                    rng.random_range(0.2..0.5),
                    rng.random_range(0.0..std::f64::consts::TAU),
                    rng.random_range(0.02..0.08),
                ),
            ]
        })
        .collect();
    Ok((0..n)
        .map(|i| {
            let t = i as f64 * dt;
            q0.iter()
                .enumerate()
                .map(|(j, &q)| {
                    let d: f64 = waves[j]
                        .iter()
                        .map(|&(f, p, a)| a * ((std::f64::consts::TAU * f * t + p).sin() - p.sin()))
                        .sum();
                    joints.get(j).map_or(q + d, |jt| jt.clamp(q + d))
                })
                .collect()
        })
        .collect())
}

/// The closed-loop API: the task scene with the Gen3 holding the tool; render any arm
/// configuration and get the frame and its ground truth.
#[derive(Debug)]
pub struct RobotScene {
    /// The world with the robot attached.
    pub world: World,
    frame_index: u32,
}

impl RobotScene {
    /// A robot scene with the given grasp offset (effector-side displacement of the tool).
    pub fn new(config: WorldConfig, grasp_offset: Isometry3<f64>) -> Result<Self> {
        let mut world = World::new(config)?;
        world.attach_robot(grasp_offset)?;
        Ok(Self {
            world,
            frame_index: 0,
        })
    }

    /// A joint configuration holding the tool at `world_from_tool` (IK from [`GEN3_HOME_RAD`]).
    pub fn configuration_for(
        &self,
        world_from_tool: &Isometry3<f64>,
        seed: u64,
    ) -> Result<Vec<f64>> {
        solve_ik(&self.world, world_from_tool, &GEN3_HOME_RAD, seed)
    }

    /// Renders the scene with the arm at `q` (radians) outside a run (setting up a trial):
    /// the illumination variation's spotlight is on, the occlusion variation's occluder is
    /// absent. Frames are numbered in call order at 30 fps.
    pub fn render(&mut self, q: &[f64]) -> Result<(RgbFrame, FrameTruth)> {
        self.render_with(q, None)
    }

    /// Renders step `step` (0-based) of a closed-loop run with the arm at `q`: as
    /// [`RobotScene::render`], and the occlusion variation's occluder crosses between the
    /// camera and the target during [`OCCLUSION_RUN_STEPS`] (left to right, linearly).
    pub fn render_step(&mut self, q: &[f64], step: u32) -> Result<(RgbFrame, FrameTruth)> {
        let r = &OCCLUSION_RUN_STEPS;
        let occluder = r
            .contains(&step)
            .then(|| {
                self.world
                    .occluder_pose(f64::from(step - r.start) / f64::from(r.end - r.start - 1))
            })
            .flatten();
        self.render_with(q, occluder)
    }

    fn render_with(
        &mut self,
        q: &[f64],
        world_from_occluder: Option<Isometry3<f64>>,
    ) -> Result<(RgbFrame, FrameTruth)> {
        let pose = self.world.robot_tool_pose(q)?;
        let state = FrameState {
            frame_index: self.frame_index,
            time_secs: f64::from(self.frame_index) / 30.0,
            world_from_tool: pose,
            holder: Holder::Robot(q.to_vec()),
            world_from_occluder,
            spotlight_on: self.world.config.variation == Some(Variation::Illumination),
        };
        self.frame_index = self.frame_index.wrapping_add(1);
        self.world.render(&state)
    }
}

/// A point `dist_m` above the goal (used to describe start poses in docs and tests).
pub fn above(world: &World, dist_m: f64) -> Point3<f64> {
    let g = world
        .task
        .goal_pose(&world.world_from_target)
        .translation
        .vector;
    Point3::from(g + Vector3::new(0.0, 0.0, dist_m))
}

/// Renders a single still of a task: the tool at `phase` of a human path (0 = start, 1 = goal).
pub fn still(config: WorldConfig, phase: f64) -> Result<(RgbFrame, FrameTruth)> {
    let frames = 60;
    let mut video = Video::new(VideoSpec {
        frames,
        ..VideoSpec::new(config, VideoKind::Human)
    })?;
    let i = ((phase.clamp(0.0, 1.0) * f64::from(frames - 1)).round()) as usize;
    video.frame(i)
}

#[allow(dead_code)]
fn _task_names_are_static(_: TaskName) {}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;

    fn small(task: TaskName) -> WorldConfig {
        let mut c = WorldConfig::new(task);
        c.intrinsics = Intrinsics::new(160, 120, 131.25, 131.25, 79.5, 59.5).unwrap();
        c
    }

    #[test]
    fn every_hammer_has_robot_videos_on_every_seed() {
        use crate::task::ObjectVariant;
        for variant in [
            ObjectVariant::A,
            ObjectVariant::B,
            ObjectVariant::C,
            ObjectVariant::D,
        ] {
            for seed in 0..24 {
                for kind in [VideoKind::RobotRandom, VideoKind::Kinesthetic] {
                    let mut world = small(TaskName::Hammering);
                    world.variant = variant;
                    world.seed = seed;
                    let v = Video::new(VideoSpec {
                        frames: 30,
                        ..VideoSpec::new(world, kind)
                    });
                    let v = v.unwrap_or_else(|e| panic!("{variant:?} seed {seed} {kind:?}: {e}"));
                    if kind == VideoKind::Kinesthetic {
                        let s = v.state(v.len() - 1).unwrap();
                        let (err, _) = v
                            .world
                            .task
                            .task_error(&s.world_from_tool, &v.world.world_from_target);
                        assert!(
                            err < 0.01,
                            "{variant:?} seed {seed}: ends {err} from the goal"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn human_path_progresses_but_not_monotonically() {
        for task in [TaskName::Hammering, TaskName::Sorting, TaskName::Folding] {
            let v = Video::new(VideoSpec {
                frames: 200,
                ..VideoSpec::new(small(task), VideoKind::Human)
            })
            .unwrap();
            let errs: Vec<f64> = (0..v.len())
                .map(|i| {
                    let s = v.state(i).unwrap();
                    v.world
                        .task
                        .task_error(&s.world_from_tool, &v.world.world_from_target)
                        .0
                })
                .collect();
            assert!(errs[0] > 0.08, "{task}: start error {}", errs[0]);
            assert!(
                errs[errs.len() - 1] < 0.01,
                "{task}: end error {}",
                errs[errs.len() - 1]
            );
            let rises = errs.windows(2).filter(|w| w[1] > w[0] + 1e-5).count();
            assert!(rises > 3, "{task}: error never rises ({rises})");
            // A hand moves continuously: no frame-to-frame jump of the tool (the approach
            // once started 6 cm above a goal the curve had already reached).
            let step = (1..v.len())
                .map(|i| {
                    let (a, b) = (v.state(i - 1).unwrap(), v.state(i).unwrap());
                    (b.world_from_tool.translation.vector - a.world_from_tool.translation.vector)
                        .norm()
                })
                .fold(0.0, f64::max);
            assert!(step < 0.02, "{task}: the tool jumps {step} m in one frame");
            let first = v.state(0).unwrap().world_from_tool;
            let last = v.state(v.len() - 1).unwrap().world_from_tool;
            assert!(
                !v.world.task.is_success(&first, &v.world.world_from_target),
                "{task}: success at start"
            );
            assert!(
                v.world.task.is_success(&last, &v.world.world_from_target),
                "{task}: no success at goal"
            );
        }
    }

    #[test]
    fn same_seed_same_bytes_other_seed_other() {
        let mut a = Video::new(VideoSpec {
            frames: 10,
            ..VideoSpec::new(small(TaskName::Sorting), VideoKind::Human)
        })
        .unwrap();
        let mut b = Video::new(VideoSpec {
            frames: 10,
            ..VideoSpec::new(small(TaskName::Sorting), VideoKind::Human)
        })
        .unwrap();
        let mut other = small(TaskName::Sorting);
        other.seed = 1;
        let mut c = Video::new(VideoSpec {
            frames: 10,
            ..VideoSpec::new(other, VideoKind::Human)
        })
        .unwrap();
        let (fa, ta) = a.frame(5).unwrap();
        let (fb, tb) = b.frame(5).unwrap();
        let (fc, _) = c.frame(5).unwrap();
        assert_eq!(fa, fb);
        assert_eq!(
            serde_json::to_string(&ta).unwrap(),
            serde_json::to_string(&tb).unwrap()
        );
        assert_ne!(fa, fc);
    }

    #[test]
    fn robot_scene_occluder_crosses_during_a_run() {
        let mut cfg = small(TaskName::Hammering);
        cfg.variation = Some(Variation::Occlusion);
        let mut scene = RobotScene::new(cfg, Isometry3::identity()).unwrap();
        let goal = scene.world.task.goal_pose(&scene.world.world_from_target);
        let start = Isometry3::translation(0.0, 0.0, 0.12) * goal;
        let q = scene.configuration_for(&start, 3).unwrap();
        let visible_target = |t: &FrameTruth| {
            t.points
                .iter()
                .filter(|p| p.body == crate::task::Body::Target && p.visible)
                .count()
        };
        let (f_setup, t_setup) = scene.render(&q).unwrap();
        let (f_before, t_before) = scene.render_step(&q, 0).unwrap();
        let mid = (OCCLUSION_RUN_STEPS.start + OCCLUSION_RUN_STEPS.end) / 2;
        let (f_mid, t_mid) = scene.render_step(&q, mid).unwrap();
        let (_, t_after) = scene.render_step(&q, OCCLUSION_RUN_STEPS.end).unwrap();
        assert!(visible_target(&t_setup) > 0);
        assert_eq!(visible_target(&t_before), visible_target(&t_setup));
        assert_eq!(visible_target(&t_after), visible_target(&t_setup));
        assert!(
            visible_target(&t_mid) < visible_target(&t_before),
            "{} of {} target points still visible mid-run",
            visible_target(&t_mid),
            visible_target(&t_before)
        );
        // The occluder changes the image, not only the visibility flags.
        let diff = |a: &RgbFrame, b: &RgbFrame| {
            a.rgb
                .iter()
                .zip(&b.rgb)
                .filter(|(x, y)| x.abs_diff(**y) > 40)
                .count()
        };
        assert!(diff(&f_before, &f_mid) > diff(&f_setup, &f_before) + 300);
    }

    #[test]
    fn kinesthetic_reaches_the_goal_with_joint_states() {
        let mut v = Video::new(VideoSpec {
            frames: 20,
            ..VideoSpec::new(small(TaskName::Hammering), VideoKind::Kinesthetic)
        })
        .unwrap();
        let (_, first) = v.frame(0).unwrap();
        let (_, last) = v.frame(19).unwrap();
        assert_eq!(last.joint_positions_rad.as_ref().map(Vec::len), Some(7));
        assert!(!first.success);
        assert!(
            last.success,
            "{} m {} rad",
            last.position_error_m, last.angle_error_rad
        );
    }
}
