//! `cargo xtask candidates`: how often a frame's candidates contain a correct instance at all
//! (by the simulator's ground truth) under given feature settings — the ceiling on Acc that
//! any selector faces, measured before training anything — and how the task's own image error
//! (ground truth: pixels for PP/PL, the sine of the angle for LL) moves over each video.

use std::path::PathBuf;

use crate::output::Report;
use anyhow::Context;
use geotask_geometry::{AdmissibleParams, AdmissibleSpace, ConstraintKind, ImageSize};
use geotask_sim::task::ConstraintSpec;
use geotask_sim::truth::Tolerances;
use geotask_taskfn::EncoderKind;
use geotask_trainers::vgsil::demo_objectives;
use geotask_trainers::video::{default_cache_dir, list_videos, load_video};

/// Arguments of `candidates`.
#[derive(clap::Args)]
pub struct Args {
    /// Videos with ground truth: directories (every `.mcap` inside) or files.
    #[arg(long, num_args = 1.., required = true)]
    pub data: Vec<PathBuf>,
    /// Constraint type: pp, pl or ll.
    #[arg(long, default_value = "pp")]
    pub constraint: ConstraintKind,
    /// Which candidates a frame offers.
    #[command(flatten)]
    pub features: crate::train::FeatureArgs,
    /// Error scale beta of the VGS-IL score, for the objective of the ground-truth selection.
    #[arg(long, default_value_t = 1000.0)]
    pub beta: f64,
    /// Features cache directory (default: `.features-cache` inside each data directory).
    #[arg(long)]
    pub cache: Option<PathBuf>,
}

/// Per frame, uniform weights on the instances ground truth calls correct (empty where none).
///
/// With `coincident` (PP only), an instance counts only if its points lie on the *same*
/// alternative `i` of the tool part and of the target part (corner `i` of the block and
/// corner `i` of the marker): the pairs that coincide at the goal. Plain correctness accepts
/// any alternative with any other, whose distance need not fall to zero.
pub(crate) fn truth_weights(
    kind: ConstraintKind,
    frames: &[geotask_taskfn::FrameInput],
    truths: &[Option<geotask_sim::truth::FrameTruth>],
    size: ImageSize,
    tol: &Tolerances,
    admissible: &AdmissibleParams,
    coincident: bool,
) -> Vec<Vec<f64>> {
    frames
        .iter()
        .zip(truths)
        .map(|(frame, truth)| {
            let space =
                AdmissibleSpace::build(kind, frame.points.len(), frame.segments.len(), admissible);
            let hits: Vec<bool> = space
                .pairs()
                .iter()
                .map(|&p| {
                    truth.as_ref().is_some_and(|truth| {
                        if coincident {
                            coincident_pp(frame, truth, size, tol, p)
                        } else {
                            crate::eval::judge(kind, frame, truth, size, tol, p)
                        }
                    })
                })
                .collect();
            let k = hits.iter().filter(|&&h| h).count();
            if k == 0 {
                Vec::new()
            } else {
                hits.iter()
                    .map(|&h| if h { 1.0 / k as f64 } else { 0.0 })
                    .collect()
            }
        })
        .collect()
}

/// Whether PP instance `pair` joins alternative `i` of the tool part to alternative `i` of
/// the target part (either order), both visible and within the keypoint radius.
fn coincident_pp(
    frame: &geotask_taskfn::FrameInput,
    truth: &geotask_sim::truth::FrameTruth,
    size: ImageSize,
    tol: &Tolerances,
    pair: [u16; 2],
) -> bool {
    let Some((tool, target)) = truth.constraints.iter().find_map(|c| match &c.spec {
        ConstraintSpec::PointToPoint { tool, target } => Some((tool, target)),
        _ => None,
    }) else {
        return false;
    };
    let px = |i: u16| frame.points.get(usize::from(i)).map(|&p| size.to_pixels(p));
    let (Some(a), Some(b)) = (px(pair[0]), px(pair[1])) else {
        return false;
    };
    let near = |part: &str, i: usize, (u, v): (f64, f64)| {
        truth.points.iter().any(|p| {
            p.part == part
                && p.index == i
                && p.visible
                && (p.u_px - u).hypot(p.v_px - v) <= tol.keypoint_radius_px
        })
    };
    let alternatives = truth.points.iter().filter(|p| &p.part == tool).count();
    (0..alternatives).any(|i| {
        (near(tool, i, a) && near(target, i, b)) || (near(tool, i, b) && near(target, i, a))
    })
}

/// The constraint type of a task's constraint.
fn spec_kind(spec: &ConstraintSpec) -> ConstraintKind {
    match spec {
        ConstraintSpec::PointToPoint { .. } => ConstraintKind::PointToPoint,
        ConstraintSpec::PointToLine { .. } => ConstraintKind::PointToLine,
        ConstraintSpec::LineToLine { .. } => ConstraintKind::LineToLine,
    }
}

/// Measures and reports.
pub fn run(args: Args) -> anyhow::Result<Report> {
    let settings = crate::train::settings(
        EncoderKind::Deep,
        args.features.max_keypoints,
        args.features.max_segments,
        args.features.selection,
    );
    let admissible =
        AdmissibleParams::new(args.features.max_keypoints, args.features.max_segments)?;
    let mut videos = Vec::new();
    let mut human = String::new();
    let (mut sum, mut n) = (0.0, 0usize);
    for dir in &args.data {
        let cache_dir = args.cache.clone().unwrap_or_else(|| default_cache_dir(dir));
        for path in list_videos(dir)? {
            let v = load_video(&path, &settings, &cache_dir)
                .with_context(|| format!("loading {}", path.display()))?;
            let truths = crate::eval::truths_of(&v);
            anyhow::ensure!(
                !truths.is_empty() && truths.iter().all(Option::is_some),
                "{}: candidates needs the simulator's ground truth in every frame",
                path.display()
            );
            let size = ImageSize::new(v.size.0, v.size.1)?;
            let tol = Tolerances::for_width(v.size.0)?;
            let share = crate::eval::reachable_share(
                args.constraint,
                &v.demo.frames,
                &truths,
                size,
                &tol,
                &admissible,
            );
            sum += share;
            n += 1;
            // What VGS-IL's objective pays the ground-truth selection (uniform weight on the
            // frame's correct instances) against the uniform selection over all of them.
            let weights_of = |coincident: bool| {
                truth_weights(
                    args.constraint,
                    &v.demo.frames,
                    &truths,
                    size,
                    &tol,
                    &admissible,
                    coincident,
                )
            };
            let correct = weights_of(false);
            let coincident =
                (args.constraint == ConstraintKind::PointToPoint).then(|| weights_of(true));
            let (coincident_obj, matched_coincident) = match &coincident {
                Some(w) => demo_objectives(args.constraint, &v.demo, &admissible, args.beta, w)?,
                None => (None, None),
            };
            let uniform: Vec<Vec<f64>> = v
                .demo
                .frames
                .iter()
                .map(|f| {
                    let n = AdmissibleSpace::build(
                        args.constraint,
                        f.points.len(),
                        f.segments.len(),
                        &admissible,
                    )
                    .len();
                    vec![1.0 / n.max(1) as f64; n]
                })
                .collect();
            let (truth_obj, matched_truth) =
                demo_objectives(args.constraint, &v.demo, &admissible, args.beta, &correct)?;
            let (uniform_obj, matched_uniform) =
                demo_objectives(args.constraint, &v.demo, &admissible, args.beta, &uniform)?;
            // The task's own image error over the video (ground truth, primary parts).
            let series: Vec<f64> = truths
                .iter()
                .flatten()
                .filter_map(|t| {
                    t.constraints
                        .iter()
                        .find(|c| spec_kind(&c.spec) == args.constraint)
                        .map(|c| c.image_error)
                })
                .collect();
            let steps: Vec<f64> = series.windows(2).map(|w| w[1] - w[0]).collect();
            let mean_abs_step =
                steps.iter().map(|d| d.abs()).sum::<f64>() / steps.len().max(1) as f64;
            let falling =
                steps.iter().filter(|&&d| d < 0.0).count() as f64 / steps.len().max(1) as f64;
            let (first, last) = (series.first().copied(), series.last().copied());
            human.push_str(&format!(
                "{}: {} frames, a correct candidate in {:.1}%; task error {} -> {}, mean |step| {:.3}, falling in {:.0}% of steps\n",
                path.display(),
                v.demo.frames.len(),
                100.0 * share,
                first.map_or("n/a".to_owned(), |e| format!("{e:.3}")),
                last.map_or("n/a".to_owned(), |e| format!("{e:.3}")),
                mean_abs_step,
                100.0 * falling,
            ));
            videos.push(serde_json::json!({
                "file": path.display().to_string(),
                "frames": v.demo.frames.len(),
                "reachable": share,
                "task_error_first": first,
                "task_error_last": last,
                "task_error_mean_abs_step": mean_abs_step,
                "task_error_falling_share": falling,
                "objective_truth": truth_obj.map(|o| o.0),
                "score_truth": truth_obj.map(|o| o.1),
                "objective_uniform": uniform_obj.map(|o| o.0),
                "score_uniform": uniform_obj.map(|o| o.1),
                "matched_objective_truth": matched_truth.map(|o| o.0),
                "matched_objective_uniform": matched_uniform.map(|o| o.0),
                "objective_coincident": coincident_obj.map(|o| o.0),
                "matched_objective_coincident": matched_coincident.map(|o| o.0),
            }));
            let show = |o: Option<(f64, f64, usize)>| {
                o.map_or("n/a".to_owned(), |(v, r, n)| {
                    format!("{v:.4} (score {r:.4}, {n} transitions)")
                })
            };
            human.push_str(&format!(
                "    objective at beta {}: ground-truth selection {}, uniform {}\n",
                args.beta,
                show(truth_obj),
                show(uniform_obj)
            ));
            human.push_str(&format!(
                "    matched form: ground-truth selection {}, uniform {}\n",
                show(matched_truth),
                show(matched_uniform)
            ));
            if coincident.is_some() {
                human.push_str(&format!(
                    "    coincident pairs only (same alternative on tool and target): thesis form {}, matched {}\n",
                    show(coincident_obj),
                    show(matched_coincident)
                ));
            }
        }
    }
    let mean = (n > 0).then(|| sum / n as f64);
    if let Some(m) = mean {
        human.push_str(&format!("mean {:.1}%\n", 100.0 * m));
    }
    Report::new(
        &serde_json::json!({ "reachable": mean, "videos": videos, "settings": settings }),
        human,
    )
}
