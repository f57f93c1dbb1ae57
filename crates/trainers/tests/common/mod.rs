//! The fixtures shared by the trainers' integration tests: one builder of the small network,
//! the test parameters, run directories and options.

use std::path::{Path, PathBuf};

use geotask_geometry::ConstraintKind;
use geotask_taskfn::burn::tensor::{Device, Tensor, TensorData};
use geotask_taskfn::{DeviceChoice, EncoderKind, RankedInstance, TaskFnConfig, TaskFunction};
use geotask_trainers::data::Correspondence;
use geotask_trainers::vgsil::{ErrorScale, ScoreForm};
use geotask_trainers::{Demo, RunOptions, VgsIlParams};

/// The autodiff device of the tests.
pub fn dev() -> Device {
    DeviceChoice::Ndarray.autodiff()
}

/// A `[n]` tensor that requires its gradient.
pub fn t1(v: &[f32]) -> Tensor<1> {
    Tensor::<1>::from_data(TensorData::new(v.to_vec(), [v.len()]), &dev()).require_grad()
}

/// The tests' small network: a SIFT-graph PP task function, hidden 16, K = 2.
pub fn small_config(dim: usize) -> TaskFnConfig {
    TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Sift, dim, 0)
        .with_hidden(16)
        .with_layers(2)
}

/// The tests' parameters: the thesis-era settings of docs/journal/session-3.md (matched
/// score, linear error, beta 1000, alpha_gcr 0.1), which the tests were written against.
pub fn small_params(epochs: usize) -> VgsIlParams {
    VgsIlParams {
        learning_rate: 1e-2,
        epochs,
        patience: 0,
        seed: 5,
        beta: 1000.0,
        score: ScoreForm::Matched,
        error: ErrorScale::Linear,
        gcr_alpha: 0.1,
        correspondence: Correspondence::Matching,
        tilt: 0.0,
        ..VgsIlParams::default()
    }
}

/// A fresh run directory in the temporary directory.
pub fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("geotask-trainers-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Quiet options on ndarray.
pub fn options(out: PathBuf, resume: bool) -> RunOptions {
    RunOptions {
        out,
        resume,
        init: None,
        progress: false,
        device: DeviceChoice::Ndarray,
    }
}

/// The ranking of the demo's first frame by the model saved in `out`.
pub fn first_frame_ranking(out: &Path, demo: &Demo) -> Vec<RankedInstance> {
    TaskFunction::load(out, DeviceChoice::Ndarray)
        .unwrap()
        .rank(&demo.frames[0])
        .unwrap()
        .instances
}

/// The share of `frames` whose top-1 instance is the frame's true pair (Acc with the truth
/// known; a frame without instances counts as wrong). Acc itself lives in `geotask-eval`,
/// above trainers.
#[allow(dead_code)]
pub fn top1_accuracy(
    f: &TaskFunction,
    frames: &[geotask_taskfn::FrameInput],
    truth: &[[u16; 2]],
) -> f64 {
    let correct = frames
        .iter()
        .zip(truth)
        .filter(|(frame, pair)| {
            let ranking = f.rank(frame).unwrap();
            ranking.instances.first().is_some_and(|i| i.pair == **pair)
        })
        .count();
    correct as f64 / frames.len().max(1) as f64
}
