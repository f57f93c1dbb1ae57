//! The crate's error type: every fallible operation of the simulator returns [`Result`].

/// Everything that can go wrong in the simulator.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A parameter struct was rejected at construction.
    #[error("invalid parameter `{field}`: {reason}")]
    InvalidParameter {
        /// The offending field, e.g. `camera.fx`.
        field: String,
        /// Why it was rejected.
        reason: String,
    },
    /// A ROS `camera_info` YAML document could not be used.
    #[error("camera_info {source_name}: {reason}")]
    CameraInfo {
        /// Where the document came from (a path or `<string>`).
        source_name: String,
        /// What was wrong with it.
        reason: String,
    },
    /// A name (task, object, kind, variation) was not recognised.
    #[error("unknown {what} `{name}` (expected one of: {expected})")]
    UnknownName {
        /// What kind of name, e.g. `task`.
        what: &'static str,
        /// The name given.
        name: String,
        /// The accepted names, comma separated.
        expected: String,
    },
    /// The Gen3 cannot hold the tool at a pose: the IK's best attempt (with its restarts) is
    /// off by more than 2 mm or 0.02 rad.
    #[error(
        "unsupported: IK did not reach the tool pose ({position_error_mm:.1} mm, {rotation_error_rad:.3} rad)"
    )]
    Unreachable {
        /// The best attempt's position error, mm.
        position_error_mm: f64,
        /// The best attempt's rotation error, rad.
        rotation_error_rad: f64,
    },
    /// A combination of options that this simulator does not provide.
    #[error("unsupported: {what}")]
    Unsupported {
        /// What was asked for.
        what: String,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Encoding an image failed.
    #[error("encoding image {path}: {reason}")]
    Image {
        /// The file being written.
        path: String,
        /// The encoder's message.
        reason: String,
    },
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, Error>;

pub(crate) fn invalid(field: &str, reason: impl Into<String>) -> Error {
    Error::InvalidParameter {
        field: field.to_owned(),
        reason: reason.into(),
    }
}
