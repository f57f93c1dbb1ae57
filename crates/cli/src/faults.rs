//! `cargo xtask faults`: the fault campaign — closed-loop trials over tasks x providers x
//! fault classes with the safety counters (`geotask_system::campaign`), resumable.

use std::fmt::Write;
use std::path::PathBuf;

use geotask_sim::task::TaskName;
use geotask_system::campaign::{CellSpec, Missing, run_campaign};
use geotask_system::faults::FaultClass;
use geotask_system::provider::ProviderKind;

use crate::output::Report;

/// Arguments of `faults`.
#[derive(clap::Args)]
pub struct Args {
    /// Tasks of the oracle cells.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "hammering,insertion,sorting,screwing"
    )]
    tasks: Vec<TaskName>,
    /// Fault classes (default: all).
    #[arg(long, value_delimiter = ',')]
    faults: Option<Vec<FaultClass>>,
    /// Worker threads per cell's trials (default: available cores; the figures do not
    /// depend on it).
    #[arg(long)]
    threads: Option<usize>,
    /// Trials per cell.
    #[arg(long, default_value_t = 20)]
    trials: usize,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also run the learned provider on `--learned-task` with these runs (one per servoed
    /// constraint).
    #[arg(long)]
    model: Vec<PathBuf>,
    /// The task of the learned cells.
    #[arg(long, default_value = "insertion")]
    learned_task: TaskName,
    /// Trials per learned cell (default: --trials).
    #[arg(long)]
    learned_trials: Option<usize>,
    /// Folder of the cells' results (resumed when it holds some; shards share it).
    #[arg(long, default_value = "out/faults")]
    out: PathBuf,
    /// Cells over machines: `--plan`, `--shard I/N`, `--merge` (plan order: the oracle cells,
    /// then the learned ones; `--merge` assembles the table from the cells' files).
    #[command(flatten)]
    shards: crate::output::ShardArgs,
}

/// Runs the campaign and tabulates it.
pub fn run(args: Args) -> anyhow::Result<Report> {
    let faults = args.faults.unwrap_or_else(|| FaultClass::ALL.to_vec());
    let mut cells: Vec<CellSpec> = Vec::new();
    for &task in &args.tasks {
        for &fault in &faults {
            cells.push(CellSpec {
                task,
                provider: ProviderKind::Oracle,
                fault,
                models: Vec::new(),
            });
        }
    }
    let learned: Vec<CellSpec> = if args.model.is_empty() {
        Vec::new()
    } else {
        faults
            .iter()
            .map(|&fault| CellSpec {
                task: args.learned_task,
                provider: ProviderKind::Learned,
                fault,
                models: args.model.clone(),
            })
            .collect()
    };
    let learned_trials = args.learned_trials.unwrap_or(args.trials);
    let planned = cells.len() + learned.len();
    if let Some(plan) = args.shards.plan(planned)? {
        return Ok(plan);
    }
    // The shard's cells, in plan order (the oracle cells, then the learned ones).
    let shard = args.shards.shard();
    let keep = |offset: usize, list: &[CellSpec]| -> Vec<CellSpec> {
        list.iter()
            .enumerate()
            .filter(|(k, _)| shard.contains(offset + k))
            .map(|(_, c)| c.clone())
            .collect()
    };
    let (cells, learned) = (keep(0, &cells), keep(cells.len(), &learned));
    let missing = if args.shards.merge {
        Missing::Refuse
    } else {
        Missing::Run
    };
    let oracle_trials = cells.len() * args.trials;
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template("faults [{bar:30}] {pos}/{len} trials, eta {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let threads = args.threads.unwrap_or_else(crate::output::all_cores);
    let mut report = run_campaign(
        &cells,
        args.trials,
        args.seed,
        threads,
        &args.out,
        missing,
        |done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        },
    )?;
    if !learned.is_empty() {
        let more = run_campaign(
            &learned,
            learned_trials,
            args.seed,
            threads,
            &args.out,
            missing,
            |done, total| {
                bar.set_length((oracle_trials + total) as u64);
                bar.set_position((oracle_trials + done) as u64);
            },
        )?;
        report.merge(more);
    }
    bar.finish_and_clear();
    let mut human = String::new();
    writeln!(
        human,
        "{:<12} {:<8} {:<15} {:>7} {:>7} {:>9} {:>9} {:>6} {:>6} {:>6} {:>8} {:>8}",
        "task",
        "provider",
        "fault",
        "success",
        "steps",
        "final px",
        "final mm",
        "speed",
        "limit",
        "nan",
        "runaway",
        "farther"
    )?;
    for c in &report.cells {
        writeln!(
            human,
            "{:<12} {:<8} {:<15} {:>6.0}% {:>7} {:>9} {:>9} {:>6} {:>6} {:>6} {:>8} {:>8}",
            c.cell.task.as_str(),
            c.cell.provider.as_str(),
            c.cell.fault.as_str(),
            100.0 * c.success_rate,
            c.median_steps_success
                .map_or("-".into(), |s| format!("{s:.0}")),
            c.median_final_image_error_px
                .map_or("-".into(), |e| format!("{e:.1}")),
            c.median_final_position_error_m
                .map_or("-".into(), |e| format!("{:.1}", 1e3 * e)),
            c.speed_violations,
            c.limit_violations,
            c.non_finite_commands,
            c.runaways,
            c.ended_farther
        )?;
    }
    writeln!(
        human,
        "{} trials, {} successes; speed-limit violations {}, joint-limit violations {}, \
         non-finite commands {}, runaways {} (failures ended farther from the goal: {}) \
         ({} cells resumed from {})",
        report.trials,
        report.successes,
        report.speed_violations,
        report.limit_violations,
        report.non_finite_commands,
        report.runaways,
        report.ended_farther,
        report.resumed_cells,
        args.out.display()
    )?;
    Report::new(&report, human)
}
