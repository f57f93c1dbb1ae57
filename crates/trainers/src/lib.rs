//! geotask-trainers: learning the graph task function from the temporal order of a
//! demonstration (thesis Ch. 3 and 5, Appendix B; DECISIONS §13-§20).
//!
//! - [`inmaxent`]: the InMaxEnt-IRL objective `r_t - log Z_t` with a Monte-Carlo partition
//!   function (corrected eq. 3.9 gradient) and the exact closed form; `sigma0` or a
//!   confidence level `alpha`.
//! - [`covgs`]: CoVGS-IL (Ch. 6, Algorithm 4): one task function for a category of objects,
//!   VGS-IL steps alternating with steps raising the cross-object similarity of the task
//!   embeddings, joined by a momentum update.
//! - [`vgsil`]: the VGS-IL score (weighted error *norms*, corrected sign), RSW and GCR, and the
//!   training loop with checkpoints, `--resume`, early stopping and curves.
//! - [`data`]: demos with frame-to-frame matches and the instance correspondences of GCR.
//! - [`cache`]: per-frame features (features crate) turned into task-function input, cached
//!   under a hash of the feature settings.
//! - `run` (feature `io`): one training run, typed — `RunConfig` (`run.json`, versioned),
//!   `RunDir` (every file of a run directory), `train_run` (demo videos -> trained run) and
//!   the presets of the documented figures.
//! - `overlay` (feature `io`): the top-5 instances of a frame drawn on it (Fig. 5.12).
//! - [`pixel`]: InMaxEnt-IRL of the Chapter 3 pixel task function (Algorithm 1), with the
//!   reversed-pair negatives that keep its objective from being degenerate.
//! - `epochs`: the epoch loop's bookkeeping the pixel and behaviour-cloning trainers share
//!   ([`LoopOptions`], checkpoints, `--resume`); `demo_run` (feature `io`): their runs from
//!   demo videos (`DemoRunReport`).
//! - [`synthetic`]: a demo where one pair of points approaches while others wander; frames
//!   of a bright square moving towards a target (the pixel trainer's test).
//!
//! ```
//! use geotask_trainers::InMaxEnt;
//!
//! let f = InMaxEnt::default(); // sigma0 = 0.55 on [-1, 1]
//! let o = f.closed_form(0.3)?;
//! assert!(o.grad > 0.0); // a higher observed score always raises the objective
//! // Without truncation the objective is the constant -sigma0^2/2 (Appendix B.1.1).
//! let free = InMaxEnt::new(0.55, f64::NEG_INFINITY, f64::INFINITY)?;
//! assert!((free.closed_form(0.3)?.value + 0.55 * 0.55 / 2.0).abs() < 1e-12);
//! # Ok::<(), geotask_trainers::Error>(())
//! ```

pub mod bc;
#[cfg(feature = "io")]
pub mod cache;
pub mod covgs;
pub mod curves;
pub mod data;
#[cfg(feature = "io")]
mod demo_run;
mod epochs;
mod error;
pub mod inmaxent;
#[cfg(feature = "io")]
pub mod overlay;
pub mod pixel;
mod progress;
#[cfg(feature = "io")]
pub mod run;
pub mod synthetic;
pub mod vgsil;
#[cfg(feature = "io")]
pub mod video;

pub use data::{Demo, FrameMatches, corresponding_instances};
#[cfg(feature = "io")]
pub use demo_run::DemoRunReport;
pub use epochs::LoopOptions;
pub use error::{Error, Result};
pub use inmaxent::{InMaxEnt, Objective, PartitionEstimator, sigma0_from_confidence};
pub use vgsil::{EpochStats, RunOptions, TrainReport, VgsIlParams, selection_objective, train};
