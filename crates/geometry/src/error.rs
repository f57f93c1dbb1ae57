//! The geometry crate's one error type.

/// Everything that can go wrong in the geometry crate. Every variant names what was wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A coordinate or parameter was NaN or infinite.
    #[error("{field} is not finite ({value})")]
    NonFinite {
        /// Which input was non-finite.
        field: &'static str,
        /// The offending value.
        value: f64,
    },
    /// An image with zero width or height.
    #[error("image size {width}x{height} has a zero dimension")]
    ZeroImageSize {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
    },
    /// A line given by two (numerically) coincident points.
    #[error("{field}: the two points of a line coincide, so it has no direction")]
    ZeroLengthLine {
        /// Which line.
        field: &'static str,
    },
    /// Two arrays that must have the same length do not.
    #[error("{what}: expected length {expected}, got {actual}")]
    LengthMismatch {
        /// What was being matched.
        what: &'static str,
        /// The length required.
        expected: usize,
        /// The length given.
        actual: usize,
    },
    /// An instance refers to a feature that does not exist.
    #[error("{what} instance {instance} refers to feature {index}, but only {len} exist")]
    IndexOutOfRange {
        /// Which index array.
        what: &'static str,
        /// Position of the instance in its array.
        instance: usize,
        /// The bad feature index.
        index: usize,
        /// Number of features available.
        len: usize,
    },
    /// A parameter outside its documented range.
    #[error("{field} = {value} is out of range: {expected}")]
    OutOfRange {
        /// The parameter.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What was expected, in words.
        expected: &'static str,
    },
    /// A grouping (constraint type) that cannot be analysed.
    #[error("invalid grouping: {reason}")]
    InvalidGrouping {
        /// Why.
        reason: String,
    },
}

/// The geometry crate's result type.
pub type Result<T> = std::result::Result<T, Error>;

/// Returns `value` if finite, else a [`Error::NonFinite`] naming `field`.
pub(crate) fn finite(field: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(Error::NonFinite { field, value })
    }
}
