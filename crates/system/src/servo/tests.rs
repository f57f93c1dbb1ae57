//! Tests of the closed loop: convergence, safety, settings, the start protocols.

use super::jacobian::true_jacobian;
use super::setup::{setup_trial, tool_above_table};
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
        let mut t = setup_trial(&c, 0, &all, None, None).unwrap();
        let chain = t.arm.chain().clone();
        let (_f, goal) = t.scene.render(&t.q_goal).unwrap();
        let p = truth_points(&t.specs, &goal, t.size).unwrap().unwrap();
        let residual = image_errors_px(&task_from_points(&t.specs, &p, t.size).unwrap()).unwrap();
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
                let j = true_jacobian(
                    &t.scene.world,
                    arm.chain(),
                    arm.q(),
                    &t.specs,
                    &task,
                    &joints,
                    t.size,
                )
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
        OUT_OF_PLANE_JOINTS
    );
    // Two-row tasks keep shoulder and elbow.
    assert_eq!(
        small(TaskName::Sorting, ProviderKind::Oracle)
            .uvs_for(2)
            .joints,
        [1, 3]
    );
    let report = run(&c, |_| Ok(()), |_| {}).unwrap();
    assert!(report.trials[0].success, "{:?}", report.trials[0]);
}

#[test]
fn a_random_pose_start_moves_only_controlled_joints_with_the_tool_above_the_table() {
    let mut c = small(TaskName::Screwdriver, ProviderKind::Oracle);
    c.start = StartProtocol::RandomPose;
    let t = setup_trial(&c, 0, &[0, 1], None, None).unwrap();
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

/// A camera without ground truth, as a real one: the simulator's frames with the truth
/// taken away.
struct NoTruth(crate::device::SimCamera);

impl crate::device::Camera for NoTruth {
    fn next_frame(&mut self, q_rad: &[f64]) -> Result<crate::device::CameraFrame> {
        let mut frame = self.0.next_frame(q_rad)?;
        frame.truth = None;
        Ok(frame)
    }
}

#[test]
fn the_loop_runs_on_any_arm_and_camera() {
    let mut config = small(TaskName::Insertion, ProviderKind::Learned);
    config.image_width_px = 640;
    config.max_steps = 14;
    config.models = vec![crate::learned::tests::fixture_run()];
    let task = geotask_sim::task::TaskScene::new(TaskName::Insertion, Default::default(), 0)
        .unwrap()
        .constraints;
    let models = LearnedModels::load(&config.models, &task).unwrap();
    let servoed = models.covered();
    let t = setup_trial(&config, 0, &servoed, None, None).unwrap();
    let (mut arm, size, uvs, specs) = (t.arm, t.size, t.uvs, t.specs);
    let mut camera = NoTruth(crate::device::SimCamera::new(t.scene));
    let setup = LoopSetup {
        config: &config,
        trial: 0,
        models: Some(&models),
        specs: &specs,
        servoed: &servoed,
        size,
        uvs: &uvs,
        judge: Judge {
            position_only: true,
            max_position_error_m: 0.01,
        },
    };
    let mut seen = 0;
    let r = drive(&mut arm, &mut camera, &setup, None, &mut |v| {
        assert!(v.truth.is_none());
        seen += 1;
        Ok(())
    })
    .unwrap();
    // The probe, then servo steps with features: without truth nothing is judged a success.
    assert!(seen > 0 && !r.success);
    assert!(r.features_share > 0.5, "{r:?}");
    // The oracle cannot run on such a camera: a clear error, not a panic.
    let oracle = ServoConfig {
        provider: ProviderKind::Oracle,
        models: Vec::new(),
        ..config.clone()
    };
    let setup = LoopSetup {
        config: &oracle,
        models: None,
        ..setup
    };
    let err = drive(&mut arm, &mut camera, &setup, None, &mut |_| Ok(())).unwrap_err();
    assert!(err.to_string().contains("ground truth"), "{err}");
}

#[test]
fn a_degenerate_constraint_counts_as_lost_features() {
    let specs = geotask_sim::task::TaskScene::new(TaskName::Hammering, Default::default(), 0)
        .unwrap()
        .constraints;
    let size = ImageSize::new(640, 480).unwrap();
    let good = [
        [300.0, 200.0],
        [340.0, 230.0],
        [290.0, 180.0],
        [300.0, 230.0],
        [340.0, 230.0],
        [342.0, 300.0],
    ];
    assert!(
        super::trial::form_task(&specs, &good, size)
            .unwrap()
            .is_some()
    );
    // The tool line's two ends brought together by a tracker: no error, no failure.
    let mut bad = good;
    bad[3] = bad[2];
    assert!(
        super::trial::form_task(&specs, &bad, size)
            .unwrap()
            .is_none()
    );
    // Too few points is a programming error, not lost features.
    assert!(super::trial::form_task(&specs, &good[..3], size).is_err());
}

#[test]
fn an_interrupted_run_of_trials_continues_and_gives_the_same_report() {
    let mut config = small(TaskName::Sorting, ProviderKind::Oracle);
    config.trials = 3;
    config.max_steps = 60;
    let dir = tempfile::tempdir().unwrap();
    // The uninterrupted run, through a store of its own (both read their figures back from
    // the files, so both carry the same JSON-rounded numbers).
    let reference = TrialStore::open(dir.path().join("whole"), &config).unwrap();
    let (whole, _) = run_stored(
        &config,
        Plan {
            store: Some(&reference),
            observed: 0,
            threads: 1,
        },
        |_| Ok(()),
        |_| {},
    )
    .unwrap();
    let store = TrialStore::open(dir.path().join("trials"), &config).unwrap();
    // "Killed" after two trials: a run of two stored them.
    let mut first = config.clone();
    first.trials = 2;
    let (_, reused) = run_stored(
        &first,
        Plan {
            store: Some(&store),
            observed: 0,
            threads: 2,
        },
        |_| Ok(()),
        |_| {},
    )
    .unwrap();
    assert_eq!(reused, 0);
    // The continued run reads those two back (the trial count is not part of the key) and
    // runs only the third; the observed prefix is run again and is all `observe` sees.
    let mut seen = std::collections::BTreeSet::new();
    let (resumed, reused) = run_stored(
        &config,
        Plan {
            store: Some(&store),
            observed: 1,
            threads: 2,
        },
        |v| {
            seen.insert(v.trial);
            Ok(())
        },
        |_| {},
    )
    .unwrap();
    assert_eq!(reused, 1);
    assert_eq!(seen.into_iter().collect::<Vec<_>>(), vec![0]);
    assert_eq!(resumed, whole);
    // Another config's files are not taken for its own.
    let mut other = config.clone();
    other.seed += 1;
    let foreign = TrialStore::open(dir.path().join("trials"), &other).unwrap();
    assert!(foreign.load(0).is_none());
    assert!(store.load(0).is_some());
}

#[test]
fn success_must_hold_for_its_frames() {
    let mut once = small(TaskName::Hammering, ProviderKind::Oracle);
    once.success_hold_frames = 1;
    let first = run(&once, |_| Ok(()), |_| {}).unwrap().trials[0].clone();
    assert!(first.success, "{first:?}");
    let mut held = once.clone();
    held.success_hold_frames = 10;
    let t = run(&held, |_| Ok(()), |_| {}).unwrap().trials[0].clone();
    assert!(t.success, "{t:?}");
    assert!(t.steps >= first.steps + 9, "{} vs {}", t.steps, first.steps);
    held.success_hold_frames = 0;
    assert!(matches!(
        held.validate(),
        Err(Error::InvalidParam {
            field: "success_hold_frames",
            ..
        })
    ));
}

#[test]
fn a_trial_without_final_errors_reads_back() {
    // A trial whose last frame gave no ground-truth error carries infinities, which JSON
    // writes as null; the store (and the campaign's cells) must read them back.
    let config = small(TaskName::Sorting, ProviderKind::Oracle);
    let mut t = run(&config, |_| Ok(()), |_| {}).unwrap().trials[0].clone();
    t.final_image_error_px = f64::INFINITY;
    t.final_position_error_m = f64::INFINITY;
    t.final_angle_error_rad = f64::INFINITY;
    let dir = tempfile::tempdir().unwrap();
    let store = TrialStore::open(dir.path(), &config).unwrap();
    assert_eq!(store.save(0, t.clone()).unwrap(), t);
    assert_eq!(store.load(0), Some(t));
}

#[test]
fn the_relevance_loop_closes_in_on_the_goal_with_held_steps() {
    // Chapter 3's adaptive UVS on the oracle relevance: commands change only every
    // RELEVANCE_STEP_FRAMES frames, stay within the limits, and the true error falls.
    let mut config = small(TaskName::StackBlocks, ProviderKind::PixelOracle);
    config.max_steps = 240;
    let mut errors = Vec::new();
    let mut commands: Vec<Vec<f64>> = Vec::new();
    let report = run(
        &config,
        |v| {
            let qd = &v.record.telemetry.applied_rad_per_sec;
            assert!(qd.iter().all(|x| x.is_finite() && x.abs() <= 0.8727 + 1e-9));
            if let Some(&e) = v.record.image_error_px.first() {
                errors.push(e);
            }
            commands.push(qd.clone());
            Ok(())
        },
        |_| {},
    )
    .unwrap();
    let t = &report.trials[0];
    assert!(!t.limit_violated && t.non_finite_commands == 0);
    let (first, last) = (errors[0], errors[errors.len() - 1]);
    assert!(last < 0.5 * first, "true error {first} -> {last} px");
    for (k, pair) in commands.windows(2).enumerate() {
        if (k + 1) % RELEVANCE_STEP_FRAMES != 0 {
            assert_eq!(
                pair[0], pair[1],
                "command changed inside a step at frame {k}"
            );
        }
    }
    // A pixel run is required for the learned relevance provider, and only one.
    let mut c = small(TaskName::StackBlocks, ProviderKind::Pixel);
    assert!(c.validate().is_err());
    c.models = vec!["a".into(), "b".into()];
    assert!(c.validate().is_err());
}

#[test]
fn a_trial_holds_the_configured_object_and_a_hammers_config_reads_as_before() {
    let mut c = small(TaskName::Hammering, ProviderKind::Oracle);
    // Variant A is left out of the serialisation: every stored config keeps its key.
    let a = serde_json::to_value(&c).unwrap();
    assert!(a.get("object").is_none());
    let back: ServoConfig = serde_json::from_value(a).unwrap();
    assert_eq!(back.object, ObjectVariant::A);
    for object in [ObjectVariant::C, ObjectVariant::D] {
        c.object = object;
        let t = setup_trial(&c, 0, &[0, 1], None, None).unwrap();
        assert_eq!(t.scene.world.task.variant, object);
        let v = serde_json::to_value(&c).unwrap();
        assert_eq!(
            serde_json::from_value::<ServoConfig>(v).unwrap().object,
            object
        );
    }
}
