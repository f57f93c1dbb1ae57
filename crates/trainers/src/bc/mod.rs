//! Behaviour cloning, thesis 7.3's baseline: a four-layer CNN (`geotask_taskfn::bc`) regresses
//! the robot's joint values (or velocities, [`BcTarget`]) from its camera image, trained
//! supervised on the image / joint pairs of kinesthetic demos (docs/LEARNING.md, "Behaviour
//! cloning"). The closed loop runs it in `geotask_system::baseline`.
//!
//! Files: `params` ([`BcTrainConfig`], [`BcTarget`], [`BcRunConfig`]), `train` (the loop;
//! its checkpoints and resume are the crate's `epochs`, shared with the pixel trainer), `run`
//! (feature `io`: kinesthetic videos -> a run directory, through the crate's `demo_run`).

mod params;
#[cfg(feature = "io")]
mod run;
#[cfg(test)]
mod tests;
mod train;

pub use params::{BC_RUN_VERSION, BcRunConfig, BcTarget, BcTrainConfig};
#[cfg(feature = "io")]
pub use run::{BcRunReport, JointTrajectory, load_bc_demo, load_joint_trajectory, train_bc_run};
pub use train::{BcDemo, BcEpochStats, BcOptions, BcTrainReport, train_bc};
