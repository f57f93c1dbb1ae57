//! The pixel trainer's loop (thesis 3.3, Algorithm 1): InMaxEnt-IRL on every consecutive
//! ordered frame pair of every demo (and, with [`Negatives`], their reversed and still
//! pairs), shuffled and seeded per epoch, Adam, a checkpoint every epoch and `--resume`
//! bit-identical to an uninterrupted run.

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use geotask_taskfn::pixel::{
    PIXEL_WEIGHTS_FILE, input_tensor, load_pixel_weights, modular_difference_of, save_pixel_model,
    save_pixel_weights,
};
use geotask_taskfn::{PixelConfig, PixelModel, burn, to_vec};
use image::GrayImage;
use rand::seq::SliceRandom;

use super::params::{Negatives, PixelRunConfig};
use crate::epochs::{LoopOptions, loop_impls, start, timing};
use crate::error::{Error, Result};
use crate::vgsil::epoch_rng;

/// One demo as the network sees it: every frame grey and downscaled to `side x side`
/// (row-major bytes), computed once.
#[derive(Debug, Clone, PartialEq)]
pub struct PixelDemo {
    /// Side of the downscaled frames.
    pub side: usize,
    /// The frames, `side * side` bytes each.
    pub frames: Vec<Vec<u8>>,
}

impl PixelDemo {
    /// Downscales grey frames ([`geotask_taskfn::pixel::downscale`]).
    pub fn from_frames(frames: &[GrayImage], side: usize) -> Result<Self> {
        let frames = frames
            .iter()
            .map(|f| geotask_taskfn::pixel::downscale(f, side))
            .collect::<std::result::Result<Vec<_>, _>>()?;
        Ok(Self { side, frames })
    }
}

/// Per-epoch statistics (one `curves.csv` row).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PixelEpochStats {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Mean InMaxEnt objective `L = r - log Z` over the demo's transitions (maximised).
    pub objective: f64,
    /// Mean minimised loss per sample: `-L` of each InMaxEnt term (demo and reversed pairs),
    /// `r^2` of each still pair.
    pub loss: f64,
    /// Mean score `r` of the demo's transitions (over the epoch's steps, as trained).
    pub score_forward: f64,
    /// Mean score of the reversed transitions: over the epoch's steps when they are trained
    /// on, otherwise evaluated after the epoch's last step.
    pub score_reversed: f64,
    /// Score of the still pair (a zero difference) at the epoch's end.
    pub score_still: f64,
}

/// What a pixel training reports.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PixelTrainReport {
    /// Epochs completed (including any before a resume).
    pub epochs: usize,
    /// Optimiser steps taken.
    pub steps: usize,
    /// Transitions `(o_t, o_{t+1})` of the demos.
    pub transitions: usize,
    /// Samples per epoch (transitions and their negatives).
    pub samples_per_epoch: usize,
    /// Epoch the run resumed after, if it did.
    pub resumed_after: Option<usize>,
    /// Per-epoch statistics.
    pub history: Vec<PixelEpochStats>,
    /// Wall time of this invocation, seconds.
    pub wall_secs: f64,
    /// Wall time per epoch trained in this invocation, seconds.
    pub secs_per_epoch: f64,
}

/// Where a pixel training writes (the model is `pixel.json` + `pixel.bpk`) and how it
/// reports.
pub type PixelOptions = LoopOptions;

loop_impls!(
    PixelRunConfig,
    PixelModel,
    PixelConfig,
    PIXEL_WEIGHTS_FILE,
    save_pixel_weights,
    load_pixel_weights
);

/// How a sample's difference is formed and what its loss is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// `(o_t, o_{t+1})`, `L(r)` maximised.
    Forward,
    /// `(o_{t+1}, o_t)`, `L(-r)` maximised.
    Reversed,
    /// `(o_t, o_t)`, `r^2` minimised.
    Still,
}

/// Every sample of an epoch before shuffling: `(demo, t, kind)`.
fn samples(demos: &[PixelDemo], negatives: Negatives) -> Vec<(usize, usize, Kind)> {
    let mut out = Vec::new();
    for (d, demo) in demos.iter().enumerate() {
        for t in 0..demo.frames.len().saturating_sub(1) {
            out.push((d, t, Kind::Forward));
            if negatives != Negatives::None {
                out.push((d, t, Kind::Reversed));
            }
            if negatives == Negatives::ReversedStill {
                out.push((d, t, Kind::Still));
            }
        }
    }
    out
}

/// The difference a sample presents.
fn difference(demo: &PixelDemo, t: usize, kind: Kind) -> Result<Vec<f32>> {
    let (a, b) = (&demo.frames[t], &demo.frames[t + 1]);
    Ok(match kind {
        Kind::Forward => modular_difference_of(a, b)?,
        Kind::Reversed => modular_difference_of(b, a)?,
        Kind::Still => vec![0.0; a.len()],
    })
}

/// Trains the pixel task function on `demos` by InMaxEnt-IRL into `options.out`.
///
/// Per sample `i` of a step of `B`: the network's `r_i`, then `dL/dr` of the InMaxEnt
/// objective ([`crate::InMaxEnt`], in `f64`) at `r_i` (demo transitions) or at `-r_i`
/// (reversed ones); the surrogate loss `-(1/B) sum_i c_i r_i` with `c_i = dL/dr (r_i)`, resp.
/// `-dL/dr (-r_i)`, detached (plus `(1/B) sum r_i^2` over still pairs), back-propagated by
/// burn's autodiff, one Adam step.
///
/// Deterministic: the same demos, config and seed give the same weight bytes, and a run
/// stopped after a checkpoint and resumed gives the bytes of an uninterrupted one. On a
/// non-finite score or loss the run stops before the update with [`Error::NonFiniteLoss`],
/// keeping the last checkpoint.
pub fn train_pixel(
    demos: &[PixelDemo],
    config: &PixelRunConfig,
    options: &PixelOptions,
) -> Result<PixelTrainReport> {
    let started = std::time::Instant::now();
    config.validate()?;
    let side = config.model.input_side;
    if let Some(d) = demos.iter().find(|d| d.side != side) {
        return Err(Error::Invalid {
            what: "pixel demos",
            detail: format!("frames downscaled to {}, the model takes {side}", d.side),
        });
    }
    let transitions: usize = demos.iter().map(|d| d.frames.len().saturating_sub(1)).sum();
    if transitions == 0 {
        return Err(Error::Invalid {
            what: "pixel demos",
            detail: "no transition (every demo needs two frames or more)".to_owned(),
        });
    }
    let params = &config.training;
    let objective = params.objective()?;
    let device = options.device.autodiff();
    let out = &options.out;
    let (mut model, mut optim, mut state, resumed_after) = start(config, options, &device)?;

    let all = samples(demos, params.negatives);
    let epochs = state.to_train(params.epochs, options.stop_after);
    let first_epoch = epochs.start;
    let bar = crate::progress::bar(options.progress, params.epochs, first_epoch);
    for epoch in epochs {
        let mut order = all.clone();
        order.shuffle(&mut epoch_rng(params.seed, epoch, 1));
        let mut mc = epoch_rng(params.seed, epoch, 2);
        let mut sums = Sums::default();
        for (step, chunk) in order.chunks(params.batch).enumerate() {
            let at = |global_step| Error::NonFiniteLoss {
                epoch,
                step,
                global_step,
            };
            let mut values = Vec::with_capacity(chunk.len() * side * side);
            for &(d, t, kind) in chunk {
                values.extend(difference(&demos[d], t, kind)?);
            }
            let x = input_tensor(values, chunk.len(), side, &device)?;
            let r = PixelModel::score(model.forward(x));
            let r_val = to_vec(r.clone().detach()).map_err(|_| at(state.steps))?;
            let mut coef = Vec::with_capacity(chunk.len());
            let mut still = Vec::with_capacity(chunk.len());
            let mut loss_val = 0.0;
            for (&(_, _, kind), &rv) in chunk.iter().zip(&r_val) {
                let rv = f64::from(rv);
                let (c, s) = match kind {
                    Kind::Forward => {
                        let o = objective
                            .evaluate(rv, params.estimator, &mut mc)
                            .map_err(|_| at(state.steps))?;
                        sums.forward(o.value, rv);
                        loss_val -= o.value;
                        (o.grad, 0.0)
                    }
                    Kind::Reversed => {
                        let o = objective
                            .evaluate(-rv, params.estimator, &mut mc)
                            .map_err(|_| at(state.steps))?;
                        sums.reversed(rv);
                        loss_val -= o.value;
                        (-o.grad, 0.0)
                    }
                    Kind::Still => {
                        loss_val += rv * rv;
                        (0.0, 1.0)
                    }
                };
                coef.push(c as f32);
                still.push(s as f32);
            }
            let n = chunk.len();
            let coef = Tensor::<1>::from_data(TensorData::new(coef, [n]), &device);
            let still = Tensor::<1>::from_data(TensorData::new(still, [n]), &device);
            let loss = ((r.clone() * still * r.clone()) - r * coef).sum() / n as f32;
            let surrogate = f64::from(loss.clone().into_scalar::<f32>());
            if !loss_val.is_finite() || !surrogate.is_finite() {
                return Err(at(state.steps));
            }
            sums.loss += loss_val;
            sums.samples += n;
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(params.learning_rate, model, grads);
            state.steps += 1;
            if let Some(bar) = &bar {
                bar.set_message(format!("step {} loss {:.4}", step + 1, loss_val / n as f64));
            }
        }
        let reversed = reversed_mean(&model, demos, side, params.negatives, &device)?;
        let stats = sums.stats(epoch, reversed, still_score(&model, side, &device)?);
        if let Some(bar) = &bar {
            bar.inc(1);
            bar.set_message(format!(
                "objective {:.4} r fwd {:.3} rev {:.3}",
                stats.objective, stats.score_forward, stats.score_reversed
            ));
        }
        state.record(stats, out, &model, &optim)?;
        crate::curves::write_pixel_curves(out, &state.history)?;
    }
    if let Some(bar) = bar {
        bar.finish();
    }
    save_pixel_model(&config.model, &model.valid(), out)?;
    let (wall_secs, secs_per_epoch) = timing(started, state.epochs_done - first_epoch);
    Ok(PixelTrainReport {
        epochs: state.epochs_done,
        steps: state.steps,
        transitions,
        samples_per_epoch: all.len(),
        resumed_after,
        history: state.history,
        wall_secs,
        secs_per_epoch,
    })
}

/// The epoch's sums of the reported values.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    objective: f64,
    score_forward: f64,
    forward: usize,
    score_reversed: f64,
    reversed: usize,
    loss: f64,
    samples: usize,
}

impl Sums {
    fn forward(&mut self, value: f64, r: f64) {
        self.objective += value;
        self.score_forward += r;
        self.forward += 1;
    }

    fn reversed(&mut self, r: f64) {
        self.score_reversed += r;
        self.reversed += 1;
    }

    fn stats(&self, epoch: usize, reversed: Option<f64>, still: f64) -> PixelEpochStats {
        let mean = |s: f64, n: usize| s / n.max(1) as f64;
        PixelEpochStats {
            epoch,
            objective: mean(self.objective, self.forward),
            loss: mean(self.loss, self.samples),
            score_forward: mean(self.score_forward, self.forward),
            score_reversed: reversed.unwrap_or(mean(self.score_reversed, self.reversed)),
            score_still: still,
        }
    }
}

/// Batch size of the evaluation passes outside training.
const EVAL_BATCH: usize = 64;

/// The mean score of every reversed transition under `model`, when the training does not
/// present them (`None` otherwise: the training's own mean is reported).
fn reversed_mean(
    model: &PixelModel,
    demos: &[PixelDemo],
    side: usize,
    negatives: Negatives,
    device: &Device,
) -> Result<Option<f64>> {
    if negatives != Negatives::None {
        return Ok(None);
    }
    let reversed = samples(demos, Negatives::None);
    let (mut sum, mut n) = (0.0, 0usize);
    for chunk in reversed.chunks(EVAL_BATCH) {
        let mut values = Vec::with_capacity(chunk.len() * side * side);
        for &(d, t, _) in chunk {
            values.extend(difference(&demos[d], t, Kind::Reversed)?);
        }
        let x = input_tensor(values, chunk.len(), side, device)?;
        let r = to_vec(PixelModel::score(model.forward(x)).detach())?;
        sum += r.iter().map(|&v| f64::from(v)).sum::<f64>();
        n += r.len();
    }
    Ok(Some(sum / n.max(1) as f64))
}

/// The score of the still pair (an all-zero difference).
fn still_score(model: &PixelModel, side: usize, device: &Device) -> Result<f64> {
    let x = input_tensor(vec![0.0; side * side], 1, side, device)?;
    let r = to_vec(PixelModel::score(model.forward(x)).detach())?;
    Ok(r.first().map_or(0.0, |&v| f64::from(v)))
}
