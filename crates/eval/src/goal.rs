//! The to-goal and horizons rankings judged by ground truth: whether the instance whose
//! error falls most towards the demo's last frame (`geotask_trainers::data::goal_falls`, the
//! `to-goal` score form) or over the horizons (`horizon_falls`, `horizons`) is correct, and
//! where the best correct instance ranks.

use geotask_geometry::{AdmissibleParams, AdmissibleSpace, ConstraintKind, ImageSize};
use geotask_sim::truth::{FrameTruth, Tolerances};
use geotask_trainers::data::{Demo, falls_to, horizons, mean_over_horizons};
use geotask_trainers::vgsil::ErrorScale;

use crate::error::Result;
use crate::judge::judge;

/// How many equal parts of the video [`GoalRanking::top1_by_tenth`] splits it into.
pub const TENTHS: usize = 10;

/// What one ranking of [`goal_rankings`] finds on one video.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct GoalRanking {
    /// The share of judged frames whose highest-falling instance is correct (`None` when no
    /// frame could be judged).
    pub top1_correct: Option<f64>,
    /// The share of judged frames with a correct instance among the five highest-falling
    /// (what `--fit top-set` at its default set size can reach).
    pub top5_correct: Option<f64>,
    /// The mean percentile (0 = top) of the best correct instance over the frames that have
    /// one (`None` when none has).
    pub best_correct_percentile: Option<f64>,
    /// [`Self::top1_correct`] over each tenth of the video's frames in order (frame `t` of
    /// `n` in part `10 t / n`): where in the demonstration the ranking goes wrong.
    pub top1_by_tenth: [Option<f64>; TENTHS],
    /// [`Self::top5_correct`] likewise.
    pub top5_by_tenth: [Option<f64>; TENTHS],
}

/// The to-goal ranking and the horizons ranking of one video ([`goal_rankings`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct GoalRankings {
    /// By the fall to the last frame alone (`to-goal`).
    pub goal: GoalRanking,
    /// By the mean fall over the horizons (`horizons`).
    pub horizons: GoalRanking,
}

/// Counts behind one [`GoalRanking`].
#[derive(Default)]
struct Tally {
    top: [usize; TENTHS],
    top5: [usize; TENTHS],
    frames: [usize; TENTHS],
    pct_sum: f64,
    with_correct: usize,
}

impl Tally {
    /// Adds one frame (in part `tenth`) whose instances fell by `falls`.
    fn add(&mut self, tenth: usize, falls: &[f64], correct: impl Fn(usize) -> bool) {
        let mut order: Vec<usize> = (0..falls.len()).collect();
        order.sort_by(|&a, &b| falls[b].total_cmp(&falls[a]));
        self.frames[tenth] += 1;
        self.top[tenth] += usize::from(order.first().is_some_and(|&j| correct(j)));
        if let Some(rank) = order.iter().position(|&j| correct(j)) {
            self.top5[tenth] += usize::from(rank < 5);
            self.pct_sum += rank as f64 / order.len().max(1) as f64;
            self.with_correct += 1;
        }
    }

    fn finish(&self) -> GoalRanking {
        let share = |k: usize, n: usize| (n > 0).then(|| k as f64 / n as f64);
        let frames: usize = self.frames.iter().sum();
        GoalRanking {
            top1_correct: share(self.top.iter().sum(), frames),
            top5_correct: share(self.top5.iter().sum(), frames),
            best_correct_percentile: (self.with_correct > 0)
                .then(|| self.pct_sum / self.with_correct as f64),
            top1_by_tenth: std::array::from_fn(|i| share(self.top[i], self.frames[i])),
            top5_by_tenth: std::array::from_fn(|i| share(self.top5[i], self.frames[i])),
        }
    }
}

/// Ranks every frame's instances by their fall to the last frame and by their mean fall over
/// the horizons (`geotask_trainers::data::horizons`, whose last is the last frame, so one
/// carry per frame serves both), the compared error `error` with the default log floor: see
/// [`GoalRanking`]. Frames without truth, and the last, are not judged. Precondition:
/// `truths[t]` belongs to frame `t`.
///
/// # Errors
/// The trainers crate's, if the falls cannot be computed.
pub fn goal_rankings(
    demo: &Demo,
    truths: &[Option<FrameTruth>],
    kind: ConstraintKind,
    error: ErrorScale,
    size: ImageSize,
    tol: &Tolerances,
    admissible: &AdmissibleParams,
) -> Result<GoalRankings> {
    let floor = geotask_trainers::VgsIlParams::default().log_floor;
    let n = demo.frames.len();
    let last = n.saturating_sub(1);
    let (mut goal, mut over) = (Tally::default(), Tally::default());
    for (t, (frame, truth)) in demo.frames.iter().zip(truths).enumerate() {
        let Some(truth) = truth else { continue };
        let space =
            AdmissibleSpace::build(kind, frame.points.len(), frame.segments.len(), admissible);
        let scale = |n| error.apply(n, floor);
        let Some(per_horizon) = falls_to(demo, t, &space, scale, &horizons(t, last))? else {
            continue;
        };
        let mean = mean_over_horizons(&per_horizon, space.len());
        let correct = |j: usize| {
            space
                .pairs()
                .get(j)
                .is_some_and(|&p| judge(kind, frame, truth, size, tol, p))
        };
        let tenth = (t * TENTHS / n.max(1)).min(TENTHS - 1);
        if let Some(to_goal) = per_horizon.last() {
            goal.add(tenth, to_goal, correct);
        }
        over.add(tenth, &mean, correct);
    }
    Ok(GoalRankings {
        goal: goal.finish(),
        horizons: over.finish(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixture::{frame, pp, size, truth};
    use geotask_trainers::FrameMatches;

    /// Three still copies of the fixture frame; with `flow`, every feature carried in place.
    fn demo(flow: bool) -> Demo {
        let f = frame();
        let matches = FrameMatches {
            keypoints: (0..5u16).map(Some).collect(),
            segments: (0..3u16).map(Some).collect(),
            flow_points: if flow {
                f.points.iter().copied().map(Some).collect()
            } else {
                Vec::new()
            },
            flow_segments: if flow {
                f.segments.iter().copied().map(Some).collect()
            } else {
                Vec::new()
            },
        };
        Demo {
            name: "still".into(),
            frames: vec![f.clone(), f.clone(), f],
            matches: vec![matches.clone(), matches],
            truth: Vec::new(),
        }
    }

    #[test]
    fn without_flow_no_frame_is_judged() {
        let t = Some(truth(vec![pp()]));
        let admissible = AdmissibleParams::new(10, 10).unwrap();
        let r = goal_rankings(
            &demo(false),
            &[t.clone(), t.clone(), t],
            ConstraintKind::PointToPoint,
            ErrorScale::Log,
            size(),
            &Tolerances::default(),
            &admissible,
        )
        .unwrap();
        assert_eq!(r, GoalRankings::default());
    }

    #[test]
    fn a_still_demo_ranks_in_instance_order() {
        // Nothing falls, so the stable sort keeps instance 0 ([0, 1], correct) on top, in
        // the two frames before the last, over the last frame and over the horizons alike.
        let t = Some(truth(vec![pp()]));
        let admissible = AdmissibleParams::new(10, 10).unwrap();
        let both = goal_rankings(
            &demo(true),
            &[t.clone(), t.clone(), None],
            ConstraintKind::PointToPoint,
            ErrorScale::Linear,
            size(),
            &Tolerances::default(),
            &admissible,
        )
        .unwrap();
        for r in [both.goal, both.horizons] {
            assert_eq!(r.top1_correct, Some(1.0));
            assert_eq!(r.top5_correct, Some(1.0));
            assert_eq!(r.best_correct_percentile, Some(0.0));
            // Three frames in ten parts: frames 0 and 1 fall in parts 0 and 3, the others
            // hold no judged frame.
            let judged: Vec<usize> = (0..TENTHS)
                .filter(|&i| r.top1_by_tenth[i].is_some())
                .collect();
            assert_eq!(judged, [0, 3]);
            assert_eq!(r.top5_by_tenth[3], Some(1.0));
        }
    }
}
