//! geotask-system: the closed loop that `cargo xtask servo` drives (DECISIONS §25-§29).
//!
//! Per control step at 30 Hz: the simulator renders the camera image for the simulated Gen3's
//! joint state; a feature provider ([`provider`]) turns it into the image points of the task's
//! constraints; the geometry crate stacks their errors; the UVS controller turns the error into
//! joint velocities; the simulated arm integrates them at 1 kHz. [`servo`] runs trials and
//! judges success by the simulator's ground truth; [`plot`] draws the control curves of
//! Fig. 7.7 and [`log`] writes a run as MCAP for Foxglove. The thesis 7.3 baselines
//! (trajectory replay, behaviour cloning) run as policies in the same trials ([`baseline`]).
//!
//! The crate holds no algorithm of its own beyond wiring: geometry, control, kinematics and
//! rendering live in their crates. It is the only crate that sees both the simulator and the
//! controller, so the controller never learns the camera or robot model.
//!
//! ```no_run
//! use geotask_system::{provider::ProviderKind, servo::{ServoConfig, run}};
//! use geotask_sim::task::TaskName;
//! let mut config = ServoConfig::new(TaskName::Hammering, ProviderKind::Oracle);
//! config.trials = 1;
//! let report = run(&config, |_| Ok(()), |_| {})?;
//! println!("success rate {}", report.success_rate);
//! # Ok::<(), geotask_system::Error>(())
//! ```

pub mod baseline;
pub mod campaign;
pub mod device;
mod error;
pub mod faults;
pub mod learned;
pub mod log;
pub mod lstt;
pub mod pixel;
pub mod plot;
pub mod provider;
pub mod servo;
pub mod track;

pub use error::{Error, Result};
