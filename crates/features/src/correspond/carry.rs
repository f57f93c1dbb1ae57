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
fn median_displacement(near: &[&(f64, [f64; 2])]) -> [f64; 2] {
    let mut out = [0.0; 2];
    for (axis, slot) in out.iter_mut().enumerate() {
        let mut v: Vec<f64> = near.iter().map(|(_, d)| d[axis]).collect();
        v.sort_by(f64::total_cmp);
        *slot = v.get(v.len().saturating_sub(1) / 2).copied().unwrap_or(0.0);
    }
    out
}

/// A carried position is moving when its last displacement is longer than this (normalised,
/// half a pixel at 640 wide, five times the flow's noise).
pub const CARRY_MOVING: f64 = 0.5 / 320.0;

/// A moving position's neighbour moves with it when their displacements differ by at most
/// this share of the position's last displacement (so a static feature never does).
pub const CARRY_AGREE_SHARE: f64 = 0.5;

/// Positions carried frame by frame through the recorded flow, each remembering its last
/// displacement (its body's motion), docs/LEARNING.md "The carry".
///
/// One step moves a position by the displacement of the nearest tracked feature within
/// [`CARRY_SNAP`] of it (its own), else by the component-wise median of the
/// [`CARRY_NEIGHBOURS`] nearest tracked features within [`CARRY_RADIUS`]. A *moving*
/// position (its last displacement longer than [`CARRY_MOVING`]) only considers the features
/// that move with it (within [`CARRY_AGREE_SHARE`] of its last displacement), unless none
/// does (its part stopped or turned), when all are eligible again. With none near it stays
/// put and keeps its last displacement.
///
/// So a point whose own corner slides under an occluding edge (a peg's tip entering the
/// hole) goes on with the rest of its part instead of stopping with the edge's static
/// corners, which the point-wise rule of earlier versions did. A static position keeps that
/// rule: a part starting to move takes its points along by their own features, at the
/// price that a moving feature passing within [`CARRY_SNAP`] of a static point drags it.
#[derive(Debug, Clone, PartialEq)]
pub struct Carried {
    positions: Vec<Point>,
    last: Vec<Option<[f64; 2]>>,
}

impl Carried {
    /// Positions with no motion remembered yet.
    pub fn new(positions: Vec<Point>) -> Self {
        let last = vec![None; positions.len()];
        Self { positions, last }
    }

    /// The current positions.
    pub fn positions(&self) -> &[Point] {
        &self.positions
    }

    /// The current positions, consumed.
    pub fn into_positions(self) -> Vec<Point> {
        self.positions
    }

    /// Moves every position one frame on by `moves` (one transition's [`displacements`]).
    pub fn step(&mut self, moves: &[Displacement]) {
        for (p, last) in self.positions.iter_mut().zip(&mut self.last) {
            let mut near: Vec<(f64, [f64; 2])> = moves
                .iter()
                .map(|m| (point_distance(&m.at, p), m.by))
                .filter(|(dist, _)| *dist <= CARRY_RADIUS)
                .collect();
            if near.is_empty() {
                continue;
            }
            near.sort_by(|a, b| a.0.total_cmp(&b.0));
            let agreeing: Vec<&(f64, [f64; 2])> = match *last {
                Some(v) if v[0].hypot(v[1]) > CARRY_MOVING => {
                    let tol = CARRY_AGREE_SHARE * v[0].hypot(v[1]);
                    near.iter()
                        .filter(|(_, d)| (d[0] - v[0]).hypot(d[1] - v[1]) <= tol)
                        .collect()
                }
                _ => Vec::new(),
            };
            let eligible: Vec<&(f64, [f64; 2])> = if agreeing.is_empty() {
                near.iter().collect()
            } else {
                agreeing
            };
            let d = match eligible.first() {
                // Its own feature (or one re-detected at the same spot): that feature's flow.
                Some(&&(dist, d)) if dist <= CARRY_SNAP => d,
                // Otherwise its body's: the median displacement of the nearest few.
                _ => median_displacement(&eligible[..eligible.len().min(CARRY_NEIGHBOURS)]),
            };
            p.x += d[0];
            p.y += d[1];
            *last = Some(d);
        }
    }
}

/// [`Carried::step`] through every transition of `steps` in order, starting with no motion
/// remembered: where the positions of frame `u` are in frame `u + n` after `n` steps.
pub fn carry<'a>(positions: &mut [Point], steps: impl IntoIterator<Item = &'a [Displacement]>) {
    let mut carried = Carried::new(positions.to_vec());
    for moves in steps {
        carried.step(moves);
    }
    positions.copy_from_slice(carried.positions());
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
        let mut carried = Carried::new(vec![pt(0.005, 0.0), pt(0.035, 0.0), pt(0.9, 0.9)]);
        carried.step(&moves);
        let pos = carried.positions();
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
        let mut composed = Carried::new(start.to_vec());
        for s in &steps {
            composed.step(s);
        }
        assert_eq!(chained.as_slice(), composed.positions());
        // No steps: identity.
        let mut same = start;
        carry(&mut same, std::iter::empty());
        assert_eq!(same, start);
        // A lost track stays lost: with no displacement recorded nothing moves it.
        let mut alone = [pt(0.95, -0.9)];
        carry(&mut alone, steps.iter().map(Vec::as_slice));
        assert_eq!(alone, [pt(0.95, -0.9)]);
    }

    /// A part moving right by `v` per frame beside a static edge: its features at
    /// `x <= edge`, the edge's static corners at `x = edge + 0.02` (6 px on).
    fn part_beside_edge(part_xs: &[f64], edge: f64, v: f64) -> Vec<Displacement> {
        let mut moves: Vec<Displacement> = part_xs
            .iter()
            .filter(|&&x| x <= edge)
            .map(|&x| Displacement {
                at: pt(x, 0.0),
                by: [v, 0.0],
            })
            .collect();
        for y in [-0.02, 0.0, 0.02] {
            moves.push(Displacement {
                at: pt(edge + 0.02, y),
                by: [0.0, 0.0],
            });
        }
        moves
    }

    #[test]
    fn a_point_sliding_under_an_edge_goes_on_with_its_part() {
        // The part's tip at x = 0 and two body features behind it move right at 2 px a
        // frame toward a static occluding edge at x = 0.012; its features vanish past it.
        let v = 2.0 / 320.0;
        let mut tip = Carried::new(vec![pt(0.0, 0.0)]);
        for u in 0..8 {
            let shift = v * f64::from(u);
            let xs = [shift, shift - 0.03, shift - 0.05];
            tip.step(&part_beside_edge(&xs, 0.012, v));
        }
        // Eight frames of 2 px: 16 px = 0.05, though the tip's own corner was lost after
        // about two frames and the edge's static corners were nearer than the body.
        assert!(
            (tip.positions()[0].x - 8.0 * v).abs() < 1e-9,
            "{:?}",
            tip.positions()
        );
    }

    #[test]
    fn a_moving_point_passes_a_static_corner_and_stops_with_its_part() {
        // A part moving right at 2 px a frame (its features 0.03 behind and above the
        // point) past a static corner at x = 0.02 beside the point's path, then stopping.
        let v = 2.0 / 320.0;
        let mut point = Carried::new(vec![pt(0.0, 0.0)]);
        let moves_at = |u: usize, by: f64| -> Vec<Displacement> {
            let shift = v * u as f64;
            vec![
                Displacement {
                    at: pt(shift - 0.03, 0.0),
                    by: [by, 0.0],
                },
                Displacement {
                    at: pt(shift, -0.03),
                    by: [by, 0.0],
                },
                Displacement {
                    at: pt(0.02, 0.002),
                    by: [0.0, 0.0],
                },
            ]
        };
        for u in 0..8 {
            point.step(&moves_at(u, v));
        }
        assert!((point.positions()[0].x - 8.0 * v).abs() < 1e-9);
        for _ in 0..3 {
            point.step(&moves_at(8, 0.0));
        }
        assert!((point.positions()[0].x - 8.0 * v).abs() < 1e-9);
    }
}
