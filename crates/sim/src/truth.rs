//! Per-frame ground truth (poses, projected task-relevant points and segments with
//! visibility, joint states, task errors) and the evaluation rule that decides whether a
//! selected keypoint or segment is *correct* (Table 5.1's Acc) — the one place that rule lives.
//!
//! The JSON form of [`FrameTruth`] is the `/sim/ground_truth` topic of generated MCAP files;
//! its schema is documented in `docs/SIM.md` and versioned by [`TRUTH_SCHEMA_VERSION`].

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::error::{Result, invalid};
use crate::task::{Body, ConstraintSpec};

/// Version of the ground-truth JSON schema (bumped on any incompatible change).
pub const TRUTH_SCHEMA_VERSION: u32 = 1;

/// A pose as translation (metres) and unit quaternion `[x, y, z, w]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseTruth {
    /// Translation, metres.
    pub translation_m: [f64; 3],
    /// Rotation quaternion `[x, y, z, w]`.
    pub rotation_xyzw: [f64; 4],
}

impl From<&Isometry3<f64>> for PoseTruth {
    fn from(p: &Isometry3<f64>) -> Self {
        let t = p.translation.vector;
        let q = p.rotation.coords;
        Self {
            translation_m: [t.x, t.y, t.z],
            rotation_xyzw: [q.x, q.y, q.z, q.w],
        }
    }
}

impl PoseTruth {
    /// Back to an isometry (the quaternion is renormalised).
    pub fn to_isometry(&self) -> Isometry3<f64> {
        let [x, y, z, w] = self.rotation_xyzw;
        let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        Isometry3::from_parts(
            nalgebra::Translation3::from(nalgebra::Vector3::from(self.translation_m)),
            q,
        )
    }
}

/// One projected alternative of a point part.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointTruth {
    /// Part name.
    pub part: String,
    /// Tool or target.
    pub body: Body,
    /// Index among the part's alternatives (0 = primary).
    pub index: usize,
    /// Pixel column (distortion applied).
    pub u_px: f64,
    /// Pixel row.
    pub v_px: f64,
    /// Depth, metres (negative or zero when behind the camera).
    pub depth_m: f64,
    /// Inside the image and unoccluded.
    pub visible: bool,
}

/// One projected alternative of an edge part.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentTruth {
    /// Part name.
    pub part: String,
    /// Tool or target.
    pub body: Body,
    /// Index among the part's alternatives.
    pub index: usize,
    /// Endpoints `[[u, v], [u, v]]`, pixels.
    pub endpoints_px: [[f64; 2]; 2],
    /// Fraction of 9 samples along the segment that are in the image and unoccluded.
    pub visible_fraction: f64,
    /// `visible_fraction >= 0.5`.
    pub visible: bool,
}

/// The image error of one constraint, between the primary alternatives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConstraintTruth {
    /// The constraint.
    pub spec: ConstraintSpec,
    /// PP: pixel distance; PL: pixel distance of point to line; LL: sine of the angle.
    pub image_error: f64,
}

/// Everything known about one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameTruth {
    /// Schema version ([`TRUTH_SCHEMA_VERSION`]).
    pub schema_version: u32,
    /// Frame number in the video, from 0.
    pub frame_index: u32,
    /// Time of the frame, seconds from the video's start.
    pub time_secs: f64,
    /// Task name.
    pub task: String,
    /// Camera pose (OpenCV axes).
    pub world_from_camera: PoseTruth,
    /// Tool pose.
    pub world_from_tool: PoseTruth,
    /// Target pose.
    pub world_from_target: PoseTruth,
    /// Robot joint positions (radians), robot videos only.
    pub joint_positions_rad: Option<Vec<f64>>,
    /// Every alternative of every point part.
    pub points: Vec<PointTruth>,
    /// Every alternative of every edge part.
    pub segments: Vec<SegmentTruth>,
    /// The constraints' image errors.
    pub constraints: Vec<ConstraintTruth>,
    /// 3D position error (largest PP/PL primary distance), metres.
    pub position_error_m: f64,
    /// 3D angle between tool and target axes, radians.
    pub angle_error_rad: f64,
    /// Whether the task's 3D success condition holds.
    pub success: bool,
}

/// The evaluation tolerances. Defaults are for 640x480 and scale with the image width.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tolerances {
    /// A keypoint is correct within this distance of a visible alternative (default 12 px).
    pub keypoint_radius_px: f64,
    /// Both ends of a correct segment lie within this distance of the true edge's line (default 8 px).
    pub segment_distance_px: f64,
    /// A correct segment's direction is within this angle of the true edge (default 10°).
    pub segment_angle_rad: f64,
    /// The part of a correct segment lying over the true edge, as a fraction of the shorter
    /// of the two (default 0.5).
    pub segment_min_overlap: f64,
}

impl Default for Tolerances {
    fn default() -> Self {
        Self {
            keypoint_radius_px: 12.0,
            segment_distance_px: 8.0,
            segment_angle_rad: 10f64.to_radians(),
            segment_min_overlap: 0.5,
        }
    }
}

impl Tolerances {
    /// The defaults scaled for an image `width_px` wide (640 gives the defaults).
    pub fn for_width(width_px: u32) -> Result<Self> {
        if width_px == 0 {
            return Err(invalid("tolerances.width", "must be positive"));
        }
        let s = f64::from(width_px) / 640.0;
        let d = Self::default();
        Ok(Self {
            keypoint_radius_px: d.keypoint_radius_px * s,
            segment_distance_px: d.segment_distance_px * s,
            ..d
        })
    }

    /// Whether a keypoint at `(u, v)` is correct for a point part: within the radius of one
    /// of its visible alternatives.
    pub fn keypoint_correct(&self, truth: &FrameTruth, part: &str, u_px: f64, v_px: f64) -> bool {
        truth
            .points
            .iter()
            .filter(|p| p.part == part && p.visible)
            .any(|p| (p.u_px - u_px).hypot(p.v_px - v_px) <= self.keypoint_radius_px)
    }

    /// Whether a segment is correct for an edge part: along one of its visible alternatives
    /// within the distance, angle and overlap tolerances.
    pub fn segment_correct(
        &self,
        truth: &FrameTruth,
        part: &str,
        a: [f64; 2],
        b: [f64; 2],
    ) -> bool {
        truth
            .segments
            .iter()
            .filter(|s| s.part == part && s.visible)
            .any(|s| self.segment_matches(s.endpoints_px, a, b))
    }

    /// Whether segment `a-b` lies along segment `truth` (tolerances as documented).
    pub fn segment_matches(&self, truth: [[f64; 2]; 2], a: [f64; 2], b: [f64; 2]) -> bool {
        let (t0, t1) = (truth[0], truth[1]);
        let d = [t1[0] - t0[0], t1[1] - t0[1]];
        let len_t = d[0].hypot(d[1]);
        let e = [b[0] - a[0], b[1] - a[1]];
        let len_s = e[0].hypot(e[1]);
        if len_t < 1e-9 || len_s < 1e-9 {
            return false;
        }
        let (dx, dy) = (d[0] / len_t, d[1] / len_t);
        let sin = ((dx * e[1] - dy * e[0]) / len_s).abs();
        if sin > self.segment_angle_rad.sin() {
            return false;
        }
        let dist = |p: [f64; 2]| ((p[0] - t0[0]) * dy - (p[1] - t0[1]) * dx).abs();
        if dist(a) > self.segment_distance_px || dist(b) > self.segment_distance_px {
            return false;
        }
        let along = |p: [f64; 2]| (p[0] - t0[0]) * dx + (p[1] - t0[1]) * dy;
        let (sa, sb) = (along(a).min(along(b)), along(a).max(along(b)));
        let overlap = (sb.min(len_t) - sa.max(0.0)).max(0.0);
        overlap >= self.segment_min_overlap * len_s.min(len_t)
    }

    /// Whether a PP selection `(a, b)` (pixels, either order) is correct for constraint `index`.
    pub fn point_pair_correct(
        &self,
        truth: &FrameTruth,
        index: usize,
        a: [f64; 2],
        b: [f64; 2],
    ) -> bool {
        match truth.constraints.get(index).map(|c| &c.spec) {
            Some(ConstraintSpec::PointToPoint { tool, target }) => {
                let ok = |p: [f64; 2], part: &str| self.keypoint_correct(truth, part, p[0], p[1]);
                (ok(a, tool) && ok(b, target)) || (ok(b, tool) && ok(a, target))
            }
            _ => false,
        }
    }

    /// Whether an LL selection of two segments (either order) is correct for constraint `index`.
    pub fn line_pair_correct(
        &self,
        truth: &FrameTruth,
        index: usize,
        s1: [[f64; 2]; 2],
        s2: [[f64; 2]; 2],
    ) -> bool {
        match truth.constraints.get(index).map(|c| &c.spec) {
            Some(ConstraintSpec::LineToLine { tool, target }) => {
                let ok =
                    |s: [[f64; 2]; 2], part: &str| self.segment_correct(truth, part, s[0], s[1]);
                (ok(s1, tool) && ok(s2, target)) || (ok(s2, tool) && ok(s1, target))
            }
            _ => false,
        }
    }

    /// Whether a selection of constraint `index` is correct, given as its image points in
    /// the constraint's point order (PP: 2 points, either order; PL: point, line end, line
    /// end; LL: 4 line ends, either line first). False for a wrong point count.
    pub fn constraint_correct(
        &self,
        truth: &FrameTruth,
        index: usize,
        points_px: &[[f64; 2]],
    ) -> bool {
        match (truth.constraints.get(index).map(|c| &c.spec), points_px) {
            (Some(ConstraintSpec::PointToPoint { .. }), &[a, b]) => {
                self.point_pair_correct(truth, index, a, b)
            }
            (Some(ConstraintSpec::PointToLine { tool, target }), &[p, l0, l1]) => {
                self.keypoint_correct(truth, tool, p[0], p[1])
                    && self.segment_correct(truth, target, l0, l1)
            }
            (Some(ConstraintSpec::LineToLine { .. }), &[a0, a1, b0, b1]) => {
                self.line_pair_correct(truth, index, [a0, a1], [b0, b1])
            }
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_rule() {
        let t = Tolerances::default();
        let truth = [[100.0, 100.0], [200.0, 100.0]];
        assert!(t.segment_matches(truth, [110.0, 103.0], [190.0, 104.0]));
        assert!(
            t.segment_matches(truth, [190.0, 104.0], [110.0, 103.0]),
            "order does not matter"
        );
        assert!(
            !t.segment_matches(truth, [110.0, 120.0], [190.0, 120.0]),
            "too far"
        );
        assert!(
            !t.segment_matches(truth, [110.0, 90.0], [190.0, 110.0]),
            "too steep (14 deg)"
        );
        assert!(
            !t.segment_matches(truth, [210.0, 100.0], [300.0, 100.0]),
            "no overlap"
        );
        let big = Tolerances::for_width(1280).unwrap();
        assert_eq!(big.keypoint_radius_px, 24.0);
    }

    #[test]
    fn pose_round_trip() {
        let p = Isometry3::new(
            nalgebra::Vector3::new(0.1, -0.2, 0.3),
            nalgebra::Vector3::new(0.2, 0.5, -0.1),
        );
        let back = PoseTruth::from(&p).to_isometry();
        assert!((back.translation.vector - p.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&p.rotation) < 1e-9);
    }
}
