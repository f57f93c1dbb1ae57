//! `cargo xtask reproduce`: every table command of the project in one run that writes the
//! results page (`docs/RESULTS.md`): each thesis table beside ours, with the command that
//! reproduces it, the machine, the date and the revision.
//!
//! Orchestration only: each table is one [`entries::Entry`] (its subcommand's own `run`,
//! called in process with its arguments, into `<out>/<subcommand>/`), so an interrupted run
//! resumes through each table's own resume, and the cells spread over machines through each
//! table's own `--plan` / `--shard` / `--merge`: the global plan is the tables' plans one after
//! the other (cell `g` of it is cell `g - offset` of its table), `--shard I/N` runs the global
//! cells with `g % N == I`, each as its table's `--shard k/n` (one cell), and `--merge`
//! assembles every table with its own `--merge` and writes the page. A table without
//! sharding (`bench`) is one cell whose report `reproduce` keeps in its folder.

mod entries;
mod page;
mod sections;

use std::path::{Path, PathBuf};

use anyhow::Context;
use serde_json::json;

use crate::output::{Report, ShardArgs};
use entries::Entry;

/// Arguments of `reproduce`.
#[derive(clap::Args)]
pub struct Args {
    /// The tables, in this order (default: all).
    #[arg(long, value_delimiter = ',', value_parser = entries::ids())]
    pub tables: Vec<String>,
    /// Output folder: one folder per table command (`<out>/table51/`, ...), shared by shards.
    #[arg(long, default_value = "out/reproduce")]
    pub out: PathBuf,
    /// Where the results page goes (written atomically by a whole run and by `--merge`).
    #[arg(long, default_value = "docs/RESULTS.md")]
    pub page: PathBuf,
    /// The quick protocol: each table on reduced settings that finish in minutes (the page
    /// says which knobs each lowers); without it the tables' own defaults, the full protocol.
    #[arg(long)]
    pub quick: bool,
    /// More arguments of one table's command, `ID=ARGS` (repeatable; ARGS split at spaces):
    /// each flag given replaces the protocol's value of that flag, e.g. `--table-args
    /// '7=--model-dir out/hammer-runs'`.
    #[arg(long, value_name = "ID=ARGS")]
    pub table_args: Vec<String>,
    /// Cells over machines: `--plan` (one command per cell of every table), `--shard I/N`
    /// (those cells, each through its table's own `--shard`; no page), `--merge` (runs
    /// nothing: each table's `--merge`, then the page).
    #[command(flatten)]
    pub shards: ShardArgs,
}

/// One selected table: its entry, its command's arguments, its folder.
struct Job {
    entry: &'static dyn Entry,
    /// The command's arguments without `--out` and the shard flags.
    args: Vec<String>,
    dir: PathBuf,
}

impl Job {
    /// The command's argument vector with `--out` (tables that take one) and `extra`.
    fn argv(&self, extra: &[String]) -> Vec<String> {
        let mut argv = self.args.clone();
        if self.entry.shards() {
            argv.push("--out".to_owned());
            argv.push(self.dir.to_string_lossy().into_owned());
        }
        argv.extend(extra.iter().cloned());
        argv
    }

    /// The shell line that reproduces this table alone.
    fn command(&self) -> String {
        let mut line = format!("{} {}", crate::output::program(), self.entry.subcommand());
        for a in self.argv(&[]) {
            line.push(' ');
            line.push_str(&crate::output::shell_quote(&a));
        }
        line
    }

    /// Cells in this table's plan (its own `--plan`; one for a table without sharding).
    fn cells(&self) -> anyhow::Result<usize> {
        if !self.entry.shards() {
            return Ok(1);
        }
        let plan = self.entry.run(&self.argv(&["--plan".to_owned()]))?;
        plan.json["commands"]
            .as_array()
            .map(Vec::len)
            .with_context(|| format!("{} --plan listed no commands", self.entry.subcommand()))
    }
}

/// The file in which `reproduce` keeps the report of a table without sharding.
const STORED: &str = "report.json";

/// Runs the selected tables (or a share, or the merge) and writes the page.
pub fn run(args: Args) -> anyhow::Result<Report> {
    let jobs = jobs(&args)?;
    let mut sizes = Vec::with_capacity(jobs.len());
    for job in &jobs {
        sizes.push(job.cells()?);
    }
    let total: usize = sizes.iter().sum();
    if let Some(plan) = args.shards.plan(total)? {
        return Ok(plan);
    }
    if let Some(shard) = args.shards.shard {
        let mut human = String::new();
        let mut ran = Vec::new();
        let mut offset = 0;
        for (job, &n) in jobs.iter().zip(&sizes) {
            for k in (0..n).filter(|k| shard.contains(offset + k)) {
                eprintln!("reproduce: {} cell {k} of {n}", job.entry.subcommand());
                if job.entry.shards() {
                    job.entry
                        .run(&job.argv(&["--shard".to_owned(), format!("{k}/{n}")]))
                        .with_context(|| format!("{} --shard {k}/{n}", job.entry.subcommand()))?;
                } else {
                    single(job, false)?;
                }
                human.push_str(&format!(
                    "{} cell {k}/{n} -> {}\n",
                    job.entry.subcommand(),
                    job.dir.display()
                ));
                ran.push(json!({"table": job.entry.id(), "cell": k, "of": n, "out": job.dir}));
            }
            offset += n;
        }
        human.push_str(&format!(
            "shard {shard} of {total} cells done; `--merge` (or the command without --shard) writes the page"
        ));
        return Report::new(&json!({ "shard": shard.to_string(), "cells": ran }), human);
    }
    // The revision and machine of the code that runs, before anything runs.
    let header = page::Header::now(&args);
    let merge = args.shards.merge;
    let mut done = Vec::with_capacity(jobs.len());
    for job in &jobs {
        eprintln!("reproduce: {}", job.command());
        let report = if !job.entry.shards() {
            single(job, merge)?
        } else if merge {
            job.entry.run(&job.argv(&["--merge".to_owned()]))?
        } else {
            job.entry.run(&job.argv(&[]))?
        };
        done.push(page::Done {
            entry: job.entry,
            command: job.command(),
            dir: job.dir.clone(),
            report,
        });
    }
    let text = page::page(&header, &done, &args.page)?;
    if let Some(parent) = args.page.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    geotask_atomic::write(&args.page, text.as_bytes())
        .with_context(|| format!("writing {}", args.page.display()))?;
    let tables: Vec<serde_json::Value> = done
        .iter()
        .map(|d| json!({"table": d.entry.id(), "command": d.command, "out": d.dir, "report": d.report.json}))
        .collect();
    let human = format!(
        "{} table command(s) into {}; the page: {}",
        done.len(),
        args.out.display(),
        args.page.display()
    );
    Report::new(&json!({ "page": args.page, "tables": tables }), human)
}

/// The selected tables with their arguments (the protocol's, then `--table-args`).
fn jobs(args: &Args) -> anyhow::Result<Vec<Job>> {
    let selected: Vec<&'static dyn Entry> = if args.tables.is_empty() {
        entries::ENTRIES.to_vec()
    } else {
        args.tables
            .iter()
            .map(|id| entries::find(id))
            .collect::<anyhow::Result<_>>()?
    };
    let mut extra: Vec<(&'static dyn Entry, Vec<String>)> = Vec::new();
    for given in &args.table_args {
        let (id, rest) = given
            .split_once('=')
            .with_context(|| format!("--table-args {given:?}: expected ID=ARGS"))?;
        let entry = entries::find(id)?;
        extra.push((entry, rest.split_whitespace().map(str::to_owned).collect()));
    }
    Ok(selected
        .into_iter()
        .map(|entry| {
            let mut a: Vec<String> = entry
                .protocol(args.quick)
                .iter()
                .map(|s| (*s).to_owned())
                .collect();
            for (e, more) in &extra {
                if e.id() == entry.id() {
                    a = override_flags(&a, more);
                }
            }
            Job {
                entry,
                args: a,
                dir: args.out.join(entry.subcommand()),
            }
        })
        .collect())
}

/// `base` with every flag that `more` gives replaced by `more`'s (a flag and the values up
/// to the next `--flag` are one group), `more`'s groups appended.
fn override_flags(base: &[String], more: &[String]) -> Vec<String> {
    let groups = |words: &[String]| -> Vec<Vec<String>> {
        let mut out: Vec<Vec<String>> = Vec::new();
        for w in words {
            match out.last_mut() {
                Some(g) if !w.starts_with("--") => g.push(w.clone()),
                _ => out.push(vec![w.clone()]),
            }
        }
        out
    };
    let added = groups(more);
    groups(base)
        .into_iter()
        .filter(|g| !added.iter().any(|a| a[0] == g[0]))
        .chain(added.iter().cloned())
        .flatten()
        .collect()
}

/// The run or stored report of a table without sharding: reused when its folder holds one
/// of the same arguments (one of other arguments is refused, naming it); `merge` runs nothing.
fn single(job: &Job, merge: bool) -> anyhow::Result<Report> {
    let path = job.dir.join(STORED);
    let argv = job.argv(&[]);
    if let Ok(bytes) = std::fs::read(&path) {
        let stored: serde_json::Value = serde_json::from_slice(&bytes)
            .with_context(|| format!("reading {}", path.display()))?;
        anyhow::ensure!(
            stored["args"] == json!(argv),
            "{} holds a {} report of other arguments ({}): remove it or choose another --out",
            path.display(),
            job.entry.subcommand(),
            stored["args"]
        );
        eprintln!("reproduce: reusing {}", path.display());
        return Ok(Report {
            human: stored["human"].as_str().unwrap_or_default().to_owned(),
            json: stored["json"].clone(),
        });
    }
    anyhow::ensure!(
        !merge,
        "--merge: {} is missing; run its shard first (`--plan` lists them)",
        path.display()
    );
    let report = job.entry.run(&argv)?;
    std::fs::create_dir_all(&job.dir).with_context(|| format!("creating {}", job.dir.display()))?;
    let stored = json!({ "args": argv, "human": report.human, "json": report.json });
    geotask_atomic::write(&path, &serde_json::to_vec_pretty(&stored)?)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(report)
}

/// The `reproduce` command line that remakes the whole page (without shard flags), on the
/// quick protocol or the full one.
fn canonical(args: &Args, quick: bool) -> String {
    let mut line = format!("{} reproduce", crate::output::program());
    if !args.tables.is_empty() {
        line.push_str(&format!(" --tables {}", args.tables.join(",")));
    }
    if quick {
        line.push_str(" --quick");
    }
    for t in &args.table_args {
        line.push_str(&format!(" --table-args {}", crate::output::shell_quote(t)));
    }
    line.push_str(&format!(
        " --out {} --page {}",
        crate::output::shell_quote(&args.out.to_string_lossy()),
        crate::output::shell_quote(&args.page.to_string_lossy())
    ));
    line
}

/// `to` relative to the folder `from` (both made absolute), for links on the page.
fn relative(from: &Path, to: &Path) -> PathBuf {
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let (from, to) = (abs(from), abs(to));
    let common = from
        .components()
        .zip(to.components())
        .take_while(|(a, b)| a == b)
        .count();
    let mut out = PathBuf::new();
    for _ in from.components().skip(common) {
        out.push("..");
    }
    for c in to.components().skip(common) {
        out.push(c);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn words(s: &str) -> Vec<String> {
        s.split_whitespace().map(str::to_owned).collect()
    }

    #[test]
    fn given_flags_replace_the_protocols_and_new_ones_follow() {
        assert_eq!(
            override_flags(
                &words("--trials 2 --rows a,b --no-skill"),
                &words("--trials 5 --seed 1")
            ),
            words("--rows a,b --no-skill --trials 5 --seed 1")
        );
        assert_eq!(override_flags(&words("--oracle"), &[]), words("--oracle"));
    }

    #[test]
    fn links_are_relative_to_the_page() {
        assert_eq!(
            relative(Path::new("/a/docs"), Path::new("/a/out/t/curves.png")),
            PathBuf::from("../out/t/curves.png")
        );
        assert_eq!(
            relative(Path::new("/a/out"), Path::new("/a/out/t.png")),
            PathBuf::from("t.png")
        );
    }

    #[test]
    fn every_entry_has_a_distinct_id_and_folder_and_parses_its_protocols() {
        let mut ids: Vec<&str> = entries::ENTRIES.iter().map(|e| e.id()).collect();
        let mut dirs: Vec<&str> = entries::ENTRIES.iter().map(|e| e.subcommand()).collect();
        ids.sort_unstable();
        ids.dedup();
        dirs.sort_unstable();
        dirs.dedup();
        assert_eq!(ids.len(), entries::ENTRIES.len());
        assert_eq!(dirs.len(), entries::ENTRIES.len());
        for e in entries::ENTRIES {
            for quick in [false, true] {
                e.parses(e.protocol(quick))
                    .unwrap_or_else(|err| panic!("{}: {err:#}", e.id()));
            }
        }
    }
}
