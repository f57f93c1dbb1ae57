//! Evaluating a trained run on demo videos (thesis 5.5, Table 5.1): per video Acc, ConAcc,
//! the reachable share and what the training objective pays the model's top-1 selection
//! and the ground truth's.
//!
//! The run directory is read through `trainers::run::RunDir`: the task function and the
//! run's `RunConfig` (`run.json`, or an older run's `features.json` + `train.json`,
//! migrated): its feature settings, and its training parameters (the beta and error scale
//! of the objective block). This module does not train, and it formats nothing for people.

use std::path::{Path, PathBuf};

use geotask_geometry::{AdmissibleSpace, ConstraintKind, ImageSize};
use geotask_sim::truth::Tolerances;
use geotask_taskfn::{DeviceChoice, RankedInstance, TaskFunction};
use geotask_trainers::cache::FeatureSettings;
use geotask_trainers::video::{load_video, video_sources};

use crate::error::{Error, Result};
use crate::judge::{coincident_pp, judge, truths_of};
use crate::metrics::evaluate_video;
use crate::selection::{reachable_share, truth_weights};

/// Where and how often [`evaluate_run`] draws the top instances (Fig. 5.12).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OverlayOptions {
    /// Frames go to `dir/<video stem>/frame-NNNN.png`.
    pub dir: PathBuf,
    /// Every n-th frame (1 = all; 0 counts as 1).
    pub every: usize,
}

/// How [`evaluate_run`] runs.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct EvalOptions {
    /// The backend of the task function.
    pub device: DeviceChoice,
    /// Features cache directory (`None`: `.features-cache` inside each data directory).
    pub cache: Option<PathBuf>,
    /// Overlays to write, if any.
    pub overlay: Option<OverlayOptions>,
}

/// What the objective pays one selection, under the thesis score form and the matched one.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct SelectionObjective {
    /// Mean objective, thesis form (`None` without a transition).
    pub thesis: Option<f64>,
    /// Mean objective, matched form.
    pub matched: Option<f64>,
    /// Transitions of the thesis form.
    pub thesis_transitions: Option<usize>,
    /// Transitions of the matched form.
    pub matched_transitions: Option<usize>,
}

impl SelectionObjective {
    fn of((thesis, matched): geotask_trainers::vgsil::Objectives) -> Self {
        Self {
            thesis: thesis.map(|x| x.0),
            matched: matched.map(|x| x.0),
            thesis_transitions: thesis.map(|x| x.2),
            matched_transitions: matched.map(|x| x.2),
        }
    }
}

/// The objective block of one video: the model's top-1 selection against the ground
/// truth's (uniform over the coincident pairs for PP, the correct instances otherwise).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ObjectiveReport {
    /// The error scale beta the run was trained with.
    pub beta: f64,
    /// The model's top-1 selection.
    pub top1: SelectionObjective,
    /// The ground truth's selection (all `None` without ground truth).
    pub truth: SelectionObjective,
}

/// Where a video's overlays went.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OverlayWritten {
    /// The directory.
    pub dir: PathBuf,
    /// Frames written.
    pub frames: usize,
}

/// One video's evaluation.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct VideoReport {
    /// The video file, as given.
    pub file: String,
    /// Acc (`None` without ground truth).
    pub acc: Option<f64>,
    /// ConAcc (`None` where undefined).
    pub con_acc: Option<f64>,
    /// Frames evaluated.
    pub frames: usize,
    /// The share of frames with a correct admissible instance (`None` without ground truth).
    pub reachable: Option<f64>,
    /// PP only: the share of frames whose top-1 is a pair that coincides at the goal
    /// ([`coincident_pp`]: alternative `i` of the tool part with alternative `i` of the
    /// target part), the selection a PP servo needs; Acc accepts any alternative with any
    /// other (`None` without ground truth or for PL / LL).
    #[serde(default)]
    pub coincident_acc: Option<f64>,
    /// The objective block (what the run's training objective pays the selections).
    pub objective: Option<ObjectiveReport>,
    /// The overlays written, if asked for.
    #[serde(skip)]
    pub overlay: Option<OverlayWritten>,
}

/// A run's evaluation over every video.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EvalReport {
    /// Mean Acc over the videos with ground truth.
    pub acc: Option<f64>,
    /// Mean ConAcc over the videos where it is defined.
    pub con_acc: Option<f64>,
    /// Mean reachable share over the videos with ground truth.
    pub reachable: Option<f64>,
    /// Mean [`VideoReport::coincident_acc`] over the videos that have one.
    pub coincident_acc: Option<f64>,
    /// Per video, in the order given (a directory's videos sorted).
    pub videos: Vec<VideoReport>,
    /// Remarks (videos without ground truth).
    pub notes: Vec<String>,
}

/// Evaluates the run in `model_dir` on `data` (directories, every `.mcap` inside, or files).
/// A video counts towards Acc and reachable only if every frame carries ground truth.
///
/// # Errors
/// When the run or a video cannot be read, a frame not ranked or an overlay not written.
pub fn evaluate_run(
    model_dir: &Path,
    data: &[PathBuf],
    options: &EvalOptions,
) -> Result<EvalReport> {
    let function =
        TaskFunction::load(model_dir, options.device).map_err(|source| Error::Model {
            dir: model_dir.to_path_buf(),
            source,
        })?;
    let run = geotask_trainers::run::RunDir::new(model_dir).load_config()?;
    let settings: FeatureSettings = run.features;
    let kind = function.config().constraint;
    let mut videos = Vec::new();
    let mut notes = Vec::new();
    let (mut acc_sum, mut acc_n, mut con_sum, mut con_n) = (0.0, 0usize, 0.0, 0usize);
    let (mut reach_sum, mut reach_n) = (0.0, 0usize);
    let (mut coin_sum, mut coin_n) = (0.0, 0usize);
    // The training run's parameters (beta, error scale), for the objective of the
    // selections.
    let params = &run.training;
    for (path, cache_dir) in video_sources(data, options.cache.as_deref())? {
        let JudgedVideo {
            video: v,
            size,
            tol,
            truths,
        } = JudgedVideo::load(&path, &settings, &cache_dir)?;
        let has_truth = truths.iter().all(Option::is_some) && !truths.is_empty();
        let frames = &v.demo.frames;
        let judge_fn = |t: usize, inst: &RankedInstance| {
            truths.get(t).and_then(Option::as_ref).is_some_and(|truth| {
                frames
                    .get(t)
                    .is_some_and(|frame| judge(kind, frame, truth, size, &tol, inst.pair))
            })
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
        let coincident_acc = (has_truth && kind == ConstraintKind::PointToPoint).then(|| {
            let hits = eval
                .top
                .iter()
                .zip(frames.iter().zip(&truths))
                .filter(|(top, (frame, truth))| {
                    top.first()
                        .zip(truth.as_ref())
                        .is_some_and(|(i, t)| coincident_pp(frame, t, size, &tol, i.pair))
                })
                .count();
            hits as f64 / frames.len().max(1) as f64
        });
        if let Some(c) = coincident_acc {
            coin_sum += c;
            coin_n += 1;
        }
        // What the training objective pays the model's top-1 selection, and the
        // ground truth's, on this video (the beta the model was trained with).
        let top1: Vec<Vec<f64>> = frames
            .iter()
            .zip(&eval.top)
            .map(|(f, top)| {
                let n = AdmissibleSpace::build(kind, f.points.len(), f.segments.len(), &admissible)
                    .len();
                let mut w = vec![0.0; n];
                if let Some(slot) = top.first().and_then(|i| w.get_mut(i.instance)) {
                    *slot = 1.0;
                }
                w
            })
            .collect();
        let top1 =
            geotask_trainers::vgsil::demo_objectives(kind, &v.demo, &admissible, params, &top1)?;
        let truth = if has_truth {
            // The coincident pairs (same alternative on tool and target) for PP.
            let w = truth_weights(
                kind,
                frames,
                &truths,
                size,
                &tol,
                &admissible,
                kind == ConstraintKind::PointToPoint,
            );
            geotask_trainers::vgsil::demo_objectives(kind, &v.demo, &admissible, params, &w)?
        } else {
            (None, None)
        };
        let objective = Some(ObjectiveReport {
            beta: params.beta,
            top1: SelectionObjective::of(top1),
            truth: SelectionObjective::of(truth),
        });
        let overlay = match &options.overlay {
            Some(o) => {
                let stem = path
                    .file_stem()
                    .map_or_else(|| "video".to_owned(), |s| s.to_string_lossy().into_owned());
                let dir = o.dir.join(stem);
                let n = crate::overlay::write_overlays(&path, &eval, frames, kind, &dir, o.every)?;
                Some(OverlayWritten { dir, frames: n })
            }
            None => None,
        };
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
        videos.push(VideoReport {
            file: eval.file,
            acc: eval.acc,
            con_acc: eval.con_acc,
            frames: eval.frames,
            reachable,
            coincident_acc,
            objective,
            overlay,
        });
    }
    Ok(EvalReport {
        acc: (acc_n > 0).then(|| acc_sum / acc_n as f64),
        con_acc: (con_n > 0).then(|| con_sum / con_n as f64),
        reachable: (reach_n > 0).then(|| reach_sum / reach_n as f64),
        coincident_acc: (coin_n > 0).then(|| coin_sum / coin_n as f64),
        videos,
        notes,
    })
}

/// A video loaded with what judging its frames needs: its image size, the sim crate's
/// tolerances for that width and each frame's parsed ground truth.
pub(crate) struct JudgedVideo {
    /// The loaded video (features from the cache or extracted).
    pub(crate) video: geotask_trainers::video::LoadedVideo,
    /// Its frame size.
    pub(crate) size: ImageSize,
    /// The correctness tolerances for its width.
    pub(crate) tol: Tolerances,
    /// Each frame's ground truth ([`truths_of`]).
    pub(crate) truths: Vec<Option<geotask_sim::truth::FrameTruth>>,
}

impl JudgedVideo {
    /// Loads `path` with `settings` (features cached in `cache_dir`).
    pub(crate) fn load(path: &Path, settings: &FeatureSettings, cache_dir: &Path) -> Result<Self> {
        let video = load_video(path, settings, cache_dir).map_err(|source| Error::Video {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self {
            size: ImageSize::new(video.size.0, video.size.1)?,
            tol: Tolerances::for_width(video.size.0)?,
            truths: truths_of(&video),
            video,
        })
    }
}
