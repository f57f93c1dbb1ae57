//! The behaviour-cloning trainer's parameters ([`BcTrainConfig`]), what it regresses
//! ([`BcTarget`]) and the run's `run.json` ([`BcRunConfig`], `"algo": "bc"`).

use geotask_taskfn::BcConfig;

use crate::epochs::check_loop_params;
use crate::error::{Error, Result};
use crate::pixel::Algo;

/// The version of a behaviour-cloning run's `run.json` this build writes (and reads).
pub const BC_RUN_VERSION: u32 = 1;

/// What the network regresses from the frame at `t` of a demo (`h` =
/// [`BcTrainConfig::horizon_frames`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum BcTarget {
    /// The joint values `q_{t+h}` (rad): the thesis's "image to robot joint values". In the
    /// loop the arm is commanded towards them, to arrive in `h` frames.
    #[default]
    #[cfg_attr(feature = "clap", value(name = "position"))]
    Position,
    /// The joint velocities `(q_{t+h} - q_t) / (h dt)` (rad/s), sent as they are.
    #[cfg_attr(feature = "clap", value(name = "velocity"))]
    Velocity,
}

impl BcTarget {
    /// The name as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Position => "position",
            Self::Velocity => "velocity",
        }
    }
}

/// Supervised training of the behaviour-cloning network. Defaults and why:
/// - `epochs` 20, `learning_rate` 3e-3, `batch` 32: the other trainers' (so `train --epochs
///   --lr --batch` default alike for every algorithm); the synthetic test's held-out error
///   falls to an eighth of the constant predictor's within 12 epochs at 3e-3 (a seventh at
///   1e-3);
/// - `horizon_frames` 10 (1/3 s at 30 fps): with `h = 0` a frame's label is the joint values
///   *shown* in it, the network becomes a pose estimator, and commanding the arm towards
///   where it already is leaves it standing; `h` frames ahead is where the demonstrator took
///   the arm next (the action of the pair);
/// - `validation_demos` 1: the last demo is held out (whole, since a demo's frames are
///   nearly alike) and its error reported per epoch, beside the constant predictor's;
///   0 trains on every demo;
/// - `seed` 0 (shuffling; the weights' seed is [`BcConfig::seed`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcTrainConfig {
    /// Epochs (passes over every training pair).
    pub epochs: usize,
    /// Adam's learning rate.
    pub learning_rate: f64,
    /// Pairs per optimiser step.
    pub batch: usize,
    /// How many frames ahead the label is taken (0..=300).
    pub horizon_frames: usize,
    /// Demos held out for validation, the last ones (0: none).
    pub validation_demos: usize,
    /// Seed of the shuffling.
    pub seed: u64,
}

impl Default for BcTrainConfig {
    fn default() -> Self {
        Self {
            epochs: 20,
            learning_rate: 3e-3,
            batch: 32,
            horizon_frames: 10,
            validation_demos: 1,
            seed: 0,
        }
    }
}

impl BcTrainConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<()> {
        check_loop_params(self.epochs, self.learning_rate, self.batch)?;
        if self.horizon_frames > 300 {
            return Err(Error::OutOfRange {
                field: "horizon_frames",
                value: self.horizon_frames as f64,
                expected: "0..=300",
            });
        }
        if self.validation_demos > 1000 {
            return Err(Error::OutOfRange {
                field: "validation_demos",
                value: self.validation_demos as f64,
                expected: "0..=1000",
            });
        }
        Ok(())
    }
}

/// A behaviour-cloning run's `run.json`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcRunConfig {
    /// The format version ([`BC_RUN_VERSION`]).
    pub version: u32,
    /// Always [`Algo::Bc`].
    pub algo: Algo,
    /// What is regressed.
    pub target: BcTarget,
    /// The network (its `outputs` is the arm's joint count).
    pub model: BcConfig,
    /// The training.
    pub training: BcTrainConfig,
}

impl Default for BcRunConfig {
    fn default() -> Self {
        Self::new(
            BcTarget::default(),
            BcConfig::default(),
            BcTrainConfig::default(),
        )
    }
}

impl BcRunConfig {
    /// A run of `model` regressing `target`, trained by `training`.
    pub fn new(target: BcTarget, model: BcConfig, training: BcTrainConfig) -> Self {
        Self {
            version: BC_RUN_VERSION,
            algo: Algo::Bc,
            target,
            model,
            training,
        }
    }

    /// Checks the algorithm, the network and the training parameters; a velocity target
    /// needs a horizon of at least one frame.
    pub fn validate(&self) -> Result<()> {
        if self.algo != Algo::Bc {
            return Err(Error::Invalid {
                what: "bc run config",
                detail: format!("algo {}, expected bc", self.algo.name()),
            });
        }
        if self.target == BcTarget::Velocity && self.training.horizon_frames == 0 {
            return Err(Error::Invalid {
                what: "bc run config",
                detail: "a velocity target needs horizon_frames >= 1".to_owned(),
            });
        }
        self.model.validate()?;
        self.training.validate()
    }
}
