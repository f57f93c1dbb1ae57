//! `cargo xtask servo`: closed-loop visual servoing of the simulated Gen3 (issue "uvs").

use crate::output::Report;
use anyhow::Context;
use geotask_sim::task::{ObjectVariant, TaskName};
use geotask_sim::world::Variation;
use geotask_system::baseline::replay::ReplayMode;
use geotask_system::log::RunLog;
use geotask_system::plot::write_curves;
use geotask_system::provider::{Faults, ProviderKind};
use geotask_system::servo::{
    Plan, ServoConfig, ServoReport, StartProtocol, StepRecord, TrialStore, run_stored,
};
use serde_json::json;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// Arguments of `servo`.
#[derive(clap::Args)]
pub struct Args {
    /// The task.
    #[arg(long)]
    pub task: TaskName,
    /// Feature provider.
    #[arg(long, default_value = "oracle")]
    pub features: ProviderKind,
    /// Number of trials.
    #[arg(long, default_value_t = 20)]
    pub trials: usize,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The object the arm holds (hammers A-D of Ch. 6; every task has variants A-D).
    #[arg(long, default_value = "A")]
    pub object: ObjectVariant,
    /// Environmental variation.
    #[arg(long)]
    pub variation: Option<Variation>,
    /// Gaussian pixel noise on every feature point (px).
    #[arg(long, default_value_t = 0.0)]
    pub noise_px: f64,
    /// Probability that a frame's features are dropped.
    #[arg(long, default_value_t = 0.0)]
    pub drop_rate: f64,
    /// Camera frames (30 Hz) before a trial times out. Default 450 (15 s), and 900 (30 s) for
    /// the Chapter 3 relevance providers (`pixel`, `pixel-oracle`), whose control step is 6
    /// frames and whose probes take 12 frames a joint (docs/UVS.md "Chapter 3").
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// Controlled joints, 1-based, comma-separated (default: as many as the task has error
    /// rows, in the order 2,4,6,1; the three-row tasks hammering, insertion, screwdriver and plug-in-6dof: 1,2,3).
    #[arg(long, value_delimiter = ',')]
    pub joints: Option<Vec<usize>>,
    /// How each trial's start is drawn: the goal displaced in the row space of the true image
    /// Jacobian (the documented figures), every controlled joint displaced at random, or
    /// (replay only) the demo's own first pose and grasp.
    #[arg(long, value_enum, default_value = "row-space")]
    pub start: StartProtocol,
    /// Width of the rendered camera image in pixels (the 640x480 camera scaled; errors are
    /// normalised, so success does not depend on it, but detail and speed do). Default 320,
    /// and 640 with `--features learned` (the width its runs' demos were recorded at).
    #[arg(long)]
    pub image_width: Option<u32>,
    /// Trained runs for `--features learned`, one per servoed constraint (a PP run and an LL
    /// run for hammering); constraints without a run are not servoed. One run for `pixel`
    /// (`train --algo inmaxent-pixel`) and for `bc` (`train --algo bc`).
    #[arg(long, num_args = 1..)]
    pub model: Vec<PathBuf>,
    /// The kinesthetic demo `--features replay` plays (`gen --kind kinesthetic`): an MCAP
    /// file, or a directory, whose first video by name is taken.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// How `--features replay` plays the demo: `relative` (its joint motion from the trial's
    /// start) or `absolute` (its joint positions themselves).
    #[arg(long, value_enum, default_value = "relative")]
    pub replay_mode: ReplayMode,
    /// Servo only these of the task's constraints (1-based, comma-separated; default all, or
    /// with `--features learned` those its runs cover).
    #[arg(long, value_delimiter = ',')]
    pub constraints: Option<Vec<usize>>,
    /// Rank every frame instead of tracking between rankings (Table 7.5's "w/o LSTT").
    #[arg(long)]
    pub no_lstt: bool,
    /// With the tracker: select on the first frame instead of after the motion probe.
    #[arg(long)]
    pub no_probe: bool,
    /// With the tracker: re-rank every this many frames.
    #[arg(long, default_value_t = geotask_system::lstt::LsttParams::default().rerank_period_frames)]
    pub rerank_every: usize,
    /// Exponential smoothing of the servoed error in [0, 1) (0: none; default the
    /// controller's, `UvsParams::error_smoothing`).
    #[arg(long)]
    pub error_smoothing: Option<f64>,
    /// Broyden step alpha in (0, 1] (default the controller's, `UvsParams::broyden_alpha`).
    #[arg(long)]
    pub broyden_alpha: Option<f64>,
    /// The controller's converged stop: error bound in normalised units (default the
    /// controller's, `UvsParams::converged_error`).
    #[arg(long)]
    pub converged_error: Option<f64>,
    /// The converged stop's window in steps (default `UvsParams::converged_frames`).
    #[arg(long)]
    pub converged_frames: Option<usize>,
    /// The safety envelope: the controller stops rather than command a controlled joint
    /// farther than this from its start (rad; default `UvsParams::max_excursion_rad`).
    #[arg(long)]
    pub max_excursion_rad: Option<f64>,
    /// Worker threads for the trials (default: available cores; the figures do not depend
    /// on it).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Consecutive frames the success condition must hold (default the config's,
    /// `ServoConfig::success_hold_frames`).
    #[arg(long)]
    pub success_hold_frames: Option<usize>,
    /// Write the control curves of the first trial (Fig. 7.7) to this PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Replace the --plot and --log files if they exist.
    #[arg(long)]
    pub force: bool,
    /// Write the run to this MCAP file, for Foxglove (docs/UVS.md): the raw camera frames
    /// (`/camera/image_raw`, `sensor_msgs/msg/Image`) with `/camera/camera_info`, the
    /// features and constraint as `foxglove.ImageAnnotations` (`/camera/annotations`), the
    /// arm as `sensor_msgs/msg/JointState` (`/joint_states`), and the error, command and
    /// condition number per step as flat JSON (`/servo/telemetry`).
    #[arg(long)]
    pub log: Option<PathBuf>,
}

/// Builds the config from the arguments.
pub fn config(args: &Args) -> anyhow::Result<ServoConfig> {
    let mut config = ServoConfig::new(args.task, args.features);
    config.trials = args.trials;
    config.seed = args.seed;
    config.variation = args.variation;
    config.object = args.object;
    config.faults = Faults::new(args.noise_px, args.drop_rate)?;
    config.max_steps = args.max_steps.unwrap_or(if args.features.is_relevance() {
        geotask_system::servo::RELEVANCE_MAX_STEPS
    } else {
        config.max_steps
    });
    config.image_width_px = args.image_width.unwrap_or(match args.features {
        // The width the runs' demos were recorded at.
        ProviderKind::Learned | ProviderKind::Bc => 640,
        _ => config.image_width_px,
    });
    config.replay = args.replay_mode;
    config.demo = match &args.data {
        Some(d) => Some(
            geotask_trainers::video::list_videos(d)?
                .into_iter()
                .next()
                .ok_or_else(|| anyhow::anyhow!("{}: no video in it", d.display()))?,
        ),
        None => None,
    };
    config.models.clone_from(&args.model);
    config.lstt.enabled = !args.no_lstt;
    config.lstt.probe = !args.no_probe;
    if let Some(c) = &args.constraints {
        if c.contains(&0) {
            anyhow::bail!("--constraints are numbered from 1");
        }
        config.constraints = c.iter().map(|c| c - 1).collect();
    }
    config.lstt.rerank_period_frames = args.rerank_every;
    if let Some(a) = args.error_smoothing {
        config.uvs.error_smoothing = a;
    }
    if let Some(e) = args.converged_error {
        config.uvs.converged_error = e;
    }
    if let Some(n) = args.converged_frames {
        config.uvs.converged_frames = n;
    }
    if let Some(r) = args.max_excursion_rad {
        config.uvs.max_excursion_rad = r;
    }
    if let Some(n) = args.success_hold_frames {
        config.success_hold_frames = n;
    }
    if let Some(a) = args.broyden_alpha {
        config.uvs.broyden_alpha = a;
    }
    config.start = args.start;
    if let Some(j) = &args.joints {
        if j.contains(&0) {
            anyhow::bail!("--joints are numbered from 1 (joint 1 is the base)");
        }
        config.uvs.joints = j.iter().map(|j| j - 1).collect();
    }
    config.validate()?;
    Ok(config)
}

/// Runs the trials and reports.
pub fn run_cmd(args: Args) -> anyhow::Result<Report> {
    let config = config(&args)?;
    if !args.force {
        for (p, what) in [(&args.plot, "a plot"), (&args.log, "a run log")] {
            if let Some(p) = p {
                crate::output::refuse_existing(p, what, "--force")?;
            }
        }
    }
    let outcome = execute(
        &config,
        args.plot.as_deref(),
        args.log.as_deref(),
        None,
        None,
        args.threads.unwrap_or_else(crate::output::all_cores),
    )?;
    Report::new(&outcome.json, outcome.human)
}

/// What [`execute`] returns: the report, its human text and its JSON document.
pub struct Outcome {
    /// The trials.
    pub report: ServoReport,
    /// The table printed for people.
    pub human: String,
    /// The `--json` document.
    pub json: serde_json::Value,
    /// Trials read back from the store instead of run.
    pub reused_trials: usize,
}

/// Runs `config`'s trials with a progress bar, writing the curves of trial 0 to `plot` and
/// the first `log_trials` trials (all when `None`) to the MCAP `log`. With a `store`, each
/// finished trial is kept there and the stored ones are reused (those the plot or the log
/// show are run again: they are seeded, so they give their stored outcome).
pub fn execute(
    config: &ServoConfig,
    plot: Option<&Path>,
    log_path: Option<&Path>,
    log_trials: Option<usize>,
    store: Option<&TrialStore>,
    threads: usize,
) -> anyhow::Result<Outcome> {
    let mut log = match log_path {
        Some(path) => Some(
            RunLog::create(path, config).with_context(|| format!("creating {}", path.display()))?,
        ),
        None => None,
    };
    let bar = indicatif::ProgressBar::new(config.trials as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "servo {msg} [{bar:30}] {pos}/{len} trials, eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message(config.task.as_str());
    let mut first: Vec<StepRecord> = Vec::new();
    let observed = match (log_path, log_trials) {
        (Some(_), None) => config.trials,
        (Some(_), Some(n)) => n.max(usize::from(plot.is_some())),
        (None, _) => usize::from(plot.is_some()),
    };
    let (report, reused) = run_stored(
        config,
        Plan {
            store,
            observed,
            threads,
        },
        |view| {
            if view.trial == 0 {
                first.push(view.record.clone());
            }
            if let Some(log) = log.as_mut()
                && log_trials.is_none_or(|n| view.trial < n)
            {
                log.write(view)?;
            }
            Ok(())
        },
        |done| bar.set_position(done as u64),
    )?;
    bar.finish_and_clear();
    if let Some(log) = log {
        log.finish()?;
    }
    let mut human = String::new();
    if let (Some(store), true) = (store, reused > 0) {
        writeln!(
            human,
            "{reused} finished trial(s) read back from {}",
            store.dir().display()
        )?;
    }
    writeln!(
        human,
        "servo {} with {}, {} start: success {:.0}% of {} trials, median {} steps (successes)",
        config.task,
        config.provider.as_str(),
        config.start.as_str(),
        100.0 * report.success_rate,
        report.trials.len(),
        report
            .median_steps_success
            .map_or("-".into(), |m| format!("{m:.0}"))
    )?;
    for (i, t) in report.trials.iter().enumerate() {
        writeln!(
            human,
            "  trial {i:2}: {} in {:3} steps, image {:6.1} px, position {:.4} m, angle {:.3} rad, max speed {:.3} rad/s, {} re-estimations, features {:.0}% of steps, correct {:.0}%",
            if t.success { "success" } else { "FAIL   " },
            t.steps,
            t.final_image_error_px,
            t.final_position_error_m,
            t.final_angle_error_rad,
            t.max_joint_speed,
            t.reestimations,
            100.0 * t.features_share,
            100.0 * t.correct_share
        )?;
    }
    if let Some(path) = plot {
        let r = write_curves(&first, path)?;
        writeln!(
            human,
            "curves of trial 0 -> {} (top: image error px@580 in [{:.1}, {:.1}]; middle: joint velocity rad/s in [{:.2}, {:.2}]; bottom: log10 condition number in [{:.2}, {:.2}])",
            path.display(),
            r[0].min,
            r[0].max,
            r[1].min,
            r[1].max,
            r[2].min,
            r[2].max
        )?;
    }
    if let Some(path) = log_path {
        writeln!(
            human,
            "run log (MCAP, opens in Foxglove) -> {}",
            path.display()
        )?;
    }
    // Every trial's full record (`system::TrialResult`: success, errors, safety counters,
    // the controller's final mode, the excursion and the runaway flags).
    let trials: Vec<_> = report
        .trials
        .iter()
        .map(|t| serde_json::to_value(t).unwrap_or_default())
        .collect();
    let json = json!({
        "task": config.task, "provider": config.provider, "start": config.start,
        "models": config.models, "lstt": config.lstt.enabled,
        "demo": config.demo, "replay_mode": config.replay,
        "success_rate": report.success_rate, "median_steps_success": report.median_steps_success,
        "trials": trials, "plot": plot, "log": log_path,
    });
    Ok(Outcome {
        report,
        human,
        json,
        reused_trials: reused,
    })
}
