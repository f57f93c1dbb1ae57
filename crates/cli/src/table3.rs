//! `cargo xtask table3`: Tables 3.1-3.3 of the thesis on the simulator — the Chapter 3
//! pixel-level task function (InMaxEnt-IRL on frame differences) driving the Gen3 by the
//! adaptive UVS of Algorithm 2, beside the same controller on the ground truth's relevance
//! (`pixel-oracle`: the controller's bound) and the thesis's figures.
//!
//! Orchestration only: demos by the simulator's `generate` (through `table51`'s
//! `ensure_videos`), training by the pixel trainer (`trainers::pixel`), trials by
//! [`crate::servo::execute`] with a [`TrialStore`] per cell, so an interrupted table resumes:
//! demo sets, trained runs (from their last checkpoint) and finished trials are reused.
//!
//! Its cells spread over machines like `table7`'s (`--plan`, `--shard I/N`, `--merge`): the
//! plan's units are the cells, except that the pixel cells sharing one trained run (a task
//! and a demo count: Table 3.2's seven variations and 3.1's stack-blocks, 3.1's and 3.3's
//! 11-demo plug-in) are one unit, so two shards never train one run.

use std::path::{Path, PathBuf};

use anyhow::Context;
use geotask_sim::generate::GenRequest;
use geotask_sim::task::{ObjectVariant, TaskName, TaskScene};
use geotask_sim::video::VideoKind;
use geotask_sim::world::Variation;
use geotask_system::provider::ProviderKind;
use geotask_system::servo::{ServoConfig, TrialStore};
use geotask_taskfn::DeviceChoice;
use geotask_trainers::pixel::{PixelRunConfig, train_pixel_run};
use geotask_trainers::run::RunDir;
use serde::Serialize;
use serde_json::json;

use crate::output::Report;

/// One of the thesis's three Chapter 3 tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
pub enum Table {
    /// Table 3.1: the four tasks with 11 demos.
    #[value(name = "3.1")]
    #[serde(rename = "3.1")]
    Tasks,
    /// Table 3.2: the seven variations (stack-blocks, 11 demos).
    #[value(name = "3.2")]
    #[serde(rename = "3.2")]
    Variations,
    /// Table 3.3: plug-in with 1, 5 and 11 demos.
    #[value(name = "3.3")]
    #[serde(rename = "3.3")]
    Demos,
}

/// Arguments of `table3`.
#[derive(clap::Args)]
pub struct Args {
    /// The tables to run (default all three).
    #[arg(long, value_delimiter = ',', default_value = "3.1,3.2,3.3")]
    pub tables: Vec<Table>,
    /// The providers of each cell: the learned pixel task function and the oracle relevance.
    #[arg(long, value_delimiter = ',', default_value = "pixel,pixel-oracle")]
    pub providers: Vec<ProviderKind>,
    /// Trials per cell (the thesis ran 10).
    #[arg(long, default_value_t = 20)]
    pub trials: usize,
    /// Human demos of Tables 3.1 and 3.2 (the thesis's 11).
    #[arg(long, default_value_t = 11)]
    pub demos: u32,
    /// Frames per generated demo.
    #[arg(long, default_value_t = 200)]
    pub demo_frames: u32,
    /// Training epochs of each pixel run (default: the trainer's).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Seed of every random choice (demos, training, trials).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder: demos, runs, trials per cell, `table.json`.
    #[arg(long, default_value = "out/table3")]
    pub out: PathBuf,
    /// Worker threads for the trials (default all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// How the generated demos store their frames (`gen --image-format`, `--jpeg-quality`).
    #[command(flatten)]
    pub image: crate::r#gen::ImageArgs,
    /// Cells over machines: `--plan`, `--shard I/N` (plan order: the tables, each table's
    /// providers, each provider's cells, the pixel cells of one run one unit; a shard writes
    /// no table), `--merge` (trains and runs nothing: assembles the table from the stored
    /// trials).
    #[command(flatten)]
    pub shards: crate::output::ShardArgs,
}

/// One cell: a task, a provider, the demos its run learned from, a variation.
#[derive(Debug, Clone, Serialize)]
struct Cell {
    table: Table,
    task: TaskName,
    provider: ProviderKind,
    demos: u32,
    variation: Option<Variation>,
    /// The thesis's successes of 10 (`None` where its table has no legible figure).
    thesis_of_10: Option<u32>,
}

/// The thesis's Table 3.1 successes of 10 (read from the seed text: stack-blocks 7,
/// plug-in 6, screwdriver 0; plug-in-6dof's entry is not legible there, and the text calls
/// the 6-DOF task a failure).
fn thesis_31(task: TaskName) -> Option<u32> {
    match task {
        TaskName::StackBlocks => Some(7),
        TaskName::PlugIn => Some(6),
        TaskName::Screwdriver => Some(0),
        _ => None,
    }
}

/// Table 3.2's settings in the thesis's order, with its successes of 10.
const THESIS_32: [(Variation, u32); 7] = [
    (Variation::ChangeTarget1, 5),
    (Variation::ChangeTarget2, 2),
    (Variation::BackgroundMessy, 4),
    (Variation::ExtraObject, 9),
    (Variation::ToolOcclusion, 7),
    (Variation::TargetOcclusion, 6),
    (Variation::OppositeLight, 6),
];

/// Table 3.3's demo counts with the thesis's successes of 10.
const THESIS_33: [(u32, u32); 3] = [(1, 1), (5, 2), (11, 6)];

fn cells(args: &Args) -> Vec<Cell> {
    let mut out = Vec::new();
    for &table in &args.tables {
        for &provider in &args.providers {
            match table {
                Table::Tasks => {
                    for task in [
                        TaskName::StackBlocks,
                        TaskName::PlugIn,
                        TaskName::PlugIn6Dof,
                        TaskName::Screwdriver,
                    ] {
                        out.push(Cell {
                            table,
                            task,
                            provider,
                            demos: args.demos,
                            variation: None,
                            thesis_of_10: thesis_31(task),
                        });
                    }
                }
                Table::Variations => {
                    for (variation, thesis) in THESIS_32 {
                        out.push(Cell {
                            table,
                            task: TaskName::StackBlocks,
                            provider,
                            demos: args.demos,
                            variation: Some(variation),
                            thesis_of_10: Some(thesis),
                        });
                    }
                }
                Table::Demos => {
                    for (demos, thesis) in THESIS_33 {
                        out.push(Cell {
                            table,
                            task: TaskName::PlugIn,
                            provider,
                            demos,
                            variation: None,
                            thesis_of_10: Some(thesis),
                        });
                    }
                }
            }
        }
    }
    out
}

/// The demo set of `demos` human videos of `task` (generated once, then reused).
fn demo_set(args: &Args, task: TaskName, demos: u32) -> anyhow::Result<PathBuf> {
    let dir = args.out.join(format!(
        "demos/{task}-{demos}x{}-seed{}",
        args.demo_frames, args.seed
    ));
    crate::table51::ensure_videos(&GenRequest {
        task,
        variant: ObjectVariant::A,
        kind: VideoKind::Human,
        videos: demos,
        frames: args.demo_frames,
        variation: None,
        clutter: 1,
        seed: args.seed,
        out_dir: dir.clone(),
        threads: crate::output::all_cores(),
        image_format: args.image.image_format,
        jpeg_quality: args.image.jpeg_quality(),
    })?;
    Ok(dir)
}

/// The folder of the pixel run of `task` learned from `demos` demos.
fn pixel_run_dir(args: &Args, task: TaskName, demos: u32) -> PathBuf {
    args.out
        .join(format!("runs/{task}-{demos}demos-seed{}", args.seed))
}

/// The pixel run of `task` learned from `demos` demos (trained once, resumed if cut; under
/// `--merge`, which trains nothing, a finished run or an error naming its folder).
fn pixel_run(args: &Args, task: TaskName, demos: u32) -> anyhow::Result<PathBuf> {
    let run = pixel_run_dir(args, task, demos);
    anyhow::ensure!(
        !args.shards.merge || RunDir::new(&run).has_model(),
        "--merge: {} holds no trained run; run its shard first (`--plan` lists them)",
        run.display()
    );
    let data = demo_set(args, task, demos)?;
    let config = pixel_config(task, args.seed, args.epochs)?;
    train_pixel(&config, &[data], &run).with_context(|| format!("training {}", run.display()))?;
    Ok(run)
}

/// The pixel run's settings for `task`: the trainer's defaults with `d` = the task error's
/// rows (so the relevance controller moves as many joints as the oracle and the point
/// providers, the joints that pin the 3D goal: docs/UVS.md "Which joints pin the goal"; the
/// thesis's `d` is "the task's DOF", 3 for these tasks, which leaves a PP task's third joint
/// in the image's null space).
fn pixel_config(
    task: TaskName,
    seed: u64,
    epochs: Option<usize>,
) -> anyhow::Result<PixelRunConfig> {
    let rows = TaskScene::new(task, ObjectVariant::A, 0)?
        .constraints
        .iter()
        .map(|c| c.kind().dim())
        .sum();
    let mut config = PixelRunConfig::default();
    config.model.dof = rows;
    config.training.seed = seed;
    if let Some(e) = epochs {
        config.training.epochs = e;
    }
    config.validate()?;
    Ok(config)
}

/// Trains the pixel run `config` into `run` from `data`, or reuses a finished one with these
/// settings (a finished run of other settings is refused, naming it); a cut run resumes
/// from its last checkpoint.
fn train_pixel(config: &PixelRunConfig, data: &[PathBuf], run: &Path) -> anyhow::Result<()> {
    let dir = RunDir::new(run);
    if dir.has_model() {
        let saved = dir.load_pixel_config()?;
        anyhow::ensure!(
            &saved == config,
            "{} is a pixel run of other settings than this table's: remove it or choose \
             another --out",
            run.display()
        );
        eprintln!("table3: reusing the trained run {}", run.display());
        return Ok(());
    }
    let resume = dir.latest_checkpoint()?.is_some();
    eprintln!("table3: training {}", run.display());
    train_pixel_run(config, data, &dir, resume, true, DeviceChoice::Flex)?;
    Ok(())
}

/// A cell's name: its folder under `trials/` and its key in `table.json`.
fn cell_name(cell: &Cell) -> String {
    format!(
        "{}-{}-{}-{}demos{}",
        match cell.table {
            Table::Tasks => "3.1",
            Table::Variations => "3.2",
            Table::Demos => "3.3",
        },
        cell.task,
        cell.provider.as_str(),
        cell.demos,
        cell.variation
            .map(|v| format!("-{}", v.as_str()))
            .unwrap_or_default()
    )
}

/// Runs the tables and prints them.
pub fn run(args: Args) -> anyhow::Result<Report> {
    for &p in &args.providers {
        anyhow::ensure!(
            p.is_relevance(),
            "--providers {}: table3 runs the Chapter 3 relevance providers (pixel, pixel-oracle)",
            p.as_str()
        );
    }
    anyhow::ensure!(args.trials > 0, "--trials must be at least 1");
    anyhow::ensure!(args.demos > 0, "--demos must be at least 1");
    let cells = cells(&args);
    let unit_of = units(&cells);
    if let Some(plan) = args
        .shards
        .plan(unit_of.iter().max().map_or(0, |u| u + 1))?
    {
        return Ok(plan);
    }
    let shard = args.shards.shard();
    let sharded = shard != geotask_system::campaign::Shard::ALL;
    let threads = args.threads.unwrap_or_else(crate::output::all_cores);
    let mut rows = Vec::new();
    let mut human = String::from(
        "table  task          provider      demos variation          success  final px (mean +- sd)  thesis\n",
    );
    let mine = cells
        .into_iter()
        .zip(unit_of)
        .filter(|(_, unit)| shard.contains(*unit))
        .map(|(cell, _)| cell);
    for cell in mine {
        let mut config = ServoConfig::new(cell.task, cell.provider);
        config.trials = args.trials;
        config.seed = args.seed;
        config.variation = cell.variation;
        config.max_steps = geotask_system::servo::RELEVANCE_MAX_STEPS;
        if cell.provider == ProviderKind::Pixel {
            config.models = vec![pixel_run(&args, cell.task, cell.demos)?];
        }
        config.validate()?;
        let name = cell_name(&cell);
        let dir = args.out.join("trials").join(&name);
        let store = TrialStore::open(&dir, &config)?;
        if args.shards.merge
            && let Some(t) = (0..config.trials).find(|&t| store.load(t).is_none())
        {
            anyhow::bail!(
                "--merge: trial {t} of {name} is not in {}; run its shard first (`--plan` \
                 lists them)",
                dir.display()
            );
        }
        eprintln!("table3: {name}");
        let outcome = crate::servo::execute(&config, None, None, Some(0), Some(&store), threads)
            .with_context(|| format!("cell {name}"))?;
        let trials = &outcome.report.trials;
        let finals: Vec<f64> = trials
            .iter()
            .filter(|t| t.success)
            .map(|t| t.final_image_error_px)
            .collect();
        let (mean, sd) = mean_sd(&finals);
        let successes = trials.iter().filter(|t| t.success).count();
        human.push_str(&format!(
            "{:<6} {:<13} {:<13} {:>5} {:<18} {:>3}/{:<3}  {:>6.1} +- {:<5.1}        {}\n",
            match cell.table {
                Table::Tasks => "3.1",
                Table::Variations => "3.2",
                Table::Demos => "3.3",
            },
            cell.task.to_string(),
            cell.provider.as_str(),
            cell.demos,
            cell.variation.map_or("-", Variation::as_str),
            successes,
            trials.len(),
            mean,
            sd,
            cell.thesis_of_10
                .map_or_else(|| "n/a".to_owned(), |t| format!("{t}/10"))
        ));
        rows.push(json!({
            "cell": name, "table": cell.table, "task": cell.task, "provider": cell.provider,
            "demos": cell.demos, "variation": cell.variation, "trials": trials.len(),
            "successes": successes, "success_rate": outcome.report.success_rate,
            "final_px_of_successes": {"mean": mean, "sd": sd},
            "median_steps_success": outcome.report.median_steps_success,
            "thesis_successes_of_10": cell.thesis_of_10, "models": config.models,
        }));
    }
    let table = json!({ "seed": args.seed, "trials": args.trials, "rows": rows });
    if sharded {
        human.push_str(&format!(
            "shard {shard}: its cells ran into {}; `--merge` (or the command without --shard) \
             writes the table",
            args.out.display()
        ));
        return Report::new(&table, human);
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let path = args.out.join("table.json");
    geotask_taskfn::write_atomic(&path, &serde_json::to_vec_pretty(&table)?)
        .with_context(|| format!("writing {}", path.display()))?;
    human.push_str(&format!("table -> {}", path.display()));
    Report::new(&table, human)
}

/// Each cell's unit of the plan, numbered in order of first appearance: each cell is a unit
/// of its own, except that the pixel cells of one trained run (one task and demo count) share
/// the unit of the first of them.
fn units(cells: &[Cell]) -> Vec<usize> {
    let mut next = 0;
    let mut unit_of: Vec<usize> = Vec::with_capacity(cells.len());
    for (i, cell) in cells.iter().enumerate() {
        let shared = (0..i).find(|&j| {
            cell.provider == ProviderKind::Pixel
                && cells[j].provider == ProviderKind::Pixel
                && (cells[j].task, cells[j].demos) == (cell.task, cell.demos)
        });
        unit_of.push(match shared {
            Some(j) => unit_of[j],
            None => {
                next += 1;
                next - 1
            }
        });
    }
    unit_of
}

/// Mean and sample standard deviation (0 for fewer than two values; NaN-free).
pub(crate) fn mean_sd(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (0.0, 0.0);
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let sd = if values.len() < 2 {
        0.0
    } else {
        (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    };
    (mean, sd)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cells_follow_the_thesis_tables() {
        let args = Args {
            tables: vec![Table::Tasks, Table::Variations, Table::Demos],
            providers: vec![ProviderKind::PixelOracle],
            trials: 1,
            demos: 11,
            demo_frames: 10,
            epochs: None,
            seed: 0,
            out: Path::new("unused").to_path_buf(),
            threads: None,
            image: crate::r#gen::ImageArgs::default(),
            shards: crate::output::ShardArgs::default(),
        };
        let c = cells(&args);
        assert_eq!(c.len(), 4 + 7 + 3);
        assert_eq!(c[4].variation, Some(Variation::ChangeTarget1));
        assert_eq!(
            c.iter().map(|c| c.thesis_of_10).collect::<Vec<_>>()[11..],
            [Some(1), Some(2), Some(6)]
        );
        assert_eq!(
            cell_name(&c[4]),
            "3.2-stack-blocks-pixel-oracle-11demos-change-target-1"
        );
        assert_eq!(mean_sd(&[1.0, 3.0]), (2.0, 2f64.sqrt()));
        // The oracle cells are one unit each; the pixel cells of one run share one.
        assert_eq!(units(&c), (0..14).collect::<Vec<_>>());
        let pixel = cells(&Args {
            providers: vec![ProviderKind::Pixel],
            ..args
        });
        // 3.1: four runs; 3.2 joins 3.1's stack-blocks run; 3.3: 1 and 5 demos new, 11
        // joins 3.1's plug-in.
        assert_eq!(units(&pixel), [0, 1, 2, 3, 0, 0, 0, 0, 0, 0, 0, 4, 5, 1]);
    }
}
