//! Checkpoints of a run directory: `checkpoint-N/` (`model.bpk`, `optim.bpk`, `state.json`)
//! and `latest`, which names the last complete one, so `--resume` continues exactly where
//! an interrupted run stopped.

use std::path::{Path, PathBuf};

use burn::optim::ModuleOptimizer;
use burn::tensor::Device;
use geotask_taskfn::{TaskFnConfig, TaskFnModel, burn, load_weights, save_weights, write_atomic};

use super::{EpochStats, VgsIlParams};
use crate::error::{Error, Result, io_err};

/// What a checkpoint records besides the weights and the optimiser (`state.json`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub(crate) struct CheckpointState {
    pub(crate) epochs_done: usize,
    pub(crate) steps: usize,
    pub(crate) best_objective: f64,
    pub(crate) since_best: usize,
    pub(crate) history: Vec<EpochStats>,
    pub(crate) params: VgsIlParams,
    pub(crate) config: TaskFnConfig,
}

impl CheckpointState {
    /// Records a finished epoch: its statistics, whether it improved on the best objective
    /// by more than `min_delta` (early stopping counts the epochs since), one more epoch done.
    pub(crate) fn record(&mut self, stats: &EpochStats, min_delta: f64) {
        if stats.objective > self.best_objective + min_delta {
            self.best_objective = stats.objective;
            self.since_best = 0;
        } else {
            self.since_best += 1;
        }
        self.history.push(stats.clone());
        self.epochs_done += 1;
    }
}

/// The file naming the last complete checkpoint of a run directory.
pub const LATEST: &str = "latest";
/// A checkpoint directory's name: this and the epochs done.
pub const CHECKPOINT_PREFIX: &str = "checkpoint-";

/// The last complete checkpoint in the run directory `out` (named by its `latest`), if any.
pub fn latest_checkpoint(out: &Path) -> Result<Option<PathBuf>> {
    let path = out.join(LATEST);
    match std::fs::read_to_string(&path) {
        Ok(name) => Ok(Some(out.join(name.trim()))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(io_err(&path, e)),
    }
}

/// Writes `checkpoint-N/` (weights, optimiser, state) and then moves `latest` to it; the
/// previous checkpoint is removed (best effort).
pub(super) fn save_checkpoint(
    out: &Path,
    model: &TaskFnModel,
    optim: &ModuleOptimizer,
    state: &CheckpointState,
) -> Result<()> {
    write_checkpoint(
        out,
        state.epochs_done,
        |dir| save_weights(model, &dir.join("model.bpk")).map_err(Error::from),
        optim,
        state,
    )
}

/// The checkpoint layout every trainer shares: `checkpoint-<epochs_done>/` with the weights
/// (written by `weights` into the folder), `optim.bpk` (`optim`'s, atomically) and
/// `state.json`; then the `latest` pointer moves to it, so it names only complete
/// checkpoints, and the previous checkpoint is removed (best effort).
pub(crate) fn write_checkpoint(
    out: &Path,
    epochs_done: usize,
    weights: impl FnOnce(&Path) -> Result<()>,
    optim: &ModuleOptimizer,
    state: &impl serde::Serialize,
) -> Result<()> {
    let name = format!("{CHECKPOINT_PREFIX}{epochs_done}");
    let dir = out.join(&name);
    std::fs::create_dir_all(&dir).map_err(|e| io_err(&dir, e))?;
    weights(&dir)?;
    let optim_path = dir.join("optim.bpk");
    let bytes = canonical_optimizer_bytes(optim).map_err(|e| io_err(&optim_path, e))?;
    write_atomic(&optim_path, &bytes)?;
    let json = serde_json::to_vec_pretty(state).map_err(|e| io_err(&dir, e))?;
    write_atomic(&dir.join("state.json"), &json)?;
    let previous = latest_checkpoint(out)?;
    // The pointer moves only once the checkpoint is complete.
    write_atomic(&out.join(LATEST), name.as_bytes())?;
    if let Some(prev) = previous
        && prev != dir
    {
        // Best effort: an old checkpoint left behind is harmless.
        let _ = std::fs::remove_dir_all(prev);
    }
    Ok(())
}

/// The optimizer's state as burnpack bytes with its tensors in name order. burn writes them
/// in the iteration order of a randomly seeded hash map, so two identical trainings wrote
/// different `optim.bpk` bytes (same content); the parameter ids are the network's numbered
/// ones (`geotask_taskfn`'s `NumberParams`), and scalars and metadata are already sorted.
/// `ModuleOptimizer::load` reads the result as it reads burn's own.
pub(crate) fn canonical_optimizer_bytes(optim: &ModuleOptimizer) -> std::io::Result<Vec<u8>> {
    let other = |e: &dyn std::fmt::Display| std::io::Error::other(e.to_string());
    let bytes = optim.into_bytes().map_err(|e| other(&e))?;
    let reader = burn_pack::Reader::from_bytes(bytes).map_err(|e| other(&e))?;
    let scalars = reader.scalars().clone();
    let metadata = reader.metadata().clone();
    let mut tensors = Vec::new();
    for t in reader.into_tensors().map_err(|e| other(&e))? {
        let (name, dtype, shape, param_id, data) = t.into_parts().map_err(|e| other(&e))?;
        tensors.push(burn_pack::Tensor::new(name, dtype, shape, param_id, data));
    }
    tensors.sort_by(|a, b| a.name.cmp(&b.name));
    let mut writer = burn_pack::Writer::new(tensors);
    for (key, value) in &scalars {
        writer = writer.with_scalar(key, *value);
    }
    for (key, value) in &metadata {
        writer = writer.with_metadata(key, value);
    }
    Ok(writer.into_bytes().map_err(|e| other(&e))?.to_vec())
}

/// Loads a checkpoint, refusing one of another model config or other training parameters
/// (only the epochs may change on resume).
pub(super) fn load_checkpoint(
    dir: &Path,
    config: &TaskFnConfig,
    params: &VgsIlParams,
    device: &Device,
    optim: ModuleOptimizer,
) -> Result<(TaskFnModel, ModuleOptimizer, CheckpointState)> {
    let (model, optim, state): (_, _, CheckpointState) =
        load_checkpoint_parts(dir, config, device, optim)?;
    check_resumable(dir, &state, config, params)?;
    Ok((model, optim, state))
}

/// A checkpoint's `state.json` (as `S`: VGS-IL's [`CheckpointState`] or a trainer's state
/// that embeds it), its weights and its `optim.bpk`, loaded into `optim`.
pub(crate) fn load_checkpoint_parts<S: serde::de::DeserializeOwned>(
    dir: &Path,
    config: &TaskFnConfig,
    device: &Device,
    optim: ModuleOptimizer,
) -> Result<(TaskFnModel, ModuleOptimizer, S)> {
    let state_path = dir.join("state.json");
    let text = std::fs::read_to_string(&state_path).map_err(|e| io_err(&state_path, e))?;
    let state: S = serde_json::from_str(&text).map_err(|e| io_err(&state_path, e))?;
    let model = load_weights(config, &dir.join("model.bpk"), device)?;
    let optim = load_optimizer(optim, &dir.join("optim.bpk"))?;
    Ok((model, optim, state))
}

/// `optim` with the state saved at `path` (by [`canonical_optimizer_bytes`]).
pub(crate) fn load_optimizer(optim: ModuleOptimizer, path: &Path) -> Result<ModuleOptimizer> {
    optim
        .load(path)
        .map_err(|e| io_err(path, std::io::Error::other(e.to_string())))
}

/// Refuses to resume from the checkpoint `dir` (state `state`) with another model config or
/// other training parameters (only the epochs may change on resume).
pub(crate) fn check_resumable(
    dir: &Path,
    state: &CheckpointState,
    config: &TaskFnConfig,
    params: &VgsIlParams,
) -> Result<()> {
    if &state.config != config {
        return Err(Error::Invalid {
            what: "resume",
            detail: format!(
                "{}: the checkpoint's model config differs from this run's",
                dir.display()
            ),
        });
    }
    let mut same = state.params.clone();
    same.epochs = params.epochs;
    if &same != params {
        return Err(Error::Invalid {
            what: "resume",
            detail: format!(
                "{}: the checkpoint's training parameters differ from this run's (only --epochs may change)",
                dir.display()
            ),
        });
    }
    Ok(())
}
