//! Ground-truth selections over a video's admissible instances: the share of frames a
//! perfect selector gets right (`reachable`), the uniform selection over the correct
//! instances (the objective's benchmark) and the oracle's per-frame correct sets.
//!
//! Correctness is [`judge`]'s (or [`coincident_pp`]'s); the admissible space is
//! `geotask_geometry`'s, built per frame as the task function builds it.

use geotask_geometry::{AdmissibleParams, AdmissibleSpace, ConstraintKind, ImageSize};
use geotask_sim::truth::{FrameTruth, Tolerances};
use geotask_taskfn::FrameInput;
use geotask_trainers::video::LoadedVideo;

use crate::error::{Error, Result};
use crate::judge::{coincident_pp, judge, truths_of};

/// The share of frames in which at least one admissible instance is correct: the Acc a
/// perfect selector would reach on these candidates. A frame without truth counts as a
/// miss; no frames give 0.
pub fn reachable_share(
    kind: ConstraintKind,
    frames: &[FrameInput],
    truths: &[Option<FrameTruth>],
    size: ImageSize,
    tol: &Tolerances,
    admissible: &AdmissibleParams,
) -> f64 {
    let hits = frames
        .iter()
        .zip(truths)
        .filter(|(frame, truth)| {
            let space =
                AdmissibleSpace::build(kind, frame.points.len(), frame.segments.len(), admissible);
            truth.as_ref().is_some_and(|truth| {
                space
                    .pairs()
                    .iter()
                    .any(|&p| judge(kind, frame, truth, size, tol, p))
            })
        })
        .count();
    hits as f64 / frames.len().max(1) as f64
}

/// Per frame, uniform weights on the instances ground truth calls correct (empty where none).
///
/// With `coincident` (PP only), an instance counts only if its points lie on the *same*
/// alternative `i` of the tool part and of the target part ([`coincident_pp`]): the pairs
/// that coincide at the goal. Plain correctness accepts any alternative with any other,
/// whose distance need not fall to zero.
pub fn truth_weights(
    kind: ConstraintKind,
    frames: &[FrameInput],
    truths: &[Option<FrameTruth>],
    size: ImageSize,
    tol: &Tolerances,
    admissible: &AdmissibleParams,
    coincident: bool,
) -> Vec<Vec<f64>> {
    frames
        .iter()
        .zip(truths)
        .map(|(frame, truth)| {
            let space =
                AdmissibleSpace::build(kind, frame.points.len(), frame.segments.len(), admissible);
            let hits: Vec<bool> = space
                .pairs()
                .iter()
                .map(|&p| {
                    truth.as_ref().is_some_and(|truth| {
                        if coincident {
                            coincident_pp(frame, truth, size, tol, p)
                        } else {
                            judge(kind, frame, truth, size, tol, p)
                        }
                    })
                })
                .collect();
            let k = hits.iter().filter(|&&h| h).count();
            if k == 0 {
                Vec::new()
            } else {
                hits.iter()
                    .map(|&h| if h { 1.0 / k as f64 } else { 0.0 })
                    .collect()
            }
        })
        .collect()
}

/// Per frame of a loaded video, the admissible instances the simulator's ground truth calls
/// correct (Acc's judgement): the oracle diagnostic's `Demo::truth`.
///
/// # Errors
/// [`Error::MissingTruth`] when no frame carries ground truth; a geometry or sim error for
/// a frame size of zero.
pub fn oracle_truth(
    v: &LoadedVideo,
    kind: ConstraintKind,
    admissible: &AdmissibleParams,
) -> Result<Vec<Vec<usize>>> {
    let truths = truths_of(v);
    if !truths.iter().any(Option::is_some) {
        return Err(Error::MissingTruth {
            path: v.path.clone(),
            detail: "the video carries no simulator ground truth",
        });
    }
    let size = ImageSize::new(v.size.0, v.size.1)?;
    let tol = Tolerances::for_width(v.size.0)?;
    let weights = truth_weights(kind, &v.demo.frames, &truths, size, &tol, admissible, false);
    Ok(weights
        .iter()
        .map(|w| (0..w.len()).filter(|&j| w[j] > 0.0).collect())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixture::{at, frame, pp, size, truth};

    fn admissible() -> AdmissibleParams {
        AdmissibleParams::new(10, 10).unwrap()
    }

    /// The fixture frame with every keypoint moved far from the parts.
    fn lost() -> FrameInput {
        let mut f = frame();
        for p in &mut f.points {
            *p = at(600.0, 450.0);
        }
        f
    }

    #[test]
    fn reachable_counts_frames_with_a_correct_instance() {
        let (tol, kind) = (Tolerances::default(), ConstraintKind::PointToPoint);
        let t = Some(truth(vec![pp()]));
        let frames = [frame(), lost(), frame(), frame()];
        let truths = [t.clone(), t.clone(), None, t];
        let share = reachable_share(kind, &frames, &truths, size(), &tol, &admissible());
        assert_eq!(share, 0.5, "frame 1 has no correct pair, frame 2 no truth");
        assert_eq!(
            reachable_share(kind, &[], &[], size(), &tol, &admissible()),
            0.0
        );
    }

    #[test]
    fn truth_weights_are_uniform_on_the_correct_instances() {
        let (tol, kind) = (Tolerances::default(), ConstraintKind::PointToPoint);
        let frames = [frame(), lost()];
        let truths = [Some(truth(vec![pp()])), Some(truth(vec![pp()]))];
        let space = AdmissibleSpace::build(kind, 5, 3, &admissible());
        let index = |pair: [u16; 2]| space.pairs().iter().position(|&p| p == pair).unwrap();
        // Tool keypoints 0, 3 with target keypoints 1, 4: four correct, two coincident.
        let w = truth_weights(kind, &frames, &truths, size(), &tol, &admissible(), false);
        assert_eq!(w[0].len(), space.len());
        for pair in [[0, 1], [0, 4], [1, 3], [3, 4]] {
            assert_eq!(w[0][index(pair)], 0.25, "{pair:?}");
        }
        assert_eq!(w[0].iter().sum::<f64>(), 1.0);
        assert!(w[1].is_empty(), "no correct instance: no weights");
        let c = truth_weights(kind, &frames, &truths, size(), &tol, &admissible(), true);
        assert_eq!(c[0][index([0, 1])], 0.5);
        assert_eq!(c[0][index([3, 4])], 0.5);
        assert_eq!(c[0][index([0, 4])], 0.0);
    }

    #[test]
    fn the_oracle_lists_the_correct_instances_and_needs_truth() {
        let kind = ConstraintKind::PointToPoint;
        let mut v = LoadedVideo {
            path: "v.mcap".into(),
            demo: geotask_trainers::Demo {
                name: "v".into(),
                frames: vec![frame(), lost()],
                matches: Vec::new(),
                truth: Vec::new(),
            },
            truth: vec![None, None],
            size: (640, 480),
            cached: false,
        };
        assert!(matches!(
            oracle_truth(&v, kind, &admissible()),
            Err(Error::MissingTruth { .. })
        ));
        let t = serde_json::to_value(truth(vec![pp()])).unwrap();
        v.truth = vec![Some(t.clone()), Some(t)];
        let sets = oracle_truth(&v, kind, &admissible()).unwrap();
        let space = AdmissibleSpace::build(kind, 5, 3, &admissible());
        let pairs: Vec<[u16; 2]> = sets[0].iter().map(|&j| space.pairs()[j]).collect();
        assert_eq!(pairs.len(), 4);
        assert!(pairs.contains(&[0, 1]) && pairs.contains(&[3, 4]));
        assert!(sets[1].is_empty());
    }
}
