//! `cargo xtask bench`: times the hot paths with their criterion benches (short settings) and
//! the matching reference scripts of `bench/reference/` (OpenCV, PyTorch; optional), and
//! prints one table of the ratios against their targets with the machine and its load before
//! and after (docs/FEATURES.md "Speed"). Orchestration only: the timing is criterion's and
//! the scripts'; the inputs (photographs, KLT pairs) are the scripts' own, written to a
//! temporary folder.

mod criterion;
pub(crate) mod machine;
mod reference;
mod rows;
mod table;

use crate::output::Report;
use anyhow::Context;
use reference::{Outcome, Python};
use rows::{HotPath, Inputs};
use std::path::{Path, PathBuf};

/// Time the hot paths against their reference tools and targets.
#[derive(clap::Args)]
pub struct Args {
    /// Only these rows (repeat, or separate with commas); all by default.
    #[arg(long, value_enum, value_delimiter = ',')]
    only: Vec<HotPath>,
    /// The Python that runs the OpenCV scripts (needs cv2 and numpy, and scikit-image for
    /// the photographs unless --images is given). Absent or lacking them: those rows'
    /// references are skipped and ours run on the benches' synthetic images.
    #[arg(long, default_value = "python3")]
    python: PathBuf,
    /// The Python that runs the PyTorch script (needs torch); --python when not given.
    #[arg(long)]
    torch_python: Option<PathBuf>,
    /// A folder of 640x480 grey PNGs to time on, instead of the five photographs
    /// `orb_opencv.py --write-images` writes.
    #[arg(long)]
    images: Option<PathBuf>,
    /// Keep the prepared inputs (photographs, KLT pairs) in this folder instead of a
    /// temporary one.
    #[arg(long)]
    inputs: Option<PathBuf>,
    /// Calls per image of the KLT and LSD reference scripts (their --calls; the scripts'
    /// defaults are 200 and 30).
    #[arg(long)]
    calls: Option<u32>,
    /// Criterion's warm-up time per benchmark, seconds.
    #[arg(long, default_value_t = 1.0)]
    warm_up_time: f64,
    /// Criterion's measurement time per benchmark, seconds.
    #[arg(long, default_value_t = 2.0)]
    measurement_time: f64,
}

pub fn run(args: Args) -> anyhow::Result<Report> {
    let settings = criterion::Settings {
        warm_up_s: args.warm_up_time,
        measurement_s: args.measurement_time,
    };
    anyhow::ensure!(
        settings.warm_up_s > 0.0 && settings.measurement_s > 0.0,
        "--warm-up-time and --measurement-time must be positive"
    );
    let selected: Vec<HotPath> = HotPath::ALL
        .into_iter()
        .filter(|h| args.only.is_empty() || args.only.contains(h))
        .collect();
    let workspace = workspace_root()?;
    let home = criterion::criterion_home(&workspace);
    let machine = machine::machine();
    let load_before = machine::load();

    let cv = Python::probe(&args.python, "cv2");
    let torch_program = args
        .torch_python
        .clone()
        .unwrap_or_else(|| args.python.clone());
    let torch = Python::probe(&torch_program, "torch");
    let temp = tempfile::tempdir().context("creating a temporary folder")?;
    let dir = match &args.inputs {
        Some(d) => {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
            d.clone()
        }
        None => temp.path().to_path_buf(),
    };
    let needs_photos = selected.iter().any(|h| h.uses_opencv());
    let (photos, orb_ref) = if needs_photos {
        let time_orb = selected.contains(&HotPath::Orb);
        photographs(&cv, &workspace, args.images.as_deref(), &dir, time_orb)
    } else {
        (Err("not needed".to_owned()), Err("not run".to_owned()))
    };
    let calls: Vec<String> = args
        .calls
        .map(|n| vec!["--calls".to_owned(), n.to_string()])
        .unwrap_or_default();
    let (pairs, klt_ref) = match &photos {
        Ok(p) if selected.contains(&HotPath::Klt) => klt_pairs(&cv, &workspace, p, &dir, &calls),
        Ok(_) => (Err("not needed".to_owned()), Err("not run".to_owned())),
        Err(why) => (Err(why.clone()), Err(why.clone())),
    };
    let inputs = Inputs { photos, pairs };

    let mut benches: Vec<&str> = selected.iter().map(|h| h.bench()).collect();
    benches.dedup();
    let exes = criterion::build(&workspace, &benches)?;
    let mut rows = Vec::new();
    for &hot in &selected {
        let exe = &exes[hot.bench()];
        let mut ours = Vec::new();
        for r in hot.runs(&inputs)? {
            let e = criterion::run_one(exe, &r.id, &r.label, &r.env, &r.args, settings, &home)?;
            ours.push((r.label, e.median_ms / hot.iterations_per_sample()));
        }
        let reference = match hot {
            HotPath::Orb => Some(orb_ref.clone()),
            HotPath::Klt => Some(klt_ref.clone()),
            HotPath::Lsd => Some(inputs.photos.clone().and_then(|p| {
                let mut a = vec![p.to_string_lossy().into_owned()];
                a.extend(calls.iter().cloned());
                cv.run(&workspace, "lsd_opencv.py", &a)
                    .and_then(|out| per_image(&out))
            })),
            h if let Some(hidden) = h.torch_hidden() => Some(
                torch
                    .run(
                        &workspace,
                        "torch_taskfn.py",
                        &words(&["60", hidden, "5", "1"]),
                    )
                    .and_then(|out| reference::parse_torch(&out).map_err(|e| format!("{e:#}")))
                    .map(table::RefTimes::aggregate),
            ),
            _ => None,
        };
        rows.push(table::row(hot, &ours, reference, &cv, &torch));
    }
    let out = table::Out {
        machine,
        load_before,
        load_after: machine::load(),
        criterion: settings,
        criterion_home: home,
        python: args.python,
        torch_python: torch_program,
        rows,
    };
    let human = table::human(&out);
    Report::new(&out, human)
}

/// The checkout's root (`cargo locate-project --workspace`), which must hold the scripts.
fn workspace_root() -> anyhow::Result<PathBuf> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let out = std::process::Command::new(cargo)
        .args(["locate-project", "--workspace", "--message-format", "plain"])
        .output()
        .context("running cargo locate-project")?;
    anyhow::ensure!(
        out.status.success(),
        "bench runs inside a geotask checkout (cargo locate-project failed)"
    );
    let manifest = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
    let root = manifest
        .parent()
        .context("cargo locate-project gave no folder")?
        .to_path_buf();
    anyhow::ensure!(
        root.join("bench/reference").is_dir(),
        "{} has no bench/reference: bench runs inside a geotask checkout",
        root.display()
    );
    Ok(root)
}

/// The photographs (given, or written by `orb_opencv.py --write-images`) and the ORB
/// reference's median from the same script.
fn photographs(
    cv: &Python,
    workspace: &Path,
    given: Option<&Path>,
    dir: &Path,
    time_orb: bool,
) -> (Outcome<PathBuf>, Outcome<table::RefTimes>) {
    let orb = |out: Outcome<String>| {
        out.and_then(|o| reference::parse_orb(&o).map_err(|e| format!("{e:#}")))
    };
    if let Some(images) = given {
        let arg = images.to_string_lossy().into_owned();
        let orb_ref = if time_orb {
            orb(cv.run(workspace, "orb_opencv.py", &[arg]))
        } else {
            Err("not run".to_owned())
        };
        return (Ok(images.to_path_buf()), orb_ref);
    }
    if let Err(why) = &cv.module {
        return (Err(why.clone()), Err(why.clone()));
    }
    if let Err(why) = cv.also_imports("skimage.data") {
        let why = format!("no photographs: {why}; give --images DIR");
        return (Err(why.clone()), Err(why));
    }
    let images = dir.join("images");
    let arg = images.to_string_lossy().into_owned();
    let out = cv.run(
        workspace,
        "orb_opencv.py",
        &words(&["--write-images", &arg]),
    );
    let photos = match rows::pngs(&images) {
        Ok(p) if !p.is_empty() => Ok(images),
        _ => Err(format!(
            "no photographs: orb_opencv.py wrote none ({})",
            out.as_ref().err().map_or("no error", String::as_str)
        )),
    };
    (photos, orb(out))
}

/// The KLT pairs written by `klt_opencv.py --write-pairs` and that run's per-image medians.
fn klt_pairs(
    cv: &Python,
    workspace: &Path,
    photos: &Path,
    dir: &Path,
    calls: &[String],
) -> (Outcome<PathBuf>, Outcome<table::RefTimes>) {
    let pairs = dir.join("klt-pairs");
    let mut a = words(&[
        &photos.to_string_lossy(),
        "--write-pairs",
        &pairs.to_string_lossy(),
    ]);
    a.extend(calls.iter().cloned());
    match cv.run(workspace, "klt_opencv.py", &a) {
        Ok(out) => (Ok(pairs), per_image(&out)),
        Err(why) => (Err(why.clone()), Err(why)),
    }
}

fn per_image(stdout: &str) -> Outcome<table::RefTimes> {
    reference::parse_per_image(stdout)
        .map(table::RefTimes::per_image)
        .map_err(|e| format!("{e:#}"))
}

fn words(w: &[&str]) -> Vec<String> {
    w.iter().map(|s| (*s).to_owned()).collect()
}
