//! The epoch loop's bookkeeping the pixel and the behaviour-cloning trainers share: their
//! options ([`LoopOptions`]), the range checks of their common parameters
//! ([`check_loop_params`]), a checkpoint's `state.json` ([`CheckpointState`]), a run's
//! start or `--resume` ([`start`]), a finished epoch's checkpoint
//! ([`CheckpointState::record`]) and the report's timing ([`timing`]). The checkpoint's
//! layout is VGS-IL's ([`crate::vgsil::write_checkpoint`]).

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::tensor::Device;
use geotask_taskfn::{DeviceChoice, burn};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Error, Result, io_err};
use crate::vgsil::{latest_checkpoint, write_checkpoint};

/// Where a pixel or behaviour-cloning training writes and how it reports
/// ([`crate::pixel::PixelOptions`], [`crate::bc::BcOptions`]).
#[derive(Debug, Clone, PartialEq)]
pub struct LoopOptions {
    /// Run directory: the model (`pixel.json` + `pixel.bpk`, or `bc.json` + `bc.bpk`),
    /// `checkpoint-N/`, `latest`, `curves.csv`, `curves.png`.
    pub out: PathBuf,
    /// Continue from the last checkpoint in `out`.
    pub resume: bool,
    /// Draw a progress bar on stderr.
    pub progress: bool,
    /// Backend (flex by default).
    pub device: DeviceChoice,
    /// Stop after this many epochs of this invocation (`None`: train to the config's
    /// epochs). A test's stand-in for an interrupted run.
    pub stop_after: Option<usize>,
}

impl LoopOptions {
    /// Options writing into `out`, flex, no progress bar.
    pub fn new(out: impl Into<PathBuf>) -> Self {
        Self {
            out: out.into(),
            resume: false,
            progress: false,
            device: DeviceChoice::Flex,
            stop_after: None,
        }
    }
}

/// Checks the parameters every epoch loop has: `epochs` in `1..=100000`, `learning_rate` in
/// `(0, 1]`, `batch` in `1..=4096`.
pub(crate) fn check_loop_params(epochs: usize, learning_rate: f64, batch: usize) -> Result<()> {
    if !(1..=100_000).contains(&epochs) {
        return Err(Error::OutOfRange {
            field: "epochs",
            value: epochs as f64,
            expected: "1..=100000",
        });
    }
    if !(learning_rate.is_finite() && learning_rate > 0.0 && learning_rate <= 1.0) {
        return Err(Error::OutOfRange {
            field: "learning_rate",
            value: learning_rate,
            expected: "(0, 1]",
        });
    }
    if !(1..=4096).contains(&batch) {
        return Err(Error::OutOfRange {
            field: "batch",
            value: batch as f64,
            expected: "1..=4096",
        });
    }
    Ok(())
}

/// A network the shared loop creates, checkpoints and resumes.
pub(crate) trait Network: Sized {
    /// Its sizes.
    type Config;
    /// Its weights' file name in a checkpoint folder (and in the run directory).
    const WEIGHTS_FILE: &'static str;
    /// A fresh network.
    fn init(config: &Self::Config, device: &Device) -> Self;
    /// Saves the weights to `path`.
    fn save(&self, path: &Path) -> Result<()>;
    /// Loads weights saved by [`Network::save`].
    fn load(config: &Self::Config, path: &Path, device: &Device) -> Result<Self>;
}

/// A run's configuration (`run.json`), as checkpoints record it.
pub(crate) trait LoopConfig: Clone + PartialEq + Serialize + DeserializeOwned {
    /// The network it trains.
    type Net: Network;
    /// The network's sizes.
    fn network(&self) -> &<Self::Net as Network>::Config;
    /// The training's epochs, the one field a resumed run may change.
    fn epochs(&self) -> usize;
    /// Sets the training's epochs.
    fn set_epochs(&mut self, epochs: usize);
}

/// Implements [`Network`] for the network `$net` of sizes `$sizes` (weights file `$file`,
/// saved by `$save`, loaded by `$load`) and [`LoopConfig`] for the run configuration
/// `$config`, whose `model` is the network's sizes and `training.epochs` its epochs.
macro_rules! loop_impls {
    ($config:ty, $net:ty, $sizes:ty, $file:expr, $save:path, $load:path) => {
        impl $crate::epochs::Network for $net {
            type Config = $sizes;
            const WEIGHTS_FILE: &'static str = $file;
            fn init(config: &$sizes, device: &burn::tensor::Device) -> Self {
                Self::new(config, device)
            }
            fn save(&self, path: &std::path::Path) -> $crate::error::Result<()> {
                Ok($save(self, path)?)
            }
            fn load(
                config: &$sizes,
                path: &std::path::Path,
                device: &burn::tensor::Device,
            ) -> $crate::error::Result<Self> {
                Ok($load(config, path, device)?)
            }
        }

        impl $crate::epochs::LoopConfig for $config {
            type Net = $net;
            fn network(&self) -> &$sizes {
                &self.model
            }
            fn epochs(&self) -> usize {
                self.training.epochs
            }
            fn set_epochs(&mut self, epochs: usize) {
                self.training.epochs = epochs;
            }
        }
    };
}
pub(crate) use loop_impls;

/// What a checkpoint records besides the weights and the optimiser (`state.json`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub(crate) struct CheckpointState<S, C> {
    pub(crate) epochs_done: usize,
    pub(crate) steps: usize,
    pub(crate) history: Vec<S>,
    pub(crate) config: C,
}

/// A run's start: the network, the optimiser and the state, fresh or the last checkpoint's,
/// and the epoch the run resumed after, if it did.
pub(crate) type Start<N, S, C> = (N, ModuleOptimizer, CheckpointState<S, C>, Option<usize>);

/// Creates `options.out` and starts the run of `config`: fresh (Adam, a new network), or
/// with `options.resume` from the last checkpoint there, if any.
pub(crate) fn start<C: LoopConfig, S: DeserializeOwned>(
    config: &C,
    options: &LoopOptions,
    device: &Device,
) -> Result<Start<C::Net, S, C>> {
    let out = &options.out;
    std::fs::create_dir_all(out).map_err(|e| io_err(out, e))?;
    let optim: ModuleOptimizer = AdamConfig::new().init();
    let model = C::Net::init(config.network(), device);
    if options.resume
        && let Some(dir) = latest_checkpoint(out)?
    {
        let (model, optim, state) = load_checkpoint(&dir, config, device, optim)?;
        let after = state.epochs_done;
        return Ok((model, optim, state, Some(after)));
    }
    let state = CheckpointState {
        epochs_done: 0,
        steps: 0,
        history: Vec::new(),
        config: config.clone(),
    };
    Ok((model, optim, state, None))
}

impl<S: Serialize, C: LoopConfig> CheckpointState<S, C> {
    /// The epochs this invocation trains: from those done to `epochs`, at most `stop_after`
    /// of them.
    pub(crate) fn to_train(&self, epochs: usize, stop_after: Option<usize>) -> Range<usize> {
        let last = stop_after.map_or(epochs, |n| (self.epochs_done + n).min(epochs));
        self.epochs_done..last
    }

    /// Records a finished epoch's `stats` and writes its checkpoint into `out`:
    /// `checkpoint-N/` (weights, optimiser, state), then `latest` moves to it and the
    /// previous checkpoint is removed (best effort).
    pub(crate) fn record(
        &mut self,
        stats: S,
        out: &Path,
        model: &C::Net,
        optim: &ModuleOptimizer,
    ) -> Result<()> {
        self.history.push(stats);
        self.epochs_done += 1;
        write_checkpoint(
            out,
            self.epochs_done,
            |dir| model.save(&dir.join(C::Net::WEIGHTS_FILE)),
            optim,
            self,
        )
    }
}

/// Loads a checkpoint, refusing one of another model or other training parameters (only the
/// epochs may change on resume).
fn load_checkpoint<C: LoopConfig, S: DeserializeOwned>(
    dir: &Path,
    config: &C,
    device: &Device,
    optim: ModuleOptimizer,
) -> Result<(C::Net, ModuleOptimizer, CheckpointState<S, C>)> {
    let state_path = dir.join("state.json");
    let text = std::fs::read_to_string(&state_path).map_err(|e| io_err(&state_path, e))?;
    let state: CheckpointState<S, C> =
        serde_json::from_str(&text).map_err(|e| io_err(&state_path, e))?;
    let mut same = state.config.clone();
    same.set_epochs(config.epochs());
    if &same != config {
        return Err(Error::Invalid {
            what: "resume",
            detail: format!(
                "{}: the checkpoint's model or training parameters differ from this run's (only --epochs may change)",
                dir.display()
            ),
        });
    }
    let model = C::Net::load(config.network(), &dir.join(C::Net::WEIGHTS_FILE), device)?;
    let optim_path = dir.join("optim.bpk");
    let optim = optim
        .load(&optim_path)
        .map_err(|e| io_err(&optim_path, std::io::Error::other(e.to_string())))?;
    Ok((model, optim, state))
}

/// The wall time since `started`, seconds, and per epoch of the `trained` ones (0 without
/// any).
pub(crate) fn timing(started: Instant, trained: usize) -> (f64, f64) {
    let wall_secs = started.elapsed().as_secs_f64();
    let per_epoch = if trained > 0 {
        wall_secs / trained as f64
    } else {
        0.0
    };
    (wall_secs, per_epoch)
}
