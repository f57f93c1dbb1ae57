//! What a video's candidates offer before any training, by ground truth (`cargo xtask
//! candidates`): the reachable share (the ceiling on Acc any selector faces), what the
//! VGS-IL objective pays the ground-truth selection against the uniform one, the to-goal
//! ranking, the task's own image error over the video and, for PP, the tracked pairs.
//!
//! Preconditions: the video's matches are the correspondences the objective should use
//! (set by the caller), and every frame carries ground truth. Nothing here trains.

use geotask_geometry::{AdmissibleParams, AdmissibleSpace, ConstraintKind, ImageSize};
use geotask_sim::truth::Tolerances;
use geotask_trainers::VgsIlParams;
use geotask_trainers::vgsil::{Objectives, demo_objectives};
use geotask_trainers::video::LoadedVideo;

use crate::error::{Error, Result};
use crate::goal::{GoalRanking, goal_rankings};
use crate::judge::truths_of;
use crate::selection::{reachable_share, truth_weights};
use crate::tracks::{TrackedPairs, tracked_pairs};

/// The `--tracked` diagnostic's settings ([`tracked_pairs`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackOptions {
    /// Scale gamma of the log-ratio score.
    pub log_beta: f64,
    /// Least number of transitions a pair must span (`None`: a third of the video's).
    pub min_track: Option<usize>,
}

/// What [`measure_candidates`] measures.
#[derive(Debug, Clone, PartialEq)]
pub struct CandidateOptions {
    /// The constraint type.
    pub kind: ConstraintKind,
    /// The caps on a frame's candidates.
    pub admissible: AdmissibleParams,
    /// The objective's beta and error scale (the other fields are unused).
    pub scoring: VgsIlParams,
    /// Also rank the tracked pairs (PP only).
    pub tracked: Option<TrackOptions>,
}

/// The task's own image error (ground truth, primary parts) over a video: pixels for PP and
/// PL, the sine of the angle for LL.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TaskErrorSeries {
    /// In the first frame.
    pub first: Option<f64>,
    /// In the last frame.
    pub last: Option<f64>,
    /// Mean absolute change per frame.
    pub mean_abs_step: f64,
    /// Share of the steps in which it falls.
    pub falling_share: f64,
}

/// One video's candidates.
#[derive(Debug, Clone, PartialEq)]
pub struct CandidatesVideo {
    /// Frames.
    pub frames: usize,
    /// The share of frames with a correct admissible instance.
    pub reachable: f64,
    /// The task's image error over the video.
    pub task_error: TaskErrorSeries,
    /// The objective of the ground-truth selection (uniform on the correct instances).
    pub truth: Objectives,
    /// The objective of the uniform selection over all instances.
    pub uniform: Objectives,
    /// PP: the objective of the coincident pairs only (same alternative on tool and target).
    pub coincident: Option<Objectives>,
    /// The to-goal ranking (under the scoring's error scale).
    pub goal: GoalRanking,
    /// The same ranking by the fall over the horizons (the `horizons` score form).
    pub horizons: GoalRanking,
    /// The tracked pairs, when asked for and PP.
    pub tracked: Option<TrackedPairs>,
}

/// Measures one loaded video's candidates (see the module's documentation).
///
/// # Errors
/// [`Error::MissingTruth`] unless every frame carries ground truth; the trainers crate's if
/// an objective cannot be computed.
pub fn measure_candidates(v: &LoadedVideo, options: &CandidateOptions) -> Result<CandidatesVideo> {
    let (kind, admissible, scoring) = (options.kind, &options.admissible, &options.scoring);
    let truths = truths_of(v);
    if truths.is_empty() || !truths.iter().all(Option::is_some) {
        return Err(Error::MissingTruth {
            path: v.path.clone(),
            detail: "candidates needs the simulator's ground truth in every frame",
        });
    }
    let size = ImageSize::new(v.size.0, v.size.1)?;
    let tol = Tolerances::for_width(v.size.0)?;
    let frames = &v.demo.frames;
    let reachable = reachable_share(kind, frames, &truths, size, &tol, admissible);
    // What VGS-IL's objective pays the ground-truth selection (uniform weight on the
    // frame's correct instances) against the uniform selection over all of them.
    let weights_of =
        |coincident: bool| truth_weights(kind, frames, &truths, size, &tol, admissible, coincident);
    let correct = weights_of(false);
    let coincident = match (kind == ConstraintKind::PointToPoint).then(|| weights_of(true)) {
        Some(w) => Some(demo_objectives(kind, &v.demo, admissible, scoring, &w)?),
        None => None,
    };
    let uniform: Vec<Vec<f64>> = frames
        .iter()
        .map(|f| {
            let n =
                AdmissibleSpace::build(kind, f.points.len(), f.segments.len(), admissible).len();
            vec![1.0 / n.max(1) as f64; n]
        })
        .collect();
    let truth = demo_objectives(kind, &v.demo, admissible, scoring, &correct)?;
    let uniform = demo_objectives(kind, &v.demo, admissible, scoring, &uniform)?;
    // The task's own image error over the video (ground truth, primary parts).
    let series: Vec<f64> = truths
        .iter()
        .flatten()
        .filter_map(|t| {
            t.constraints
                .iter()
                .find(|c| c.spec.kind() == kind)
                .map(|c| c.image_error)
        })
        .collect();
    let steps: Vec<f64> = series.windows(2).map(|w| w[1] - w[0]).collect();
    let task_error = TaskErrorSeries {
        first: series.first().copied(),
        last: series.last().copied(),
        mean_abs_step: steps.iter().map(|d| d.abs()).sum::<f64>() / steps.len().max(1) as f64,
        falling_share: steps.iter().filter(|&&d| d < 0.0).count() as f64
            / steps.len().max(1) as f64,
    };
    let rankings = goal_rankings(
        &v.demo,
        &truths,
        kind,
        scoring.error,
        size,
        &tol,
        admissible,
    )?;
    let (goal, horizons) = (rankings.goal, rankings.horizons);
    let tracked = match options.tracked {
        Some(t) if kind == ConstraintKind::PointToPoint => Some(tracked_pairs(
            &v.demo,
            &truths,
            size,
            &tol,
            scoring.beta,
            t.log_beta,
            t.min_track,
        )?),
        _ => None,
    };
    Ok(CandidatesVideo {
        frames: frames.len(),
        reachable,
        task_error,
        truth,
        uniform,
        coincident,
        goal,
        horizons,
        tracked,
    })
}
