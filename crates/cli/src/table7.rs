//! `cargo xtask table7`: the thesis's Table 7.4 on the simulator — hammering, closed-loop
//! success per method (rows) in the skill-transfer column and on hammers A-D (objects 1-4),
//! each cell beside the thesis's figure, under the thesis's protocol (7.3: a random start
//! pose and a random grasp displacement per trial).
//!
//! Orchestration only: the simulator's `generate` (kinesthetic demos, through
//! [`crate::table51::ensure_videos`]), the `train --algo bc` code
//! ([`geotask_trainers::bc::train_bc_run`]) and the `servo` subcommand's
//! [`crate::servo::execute`], whose trials are judged by `geotask-system`. Every stage reuses
//! what an earlier, interrupted run into the same `--out` completed: the demo sets (stamped),
//! each behaviour-cloning run (a finished one is reused when its settings are this table's;
//! an unfinished one resumes from its last checkpoint) and every finished trial
//! (`<out>/trials/<cell>/`, [`geotask_system::servo::TrialStore`]).
//!
//! Columns (7.3.3-7.3.4): **skill transfer** is hammer A with models trained on hammer A
//! only; **objects 1-4** are hammers A-D with one model trained on hammers A, B and C (the
//! thesis's categorical generalisation: D is unseen). Rows that train nothing (the
//! references, replay, hand-tracking) run the same trials in the skill column as on object
//! 1, so those share one trial store.

mod cell;
mod layout;

use std::fmt::Write;
use std::path::PathBuf;

use geotask_sim::task::{ObjectVariant, TaskName};
use geotask_system::servo::StartProtocol;
use geotask_taskfn::DeviceChoice;
use geotask_trainers::bc::BcRunConfig;
use geotask_trainers::run::TrainOptions;
use serde_json::json;

use crate::output::Report;
use cell::{CellOut, Table};
use layout::HAND_TRACKING_PROVIDER;
use layout::{Column, Row};

/// Arguments of `table7`.
#[derive(clap::Args)]
pub struct Args {
    /// Rows (methods), in this order (default: all).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub rows: Vec<Row>,
    /// Object columns: hammers A-D as objects 1-4.
    #[arg(long, value_delimiter = ',', default_value = "A,B,C,D")]
    pub objects: Vec<ObjectVariant>,
    /// Leave out the skill-transfer column.
    #[arg(long)]
    pub no_skill: bool,
    /// Trials per cell (the 20; the thesis ran 10).
    #[arg(long, default_value_t = 20)]
    pub trials: usize,
    /// Seed of the demos, the training and every trial (each cell's trial k has the same
    /// seed, so the rows of a column start alike).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder: demos, behaviour-cloning runs, trials, table7.json, table7.md (resumed
    /// when it holds some; shards share it).
    #[arg(long, default_value = "out/table7")]
    pub out: PathBuf,
    /// Trained hammering runs of the learned row: `DIR/<column>/pp` and `DIR/<column>/ll`,
    /// column `skill`, `A`, `B`, `C` or `D` (a column without both is "not trained").
    #[arg(long)]
    pub model_dir: Option<PathBuf>,
    /// Kinesthetic demos generated per hammer (thesis: 10; replay plays the first one).
    #[arg(long, default_value_t = 10)]
    pub demos: u32,
    /// Frames per kinesthetic demo (thesis: about 3,400 pairs from 10 demos).
    #[arg(long, default_value_t = 340)]
    pub demo_frames: u32,
    /// How the generated demos store their frames (`gen --image-format`, `--jpeg-quality`).
    #[command(flatten)]
    pub image: crate::r#gen::ImageArgs,
    /// Behaviour cloning's epochs.
    #[arg(long, default_value_t = BcRunConfig::default().training.epochs)]
    pub epochs: usize,
    /// Behaviour cloning's learning rate.
    #[arg(long, default_value_t = BcRunConfig::default().training.learning_rate)]
    pub lr: f64,
    /// Behaviour cloning's image / joint pairs per optimiser step.
    #[arg(long, default_value_t = BcRunConfig::default().training.batch)]
    pub batch: usize,
    /// Behaviour cloning's other settings (each default the library's).
    #[command(flatten)]
    pub bc: crate::train::BcArgs,
    /// Backend of behaviour cloning's training.
    #[arg(long, value_enum, default_value_t = TrainOptions::default().device)]
    pub device: DeviceChoice,
    /// Worker threads per cell's trials (default: available cores; the figures do not
    /// depend on it).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Cells over machines: `--plan`, `--shard I/N` (plan order: rows in order, each row's
    /// columns in order, behaviour cloning's object columns one unit as they share one
    /// model; a shard writes no table), `--merge` (runs and trains nothing: assembles the
    /// table from the stored trials).
    #[command(flatten)]
    pub shards: crate::output::ShardArgs,
}

/// The protocol, as printed under the table (the success bounds and the step budget are
/// the closed loop's defaults, which every cell runs).
fn protocol(args: &Args) -> String {
    let defaults = geotask_system::servo::ServoConfig::new(
        TaskName::Hammering,
        geotask_system::provider::ProviderKind::Oracle,
    );
    format!(
        "hammering (PP + LL), {} trials a cell, seed {}; start: random pose (`servo --start \
         random-pose`: every controlled joint displaced uniformly in +-0.45 rad, at least \
         0.12 rad in all, every part visible); grasp: a random offset per trial (up to 1 cm \
         per axis and 5 degrees, drawn by the trial setup); success: the 3D goal and under \
         {} px at 580 held {} frames, within {} steps. Skill transfer: hammer A, models \
         trained on A; objects 1-4: hammers A-D, one model trained on A, B, C (D unseen). \
         Demos: {} kinesthetic demos of {} frames per hammer (replay plays the first). \
         hand-tracking is the `{}` provider (clicks on frame 0, KLT and moving edges).",
        args.trials,
        args.seed,
        geotask_system::servo::SUCCESS_PX_AT_580,
        defaults.success_hold_frames,
        defaults.max_steps,
        args.demos,
        args.demo_frames,
        HAND_TRACKING_PROVIDER.as_str()
    )
}

/// Runs the table.
pub fn run(args: Args) -> anyhow::Result<Report> {
    let rows: Vec<Row> = if args.rows.is_empty() {
        Row::ALL.to_vec()
    } else {
        args.rows.clone()
    };
    let mut columns: Vec<Column> = Vec::new();
    if !args.no_skill {
        columns.push(Column::Skill);
    }
    for &o in &args.objects {
        if !columns.contains(&Column::Object(o)) {
            columns.push(Column::Object(o));
        }
    }
    anyhow::ensure!(
        !columns.is_empty(),
        "no column: give --objects or drop --no-skill"
    );
    // Plan units: each cell, except behaviour cloning's object columns, which share one
    // model and so are one unit (two shards never train one run).
    let mut units: Vec<Vec<(Row, Column)>> = Vec::new();
    for &row in &rows {
        let mut shared = Vec::new();
        for &c in &columns {
            match c {
                Column::Object(_) if row == Row::Bc => shared.push((row, c)),
                _ => units.push(vec![(row, c)]),
            }
        }
        if !shared.is_empty() {
            units.push(shared);
        }
    }
    if let Some(plan) = args.shards.plan(units.len())? {
        return Ok(plan);
    }
    let shard = args.shards.shard();
    let sharded = shard != geotask_system::campaign::Shard::ALL;
    let mut table = Table {
        args: &args,
        threads: args.threads.unwrap_or_else(crate::output::all_cores),
        bc_runs: Vec::new(),
    };
    let mut cells: Vec<CellOut> = Vec::new();
    for (k, unit) in units.iter().enumerate() {
        if !shard.contains(k) {
            continue;
        }
        for &(row, column) in unit {
            cells.push(table.cell(row, column)?);
        }
    }
    let bc_runs = std::mem::take(&mut table.bc_runs);
    // The table in plan order of rows, then columns.
    let find = |row: Row, column: Column| {
        cells
            .iter()
            .find(|c| c.row == row && c.column == column.name())
    };
    let mut human = String::new();
    let mut md = String::new();
    writeln!(
        human,
        "Table 7.4 on the simulator (each cell: successes/trials and %, [thesis])"
    )?;
    write!(human, "{:<16}", "method")?;
    write!(md, "| method |")?;
    for c in &columns {
        write!(human, " {:>26}", c.header())?;
        write!(md, " {} |", c.header())?;
    }
    writeln!(human)?;
    writeln!(md, "\n|---|{}", "---|".repeat(columns.len()))?;
    for &row in &rows {
        if columns.iter().all(|&c| find(row, c).is_none()) {
            continue;
        }
        write!(human, "{:<16}", row.name())?;
        write!(md, "| {} |", row.name())?;
        for &c in &columns {
            let (figure, thesis) = match find(row, c) {
                Some(cell) => (
                    cell.figure(),
                    cell.thesis.clone().unwrap_or_else(|| "-".to_owned()),
                ),
                None => ("(other shard)".to_owned(), "-".to_owned()),
            };
            write!(human, " {:>26}", format!("{figure} [{thesis}]"))?;
            write!(md, " {figure} [{thesis}] |")?;
        }
        writeln!(human)?;
        writeln!(md)?;
    }
    let protocol = protocol(&args);
    writeln!(human, "protocol: {protocol}")?;
    writeln!(md, "\nProtocol: {protocol}")?;
    for r in &bc_runs {
        writeln!(
            human,
            "behaviour cloning {} on hammers {}: {} s of training{}",
            r["run"].as_str().unwrap_or("-"),
            r["objects"],
            r["train_secs"]
                .as_f64()
                .map_or("-".into(), |s| format!("{s:.0}")),
            if r["reused"].as_bool() == Some(true) {
                " (reused)"
            } else {
                ""
            }
        )?;
    }
    let reused: usize = cells.iter().map(|c| c.reused_trials).sum();
    writeln!(
        human,
        "{reused} finished trial(s) read back from {}",
        args.out.display()
    )?;
    let doc = json!({
        "table": "7.4",
        "task": TaskName::Hammering,
        "settings": {
            "trials": args.trials, "seed": args.seed, "demos": args.demos,
            "demo_frames": args.demo_frames, "epochs": args.epochs, "lr": args.lr,
            "batch": args.batch, "device": args.device.name(), "model_dir": args.model_dir,
            "start": StartProtocol::RandomPose,
        },
        "protocol": protocol,
        "hand_tracking_provider": HAND_TRACKING_PROVIDER.as_str(),
        "columns": columns.iter().map(|c| c.name()).collect::<Vec<_>>(),
        "cells": cells,
        "bc_runs": bc_runs,
        "reused_trials": reused,
        "shard": sharded.then(|| shard.to_string()),
    });
    if sharded {
        writeln!(
            human,
            "shard {shard}: its cells ran into {}; `--merge` (or the command without --shard) \
             writes the table",
            args.out.display()
        )?;
        return Report::new(&doc, human);
    }
    let written = crate::output::write_table(&args.out, "table7", &doc, md)?;
    writeln!(human, "table: {written}")?;
    Report::new(&doc, human)
}
