//! Which of ORB's detections become a frame's candidates (thesis 5.4.2 keeps a fixed number
//! of keypoints per frame): ORB's strongest, or spread over the frame.

use serde::{Deserialize, Serialize};

use crate::patch::FrameFeatures;

/// How a frame's `max_keypoints` candidates are chosen among ORB's detections (all pyramid
/// levels).
///
/// ORB lists its keypoints best first *within each pyramid level*, level 0 first, so keeping
/// its first `m` keeps the `m` strongest full-resolution corners — on a textured scene they
/// cluster on the most textured region (a poster, a printed box) and the task's parts are
/// often not among the candidates at all (measured: docs/LEARNING.md). `Spread` is the
/// bucketing that ORB-SLAM-style front ends use for the same reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum KeypointSelection {
    /// ORB's first `max_keypoints`.
    #[cfg_attr(feature = "clap", value(name = "strongest"))]
    Strongest,
    /// All levels by Harris response, a detection within [`SPREAD_MIN_SEPARATION`] of the
    /// frame width of a kept one dropped (the same corner found at two scales), then taken
    /// round-robin over a [`SPREAD_GRID`] grid of cells (4 x 3: of 1 x 1, 4 x 3, 8 x 6 and
    /// 16 x 12, the one whose candidates most often held a correct pair on simulated sorting,
    /// insertion and screwing videos; docs/LEARNING.md): first the best of every cell, then
    /// every cell's second best, and so on, until `max_keypoints` are kept. The kept
    /// keypoints are listed in that order.
    #[cfg_attr(feature = "clap", value(name = "spread"))]
    #[default]
    Spread,
}

/// Columns and rows of the [`KeypointSelection::Spread`] grid.
pub const SPREAD_GRID: (usize, usize) = (4, 3);
/// Smallest distance between two kept keypoints under [`KeypointSelection::Spread`], as a
/// share of the frame width (8 px at 640).
pub const SPREAD_MIN_SEPARATION: f32 = 1.0 / 80.0;

/// The candidates of one frame: `features` with its keypoints chosen by `selection` (at most
/// `max_keypoints`, in [`select_keypoints`]'s order) and its segments cut to `max_segments`
/// (longest first). Everything downstream takes the frame's records in the returned order.
pub fn select_features(
    features: &FrameFeatures,
    selection: KeypointSelection,
    max_keypoints: usize,
    max_segments: usize,
) -> FrameFeatures {
    FrameFeatures {
        width: features.width,
        height: features.height,
        patch_side_px: features.patch_side_px,
        keypoints: select_keypoints(features, selection, max_keypoints)
            .into_iter()
            .map(|i| features.keypoints[i].clone())
            .collect(),
        segments: features
            .segments
            .iter()
            .take(max_segments)
            .cloned()
            .collect(),
    }
}

/// Indices into `features.keypoints` of `selection`'s choice of at most `max_keypoints`,
/// in the order they are kept (distinct indices).
///
/// Precondition for [`KeypointSelection::Spread`]: keypoint positions are level-0 pixels
/// inside the frame (ORB's); a position outside falls into the nearest border cell.
pub fn select_keypoints(
    features: &FrameFeatures,
    selection: KeypointSelection,
    max_keypoints: usize,
) -> Vec<usize> {
    match selection {
        KeypointSelection::Strongest => (0..features.keypoints.len().min(max_keypoints)).collect(),
        KeypointSelection::Spread => spread(features, max_keypoints),
    }
}

/// Indices of [`KeypointSelection::Spread`]'s choice.
fn spread(features: &FrameFeatures, m: usize) -> Vec<usize> {
    let kps = &features.keypoints;
    let mut order: Vec<usize> = (0..kps.len()).collect();
    // Strongest first; ties (and NaN-free responses are guaranteed by ORB) by record order.
    order.sort_by(|&a, &b| {
        kps[b]
            .keypoint
            .response
            .total_cmp(&kps[a].keypoint.response)
            .then(a.cmp(&b))
    });
    let (cols, rows) = SPREAD_GRID;
    let (w, h) = (features.width.max(1) as f32, features.height.max(1) as f32);
    let min_d2 = (SPREAD_MIN_SEPARATION * w).powi(2);
    let cell = |i: usize| {
        let k = &kps[i].keypoint;
        let c = ((k.x / w * cols as f32) as usize).min(cols - 1);
        let r = ((k.y / h * rows as f32) as usize).min(rows - 1);
        r * cols + c
    };
    // Per cell, its distinct detections strongest first.
    let mut kept: Vec<usize> = Vec::new();
    let mut cells: Vec<Vec<usize>> = vec![Vec::new(); cols * rows];
    for &i in &order {
        let (x, y) = (kps[i].keypoint.x, kps[i].keypoint.y);
        let duplicate = kept.iter().any(|&j| {
            let (u, v) = (kps[j].keypoint.x, kps[j].keypoint.y);
            (u - x).powi(2) + (v - y).powi(2) < min_d2
        });
        if !duplicate {
            kept.push(i);
            cells[cell(i)].push(i);
        }
    }
    let mut chosen = Vec::with_capacity(m.min(kept.len()));
    let deepest = cells.iter().map(Vec::len).max().unwrap_or(0);
    'rounds: for round in 0..deepest {
        for c in &cells {
            if chosen.len() == m {
                break 'rounds;
            }
            if let Some(&i) = c.get(round) {
                chosen.push(i);
            }
        }
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{FeatureExtractor, LsdParams, OrbParams, synthetic};

    #[test]
    fn spread_selection_covers_the_frame_without_duplicates() {
        // A textured left half and a sparser right half: the strongest corners crowd left.
        let mut img = synthetic::texture(320, 240, 5);
        for (x, _, p) in img.enumerate_pixels_mut() {
            if x >= 160 {
                p.0[0] = p.0[0] / 4 + 96;
            }
        }
        let features = FeatureExtractor::new(OrbParams::default(), LsdParams::default())
            .unwrap()
            .extract(&img)
            .unwrap();
        let strongest = select_features(&features, KeypointSelection::Strongest, 40, 5);
        assert_eq!(strongest.keypoints[..], features.keypoints[..40]);
        assert!(strongest.segments.len() <= 5);
        assert_eq!(
            strongest.segments[..],
            features.segments[..strongest.segments.len()]
        );
        let spread = select_features(&features, KeypointSelection::Spread, 40, 5);
        assert_eq!(spread.keypoints.len(), 40);
        let min = SPREAD_MIN_SEPARATION * 320.0;
        for (i, a) in spread.keypoints.iter().enumerate() {
            for b in &spread.keypoints[i + 1..] {
                let d = (a.keypoint.x - b.keypoint.x).hypot(a.keypoint.y - b.keypoint.y);
                assert!(d >= min, "two kept keypoints {d} px apart");
            }
        }
        let cells = |f: &FrameFeatures| {
            let mut seen = std::collections::BTreeSet::new();
            for k in &f.keypoints {
                seen.insert(((k.keypoint.x / 40.0) as u32, (k.keypoint.y / 40.0) as u32));
            }
            seen.len()
        };
        assert!(
            cells(&spread) > cells(&strongest),
            "spread {} cells, strongest {}",
            cells(&spread),
            cells(&strongest)
        );
        let right =
            |f: &FrameFeatures| f.keypoints.iter().filter(|k| k.keypoint.x >= 160.0).count();
        assert!(right(&spread) > right(&strongest));
        // Deterministic, and the indices are distinct.
        assert_eq!(
            select_features(&features, KeypointSelection::Spread, 40, 5),
            spread
        );
        let mut idx = select_keypoints(&features, KeypointSelection::Spread, 40);
        idx.sort_unstable();
        idx.dedup();
        assert_eq!(idx.len(), 40);
    }

    #[test]
    fn spread_takes_every_cells_best_first() {
        let features = FeatureExtractor::new(OrbParams::default(), LsdParams::default())
            .unwrap()
            .extract(&synthetic::texture(320, 240, 9))
            .unwrap();
        let (cols, rows) = SPREAD_GRID;
        let chosen = select_keypoints(&features, KeypointSelection::Spread, cols * rows);
        let cell = |i: usize| {
            let k = &features.keypoints[i].keypoint;
            let c = ((k.x / 320.0 * cols as f32) as usize).min(cols - 1);
            let r = ((k.y / 240.0 * rows as f32) as usize).min(rows - 1);
            r * cols + c
        };
        // Round one takes one keypoint from every non-empty cell, in cell order; round two
        // starts again at the first cell.
        let cells: Vec<usize> = chosen.iter().map(|&i| cell(i)).collect();
        let first_round = cells.windows(2).take_while(|w| w[0] < w[1]).count() + 1;
        assert!(first_round >= cols * rows / 2, "{cells:?}");
        assert_eq!(chosen.len(), cols * rows);
        if first_round < cells.len() {
            assert!(cells[first_round] <= cells[0], "{cells:?}");
        }
        // Fewer than asked only when the frame has fewer.
        assert!(select_keypoints(&features, KeypointSelection::Strongest, 0).is_empty());
        let all = select_keypoints(&features, KeypointSelection::Strongest, usize::MAX);
        assert_eq!(all.len(), features.keypoints.len());
    }

    #[test]
    fn selection_parses_and_serialises_as_before() {
        #[cfg(feature = "clap")]
        {
            use clap::ValueEnum;
            assert_eq!(
                KeypointSelection::from_str("spread", false),
                Ok(KeypointSelection::Spread)
            );
            assert!(KeypointSelection::from_str("best", false).is_err());
        }
        // The features cache's key hashes this JSON: it must not change.
        assert_eq!(
            serde_json::to_string(&KeypointSelection::Strongest).unwrap(),
            "\"strongest\""
        );
        assert_eq!(KeypointSelection::default(), KeypointSelection::Spread);
    }
}
