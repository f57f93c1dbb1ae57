//! The fault campaign (docs/UVS.md "Faults"): closed-loop trials over tasks x providers x
//! fault classes, one cell each, with success, steps, final errors and the safety counters.
//!
//! Each cell is a [`ServoConfig`] (the class's faults set by [`FaultClass::configure`]) run
//! for its trials; its result is written atomically to `<out>/cells/<cell>.json` beside the
//! config it ran, so an interrupted campaign resumes where it stopped (a cell whose file holds
//! the same config is read back, not re-run) and a finished one re-assembles its table
//! without running anything. The table is always assembled from the files' contents, so a
//! resumed campaign's report equals an uninterrupted one's, and so do shards of one plan
//! ([`Shard`]) that wrote into the same folder, merged by [`run_campaign`] with
//! [`Missing::Refuse`].

use std::path::{Path, PathBuf};

use geotask_sim::task::TaskName;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::faults::FaultClass;
use crate::provider::ProviderKind;
use crate::servo::{Plan, ServoConfig, ServoReport, TrialResult, median, run_stored, settings_key};

/// One share of a plan of independent cells: cell `k` (0-based, in plan order) belongs to
/// shard `k % count`. `I/N` on the command line (a Slurm array's `$SLURM_ARRAY_TASK_ID/N`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This shard, `0..count`.
    pub index: usize,
    /// How many shards the plan is cut into (at least 1).
    pub count: usize,
}

impl Shard {
    /// The whole plan as one shard.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Whether cell `k` of the plan is this shard's.
    pub fn contains(&self, k: usize) -> bool {
        k % self.count == self.index
    }
}

impl std::str::FromStr for Shard {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        let bad = |reason: String| Error::InvalidParam {
            field: "shard",
            reason,
        };
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| bad(format!("{s:?} is not I/N")))?;
        let parse = |x: &str| {
            x.trim()
                .parse::<usize>()
                .map_err(|e| bad(format!("{s:?}: {x:?} {e}")))
        };
        let (index, count) = (parse(i)?, parse(n)?);
        if count == 0 || index >= count {
            return Err(bad(format!("{s:?}: need 0 <= I < N")));
        }
        Ok(Self { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// What [`run_campaign`] does with a cell that has no result yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Missing {
    /// Run it.
    Run,
    /// Refuse ([`Error::MissingCell`]): assemble only what the shards wrote.
    Refuse,
}

/// One cell: a task, a provider (with its runs for the learned one) and a fault class.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellSpec {
    /// The task.
    pub task: TaskName,
    /// The provider.
    pub provider: ProviderKind,
    /// The fault class.
    pub fault: FaultClass,
    /// Trained runs (learned provider only).
    #[serde(default)]
    pub models: Vec<PathBuf>,
}

impl CellSpec {
    /// The cell's file stem: `task-provider-fault`.
    pub fn name(&self) -> String {
        format!(
            "{}-{}-{}",
            self.task,
            self.provider.as_str(),
            self.fault.as_str()
        )
    }

    /// The servo settings of the cell: the defaults, the class's faults, `trials` trials
    /// from `seed`; the learned provider renders 640 pixels wide (its runs' width).
    pub fn config(&self, trials: usize, seed: u64) -> ServoConfig {
        let mut c = ServoConfig::new(self.task, self.provider);
        c.trials = trials;
        c.seed = seed;
        c.models = self.models.clone();
        if self.provider == ProviderKind::Learned {
            c.image_width_px = 640;
        }
        self.fault.configure(&mut c);
        c
    }
}

/// A cell's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellResult {
    /// What ran.
    pub cell: CellSpec,
    /// The settings it ran.
    pub config: ServoConfig,
    /// [`settings_key`] of the settings when it ran (with the runs' weights), compared on
    /// resume (a float read back from JSON may differ from the one written in its last bit,
    /// so the parsed config is not).
    pub config_key: String,
    /// Trials run.
    pub trials: usize,
    /// Successful trials.
    pub successes: usize,
    /// `successes / trials`.
    pub success_rate: f64,
    /// Median steps of the successful trials.
    pub median_steps_success: Option<f64>,
    /// Median final image error over all trials, px at 580x580 (`None` when no trial ended
    /// with the features in view).
    pub median_final_image_error_px: Option<f64>,
    /// Median final 3D position error over all trials, metres.
    pub median_final_position_error_m: Option<f64>,
    /// Commands beyond a speed limit, summed over trials.
    pub speed_violations: usize,
    /// Steps ending beyond a joint limit, summed.
    pub limit_violations: usize,
    /// Non-finite commands, summed.
    pub non_finite_commands: usize,
    /// Failed trials that the controller stopped itself (diverged, re-estimation limit).
    pub failures_stopped: usize,
    /// Failed trials that ran out of steps (the loop then commands the arm to rest).
    pub failures_timed_out: usize,
    /// Failed trials that drove away without a controller stop (see
    /// [`TrialResult::runaway`]).
    pub runaways: usize,
    /// Failed trials that ended more than 5 cm farther from the goal than they started,
    /// stopped or not (see [`TrialResult::ended_farther`]).
    #[serde(default)]
    pub ended_farther: usize,
    /// Every trial.
    pub trial_results: Vec<TrialResult>,
}

impl CellResult {
    /// The figures of a servo report.
    /// `config_key` is [`settings_key`] of `config`.
    pub fn from_report(
        cell: CellSpec,
        config: ServoConfig,
        config_key: String,
        report: ServoReport,
    ) -> Self {
        let t = &report.trials;
        let failed = || t.iter().filter(|x| !x.success);
        let successes = t.iter().filter(|x| x.success).count();
        Self {
            trials: t.len(),
            successes,
            success_rate: report.success_rate,
            median_steps_success: report.median_steps_success,
            median_final_image_error_px: median(t.iter().map(|x| x.final_image_error_px).collect()),
            median_final_position_error_m: median(
                t.iter().map(|x| x.final_position_error_m).collect(),
            ),
            speed_violations: t.iter().map(|x| x.speed_violations).sum(),
            limit_violations: t.iter().map(|x| x.limit_violations).sum(),
            non_finite_commands: t.iter().map(|x| x.non_finite_commands).sum(),
            failures_stopped: failed()
                .filter(|x| matches!(x.final_mode, geotask_uvs::Mode::Stopped(_)))
                .count(),
            failures_timed_out: failed()
                .filter(|x| !matches!(x.final_mode, geotask_uvs::Mode::Stopped(_)))
                .count(),
            runaways: failed().filter(|x| x.runaway).count(),
            ended_farther: failed().filter(|x| x.ended_farther).count(),
            trial_results: report.trials,
            cell,
            config,
            config_key,
        }
    }
}

/// The whole campaign's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CampaignReport {
    /// Every cell, in plan order.
    pub cells: Vec<CellResult>,
    /// Trials over all cells.
    pub trials: usize,
    /// Successes over all cells.
    pub successes: usize,
    /// Safety counters summed over all cells (all must be 0).
    pub speed_violations: usize,
    /// See [`CellResult::limit_violations`].
    pub limit_violations: usize,
    /// See [`CellResult::non_finite_commands`].
    pub non_finite_commands: usize,
    /// See [`CellResult::runaways`].
    pub runaways: usize,
    /// See [`CellResult::ended_farther`].
    #[serde(default)]
    pub ended_farther: usize,
    /// Cells read back from an earlier, interrupted run.
    pub resumed_cells: usize,
}

impl CampaignReport {
    /// Appends another campaign's cells and adds its counts (one table of two runs).
    pub fn merge(&mut self, other: CampaignReport) {
        self.trials += other.trials;
        self.successes += other.successes;
        self.speed_violations += other.speed_violations;
        self.limit_violations += other.limit_violations;
        self.non_finite_commands += other.non_finite_commands;
        self.runaways += other.runaways;
        self.ended_farther += other.ended_farther;
        self.resumed_cells += other.resumed_cells;
        self.cells.extend(other.cells);
    }
}

/// The path of a cell's result under `out`.
pub fn cell_path(out: &Path, cell: &CellSpec) -> PathBuf {
    out.join("cells").join(format!("{}.json", cell.name()))
}

/// Runs every cell of `cells` with `trials` trials from `seed`, resuming from `out` (any
/// cell another process wrote there too: shards of one plan share `out`), each cell's trials
/// spread over `threads` (the figures do not depend on it). A cell without a result is run
/// under [`Missing::Run`]; under [`Missing::Refuse`] nothing runs and the table is assembled
/// from the cells' files (the merge of shards that wrote into the same `out`).
/// `progress(trials_done, trials_total)` after every trial.
///
/// # Errors
/// A cell's settings or trial error, [`Error::Io`] for a cell's file, and
/// [`Error::MissingCell`] for the first cell without a result under [`Missing::Refuse`].
pub fn run_campaign(
    cells: &[CellSpec],
    trials: usize,
    seed: u64,
    threads: usize,
    out: &Path,
    missing: Missing,
    mut progress: impl FnMut(usize, usize),
) -> Result<CampaignReport> {
    let io = |path: &Path, source: std::io::Error| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let dir = out.join("cells");
    std::fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
    let total = cells.len() * trials;
    let mut results = Vec::with_capacity(cells.len());
    let mut resumed = 0;
    for (k, cell) in cells.iter().enumerate() {
        let config = cell.config(trials, seed);
        config.validate()?;
        let path = cell_path(out, cell);
        let key = settings_key(&config)?;
        let earlier = std::fs::read(&path)
            .ok()
            .and_then(|b| serde_json::from_slice::<CellResult>(&b).ok())
            .filter(|r| r.config_key == key);
        let result = match earlier {
            Some(r) => {
                resumed += 1;
                r
            }
            None if missing == Missing::Refuse => {
                return Err(Error::MissingCell {
                    cell: cell.name(),
                    path: path.clone(),
                });
            }
            None => {
                let plan = Plan {
                    store: None,
                    observed: 0,
                    threads,
                };
                let (report, _) = run_stored(
                    &config,
                    plan,
                    |_| Ok(()),
                    |t| progress(k * trials + t, total),
                )?;
                let r = CellResult::from_report(cell.clone(), config, key, report);
                let bytes = serde_json::to_vec_pretty(&r)
                    .map_err(|e| io(&path, std::io::Error::other(e)))?;
                geotask_atomic::write(&path, &bytes).map_err(|e| io(&path, e))?;
                // The table is assembled from what the files hold, so a resumed campaign
                // gives the same figures to the last bit as an uninterrupted one.
                serde_json::from_slice(&bytes).map_err(|e| io(&path, std::io::Error::other(e)))?
            }
        };
        progress((k + 1) * trials, total);
        results.push(result);
    }
    let sum = |f: fn(&CellResult) -> usize| results.iter().map(f).sum::<usize>();
    Ok(CampaignReport {
        trials: sum(|c| c.trials),
        successes: sum(|c| c.successes),
        speed_violations: sum(|c| c.speed_violations),
        limit_violations: sum(|c| c.limit_violations),
        non_finite_commands: sum(|c| c.non_finite_commands),
        runaways: sum(|c| c.runaways),
        ended_farther: sum(|c| c.ended_farther),
        resumed_cells: resumed,
        cells: results,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Oracle cells of sorting, one per fault class.
    fn sorting_cells(faults: &[FaultClass]) -> Vec<CellSpec> {
        faults
            .iter()
            .map(|&fault| CellSpec {
                task: TaskName::Sorting,
                provider: ProviderKind::Oracle,
                fault,
                models: Vec::new(),
            })
            .collect()
    }

    #[test]
    fn a_campaign_resumes_its_cells_and_gives_the_same_table() {
        let dir = tempfile::tempdir().unwrap();
        let cells = sorting_cells(&[FaultClass::Noise1, FaultClass::StalledCamera]);
        let mut ticks = 0;
        let first =
            run_campaign(&cells, 2, 3, 2, dir.path(), Missing::Run, |_, _| ticks += 1).unwrap();
        assert!(ticks >= 4);
        assert_eq!(first.trials, 4);
        assert_eq!(first.resumed_cells, 0);
        assert_eq!(first.speed_violations + first.limit_violations, 0);
        assert_eq!(first.non_finite_commands, 0);
        let again = run_campaign(&cells, 2, 3, 2, dir.path(), Missing::Run, |_, _| {}).unwrap();
        assert_eq!(again.resumed_cells, 2);
        assert_eq!(again.cells, first.cells);
        // Other settings are not mistaken for a finished cell.
        let more = run_campaign(&cells[..1], 1, 3, 1, dir.path(), Missing::Run, |_, _| {}).unwrap();
        assert_eq!(more.resumed_cells, 0);
        assert_eq!(more.trials, 1);
    }

    #[test]
    fn two_shards_merged_give_the_one_run_table() {
        let cells = sorting_cells(&[FaultClass::None, FaultClass::Noise1, FaultClass::Drop10]);
        let one = tempfile::tempdir().unwrap();
        let whole = run_campaign(&cells, 1, 5, 1, one.path(), Missing::Run, |_, _| {}).unwrap();
        let shared = tempfile::tempdir().unwrap();
        // Before any shard ran, the merge names the first missing cell.
        let err = run_campaign(&cells, 1, 5, 1, shared.path(), Missing::Refuse, |_, _| {});
        assert!(matches!(err, Err(Error::MissingCell { .. })), "{err:?}");
        for shard in ["0/2", "1/2"] {
            let shard: Shard = shard.parse().unwrap();
            let mine: Vec<CellSpec> = cells
                .iter()
                .enumerate()
                .filter(|(k, _)| shard.contains(*k))
                .map(|(_, c)| c.clone())
                .collect();
            run_campaign(&mine, 1, 5, 1, shared.path(), Missing::Run, |_, _| {}).unwrap();
        }
        let merged =
            run_campaign(&cells, 1, 5, 1, shared.path(), Missing::Refuse, |_, _| {}).unwrap();
        assert_eq!(merged.cells, whole.cells);
        assert_eq!(merged.resumed_cells, 3);
    }

    #[test]
    fn shards_parse_and_partition_the_plan() {
        let s: Shard = "1/3".parse().unwrap();
        assert_eq!(s.to_string(), "1/3");
        assert_eq!(
            (0..7).filter(|&k| s.contains(k)).collect::<Vec<_>>(),
            vec![1, 4]
        );
        for bad in ["3/3", "1/0", "x/2", "2", "-1/2"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
        assert!((0..5).all(|k| Shard::ALL.contains(k)));
    }
}
