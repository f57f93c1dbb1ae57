//! The behaviour-cloning loop (thesis 7.3): supervised regression of each demo frame's label
//! ([`BcTarget`]) from the frame, mean squared error on labels normalised per joint, Adam,
//! shuffled and seeded per epoch, a checkpoint every epoch and `--resume` bit-identical to an
//! uninterrupted run.

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Tensor, TensorData};
use geotask_taskfn::bc::{
    BC_WEIGHTS_FILE, BcModelFile, bc_input, load_bc_weights, save_bc_model, save_bc_weights,
};
use geotask_taskfn::{BcConfig, BcModel, DeviceChoice, burn, to_vec};
use rand::seq::SliceRandom;

use super::params::{BcRunConfig, BcTarget};
use crate::epochs::{LoopOptions, loop_impls, start, timing};
use crate::error::{Error, Result};
use crate::vgsil::epoch_rng;

/// Smallest spread a label is normalised by (rad, or rad/s): a joint that never moves in the
/// demos is not divided by zero.
const MIN_SCALE: f64 = 1e-3;

/// One kinesthetic demo as the trainer sees it: every frame downscaled once
/// ([`geotask_taskfn::bc::downscale_rgb`]), with the joint values and time of each.
#[derive(Debug, Clone, PartialEq)]
pub struct BcDemo {
    /// The frames, `input_len` bytes each.
    pub frames: Vec<Vec<u8>>,
    /// Joint positions of each frame, rad.
    pub q_rad: Vec<Vec<f64>>,
    /// Time of each frame, seconds.
    pub times_secs: Vec<f64>,
}

impl BcDemo {
    /// The label of frame `t` for `target` `h` frames ahead (clamped to the last frame; a
    /// velocity over no time is zero).
    pub fn label(&self, t: usize, target: BcTarget, h: usize) -> Vec<f64> {
        let last = self.q_rad.len().saturating_sub(1);
        let t2 = (t + h).min(last);
        match target {
            BcTarget::Position => self.q_rad[t2].clone(),
            BcTarget::Velocity => {
                let dt = self.times_secs[t2] - self.times_secs[t];
                self.q_rad[t2]
                    .iter()
                    .zip(&self.q_rad[t])
                    .map(|(a, b)| if dt > 0.0 { (a - b) / dt } else { 0.0 })
                    .collect()
            }
        }
    }
}

/// Per-epoch statistics (one `curves.csv` row).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BcEpochStats {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Mean squared error on the normalised labels over the epoch's steps (minimised).
    pub loss: f64,
    /// Root mean squared error over the epoch's training pairs, in the label's unit (rad, or
    /// rad/s), as trained.
    pub train_rmse: f64,
    /// The same on the held-out demos after the epoch (`None` without any).
    pub validation_rmse: Option<f64>,
}

/// What a behaviour-cloning training reports.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BcTrainReport {
    /// Epochs completed (including any before a resume).
    pub epochs: usize,
    /// Optimiser steps taken.
    pub steps: usize,
    /// Training pairs.
    pub train_pairs: usize,
    /// Held-out pairs.
    pub validation_pairs: usize,
    /// The held-out RMSE of the constant predictor (the training labels' mean), the level a
    /// network that learned nothing from the image reaches (`None` without held-out demos).
    pub constant_rmse: Option<f64>,
    /// Epoch the run resumed after, if it did.
    pub resumed_after: Option<usize>,
    /// Per-epoch statistics.
    pub history: Vec<BcEpochStats>,
    /// Wall time of this invocation, seconds.
    pub wall_secs: f64,
    /// Wall time per epoch trained in this invocation, seconds.
    pub secs_per_epoch: f64,
}

/// Where a behaviour-cloning training writes (the model is `bc.json` + `bc.bpk`) and how it
/// reports.
pub type BcOptions = LoopOptions;

loop_impls!(
    BcRunConfig,
    BcModel,
    BcConfig,
    BC_WEIGHTS_FILE,
    save_bc_weights,
    load_bc_weights
);

/// The pairs `(demo, frame)` of the demos `range`.
fn pairs(demos: &[BcDemo], range: std::ops::Range<usize>) -> Vec<(usize, usize)> {
    range
        .flat_map(|d| (0..demos[d].frames.len()).map(move |t| (d, t)))
        .collect()
}

/// Per output, the mean and spread (standard deviation, at least [`MIN_SCALE`]) of `labels`.
fn normalisation(labels: &[Vec<f64>], outputs: usize) -> (Vec<f64>, Vec<f64>) {
    let n = labels.len().max(1) as f64;
    let mean: Vec<f64> = (0..outputs)
        .map(|j| labels.iter().map(|l| l[j]).sum::<f64>() / n)
        .collect();
    let scale = (0..outputs)
        .map(|j| {
            let var = labels.iter().map(|l| (l[j] - mean[j]).powi(2)).sum::<f64>() / n;
            var.sqrt().max(MIN_SCALE)
        })
        .collect();
    (mean, scale)
}

/// Trains the behaviour-cloning network on `demos` (the last
/// [`validation_demos`](super::BcTrainConfig::validation_demos) held out) into `options.out`.
///
/// Per step of `B` pairs: the network's normalised outputs, the mean of their squared
/// difference to the normalised labels, burn's autodiff, one Adam step. Deterministic: the
/// same demos, config and seed give the same weight bytes, and a run stopped after a
/// checkpoint and resumed gives the bytes of an uninterrupted one. A non-finite loss stops
/// the run before the update with [`Error::NonFiniteLoss`], keeping the last checkpoint.
pub fn train_bc(
    demos: &[BcDemo],
    config: &BcRunConfig,
    options: &BcOptions,
) -> Result<BcTrainReport> {
    let started = std::time::Instant::now();
    config.validate()?;
    let m = &config.model;
    let params = &config.training;
    let invalid = |detail: String| Error::Invalid {
        what: "bc demos",
        detail,
    };
    if demos.len() <= params.validation_demos {
        return Err(invalid(format!(
            "{} demo(s), {} held out: none left to train on",
            demos.len(),
            params.validation_demos
        )));
    }
    for (d, demo) in demos.iter().enumerate() {
        let n = demo.frames.len();
        if n == 0 || demo.q_rad.len() != n || demo.times_secs.len() != n {
            return Err(invalid(format!(
                "demo {d}: {n} frames, {} joint states, {} times",
                demo.q_rad.len(),
                demo.times_secs.len()
            )));
        }
        if demo.frames.iter().any(|f| f.len() != m.input_len()) {
            return Err(invalid(format!(
                "demo {d}: frames not downscaled to {} x {} RGB",
                m.input_width, m.input_height
            )));
        }
        if demo.q_rad.iter().any(|q| q.len() != m.outputs) {
            return Err(invalid(format!(
                "demo {d}: joint states not {} long (the network's outputs)",
                m.outputs
            )));
        }
    }
    let split = demos.len() - params.validation_demos;
    let train = pairs(demos, 0..split);
    let held = pairs(demos, split..demos.len());
    let label = |&(d, t): &(usize, usize)| demos[d].label(t, config.target, params.horizon_frames);
    let train_labels: Vec<Vec<f64>> = train.iter().map(label).collect();
    let held_labels: Vec<Vec<f64>> = held.iter().map(label).collect();
    let (mean, scale) = normalisation(&train_labels, m.outputs);
    let constant_rmse = (!held.is_empty()).then(|| {
        let sq: f64 = held_labels
            .iter()
            .flat_map(|l| l.iter().zip(&mean).map(|(a, b)| (a - b).powi(2)))
            .sum();
        (sq / (held.len() * m.outputs) as f64).sqrt()
    });

    let device = options.device.autodiff();
    let out = &options.out;
    let (mut model, mut optim, mut state, resumed_after) = start(config, options, &device)?;
    let normalised = |l: &[f64]| -> Vec<f32> {
        l.iter()
            .zip(mean.iter().zip(&scale))
            .map(|(v, (mu, s))| ((v - mu) / s) as f32)
            .collect()
    };
    let epochs = state.to_train(params.epochs, options.stop_after);
    let first_epoch = epochs.start;
    let bar = crate::progress::bar(options.progress, params.epochs, first_epoch);
    let indices: Vec<usize> = (0..train.len()).collect();
    for epoch in epochs {
        let mut order = indices.clone();
        order.shuffle(&mut epoch_rng(params.seed, epoch, 1));
        let (mut loss_sum, mut sq_sum, mut steps_in_epoch) = (0.0, 0.0, 0usize);
        for (step, chunk) in order.chunks(params.batch).enumerate() {
            let n = chunk.len();
            let mut bytes = Vec::with_capacity(n * m.input_len());
            let mut y = Vec::with_capacity(n * m.outputs);
            for &i in chunk {
                let (d, t) = train[i];
                bytes.extend_from_slice(&demos[d].frames[t]);
                y.extend(normalised(&train_labels[i]));
            }
            let x = bc_input(m, &bytes, n, &device)?;
            let y = Tensor::<2>::from_data(TensorData::new(y, [n, m.outputs]), &device);
            let pred = model.forward(x);
            let diff = pred - y;
            let loss = (diff.clone() * diff.clone()).mean();
            let loss_val = f64::from(loss.clone().into_scalar::<f32>());
            if !loss_val.is_finite() {
                return Err(Error::NonFiniteLoss {
                    epoch,
                    step,
                    global_step: state.steps,
                });
            }
            // The squared errors in the label's unit: each output's normalised error times
            // its spread.
            let d = to_vec(diff.detach())?;
            sq_sum += d
                .chunks_exact(m.outputs)
                .flat_map(|row| {
                    row.iter()
                        .zip(&scale)
                        .map(|(&e, s)| (f64::from(e) * s).powi(2))
                })
                .sum::<f64>();
            loss_sum += loss_val;
            steps_in_epoch += 1;
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(params.learning_rate, model, grads);
            state.steps += 1;
            if let Some(bar) = &bar {
                bar.set_message(format!("step {} loss {loss_val:.4}", step + 1));
            }
        }
        let validation_rmse = if held.is_empty() {
            None
        } else {
            Some(rmse(
                &model.valid(),
                config,
                demos,
                &held,
                &held_labels,
                &mean,
                &scale,
            )?)
        };
        let stats = BcEpochStats {
            epoch,
            loss: loss_sum / steps_in_epoch.max(1) as f64,
            train_rmse: (sq_sum / (train.len() * m.outputs).max(1) as f64).sqrt(),
            validation_rmse,
        };
        if let Some(bar) = &bar {
            bar.inc(1);
            bar.set_message(format!(
                "loss {:.4} rmse {:.4} held-out {}",
                stats.loss,
                stats.train_rmse,
                validation_rmse.map_or("-".to_owned(), |v| format!("{v:.4}"))
            ));
        }
        state.record(stats, out, &model, &optim)?;
        crate::curves::write_bc_curves(out, &state.history, constant_rmse)?;
    }
    if let Some(bar) = bar {
        bar.finish();
    }
    let file = BcModelFile {
        config: m.clone(),
        mean,
        scale,
    };
    save_bc_model(&file, &model.valid(), out)?;
    let (wall_secs, secs_per_epoch) = timing(started, state.epochs_done - first_epoch);
    Ok(BcTrainReport {
        epochs: state.epochs_done,
        steps: state.steps,
        train_pairs: train.len(),
        validation_pairs: held.len(),
        constant_rmse,
        resumed_after,
        history: state.history,
        wall_secs,
        secs_per_epoch,
    })
}

/// Batch size of the evaluation pass.
const EVAL_BATCH: usize = 64;

/// The RMSE (label unit) of `model` over `pairs` with their `labels`.
fn rmse(
    model: &BcModel,
    config: &BcRunConfig,
    demos: &[BcDemo],
    pairs: &[(usize, usize)],
    labels: &[Vec<f64>],
    mean: &[f64],
    scale: &[f64],
) -> Result<f64> {
    let m = &config.model;
    let device = model
        .devices()
        .first()
        .cloned()
        .unwrap_or_else(|| DeviceChoice::Flex.device());
    let mut sq = 0.0;
    for (chunk, lab) in pairs.chunks(EVAL_BATCH).zip(labels.chunks(EVAL_BATCH)) {
        let mut bytes = Vec::with_capacity(chunk.len() * m.input_len());
        for &(d, t) in chunk {
            bytes.extend_from_slice(&demos[d].frames[t]);
        }
        let y = to_vec(model.forward(bc_input(m, &bytes, chunk.len(), &device)?))?;
        for (row, l) in y.chunks_exact(m.outputs).zip(lab) {
            for j in 0..m.outputs {
                sq += (mean[j] + scale[j] * f64::from(row[j]) - l[j]).powi(2);
            }
        }
    }
    Ok((sq / (pairs.len() * m.outputs).max(1) as f64).sqrt())
}
