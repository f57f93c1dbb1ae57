//! CoVGS-IL (thesis Ch. 6, 6.4, Algorithm 4; docs/DECISIONS.md §21): one task function for a
//! category of objects, trained jointly on the demos of several of them.
//!
//! Algorithm 4 alternates, in rounds, `N1` VGS-IL steps of `T_k` (the "temporal-frame-orders"
//! loss of eq. 5.18 with RSW and GCR: [`crate::vgsil`]'s step unchanged, on windows of the
//! pooled demos of every object) with a similarity phase: the weights are copied to `T_sim`,
//! which takes `N2` steps maximising the cosine similarity (eq. 6.3-6.4) of the
//! softmax-weighted task embeddings `z~ = sum_j g_j z_j` (eq. 6.5-6.6) of two frames of
//! *different* objects; then `theta <- beta theta + (1 - beta) theta_sim`. What the thesis
//! leaves open and geotask decides (DECISIONS §21): a "step" is one optimiser step (a VGS-IL
//! window of `batch` transitions; a batch of `sim_batch` frame pairs), the frames of a pair
//! are at the same *normalised task phase* `t / (n - 1)` of their demos (the thesis pairs
//! "images showing the same task"), rounds run inside VGS-IL's epochs (checkpoints and
//! `--resume` at epoch ends, as VGS-IL's), and both phases use Adam (`T_sim`'s at
//! `sim_weight` times VGS-IL's learning rate; its moments carried across rounds).
//!
//! Files: `params` ([`CovgsParams`]), `similarity` (the pairing, `z~`, the cosine, the
//! momentum update), `train` (the loop), `run` (feature `io`: the run from one directory of
//! videos per object).

mod params;
#[cfg(feature = "io")]
mod run;
mod similarity;
#[cfg(test)]
mod tests;
mod train;

pub use params::CovgsParams;
#[cfg(feature = "io")]
pub use run::{COVGS_RUN_VERSION, CovgsRunConfig, CovgsRunReport, train_covgs_run};
pub use similarity::{
    FrameAt, cosine, momentum_update, phase_pairs, task_embedding, weighted_embedding,
};
pub use train::{CovgsEpochStats, CovgsTrainReport, PROBE_PAIRS, train_covgs};
