//! The control curves of Fig. 7.7 as a PNG (plotters): per step, the image errors (top), the
//! applied joint velocities (middle) and the Jacobian's condition number (bottom, log10), one
//! colour per series, a grey zero line, titled panels with labelled axes (the font is the
//! one `geotask_features::plot` ships, so no system font is needed). The value ranges drawn
//! are also returned by [`write_curves`], for the caption printed beside the plot.
//!
//! [`write_panels`] draws any stacked panels of named series the same way (Fig. 6.6).
//!
//! [`draw_constraint`] burns a frame's constraint into its pixels, with the workspace's
//! drawing primitives (`geotask_features::overlay`), for PNG overlays; the MCAP run log keeps
//! the raw frame and carries the constraint as Foxglove annotations instead ([`crate::log`]).

use crate::error::{Error, Result};
use crate::servo::StepRecord;
use geotask_features::overlay::{draw_line, draw_ring};
use geotask_features::plot::{FONT_FAMILY, draw_legend, register_font};
use image::{Rgb, RgbImage};
use plotters::prelude::*;
use std::path::Path;

const PANEL_H: u32 = 260;
const WIDTH: u32 = 900;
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

/// One panel of a stacked plot: its title, axis labels and named series (each a sequence of
/// optional values per x step: a missing or non-finite value breaks the line).
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    /// The panel's title.
    pub title: String,
    /// The x axis' label.
    pub x_label: String,
    /// The y axis' label.
    pub y_label: String,
    /// `(name in the legend, values)` per series (no legend for a single series).
    pub series: Vec<(String, Vec<Option<f64>>)>,
    /// Whether the y range includes 0 and a grey zero line is drawn (else the y range is
    /// the values' own, padded by 5%).
    pub zero: bool,
}

impl Panel {
    /// A panel over steps whose series `i` is named `"{series_name} {i + 1}"`.
    fn numbered(
        title: &str,
        y_label: &str,
        series_name: &str,
        series: Vec<Vec<Option<f64>>>,
    ) -> Self {
        Self {
            title: title.to_owned(),
            x_label: "step".to_owned(),
            y_label: y_label.to_owned(),
            series: series
                .into_iter()
                .enumerate()
                .map(|(i, s)| (format!("{series_name} {}", i + 1), s))
                .collect(),
            zero: true,
        }
    }
}

/// The y range of a panel: the finite values' range widened to include 0 (with `zero`; else
/// padded by 5% of its span), or `[0, 1]` when there is none (or it is flat).
fn range_of(series: &[(String, Vec<Option<f64>>)], zero: bool) -> PanelRange {
    let values = series
        .iter()
        .flat_map(|(_, s)| s)
        .flatten()
        .copied()
        .filter(|v| v.is_finite());
    let (mut min, mut max) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if !min.is_finite() {
        (min, max) = (0.0, 1.0);
    }
    if zero {
        min = min.min(0.0);
        max = max.max(0.0);
    } else {
        let pad = 0.05 * (max - min).max(1e-9);
        (min, max) = (min - pad, max + pad);
    }
    if max - min < 1e-12 {
        max = min + 1.0;
    }
    PanelRange { min, max }
}

/// Draws one panel into `area` over steps `0..steps` with the y range `range`.
fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel,
    steps: usize,
    range: PanelRange,
) -> std::result::Result<(), String> {
    let last = (steps.max(2) - 1) as f64;
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, (FONT_FAMILY, 18))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..last, range.min..range.max)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(&panel.x_label)
        .y_desc(&panel.y_label)
        .label_style((FONT_FAMILY, 13))
        .axis_desc_style((FONT_FAMILY, 14))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| e.to_string())?;
    if panel.zero {
        chart
            .draw_series(LineSeries::new(
                [(0.0, 0.0), (last, 0.0)],
                RGBColor(150, 150, 150),
            ))
            .map_err(|e| e.to_string())?;
    }
    for (s, (name, values)) in panel.series.iter().enumerate() {
        let [r, g, b] = COLOURS[s % COLOURS.len()];
        let style = RGBColor(r, g, b).stroke_width(2);
        // A missing or non-finite value breaks the line: one series per unbroken run.
        let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
        for (k, v) in values.iter().enumerate() {
            match (v.filter(|v| v.is_finite()), runs.last_mut()) {
                (Some(v), Some(run)) => run.push((k as f64, v)),
                _ => runs.push(Vec::new()),
            }
        }
        let mut labelled = false;
        for run in runs.into_iter().filter(|r| !r.is_empty()) {
            let drawn = chart
                .draw_series(LineSeries::new(run, style))
                .map_err(|e| e.to_string())?;
            if !labelled && panel.series.len() > 1 {
                labelled = true;
                drawn
                    .label(name)
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], style));
            }
        }
    }
    if panel.series.len() > 1 {
        draw_legend(&mut chart)?;
    }
    Ok(())
}

/// Draws the panels, stacked, into an RGB image.
fn draw_panels(panels: &[Panel], ranges: &[PanelRange]) -> std::result::Result<RgbImage, String> {
    register_font().map_err(|e| e.to_string())?;
    let steps = panels
        .iter()
        .flat_map(|p| p.series.iter().map(|(_, s)| s.len()))
        .max()
        .unwrap_or(1)
        .max(2);
    let height = PANEL_H * panels.len().max(1) as u32;
    let mut pixels = vec![255u8; (WIDTH * height * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (WIDTH, height)).into_drawing_area();
        let areas = root.split_evenly((panels.len().max(1), 1));
        for ((area, panel), range) in areas.iter().zip(panels).zip(ranges) {
            draw_panel(area, panel, steps, *range)?;
        }
        root.present().map_err(|e| e.to_string())?;
    }
    RgbImage::from_raw(WIDTH, height, pixels).ok_or_else(|| "pixel buffer size".to_string())
}

/// Writes the three panels for one trial's records to `path` (atomically) and returns the
/// panels' value ranges: image error (px at 580x580), joint velocity (rad/s), log10 condition.
pub fn write_curves(records: &[StepRecord], path: &Path) -> Result<[PanelRange; 3]> {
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
    let panels = [
        Panel::numbered("Image error", "px (at 580x580)", "error", errors),
        Panel::numbered("Applied joint velocity", "rad/s", "joint", speeds),
        Panel::numbered(
            "Jacobian condition number",
            "log10 condition",
            "condition",
            cond,
        ),
    ];
    let ranges = panels.each_ref().map(|p| range_of(&p.series, p.zero));
    write_png(&panels, &ranges, path)?;
    Ok(ranges)
}

/// Writes `panels`, stacked, to `path` (atomically) and returns their value ranges: the plot of any per-step series (Fig. 7.7's curves, Fig. 6.6's
/// task embeddings).
pub fn write_panels(panels: &[Panel], path: &Path) -> Result<Vec<PanelRange>> {
    let ranges: Vec<PanelRange> = panels.iter().map(|p| range_of(&p.series, p.zero)).collect();
    write_png(panels, &ranges, path)?;
    Ok(ranges)
}

/// Draws and writes the panels.
fn write_png(panels: &[Panel], ranges: &[PanelRange], path: &Path) -> Result<()> {
    let fail = |e: &dyn std::fmt::Display| Error::Plot {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let img = draw_panels(panels, ranges).map_err(|e| fail(&e))?;
    geotask_atomic::write_via_path(path, |tmp| {
        img.save_with_format(tmp, image::ImageFormat::Png)
            .map_err(std::io::Error::other)
    })
    .map_err(|e| fail(&e))
}

/// Draws the constraint of a frame onto it: each PP as a line between its points with the
/// tool point circled, each line of PL/LL in its own colour (for PNG overlays).
pub fn draw_constraint(
    img: &mut RgbImage,
    points_px: &[[f64; 2]],
    kinds: &[geotask_geometry::ConstraintKind],
) {
    use geotask_geometry::ConstraintKind as K;
    let mut k = 0;
    for (c, kind) in kinds.iter().enumerate() {
        let colour = Rgb(COLOURS[c % COLOURS.len()]);
        let p = |i: usize| points_px.get(k + i).copied();
        match kind {
            K::PointToPoint => {
                if let (Some(a), Some(b)) = (p(0), p(1)) {
                    draw_line(img, a, b, 2.0, colour);
                    draw_ring(img, a, 5.0, 1.5, colour);
                }
            }
            K::PointToLine => {
                if let (Some(a), Some(b), Some(c2)) = (p(0), p(1), p(2)) {
                    draw_line(img, b, c2, 2.0, colour);
                    let middle = [(b[0] + c2[0]) / 2.0, (b[1] + c2[1]) / 2.0];
                    draw_line(img, a, middle, 2.0, Rgb([255, 255, 255]));
                }
            }
            K::LineToLine => {
                if let (Some(a), Some(b), Some(c2), Some(d)) = (p(0), p(1), p(2), p(3)) {
                    draw_line(img, a, b, 2.0, colour);
                    draw_line(img, c2, d, 2.0, Rgb([255, 0, 255]));
                }
            }
        }
        k += kind.point_count();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_include_zero_and_ignore_gaps_and_non_finite_values() {
        let named = |s: Vec<Vec<Option<f64>>>| -> Vec<(String, Vec<Option<f64>>)> {
            s.into_iter().map(|v| (String::new(), v)).collect()
        };
        let r = range_of(
            &named(vec![vec![Some(2.0), None, Some(5.0)], vec![Some(f64::NAN)]]),
            true,
        );
        assert_eq!(r, PanelRange { min: 0.0, max: 5.0 });
        let r = range_of(&named(vec![vec![Some(-3.0), Some(-1.0)]]), true);
        assert_eq!(
            r,
            PanelRange {
                min: -3.0,
                max: 0.0
            }
        );
        assert_eq!(range_of(&[], true), PanelRange { min: 0.0, max: 1.0 });
        let r = range_of(&named(vec![vec![Some(2.0), Some(4.0)]]), false);
        assert!(
            (r.min - 1.9).abs() < 1e-12 && (r.max - 4.1).abs() < 1e-12,
            "{r:?}"
        );
        assert_eq!(
            range_of(&named(vec![vec![Some(0.0)]]), true),
            PanelRange { min: 0.0, max: 1.0 }
        );
    }

    #[test]
    fn panels_are_drawn_with_their_series_and_text() {
        let panels = [
            Panel::numbered(
                "Image error",
                "px",
                "error",
                vec![(0..40).map(|k| Some(40.0 - f64::from(k))).collect()],
            ),
            Panel::numbered(
                "Joint velocity",
                "rad/s",
                "joint",
                vec![
                    (0..40).map(|k| Some(f64::from(k).sin())).collect(),
                    (0..40)
                        .map(|k| (k != 20).then(|| f64::from(k).cos()))
                        .collect(),
                ],
            ),
        ];
        let ranges = panels.each_ref().map(|p| range_of(&p.series, p.zero));
        let img = draw_panels(&panels, &ranges).unwrap();
        assert_eq!(img.dimensions(), (WIDTH, 2 * PANEL_H));
        let has = |c: [u8; 3]| img.pixels().any(|p| p.0 == c);
        assert!(has(COLOURS[0]) && has(COLOURS[1]));
        // Text is black; the rest of the frame is grey or coloured.
        let black = img.pixels().filter(|p| p.0 == [0, 0, 0]).count();
        assert!(black > 200, "{black}");
        if let Ok(dir) = std::env::var("GEOTASK_PLOT_PREVIEW") {
            img.save(Path::new(&dir).join("servo-curves.png")).unwrap();
        }
    }

    #[test]
    fn constraints_are_drawn_in_their_colours() {
        use geotask_geometry::ConstraintKind as K;
        let mut img = RgbImage::new(60, 40);
        let points = [
            [10.0, 10.0],
            [50.0, 10.0],
            [10.0, 30.0],
            [30.0, 30.0],
            [50.0, 30.0],
        ];
        draw_constraint(&mut img, &points, &[K::PointToPoint, K::PointToLine]);
        assert_eq!(img.get_pixel(30, 10).0, COLOURS[0]);
        assert_eq!(img.get_pixel(15, 10).0, COLOURS[0]);
        assert_eq!(img.get_pixel(45, 30).0, COLOURS[1]);
        assert_eq!(img.get_pixel(20, 30).0, [255, 255, 255]);
    }
}
