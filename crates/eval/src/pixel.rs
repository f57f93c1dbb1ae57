//! The Chapter 3 pixel task function judged on videos with the simulator's ground truth:
//! whether a transition's relevance `r = mean(dz)` (thesis 3.4.1) has the sign of the task's
//! progress, the tool's fall of 3D distance to its goal over the transition. On demos it
//! separates a run that did not learn from one whose relevance does not transfer to the
//! robot (the closed loop's `correct_share` for the pixel provider is the same question on
//! the arm's steps).

use std::path::{Path, PathBuf};

use geotask_dataset::{Video, VideoOptions};
use geotask_sim::truth::FrameTruth;
use serde::Serialize;

use crate::error::{Error, Result};

/// A transition is judged when the tool's distance to its goal changed by more than this
/// (m): below it a still or sideways motion has no progress sign.
pub const PROGRESS_EPS_M: f64 = 5e-4;

/// One video's figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PixelVideoReport {
    /// The video.
    pub video: PathBuf,
    /// Consecutive frame pairs scored.
    pub transitions: usize,
    /// Mean relevance `r` over them.
    pub mean_score: f64,
    /// Share with `r > 0`.
    pub positive_share: f64,
    /// Transitions whose progress is judged (both frames have a truth, the distance changed
    /// by more than [`PROGRESS_EPS_M`]).
    pub judged: usize,
    /// Share of the judged transitions whose `r` has the progress's sign (`None` if none).
    pub agreement: Option<f64>,
}

/// A pixel run's figures on a set of videos.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PixelEvalReport {
    /// The run.
    pub run: PathBuf,
    /// Per video.
    pub videos: Vec<PixelVideoReport>,
    /// Agreement over every judged transition of every video.
    pub agreement: Option<f64>,
}

/// Scores every consecutive frame pair of every video of `data` (files or folders, as the
/// trainers list them) with the pixel run `run`, against the frames' ground truth.
///
/// # Errors
/// [`Error::Trainers`] for a run that is not a pixel run or a folder without videos;
/// [`Error::Dataset`] for a video that does not read; [`Error::MissingTruth`] for a video
/// without the simulator's ground truth.
pub fn evaluate_pixel_run(run: &Path, data: &[PathBuf]) -> Result<PixelEvalReport> {
    let mut function = geotask_trainers::run::RunDir::new(run).load_pixel_function()?;
    let mut videos = Vec::new();
    let (mut judged, mut agreed) = (0usize, 0usize);
    for dir in data {
        for path in geotask_trainers::video::list_videos(dir)? {
            let report = score_video(&mut function, &path)?;
            if let Some(a) = report.agreement {
                judged += report.judged;
                agreed += (a * report.judged as f64).round() as usize;
            }
            videos.push(report);
        }
    }
    Ok(PixelEvalReport {
        run: run.to_path_buf(),
        videos,
        agreement: (judged > 0).then(|| agreed as f64 / judged as f64),
    })
}

fn score_video(
    function: &mut geotask_taskfn::pixel::PixelTaskFunction,
    path: &Path,
) -> Result<PixelVideoReport> {
    let video = Video::open(path, &VideoOptions::default())?;
    if video.ground_truth().is_empty() {
        return Err(Error::MissingTruth {
            path: path.to_path_buf(),
            detail: "the pixel task function's progress agreement",
        });
    }
    let mut previous: Option<(image::GrayImage, Option<f64>)> = None;
    let (mut transitions, mut positive, mut judged, mut agreed) = (0usize, 0usize, 0usize, 0);
    let mut sum = 0.0;
    for frame in video.frames()? {
        let frame = frame?;
        let gray = geotask_features::to_gray(&frame.image)?;
        let distance = video
            .ground_truth_at(frame.time_nanos)
            .and_then(|j| serde_json::from_value::<FrameTruth>(j.clone()).ok())
            .map(|t| t.position_error_m)
            .filter(|d| d.is_finite());
        if let Some((prev, prev_distance)) = &previous {
            let dz = function.relevance(prev, &gray)?;
            let r = dz.iter().sum::<f64>() / dz.len().max(1) as f64;
            transitions += 1;
            sum += r;
            positive += usize::from(r > 0.0);
            if let (Some(a), Some(b)) = (prev_distance, distance) {
                let progress = a - b;
                if progress.abs() > PROGRESS_EPS_M {
                    judged += 1;
                    agreed += usize::from((r > 0.0) == (progress > 0.0));
                }
            }
        }
        previous = Some((gray, distance));
    }
    let n = transitions.max(1) as f64;
    Ok(PixelVideoReport {
        video: path.to_path_buf(),
        transitions,
        mean_score: sum / n,
        positive_share: positive as f64 / n,
        judged,
        agreement: (judged > 0).then(|| agreed as f64 / judged as f64),
    })
}
