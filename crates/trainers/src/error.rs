//! The trainers crate's error type.

/// Everything that can go wrong training or evaluating a task function.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A parameter or input outside its valid range.
    #[error("{field} = {value} is out of range (expected {expected})")]
    OutOfRange {
        /// The offending field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What was expected.
        expected: &'static str,
    },
    /// A non-finite intermediate value.
    #[error("non-finite {what}")]
    NonFinite {
        /// What.
        what: &'static str,
    },
    /// Training produced a non-finite loss; the last good checkpoint is kept.
    #[error(
        "non-finite loss at epoch {epoch}, step {step} (global step {global_step}); the last good checkpoint is kept"
    )]
    NonFiniteLoss {
        /// Epoch (0-based).
        epoch: usize,
        /// Step within the epoch.
        step: usize,
        /// Steps since the start of training.
        global_step: usize,
    },
    /// Inconsistent input.
    #[error("{what}: {detail}")]
    Invalid {
        /// What.
        what: &'static str,
        /// Why.
        detail: String,
    },
    /// The task function refused.
    #[error(transparent)]
    TaskFn(#[from] geotask_taskfn::Error),
    /// The geometry crate refused.
    #[error(transparent)]
    Geometry(#[from] geotask_geometry::Error),
    /// The features crate refused.
    #[cfg(feature = "io")]
    #[error(transparent)]
    Features(#[from] geotask_features::Error),
    /// CoVGS-IL given demos of fewer than two objects (it pairs frames of different ones).
    #[error("CoVGS-IL needs the demos of at least two objects of the category, got {found}")]
    TooFewObjects {
        /// Objects given.
        found: usize,
    },
    /// A CoVGS-IL object without demos (an empty or video-less directory).
    #[error("object {object} ({source_name}): no demo videos")]
    EmptyObject {
        /// The object's index (0-based, in the order given).
        object: usize,
        /// Its directory or name.
        source_name: String,
    },
    /// A CoVGS-IL object's demos extracted with other feature settings than the run's.
    #[error(
        "object {object}, demo {demo}: feature settings {found:#x}, the run's are {expected:#x} (every object's demos must be extracted alike)"
    )]
    ObjectFeatures {
        /// The object's index (0-based).
        object: usize,
        /// The demo's name.
        demo: String,
        /// Its frames' feature-settings hash.
        found: u64,
        /// The run's.
        expected: u64,
    },
    /// A run directory's `run.json` of a version this build does not read.
    #[error(
        "{path}: run file version {found}, this build reads versions up to {supported}; retrain the run or use the build that wrote it"
    )]
    RunVersion {
        /// The `run.json`.
        path: std::path::PathBuf,
        /// The file's version.
        found: u32,
        /// The newest version this build reads.
        supported: u32,
    },
    /// A directory that holds no run (neither `run.json` nor the older `features.json` +
    /// `train.json`).
    #[error(
        "{path}: not a run directory (no run.json, nor the older features.json and train.json)"
    )]
    NotARun {
        /// The directory.
        path: std::path::PathBuf,
    },
    /// A run directory trained by another algorithm than the loader reads (a pixel run
    /// loaded as a graph run, or the reverse).
    #[error("{path}: a run of algorithm {found}, expected {expected}")]
    RunAlgo {
        /// The `run.json`.
        path: std::path::PathBuf,
        /// The run's algorithm.
        found: &'static str,
        /// The algorithm the loader reads.
        expected: &'static str,
    },
    /// The caller's ground-truth provider failed on a video (oracle score or probe).
    #[cfg(feature = "io")]
    #[error("{path}: ground truth for the oracle score or the probe")]
    GroundTruth {
        /// The video.
        path: std::path::PathBuf,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// File I/O.
    #[error("{path}")]
    Io {
        /// The file.
        path: String,
        /// The OS error, or the format error of the file's content (JSON, weights) as an
        /// `io::Error` carrying it.
        #[source]
        source: std::io::Error,
    },
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, Error>;

/// An I/O error naming the file.
pub(crate) fn io_err(path: &std::path::Path, e: impl Into<std::io::Error>) -> Error {
    Error::Io {
        path: path.display().to_string(),
        source: e.into(),
    }
}
