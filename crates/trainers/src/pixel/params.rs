//! The pixel trainer's parameters ([`PixelTrainConfig`], [`Negatives`]), the run's
//! configuration saved as `run.json` ([`PixelRunConfig`]) and the run's algorithm ([`Algo`]).

use geotask_taskfn::PixelConfig;

use crate::epochs::check_loop_params;
use crate::error::{Error, Result};
use crate::inmaxent::{InMaxEnt, PartitionEstimator};

/// The version of a pixel run's `run.json` this build writes (and the newest it reads).
pub const PIXEL_RUN_VERSION: u32 = 1;

/// Which algorithm trained a run: the `algo` field of its `run.json` (absent: `vgs-il`, every
/// graph run written before the field existed).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Algo {
    /// VGS-IL on the graph task function (thesis Ch. 5).
    #[default]
    #[serde(rename = "vgs-il")]
    #[cfg_attr(feature = "clap", value(name = "vgs-il"))]
    VgsIl,
    /// InMaxEnt-IRL on the pixel task function (thesis Ch. 3, Algorithm 1).
    #[serde(rename = "inmaxent-pixel")]
    #[cfg_attr(feature = "clap", value(name = "inmaxent-pixel"))]
    InMaxEntPixel,
    /// Behaviour cloning: image -> joint values, supervised on kinesthetic demos (thesis
    /// 7.3's baseline, [`crate::bc`]).
    #[serde(rename = "bc")]
    #[cfg_attr(feature = "clap", value(name = "bc"))]
    Bc,
    /// CoVGS-IL on the graph task function: one task function for a category of objects,
    /// trained on one directory of demos per object (thesis Ch. 6, Algorithm 4,
    /// [`crate::covgs`]). Its run is a graph run: every loader of VGS-IL runs reads it.
    #[serde(rename = "covgs-il")]
    #[cfg_attr(feature = "clap", value(name = "covgs-il"))]
    CovgsIl,
}

impl Algo {
    /// The name as in `run.json` and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::VgsIl => "vgs-il",
            Self::InMaxEntPixel => "inmaxent-pixel",
            Self::Bc => "bc",
            Self::CovgsIl => "covgs-il",
        }
    }

    /// Whether the run is a graph task function's (`config.json` + `model.bpk`): VGS-IL's or
    /// CoVGS-IL's.
    pub fn is_graph(self) -> bool {
        matches!(self, Self::VgsIl | Self::CovgsIl)
    }
}

/// What the trainer presents besides the demo's own transitions `(o_t, o_{t+1})`.
///
/// With the demo's transitions alone (`none`, the thesis's Algorithm 1) on the thesis's plain
/// network the objective is degenerate: `dL/dr > 0` on the whole bounded range, so a network
/// that outputs `+1` for every input maximises it, and nothing in the data asks the score to
/// tell an approach from a retreat. `reversed` also presents each transition time-reversed,
/// `(o_{t+1}, o_t)`, a transition the demonstrator did not make, and maximises the same
/// InMaxEnt objective of `-r` on it; `reversed-still` adds the still pair `(o_t, o_t)` (an
/// all-zero difference) with the squared score `r^2` as its loss.
///
/// Measured (docs/LEARNING.md, "The pixel task function"): on the plain network neither
/// negative option is reliable (`L` is convex in `r`, so while the network cannot tell a
/// pair from its reversal both scores drift together, to `+1` or `-1` by the seed, under
/// `reversed`; `reversed-still` pins that drift but its approach score changes sign with the
/// learning rate and on held-out demos); the
/// antisymmetric network ([`geotask_taskfn::PixelConfig::antisymmetric`], the default) makes
/// the reversed pair's score the negation of the demo's, so there `reversed` only repeats
/// every sample's gradient. Hence the default `none`: with the default network it is the
/// thesis's objective and no longer degenerate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Negatives {
    /// Only the demo's transitions (the thesis's form).
    #[default]
    #[cfg_attr(feature = "clap", value(name = "none"))]
    None,
    /// Also each transition reversed, its score pushed down.
    #[cfg_attr(feature = "clap", value(name = "reversed"))]
    Reversed,
    /// `reversed` and the still pair pulled to a zero score.
    #[cfg_attr(feature = "clap", value(name = "reversed-still"))]
    ReversedStill,
}

impl Negatives {
    /// The name as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Reversed => "reversed",
            Self::ReversedStill => "reversed-still",
        }
    }
}

/// InMaxEnt-IRL on the pixel task function (thesis 3.3, Algorithm 1). Defaults and why:
/// - `epochs` 20, `learning_rate` 3e-3 (the graph trainer's, so `train --epochs --lr` default
///   alike for both algorithms), `batch` 32: the synthetic approach test separates approach
///   from retreat within them (docs/LEARNING.md, "The pixel task function");
/// - `sigma0` 0.55: the thesis's (`alpha = 0.9` maps to it, [`crate::sigma0_from_confidence`]);
/// - `estimator` Monte Carlo, 64 samples: the thesis's estimator, as VGS-IL's default;
/// - `negatives` [`Negatives::None`] (why: [`Negatives`]);
/// - `seed` 0 (shuffling and Monte-Carlo draws, seeded per epoch; the weights' seed is
///   [`PixelConfig::seed`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PixelTrainConfig {
    /// Epochs (passes over every sample).
    pub epochs: usize,
    /// Adam's learning rate.
    pub learning_rate: f64,
    /// Samples (transitions) per optimiser step.
    pub batch: usize,
    /// The human factor `sigma0` of the truncated normal.
    pub sigma0: f64,
    /// How `Z_t` is estimated.
    pub estimator: PartitionEstimator,
    /// Seed of the shuffling and the Monte-Carlo draws.
    pub seed: u64,
    /// What is presented besides the demo's transitions.
    pub negatives: Negatives,
}

impl Default for PixelTrainConfig {
    fn default() -> Self {
        Self {
            epochs: 20,
            learning_rate: 3e-3,
            batch: 32,
            sigma0: 0.55,
            estimator: PartitionEstimator::MonteCarlo { samples: 64 },
            seed: 0,
            negatives: Negatives::default(),
        }
    }
}

impl PixelTrainConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<()> {
        check_loop_params(self.epochs, self.learning_rate, self.batch)?;
        if let PartitionEstimator::MonteCarlo { samples } = self.estimator
            && !(1..=1_000_000).contains(&samples)
        {
            return Err(Error::OutOfRange {
                field: "samples",
                value: samples as f64,
                expected: "1..=1000000",
            });
        }
        self.objective().map(|_| ())
    }

    /// The InMaxEnt objective on `[-1, 1]` with this `sigma0`.
    pub fn objective(&self) -> Result<InMaxEnt> {
        InMaxEnt::new(self.sigma0, -1.0, 1.0)
    }
}

/// A pixel run's `run.json`: the algorithm ([`Algo::InMaxEntPixel`]), the network's sizes and
/// the training parameters. A graph run's `run.json` has no `algo` field.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PixelRunConfig {
    /// The format version ([`PIXEL_RUN_VERSION`]).
    pub version: u32,
    /// Always [`Algo::InMaxEntPixel`].
    pub algo: Algo,
    /// The network.
    pub model: PixelConfig,
    /// The training.
    pub training: PixelTrainConfig,
}

impl Default for PixelRunConfig {
    fn default() -> Self {
        Self::new(PixelConfig::default(), PixelTrainConfig::default())
    }
}

impl PixelRunConfig {
    /// A run of `model` trained by `training`.
    pub fn new(model: PixelConfig, training: PixelTrainConfig) -> Self {
        Self {
            version: PIXEL_RUN_VERSION,
            algo: Algo::InMaxEntPixel,
            model,
            training,
        }
    }

    /// Checks the algorithm, the network and the training parameters.
    pub fn validate(&self) -> Result<()> {
        if self.algo != Algo::InMaxEntPixel {
            return Err(Error::Invalid {
                what: "pixel run config",
                detail: format!("algo {}, expected inmaxent-pixel", self.algo.name()),
            });
        }
        self.model.validate()?;
        self.training.validate()
    }
}
