//! VGS-IL (thesis 5.4.4–5.4.5): the weighted-error score, RSW and GCR as tensor
//! terms, and the training loop (Adam, seeded shuffling, gradient clipping, checkpoints,
//! `--resume`, early stopping, non-finite-loss handling, curves).
//!
//! Per transition `o_t -> o_{t+1}` of a demo:
//! - `err_t = beta * sum_j g_j ||E_j(t)||` (weights on the error *norms*);
//! - `r_t = 2 / (1 + exp(err_{t+1} - err_t)) - 1 = tanh((err_t - err_{t+1}) / 2)`, high when
//!   the weighted error falls (eq. 5.15 with its sign corrected);
//! - InMaxEnt-IRL: `L_t = r_t - log Z_t`, maximised; `dL/dr_t` comes from
//!   [`crate::InMaxEnt`] (Monte Carlo or closed form) and is back-propagated through `r_t` with
//!   the surrogate `-(dL/dr_t) r_t` (so the network's gradient is exactly `-dL/dtheta`);
//! - RSW: `lambda * (RSW_t + RSW_{t+1}) / 2`, `RSW = 1 - sum_{top-p} g_j`;
//! - GCR: `alpha_gcr * mean_{(j, j')} (b_j(t) - b_j'(t+1))^2` over corresponding instances
//!   ([`crate::corresponding_instances`]; instances without a correspondence get no term —
//!   the mean rather than the sum keeps the term's scale independent of the match count).
//!
//! The minimised loss of a step is the mean of those terms over a window of `batch`
//! consecutive transitions (each frame's forward pass is shared by its two transitions).
//!
//! The module's files: `params` (the parameters, their defaults and
//! validation), `prepare` (the demos as tensors, the epoch's windows), `terms` (the loss terms
//! as tensors), `score` (one function per [`ScoreForm`]), `probe` (the ground-truth
//! diagnostic of `train --probe`), `checkpoint` (checkpoints and `--resume`), `objective`
//! (what the objective pays a *given* selection: the diagnostics of `eval`), `train` (the
//! step and the run), `driver` (the epoch loop VGS-IL and CoVGS-IL share).

mod checkpoint;
mod driver;
mod objective;
mod params;
mod prepare;
mod probe;
mod score;
mod terms;
#[cfg(test)]
mod tests;
mod train;

pub use checkpoint::{CHECKPOINT_PREFIX, LATEST, latest_checkpoint};
pub(crate) use checkpoint::{
    CheckpointState, canonical_optimizer_bytes, check_resumable, load_checkpoint_parts,
    load_optimizer, write_checkpoint,
};
pub(crate) use driver::{EpochHook, Epochs, run_epochs};
pub use objective::{
    Objectives, demo_objectives, matched_selection_objective, selection_objective,
};
pub use params::{ErrorScale, ExpectedFit, ScoreForm, VgsIlParams};
pub(crate) use prepare::epoch_rng;
pub(crate) use prepare::{Prepared, prepare_demos};
pub use terms::{gcr, matched_score, rsw, score, top_indices, warm_admits, weighted_error};
pub use train::{EpochStats, RunOptions, TrainReport, train};
pub(crate) use train::{StepAt, start};
