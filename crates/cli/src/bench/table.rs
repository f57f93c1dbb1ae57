//! The report of `cargo xtask bench`: one row per hot path (ours, the reference, the ratio,
//! the target), the machine and the load, as one JSON document or a Markdown table.

use super::criterion::Settings;
use super::machine::{Load, Machine, load_text};
use super::reference::{Outcome, Python};
use super::rows::HotPath;
use serde::Serialize;
use std::path::PathBuf;

/// A reference script's times: per image where it prints them, and the row's figure.
#[derive(Debug, Clone, PartialEq)]
pub struct RefTimes {
    /// (image, ms), empty where the script prints only an aggregate.
    pub per_image: Vec<(String, f64)>,
    /// The median over the images, or the script's own aggregate.
    pub ms: f64,
}

impl RefTimes {
    /// A script's single figure.
    pub fn aggregate(ms: f64) -> Self {
        Self {
            per_image: Vec::new(),
            ms,
        }
    }

    /// Per-image figures; the row's is their median.
    pub fn per_image(per_image: Vec<(String, f64)>) -> Self {
        let ms = median(per_image.iter().map(|(_, t)| *t).collect());
        Self { per_image, ms }
    }
}

/// The median (the mean of the middle two of an even count; NaN when empty).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// One image of a row.
#[derive(Debug, Serialize)]
pub struct ImageOut {
    pub image: String,
    pub ours_ms: f64,
    pub reference_ms: Option<f64>,
}

/// The reference of a row.
#[derive(Debug, Serialize)]
pub struct ReferenceOut {
    /// `OpenCV 5.1.0`, `PyTorch 2.15.0`; `None` for a row without a reference tool.
    pub tool: Option<String>,
    pub ms: Option<f64>,
    /// Why it was not measured.
    pub skipped: Option<String>,
}

/// One row of the table.
#[derive(Debug, Serialize)]
pub struct RowOut {
    pub name: HotPath,
    pub what: &'static str,
    /// What ours ran on: the photographs / pairs, or the bench's synthetic image.
    pub input: String,
    /// Criterion's median per call (per frame for the loop); the median over the images
    /// where there are several.
    pub ours_ms: f64,
    pub images: Vec<ImageOut>,
    pub reference: ReferenceOut,
    /// Ours over the reference.
    pub ratio: Option<f64>,
    pub target: String,
    pub met: Option<bool>,
}

/// The whole report.
#[derive(Debug, Serialize)]
pub struct Out {
    pub machine: Machine,
    pub load_before: Load,
    pub load_after: Load,
    pub criterion: Settings,
    pub criterion_home: PathBuf,
    pub python: PathBuf,
    pub torch_python: PathBuf,
    pub rows: Vec<RowOut>,
}

/// A row from our runs (label, ms) and the reference's outcome (`None`: no reference tool).
pub fn row(
    hot: HotPath,
    ours: &[(String, f64)],
    reference: Option<Outcome<RefTimes>>,
    cv: &Python,
    torch: &Python,
) -> RowOut {
    let ours_ms = median(ours.iter().map(|(_, t)| *t).collect());
    let found = reference.as_ref().and_then(|r| r.as_ref().ok());
    let images = if ours.len() > 1 || found.is_some_and(|r| !r.per_image.is_empty()) {
        ours.iter()
            .map(|(label, t)| ImageOut {
                image: label.clone(),
                ours_ms: *t,
                reference_ms: found.and_then(|r| {
                    r.per_image
                        .iter()
                        .find(|(n, _)| n == label)
                        .map(|(_, t)| *t)
                }),
            })
            .collect()
    } else {
        Vec::new()
    };
    let tool = reference.as_ref().map(|_| {
        let (name, py) = if hot.torch_hidden().is_some() {
            ("PyTorch", torch)
        } else {
            ("OpenCV", cv)
        };
        py.module
            .as_ref()
            .map_or_else(|_| name.to_owned(), |v| format!("{name} {v}"))
    });
    let ratio = found.map(|r| ours_ms / r.ms);
    let input = match ours {
        [(label, _)] if label == "texture" => "synthetic texture".to_owned(),
        [(label, _)] if label == "synthetic" => "synthetic 640x480 pair".to_owned(),
        [(label, _)] => label.clone(),
        many => format!("{} images", many.len()),
    };
    RowOut {
        name: hot,
        what: hot.what(),
        input,
        ours_ms,
        images,
        reference: ReferenceOut {
            tool,
            ms: found.map(|r| r.ms),
            skipped: reference.and_then(Result::err),
        },
        ratio,
        target: hot.target().text(),
        met: hot.target().met(ours_ms, ratio),
    }
}

/// Milliseconds: two decimals from 1 ms, three significant figures below.
fn ms(t: f64) -> String {
    if t >= 100.0 {
        format!("{t:.0}")
    } else if t >= 1.0 || t <= 0.0 || !t.is_finite() {
        format!("{t:.2}")
    } else {
        let digits = (2.0 - t.log10().floor()).clamp(0.0, 12.0) as usize;
        format!("{t:.digits$}")
    }
}

/// The Markdown table, the per-image figures, the machine and the load.
pub fn human(out: &Out) -> String {
    let mut s = String::from(
        "| hot path | ours (ms) | reference (ms) | ratio | target | met? |\n|---|---|---|---|---|---|\n",
    );
    for r in &out.rows {
        let reference = match (&r.reference.tool, r.reference.ms, &r.reference.skipped) {
            (None, _, _) => "-".to_owned(),
            (Some(tool), Some(t), _) => format!("{} ({tool})", ms(t)),
            (Some(_), None, why) => {
                format!("reference skipped: {}", why.as_deref().unwrap_or("unknown"))
            }
        };
        let ratio = r
            .ratio
            .map_or_else(|| "-".to_owned(), |x| format!("{x:.2}"));
        let met = match r.met {
            Some(true) => "yes",
            Some(false) => "**no**",
            None => "-",
        };
        let what = if r.input.is_empty() {
            r.what.to_owned()
        } else {
            format!("{} ({})", r.what, r.input)
        };
        s.push_str(&format!(
            "| {what} | {} | {reference} | {ratio} | {} | {met} |\n",
            ms(r.ours_ms),
            r.target
        ));
    }
    s.push('\n');
    for r in out.rows.iter().filter(|r| !r.images.is_empty()) {
        let parts: Vec<String> = r
            .images
            .iter()
            .map(|i| match i.reference_ms {
                Some(t) => format!("{} {} / {}", i.image, ms(i.ours_ms), ms(t)),
                None => format!("{} {}", i.image, ms(i.ours_ms)),
            })
            .collect();
        s.push_str(&format!(
            "{} per image, ours / reference ms: {}\n",
            r.name_text(),
            parts.join(", ")
        ));
    }
    s.push_str(&format!(
        "machine: {}, {} cores (/proc/cpuinfo)\nload before: {} ({} UTC); after: {} ({} UTC)\n",
        out.machine.cpu_model,
        out.machine.cores,
        load_text(&out.load_before),
        out.load_before.at_utc,
        load_text(&out.load_after),
        out.load_after.at_utc,
    ));
    s.push_str(&format!(
        "ours: criterion's median (warm-up {} s, measurement {} s, RAYON_NUM_THREADS=1), the \
         median over the images; reference: the script's median per call (PyTorch: mean of 10 \
         passes), one thread",
        out.criterion.warm_up_s, out.criterion.measurement_s
    ));
    s
}

impl RowOut {
    fn name_text(&self) -> &'static str {
        self.what.split(':').next().unwrap_or(self.what)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn python(module: Outcome<String>) -> Python {
        Python {
            program: PathBuf::from("python3"),
            module,
        }
    }

    #[test]
    fn times_keep_three_figures_below_a_millisecond() {
        assert_eq!(ms(0.00011281), "0.000113");
        assert_eq!(ms(0.7388), "0.739");
        assert_eq!(ms(16.3), "16.30");
        assert_eq!(ms(3440.0), "3440");
    }

    #[test]
    fn medians_of_odd_and_even_counts() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(vec![]).is_nan());
    }

    #[test]
    fn a_row_with_its_reference_has_a_ratio_and_a_verdict() {
        let cv = python(Ok("5.1.0".into()));
        let ours = [("brick".to_owned(), 1.0), ("chelsea".to_owned(), 3.0)];
        let reference = RefTimes::per_image(vec![("brick".into(), 2.0), ("chelsea".into(), 2.0)]);
        let r = row(HotPath::Klt, &ours, Some(Ok(reference)), &cv, &cv);
        assert_eq!(r.ours_ms, 2.0);
        assert_eq!(r.ratio, Some(1.0));
        assert_eq!(r.met, Some(true));
        assert_eq!(r.reference.tool.as_deref(), Some("OpenCV 5.1.0"));
        assert_eq!(r.images[1].reference_ms, Some(2.0));
    }

    #[test]
    fn a_skipped_reference_says_why_in_its_row() {
        let why = "python3 not found".to_owned();
        let missing = python(Err(why.clone()));
        let ours = [("texture".to_owned(), 5.0)];
        let r = row(
            HotPath::Orb,
            &ours,
            Some(Err(why.clone())),
            &missing,
            &missing,
        );
        assert_eq!(r.ratio, None);
        assert_eq!(r.met, None);
        assert_eq!(r.reference.skipped.as_deref(), Some(why.as_str()));
        let infer = row(
            HotPath::TaskfnInfer,
            &[(String::new(), 16.3)],
            None,
            &missing,
            &missing,
        );
        assert_eq!(infer.met, Some(false));
        let out = Out {
            machine: Machine {
                cpu_model: "Test CPU".into(),
                cores: 2,
            },
            load_before: Load {
                at_utc: "2026-12-18 10:00:00".into(),
                averages: Some([1.0, 2.0, 3.0]),
            },
            load_after: Load {
                at_utc: "2026-12-18 10:05:00".into(),
                averages: None,
            },
            criterion: Settings {
                warm_up_s: 1.0,
                measurement_s: 2.0,
            },
            criterion_home: Path::new("/t/criterion").to_path_buf(),
            python: "python3".into(),
            torch_python: "python3".into(),
            rows: vec![r, infer],
        };
        let text = human(&out);
        assert!(
            text.contains("(synthetic texture) | 5.00 | reference skipped: python3 not found | - | ratio <= 1 | - |"),
            "{text}"
        );
        assert!(
            text.contains("| 16.30 | - | - | <= 15 ms | **no** |"),
            "{text}"
        );
        assert!(text.contains("Test CPU, 2 cores"), "{text}");
        assert!(text.contains("load before: 1.00 2.00 3.00"), "{text}");
        assert!(serde_json::to_value(&out).is_ok());
    }
}
