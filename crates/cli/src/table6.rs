//! `cargo xtask table6`: the thesis's Tables 6.2-6.5 on the simulator — hammering-PP and
//! hammering-LL, Acc and ConAcc (mean +/- sd over the evaluation videos) of CoVGS-IL, of
//! VGS-IL on the same data (the ablation of the similarity phase) and of the hand-tracking
//! baseline, each beside the thesis's figure (thesis 6.5; `table6/layout.rs`).
//!
//! - **6.2**: human evaluation videos (a person moving the hammer at random, 6.5.1) of each
//!   hammer; VGS-IL trained on that hammer's human demos (CoVGS-IL on one object is VGS-IL:
//!   there is no pair of different objects), CoVGS-IL the category model below.
//! - **6.3**: the same models on robot videos of the hammer (human -> robot, 6.5.2).
//! - **6.4**: one model trained on the human demos of hammers A, B and C (CoVGS-IL, and
//!   VGS-IL on the pooled demos), robot videos of A, B, C (interpolation, 6.5.3).
//! - **6.5**: the same models on robot videos of hammer D, never seen (extrapolation).
//! - `--fig66`: Fig. 6.6/6.7's analogue ([`fig66`]).
//!
//! Orchestration only: the simulator's `generate` (through [`crate::table51::ensure_videos`]),
//! `train`'s code (VGS-IL: [`crate::train::train`]; CoVGS-IL:
//! [`geotask_trainers::covgs::train_covgs_run`]), `eval`'s [`geotask_eval::evaluate_run`]
//! (with ranking overlays of each cell's first video) and
//! [`geotask_eval::hand_track_videos`]. Resumable: videos are reused (stamped), a finished run
//! is reused when its settings are this table's and an unfinished one resumes from its last
//! checkpoint, and every finished cell is read back from `<out>/cells/`.

mod cell;
mod fig66;
mod layout;

use std::fmt::Write;
use std::path::PathBuf;

use geotask_sim::task::ObjectVariant;
use geotask_sim::video::VideoKind;
use geotask_taskfn::DeviceChoice;
use geotask_trainers::covgs::CovgsParams;
use geotask_trainers::run::TrainOptions;
use geotask_trainers::vgsil::VgsIlParams;
use serde_json::json;

use crate::output::Report;
use cell::{CellOut, Model, Stages};
use layout::{CATEGORY, Method, Row, TableId, letter};

/// Arguments of `table6`.
#[derive(clap::Args)]
pub struct Args {
    /// Tables, in this order (default: all).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub tables: Vec<TableId>,
    /// Rows: the hammering constraints (default: both).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub rows: Vec<Row>,
    /// Hammers evaluated (6.2 and 6.3: each on its own models; 6.4: those of A, B, C; 6.5:
    /// D). The category models train on A, B and C whatever this lists.
    #[arg(long, value_delimiter = ',', default_value = "A,B,C,D")]
    pub objects: Vec<ObjectVariant>,
    /// Human demos per hammer (thesis: 10).
    #[arg(long, default_value_t = 10)]
    pub demos: u32,
    /// Frames per human demo.
    #[arg(long, default_value_t = 340)]
    pub demo_frames: u32,
    /// Evaluation videos per hammer and kind (thesis: 5).
    #[arg(long, default_value_t = 5)]
    pub eval_videos: u32,
    /// Frames per evaluation video.
    #[arg(long, default_value_t = 100)]
    pub eval_frames: u32,
    /// Training epochs of every run (VGS-IL's default).
    #[arg(long, default_value_t = VgsIlParams::default().epochs)]
    pub epochs: usize,
    /// Segments kept per frame (the runs' and hand-tracking's candidates). The library's 64
    /// leave hammering-LL without a correct candidate in any frame; its rows need 128
    /// (docs/LEARNING.md, "The segment cap").
    #[arg(long, default_value_t = geotask_trainers::run::RUN_MAX_SEGMENTS)]
    pub max_segments: usize,
    /// Ranking overlays of each learned cell's first evaluation video: every n-th frame (0:
    /// none).
    #[arg(long, default_value_t = 10)]
    pub overlay_every: usize,
    /// Also draw Fig. 6.6's analogue (PP; Fig. 6.7's for LL) per row: `fig66-<row>.png`.
    #[arg(long)]
    pub fig66: bool,
    /// How the generated videos store their frames (`gen --image-format`, `--jpeg-quality`).
    #[command(flatten)]
    pub image: crate::r#gen::ImageArgs,
    /// Backend (training and evaluation).
    #[arg(long, value_enum, default_value_t = TrainOptions::default().device)]
    pub device: DeviceChoice,
    /// Seed of the demos and the training (evaluation videos use seed + 1).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads: the video generation's, and the runs trained and the cells evaluated
    /// at once (default: available cores; the tables do not depend on it).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Output folder: videos, runs, cells, overlays, table6.json, table6.md.
    #[arg(long, default_value = "out/table6")]
    pub out: PathBuf,
    /// Trainings over machines: `--plan`, `--shard I/N` (run k in plan order: rows in order,
    /// each row's per-hammer VGS-IL runs, then the pooled VGS-IL and the CoVGS-IL run; a
    /// shard trains and writes no table), `--merge` (trains nothing: evaluates the cells).
    #[command(flatten)]
    pub shards: crate::output::ShardArgs,
}

/// The protocol, as printed under the tables.
fn protocol(args: &Args) -> String {
    let c = CovgsParams::default();
    format!(
        "hammering, deep-feature graph; {} human demos of {} frames per hammer (seed {}), {} \
         evaluation videos of {} frames per hammer and kind (seed {}); {} epochs per run; \
         CoVGS-IL N1 {} N2 {} beta {} (train --algo covgs-il's defaults); hand-tracking: up \
         to {} correct pairs picked on frame 0 by the ground truth, then KLT (thesis 5.5.1). \
         Each cell: Acc mean±sd% ConAcc mean±sd over the videos (sample sd), [thesis].",
        args.demos,
        args.demo_frames,
        args.seed,
        args.eval_videos,
        args.eval_frames,
        args.seed + 1,
        args.epochs,
        c.n1,
        c.n2,
        c.momentum,
        geotask_eval::DEFAULT_PAIRS
    )
}

/// Runs the tables.
pub fn run(args: Args) -> anyhow::Result<Report> {
    let tables: Vec<TableId> = if args.tables.is_empty() {
        TableId::ALL.to_vec()
    } else {
        args.tables.clone()
    };
    let rows: Vec<Row> = if args.rows.is_empty() {
        vec![Row::Pp, Row::Ll]
    } else {
        args.rows.clone()
    };
    let mut objects: Vec<ObjectVariant> = Vec::new();
    for &o in &args.objects {
        if !objects.contains(&o) {
            objects.push(o);
        }
    }
    // The cells, in table order.
    let mut cells: Vec<(TableId, Row, ObjectVariant, Method)> = Vec::new();
    for &table in &tables {
        for &row in &rows {
            for &o in objects.iter().filter(|&&o| table.holds(o)) {
                for method in Method::ALL {
                    cells.push((table, row, o, method));
                }
            }
        }
    }
    anyhow::ensure!(
        !cells.is_empty() || args.fig66,
        "no cell: --objects {} holds no hammer of the tables {}",
        objects
            .iter()
            .map(|&o| letter(o))
            .collect::<Vec<_>>()
            .join(","),
        tables
            .iter()
            .map(|t| t.name())
            .collect::<Vec<_>>()
            .join(",")
    );
    // The runs the cells (and the figure) use, in plan order.
    let mut units: Vec<(Row, Model)> = Vec::new();
    for &row in &rows {
        let mut used: Vec<Model> = cells
            .iter()
            .filter(|c| c.1 == row)
            .filter_map(|&(t, _, o, m)| Model::of(t, m, o))
            .collect();
        if args.fig66 {
            used.push(Model::Covgs);
        }
        let singles = objects.iter().map(|&o| Model::Single(o));
        for m in singles.chain([Model::Pooled, Model::Covgs]) {
            if used.contains(&m) {
                units.push((row, m));
            }
        }
    }
    if let Some(plan) = args.shards.plan(units.len())? {
        return Ok(plan);
    }
    let shard = args.shards.shard();
    let sharded = shard != geotask_system::campaign::Shard::ALL;
    let threads = args.threads.unwrap_or_else(crate::output::all_cores);
    let mine: Vec<(Row, Model)> = units
        .iter()
        .enumerate()
        .filter(|(k, _)| shard.contains(*k))
        .map(|(_, &unit)| unit)
        .collect();
    let stages = Stages {
        args: &args,
        threads,
        progress: threads <= 1 || mine.len() <= 1,
    };
    // The demos first (a generation spreads over the cores), then the runs on `threads`
    // workers; every run is seeded and independent, so the tables do not depend on it.
    for &(_, model) in &mine {
        stages.prepare(model)?;
    }
    let runs = crate::output::par_map(&mine, threads, |&(row, model)| {
        let (dir, secs) = stages.train(row, model)?;
        Ok(json!({
            "row": row.name(), "run": dir, "train_secs": secs, "reused": secs.is_none(),
        }))
    })?;
    let mut human = String::new();
    if sharded {
        writeln!(
            human,
            "shard {shard}: {} run(s) trained into {}; `--merge` (or the command without \
             --shard) evaluates the cells and writes the tables",
            runs.len(),
            args.out.display()
        )?;
        return Report::new(&json!({ "shard": shard.to_string(), "runs": runs }), human);
    }
    let bar = indicatif::ProgressBar::new(cells.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("table6 {msg} [{bar:30}] {pos}/{len} cells")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    // The evaluation videos first, then the cells on the workers (each writes its own file).
    let mut sets: Vec<(ObjectVariant, VideoKind)> = Vec::new();
    for &(table, _, o, _) in &cells {
        if !sets.contains(&(o, table.videos())) {
            sets.push((o, table.videos()));
        }
    }
    for &(o, kind) in &sets {
        stages.videos_of(o, kind)?;
    }
    let done: Vec<CellOut> =
        crate::output::par_map(&cells, threads, |&(table, row, o, method)| {
            bar.set_message(format!(
                "{} {} {} {}",
                table.name(),
                row.name(),
                letter(o),
                method.name()
            ));
            let cell = stages.cell(table, row, o, method);
            bar.inc(1);
            cell
        })?;
    bar.finish_and_clear();
    let mut md = String::new();
    for &table in &tables {
        let these: Vec<&CellOut> = done.iter().filter(|c| c.table == table.name()).collect();
        if these.is_empty() {
            continue;
        }
        writeln!(
            human,
            "Table {} on the simulator: {}",
            table.name(),
            table.title()
        )?;
        writeln!(md, "## Table {}: {}\n", table.name(), table.title())?;
        write!(human, "{:<8}", "row")?;
        write!(md, "| row |")?;
        for m in Method::ALL {
            write!(human, " {:>44}", m.name())?;
            write!(md, " {} |", m.name())?;
        }
        writeln!(human)?;
        writeln!(md, "\n|---|{}", "---|".repeat(Method::ALL.len()))?;
        for &row in &rows {
            for &o in objects.iter().filter(|&&o| table.holds(o)) {
                let label = format!("{} {}", row.name().to_uppercase(), letter(o));
                write!(human, "{label:<8}")?;
                write!(md, "| {label} |")?;
                for m in Method::ALL {
                    let cell = these.iter().find(|c| {
                        c.row == row.name() && c.hammer == letter(o) && c.method == m.name()
                    });
                    let text = cell.map_or_else(
                        || "-".to_owned(),
                        |c| format!("{} [{}]", c.figure(), c.thesis_text()),
                    );
                    write!(human, " {text:>44}")?;
                    write!(md, " {text} |")?;
                }
                writeln!(human)?;
                writeln!(md)?;
            }
        }
        writeln!(md)?;
    }
    let mut figures = Vec::new();
    if args.fig66 {
        for &row in &rows {
            let record = fig66::figure(&stages, row)?;
            writeln!(
                human,
                "Fig. {} analogue: {} (mean sd of z~_1 across hammers A-D: learned {}, random {})",
                record["thesis_figure"].as_str().unwrap_or("-"),
                record["png"].as_str().unwrap_or("-"),
                spread_text(&record["learned_spread"]),
                spread_text(&record["random_spread"])
            )?;
            figures.push(record);
        }
    }
    let protocol = protocol(&args);
    writeln!(human, "protocol: {protocol}")?;
    writeln!(md, "Protocol: {protocol}")?;
    let reused = done.iter().filter(|c| c.reused).count();
    writeln!(
        human,
        "{reused} finished cell(s) read back from {}",
        args.out.display()
    )?;
    let doc = json!({
        "tables": tables,
        "rows": rows,
        "objects": objects.iter().map(|&o| letter(o)).collect::<Vec<_>>(),
        "category": CATEGORY.map(letter),
        "settings": {
            "demos": args.demos, "demo_frames": args.demo_frames, "eval_videos": args.eval_videos,
            "eval_frames": args.eval_frames, "epochs": args.epochs, "seed": args.seed,
            "device": args.device.name(), "overlay_every": args.overlay_every,
            "max_segments": args.max_segments, "covgs": CovgsParams::default(),
        },
        "protocol": protocol,
        "cells": done,
        "runs": runs,
        "fig66": figures,
        "reused_cells": reused,
    });
    let written = crate::output::write_table(&args.out, "table6", &doc, md)?;
    writeln!(human, "tables: {written}")?;
    Report::new(&doc, human)
}

fn spread_text(v: &serde_json::Value) -> String {
    match (v["sd"].as_f64(), v["relative"].as_f64()) {
        (Some(sd), Some(rel)) => format!("{sd:.4} ({:.1}% of |z~_1|)", 100.0 * rel),
        _ => "n/a".to_owned(),
    }
}
