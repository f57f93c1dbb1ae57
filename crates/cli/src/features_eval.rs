//! `cargo xtask features-eval`: ORB repeatability and matching score under known
//! homographies (the protocol of `bench/reference/orb_opencv.py`), plus timing.

use crate::output::Report;
use anyhow::Context;
use geotask_features::{Orb, OrbParams, eval, load_gray};
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// Evaluate ORB on every PNG/JPEG image of a folder under random homographies.
#[derive(clap::Args)]
pub struct Args {
    /// Folder of images (used at their own size, converted to grey).
    #[arg(long)]
    images: PathBuf,
    /// Homographies per image.
    #[arg(long, default_value_t = 4)]
    homographies: usize,
    /// Seed of the homography draws.
    #[arg(long, default_value_t = 11)]
    seed: u64,
    /// Timing repetitions of detect+describe per image (median reported).
    #[arg(long, default_value_t = 30)]
    repeat: usize,
}

#[derive(Serialize)]
struct ImageOut {
    name: String,
    width: u32,
    height: u32,
    repeatability: f64,
    matching_score: f64,
    median_ms: f64,
}

#[derive(Serialize)]
struct Out {
    images: Vec<ImageOut>,
    repeatability: f64,
    matching_score: f64,
    median_ms: f64,
    homographies_per_image: usize,
    seed: u64,
}

pub fn run(args: Args) -> anyhow::Result<Report> {
    anyhow::ensure!(args.repeat >= 1, "--repeat must be at least 1");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&args.images)
        .with_context(|| format!("reading folder {}", args.images.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
        })
        .collect();
    files.sort();
    anyhow::ensure!(
        !files.is_empty(),
        "no PNG/JPEG images in {}",
        args.images.display()
    );
    let mut images = Vec::with_capacity(files.len());
    for f in &files {
        let name = f
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        images.push((name, load_gray(f)?));
    }
    let orb = Orb::new(OrbParams::default())?;
    let report = eval::evaluate(&orb, &images, args.homographies, args.seed)?;
    let mut out_images = Vec::with_capacity(images.len());
    let mut medians = Vec::with_capacity(images.len());
    for ((_, img), r) in images.iter().zip(&report.images) {
        let mut t = Vec::with_capacity(args.repeat);
        for _ in 0..args.repeat {
            let start = Instant::now();
            std::hint::black_box(orb.detect_and_describe(img)?);
            t.push(start.elapsed().as_secs_f64() * 1e3);
        }
        t.sort_by(f64::total_cmp);
        let median = t[t.len() / 2];
        medians.push(median);
        out_images.push(ImageOut {
            name: r.name.clone(),
            width: img.width(),
            height: img.height(),
            repeatability: r.repeatability,
            matching_score: r.matching_score,
            median_ms: median,
        });
    }
    medians.sort_by(f64::total_cmp);
    let out = Out {
        images: out_images,
        repeatability: report.repeatability,
        matching_score: report.matching_score,
        median_ms: medians[medians.len() / 2],
        homographies_per_image: args.homographies,
        seed: args.seed,
    };
    let mut human = String::new();
    for i in &out.images {
        human.push_str(&format!(
            "{:<20} repeatability {:.3}  matching score {:.3}  median {:.2} ms\n",
            i.name, i.repeatability, i.matching_score, i.median_ms
        ));
    }
    human.push_str(&format!(
        "mean: repeatability {:.3}, matching score {:.3}, median detect+describe {:.2} ms ({} homographies per image, seed {})",
        out.repeatability, out.matching_score, out.median_ms, out.homographies_per_image, out.seed
    ));
    Report::new(&out, human)
}
