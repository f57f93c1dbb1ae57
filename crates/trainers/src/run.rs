//! One training run, typed (feature `io`): [`RunConfig`] — the feature settings, the task
//! function's sizes and the VGS-IL parameters — saved once as a versioned `run.json`;
//! [`RunDir`], which owns every file of a run directory; and [`train_run`], which trains a
//! run from demo videos and returns a typed [`RunReport`].
//!
//! A run directory holds:
//! - `run.json`: the [`RunConfig`], `version` = [`RUN_VERSION`];
//! - `config.json` + `model.bpk`: the trained task function (taskfn's own files);
//! - `checkpoint-N/` (`model.bpk`, `optim.bpk`, `state.json`) and `latest`, the name of the
//!   last complete checkpoint (see [`crate::vgsil`]);
//! - `curves.csv`, `curves.png`: one row / point per epoch;
//! - `report.json`: the [`RunReport`] of the last training.
//!
//! **Pixel runs** (thesis Ch. 3, [`crate::pixel`]) live in the same kind of directory: their
//! `run.json` is a [`PixelRunConfig`] with `"algo": "inmaxent-pixel"`, the model is
//! `pixel.json` + `pixel.bpk`; [`RunDir::algo`] tells the two apart (a `run.json` without
//! `algo` is a graph run), and each loader refuses the other's run ([`Error::RunAlgo`]).
//! **CoVGS-IL runs** ([`crate::covgs`]) are graph runs: their `run.json` is the graph run's
//! fields with `"algo": "covgs-il"` and the CoVGS-IL parameters beside them
//! ([`crate::covgs::CovgsRunConfig`]), so [`RunDir::load_config`] and
//! [`RunDir::load_function`] read them as VGS-IL runs ([`Algo::is_graph`]).
//! **Behaviour-cloning runs** ([`crate::bc`]) likewise: a [`BcRunConfig`] with `"algo": "bc"`,
//! the model `bc.json` + `bc.bpk` ([`RunDir::load_bc_config`], [`RunDir::load_bc_regressor`]).
//!
//! **Older run directories** (before `run.json`, "version 0": `features.json` +
//! `train.json`) are migrated on load ([`RunDir::load_config`]): a field missing from an old
//! `train.json` takes the value its absence meant when the file was written (no tilt, no
//! keypoint warm-up, matching correspondences, ...), so an old run loads and evaluates exactly
//! as before. A `run.json` of a newer version is refused ([`Error::RunVersion`]).
//!
//! **Defaults** live in one place each: [`VgsIlParams::default`] (training),
//! [`TaskFnConfig`]'s own defaults plus [`RUN_LAYERS`] (the network), and
//! [`FeatureSettings::for_encoder`] (the candidates). Together, [`RunConfig::new`], they are
//! the protocol of the documented Table 5.1 figures (docs/LEARNING.md, the seventh run).

use std::path::{Path, PathBuf};

use geotask_features::{LsdParams, OrbParams, PatchColour};
use geotask_geometry::ConstraintKind;
use geotask_taskfn::{
    CONFIG_FILE, DeviceChoice, EncoderKind, TaskFnConfig, TaskFunction, WEIGHTS_FILE, write_atomic,
};

use geotask_taskfn::BcRegressor;
use geotask_taskfn::PixelTaskFunction;
use geotask_taskfn::bc::BC_WEIGHTS_FILE;
use geotask_taskfn::pixel::PIXEL_WEIGHTS_FILE;

use crate::bc::{BC_RUN_VERSION, BcRunConfig};
use crate::cache::{FeatureSettings, KeypointSelection};
use crate::error::{Error, Result, io_err};
pub use crate::pixel::Algo;
use crate::pixel::{PIXEL_RUN_VERSION, PixelRunConfig};
use crate::vgsil::{self, RunOptions, ScoreForm, TrainReport, VgsIlParams};
use crate::video::{LoadedVideo, load_video, video_sources};

/// The version of `run.json` this build writes (and the newest it reads).
pub const RUN_VERSION: u32 = 1;
/// The run's configuration file.
pub const RUN_FILE: &str = "run.json";
/// The last training's report.
pub const REPORT_FILE: &str = "report.json";
/// The feature settings of a version-0 run directory.
pub const LEGACY_FEATURES_FILE: &str = "features.json";
/// The training parameters and model config of a version-0 run directory.
pub const LEGACY_TRAIN_FILE: &str = "train.json";

/// Keypoints kept per frame (the thesis's 60: 1,770 PP instances a frame).
pub const RUN_MAX_KEYPOINTS: usize = 60;
/// Segments kept per frame.
pub const RUN_MAX_SEGMENTS: usize = 64;
/// Message-passing layers K of a run's network (the documented figures' K = 2;
/// [`TaskFnConfig`]'s own default stays the CPU-sized K = 3 of its benchmarks).
pub const RUN_LAYERS: usize = 2;

impl FeatureSettings {
    /// The candidate settings of a run with `encoder`: default ORB and segment detectors,
    /// [`RUN_MAX_KEYPOINTS`] keypoints spread over the frame, [`RUN_MAX_SEGMENTS`] segments.
    pub fn for_encoder(encoder: EncoderKind) -> Self {
        Self {
            orb: OrbParams::default(),
            lines: LsdParams::default(),
            encoder,
            max_keypoints: RUN_MAX_KEYPOINTS,
            max_segments: RUN_MAX_SEGMENTS,
            selection: KeypointSelection::default(),
            patch_colour: PatchColour::default(),
            patch_side_px: crate::cache::default_patch_side_px(),
        }
    }
}

/// Everything that decides what a training run computes (with the demos and the seed in
/// `training`): saved once per run as `run.json`.
///
/// `model.input_dim`, `model.feature_settings`, the caps and (deep encoder) `patch_side`
/// follow from `features` and the data: [`RunConfig::resolved`] fills them in before
/// training, so a preset's placeholders there do not matter.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunConfig {
    /// The `run.json` format version ([`RUN_VERSION`]).
    pub version: u32,
    /// How a frame's candidates are extracted.
    pub features: FeatureSettings,
    /// The task function's sizes.
    pub model: TaskFnConfig,
    /// The VGS-IL parameters (seed included).
    pub training: VgsIlParams,
}

impl RunConfig {
    /// The default run for a constraint type and encoder: the protocol of the documented
    /// figures (Table 5.1's seventh run: tracked score on the log error, beta 100, K = 2,
    /// hidden 32, lr 3e-3, 20 epochs without early stopping, 60 keypoints, 64 segments).
    pub fn new(constraint: ConstraintKind, encoder: EncoderKind) -> Self {
        let features = FeatureSettings::for_encoder(encoder);
        let model = TaskFnConfig::new(constraint, encoder, 0, 0)
            .with_layers(RUN_LAYERS)
            .with_max_keypoints(features.max_keypoints)
            .with_max_segments(features.max_segments);
        Self {
            version: RUN_VERSION,
            features,
            model,
            training: VgsIlParams::default(),
        }
    }

    /// One cell of Table 5.1 (thesis 5.5.1): the default run.
    pub fn table51(constraint: ConstraintKind, encoder: EncoderKind) -> Self {
        Self::new(constraint, encoder)
    }

    /// Table 5.1's oracle diagnostic: the deep-feature graph supervised by the simulator's
    /// ground truth ([`ScoreForm::Oracle`]), otherwise the default run.
    pub fn table51_oracle(constraint: ConstraintKind) -> Self {
        let mut run = Self::new(constraint, EncoderKind::Deep);
        run.training.score = ScoreForm::Oracle;
        run
    }

    /// The run with the model's data-dependent fields filled in: `input_dim` (one node row's
    /// length in the data), the feature settings' hash, the caps of `features` and, for the
    /// deep encoder, the patch channels of `features` and `patch_side =
    /// round(sqrt(input_dim / channels))`. Refuses a model whose encoder is not the features'.
    pub fn resolved(&self, input_dim: usize) -> Result<Self> {
        if self.model.encoder != self.features.encoder {
            return Err(Error::Invalid {
                what: "run config",
                detail: format!(
                    "the model's encoder {} is not the features' {}",
                    self.model.encoder.name(),
                    self.features.encoder.name()
                ),
            });
        }
        let mut run = self.clone();
        run.model.input_dim = input_dim;
        run.model.feature_settings = self.features.hash()?;
        run.model.max_keypoints = self.features.max_keypoints;
        run.model.max_segments = self.features.max_segments;
        if self.model.encoder == EncoderKind::Deep {
            let channels = self.features.patch_channels();
            run.model.patch_channels = (channels != 1).then_some(channels);
            run.model.patch_side = ((input_dim / channels) as f64).sqrt().round() as usize;
        }
        Ok(run)
    }

    /// Checks the training parameters and the (resolved) model sizes.
    pub fn validate(&self) -> Result<()> {
        self.training.validate()?;
        self.model.validate()?;
        Ok(())
    }
}

/// What [`train_run`] reports (also saved as the run's `report.json`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunReport {
    /// Demo videos trained on.
    pub videos: usize,
    /// How many of them came from the features cache.
    pub cached: usize,
    /// The run directory the model was initialised from, if any.
    pub init: Option<PathBuf>,
    /// The training loop's report.
    pub train: TrainReport,
}

/// A run directory and every file in it (see the module's documentation).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    path: PathBuf,
}

impl RunDir {
    /// The run directory at `path` (nothing is read or created).
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self { path: path.into() }
    }

    /// Creates the directory (and its parents) if missing.
    pub fn create(path: impl Into<PathBuf>) -> Result<Self> {
        let run = Self::new(path);
        std::fs::create_dir_all(&run.path).map_err(|e| io_err(&run.path, e))?;
        Ok(run)
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `run.json`.
    pub fn config_path(&self) -> PathBuf {
        self.path.join(RUN_FILE)
    }

    /// The trained model's config (`config.json`, taskfn's).
    pub fn model_config_path(&self) -> PathBuf {
        self.path.join(CONFIG_FILE)
    }

    /// The trained model's weights (`model.bpk`).
    pub fn weights_path(&self) -> PathBuf {
        self.path.join(WEIGHTS_FILE)
    }

    /// `curves.csv`.
    pub fn curves_csv_path(&self) -> PathBuf {
        self.path.join(crate::curves::CURVES_CSV)
    }

    /// `curves.png`.
    pub fn curves_png_path(&self) -> PathBuf {
        self.path.join(crate::curves::CURVES_PNG)
    }

    /// `report.json`.
    pub fn report_path(&self) -> PathBuf {
        self.path.join(REPORT_FILE)
    }

    /// Whether the run holds a trained model (its weights: a graph's, a pixel model's or a
    /// behaviour-cloning network's).
    pub fn has_model(&self) -> bool {
        self.weights_path().exists()
            || self.path.join(PIXEL_WEIGHTS_FILE).exists()
            || self.path.join(BC_WEIGHTS_FILE).exists()
    }

    /// The last complete checkpoint's directory, if any.
    pub fn latest_checkpoint(&self) -> Result<Option<PathBuf>> {
        vgsil::latest_checkpoint(&self.path)
    }

    /// The checkpoint directories present, `(epochs done, directory)`, by epoch.
    pub fn checkpoints(&self) -> Result<Vec<(usize, PathBuf)>> {
        let entries = std::fs::read_dir(&self.path).map_err(|e| io_err(&self.path, e))?;
        let mut found = Vec::new();
        for entry in entries {
            let entry = entry.map_err(|e| io_err(&self.path, e))?;
            let name = entry.file_name();
            if let Some(n) = name
                .to_str()
                .and_then(|n| n.strip_prefix(vgsil::CHECKPOINT_PREFIX))
                .and_then(|n| n.parse::<usize>().ok())
            {
                found.push((n, entry.path()));
            }
        }
        found.sort();
        Ok(found)
    }

    /// Writes `run.json` atomically.
    pub fn save_config(&self, config: &RunConfig) -> Result<()> {
        write_json(&self.config_path(), config)
    }

    /// Reads the run's configuration (a VGS-IL or CoVGS-IL run's graph settings): `run.json`
    /// (refused if of a newer version than [`RUN_VERSION`]), or, in a version-0 directory, `features.json` + `train.json`
    /// migrated (see the module's documentation).
    pub fn load_config(&self) -> Result<RunConfig> {
        let path = self.config_path();
        if path.exists() {
            let value = read_json(&path)?;
            let found = value
                .get("version")
                .and_then(serde_json::Value::as_u64)
                .ok_or_else(|| Error::Invalid {
                    what: "run file",
                    detail: format!("{}: no version field", path.display()),
                })?;
            let algo = algo_of(&path, &value)?;
            if !algo.is_graph() {
                return Err(Error::RunAlgo {
                    path,
                    found: algo.name(),
                    expected: Algo::VgsIl.name(),
                });
            }
            if found != u64::from(RUN_VERSION) {
                return Err(Error::RunVersion {
                    path,
                    found: u32::try_from(found).unwrap_or(u32::MAX),
                    supported: RUN_VERSION,
                });
            }
            return serde_json::from_value(value).map_err(|e| io_err(&path, e));
        }
        self.load_legacy_config()
    }

    /// A version-0 run directory's configuration, migrated.
    fn load_legacy_config(&self) -> Result<RunConfig> {
        let features_path = self.path.join(LEGACY_FEATURES_FILE);
        let train_path = self.path.join(LEGACY_TRAIN_FILE);
        if !features_path.exists() || !train_path.exists() {
            return Err(Error::NotARun {
                path: self.path.clone(),
            });
        }
        let features: FeatureSettings = serde_json::from_value(read_json(&features_path)?)
            .map_err(|e| io_err(&features_path, e))?;
        let train = read_json(&train_path)?;
        let mut params = train.get("params").cloned().ok_or_else(|| Error::Invalid {
            what: "run file",
            detail: format!("{}: no params", train_path.display()),
        })?;
        migrate_params_v0(&mut params);
        let training: VgsIlParams =
            serde_json::from_value(params).map_err(|e| io_err(&train_path, e))?;
        let model: TaskFnConfig = match train.get("config") {
            Some(c) => serde_json::from_value(c.clone()).map_err(|e| io_err(&train_path, e))?,
            None => geotask_taskfn::load_config(&self.path)?,
        };
        Ok(RunConfig {
            version: RUN_VERSION,
            features,
            model,
            training,
        })
    }

    /// Loads the trained task function (of a VGS-IL or CoVGS-IL run) onto `device`. A pixel
    /// run is [`Error::RunAlgo`].
    pub fn load_function(&self, device: DeviceChoice) -> Result<TaskFunction> {
        if self.config_path().exists() && self.algo()? == Algo::CovgsIl {
            return Ok(TaskFunction::load(&self.path, device)?);
        }
        self.expect_algo(Algo::VgsIl)?;
        Ok(TaskFunction::load(&self.path, device)?)
    }

    /// The trained weights of the run's algorithm: `model.bpk` of a graph run, `pixel.bpk`
    /// of a pixel run, `bc.bpk` of a behaviour-cloning run.
    ///
    /// # Errors
    /// As [`RunDir::algo`].
    pub fn trained_weights_path(&self) -> Result<PathBuf> {
        Ok(match self.algo()? {
            Algo::VgsIl | Algo::CovgsIl => self.weights_path(),
            Algo::InMaxEntPixel => self.path.join(PIXEL_WEIGHTS_FILE),
            Algo::Bc => self.path.join(BC_WEIGHTS_FILE),
        })
    }

    /// The algorithm that trained the run: `run.json`'s `algo` field, absent for graph runs
    /// (and a version-0 directory is one); [`Error::NotARun`] without a run file.
    pub fn algo(&self) -> Result<Algo> {
        let path = self.config_path();
        if path.exists() {
            return algo_of(&path, &read_json(&path)?);
        }
        if self.path.join(LEGACY_FEATURES_FILE).exists() {
            return Ok(Algo::VgsIl);
        }
        Err(Error::NotARun {
            path: self.path.clone(),
        })
    }

    /// [`Error::RunAlgo`] unless the run is `expected`'s. A directory without `run.json`
    /// passes (the loader that follows reports what is missing).
    fn expect_algo(&self, expected: Algo) -> Result<()> {
        let path = self.config_path();
        if !path.exists() {
            return Ok(());
        }
        let found = algo_of(&path, &read_json(&path)?)?;
        if found != expected {
            return Err(Error::RunAlgo {
                path,
                found: found.name(),
                expected: expected.name(),
            });
        }
        Ok(())
    }

    /// Writes a CoVGS-IL run's `run.json` atomically.
    pub fn save_covgs_config(&self, config: &crate::covgs::CovgsRunConfig) -> Result<()> {
        write_json(&self.config_path(), config)
    }

    /// Reads a CoVGS-IL run's `run.json` (its CoVGS-IL parameters with the graph run's):
    /// another algorithm's run is [`Error::RunAlgo`], another version [`Error::RunVersion`].
    pub fn load_covgs_config(&self) -> Result<crate::covgs::CovgsRunConfig> {
        let config: crate::covgs::CovgsRunConfig =
            self.load_algo_config(Algo::CovgsIl, crate::covgs::COVGS_RUN_VERSION)?;
        config.covgs.validate()?;
        Ok(config)
    }

    /// Writes a CoVGS-IL run's `report.json` atomically.
    pub fn save_covgs_report(&self, report: &crate::covgs::CovgsRunReport) -> Result<()> {
        write_json(&self.report_path(), report)
    }

    /// Writes a pixel run's `run.json` atomically.
    pub fn save_pixel_config(&self, config: &PixelRunConfig) -> Result<()> {
        write_json(&self.config_path(), config)
    }

    /// Reads a pixel run's `run.json`: a graph run is [`Error::RunAlgo`], a newer version
    /// [`Error::RunVersion`].
    pub fn load_pixel_config(&self) -> Result<PixelRunConfig> {
        let config: PixelRunConfig =
            self.load_algo_config(Algo::InMaxEntPixel, PIXEL_RUN_VERSION)?;
        config.validate()?;
        Ok(config)
    }

    /// Reads `run.json` as a run of `expected` at `version`: a missing file is
    /// [`Error::NotARun`], another algorithm's run [`Error::RunAlgo`], another version
    /// [`Error::RunVersion`]. The caller validates what it read.
    fn load_algo_config<T: serde::de::DeserializeOwned>(
        &self,
        expected: Algo,
        version: u32,
    ) -> Result<T> {
        let path = self.config_path();
        if !path.exists() {
            return Err(Error::NotARun {
                path: self.path.clone(),
            });
        }
        let value = read_json(&path)?;
        let algo = algo_of(&path, &value)?;
        if algo != expected {
            return Err(Error::RunAlgo {
                path,
                found: algo.name(),
                expected: expected.name(),
            });
        }
        let found = value
            .get("version")
            .and_then(serde_json::Value::as_u64)
            .unwrap_or(0);
        if found != u64::from(version) {
            return Err(Error::RunVersion {
                path,
                found: u32::try_from(found).unwrap_or(u32::MAX),
                supported: version,
            });
        }
        serde_json::from_value(value).map_err(|e| io_err(&path, e))
    }

    /// Loads a pixel run's task function (flex backend). A graph run is [`Error::RunAlgo`].
    pub fn load_pixel_function(&self) -> Result<PixelTaskFunction> {
        self.expect_algo(Algo::InMaxEntPixel)?;
        Ok(PixelTaskFunction::load(&self.path)?)
    }

    /// Writes a pixel run's `report.json` atomically.
    pub fn save_pixel_report(&self, report: &crate::pixel::PixelRunReport) -> Result<()> {
        write_json(&self.report_path(), report)
    }

    /// Writes a behaviour-cloning run's `run.json` atomically.
    pub fn save_bc_config(&self, config: &BcRunConfig) -> Result<()> {
        write_json(&self.config_path(), config)
    }

    /// Reads a behaviour-cloning run's `run.json`: another algorithm's run is
    /// [`Error::RunAlgo`], another version [`Error::RunVersion`].
    pub fn load_bc_config(&self) -> Result<BcRunConfig> {
        let config: BcRunConfig = self.load_algo_config(Algo::Bc, BC_RUN_VERSION)?;
        config.validate()?;
        Ok(config)
    }

    /// Loads a behaviour-cloning run's network (`bc.json` + `bc.bpk`) onto `device`;
    /// another algorithm's run is [`Error::RunAlgo`].
    pub fn load_bc_regressor(&self, device: DeviceChoice) -> Result<BcRegressor> {
        self.expect_algo(Algo::Bc)?;
        Ok(BcRegressor::load(&self.path, device)?)
    }

    /// Writes a behaviour-cloning run's `report.json` atomically.
    pub fn save_bc_report(&self, report: &crate::bc::BcRunReport) -> Result<()> {
        write_json(&self.report_path(), report)
    }

    /// Writes `report.json` atomically.
    pub fn save_report(&self, report: &RunReport) -> Result<()> {
        write_json(&self.report_path(), report)
    }

    /// Reads `report.json`.
    pub fn load_report(&self) -> Result<RunReport> {
        let path = self.report_path();
        serde_json::from_value(read_json(&path)?).map_err(|e| io_err(&path, e))
    }
}

/// Writes `value` as pretty JSON to `path` atomically.
fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<()> {
    let json = serde_json::to_vec_pretty(value).map_err(|e| io_err(path, e))?;
    write_atomic(path, &json)?;
    Ok(())
}

/// The `algo` field of a run file's JSON (absent: [`Algo::VgsIl`]).
fn algo_of(path: &Path, value: &serde_json::Value) -> Result<Algo> {
    match value.get("algo") {
        None => Ok(Algo::VgsIl),
        Some(v) => serde_json::from_value(v.clone()).map_err(|e| io_err(path, e)),
    }
}

fn read_json(path: &Path) -> Result<serde_json::Value> {
    let bytes = std::fs::read(path).map_err(|e| io_err(path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| io_err(path, e))
}

/// Fills in the fields a version-0 `train.json` may lack with the values their absence meant
/// then (the serde defaults of that format): the score form tracked, the log error with floor
/// 0.005, no goal term (share 0.05), no augmentation, no tilt, no keypoint warm-up, every
/// frame trained on, matching correspondences, consecutive transitions.
fn migrate_params_v0(params: &mut serde_json::Value) {
    let Some(map) = params.as_object_mut() else {
        return;
    };
    let absent_meant = [
        ("score", serde_json::json!("tracked")),
        ("error", serde_json::json!("log")),
        ("log_floor", serde_json::json!(0.005)),
        ("goal_weight", serde_json::json!(0.0)),
        ("goal_share", serde_json::json!(0.05)),
        ("augment", serde_json::json!(false)),
        ("tilt", serde_json::json!(0.0)),
        ("warmup_keypoints", serde_json::json!(0)),
        ("warmup_epochs", serde_json::json!(0)),
        ("tail_share", serde_json::json!(1.0)),
        ("correspondence", serde_json::json!("matching")),
        ("span", serde_json::json!(1)),
    ];
    for (key, value) in absent_meant {
        map.entry(key).or_insert(value);
    }
}

/// The caller's ground truth of a video (oracle score, probe): per frame, the instances the
/// simulator's ground truth calls correct. Judging lives above this crate, so it is passed in.
pub type TruthFn<'a> = dyn Fn(
        &LoadedVideo,
    ) -> std::result::Result<Vec<Vec<usize>>, Box<dyn std::error::Error + Send + Sync>>
    + 'a;

/// How [`train_run`] runs (nothing here changes what it computes, except `device`: the
/// backends round differently).
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    /// Features cache directory (default: `.features-cache` inside each data directory).
    pub cache: Option<PathBuf>,
    /// Continue from the run's last checkpoint.
    pub resume: bool,
    /// Start from the weights of another run (see [`RunOptions::init`]).
    pub init: Option<PathBuf>,
    /// Log each video loaded and draw a progress bar, on stderr.
    pub progress: bool,
    /// Backend (default flex: the documented figures' backend).
    pub device: DeviceChoice,
    /// Log the probe's diagnostic per epoch (needs ground truth).
    pub probe: bool,
}

impl TrainOptions {
    /// The training loop's options of a run into `out` (every trainer over graph runs:
    /// VGS-IL's and CoVGS-IL's).
    pub fn run_options(&self, out: &Path) -> RunOptions {
        RunOptions {
            out: out.to_owned(),
            resume: self.resume,
            init: self.init.clone(),
            progress: self.progress,
            device: self.device,
        }
    }
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            cache: None,
            resume: false,
            init: None,
            progress: false,
            device: DeviceChoice::Flex,
            probe: false,
        }
    }
}

/// Trains `config` on every `.mcap` of `data` (directories or files) into `run`: loads each
/// video's features through [`crate::video`] (the cache under `options.cache`), attaches the
/// ground truth of `truth` where the oracle score or the probe needs it, writes `run.json`
/// (the config resolved against the data), trains ([`vgsil::train`]) and writes
/// `report.json`. Deterministic as [`vgsil::train`] is.
pub fn train_run(
    config: &RunConfig,
    data: &[PathBuf],
    run: &RunDir,
    options: &TrainOptions,
    truth: Option<&TruthFn<'_>>,
) -> Result<RunReport> {
    let needs_truth = config.training.score == ScoreForm::Oracle || options.probe;
    let mut demos = Vec::new();
    let mut cached = 0;
    for (path, cache_dir) in video_sources(data, options.cache.as_deref())? {
        if options.progress {
            eprintln!("features: {}", path.display());
        }
        let v = load_video(&path, &config.features, &cache_dir)?;
        cached += usize::from(v.cached);
        let frame_truth = match (needs_truth, truth) {
            (false, _) => Vec::new(),
            (true, Some(f)) => f(&v).map_err(|source| Error::GroundTruth {
                path: path.clone(),
                source,
            })?,
            (true, None) => {
                return Err(Error::Invalid {
                    what: "ground truth",
                    detail: "the oracle score and the probe need a ground-truth provider"
                        .to_owned(),
                });
            }
        };
        let mut demo = v.demo;
        demo.truth = frame_truth;
        demos.push(demo);
    }
    let dim = demos
        .first()
        .and_then(|d| d.frames.first())
        .map(|f| f.rows.dim)
        .ok_or_else(|| Error::Invalid {
            what: "demos",
            detail: "no frames in the demo set".to_owned(),
        })?;
    let resolved = config.resolved(dim)?;
    resolved.validate()?;
    let run = RunDir::create(run.path())?;
    run.save_config(&resolved)?;
    let report = vgsil::train(
        &demos,
        resolved.model.clone(),
        &resolved.training,
        &options.run_options(run.path()),
    )?;
    let report = RunReport {
        videos: demos.len(),
        cached,
        init: options.init.clone(),
        train: report,
    };
    run.save_report(&report)?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("geotask-run-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn the_default_run_is_the_documented_protocol() {
        let run = RunConfig::table51(ConstraintKind::PointToPoint, EncoderKind::Deep);
        let t = &run.training;
        assert_eq!((t.epochs, t.patience), (20, 0));
        assert!((t.learning_rate - 3e-3).abs() < 1e-15);
        assert!((t.beta - 100.0).abs() < 1e-12 && (t.tilt - 0.05).abs() < 1e-15);
        assert_eq!((t.warmup_keypoints, t.warmup_epochs), (40, 10));
        assert_eq!(t.correspondence, crate::data::Correspondence::Flow);
        assert_eq!((run.model.layers, run.model.hidden), (2, 32));
        assert_eq!(
            (run.features.max_keypoints, run.features.max_segments),
            (60, 64)
        );
        assert_eq!(
            RunConfig::table51_oracle(ConstraintKind::PointToPoint)
                .training
                .score,
            ScoreForm::Oracle
        );
        assert_eq!(TrainOptions::default().device, DeviceChoice::Flex);
    }

    #[test]
    fn resolving_fills_the_data_dependent_fields_as_training_did() {
        let run = RunConfig::new(ConstraintKind::PointToPoint, EncoderKind::Deep);
        let r = run.resolved(400).unwrap();
        let hash = run.features.hash().unwrap();
        let expected =
            TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Deep, 400, hash)
                .with_hidden(32)
                .with_layers(2)
                .with_max_keypoints(60)
                .with_max_segments(64)
                .with_patch_side(20);
        assert_eq!(r.model, expected);
        assert!(r.validate().is_ok());
        let mut wrong = run.clone();
        wrong.model.encoder = EncoderKind::Orb;
        assert!(wrong.resolved(256).is_err());
    }

    #[test]
    fn run_json_round_trips_and_newer_versions_are_refused() {
        let dir = RunDir::create(tmp("round")).unwrap();
        let run = RunConfig::new(ConstraintKind::LineToLine, EncoderKind::Sift)
            .resolved(128)
            .unwrap();
        dir.save_config(&run).unwrap();
        assert_eq!(dir.load_config().unwrap(), run);
        let mut newer = serde_json::to_value(&run).unwrap();
        newer["version"] = serde_json::json!(RUN_VERSION + 1);
        std::fs::write(dir.config_path(), newer.to_string()).unwrap();
        assert!(matches!(
            dir.load_config(),
            Err(Error::RunVersion { found, .. }) if found == RUN_VERSION + 1
        ));
        std::fs::remove_dir_all(dir.path()).unwrap();
        assert!(matches!(
            RunDir::new(tmp("empty")).load_config(),
            Err(Error::NotARun { .. })
        ));
    }

    #[test]
    fn a_version_0_run_is_migrated_with_what_its_missing_fields_meant() {
        let dir = RunDir::create(tmp("legacy")).unwrap();
        let run = RunConfig::new(ConstraintKind::PointToPoint, EncoderKind::Sift)
            .resolved(128)
            .unwrap();
        std::fs::write(
            dir.path().join(LEGACY_FEATURES_FILE),
            serde_json::to_vec(&run.features).unwrap(),
        )
        .unwrap();
        let mut params = serde_json::to_value(&run.training).unwrap();
        for key in [
            "tilt",
            "warmup_keypoints",
            "warmup_epochs",
            "correspondence",
        ] {
            params.as_object_mut().unwrap().remove(key);
        }
        std::fs::write(
            dir.path().join(LEGACY_TRAIN_FILE),
            serde_json::json!({ "params": params, "config": &run.model, "init": null }).to_string(),
        )
        .unwrap();
        let loaded = dir.load_config().unwrap();
        assert_eq!(loaded.model, run.model);
        assert_eq!(loaded.features, run.features);
        assert_eq!(loaded.training.tilt, 0.0);
        assert_eq!(loaded.training.warmup_epochs, 0);
        assert_eq!(
            loaded.training.correspondence,
            crate::data::Correspondence::Matching
        );
        assert_eq!(loaded.training.beta, run.training.beta);
        std::fs::create_dir_all(dir.path().join("checkpoint-3")).unwrap();
        std::fs::create_dir_all(dir.path().join("checkpoint-12")).unwrap();
        let found: Vec<usize> = dir.checkpoints().unwrap().iter().map(|c| c.0).collect();
        assert_eq!(found, [3, 12]);
        std::fs::remove_dir_all(dir.path()).unwrap();
    }

    #[test]
    fn pixel_and_graph_runs_refuse_each_others_loaders() {
        // The fixture graph run (written before `algo` existed) loads unchanged.
        let fixture = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../system/fixtures/runs/insertion-pp-deep");
        let graph = RunDir::new(&fixture);
        assert_eq!(graph.algo().unwrap(), Algo::VgsIl);
        assert!(graph.load_config().is_ok());
        assert!(matches!(
            graph.load_pixel_config(),
            Err(Error::RunAlgo {
                found: "vgs-il",
                ..
            })
        ));
        assert!(matches!(
            graph.load_pixel_function(),
            Err(Error::RunAlgo { .. })
        ));
        // A pixel run: its run.json names the algorithm; the graph loaders refuse it.
        let dir = RunDir::create(tmp("pixel-algo")).unwrap();
        let config = crate::pixel::PixelRunConfig::default();
        dir.save_pixel_config(&config).unwrap();
        let text = std::fs::read_to_string(dir.config_path()).unwrap();
        assert!(text.contains("\"algo\": \"inmaxent-pixel\""), "{text}");
        assert_eq!(dir.load_pixel_config().unwrap(), config);
        assert_eq!(dir.algo().unwrap(), Algo::InMaxEntPixel);
        assert!(matches!(
            dir.load_config(),
            Err(Error::RunAlgo {
                found: "inmaxent-pixel",
                expected: "vgs-il",
                ..
            })
        ));
        assert!(matches!(
            dir.load_function(DeviceChoice::Flex),
            Err(Error::RunAlgo { .. })
        ));
        std::fs::remove_dir_all(dir.path()).unwrap();
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(32))]
        /// The run fuzz target's entry points (crates/trainers/fuzz): a run whose run.json or
        /// model config is damaged loads as a typed error or a run, never a panic.
        #[test]
        fn damaged_run_files_never_panic(
            which in 0usize..2,
            cut in 0usize..4_000,
            edits in proptest::collection::vec((0usize..4_000, 0u8..128), 0..6),
        ) {
            let fixture = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../system/fixtures/runs/insertion-pp-deep");
            static CASE: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
            let case = CASE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let root = std::env::temp_dir()
                .join(format!("geotask-run-prop-{}-{case}", std::process::id()));
            std::fs::create_dir_all(&root).unwrap();
            struct Dir(std::path::PathBuf);
            impl Dir {
                fn path(&self) -> &std::path::Path {
                    &self.0
                }
            }
            impl Drop for Dir {
                fn drop(&mut self) {
                    let _ = std::fs::remove_dir_all(&self.0);
                }
            }
            let dir = Dir(root);
            for f in ["run.json", "config.json", "model.bpk"] {
                std::fs::copy(fixture.join(f), dir.path().join(f)).unwrap();
            }
            let name = ["run.json", "config.json"][which];
            let mut bytes = std::fs::read(dir.path().join(name)).unwrap();
            for (at, b) in edits {
                let n = bytes.len();
                bytes[at % n] = b;
            }
            bytes.truncate(cut.min(bytes.len()));
            std::fs::write(dir.path().join(name), &bytes).unwrap();
            let run = RunDir::new(dir.path());
            let _ = run.load_config();
            let _ = run.load_function(geotask_taskfn::DeviceChoice::Ndarray);
        }
    }
}
