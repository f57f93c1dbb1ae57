//! Test fixtures: a small synthetic frame of features and its ground truth, 640 x 480.
//!
//! Truth: point parts `tool-corner` (alternatives at (100, 100) and (140, 100)) and
//! `target-corner` ((300, 200) and (340, 200)); edge parts `tool-edge` ((100, 300) to
//! (200, 300)) and `target-edge` ((300, 350) to (450, 350)); all visible.
//!
//! Features ([`frame`]): keypoints 0 near tool corner 0, 1 near target corner 0, 2 far from
//! everything, 3 near tool corner 1, 4 near target corner 1; segments 0 along the tool edge,
//! 1 along the target edge, 2 crossing both (vertical).

use geotask_geometry::{ImageSize, Point};
use geotask_sim::task::{Body, ConstraintSpec};
use geotask_sim::truth::{
    ConstraintTruth, FrameTruth, PointTruth, PoseTruth, SegmentTruth, TRUTH_SCHEMA_VERSION,
};
use geotask_taskfn::{FrameInput, NodeRows};

/// The fixture's image, 640 x 480.
pub fn size() -> ImageSize {
    ImageSize::new(640, 480).unwrap()
}

/// The normalised point of pixel `(u, v)`.
pub fn at(u: f64, v: f64) -> Point {
    size().normalise(u, v).unwrap()
}

/// The PP constraint between the corners.
pub fn pp() -> ConstraintSpec {
    ConstraintSpec::PointToPoint {
        tool: "tool-corner".into(),
        target: "target-corner".into(),
    }
}

/// The PL constraint: tool corner onto the target edge.
pub fn pl() -> ConstraintSpec {
    ConstraintSpec::PointToLine {
        tool: "tool-corner".into(),
        target: "target-edge".into(),
    }
}

/// The LL constraint between the edges.
pub fn ll() -> ConstraintSpec {
    ConstraintSpec::LineToLine {
        tool: "tool-edge".into(),
        target: "target-edge".into(),
    }
}

/// The features of one frame (see the module's documentation).
pub fn frame() -> FrameInput {
    let points = vec![
        at(102.0, 101.0),
        at(301.0, 198.0),
        at(500.0, 50.0),
        at(141.0, 99.0),
        at(339.0, 202.0),
    ];
    let segments = vec![
        [at(105.0, 302.0), at(195.0, 301.0)],
        [at(310.0, 349.0), at(440.0, 352.0)],
        [at(250.0, 250.0), at(250.0, 400.0)],
    ];
    let rows = points.len() + 2 * segments.len();
    FrameInput {
        feature_settings: 0,
        points,
        segments,
        rows: NodeRows {
            dim: 1,
            values: vec![0.0; rows],
        },
    }
}

/// The fixture's ground truth with the given constraints.
pub fn truth(constraints: Vec<ConstraintSpec>) -> FrameTruth {
    let pose = PoseTruth {
        translation_m: [0.0; 3],
        rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
    };
    let point = |part: &str, body, index, u_px, v_px| PointTruth {
        part: part.into(),
        body,
        index,
        u_px,
        v_px,
        depth_m: 1.0,
        visible: true,
    };
    let segment = |part: &str, body, endpoints_px| SegmentTruth {
        part: part.into(),
        body,
        index: 0,
        endpoints_px,
        visible_fraction: 1.0,
        visible: true,
    };
    FrameTruth {
        schema_version: TRUTH_SCHEMA_VERSION,
        frame_index: 0,
        time_secs: 0.0,
        task: "fixture".into(),
        world_from_camera: pose,
        world_from_tool: pose,
        world_from_target: pose,
        joint_positions_rad: None,
        points: vec![
            point("tool-corner", Body::Tool, 0, 100.0, 100.0),
            point("tool-corner", Body::Tool, 1, 140.0, 100.0),
            point("target-corner", Body::Target, 0, 300.0, 200.0),
            point("target-corner", Body::Target, 1, 340.0, 200.0),
        ],
        segments: vec![
            segment("tool-edge", Body::Tool, [[100.0, 300.0], [200.0, 300.0]]),
            segment(
                "target-edge",
                Body::Target,
                [[300.0, 350.0], [450.0, 350.0]],
            ),
        ],
        constraints: constraints
            .into_iter()
            .map(|spec| ConstraintTruth {
                spec,
                image_error: 0.0,
            })
            .collect(),
        position_error_m: 0.0,
        angle_error_rad: 0.0,
        success: false,
    }
}
