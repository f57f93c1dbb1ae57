//! Trial setup: the world, the grasp offset and the start configuration (DECISIONS §25).

use super::jacobian::true_jacobian;
use super::*;
use crate::baseline::replay::TaughtStart;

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

/// `r_thres` of Algorithm 2 for the relevance providers: re-estimate the Jacobian when every
/// entry of the last transition's `dz` is at or below it. The thesis gives no value. 0 (a
/// step that advanced nothing) against -0.2 and -0.5: pixel-oracle 12 / 9 / 7 of 20 on
/// stack-blocks, 6 / 4 / 1 on plug-in (450 frames; never re-estimating: 1 and 3): with one
/// relevance entry Broyden corrects the gradient only along the motion, and the probe
/// re-aligns it (docs/UVS.md "Chapter 3").
pub const RELEVANCE_THRESHOLD: f64 = 0.0;

/// Camera frames per control step of the relevance providers: Algorithm 2 takes a reference
/// frame, moves, and scores the transition to the frame after the move, so a step's motion
/// is of the probes' size and `dz` of a step and of a probe compare (and `r_thres` means the
/// same for both). At the point providers' 30 Hz a step moves the tool 1-3 mm, its `dz` is a
/// twentieth of a probe's, and no overshoot ever reached the threshold (pixel-oracle on
/// stack-blocks: 1 of 4 with steps of one frame; docs/UVS.md "Chapter 3"). The controller's
/// period (`dt_secs`) is this many frames, and its command is held between steps.
pub const RELEVANCE_STEP_FRAMES: usize = 6;

/// The frame budget of a relevance provider's trial (the command line's default): 900 frames,
/// 30 s, against the point providers' 450. Algorithm 2 on the oracle relevance is slow along
/// the directions the image sees weakly (one relevance entry steps along its gradient): 12 /
/// 6 / 6 / 3 of 20 within 450 frames, 17 / 10 / 16 / 6 within 900 (stack-blocks, plug-in,
/// plug-in-6dof, screwdriver; docs/UVS.md "Chapter 3").
pub const RELEVANCE_MAX_STEPS: usize = 900;

pub(super) struct Trial {
    pub(super) uvs: UvsParams,
    pub(super) scene: RobotScene,
    pub(super) arm: SimArm,
    pub(super) specs: Vec<ConstraintSpec>,
    pub(super) size: ImageSize,
    /// The goal configuration (IK of the task's goal pose), for the tests of the start.
    #[cfg(test)]
    pub(super) q_goal: Vec<f64>,
}

/// The task's constraints `servoed`, in order.
pub(super) fn servoed_specs(
    all: &[ConstraintSpec],
    servoed: &[usize],
) -> Result<Vec<ConstraintSpec>> {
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
///
/// `relevance_dof`, for a learned relevance provider, is its `dz`'s length: as many joints are
/// controlled. With `taught` ([`StartProtocol::Taught`]) the trial starts at the recording's
/// first joint positions holding the tool by the recording's grasp (the random draws are
/// still made, so the world is the same as under the other protocols). The relevance providers servo with [`Objective::Relevance`] (threshold
/// [`RELEVANCE_THRESHOLD`]) unless the settings' controller already has that objective.
pub(super) fn setup_trial(
    config: &ServoConfig,
    trial: usize,
    servoed: &[usize],
    relevance_dof: Option<usize>,
    taught: Option<&TaughtStart>,
) -> Result<Trial> {
    let seed = config
        .seed
        .wrapping_mul(1_000_003)
        .wrapping_add(trial as u64);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0053_4552_564f);
    let mut wc = WorldConfig::new(config.task);
    wc.variant = config.object;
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
    let grasp = match taught {
        // The offset `attach_robot` turns into the recording's grasp: with the nominal grasp
        // `E0 = (T G)^-1` (tool from grasp `T`, grasp from effector `G`), an offset `o`
        // gives `E = E0 T o^-1 T^-1`, so `o = T^-1 E^-1 E0 T`.
        Some(t) => {
            let nominal = RobotScene::new(wc.clone(), Isometry3::identity())?;
            let e0 = nominal
                .world
                .robot()
                .ok_or(Error::InvalidParam {
                    field: "robot",
                    reason: "not attached".into(),
                })?
                .effector_from_tool;
            let tg = nominal.world.task.tool_from_grasp;
            tg.inverse() * t.effector_from_tool.inverse() * e0 * tg
        }
        None => grasp,
    };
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
    let mut uvs = config.uvs_for(relevance_dof.unwrap_or(goal_task.dim()));
    if config.provider.is_relevance() {
        if uvs.objective == Objective::Error {
            uvs.objective = Objective::Relevance {
                threshold: RELEVANCE_THRESHOLD,
                min_step_scale: geotask_uvs::params::default_min_step_scale(),
            };
        }
        uvs.dt_secs *= RELEVANCE_STEP_FRAMES as f64;
        // Algorithm 2's step is `J^+ r_max` itself (eq. 3.10, no gain): the joint motion the
        // Jacobian predicts to give full relevance, over one control period.
        if uvs.gain == UvsParams::new(Vec::new()).gain {
            uvs.gain = geotask_uvs::Gain::Constant {
                lambda: 1.0 / uvs.dt_secs,
            };
        }
    }
    if let Some(t) = taught {
        let mut arm = SimArm::new(chain.clone(), &t.q_rad, SimArmConfig::default())?;
        arm.set_grasp(effector_from_tool)?;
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
    let joints = &uvs.joints;
    let row_space = match config.start {
        StartProtocol::RowSpace => {
            let j_goal = true_jacobian(
                &scene.world,
                goal_arm.chain(),
                goal_arm.q(),
                &specs,
                &goal_task,
                joints,
                size,
            )?;
            let pinv = geotask_uvs::linalg::damped_pinv(&j_goal, 0.0)?;
            &pinv * &j_goal
        }
        // (A taught start returned above.)
        StartProtocol::RandomPose | StartProtocol::Taught => {
            DMatrix::identity(joints.len(), joints.len())
        }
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
pub(super) fn tool_above_table(world: &World, q: &[f64]) -> Result<bool> {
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
