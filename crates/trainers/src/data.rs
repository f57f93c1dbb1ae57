//! Training data: a demonstration as a sequence of frames with frame-to-frame feature
//! correspondences, and the instance correspondences GCR needs (SPEC 5, thesis 5.4.5).

use std::collections::HashMap;

use geotask_geometry::{AdmissibleSpace, ConstraintKind};
use geotask_taskfn::FrameInput;

/// Which feature of frame `t + 1` each feature of frame `t` is (from tracking or matching);
/// `None` where it was not matched.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct FrameMatches {
    /// Per keypoint of frame `t`.
    pub keypoints: Vec<Option<u16>>,
    /// Per segment of frame `t`.
    pub segments: Vec<Option<u16>>,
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
            segments: vec![],
        };
        let c = corresponding_instances(&a, &b, &m);
        // Only [0, 1] has both ends matched; it maps to [0, 2] (sorted), instance 1 of b.
        assert_eq!(c, vec![(0, 1)]);
    }
}
