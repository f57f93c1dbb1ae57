//! The to-goal ranking judged by ground truth: whether the instance whose error falls most
//! towards the demo's last frame (`geotask_trainers::data::goal_falls`, the `to-goal` score
//! form) is correct, and where the best correct instance ranks.

use geotask_geometry::{AdmissibleParams, AdmissibleSpace, ConstraintKind, ImageSize};
use geotask_sim::truth::{FrameTruth, Tolerances};
use geotask_trainers::data::Demo;
use geotask_trainers::vgsil::ErrorScale;

use crate::error::Result;
use crate::judge::judge;

/// What [`goal_ranking`] finds on one video.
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
}

/// How [`goal_ranking`] measures an instance's fall.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FallMeasure {
    /// The compared error (with the default log floor).
    pub error: ErrorScale,
    /// Averaged over the horizons (`geotask_trainers::data::horizon_falls`, the `horizons`
    /// score form) instead of to the last frame alone (`goal_falls`, `to-goal`).
    pub horizons: bool,
}

/// Ranks every frame's instances by their fall as `measure` says: see [`GoalRanking`]. Frames without truth, and those `goal_falls` skips (the
/// last), are not judged. Precondition: `truths[t]` belongs to frame `t`.
///
/// # Errors
/// The trainers crate's, if the falls cannot be computed.
pub fn goal_ranking(
    demo: &Demo,
    truths: &[Option<FrameTruth>],
    kind: ConstraintKind,
    measure: FallMeasure,
    size: ImageSize,
    tol: &Tolerances,
    admissible: &AdmissibleParams,
) -> Result<GoalRanking> {
    let FallMeasure { error, horizons } = measure;
    let floor = geotask_trainers::VgsIlParams::default().log_floor;
    let (mut top, mut top5, mut frames, mut pct_sum, mut with_correct) =
        (0usize, 0usize, 0usize, 0.0, 0usize);
    for (t, (frame, truth)) in demo.frames.iter().zip(truths).enumerate() {
        let Some(truth) = truth else { continue };
        let space =
            AdmissibleSpace::build(kind, frame.points.len(), frame.segments.len(), admissible);
        let scale = |n| error.apply(n, floor);
        let falls = if horizons {
            geotask_trainers::data::horizon_falls(demo, t, &space, scale)?
        } else {
            geotask_trainers::data::goal_falls(demo, t, &space, scale)?
        };
        let Some(falls) = falls else {
            continue;
        };
        let mut order: Vec<usize> = (0..falls.len()).collect();
        order.sort_by(|&a, &b| falls[b].total_cmp(&falls[a]));
        let correct = |j: usize| {
            space
                .pairs()
                .get(j)
                .is_some_and(|&p| judge(kind, frame, truth, size, tol, p))
        };
        frames += 1;
        top += usize::from(order.first().is_some_and(|&j| correct(j)));
        if let Some(rank) = order.iter().position(|&j| correct(j)) {
            top5 += usize::from(rank < 5);
            pct_sum += rank as f64 / order.len().max(1) as f64;
            with_correct += 1;
        }
    }
    Ok(GoalRanking {
        top1_correct: (frames > 0).then(|| top as f64 / frames as f64),
        top5_correct: (frames > 0).then(|| top5 as f64 / frames as f64),
        best_correct_percentile: (with_correct > 0).then(|| pct_sum / with_correct as f64),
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
        let r = goal_ranking(
            &demo(false),
            &[t.clone(), t.clone(), t],
            ConstraintKind::PointToPoint,
            FallMeasure {
                error: ErrorScale::Log,
                horizons: false,
            },
            size(),
            &Tolerances::default(),
            &admissible,
        )
        .unwrap();
        assert_eq!(r, GoalRanking::default());
    }

    #[test]
    fn a_still_demo_ranks_in_instance_order() {
        // Nothing falls, so the stable sort keeps instance 0 ([0, 1], correct) on top, in
        // the two frames before the last, over the last frame and over the horizons alike.
        let t = Some(truth(vec![pp()]));
        let admissible = AdmissibleParams::new(10, 10).unwrap();
        for horizons in [false, true] {
            let r = goal_ranking(
                &demo(true),
                &[t.clone(), t.clone(), None],
                ConstraintKind::PointToPoint,
                FallMeasure {
                    error: ErrorScale::Linear,
                    horizons,
                },
                size(),
                &Tolerances::default(),
                &admissible,
            )
            .unwrap();
            assert_eq!(r.top1_correct, Some(1.0));
            assert_eq!(r.top5_correct, Some(1.0));
            assert_eq!(r.best_correct_percentile, Some(0.0));
        }
    }
}
