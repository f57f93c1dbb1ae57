//! The tables `reproduce` runs: one [`Entry`] each, in [`ENTRIES`] — adding a table command
//! is one line there (a [`Table`] of its subcommand's `Args`, `run`, protocols and section).

use std::path::Path;

use clap::FromArgMatches;

use super::sections;
use crate::output::Report;

/// A table command as `reproduce` drives it.
pub(super) trait Entry: Sync {
    /// Its name in `--tables` and `--table-args` (`51`, `3`, `7`, `faults`, `bench`).
    fn id(&self) -> &'static str;
    /// Its subcommand, which names its folder under `--out` too.
    fn subcommand(&self) -> &'static str;
    /// The page's section title.
    fn title(&self) -> &'static str;
    /// The arguments of the full protocol (the command's defaults) or the quick one.
    fn protocol(&self, quick: bool) -> &'static [&'static str];
    /// Whether the command takes `--out` and `--plan` / `--shard I/N` / `--merge`; a table
    /// without is one cell whose report `reproduce` keeps.
    fn shards(&self) -> bool;
    /// Parses `argv` as the subcommand's arguments (an error names the bad one).
    #[cfg(test)]
    fn parses(&self, argv: &[&str]) -> anyhow::Result<()>;
    /// Runs the subcommand in process on `argv`.
    fn run(&self, argv: &[String]) -> anyhow::Result<Report>;
    /// The page's section body from the command's report and folder.
    fn section(&self, report: &Report, dir: &Path) -> anyhow::Result<String>;
}

/// A subcommand whose arguments are `A`.
pub(super) struct Table<A> {
    pub id: &'static str,
    pub subcommand: &'static str,
    pub title: &'static str,
    pub full: &'static [&'static str],
    pub quick: &'static [&'static str],
    pub shards: bool,
    pub run: fn(A) -> anyhow::Result<Report>,
    pub section: fn(&Report, &Path) -> anyhow::Result<String>,
}

impl<A: clap::Args + FromArgMatches> Table<A> {
    fn parse<S: AsRef<str>>(&self, argv: &[S]) -> anyhow::Result<A> {
        let command = A::augment_args(clap::Command::new(self.subcommand).no_binary_name(true));
        let matches = command
            .try_get_matches_from(argv.iter().map(AsRef::as_ref))
            .map_err(|e| anyhow::anyhow!("{} arguments: {e}", self.subcommand))?;
        Ok(A::from_arg_matches(&matches)?)
    }
}

impl<A: clap::Args + FromArgMatches> Entry for Table<A> {
    fn id(&self) -> &'static str {
        self.id
    }
    fn subcommand(&self) -> &'static str {
        self.subcommand
    }
    fn title(&self) -> &'static str {
        self.title
    }
    fn protocol(&self, quick: bool) -> &'static [&'static str] {
        if quick { self.quick } else { self.full }
    }
    fn shards(&self) -> bool {
        self.shards
    }
    #[cfg(test)]
    fn parses(&self, argv: &[&str]) -> anyhow::Result<()> {
        self.parse(argv).map(drop)
    }
    fn run(&self, argv: &[String]) -> anyhow::Result<Report> {
        (self.run)(self.parse(argv)?)
    }
    fn section(&self, report: &Report, dir: &Path) -> anyhow::Result<String> {
        (self.section)(report, dir)
    }
}

/// Every table, in the page's order (add a line to add a table).
pub(super) static ENTRIES: [&dyn Entry; 6] = [&TABLE51, &TABLE3, &TABLE6, &TABLE7, &FAULTS, &BENCH];

static TABLE51: Table<crate::table51::Args> = Table {
    id: "51",
    subcommand: "table51",
    title: "Table 5.1: Acc / ConAcc of the graph task functions learned by VGS-IL (Ch. 5)",
    full: &[],
    quick: &[
        "--demo-frames",
        "60",
        "--eval-videos",
        "1",
        "--eval-frames",
        "20",
        "--epochs",
        "2",
        "--max-keypoints",
        "30",
        "--max-segments",
        "30",
    ],
    shards: true,
    run: crate::table51::run,
    section: sections::table51,
};

static TABLE3: Table<crate::table3::Args> = Table {
    id: "3",
    subcommand: "table3",
    title: "Tables 3.1-3.3: the pixel task function (InMaxEnt-IRL) on adaptive UVS (Ch. 3)",
    full: &[],
    quick: &[
        "--trials",
        "2",
        "--demos",
        "2",
        "--demo-frames",
        "40",
        "--epochs",
        "2",
    ],
    shards: true,
    run: crate::table3::run,
    section: sections::table3,
};

static TABLE6: Table<crate::table6::Args> = Table {
    id: "6",
    subcommand: "table6",
    title: "Tables 6.2-6.5: CoVGS-IL on the hammers, beside VGS-IL and hand-tracking (Ch. 6)",
    full: &[],
    quick: &[
        "--rows",
        "pp",
        "--demos",
        "1",
        "--demo-frames",
        "40",
        "--eval-videos",
        "1",
        "--eval-frames",
        "20",
        "--epochs",
        "2",
    ],
    shards: true,
    run: crate::table6::run,
    section: sections::table6,
};

static TABLE7: Table<crate::table7::Args> = Table {
    id: "7",
    subcommand: "table7",
    title: "Table 7.4: hammering success of the baselines and the learned system (Ch. 7)",
    full: &[],
    quick: &[
        "--trials",
        "2",
        "--demos",
        "2",
        "--demo-frames",
        "60",
        "--epochs",
        "2",
    ],
    shards: true,
    run: crate::table7::run,
    section: sections::table7,
};

static FAULTS: Table<crate::faults::Args> = Table {
    id: "faults",
    subcommand: "faults",
    title: "The fault campaign: closed-loop trials under faults with the safety counters (not a thesis table)",
    full: &[],
    quick: &["--trials", "2"],
    shards: true,
    run: crate::faults::run,
    section: sections::faults,
};

static BENCH: Table<crate::bench::Args> = Table {
    id: "bench",
    subcommand: "bench",
    title: "The hot paths against their reference tools (issue 23; not a thesis table)",
    full: &[],
    quick: &["--warm-up-time", "0.2", "--measurement-time", "0.5"],
    shards: false,
    run: crate::bench::run,
    section: sections::bench,
};

/// `--tables` / `--table-args` values: the entries' ids.
pub(super) fn ids() -> clap::builder::PossibleValuesParser {
    clap::builder::PossibleValuesParser::new(ENTRIES.iter().map(|e| e.id()))
}

/// The entry of an id (an error lists the ids).
pub(super) fn find(id: &str) -> anyhow::Result<&'static dyn Entry> {
    ENTRIES
        .iter()
        .copied()
        .find(|e| e.id() == id)
        .ok_or_else(|| {
            let all: Vec<&str> = ENTRIES.iter().map(|e| e.id()).collect();
            anyhow::anyhow!("no table {id:?}: expected one of {}", all.join(", "))
        })
}
