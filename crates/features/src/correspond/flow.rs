//! Optical flow of a frame's features into the next frame (pyramidal KLT with a
//! forward-backward check, [`crate::KltTracker`]) and the re-association of the flowed
//! features with the next frame's detections.
//!
//! Why flow: keypoints at a task's parts are re-detected in nearly every frame but look alike
//! to BRIEF (a peg's four corners), so following them by flow and taking the nearest
//! detection keeps far more of them in correspondence than descriptor matching does
//! (docs/LEARNING.md).

use geotask_geometry::{ImageSize, Point};

use super::{point_distance, segment_distance};
use crate::error::Result;
use crate::klt::{KltPyramid, KltTracker};
use crate::patch::FrameFeatures;

/// Radius (normalised units) within which a flowed keypoint takes the nearest detection of
/// the next frame: 0.04, 13 px at 640 wide. Measured on the insertion demo (docs/LEARNING.md):
/// flowed points land several pixels from their re-detection (keypoints of coarse pyramid
/// levels are placed on a 2-4 px grid), so 0.01 kept fewer correspondences than BRIEF
/// matching; the share saturates at 0.04.
pub const FLOW_POINT_RADIUS: f64 = 0.04;

/// Radius (normalised) for a flowed segment's endpoints, in the better of the two
/// orientations ([`segment_distance`]): 0.03 (~10 px), since LSD's endpoints slide along the
/// line between frames.
pub const FLOW_SEGMENT_RADIUS: f64 = 0.03;

/// Where optical flow carried each feature of frame `t` in frame `t + 1` (normalised);
/// `None` where the track was lost.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Flow {
    /// Per keypoint of frame `t`.
    pub points: Vec<Option<Point>>,
    /// Per segment of frame `t`: both endpoints, `None` if either was lost.
    pub segments: Vec<Option<[Point; 2]>>,
}

/// Carries every keypoint (its level-0 pixel position) and segment endpoint of `features`
/// (frame `t`, pyramid `prev`) into frame `t + 1` (pyramid `next`) with `klt`; a feature
/// whose track is not [`crate::TrackStatus::Tracked`] is `None`. One entry per record, in
/// record order.
///
/// Preconditions: `prev` was built from the image `features` came from, `next` from an image
/// of the same size.
///
/// # Errors
/// The tracker's errors (pyramids of different sizes, ...), a geometry error for a
/// zero-sized frame or a non-finite tracked position.
pub fn flow(
    klt: &KltTracker,
    prev: &KltPyramid,
    next: &KltPyramid,
    features: &FrameFeatures,
) -> Result<Flow> {
    let size = ImageSize::new(features.width, features.height)?;
    let mut px: Vec<[f32; 2]> = features
        .keypoints
        .iter()
        .map(|k| [k.keypoint.x, k.keypoint.y])
        .collect();
    let n = px.len();
    for s in &features.segments {
        let [a, b] = s.endpoints.map(|p| size.to_pixels(p));
        px.push([a.0 as f32, a.1 as f32]);
        px.push([b.0 as f32, b.1 as f32]);
    }
    let tracks = klt.track(prev, next, &px)?;
    let carried = |i: usize| -> Result<Option<Point>> {
        match tracks.get(i).filter(|t| t.is_tracked()) {
            Some(t) => Ok(Some(size.normalise(f64::from(t.x), f64::from(t.y))?)),
            None => Ok(None),
        }
    };
    Ok(Flow {
        points: (0..n).map(carried).collect::<Result<_>>()?,
        segments: (0..(px.len() - n) / 2)
            .map(|s| {
                Ok(carried(n + 2 * s)?
                    .zip(carried(n + 2 * s + 1)?)
                    .map(|(a, b)| [a, b]))
            })
            .collect::<Result<_>>()?,
    })
}

/// One-to-one nearest assignment of `from[i]` (absent where lost) to `to[j]` under `dist`:
/// `i -> j` when `j` is the nearest of `to` to `from[i]` within `radius` and `i` the nearest
/// of `from` to `to[j]` (ties to the lower index). One entry per element of `from`; the
/// result is injective.
pub fn mutual_nearest<A, B>(
    from: &[Option<A>],
    to: &[B],
    radius: f64,
    dist: impl Fn(&A, &B) -> f64,
) -> Vec<Option<u16>> {
    let nearest_to = |i: usize| -> Option<(usize, f64)> {
        let a = from[i].as_ref()?;
        to.iter()
            .enumerate()
            .map(|(j, b)| (j, dist(a, b)))
            .filter(|&(_, d)| d <= radius)
            .min_by(|x, y| x.1.total_cmp(&y.1))
    };
    let nearest_from = |j: usize| -> Option<usize> {
        from.iter()
            .enumerate()
            .filter_map(|(i, a)| Some((i, dist(a.as_ref()?, &to[j]))))
            .min_by(|x, y| x.1.total_cmp(&y.1))
            .map(|(i, _)| i)
    };
    (0..from.len())
        .map(|i| {
            let (j, _) = nearest_to(i)?;
            (nearest_from(j) == Some(i))
                .then(|| u16::try_from(j).ok())
                .flatten()
        })
        .collect()
}

/// `by_flow` with, for each feature that flow lost (`flow[i]` is `None`), the matching's
/// target `matched[i]` where no other feature has taken it (features in index order).
pub fn keep_matches_where_lost<T>(
    mut by_flow: Vec<Option<u16>>,
    flow: &[Option<T>],
    matched: &[Option<u16>],
) -> Vec<Option<u16>> {
    let mut taken: std::collections::HashSet<u16> = by_flow.iter().flatten().copied().collect();
    for (i, slot) in by_flow.iter_mut().enumerate() {
        if flow.get(i).is_some_and(Option::is_none)
            && let Some(&Some(j)) = matched.get(i)
            && taken.insert(j)
        {
            *slot = Some(j);
        }
    }
    by_flow
}

/// The keypoint correspondences by flow: keypoint `i` of frame `t`, carried to `flow[i]`,
/// corresponds to the detection of `next` (frame `t + 1`, normalised) nearest to it, if within
/// `radius` (normalised; [`FLOW_POINT_RADIUS`] for videos) and one-to-one
/// ([`mutual_nearest`]); a keypoint that flow lost keeps its descriptor match `matched[i]` if
/// that detection is not taken ([`keep_matches_where_lost`]). One entry per element of `flow`.
pub fn reassociate_points(
    flow: &[Option<Point>],
    matched: &[Option<u16>],
    next: &[Point],
    radius: f64,
) -> Vec<Option<u16>> {
    keep_matches_where_lost(
        mutual_nearest(flow, next, radius, point_distance),
        flow,
        matched,
    )
}

/// [`reassociate_points`] for segments: distances by [`segment_distance`] between the flowed
/// endpoints and the next frame's segments, within `radius` ([`FLOW_SEGMENT_RADIUS`] for
/// videos).
pub fn reassociate_segments(
    flow: &[Option<[Point; 2]>],
    matched: &[Option<u16>],
    next: &[[Point; 2]],
    radius: f64,
) -> Vec<Option<u16>> {
    keep_matches_where_lost(
        mutual_nearest(flow, next, radius, segment_distance),
        flow,
        matched,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{FeatureExtractor, KltParams, LsdParams, OrbParams, synthetic};

    fn pt(x: f64, y: f64) -> Point {
        Point::new(x, y).unwrap()
    }

    #[test]
    fn flow_follows_a_shifted_frame_and_lost_tracks_stay_lost() {
        let a = synthetic::texture(160, 120, 3);
        let mut b = a.clone();
        for (x, y, p) in b.enumerate_pixels_mut() {
            *p = *a.get_pixel(x.saturating_sub(2), y);
        }
        let mut features = FeatureExtractor::new(OrbParams::default(), LsdParams::default())
            .unwrap()
            .extract(&a)
            .unwrap();
        features.keypoints.truncate(20);
        features.segments.truncate(4);
        let klt = KltTracker::new(KltParams::default()).unwrap();
        let (pa, pb) = (klt.pyramid(&a).unwrap(), klt.pyramid(&b).unwrap());
        let f = flow(&klt, &pa, &pb, &features).unwrap();
        assert_eq!(f.points.len(), features.keypoints.len());
        assert_eq!(f.segments.len(), features.segments.len());
        // 2 px right is 2 * 2 / 160 = 0.025 normalised.
        let tracked: Vec<_> = f
            .points
            .iter()
            .zip(&features.keypoints)
            .filter_map(|(q, k)| q.map(|q| (q, k.point)))
            .collect();
        assert!(tracked.len() * 10 >= features.keypoints.len() * 7);
        let good = tracked
            .iter()
            .filter(|(q, p)| (q.x - p.x - 0.025).abs() < 0.01 && (q.y - p.y).abs() < 0.01)
            .count();
        assert!(
            good * 10 >= tracked.len() * 9,
            "{good} of {}",
            tracked.len()
        );
        // Into a blank frame nothing can be tracked: every track is lost.
        let blank = image::GrayImage::new(160, 120);
        let pblank = klt.pyramid(&blank).unwrap();
        let lost = flow(&klt, &pa, &pblank, &features).unwrap();
        assert!(lost.points.iter().all(Option::is_none));
        assert!(lost.segments.iter().all(Option::is_none));
        // A lost keypoint stays lost through re-association unless a match keeps it.
        let next = features.points();
        let none = vec![None; lost.points.len()];
        assert!(
            reassociate_points(&lost.points, &none, &next, FLOW_POINT_RADIUS)
                .iter()
                .all(Option::is_none)
        );
    }

    #[test]
    fn flow_correspondence_takes_the_nearest_detection_one_to_one() {
        let next = [pt(0.5, 0.5), pt(0.0, 0.0), pt(0.02, 0.0), pt(-0.5, 0.0)];
        // Matching: 0 -> 3, 1 -> 3 (lost by flow, but 3 is taken), 2 -> 0, 3 -> 2.
        let matched = [Some(3), Some(3), Some(0), Some(2)];
        let flowed = [
            // Lands 0.005 from detection 1, 0.015 from 2: takes 1.
            Some(pt(0.005, 0.0)),
            None,
            // Beyond the radius of every detection: no correspondence.
            Some(pt(0.9, -0.9)),
            // Lands on detection 3 (and is its nearest flowed point).
            Some(pt(-0.51, 0.0)),
        ];
        assert_eq!(
            reassociate_points(&flowed, &matched, &next, FLOW_POINT_RADIUS),
            vec![Some(1), None, None, Some(3)]
        );
        // Two flowed points nearest the same detection: only the nearer takes it.
        assert_eq!(
            mutual_nearest(
                &[Some(pt(0.001, 0.0)), Some(pt(0.004, 0.0))],
                &[pt(0.0, 0.0), pt(0.9, 0.9)],
                FLOW_POINT_RADIUS,
                point_distance
            ),
            vec![Some(0), None]
        );
        // Segment 0 flowed reversed onto next segment 1; segment 1 lost, keeps its match.
        let next_segments = [[pt(0.0, 0.0), pt(0.5, 0.0)], [pt(0.0, 0.3), pt(0.5, 0.3)]];
        assert_eq!(
            reassociate_segments(
                &[Some([pt(0.5, 0.31), pt(0.0, 0.29)]), None],
                &[None, Some(0)],
                &next_segments,
                FLOW_SEGMENT_RADIUS
            ),
            vec![Some(1), Some(0)]
        );
    }

    #[test]
    fn a_lost_feature_keeps_only_an_untaken_match() {
        let by_flow = vec![Some(1), None, None];
        let flowed = [Some(()), None, None];
        // Feature 1 was lost and matched to 1 (taken by feature 0); feature 2 lost, matched to 0.
        let kept = keep_matches_where_lost(by_flow, &flowed, &[Some(4), Some(1), Some(0)]);
        assert_eq!(kept, vec![Some(1), None, Some(0)]);
    }
}
