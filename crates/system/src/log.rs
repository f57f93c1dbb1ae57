//! A servo run as MCAP for Foxglove: the camera frames with the constraint drawn
//! (`/camera/image_raw`, `sensor_msgs/msg/Image`), and per step the errors, commands and
//! controller events as JSON (`/servo/telemetry`), written through the dataset crate.

use crate::error::Result;
use crate::plot::draw_constraint;
use crate::servo::StepView;
use geotask_dataset::{DemoWriter, WriterOptions};
use geotask_geometry::ConstraintKind;
use serde_json::json;
use std::path::Path;

/// Topic of the per-step telemetry.
pub const TELEMETRY_TOPIC: &str = "/servo/telemetry";

/// Writes the steps of a servo run into one MCAP file (atomically, on [`RunLog::finish`]).
pub struct RunLog {
    writer: DemoWriter,
    kinds: Vec<ConstraintKind>,
    schema: serde_json::Value,
    steps: u64,
}

impl RunLog {
    /// Creates the log; `kinds` are the task's constraint types in order (for drawing).
    pub fn create(
        path: &Path,
        kinds: Vec<ConstraintKind>,
        metadata: &serde_json::Value,
    ) -> Result<Self> {
        let mut writer = DemoWriter::create(path, WriterOptions::default())?;
        writer.write_metadata(metadata)?;
        let schema = json!({
            "type": "object",
            "properties": {
                "trial": {"type": "integer"},
                "step": {"type": "integer"},
                "image_error_px": {"type": "array", "items": {"type": "number"}},
                "telemetry": {"type": "object"},
                "q_rad": {"type": "array", "items": {"type": "number"}}
            }
        });
        Ok(Self {
            writer,
            kinds,
            schema,
            steps: 0,
        })
    }

    /// Appends one step (30 Hz timestamps, one run after another).
    pub fn write(&mut self, view: &StepView<'_>) -> Result<()> {
        let time_nanos = self.steps * 1_000_000_000 / 30;
        self.steps += 1;
        let mut img = view.frame.to_image();
        if let Some(points) = view.points_px {
            draw_constraint(&mut img, points, &self.kinds);
        }
        self.writer
            .write_image(time_nanos, &image::DynamicImage::ImageRgb8(img))?;
        let value = json!({
            "trial": view.trial,
            "step": view.record.telemetry.step,
            "image_error_px": view.record.image_error_px,
            "telemetry": view.record.telemetry,
            "q_rad": view.record.q_rad,
        });
        self.writer.write_json(
            TELEMETRY_TOPIC,
            "geotask.ServoTelemetry",
            &self.schema,
            time_nanos,
            &value,
        )?;
        Ok(())
    }

    /// Finishes the file (summary, index, atomic rename).
    pub fn finish(self) -> Result<()> {
        self.writer.finish()?;
        Ok(())
    }
}
