//! The CoVGS-IL loop (thesis 6.4.5, Algorithm 4) over VGS-IL's own pieces: the pooled demos
//! prepared by [`crate::vgsil`], its epochs of shuffled windows, its step (the `N1` steps),
//! its checkpoint layout and curves; between rounds of `N1` steps, `T_sim` (a copy of the
//! weights) takes `N2` similarity steps and `theta` moves by the momentum update.

use burn::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::Tensor;
use geotask_taskfn::{TaskFnConfig, TaskFnModel, burn, save_weights, write_atomic};
use rand_chacha::ChaCha8Rng;

use super::CovgsParams;
use super::similarity::{FrameAt, cosine, momentum_update, phase_pairs, weighted_embedding};
use crate::data::Demo;
use crate::error::{Error, Result, io_err};
use crate::vgsil::VgsIlParams;
use crate::vgsil::{
    CheckpointState, EpochHook, EpochStats, Epochs, Prepared, RunOptions, StepAt,
    canonical_optimizer_bytes, check_resumable, epoch_rng, latest_checkpoint,
    load_checkpoint_parts, load_optimizer, prepare_demos, run_epochs, start, write_checkpoint,
};

/// One object's demos as `(index into the pooled demos, frames)`.
type ObjectDemos = Vec<(usize, usize)>;

/// The similarity optimiser's state in a checkpoint.
const SIM_OPTIM_FILE: &str = "optim-sim.bpk";
/// The salt of the similarity phase's stream of an epoch ([`epoch_rng`]; VGS-IL's are 1-4).
const SIM_SALT: u64 = 5;
/// The salt of the run's fixed probe pairs ([`CovgsEpochStats::similarity`]).
const PROBE_SALT: u64 = 6;
/// Phase pairs of the per-epoch similarity probe.
pub const PROBE_PAIRS: usize = 16;

/// One CoVGS-IL epoch: VGS-IL's statistics and the similarity phase's.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CovgsEpochStats {
    /// The `N1` steps' statistics (as a VGS-IL epoch's).
    #[serde(flatten)]
    pub vgsil: EpochStats,
    /// Mean similarity loss `1 - cos(z~_a, z~_b)` of the epoch's similarity steps (on
    /// `T_sim`, before each step; 0 without any).
    pub sim_loss: f64,
    /// Mean cosine similarity `cos(z~_a, z~_b)` under `theta` at the end of the epoch (what
    /// the trained network gives) over a fixed set of [`PROBE_PAIRS`] phase pairs drawn once
    /// per run from the seed: comparable from epoch to epoch, with or without a similarity
    /// phase.
    pub similarity: f64,
    /// Similarity steps taken in the epoch.
    pub sim_steps: usize,
}

/// What a CoVGS-IL training reports.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CovgsTrainReport {
    /// Objects trained on.
    pub objects: usize,
    /// Demos trained on, per object.
    pub demos: Vec<usize>,
    /// Epochs completed (including any before a resume).
    pub epochs: usize,
    /// VGS-IL optimiser steps taken.
    pub steps: usize,
    /// Similarity steps taken.
    pub sim_steps: usize,
    /// Momentum updates made (rounds).
    pub rounds: usize,
    /// Whether early stopping (on the VGS-IL objective) ended the run.
    pub stopped_early: bool,
    /// Epoch the run resumed after, if it did.
    pub resumed_after: Option<usize>,
    /// Per-epoch statistics.
    pub history: Vec<CovgsEpochStats>,
    /// Wall time of this invocation, seconds.
    pub wall_secs: f64,
}

/// A CoVGS-IL checkpoint's `state.json`: VGS-IL's, and the similarity phase's.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct CovgsState {
    vgsil: CheckpointState,
    covgs: CovgsParams,
    history: Vec<CovgsEpochStats>,
    sim_steps: usize,
    rounds: usize,
}

/// [`CovgsState`] as written, borrowing the running parts (the same JSON).
#[derive(serde::Serialize)]
struct CovgsStateRef<'a> {
    vgsil: &'a CheckpointState,
    covgs: &'a CovgsParams,
    history: &'a [CovgsEpochStats],
    sim_steps: usize,
    rounds: usize,
}

/// The similarity phase's running state.
struct Sim {
    optim: ModuleOptimizer,
    /// Whether `optim` has taken a step (an unstepped Adam has no state to save).
    stepped: bool,
    steps: usize,
    rounds: usize,
}

/// Fresh Adam with VGS-IL's clipping.
fn adam(params: &VgsIlParams) -> ModuleOptimizer {
    AdamConfig::new()
        .with_grad_clipping(Some(GradientClippingConfig::Norm(params.grad_clip_norm)))
        .init()
}

/// Checks the objects: at least two, each with demos, every frame of the run's feature
/// settings.
fn check_objects(objects: &[Vec<Demo>], config: &TaskFnConfig) -> Result<()> {
    if objects.len() < 2 {
        return Err(Error::TooFewObjects {
            found: objects.len(),
        });
    }
    for (object, demos) in objects.iter().enumerate() {
        if demos.is_empty() {
            return Err(Error::EmptyObject {
                object,
                source_name: format!("object {object}"),
            });
        }
        for demo in demos {
            if let Some(f) = demo
                .frames
                .iter()
                .find(|f| f.feature_settings != config.feature_settings)
            {
                return Err(Error::ObjectFeatures {
                    object,
                    demo: demo.name.clone(),
                    found: f.feature_settings,
                    expected: config.feature_settings,
                });
            }
        }
    }
    Ok(())
}

/// Trains one task function on the demos of several objects of a category by CoVGS-IL
/// (thesis 6.4, Algorithm 4); `objects[k]` holds object `k`'s demos. Writes the run into
/// `options.out` as [`crate::train`] does (the model, `checkpoint-N/` with also the similarity
/// optimiser's `optim-sim.bpk`, `latest`, `curves.csv` and `curves.png` with both losses).
///
/// An epoch is VGS-IL's over the pooled demos (every window of every demo once, shuffled);
/// after every `covgs.n1` of its steps, and after its last, a round: `T_sim` = a copy of the
/// weights takes `covgs.n2` Adam steps on `1 - mean cos(z~_a, z~_b)` over `covgs.sim_batch`
/// phase-paired frames of two different objects each ([`phase_pairs`]), then `theta <- beta
/// theta + (1 - beta) theta_sim`. VGS-IL's optimiser state continues across rounds, and so
/// does the similarity optimiser's (`T_sim` restarts from `theta` each round, its Adam
/// moments do not). Deterministic and bit-identical on resume as [`crate::train`] (every
/// draw seeded per epoch; both optimisers in the checkpoint).
pub fn train_covgs(
    objects: &[Vec<Demo>],
    config: TaskFnConfig,
    params: &VgsIlParams,
    covgs: &CovgsParams,
    options: &RunOptions,
) -> Result<CovgsTrainReport> {
    let started = std::time::Instant::now();
    params.validate()?;
    covgs.validate()?;
    config.validate()?;
    check_objects(objects, &config)?;
    if params.score == crate::vgsil::ScoreForm::Oracle {
        return Err(Error::Invalid {
            what: "CoVGS-IL",
            detail: "the oracle score is a VGS-IL diagnostic, not trained by CoVGS-IL".to_owned(),
        });
    }
    let device = options.device.autodiff();
    let out = &options.out;
    std::fs::create_dir_all(out).map_err(|e| io_err(out, e))?;
    let pooled: Vec<Demo> = objects.iter().flatten().cloned().collect();
    let data = prepare_demos(&config, params, &pooled, &device)?;
    // Object k's demos as (index into `data`, frames).
    let mut by_object = Vec::with_capacity(objects.len());
    let mut next = 0;
    for demos in objects {
        by_object.push(
            (next..next + demos.len())
                .map(|d| (d, data[d].frames.len()))
                .collect::<Vec<_>>(),
        );
        next += demos.len();
    }
    let probe_pairs = phase_pairs(
        &by_object,
        PROBE_PAIRS,
        &mut epoch_rng(params.seed, 0, PROBE_SALT),
    );
    let fresh = RunOptions {
        resume: false,
        ..options.clone()
    };
    let begun = start(&config, params, &fresh, &device)?;
    let mut model = begun.model;
    let mut optim = begun.optim;
    let mut sim = Sim {
        optim: adam(params),
        stepped: false,
        steps: 0,
        rounds: 0,
    };
    let mut state = CovgsState {
        vgsil: begun.state,
        covgs: covgs.clone(),
        history: Vec::new(),
        sim_steps: 0,
        rounds: 0,
    };
    let mut resumed_after = None;
    if options.resume
        && let Some(dir) = latest_checkpoint(out)?
    {
        let (m, o, s): (_, _, CovgsState) =
            load_checkpoint_parts(&dir, &config, &device, adam(params))?;
        check_resumable(&dir, &s.vgsil, &config, params)?;
        if &s.covgs != covgs {
            return Err(Error::Invalid {
                what: "resume",
                detail: format!(
                    "{}: the checkpoint's CoVGS-IL parameters differ from this run's",
                    dir.display()
                ),
            });
        }
        let sim_path = dir.join(SIM_OPTIM_FILE);
        if sim_path.exists() {
            sim.optim = load_optimizer(adam(params), &sim_path)?;
            sim.stepped = true;
        }
        (model, optim) = (m, o);
        sim.steps = s.sim_steps;
        sim.rounds = s.rounds;
        resumed_after = Some(s.vgsil.epochs_done);
        state = s;
    }

    let epochs = Epochs::new(&data, &config, params, &device, options);
    let mut hook = Rounds {
        params,
        covgs,
        data: &data,
        by_object: &by_object,
        probe_pairs: &probe_pairs,
        sim,
        history: state.history,
        sim_rng: None,
        sim_loss_sum: 0.0,
        sim_steps: 0,
    };
    let mut vgsil = state.vgsil;
    let (_, _, stopped_early) = run_epochs(&epochs, (model, optim), &mut vgsil, &mut hook)?;
    let sim = hook.sim;
    Ok(CovgsTrainReport {
        objects: objects.len(),
        demos: objects.iter().map(Vec::len).collect(),
        epochs: vgsil.epochs_done,
        steps: vgsil.steps,
        sim_steps: sim.steps,
        rounds: sim.rounds,
        stopped_early,
        resumed_after,
        history: hook.history,
        wall_secs: started.elapsed().as_secs_f64(),
    })
}

/// One round's similarity phase: `T_sim` = `theta`'s copy takes `covgs.n2` steps, each on
/// fresh phase pairs; returns `theta` after the momentum update and each step's loss (before
/// the step).
fn similarity_round(
    theta: TaskFnModel,
    params: &VgsIlParams,
    covgs: &CovgsParams,
    (data, by_object): (&[Prepared], &[ObjectDemos]),
    sim: &mut Sim,
    rng: &mut ChaCha8Rng,
    at: StepAt,
) -> Result<(TaskFnModel, Vec<f64>)> {
    let mut theta_sim = theta.clone();
    let mut losses = Vec::with_capacity(covgs.n2);
    for _ in 0..covgs.n2 {
        let pairs = phase_pairs(by_object, covgs.sim_batch, rng);
        let loss = similarity_loss(&theta_sim, data, &pairs)?;
        let value = f64::from(loss.clone().into_scalar::<f32>());
        if !value.is_finite() {
            return Err(at.non_finite());
        }
        losses.push(value);
        let grads = GradientsParams::from_grads(loss.backward(), &theta_sim);
        theta_sim = sim
            .optim
            .step(params.learning_rate * covgs.sim_weight, theta_sim, grads);
        sim.stepped = true;
        sim.steps += 1;
    }
    sim.rounds += 1;
    let blended = momentum_update(theta, &theta_sim, covgs.momentum)?;
    Ok((blended, losses))
}

/// `1 - mean cos(z~_a, z~_b)` over `pairs` (`[1]`, differentiable in `model`).
fn similarity_loss(
    model: &TaskFnModel,
    data: &[Prepared],
    pairs: &[(FrameAt, FrameAt)],
) -> Result<Tensor<1>> {
    let mut sims = Vec::with_capacity(pairs.len());
    for &((da, ta), (db, tb)) in pairs {
        let za = weighted_embedding(model, &data[da].frames[ta])?;
        let zb = weighted_embedding(model, &data[db].frames[tb])?;
        sims.push(cosine(za, zb));
    }
    if sims.is_empty() {
        return Err(Error::Invalid {
            what: "similarity step",
            detail: "no frame pairs of two objects".to_owned(),
        });
    }
    Ok(Tensor::cat(sims, 0).mean().neg() + 1.0)
}

/// Mean cosine similarity of `pairs`' task embeddings under `model` (0 without pairs).
fn mean_similarity(
    model: &TaskFnModel,
    data: &[Prepared],
    pairs: &[(FrameAt, FrameAt)],
) -> Result<f64> {
    if pairs.is_empty() {
        return Ok(0.0);
    }
    let loss = similarity_loss(model, data, pairs)?;
    Ok(1.0 - f64::from(loss.detach().into_scalar::<f32>()))
}

/// The checkpoint: VGS-IL's layout with the similarity optimiser's state beside.
fn save_covgs_checkpoint(
    out: &std::path::Path,
    model: &TaskFnModel,
    optim: &ModuleOptimizer,
    sim: &Sim,
    state: &CovgsStateRef<'_>,
) -> Result<()> {
    write_checkpoint(
        out,
        state.vgsil.epochs_done,
        |dir| {
            save_weights(model, &dir.join("model.bpk"))?;
            if sim.stepped {
                let path = dir.join(SIM_OPTIM_FILE);
                let bytes = canonical_optimizer_bytes(&sim.optim).map_err(|e| io_err(&path, e))?;
                write_atomic(&path, &bytes)?;
            }
            Ok(())
        },
        optim,
        state,
    )
}

/// CoVGS-IL's part of [`run_epochs`]: a similarity round after every `n1` VGS-IL steps and
/// after an epoch's last, the similarity statistics of each epoch, its checkpoint and curves.
struct Rounds<'a> {
    params: &'a VgsIlParams,
    covgs: &'a CovgsParams,
    data: &'a [Prepared],
    by_object: &'a [ObjectDemos],
    probe_pairs: &'a [(FrameAt, FrameAt)],
    sim: Sim,
    history: Vec<CovgsEpochStats>,
    /// The epoch's similarity stream (salt [`SIM_SALT`]).
    sim_rng: Option<ChaCha8Rng>,
    sim_loss_sum: f64,
    sim_steps: usize,
}

impl EpochHook for Rounds<'_> {
    fn begin_epoch(&mut self, epoch: usize) {
        self.sim_rng = Some(epoch_rng(self.params.seed, epoch, SIM_SALT));
        (self.sim_loss_sum, self.sim_steps) = (0.0, 0);
    }

    fn after_step(
        &mut self,
        model: TaskFnModel,
        step: usize,
        steps: usize,
        at: StepAt,
    ) -> Result<TaskFnModel> {
        let round_ends = (step + 1).is_multiple_of(self.covgs.n1) || step + 1 == steps;
        if !(round_ends && self.covgs.n2 > 0) {
            return Ok(model);
        }
        let rng = self
            .sim_rng
            .get_or_insert_with(|| epoch_rng(self.params.seed, at.epoch, SIM_SALT));
        let (blended, losses) = similarity_round(
            model,
            self.params,
            self.covgs,
            (self.data, self.by_object),
            &mut self.sim,
            rng,
            at,
        )?;
        self.sim_loss_sum += losses.iter().sum::<f64>();
        self.sim_steps += losses.len();
        Ok(blended)
    }

    fn end_epoch(
        &mut self,
        model: &TaskFnModel,
        stats: &EpochStats,
        _state: &CheckpointState,
    ) -> Result<String> {
        let similarity = mean_similarity(model, self.data, self.probe_pairs)?;
        let stats = CovgsEpochStats {
            vgsil: stats.clone(),
            sim_loss: if self.sim_steps > 0 {
                self.sim_loss_sum / self.sim_steps as f64
            } else {
                0.0
            },
            similarity,
            sim_steps: self.sim_steps,
        };
        let message = format!(
            "objective {:.4} sim loss {:.4} similarity {:.3} top1 {:.3}",
            stats.vgsil.objective, stats.sim_loss, stats.similarity, stats.vgsil.top1_weight
        );
        self.history.push(stats);
        Ok(message)
    }

    fn save(
        &self,
        out: &std::path::Path,
        model: &TaskFnModel,
        optim: &ModuleOptimizer,
        state: &CheckpointState,
    ) -> Result<()> {
        let state = CovgsStateRef {
            vgsil: state,
            covgs: self.covgs,
            history: &self.history,
            sim_steps: self.sim.steps,
            rounds: self.sim.rounds,
        };
        save_covgs_checkpoint(out, model, optim, &self.sim, &state)
    }

    fn curves(&self, out: &std::path::Path, _state: &CheckpointState) -> Result<()> {
        crate::curves::write_covgs_curves(out, &self.history)
    }
}
