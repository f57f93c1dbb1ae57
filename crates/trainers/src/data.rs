//! Training data: a demonstration as a sequence of frames with frame-to-frame feature
//! correspondences, and the instance correspondences GCR needs (thesis 5.4.5; DECISIONS §19).

use std::collections::HashMap;

use geotask_features::correspond;
use geotask_geometry::{AdmissibleSpace, ConstraintKind, Point, Segment};
use geotask_taskfn::FrameInput;

// The correspondence constants live with the correspondence code (features crate).
pub use geotask_features::correspond::{
    CARRY_NEIGHBOURS, CARRY_RADIUS, CARRY_SNAP, FLOW_POINT_RADIUS, FLOW_SEGMENT_RADIUS,
};

/// Which feature of frame `t + 1` each feature of frame `t` is (from tracking or matching);
/// `None` where it was not matched.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct FrameMatches {
    /// Per keypoint of frame `t`.
    pub keypoints: Vec<Option<u16>>,
    /// Per segment of frame `t`.
    pub segments: Vec<Option<u16>>,
    /// Per keypoint of frame `t`: where optical flow (KLT) carried it in frame `t + 1`
    /// (normalised), `None` where the track was lost; empty when not computed.
    #[serde(default)]
    pub flow_points: Vec<Option<geotask_geometry::Point>>,
    /// Per segment of frame `t`: both endpoints carried into frame `t + 1`, `None` if either
    /// was lost; empty when not computed.
    #[serde(default)]
    pub flow_segments: Vec<Option<geotask_geometry::Segment>>,
}

/// Per instance `j` of frame `t` whose features were all carried by optical flow into frame
/// `t + 1` (`flow_points`, `flow_segments`), the instance's error norm there: `(j, ||E_j||)`.
/// Empty when the matches carry no flow.
///
/// # Errors
/// A geometry error if the flowed features do not fit the space.
pub fn flowed_errors(
    space: &AdmissibleSpace,
    frame: &FrameInput,
    matches: &FrameMatches,
) -> crate::Result<Vec<(usize, f64)>> {
    if matches.flow_points.len() != frame.points.len()
        || matches.flow_segments.len() != frame.segments.len()
        || space.is_empty()
    {
        return Ok(Vec::new());
    }
    let points: Vec<geotask_geometry::Point> = frame
        .points
        .iter()
        .zip(&matches.flow_points)
        .map(|(p, f)| f.unwrap_or(*p))
        .collect();
    let segments: Vec<geotask_geometry::Segment> = frame
        .segments
        .iter()
        .zip(&matches.flow_segments)
        .map(|(s, f)| f.unwrap_or(*s))
        .collect();
    let mut norms = vec![0.0; space.len()];
    space.error_norms(&points, &segments, &mut norms)?;
    let kp = |i: u16| {
        matches
            .flow_points
            .get(usize::from(i))
            .is_some_and(Option::is_some)
    };
    let sg = |i: u16| {
        matches
            .flow_segments
            .get(usize::from(i))
            .is_some_and(Option::is_some)
    };
    Ok(space
        .pairs()
        .iter()
        .zip(norms)
        .enumerate()
        .filter(|(_, (pair, _))| {
            let [x, y] = **pair;
            match space.kind() {
                ConstraintKind::PointToPoint => kp(x) && kp(y),
                ConstraintKind::PointToLine => kp(x) && sg(y),
                ConstraintKind::LineToLine => sg(x) && sg(y),
            }
        })
        .map(|(j, (_, n))| (j, n))
        .collect())
}

/// How frame `t`'s features are put in correspondence with frame `t + 1`'s (for GCR, the
/// matched and expected scores, and the tracks of `candidates`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Correspondence {
    /// The features cache's matches: mutual best BRIEF within a spatial gate for
    /// keypoints, the mutual nearest midpoint of a similarly directed segment for segments.
    #[cfg_attr(feature = "clap", value(name = "matching"))]
    Matching,
    /// Optical flow, then the nearest detection: a feature of frame `t` corresponds to the
    /// detection of frame `t + 1` nearest to where KLT carried it, if that is within the
    /// radius and the two are each other's nearest (one-to-one). Keypoints at the task's
    /// parts are re-detected in nearly every frame but look alike to BRIEF (a peg's four
    /// corners), so flow keeps far more of them in correspondence than matching does
    /// (docs/LEARNING.md). The default.
    #[cfg_attr(feature = "clap", value(name = "flow"))]
    #[default]
    Flow,
}

impl FrameMatches {
    /// The correspondences of [`Correspondence::Flow`]: each keypoint and segment of frame
    /// `t` mapped to the detection of `next` (frame `t + 1`) nearest to where optical flow
    /// carried it (one-to-one, within [`FLOW_POINT_RADIUS`] / [`FLOW_SEGMENT_RADIUS`]); a
    /// feature that flow lost keeps its match if that detection is not taken
    /// ([`correspond::reassociate_points`], [`correspond::reassociate_segments`]). The flow
    /// itself is kept. Where no flow was recorded (empty `flow_points` / `flow_segments`, or
    /// lengths that do not fit), the matching's correspondences stay.
    pub fn by_flow(&self, points_t: usize, segments_t: usize, next: &FrameInput) -> Self {
        let mut out = self.clone();
        if self.flow_points.len() == points_t {
            out.keypoints = correspond::reassociate_points(
                &self.flow_points,
                &self.keypoints,
                &next.points,
                FLOW_POINT_RADIUS,
            );
        }
        if self.flow_segments.len() == segments_t {
            out.segments = correspond::reassociate_segments(
                &self.flow_segments,
                &self.segments,
                &next.segments,
                FLOW_SEGMENT_RADIUS,
            );
        }
        out
    }
}

impl Demo {
    /// The consecutive-frame correspondences taken as `how` says (see [`Correspondence`]):
    /// the demo's own matches for `Matching` (borrowed), re-associated by flow for `Flow`.
    /// The flow itself is the same in both.
    pub fn correspondences(&self, how: Correspondence) -> std::borrow::Cow<'_, [FrameMatches]> {
        match how {
            Correspondence::Matching => std::borrow::Cow::Borrowed(&self.matches),
            Correspondence::Flow => std::borrow::Cow::Owned(
                self.matches
                    .iter()
                    .enumerate()
                    .map(
                        |(t, m)| match (self.frames.get(t), self.frames.get(t + 1)) {
                            (Some(a), Some(b)) => m.by_flow(a.points.len(), a.segments.len(), b),
                            _ => m.clone(),
                        },
                    )
                    .collect(),
            ),
        }
    }
}

/// Where frame `from`'s keypoints and segments are in frame `to` (`from <= to`), carried by
/// the recorded optical flow chained frame by frame ([`correspond::Carried`] stepped per
/// transition, a thin adapter over the demo's frames and flow): a position moves by the flow
/// displacement of a tracked feature of the current frame within [`CARRY_SNAP`] of it (its
/// own), else by the median displacement of the [`CARRY_NEIGHBOURS`] nearest tracked
/// features within [`CARRY_RADIUS`], preferring those that moved with it in the previous
/// step; with none near it stays put. Detections need not persist: a point keeps moving
/// with its part while its own corner is lost or occluded (a peg's tip in the hole). Returns `None` if the demo
/// has no flow recorded or `to` is out of range.
pub fn carry(demo: &Demo, from: usize, to: usize) -> Option<(Vec<Point>, Vec<Segment>)> {
    carry_to(demo, from, &[to])?.pop()
}

/// [`carry`] from frame `from` to each of the frames `tos` (increasing, each `>= from`), in
/// one pass: the carried features at each. `None` as for [`carry`].
pub fn carry_to(
    demo: &Demo,
    from: usize,
    tos: &[usize],
) -> Option<Vec<(Vec<Point>, Vec<Segment>)>> {
    let start = demo.frames.get(from)?;
    let last = *tos.last()?;
    if last >= demo.frames.len() || tos.first().is_some_and(|&t| t < from) || !tos.is_sorted() {
        return None;
    }
    let m = start.points.len();
    let mut pos: Vec<Point> = start.points.clone();
    pos.extend(start.segments.iter().flat_map(|s| [s[0], s[1]]));
    let mut pos = correspond::Carried::new(pos);
    let split = |pos: &[Point]| {
        let segments = pos[m..].chunks_exact(2).map(|c| [c[0], c[1]]).collect();
        (pos[..m].to_vec(), segments)
    };
    let mut out = Vec::with_capacity(tos.len());
    let mut next = tos.iter().peekable();
    for u in from..=last {
        while next.next_if(|&&t| t == u).is_some() {
            out.push(split(pos.positions()));
        }
        if u == last {
            break;
        }
        let (frame, flow) = (&demo.frames[u], &demo.matches[u]);
        // Err: this transition has no flow recorded.
        let moves = correspond::displacements(
            &frame.points,
            &flow.flow_points,
            &frame.segments,
            &flow.flow_segments,
        )
        .ok()?;
        pos.step(&moves);
    }
    Some(out)
}

/// The horizons of [`horizon_falls`] from frame `t` of a demo whose last frame is `last`:
/// an eighth, a quarter, a half and all of the way to the last frame (`t + ceil((last - t) /
/// 2^k)`, `k = 3, 2, 1, 0`, repeats dropped).
pub fn horizons(t: usize, last: usize) -> Vec<usize> {
    let mut out: Vec<usize> = Vec::with_capacity(HORIZON_HALVINGS + 1);
    if t >= last {
        return out;
    }
    for k in (0..=HORIZON_HALVINGS).rev() {
        let to = t + (last - t).div_ceil(1 << k);
        if out.last() != Some(&to) {
            out.push(to);
        }
    }
    out
}

/// How many times [`horizons`] halves the way to the last frame.
pub const HORIZON_HALVINGS: usize = 3;

/// Per instance of frame `t`'s admissible `space`, the mean over the [`horizons`] `t'` of
/// its compared error's mean fall per frame from `t` to `t'`, `(scale(E_j(t)) - scale(E_j(t
/// -> t'))) / (t' - t)`, the features carried by [`carry_to`]. Temporal order holds between
/// any two frames of a demonstration, so the task's error falls over every horizon: over
/// the shorter ones the constraint whose error is falling on the way earns (a pair of points
/// on one rigid part, whose carried points only meet where the part slides under an
/// occluding edge near the goal, earns nothing there), over the last one the constraint that
/// closes at the goal does ([`goal_falls`] alone). `None` for the last frame or a demo without
/// flow.
///
/// # Errors
/// A geometry error if the frame's features do not fit the space.
pub fn horizon_falls(
    demo: &Demo,
    t: usize,
    space: &AdmissibleSpace,
    scale: impl Fn(f64) -> f64,
) -> crate::Result<Option<Vec<f64>>> {
    mean_falls(demo, t, space, scale, horizons)
}

/// Per instance of frame `t`'s admissible `space`, the mean fall per frame of its compared
/// error (`scale` of the norm) from frame `t` to the demo's last frame `T`, the instance's
/// features carried there by [`carry`]: `(scale(E_j(t)) - scale(E_j(t -> T))) / (T - t)`.
/// `None` for the last frame or a demo without flow. Each call carries the frame's features
/// through every later frame (`O((T - t) F^2)` for `F` features), so the falls of a whole
/// demo cost time quadratic in its length.
///
/// # Errors
/// A geometry error if the frame's features do not fit the space.
pub fn goal_falls(
    demo: &Demo,
    t: usize,
    space: &AdmissibleSpace,
    scale: impl Fn(f64) -> f64,
) -> crate::Result<Option<Vec<f64>>> {
    mean_falls(demo, t, space, scale, |_, last| vec![last])
}

/// The mean over the frames `tos(t, last)` of every instance's mean fall per frame from `t`
/// to each (the one body of [`goal_falls`] and [`horizon_falls`]).
fn mean_falls(
    demo: &Demo,
    t: usize,
    space: &AdmissibleSpace,
    scale: impl Fn(f64) -> f64,
    tos: impl FnOnce(usize, usize) -> Vec<usize>,
) -> crate::Result<Option<Vec<f64>>> {
    let last = demo.frames.len().saturating_sub(1);
    let Some(per_horizon) = falls_to(demo, t, space, scale, &tos(t, last))? else {
        return Ok(None);
    };
    Ok(Some(mean_over_horizons(&per_horizon, space.len())))
}

/// Per instance, the mean of [`falls_to`]'s falls over its horizons (`n` instances each).
pub fn mean_over_horizons(per_horizon: &[Vec<f64>], n: usize) -> Vec<f64> {
    let k = per_horizon.len().max(1) as f64;
    let mut sum = vec![0.0; n];
    for falls in per_horizon {
        for (m, f) in sum.iter_mut().zip(falls) {
            *m += f;
        }
    }
    sum.into_iter().map(|m| m / k).collect()
}

/// Per frame `to` of `tos` (increasing, each after `t`), per instance of frame `t`'s
/// admissible `space`, the compared error's mean fall per frame from `t` to `to`,
/// `(scale(E_j(t)) - scale(E_j(t -> to))) / (to - t)`, the features carried by one
/// [`carry_to`] pass. `None` for the last frame, an empty or out-of-range `tos`, or a demo
/// without flow.
///
/// # Errors
/// A geometry error if the frame's features do not fit the space.
pub fn falls_to(
    demo: &Demo,
    t: usize,
    space: &AdmissibleSpace,
    scale: impl Fn(f64) -> f64,
    tos: &[usize],
) -> crate::Result<Option<Vec<Vec<f64>>>> {
    let last = demo.frames.len().saturating_sub(1);
    let Some(frame) = demo.frames.get(t).filter(|_| t < last) else {
        return Ok(None);
    };
    if tos.first().is_none_or(|&to| to <= t) {
        return Ok(None);
    }
    let Some(carried) = carry_to(demo, t, tos) else {
        return Ok(None);
    };
    let mut now = vec![0.0; space.len()];
    space.error_norms(&frame.points, &frame.segments, &mut now)?;
    let now: Vec<f64> = now.into_iter().map(&scale).collect();
    let mut there = vec![0.0; space.len()];
    let mut out = Vec::with_capacity(tos.len());
    for (&to, (points, segments)) in tos.iter().zip(&carried) {
        space.error_norms(points, segments, &mut there)?;
        let span = (to - t) as f64;
        out.push(
            there
                .iter()
                .zip(&now)
                .map(|(e, n)| (n - scale(*e)) / span)
                .collect(),
        );
    }
    Ok(Some(out))
}

/// One demonstration video: frames in temporal order and the matches between consecutive
/// frames (`matches[t]` maps frame `t` to frame `t + 1`, so `matches.len() + 1 == frames.len()`).
#[derive(Debug, Clone, PartialEq)]
pub struct Demo {
    /// Name (the file it came from).
    pub name: String,
    /// The frames.
    pub frames: Vec<FrameInput>,
    /// Consecutive-frame matches.
    pub matches: Vec<FrameMatches>,
    /// Per frame, the instances the simulator's ground truth calls correct, for the oracle
    /// diagnostic only (`ScoreForm::Oracle`); empty when unknown, which every learning form
    /// ignores.
    pub truth: Vec<Vec<usize>>,
}

impl Demo {
    /// Checks that there are at least two frames and one match table per transition.
    pub fn validate(&self) -> crate::Result<()> {
        let (frames, name) = (self.frames.len(), &self.name);
        let problem = if frames < 2 {
            Some(format!("{name}: needs at least 2 frames, has {frames}"))
        } else if self.matches.len() + 1 != frames {
            Some(format!(
                "{name}: {frames} frames need {} match tables, got {}",
                frames - 1,
                self.matches.len()
            ))
        } else if !self.truth.is_empty() && self.truth.len() != frames {
            Some(format!(
                "{name}: {frames} frames but ground truth for {}",
                self.truth.len()
            ))
        } else {
            None
        };
        match problem {
            Some(detail) => Err(crate::Error::Invalid {
                what: "demo",
                detail,
            }),
            None => Ok(()),
        }
    }
}

/// Instances of `a` (frame t) and `b` (frame t+1) made of corresponding features:
/// `(j_a, j_b)` pairs. An instance of `a` is left out (it gets no GCR term) when any of its
/// features is unmatched, or when its image in `b` is not in `b`'s admissible space (past the
/// caps). PP and LL pairs are unordered, so the mapped pair is sorted before lookup.
pub fn corresponding_instances(
    a: &AdmissibleSpace,
    b: &AdmissibleSpace,
    matches: &FrameMatches,
) -> Vec<(usize, usize)> {
    let index: HashMap<[u16; 2], usize> =
        b.pairs().iter().enumerate().map(|(j, &p)| (p, j)).collect();
    let kp = |i: u16| matches.keypoints.get(usize::from(i)).copied().flatten();
    let sg = |i: u16| matches.segments.get(usize::from(i)).copied().flatten();
    let mut out = Vec::new();
    for (ja, &[x, y]) in a.pairs().iter().enumerate() {
        let mapped = match a.kind() {
            ConstraintKind::PointToPoint => kp(x).zip(kp(y)).map(|(u, v)| [u.min(v), u.max(v)]),
            ConstraintKind::PointToLine => kp(x).zip(sg(y)).map(|(u, v)| [u, v]),
            ConstraintKind::LineToLine => sg(x).zip(sg(y)).map(|(u, v)| [u.min(v), u.max(v)]),
        };
        if let Some(jb) = mapped.and_then(|p| index.get(&p)) {
            out.push((ja, *jb));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use geotask_geometry::AdmissibleParams;

    #[test]
    fn pp_correspondence_follows_the_matches() {
        let p = AdmissibleParams::default();
        let a = AdmissibleSpace::build(ConstraintKind::PointToPoint, 3, 0, &p);
        let b = AdmissibleSpace::build(ConstraintKind::PointToPoint, 3, 0, &p);
        // 0 -> 2, 1 -> 0, 2 unmatched.
        let m = FrameMatches {
            keypoints: vec![Some(2), Some(0), None],
            ..FrameMatches::default()
        };
        let c = corresponding_instances(&a, &b, &m);
        // Only [0, 1] has both ends matched; it maps to [0, 2] (sorted), instance 1 of b.
        assert_eq!(c, vec![(0, 1)]);
    }

    #[test]
    fn flow_correspondence_takes_the_nearest_detection_one_to_one() {
        let pt = |x: f64, y: f64| geotask_geometry::Point::new(x, y).unwrap();
        let next = FrameInput {
            feature_settings: 0,
            points: vec![pt(0.5, 0.5), pt(0.0, 0.0), pt(0.02, 0.0), pt(-0.5, 0.0)],
            segments: vec![[pt(0.0, 0.0), pt(0.5, 0.0)], [pt(0.0, 0.3), pt(0.5, 0.3)]],
            rows: geotask_taskfn::NodeRows {
                dim: 1,
                values: vec![0.0; 8],
            },
        };
        let m = FrameMatches {
            // Matching: 0 -> 3, 1 -> 3 (lost by flow, but 3 is taken), 2 -> 0, 3 -> 2.
            keypoints: vec![Some(3), Some(3), Some(0), Some(2)],
            segments: vec![None, Some(0)],
            flow_points: vec![
                // Lands 0.005 from detection 1, 0.015 from 2: takes 1.
                Some(pt(0.005, 0.0)),
                None,
                // Beyond the radius of every detection: no correspondence.
                Some(pt(0.9, -0.9)),
                // Lands on detection 3 (and is its nearest flowed point).
                Some(pt(-0.51, 0.0)),
            ],
            // Segment 0 flowed reversed onto next segment 1; segment 1 lost, keeps its match.
            flow_segments: vec![Some([pt(0.5, 0.31), pt(0.0, 0.29)]), None],
        };
        let f = m.by_flow(4, 2, &next);
        assert_eq!(f.keypoints, vec![Some(1), None, None, Some(3)]);
        assert_eq!(f.segments, vec![Some(1), Some(0)]);
        assert_eq!(f.flow_points, m.flow_points, "the flow is kept");
        // Two flowed points nearest the same detection: only the nearer takes it.
        let crowded = FrameMatches {
            keypoints: vec![None, None],
            flow_points: vec![Some(pt(0.001, 0.0)), Some(pt(0.004, 0.0))],
            ..FrameMatches::default()
        };
        let only_two = FrameInput {
            points: vec![pt(0.0, 0.0), pt(0.9, 0.9)],
            segments: vec![],
            ..next.clone()
        };
        assert_eq!(
            crowded.by_flow(2, 0, &only_two).keypoints,
            vec![Some(0), None]
        );
        // Without recorded flow the matching stays; the demo-level switch applies it per frame.
        assert_eq!(
            FrameMatches {
                keypoints: m.keypoints.clone(),
                ..FrameMatches::default()
            }
            .by_flow(4, 2, &next)
            .keypoints,
            m.keypoints
        );
        let demo = Demo {
            name: "d".to_owned(),
            frames: vec![next.clone(), next.clone()],
            matches: vec![m.clone()],
            truth: Vec::new(),
        };
        assert_eq!(
            *demo.correspondences(Correspondence::Matching),
            demo.matches
        );
        assert_eq!(
            demo.correspondences(Correspondence::Flow).into_owned(),
            vec![f]
        );
        #[cfg(feature = "clap")]
        {
            use clap::ValueEnum;
            assert_eq!(
                Correspondence::from_str("flow", false),
                Ok(Correspondence::Flow)
            );
            assert!(Correspondence::from_str("klt", false).is_err());
        }
    }

    #[test]
    fn carry_chains_the_flow_and_goal_falls_measure_the_closing() {
        let pt = |x: f64, y: f64| geotask_geometry::Point::new(x, y).unwrap();
        let frame = |points: Vec<geotask_geometry::Point>| FrameInput {
            feature_settings: 0,
            rows: geotask_taskfn::NodeRows {
                dim: 1,
                values: vec![0.0; points.len()],
            },
            points,
            segments: vec![],
        };
        // Point 0 moves right by 0.1 a frame towards the static point 1; points 2-5 are a static
        // cluster that point 0 passes near; point 6 (frame 0 only) sits beside point 0 and is
        // lost by flow at once, so it moves with its neighbourhood.
        // Point 0 at `x`, then the static point 1 and the cluster, then any extra points.
        let scene = |x: f64, extra: &[geotask_geometry::Point]| {
            let cluster = [(-0.2, 0.05), (-0.2, 0.06), (-0.19, 0.05), (-0.19, 0.06)];
            let mut points = vec![pt(x, 0.0), pt(0.0, 0.0)];
            points.extend(cluster.iter().map(|&(x, y)| pt(x, y)));
            points.extend_from_slice(extra);
            frame(points)
        };
        let (f0, f1, f2) = (
            scene(-0.3, &[pt(-0.3, 0.02)]),
            scene(-0.2, &[]),
            scene(-0.1, &[]),
        );
        let flows = |f: &FrameInput, lost: &[usize]| FrameMatches {
            keypoints: vec![None; f.points.len()],
            flow_points: f
                .points
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    (!lost.contains(&i)).then(|| pt(p.x + if i == 0 { 0.1 } else { 0.0 }, p.y))
                })
                .collect(),
            ..FrameMatches::default()
        };
        let demo = Demo {
            name: "d".to_owned(),
            matches: vec![flows(&f0, &[6]), flows(&f1, &[])],
            frames: vec![f0.clone(), f1, f2],
            truth: Vec::new(),
        };
        let (points, segments) = carry(&demo, 0, 2).unwrap();
        assert!(segments.is_empty());
        let near = |a: geotask_geometry::Point, b: geotask_geometry::Point| {
            (a.x - b.x).hypot(a.y - b.y) < 1e-9
        };
        assert!(near(points[0], pt(-0.1, 0.0)), "{:?}", points[0]);
        assert!(near(points[1], pt(0.0, 0.0)));
        // The static cluster follows its own (zero) flow although point 0 passes by.
        assert!(near(points[2], pt(-0.2, 0.05)), "{:?}", points[2]);
        // Point 6's own flow is lost: in the first step only point 0 is within the radius and
        // it moves with it; in the second the static cluster is near too, but point 6 is
        // moving and only point 0 moves with it, so it goes on with point 0 (its part).
        assert_eq!(points.len(), 7);
        assert!(near(points[6], pt(-0.1, 0.02)), "{:?}", points[6]);
        // Identity span, bad ranges and missing flow.
        assert_eq!(carry(&demo, 1, 1).unwrap().0, demo.frames[1].points);
        assert!(carry(&demo, 2, 1).is_none() && carry(&demo, 0, 3).is_none());
        let no_flow = Demo {
            matches: vec![FrameMatches::default(), FrameMatches::default()],
            ..demo.clone()
        };
        assert!(carry(&no_flow, 0, 2).is_none());
        // Goal falls: the pair (0, 1) closes from 0.3 to 0.1 over 2 frames: 0.1 a frame.
        let p = geotask_geometry::AdmissibleParams::default();
        let space = AdmissibleSpace::build(ConstraintKind::PointToPoint, 7, 0, &p);
        let falls = goal_falls(&demo, 0, &space, |n| n).unwrap().unwrap();
        let j = space.pairs().iter().position(|&q| q == [0, 1]).unwrap();
        assert!((falls[j] - 0.1).abs() < 1e-9, "{}", falls[j]);
        let k = space.pairs().iter().position(|&q| q == [1, 2]).unwrap();
        assert!(falls[k].abs() < 1e-9, "a static pair does not fall");
        assert!(
            goal_falls(&demo, 2, &space, |n| n).unwrap().is_none(),
            "the last frame"
        );
        // Horizons from frame 0 of a 3-frame demo: t + 1 and the last. The pair falls 0.1 a
        // frame over both; carry_to gives carry's positions at each.
        assert_eq!(horizons(0, 2), vec![1, 2]);
        assert_eq!(horizons(0, 16), vec![2, 4, 8, 16]);
        assert_eq!(horizons(10, 19), vec![12, 13, 15, 19]);
        assert_eq!(horizons(3, 4), vec![4]);
        assert!(horizons(4, 4).is_empty());
        let both = carry_to(&demo, 0, &[1, 2]).unwrap();
        assert_eq!(both[1], carry(&demo, 0, 2).unwrap());
        assert_eq!(both[0], carry(&demo, 0, 1).unwrap());
        assert!(carry_to(&demo, 0, &[2, 1]).is_none(), "unsorted horizons");
        let h = horizon_falls(&demo, 0, &space, |n| n).unwrap().unwrap();
        assert!(
            (h[j] - 0.1).abs() < 1e-9 && h[k].abs() < 1e-9,
            "{} {}",
            h[j],
            h[k]
        );
        assert!(horizon_falls(&demo, 2, &space, |n| n).unwrap().is_none());
    }

    #[test]
    fn flowed_errors_follow_the_flow_and_skip_lost_points() {
        let p = AdmissibleParams::default();
        let space = AdmissibleSpace::build(ConstraintKind::PointToPoint, 3, 0, &p);
        let pt = |x: f64, y: f64| geotask_geometry::Point::new(x, y).unwrap();
        let frame = FrameInput {
            feature_settings: 0,
            points: vec![pt(0.0, 0.0), pt(0.5, 0.0), pt(0.0, 0.5)],
            segments: vec![],
            rows: geotask_taskfn::NodeRows {
                dim: 1,
                values: vec![0.0; 3],
            },
        };
        // Point 1 moves to (0.2, 0), point 0 stays, point 2 is lost.
        let m = FrameMatches {
            flow_points: vec![Some(pt(0.0, 0.0)), Some(pt(0.2, 0.0)), None],
            ..FrameMatches::default()
        };
        let e = flowed_errors(&space, &frame, &m).unwrap();
        assert_eq!(e.len(), 1);
        let j = space.pairs().iter().position(|&q| q == [0, 1]).unwrap();
        assert_eq!(e[0].0, j);
        assert!((e[0].1 - 0.2).abs() < 1e-12);
        // No flow recorded: nothing.
        assert!(
            flowed_errors(&space, &frame, &FrameMatches::default())
                .unwrap()
                .is_empty()
        );
    }
}
