//! geotask-uvs: uncalibrated visual servoing (thesis 3.4.2, 7.2.4; DECISIONS §27-§29).
//!
//! The controller maps a stacked geometric error in the image to joint velocities without a
//! camera or robot model: it estimates the image Jacobian by exploratory motions of the chosen
//! joints (eq. 7.6), commands `q_dot = -lambda J^+ E` with an SVD-damped pseudo-inverse
//! (eq. 7.5), refines `J` by Broyden updates (eq. 7.7), and re-estimates it when the condition
//! number passes a bound, the error keeps growing, or a joint limit is near (Algorithm 2). The
//! Chapter 3 mode maximises a task-relevance vector instead (`q_dot = J^+ r_max`, eq. 3.10).
//! Every command passes a safety layer: speeds scaled into the limits, positions never crossed,
//! zero velocity when features are lost, a stop when the error diverges, never a non-finite
//! value. [`ibvs`] holds the calibrated reference (classical interaction matrices).
//!
//! The crate does no I/O and knows no camera, robot model, simulator or network.
//!
//! ```
//! use geotask_uvs::{ArmLimits, Observation, UvsController, UvsParams};
//!
//! // A toy plant: the error is a fixed linear map of two joints, e = A (q - q_goal).
//! let a = [[0.8, 0.1], [-0.2, 0.6]];
//! let limits = ArmLimits::new(vec![None, Some([-2.0, 2.0])], vec![0.87, 0.87])?;
//! let mut ctl = UvsController::new(UvsParams::new(vec![0, 1]), limits)?;
//! let mut q = [0.3, -0.2];
//! for _ in 0..400 {
//!     let e = [a[0][0] * q[0] + a[0][1] * q[1], a[1][0] * q[0] + a[1][1] * q[1]];
//!     let cmd = ctl.step(Observation { q_rad: &q, value: Some(&e) })?;
//!     for j in 0..2 {
//!         q[j] += cmd.q_dot_rad_per_sec[j] / 30.0;
//!     }
//! }
//! assert!(q[0].abs() < 1e-3 && q[1].abs() < 1e-3);
//! # Ok::<(), geotask_uvs::Error>(())
//! ```

pub mod controller;
mod error;
pub mod ibvs;
pub mod linalg;
pub mod params;
mod settle;

pub use controller::{
    Command, Event, Mode, Observation, ReestimationReason, StopReason, Telemetry, UvsController,
    limit_command,
};
pub use error::{Error, Result};
pub use params::{ArmLimits, Gain, Objective, UvsParams};
