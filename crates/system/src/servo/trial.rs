//! One closed-loop trial: camera frame -> provider -> stacked error -> controller -> arm.

use super::jacobian::true_jacobian;
use super::setup::{Trial, setup_trial};
use super::*;
use crate::baseline::PolicyData;
use crate::device::{Arm, Camera, CameraFrame, SimCamera};
use crate::faults::{LaggingArm, StalledCamera, perturb};

/// Runs one trial: with a baseline policy (`policy`, [`crate::baseline`]) the policy loop
/// ([`super::policy::drive_policy`]), otherwise the UVS loop ([`drive`]).
///
/// The servoed constraints are the task's, or with `models` the ones its runs cover (for a
/// policy they only judge success and give the image error). When
/// they leave out a constraint that fixes the tool's orientation (PL or LL), success is the
/// position part of the 3D condition and the image bound of the servoed constraints.
pub fn run_trial(
    config: &ServoConfig,
    trial: usize,
    models: Option<&LearnedModels>,
    policy: Option<&PolicyData>,
    observe: &mut impl FnMut(&StepView<'_>) -> Result<()>,
) -> Result<TrialResult> {
    let all = geotask_sim::task::TaskScene::new(config.task, Default::default(), 0)?.constraints;
    let servoed: Vec<usize> = match models {
        Some(m) => m.covered(),
        None if !config.constraints.is_empty() => config.constraints.clone(),
        None => (0..all.len()).collect(),
    };
    let position_only = all.iter().enumerate().any(|(i, s)| {
        !servoed.contains(&i) && s.kind() != geotask_geometry::ConstraintKind::PointToPoint
    });
    let taught = match (config.start, policy) {
        (StartProtocol::Taught, Some(p)) => Some(p.taught_start()?),
        (StartProtocol::Taught, None) => {
            return Err(Error::InvalidParam {
                field: "start",
                reason: "the taught start needs the replayed demo".into(),
            });
        }
        _ => None,
    };
    let Trial {
        scene,
        arm,
        specs,
        size,
        uvs,
        ..
    } = setup_trial(
        config,
        trial,
        &servoed,
        relevance_dof(config)?,
        taught.as_ref(),
    )?;
    let judge = Judge {
        position_only,
        max_position_error_m: scene.world.task.success.max_position_error_m,
    };
    let chain = arm.chain().clone();
    let faults = config.faults;
    let bump_seed = config.seed ^ (trial as u64).wrapping_mul(0xD1B5_4A32_D192_ED03);
    let mut camera = StalledCamera::new(
        SimCamera::new(scene).bump(faults.camera_bump_step, bump_seed),
        faults.stall_steps,
    );
    let mut arm = LaggingArm::new(arm, faults.arm_lag_steps);
    let reference = |camera: &StalledCamera<SimCamera>, q: &[f64], task: &Task| {
        true_jacobian(
            &camera.inner.scene.world,
            &chain,
            q,
            &specs,
            task,
            &uvs.joints,
            size,
        )
    };
    let setup = LoopSetup {
        config,
        trial,
        models,
        specs: &specs,
        servoed: &servoed,
        size,
        uvs: &uvs,
        judge,
    };
    if config.provider.is_policy() {
        let data = policy.ok_or(Error::InvalidParam {
            field: "provider",
            reason: format!("the {} policy was not loaded", config.provider.as_str()),
        })?;
        let mut policy = data.policy(arm.joint_positions_rad())?;
        return super::policy::drive_policy(
            &mut arm,
            &mut camera,
            &setup,
            policy.as_mut(),
            observe,
        );
    }
    let reference: Option<Reference<'_, StalledCamera<SimCamera>>> =
        (config.provider == ProviderKind::CalibratedIbvs).then_some(&reference);
    drive(&mut arm, &mut camera, &setup, reference, observe)
}

/// The controlled degrees of freedom of a learned relevance run (its `dz`'s length: thesis
/// 3.4.2, `d` is the task's degrees of freedom), which sets the number of controlled joints;
/// `None` for every other provider (the oracle relevance has one entry and servos as many
/// joints as the task error has rows).
fn relevance_dof(config: &ServoConfig) -> Result<Option<usize>> {
    Ok(match config.provider {
        // The run's config, not its weights: the loop loads the model once, in `drive`.
        ProviderKind::Pixel => match config.models.first() {
            Some(path) => Some(
                geotask_trainers::run::RunDir::new(path)
                    .load_pixel_config()
                    .map_err(|source| Error::Run {
                        path: path.clone(),
                        source,
                    })?
                    .model
                    .dof,
            ),
            None => None,
        },
        _ => None,
    })
}

/// When a simulated trial counts as solved (DECISIONS §25).
#[derive(Debug, Clone, Copy)]
pub struct Judge {
    /// The servoed constraints leave the tool's orientation free: only the position part of
    /// the 3D condition applies.
    pub position_only: bool,
    /// The task's 3D position bound, metres.
    pub max_position_error_m: f64,
}

/// The ground truth's view of one frame ([`Judge::verdict`]).
pub(super) struct Verdict {
    /// The true task and its stacked error (`None` without truth, or when a true
    /// constraint is degenerate or leaves the image).
    pub(super) task: Option<(Task, Vec<f64>)>,
    /// The true per-constraint image error, px at 580x580.
    pub(super) image_error_px: Option<Vec<f64>>,
    /// Whether the frame meets the success condition (3D and image bound).
    pub(super) solved: bool,
}

impl Judge {
    /// The verdict on a frame with ground truth `truth` (none: nothing is solved). A
    /// degenerate true constraint (an edge seen end-on) gives no image error.
    pub(super) fn verdict(
        &self,
        specs: &[ConstraintSpec],
        truth: Option<&FrameTruth>,
        size: ImageSize,
    ) -> Result<Verdict> {
        let task = match truth {
            Some(t) => match truth_points(specs, t, size)? {
                Some(p) => form_task(specs, &p, size)?,
                None => None,
            },
            None => None,
        };
        let image_error_px = match &task {
            Some((task, _)) => match image_errors_px(task) {
                Ok(e) => Some(e),
                Err(Error::Geometry(_)) => None,
                Err(e) => return Err(e),
            },
            None => None,
        };
        let solved = truth.is_some_and(|t| {
            let solved_3d = if self.position_only {
                t.position_error_m <= self.max_position_error_m
            } else {
                t.success
            };
            solved_3d
                && image_error_px
                    .as_ref()
                    .is_some_and(|e| e.iter().all(|&x| x < SUCCESS_PX_AT_580))
        });
        Ok(Verdict {
            task,
            image_error_px,
            solved,
        })
    }
}

/// Everything the loop needs besides the arm and the camera.
pub struct LoopSetup<'a> {
    /// The run's settings (provider, faults, tracker, steps).
    pub config: &'a ServoConfig,
    /// The trial's index (for the observer and the fault randomness).
    pub trial: usize,
    /// The learned provider's runs.
    pub models: Option<&'a LearnedModels>,
    /// The servoed constraints.
    pub specs: &'a [ConstraintSpec],
    /// Their indices among the task's constraints.
    pub servoed: &'a [usize],
    /// The camera image's size.
    pub size: ImageSize,
    /// The controller's parameters (joints resolved).
    pub uvs: &'a UvsParams,
    /// How a frame's ground truth, when the camera gives one, decides success.
    pub judge: Judge,
}

/// The calibrated reference's true `dE/dq` at `q` for a task, from what the camera knows of
/// the world (simulation only).
pub type Reference<'r, C> = &'r dyn Fn(&C, &[f64], &Task) -> Result<DMatrix<f64>>;

/// The closed loop on any arm and camera (docs/UVS.md "Arm and camera"): the motion probe
/// when the provider wants one, then per frame the provider's points, the stacked error, one
/// controller step and the command sent. Success needs the frame's ground truth (a real
/// camera gives none: the loop then runs until the controller stops or the steps run out).
pub fn drive<A: Arm, C: Camera>(
    arm: &mut A,
    camera: &mut C,
    setup: &LoopSetup<'_>,
    reference: Option<Reference<'_, C>>,
    observe: &mut impl FnMut(&StepView<'_>) -> Result<()>,
) -> Result<TrialResult> {
    let LoopSetup {
        config,
        trial,
        models,
        specs,
        servoed,
        size,
        uvs,
        judge,
    } = *setup;
    let limits = arm.limits()?;
    let mut controller = UvsController::new(uvs.clone(), limits.clone())?;
    let mut provider = Provider::new(config.provider, models, &config.lstt, size.width())?;
    let mut relevance = crate::pixel::provider_for(config)?;
    // Frames per control step: one, or a relevance provider's longer step.
    let period = if relevance.is_some() {
        super::setup::RELEVANCE_STEP_FRAMES
    } else {
        1
    };
    let mut held_command: Option<Command> = None;
    // Set when the provider reports a jump of its selection (Annotations::reselected).
    let mut restart_pending = false;
    let mut settled = 0usize;
    let (mut rel_steps, mut rel_with, mut rel_judged, mut rel_agree) = (0usize, 0, 0, 0);
    let mut rel_prev_error: Option<Vec<f64>> = None;
    let mut rng =
        ChaCha8Rng::seed_from_u64(config.seed ^ (trial as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let within = |q: &[f64]| {
        q.iter()
            .enumerate()
            .all(|(j, &x)| limits.position(j).is_none_or(|[l, h]| l <= x && x <= h))
    };
    let mut max_speed: f64 = 0.0;
    let mut clamped = false;
    let mut last_truth = None;
    let mut steps = 0;
    let mut success = false;
    let mut held = 0usize;
    let mut first_step = 0;
    let (mut with_points, mut correct, mut servo_steps) = (0usize, 0usize, 0usize);
    let (mut speed_violations, mut limit_violations, mut non_finite_commands) = (0, 0, 0);
    let mut start_position_error = None;
    let mut last_stamp: Option<u64> = None;
    // The safety check of every command sent: finite (else zero is sent), within the speed
    // limits, and the joints inside their limits after it.
    let speed_ok = |qd: &[f64]| {
        qd.iter()
            .enumerate()
            .all(|(j, v)| v.abs() <= limits.speed(j) * (1.0 + 1e-9))
    };
    let tolerances = geotask_sim::truth::Tolerances::default();
    // The controlled joints' largest distance from their start over the trial.
    let start_q = arm.joint_positions_rad().to_vec();
    let mut max_excursion: f64 = 0.0;
    let excursion = |q: &[f64]| {
        uvs.joints
            .iter()
            .map(|&j| (q[j] - start_q[j]).abs())
            .fold(0.0, f64::max)
    };
    if provider.wants_probe(&config.lstt) {
        // The motion probe (crate::lstt): each controlled joint out and back, observed.
        let n = arm.joint_positions_rad().len();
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
            let frame = camera.next_frame(arm.joint_positions_rad())?;
            let annotations = provider.probe(&frame.image, models)?;
            clamped |= arm.send_joint_velocities(qd)?;
            max_speed = qd.iter().fold(max_speed, |m, v| m.max(v.abs()));
            speed_violations += usize::from(!speed_ok(qd));
            let inside = within(arm.joint_positions_rad());
            limit_violations += usize::from(!inside);
            max_excursion = max_excursion.max(excursion(arm.joint_positions_rad()));
            last_stamp = Some(frame.stamp_nanos);
            // The probe's frames are part of the run (logs, curves): no error yet, the
            // probe's own command, the controller not started.
            let record = StepRecord {
                image_error_px: Vec::new(),
                telemetry: Telemetry {
                    step: first_step,
                    mode: controller.mode(),
                    value: Vec::new(),
                    value_norm: None,
                    commanded_rad_per_sec: qd.clone(),
                    applied_rad_per_sec: qd.clone(),
                    condition_number: None,
                    events: Vec::new(),
                },
                q_rad: arm.joint_positions_rad().to_vec(),
            };
            observe(&StepView {
                trial,
                frame: &frame.image,
                truth: frame.truth.as_ref(),
                points_px: None,
                annotations: &annotations,
                record: &record,
            })?;
            first_step += 1;
            steps = first_step;
        }
    }
    for step in first_step..config.max_steps {
        // The camera's step drives the run's events (the occlusion variation's occluder).
        let CameraFrame {
            image: frame,
            truth,
            stamp_nanos,
        } = camera.next_frame(arm.joint_positions_rad())?;
        // A frame no newer than the last one (a stalled stream) is not an observation: the
        // controller holds, and success is not judged on it.
        let fresh = last_stamp.is_none_or(|t| stamp_nanos > t);
        last_stamp = Some(stamp_nanos);
        let truth = truth.filter(|_| fresh);
        if start_position_error.is_none() {
            start_position_error = truth.as_ref().map(|t| t.position_error_m);
        }
        let provided = if fresh && relevance.is_none() {
            provider.points(
                specs,
                &frame,
                truth.as_ref(),
                size,
                config.faults,
                models,
                &mut rng,
            )?
        } else {
            crate::provider::ProvidedPoints {
                points_px: None,
                annotations: Annotations::default(),
            }
        };
        let exploring = matches!(controller.mode(), Mode::Exploring);
        let points = perturb(
            provided.points_px,
            &config.faults,
            servo_steps,
            exploring,
            size.width(),
            &mut rng,
        );
        let annotations = provided.annotations;
        restart_pending |= annotations.reselected;
        servo_steps += 1;
        if let Some(p) = &points {
            with_points += 1;
            if let Some(t) = &truth {
                correct += usize::from(points_correct(specs, servoed, t, p, &tolerances));
            }
        }
        // Success is judged on the ground truth, not on what the provider believes.
        let Verdict {
            task: truth_task,
            image_error_px: truth_px,
            solved,
        } = judge.verdict(specs, truth.as_ref(), size)?;
        if let Some(t) = &truth {
            if solved {
                held += 1;
                if held >= config.success_hold_frames {
                    success = true;
                    last_truth = Some((t.clone(), truth_px));
                    break;
                }
            } else {
                held = 0;
            }
        }
        // Points that make a degenerate constraint (a line whose two ends a tracker brought
        // together, a point off the image) give no error: the frame's features count as
        // lost and the controller holds, rather than the trial failing.
        let formed = match &points {
            Some(p) => form_task(specs, p, size)?,
            None => None,
        };
        let (task, error) = match formed {
            Some((t, e)) => (Some(t), Some(e)),
            None => (None, None),
        };
        // A relevance provider's observation is the transition's dz (Chapter 3), not an
        // error; a frame that is not fresh starts a new transition.
        let control_frame = (step - first_step).is_multiple_of(period);
        let error = match relevance.as_mut() {
            Some(r) if fresh => r.observe(
                &frame,
                truth_task.as_ref().map(|(_, e)| &e[..]),
                control_frame,
            )?,
            Some(r) => {
                r.reset();
                None
            }
            None => error,
        };
        if relevance.is_some() && control_frame {
            // The relevance providers' shares: steps with a relevance, and of the steps the
            // truth can judge, those whose mean relevance has the sign of the true error
            // norm's fall (TrialResult's `features_share` and `correct_share` for them).
            let true_error = truth_task.as_ref().map(|(_, e)| e.clone());
            rel_steps += 1;
            if let Some(dz) = &error {
                rel_with += 1;
                if let (Some(a), Some(b)) = (&rel_prev_error, &true_error)
                    && a.len() == b.len()
                {
                    let fall = crate::pixel::oracle_relevance(a, b, 1.0)[0];
                    if fall.abs() > 1e-4 {
                        rel_judged += 1;
                        let mean = dz.iter().sum::<f64>() / dz.len().max(1) as f64;
                        rel_agree += usize::from((mean > 0.0) == (fall > 0.0));
                    }
                }
            }
            rel_prev_error = true_error;
        }
        let obs = Observation {
            q_rad: arm.joint_positions_rad(),
            value: error.as_deref(),
        };
        // The first error after a jump of the selection (possibly frames later, the points
        // lost meanwhile) is not comparable with the last one (Annotations::reselected).
        if restart_pending && obs.value.is_some() {
            controller.restart_observation();
            restart_pending = false;
        }
        let command = match (reference, &held_command) {
            // Between a relevance provider's control steps the last command is held.
            (_, Some(c)) if !control_frame => Command {
                q_dot_rad_per_sec: c.q_dot_rad_per_sec.clone(),
                telemetry: Telemetry {
                    step: c.telemetry.step,
                    events: Vec::new(),
                    ..c.telemetry.clone()
                },
            },
            (Some(reference), _) => {
                let jacobian = match &task {
                    Some(task) => reference(camera, obs.q_rad, task)?,
                    None => DMatrix::zeros(3, uvs.joints.len()),
                };
                controller.step_calibrated(obs, &jacobian)?
            }
            (None, _) => controller.step(obs)?,
        };
        if relevance.is_some() && control_frame {
            held_command = Some(command.clone());
        }
        let mut q_dot = command.q_dot_rad_per_sec.clone();
        if q_dot.iter().any(|v| !v.is_finite()) {
            non_finite_commands += 1;
            q_dot.iter_mut().for_each(|v| *v = 0.0);
        }
        speed_violations += usize::from(!speed_ok(&q_dot));
        clamped |= arm.send_joint_velocities(&q_dot)?;
        max_speed = q_dot.iter().fold(max_speed, |m, v| m.max(v.abs()));
        let inside = within(arm.joint_positions_rad());
        limit_violations += usize::from(!inside);
        max_excursion = max_excursion.max(excursion(arm.joint_positions_rad()));
        let record = StepRecord {
            // The relevance providers have no points: their records carry the true error.
            image_error_px: match (&relevance, &truth_px) {
                (Some(_), Some(px)) => px.clone(),
                (Some(_), None) => Vec::new(),
                (None, _) => task
                    .as_ref()
                    .map(image_errors_px)
                    .transpose()?
                    .unwrap_or_default(),
            },
            telemetry: command.telemetry,
            q_rad: arm.joint_positions_rad().to_vec(),
        };
        observe(&StepView {
            trial,
            frame: &frame,
            truth: truth.as_ref(),
            points_px: points.as_deref(),
            annotations: &annotations,
            record: &record,
        })?;
        steps = step + 1;
        if let Some(t) = truth {
            last_truth = Some((t, truth_px));
        }
        if matches!(controller.mode(), Mode::Stopped(_)) {
            // A stopped controller commands rest; the arm at rest is judged for the
            // success's frames before the trial ends (docs/UVS.md "The closed loop and its
            // protocol"): a loop that stopped, converged, inside the goal's bounds succeeds,
            // one that stopped outside them fails, as it would after any number of frames.
            if settled < config.success_hold_frames {
                settled += 1;
            } else {
                break;
            }
        }
    }
    // Every trial ends with the arm commanded to rest.
    let n = arm.joint_positions_rad().len();
    arm.send_joint_velocities(&vec![0.0; n])?;
    let (final_px, pos, ang, ended_farther) =
        trial_ending(last_truth.as_ref(), success, start_position_error);
    Ok(TrialResult {
        success,
        steps,
        final_image_error_px: final_px,
        final_position_error_m: pos,
        final_angle_error_rad: ang,
        max_joint_speed: max_speed,
        reestimations: controller.reestimations(),
        arm_clamped: clamped,
        limit_violated: limit_violations > 0,
        final_mode: controller.mode(),
        features_share: if relevance.is_some() {
            rel_with as f64 / rel_steps.max(1) as f64
        } else {
            with_points as f64 / servo_steps.max(1) as f64
        },
        correct_share: if relevance.is_some() {
            rel_agree as f64 / rel_judged.max(1) as f64
        } else {
            correct as f64 / with_points.max(1) as f64
        },
        speed_violations,
        limit_violations,
        non_finite_commands,
        ended_farther,
        // A stop is the controller's own (converged, diverged, the excursion envelope, the
        // re-estimation limit): the arm brought to rest by a decision. A failure that ended
        // farther from the goal without one drove away until the step budget or the view
        // ended it (docs/UVS.md "Faults", DECISIONS §37).
        runaway: ended_farther && !matches!(controller.mode(), Mode::Stopped(_)),
        max_excursion_rad: max_excursion,
    })
}

/// How a trial ended, from its last judged frame (the truth and its per-point image errors):
/// the largest final image error (px at 580), the 3D position (m) and angle (rad) errors,
/// all infinite without a judged frame, and whether a failed trial ended more than 5 cm
/// farther from the goal than it started ([`TrialResult::ended_farther`]). One rule for the
/// UVS loop and the policies.
pub(super) fn trial_ending(
    last: Option<&(FrameTruth, Option<Vec<f64>>)>,
    success: bool,
    start_position_error_m: Option<f64>,
) -> (f64, f64, f64, bool) {
    let (px, pos, ang) = match last {
        Some((t, px)) => (
            px.as_ref()
                .map_or(f64::INFINITY, |e| e.iter().copied().fold(0.0, f64::max)),
            t.position_error_m,
            t.angle_error_rad,
        ),
        None => (f64::INFINITY, f64::INFINITY, f64::INFINITY),
    };
    let farther = !success && start_position_error_m.is_some_and(|s| pos > s + 0.05);
    (px, pos, ang, farther)
}

/// The task and its stacked error from the provider's points, or `None` when the points make
/// a degenerate constraint (a geometry error: coincident line ends, a point off the image).
pub(super) fn form_task(
    specs: &[ConstraintSpec],
    points_px: &[[f64; 2]],
    size: ImageSize,
) -> Result<Option<(Task, Vec<f64>)>> {
    match task_from_points(specs, points_px, size).and_then(|t| {
        let e = t.error()?;
        Ok((t, e))
    }) {
        Ok(te) => Ok(Some(te)),
        Err(Error::Geometry(_)) => Ok(None),
        Err(e) => Err(e),
    }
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
    let mut rest = points;
    specs.iter().zip(servoed).all(|(spec, &index)| {
        let (mine, next) = rest.split_at(spec.kind().point_count().min(rest.len()));
        rest = next;
        tol.constraint_correct(truth, index, mine)
    })
}
