//! `cargo xtask export`: a trained run's task function in a format other tools read
//! (safetensors in PyTorch's layout, `geotask_taskfn::export`), optionally with one frame of
//! candidates and this implementation's ranking of it, to check a port against.

use std::path::PathBuf;

use anyhow::Context;
use geotask_system::learned::LearnedConstraint;

use crate::output::{Report, refuse_existing};

/// The formats `export` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// safetensors (Hugging Face), tensors named and laid out as the PyTorch modules of
    /// `bench/reference/torch_export_check.py`.
    Safetensors,
}

/// Arguments of `export`.
#[derive(clap::Args)]
pub struct Args {
    /// The trained run (a `train` output folder).
    #[arg(long)]
    model: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value = "safetensors")]
    format: Format,
    /// Output file for the weights.
    #[arg(long)]
    out: PathBuf,
    /// An image (PNG/JPEG) whose candidates, detected with the run's own feature settings,
    /// are written with this implementation's `b` and ranking to `--example`.
    #[arg(long, requires = "example")]
    frame: Option<PathBuf>,
    /// Output file of the example frame (with `--frame`).
    #[arg(long, requires = "frame")]
    example: Option<PathBuf>,
    /// Replace existing output files.
    #[arg(long)]
    force: bool,
}

/// Writes the weights (and the example frame).
pub fn run(args: Args) -> anyhow::Result<Report> {
    if !args.force {
        refuse_existing(&args.out, "exported weights", "--force")?;
        if let Some(example) = &args.example {
            refuse_existing(example, "an example frame", "--force")?;
        }
    }
    let learned = LearnedConstraint::load(&args.model, 0)
        .with_context(|| format!("loading the run {}", args.model.display()))?;
    // Every input read and checked before anything is written.
    let images = match &args.frame {
        Some(frame) => {
            let image = image::open(frame)
                .with_context(|| format!("reading the frame {}", frame.display()))?;
            Some((
                geotask_features::to_gray(&image)
                    .with_context(|| format!("converting {} to grey", frame.display()))?,
                image.to_rgb8(),
            ))
        }
        None => None,
    };
    let function = &learned.function;
    match args.format {
        Format::Safetensors => geotask_taskfn::export::write_safetensors(function, &args.out)
            .with_context(|| format!("writing {}", args.out.display()))?,
    }
    let mut example_doc = serde_json::Value::Null;
    let mut human = format!(
        "{} ({} {}, hidden {}, K = {}) -> {}",
        args.model.display(),
        learned.kind.short_name(),
        function.config().encoder.name(),
        function.config().hidden,
        function.config().layers,
        args.out.display()
    );
    if let (Some(frame), Some(example), Some((gray, rgb))) = (&args.frame, &args.example, &images) {
        let detection = learned.detect(gray, Some(rgb))?;
        geotask_taskfn::export::write_example(function, &detection.input, example)
            .with_context(|| format!("writing {}", example.display()))?;
        let ranking = learned.rank(&detection)?;
        let top = ranking.instances.first().map(|i| (i.pair, i.b));
        human.push_str(&format!(
            "\nexample: {} instances of {} -> {} (top-1 {:?})",
            ranking.instances.len(),
            frame.display(),
            example.display(),
            top
        ));
        example_doc = serde_json::json!({
            "frame": frame,
            "out": example,
            "instances": ranking.instances.len(),
            "top1_pair": top.map(|t| t.0),
            "top1_b": top.map(|t| t.1),
        });
    }
    Ok(Report {
        json: serde_json::json!({
            "model": args.model,
            "format": "safetensors",
            "out": args.out,
            "constraint": learned.kind.short_name(),
            "encoder": function.config().encoder.name(),
            "hidden": function.config().hidden,
            "layers": function.config().layers,
            "example": example_doc,
        }),
        human,
    })
}
