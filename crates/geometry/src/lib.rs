//! geotask-geometry: the geometry every other geotask crate speaks (thesis Ch. 2, 4, 5.4, 7.2.4).
//!
//! - [`coords`]: normalised image coordinates (eq. 7.1), homogeneous points and lines.
//! - [`constraint`]: the point-to-point, point-to-line and line-to-line-parallel constraints,
//!   each with a dimension and a signed error, and [`Task`], a conjunction that stacks them.
//! - [`prior`]: the derivation of each constraint type's graph prior (5.4.1) from its grouping.
//! - [`admissible`]: every candidate instance of a constraint type in a frame (5.4.3).
//! - [`coverage`]: the Chapter 4 statistics (Cohen's kappa, the coverage z-test).
//!
//! The crate does no I/O, allocates nothing per instance, never returns NaN (degenerate or
//! non-finite input is a typed [`Error`]), and knows nothing of images, networks or robots.
//!
//! ```
//! use geotask_geometry::{Constraint, ConstraintKind, ImageSize, Task, prior};
//!
//! let size = ImageSize::new(640, 480)?;
//! let face = size.normalise(300.0, 200.0)?;
//! let nail = size.normalise(340.0, 230.0)?;
//! let handle = [size.normalise(100.0, 100.0)?, size.normalise(200.0, 110.0)?];
//! let shaft = [size.normalise(400.0, 100.0)?, size.normalise(410.0, 300.0)?];
//! // Hammering: hammer face onto nail head (PP) and the face edge parallel to the shaft (LL).
//! let task = Task::new(vec![
//!     Constraint::Pp { a: face, b: nail },
//!     Constraint::Ll { first: handle, second: shaft },
//! ]);
//! assert_eq!(task.dim(), 3);
//! let error = task.error()?;
//! assert!((error[0] - 0.125).abs() < 1e-12);
//! // The LL prior is derived, not tabulated: each endpoint joins both ends of the other line.
//! assert_eq!(prior(ConstraintKind::LineToLine)?.edges(), [[0, 2], [0, 3], [1, 2], [1, 3]]);
//! # Ok::<(), geotask_geometry::Error>(())
//! ```

pub mod admissible;
pub mod constraint;
pub mod coords;
pub mod coverage;
mod error;
pub mod prior;

pub use admissible::{AdmissibleParams, AdmissibleSpace, Node, Segment, instance_count};
pub use constraint::{Constraint, ConstraintKind, PlForm, Task, ll_error, pl_error, pp_error};
pub use coords::{ImageSize, Line, Point};
pub use error::{Error, Result};
pub use prior::{FeatureKind, Graph, Grouping, derive, prior, prior_of};
