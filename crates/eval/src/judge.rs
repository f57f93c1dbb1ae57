//! The judge (thesis 5.5, Table 5.1's Acc): whether an instance the task function selects
//! is correct by the frame's simulator ground truth.
//!
//! The rule for one keypoint or segment is the sim crate's ([`Tolerances`]); this module
//! applies it to an instance: PP and LL accept either order of the pair, PL takes the pair
//! as `[keypoint, segment]`. It does not rank, train or read videos.

use geotask_geometry::{ConstraintKind, ImageSize, Point};
use geotask_sim::task::ConstraintSpec;
use geotask_sim::truth::{FrameTruth, Tolerances};
use geotask_taskfn::FrameInput;
use geotask_trainers::video::LoadedVideo;

fn px(size: ImageSize, p: Point) -> [f64; 2] {
    let (u, v) = size.to_pixels(p);
    [u, v]
}

/// Each frame's ground truth, parsed (`None` where a frame has none or it does not parse).
pub fn truths_of(v: &LoadedVideo) -> Vec<Option<FrameTruth>> {
    v.truth
        .iter()
        .map(|t| {
            t.as_ref()
                .and_then(|j| serde_json::from_value(j.clone()).ok())
        })
        .collect()
}

/// Whether instance `pair` of `frame` is correct by the frame's ground truth, for the
/// frame's first constraint of type `kind`.
///
/// `pair` indexes `frame.points` (PP), `frame.segments` (LL) or is `[keypoint, segment]`
/// (PL); `size` is the image the normalised coordinates refer to. False when the truth has
/// no constraint of that type or an index is out of range.
pub fn judge(
    kind: ConstraintKind,
    frame: &FrameInput,
    truth: &FrameTruth,
    size: ImageSize,
    tol: &Tolerances,
    pair: [u16; 2],
) -> bool {
    let [a, b] = pair.map(usize::from);
    let Some(index) = truth.constraints.iter().position(|c| c.spec.kind() == kind) else {
        return false;
    };
    let point = |i: usize| frame.points.get(i).map(|&p| px(size, p));
    let ends = |k: usize| {
        frame
            .segments
            .get(k)
            .map(|s| [px(size, s[0]), px(size, s[1])])
    };
    let points: Option<Vec<[f64; 2]>> = match kind {
        ConstraintKind::PointToPoint => point(a).zip(point(b)).map(|(p, q)| vec![p, q]),
        ConstraintKind::PointToLine => point(a).zip(ends(b)).map(|(p, s)| vec![p, s[0], s[1]]),
        ConstraintKind::LineToLine => ends(a)
            .zip(ends(b))
            .map(|(s, t)| vec![s[0], s[1], t[0], t[1]]),
    };
    points.is_some_and(|p| tol.constraint_correct(truth, index, &p))
}

/// Whether PP instance `pair` joins alternative `i` of the tool part to alternative `i` of
/// the target part (either order), both visible and within the keypoint radius: the pairs
/// that coincide at the goal (corner `i` of the block onto corner `i` of the marker). Plain
/// correctness ([`judge`]) accepts any alternative with any other. False without a PP
/// constraint or with an index out of range.
pub fn coincident_pp(
    frame: &FrameInput,
    truth: &FrameTruth,
    size: ImageSize,
    tol: &Tolerances,
    pair: [u16; 2],
) -> bool {
    let Some((tool, target)) = truth.constraints.iter().find_map(|c| match &c.spec {
        ConstraintSpec::PointToPoint { tool, target } => Some((tool, target)),
        _ => None,
    }) else {
        return false;
    };
    let px = |i: u16| frame.points.get(usize::from(i)).map(|&p| size.to_pixels(p));
    let (Some(a), Some(b)) = (px(pair[0]), px(pair[1])) else {
        return false;
    };
    let near = |part: &str, i: usize, (u, v): (f64, f64)| {
        truth.points.iter().any(|p| {
            p.part == part
                && p.index == i
                && p.visible
                && (p.u_px - u).hypot(p.v_px - v) <= tol.keypoint_radius_px
        })
    };
    let alternatives = truth.points.iter().filter(|p| &p.part == tool).count();
    (0..alternatives).any(|i| {
        (near(tool, i, a) && near(target, i, b)) || (near(tool, i, b) && near(target, i, a))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixture::{at, frame, ll, pl, pp, size, truth};

    #[test]
    fn a_correct_pp_pair_is_correct_in_either_order() {
        let (f, t, tol) = (frame(), truth(vec![pp()]), Tolerances::default());
        let j = |pair| judge(ConstraintKind::PointToPoint, &f, &t, size(), &tol, pair);
        assert!(j([0, 1]));
        assert!(j([1, 0]));
        // Another alternative of each part is as correct (thesis 6.5).
        assert!(j([3, 4]) && j([0, 4]));
        assert!(!j([0, 2]), "a keypoint far from the target");
        assert!(!j([0, 3]), "two tool keypoints");
        assert!(!j([0, 0]));
    }

    #[test]
    fn the_keypoint_radius_decides() {
        let tol = Tolerances::default();
        let t = truth(vec![pp()]);
        // The tool's keypoint 0 sits at (102, 101), the truth at (100, 100); move it along u.
        for (u, correct) in [(100.0 + 11.9, true), (100.0 + 12.1, false)] {
            let mut f = frame();
            f.points[0] = at(u, 100.0);
            assert_eq!(
                judge(ConstraintKind::PointToPoint, &f, &t, size(), &tol, [0, 1]),
                correct,
                "u = {u}"
            );
        }
    }

    #[test]
    fn an_invisible_alternative_does_not_count() {
        let tol = Tolerances::default();
        let mut t = truth(vec![pp()]);
        for p in &mut t.points {
            if p.part == "target-corner" && p.index == 0 {
                p.visible = false;
            }
        }
        let f = frame();
        assert!(!judge(
            ConstraintKind::PointToPoint,
            &f,
            &t,
            size(),
            &tol,
            [0, 1]
        ));
        assert!(judge(
            ConstraintKind::PointToPoint,
            &f,
            &t,
            size(),
            &tol,
            [0, 4]
        ));
    }

    #[test]
    fn pl_takes_a_keypoint_then_a_segment() {
        let (f, t, tol) = (frame(), truth(vec![pl()]), Tolerances::default());
        let j = |pair| judge(ConstraintKind::PointToLine, &f, &t, size(), &tol, pair);
        assert!(j([0, 1]), "tool corner on the target edge");
        assert!(!j([2, 1]), "a keypoint off the tool");
        assert!(!j([0, 0]), "the tool's edge is not the target edge");
        assert!(!j([0, 2]), "a crossing segment");
    }

    #[test]
    fn ll_is_correct_in_either_order() {
        let (f, t, tol) = (frame(), truth(vec![ll()]), Tolerances::default());
        let j = |pair| judge(ConstraintKind::LineToLine, &f, &t, size(), &tol, pair);
        assert!(j([0, 1]) && j([1, 0]));
        assert!(!j([0, 2]) && !j([2, 1]));
    }

    #[test]
    fn a_frame_without_the_constraint_type_is_never_correct() {
        let (f, tol) = (frame(), Tolerances::default());
        let t = truth(vec![pp()]);
        assert!(!judge(
            ConstraintKind::LineToLine,
            &f,
            &t,
            size(),
            &tol,
            [0, 1]
        ));
        assert!(!judge(
            ConstraintKind::PointToLine,
            &f,
            &t,
            size(),
            &tol,
            [0, 1]
        ));
        let t = truth(vec![ll()]);
        assert!(!judge(
            ConstraintKind::PointToPoint,
            &f,
            &t,
            size(),
            &tol,
            [0, 1]
        ));
        assert!(!coincident_pp(&f, &t, size(), &tol, [0, 1]));
    }

    #[test]
    fn the_first_constraint_of_the_type_is_judged() {
        let (f, tol) = (frame(), Tolerances::default());
        // PP then LL, as insertion and hammering declare them.
        let t = truth(vec![pp(), ll()]);
        assert!(judge(
            ConstraintKind::PointToPoint,
            &f,
            &t,
            size(),
            &tol,
            [0, 1]
        ));
        assert!(judge(
            ConstraintKind::LineToLine,
            &f,
            &t,
            size(),
            &tol,
            [0, 1]
        ));
    }

    #[test]
    fn indices_out_of_range_are_wrong_not_a_panic() {
        let tol = Tolerances::default();
        let f = frame();
        for (kind, spec) in [
            (ConstraintKind::PointToPoint, pp()),
            (ConstraintKind::PointToLine, pl()),
            (ConstraintKind::LineToLine, ll()),
        ] {
            let t = truth(vec![spec]);
            for pair in [[0, 99], [99, 0], [u16::MAX, u16::MAX]] {
                assert!(
                    !judge(kind, &f, &t, size(), &tol, pair),
                    "{kind:?} {pair:?}"
                );
            }
        }
        let t = truth(vec![pp()]);
        assert!(!coincident_pp(&f, &t, size(), &tol, [0, 99]));
    }

    #[test]
    fn coincident_pairs_join_the_same_alternative() {
        let (f, t, tol) = (frame(), truth(vec![pp()]), Tolerances::default());
        let c = |pair| coincident_pp(&f, &t, size(), &tol, pair);
        assert!(c([0, 1]) && c([1, 0]), "corner 0 onto corner 0");
        assert!(c([3, 4]), "corner 1 onto corner 1");
        assert!(
            !c([0, 4]),
            "corner 0 onto corner 1: correct, not coincident"
        );
        assert!(judge(
            ConstraintKind::PointToPoint,
            &f,
            &t,
            size(),
            &tol,
            [0, 4]
        ));
    }

    #[test]
    fn truth_that_does_not_parse_is_none() {
        let t = truth(vec![pp()]);
        let v = LoadedVideo {
            path: "v.mcap".into(),
            demo: geotask_trainers::Demo {
                name: "v".into(),
                frames: Vec::new(),
                matches: Vec::new(),
                truth: Vec::new(),
            },
            truth: vec![
                Some(serde_json::to_value(&t).unwrap()),
                None,
                Some(serde_json::json!({"schema_version": 1})),
            ],
            size: (640, 480),
            cached: false,
        };
        assert_eq!(truths_of(&v), vec![Some(t), None, None]);
    }
}
