//! `cargo xtask features`: ORB keypoints, descriptors and line segments of one image.

use crate::output::Report;
use anyhow::Context;
use geotask_features::{
    LineDetector, LsdParams, Orb, OrbParams, draw_overlay, load_gray, save_png_atomic,
};
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// Detect ORB keypoints (with descriptors) and line segments in one image.
#[derive(clap::Args)]
pub struct Args {
    /// The image (PNG or JPEG; colour is converted to grey).
    #[arg(long)]
    image: PathBuf,
    /// ORB keypoint budget.
    #[arg(long, default_value_t = 500)]
    max_keypoints: usize,
    /// Time detect+describe over this many repetitions and report the median.
    #[arg(long)]
    repeat: Option<usize>,
    /// Draw keypoints (with orientation) and segments into this PNG.
    #[arg(long)]
    overlay: Option<PathBuf>,
    /// Replace the overlay if it exists.
    #[arg(long)]
    force: bool,
}

#[derive(Serialize)]
struct KeypointOut {
    x: f32,
    y: f32,
    /// Radians.
    angle: f32,
    octave: u32,
    response: f32,
    size: f32,
}

#[derive(Serialize)]
struct SegmentOut {
    x0: f32,
    y0: f32,
    x1: f32,
    y1: f32,
}

#[derive(Serialize)]
struct Out {
    width: u32,
    height: u32,
    keypoints: Vec<KeypointOut>,
    descriptors: Vec<String>,
    segments: Vec<SegmentOut>,
    #[serde(skip_serializing_if = "Option::is_none")]
    median_ms: Option<f64>,
}

pub fn run(args: Args) -> anyhow::Result<Report> {
    if let Some(path) = args.overlay.as_ref().filter(|_| !args.force) {
        crate::output::refuse_existing(path, "an overlay", "--force")?;
    }
    let img = load_gray(&args.image)?;
    let orb = Orb::new(OrbParams {
        max_features: args.max_keypoints,
        ..OrbParams::default()
    })
    .context("ORB settings")?;
    let (kps, descs) = orb.detect_and_describe(&img)?;
    let segments = LineDetector::new(LsdParams::default())?.detect(&img)?;
    let median_ms = match args.repeat {
        None => None,
        Some(0) => anyhow::bail!("--repeat must be at least 1"),
        Some(k) => {
            let mut t = Vec::with_capacity(k);
            for _ in 0..k {
                let start = Instant::now();
                std::hint::black_box(orb.detect_and_describe(&img)?);
                t.push(start.elapsed().as_secs_f64() * 1e3);
            }
            t.sort_by(f64::total_cmp);
            Some(t[t.len() / 2])
        }
    };
    if let Some(path) = &args.overlay {
        save_png_atomic(&draw_overlay(&img, &kps, &segments), path)?;
    }
    let out = Out {
        width: img.width(),
        height: img.height(),
        keypoints: kps
            .iter()
            .map(|k| KeypointOut {
                x: k.x,
                y: k.y,
                angle: k.angle_rad,
                octave: k.octave,
                response: k.response,
                size: k.size_px,
            })
            .collect(),
        descriptors: descs.iter().map(|d| d.to_hex()).collect(),
        segments: segments
            .iter()
            .map(|s| SegmentOut {
                x0: s.x0,
                y0: s.y0,
                x1: s.x1,
                y1: s.y1,
            })
            .collect(),
        median_ms,
    };
    let mut human = format!(
        "{}: {}x{}, {} keypoints, {} segments",
        args.image.display(),
        out.width,
        out.height,
        out.keypoints.len(),
        out.segments.len()
    );
    if let Some(ms) = median_ms {
        human.push_str(&format!(", detect+describe median {ms:.2} ms"));
    }
    if let Some(p) = &args.overlay {
        human.push_str(&format!("\noverlay written to {}", p.display()));
    }
    Report::new(&out, human)
}
