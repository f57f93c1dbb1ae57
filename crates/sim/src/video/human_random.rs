//! The `human-random` kind (thesis 5.5.1: Table 5.1 is measured "on videos showing a human
//! performing the same task but with random behaviours"): the hand holds the tool as in a
//! `human` video and moves it about the task's scene at random without doing the task.
//!
//! The tool's *anchor* (the primary tool point of the task's first point constraint: the
//! hammer's face centre, the block's first bottom corner, the screwdriver's tip ...) blends
//! between a *near* point a few centimetres straight above where it meets the target and a
//! *far* point that wanders through a box above and around the target; a smooth random
//! *reach* in `[0, 1]` sets the blend, so the tool sometimes hovers near the target and
//! sometimes is far from it. Every signal is a sum of two sinusoids with seeded frequencies
//! and phases (as robot-random's joints), so the motion is smooth and the same seed gives the
//! same path. The tool turns about its anchor (a constant random tilt plus a random wobble)
//! and carries the `human` kind's tremor. The near point stays [`NEAR_HEIGHT_M`] above the
//! goal, more than the success tolerance of every task, so the goal condition never holds;
//! folding's flap swings between flat and [`FOLD_MARGIN_RAD`] short of folded.

use std::f64::consts::{PI, TAU};
use std::ops::Range;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::Tremor;
use crate::task::{ConstraintSpec, Motion, TaskScene};
use crate::world::{Variation, World};

/// Height of the near point above the tool's goal point, metres: the closest the anchor
/// comes to where it meets the target (success needs 1 cm, folding 2 cm).
pub const NEAR_HEIGHT_M: f64 = 0.03;

/// The far point's box around the goal point, metres: `x` (sideways) within +-0.15, `y`
/// (depth) in `-0.05..0.10`, `z` (height) in `0.06..0.20`.
pub const FAR_BOX_M: [Range<f64>; 3] = [-0.15..0.15, -0.05..0.10, 0.06..0.20];

/// Folding: the flap turns between flat (0) and this much short of the folded angle
/// (0.45 rad: the flap corner stays 5 cm from the cloth corner and the flap 0.45 rad from
/// face down; success needs 2 cm and 0.3 rad).
pub const FOLD_MARGIN_RAD: f64 = 0.45;

/// A smooth random signal in `[-1, 1]`: two sinusoids (frequencies in Hz, random phases and
/// weights), divided by the sum of their weights.
struct Wave {
    terms: [(f64, f64, f64); 2],
}

impl Wave {
    fn new(rng: &mut ChaCha8Rng, slow_hz: Range<f64>, fast_hz: Range<f64>) -> Self {
        let mut term = |hz: Range<f64>, weight: Range<f64>| {
            (
                rng.random_range(hz),
                rng.random_range(0.0..TAU),
                rng.random_range(weight),
            )
        };
        let slow = term(slow_hz, 0.6..1.0);
        let fast = term(fast_hz, 0.2..0.5);
        Self {
            terms: [slow, fast],
        }
    }

    fn at(&self, t: f64) -> f64 {
        let weights: f64 = self.terms.iter().map(|&(_, _, a)| a).sum();
        self.terms
            .iter()
            .map(|&(f, p, a)| a * (TAU * f * t + p).sin())
            .sum::<f64>()
            / weights
    }

    /// The signal mapped onto `range`.
    fn within(&self, t: f64, range: &Range<f64>) -> f64 {
        range.start + (range.end - range.start) * 0.5 * (1.0 + self.at(t))
    }
}

/// `3s^2 - 2s^3`: lingers at both ends of `[0, 1]`.
fn smoothstep(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * (3.0 - 2.0 * s)
}

/// The tool point that defines the task's position error: the primary alternative of the
/// first point or point-to-line constraint's tool part, in the world at `goal` (the goal
/// translation when a task has none).
fn anchor(task: &TaskScene, goal: &Isometry3<f64>) -> Point3<f64> {
    task.constraints
        .iter()
        .find_map(|c| match c {
            ConstraintSpec::PointToPoint { tool, .. }
            | ConstraintSpec::PointToLine { tool, .. } => task
                .point_part(tool)
                .and_then(|p| p.points_m.first())
                .map(|p| goal * Point3::from(*p)),
            ConstraintSpec::LineToLine { .. } => None,
        })
        .unwrap_or_else(|| Point3::from(goal.translation.vector))
}

/// The sideways swing of the `out-of-view` variation at video phase `phase` (as the `human`
/// kind's: 0.6-0.9 m to one side and 10 cm up, out of the image, during 30-70% of the video).
fn out_of_view_detour(phase: f64, side: f64, reach_m: f64) -> Vector3<f64> {
    let w = if (0.3..0.7).contains(&phase) {
        (PI * (phase - 0.3) / 0.4).sin().powi(2)
    } else {
        0.0
    };
    Vector3::new(side * reach_m, 0.0, 0.1) * w
}

/// The tool poses of a human-random video of `n` frames `dt` apart (module doc).
pub(super) fn human_random_path(
    world: &World,
    n: usize,
    dt: f64,
    variation: Option<Variation>,
    rng: &mut ChaCha8Rng,
) -> Vec<Isometry3<f64>> {
    let task = &world.task;
    let target = world.world_from_target;
    let reach = Wave::new(rng, 0.2..0.45, 0.45..0.9);
    let tremor = Tremor::new(rng);
    match task.motion {
        Motion::Hinge { goal_rad } => {
            let lift = Wave::new(rng, 0.2..0.45, 0.45..0.9);
            let max = (goal_rad - FOLD_MARGIN_RAD).max(0.0);
            (0..n)
                .map(|i| {
                    let t = i as f64 * dt;
                    let angle =
                        (reach.within(t, &(0.0..max)) + 0.05 * tremor.at(0, t)).clamp(0.0, max);
                    let up = (PI * angle / goal_rad).sin().max(0.0);
                    let lift_m = 0.004 + (0.01 + 0.015 * lift.within(t, &(0.0..1.0))) * up;
                    TaskScene::hinge_pose(&target, angle, lift_m)
                })
                .collect()
        }
        Motion::Free { .. } => {
            let far: [Wave; 3] = std::array::from_fn(|_| Wave::new(rng, 0.15..0.4, 0.4..0.9));
            let turn: [Wave; 3] = std::array::from_fn(|_| Wave::new(rng, 0.15..0.4, 0.4..0.9));
            let axis = super::random_axis(rng);
            let tilt = axis * rng.random_range(0.1..0.35);
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let detour_m = rng.random_range(0.6..0.9);
            let out_of_view = variation == Some(Variation::OutOfView);
            let goal = task.goal_pose(&target);
            let c = anchor(task, &goal);
            let anchor_from_goal = Isometry3::from(Translation3::from(-c.coords)) * goal;
            let near = Vector3::new(0.0, 0.0, NEAR_HEIGHT_M);
            let (pos_amp, rot_amp, turn_amp) = (0.004, 0.025, 0.2);
            (0..n)
                .map(|i| {
                    let t = i as f64 * dt;
                    let far_point = Vector3::new(
                        far[0].within(t, &FAR_BOX_M[0]),
                        far[1].within(t, &FAR_BOX_M[1]),
                        far[2].within(t, &FAR_BOX_M[2]),
                    );
                    let rho = smoothstep(0.5 * (1.0 + reach.at(t)));
                    let mut offset = near + (far_point - near) * rho;
                    if out_of_view {
                        offset += out_of_view_detour(i as f64 / n as f64, side, detour_m);
                    }
                    let jitter =
                        Vector3::new(tremor.at(0, t), tremor.at(1, t), tremor.at(2, t)) * pos_amp;
                    let wobble = Vector3::new(
                        turn[0].at(t) * turn_amp + tremor.at(3, t) * rot_amp,
                        turn[1].at(t) * turn_amp + tremor.at(4, t) * rot_amp,
                        turn[2].at(t) * turn_amp + tremor.at(5, t) * rot_amp,
                    );
                    let r = UnitQuaternion::from_scaled_axis(tilt + wobble);
                    Isometry3::from_parts(Translation3::from(c.coords + offset + jitter), r)
                        * anchor_from_goal
                })
                .collect()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use crate::task::TaskName;
    use crate::video::{Video, VideoKind, VideoSpec};
    use crate::world::WorldConfig;

    fn small(task: TaskName, seed: u64) -> WorldConfig {
        let mut c = WorldConfig::new(task);
        c.intrinsics = Intrinsics::new(160, 120, 131.25, 131.25, 79.5, 59.5).unwrap();
        c.seed = seed;
        c
    }

    fn video(config: WorldConfig, frames: u32) -> Video {
        Video::new(VideoSpec {
            frames,
            ..VideoSpec::new(config, VideoKind::HumanRandom)
        })
        .unwrap()
    }

    /// The world position of the tool's anchor in every planned frame.
    fn anchors(v: &Video) -> Vec<Point3<f64>> {
        let goal = v.world.task.goal_pose(&v.world.world_from_target);
        let tool_from_anchor = goal.inverse() * anchor(&v.world.task, &goal);
        (0..v.len())
            .map(|i| v.state(i).unwrap().world_from_tool * tool_from_anchor)
            .collect()
    }

    #[test]
    fn the_kind_is_named_human_random() {
        assert!(VideoKind::ALL.contains(&VideoKind::HumanRandom));
        for kind in VideoKind::ALL {
            assert_eq!(serde_json::to_value(kind).unwrap(), kind.as_str());
        }
        assert_eq!(VideoKind::HumanRandom.as_str(), "human-random");
        #[cfg(feature = "clap")]
        assert_eq!(
            <VideoKind as clap::ValueEnum>::from_str("human-random", false).unwrap(),
            VideoKind::HumanRandom
        );
    }

    #[test]
    fn every_variation_renders() {
        for task in [TaskName::Insertion, TaskName::Folding] {
            for variation in Variation::ALL {
                let mut config = small(task, 3);
                config.variation = Some(variation);
                let mut v = video(config, 20);
                let (_, truth) = v.frame(10).unwrap();
                assert!(!truth.success, "{task} {variation:?}");
            }
        }
    }

    #[test]
    fn same_seed_same_bytes_other_seed_or_kind_other() {
        let frame = |config: WorldConfig, kind: VideoKind| {
            Video::new(VideoSpec {
                frames: 10,
                ..VideoSpec::new(config, kind)
            })
            .unwrap()
            .frame(6)
            .unwrap()
        };
        let (fa, ta) = frame(small(TaskName::Hammering, 4), VideoKind::HumanRandom);
        let (fb, tb) = frame(small(TaskName::Hammering, 4), VideoKind::HumanRandom);
        assert_eq!(fa, fb);
        assert_eq!(
            serde_json::to_string(&ta).unwrap(),
            serde_json::to_string(&tb).unwrap()
        );
        let (fc, _) = frame(small(TaskName::Hammering, 5), VideoKind::HumanRandom);
        let (fd, _) = frame(small(TaskName::Hammering, 4), VideoKind::Human);
        assert_ne!(fa, fc, "another seed, another video");
        assert_ne!(fa, fd, "human-random is not the human video");
    }

    #[test]
    fn every_task_moves_smoothly_near_and_far_and_never_completes() {
        for task in TaskName::ALL {
            for seed in 0..4 {
                let v = video(small(task, seed), 400);
                assert!(v.progress.iter().all(|&p| p == 0.0));
                let target = v.world.world_from_target;
                let errors: Vec<f64> = (0..v.len())
                    .map(|i| {
                        let pose = v.state(i).unwrap().world_from_tool;
                        v.world.task.task_error(&pose, &target).0
                    })
                    .collect();
                let successes = (0..v.len())
                    .filter(|&i| {
                        let pose = v.state(i).unwrap().world_from_tool;
                        v.world.task.is_success(&pose, &target)
                    })
                    .count();
                assert!(
                    successes * 50 <= v.len(),
                    "{task} seed {seed}: the goal holds in {successes}/{} frames",
                    v.len()
                );
                let a = anchors(&v);
                let path: f64 = a.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
                let step = a
                    .windows(2)
                    .map(|w| (w[1] - w[0]).norm())
                    .fold(0.0, f64::max);
                let (lo, hi) = errors
                    .iter()
                    .fold((f64::MAX, 0.0_f64), |(lo, hi), &e| (lo.min(e), hi.max(e)));
                assert!(path > 0.3, "{task} seed {seed}: the tool moves {path:.3} m");
                assert!(
                    step < 0.02,
                    "{task} seed {seed}: a jump of {step:.3} m in one frame"
                );
                assert!(
                    hi - lo > 0.05,
                    "{task} seed {seed}: error only within {lo:.3}..{hi:.3} m"
                );
            }
        }
    }

    #[test]
    fn the_tool_stays_in_view_unless_the_variation_takes_it_out() {
        let in_view = |config: WorldConfig| {
            let v = video(config, 400);
            let cam = &v.world.camera;
            let seen = anchors(&v)
                .iter()
                .filter(|p| {
                    cam.project(p)
                        .is_some_and(|pr| cam.in_image(pr.u_px, pr.v_px))
                })
                .count();
            seen as f64 / v.len() as f64
        };
        for task in TaskName::ALL {
            for seed in 0..3 {
                let share = in_view(small(task, seed));
                assert!(share >= 0.95, "{task} seed {seed}: in view {share:.2}");
            }
        }
        let mut away = small(TaskName::Hammering, 1);
        away.variation = Some(Variation::OutOfView);
        let share = in_view(away);
        assert!(
            (0.5..0.9).contains(&share),
            "out-of-view: in view {share:.2}"
        );
    }

    #[test]
    fn every_frame_has_the_human_kinds_ground_truth() {
        for task in TaskName::ALL {
            let mut v = video(small(task, 2), 8);
            for i in 0..v.len() {
                let (frame, truth) = v.frame(i).unwrap();
                assert_eq!(frame.rgb.len(), 160 * 120 * 3);
                assert_eq!(truth.frame_index as usize, i);
                assert_eq!(truth.task, task.as_str());
                assert!(truth.joint_positions_rad.is_none(), "a hand, not an arm");
                let expected: usize = v.world.task.points.iter().map(|p| p.points_m.len()).sum();
                assert_eq!(truth.points.len(), expected, "{task} frame {i}");
                let edges: usize = v.world.task.edges.iter().map(|e| e.segments_m.len()).sum();
                assert_eq!(truth.segments.len(), edges, "{task} frame {i}");
                assert_eq!(truth.constraints.len(), v.world.task.constraints.len());
                assert!(!truth.success, "{task} frame {i}");
                assert!(
                    truth
                        .points
                        .iter()
                        .any(|p| p.body == crate::task::Body::Tool && p.visible),
                    "{task} frame {i}: no tool point visible"
                );
            }
            assert_eq!(v.metadata()["kind"], "human-random");
        }
    }
}
