//! Drawing keypoints (circle of the described patch plus an orientation tick) and segments
//! on an image for inspection, and atomic PNG writing.

use crate::error::{Error, Result};
use crate::lsd::Segment;
use crate::orb::Keypoint;
use image::{GrayImage, Rgb, RgbImage};
use std::path::Path;

fn put(img: &mut RgbImage, x: f32, y: f32, c: Rgb<u8>) {
    if x >= 0.0 && y >= 0.0 && x < img.width() as f32 && y < img.height() as f32 {
        img.put_pixel(x as u32, y as u32, c);
    }
}

fn line(img: &mut RgbImage, (x0, y0): (f32, f32), (x1, y1): (f32, f32), c: Rgb<u8>) {
    let n = (x1 - x0)
        .abs()
        .max((y1 - y0).abs())
        .ceil()
        .clamp(1.0, 20_000.0) as usize;
    for i in 0..=n {
        let t = i as f32 / n as f32;
        put(img, x0 + t * (x1 - x0), y0 + t * (y1 - y0), c);
    }
}

/// The grey image in colour with keypoints in green (circle of radius `size_px / 2`,
/// tick along the orientation) and segments in red with yellow endpoints.
pub fn draw_overlay(img: &GrayImage, keypoints: &[Keypoint], segments: &[Segment]) -> RgbImage {
    let mut out = RgbImage::from_fn(img.width(), img.height(), |x, y| {
        let v = img.get_pixel(x, y).0[0];
        Rgb([v, v, v])
    });
    let green = Rgb([0, 255, 0]);
    for k in keypoints {
        let r = (k.size_px / 2.0).clamp(2.0, 200.0);
        let steps = (r * 8.0) as usize;
        for i in 0..steps {
            let a = i as f32 / steps as f32 * std::f32::consts::TAU;
            put(&mut out, k.x + r * a.cos(), k.y + r * a.sin(), green);
        }
        let (s, c) = k.angle_rad.sin_cos();
        line(&mut out, (k.x, k.y), (k.x + r * c, k.y + r * s), green);
    }
    for s in segments {
        line(&mut out, (s.x0, s.y0), (s.x1, s.y1), Rgb([255, 0, 0]));
        for (x, y) in [(s.x0, s.y0), (s.x1, s.y1)] {
            for d in -1..=1 {
                put(&mut out, x + d as f32, y, Rgb([255, 255, 0]));
                put(&mut out, x, y + d as f32, Rgb([255, 255, 0]));
            }
        }
    }
    out
}

/// Writes a PNG atomically: to `<path>.tmp` in the same folder, then renamed over `path`.
///
/// # Errors
/// [`Error::Write`] naming the file.
pub fn save_png_atomic(img: &RgbImage, path: &Path) -> Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    let err = |e: String| Error::Write {
        path: path.to_path_buf(),
        message: e,
    };
    img.save_with_format(&tmp, image::ImageFormat::Png)
        .map_err(|e| err(e.to_string()))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        err(e.to_string())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlay_draws_and_saves() {
        let img = GrayImage::from_pixel(64, 48, image::Luma([10]));
        let k = Keypoint {
            x: 30.0,
            y: 20.0,
            angle_rad: 0.0,
            octave: 0,
            response: 1.0,
            size_px: 20.0,
        };
        let s = Segment {
            x0: 2.0,
            y0: 40.0,
            x1: 60.0,
            y1: 40.0,
            width_px: 1.0,
            significance: 5.0,
        };
        let out = draw_overlay(&img, &[k], &[s]);
        assert_eq!(out.get_pixel(35, 20).0, [0, 255, 0]);
        assert_eq!(out.get_pixel(30, 40).0, [255, 0, 0]);
        assert_eq!(out.get_pixel(0, 0).0, [10, 10, 10]);
        let dir =
            std::env::temp_dir().join(format!("geotask-features-overlay-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("o.png");
        save_png_atomic(&out, &p).unwrap();
        assert_eq!(image::open(&p).unwrap().to_rgb8(), out);
        assert!(save_png_atomic(&out, Path::new("/nonexistent-dir/o.png")).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
