//! The VGS-IL training loop (thesis 5.4.4-5.4.5): Adam over seeded windows of transitions,
//! gradient clipping, checkpoints and `--resume`, early stopping, non-finite-loss handling
//! and curves (the epochs driven by [`super::driver`]). The loss terms are
//! [`super::terms`]', the score forms [`super::score`]'s.

use std::path::PathBuf;

use burn::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::tensor::activation::softmax;
use burn::tensor::{Device, Tensor};
use geotask_taskfn::{
    DeviceChoice, GraphStep, Tape, TaskFnConfig, TaskFnModel, WEIGHTS_FILE, burn, load_weights,
    to_vec,
};
use rand::Rng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use super::checkpoint::{CheckpointState, latest_checkpoint, load_checkpoint};
use super::driver::{Epochs, Plain, run_epochs};
use super::prepare::{Prepared, epoch_rng, prepare_demos, windows};
use super::probe::{ProbeSums, probe_transition};
use super::score::{Transition, score_term};
use super::terms::{float_tensor, gcr, int_tensor, rsw, top_indices, weighted_error};
use super::{ScoreForm, VgsIlParams};
use crate::data::Demo;
use crate::error::{Error, Result, io_err};

/// Per-epoch training statistics (one CSV row).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpochStats {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Mean InMaxEnt objective `L_t = r_t - log Z_t` (maximised).
    pub objective: f64,
    /// Mean minimised loss (surrogate + regularisers).
    pub loss: f64,
    /// Mean score `r_t`.
    pub score: f64,
    /// Mean residual sum of weights outside the top-p.
    pub rsw: f64,
    /// Mean top-1 softmax weight.
    pub top1_weight: f64,
    /// Mean GCR term (before its weight).
    pub gcr: f64,
}

/// Where a run writes and how it reports.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Run directory: `config.json` + `model.bpk` (final), `checkpoint-N/`, `latest`,
    /// `curves.csv`, `curves.png` (`run.json` and `report.json` are [`crate::run`]'s).
    pub out: PathBuf,
    /// Continue from the last checkpoint in `out`.
    pub resume: bool,
    /// Start from the weights of a trained model (a run directory with `model.bpk`) instead
    /// of the seed's initialisation; the optimiser starts afresh. The network's sizes must
    /// match (the keypoint and segment caps need not: a model trained at 40 keypoints can
    /// start a 60-keypoint run, docs/LEARNING.md, "Diagnostics"). A resumed run ignores it.
    pub init: Option<PathBuf>,
    /// Draw a progress bar on stderr.
    pub progress: bool,
    /// Backend.
    pub device: DeviceChoice,
}

/// What a finished run reports.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainReport {
    /// Epochs completed (including any before a resume).
    pub epochs: usize,
    /// Optimiser steps taken.
    pub steps: usize,
    /// Whether early stopping ended the run.
    pub stopped_early: bool,
    /// Epoch the run resumed after, if it did.
    pub resumed_after: Option<usize>,
    /// Per-epoch statistics.
    pub history: Vec<EpochStats>,
    /// Wall time of this invocation, seconds.
    pub wall_secs: f64,
}

/// Where a training starts: the weights (the seed's, `init`'s or the last checkpoint's),
/// the optimiser and the bookkeeping, and the epoch a resumed run continues after.
pub(crate) struct Start {
    pub(crate) model: TaskFnModel,
    pub(crate) optim: ModuleOptimizer,
    pub(crate) state: CheckpointState,
    pub(crate) resumed_after: Option<usize>,
}

/// The starting point of [`train`]: `options.init`'s weights or the seed's, then, with
/// `options.resume`, the latest checkpoint in `options.out` if there is one.
pub(crate) fn start(
    config: &TaskFnConfig,
    params: &VgsIlParams,
    options: &RunOptions,
    device: &Device,
) -> Result<Start> {
    let mut optim: ModuleOptimizer = AdamConfig::new()
        .with_grad_clipping(Some(GradientClippingConfig::Norm(params.grad_clip_norm)))
        .init();
    let mut model = match &options.init {
        Some(dir) => load_weights(config, &dir.join(WEIGHTS_FILE), device)?,
        None => TaskFnModel::new(config, params.seed, device),
    };
    let mut state = CheckpointState {
        epochs_done: 0,
        steps: 0,
        best_objective: f64::NEG_INFINITY,
        since_best: 0,
        history: Vec::new(),
        params: params.clone(),
        config: config.clone(),
    };
    let mut resumed_after = None;
    if options.resume {
        if let Some(dir) = latest_checkpoint(&options.out)? {
            let (m, o, s) = load_checkpoint(&dir, config, params, device, optim)?;
            model = m;
            optim = o;
            resumed_after = Some(s.epochs_done);
            state = s;
        } else {
            optim = AdamConfig::new()
                .with_grad_clipping(Some(GradientClippingConfig::Norm(params.grad_clip_norm)))
                .init();
        }
    }
    Ok(Start {
        model,
        optim,
        state,
        resumed_after,
    })
}

/// The steps of one epoch, in order: windows of `batch` consecutive transitions (each
/// frame's forward pass serves both transitions it belongs to: batch + 1 forwards instead of
/// 2 x batch), their phase drawn per epoch, kept within each demo's last `tail_share` and
/// first `head_share` of frames, and shuffled, all seeded by `(seed, epoch)`.
pub(crate) fn epoch_order(
    data: &[Prepared],
    params: &VgsIlParams,
    epoch: usize,
) -> Vec<(usize, Vec<usize>)> {
    let mut order_rng = epoch_rng(params.seed, epoch, 1);
    let mut order = windows(data, params.batch, params.span, &mut order_rng);
    if params.tail_share < 1.0 || params.head_share < 1.0 {
        // Only the windows within each demo's last `tail_share` and first `head_share` of
        // frames.
        order.retain(|(d, frames)| {
            let n = data[*d].frames.len() as f64;
            let first = (n * (1.0 - params.tail_share)).floor() as usize;
            let end = (n * params.head_share).ceil() as usize;
            frames.first().is_some_and(|&t| t >= first) && frames.last().is_some_and(|&t| t < end)
        });
    }
    order.shuffle(&mut order_rng);
    order
}

/// Trains a task function on `demos` by VGS-IL; writes the run into `options.out`.
///
/// Deterministic: the same demos, config, params and seed give the same model, and a run
/// interrupted after a checkpoint and resumed gives the same model as an uninterrupted one
/// (shuffling and Monte-Carlo draws are seeded per epoch, the optimiser state is saved).
/// On a non-finite loss the run stops before the update, keeps the last good checkpoint and
/// returns [`Error::NonFiniteLoss`] naming the step.
pub fn train(
    demos: &[Demo],
    config: TaskFnConfig,
    params: &VgsIlParams,
    options: &RunOptions,
) -> Result<TrainReport> {
    let started = std::time::Instant::now();
    params.validate()?;
    config.validate()?;
    if demos.is_empty() {
        return Err(Error::Invalid {
            what: "demos",
            detail: "no demonstrations given".to_owned(),
        });
    }
    let device = options.device.autodiff();
    let out = &options.out;
    std::fs::create_dir_all(out).map_err(|e| io_err(out, e))?;
    let data = prepare_demos(&config, params, demos, &device)?;

    let Start {
        model,
        optim,
        mut state,
        resumed_after,
    } = start(&config, params, options, &device)?;

    let epochs = Epochs::new(&data, &config, params, &device, options);
    let (_, _, stopped_early) = run_epochs(&epochs, (model, optim), &mut state, &mut Plain)?;
    Ok(TrainReport {
        epochs: state.epochs_done,
        steps: state.steps,
        stopped_early,
        resumed_after,
        history: state.history,
        wall_secs: started.elapsed().as_secs_f64(),
    })
}

/// Where in the run a step is (for [`Error::NonFiniteLoss`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct StepAt {
    pub(crate) epoch: usize,
    pub(crate) step: usize,
    pub(crate) global_step: usize,
}

impl StepAt {
    pub(crate) fn non_finite(self) -> Error {
        Error::NonFiniteLoss {
            epoch: self.epoch,
            step: self.step,
            global_step: self.global_step,
        }
    }
}

/// The epoch's seeded streams drawn by the steps.
pub(crate) struct StepRngs {
    /// Monte-Carlo draws of `Z_t`.
    pub(crate) mc: ChaCha8Rng,
    /// The goal term's frame.
    pub(crate) goal: ChaCha8Rng,
    /// The augmentation's dihedral element.
    pub(crate) aug: ChaCha8Rng,
}

impl StepRngs {
    /// The streams of `epoch` (salts 2-4 of [`epoch_rng`]; 1 is the order's).
    pub(crate) fn of_epoch(seed: u64, epoch: usize) -> Self {
        Self {
            mc: epoch_rng(seed, epoch, 2),
            goal: epoch_rng(seed, epoch, 3),
            aug: epoch_rng(seed, epoch, 4),
        }
    }
}

/// The epoch's sums of the reported values, per transition.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct EpochSums {
    objective: f64,
    loss: f64,
    score: f64,
    rsw: f64,
    top1: f64,
    gcr: f64,
    transitions: usize,
}

impl EpochSums {
    /// The epoch's means.
    pub(crate) fn stats(&self, epoch: usize) -> EpochStats {
        let n = self.transitions.max(1) as f64;
        EpochStats {
            epoch,
            objective: self.objective / n,
            loss: self.loss / n,
            score: self.score / n,
            rsw: self.rsw / n,
            top1_weight: self.top1 / n,
            gcr: self.gcr / n,
        }
    }
}

/// One optimiser step on a window `frames` of the prepared demo `p`: forwards, the loss of
/// every transition (score term, RSW, GCR), the goal term, backward and Adam. Returns the
/// updated model and optimiser and the step's loss.
#[allow(clippy::too_many_arguments)]
pub(crate) fn train_step(
    model: TaskFnModel,
    mut optim: ModuleOptimizer,
    params: &VgsIlParams,
    config: &TaskFnConfig,
    (p, frames): (&Prepared, &[usize]),
    at: StepAt,
    tapes: &mut Vec<Tape>,
    rngs: &mut StepRngs,
    (sums, probe): (&mut EpochSums, &mut ProbeSums),
    device: &Device,
) -> Result<(TaskFnModel, ModuleOptimizer, f64)> {
    // The graph encoder and selector run on plain matrices with a tape and a hand-written
    // backward (`GraphStep`: the same network and gradients as burn's forward, ~2.4x
    // faster); the node encoder and the loss stay in burn.
    let mut graph = GraphStep::new(&model)?;
    if tapes.len() < frames.len() + 1 {
        tapes.resize_with(frames.len() + 1, Tape::default);
    }
    let len = frames.len() - 1;
    // A non-finite code, logit or gradient in the network is this step's failure too.
    let taped = |e: geotask_taskfn::Error| match e {
        geotask_taskfn::Error::NonFinite { .. } => at.non_finite(),
        other => Error::TaskFn(other),
    };
    // The window's frames: outputs, softmax weights, weighted errors, top-p.
    let mut outs = Vec::with_capacity(len + 1);
    // One dihedral element for the whole window, drawn every step (augmentation).
    let turn = if params.augment {
        rngs.aug.random_range(0..8usize)
    } else {
        0
    };
    for (&t, tape) in frames.iter().zip(tapes.iter_mut()) {
        let frame = &p.frames[t];
        let b = if turn == 0 {
            graph
                .forward(&frame.tensors, &frame.positions, tape)
                .map_err(taped)?
        } else {
            let turned = frame.tensors.dihedral(turn);
            graph
                .forward(&turned, &frame.positions, tape)
                .map_err(taped)?
        };
        let g = softmax(b.clone(), 0);
        // The frame's weighted error (the thesis form only).
        let e = (params.score == ScoreForm::Thesis)
            .then(|| weighted_error(g.clone(), float_tensor(&p.errors[t], device), params.beta));
        let b_val = to_vec(b.clone().detach()).map_err(|_| at.non_finite())?;
        let top = int_tensor(&top_indices(&b_val, config.top_p), device);
        let rsw_t = rsw(g.clone(), top);
        outs.push((b, g, e, rsw_t, b_val));
    }
    let mut terms: Vec<Tensor<1>> = Vec::with_capacity(len);
    for k in 0..len {
        let (t, t_next) = (frames[k], frames[k + 1]);
        let (oa, ga, ea, rsw_a, ba) = &outs[k];
        let (ob, _, eb, rsw_b, _) = &outs[k + 1];
        // Correspondences (matched score, GCR) are known between consecutive frames.
        let corr = if t_next == t + 1 {
            p.gcr[t].as_ref()
        } else {
            None
        };
        let transition = Transition {
            demo: p,
            t,
            t_next,
            b_t: oa,
            b_next: ob,
            err_t: ea.as_ref(),
            err_next: eb.as_ref(),
            corr,
            epoch: at.epoch,
        };
        let scored =
            score_term(params, &transition, &mut rngs.mc, device).map_err(|_| at.non_finite())?;
        let mut term = scored.term;
        // The probe (ground truth given, never trained on): what the tracked objective pays
        // the correct instances and the current top-1.
        if !p.truth_ids[t].is_empty()
            && t_next == t + 1
            && params.score != ScoreForm::Oracle
            && let Some((f, _)) = &p.flowed[t]
        {
            let falls: Vec<f64> = f.iter().map(|&(j, e)| p.errors[t][j] - e).collect();
            let ids: Vec<usize> = f.iter().map(|x| x.0).collect();
            if let Some(v) = probe_transition(
                params,
                &falls,
                &ids,
                ba,
                &p.truth_ids[t],
                &p.frames[t].norms,
                (&p.pairs[t], &p.errors[t], &p.errors[t + 1]),
            )? {
                probe.add(&v);
            }
        }
        let rsw_t = (rsw_a.clone() + rsw_b.clone()) * 0.5;
        let rsw_val = f64::from(rsw_t.clone().into_scalar::<f32>());
        term = term + rsw_t * params.rsw_lambda;
        let mut gcr_val = 0.0;
        if let Some((ia, ib)) = corr {
            let g = gcr(oa.clone(), ob.clone(), ia.clone(), ib.clone());
            gcr_val = f64::from(g.clone().into_scalar::<f32>());
            term = term + g * params.gcr_alpha;
        }
        let top1 = to_vec(ga.clone().max())?.first().copied().unwrap_or(0.0);
        sums.objective += scored.objective;
        sums.score += scored.score;
        sums.rsw += rsw_val;
        sums.top1 += f64::from(top1);
        sums.gcr += gcr_val;
        sums.transitions += 1;
        terms.push(term);
    }
    let mut loss = Tensor::cat(terms, 0).mean();
    if params.goal_weight > 0.0 {
        // One frame at the goal (the demo's last `goal_share`), drawn per step.
        let n = p.frames.len();
        let tail = ((n as f64 * params.goal_share).ceil() as usize).clamp(1, n);
        let tg = n - 1 - rngs.goal.random_range(0..tail);
        let frame = &p.frames[tg];
        let tape = &mut tapes[frames.len()];
        let b = graph
            .forward(&frame.tensors, &frame.positions, tape)
            .map_err(taped)?;
        let g = softmax(b, 0);
        // The goal term weighs the plain error norms whatever the score compares.
        let norms = float_tensor(&p.frames[tg].norms, device);
        let scale = 1.0 / f64::from(norms.clone().mean().into_scalar::<f32>()).max(1e-9);
        loss = loss + (g * norms).sum() * (params.goal_weight * scale);
    }
    let loss_val = f64::from(loss.clone().into_scalar::<f32>());
    if !loss_val.is_finite() {
        return Err(at.non_finite());
    }
    sums.loss += loss_val * len as f64;
    let used = frames.len() + usize::from(params.goal_weight > 0.0);
    let grads = graph
        .backward(&model, &loss.backward(), &tapes[..used])
        .map_err(taped)?;
    let model = optim.step(params.learning_rate, model, grads);
    Ok((model, optim, loss_val))
}
