//! `cargo xtask inspect FILE_OR_DIR [--topic T] [--salvage]`: what a demo set holds (topics,
//! the image topic, metadata) — the logic is `geotask_dataset::Inspection`.

use std::path::PathBuf;

use geotask_dataset::Inspection;

use crate::output::Report;

/// Arguments of `inspect`.
#[derive(clap::Args)]
pub struct Args {
    /// An MCAP demo set (ours or a `ros2 bag record -s mcap` bag), a rosbag2 sqlite3 bag (a
    /// `.db3` file or a bag folder) or a folder of frames.
    pub path: PathBuf,
    /// The image topic to report (default: the first image topic).
    #[arg(long)]
    pub topic: Option<String>,
    /// Summarise a damaged file up to the damage instead of failing.
    #[arg(long)]
    pub salvage: bool,
}

/// Inspects the file or folder.
pub fn run(args: Args) -> anyhow::Result<Report> {
    // The crate's errors already name the file, the topic and what was wrong.
    let inspection = Inspection::of(&args.path, args.topic.as_deref(), args.salvage)?;
    let human = inspection.human(&args.path);
    Report::new(&inspection, human)
}
