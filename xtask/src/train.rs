//! `cargo xtask train`: VGS-IL training of a graph task function on demo videos (issue 8).

use std::path::PathBuf;

use crate::output::Report;
use anyhow::Context;
use geotask_features::{LsdParams, OrbParams};
use geotask_geometry::ConstraintKind;
use geotask_taskfn::{DeviceChoice, EncoderKind, TaskFnConfig, write_atomic};
use geotask_trainers::cache::{FeatureSettings, KeypointSelection};
use geotask_trainers::data::Correspondence;
use geotask_trainers::vgsil::{ErrorScale, ScoreForm};
use geotask_trainers::video::{default_cache_dir, list_videos, load_video};
use geotask_trainers::{RunOptions, VgsIlParams, train};

/// Arguments of `train`.
#[derive(clap::Args)]
pub struct Args {
    /// Demo directories (every `.mcap` inside) or files.
    #[arg(long, num_args = 1.., required = true)]
    pub data: Vec<PathBuf>,
    /// Constraint type: pp, pl or ll.
    #[arg(long)]
    pub constraint: ConstraintKind,
    /// Node encoder: deep, orb or sift.
    #[arg(long, default_value = "deep")]
    pub encoder: EncoderKind,
    /// Training algorithm (only vgs-il).
    #[arg(long, default_value = "vgs-il")]
    pub algo: String,
    /// Seed of weights, shuffling and Monte-Carlo draws.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Early stopping: epochs without an objective gain before stopping (0 disables).
    #[arg(long, default_value_t = 8)]
    pub patience: usize,
    /// Maximum epochs.
    #[arg(long, default_value_t = 30)]
    pub epochs: usize,
    /// Backend: ndarray or flex.
    #[arg(long, default_value = "ndarray")]
    pub device: DeviceChoice,
    /// Continue from the last checkpoint in --out.
    #[arg(long)]
    pub resume: bool,
    /// Hidden size (32: the CPU default, inference within the 30 Hz loop's budget).
    #[arg(long, default_value_t = 32)]
    pub hidden: usize,
    /// Message-passing layers K.
    #[arg(long, default_value_t = 3)]
    pub layers: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Error scale beta of the VGS-IL score (of the compared error: log or normalised units).
    #[arg(long, default_value_t = 100.0)]
    pub beta: f64,
    /// Score form: `matched` (the error change of corresponding instances), `thesis` (each
    /// frame's own weighted error, eq. 5.17), `expected` (each corresponding instance's own
    /// objective, weighted), `tracked` (as `expected`, instances followed by KLT flow) or
    /// `to-goal` (as `tracked`, each frame against the demo's last one); `oracle` is a diagnostic, not a method: supervised by the simulator's ground truth (an
    /// upper bound for the others on the same demo).
    #[arg(long, default_value = "tracked")]
    pub score: ScoreForm,
    /// Which error the score compares: `linear` (the norm, thesis) or `log` (its logarithm,
    /// which rewards the pair whose error closes to zero; use a beta of ~20 with it).
    #[arg(long, default_value = "log")]
    pub error: ErrorScale,
    /// Longest gap in frames of a scored transition (1 = consecutive frames, the thesis's).
    #[arg(long, default_value_t = 1)]
    pub span: usize,
    /// Floor added to a norm before the log of `--error log` (normalised units).
    #[arg(long, default_value_t = 0.005)]
    pub log_floor: f64,
    /// RSW weight lambda (thesis: 0.1).
    #[arg(long, default_value_t = 0.1)]
    pub rsw_lambda: f64,
    /// Weight of the goal term (0 = the thesis's loss): the selected constraints' error,
    /// relative to the frame's mean, on frames at the end of the demo.
    #[arg(long, default_value_t = 0.0)]
    pub goal_weight: f64,
    /// GCR weight (thesis: 0.1; default 1, measured: docs/LEARNING.md).
    #[arg(long, default_value_t = 1.0)]
    pub gcr_alpha: f64,
    /// How consecutive frames' features correspond for GCR and the matched/expected scores:
    /// `flow` (KLT, then the nearest detection) or `matching` (BRIEF, session 4).
    #[arg(long, default_value = "flow")]
    pub correspondence: Correspondence,
    /// Augment the deep encoder's patches during training: each step rotates (by 90-degree
    /// turns) and mirrors all of its patches by one random element of the square's symmetries.
    #[arg(long)]
    pub augment: bool,
    /// Train only on the transitions of each demo's last share of frames (1 = all).
    #[arg(long, default_value_t = 1.0)]
    pub tail_share: f64,
    /// Temperature of the log-sum-exp surrogate of the expected/tracked/to-goal objective (0 =
    /// the objective itself; default 0.05, measured: docs/LEARNING.md).
    #[arg(long, default_value_t = 0.05)]
    pub tilt: f64,
    /// Keypoint warm-up: in the first `--warmup-epochs` epochs score only the instances among
    /// each frame's first N keypoints (the candidates of `--max-keypoints N`; a no-op at
    /// `--max-keypoints` <= N; default 40, measured: docs/LEARNING.md)
    #[arg(long, default_value_t = 40)]
    pub warmup_keypoints: usize,
    /// Epochs of the keypoint warm-up (0 = off)
    #[arg(long, default_value_t = 10)]
    pub warmup_epochs: usize,
    /// Which candidates a frame offers.
    #[command(flatten)]
    pub features: FeatureArgs,
    /// Features cache directory (default: `.features-cache` inside each data directory).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// Run directory.
    /// Diagnostic: load the simulator's ground truth (not trained on) and log per epoch, on
    /// stderr, how the tracked objective and the weights treat the correct instances.
    #[arg(long)]
    pub probe: bool,
    /// Start from the weights of a trained model (run directory; same network sizes, any
    /// keypoint cap) instead of the seed's initialisation
    #[arg(long)]
    pub init: Option<PathBuf>,
    #[arg(long)]
    pub out: PathBuf,
}

/// The candidate settings shared by `train` and `candidates`.
#[derive(clap::Args, Clone, Copy)]
pub struct FeatureArgs {
    /// Keypoints kept per frame.
    #[arg(long, default_value_t = 60)]
    pub max_keypoints: usize,
    /// Segments kept per frame.
    #[arg(long, default_value_t = 64)]
    pub max_segments: usize,
    /// How the kept keypoints are chosen: `spread` (grid round-robin over all pyramid
    /// levels) or `strongest` (ORB's first).
    #[arg(long, default_value = "spread")]
    pub selection: KeypointSelection,
}

/// The feature settings a run uses (also written as `features.json` beside the model).
pub fn settings(
    encoder: EncoderKind,
    max_keypoints: usize,
    max_segments: usize,
    selection: KeypointSelection,
) -> FeatureSettings {
    FeatureSettings {
        orb: OrbParams::default(),
        lines: LsdParams::default(),
        encoder,
        max_keypoints,
        max_segments,
        selection,
    }
}

/// Trains and reports.
pub fn run(args: Args) -> anyhow::Result<Report> {
    anyhow::ensure!(
        args.algo == "vgs-il",
        "--algo {}: only vgs-il is implemented",
        args.algo
    );
    let settings = settings(
        args.encoder,
        args.features.max_keypoints,
        args.features.max_segments,
        args.features.selection,
    );
    let hash = settings.hash()?;
    let mut demos = Vec::new();
    let mut cached = 0;
    for dir in &args.data {
        let cache_dir = args.cache.clone().unwrap_or_else(|| default_cache_dir(dir));
        for path in list_videos(dir)? {
            eprintln!("features: {}", path.display());
            let v = load_video(&path, &settings, &cache_dir)
                .with_context(|| format!("loading {}", path.display()))?;
            cached += usize::from(v.cached);
            let truth = if args.score == ScoreForm::Oracle || args.probe {
                geotask_geometry::AdmissibleParams::new(
                    args.features.max_keypoints,
                    args.features.max_segments,
                )
                .map_err(geotask_eval::Error::from)
                .and_then(|admissible| geotask_eval::oracle_truth(&v, args.constraint, &admissible))
                .with_context(|| {
                    format!(
                        "{}: ground truth for --score oracle or --probe",
                        path.display()
                    )
                })?
            } else {
                Vec::new()
            };
            let mut demo = v.demo;
            demo.truth = truth;
            demos.push(demo);
        }
    }
    let dim = demos
        .first()
        .and_then(|d| d.frames.first())
        .map(|f| f.rows.dim)
        .context("no frames in the demo set")?;
    let mut config = TaskFnConfig::new(args.constraint, args.encoder, dim, hash)
        .with_hidden(args.hidden)
        .with_layers(args.layers)
        .with_max_keypoints(args.features.max_keypoints)
        .with_max_segments(args.features.max_segments);
    if args.encoder == EncoderKind::Deep {
        config = config.with_patch_side((dim as f64).sqrt().round() as usize);
    }
    let params = VgsIlParams {
        epochs: args.epochs,
        patience: args.patience,
        seed: args.seed,
        learning_rate: args.lr,
        beta: args.beta,
        score: args.score,
        error: args.error,
        log_floor: args.log_floor,
        span: args.span,
        rsw_lambda: args.rsw_lambda,
        gcr_alpha: args.gcr_alpha,
        correspondence: args.correspondence,
        augment: args.augment,
        tail_share: args.tail_share,
        tilt: args.tilt,
        warmup_keypoints: args.warmup_keypoints,
        warmup_epochs: args.warmup_epochs,
        goal_weight: args.goal_weight,
        ..VgsIlParams::default()
    };
    std::fs::create_dir_all(&args.out)?;
    write_atomic(
        &args.out.join("features.json"),
        &serde_json::to_vec_pretty(&settings)?,
    )?;
    let report = train(
        &demos,
        config,
        &params,
        &RunOptions {
            out: args.out.clone(),
            resume: args.resume,
            init: args.init.clone(),
            progress: true,
            device: args.device,
        },
    )?;
    let last = report.history.last();
    let human = format!(
        "trained {} on {} videos ({} from the features cache): {} epochs, {} steps, {:.1} s{}\n\
         final objective {:.4}, RSW {:.4}, top-1 weight {:.3}\nmodel: {}",
        args.encoder.name(),
        demos.len(),
        cached,
        report.epochs,
        report.steps,
        report.wall_secs,
        if report.stopped_early {
            " (early stop)"
        } else {
            ""
        },
        last.map_or(f64::NAN, |s| s.objective),
        last.map_or(f64::NAN, |s| s.rsw),
        last.map_or(f64::NAN, |s| s.top1_weight),
        args.out.display()
    );
    Report::new(
        &serde_json::json!({ "out": args.out, "videos": demos.len(), "report": report }),
        human,
    )
}
