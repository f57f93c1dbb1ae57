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
