//! The control curves of Fig. 7.7 as a PNG: per step, the image errors (top), the applied joint
//! velocities (middle) and the Jacobian's condition number (bottom, log10), one colour per
//! series, a grey zero line and gridlines at each panel's quarters. Drawn with the `image`
//! crate alone (no font dependency): the axes' ranges are reported by [`write_curves`].

use crate::error::{Error, Result};
use crate::servo::StepRecord;
use image::{Rgb, RgbImage};
use std::path::Path;

const PANEL_H: u32 = 200;
const WIDTH: u32 = 900;
const MARGIN: u32 = 10;
const COLOURS: [[u8; 3]; 7] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
];

/// The value range of one panel, for the caption printed beside the plot.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PanelRange {
    /// Smallest value drawn.
    pub min: f64,
    /// Largest value drawn.
    pub max: f64,
}

fn line(img: &mut RgbImage, (x0, y0): (f64, f64), (x1, y1): (f64, f64), colour: [u8; 3]) {
    let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let (x, y) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
        for (dx, dy) in [(0, 0), (1, 0), (0, 1)] {
            let (px, py) = (x.round() as i64 + dx, y.round() as i64 + dy);
            if px >= 0 && py >= 0 && (px as u32) < img.width() && (py as u32) < img.height() {
                img.put_pixel(px as u32, py as u32, Rgb(colour));
            }
        }
    }
}

/// Draws `series` (each a sequence of optional values per step) into panel `index`.
fn panel(img: &mut RgbImage, index: u32, series: &[Vec<Option<f64>>]) -> PanelRange {
    let top = f64::from(index * (PANEL_H + MARGIN) + MARGIN);
    let values = series
        .iter()
        .flatten()
        .flatten()
        .copied()
        .filter(|v| v.is_finite());
    let (mut min, mut max) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if !min.is_finite() {
        (min, max) = (0.0, 1.0);
    }
    min = min.min(0.0);
    max = max.max(0.0);
    if max - min < 1e-12 {
        max = min + 1.0;
    }
    let steps = series.iter().map(Vec::len).max().unwrap_or(1).max(2);
    let left = f64::from(MARGIN);
    let w = f64::from(WIDTH - 2 * MARGIN);
    let h = f64::from(PANEL_H);
    let to_px = |k: usize, v: f64| {
        (
            left + w * k as f64 / (steps - 1) as f64,
            top + h * (1.0 - (v - min) / (max - min)),
        )
    };
    for q in 0..=4 {
        let y = top + h * f64::from(q) / 4.0;
        line(img, (left, y), (left + w, y), [225, 225, 225]);
    }
    line(img, to_px(0, 0.0), to_px(steps - 1, 0.0), [150, 150, 150]);
    for (s, values) in series.iter().enumerate() {
        let colour = COLOURS[s % COLOURS.len()];
        let mut prev: Option<(f64, f64)> = None;
        for (k, v) in values.iter().enumerate() {
            match v.filter(|v| v.is_finite()) {
                Some(v) => {
                    let p = to_px(k, v);
                    if let Some(q) = prev {
                        line(img, q, p, colour);
                    }
                    prev = Some(p);
                }
                None => prev = None,
            }
        }
    }
    PanelRange { min, max }
}

/// Writes the three panels for one trial's records to `path` (atomically) and returns the
/// panels' value ranges: image error (px at 580x580), joint velocity (rad/s), log10 condition.
pub fn write_curves(records: &[StepRecord], path: &Path) -> Result<[PanelRange; 3]> {
    let mut img =
        RgbImage::from_pixel(WIDTH, 3 * (PANEL_H + MARGIN) + MARGIN, Rgb([255, 255, 255]));
    let rows = records
        .iter()
        .map(|r| r.image_error_px.len())
        .max()
        .unwrap_or(0);
    let errors: Vec<Vec<Option<f64>>> = (0..rows)
        .map(|i| {
            records
                .iter()
                .map(|r| r.image_error_px.get(i).copied())
                .collect()
        })
        .collect();
    let joints = records
        .first()
        .map_or(0, |r| r.telemetry.applied_rad_per_sec.len());
    let speeds: Vec<Vec<Option<f64>>> = (0..joints)
        .map(|j| {
            records
                .iter()
                .map(|r| r.telemetry.applied_rad_per_sec.get(j).copied())
                .collect()
        })
        .collect();
    let cond = vec![
        records
            .iter()
            .map(|r| {
                r.telemetry
                    .condition_number
                    .filter(|c| c.is_finite())
                    .map(f64::log10)
            })
            .collect(),
    ];
    let ranges = [
        panel(&mut img, 0, &errors),
        panel(&mut img, 1, &speeds),
        panel(&mut img, 2, &cond),
    ];
    let tmp = path.with_extension("png.tmp");
    let fail = |e: &dyn std::fmt::Display| Error::Plot {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    img.save_with_format(&tmp, image::ImageFormat::Png)
        .map_err(|e| fail(&e))?;
    std::fs::rename(&tmp, path).map_err(|e| fail(&e))?;
    Ok(ranges)
}

/// Draws the constraint of a frame onto it: each PP as a line between its points with the
/// tool point circled, each line of PL/LL in its own colour (for the MCAP log and overlays).
pub fn draw_constraint(
    img: &mut RgbImage,
    points_px: &[[f64; 2]],
    kinds: &[geotask_geometry::ConstraintKind],
) {
    use geotask_geometry::ConstraintKind as K;
    let mut k = 0;
    for (c, kind) in kinds.iter().enumerate() {
        let colour = COLOURS[c % COLOURS.len()];
        let p = |i: usize| points_px.get(k + i).map(|p| (p[0], p[1]));
        match kind {
            K::PointToPoint => {
                if let (Some(a), Some(b)) = (p(0), p(1)) {
                    line(img, a, b, colour);
                    for t in 0..24 {
                        let ang = f64::from(t) * std::f64::consts::TAU / 24.0;
                        let q = (a.0 + 5.0 * ang.cos(), a.1 + 5.0 * ang.sin());
                        line(img, q, q, colour);
                    }
                }
            }
            K::PointToLine => {
                if let (Some(a), Some(b), Some(c2)) = (p(0), p(1), p(2)) {
                    line(img, b, c2, colour);
                    line(
                        img,
                        a,
                        ((b.0 + c2.0) / 2.0, (b.1 + c2.1) / 2.0),
                        [255, 255, 255],
                    );
                }
            }
            K::LineToLine => {
                if let (Some(a), Some(b), Some(c2), Some(d)) = (p(0), p(1), p(2), p(3)) {
                    line(img, a, b, colour);
                    line(img, c2, d, [255, 0, 255]);
                }
            }
        }
        k += kind.point_count();
    }
}
