//! The uniform result of a subcommand: a human summary and the one JSON document for `--json`.

use geotask_system::campaign::Shard;
use serde::Serialize;

/// What a subcommand hands back to `main` for printing.
pub struct Report {
    /// Printed on stdout without `--json`.
    pub human: String,
    /// Printed (pretty, one document) on stdout with `--json`.
    pub json: serde_json::Value,
}

impl Report {
    /// Builds a report from a serialisable value and its human-readable rendering.
    pub fn new(value: &impl Serialize, human: impl Into<String>) -> anyhow::Result<Self> {
        Ok(Self {
            human: human.into(),
            json: serde_json::to_value(value)?,
        })
    }

    /// Prints the report in the requested form.
    pub fn print(&self, json: bool) {
        if json {
            // `Value` serialisation cannot fail; fall back to the compact form regardless.
            let text =
                serde_json::to_string_pretty(&self.json).unwrap_or_else(|_| self.json.to_string());
            println!("{text}");
        } else {
            let human = self.human.trim_end();
            if !human.is_empty() {
                println!("{human}");
            }
        }
    }
}

/// Refuses to replace an existing output: names it and the flag that allows it (`--force`,
/// or `--resume` where the command can continue it). Nothing is overwritten without being
/// asked.
pub fn refuse_existing(path: &std::path::Path, what: &str, allow: &str) -> anyhow::Result<()> {
    anyhow::ensure!(
        !path.exists(),
        "{} already exists ({what}); give {allow} to replace it",
        path.display()
    );
    Ok(())
}

/// The machine's cores (the default of every `--threads`).
pub fn all_cores() -> usize {
    std::thread::available_parallelism().map_or(1, usize::from)
}

/// `work` on every item, on up to `threads` worker threads (each takes the next item not yet
/// started), the results in the items' order. A table's cells are independent and each is
/// seeded, so the results do not depend on `threads`. After an error no new item starts; the
/// first error in item order is returned.
///
/// # Errors
/// The first item's error in item order (a worker's panic is re-raised by the scope).
pub fn par_map<T: Sync, R: Send>(
    items: &[T],
    threads: usize,
    work: impl Fn(&T) -> anyhow::Result<R> + Sync,
) -> anyhow::Result<Vec<R>> {
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    if threads <= 1 || items.len() <= 1 {
        return items.iter().map(&work).collect();
    }
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let slots: std::sync::Mutex<Vec<Option<anyhow::Result<R>>>> =
        std::sync::Mutex::new(items.iter().map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..threads.min(items.len()) {
            scope.spawn(|| {
                while !failed.load(Ordering::SeqCst) {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(item) = items.get(i) else { break };
                    let r = work(item);
                    if r.is_err() {
                        failed.store(true, Ordering::SeqCst);
                    }
                    if let Ok(mut s) = slots.lock() {
                        s[i] = Some(r);
                    }
                }
            });
        }
    });
    let slots = slots
        .into_inner()
        .map_err(|_| anyhow::anyhow!("a worker thread panicked"))?;
    let mut out = Vec::with_capacity(items.len());
    for slot in slots {
        match slot {
            Some(r) => out.push(r?),
            // Not started after an earlier item's error, or its worker panicked.
            None => anyhow::bail!("a worker thread stopped before finishing its item"),
        }
    }
    Ok(out)
}

/// Writes a table command's `<stem>.json` (`doc`, pretty) and `<stem>.md` (`md`) into `out`
/// (created if missing), each atomically; returns the line that names them.
///
/// # Errors
/// When the folder or a file cannot be written.
pub fn write_table(
    out: &std::path::Path,
    stem: &str,
    doc: &serde_json::Value,
    md: String,
) -> anyhow::Result<String> {
    use anyhow::Context;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let json = out.join(format!("{stem}.json"));
    let markdown = out.join(format!("{stem}.md"));
    for (path, bytes) in [
        (&json, serde_json::to_vec_pretty(doc)?),
        (&markdown, md.into_bytes()),
    ] {
        geotask_atomic::write(path, &bytes)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(format!("{} and {}", json.display(), markdown.display()))
}

/// How a table command or the campaign spreads its independent cells over machines
/// (`#[command(flatten)]` into the command's arguments; docs/UVS.md "The campaign").
#[derive(clap::Args, Debug, Clone, Default)]
pub struct ShardArgs {
    /// Run only this share of the cells, `I/N`: cell k (in plan order) when k % N == I, into
    /// the shared `--out` (a Slurm array: `--shard $SLURM_ARRAY_TASK_ID/N`).
    #[arg(long)]
    pub shard: Option<Shard>,
    /// Print one command per cell (this command with `--shard K/M`) and run nothing.
    #[arg(long, conflicts_with_all = ["shard", "merge"])]
    pub plan: bool,
    /// Run nothing new: assemble the result from what the shards wrote into `--out` (an
    /// error names the first cell without one).
    #[arg(long, conflicts_with = "shard")]
    pub merge: bool,
}

impl ShardArgs {
    /// The share to run (the whole plan without `--shard`).
    pub fn shard(&self) -> Shard {
        self.shard.unwrap_or(Shard::ALL)
    }

    /// With `--plan`, the report listing one command per cell of a plan of `cells`.
    ///
    /// # Errors
    /// Only if the report cannot be formed.
    pub fn plan(&self, cells: usize) -> anyhow::Result<Option<Report>> {
        if !self.plan {
            return Ok(None);
        }
        let commands: Vec<String> = (0..cells)
            .map(|index| {
                shard_command(Shard {
                    index,
                    count: cells,
                })
            })
            .collect();
        let human = commands.join("\n");
        Ok(Some(Report::new(
            &serde_json::json!({ "commands": commands }),
            human,
        )?))
    }
}

/// The command line of this invocation without `--plan`, as a shell line, with `--shard`
/// appended (the `--plan` of the table commands and the campaign).
fn shard_command(shard: Shard) -> String {
    let mut line = program();
    for a in std::env::args().skip(1).filter(|a| a != "--plan") {
        line.push(' ');
        line.push_str(&shell_quote(&a));
    }
    line.push_str(&format!(" --shard {shard}"));
    line
}

/// The program as the user typed it: `cargo xtask` inside a checkout, else `geotask`.
pub fn program() -> String {
    let program = std::env::args().next().unwrap_or_default();
    if std::path::Path::new(&program)
        .file_stem()
        .is_some_and(|s| s == "xtask")
    {
        "cargo xtask".to_owned()
    } else {
        crate::BIN_NAME.to_owned()
    }
}

/// One argument as a shell word: as is when it is plain, else single-quoted.
pub fn shell_quote(a: &str) -> String {
    if !a.is_empty()
        && a.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./,=:+@%".contains(c))
    {
        a.to_owned()
    } else {
        format!("'{}'", a.replace('\'', r"'\''"))
    }
}

#[cfg(test)]
mod tests {
    use super::par_map;

    #[test]
    fn par_map_keeps_the_items_order_whatever_the_threads() {
        let items: Vec<u64> = (0..40).collect();
        let square = |x: &u64| -> anyhow::Result<u64> { Ok(x * x) };
        let one = par_map(&items, 1, square).unwrap();
        assert_eq!(par_map(&items, 3, square).unwrap(), one);
        assert_eq!(one[7], 49);
    }

    #[test]
    fn par_map_returns_the_first_error_in_item_order() {
        let items: Vec<u64> = (0..20).collect();
        let err = par_map(&items, 2, |&x| {
            anyhow::ensure!(x != 5 && x != 6, "item {x}");
            Ok(x)
        })
        .unwrap_err();
        assert_eq!(err.to_string(), "item 5");
    }
}
