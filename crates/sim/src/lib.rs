//! geotask-sim: the simulated world of the thesis's experiments.
//!
//! (crate docs are completed below once the scene API exists)

pub mod camera;
pub mod error;
pub mod mesh;
pub mod raster;
pub mod texture;

pub use error::{Error, Result};
