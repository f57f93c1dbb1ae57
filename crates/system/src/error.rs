//! The system crate's one error type: a failure of one stage, named, with its cause.

/// Everything that can go wrong in the closed loop.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The simulator refused a request.
    #[error("simulator: {0}")]
    Sim(#[from] geotask_sim::Error),
    /// The arm model or simulated arm refused a request.
    #[error("arm: {0}")]
    Kinova(#[from] geotask_kinova::Error),
    /// The controller refused an input or failed.
    #[error("controller: {0}")]
    Uvs(#[from] geotask_uvs::Error),
    /// A geometric error could not be formed.
    #[error("geometry: {0}")]
    Geometry(#[from] geotask_geometry::Error),
    /// The feature tracker failed.
    #[error("features: {0}")]
    Features(#[from] geotask_features::Error),
    /// Writing the run log failed.
    #[error("log: {0}")]
    Dataset(#[from] geotask_dataset::Error),
    /// A parameter outside its documented range.
    #[error("parameter {field}: {reason}")]
    InvalidParam {
        /// The parameter.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The task is demonstrated by a hand only: there is no robot to servo.
    #[error("task {task} has no robot (human-only task)")]
    NoRobot {
        /// The task.
        task: geotask_sim::task::TaskName,
    },
    /// No start pose could be found for a trial.
    #[error("trial {trial}: no reachable, visible start pose after {attempts} attempts")]
    NoStartPose {
        /// The trial.
        trial: usize,
        /// Attempts made.
        attempts: usize,
    },
    /// The task names a part the scene does not have.
    #[error("task part {part:?} is missing from the scene")]
    MissingPart {
        /// The part name.
        part: String,
    },
    /// A trained run could not be loaded or used.
    #[error("run {path}: {source}")]
    Run {
        /// The run directory.
        path: std::path::PathBuf,
        /// What failed.
        #[source]
        source: geotask_trainers::Error,
    },
    /// A trained run does not fit the task or its own feature settings.
    #[error("run {path}: {reason}")]
    RunSettings {
        /// The run directory.
        path: std::path::PathBuf,
        /// What does not fit.
        reason: String,
    },
    /// The task function failed on a frame.
    #[error("ranking with run {path}: {source}")]
    Rank {
        /// The run directory.
        path: std::path::PathBuf,
        /// What failed.
        #[source]
        source: geotask_taskfn::Error,
    },
    /// Reading or writing a file (a campaign cell).
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The OS error, or the JSON error as an `io::Error`.
        #[source]
        source: std::io::Error,
    },
    /// Assembling a campaign whose cell has not been run (into this folder, with these
    /// settings).
    #[error("cell {cell}: no result with these settings in {path} (run its shard first)")]
    MissingCell {
        /// The cell's name.
        cell: String,
        /// Where its result was looked for.
        path: std::path::PathBuf,
    },
    /// Drawing or saving a plot failed.
    #[error("plot {path}: {reason}")]
    Plot {
        /// The output file.
        path: String,
        /// What failed.
        reason: String,
    },
}

/// The system crate's result type.
pub type Result<T> = std::result::Result<T, Error>;
