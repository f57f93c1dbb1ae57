//! Positions carried through the recorded optical flow of many frames (the to-goal score's
//! `e(t -> T)`, thesis 5.4.5 as docs/LEARNING.md extends it): a position moves with the flow
//! of its own feature, or with its neighbourhood's while its own corner is lost or occluded
//! (a hole's corner under the peg). Detections need not persist from frame to frame.

use geotask_geometry::Point;

use super::point_distance;
use crate::error::{Error, Result};

/// Radius (normalised) within which a carried position takes the displacement of the nearest
/// flowed feature: 0.1, 32 px at 640 wide.
pub const CARRY_RADIUS: f64 = 0.1;

/// Within this distance (normalised, 3.2 px) a tracked feature is the carried point itself.
pub const CARRY_SNAP: f64 = 0.01;

/// How many tracked neighbours vote on a carried point's displacement.
pub const CARRY_NEIGHBOURS: usize = 5;

/// One tracked feature's move from frame `u` into frame `u + 1` (normalised units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Displacement {
    /// The feature's position in frame `u`.
    pub at: Point,
    /// Its displacement `[dx, dy]` into frame `u + 1`.
    pub by: [f64; 2],
}

/// The displacement of every tracked feature of frame `u`: keypoints first (in order), then
/// both endpoints of every tracked segment. `flow_points[i]` is where flow carried
/// `points[i]` (`None`: lost), likewise `flow_segments[i]` for `segments[i]`.
///
/// # Errors
/// [`Error::LengthMismatch`] when a flow list does not have one entry per feature (no flow
/// recorded).
pub fn displacements(
    points: &[Point],
    flow_points: &[Option<Point>],
    segments: &[[Point; 2]],
    flow_segments: &[Option<[Point; 2]>],
) -> Result<Vec<Displacement>> {
    for (what, expected, actual) in [
        ("flowed keypoints", points.len(), flow_points.len()),
        ("flowed segments", segments.len(), flow_segments.len()),
    ] {
        if expected != actual {
            return Err(Error::LengthMismatch {
                what,
                expected,
                actual,
            });
        }
    }
    Ok(points
        .iter()
        .zip(flow_points)
        .filter_map(|(p, f)| {
            f.map(|f| Displacement {
                at: *p,
                by: [f.x - p.x, f.y - p.y],
            })
        })
        .chain(
            segments
                .iter()
                .zip(flow_segments)
                .filter_map(|(s, f)| f.map(|f| (s, f)))
                .flat_map(|(s, f)| {
                    (0..2).map(move |e| Displacement {
                        at: s[e],
                        by: [f[e].x - s[e].x, f[e].y - s[e].y],
                    })
                }),
        )
        .collect())
}

/// Component-wise median of the displacements (lower median for an even count).
fn median_displacement(near: &[(f64, [f64; 2])]) -> [f64; 2] {
    let mut out = [0.0; 2];
    for (axis, slot) in out.iter_mut().enumerate() {
        let mut v: Vec<f64> = near.iter().map(|(_, d)| d[axis]).collect();
        v.sort_by(f64::total_cmp);
        *slot = v.get(v.len().saturating_sub(1) / 2).copied().unwrap_or(0.0);
    }
    out
}

/// Moves each position one frame on by `moves` (one transition's [`displacements`]): by the
/// displacement of a tracked feature within [`CARRY_SNAP`] of it (its own), else by the
/// component-wise median displacement of the [`CARRY_NEIGHBOURS`] nearest tracked features
/// within [`CARRY_RADIUS`] (so a static point beside a passing object stays put); with none
/// near it stays put.
pub fn carry_step(positions: &mut [Point], moves: &[Displacement]) {
    for p in positions {
        let mut near: Vec<(f64, [f64; 2])> = moves
            .iter()
            .map(|m| (point_distance(&m.at, p), m.by))
            .filter(|(dist, _)| *dist <= CARRY_RADIUS)
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        let d = match near.first() {
            // Its own feature (or one re-detected at the same spot): that feature's flow.
            Some(&(dist, d)) if dist <= CARRY_SNAP => d,
            // Otherwise its neighbourhood's: the median displacement of the nearest few.
            Some(_) => median_displacement(&near[..near.len().min(CARRY_NEIGHBOURS)]),
            None => [0.0, 0.0],
        };
        p.x += d[0];
        p.y += d[1];
    }
}

/// [`carry_step`] through every transition of `steps` in order: where the positions of frame
/// `u` are in frame `u + n` after `n` steps.
pub fn carry<'a>(positions: &mut [Point], steps: impl IntoIterator<Item = &'a [Displacement]>) {
    for moves in steps {
        carry_step(positions, moves);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pt(x: f64, y: f64) -> Point {
        Point::new(x, y).unwrap()
    }

    #[test]
    fn displacements_skip_lost_features_and_need_flow() {
        let points = [pt(0.0, 0.0), pt(0.5, 0.0)];
        let segments = [[pt(0.0, 0.5), pt(0.5, 0.5)]];
        let moves = displacements(
            &points,
            &[Some(pt(0.1, 0.0)), None],
            &segments,
            &[Some([pt(0.0, 0.6), pt(0.5, 0.6)])],
        )
        .unwrap();
        assert_eq!(moves.len(), 3);
        assert_eq!(moves[0].at, points[0]);
        assert!((moves[0].by[0] - 0.1).abs() < 1e-15 && moves[0].by[1] == 0.0);
        assert_eq!(moves[2].at, segments[0][1]);
        assert!((moves[2].by[1] - 0.1).abs() < 1e-15);
        assert!(matches!(
            displacements(&points, &[], &segments, &[None]),
            Err(Error::LengthMismatch { .. })
        ));
    }

    #[test]
    fn a_point_follows_its_own_feature_or_its_neighbourhood() {
        let moves = [
            Displacement {
                at: pt(0.0, 0.0),
                by: [0.1, 0.0],
            },
            Displacement {
                at: pt(0.05, 0.0),
                by: [0.0, 0.0],
            },
            Displacement {
                at: pt(0.06, 0.0),
                by: [0.0, 0.0],
            },
        ];
        let mut pos = [pt(0.005, 0.0), pt(0.035, 0.0), pt(0.9, 0.9)];
        carry_step(&mut pos, &moves);
        // Snapped to feature 0: its flow.
        assert!((pos[0].x - 0.105).abs() < 1e-12);
        // Between them: the median of (0.1, 0, 0) is 0.
        assert!((pos[1].x - 0.035).abs() < 1e-15);
        // Far from every tracked feature: stays put.
        assert_eq!(pos[2], pt(0.9, 0.9));
    }

    #[test]
    fn carry_over_several_frames_equals_composed_steps() {
        let step = |dx: f64| -> Vec<Displacement> {
            (0..6)
                .map(|i| Displacement {
                    at: pt(-0.5 + 0.2 * f64::from(i), 0.1 * f64::from(i % 2)),
                    by: [dx * f64::from(i), -dx],
                })
                .collect()
        };
        let steps = [step(0.01), step(0.02), step(-0.015)];
        let start = [pt(-0.5, 0.0), pt(-0.25, 0.05), pt(0.3, 0.1), pt(0.95, -0.9)];
        let mut chained = start;
        carry(&mut chained, steps.iter().map(Vec::as_slice));
        let mut composed = start;
        for s in &steps {
            carry_step(&mut composed, s);
        }
        assert_eq!(chained, composed);
        // No steps: identity.
        let mut same = start;
        carry(&mut same, std::iter::empty());
        assert_eq!(same, start);
        // A lost track stays lost: with no displacement recorded nothing moves it.
        let mut alone = [pt(0.95, -0.9)];
        carry(&mut alone, steps.iter().map(Vec::as_slice));
        assert_eq!(alone, [pt(0.95, -0.9)]);
    }
}
