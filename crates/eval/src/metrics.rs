//! Evaluation (thesis 5.5, Table 5.1): Acc, the share of frames whose top-1 instance is
//! correct by ground truth, and ConAcc, the lag-2 autocorrelation of the selected instance's
//! error-norm series (selection consistency: a consistent selection gives a smooth series).

use geotask_taskfn::{FrameInput, RankedInstance, TaskFunction};

use crate::error::Result;

/// Lag-2 autocorrelation `sum_t (x_t - m)(x_{t+2} - m) / sum_t (x_t - m)^2` of a series;
/// `None` with fewer than 3 values or a constant series (undefined).
pub fn lag2_autocorrelation(series: &[f64]) -> Option<f64> {
    if series.len() < 3 || series.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let n = series.len() as f64;
    let mean = series.iter().sum::<f64>() / n;
    let var: f64 = series.iter().map(|x| (x - mean) * (x - mean)).sum();
    if var <= f64::EPSILON * n {
        return None;
    }
    let cov: f64 = series
        .windows(3)
        .map(|w| (w[0] - mean) * (w[2] - mean))
        .sum();
    Some(cov / var)
}

/// How many of each frame's best instances an evaluation keeps (for overlays).
pub const KEPT_PER_FRAME: usize = 5;

/// Says whether an instance is correct in frame `t` by ground truth.
pub type Judge<'a> = &'a dyn Fn(usize, &RankedInstance) -> bool;

/// One video's evaluation.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct VideoEval {
    /// The video's file.
    pub file: String,
    /// Acc, if ground truth was available.
    pub acc: Option<f64>,
    /// ConAcc, if defined.
    pub con_acc: Option<f64>,
    /// Frames evaluated.
    pub frames: usize,
    /// The best [`KEPT_PER_FRAME`] instances of each frame, best first (empty for a frame
    /// without instances).
    #[serde(skip)]
    pub top: Vec<Vec<RankedInstance>>,
}

/// Ranks every frame of a video and scores it. `judge(t, instance)` says whether an instance
/// is correct in frame `t` by ground truth; without one, Acc is `None`.
///
/// Acc divides by every frame, so a frame without instances counts as wrong.
///
/// # Errors
/// The task function's, if it cannot rank a frame.
pub fn evaluate_video(
    function: &TaskFunction,
    file: &str,
    frames: &[FrameInput],
    judge: Option<Judge<'_>>,
) -> Result<VideoEval> {
    let mut top = Vec::with_capacity(frames.len());
    for frame in frames {
        let mut ranking = function.rank(frame)?;
        ranking.instances.truncate(KEPT_PER_FRAME);
        top.push(ranking.instances);
    }
    let acc = judge.map(|judge| {
        let correct = top
            .iter()
            .enumerate()
            .filter(|(t, i)| i.first().is_some_and(|i| judge(*t, i)))
            .count();
        correct as f64 / frames.len().max(1) as f64
    });
    let series: Vec<f64> = top
        .iter()
        .filter_map(|i| i.first())
        .map(|i| i.error_norm)
        .collect();
    Ok(VideoEval {
        file: file.to_owned(),
        acc,
        con_acc: lag2_autocorrelation(&series),
        frames: frames.len(),
        top,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lag2_of_smooth_and_alternating_series() {
        let smooth: Vec<f64> = (0..200).map(|t| (t as f64 * 0.05).sin()).collect();
        assert!(lag2_autocorrelation(&smooth).unwrap() > 0.9);
        // Period-4 alternation: x_{t+2} = -x_t.
        let alt: Vec<f64> = (0..48).map(|t| [1.0, 1.0, -1.0, -1.0][t % 4]).collect();
        assert!(lag2_autocorrelation(&alt).unwrap() < -0.9);
        assert_eq!(lag2_autocorrelation(&[1.0, 1.0, 1.0]), None);
        assert_eq!(lag2_autocorrelation(&[1.0, 2.0]), None);
    }

    /// An untrained PP function over SIFT-sized rows of 8, and `n` frames of 4 keypoints
    /// (the last one with 1 keypoint, so without instances).
    fn function_and_frames(n: usize) -> (TaskFunction, Vec<FrameInput>) {
        use geotask_geometry::{ConstraintKind, Point};
        use geotask_taskfn::{DeviceChoice, EncoderKind, NodeRows, TaskFnConfig};
        let config = TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Sift, 8, 42)
            .with_hidden(8)
            .with_layers(1);
        let f = TaskFunction::new(config, 7, DeviceChoice::Ndarray.device()).unwrap();
        let frame = |t: usize, m: usize| FrameInput {
            feature_settings: 42,
            points: (0..m)
                .map(|i| Point::new(0.1 * i as f64, -0.2 + 0.01 * t as f64).unwrap())
                .collect(),
            segments: vec![],
            rows: NodeRows {
                dim: 8,
                values: (0..8 * m).map(|v| (v % 5) as f32 / 5.0).collect(),
            },
        };
        let frames = (0..n)
            .map(|t| frame(t, if t + 1 == n { 1 } else { 4 }))
            .collect();
        (f, frames)
    }

    #[test]
    fn acc_counts_the_frames_whose_top_instance_is_judged_correct() {
        let (f, frames) = function_and_frames(5);
        let none = evaluate_video(&f, "v", &frames, None).unwrap();
        assert_eq!((none.acc, none.frames, none.file.as_str()), (None, 5, "v"));
        assert_eq!(none.top.len(), 5);
        assert!(none.top[..4].iter().all(|t| t.len() == KEPT_PER_FRAME));
        assert!(none.top[4].is_empty(), "one keypoint: no pair");
        let all = |_: usize, _: &RankedInstance| true;
        // The frame without instances counts as wrong.
        assert_eq!(
            evaluate_video(&f, "v", &frames, Some(&all)).unwrap().acc,
            Some(0.8)
        );
        let even = |t: usize, _: &RankedInstance| t.is_multiple_of(2);
        assert_eq!(
            evaluate_video(&f, "v", &frames, Some(&even)).unwrap().acc,
            Some(0.4)
        );
        // The judge sees the top-1 instance.
        let top: Vec<[u16; 2]> = none.top[..4].iter().map(|t| t[0].pair).collect();
        let top1 = |t: usize, i: &RankedInstance| top.get(t) == Some(&i.pair);
        assert_eq!(
            evaluate_video(&f, "v", &frames, Some(&top1)).unwrap().acc,
            Some(0.8)
        );
    }
}
