//! The eval crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong judging a selection or evaluating a run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be read.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A JSON file did not parse.
    #[error("{path}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: serde_json::Error,
    },
    /// A run's task function could not be loaded.
    #[error("loading the model in {dir}")]
    Model {
        /// The run directory.
        dir: PathBuf,
        /// The cause.
        #[source]
        source: geotask_taskfn::Error,
    },
    /// A video could not be loaded (or its features computed).
    #[error("loading {path}")]
    Video {
        /// The video file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: geotask_trainers::Error,
    },
    /// A video lacks the simulator's ground truth that a measurement needs.
    #[error("{path}: {detail}")]
    MissingTruth {
        /// The video file.
        path: PathBuf,
        /// What needs it.
        detail: &'static str,
    },
    /// The trainers crate refused.
    #[error(transparent)]
    Trainers {
        /// The cause.
        #[from]
        source: geotask_trainers::Error,
    },
    /// The task function refused.
    #[error(transparent)]
    TaskFn {
        /// The cause.
        #[from]
        source: geotask_taskfn::Error,
    },
    /// The geometry crate refused.
    #[error(transparent)]
    Geometry {
        /// The cause.
        #[from]
        source: geotask_geometry::Error,
    },
    /// The simulator crate refused.
    #[error(transparent)]
    Sim {
        /// The cause.
        #[from]
        source: geotask_sim::Error,
    },
    /// A video could not be decoded (overlays).
    #[error(transparent)]
    Dataset {
        /// The cause.
        #[from]
        source: geotask_dataset::Error,
    },
    /// An overlay could not be written.
    #[error(transparent)]
    Features {
        /// The cause.
        #[from]
        source: geotask_features::Error,
    },
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, Error>;
