//! Criterion benchmark: the learned closed loop's per-frame work at 640x480 without
//! rendering (issue "learned closed loop": >= 30 Hz on one core) — detection + ranking of a
//! frame, a tracking-only frame of the long/short-term tracker, and the loop's average frame
//! (the tracker with its default re-ranking every 10 frames, the task error, one UVS step).
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use geotask_geometry::ImageSize;
use geotask_sim::raster::RgbFrame;
use geotask_sim::task::TaskName;
use geotask_sim::video::RobotScene;
use geotask_sim::world::WorldConfig;
use geotask_system::device::Arm;
use geotask_system::learned::{LearnedModels, frame_gray};
use geotask_system::lstt::{LearnedTracker, LsttParams};
use geotask_system::provider::task_from_points;
use geotask_uvs::{Observation, UvsController, UvsParams};
use nalgebra::Isometry3;
use std::hint::black_box;
use std::path::Path;

/// Ten frames of the insertion scene at 640x480 with the arm moving a little between them.
fn frames() -> (Vec<RgbFrame>, Vec<Vec<f64>>) {
    let config = WorldConfig::new(TaskName::Insertion);
    let mut scene = RobotScene::new(config, Isometry3::identity()).unwrap();
    let goal = scene.world.task.goal_pose(&scene.world.world_from_target);
    let q_goal = scene.configuration_for(&goal, 0).unwrap();
    let mut frames = Vec::new();
    let mut qs = Vec::new();
    for k in 0..10 {
        let mut q = q_goal.clone();
        q[0] += 0.15 - 0.004 * f64::from(k);
        q[1] -= 0.1 - 0.003 * f64::from(k);
        let (frame, _truth) = scene.render(&q).unwrap();
        frames.push(frame);
        qs.push(q);
    }
    (frames, qs)
}

fn bench(c: &mut Criterion) {
    let run = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/runs/insertion-pp-deep");
    let specs = geotask_sim::task::TaskScene::new(TaskName::Insertion, Default::default(), 0)
        .unwrap()
        .constraints;
    let models = LearnedModels::load(&[run], &specs).unwrap();
    let (frames, qs) = frames();
    let model = &models.constraints[0];

    c.bench_function("learned_detect_rank_640", |b| {
        b.iter(|| {
            let gray = frame_gray(black_box(&frames[0])).unwrap();
            let d = model.detect(&gray, None).unwrap();
            black_box(model.rank(&d).unwrap())
        })
    });

    let tracking_only = LsttParams {
        probe: false,
        rerank_period_frames: usize::MAX,
        ..LsttParams::default()
    };
    let mut tracker = LearnedTracker::new(tracking_only, &models, 640).unwrap();
    tracker.step(&models, &frames[0]).unwrap();
    let mut k = 0;
    c.bench_function("lstt_track_frame_640", |b| {
        b.iter(|| {
            k = (k + 1) % frames.len();
            black_box(tracker.step(&models, &frames[k]).unwrap())
        })
    });

    // The loop's average frame: default re-ranking (every 10th frame), error, controller.
    let servoed = [specs[0].clone()];
    let size = ImageSize::new(640, 480).unwrap();
    let arm = geotask_kinova::SimArm::new(
        geotask_kinova::gen3().unwrap(),
        &qs[0],
        geotask_kinova::SimArmConfig::default(),
    )
    .unwrap();
    let mut controller =
        UvsController::new(UvsParams::new(vec![0, 1]), Arm::limits(&arm).unwrap()).unwrap();
    let defaults = LsttParams {
        probe: false,
        ..LsttParams::default()
    };
    let mut tracker = LearnedTracker::new(defaults, &models, 640).unwrap();
    c.bench_function("learned_loop_10_frames_640", |b| {
        b.iter(|| {
            for (frame, q) in frames.iter().zip(&qs) {
                let out = tracker.step(&models, frame).unwrap();
                let error = out.points_px.map(|p| {
                    task_from_points(&servoed, &p, size)
                        .unwrap()
                        .error()
                        .unwrap()
                });
                black_box(
                    controller
                        .step(Observation {
                            q_rad: q,
                            value: error.as_deref(),
                        })
                        .unwrap(),
                );
            }
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
