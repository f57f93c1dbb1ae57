//! `cargo xtask gen`: simulated videos of a task as MCAP demo sets (one file per video), with
//! a progress bar on stderr and an optional annotated contact sheet.

use std::path::PathBuf;

use geotask_sim::generate::{GenRequest, ImageFormat, JPEG_QUALITY, generate};
use geotask_sim::task::{ObjectVariant, TaskName};
use geotask_sim::video::VideoKind;
use geotask_sim::world::Variation;

use crate::output::Report;

/// `--image-format` and `--jpeg-quality`: how generated videos store their frames, taken by
/// every command that generates videos (docs/DATASET.md "Image formats").
#[derive(clap::Args, Debug, Clone, Copy, Default)]
pub struct ImageArgs {
    /// How frames are stored: raw `rgb8` (zstd chunks), PNG or JPEG `CompressedImage`.
    #[arg(long, value_enum, default_value_t = ImageFormat::default())]
    pub image_format: ImageFormat,
    /// JPEG quality 1..=100, with `--image-format jpeg` only [default: 90].
    #[arg(long)]
    pub jpeg_quality: Option<u8>,
}

impl ImageArgs {
    /// The request's `jpeg_quality`: the default made explicit with JPEG (so the stamp of a
    /// folder of JPEG videos names its quality), the given one otherwise (which
    /// `GenRequest::validate` refuses with raw or PNG).
    pub fn jpeg_quality(&self) -> Option<u8> {
        match self.image_format {
            ImageFormat::Jpeg => Some(self.jpeg_quality.unwrap_or(JPEG_QUALITY)),
            ImageFormat::Raw | ImageFormat::Png => self.jpeg_quality,
        }
    }
}

/// Arguments of `gen`.
#[derive(clap::Args)]
pub struct Args {
    /// The task.
    #[arg(long)]
    task: TaskName,
    /// Object variant.
    #[arg(long, default_value = "A")]
    object: ObjectVariant,
    /// Who performs.
    #[arg(long, default_value = "human")]
    kind: VideoKind,
    /// Number of videos.
    #[arg(long, default_value_t = 1)]
    videos: u32,
    /// Frames per video (400 = about 13 s at 30 fps).
    #[arg(long, default_value_t = 400)]
    frames: u32,
    /// Environmental variation.
    #[arg(long)]
    variation: Option<Variation>,
    /// Background clutter 0..=2.
    #[arg(long, default_value_t = 1)]
    clutter: u8,
    /// Seed (same arguments and seed give byte-identical files).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (default: available cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Also write a contact sheet of the first video with its ground truth drawn.
    #[arg(long)]
    preview: Option<PathBuf>,
    /// How frames are stored.
    #[command(flatten)]
    image: ImageArgs,
    /// Replace videos (and the preview) that already exist in --out.
    #[arg(long)]
    force: bool,
}

/// Generates the videos.
pub fn run(args: Args) -> anyhow::Result<Report> {
    let req = GenRequest {
        task: args.task,
        variant: args.object,
        kind: args.kind,
        videos: args.videos,
        frames: args.frames,
        variation: args.variation,
        clutter: args.clutter,
        seed: args.seed,
        out_dir: args.out.clone(),
        threads: args.threads.unwrap_or_else(crate::output::all_cores),
        image_format: args.image.image_format,
        jpeg_quality: args.image.jpeg_quality(),
    };
    if !args.force {
        for i in 0..req.videos {
            crate::output::refuse_existing(
                &req.out_dir.join(req.file_name(i)),
                "a video",
                "--force",
            )?;
        }
        if let Some(p) = &args.preview {
            crate::output::refuse_existing(p, "a preview", "--force")?;
        }
    }
    let total = u64::from(req.videos) * u64::from(req.frames);
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} frames, {per_sec}, eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_message(format!("gen {}", req.task));
    let started = std::time::Instant::now();
    let videos = generate(&req, args.preview.as_deref(), &|| bar.inc(1))?;
    bar.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    let bytes: u64 = videos.iter().map(|v| v.bytes).sum();
    let successes = videos.iter().filter(|v| v.ends_in_success).count();
    let mut human = format!(
        "{} {} video(s) of {} ({} frames each) in {secs:.1} s -> {} ({:.1} MB); {successes}/{} end in success",
        videos.len(),
        req.kind.as_str(),
        req.task,
        req.frames,
        req.out_dir.display(),
        bytes as f64 / 1e6,
        videos.len()
    );
    if let Some(p) = &args.preview {
        human.push_str(&format!("\npreview: {}", p.display()));
    }
    Report::new(
        &serde_json::json!({ "request": req, "videos": videos, "seconds": secs, "preview": args.preview }),
        human,
    )
}
