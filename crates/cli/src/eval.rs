//! `cargo xtask eval`: Acc and ConAcc of a trained task function on demo videos (Table 5.1).
//!
//! `reachable` is the share of frames in which at least one admissible instance is correct:
//! the Acc a perfect selector would reach on these features (a diagnostic beside Table 5.1).
//!
//! `--hand-tracking` evaluates no model: it runs Table 5.1's hand-tracking baseline
//! (`geotask_eval::hand_track_videos`: N ground-truth pairs chosen on frame 0, keypoints followed
//! by KLT and segments by the moving-edge tracker, `--klt-segments` for their endpoints by KLT)
//! on the videos, for `--constraint`, with frame 0's candidates extracted under the
//! feature options.
//!
//! The evaluation is `geotask_eval::evaluate_run`'s (or `hand_track_videos`'s); this command
//! only parses the options and formats its report.

use std::path::PathBuf;

use crate::output::Report;
use geotask_eval::{EvalOptions, OverlayOptions};
use geotask_taskfn::DeviceChoice;

/// Arguments of `eval`.
#[derive(clap::Args)]
pub struct Args {
    /// Run directory written by `train` (not with `--hand-tracking`).
    #[arg(
        long,
        required_unless_present = "hand_tracking",
        conflicts_with = "hand_tracking"
    )]
    pub model: Option<PathBuf>,
    /// Videos: directories (every `.mcap` inside) or files.
    #[arg(long, num_args = 1.., required = true)]
    pub data: Vec<PathBuf>,
    /// Backend: ndarray or flex.
    #[arg(long, default_value = "ndarray")]
    pub device: DeviceChoice,
    /// Features cache directory (default: `.features-cache` inside each data directory).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// Write frames with the top-5 instances drawn (top-1 thick green) into
    /// `DIR/<video>/frame-NNNN.png` (Fig. 5.12).
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// With `--overlay`: draw every n-th frame.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub overlay_every: u64,
    /// Replace overlay frames that already exist in `--overlay`.
    #[arg(long)]
    pub force: bool,
    /// Run the hand-tracking baseline of Table 5.1 instead of a model: the ground truth's
    /// correct instances on frame 0 (at most `--pairs`), followed through the video by KLT (keypoints)
    /// and the moving-edge tracker (segments).
    #[arg(long, conflicts_with_all = ["overlay"])]
    pub hand_tracking: bool,
    /// With `--hand-tracking`: the constraint type (pp, pl or ll).
    #[arg(long, default_value = "pp", requires = "hand_tracking")]
    pub constraint: geotask_geometry::ConstraintKind,
    /// With `--hand-tracking`: N, the most pairs chosen on frame 0.
    #[arg(long, default_value_t = geotask_eval::DEFAULT_PAIRS, requires = "hand_tracking")]
    pub pairs: usize,
    /// With `--hand-tracking`: follow each segment's two endpoints as KLT points instead of
    /// the segment as an edge with the moving-edge tracker (the baseline before it existed).
    #[arg(long, requires = "hand_tracking")]
    pub klt_segments: bool,
    /// With `--hand-tracking`: which candidates frame 0 offers (a model's come from its run).
    #[command(flatten)]
    pub features: crate::train::FeatureArgs,
}

/// The `--hand-tracking` baseline and its report.
fn hand_tracking(args: &Args) -> anyhow::Result<Report> {
    let settings = crate::train::settings(geotask_taskfn::EncoderKind::Deep, &args.features);
    let options = geotask_eval::HandTrackingOptions {
        pairs: args.pairs,
        edges: (!args.klt_segments).then(geotask_features::MovingEdgeParams::default),
        ..geotask_eval::HandTrackingOptions::new(args.constraint)
    };
    let report =
        geotask_eval::hand_track_videos(&args.data, &settings, args.cache.as_deref(), &options)?;
    let pct = |v: Option<f64>| v.map_or("n/a".to_owned(), |a| format!("{:.1}%", 100.0 * a));
    let mut human = String::new();
    for v in &report.videos {
        human.push_str(&format!(
            "{}: {} frames, {} of {} correct instances on frame 0 tracked; Acc {} (a tracked pair correct), {}\n",
            v.file,
            v.frames,
            v.pairs.len(),
            v.correct_at_start,
            pct(Some(v.acc)),
            if v.success {
                "succeeds (ConAcc 1)"
            } else {
                "fails (no pair correct throughout; ConAcc undefined)"
            },
        ));
        for p in &v.pairs {
            human.push_str(&format!(
                "    pair {:?}: correct in {} frames, tracked in {}\n",
                p.pair, p.correct_frames, p.tracked_frames
            ));
        }
    }
    human.push_str(&format!(
        "hand tracking ({}, N = {}): mean Acc {}, succeeds on {} of the videos, ConAcc {}\n",
        report.constraint,
        report.pairs,
        pct(report.acc),
        pct(report.success),
        report
            .con_acc
            .map_or("n/a".to_owned(), |c| format!("{c:.2}"))
    ));
    Report::new(&serde_json::to_value(&report)?, human)
}

/// Evaluates and reports.
pub fn run(args: Args) -> anyhow::Result<Report> {
    if args.hand_tracking {
        return hand_tracking(&args);
    }
    let Some(model) = args.model.as_deref() else {
        anyhow::bail!("--model is needed (or --hand-tracking)");
    };
    if geotask_trainers::run::RunDir::new(model).algo().ok()
        == Some(geotask_trainers::run::Algo::InMaxEntPixel)
    {
        return pixel(model, &args.data);
    }
    if let Some(dir) = args.overlay.as_ref().filter(|_| !args.force) {
        // A folder that already holds files is an earlier evaluation's overlay.
        let used = std::fs::read_dir(dir).is_ok_and(|mut d| d.next().is_some());
        anyhow::ensure!(
            !used,
            "{} already holds files (an earlier overlay); give --force to replace them",
            dir.display()
        );
    }
    let options = EvalOptions {
        device: args.device,
        cache: args.cache,
        overlay: args.overlay.map(|dir| OverlayOptions {
            dir,
            every: usize::try_from(args.overlay_every).unwrap_or(usize::MAX),
        }),
    };
    let report = geotask_eval::evaluate_run(model, &args.data, &options)?;
    for o in report.videos.iter().filter_map(|v| v.overlay.as_ref()) {
        eprintln!("overlay: {} frames in {}", o.frames, o.dir.display());
    }
    let json = serde_json::to_value(&report)?;
    let pct = |v: Option<f64>| v.map_or("n/a".to_owned(), |a| format!("{:.1}%", 100.0 * a));
    let mut human = String::new();
    for (i, v) in report.videos.iter().enumerate() {
        human.push_str(&format!(
            "{}: {} frames, Acc {} (a correct candidate exists in {}; top-1 a pair that meets at the goal {}), ConAcc {}\n",
            v.file,
            v.frames,
            pct(v.acc),
            pct(v.reachable),
            pct(v.coincident_acc),
            v.con_acc.map_or("n/a".to_owned(), |c| format!("{c:.3}"))
        ));
        // Formatted through the JSON values, as `--json` shows them.
        let o = &json["videos"][i]["objective"];
        if !o.is_null() {
            let f =
                |x: &serde_json::Value| x.as_f64().map_or("n/a".to_owned(), |x| format!("{x:.4}"));
            human.push_str(&format!(
                "    objective (beta {}): top-1 selection {} thesis ({} transitions) / {} matched ({}); ground truth {} ({}) / {} ({})\n",
                o["beta"],
                f(&o["top1"]["thesis"]),
                o["top1"]["thesis_transitions"],
                f(&o["top1"]["matched"]),
                o["top1"]["matched_transitions"],
                f(&o["truth"]["thesis"]),
                o["truth"]["thesis_transitions"],
                f(&o["truth"]["matched"]),
                o["truth"]["matched_transitions"],
            ));
        }
    }
    human.push_str(&format!(
        "mean Acc {} (reachable {}, meets at the goal {}), mean ConAcc {}\n",
        pct(report.acc),
        pct(report.reachable),
        pct(report.coincident_acc),
        report
            .con_acc
            .map_or("n/a".to_owned(), |c| format!("{c:.3}"))
    ));
    for n in &report.notes {
        human.push_str(n);
        human.push('\n');
    }
    Report::new(&json, human)
}

/// `eval` of a pixel run (Chapter 3): each video's mean relevance, its share above 0, and
/// the share of transitions whose relevance has the sign of the tool's progress to its goal.
fn pixel(model: &std::path::Path, data: &[std::path::PathBuf]) -> anyhow::Result<Report> {
    let report = geotask_eval::pixel::evaluate_pixel_run(model, data)?;
    let pct = |v: Option<f64>| v.map_or("n/a".to_owned(), |a| format!("{:.1}%", 100.0 * a));
    let mut human = String::new();
    for v in &report.videos {
        human.push_str(&format!(
            "{}: {} transitions, mean relevance {:.3} ({:.1}% above 0); its sign is the progress's in {} of {} judged\n",
            v.video.display(),
            v.transitions,
            v.mean_score,
            100.0 * v.positive_share,
            pct(v.agreement),
            v.judged
        ));
    }
    human.push_str(&format!(
        "pixel run {}: the relevance has the sign of the tool's progress to its goal in {} of the judged transitions",
        model.display(),
        pct(report.agreement)
    ));
    Report::new(&report, human)
}
