//! `cargo xtask train`: VGS-IL training of a graph task function on demo videos (issue 8):
//! the command line over [`geotask_trainers::run::train_run`]. Every default comes from the
//! library's ([`RunConfig::new`], [`TrainOptions::default`]): plain `cargo xtask train --data D
//! --constraint pp --out R` trains with the protocol of the documented figures. With
//! `--algo inmaxent-pixel` it trains the Chapter 3 pixel task function instead
//! ([`geotask_trainers::pixel::train_pixel_run`], defaults [`PixelRunConfig::default`]); with
//! `--algo bc` behaviour cloning on kinesthetic demos ([`geotask_trainers::bc::train_bc_run`],
//! defaults [`BcRunConfig::default`]).

use std::path::{Path, PathBuf};

use crate::output::Report;
use geotask_features::{LsdParams, OrbParams, PatchColour};
use geotask_geometry::ConstraintKind;
use geotask_taskfn::PixelConfig;
use geotask_taskfn::{DeviceChoice, EncoderKind, PatchNorm};
use geotask_trainers::PartitionEstimator;
use geotask_trainers::bc::{BcRunConfig, BcRunReport, BcTarget, train_bc_run};
use geotask_trainers::cache::{FeatureSettings, KeypointSelection};
use geotask_trainers::data::Correspondence;
use geotask_trainers::pixel::{Negatives, PixelRunConfig, PixelRunReport, train_pixel_run};
use geotask_trainers::run::{Algo, RunConfig, RunDir, RunReport, TrainOptions, train_run};
use geotask_trainers::vgsil::{ErrorScale, ExpectedFit, ScoreForm};

/// The default run (the documented protocol) that every default below is read from.
fn preset() -> RunConfig {
    RunConfig::new(ConstraintKind::PointToPoint, EncoderKind::Deep)
}

/// Arguments of `train`.
#[derive(clap::Args)]
pub struct Args {
    /// Demo directories (every `.mcap` inside) or files; with --algo covgs-il, one directory
    /// per object.
    #[arg(long, num_args = 1.., required = true)]
    pub data: Vec<PathBuf>,
    /// Constraint type: pp, pl or ll (required with --algo vgs-il).
    #[arg(long)]
    pub constraint: Option<ConstraintKind>,
    /// Node encoder: deep, orb or sift.
    #[arg(long, value_enum, default_value_t = preset().features.encoder)]
    pub encoder: EncoderKind,
    /// Training algorithm: `vgs-il` (the graph task function, thesis Ch. 5),
    /// `inmaxent-pixel` (the pixel task function, thesis Ch. 3, Algorithm 1), `bc`
    /// (behaviour cloning, thesis 7.3's baseline: image -> joints from kinesthetic demos) or
    /// `covgs-il` (one graph task function for a category: thesis Ch. 6, Algorithm 4; one
    /// --data directory per object, at least two).
    #[arg(long, value_enum, default_value_t = Algo::default())]
    pub algo: Algo,
    /// The pixel task function's settings (--algo inmaxent-pixel).
    #[command(flatten)]
    pub pixel: PixelArgs,
    /// Behaviour cloning's settings (--algo bc).
    #[command(flatten)]
    pub bc: BcArgs,
    /// CoVGS-IL's settings (--algo covgs-il; every --data argument is one object).
    #[command(flatten)]
    pub covgs: crate::train_covgs::CovgsArgs,
    /// Seed of weights, shuffling and Monte-Carlo draws.
    #[arg(long, default_value_t = preset().training.seed)]
    pub seed: u64,
    /// Backend: ndarray or flex.
    #[arg(long, value_enum, default_value_t = TrainOptions::default().device)]
    pub device: DeviceChoice,
    /// Replace a trained run or checkpoints already in --out (without it, an existing run is
    /// refused; --resume continues it instead).
    #[arg(long, conflicts_with = "resume")]
    pub force: bool,
    /// Continue from the last checkpoint in --out.
    #[arg(long)]
    pub resume: bool,
    /// The run's settings.
    #[command(flatten)]
    pub run: RunArgs,
    /// Features cache directory (default: `.features-cache` inside each data directory).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// Diagnostic: load the simulator's ground truth (not trained on) and log per epoch, on
    /// stderr, how the tracked objective and the weights treat the correct instances.
    #[arg(long)]
    pub probe: bool,
    /// Start from the weights of a trained model (run directory; same network sizes, any
    /// keypoint cap) instead of the seed's initialisation.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Run directory (created if missing): run.json, the model (config.json, model.bpk),
    /// checkpoints, curves and report.json.
    #[arg(long)]
    pub out: PathBuf,
}

/// The settings of `--algo inmaxent-pixel` (`--epochs`, `--lr` and `--seed` are shared with
/// vgs-il, and their defaults are the same); each default is the library's
/// ([`PixelRunConfig::default`]).
#[derive(clap::Args, Clone, Copy)]
pub struct PixelArgs {
    /// The task's controlled DOF d: the length of the pixel task function's output.
    #[arg(long, default_value_t = PixelConfig::default().dof)]
    pub dof: usize,
    /// Side of the grey, area-averaged square input (a multiple of 8).
    #[arg(long, default_value_t = PixelConfig::default().input_side)]
    pub input_side: usize,
    /// The thesis's plain network `nn(Delta o)` instead of the antisymmetric
    /// `(nn(Delta o) - nn(Delta o')) / 2` (docs/LEARNING.md, "The pixel task function").
    #[arg(long)]
    pub plain: bool,
    /// What is presented besides the demo's transitions: `none` (the thesis's), `reversed`
    /// (each transition time-reversed, its score pushed down) or `reversed-still` (and the
    /// still pair pulled to 0).
    #[arg(long, value_enum, default_value_t = PixelRunConfig::default().training.negatives)]
    pub negatives: Negatives,
    /// Samples per optimiser step (inmaxent-pixel: transitions; bc: image / joint pairs).
    #[arg(long, default_value_t = PixelRunConfig::default().training.batch)]
    pub batch: usize,
    /// The human factor sigma0 of the InMaxEnt objective.
    #[arg(long, default_value_t = PixelRunConfig::default().training.sigma0)]
    pub sigma0: f64,
    /// The demonstrator's confidence alpha, mapped to sigma0 (0.9 gives 0.55).
    #[arg(long, conflicts_with = "sigma0")]
    pub alpha: Option<f64>,
    /// Monte-Carlo samples of Z per transition (the thesis's estimator).
    #[arg(long, default_value_t = 64)]
    pub samples: usize,
    /// The exact closed form of Z instead of Monte Carlo.
    #[arg(long, conflicts_with = "samples")]
    pub closed_form: bool,
}

/// The settings of `--algo bc` (`--epochs`, `--lr`, `--batch` and `--seed` are shared, with
/// the same defaults); each default is the library's ([`BcRunConfig::default`]).
#[derive(clap::Args, Clone, Copy)]
pub struct BcArgs {
    /// What behaviour cloning regresses: `position` (the joint values h frames ahead, the
    /// thesis's) or `velocity` (the joint velocities over those h frames).
    #[arg(long, value_enum, default_value_t = BcRunConfig::default().target)]
    pub target: BcTarget,
    /// How many demo frames ahead a frame's label is taken (h).
    #[arg(long, default_value_t = BcRunConfig::default().training.horizon_frames)]
    pub horizon: usize,
    /// Demos held out for validation (the last ones given).
    #[arg(long, default_value_t = BcRunConfig::default().training.validation_demos)]
    pub validation_demos: usize,
    /// Width of the downscaled RGB input.
    #[arg(long, default_value_t = BcRunConfig::default().model.input_width)]
    pub input_width: usize,
    /// Height of the downscaled RGB input.
    #[arg(long, default_value_t = BcRunConfig::default().model.input_height)]
    pub input_height: usize,
}

impl BcArgs {
    /// The behaviour-cloning run of these settings with the shared options.
    pub fn config(&self, epochs: usize, lr: f64, batch: usize, seed: u64) -> BcRunConfig {
        let mut run = BcRunConfig {
            target: self.target,
            ..BcRunConfig::default()
        };
        run.model.input_width = self.input_width;
        run.model.input_height = self.input_height;
        run.model.seed = seed;
        let t = &mut run.training;
        t.epochs = epochs;
        t.learning_rate = lr;
        t.batch = batch;
        t.horizon_frames = self.horizon;
        t.validation_demos = self.validation_demos;
        t.seed = seed;
        run
    }
}

impl PixelArgs {
    /// The pixel run of these settings with the shared `epochs`, `lr` and `seed`.
    pub fn config(&self, epochs: usize, lr: f64, seed: u64) -> anyhow::Result<PixelRunConfig> {
        let mut run = PixelRunConfig::default();
        run.model.dof = self.dof;
        run.model.input_side = self.input_side;
        run.model.antisymmetric = !self.plain;
        run.model.seed = seed;
        let t = &mut run.training;
        t.epochs = epochs;
        t.learning_rate = lr;
        t.seed = seed;
        t.negatives = self.negatives;
        t.batch = self.batch;
        t.sigma0 = match self.alpha {
            Some(alpha) => geotask_trainers::sigma0_from_confidence(alpha)?,
            None => self.sigma0,
        };
        t.estimator = if self.closed_form {
            PartitionEstimator::ClosedForm
        } else {
            PartitionEstimator::MonteCarlo {
                samples: self.samples,
            }
        };
        run.validate()?;
        Ok(run)
    }
}

/// A run's settings on the command line (`train` and `table51`); each default is the
/// library's ([`RunConfig::new`]).
#[derive(clap::Args, Clone, Copy)]
pub struct RunArgs {
    /// Early stopping: epochs without an objective gain before stopping (0 disables).
    #[arg(long, default_value_t = preset().training.patience)]
    pub patience: usize,
    /// Maximum epochs.
    #[arg(long, default_value_t = preset().training.epochs)]
    pub epochs: usize,
    /// Hidden size (32: the CPU default, inference within the 30 Hz loop's budget).
    #[arg(long, default_value_t = preset().model.hidden)]
    pub hidden: usize,
    /// Message-passing layers K.
    #[arg(long, default_value_t = preset().model.layers)]
    pub layers: usize,
    /// How the deep encoder's patches are normalised: `standardise` (zero mean, unit
    /// deviation per patch) or `absolute` (brightness, contrast and colour kept).
    #[arg(long, value_enum, default_value_t = preset().model.norm())]
    pub patch_norm: PatchNorm,
    /// Adam learning rate.
    #[arg(long, default_value_t = preset().training.learning_rate)]
    pub lr: f64,
    /// Error scale beta of the VGS-IL score (of the compared error: log or normalised units).
    #[arg(long, default_value_t = preset().training.beta)]
    pub beta: f64,
    /// Score form: `matched` (the error change of corresponding instances), `thesis` (each
    /// frame's own weighted error, eq. 5.17), `expected` (each corresponding instance's own
    /// objective, weighted), `tracked` (as `expected`, instances followed by KLT flow) or
    /// `to-goal` (as `tracked`, each frame against the demo's last one); `oracle` is a
    /// diagnostic, not a method: supervised by the simulator's ground truth (an upper bound
    /// for the others on the same demo).
    #[arg(long, value_enum, default_value_t = preset().training.score)]
    pub score: ScoreForm,
    /// Which error the score compares: `linear` (the norm, thesis) or `log` (its logarithm,
    /// which rewards the pair whose error closes to zero; the default beta is for it).
    #[arg(long, value_enum, default_value_t = preset().training.error)]
    pub error: ErrorScale,
    /// Longest gap in frames of a scored transition (1 = consecutive frames, the thesis's).
    #[arg(long, default_value_t = preset().training.span)]
    pub span: usize,
    /// Floor added to a norm before the log of `--error log` (normalised units).
    #[arg(long, default_value_t = preset().training.log_floor)]
    pub log_floor: f64,
    /// RSW weight lambda (thesis: 0.1).
    #[arg(long, default_value_t = preset().training.rsw_lambda)]
    pub rsw_lambda: f64,
    /// Weight of the goal term (0 = the thesis's loss): the selected constraints' error,
    /// relative to the frame's mean, on frames at the end of the demo.
    #[arg(long, default_value_t = preset().training.goal_weight)]
    pub goal_weight: f64,
    /// GCR weight (thesis: 0.1; the default measured: docs/LEARNING.md).
    #[arg(long, default_value_t = preset().training.gcr_alpha)]
    pub gcr_alpha: f64,
    /// How consecutive frames' features correspond for GCR and the matched/expected scores:
    /// `flow` (KLT, then the nearest detection) or `matching` (BRIEF within a gate).
    #[arg(long, value_enum, default_value_t = preset().training.correspondence)]
    pub correspondence: Correspondence,
    /// Augment the deep encoder's patches during training: each step rotates (by 90-degree
    /// turns) and mirrors all of its patches by one random element of the square's symmetries.
    #[arg(long)]
    pub augment: bool,
    /// Train only on the transitions of each demo's last share of frames (1 = all).
    #[arg(long, default_value_t = preset().training.tail_share)]
    pub tail_share: f64,
    /// Train only on the transitions of each demo's first share of frames (1 = all).
    #[arg(long, default_value_t = preset().training.head_share)]
    pub head_share: f64,
    /// Temperature of the log-sum-exp surrogate of the expected/tracked/to-goal objective (0 =
    /// the objective itself; the default measured: docs/LEARNING.md).
    #[arg(long, default_value_t = preset().training.tilt)]
    pub tilt: f64,
    /// How the expected/tracked/to-goal objective trains the weights: `expectation` (maximise
    /// the network's expected objective) or `posterior` (cross-entropy to each frame's
    /// objective posterior at temperature `--tilt`; docs/LEARNING.md, "The fit of the expected forms").
    #[arg(long, value_enum, default_value_t = preset().training.fit)]
    pub fit: ExpectedFit,
    /// The set size of `--fit top-set`: each frame's N highest-earning instances.
    #[arg(long, default_value_t = preset().training.fit_top)]
    pub fit_top: usize,
    /// Keypoint warm-up: in the first `--warmup-epochs` epochs score only the instances among
    /// each frame's first N keypoints (the candidates of `--max-keypoints N`; a no-op at
    /// `--max-keypoints` <= N; the default measured: docs/LEARNING.md).
    #[arg(long, default_value_t = preset().training.warmup_keypoints)]
    pub warmup_keypoints: usize,
    /// Epochs of the keypoint warm-up (0 = off).
    #[arg(long, default_value_t = preset().training.warmup_epochs)]
    pub warmup_epochs: usize,
    /// Which candidates a frame offers.
    #[command(flatten)]
    pub features: FeatureArgs,
}

impl RunArgs {
    /// `preset` (e.g. [`RunConfig::new`], [`RunConfig::table51`]) with these settings and
    /// `seed`.
    pub fn apply(&self, preset: RunConfig, seed: u64) -> RunConfig {
        let mut run = preset;
        run.features = settings(run.features.encoder, &self.features);
        run.model.hidden = self.hidden;
        run.model.layers = self.layers;
        run.model.patch_norm = (self.patch_norm != PatchNorm::default()).then_some(self.patch_norm);
        let t = &mut run.training;
        t.epochs = self.epochs;
        t.patience = self.patience;
        t.seed = seed;
        t.learning_rate = self.lr;
        t.beta = self.beta;
        t.score = self.score;
        t.error = self.error;
        t.log_floor = self.log_floor;
        t.span = self.span;
        t.rsw_lambda = self.rsw_lambda;
        t.gcr_alpha = self.gcr_alpha;
        t.correspondence = self.correspondence;
        t.augment = self.augment;
        t.tail_share = self.tail_share;
        t.head_share = self.head_share;
        t.tilt = self.tilt;
        t.fit = self.fit;
        t.fit_top = self.fit_top;
        t.warmup_keypoints = self.warmup_keypoints;
        t.warmup_epochs = self.warmup_epochs;
        t.goal_weight = self.goal_weight;
        run
    }
}

/// The candidate settings shared by `train` and `candidates`.
#[derive(clap::Args, Clone, Copy)]
pub struct FeatureArgs {
    /// Keypoints kept per frame.
    #[arg(long, default_value_t = preset().features.max_keypoints)]
    pub max_keypoints: usize,
    /// Segments kept per frame.
    #[arg(long, default_value_t = preset().features.max_segments)]
    pub max_segments: usize,
    /// How the kept keypoints are chosen: `spread` (grid round-robin over all pyramid
    /// levels) or `strongest` (ORB's first).
    #[arg(long, value_enum, default_value_t = preset().features.selection)]
    pub selection: KeypointSelection,
    /// The deep encoder's patches: `grey` or `rgb` (the camera's three channels, thesis
    /// 7.2.2); detection runs on grey either way.
    #[arg(long, value_enum, default_value_t = preset().features.patch_colour)]
    pub patch_colour: PatchColour,
    /// The deep encoder's patch side in pixels at 640x480, scaled with the frame (the
    /// thesis's 20; docs/LEARNING.md, "The carry and the patch side").
    #[arg(long, default_value_t = preset().features.patch_side_px)]
    pub patch_side: usize,
}

/// The feature settings a run uses (saved in the run's `run.json`).
pub fn settings(encoder: EncoderKind, args: &FeatureArgs) -> FeatureSettings {
    FeatureSettings {
        orb: OrbParams::default(),
        lines: LsdParams::default(),
        encoder,
        max_keypoints: args.max_keypoints,
        max_segments: args.max_segments,
        selection: args.selection,
        patch_colour: args.patch_colour,
        patch_side_px: args.patch_side,
    }
}

/// Trains `config` on the demos in `data` into the run directory `out`; the oracle score's
/// and the probe's ground truth come from the simulator (`geotask_eval::oracle_truth`).
pub fn train(
    config: &RunConfig,
    data: &[PathBuf],
    out: &Path,
    options: &TrainOptions,
) -> anyhow::Result<RunReport> {
    let admissible = geotask_geometry::AdmissibleParams::new(
        config.features.max_keypoints,
        config.features.max_segments,
    )?;
    let constraint = config.model.constraint;
    let truth = |v: &geotask_trainers::video::LoadedVideo| -> Result<
        Vec<Vec<usize>>,
        Box<dyn std::error::Error + Send + Sync>,
    > { Ok(geotask_eval::oracle_truth(v, constraint, &admissible)?) };
    Ok(train_run(
        config,
        data,
        &RunDir::new(out),
        options,
        Some(&truth),
    )?)
}

/// The JSON of a training (`train --json`, and the demo's learning stage).
pub fn report_json(out: &Path, report: &RunReport) -> serde_json::Value {
    serde_json::json!({ "out": out, "videos": report.videos, "report": report.train })
}

impl Args {
    /// How the graph trainers (VGS-IL, CoVGS-IL) run: the cache, `--resume`, `--init`,
    /// `--device`, `--probe`, with a progress bar.
    pub(crate) fn train_options(&self) -> TrainOptions {
        TrainOptions {
            cache: self.cache.clone(),
            resume: self.resume,
            init: self.init.clone(),
            progress: true,
            device: self.device,
            probe: self.probe,
        }
    }
}

/// Trains and reports.
pub fn run(args: Args) -> anyhow::Result<Report> {
    let dir = RunDir::new(&args.out);
    if !args.resume && !args.force && (dir.has_model() || dir.latest_checkpoint()?.is_some()) {
        anyhow::bail!(
            "{} already holds a trained run or checkpoints; give --resume to continue it or --force to replace it",
            args.out.display()
        );
    }
    if args.resume && dir.config_path().exists() {
        // A run of the other algorithm is refused by name (Error::RunAlgo).
        let found = dir.algo()?;
        if found != args.algo {
            return Err(geotask_trainers::Error::RunAlgo {
                path: dir.config_path(),
                found: found.name(),
                expected: args.algo.name(),
            }
            .into());
        }
    }
    if args.algo == Algo::Bc {
        return run_bc(&args, &dir);
    }
    if args.algo == Algo::InMaxEntPixel {
        return run_pixel(&args, &dir);
    }
    if args.algo == Algo::CovgsIl {
        return crate::train_covgs::run(&args, &dir);
    }
    let constraint = args
        .constraint
        .ok_or_else(|| anyhow::anyhow!("--algo vgs-il needs --constraint (pp, pl or ll)"))?;
    let config = args
        .run
        .apply(RunConfig::new(constraint, args.encoder), args.seed);
    let report = train(&config, &args.data, &args.out, &args.train_options())?;
    let last = report.train.history.last();
    let human = format!(
        "trained {} on {} videos ({} from the features cache): {} epochs, {} steps, {:.1} s{}\n\
         final objective {:.4}, RSW {:.4}, top-1 weight {:.3}\nmodel: {}",
        args.encoder.name(),
        report.videos,
        report.cached,
        report.train.epochs,
        report.train.steps,
        report.train.wall_secs,
        if report.train.stopped_early {
            " (early stop)"
        } else {
            ""
        },
        last.map_or(f64::NAN, |s| s.objective),
        last.map_or(f64::NAN, |s| s.rsw),
        last.map_or(f64::NAN, |s| s.top1_weight),
        args.out.display()
    );
    Report::new(&report_json(&args.out, &report), human)
}

/// The JSON of a pixel training (`train --algo inmaxent-pixel --json`).
pub fn pixel_report_json(out: &Path, report: &PixelRunReport) -> serde_json::Value {
    serde_json::json!({
        "out": out,
        "algo": Algo::InMaxEntPixel.name(),
        "videos": report.videos,
        "frames": report.frames,
        "load_secs": report.load_secs,
        "report": report.train,
    })
}

/// `train --algo inmaxent-pixel`: the pixel task function by InMaxEnt-IRL.
fn run_pixel(args: &Args, dir: &RunDir) -> anyhow::Result<Report> {
    let config = args.pixel.config(args.run.epochs, args.run.lr, args.seed)?;
    let report = train_pixel_run(&config, &args.data, dir, args.resume, true, args.device)?;
    let last = report.train.history.last();
    let human = format!(
        "trained the pixel task function (d = {}, {}x{} input, {} network, negatives {}) on {} video(s) ({} frames, read in {:.1} s): {} epochs, {} steps, {:.1} s ({:.2} s per epoch)\n\
         final objective {:.4}, mean score of the demo's transitions {:.3}, of their reversals {:.3}, of a still pair {:.3}\nmodel: {}",
        config.model.dof,
        config.model.input_side,
        config.model.input_side,
        if config.model.antisymmetric {
            "antisymmetric"
        } else {
            "plain"
        },
        config.training.negatives.name(),
        report.videos,
        report.frames,
        report.load_secs,
        report.train.epochs,
        report.train.steps,
        report.train.wall_secs,
        report.train.secs_per_epoch,
        last.map_or(f64::NAN, |s| s.objective),
        last.map_or(f64::NAN, |s| s.score_forward),
        last.map_or(f64::NAN, |s| s.score_reversed),
        last.map_or(f64::NAN, |s| s.score_still),
        args.out.display()
    );
    Report::new(&pixel_report_json(&args.out, &report), human)
}

/// The JSON of a behaviour-cloning training (`train --algo bc --json`).
pub fn bc_report_json(out: &Path, report: &BcRunReport) -> serde_json::Value {
    serde_json::json!({
        "out": out,
        "algo": Algo::Bc.name(),
        "videos": report.videos,
        "frames": report.frames,
        "load_secs": report.load_secs,
        "report": report.train,
    })
}

/// `train --algo bc`: behaviour cloning on kinesthetic demos.
fn run_bc(args: &Args, dir: &RunDir) -> anyhow::Result<Report> {
    let config = args
        .bc
        .config(args.run.epochs, args.run.lr, args.pixel.batch, args.seed);
    let report = train_bc_run(&config, &args.data, dir, args.resume, true, args.device)?;
    let t = &report.train;
    let last = t.history.last();
    let unit = match config.target {
        BcTarget::Position => "rad",
        BcTarget::Velocity => "rad/s",
    };
    let opt = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.4} {unit}"));
    let human = format!(
        "trained behaviour cloning ({} target, {} frames ahead, {}x{} RGB input) on {} video(s) ({} pairs: {} trained on, {} held out; read in {:.1} s): {} epochs, {} steps, {:.1} s ({:.2} s per epoch)\n\
         final loss {:.4}, RMSE {} on the training pairs, {} held out (the constant predictor: {})\nmodel: {}",
        config.target.name(),
        config.training.horizon_frames,
        config.model.input_width,
        config.model.input_height,
        report.videos,
        report.frames,
        t.train_pairs,
        t.validation_pairs,
        report.load_secs,
        t.epochs,
        t.steps,
        t.wall_secs,
        t.secs_per_epoch,
        last.map_or(f64::NAN, |s| s.loss),
        opt(last.map(|s| s.train_rmse)),
        opt(last.and_then(|s| s.validation_rmse)),
        opt(t.constant_rmse),
        args.out.display()
    );
    Report::new(&bc_report_json(&args.out, &report), human)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shared_options_default_alike_for_both_algorithms() {
        // `--epochs` and `--lr` are shared: their one default must be both trainers'.
        let pixel = PixelRunConfig::default().training;
        assert_eq!(preset().training.epochs, pixel.epochs);
        assert!((preset().training.learning_rate - pixel.learning_rate).abs() < 1e-15);
        let bc = BcRunConfig::default().training;
        assert_eq!((bc.epochs, bc.batch), (pixel.epochs, pixel.batch));
        assert!((bc.learning_rate - pixel.learning_rate).abs() < 1e-15);
    }
}
