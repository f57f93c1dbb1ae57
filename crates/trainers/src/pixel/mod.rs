//! InMaxEnt-IRL of the pixel task function (thesis 3.3-3.4, Algorithm 1, Fig. 3.2): the
//! network of `geotask_taskfn::pixel` trained on every consecutive ordered frame pair
//! `(o_t, o_{t+1})` of the demos to maximise `L_t = r_t - log Z_t`.
//!
//! The thesis's form is degenerate (the demo's transitions alone are maximised by a constant
//! `+1`); [`Negatives`] adds the reversed (and still) pairs, docs/LEARNING.md, "The pixel
//! task function (Chapter 3)".
//!
//! Files: `params` ([`PixelTrainConfig`], [`Negatives`], [`PixelRunConfig`], [`Algo`]),
//! `train` (the loop; its checkpoints and resume are the crate's `epochs`, shared with the
//! behaviour-cloning trainer), `run` (feature `io`: demo videos -> a run directory, through
//! the crate's `demo_run`).

mod params;
#[cfg(feature = "io")]
mod run;
#[cfg(test)]
mod tests;
mod train;

pub use params::{Algo, Negatives, PIXEL_RUN_VERSION, PixelRunConfig, PixelTrainConfig};
#[cfg(feature = "io")]
pub use run::{PixelRunReport, load_pixel_demo, train_pixel_run};
pub use train::{PixelDemo, PixelEpochStats, PixelOptions, PixelTrainReport, train_pixel};
