//! Frame-to-frame correspondence of a frame's features (thesis 5.4.5: the consecutive-frame
//! matches that GCR and the to-goal score rest on): the one home of "which feature of frame
//! `t + 1` is this feature of frame `t`", usable on live frames as well as on recorded videos.
//!
//! - [`select`]: which of ORB's detections become a frame's candidates
//!   ([`KeypointSelection`], [`select_features`]).
//! - [`gate`]: descriptor matching within a spatial gate ([`match_frames`],
//!   [`match_keypoints`], [`match_segments`]) giving [`Matches`].
//! - [`flow`](mod@flow): KLT optical flow of a frame's keypoints and segment endpoints
//!   into the next frame ([`flow()`], giving a [`Flow`]) and the re-association of flowed
//!   features with the next frame's detections ([`reassociate_points`],
//!   [`reassociate_segments`], [`mutual_nearest`]).
//! - [`carry`](mod@carry): positions chained through the flow of many frames
//!   ([`displacements`], [`Carried`], [`carry()`]).
//!
//! Every position is in normalised image coordinates (eq. 7.1: the image spans `[-1, 1]` on
//! both axes); every index is a record index of its frame, as a `u16` (features past index
//! 65535 are never matched). Nothing here knows of instances, constraints or a cache format:
//! those stay with the learner.

pub mod carry;
pub mod flow;
pub mod gate;
pub mod select;

pub use carry::{
    CARRY_AGREE_SHARE, CARRY_MOVING, CARRY_NEIGHBOURS, CARRY_RADIUS, CARRY_SNAP, Carried,
    Displacement, carry, displacements,
};
pub use flow::{
    FLOW_POINT_RADIUS, FLOW_SEGMENT_RADIUS, Flow, flow, keep_matches_where_lost, mutual_nearest,
    reassociate_points, reassociate_segments,
};
pub use gate::{MatchGate, SEGMENT_MAX_ANGLE_DEG, match_frames, match_keypoints, match_segments};
pub use select::{
    KeypointSelection, SPREAD_GRID, SPREAD_MIN_SEPARATION, select_features, select_keypoints,
};

use geotask_geometry::Point;

/// Which feature of frame `t + 1` each feature of frame `t` corresponds to; `None` where it
/// has none. Both lists are injective where built by this module (no two features of frame
/// `t` share a counterpart).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Matches {
    /// Per keypoint of frame `t`, the index of its keypoint in frame `t + 1`.
    pub keypoints: Vec<Option<u16>>,
    /// Per segment of frame `t`, the index of its segment in frame `t + 1`.
    pub segments: Vec<Option<u16>>,
}

/// Distance between two normalised points (normalised units).
pub fn point_distance(a: &Point, b: &Point) -> f64 {
    (a.x - b.x).hypot(a.y - b.y)
}

/// Distance between two segments given by their normalised endpoints: the larger endpoint
/// distance in the better of the two orientations (a segment's direction is arbitrary), so
/// `[p, q]` and `[q, p]` are at distance zero.
pub fn segment_distance(a: &[Point; 2], b: &[Point; 2]) -> f64 {
    point_distance(&a[0], &b[0])
        .max(point_distance(&a[1], &b[1]))
        .min(point_distance(&a[0], &b[1]).max(point_distance(&a[1], &b[0])))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_distance_ignores_orientation() {
        let p = |x, y| Point::new(x, y).unwrap();
        let a = [p(0.0, 0.0), p(0.5, 0.0)];
        assert_eq!(segment_distance(&a, &[a[1], a[0]]), 0.0);
        // Shifted by 0.1 along y: each endpoint 0.1 away.
        let b = [p(0.0, 0.1), p(0.5, 0.1)];
        assert!((segment_distance(&a, &b) - 0.1).abs() < 1e-15);
        assert!((point_distance(&a[0], &b[0]) - 0.1).abs() < 1e-15);
    }
}
