//! The epoch driver VGS-IL and CoVGS-IL share (thesis 5.4.5; 6.4.5, Algorithm 4): each
//! epoch's seeded windows, one [`train_step`] per window, the progress bar, early stopping,
//! checkpoints and curves; what differs between the two trainers is an [`EpochHook`] (what
//! runs after each step, what an epoch records beside VGS-IL's statistics, the checkpoint's
//! and the curves' form).

use std::path::Path;

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::tensor::Device;
use geotask_taskfn::{Tape, TaskFnConfig, TaskFnModel, burn, save_model};

use super::VgsIlParams;
use super::checkpoint::{CheckpointState, save_checkpoint};
use super::prepare::Prepared;
use super::probe::ProbeSums;
use super::train::{EpochStats, EpochSums, RunOptions, StepAt, StepRngs, epoch_order, train_step};
use crate::error::Result;

/// What a trainer adds to [`run_epochs`]' loop.
pub(crate) trait EpochHook {
    /// At the start of `epoch`, before its first step.
    fn begin_epoch(&mut self, _epoch: usize) {}

    /// After VGS-IL step `step` (0-based) of the epoch's `steps` (`at` names it): the model
    /// to continue with.
    fn after_step(
        &mut self,
        model: TaskFnModel,
        _step: usize,
        _steps: usize,
        _at: StepAt,
    ) -> Result<TaskFnModel> {
        Ok(model)
    }

    /// At the end of an epoch whose VGS-IL statistics `stats` `state` has just recorded:
    /// the trainer's own records, and the progress bar's message.
    fn end_epoch(
        &mut self,
        _model: &TaskFnModel,
        stats: &EpochStats,
        _state: &CheckpointState,
    ) -> Result<String> {
        Ok(format!(
            "objective {:.4} rsw {:.4} top1 {:.3}",
            stats.objective, stats.rsw, stats.top1_weight
        ))
    }

    /// Writes the checkpoint of `state.epochs_done` epochs.
    fn save(
        &self,
        out: &Path,
        model: &TaskFnModel,
        optim: &ModuleOptimizer,
        state: &CheckpointState,
    ) -> Result<()> {
        save_checkpoint(out, model, optim, state)
    }

    /// Writes the run's curves.
    fn curves(&self, out: &Path, state: &CheckpointState) -> Result<()> {
        crate::curves::write_curves(out, &state.history)
    }
}

/// Plain VGS-IL: nothing beside the steps.
pub(crate) struct Plain;

impl EpochHook for Plain {}

/// The prepared data and settings [`run_epochs`] trains on.
pub(crate) struct Epochs<'a> {
    pub(crate) data: &'a [Prepared],
    pub(crate) config: &'a TaskFnConfig,
    pub(crate) params: &'a VgsIlParams,
    pub(crate) device: &'a Device,
    pub(crate) out: &'a Path,
    pub(crate) progress: bool,
}

impl<'a> Epochs<'a> {
    /// The epochs of a run into `options.out` (drawing a bar with `options.progress`).
    pub(crate) fn new(
        data: &'a [Prepared],
        config: &'a TaskFnConfig,
        params: &'a VgsIlParams,
        device: &'a Device,
        options: &'a RunOptions,
    ) -> Self {
        Self {
            data,
            config,
            params,
            device,
            out: &options.out,
            progress: options.progress,
        }
    }
}

/// Runs the epochs `state.epochs_done..params.epochs` from `model` and `optim`: each epoch's
/// windows ([`epoch_order`]) one [`train_step`] each, then `hook.after_step`; at the epoch's
/// end the statistics recorded, `hook.end_epoch`, a checkpoint (every `checkpoint_every`
/// epochs, at an early stop and at the last) and the curves. Writes the final model into
/// `out`; returns it, the optimiser and whether early stopping ended the run.
pub(crate) fn run_epochs(
    e: &Epochs<'_>,
    (mut model, mut optim): (TaskFnModel, ModuleOptimizer),
    state: &mut CheckpointState,
    hook: &mut impl EpochHook,
) -> Result<(TaskFnModel, ModuleOptimizer, bool)> {
    let params = e.params;
    let bar = crate::progress::bar(e.progress, params.epochs, state.epochs_done);
    // One tape per frame of a step (the window and the goal frame), reused.
    let mut tapes: Vec<Tape> = Vec::new();
    let mut stopped_early = false;
    for epoch in state.epochs_done..params.epochs {
        let order = epoch_order(e.data, params, epoch);
        let mut rngs = StepRngs::of_epoch(params.seed, epoch);
        let mut sums = EpochSums::default();
        let mut probe = ProbeSums::default();
        hook.begin_epoch(epoch);
        for (step, (d, frames)) in order.iter().enumerate() {
            let at = StepAt {
                epoch,
                step,
                global_step: state.steps,
            };
            let (stepped, stepped_optim, loss_val) = train_step(
                model,
                optim,
                params,
                e.config,
                (&e.data[*d], frames),
                at,
                &mut tapes,
                &mut rngs,
                (&mut sums, &mut probe),
                e.device,
            )?;
            optim = stepped_optim;
            state.steps += 1;
            model = hook.after_step(stepped, step, order.len(), at)?;
            if let Some(bar) = &bar {
                bar.set_message(format!(
                    "step {}/{} loss {loss_val:.4}",
                    step + 1,
                    order.len()
                ));
            }
        }
        let stats = sums.stats(epoch);
        if let Some(line) = probe.line(epoch) {
            // On stderr, above the progress bar when there is one.
            match &bar {
                Some(bar) => bar.println(line),
                None => eprintln!("{line}"),
            }
        }
        state.record(&stats, params.min_delta);
        let message = hook.end_epoch(&model, &stats, state)?;
        if let Some(bar) = &bar {
            bar.inc(1);
            bar.set_message(message);
        }
        let stop = params.patience > 0 && state.since_best >= params.patience;
        let done = state.epochs_done;
        if done.is_multiple_of(params.checkpoint_every) || stop || done == params.epochs {
            hook.save(e.out, &model, &optim, state)?;
        }
        hook.curves(e.out, state)?;
        if stop {
            stopped_early = true;
            break;
        }
    }
    if let Some(bar) = bar {
        bar.finish();
    }
    save_model(e.config, &model.valid(), e.out)?;
    Ok((model, optim, stopped_early))
}
