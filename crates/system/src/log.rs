//! A servo run as an MCAP file that Foxglove opens as is, written through the dataset crate
//! (atomically, on [`RunLog::finish`]).
//!
//! Channels, one message each per control step (30 Hz log times, trials one after another):
//!
//! | topic | schema (encoding) | message encoding | what |
//! |---|---|---|---|
//! | `/geotask/metadata` | `geotask/Metadata` (`jsonschema`) | `json` | the run's [`ServoConfig`], once |
//! | `/camera/image_raw` | `sensor_msgs/msg/Image` (`ros2msg`) | `cdr` | the rendered frame the provider saw, `rgb8`, nothing drawn in it |
//! | `/camera/camera_info` | `sensor_msgs/msg/CameraInfo` (`ros2msg`) | `cdr` | the run's intrinsics ([`ServoConfig::intrinsics`]) |
//! | [`ANNOTATIONS_TOPIC`] | `foxglove.ImageAnnotations` (`jsonschema`) | `json` | candidates, the constraint's points and lines, labels ([`annotations`]) |
//! | [`JOINT_STATE_TOPIC`] | `sensor_msgs/msg/JointState` (`ros2msg`) | `cdr` | `joint_1..joint_7`: position when the frame was rendered (rad), velocity = the command sent (rad/s) |
//! | [`TELEMETRY_TOPIC`] | `geotask.ServoTelemetry` (`jsonschema`) | `json` | flat numeric fields for the Plot panel ([`telemetry`]) |
//!
//! Every message's header stamp (and each annotation's `timestamp`) is its log time, so the
//! Image panel overlays a frame's annotations on it.
//!
//! **Why the annotations are JSON with Foxglove's JSON schema, not ROS 2
//! `foxglove_msgs/msg/ImageAnnotations` in CDR:** Foxglove recognises `foxglove.*` schemas by
//! name in any encoding, the JSON schema is the published document itself (embedded byte for
//! byte from `schemas/foxglove/`, see its README), and the annotations are small (tens of
//! points per frame) so JSON costs nothing that matters; CDR would need a second, nested
//! message codec (sequences of structs of sequences) here for no viewer gain. The frames and
//! joint states stay ROS 2 CDR, so ROS tools read those channels.

pub mod annotations;
pub mod telemetry;
#[cfg(test)]
mod tests;

use crate::error::Result;
use crate::servo::{ServoConfig, StepView};
use geotask_dataset::{CameraInfo, DemoWriter, Header, JointState, WriterOptions};
use geotask_geometry::ConstraintKind;
use serde_json::json;
use std::path::Path;

pub use annotations::{ANNOTATIONS_SCHEMA, ANNOTATIONS_TOPIC, IMAGE_ANNOTATIONS_JSONSCHEMA};
pub use telemetry::{TELEMETRY_SCHEMA, TELEMETRY_TOPIC};

/// Topic of the arm's joint states (the ROS driver's name).
pub const JOINT_STATE_TOPIC: &str = "/joint_states";
/// Joint names of the Gen3 (7 DoF), as in Kinova's `ros2_kortex` description.
pub const JOINT_NAMES: [&str; 7] = [
    "joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6", "joint_7",
];
/// Control rate: log times are `step * 1 s / 30`.
pub const STEPS_PER_SEC: u64 = 30;

/// Writes the steps of a servo run into one MCAP file (atomically, on [`RunLog::finish`]).
pub struct RunLog {
    writer: DemoWriter,
    kinds: Vec<ConstraintKind>,
    camera_info: CameraInfo,
    steps: u64,
}

impl RunLog {
    /// Creates the log of a run of `config` (its settings become the file's metadata).
    pub fn create(path: &Path, config: &ServoConfig) -> Result<Self> {
        let scene = geotask_sim::task::TaskScene::new(config.task, Default::default(), 0)?;
        let kinds = scene
            .constraints
            .iter()
            .map(geotask_sim::task::ConstraintSpec::kind)
            .collect();
        let camera_info = geotask_sim::generate::camera_info(&config.intrinsics()?);
        let mut writer = DemoWriter::create(path, WriterOptions::default())?;
        writer.write_metadata(&json!({ "servo": config }))?;
        Ok(Self {
            writer,
            kinds,
            camera_info,
            steps: 0,
        })
    }

    /// Appends one step: frame, camera info, annotations, joint state, telemetry, all at the
    /// same log time.
    pub fn write(&mut self, view: &StepView<'_>) -> Result<()> {
        let time_nanos = self.steps * 1_000_000_000 / STEPS_PER_SEC;
        self.steps += 1;
        let w = &mut self.writer;
        w.write_image(
            time_nanos,
            &image::DynamicImage::ImageRgb8(view.frame.to_image()),
        )?;
        w.write_camera_info(time_nanos, &self.camera_info)?;
        let stamp = annotations::stamp(time_nanos)?;
        w.write_json_with_schema_text(
            ANNOTATIONS_TOPIC,
            ANNOTATIONS_SCHEMA,
            IMAGE_ANNOTATIONS_JSONSCHEMA,
            time_nanos,
            &annotations::image_annotations(view, &self.kinds, stamp),
        )?;
        w.write_joint_state(JOINT_STATE_TOPIC, time_nanos, &joint_state(view))?;
        w.write_json(
            TELEMETRY_TOPIC,
            TELEMETRY_SCHEMA,
            &telemetry::schema(),
            time_nanos,
            &telemetry::message(view),
        )?;
        Ok(())
    }

    /// Finishes the file (summary, index, atomic rename).
    pub fn finish(self) -> Result<()> {
        self.writer.finish()?;
        Ok(())
    }
}

/// The step's joint state: the positions the frame was rendered at (the ground truth's, else
/// the record's after-step positions), the velocities sent, no effort.
fn joint_state(view: &StepView<'_>) -> JointState {
    let position = view
        .truth
        .and_then(|t| t.joint_positions_rad.clone())
        .unwrap_or_else(|| view.record.q_rad.clone());
    JointState {
        header: Header::default(),
        name: JOINT_NAMES
            .iter()
            .take(position.len())
            .map(|n| (*n).to_string())
            .collect(),
        position,
        velocity: view.record.telemetry.applied_rad_per_sec.clone(),
        effort: Vec::new(),
    }
}
