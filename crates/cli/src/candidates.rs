//! `cargo xtask candidates`: how often a frame's candidates contain a correct instance at all
//! (by the simulator's ground truth) under given feature settings — the ceiling on Acc that
//! any selector faces, measured before training anything — and how the task's own image error
//! (ground truth: pixels for PP/PL, the sine of the angle for LL) moves over each video.

//!
//! The measurements are `geotask_eval::measure_candidates`'s; this command loads the videos
//! with the requested features and correspondences and formats the report.

use std::path::PathBuf;

use crate::output::Report;
use anyhow::Context;
use geotask_eval::{CandidateOptions, TrackOptions, TrackedPairs, measure_candidates};
use geotask_geometry::{AdmissibleParams, ConstraintKind};
use geotask_taskfn::EncoderKind;
use geotask_trainers::video::{load_video, video_sources};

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
    #[arg(long, default_value_t = 100.0)]
    pub beta: f64,
    /// Features cache directory (default: `.features-cache` inside each data directory).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// Which error the objective compares (linear or log), as `train --error`.
    #[arg(long, default_value = "log")]
    pub error: geotask_trainers::vgsil::ErrorScale,
    /// Also rank every pair of *tracked* keypoints (matches chained over the video) by what
    /// the objective pays it as a fixed selection, under the difference and the log-ratio
    /// score, and say where the task's pair ranks (PP only).
    #[arg(long)]
    pub tracked: bool,
    /// Least number of transitions a tracked pair must span in `--tracked` (default: a third
    /// of the video's).
    #[arg(long)]
    pub min_track: Option<usize>,
    /// Scale of the log-ratio score `tanh(gamma/2 ln(e_t / e_{t+1}))` in `--tracked`.
    #[arg(long, default_value_t = 20.0)]
    pub log_beta: f64,
    /// How consecutive frames' features correspond (`flow` or `matching`), as `train`'s: the
    /// matched-form objectives, the matching report and the tracks use it.
    #[arg(long, default_value = "flow")]
    pub correspondence: geotask_trainers::data::Correspondence,
}

/// The `--tracked` report: the matching counts, then each score's ranking.
fn tracked_text(r: &TrackedPairs) -> String {
    let m = &r.matching;
    let mut out = format!(
        "    task-part keypoints: {} near a truth point in t, {} also in t+1, {} matched there\n",
        m.near_t, m.near_both, m.near_matched
    );
    out += &format!(
        "    keypoints matched to the next frame: {:.1}%; coincident-correct instances with both ends matched: {} of {}\n",
        100.0 * m.keypoints_matched as f64 / m.keypoints.max(1) as f64,
        m.coincident_matched,
        m.coincident_instances
    );
    out += &format!(
        "    tracked pairs spanning >= {} transitions: {} ({} mostly correct)\n",
        r.min_transitions,
        r.pairs.len(),
        r.pairs.iter().filter(|v| v.mostly_correct()).count()
    );
    for ranking in &r.rankings {
        let ranked = &ranking.ranked;
        out.push_str(&format!(
            "    {} score: best correct pair ranks {} of {}; top 5: {}\n",
            ranking.score,
            ranking
                .best_correct
                .map_or("none".to_owned(), |p| (p + 1).to_string()),
            ranked.len(),
            ranked
                .iter()
                .take(5)
                .map(|r| format!(
                    "{:.3}{} ({})",
                    r.mean_objective,
                    if r.mostly_correct() { "*" } else { "" },
                    r.transitions
                ))
                .collect::<Vec<_>>()
                .join(", ")
        ));
        if let Some(best) = ranking.best_correct.and_then(|p| ranked.get(p)) {
            out.push_str(&format!(
                "      best correct: {:.3} over {} transitions\n",
                best.mean_objective, best.transitions
            ));
        }
    }
    out
}

/// Measures and reports.
pub fn run(args: Args) -> anyhow::Result<Report> {
    let settings = crate::train::settings(EncoderKind::Deep, &args.features);
    let admissible =
        AdmissibleParams::new(args.features.max_keypoints, args.features.max_segments)?;
    let options = CandidateOptions {
        kind: args.constraint,
        admissible,
        scoring: geotask_trainers::VgsIlParams {
            beta: args.beta,
            error: args.error,
            ..Default::default()
        },
        tracked: args.tracked.then_some(TrackOptions {
            log_beta: args.log_beta,
            min_track: args.min_track,
        }),
    };
    let mut videos = Vec::new();
    let mut human = String::new();
    let (mut sum, mut n) = (0.0, 0usize);
    for (path, cache_dir) in video_sources(&args.data, args.cache.as_deref())? {
        let mut v = load_video(&path, &settings, &cache_dir)
            .with_context(|| format!("loading {}", path.display()))?;
        v.demo.matches = v.demo.correspondences(args.correspondence).into_owned();
        let c = measure_candidates(&v, &options)?;
        sum += c.reachable;
        n += 1;
        let (truth_obj, matched_truth) = c.truth;
        let (uniform_obj, matched_uniform) = c.uniform;
        let (coincident_obj, matched_coincident) = c.coincident.unwrap_or((None, None));
        let e = &c.task_error;
        human.push_str(&format!(
            "{}: {} frames, a correct candidate in {:.1}%; task error {} -> {}, mean |step| {:.3}, falling in {:.0}% of steps\n",
            path.display(),
            c.frames,
            100.0 * c.reachable,
            e.first.map_or("n/a".to_owned(), |e| format!("{e:.3}")),
            e.last.map_or("n/a".to_owned(), |e| format!("{e:.3}")),
            e.mean_abs_step,
            100.0 * e.falling_share,
        ));
        videos.push(serde_json::json!({
            "file": path.display().to_string(),
            "frames": c.frames,
            "reachable": c.reachable,
            "task_error_first": e.first,
            "task_error_last": e.last,
            "task_error_mean_abs_step": e.mean_abs_step,
            "task_error_falling_share": e.falling_share,
            "objective_truth": truth_obj.map(|o| o.0),
            "score_truth": truth_obj.map(|o| o.1),
            "objective_uniform": uniform_obj.map(|o| o.0),
            "score_uniform": uniform_obj.map(|o| o.1),
            "matched_objective_truth": matched_truth.map(|o| o.0),
            "matched_objective_uniform": matched_uniform.map(|o| o.0),
            "objective_coincident": coincident_obj.map(|o| o.0),
            "matched_objective_coincident": matched_coincident.map(|o| o.0),
            "to_goal_top1_correct": c.goal.top1_correct,
            "to_goal_best_correct_percentile": c.goal.best_correct_percentile,
            "to_goal_top5_correct": c.goal.top5_correct,
            "horizons_top1_correct": c.horizons.top1_correct,
            "horizons_top5_correct": c.horizons.top5_correct,
            "horizons_best_correct_percentile": c.horizons.best_correct_percentile,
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
        let pct = |a: Option<f64>| a.map_or("n/a".to_owned(), |a| format!("{:.1}%", 100.0 * a));
        for (what, g) in [
            ("to-goal fall (carried by flow to the last frame)", &c.goal),
            (
                "fall over the horizons (1/8, 1/4, 1/2 and all of the way to the last frame)",
                &c.horizons,
            ),
        ] {
            human.push_str(&format!(
                "    {what}: top instance correct in {}, a correct one in the top 5 in {}, best correct instance at percentile {} (mean over frames with one)\n",
                pct(g.top1_correct),
                pct(g.top5_correct),
                g.best_correct_percentile.map_or("n/a".to_owned(), |r| format!("{:.1}", 100.0 * r)),
            ));
            let tenths = |v: &[Option<f64>]| {
                v.iter()
                    .map(|a| a.map_or("-".to_owned(), |a| format!("{:.0}", 100.0 * a)))
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            human.push_str(&format!(
                "      by tenth of the video, top 1 % [{}], top 5 % [{}]\n",
                tenths(&g.top1_by_tenth),
                tenths(&g.top5_by_tenth),
            ));
        }
        if let Some(t) = &c.tracked {
            human.push_str(&tracked_text(t));
        }
        if c.coincident.is_some() {
            human.push_str(&format!(
                "    coincident pairs only (same alternative on tool and target): thesis form {}, matched {}\n",
                show(coincident_obj),
                show(matched_coincident)
            ));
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
