//! A synthetic point-to-point demonstration for tests and the demo: `points` keypoints with
//! fixed random appearances (descriptor rows); one pair approaches steadily while the others
//! wander by a random walk. Each frame lists its keypoints in a fresh random order, so only
//! appearance (never the index) identifies a point; the matches between consecutive frames
//! are the true identities (standing in for the tracker).

use geotask_geometry::Point;
use geotask_taskfn::{FrameInput, NodeRows};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::data::{Demo, FrameMatches};
use crate::error::{Error, Result};

/// Settings of [`approaching_pair`]. Defaults: 6 points, 40 frames, 16-long descriptors,
/// descriptor noise 0.05, random-walk step 0.04 (normalised units), feature-settings hash 0.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticParams {
    /// Keypoints per frame (>= 3).
    pub points: usize,
    /// Frames (>= 2).
    pub frames: usize,
    /// Descriptor length.
    pub dim: usize,
    /// Per-frame descriptor noise amplitude.
    pub noise: f32,
    /// Random-walk step of the distractors.
    pub step: f64,
    /// Seed of the appearances (shared between training and held-out sequences).
    pub appearance_seed: u64,
    /// Seed of the motion and the listing order.
    pub motion_seed: u64,
    /// Feature-settings hash stamped on every frame.
    pub feature_settings: u64,
}

impl Default for SyntheticParams {
    fn default() -> Self {
        Self {
            points: 6,
            frames: 40,
            dim: 16,
            noise: 0.05,
            step: 0.04,
            appearance_seed: 1,
            motion_seed: 2,
            feature_settings: 0,
        }
    }
}

/// A synthetic demo and, per frame, the instance pair (sorted keypoint indices of that frame)
/// of the approaching points: the ground truth of "correct selection".
pub fn approaching_pair(params: &SyntheticParams) -> Result<(Demo, Vec<[u16; 2]>)> {
    if params.points < 3 || params.points > 1000 || params.frames < 2 || params.dim == 0 {
        return Err(Error::OutOfRange {
            field: "points/frames/dim",
            value: params.points as f64,
            expected: "points in 3..=1000, frames >= 2, dim >= 1",
        });
    }
    let mut look = ChaCha8Rng::seed_from_u64(params.appearance_seed);
    let appearance: Vec<Vec<f32>> = (0..params.points)
        .map(|_| (0..params.dim).map(|_| look.random::<f32>()).collect())
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(params.motion_seed);
    let mut pos: Vec<[f64; 2]> = (0..params.points)
        .map(|_| [rng.random_range(-0.8..0.8), rng.random_range(-0.8..0.8)])
        .collect();
    // The pair (identities 0 and 1) starts well apart and closes to 2% of its start.
    pos[1] = [-pos[0][0].signum() * 0.7, -pos[0][1].signum() * 0.6];
    let start = pos[1];
    let target = pos[0];
    let mut frames = Vec::with_capacity(params.frames);
    let mut orders: Vec<Vec<usize>> = Vec::with_capacity(params.frames);
    let mut truth = Vec::with_capacity(params.frames);
    for t in 0..params.frames {
        let s = t as f64 / (params.frames - 1) as f64;
        let k = 1.0 - 0.98 * s;
        pos[1] = [
            target[0] + (start[0] - target[0]) * k,
            target[1] + (start[1] - target[1]) * k,
        ];
        if t > 0 {
            for p in pos.iter_mut().skip(2) {
                for c in p.iter_mut() {
                    *c = (*c + rng.random_range(-params.step..params.step)).clamp(-0.95, 0.95);
                }
            }
        }
        let mut order: Vec<usize> = (0..params.points).collect();
        order.shuffle(&mut rng);
        let mut points = Vec::with_capacity(params.points);
        let mut values = Vec::with_capacity(params.points * params.dim);
        for &id in &order {
            points.push(Point::new(pos[id][0], pos[id][1])?);
            values.extend(
                appearance[id]
                    .iter()
                    .map(|v| v + params.noise * (rng.random::<f32>() - 0.5)),
            );
        }
        let slot = |id: usize| order.iter().position(|&o| o == id).unwrap_or(0) as u16;
        let (a, b) = (slot(0), slot(1));
        truth.push([a.min(b), a.max(b)]);
        frames.push(FrameInput {
            feature_settings: params.feature_settings,
            points,
            segments: Vec::new(),
            rows: NodeRows {
                dim: params.dim,
                values,
            },
        });
        orders.push(order);
    }
    let matches = (0..params.frames - 1)
        .map(|t| {
            let keypoints: Vec<Option<u16>> = orders[t]
                .iter()
                .map(|id| orders[t + 1].iter().position(|o| o == id).map(|i| i as u16))
                .collect();
            // The exact flow: where each point is in the next frame.
            let flow_points = keypoints
                .iter()
                .map(|j| j.and_then(|j| frames[t + 1].points.get(usize::from(j)).copied()))
                .collect();
            FrameMatches {
                keypoints,
                segments: Vec::new(),
                flow_points,
                flow_segments: Vec::new(),
            }
        })
        .collect();
    Ok((
        Demo {
            name: format!("synthetic-{}", params.motion_seed),
            frames,
            matches,
            truth: Vec::new(),
        },
        truth,
    ))
}

/// Settings of [`moving_square`], the pixel trainer's synthetic scene. Defaults: 128 x 128
/// frames, a 16-px bright square (grey 240), a dark 20-px target outline (grey 10) centred
/// at (64, 64), a static texture of 8 x 8 blocks (grey 40..140) from `texture_seed` 1, no
/// per-frame noise.
#[derive(Debug, Clone, PartialEq)]
pub struct SquareParams {
    /// Frame side, pixels (32..=1024).
    pub frame_side: u32,
    /// The moving square's side, pixels (2..frame_side / 2).
    pub square: u32,
    /// Centre of the target outline, pixels.
    pub target: (f64, f64),
    /// Seed of the background texture (the same in every frame).
    pub texture_seed: u64,
    /// Amplitude of the per-frame uniform grey noise (0: none).
    pub noise: u8,
    /// Seed of the per-frame noise.
    pub noise_seed: u64,
}

impl Default for SquareParams {
    fn default() -> Self {
        Self {
            frame_side: 128,
            square: 16,
            target: (64.0, 64.0),
            texture_seed: 1,
            noise: 0,
            noise_seed: 2,
        }
    }
}

/// `frames` grey frames of a bright square whose centre moves in equal steps from `from` to
/// `to` (pixels) over a textured background with a target outline at `params.target`: an
/// approach when `to` is the target, a retreat when `from` is.
pub fn moving_square(
    params: &SquareParams,
    from: (f64, f64),
    to: (f64, f64),
    frames: usize,
) -> Result<Vec<image::GrayImage>> {
    let n = params.frame_side;
    if !(32..=1024).contains(&n) || params.square < 2 || params.square >= n / 2 || frames < 2 {
        return Err(Error::OutOfRange {
            field: "frame_side/square/frames",
            value: f64::from(n),
            expected: "frame side 32..=1024, square 2..side/2, frames >= 2",
        });
    }
    let mut texture = ChaCha8Rng::seed_from_u64(params.texture_seed);
    let blocks = n.div_ceil(8);
    let shades: Vec<u8> = (0..blocks * blocks)
        .map(|_| texture.random_range(40..=140u8))
        .collect();
    let mut noise = ChaCha8Rng::seed_from_u64(params.noise_seed);
    let (tx, ty) = params.target;
    let outer = f64::from(params.square) / 2.0 + 2.0;
    let half = f64::from(params.square) / 2.0;
    Ok((0..frames)
        .map(|k| {
            let s = k as f64 / (frames - 1) as f64;
            let (cx, cy) = (from.0 + (to.0 - from.0) * s, from.1 + (to.1 - from.1) * s);
            image::GrayImage::from_fn(n, n, |x, y| {
                let (px, py) = (f64::from(x) + 0.5, f64::from(y) + 0.5);
                let (dx, dy) = ((px - tx).abs(), (py - ty).abs());
                let mut v = if dx.max(dy) <= outer && dx.max(dy) > outer - 2.0 {
                    10
                } else {
                    shades[((y / 8) * blocks + x / 8) as usize]
                };
                if (px - cx).abs() <= half && (py - cy).abs() <= half {
                    v = 240;
                }
                if params.noise > 0 {
                    let e = noise.random_range(0..=params.noise);
                    v = v.saturating_add(e);
                }
                image::Luma([v])
            })
        })
        .collect())
}
