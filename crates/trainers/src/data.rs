//! Training data: a demonstration as a sequence of frames with frame-to-frame feature
//! correspondences, and the instance correspondences GCR needs (SPEC 5, thesis 5.4.5).

use std::collections::HashMap;

use geotask_geometry::{AdmissibleSpace, ConstraintKind};
use geotask_taskfn::FrameInput;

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
}

impl Demo {
    /// Checks that there are at least two frames and one match table per transition.
    pub fn validate(&self) -> crate::Result<()> {
        if self.frames.len() < 2 {
            return Err(crate::Error::Invalid {
                what: "demo",
                detail: format!(
                    "{}: needs at least 2 frames, has {}",
                    self.name,
                    self.frames.len()
                ),
            });
        }
        if self.matches.len() + 1 != self.frames.len() {
            return Err(crate::Error::Invalid {
                what: "demo",
                detail: format!(
                    "{}: {} frames need {} match tables, got {}",
                    self.name,
                    self.frames.len(),
                    self.frames.len() - 1,
                    self.matches.len()
                ),
            });
        }
        Ok(())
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
