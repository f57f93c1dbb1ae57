//! Training curves: `curves.csv` (one row per epoch) and, with the `io` feature,
//! `curves.png` (plotters), both written atomically into the run directory.
//!
//! The PNG has two panels over the epochs: top, the mean InMaxEnt objective (blue, its range
//! padded by 10%); bottom, on `[0, 1]`, the mean RSW (red) and top-1 weight (green). It
//! carries no text (plotters draws text through a system font, which a
//! build machine need not have); the numbers are in `curves.csv`.

use std::path::Path;

#[cfg(feature = "io")]
use plotters::prelude::*;

use crate::error::Result;
#[cfg(feature = "io")]
use crate::error::{Error, io_err};
use crate::vgsil::EpochStats;

/// The curves' table in a run directory.
pub const CURVES_CSV: &str = "curves.csv";
/// The curves' plot in a run directory.
pub const CURVES_PNG: &str = "curves.png";

/// Writes `curves.csv` and `curves.png` for `history` into `out`.
pub fn write_curves(out: &Path, history: &[EpochStats]) -> Result<()> {
    let mut csv = String::from("epoch,objective,loss,score,rsw,top1_weight,gcr\n");
    for s in history {
        csv.push_str(&format!(
            "{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}\n",
            s.epoch, s.objective, s.loss, s.score, s.rsw, s.top1_weight, s.gcr
        ));
    }
    geotask_taskfn::write_atomic(&out.join(CURVES_CSV), csv.as_bytes())?;
    #[cfg(feature = "io")]
    if !history.is_empty() {
        write_png(out, history)?;
    }
    Ok(())
}

/// Draws `curves.png` (feature `io`).
#[cfg(feature = "io")]
fn write_png(out: &Path, history: &[EpochStats]) -> Result<()> {
    let png = out.join(CURVES_PNG);
    let tmp = out.join("curves.tmp.png");
    draw(&tmp, history).map_err(|e| Error::Io {
        path: png.display().to_string(),
        message: e,
    })?;
    std::fs::rename(&tmp, &png).map_err(|e| io_err(&png, e))
}

#[cfg(feature = "io")]
fn draw(path: &Path, history: &[EpochStats]) -> std::result::Result<(), String> {
    const W: u32 = 800;
    const H: u32 = 480;
    let mut pixels = vec![0u8; (W * H * 3) as usize];
    draw_into(&mut pixels, (W, H), history)?;
    let image = image::RgbImage::from_raw(W, H, pixels).ok_or("pixel buffer size")?;
    image
        .save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| e.to_string())
}

#[cfg(feature = "io")]
fn draw_into(
    pixels: &mut [u8],
    size: (u32, u32),
    history: &[EpochStats],
) -> std::result::Result<(), String> {
    let root = BitMapBackend::with_buffer(pixels, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (top, bottom) = root.split_vertically(240);
    let series = |f: fn(&EpochStats) -> f64| -> Vec<(f64, f64)> {
        history.iter().map(|s| (s.epoch as f64, f(s))).collect()
    };
    let objective = series(|s| s.objective);
    let (lo, hi) = objective
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(_, y)| {
            (lo.min(y), hi.max(y))
        });
    let pad = ((hi - lo) * 0.1).max(1e-3);
    let last = history.len().max(2) as f64 - 1.0;
    panel(&top, last, (lo - pad, hi + pad), vec![(objective, BLUE)])?;
    panel(
        &bottom,
        last,
        (0.0, 1.0),
        vec![(series(|s| s.rsw), RED), (series(|s| s.top1_weight), GREEN)],
    )?;
    root.present().map_err(|e| e.to_string())
}

/// One panel over epochs `0..=last` with the y range `y`: the chart's frame (no text) and
/// one line per series.
#[cfg(feature = "io")]
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    last: f64,
    y: (f64, f64),
    lines: Vec<(Vec<(f64, f64)>, RGBColor)>,
) -> std::result::Result<(), String> {
    let mut chart = ChartBuilder::on(area)
        .margin(8)
        .build_cartesian_2d(0.0..last, y.0..y.1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_labels(0)
        .y_labels(0)
        .draw()
        .map_err(|e| e.to_string())?;
    for (points, colour) in lines {
        chart
            .draw_series(LineSeries::new(points, &colour))
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}
