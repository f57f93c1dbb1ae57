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

/// Track ids: `ids[t][i]` for keypoint `i` of frame `t`, chaining the consecutive-frame
/// matches (a keypoint matched from frame `t - 1` inherits its track, others start one).
fn track_ids(demo: &geotask_trainers::data::Demo) -> Vec<Vec<usize>> {
    let mut next = 0usize;
    let mut ids: Vec<Vec<usize>> = Vec::with_capacity(demo.frames.len());
    for (t, f) in demo.frames.iter().enumerate() {
        let mut row = vec![usize::MAX; f.points.len()];
        if t > 0
            && let (Some(prev), Some(m)) = (ids.get(t - 1), demo.matches.get(t - 1))
        {
            for (i, j) in m.keypoints.iter().enumerate() {
                if let (Some(j), Some(&id)) = (j, prev.get(i))
                    && let Some(slot) = row.get_mut(usize::from(*j))
                {
                    *slot = id;
                }
            }
        }
        for slot in &mut row {
            if *slot == usize::MAX {
                *slot = next;
                next += 1;
            }
        }
        ids.push(row);
    }
    ids
}

/// How well consecutive frames' matches cover the task's parts: of the keypoints near a task
/// truth point, how many have one near the same point in the next frame and are matched to
/// it; the share of keypoints matched; how many coincident-correct instances have both ends
/// matched. A report.
fn matching_report(
    demo: &geotask_trainers::data::Demo,
    truths: &[Option<geotask_sim::truth::FrameTruth>],
    size: ImageSize,
    tol: &Tolerances,
) -> String {
    let (mut correct_inst, mut correct_matched, mut kp, mut kp_matched) =
        (0usize, 0usize, 0usize, 0usize);
    for ((f, m), truth) in demo.frames.iter().zip(&demo.matches).zip(truths) {
        kp += f.points.len();
        kp_matched += m.keypoints.iter().filter(|x| x.is_some()).count();
        let Some(truth) = truth.as_ref() else {
            continue;
        };
        for i in 0..f.points.len() {
            for j in i + 1..f.points.len() {
                if coincident_pp(f, truth, size, tol, [i as u16, j as u16]) {
                    correct_inst += 1;
                    let ok = |k: usize| m.keypoints.get(k).copied().flatten().is_some();
                    correct_matched += usize::from(ok(i) && ok(j));
                }
            }
        }
    }
    // Persistence of the task parts' keypoints: a keypoint near truth point (part, index) in
    // frame t; is there one near the same truth point in t+1, and is it the match?
    let (mut near_t, mut near_both, mut near_matched) = (0usize, 0usize, 0usize);
    for t in 0..demo.frames.len().saturating_sub(1) {
        let (Some(ta), Some(tb)) = (truths[t].as_ref(), truths[t + 1].as_ref()) else {
            continue;
        };
        let find = |frame: &geotask_taskfn::FrameInput, tp: &geotask_sim::truth::PointTruth| {
            frame.points.iter().position(|&p| {
                let (u, v) = size.to_pixels(p);
                tp.visible && (tp.u_px - u).hypot(tp.v_px - v) <= tol.keypoint_radius_px
            })
        };
        for pa in &ta.points {
            let Some(i) = find(&demo.frames[t], pa) else {
                continue;
            };
            near_t += 1;
            let Some(pb) = tb
                .points
                .iter()
                .find(|p| p.part == pa.part && p.index == pa.index)
            else {
                continue;
            };
            if find(&demo.frames[t + 1], pb).is_some() {
                near_both += 1;
                if let Some(Some(m)) = demo.matches[t].keypoints.get(i) {
                    let (u, v) = size.to_pixels(demo.frames[t + 1].points[usize::from(*m)]);
                    near_matched +=
                        usize::from((pb.u_px - u).hypot(pb.v_px - v) <= tol.keypoint_radius_px);
                }
            }
        }
    }
    let mut out = format!(
        "    task-part keypoints: {near_t} near a truth point in t, {near_both} also in t+1, {near_matched} matched there\n"
    );
    out += &format!(
        "    keypoints matched to the next frame: {:.1}%; coincident-correct instances with both ends matched: {} of {}\n",
        100.0 * kp_matched as f64 / kp.max(1) as f64,
        correct_matched,
        correct_inst
    );
    out
}

/// A tracked pair's sums: difference objective, log objective, transitions, correct frames.
type PairSums = (f64, f64, usize, usize);

/// Ranks pairs of tracked keypoints by the mean objective a fixed selection of that pair
/// earns over the transitions where both tracks continue, under the difference score
/// `tanh(beta/2 (e_t - e_{t+1}))` and the log-ratio score `tanh(gamma/2 ln(e_t/e_{t+1}))`;
/// a pair counts if it spans at least `min_track` transitions (default a third). Also counts
/// how many keypoints near the task's truth points persist into, and are matched in, the next
/// frame. Returns a report.
fn tracked_pairs(
    demo: &geotask_trainers::data::Demo,
    truths: &[Option<geotask_sim::truth::FrameTruth>],
    size: ImageSize,
    tol: &Tolerances,
    beta: f64,
    gamma: f64,
    min_track: Option<usize>,
) -> anyhow::Result<String> {
    use std::collections::HashMap;
    let ids = track_ids(demo);
    let im = geotask_trainers::inmaxent::InMaxEnt::default();
    let objective =
        |r: f64| -> anyhow::Result<f64> { Ok(im.closed_form(r.clamp(-1.0, 1.0))?.value) };
    // (track a, track b) -> (sum diff objective, sum log objective, transitions, correct frames)
    let mut acc: HashMap<(usize, usize), PairSums> = HashMap::new();
    for t in 0..demo.frames.len().saturating_sub(1) {
        let (f, g) = (&demo.frames[t], &demo.frames[t + 1]);
        let m = &demo.matches[t];
        let n = f.points.len();
        for i in 0..n {
            let Some(i2) = m.keypoints.get(i).copied().flatten() else {
                continue;
            };
            for j in i + 1..n {
                let Some(j2) = m.keypoints.get(j).copied().flatten() else {
                    continue;
                };
                let (pi, pj) = (f.points[i], f.points[j]);
                let (Some(qi), Some(qj)) =
                    (g.points.get(usize::from(i2)), g.points.get(usize::from(j2)))
                else {
                    continue;
                };
                let e0 = (pi.x - pj.x).hypot(pi.y - pj.y);
                let e1 = (qi.x - qj.x).hypot(qi.y - qj.y);
                let d = objective((beta * (e0 - e1) / 2.0).tanh())?;
                let l = objective((gamma * (e0.max(1e-6) / e1.max(1e-6)).ln() / 2.0).tanh())?;
                let (a, b) = (ids[t][i].min(ids[t][j]), ids[t][i].max(ids[t][j]));
                let correct = truths[t]
                    .as_ref()
                    .is_some_and(|truth| coincident_pp(f, truth, size, tol, [i as u16, j as u16]));
                let e = acc.entry((a, b)).or_insert((0.0, 0.0, 0, 0));
                e.0 += d;
                e.1 += l;
                e.2 += 1;
                e.3 += usize::from(correct);
            }
        }
    }
    let min_len = min_track.unwrap_or((demo.frames.len() / 3).max(2));
    let pairs: Vec<PairSums> = acc.into_values().filter(|v| v.2 >= min_len).collect();
    let mut out = matching_report(demo, truths, size, tol);
    out += &format!(
        "    tracked pairs spanning >= {min_len} transitions: {} ({} mostly correct)\n",
        pairs.len(),
        pairs.iter().filter(|v| 2 * v.3 > v.2).count()
    );
    for (name, pick) in [("difference", 0usize), ("log-ratio", 1)] {
        let mut ranked: Vec<(f64, usize, usize)> = pairs
            .iter()
            .map(|v| (if pick == 0 { v.0 } else { v.1 } / v.2 as f64, v.2, v.3))
            .collect();
        ranked.sort_by(|a, b| b.0.total_cmp(&a.0));
        let best_correct = ranked.iter().position(|r| 2 * r.2 > r.1);
        out.push_str(&format!(
            "    {name} score: best correct pair ranks {} of {}; top 5: {}\n",
            best_correct.map_or("none".to_owned(), |p| (p + 1).to_string()),
            ranked.len(),
            ranked
                .iter()
                .take(5)
                .map(|r| format!(
                    "{:.3}{} ({})",
                    r.0,
                    if 2 * r.2 > r.1 { "*" } else { "" },
                    r.1
                ))
                .collect::<Vec<_>>()
                .join(", ")
        ));
        if let Some(p) = best_correct {
            out.push_str(&format!(
                "      best correct: {:.3} over {} transitions\n",
                ranked[p].0, ranked[p].1
            ));
        }
    }
    Ok(out)
}

/// Ranks every frame's instances by their to-goal fall (`trainers::data::goal_falls`, the
/// `train --score to-goal` score, under `--error`): the share of frames (before the last)
/// whose highest-falling instance ground truth calls correct, and the mean percentile (0 =
/// top) of the best correct instance over the frames that have one.
fn goal_ranking(
    demo: &geotask_trainers::data::Demo,
    truths: &[Option<geotask_sim::truth::FrameTruth>],
    args: &Args,
    size: ImageSize,
    tol: &Tolerances,
    admissible: &AdmissibleParams,
) -> anyhow::Result<(Option<f64>, Option<f64>)> {
    let floor = geotask_trainers::VgsIlParams::default().log_floor;
    let (mut top, mut frames, mut pct_sum, mut with_correct) = (0usize, 0usize, 0.0, 0usize);
    for (t, (frame, truth)) in demo.frames.iter().zip(truths).enumerate() {
        let Some(truth) = truth else { continue };
        let space = AdmissibleSpace::build(
            args.constraint,
            frame.points.len(),
            frame.segments.len(),
            admissible,
        );
        let Some(falls) =
            geotask_trainers::data::goal_falls(demo, t, &space, |n| args.error.apply(n, floor))?
        else {
            continue;
        };
        let mut order: Vec<usize> = (0..falls.len()).collect();
        order.sort_by(|&a, &b| falls[b].total_cmp(&falls[a]));
        let correct = |j: usize| {
            crate::eval::judge(args.constraint, frame, truth, size, tol, space.pairs()[j])
        };
        frames += 1;
        top += usize::from(order.first().is_some_and(|&j| correct(j)));
        if let Some(rank) = order.iter().position(|&j| correct(j)) {
            pct_sum += rank as f64 / order.len().max(1) as f64;
            with_correct += 1;
        }
    }
    Ok((
        (frames > 0).then(|| top as f64 / frames as f64),
        (with_correct > 0).then(|| pct_sum / with_correct as f64),
    ))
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
    let scoring = geotask_trainers::VgsIlParams {
        beta: args.beta,
        error: args.error,
        ..Default::default()
    };
    let mut videos = Vec::new();
    let mut human = String::new();
    let (mut sum, mut n) = (0.0, 0usize);
    for dir in &args.data {
        let cache_dir = args.cache.clone().unwrap_or_else(|| default_cache_dir(dir));
        for path in list_videos(dir)? {
            let mut v = load_video(&path, &settings, &cache_dir)
                .with_context(|| format!("loading {}", path.display()))?;
            v.demo.matches = v.demo.correspondences(args.correspondence).into_owned();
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
                Some(w) => demo_objectives(args.constraint, &v.demo, &admissible, &scoring, w)?,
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
                demo_objectives(args.constraint, &v.demo, &admissible, &scoring, &correct)?;
            let (uniform_obj, matched_uniform) =
                demo_objectives(args.constraint, &v.demo, &admissible, &scoring, &uniform)?;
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
            let (goal_top1, goal_rank) =
                goal_ranking(&v.demo, &truths, &args, size, &tol, &admissible)?;
            human.push_str(&format!(
                "    to-goal fall (carried by flow to the last frame): top instance correct in {}, best correct instance at percentile {} (mean over frames with one)\n",
                goal_top1.map_or("n/a".to_owned(), |a| format!("{:.1}%", 100.0 * a)),
                goal_rank.map_or("n/a".to_owned(), |r| format!("{:.1}", 100.0 * r)),
            ));
            if let Some(last) = videos.last_mut() {
                last["to_goal_top1_correct"] = serde_json::json!(goal_top1);
                last["to_goal_best_correct_percentile"] = serde_json::json!(goal_rank);
            }
            if args.tracked && args.constraint == ConstraintKind::PointToPoint {
                human.push_str(&tracked_pairs(
                    &v.demo,
                    &truths,
                    size,
                    &tol,
                    args.beta,
                    args.log_beta,
                    args.min_track,
                )?);
            }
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
