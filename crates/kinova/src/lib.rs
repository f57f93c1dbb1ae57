//! The Kinova Gen3 7-DoF arm of Chapter 7 (docs/DECISIONS.md §31): a URDF-loaded serial chain with
//! forward kinematics of every link, the geometric Jacobian, manipulability and condition
//! number, damped-least-squares inverse kinematics with joint limits and seeded restarts, a
//! deterministic joint-velocity-controlled simulated arm, and a capsule visual model.
//!
//! Frames are named `target_from_source` (`base_from_effector` maps effector coordinates to
//! base coordinates); angles are radians, lengths metres, speeds rad/s.
//!
//! ```
//! use geotask_kinova::{condition_number, gen3};
//!
//! let chain = gen3()?; // base_link -> EndEffector_Link, 7 joints
//! let q = [0.0, 0.3, 0.0, 1.2, 0.0, 0.8, 0.0];
//! let base_from_effector = chain.base_from_effector(&q)?;
//! let jacobian = chain.jacobian(&q)?; // 6 x 7, base frame, linear rows first
//! assert_eq!(jacobian.shape(), (6, 7));
//! assert!(condition_number(&jacobian).is_finite());
//! assert!(base_from_effector.translation.vector.norm() < 1.3);
//!
//! // A bad configuration is a typed error naming the joint, never a NaN pose.
//! let err = chain.forward(&[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap_err();
//! assert!(err.to_string().contains("Actuator2"));
//! # Ok::<(), geotask_kinova::Error>(())
//! ```

mod chain;
mod error;
mod gen3;
mod ik;
mod pose;
mod sim;
mod urdf;
mod visual;

pub use chain::{Chain, Frame, Inertial, Joint, JointKind, condition_number, manipulability};
pub use error::{Error, Result};
pub use gen3::{
    GEN3_BASE_LINK, GEN3_DOF, GEN3_LINK_RADII_M, GEN3_SPEED_LIMIT_RAD_PER_SEC, GEN3_TIP_LINK,
    GEN3_URDF, GEN3_ZERO_EFFECTOR_POSITION_M, Gen3, gen3, gen3_visual_model,
};
pub use ik::{IkConfig, IkSolution, IkTarget};
pub use pose::{ROTATION_TOLERANCE, rotation_from_values, rotation_rows};
pub use sim::{SimArm, SimArmConfig, SpeedLimitMode, StepReport};
pub use urdf::ChainSpec;
pub use visual::{LinkVisual, Shape, VisualModel};
