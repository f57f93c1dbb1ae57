//! The baselines' tests: replay reproduces its recording from the taught start, keeps the
//! limits whatever it is given, and plays relative or absolute; a behaviour-cloning run
//! trained on a kinesthetic video drives a trial within the limits.

use super::replay::{Recording, ReplayMode, ReplayPolicy};
use super::*;
use crate::servo::{ServoConfig, StartProtocol, run_trial};
use geotask_sim::generate::write_video;
use geotask_sim::task::TaskName;
use geotask_sim::video::{VideoKind, VideoSpec};
use geotask_sim::world::WorldConfig;
use std::path::PathBuf;

const TASK: TaskName = TaskName::Insertion;

/// One kinesthetic insertion demo of 150 frames (5 s) at 160 x 120, written once per test
/// binary.
fn demo() -> &'static PathBuf {
    static DEMO: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DEMO.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("geotask-baseline-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut small = ServoConfig::new(TASK, ProviderKind::Oracle);
        small.image_width_px = 160;
        let mut world = WorldConfig::new(TASK);
        world.seed = 3;
        world.intrinsics = small.intrinsics().unwrap();
        let spec = VideoSpec {
            frames: 150,
            ..VideoSpec::new(world, VideoKind::Kinesthetic)
        };
        let path = dir.join("kinesthetic.mcap");
        write_video(spec, &path, None, &[], &|| {}).unwrap();
        path
    })
}

fn replay_config(start: StartProtocol, mode: ReplayMode) -> ServoConfig {
    let mut c = ServoConfig::new(TASK, ProviderKind::Replay);
    c.trials = 1;
    c.image_width_px = 160;
    c.start = start;
    c.replay = mode;
    c.demo = Some(demo().clone());
    c
}

#[test]
fn replay_from_the_taught_start_reproduces_the_recording_and_solves_the_task() {
    let config = replay_config(StartProtocol::Taught, ReplayMode::Relative);
    config.validate().unwrap();
    let data = PolicyData::load(&config).unwrap().unwrap();
    let PolicyData::Replay(recording, _) = &data else {
        panic!("not a replay")
    };
    assert_eq!(recording.task, Some(TASK));
    assert_eq!(recording.q_rad.len(), 150);
    let mut seen = Vec::new();
    let r = run_trial(&config, 0, None, Some(&data), &mut |v| {
        seen.push(v.record.clone());
        Ok(())
    })
    .unwrap();
    assert!(!seen.is_empty());
    for (step, record) in seen.iter().enumerate() {
        // After control step `step` the arm is where the recording was one sample later.
        let want = &recording.q_rad[(step + 1).min(149)];
        for (a, b) in record.q_rad.iter().zip(want) {
            assert!((a - b).abs() < 1e-9, "step {step}: {a} vs {b}");
        }
    }
    assert!(
        r.success,
        "{} m, {} rad, {} px",
        r.final_position_error_m, r.final_angle_error_rad, r.final_image_error_px
    );
    assert_eq!((r.speed_violations, r.limit_violations), (0, 0));
}

#[test]
fn replay_targets_are_the_recording_shifted_to_the_start_or_the_recording_itself() {
    let recording = Recording::load(demo()).unwrap();
    let start: Vec<f64> = recording.q_rad[0].iter().map(|q| q + 0.1).collect();
    let dt = 1.0 / 30.0;
    let relative = ReplayPolicy::new(&recording, ReplayMode::Relative, &start).unwrap();
    let absolute = ReplayPolicy::new(&recording, ReplayMode::Absolute, &start).unwrap();
    for step in [0, 10, 148] {
        let rec = &recording.q_rad[step + 1];
        let rel = relative.target(step, dt);
        for j in 0..7 {
            assert!((rel[j] - (rec[j] + 0.1)).abs() < 1e-12);
        }
        assert_eq!(&absolute.target(step, dt), rec);
    }
    // Past the end the target is the last sample; once it was reached the policy is done.
    assert_eq!(&absolute.target(400, dt), &recording.q_rad[149]);
    let mut p = ReplayPolicy::new(&recording, ReplayMode::Absolute, &start).unwrap();
    let frame = geotask_sim::raster::RgbFrame {
        width: 4,
        height: 4,
        rgb: vec![0; 48],
    };
    let mut commands = 0;
    while p.command(&frame, &start, dt).unwrap().is_some() {
        commands += 1;
    }
    assert_eq!(commands, 149);
    assert!(ReplayPolicy::new(&recording, ReplayMode::Absolute, &start[..6]).is_err());
}

#[test]
fn replay_never_commands_past_the_speed_or_position_limits() {
    let config = replay_config(StartProtocol::Taught, ReplayMode::Relative);
    let recording = Recording::load(demo()).unwrap();
    // Four times faster than recorded, and joint 2 pushed 3 rad on (its limits are +-2.41).
    let mut fast = recording.clone();
    for (t, q) in fast.times_secs.iter_mut().zip(fast.q_rad.iter_mut()) {
        *t /= 4.0;
        q[1] += 12.0 * *t / recording.duration_secs();
    }
    let data = PolicyData::Replay(fast, ReplayMode::Relative);
    let r = run_trial(&config, 0, None, Some(&data), &mut |_| Ok(())).unwrap();
    assert_eq!(
        (
            r.speed_violations,
            r.limit_violations,
            r.non_finite_commands
        ),
        (0, 0, 0)
    );
    assert!(!r.limit_violated && r.max_joint_speed <= 0.8727 + 1e-9);
    assert!(!r.success);
}

#[test]
fn the_settings_refuse_what_a_baseline_cannot_use() {
    let mut c = replay_config(StartProtocol::RowSpace, ReplayMode::Relative);
    c.validate().unwrap();
    c.demo = None;
    assert!(c.validate().is_err());
    let mut c = ServoConfig::new(TASK, ProviderKind::Oracle);
    c.start = StartProtocol::Taught;
    assert!(c.validate().is_err());
    let mut c = replay_config(StartProtocol::RowSpace, ReplayMode::Relative);
    c.faults.noise_px = 1.0;
    assert!(c.validate().is_err());
    let c = ServoConfig::new(TASK, ProviderKind::Bc);
    assert!(c.validate().is_err(), "bc needs its run");
    let mut other = replay_config(StartProtocol::RowSpace, ReplayMode::Relative);
    other.task = TaskName::Hammering;
    assert!(PolicyData::load(&other).is_err(), "a demo of another task");
}

#[test]
fn a_behaviour_cloning_run_drives_a_trial_within_the_limits() {
    use geotask_trainers::bc::{BcRunConfig, BcTarget, BcTrainConfig, train_bc_run};
    let run = std::env::temp_dir().join(format!("geotask-baseline-bc-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&run);
    let mut bc = BcRunConfig::new(
        BcTarget::Position,
        geotask_taskfn::BcConfig {
            input_width: 24,
            input_height: 16,
            channels: [4, 8, 8, 8],
            hidden: 16,
            ..geotask_taskfn::BcConfig::default()
        },
        BcTrainConfig {
            epochs: 1,
            validation_demos: 0,
            ..BcTrainConfig::default()
        },
    );
    bc.training.batch = 50;
    let dir = geotask_trainers::run::RunDir::new(&run);
    let report = train_bc_run(
        &bc,
        &[demo().clone()],
        &dir,
        false,
        false,
        geotask_taskfn::DeviceChoice::Flex,
    )
    .unwrap();
    assert_eq!((report.videos, report.frames), (1, 150));
    assert_eq!(dir.algo().unwrap(), geotask_trainers::run::Algo::Bc);
    let mut config = ServoConfig::new(TASK, ProviderKind::Bc);
    config.trials = 1;
    config.image_width_px = 160;
    config.max_steps = 30;
    config.models = vec![run.clone()];
    config.validate().unwrap();
    let data = PolicyData::load(&config).unwrap().unwrap();
    let r = run_trial(&config, 0, None, Some(&data), &mut |_| Ok(())).unwrap();
    assert_eq!(r.steps, 30);
    assert_eq!((r.speed_violations, r.limit_violations), (0, 0));
    assert!(r.max_joint_speed > 0.0, "the arm moved");
    std::fs::remove_dir_all(run).unwrap();
}
