//! `cargo xtask table51`: the thesis's Table 5.1 on the simulator — one human demonstration
//! per task, VGS-IL training of the deep-feature, SIFT- and ORB-graph task functions, and Acc /
//! ConAcc on other human videos of the same task (the thesis's protocol for Table 5.1, 5.5.1)
//! and on robot videos (the human-to-robot transfer of 5.5.2) — printed beside the thesis's
//! figures. `--oracle` adds a diagnostic column: the deep-feature graph supervised by the
//! simulator's ground truth instead of trained from temporal order.
//!
//! Orchestration only (sim `generate`, then the `train` and `eval` subcommands' code; each
//! cell's run is [`geotask_trainers::run::RunConfig::table51`] with the command line's
//! settings, whose defaults are the library's). Every
//! stage is skipped when its output already exists, so an interrupted run continues.
//!
//! Each row also gets the thesis's hand-tracking baseline (5.5, "Baselines (1)";
//! `geotask_eval::hand_track_videos`: N ground-truth pairs chosen on frame 0, followed by
//! KLT and, for segments, the moving-edge tracker), printed as the graph `hand` and written as `"hand_tracking": {row: {"random",
//! "human", "robot"}}` beside `"rows"`. It trains nothing, so `--merge` computes it and
//! `--shard` does not.

use std::fmt::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use geotask_geometry::ConstraintKind;
use geotask_sim::generate::{GenRequest, generate};
use geotask_sim::task::TaskName;
use geotask_system::campaign::Shard;
use geotask_taskfn::{DeviceChoice, EncoderKind};
use geotask_trainers::run::{RunDir, TrainOptions};
use serde_json::json;

use crate::output::Report;

mod cells;
use cells::{Cell, Hand, RowVideos};

/// Arguments of `table51`.
#[derive(clap::Args)]
pub struct Args {
    /// Output folder (videos, runs, table.json).
    #[arg(long, default_value = "out/table51")]
    pub out: PathBuf,
    /// Rows: sorting, insertion-pp, insertion-ll, folding, screwing (default: all).
    #[arg(long, value_delimiter = ',')]
    pub rows: Vec<String>,
    /// Encoders: deep, sift, orb (default: all).
    #[arg(long, value_delimiter = ',')]
    pub encoders: Vec<EncoderKind>,
    /// Frames of the human demonstration (thesis: about 13 s at 30 fps).
    #[arg(long, default_value_t = 400)]
    pub demo_frames: u32,
    /// How the generated videos store their frames (`gen --image-format`, `--jpeg-quality`).
    #[command(flatten)]
    pub image: crate::r#gen::ImageArgs,
    /// Evaluation videos per task and kind: human videos of other worlds (seed + 1; the
    /// thesis's Table 5.1) and robot-random ones (the transfer; folding has no robot kind).
    #[arg(long, default_value_t = 2)]
    pub eval_videos: u32,
    /// Also train and evaluate the oracle diagnostic (`train --score oracle`, deep encoder):
    /// what the network learns from the demo when told the answer.
    #[arg(long)]
    pub oracle: bool,
    /// Frames per evaluation video.
    #[arg(long, default_value_t = 100)]
    pub eval_frames: u32,
    /// The runs' settings (every default the library's: the seventh run's protocol,
    /// docs/LEARNING.md).
    #[command(flatten)]
    pub run: crate::train::RunArgs,
    /// Cells trained and evaluated at once (each on one core; default: available cores).
    /// Every cell is seeded and independent, so the table does not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Backend (training and evaluation).
    #[arg(long, value_enum, default_value_t = TrainOptions::default().device)]
    pub device: DeviceChoice,
    /// Seed of the demos (evaluation videos use seed + 1) and of training.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Cells over machines: `--plan`, `--shard I/N` (cell k: rows in order, each row's
    /// columns in order; a shard trains its cells' runs into the shared `--out` and writes no
    /// table), `--merge` (trains nothing: evaluates every run and writes the table).
    #[command(flatten)]
    pub shards: crate::output::ShardArgs,
}

/// One row of Table 5.1: the task, the constraint type, and the thesis's Acc / ConAcc for
/// SIFT-graph, ORB-graph and deep-feature graph.
struct Row {
    name: &'static str,
    task: TaskName,
    constraint: ConstraintKind,
    thesis: [(f64, f64); 3],
}

const ROWS: [Row; 5] = [
    Row {
        name: "sorting",
        task: TaskName::Sorting,
        constraint: ConstraintKind::PointToPoint,
        thesis: [(1.0, 0.86), (0.789, 0.78), (1.0, 0.98)],
    },
    Row {
        name: "insertion-pp",
        task: TaskName::Insertion,
        constraint: ConstraintKind::PointToPoint,
        thesis: [(1.0, 0.90), (0.687, 0.82), (1.0, 0.85)],
    },
    Row {
        name: "insertion-ll",
        task: TaskName::Insertion,
        constraint: ConstraintKind::LineToLine,
        thesis: [(0.812, 0.42), (0.812, 0.31), (0.93, 0.91)],
    },
    Row {
        name: "folding",
        task: TaskName::Folding,
        constraint: ConstraintKind::PointToPoint,
        thesis: [(0.80, 0.93), (0.742, 0.50), (0.84, 0.98)],
    },
    Row {
        name: "screwing",
        task: TaskName::Screwing,
        constraint: ConstraintKind::PointToPoint,
        thesis: [(0.33, 0.93), (0.27, 0.75), (0.49, 0.92)],
    },
];

fn thesis_of(row: &Row, encoder: EncoderKind) -> (f64, f64) {
    match encoder {
        EncoderKind::Sift => row.thesis[0],
        EncoderKind::Orb => row.thesis[1],
        EncoderKind::Deep => row.thesis[2],
    }
}

/// Whether `dir` holds at least one MCAP file.
pub(crate) fn has_mcap(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|entries| {
        entries
            .filter_map(Result::ok)
            .any(|e| e.path().extension().is_some_and(|x| x == "mcap"))
    })
}

/// The simulator's video paths' version in a folder's stamp: 2 since the human demos' approach
/// lost its 6 cm jump (docs/SIM.md, "Video kinds"), so folders of older videos are not reused.
const VIDEOS_STAMP_VERSION: u32 = 2;

/// The stamp file [`ensure_videos`] writes beside the videos it generated.
const VIDEOS_STAMP: &str = ".request.json";

/// What decides a folder's videos: the request without its folder and thread count.
fn videos_stamp(request: &GenRequest) -> anyhow::Result<serde_json::Value> {
    let mut value = serde_json::to_value(request)?;
    if let Some(map) = value.as_object_mut() {
        map.remove("out_dir");
        map.remove("threads");
        map.insert("paths_version".to_owned(), json!(VIDEOS_STAMP_VERSION));
    }
    Ok(value)
}

/// Generates `request`'s videos unless its folder already holds them (reused, and said so).
/// A folder whose stamp is another request's, or that has videos and no stamp (made by an
/// older version), is refused rather than silently evaluated as if it were this request's.
pub(crate) fn ensure_videos(request: &GenRequest) -> anyhow::Result<()> {
    let stamp = videos_stamp(request)?;
    let stamp_path = request.out_dir.join(VIDEOS_STAMP);
    if has_mcap(&request.out_dir) {
        let found: Option<serde_json::Value> = std::fs::read(&stamp_path)
            .ok()
            .and_then(|bytes| serde_json::from_slice(&bytes).ok());
        anyhow::ensure!(
            found.as_ref() == Some(&stamp),
            "{} holds videos of another request or of an older simulator (its {} is {}; this \
             run needs {}): remove the folder or choose another --out",
            request.out_dir.display(),
            VIDEOS_STAMP,
            found.map_or_else(|| "missing".to_owned(), |v| v.to_string()),
            stamp
        );
        eprintln!("reusing the videos in {}", request.out_dir.display());
        return Ok(());
    }
    eprintln!(
        "generating {} {} video(s) of {} ({} frames)",
        request.videos,
        request.kind.as_str(),
        request.task,
        request.frames
    );
    let bar = indicatif::ProgressBar::new(u64::from(request.videos) * u64::from(request.frames));
    generate(request, None, &|| bar.inc(1))
        .with_context(|| format!("generating {}", request.out_dir.display()))?;
    bar.finish_and_clear();
    geotask_taskfn::write_atomic(&stamp_path, &serde_json::to_vec_pretty(&stamp)?)
        .with_context(|| format!("writing {}", stamp_path.display()))?;
    Ok(())
}

/// A share as a percentage with one decimal, `n/a` when absent.
pub(crate) fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".to_owned(), |a| format!("{:.1}%", 100.0 * a))
}

/// A figure with two decimals, `n/a` when absent.
pub(crate) fn num(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".to_owned(), |c| format!("{c:.2}"))
}

/// A column of the table: the encoder, and whether it is the oracle diagnostic.
type Column = (EncoderKind, bool);

/// The run folder of a cell: `<out>/<row>-<encoder>[-oracle]`.
fn cell_dir(out: &Path, row: &Row, encoder: EncoderKind, oracle: bool) -> PathBuf {
    out.join(format!(
        "{}-{}{}",
        row.name,
        encoder.name(),
        if oracle { "-oracle" } else { "" }
    ))
}

/// Runs the table.
pub fn run(args: Args) -> anyhow::Result<Report> {
    let rows: Vec<&Row> = if args.rows.is_empty() {
        ROWS.iter().collect()
    } else {
        args.rows
            .iter()
            .map(|name| {
                ROWS.iter().find(|r| r.name == name).with_context(|| {
                    format!(
                        "--rows {name}: expected sorting, insertion-pp, insertion-ll, folding, screwing"
                    )
                })
            })
            .collect::<anyhow::Result<_>>()?
    };
    let encoders = if args.encoders.is_empty() {
        vec![EncoderKind::Deep, EncoderKind::Sift, EncoderKind::Orb]
    } else {
        args.encoders.clone()
    };
    let columns: Vec<(EncoderKind, bool)> = encoders
        .iter()
        .map(|&e| (e, false))
        .chain(args.oracle.then_some((EncoderKind::Deep, true)))
        .collect();
    if let Some(plan) = args.shards.plan(rows.len() * columns.len())? {
        return Ok(plan);
    }
    let shard = args.shards.shard();
    let sharded = shard != Shard::ALL;
    let threads = args.threads.unwrap_or_else(crate::output::all_cores);
    let mut human = String::new();
    writeln!(
        human,
        "Table 5.1 on the simulator: one {}-frame human demo per task; Acc / ConAcc on {} human-random video(s) of {} frames (the thesis's protocol, 5.5.1: a person moving the tool at random), on as many human demos, and on as many robot-random ones (transfer)",
        args.demo_frames, args.eval_videos, args.eval_frames
    )?;
    if !sharded {
        writeln!(
            human,
            "{:<13} {:<6} {:>10} {:>8} {:>9} {:>8} {:>10} {:>8}   {:>11} {:>14}",
            "row",
            "graph",
            "random Acc",
            "ConAcc",
            "demo Acc",
            "ConAcc",
            "robot Acc",
            "ConAcc",
            "thesis Acc",
            "thesis ConAcc"
        )?;
    }
    // The videos first (each generation spreads its frames over the cores), then the cells
    // and the hand-tracking rows on `threads` workers, printed in the table's order.
    let mut prepared: Vec<(&Row, Vec<Column>, RowVideos)> = Vec::new();
    for (r, row) in rows.into_iter().enumerate() {
        let mine: Vec<Column> = columns
            .iter()
            .enumerate()
            .filter(|(c, _)| shard.contains(r * columns.len() + c))
            .map(|(_, &col)| col)
            .collect();
        if mine.is_empty() {
            continue;
        }
        if args.shards.merge
            && let Some(dir) = mine
                .iter()
                .map(|&(e, o)| cell_dir(&args.out, row, e, o))
                .find(|d| !RunDir::new(d).has_model())
        {
            anyhow::bail!(
                "--merge: {} holds no trained run; run its shard first (`--plan` lists them)",
                dir.display()
            );
        }
        let videos = RowVideos::new(&args, row, threads);
        // A shard only trains (the merge evaluates every run once).
        videos.ensure(sharded)?;
        prepared.push((row, mine, videos));
    }
    let cells: Vec<Cell<'_>> = prepared
        .iter()
        .flat_map(|(row, mine, videos)| {
            mine.iter().map(move |&(encoder, oracle)| Cell {
                row,
                encoder,
                oracle,
                videos,
            })
        })
        .collect();
    // One bar over the cells when several train at once (their epoch bars would overwrite
    // each other); each training's own bar otherwise.
    let bar = (threads > 1 && cells.len() > 1).then(|| {
        eprintln!("table51: {} cells on {threads} workers", cells.len());
        indicatif::ProgressBar::new(cells.len() as u64)
    });
    let outcomes = crate::output::par_map(&cells, threads, |cell| {
        let outcome = cell.run(&args, sharded, bar.is_none());
        if let Some(b) = &bar {
            b.inc(1);
        }
        outcome
    })?;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let mut hands = if sharded {
        Vec::new()
    } else {
        crate::output::par_map(&prepared, threads, |(row, _, videos)| {
            Hand::track(&args, row, videos)
        })?
    }
    .into_iter();
    let mut results = Vec::new();
    let mut hand_tracking = serde_json::Map::new();
    let mut outcomes = outcomes.into_iter();
    let mut cells = cells.iter();
    for (row, mine, _) in &prepared {
        for (cell, outcome) in cells.by_ref().zip(outcomes.by_ref()).take(mine.len()) {
            results.push(cell.write(&args, outcome, &mut human)?);
        }
        if let Some(hand) = hands.next() {
            hand_tracking.insert(row.name.to_owned(), hand.write(row, &mut human)?);
        }
    }
    let mut table = json!({
        "settings": {
            "demo_frames": args.demo_frames, "eval_videos": args.eval_videos,
            "eval_frames": args.eval_frames, "epochs": args.run.epochs,
            "max_keypoints": args.run.features.max_keypoints, "max_segments": args.run.features.max_segments,
            "hidden": args.run.hidden, "layers": args.run.layers, "lr": args.run.lr, "beta": args.run.beta,
            "device": args.device.name(), "seed": args.seed,
            "gcr_alpha": args.run.gcr_alpha, "correspondence": args.run.correspondence, "augment": args.run.augment, "tilt": args.run.tilt, "oracle": args.oracle, "patience": args.run.patience,
            "goal_weight": args.run.goal_weight, "score": args.run.score, "selection": args.run.features.selection, "patch_colour": args.run.features.patch_colour, "patch_side": args.run.features.patch_side, "patch_norm": args.run.patch_norm,
        },
        "rows": results,
    });
    if !sharded && let Some(t) = table.as_object_mut() {
        t.insert("hand_tracking".to_owned(), hand_tracking.into());
    }
    if sharded {
        writeln!(
            human,
            "shard {shard}: its cells' runs trained; `--merge` (or the command without --shard) evaluates them and writes the table"
        )?;
        return Report::new(&table, human);
    }
    writeln!(
        human,
        "hand: the hand-tracking baseline (thesis 5.5): up to {} correct pairs picked on frame 0 by the ground truth, followed by KLT; Acc = share of frames with a tracked pair still correct, ConAcc 1 if one stays correct throughout every video (else n/a)",
        geotask_eval::DEFAULT_PAIRS
    )?;
    std::fs::create_dir_all(&args.out)?;
    geotask_taskfn::write_atomic(
        &args.out.join("table.json"),
        &serde_json::to_vec_pretty(&table)?,
    )?;
    writeln!(human, "table: {}", args.out.join("table.json").display())?;
    Report::new(&table, human)
}

#[cfg(test)]
mod tests {
    use super::*;
    use geotask_sim::generate::ImageFormat;
    use geotask_sim::task::ObjectVariant;
    use geotask_sim::video::VideoKind;

    fn request(dir: &Path) -> GenRequest {
        GenRequest {
            task: TaskName::Sorting,
            variant: ObjectVariant::A,
            kind: VideoKind::HumanRandom,
            videos: 1,
            frames: 2,
            variation: None,
            clutter: 0,
            seed: 4,
            out_dir: dir.to_path_buf(),
            threads: 1,
            image_format: ImageFormat::default(),
            jpeg_quality: None,
        }
    }

    #[test]
    fn a_folder_of_other_or_unstamped_videos_is_refused_not_reused() {
        let dir = tempfile::tempdir().unwrap();
        let videos = dir.path().join("v");
        ensure_videos(&request(&videos)).unwrap();
        // The same request reuses them; the thread count does not matter.
        ensure_videos(&GenRequest {
            threads: 2,
            ..request(&videos)
        })
        .unwrap();
        // Another seed or kind in the same folder is refused, naming the folder.
        let err = ensure_videos(&GenRequest {
            seed: 5,
            ..request(&videos)
        })
        .unwrap_err();
        assert!(
            err.to_string().contains(&videos.display().to_string()),
            "{err}"
        );
        // Videos without a stamp (an older version's) are refused too.
        std::fs::remove_file(videos.join(VIDEOS_STAMP)).unwrap();
        assert!(ensure_videos(&request(&videos)).is_err());
    }
}
