//! `cargo xtask teach`: from nothing to a servoed task (thesis Ch. 7) — human demo videos,
//! one task function trained per constraint, closed-loop trials of the simulated Gen3 with
//! the learned provider and the long/short-term tracker, the success table, the control
//! curves (Fig. 7.7) and a Foxglove run log.
//!
//! Orchestration only: the simulator's `generate`, the `train` subcommand's code
//! (`trainers::run`), and the `servo` subcommand's [`crate::servo::execute`]. Every stage
//! reuses what an earlier, interrupted `teach` into the same `--out` left complete: demo
//! sets with their videos, trained runs (training resumes from its last checkpoint), and
//! finished trials (`<out>/trials/`, [`geotask_system::servo::TrialStore`]).

use std::path::{Path, PathBuf};

use anyhow::Context;
use geotask_sim::generate::GenRequest;
use geotask_sim::task::{ObjectVariant, TaskName, TaskScene};
use geotask_sim::video::VideoKind;
use geotask_sim::world::Variation;
use geotask_system::provider::ProviderKind;
use geotask_system::servo::{ServoConfig, StartProtocol};
use geotask_taskfn::EncoderKind;
use geotask_trainers::run::{RunConfig, RunDir, TrainOptions};
use serde_json::json;

use crate::output::Report;

/// Arguments of `teach`.
#[derive(clap::Args)]
pub struct Args {
    /// The task (one with a robot: not folding).
    #[arg(long)]
    pub task: TaskName,
    /// Output folder (default `out/teach-<task>`): demos, runs, curves, run log, report.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Existing demo videos (MCAP files, bags or frame folders, or folders of them) instead
    /// of generated ones.
    #[arg(long, num_args = 1..)]
    pub data: Vec<PathBuf>,
    /// Trained runs, one per constraint to servo: skips the demos and the training.
    #[arg(long, num_args = 1..)]
    pub model: Vec<PathBuf>,
    /// The task's constraints to learn and servo (1-based, comma-separated; default all).
    #[arg(long, value_delimiter = ',')]
    pub constraints: Option<Vec<usize>>,
    /// Human demo videos to generate (Fig. 7.8 varies 1, 5, 10, 20).
    #[arg(long, default_value_t = 1)]
    pub demos: u32,
    /// Frames per generated demo (400: about 13 s at 30 fps, Table 5.1's demo).
    #[arg(long, default_value_t = 400)]
    pub demo_frames: u32,
    /// Training epochs per constraint.
    #[arg(long, default_value_t = RunConfig::new(geotask_geometry::ConstraintKind::PointToPoint, EncoderKind::Deep).training.epochs)]
    pub epochs: usize,
    /// Closed-loop trials.
    #[arg(long, default_value_t = 20)]
    pub trials: usize,
    /// Seed of every random choice (demos, training, trials).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// How each trial's start is drawn.
    #[arg(long, value_enum, default_value_t = StartProtocol::RowSpace)]
    pub start: StartProtocol,
    /// Environmental variation of the trials (e.g. occlusion: Table 7.5).
    #[arg(long)]
    pub variation: Option<Variation>,
    /// Rank every frame instead of tracking between rankings (Table 7.5's "w/o LSTT").
    #[arg(long)]
    pub no_lstt: bool,
    /// Trials written to the MCAP run log (each 640x480 frame is about 1 MB).
    #[arg(long, default_value_t = 1)]
    pub log_trials: usize,
    /// How the generated demos store their frames (`gen --image-format`, `--jpeg-quality`).
    #[command(flatten)]
    pub image: crate::r#gen::ImageArgs,
}

/// Generates the human demos into `dir` unless a set is already there.
fn demos(args: &Args, dir: &Path) -> anyhow::Result<()> {
    crate::table51::ensure_videos(&GenRequest {
        task: args.task,
        variant: ObjectVariant::A,
        kind: VideoKind::Human,
        videos: args.demos,
        frames: args.demo_frames,
        variation: None,
        clutter: 1,
        seed: args.seed,
        out_dir: dir.to_path_buf(),
        threads: crate::output::all_cores(),
        image_format: args.image.image_format,
        jpeg_quality: args.image.jpeg_quality(),
    })
}

/// Runs the whole pipeline and prints its report.
pub fn run(args: Args) -> anyhow::Result<Report> {
    let taught = execute(&args)?;
    Report::new(&taught.json, taught.human)
}

/// What [`execute`] returns.
pub struct Taught {
    /// The printed report.
    pub human: String,
    /// The `--json` document (also `report.json`).
    pub json: serde_json::Value,
    /// Share of successful trials.
    pub success_rate: f64,
}

/// Runs the whole pipeline.
pub fn execute(args: &Args) -> anyhow::Result<Taught> {
    if !args.task.has_robot() {
        anyhow::bail!(
            "task {} has no robot (human-only task): nothing to servo",
            args.task
        );
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("out/teach-{}", args.task)));
    let specs = TaskScene::new(args.task, ObjectVariant::A, 0)?.constraints;
    let chosen: Vec<usize> = match &args.constraints {
        Some(c) => {
            if let Some(bad) = c.iter().find(|&&i| i == 0 || i > specs.len()) {
                anyhow::bail!(
                    "--constraints {bad}: {} has constraints 1..={} ({:?})",
                    args.task,
                    specs.len(),
                    specs.iter().map(|s| s.kind()).collect::<Vec<_>>()
                );
            }
            c.iter().map(|i| i - 1).collect()
        }
        None => (0..specs.len()).collect(),
    };
    let mut runs = args.model.clone();
    let mut trained = Vec::new();
    if runs.is_empty() {
        let data = if args.data.is_empty() {
            let dir = out.join(format!(
                "demos-{}x{}-seed{}",
                args.demos, args.demo_frames, args.seed
            ));
            demos(args, &dir)?;
            vec![dir]
        } else {
            args.data.clone()
        };
        for &i in &chosen {
            let kind = specs[i].kind();
            let dir = out.join(format!("run-{}-{}", i + 1, kind.short_name()));
            if RunDir::new(&dir).has_model() {
                eprintln!("teach: reusing the trained run {}", dir.display());
            } else {
                let mut config = RunConfig::new(kind, EncoderKind::Deep);
                config.training.seed = args.seed;
                config.training.epochs = args.epochs;
                eprintln!(
                    "teach: training constraint {} ({}) -> {}",
                    i + 1,
                    kind.short_name(),
                    dir.display()
                );
                let report = crate::train::train(
                    &config,
                    &data,
                    &dir,
                    &TrainOptions {
                        resume: true,
                        progress: true,
                        ..TrainOptions::default()
                    },
                )
                .with_context(|| format!("training {}", dir.display()))?;
                trained.push(json!({ "run": dir, "epochs": report.train.epochs, "secs": report.train.wall_secs }));
            }
            runs.push(dir);
        }
    }
    let mut config = ServoConfig::new(args.task, ProviderKind::Learned);
    config.trials = args.trials;
    config.seed = args.seed;
    config.start = args.start;
    config.variation = args.variation;
    config.image_width_px = 640;
    config.models = runs.clone();
    config.lstt.enabled = !args.no_lstt;
    config.validate()?;
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let plot = out.join("curves.png");
    let log = out.join("run.mcap");
    let store = geotask_system::servo::TrialStore::open(out.join("trials"), &config)?;
    let outcome = crate::servo::execute(
        &config,
        Some(&plot),
        Some(&log),
        Some(args.log_trials),
        Some(&store),
        crate::output::all_cores(),
    )?;
    let mut human = format!(
        "teach {}: runs {}\n",
        args.task,
        runs.iter()
            .map(|r| r.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    human.push_str(&outcome.human);
    human.push_str(&format!(
        "learned closed loop: {:.0}% of {} trials (thesis Table 7.4, ours on hammering: 100%)\n",
        100.0 * outcome.report.success_rate,
        outcome.report.trials.len()
    ));
    let report = json!({
        "task": args.task, "runs": runs, "trained": trained,
        "resumed_trials": outcome.reused_trials, "servo": outcome.json,
    });
    let path = out.join("report.json");
    geotask_taskfn::write_atomic(&path, &serde_json::to_vec_pretty(&report)?)
        .with_context(|| format!("writing {}", path.display()))?;
    human.push_str(&format!("report -> {}", path.display()));
    Ok(Taught {
        human,
        json: report,
        success_rate: outcome.report.success_rate,
    })
}
