//! `table51`'s units of work: a row's videos, a cell (one row's run for one encoder, trained
//! or reused, then evaluated) and a row's hand-tracking baseline, each independent of the
//! others so the table runs them on `--threads` workers and prints them in order.

use std::fmt::Write;
use std::path::Path;

use anyhow::Context;
use geotask_sim::generate::GenRequest;
use geotask_sim::task::{ObjectVariant, TaskName};
use geotask_sim::video::VideoKind;
use geotask_taskfn::EncoderKind;
use geotask_trainers::run::{RunConfig, RunDir, RunReport, TrainOptions};
use serde_json::json;

use super::{Args, Row, cell_dir, ensure_videos, num, pct, thesis_of};

/// A row's videos: the demo it trains on and the three evaluation sets.
pub(super) struct RowVideos {
    pub(super) demo: GenRequest,
    /// Human-random videos: the thesis's protocol (5.5.1), a person moving the tool at random.
    random_eval: GenRequest,
    human_eval: GenRequest,
    /// Robot-random videos (the transfer); folding has no robot kind.
    robot: Option<GenRequest>,
}

impl RowVideos {
    /// The requests of `row`'s videos under `<out>/<task>/`.
    pub(super) fn new(args: &Args, row: &Row, threads: usize) -> Self {
        let task_dir = args.out.join(row.task.to_string());
        let demo = GenRequest {
            task: row.task,
            variant: ObjectVariant::A,
            kind: VideoKind::Human,
            videos: 1,
            frames: args.demo_frames,
            variation: None,
            clutter: 1,
            seed: args.seed,
            out_dir: task_dir.join("demo"),
            threads,
            image_format: args.image.image_format,
            jpeg_quality: args.image.jpeg_quality(),
        };
        let robot = (row.task != TaskName::Folding).then(|| GenRequest {
            kind: VideoKind::RobotRandom,
            videos: args.eval_videos,
            frames: args.eval_frames,
            seed: args.seed + 1,
            out_dir: task_dir.join("eval"),
            ..demo.clone()
        });
        // Folding's `eval` held its human evaluation videos before the human column existed.
        let human_eval = GenRequest {
            kind: VideoKind::Human,
            videos: args.eval_videos,
            frames: args.eval_frames,
            seed: args.seed + 1,
            out_dir: task_dir.join(if robot.is_none() {
                "eval"
            } else {
                "eval-human"
            }),
            ..demo.clone()
        };
        let random_eval = GenRequest {
            kind: VideoKind::HumanRandom,
            out_dir: task_dir.join("eval-human-random"),
            ..human_eval.clone()
        };
        Self {
            demo,
            random_eval,
            human_eval,
            robot,
        }
    }

    /// Generates what is missing: the demo, and unless `train_only` (a shard: the merge
    /// evaluates) the evaluation videos.
    pub(super) fn ensure(&self, train_only: bool) -> anyhow::Result<()> {
        ensure_videos(&self.demo)?;
        if !train_only {
            ensure_videos(&self.random_eval)?;
            ensure_videos(&self.human_eval)?;
            if let Some(r) = &self.robot {
                ensure_videos(r)?;
            }
        }
        Ok(())
    }
}

/// One cell: a row's run for one encoder (or the oracle diagnostic).
pub(super) struct Cell<'a> {
    pub(super) row: &'a Row,
    pub(super) encoder: EncoderKind,
    pub(super) oracle: bool,
    pub(super) videos: &'a RowVideos,
}

/// The three evaluations of a cell's run.
pub(super) struct Evals {
    random: geotask_eval::EvalReport,
    human: geotask_eval::EvalReport,
    robot: Option<geotask_eval::EvalReport>,
}

/// What a cell gave: its training report (none for an older reused run) and, unless the
/// table is a shard, its evaluations.
pub(super) struct Outcome {
    trained: Option<RunReport>,
    evals: Option<Evals>,
}

impl Cell<'_> {
    fn graph(&self) -> &'static str {
        if self.oracle {
            "oracle"
        } else {
            self.encoder.name()
        }
    }

    /// Trains the cell's run (or reuses the finished run of the same settings), then,
    /// unless `train_only`, evaluates it; `progress` draws the training's epoch bar.
    pub(super) fn run(
        &self,
        args: &Args,
        train_only: bool,
        progress: bool,
    ) -> anyhow::Result<Outcome> {
        let run_dir = cell_dir(&args.out, self.row, self.encoder, self.oracle);
        let mut config = args.run.apply(
            RunConfig::table51(self.row.constraint, self.encoder),
            args.seed,
        );
        if self.oracle {
            config.training.score = geotask_trainers::vgsil::ScoreForm::Oracle;
        }
        let trained = if RunDir::new(&run_dir).has_model() {
            // A finished run is reused only if it is this cell's run: same settings.
            let saved = RunDir::new(&run_dir)
                .load_config()
                .with_context(|| format!("reading {}", run_dir.display()))?;
            anyhow::ensure!(
                config.resolved(saved.model.input_dim)? == saved,
                "{} holds a run trained with other settings than this table's (compare its \
                 run.json): remove it or choose another --out",
                run_dir.display()
            );
            eprintln!("table51: reusing the model in {}", run_dir.display());
            // Its training report, where the run has one (older runs: none).
            RunDir::new(&run_dir).load_report().ok()
        } else {
            Some(
                crate::train::train(
                    &config,
                    std::slice::from_ref(&self.videos.demo.out_dir),
                    &run_dir,
                    &TrainOptions {
                        resume: true,
                        progress,
                        device: args.device,
                        ..TrainOptions::default()
                    },
                )
                .with_context(|| format!("training {}", run_dir.display()))?,
            )
        };
        if train_only {
            return Ok(Outcome {
                trained,
                evals: None,
            });
        }
        let evaluate = |dir: &Path| -> anyhow::Result<geotask_eval::EvalReport> {
            let options = geotask_eval::EvalOptions {
                device: args.device,
                cache: None,
                overlay: None,
            };
            geotask_eval::evaluate_run(&run_dir, &[dir.to_path_buf()], &options)
                .with_context(|| format!("evaluating {} on {}", run_dir.display(), dir.display()))
        };
        let v = self.videos;
        let evals = Evals {
            random: evaluate(&v.random_eval.out_dir)?,
            human: evaluate(&v.human_eval.out_dir)?,
            robot: v.robot.as_ref().map(|r| evaluate(&r.out_dir)).transpose()?,
        };
        Ok(Outcome {
            trained,
            evals: Some(evals),
        })
    }

    /// The cell's line of the human table and its JSON entry.
    pub(super) fn write(
        &self,
        args: &Args,
        outcome: Outcome,
        human: &mut String,
    ) -> anyhow::Result<serde_json::Value> {
        let run_dir = cell_dir(&args.out, self.row, self.encoder, self.oracle);
        let train_secs = outcome.trained.as_ref().map(|t| t.train.wall_secs);
        let epochs = outcome.trained.as_ref().map(|t| t.train.epochs);
        let Some(e) = outcome.evals else {
            writeln!(
                human,
                "{:<13} {:<6} trained -> {}",
                self.row.name,
                self.graph(),
                run_dir.display()
            )?;
            return Ok(json!({
                "row": self.row.name,
                "encoder": self.encoder.name(),
                "oracle": self.oracle,
                "run": run_dir,
                "train_secs": train_secs,
                "epochs": epochs,
            }));
        };
        let robot_acc = e.robot.as_ref().and_then(|r| r.acc);
        let robot_con = e.robot.as_ref().and_then(|r| r.con_acc);
        // The thesis reports no oracle column.
        let thesis = (!self.oracle).then(|| thesis_of(self.row, self.encoder));
        let thesis_text = |f: fn(Option<f64>) -> String, v: Option<f64>| {
            v.map_or_else(|| "-".to_owned(), |v| f(Some(v)))
        };
        writeln!(
            human,
            "{:<13} {:<6} {:>10} {:>8} {:>9} {:>8} {:>10} {:>8}   {:>11} {:>14}",
            self.row.name,
            self.graph(),
            pct(e.random.acc),
            num(e.random.con_acc),
            pct(e.human.acc),
            num(e.human.con_acc),
            pct(robot_acc),
            num(robot_con),
            thesis_text(pct, thesis.map(|t| t.0)),
            thesis_text(num, thesis.map(|t| t.1))
        )?;
        Ok(json!({
            "row": self.row.name,
            "task": self.row.task.to_string(),
            "constraint": self.row.constraint.short_name(),
            "encoder": self.encoder.name(),
            "oracle": self.oracle,
            "acc": e.human.acc,
            "con_acc": e.human.con_acc,
            "robot_acc": robot_acc,
            "robot_con_acc": robot_con,
            "random_acc": e.random.acc,
            "random_con_acc": e.random.con_acc,
            "thesis_acc": thesis.map(|t| t.0),
            "thesis_con_acc": thesis.map(|t| t.1),
            "train_secs": train_secs,
            "epochs": epochs,
            "eval_human": e.human,
            "eval_human_random": e.random,
            "eval_robot": e.robot,
        }))
    }
}

/// A row's hand-tracking baseline on its three evaluation sets.
pub(super) struct Hand {
    pairs: usize,
    random: geotask_eval::HandTrackingReport,
    human: geotask_eval::HandTrackingReport,
    robot: Option<geotask_eval::HandTrackingReport>,
}

impl Hand {
    /// Tracks `row`'s evaluation videos (no training: evaluated wherever the table is).
    pub(super) fn track(args: &Args, row: &Row, videos: &RowVideos) -> anyhow::Result<Self> {
        let features = args
            .run
            .apply(
                RunConfig::table51(row.constraint, EncoderKind::Deep),
                args.seed,
            )
            .features;
        let options = geotask_eval::HandTrackingOptions::new(row.constraint);
        let track = |dir: &Path| -> anyhow::Result<geotask_eval::HandTrackingReport> {
            geotask_eval::hand_track_videos(&[dir.to_path_buf()], &features, None, &options)
                .with_context(|| format!("hand tracking on {}", dir.display()))
        };
        Ok(Self {
            pairs: options.pairs,
            random: track(&videos.random_eval.out_dir)?,
            human: track(&videos.human_eval.out_dir)?,
            robot: videos
                .robot
                .as_ref()
                .map(|r| track(&r.out_dir))
                .transpose()?,
        })
    }

    /// The row's `hand` line of the human table and its JSON entry.
    pub(super) fn write(self, row: &Row, human: &mut String) -> anyhow::Result<serde_json::Value> {
        writeln!(
            human,
            "{:<13} {:<6} {:>10} {:>8} {:>9} {:>8} {:>10} {:>8}   {:>11} {:>14}",
            row.name,
            "hand",
            pct(self.random.acc),
            num(self.random.con_acc),
            pct(self.human.acc),
            num(self.human.con_acc),
            pct(self.robot.as_ref().and_then(|e| e.acc)),
            num(self.robot.as_ref().and_then(|e| e.con_acc)),
            "-",
            "-"
        )?;
        Ok(json!({
            "pairs": self.pairs,
            "random": self.random,
            "human": self.human,
            "robot": self.robot,
        }))
    }
}
