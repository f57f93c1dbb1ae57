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

use std::fmt::Write;
use std::path::PathBuf;

use anyhow::Context;
use geotask_sim::generate::{GenRequest, ImageFormat};
use geotask_sim::task::{ObjectVariant, TaskName};
use geotask_sim::video::VideoKind;
use geotask_system::provider::ProviderKind;
use geotask_system::servo::{ServoConfig, StartProtocol, TrialStore};
use geotask_taskfn::DeviceChoice;
use geotask_trainers::bc::{BcRunConfig, train_bc_run};
use geotask_trainers::run::{RunDir, TrainOptions};
use serde_json::json;

use crate::output::Report;

/// The provider the `hand-tracking` row runs. The thesis's hand-tracking baseline (features
/// picked on the first frame by a person, then only tracked) has no provider of its own yet:
/// `tracked-oracle` (the ground truth's visible alternatives clicked on the first frame,
/// followed by KLT) stands in. The one place to change when a `hand-tracking` provider exists.
pub const HAND_TRACKING_PROVIDER: ProviderKind = ProviderKind::TrackedOracle;

/// The hammers the generalisation models are trained on (thesis 7.3.4: 10 demos each of
/// hammers A, B and C; D is unseen).
pub const GENERALISATION_OBJECTS: [ObjectVariant; 3] =
    [ObjectVariant::A, ObjectVariant::B, ObjectVariant::C];

/// A row of the table: a method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Row {
    /// Reference: the ground truth's points, UVS (not in the thesis's table).
    Oracle,
    /// Reference: the ground truth's points, calibrated IBVS (not in the thesis's table).
    CalibratedIbvs,
    /// Trajectory replay of one kinesthetic demo per object (thesis 7.3).
    Replay,
    /// Behaviour cloning trained on kinesthetic demos (thesis 7.3).
    Bc,
    /// Hand-tracking: features picked on frame 0, then tracked ([`HAND_TRACKING_PROVIDER`]).
    HandTracking,
    /// The learned system: trained hammering PP and LL runs with the tracker (`--model-dir`).
    Learned,
}

impl Row {
    /// Every row, in the table's order.
    pub const ALL: [Row; 6] = [
        Row::Oracle,
        Row::CalibratedIbvs,
        Row::Replay,
        Row::Bc,
        Row::HandTracking,
        Row::Learned,
    ];

    /// The name on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Row::Oracle => "oracle",
            Row::CalibratedIbvs => "calibrated-ibvs",
            Row::Replay => "replay",
            Row::Bc => "bc",
            Row::HandTracking => "hand-tracking",
            Row::Learned => "learned",
        }
    }

    /// The `servo --features` provider the row runs.
    pub fn provider(self) -> ProviderKind {
        match self {
            Row::Oracle => ProviderKind::Oracle,
            Row::CalibratedIbvs => ProviderKind::CalibratedIbvs,
            Row::Replay => ProviderKind::Replay,
            Row::Bc => ProviderKind::Bc,
            Row::HandTracking => HAND_TRACKING_PROVIDER,
            Row::Learned => ProviderKind::Learned,
        }
    }

    /// Whether the row's skill column runs other models than its object-1 column.
    fn trains(self) -> bool {
        matches!(self, Row::Bc | Row::Learned)
    }

    /// The thesis's Table 7.4 figures: skill transfer, objects 1-4 (`None`: not in it).
    /// Read left to right from the thesis's table; behaviour cloning's row reads
    /// "60% F 20% 20% F" in the text the table survives as.
    fn thesis(self) -> Option<[Thesis; 5]> {
        use Thesis::{Failed, Rate};
        match self {
            Row::Replay => Some([Rate(10); 5]),
            Row::Bc => Some([Rate(60), Failed, Rate(20), Rate(20), Failed]),
            Row::Learned => Some([Rate(100), Rate(100), Rate(90), Rate(100), Rate(70)]),
            Row::Oracle | Row::CalibratedIbvs | Row::HandTracking => None,
        }
    }
}

/// A figure of the thesis's table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Thesis {
    /// A success rate, percent.
    Rate(u32),
    /// "F": the method failed (did not train or never succeeded).
    Failed,
}

impl std::fmt::Display for Thesis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Thesis::Rate(p) => write!(f, "{p}%"),
            Thesis::Failed => write!(f, "F"),
        }
    }
}

/// A column of the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Column {
    /// Skill transfer: hammer A, models trained on hammer A.
    Skill,
    /// Object 1-4: hammer A-D, models trained on [`GENERALISATION_OBJECTS`].
    Object(ObjectVariant),
}

impl Column {
    /// The name in files and in `--model-dir`: `skill`, `A` ... `D`.
    fn name(self) -> String {
        match self {
            Column::Skill => "skill".to_owned(),
            Column::Object(o) => letter(o).to_owned(),
        }
    }

    /// The column's header.
    fn header(self) -> String {
        match self {
            Column::Skill => "skill transfer (A)".to_owned(),
            Column::Object(o) => format!("object {} ({})", index(o), letter(o)),
        }
    }

    /// The hammer the trials hold.
    fn object(self) -> ObjectVariant {
        match self {
            Column::Skill => ObjectVariant::A,
            Column::Object(o) => o,
        }
    }

    /// Index into [`Row::thesis`].
    fn thesis_index(self) -> usize {
        match self {
            Column::Skill => 0,
            Column::Object(o) => index(o),
        }
    }
}

fn letter(o: ObjectVariant) -> &'static str {
    match o {
        ObjectVariant::A => "A",
        ObjectVariant::B => "B",
        ObjectVariant::C => "C",
        ObjectVariant::D => "D",
    }
}

/// The thesis's object number of a hammer (A-D are objects 1-4).
fn index(o: ObjectVariant) -> usize {
    match o {
        ObjectVariant::A => 1,
        ObjectVariant::B => 2,
        ObjectVariant::C => 3,
        ObjectVariant::D => 4,
    }
}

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
    /// How the generated demos store their frames (`gen --image-format`).
    #[arg(long, value_enum, default_value_t = ImageFormat::default())]
    pub image_format: ImageFormat,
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

/// What a cell produced.
#[derive(serde::Serialize)]
struct CellOut {
    row: Row,
    column: String,
    object: ObjectVariant,
    provider: &'static str,
    /// `measured` or `not trained`.
    status: &'static str,
    trials: usize,
    successes: usize,
    success_rate: Option<f64>,
    median_steps_success: Option<f64>,
    thesis: Option<String>,
    models: Vec<PathBuf>,
    demo: Option<PathBuf>,
    store: Option<PathBuf>,
    reused_trials: usize,
    speed_violations: usize,
    limit_violations: usize,
}

impl CellOut {
    /// The cell as printed: `k/N p%`, or `not trained`.
    fn figure(&self) -> String {
        match self.success_rate {
            Some(r) => format!("{}/{} {:.0}%", self.successes, self.trials, 100.0 * r),
            None => self.status.to_owned(),
        }
    }
}

/// The table's context: the arguments and what the stages made.
struct Table<'a> {
    args: &'a Args,
    threads: usize,
    /// Training records of the behaviour-cloning runs used.
    bc_runs: Vec<serde_json::Value>,
}

impl Table<'_> {
    /// The kinesthetic demo set of hammer `o`: generated unless there (refused under
    /// `--merge`, which makes nothing).
    fn demos(&self, o: ObjectVariant) -> anyhow::Result<PathBuf> {
        let request = GenRequest {
            task: TaskName::Hammering,
            variant: o,
            kind: VideoKind::Kinesthetic,
            videos: self.args.demos,
            frames: self.args.demo_frames,
            variation: None,
            clutter: 1,
            seed: self.args.seed,
            out_dir: self.args.out.join("demos").join(letter(o)),
            threads: self.threads,
            image_format: self.args.image_format,
        };
        anyhow::ensure!(
            !self.args.shards.merge || crate::table51::has_mcap(&request.out_dir),
            "--merge: {} holds no demos; run the shards first (`--plan` lists them)",
            request.out_dir.display()
        );
        crate::table51::ensure_videos(&request)?;
        Ok(request.out_dir)
    }

    /// The behaviour-cloning run of a column: trained (or resumed) unless a finished run of
    /// these settings is there; another run's settings are refused.
    fn bc_run(&mut self, column: Column) -> anyhow::Result<PathBuf> {
        let (name, objects): (String, Vec<ObjectVariant>) = match column {
            Column::Skill => ("skill".to_owned(), vec![ObjectVariant::A]),
            Column::Object(_) => (
                format!(
                    "objects-{}",
                    GENERALISATION_OBJECTS.map(letter).concat()
                ),
                GENERALISATION_OBJECTS.to_vec(),
            ),
        };
        let dir = self.args.out.join("bc").join(name);
        let config = self
            .args
            .bc
            .config(self.args.epochs, self.args.lr, self.args.batch, self.args.seed);
        let run = RunDir::new(&dir);
        if run.has_model() {
            let saved = run
                .load_bc_config()
                .with_context(|| format!("reading {}", dir.display()))?;
            anyhow::ensure!(
                saved == config,
                "{} holds a behaviour-cloning run trained with other settings than this \
                 table's (compare its run.json): remove it or choose another --out",
                dir.display()
            );
            eprintln!("table7: reusing the behaviour-cloning run {}", dir.display());
            let report: Option<serde_json::Value> = std::fs::read(dir.join("report.json"))
                .ok()
                .and_then(|b| serde_json::from_slice(&b).ok());
            self.bc_runs.push(json!({
                "run": dir, "objects": objects, "reused": true,
                "train_secs": report.as_ref().map(|r| r["train"]["wall_secs"].clone()),
                "report": report,
            }));
            return Ok(dir);
        }
        anyhow::ensure!(
            !self.args.shards.merge,
            "--merge: {} holds no trained run; run its shard first (`--plan` lists them)",
            dir.display()
        );
        let data = objects
            .iter()
            .map(|&o| self.demos(o))
            .collect::<anyhow::Result<Vec<_>>>()?;
        eprintln!("table7: training behaviour cloning -> {}", dir.display());
        let report = train_bc_run(&config, &data, &run, true, true, self.args.device)
            .with_context(|| format!("training {}", dir.display()))?;
        self.bc_runs.push(json!({
            "run": dir, "objects": objects, "reused": false,
            "train_secs": report.train.wall_secs,
            "report": crate::train::bc_report_json(&dir, &report),
        }));
        Ok(dir)
    }

    /// The servo settings of a cell, or `None` for a learned cell without runs.
    fn config(&mut self, row: Row, column: Column) -> anyhow::Result<Option<ServoConfig>> {
        let mut config = ServoConfig::new(TaskName::Hammering, row.provider());
        config.trials = self.args.trials;
        config.seed = self.args.seed;
        config.object = column.object();
        // The thesis's protocol (7.3): a random start pose; the grasp offset is drawn for
        // every trial whatever the start protocol.
        config.start = StartProtocol::RandomPose;
        match row {
            Row::Replay => {
                let dir = self.demos(column.object())?;
                let first = geotask_trainers::video::list_videos(&dir)?
                    .into_iter()
                    .next()
                    .with_context(|| format!("{}: no video in it", dir.display()))?;
                config.demo = Some(first);
            }
            Row::Bc => {
                config.models = vec![self.bc_run(column)?];
                // The width the demos were recorded at (`servo --features bc`'s default).
                config.image_width_px = 640;
            }
            Row::Learned => {
                let Some(root) = &self.args.model_dir else {
                    return Ok(None);
                };
                let runs: Vec<PathBuf> = ["pp", "ll"]
                    .iter()
                    .map(|c| root.join(column.name()).join(c))
                    .collect();
                if !runs.iter().all(|r| RunDir::new(r).has_model()) {
                    return Ok(None);
                }
                config.models = runs;
                config.image_width_px = 640;
            }
            Row::Oracle | Row::CalibratedIbvs | Row::HandTracking => {}
        }
        config.validate()?;
        Ok(Some(config))
    }

    /// Runs (or reads back) a cell's trials.
    fn cell(&mut self, row: Row, column: Column) -> anyhow::Result<CellOut> {
        let thesis = row.thesis().map(|t| t[column.thesis_index()].to_string());
        let mut out = CellOut {
            row,
            column: column.name(),
            object: column.object(),
            provider: row.provider().as_str(),
            status: "not trained",
            trials: 0,
            successes: 0,
            success_rate: None,
            median_steps_success: None,
            thesis,
            models: Vec::new(),
            demo: None,
            store: None,
            reused_trials: 0,
            speed_violations: 0,
            limit_violations: 0,
        };
        let Some(config) = self.config(row, column)? else {
            return Ok(out);
        };
        // Rows that train nothing run the same trials in the skill column as on hammer A.
        let key = if row.trains() {
            column.name()
        } else {
            letter(column.object()).to_owned()
        };
        let dir = self
            .args
            .out
            .join("trials")
            .join(format!("{}-{key}", row.name()));
        let store = TrialStore::open(&dir, &config)?;
        if self.args.shards.merge
            && let Some(t) = (0..config.trials).find(|&t| store.load(t).is_none())
        {
            anyhow::bail!(
                "--merge: trial {t} of {} {} is not in {}; run its shard first (`--plan` lists \
                 them)",
                row.name(),
                column.name(),
                dir.display()
            );
        }
        eprintln!("table7: {} {}", row.name(), column.header());
        let outcome = crate::servo::execute(&config, None, None, None, Some(&store), self.threads)?;
        let trials = &outcome.report.trials;
        out.status = "measured";
        out.trials = trials.len();
        out.successes = trials.iter().filter(|t| t.success).count();
        out.success_rate = Some(outcome.report.success_rate);
        out.median_steps_success = outcome.report.median_steps_success;
        out.models = config.models;
        out.demo = config.demo;
        out.store = Some(dir);
        out.reused_trials = outcome.reused_trials;
        out.speed_violations = trials.iter().map(|t| t.speed_violations).sum();
        out.limit_violations = trials.iter().map(|t| t.limit_violations).sum();
        Ok(out)
    }
}

/// The protocol, as printed under the table.
fn protocol(args: &Args) -> String {
    format!(
        "hammering (PP + LL), {} trials a cell, seed {}; start: random pose (`servo --start \
         random-pose`: every controlled joint displaced uniformly in +-0.45 rad, at least \
         0.12 rad in all, every part visible); grasp: a random offset per trial (up to 1 cm \
         per axis and 5 degrees, drawn by the trial setup); success: the 3D goal and under \
         20 px at 580 held 10 frames, within 450 steps (15 s). Skill transfer: hammer A, \
         models trained on A; objects 1-4: hammers A-D, one model trained on A, B, C (D \
         unseen). Demos: {} kinesthetic demos of {} frames per hammer (replay plays the \
         first). hand-tracking runs `{}` (no hand-tracking provider yet).",
        args.trials,
        args.seed,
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
    anyhow::ensure!(!columns.is_empty(), "no column: give --objects or drop --no-skill");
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
            r["train_secs"].as_f64().map_or("-".into(), |s| format!("{s:.0}")),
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
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    for (name, bytes) in [
        ("table7.json", serde_json::to_vec_pretty(&doc)?),
        ("table7.md", md.into_bytes()),
    ] {
        let path = args.out.join(name);
        geotask_atomic::write(&path, &bytes)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    writeln!(
        human,
        "table: {} and {}",
        args.out.join("table7.json").display(),
        args.out.join("table7.md").display()
    )?;
    Report::new(&doc, human)
}
