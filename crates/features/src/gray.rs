//! Image input: conversion to 8-bit grey, the documented size limits, and file loading.

use crate::error::{Error, Result};
use image::{DynamicImage, GrayImage, RgbImage};
use std::path::Path;

/// The largest accepted image side in pixels.
pub const MAX_IMAGE_SIDE: u32 = 8192;
/// The largest accepted pixel count (4096 x 4096). A 10000x10000 image is refused: the ORB
/// pyramid, blur and score buffers need about 5 bytes per pixel, so this bounds memory
/// to well under 100 MiB per call.
pub const MAX_IMAGE_PIXELS: u64 = 4096 * 4096;

/// Checks an image size against the crate's limits: zero sides are
/// [`Error::EmptyImage`], sizes past [`MAX_IMAGE_SIDE`] / [`MAX_IMAGE_PIXELS`] are
/// [`Error::ImageTooLarge`].
pub fn check_size(width: u32, height: u32) -> Result<()> {
    if width == 0 || height == 0 {
        return Err(Error::EmptyImage { width, height });
    }
    if width > MAX_IMAGE_SIDE
        || height > MAX_IMAGE_SIDE
        || u64::from(width) * u64::from(height) > MAX_IMAGE_PIXELS
    {
        return Err(Error::ImageTooLarge {
            width,
            height,
            max_side: MAX_IMAGE_SIDE,
            max_pixels: MAX_IMAGE_PIXELS,
        });
    }
    Ok(())
}

/// Converts an RGB image to grey with the Rec. 601 luma weights
/// `Y = 0.299 R + 0.587 G + 0.114 B` (fixed point, rounded), as OpenCV's `COLOR_RGB2GRAY`.
pub fn rgb_to_gray(rgb: &RgbImage) -> GrayImage {
    let (w, h) = rgb.dimensions();
    let mut out = Vec::with_capacity(rgb.as_raw().len() / 3);
    for px in rgb.as_raw().chunks_exact(3) {
        // Weights scaled by 2^14: 4899, 9617, 1868 (sum 16384).
        let y = 4899 * u32::from(px[0]) + 9617 * u32::from(px[1]) + 1868 * u32::from(px[2]);
        out.push(((y + 8192) >> 14) as u8);
    }
    // The buffer has exactly w*h bytes, so this cannot fail; fall back to an empty image.
    GrayImage::from_raw(w, h, out).unwrap_or_default()
}

/// Converts any decoded image to 8-bit grey: `Luma8` as is, RGB/RGBA (8-bit) with
/// [`rgb_to_gray`] (alpha ignored), 16-bit and float formats by scaling to 8 bits first.
/// Formats the `image` crate does not name are [`Error::UnsupportedFormat`].
pub fn to_gray(img: &DynamicImage) -> Result<GrayImage> {
    let out = match img {
        DynamicImage::ImageLuma8(g) => g.clone(),
        DynamicImage::ImageRgb8(rgb) => rgb_to_gray(rgb),
        DynamicImage::ImageLumaA8(_)
        | DynamicImage::ImageLuma16(_)
        | DynamicImage::ImageLumaA16(_) => img.to_luma8(),
        DynamicImage::ImageRgba8(_)
        | DynamicImage::ImageRgb16(_)
        | DynamicImage::ImageRgba16(_)
        | DynamicImage::ImageRgb32F(_)
        | DynamicImage::ImageRgba32F(_) => rgb_to_gray(&img.to_rgb8()),
        other => {
            return Err(Error::UnsupportedFormat {
                format: format!("{:?}", other.color()),
            });
        }
    };
    check_size(out.width(), out.height())?;
    Ok(out)
}

/// Opens and decodes an image file and converts it to grey; a missing, unreadable or
/// oversized file is [`Error::Read`] / [`Error::ImageTooLarge`] naming the file's size.
pub fn load_gray(path: &Path) -> Result<GrayImage> {
    let reader = image::ImageReader::open(path)
        .map_err(|e| Error::Read {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?
        .with_guessed_format()
        .map_err(|e| Error::Read {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    let (w, h) = reader.into_dimensions().map_err(|e| Error::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    // Refuse huge files before decoding them.
    check_size(w, h)?;
    let img = image::ImageReader::open(path)
        .and_then(|r| r.with_guessed_format())
        .map_err(|e| Error::Read {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?
        .decode()
        .map_err(|e| Error::Read {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    to_gray(&img)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_are_typed() {
        assert!(matches!(check_size(0, 5), Err(Error::EmptyImage { .. })));
        assert!(matches!(
            check_size(10000, 10000),
            Err(Error::ImageTooLarge { .. })
        ));
        assert!(matches!(
            check_size(9000, 10),
            Err(Error::ImageTooLarge { .. })
        ));
        assert!(check_size(640, 480).is_ok());
    }

    #[test]
    fn luma_weights() {
        let rgb = RgbImage::from_raw(3, 1, vec![255, 0, 0, 0, 255, 0, 0, 0, 255]).unwrap();
        let g = rgb_to_gray(&rgb);
        assert_eq!(g.as_raw(), &vec![76, 150, 29]);
        let white = RgbImage::from_pixel(2, 2, image::Rgb([255, 255, 255]));
        assert!(rgb_to_gray(&white).as_raw().iter().all(|&v| v == 255));
    }

    #[test]
    fn sixteen_bit_is_converted() {
        let img = DynamicImage::ImageLuma16(image::ImageBuffer::from_pixel(
            4,
            4,
            image::Luma([65535u16]),
        ));
        let g = to_gray(&img).unwrap();
        assert!(g.as_raw().iter().all(|&v| v == 255));
    }

    #[test]
    fn missing_file_names_the_file() {
        let err = load_gray(Path::new("/nonexistent/x.png")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/x.png"));
    }
}
