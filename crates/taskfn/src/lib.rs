//! geotask-taskfn: the graph-structured task function `T_k = U_k . E_k` of thesis Chapter 5
//! (DECISIONS §11), in burn 0.22 on a CPU backend chosen at run time ([`DeviceChoice`]).
//!
//! For one frame and one constraint type `k`:
//! 1. the admissible space (geometry crate) lists every candidate instance, and the graph
//!    prior of `k` (derived there, not tabulated here) gives the message-passing graph;
//! 2. the node encoder `phi` ([`EncoderKind`]: a small CNN over the 20x20 patch, or a linear
//!    map of BRIEF bits / a SIFT-style descriptor) runs **once per feature node**, and every
//!    instance gathers its nodes' codes;
//! 3. K layers of message passing (`M(h_u, h_v)` from each neighbour, summed, GRU update),
//!    then a sum readout give the embedding `z_j`; the selector gives `b_j`;
//! 4. `g_j = softmax_j(b_j)` over the frame's instances; the top-p are the selected constraints.
//!
//! The Chapter 3 pixel task function (thesis 3.4.1, Fig. 3.2: the modular difference of two
//! frames through a CNN to `Delta z in [-1, 1]^d`) is [`pixel`], with [`PixelTaskFunction`]
//! for inference.
//!
//! All instances of a frame are one batch. Sizes live in [`TaskFnConfig`] (a burn
//! `#[derive(Config)]`), saved as `config.json` beside the burnpack weights; a model refuses
//! features whose settings hash differs from the one it was trained on.
//!
//! ```
//! use geotask_geometry::{ConstraintKind, Point};
//! use geotask_taskfn::{DeviceChoice, EncoderKind, FrameInput, NodeRows, TaskFnConfig, TaskFunction};
//!
//! let config = TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Sift, 8, 42)
//!     .with_hidden(8)
//!     .with_layers(2);
//! let f = TaskFunction::new(config, 7, DeviceChoice::Ndarray.device())?;
//! let points: Vec<Point> = (0..4).map(|i| Point::new(0.1 * i as f64, -0.2).unwrap()).collect();
//! let frame = FrameInput {
//!     feature_settings: 42,
//!     points,
//!     segments: vec![],
//!     rows: NodeRows { dim: 8, values: (0..32).map(|v| (v % 5) as f32 / 5.0).collect() },
//! };
//! let ranking = f.rank(&frame)?;
//! assert_eq!(ranking.instances.len(), 6); // C(4, 2) point pairs
//! let total: f32 = ranking.instances.iter().map(|i| i.g).sum();
//! assert!((total - 1.0).abs() < 1e-5);
//! // Features computed with other settings are refused.
//! assert!(f.rank(&FrameInput { feature_settings: 1, ..frame }).is_err());
//! # Ok::<(), geotask_taskfn::Error>(())
//! ```

pub mod bc;
mod config;
mod device;
mod error;
pub mod export;
mod function;
mod fused;
mod gemm;
pub mod model;
pub mod pixel;
mod tape;

pub use bc::{BcConfig, BcModel, BcRegressor};
pub use config::{EncoderKind, PatchNorm, TaskFnConfig};
pub use device::DeviceChoice;
pub use error::{Error, Result};
pub use function::{
    CONFIG_FILE, FrameInput, NodeRows, PreparedFrame, RankedInstance, Ranking, TaskFunction,
    WEIGHTS_FILE, load_config, load_weights, prepare, save_model, save_weights, to_vec,
    write_atomic,
};
pub use model::{FrameOutput, FrameTensors, TaskFnModel};
pub use pixel::{PixelConfig, PixelModel, PixelTaskFunction, modular_difference};
pub use tape::{GraphStep, Tape};

/// Re-export of the burn crate this one is built with (pinned `=0.22.1`).
pub use burn;
