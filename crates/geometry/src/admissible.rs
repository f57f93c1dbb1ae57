//! The admissible space F (thesis 5.4.3): every graph instance of a constraint type in a frame.
//!
//! An instance assigns detected features to the prior's nodes. Keypoints are points; a line
//! candidate is a detected line *segment* given by its two endpoints (not an arbitrary pair of
//! keypoints, which would give O(m^4) LL instances). So every instance is a pair of indices:
//!
//! | kind | pair | nodes (prior order) | count |
//! |---|---|---|---|
//! | PP | `[i, j]`, keypoints, `i < j` | `p_i, p_j` | `m (m - 1) / 2` |
//! | PL | `[i, k]`, keypoint `i`, segment `k` | `p_i, s_k.0, s_k.1` | `m s` |
//! | LL | `[k, l]`, segments, `k < l` | `s_k.0, s_k.1, s_l.0, s_l.1` | `s (s - 1) / 2` |
//!
//! Unordered pairs suffice because the priors are permutation-invariant. Instances are built
//! in lexicographic order into one flat `Vec<[u16; 2]>` per kind (no allocation per instance).
//! Only the first `max_keypoints` keypoints and `max_segments` segments are used (callers pass
//! them strongest / longest first); [`AdmissibleSpace`] records how many were given and used.

use crate::constraint::{ConstraintKind, PlForm, ll_error, pl_error, pp_error};
use crate::coords::Point;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// A line candidate: a detected segment's two endpoints (normalised coordinates).
pub type Segment = [Point; 2];

/// Caps on the admissible space. Defaults: 60 keypoints, 64 segments (the thesis's working
/// size of about 60 features).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct AdmissibleParams {
    max_keypoints: usize,
    max_segments: usize,
}

impl Default for AdmissibleParams {
    fn default() -> Self {
        Self {
            max_keypoints: 60,
            max_segments: 64,
        }
    }
}

impl AdmissibleParams {
    /// Checked caps: each in `1..=65535` (indices are stored as `u16`).
    pub fn new(max_keypoints: usize, max_segments: usize) -> Result<Self> {
        for (field, v) in [
            ("max_keypoints", max_keypoints),
            ("max_segments", max_segments),
        ] {
            if v == 0 || v > usize::from(u16::MAX) {
                return Err(Error::OutOfRange {
                    field,
                    value: v as f64,
                    expected: "1..=65535",
                });
            }
        }
        Ok(Self {
            max_keypoints,
            max_segments,
        })
    }

    /// Keypoint cap.
    pub fn max_keypoints(&self) -> usize {
        self.max_keypoints
    }

    /// Segment cap.
    pub fn max_segments(&self) -> usize {
        self.max_segments
    }
}

/// Closed-form instance count for `m` keypoints and `s` segments.
pub fn instance_count(kind: ConstraintKind, m: usize, s: usize) -> usize {
    match kind {
        ConstraintKind::PointToPoint => m * m.saturating_sub(1) / 2,
        ConstraintKind::PointToLine => m * s,
        ConstraintKind::LineToLine => s * s.saturating_sub(1) / 2,
    }
}

/// The instances of one constraint type in one frame.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct AdmissibleSpace {
    kind: ConstraintKind,
    pairs: Vec<[u16; 2]>,
    keypoints_given: usize,
    keypoints_used: usize,
    segments_given: usize,
    segments_used: usize,
}

impl AdmissibleSpace {
    /// Builds the instances of `kind` for `keypoints` keypoints and `segments` segments.
    pub fn build(
        kind: ConstraintKind,
        keypoints: usize,
        segments: usize,
        params: &AdmissibleParams,
    ) -> Self {
        let m = keypoints.min(params.max_keypoints);
        let s = segments.min(params.max_segments);
        let mut pairs = Vec::with_capacity(instance_count(kind, m, s));
        // m, s <= u16::MAX by construction of the params, so the casts below are lossless.
        let (outer, inner_of): (usize, &dyn Fn(usize) -> std::ops::Range<usize>) = match kind {
            ConstraintKind::PointToPoint => (m, &|i| i + 1..m),
            ConstraintKind::PointToLine => (m, &|_| 0..s),
            ConstraintKind::LineToLine => (s, &|k| k + 1..s),
        };
        for i in 0..outer {
            for j in inner_of(i) {
                pairs.push([i as u16, j as u16]);
            }
        }
        Self {
            kind,
            pairs,
            keypoints_given: keypoints,
            keypoints_used: m,
            segments_given: segments,
            segments_used: s,
        }
    }

    /// The constraint type.
    pub fn kind(&self) -> ConstraintKind {
        self.kind
    }

    /// The instances, in deterministic lexicographic order.
    pub fn pairs(&self) -> &[[u16; 2]] {
        &self.pairs
    }

    /// Number of instances.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Whether there are no instances.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// Keypoints offered / used after the cap.
    pub fn keypoints(&self) -> (usize, usize) {
        (self.keypoints_given, self.keypoints_used)
    }

    /// Segments offered / used after the cap.
    pub fn segments(&self) -> (usize, usize) {
        (self.segments_given, self.segments_used)
    }

    /// The node indices of instance `j` in prior order, as `(feature, endpoint)` references:
    /// keypoints as `Node::Keypoint(i)`, segment endpoints as `Node::SegmentEnd(k, e)`.
    pub fn nodes(&self, j: usize) -> Option<Vec<Node>> {
        let [a, b] = *self.pairs.get(j)?;
        let (a, b) = (usize::from(a), usize::from(b));
        Some(match self.kind {
            ConstraintKind::PointToPoint => vec![Node::Keypoint(a), Node::Keypoint(b)],
            ConstraintKind::PointToLine => vec![
                Node::Keypoint(a),
                Node::SegmentEnd(b, 0),
                Node::SegmentEnd(b, 1),
            ],
            ConstraintKind::LineToLine => vec![
                Node::SegmentEnd(a, 0),
                Node::SegmentEnd(a, 1),
                Node::SegmentEnd(b, 0),
                Node::SegmentEnd(b, 1),
            ],
        })
    }

    /// The error norm `||E_j||` of every instance, written into `out` (length [`Self::len`]).
    ///
    /// `points` and `segments` are the frame's features in normalised coordinates; each must
    /// hold at least as many entries as the space was built with. PL uses the normalised form.
    pub fn error_norms(
        &self,
        points: &[Point],
        segments: &[Segment],
        out: &mut [f64],
    ) -> Result<()> {
        self.check(points, segments, out.len())?;
        match self.kind {
            ConstraintKind::PointToPoint => pp_error_norms(points, &self.pairs, out),
            ConstraintKind::PointToLine => {
                pl_error_norms(points, segments, &self.pairs, PlForm::Normalised, out)
            }
            ConstraintKind::LineToLine => ll_error_norms(segments, &self.pairs, out),
        }
    }

    fn check(&self, points: &[Point], segments: &[Segment], out_len: usize) -> Result<()> {
        if out_len != self.pairs.len() {
            return Err(Error::LengthMismatch {
                what: "error output",
                expected: self.pairs.len(),
                actual: out_len,
            });
        }
        if points.len() < self.keypoints_used && self.kind != ConstraintKind::LineToLine {
            return Err(Error::LengthMismatch {
                what: "keypoints",
                expected: self.keypoints_used,
                actual: points.len(),
            });
        }
        if segments.len() < self.segments_used && self.kind != ConstraintKind::PointToPoint {
            return Err(Error::LengthMismatch {
                what: "segments",
                expected: self.segments_used,
                actual: segments.len(),
            });
        }
        Ok(())
    }
}

/// A node of an instance: a keypoint, or one endpoint (0 or 1) of a segment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Node {
    /// Keypoint index.
    Keypoint(usize),
    /// Segment index and endpoint (0 or 1).
    SegmentEnd(usize, usize),
}

fn get<T: Copy>(items: &[T], index: u16, what: &'static str, instance: usize) -> Result<T> {
    items
        .get(usize::from(index))
        .copied()
        .ok_or(Error::IndexOutOfRange {
            what,
            instance,
            index: usize::from(index),
            len: items.len(),
        })
}

fn check_len(expected: usize, actual: usize) -> Result<()> {
    if expected == actual {
        Ok(())
    } else {
        Err(Error::LengthMismatch {
            what: "instances vs output",
            expected,
            actual,
        })
    }
}

/// PP error vectors `p_j - p_i` for every instance `[i, j]`.
pub fn pp_errors(points: &[Point], pairs: &[[u16; 2]], out: &mut [[f64; 2]]) -> Result<()> {
    check_len(pairs.len(), out.len())?;
    for (n, (&[i, j], o)) in pairs.iter().zip(out.iter_mut()).enumerate() {
        let e = pp_error(get(points, i, "pp", n)?, get(points, j, "pp", n)?);
        if !(e[0].is_finite() && e[1].is_finite()) {
            return Err(Error::NonFinite {
                field: "pp error",
                value: e[0] + e[1],
            });
        }
        *o = e;
    }
    Ok(())
}

/// PP error norms for every instance `[i, j]`.
pub fn pp_error_norms(points: &[Point], pairs: &[[u16; 2]], out: &mut [f64]) -> Result<()> {
    check_len(pairs.len(), out.len())?;
    for (n, (&[i, j], o)) in pairs.iter().zip(out.iter_mut()).enumerate() {
        let e = pp_error(get(points, i, "pp", n)?, get(points, j, "pp", n)?);
        let norm = (e[0] * e[0] + e[1] * e[1]).sqrt();
        if !norm.is_finite() {
            return Err(Error::NonFinite {
                field: "pp error",
                value: norm,
            });
        }
        *o = norm;
    }
    Ok(())
}

/// PL error norms (absolute signed distances) for every instance `[keypoint, segment]`.
pub fn pl_error_norms(
    points: &[Point],
    segments: &[Segment],
    pairs: &[[u16; 2]],
    form: PlForm,
    out: &mut [f64],
) -> Result<()> {
    check_len(pairs.len(), out.len())?;
    for (n, (&[i, k], o)) in pairs.iter().zip(out.iter_mut()).enumerate() {
        let s = get(segments, k, "pl segment", n)?;
        *o = pl_error(get(points, i, "pl keypoint", n)?, s[0], s[1], form)?.abs();
    }
    Ok(())
}

/// LL error norms (|sine of the angle|) for every instance `[segment, segment]`.
pub fn ll_error_norms(segments: &[Segment], pairs: &[[u16; 2]], out: &mut [f64]) -> Result<()> {
    check_len(pairs.len(), out.len())?;
    for (n, (&[k, l], o)) in pairs.iter().zip(out.iter_mut()).enumerate() {
        let a = get(segments, k, "ll", n)?;
        let b = get(segments, l, "ll", n)?;
        *o = ll_error(a[0], a[1], b[0], b[1])?.abs();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn counts_match_closed_form(m in 0usize..80, s in 0usize..80, cap_m in 1usize..100, cap_s in 1usize..100) {
            let params = AdmissibleParams::new(cap_m, cap_s).unwrap();
            for kind in ConstraintKind::ALL {
                let space = AdmissibleSpace::build(kind, m, s, &params);
                prop_assert_eq!(space.len(), instance_count(kind, m.min(cap_m), s.min(cap_s)));
                // Deterministic, strictly increasing, distinct.
                prop_assert!(space.pairs().windows(2).all(|w| w[0] < w[1]));
                prop_assert_eq!(space.keypoints(), (m, m.min(cap_m)));
            }
        }
    }

    #[test]
    fn thesis_working_size() {
        let p = AdmissibleParams::default();
        assert_eq!(
            AdmissibleSpace::build(ConstraintKind::PointToPoint, 500, 0, &p).len(),
            1770
        );
        assert_eq!(
            AdmissibleSpace::build(ConstraintKind::LineToLine, 0, 64, &p).len(),
            2016
        );
        assert_eq!(
            AdmissibleSpace::build(ConstraintKind::PointToLine, 10, 7, &p).len(),
            70
        );
        assert!(AdmissibleParams::new(0, 5).is_err());
        assert!(AdmissibleParams::new(5, 70_000).is_err());
    }

    #[test]
    fn norms_and_nodes() {
        let pts = [
            Point { x: 0.0, y: 0.0 },
            Point { x: 0.3, y: 0.4 },
            Point { x: 0.0, y: 1.0 },
        ];
        let segs = [
            [Point { x: -1.0, y: 0.0 }, Point { x: 1.0, y: 0.0 }],
            [Point { x: 0.0, y: -1.0 }, Point { x: 0.0, y: 1.0 }],
        ];
        let p = AdmissibleParams::default();
        let pp = AdmissibleSpace::build(ConstraintKind::PointToPoint, 3, 2, &p);
        let mut out = vec![0.0; pp.len()];
        pp.error_norms(&pts, &segs, &mut out).unwrap();
        assert!((out[0] - 0.5).abs() < 1e-12);
        let pl = AdmissibleSpace::build(ConstraintKind::PointToLine, 3, 2, &p);
        let mut out = vec![0.0; pl.len()];
        pl.error_norms(&pts, &segs, &mut out).unwrap();
        assert!((out[2] - 0.4).abs() < 1e-12, "point 1 to the x axis");
        assert_eq!(
            pl.nodes(2),
            Some(vec![
                Node::Keypoint(1),
                Node::SegmentEnd(0, 0),
                Node::SegmentEnd(0, 1)
            ])
        );
        let ll = AdmissibleSpace::build(ConstraintKind::LineToLine, 3, 2, &p);
        let mut out = vec![0.0; 1];
        ll.error_norms(&pts, &segs, &mut out).unwrap();
        assert!((out[0] - 1.0).abs() < 1e-12, "perpendicular lines");
    }

    #[test]
    fn mismatched_arrays_are_typed_errors() {
        let pts = [Point { x: 0.0, y: 0.0 }];
        let p = AdmissibleParams::default();
        let pp = AdmissibleSpace::build(ConstraintKind::PointToPoint, 3, 0, &p);
        let mut out = vec![0.0; pp.len()];
        assert!(matches!(
            pp.error_norms(&pts, &[], &mut out),
            Err(Error::LengthMismatch {
                what: "keypoints",
                ..
            })
        ));
        let mut short = vec![0.0; 1];
        assert!(matches!(
            pp.error_norms(&pts, &[], &mut short),
            Err(Error::LengthMismatch { .. })
        ));
        let mut o2 = [0.0; 1];
        assert!(matches!(
            pp_error_norms(&pts, &[[0, 5]], &mut o2),
            Err(Error::IndexOutOfRange { index: 5, .. })
        ));
        let degenerate = [
            [Point { x: 0.1, y: 0.1 }, Point { x: 0.1, y: 0.1 }],
            [Point { x: 0.0, y: 0.0 }, Point { x: 1.0, y: 0.0 }],
        ];
        assert!(matches!(
            ll_error_norms(&degenerate, &[[0, 1]], &mut o2),
            Err(Error::ZeroLengthLine { .. })
        ));
    }
}
