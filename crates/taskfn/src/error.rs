//! The taskfn crate's error type.

/// Everything that can go wrong building, running, saving or loading a task function.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A configuration or input value outside its valid range.
    #[error("{field} = {value} is out of range (expected {expected})")]
    OutOfRange {
        /// The offending field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What was expected.
        expected: &'static str,
    },
    /// Input arrays of inconsistent lengths.
    #[error("{what}: expected {expected}, got {actual}")]
    LengthMismatch {
        /// What was being checked.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        actual: usize,
    },
    /// A non-finite value in the input or the model's output.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// Where.
        what: &'static str,
    },
    /// Features computed with other settings than the model was trained on.
    #[error(
        "features were computed with settings {found:016x}, the model expects {expected:016x} ({detail})"
    )]
    FeatureSettings {
        /// The model's feature-settings hash.
        expected: u64,
        /// The features' hash.
        found: u64,
        /// What differs, in words.
        detail: String,
    },
    /// The node inputs do not fit the model's encoder.
    #[error("encoder {encoder} cannot take {given}")]
    EncoderInput {
        /// The model's encoder.
        encoder: &'static str,
        /// What was given.
        given: &'static str,
    },
    /// An unknown name (encoder, device).
    #[error("unknown {what} {name:?} (expected one of {expected})")]
    UnknownName {
        /// What kind of name.
        what: &'static str,
        /// The name given.
        name: String,
        /// Valid names.
        expected: &'static str,
    },
    /// Two frames of a transition of different sizes (pixel task function).
    #[error("the frames of a transition differ in size: {prev:?} then {next:?} (width, height)")]
    ImageMismatch {
        /// The first frame's width and height.
        prev: (u32, u32),
        /// The second frame's.
        next: (u32, u32),
    },
    /// An image without pixels.
    #[error("{what} has no pixels")]
    EmptyImage {
        /// Which image.
        what: &'static str,
    },
    /// A model directory holding another kind of task function than the loader reads.
    #[error("{path}: expected {expected}, found {found}")]
    ModelKind {
        /// The directory.
        path: String,
        /// What the loader reads.
        expected: &'static str,
        /// What the directory holds.
        found: &'static str,
    },
    /// The geometry crate refused the input.
    #[error(transparent)]
    Geometry(#[from] geotask_geometry::Error),
    /// Reading or writing a model file.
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
