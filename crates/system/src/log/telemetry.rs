//! The per-step telemetry message (`/servo/telemetry`): flat, named, numeric fields, so that
//! Foxglove's Plot panel takes paths such as `/servo/telemetry.image_error_px[0]`,
//! `.condition_number` or `.applied_rad_per_sec[3]` directly.
//!
//! Absent values (no error when the features are lost, no condition number while exploring)
//! are `null`, which the Plot panel skips. The controller's events keep their own JSON form
//! (`{"event": "speed_clamped", "scale": 0.4}`, ...) for the Raw Messages panel.

use crate::servo::StepView;
use geotask_uvs::Mode;
use serde_json::{Value, json};

/// Topic of the per-step telemetry.
pub const TELEMETRY_TOPIC: &str = "/servo/telemetry";
/// Its schema name.
pub const TELEMETRY_SCHEMA: &str = "geotask.ServoTelemetry";

/// The mode as text (`exploring`, `servoing`, `stopped: diverged`, ...) and as a number for the
/// Plot panel (0 exploring, 1 servoing, 2 stopped).
fn mode(mode: Mode) -> (String, u8) {
    match mode {
        Mode::Exploring => ("exploring".into(), 0),
        Mode::Servoing => ("servoing".into(), 1),
        Mode::Stopped(reason) => {
            let why = serde_json::to_value(reason)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default();
            (format!("stopped: {why}"), 2)
        }
    }
}

/// The telemetry message of one step.
pub fn message(view: &StepView<'_>) -> Value {
    let t = &view.record.telemetry;
    let (mode_name, mode_code) = mode(t.mode);
    let error = &view.record.image_error_px;
    let tracked = view.annotations.tracked.iter().filter(|&&b| b).count();
    json!({
        "trial": view.trial,
        "step": t.step,
        "mode": mode_name,
        "mode_code": mode_code,
        "image_error_px": error,
        "image_error_max_px": error.iter().copied().reduce(f64::max),
        "value": t.value,
        "value_norm": t.value_norm,
        "condition_number": t.condition_number,
        "log10_condition_number": t.condition_number.filter(|c| *c > 0.0).map(f64::log10),
        "commanded_rad_per_sec": t.commanded_rad_per_sec,
        "applied_rad_per_sec": t.applied_rad_per_sec,
        "q_rad": view.record.q_rad,
        "features_lost": view.points_px.is_none(),
        "tracked_points": tracked,
        "lost_points": view.annotations.tracked.len() - tracked,
        "reranked": view.annotations.reranked,
        "events": t.events,
    })
}

fn numbers(description: &str) -> Value {
    json!({"type": "array", "items": {"type": "number"}, "description": description})
}

fn maybe_number(description: &str) -> Value {
    json!({"type": ["number", "null"], "description": description})
}

/// The JSON schema of [`message`].
pub fn schema() -> Value {
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": TELEMETRY_SCHEMA,
        "description": "One control step of a geotask servo run (30 Hz).",
        "type": "object",
        "properties": {
            "trial": {"type": "integer", "description": "trial index"},
            "step": {"type": "integer", "description": "controller step within the trial, from 0"},
            "mode": {"type": "string", "description": "controller mode after the step"},
            "mode_code": {"type": "integer", "description": "0 exploring, 1 servoing, 2 stopped"},
            "image_error_px": numbers("per-constraint image error, px at 580x580 (empty when lost)"),
            "image_error_max_px": maybe_number("largest per-constraint image error, px at 580x580"),
            "value": numbers("the stacked task error the controller saw (normalised)"),
            "value_norm": maybe_number("its norm"),
            "condition_number": maybe_number("condition number of the Jacobian used"),
            "log10_condition_number": maybe_number("its base-10 logarithm"),
            "commanded_rad_per_sec": numbers("joint velocities before the safety layer, rad/s"),
            "applied_rad_per_sec": numbers("joint velocities sent to the arm, rad/s"),
            "q_rad": numbers("joint positions after the step, rad"),
            "features_lost": {"type": "boolean", "description": "no constraint points this frame"},
            "tracked_points": {"type": "integer", "description": "constraint points tracked"},
            "lost_points": {"type": "integer", "description": "constraint points lost (predicted)"},
            "reranked": {"type": "boolean", "description": "the constraint instance was re-selected"},
            "events": {"type": "array", "items": {"type": "object"}, "description": "controller events"}
        },
        "required": ["trial", "step", "mode", "mode_code", "image_error_px", "applied_rad_per_sec", "q_rad"],
        "additionalProperties": false
    })
}
