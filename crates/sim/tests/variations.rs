//! Table 3.2's seven variations: each is seeded (same seed, same bytes), changes the image
//! against the plain world, keeps the task's ground-truth points where it must not move
//! them, and `change-target-*` moves the target by exactly 45 / 75 mm and 20 / 40 degrees.

#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use geotask_sim::camera::Intrinsics;
use geotask_sim::raster::RgbFrame;
use geotask_sim::task::{Body, TaskName};
use geotask_sim::truth::FrameTruth;
use geotask_sim::variation::Variation;
use geotask_sim::world::{FrameState, Holder, World, WorldConfig};
use nalgebra::{Isometry3, Vector3};

fn config(task: TaskName, variation: Option<Variation>, seed: u64) -> WorldConfig {
    let mut c = WorldConfig::new(task);
    c.intrinsics = Intrinsics::new(320, 240, 262.5, 262.5, 159.5, 119.5).unwrap();
    c.variation = variation;
    c.seed = seed;
    c
}

/// The tool `lift_m` above its goal, held by the hand.
fn render(world: &mut World, lift_m: f64) -> (RgbFrame, FrameTruth) {
    render_held(world, lift_m, Holder::Hand)
}

/// The tool `lift_m` above its goal, held by `holder`.
fn render_held(world: &mut World, lift_m: f64, holder: Holder) -> (RgbFrame, FrameTruth) {
    let goal = world.task.goal_pose(&world.world_from_target);
    let state = FrameState {
        frame_index: 3,
        time_secs: 0.1,
        world_from_tool: Isometry3::translation(0.0, 0.0, lift_m) * goal,
        holder,
        world_from_occluder: None,
        spotlight_on: false,
    };
    world.render(&state).unwrap()
}

fn changed_pixels(a: &RgbFrame, b: &RgbFrame) -> usize {
    a.rgb
        .chunks_exact(3)
        .zip(b.rgb.chunks_exact(3))
        .filter(|(p, q)| p.iter().zip(q.iter()).any(|(x, y)| x.abs_diff(*y) > 30))
        .count()
}

#[test]
fn table_3_2_variations_are_seeded_and_change_the_image() {
    // The tool floats (no hand), so the small plug's sticker is not behind the fingers.
    let shot = |c: WorldConfig| render_held(&mut World::new(c).unwrap(), 0.04, Holder::None);
    for task in [TaskName::StackBlocks, TaskName::PlugIn] {
        let (plain, _) = shot(config(task, None, 3));
        for v in Variation::TABLE_3_2 {
            let (a, ta) = shot(config(task, Some(v), 3));
            let (b, tb) = shot(config(task, Some(v), 3));
            assert_eq!(a, b, "{task} {v}: same seed, other bytes");
            assert_eq!(
                serde_json::to_string(&ta).unwrap(),
                serde_json::to_string(&tb).unwrap()
            );
            let changed = changed_pixels(&plain, &a);
            assert!(
                changed > 80,
                "{task} {v}: only {changed} pixels differ from the plain world"
            );
        }
    }
}

#[test]
fn table_3_2_variations_but_change_target_keep_the_truth() {
    for task in [TaskName::StackBlocks, TaskName::PlugIn, TaskName::Hammering] {
        for seed in [0, 5] {
            let (_, plain) = render(&mut World::new(config(task, None, seed)).unwrap(), 0.04);
            for v in Variation::TABLE_3_2 {
                if v.target_change().is_some() {
                    continue;
                }
                let (_, t) = render(&mut World::new(config(task, Some(v), seed)).unwrap(), 0.04);
                assert_eq!(t.points.len(), plain.points.len());
                for (p, q) in t.points.iter().zip(&plain.points) {
                    assert_eq!((&p.part, p.index), (&q.part, q.index));
                    assert_eq!((p.u_px, p.v_px, p.depth_m), (q.u_px, q.v_px, q.depth_m));
                    assert_eq!(
                        p.visible, q.visible,
                        "{task} seed {seed} {v}: {} {} visibility changed",
                        p.part, p.index
                    );
                }
                assert_eq!(t.world_from_target, plain.world_from_target);
                assert_eq!(t.position_error_m, plain.position_error_m);
            }
        }
    }
}

#[test]
fn change_target_moves_the_target_by_exactly_the_table_3_2_amounts() {
    for (v, dist_m, turn_deg) in [
        (Variation::ChangeTarget1, 0.045, 20.0f64),
        (Variation::ChangeTarget2, 0.075, 40.0),
    ] {
        let mut headings = Vec::new();
        for seed in 0..8 {
            for task in [TaskName::StackBlocks, TaskName::PlugIn] {
                let nominal = World::new(config(task, None, seed))
                    .unwrap()
                    .world_from_target;
                let mut world = World::new(config(task, Some(v), seed)).unwrap();
                let moved = world.world_from_target;
                let d = moved.translation.vector - nominal.translation.vector;
                assert!((d.xy().norm() - dist_m).abs() < 1e-12, "{task} {v}: {d}");
                assert!(d.z.abs() < 1e-12);
                let turn = moved.rotation * nominal.rotation.inverse();
                assert!((turn.angle() - turn_deg.to_radians()).abs() < 1e-9);
                let axis = turn.axis().unwrap();
                assert!(
                    axis.cross(&Vector3::z()).norm() < 1e-9,
                    "turn about {axis:?}"
                );
                headings.push(d.y.atan2(d.x));
                // Still in view and solvable: the goal condition holds at the goal, and with
                // the tool 12 cm above it every target point is seen.
                let (_, truth) = render(&mut world, 0.0);
                assert!(truth.success, "{task} {v} seed {seed}");
                let (_, truth) = render(&mut world, 0.12);
                for p in truth.points.iter().filter(|p| p.body == Body::Target) {
                    assert!(p.visible, "{task} {v} seed {seed}: {} {}", p.part, p.index);
                }
            }
        }
        // The direction comes from the seed.
        headings.sort_by(f64::total_cmp);
        headings.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
        assert!(headings.len() >= 6, "{v}: {headings:?}");
    }
}

#[test]
fn target_occlusion_hides_a_face_of_the_target_but_not_its_points() {
    // Plug-in 6-DOF: the card before the socket hides the lower part of its front edges
    // (the truth says so) and none of its corners.
    let mut hidden = 0;
    for seed in 0..4 {
        let task = TaskName::PlugIn6Dof;
        let (_, plain) = render(&mut World::new(config(task, None, seed)).unwrap(), 0.04);
        let (_, t) = render(
            &mut World::new(config(task, Some(Variation::TargetOcclusion), seed)).unwrap(),
            0.04,
        );
        let seen = |t: &FrameTruth| -> f64 {
            t.segments
                .iter()
                .filter(|s| s.part == "socket-edge")
                .map(|s| s.visible_fraction)
                .sum()
        };
        assert!(seen(&t) <= seen(&plain) + 1e-12);
        if seen(&t) < seen(&plain) - 0.2 {
            hidden += 1;
        }
        for (p, q) in t.points.iter().zip(&plain.points) {
            assert_eq!(p.visible, q.visible, "seed {seed}: {} {}", p.part, p.index);
        }
    }
    assert!(
        hidden >= 3,
        "the card hid socket edges in {hidden} of 4 worlds"
    );
}

#[test]
fn every_task_builds_every_table_3_2_variation() {
    for task in TaskName::ALL {
        for v in Variation::TABLE_3_2 {
            let mut world = World::new(config(task, Some(v), 1)).unwrap();
            let (_, truth) = render(&mut world, 0.0);
            assert!(truth.success, "{task} {v}");
            let (_, truth) = render(&mut world, 0.12);
            assert!(
                truth
                    .points
                    .iter()
                    .any(|p| p.body == Body::Target && p.visible),
                "{task} {v}: no target point in sight"
            );
        }
    }
}

#[test]
fn the_closed_loop_scene_carries_the_table_3_2_variations() {
    use geotask_sim::video::RobotScene;
    let scene = |v: Option<Variation>| {
        let mut s =
            RobotScene::new(config(TaskName::StackBlocks, v, 2), Isometry3::identity()).unwrap();
        let goal = s.world.task.goal_pose(&s.world.world_from_target);
        let q = s
            .configuration_for(&(Isometry3::translation(0.0, 0.0, 0.06) * goal), 2)
            .unwrap();
        s.render_step(&q, 20).unwrap()
    };
    let (plain, plain_truth) = scene(None);
    for v in Variation::TABLE_3_2 {
        let (frame, truth) = scene(Some(v));
        // The gripper's finger covers the middle of the block's sticker (54 pixels of it
        // show at 320x240); everything else changes hundreds of pixels or more.
        let changed = changed_pixels(&plain, &frame);
        assert!(
            changed > 40,
            "{v}: the arm's view is unchanged ({changed} pixels)"
        );
        if v.target_change().is_none() {
            for (p, q) in truth.points.iter().zip(&plain_truth.points) {
                assert_eq!(
                    (p.u_px, p.v_px, p.visible),
                    (q.u_px, q.v_px, q.visible),
                    "{v}"
                );
            }
        }
    }
}
