//! The features crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong in the features crate. Every variant names what was wrong.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An image with a zero width or height.
    #[error("image is empty ({width}x{height})")]
    EmptyImage {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
    },
    /// An image beyond the documented size limit ([`crate::MAX_IMAGE_SIDE`],
    /// [`crate::MAX_IMAGE_PIXELS`]).
    #[error(
        "image {width}x{height} is too large (limit: each side <= {max_side} px and at most {max_pixels} pixels)"
    )]
    ImageTooLarge {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
        /// The per-side limit.
        max_side: u32,
        /// The pixel-count limit.
        max_pixels: u64,
    },
    /// An image too small for the operation that was asked for.
    #[error("image {width}x{height} is smaller than {what} needs ({min_side} px per side)")]
    ImageTooSmall {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
        /// The smallest side the operation accepts.
        min_side: u32,
        /// Which operation.
        what: &'static str,
    },
    /// A pixel format the crate neither converts nor accepts.
    #[error("unsupported pixel format {format}")]
    UnsupportedFormat {
        /// The format's name as the `image` crate gives it.
        format: String,
    },
    /// A parameter outside its documented range.
    #[error("parameter {field} is invalid: {reason}")]
    InvalidParameter {
        /// Which parameter (struct field name).
        field: &'static str,
        /// Why it was refused.
        reason: String,
    },
    /// A non-finite coordinate or value.
    #[error("{field} is not finite ({value})")]
    NonFinite {
        /// Which input.
        field: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A position outside the image it should lie in.
    #[error("{field} ({x}, {y}) lies outside the {width}x{height} image")]
    OutsideImage {
        /// Which input.
        field: &'static str,
        /// Column in pixels.
        x: f64,
        /// Row in pixels.
        y: f64,
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
    },
    /// Two images that must have the same size do not.
    #[error(
        "{what}: image sizes differ ({first_width}x{first_height} vs {second_width}x{second_height})"
    )]
    SizeMismatch {
        /// Which operation.
        what: &'static str,
        /// Width of the first image.
        first_width: u32,
        /// Height of the first image.
        first_height: u32,
        /// Width of the second image.
        second_width: u32,
        /// Height of the second image.
        second_height: u32,
    },
    /// Two sequences that must have the same length do not.
    #[error("{what}: expected {expected} items, got {actual}")]
    LengthMismatch {
        /// Which input.
        what: &'static str,
        /// The expected length.
        expected: usize,
        /// The actual length.
        actual: usize,
    },
    /// An image file that could not be opened or decoded.
    #[error("reading {}: {message}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// What the decoder said.
        message: String,
    },
    /// An image file that could not be written.
    #[error("writing {}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The OS or encoder error.
        #[source]
        source: std::io::Error,
    },
    /// The plot font shipped with the crate could not be registered with plotters.
    #[error("plot font: {reason}")]
    PlotFont {
        /// What plotters said.
        reason: String,
    },
    /// An error from the geometry crate (normalised coordinates).
    #[error("geometry: {source}")]
    Geometry {
        /// The underlying error.
        #[from]
        source: geotask_geometry::Error,
    },
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, Error>;
