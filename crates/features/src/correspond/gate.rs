//! Descriptor matching within a spatial gate (thesis 5.4.5, the consecutive-frame matches):
//! keypoints by mutual best BRIEF (Hamming) distance among the other frame's keypoints within
//! a radius, segments by mutual nearest midpoint among the other frame's similarly directed
//! segments.
//!
//! Why a gate: consecutive frames of a video move a feature by a few pixels, and a scene's
//! repeated corners (the four corners of one block) look alike, so an ungated global match
//! confuses them or the cross-check drops them.

use geotask_geometry::Point;

use super::Matches;
use crate::error::{Error, Result};
use crate::orb::Descriptor;
use crate::patch::FrameFeatures;

/// Largest angle (degrees) between the directions of two matched segments.
pub const SEGMENT_MAX_ANGLE_DEG: f64 = 15.0;

/// The gate of [`match_frames`]. Distances in normalised units (eq. 7.1: 0.1 is 32 px on a
/// 640-wide frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchGate {
    /// Largest BRIEF distance of a keypoint match, bits (`0..=256`).
    pub max_hamming_bits: f32,
    /// Largest displacement of a keypoint match, normalised units.
    pub max_shift: f64,
    /// Largest displacement of a segment's midpoint, normalised units.
    pub max_midpoint: f64,
}

impl MatchGate {
    /// The gate for consecutive frames of a demonstration video (30 fps, 640x480): at most
    /// 64 bits apart, keypoints within 0.1 (32 px), segment midpoints within 0.1.
    pub const VIDEO: Self = Self {
        max_hamming_bits: 64.0,
        max_shift: 0.1,
        max_midpoint: 0.1,
    };

    /// Checks that every bound is a non-negative number (a bound of zero matches only
    /// features at the same spot; `+inf` disables that bound).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        let checks = [
            ("max_hamming_bits", f64::from(self.max_hamming_bits)),
            ("max_shift", self.max_shift),
            ("max_midpoint", self.max_midpoint),
        ];
        match checks.into_iter().find(|&(_, v)| v.is_nan() || v < 0.0) {
            Some((field, v)) => Err(Error::InvalidParameter {
                field,
                reason: format!("{v} is not a non-negative bound"),
            }),
            None => Ok(()),
        }
    }
}

impl Default for MatchGate {
    /// [`MatchGate::VIDEO`].
    fn default() -> Self {
        Self::VIDEO
    }
}

/// Matches every keypoint and segment of frame `a` to frame `b`'s ([`match_keypoints`] on the
/// records' normalised points and descriptors, [`match_segments`] on their endpoints).
///
/// # Errors
/// [`Error::InvalidParameter`] for a bad gate.
pub fn match_frames(a: &FrameFeatures, b: &FrameFeatures, gate: &MatchGate) -> Result<Matches> {
    let points = |f: &FrameFeatures| f.keypoints.iter().map(|k| k.point).collect::<Vec<_>>();
    let descriptors =
        |f: &FrameFeatures| f.keypoints.iter().map(|k| k.descriptor).collect::<Vec<_>>();
    let endpoints = |f: &FrameFeatures| f.segments.iter().map(|s| s.endpoints).collect::<Vec<_>>();
    Ok(Matches {
        keypoints: match_keypoints(
            &points(a),
            &descriptors(a),
            &points(b),
            &descriptors(b),
            gate,
        )?,
        segments: match_segments(&endpoints(a), &endpoints(b), gate)?,
    })
}

/// Per keypoint `i` of frame `a`, the keypoint `j` of frame `b` with the smallest Hamming
/// distance among those within `gate.max_shift` of it and at most `gate.max_hamming_bits`
/// apart (ties to the lower index), kept only if `i` is likewise `j`'s best in `a` (mutual).
/// The result has one entry per point of `a` and is injective.
///
/// Preconditions: `a_points[i]` and `a_descriptors[i]` describe the same keypoint (equal
/// lengths), likewise for `b`; points normalised.
///
/// # Errors
/// [`Error::LengthMismatch`] when points and descriptors differ in number,
/// [`Error::InvalidParameter`] for a bad gate.
pub fn match_keypoints(
    a_points: &[Point],
    a_descriptors: &[Descriptor],
    b_points: &[Point],
    b_descriptors: &[Descriptor],
    gate: &MatchGate,
) -> Result<Vec<Option<u16>>> {
    gate.validate()?;
    for (points, descriptors) in [(a_points, a_descriptors), (b_points, b_descriptors)] {
        if points.len() != descriptors.len() {
            return Err(Error::LengthMismatch {
                what: "keypoint descriptors",
                expected: points.len(),
                actual: descriptors.len(),
            });
        }
    }
    let (max_shift, max_hamming) = (gate.max_shift, gate.max_hamming_bits);
    // Best gated candidate of each keypoint in the other frame: (index, bits), ties by index.
    let best =
        |from: &[Point], dfrom: &[Descriptor], to: &[Point], dto: &[Descriptor], i: usize| {
            let (p, d) = (from.get(i)?, dfrom.get(i)?);
            to.iter()
                .zip(dto)
                .enumerate()
                .filter(|(_, (q, _))| (q.x - p.x).hypot(q.y - p.y) <= max_shift)
                .map(|(j, (_, e))| (j, d.hamming(e)))
                .filter(|&(_, bits)| bits as f32 <= max_hamming)
                .min_by(|x, y| x.1.cmp(&y.1).then(x.0.cmp(&y.0)))
                .map(|(j, _)| j)
        };
    Ok((0..a_points.len())
        .map(|i| {
            best(a_points, a_descriptors, b_points, b_descriptors, i)
                .filter(|&j| best(b_points, b_descriptors, a_points, a_descriptors, j) == Some(i))
                .and_then(|j| u16::try_from(j).ok())
        })
        .collect())
}

/// Midpoint of a segment.
fn midpoint(s: &[Point; 2]) -> (f64, f64) {
    ((s[0].x + s[1].x) / 2.0, (s[0].y + s[1].y) / 2.0)
}

/// Unit direction of a segment (a zero-length segment gives a zero vector).
fn direction(s: &[Point; 2]) -> (f64, f64) {
    let (dx, dy) = (s[1].x - s[0].x, s[1].y - s[0].y);
    let n = (dx * dx + dy * dy).sqrt().max(1e-12);
    (dx / n, dy / n)
}

/// Per segment `i` of frame `a` (normalised endpoints), the segment `j` of frame `b` whose
/// midpoint is nearest to `i`'s among those within `gate.max_midpoint` and directed within
/// [`SEGMENT_MAX_ANGLE_DEG`] of it (either orientation; ties to the lower index), kept only
/// if `i` is likewise `j`'s nearest in `a` (mutual). One entry per segment of `a`; injective.
///
/// # Errors
/// [`Error::InvalidParameter`] for a bad gate.
pub fn match_segments(
    a: &[[Point; 2]],
    b: &[[Point; 2]],
    gate: &MatchGate,
) -> Result<Vec<Option<u16>>> {
    gate.validate()?;
    let max_midpoint = gate.max_midpoint;
    let nearest = |from: &[[Point; 2]], to: &[[Point; 2]], i: usize| {
        let (mx, my) = midpoint(&from[i]);
        let (ux, uy) = direction(&from[i]);
        to.iter()
            .enumerate()
            .filter(|(_, s)| {
                let (vx, vy) = direction(s);
                (ux * vx + uy * vy).abs() > SEGMENT_MAX_ANGLE_DEG.to_radians().cos()
            })
            .map(|(j, s)| {
                let (x, y) = midpoint(s);
                (j, ((x - mx).powi(2) + (y - my).powi(2)).sqrt())
            })
            .filter(|&(_, d)| d <= max_midpoint)
            .min_by(|x, y| x.1.total_cmp(&y.1))
            .map(|(j, _)| j)
    };
    Ok((0..a.len())
        .map(|i| {
            nearest(a, b, i)
                .filter(|&j| nearest(b, a, j) == Some(i))
                .and_then(|j| u16::try_from(j).ok())
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn p(x: f64, y: f64) -> Point {
        Point::new(x, y).unwrap()
    }

    /// A descriptor with the first `bits` bits set.
    fn desc(bits: usize) -> Descriptor {
        let mut d = [0u8; 32];
        for i in 0..bits {
            d[i / 8] |= 1 << (i % 8);
        }
        Descriptor(d)
    }

    #[test]
    fn the_gate_is_respected() {
        let a = [p(0.0, 0.0)];
        let da = [desc(0)];
        // Identical descriptor 0.2 away, a 10-bit-off one 0.05 away.
        let b = [p(0.2, 0.0), p(0.05, 0.0)];
        let db = [desc(0), desc(10)];
        let gate = MatchGate::VIDEO;
        assert_eq!(
            match_keypoints(&a, &da, &b, &db, &gate).unwrap(),
            vec![Some(1)]
        );
        // Wider gate: the identical descriptor wins.
        let wide = MatchGate {
            max_shift: 0.3,
            ..gate
        };
        assert_eq!(
            match_keypoints(&a, &da, &b, &db, &wide).unwrap(),
            vec![Some(0)]
        );
        // Hamming bound below 10 bits: the near one is out too.
        let strict = MatchGate {
            max_hamming_bits: 9.0,
            ..gate
        };
        assert_eq!(
            match_keypoints(&a, &da, &b, &db, &strict).unwrap(),
            vec![None]
        );
        // Bad gates and lengths are refused.
        let nan = MatchGate {
            max_shift: f64::NAN,
            ..gate
        };
        assert!(match_keypoints(&a, &da, &b, &db, &nan).is_err());
        assert!(matches!(
            match_keypoints(&a, &[], &b, &db, &gate),
            Err(Error::LengthMismatch { .. })
        ));
    }

    #[test]
    fn only_mutual_best_matches_are_kept() {
        // Both keypoints of a have b's keypoint 0 as their best; it prefers a's keypoint 1.
        let a = [p(0.0, 0.0), p(0.01, 0.0)];
        let da = [desc(5), desc(1)];
        let b = [p(0.005, 0.0)];
        let db = [desc(0)];
        let m = match_keypoints(&a, &da, &b, &db, &MatchGate::VIDEO).unwrap();
        assert_eq!(m, vec![None, Some(0)]);
    }

    #[test]
    fn segments_match_by_midpoint_and_direction() {
        let a = [[p(0.0, 0.0), p(0.4, 0.0)], [p(0.0, 0.5), p(0.0, 0.9)]];
        let b = [
            // Segment a0 moved 0.02 down and reversed.
            [p(0.4, 0.02), p(0.0, 0.02)],
            // At a1's midpoint but perpendicular to it.
            [p(-0.2, 0.7), p(0.2, 0.7)],
        ];
        let m = match_segments(&a, &b, &MatchGate::VIDEO).unwrap();
        assert_eq!(m, vec![Some(0), None]);
        let tight = MatchGate {
            max_midpoint: 0.01,
            ..MatchGate::VIDEO
        };
        assert_eq!(match_segments(&a, &b, &tight).unwrap(), vec![None, None]);
        assert!(
            match_segments(&[], &b, &MatchGate::VIDEO)
                .unwrap()
                .is_empty()
        );
    }

    fn arb_frame() -> impl Strategy<Value = Vec<(f64, f64, u8)>> {
        proptest::collection::vec((-1.0f64..1.0, -1.0f64..1.0, 0u8..48), 0..25)
    }

    proptest! {
        #[test]
        fn matches_are_injective_and_within_the_gate(a in arb_frame(), b in arb_frame()) {
            let points = |f: &[(f64, f64, u8)]| f.iter().map(|&(x, y, _)| p(x, y)).collect::<Vec<_>>();
            let descs = |f: &[(f64, f64, u8)]| f.iter().map(|&(_, _, s)| desc(usize::from(s))).collect::<Vec<_>>();
            let (pa, pb, da, db) = (points(&a), points(&b), descs(&a), descs(&b));
            let gate = MatchGate { max_hamming_bits: 20.0, max_shift: 0.3, max_midpoint: 0.1 };
            let m = match_keypoints(&pa, &da, &pb, &db, &gate).unwrap();
            prop_assert_eq!(m.len(), pa.len());
            let mut seen = std::collections::HashSet::new();
            for (i, j) in m.iter().enumerate() {
                let Some(j) = j else { continue };
                let j = usize::from(*j);
                prop_assert!(seen.insert(j), "target {} taken twice", j);
                prop_assert!(crate::correspond::point_distance(&pa[i], &pb[j]) <= 0.3);
                prop_assert!(da[i].hamming(&db[j]) <= 20);
            }
            // Matching is symmetric: b -> a is the inverse of a -> b.
            let back = match_keypoints(&pb, &db, &pa, &da, &gate).unwrap();
            for (i, j) in m.iter().enumerate() {
                if let Some(j) = j {
                    prop_assert_eq!(back[usize::from(*j)], Some(i as u16));
                }
            }
        }
    }
}
