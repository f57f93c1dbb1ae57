//! Training curves (VGS-IL, CoVGS-IL, pixel, behaviour cloning): `curves.csv` (one row per epoch) and, with the `io` feature,
//! `curves.png` (plotters), both written atomically into the run directory.
//!
//! The PNG has two titled panels over the epochs, with labelled axes: top, the mean InMaxEnt
//! objective (blue, its range padded by 10%); bottom, on `[0, 1]`, the mean RSW (red) and
//! top-1 weight (green), with a legend. The text uses the font `geotask_features::plot`
//! ships (no system font needed); the numbers are in `curves.csv`.

use std::path::Path;

#[cfg(feature = "io")]
use plotters::prelude::*;

use crate::error::Result;
#[cfg(feature = "io")]
use crate::error::io_err;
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

/// Writes CoVGS-IL's `curves.csv` (VGS-IL's columns, then the similarity phase's) and
/// `curves.png` for `history` into `out`: on top the mean InMaxEnt objective of the VGS-IL
/// steps; below, on `[0, 1]`, the similarity loss `1 - cos` of the similarity steps (blue),
/// the probe pairs' cosine similarity under the trained weights (green), and RSW (red).
pub fn write_covgs_curves(out: &Path, history: &[crate::covgs::CovgsEpochStats]) -> Result<()> {
    let mut csv = String::from(
        "epoch,objective,loss,score,rsw,top1_weight,gcr,sim_loss,similarity,sim_steps\n",
    );
    for c in history {
        let s = &c.vgsil;
        csv.push_str(&format!(
            "{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{}\n",
            s.epoch,
            s.objective,
            s.loss,
            s.score,
            s.rsw,
            s.top1_weight,
            s.gcr,
            c.sim_loss,
            c.similarity,
            c.sim_steps
        ));
    }
    geotask_taskfn::write_atomic(&out.join(CURVES_CSV), csv.as_bytes())?;
    #[cfg(feature = "io")]
    if !history.is_empty() {
        let png = out.join(CURVES_PNG);
        geotask_atomic::write_via_path(&png, |tmp| {
            draw_with(tmp, |pixels, size| draw_covgs_into(pixels, size, history))
                .map_err(std::io::Error::other)
        })
        .map_err(|e| io_err(&png, e))?;
    }
    Ok(())
}

#[cfg(feature = "io")]
fn draw_covgs_into(
    pixels: &mut [u8],
    size: (u32, u32),
    history: &[crate::covgs::CovgsEpochStats],
) -> std::result::Result<(), String> {
    use crate::covgs::CovgsEpochStats;
    let series = |f: fn(&CovgsEpochStats) -> f64| -> Vec<(f64, f64)> {
        history
            .iter()
            .map(|s| (s.vgsil.epoch as f64, f(s)))
            .collect()
    };
    two_panels(
        pixels,
        size,
        (
            "Mean InMaxEnt objective (VGS-IL steps)",
            "objective",
            series(|s| s.vgsil.objective),
        ),
        ("Similarity phase", "value", (0.0, 1.0)),
        vec![
            (series(|s| s.sim_loss), BLUE, "similarity loss 1 - cos"),
            (series(|s| s.similarity), GREEN, "probe similarity cos"),
            (series(|s| s.vgsil.rsw), RED, "RSW"),
        ],
    )
}

/// Writes the pixel trainer's `curves.csv` and `curves.png` for `history` into `out`: the
/// mean objective on top; below, on `[-1, 1]`, the mean score of the demo's transitions
/// (green), of the reversed ones (red) and the still pair's (grey).
pub fn write_pixel_curves(out: &Path, history: &[crate::pixel::PixelEpochStats]) -> Result<()> {
    let mut csv = String::from("epoch,objective,loss,score_forward,score_reversed,score_still\n");
    for s in history {
        csv.push_str(&format!(
            "{},{:.6},{:.6},{:.6},{:.6},{:.6}\n",
            s.epoch, s.objective, s.loss, s.score_forward, s.score_reversed, s.score_still
        ));
    }
    geotask_taskfn::write_atomic(&out.join(CURVES_CSV), csv.as_bytes())?;
    #[cfg(feature = "io")]
    if !history.is_empty() {
        let png = out.join(CURVES_PNG);
        geotask_atomic::write_via_path(&png, |tmp| {
            draw_with(tmp, |pixels, size| draw_pixel_into(pixels, size, history))
                .map_err(std::io::Error::other)
        })
        .map_err(|e| io_err(&png, e))?;
    }
    Ok(())
}

/// Writes the behaviour-cloning trainer's `curves.csv` and `curves.png` for `history` into
/// `out`: the mean squared error on the normalised labels on top; below, the RMSE in the
/// label's unit on the training pairs (blue) and the held-out demos (green), and the held-out
/// RMSE of the constant predictor (grey, flat), the level of a network that ignores the image.
pub fn write_bc_curves(
    out: &Path,
    history: &[crate::bc::BcEpochStats],
    constant_rmse: Option<f64>,
) -> Result<()> {
    let mut csv = String::from("epoch,loss,train_rmse,validation_rmse,constant_rmse\n");
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.6}"));
    for s in history {
        csv.push_str(&format!(
            "{},{:.6},{:.6},{},{}\n",
            s.epoch,
            s.loss,
            s.train_rmse,
            opt(s.validation_rmse),
            opt(constant_rmse)
        ));
    }
    geotask_taskfn::write_atomic(&out.join(CURVES_CSV), csv.as_bytes())?;
    #[cfg(feature = "io")]
    if !history.is_empty() {
        let png = out.join(CURVES_PNG);
        geotask_atomic::write_via_path(&png, |tmp| {
            draw_with(tmp, |pixels, size| {
                draw_bc_into(pixels, size, history, constant_rmse)
            })
            .map_err(std::io::Error::other)
        })
        .map_err(|e| io_err(&png, e))?;
    }
    Ok(())
}

#[cfg(feature = "io")]
fn draw_bc_into(
    pixels: &mut [u8],
    size: (u32, u32),
    history: &[crate::bc::BcEpochStats],
    constant_rmse: Option<f64>,
) -> std::result::Result<(), String> {
    let at = |v: Vec<Option<f64>>| -> Vec<(f64, f64)> {
        history
            .iter()
            .zip(v)
            .filter_map(|(s, v)| v.map(|v| (s.epoch as f64, v)))
            .collect()
    };
    let train = at(history.iter().map(|s| Some(s.train_rmse)).collect());
    let held = at(history.iter().map(|s| s.validation_rmse).collect());
    let constant = at(history.iter().map(|_| constant_rmse).collect());
    let top = train
        .iter()
        .chain(&held)
        .chain(&constant)
        .map(|&(_, y)| y)
        .fold(0.0, f64::max);
    let mut lines = vec![(train, BLUE, "training pairs")];
    if !held.is_empty() {
        lines.push((held, GREEN, "held-out demos"));
        lines.push((constant, RGBColor(128, 128, 128), "constant predictor"));
    }
    two_panels(
        pixels,
        size,
        (
            "Mean squared error (normalised labels)",
            "loss",
            history.iter().map(|s| (s.epoch as f64, s.loss)).collect(),
        ),
        (
            "RMSE of the regressed joint values",
            "RMSE",
            (0.0, (top * 1.1).max(1e-6)),
        ),
        lines,
    )
}

#[cfg(feature = "io")]
fn draw_pixel_into(
    pixels: &mut [u8],
    size: (u32, u32),
    history: &[crate::pixel::PixelEpochStats],
) -> std::result::Result<(), String> {
    use crate::pixel::PixelEpochStats;
    let series = |f: fn(&PixelEpochStats) -> f64| -> Vec<(f64, f64)> {
        history.iter().map(|s| (s.epoch as f64, f(s))).collect()
    };
    two_panels(
        pixels,
        size,
        (
            "Mean InMaxEnt objective (demo transitions)",
            "objective",
            series(|s| s.objective),
        ),
        ("Mean score r", "r", (-1.0, 1.0)),
        vec![
            (series(|s| s.score_forward), GREEN, "demo transitions"),
            (series(|s| s.score_reversed), RED, "reversed"),
            (series(|s| s.score_still), RGBColor(128, 128, 128), "still"),
        ],
    )
}

/// The curves' picture: on top the objective over the epochs (its range padded by 10%),
/// below the titled `bottom` panel (title, y label, y range) with its `lines`.
#[cfg(feature = "io")]
fn two_panels(
    pixels: &mut [u8],
    size: (u32, u32),
    (top_title, top_label, objective): (&str, &str, Vec<(f64, f64)>),
    (title, label, range): (&str, &str, (f64, f64)),
    lines: Vec<Line<'_>>,
) -> std::result::Result<(), String> {
    let root = BitMapBackend::with_buffer(pixels, size).into_drawing_area();
    geotask_features::plot::register_font().map_err(|e| e.to_string())?;
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (top, bottom) = root.split_vertically(240);
    let (lo, hi) = objective
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(_, y)| {
            (lo.min(y), hi.max(y))
        });
    let pad = ((hi - lo) * 0.1).max(1e-3);
    let last = objective.len().max(2) as f64 - 1.0;
    panel(
        &top,
        (top_title, top_label),
        last,
        (lo - pad, hi + pad),
        vec![(objective, BLUE, top_label)],
    )?;
    panel(&bottom, (title, label), last, range, lines)?;
    root.present().map_err(|e| e.to_string())
}

/// Renders an 800 x 480 picture with `draw` and saves it as PNG at `path`.
#[cfg(feature = "io")]
fn draw_with(
    path: &Path,
    draw: impl FnOnce(&mut [u8], (u32, u32)) -> std::result::Result<(), String>,
) -> std::result::Result<(), String> {
    const W: u32 = 800;
    const H: u32 = 480;
    let mut pixels = vec![0u8; (W * H * 3) as usize];
    draw(&mut pixels, (W, H))?;
    let image = image::RgbImage::from_raw(W, H, pixels).ok_or("pixel buffer size")?;
    image
        .save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| e.to_string())
}

/// Draws `curves.png` (feature `io`).
#[cfg(feature = "io")]
fn write_png(out: &Path, history: &[EpochStats]) -> Result<()> {
    let png = out.join(CURVES_PNG);
    geotask_atomic::write_via_path(&png, |tmp| {
        draw(tmp, history).map_err(std::io::Error::other)
    })
    .map_err(|e| io_err(&png, e))
}

#[cfg(feature = "io")]
fn draw(path: &Path, history: &[EpochStats]) -> std::result::Result<(), String> {
    draw_with(path, |pixels, size| draw_into(pixels, size, history))
}

#[cfg(feature = "io")]
fn draw_into(
    pixels: &mut [u8],
    size: (u32, u32),
    history: &[EpochStats],
) -> std::result::Result<(), String> {
    let series = |f: fn(&EpochStats) -> f64| -> Vec<(f64, f64)> {
        history.iter().map(|s| (s.epoch as f64, f(s))).collect()
    };
    two_panels(
        pixels,
        size,
        (
            "Mean InMaxEnt objective",
            "objective",
            series(|s| s.objective),
        ),
        ("Mean RSW and top-1 weight", "weight", (0.0, 1.0)),
        vec![
            (series(|s| s.rsw), RED, "RSW"),
            (series(|s| s.top1_weight), GREEN, "top-1 weight"),
        ],
    )
}

/// One series of a panel: its points, colour and name.
#[cfg(feature = "io")]
type Line<'a> = (Vec<(f64, f64)>, RGBColor, &'a str);

/// One panel over epochs `0..=last` with the y range `y`: the title and y-axis label
/// `texts`, a labelled frame and one named line per series (a legend when there are several).
#[cfg(feature = "io")]
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    (title, y_label): (&str, &str),
    last: f64,
    y: (f64, f64),
    lines: Vec<Line<'_>>,
) -> std::result::Result<(), String> {
    use geotask_features::plot::FONT_FAMILY;
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT_FAMILY, 18))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..last, y.0..y.1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("epoch")
        .y_desc(y_label)
        .label_style((FONT_FAMILY, 13))
        .axis_desc_style((FONT_FAMILY, 14))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| e.to_string())?;
    let legend = lines.len() > 1;
    for (points, colour, name) in lines {
        let style = colour.stroke_width(2);
        chart
            .draw_series(LineSeries::new(points, style))
            .map_err(|e| e.to_string())?
            .label(name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], style));
    }
    if legend {
        geotask_features::plot::draw_legend(&mut chart)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn history() -> Vec<EpochStats> {
        (0..12)
            .map(|e| EpochStats {
                epoch: e,
                objective: -3.0 + 0.2 * e as f64,
                loss: 1.0,
                score: 0.5,
                rsw: 0.05 * e as f64,
                top1_weight: 0.9 - 0.03 * e as f64,
                gcr: 0.0,
            })
            .collect()
    }

    #[test]
    fn writes_the_csv_and_the_png() {
        let dir = std::env::temp_dir().join(format!("geotask-curves-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        write_curves(&dir, &history()).unwrap();
        let csv = std::fs::read_to_string(dir.join("curves.csv")).unwrap();
        assert_eq!(csv.lines().count(), 13);
        assert!(csv.starts_with("epoch,objective,loss,score,rsw,top1_weight,gcr\n0,-3.000000,"));
        #[cfg(feature = "io")]
        {
            let png = image::open(dir.join("curves.png")).unwrap().to_rgb8();
            assert_eq!(png.dimensions(), (800, 480));
            // The series' colours and black text are there.
            for c in [[0, 0, 255], [255, 0, 0], [0, 255, 0], [0, 0, 0]] {
                assert!(png.pixels().any(|p| p.0 == c), "{c:?}");
            }
            if let Ok(keep) = std::env::var("GEOTASK_PLOT_PREVIEW") {
                std::fs::copy(dir.join("curves.png"), Path::new(&keep).join("curves.png")).unwrap();
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
