//! `cargo xtask convert --in X.mcap --out DIR [--format db3] [--force]`: an MCAP demo set as a
//! rosbag2 sqlite3 bag folder (ROS 2 Humble's layout) — the logic is
//! `geotask_dataset::write_db3_from`.

use std::fmt::Write as _;
use std::path::PathBuf;

use geotask_dataset::{Db3Options, write_db3_from};

use crate::output::Report;

/// The storage to write.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Format {
    /// rosbag2's sqlite3 storage: `DIR/metadata.yaml` and `DIR/<name>_0.db3`.
    Db3,
}

/// Arguments of `convert`.
#[derive(clap::Args)]
pub struct Args {
    /// The MCAP demo set to convert.
    #[arg(long = "in")]
    pub input: PathBuf,
    /// The bag folder to write.
    #[arg(long)]
    pub out: PathBuf,
    /// The storage to write.
    #[arg(long, value_enum, default_value = "db3")]
    pub format: Format,
    /// Replace an existing bag folder.
    #[arg(long)]
    pub force: bool,
}

/// Converts the file.
pub fn run(args: Args) -> anyhow::Result<Report> {
    if !args.force {
        crate::output::refuse_existing(&args.out, "a bag", "--force")?;
    }
    let Format::Db3 = args.format;
    let options = Db3Options {
        overwrite: args.force,
    };
    let summary = write_db3_from(&args.input, &args.out, &options)?;
    let mut human = format!(
        "{} -> {} ({} messages, {} bytes)\n",
        args.input.display(),
        summary.db3.display(),
        summary.messages,
        summary.bytes
    );
    for t in &summary.topics {
        let _ = writeln!(human, "  {}  {} msgs  {}", t.name, t.count, t.schema);
    }
    for t in &summary.skipped {
        let _ = writeln!(
            human,
            "  skipped {} ({} msgs, encoding {})",
            t.name, t.count, t.encoding
        );
    }
    Report::new(&summary, human)
}
