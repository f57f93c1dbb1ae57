//! Per-frame ground-truth shares of generated videos, one line per MCAP file: frames with
//! ground truth, frames where the task's goal condition holds (`success`), frames where the
//! tool's primary point (of the first point constraint) projects into the image, frames
//! with at least one visible tool point, and the range of the 3D position error:
//! `cargo run --profile test -p geotask-sim --example truth_shares -- FILE.mcap...`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use geotask_dataset::{Video, VideoOptions};
use geotask_sim::task::{Body, ConstraintSpec};
use geotask_sim::truth::FrameTruth;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let paths: Vec<String> = std::env::args().skip(1).collect();
    if paths.is_empty() {
        return Err("usage: truth_shares FILE.mcap...".into());
    }
    println!(
        "video | frames | with truth | goal holds | tool point in image | a tool point visible | position error"
    );
    for path in paths {
        let video = Video::open(&path, &VideoOptions::default())?;
        let meta = video.metadata().ok_or("no metadata")?;
        let width = meta["intrinsics"]["width"].as_f64().ok_or("no width")?;
        let height = meta["intrinsics"]["height"].as_f64().ok_or("no height")?;
        let constraints: Vec<ConstraintSpec> = serde_json::from_value(meta["constraints"].clone())?;
        let anchor = constraints
            .iter()
            .find_map(|c| match c {
                ConstraintSpec::PointToPoint { tool, .. }
                | ConstraintSpec::PointToLine { tool, .. } => Some(tool.clone()),
                ConstraintSpec::LineToLine { .. } => None,
            })
            .ok_or("no point constraint")?;
        let (mut frames, mut truths, mut goal, mut in_image, mut visible) = (0, 0, 0, 0, 0);
        let (mut lo, mut hi) = (f64::MAX, 0.0_f64);
        for frame in video.frames()? {
            let frame = frame?;
            frames += 1;
            let Some(value) = video.ground_truth_at(frame.time_nanos) else {
                continue;
            };
            let truth: FrameTruth = serde_json::from_value(value.clone())?;
            truths += 1;
            goal += usize::from(truth.success);
            lo = lo.min(truth.position_error_m);
            hi = hi.max(truth.position_error_m);
            let inside = truth.points.iter().any(|p| {
                p.part == anchor
                    && p.index == 0
                    && p.depth_m > 0.0
                    && (-0.5..width - 0.5).contains(&p.u_px)
                    && (-0.5..height - 0.5).contains(&p.v_px)
            });
            in_image += usize::from(inside);
            visible += usize::from(
                truth
                    .points
                    .iter()
                    .any(|p| p.body == Body::Tool && p.visible),
            );
        }
        let share = |k: usize| format!("{k}/{frames} ({:.0}%)", 100.0 * k as f64 / frames as f64);
        let name = std::path::Path::new(&path)
            .file_name()
            .map_or(path.clone(), |n| n.to_string_lossy().into_owned());
        println!(
            "{name} | {frames} | {} | {} | {} | {} | {:.1}..{:.1} cm",
            share(truths),
            share(goal),
            share(in_image),
            share(visible),
            lo * 100.0,
            hi * 100.0
        );
    }
    Ok(())
}
