//! `cargo xtask render`: one frame of a task scene as a PNG (optionally with its ground truth drawn).

use std::path::PathBuf;

use anyhow::Context;
use geotask_sim::preview::{annotate, save_png};
use geotask_sim::task::{ObjectVariant, TaskName};
use geotask_sim::video::{Video, VideoKind, VideoSpec};
use geotask_sim::world::{Variation, WorldConfig};

use crate::output::Report;

/// Arguments of `render`.
#[derive(clap::Args)]
pub struct Args {
    /// The task.
    #[arg(long)]
    task: TaskName,
    /// Object variant.
    #[arg(long, default_value = "A")]
    object: ObjectVariant,
    /// Environmental variation.
    #[arg(long)]
    variation: Option<Variation>,
    /// Who holds the tool.
    #[arg(long, default_value = "human")]
    kind: VideoKind,
    /// Where along the video, 0 (start) to 1 (end).
    #[arg(long, default_value_t = 0.5)]
    phase: f64,
    /// Background clutter 0..=2.
    #[arg(long, default_value_t = 1)]
    clutter: u8,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Draw the ground truth (task-relevant points and edges).
    #[arg(long)]
    annotate: bool,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
    /// Replace the output if it exists.
    #[arg(long)]
    force: bool,
}

/// Renders the frame and writes it.
pub fn run(args: Args) -> anyhow::Result<Report> {
    if !args.force {
        crate::output::refuse_existing(&args.out, "a rendered frame", "--force")?;
    }
    let task = args.task;
    let mut world = WorldConfig::new(task);
    world.variant = args.object;
    world.variation = args.variation;
    world.clutter = args.clutter;
    world.seed = args.seed;
    let kind = args.kind;
    anyhow::ensure!(
        (0.0..=1.0).contains(&args.phase),
        "--phase {} not in [0, 1]",
        args.phase
    );
    let frames = 120;
    let mut video = Video::new(VideoSpec {
        frames,
        ..VideoSpec::new(world, kind)
    })?;
    let index = (args.phase * f64::from(frames - 1)).round() as usize;
    let started = std::time::Instant::now();
    let (frame, truth) = video.frame(index)?;
    let render_ms = started.elapsed().as_secs_f64() * 1e3;
    let img = if args.annotate {
        annotate(&frame, &truth)
    } else {
        frame.to_image()
    };
    save_png(&img, &args.out).with_context(|| format!("writing {}", args.out.display()))?;
    let human = format!(
        "{}: {} frame {index}/{frames} ({}x{}, {render_ms:.1} ms incl. ground truth) -> {}\nposition error {:.1} mm, angle error {:.1} deg, success {}",
        task,
        kind.as_str(),
        frame.width,
        frame.height,
        args.out.display(),
        truth.position_error_m * 1e3,
        truth.angle_error_rad.to_degrees(),
        truth.success
    );
    Report::new(
        &serde_json::json!({ "out": args.out, "frame": index, "render_ms": render_ms, "truth": truth }),
        human,
    )
}
