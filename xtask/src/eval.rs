//! `cargo xtask eval`: Acc and ConAcc of a trained task function on demo videos (Table 5.1).
//!
//! `reachable` is the share of frames in which at least one admissible instance is correct:
//! the Acc a perfect selector would reach on these features (a diagnostic beside Table 5.1).
//!
//! Acc needs the simulator's ground truth (`/sim/ground_truth`); the rule that decides a
//! correct keypoint or segment is the sim crate's ([`geotask_sim::truth::Tolerances`]).

use std::path::PathBuf;

use crate::output::Report;
use anyhow::Context;
use geotask_geometry::{ConstraintKind, ImageSize, Point};
use geotask_sim::task::ConstraintSpec;
use geotask_sim::truth::{FrameTruth, Tolerances};
use geotask_taskfn::{DeviceChoice, RankedInstance, TaskFunction};
use geotask_trainers::cache::FeatureSettings;
use geotask_trainers::evaluate_video;
use geotask_trainers::video::{default_cache_dir, list_videos, load_video};

/// Arguments of `eval`.
#[derive(clap::Args)]
pub struct Args {
    /// Run directory written by `train`.
    #[arg(long)]
    pub model: PathBuf,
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
}

/// Draws the kept top instances of every `every`-th frame of `path` into `dir`.
fn write_overlays(
    path: &std::path::Path,
    eval: &geotask_trainers::VideoEval,
    frames: &[geotask_taskfn::FrameInput],
    kind: ConstraintKind,
    dir: &std::path::Path,
    every: usize,
) -> anyhow::Result<usize> {
    use geotask_dataset::{Video, VideoOptions};
    std::fs::create_dir_all(dir).with_context(|| dir.display().to_string())?;
    let video = Video::open(path, &VideoOptions::default())?;
    let mut written = 0;
    for frame in video.frames()? {
        let frame = frame?;
        let t = frame.index;
        if t % every != 0 {
            continue;
        }
        let (Some(input), Some(top)) = (frames.get(t), eval.top.get(t)) else {
            continue;
        };
        let mut image = frame.image.to_rgb8();
        geotask_trainers::overlay::draw_ranking(&mut image, kind, input, top);
        let out = dir.join(format!("frame-{t:04}.png"));
        geotask_features::save_png_atomic(&image, &out)?;
        written += 1;
    }
    Ok(written)
}

fn px(size: ImageSize, p: Point) -> [f64; 2] {
    let (u, v) = size.to_pixels(p);
    [u, v]
}

/// Each frame's ground truth, parsed (`None` where a frame has none or it does not parse).
pub(crate) fn truths_of(v: &geotask_trainers::video::LoadedVideo) -> Vec<Option<FrameTruth>> {
    v.truth
        .iter()
        .map(|t| {
            t.as_ref()
                .and_then(|j| serde_json::from_value(j.clone()).ok())
        })
        .collect()
}

/// The share of frames in which at least one admissible instance is correct: the Acc a
/// perfect selector would reach on these candidates.
pub(crate) fn reachable_share(
    kind: ConstraintKind,
    frames: &[geotask_taskfn::FrameInput],
    truths: &[Option<FrameTruth>],
    size: ImageSize,
    tol: &Tolerances,
    admissible: &geotask_geometry::AdmissibleParams,
) -> f64 {
    let hits = frames
        .iter()
        .zip(truths)
        .filter(|(frame, truth)| {
            let space = geotask_geometry::AdmissibleSpace::build(
                kind,
                frame.points.len(),
                frame.segments.len(),
                admissible,
            );
            truth.as_ref().is_some_and(|truth| {
                space
                    .pairs()
                    .iter()
                    .any(|&p| judge(kind, frame, truth, size, tol, p))
            })
        })
        .count();
    hits as f64 / frames.len().max(1) as f64
}

/// Whether a top-1 instance is correct by the frame's ground truth.
pub(crate) fn judge(
    kind: ConstraintKind,
    frame: &geotask_taskfn::FrameInput,
    truth: &FrameTruth,
    size: ImageSize,
    tol: &Tolerances,
    pair: [u16; 2],
) -> bool {
    let [a, b] = pair.map(usize::from);
    let Some(index) = truth.constraints.iter().position(|c| {
        matches!(
            (&c.spec, kind),
            (
                ConstraintSpec::PointToPoint { .. },
                ConstraintKind::PointToPoint
            ) | (
                ConstraintSpec::PointToLine { .. },
                ConstraintKind::PointToLine
            ) | (
                ConstraintSpec::LineToLine { .. },
                ConstraintKind::LineToLine
            )
        )
    }) else {
        return false;
    };
    let seg = |k: usize| {
        frame
            .segments
            .get(k)
            .map(|s| [px(size, s[0]), px(size, s[1])])
    };
    let point = |i: usize| frame.points.get(i).map(|&p| px(size, p));
    match (kind, &truth.constraints[index].spec) {
        (ConstraintKind::PointToPoint, _) => match (point(a), point(b)) {
            (Some(pa), Some(pb)) => tol.point_pair_correct(truth, index, pa, pb),
            _ => false,
        },
        (ConstraintKind::LineToLine, _) => match (seg(a), seg(b)) {
            (Some(sa), Some(sb)) => tol.line_pair_correct(truth, index, sa, sb),
            _ => false,
        },
        (ConstraintKind::PointToLine, ConstraintSpec::PointToLine { tool, target }) => {
            match (point(a), seg(b)) {
                (Some(p), Some(s)) => {
                    tol.keypoint_correct(truth, tool, p[0], p[1])
                        && tol.segment_correct(truth, target, s[0], s[1])
                }
                _ => false,
            }
        }
        _ => false,
    }
}

/// Evaluates and reports.
pub fn run(args: Args) -> anyhow::Result<Report> {
    let function = TaskFunction::load(&args.model, args.device)
        .with_context(|| format!("loading the model in {}", args.model.display()))?;
    // The run's settings (run.json, or an older run's features.json + train.json migrated).
    let run = geotask_trainers::run::RunDir::new(&args.model)
        .load_config()
        .with_context(|| format!("reading the run in {}", args.model.display()))?;
    let settings: FeatureSettings = run.features;
    let kind = function.config().constraint;
    let mut videos = Vec::new();
    let mut notes = Vec::new();
    let (mut acc_sum, mut acc_n, mut con_sum, mut con_n) = (0.0, 0usize, 0.0, 0usize);
    let (mut reach_sum, mut reach_n) = (0.0, 0usize);
    let mut reachable_per_video = Vec::new();
    let mut objectives_per_video = Vec::new();
    // The training run's parameters (beta, error scale), for the objective of the selections.
    let trained_params = Some(run.training);
    for dir in &args.data {
        let cache_dir = args.cache.clone().unwrap_or_else(|| default_cache_dir(dir));
        for path in list_videos(dir)? {
            let v = load_video(&path, &settings, &cache_dir)
                .with_context(|| format!("loading {}", path.display()))?;
            let size = ImageSize::new(v.size.0, v.size.1)?;
            let tol = Tolerances::for_width(v.size.0)?;
            let truths = truths_of(&v);
            let has_truth = truths.iter().all(Option::is_some) && !truths.is_empty();
            let frames = &v.demo.frames;
            let judge_fn = |t: usize, inst: &RankedInstance| {
                truths[t]
                    .as_ref()
                    .is_some_and(|truth| judge(kind, &frames[t], truth, size, &tol, inst.pair))
            };
            // The best any selector could do on these candidates.
            let admissible = function.config().admissible()?;
            let reachable =
                has_truth.then(|| reachable_share(kind, frames, &truths, size, &tol, &admissible));
            if let Some(r) = reachable {
                reach_sum += r;
                reach_n += 1;
            }
            let eval = evaluate_video(
                &function,
                &path.display().to_string(),
                frames,
                has_truth.then_some(&judge_fn as &dyn Fn(usize, &RankedInstance) -> bool),
            )?;
            // What the training objective pays the model's top-1 selection, and the
            // ground truth's, on this video (the beta the model was trained with).
            let top1: Vec<Vec<f64>> = frames
                .iter()
                .zip(&eval.top)
                .map(|(f, top)| {
                    let n = geotask_geometry::AdmissibleSpace::build(
                        kind,
                        f.points.len(),
                        f.segments.len(),
                        &admissible,
                    )
                    .len();
                    let mut w = vec![0.0; n];
                    if let Some(slot) = top.first().and_then(|i| w.get_mut(i.instance)) {
                        *slot = 1.0;
                    }
                    w
                })
                .collect();
            let mut objective = serde_json::Value::Null;
            if let Some(params) = &trained_params {
                let beta = params.beta;
                let (t1, m1) = geotask_trainers::vgsil::demo_objectives(
                    kind,
                    &v.demo,
                    &admissible,
                    params,
                    &top1,
                )?;
                let (tt, mt) = if has_truth {
                    // The coincident pairs (same alternative on tool and target) for PP.
                    let w = crate::candidates::truth_weights(
                        kind,
                        frames,
                        &truths,
                        size,
                        &tol,
                        &admissible,
                        kind == ConstraintKind::PointToPoint,
                    );
                    geotask_trainers::vgsil::demo_objectives(
                        kind,
                        &v.demo,
                        &admissible,
                        params,
                        &w,
                    )?
                } else {
                    (None, None)
                };
                let o = |x: Option<(f64, f64, usize)>| x.map(|x| x.0);
                let n = |x: Option<(f64, f64, usize)>| x.map(|x| x.2);
                objective = serde_json::json!({
                    "beta": beta,
                    "top1": {"thesis": o(t1), "matched": o(m1),
                             "thesis_transitions": n(t1), "matched_transitions": n(m1)},
                    "truth": {"thesis": o(tt), "matched": o(mt),
                              "thesis_transitions": n(tt), "matched_transitions": n(mt)},
                });
            }
            objectives_per_video.push(objective);
            if let Some(root) = &args.overlay {
                let stem = path
                    .file_stem()
                    .map_or_else(|| "video".to_owned(), |s| s.to_string_lossy().into_owned());
                let dir = root.join(stem);
                let n = write_overlays(
                    &path,
                    &eval,
                    frames,
                    kind,
                    &dir,
                    usize::try_from(args.overlay_every).unwrap_or(usize::MAX),
                )?;
                eprintln!("overlay: {n} frames in {}", dir.display());
            }
            if !has_truth {
                notes.push(format!(
                    "{}: no ground truth, so Acc is not computed (ConAcc only)",
                    path.display()
                ));
            }
            if let Some(a) = eval.acc {
                acc_sum += a;
                acc_n += 1;
            }
            if let Some(c) = eval.con_acc {
                con_sum += c;
                con_n += 1;
            }
            reachable_per_video.push(reachable);
            videos.push(eval);
        }
    }
    let acc = (acc_n > 0).then(|| acc_sum / acc_n as f64);
    let con_acc = (con_n > 0).then(|| con_sum / con_n as f64);
    let reachable = (reach_n > 0).then(|| reach_sum / reach_n as f64);
    let pct = |v: Option<f64>| v.map_or("n/a".to_owned(), |a| format!("{:.1}%", 100.0 * a));
    let mut human = String::new();
    for ((v, r), o) in videos
        .iter()
        .zip(&reachable_per_video)
        .zip(&objectives_per_video)
    {
        human.push_str(&format!(
            "{}: {} frames, Acc {} (a correct candidate exists in {}), ConAcc {}\n",
            v.file,
            v.frames,
            pct(v.acc),
            pct(*r),
            v.con_acc.map_or("n/a".to_owned(), |c| format!("{c:.3}"))
        ));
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
        "mean Acc {} (reachable {}), mean ConAcc {}\n",
        pct(acc),
        pct(reachable),
        con_acc.map_or("n/a".to_owned(), |c| format!("{c:.3}"))
    ));
    for n in &notes {
        human.push_str(n);
        human.push('\n');
    }
    Report::new(
        &serde_json::json!({
            "acc": acc,
            "con_acc": con_acc,
            "reachable": reachable,
            "videos": videos.iter().zip(&reachable_per_video).zip(&objectives_per_video).map(|((v, r), o)| {
                serde_json::json!({
                    "file": v.file, "acc": v.acc, "con_acc": v.con_acc, "frames": v.frames,
                    "reachable": r, "objective": o,
                })
            }).collect::<Vec<_>>(),
            "notes": notes,
        }),
        human,
    )
}
