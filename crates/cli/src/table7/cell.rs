//! `table7`'s stages for one cell: the kinesthetic demos, the behaviour-cloning run, the
//! servo settings and the trials (run, or read back from the cell's trial store).

use std::path::PathBuf;

use anyhow::Context;
use geotask_sim::generate::GenRequest;
use geotask_sim::task::{ObjectVariant, TaskName};
use geotask_sim::video::VideoKind;
use geotask_system::servo::{ServoConfig, StartProtocol, TrialStore};
use geotask_trainers::bc::train_bc_run;
use geotask_trainers::run::RunDir;
use serde_json::json;

use super::Args;
use super::layout::{Column, GENERALISATION_OBJECTS, Row, letter};

/// What a cell produced.
#[derive(serde::Serialize)]
pub(super) struct CellOut {
    pub(super) row: Row,
    pub(super) column: String,
    object: ObjectVariant,
    provider: &'static str,
    /// `measured` or `not trained`.
    pub(super) status: &'static str,
    pub(super) trials: usize,
    pub(super) successes: usize,
    pub(super) success_rate: Option<f64>,
    median_steps_success: Option<f64>,
    pub(super) thesis: Option<String>,
    models: Vec<PathBuf>,
    demo: Option<PathBuf>,
    store: Option<PathBuf>,
    pub(super) reused_trials: usize,
    speed_violations: usize,
    limit_violations: usize,
}

impl CellOut {
    /// The cell as printed: `k/N p%`, or `not trained`.
    pub(super) fn figure(&self) -> String {
        match self.success_rate {
            Some(r) => format!("{}/{} {:.0}%", self.successes, self.trials, 100.0 * r),
            None => self.status.to_owned(),
        }
    }
}

/// The table's context: the arguments and what the stages made.
pub(super) struct Table<'a> {
    pub(super) args: &'a Args,
    pub(super) threads: usize,
    /// Training records of the behaviour-cloning runs used.
    pub(super) bc_runs: Vec<serde_json::Value>,
}

impl Table<'_> {
    /// The kinesthetic demo set of hammer `o`: generated unless there (refused under
    /// `--merge`, which makes nothing).
    fn demos(&self, o: ObjectVariant) -> anyhow::Result<PathBuf> {
        let request = GenRequest {
            task: TaskName::Hammering,
            variant: o,
            kind: VideoKind::Kinesthetic,
            videos: self.args.demos,
            frames: self.args.demo_frames,
            variation: None,
            clutter: 1,
            seed: self.args.seed,
            out_dir: self.args.out.join("demos").join(letter(o)),
            threads: self.threads,
            image_format: self.args.image.image_format,
            jpeg_quality: self.args.image.jpeg_quality(),
        };
        anyhow::ensure!(
            !self.args.shards.merge || crate::table51::has_mcap(&request.out_dir),
            "--merge: {} holds no demos; run the shards first (`--plan` lists them)",
            request.out_dir.display()
        );
        crate::table51::ensure_videos(&request)?;
        Ok(request.out_dir)
    }

    /// The behaviour-cloning run of a column: trained (or resumed) unless a finished run of
    /// these settings is there; another run's settings are refused.
    fn bc_run(&mut self, column: Column) -> anyhow::Result<PathBuf> {
        let (name, objects): (String, Vec<ObjectVariant>) = match column {
            Column::Skill => ("skill".to_owned(), vec![ObjectVariant::A]),
            Column::Object(_) => (
                format!("objects-{}", GENERALISATION_OBJECTS.map(letter).concat()),
                GENERALISATION_OBJECTS.to_vec(),
            ),
        };
        let dir = self.args.out.join("bc").join(name);
        let config = self.args.bc.config(
            self.args.epochs,
            self.args.lr,
            self.args.batch,
            self.args.seed,
        );
        // One record per run: the object columns share theirs.
        if self.bc_runs.iter().any(|r| r["run"] == json!(dir)) {
            return Ok(dir);
        }
        let run = RunDir::new(&dir);
        if run.has_model() {
            let saved = run
                .load_bc_config()
                .with_context(|| format!("reading {}", dir.display()))?;
            anyhow::ensure!(
                saved == config,
                "{} holds a behaviour-cloning run trained with other settings than this \
                 table's (compare its run.json): remove it or choose another --out",
                dir.display()
            );
            eprintln!(
                "table7: reusing the behaviour-cloning run {}",
                dir.display()
            );
            let report: Option<serde_json::Value> = std::fs::read(dir.join("report.json"))
                .ok()
                .and_then(|b| serde_json::from_slice(&b).ok());
            self.bc_runs.push(json!({
                "run": dir, "objects": objects, "reused": true,
                "train_secs": report.as_ref().map(|r| r["train"]["wall_secs"].clone()),
                "report": report,
            }));
            return Ok(dir);
        }
        anyhow::ensure!(
            !self.args.shards.merge,
            "--merge: {} holds no trained run; run its shard first (`--plan` lists them)",
            dir.display()
        );
        let data = objects
            .iter()
            .map(|&o| self.demos(o))
            .collect::<anyhow::Result<Vec<_>>>()?;
        eprintln!("table7: training behaviour cloning -> {}", dir.display());
        let report = train_bc_run(&config, &data, &run, true, true, self.args.device)
            .with_context(|| format!("training {}", dir.display()))?;
        self.bc_runs.push(json!({
            "run": dir, "objects": objects, "reused": false,
            "train_secs": report.train.wall_secs,
            "report": crate::train::bc_report_json(&dir, &report),
        }));
        Ok(dir)
    }

    /// The servo settings of a cell, or `None` for a learned cell without runs.
    fn config(&mut self, row: Row, column: Column) -> anyhow::Result<Option<ServoConfig>> {
        let mut config = ServoConfig::new(TaskName::Hammering, row.provider());
        config.trials = self.args.trials;
        config.seed = self.args.seed;
        config.object = column.object();
        // The thesis's protocol (7.3): a random start pose; the grasp offset is drawn for
        // every trial whatever the start protocol.
        config.start = StartProtocol::RandomPose;
        match row {
            Row::Replay => {
                let dir = self.demos(column.object())?;
                let first = geotask_trainers::video::list_videos(&dir)?
                    .into_iter()
                    .next()
                    .with_context(|| format!("{}: no video in it", dir.display()))?;
                config.demo = Some(first);
            }
            Row::Bc => {
                config.models = vec![self.bc_run(column)?];
                // The width the demos were recorded at (`servo --features bc`'s default).
                config.image_width_px = 640;
            }
            Row::Learned => {
                let Some(root) = &self.args.model_dir else {
                    return Ok(None);
                };
                let runs: Vec<PathBuf> = ["pp", "ll"]
                    .iter()
                    .map(|c| root.join(column.name()).join(c))
                    .collect();
                if !runs.iter().all(|r| RunDir::new(r).has_model()) {
                    return Ok(None);
                }
                config.models = runs;
                config.image_width_px = 640;
            }
            Row::Oracle | Row::CalibratedIbvs | Row::HandTracking => {}
        }
        config.validate()?;
        Ok(Some(config))
    }

    /// Runs (or reads back) a cell's trials.
    pub(super) fn cell(&mut self, row: Row, column: Column) -> anyhow::Result<CellOut> {
        let thesis = row.thesis().map(|t| t[column.thesis_index()].to_string());
        let mut out = CellOut {
            row,
            column: column.name(),
            object: column.object(),
            provider: row.provider().as_str(),
            status: "not trained",
            trials: 0,
            successes: 0,
            success_rate: None,
            median_steps_success: None,
            thesis,
            models: Vec::new(),
            demo: None,
            store: None,
            reused_trials: 0,
            speed_violations: 0,
            limit_violations: 0,
        };
        let Some(config) = self.config(row, column)? else {
            return Ok(out);
        };
        // Rows that train nothing run the same trials in the skill column as on hammer A.
        let key = if row.trains() {
            column.name()
        } else {
            letter(column.object()).to_owned()
        };
        let dir = self
            .args
            .out
            .join("trials")
            .join(format!("{}-{key}", row.name()));
        let store = TrialStore::open(&dir, &config)?;
        if self.args.shards.merge
            && let Some(t) = (0..config.trials).find(|&t| store.load(t).is_none())
        {
            anyhow::bail!(
                "--merge: trial {t} of {} {} is not in {}; run its shard first (`--plan` lists \
                 them)",
                row.name(),
                column.name(),
                dir.display()
            );
        }
        eprintln!("table7: {} {}", row.name(), column.header());
        let outcome = crate::servo::execute(&config, None, None, None, Some(&store), self.threads)?;
        let trials = &outcome.report.trials;
        out.status = "measured";
        out.trials = trials.len();
        out.successes = trials.iter().filter(|t| t.success).count();
        out.success_rate = Some(outcome.report.success_rate);
        out.median_steps_success = outcome.report.median_steps_success;
        out.models = config.models;
        out.demo = config.demo;
        out.store = Some(dir);
        out.reused_trials = outcome.reused_trials;
        out.speed_violations = trials.iter().map(|t| t.speed_violations).sum();
        out.limit_violations = trials.iter().map(|t| t.limit_violations).sum();
        Ok(out)
    }
}
