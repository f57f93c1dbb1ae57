//! The workspace's one set of drawing primitives (antialiased lines of any width, rings, discs,
//! through `imageproc`), the features overlay built on them (keypoints and segments on an
//! image, for inspection), and atomic PNG writing.
//!
//! Every primitive takes pixel coordinates (`[column, row]`, origin at the top-left pixel's
//! centre) and draws what lies inside the image; shapes partly or wholly outside are clipped,
//! non-finite coordinates draw nothing, and no input makes a primitive panic or loop long
//! (segments are clipped to the image before they are rasterised). Lines wider than one pixel
//! are filled quadrilaterals with antialiased edges and round joins; one-pixel lines are Wu
//! lines. Colours blend with what is below by coverage.

use crate::error::{Error, Result};
use crate::lsd::Segment;
use crate::orb::Keypoint;
use image::{GrayImage, Rgb, RgbImage};
use imageproc::drawing::{
    draw_antialiased_line_segment_mut, draw_antialiased_polygon_mut, draw_cross_mut,
    draw_filled_circle_mut,
};
use imageproc::pixelops::interpolate;
use imageproc::point::Point;
use std::path::Path;

/// Largest radius a ring or disc is drawn with, in pixels (larger ones are clamped).
pub const MAX_RADIUS_PX: f64 = 1024.0;

/// The part of segment `a`-`b` inside the box `lo`..`hi` (Liang-Barsky), or `None` when none
/// of it is (or a coordinate is not finite).
fn clip(a: [f64; 2], b: [f64; 2], lo: [f64; 2], hi: [f64; 2]) -> Option<([f64; 2], [f64; 2])> {
    if !a.iter().chain(&b).all(|v| v.is_finite()) {
        return None;
    }
    let d = [b[0] - a[0], b[1] - a[1]];
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for axis in 0..2 {
        for (p, q) in [
            (-d[axis], a[axis] - lo[axis]),
            (d[axis], hi[axis] - a[axis]),
        ] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    if r > t1 {
                        return None;
                    }
                    t0 = t0.max(r);
                } else {
                    if r < t0 {
                        return None;
                    }
                    t1 = t1.min(r);
                }
            }
        }
    }
    let at = |t: f64| [a[0] + t * d[0], a[1] + t * d[1]];
    Some((at(t0), at(t1)))
}

/// Rounds a clipped pixel coordinate (within a few widths of the image) to a pixel index.
fn index(p: [f64; 2]) -> (i32, i32) {
    (p[0].round() as i32, p[1].round() as i32)
}

/// Draws the segment `from_px`-`to_px`, `width_px` wide (below one pixel: one pixel), with
/// antialiased edges and round ends.
pub fn draw_line(
    img: &mut RgbImage,
    from_px: [f64; 2],
    to_px: [f64; 2],
    width_px: f64,
    colour: Rgb<u8>,
) {
    if img.width() == 0 || img.height() == 0 {
        return;
    }
    let half = if width_px.is_finite() {
        width_px.clamp(1.0, 2.0 * MAX_RADIUS_PX) / 2.0
    } else {
        0.5
    };
    let margin = half + 2.0;
    let hi = [
        f64::from(img.width()) + margin,
        f64::from(img.height()) + margin,
    ];
    let Some((a, b)) = clip(from_px, to_px, [-margin, -margin], hi) else {
        return;
    };
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let length = dx.hypot(dy);
    if half <= 0.5 {
        draw_antialiased_line_segment_mut(img, index(a), index(b), colour, interpolate);
        return;
    }
    if length > 1e-9 {
        let (nx, ny) = (-dy / length * half, dx / length * half);
        let corner = |p: [f64; 2], s: f64| {
            let (x, y) = index([p[0] + s * nx, p[1] + s * ny]);
            Point::new(x, y)
        };
        let quad = [
            corner(a, 1.0),
            corner(b, 1.0),
            corner(b, -1.0),
            corner(a, -1.0),
        ];
        draw_antialiased_polygon_mut(img, &quad, colour, interpolate);
    }
    // Round ends, so that polylines (rings, curves) join without notches.
    let cap = (half - 0.25).floor();
    for p in [a, b] {
        draw_filled_circle_mut(img, index(p), cap as i32, colour);
    }
}

/// Draws a circle of radius `radius_px` around `centre_px` as a closed polyline of
/// `width_px`-wide lines (about one vertex per three pixels of circumference).
pub fn draw_ring(
    img: &mut RgbImage,
    centre_px: [f64; 2],
    radius_px: f64,
    width_px: f64,
    colour: Rgb<u8>,
) {
    if !radius_px.is_finite() || !visible(img, centre_px, radius_px + width_px) {
        return;
    }
    let r = radius_px.clamp(0.0, MAX_RADIUS_PX);
    let vertices = (std::f64::consts::TAU * r / 3.0).ceil().clamp(12.0, 512.0) as usize;
    let at = |i: usize| {
        let angle = i as f64 / vertices as f64 * std::f64::consts::TAU;
        [
            centre_px[0] + r * angle.cos(),
            centre_px[1] + r * angle.sin(),
        ]
    };
    for i in 0..vertices {
        draw_line(img, at(i), at(i + 1), width_px, colour);
    }
}

/// Draws a filled disc of radius `radius_px` (rounded to whole pixels; at least one pixel)
/// around `centre_px`, with an antialiased rim.
pub fn draw_disc(img: &mut RgbImage, centre_px: [f64; 2], radius_px: f64, colour: Rgb<u8>) {
    if !radius_px.is_finite() || !visible(img, centre_px, radius_px) {
        return;
    }
    let r = radius_px.clamp(0.0, MAX_RADIUS_PX);
    draw_filled_circle_mut(img, index(centre_px), r.round() as i32, colour);
    if r >= 1.5 {
        draw_ring(img, centre_px, r, 1.0, colour);
    }
}

/// Whether anything within `reach_px` of `centre_px` (finite) can fall inside the image.
fn visible(img: &RgbImage, centre_px: [f64; 2], reach_px: f64) -> bool {
    let reach = reach_px.abs() + 2.0;
    centre_px[0].is_finite()
        && centre_px[1].is_finite()
        && centre_px[0] > -reach
        && centre_px[1] > -reach
        && centre_px[0] < f64::from(img.width()) + reach
        && centre_px[1] < f64::from(img.height()) + reach
}

/// The grey image in colour with keypoints in green (circle of radius `size_px / 2`,
/// tick along the orientation) and segments in red with yellow endpoint crosses.
pub fn draw_overlay(img: &GrayImage, keypoints: &[Keypoint], segments: &[Segment]) -> RgbImage {
    let mut out = RgbImage::from_fn(img.width(), img.height(), |x, y| {
        let v = img.get_pixel(x, y).0[0];
        Rgb([v, v, v])
    });
    let green = Rgb([0, 255, 0]);
    for k in keypoints {
        let r = f64::from((k.size_px / 2.0).clamp(2.0, 200.0));
        let centre = [f64::from(k.x), f64::from(k.y)];
        draw_ring(&mut out, centre, r, 1.0, green);
        let (s, c) = f64::from(k.angle_rad).sin_cos();
        draw_line(
            &mut out,
            centre,
            [centre[0] + r * c, centre[1] + r * s],
            1.0,
            green,
        );
    }
    for s in segments {
        let ends = [
            [f64::from(s.x0), f64::from(s.y0)],
            [f64::from(s.x1), f64::from(s.y1)],
        ];
        draw_line(&mut out, ends[0], ends[1], 1.0, Rgb([255, 0, 0]));
        for p in ends {
            if visible(&out, p, 1.0) {
                let (x, y) = index(p);
                draw_cross_mut(&mut out, Rgb([255, 255, 0]), x, y);
            }
        }
    }
    out
}

/// Writes a PNG atomically (`geotask_atomic`: a temporary file in the same folder, synced,
/// renamed over `path`).
///
/// # Errors
/// [`Error::Write`] naming the file.
pub fn save_png_atomic(img: &RgbImage, path: &Path) -> Result<()> {
    geotask_atomic::write_via_path(path, |tmp| {
        img.save_with_format(tmp, image::ImageFormat::Png)
            .map_err(std::io::Error::other)
    })
    .map_err(|source| Error::Write {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const RED: Rgb<u8> = Rgb([255, 0, 0]);

    fn count(img: &RgbImage, c: Rgb<u8>) -> usize {
        img.pixels().filter(|p| **p == c).count()
    }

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
        assert_eq!(out.get_pixel(2, 39).0, [255, 255, 0]);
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

    #[test]
    fn thick_lines_are_filled_across_their_width_and_soft_at_the_edge() {
        let mut img = RgbImage::new(40, 40);
        draw_line(&mut img, [5.0, 10.0], [35.0, 30.0], 5.0, RED);
        // On the centre line: full colour; 2 px off it, perpendicular: still inside.
        assert_eq!(*img.get_pixel(20, 20), RED);
        let n = [-20.0 / 36.06, 30.0 / 36.06];
        let (x, y) = index([20.0 + 1.8 * n[0], 20.0 + 1.8 * n[1]]);
        assert_eq!(*img.get_pixel(x as u32, y as u32), RED);
        // 5 px off it: untouched.
        let (x, y) = index([20.0 + 5.0 * n[0], 20.0 + 5.0 * n[1]]);
        assert_eq!(*img.get_pixel(x as u32, y as u32), Rgb([0, 0, 0]));
        // Antialiased: some pixels are partly covered.
        assert!(img.pixels().any(|p| p[0] > 0 && p[0] < 255));
        // About width x length pixels are full colour.
        let full = count(&img, RED) as f64;
        assert!((full - 5.0 * 36.06).abs() < 0.3 * 5.0 * 36.06, "{full}");
    }

    #[test]
    fn thin_lines_are_one_pixel_wide() {
        let mut img = RgbImage::new(20, 10);
        draw_line(&mut img, [2.0, 5.0], [17.0, 5.0], 1.0, RED);
        assert_eq!(count(&img, RED), 16);
        assert_eq!(*img.get_pixel(10, 4), Rgb([0, 0, 0]));
    }

    #[test]
    fn anything_outside_or_not_finite_draws_nothing_and_huge_lines_are_clipped() {
        let mut img = RgbImage::new(16, 12);
        draw_line(&mut img, [-50.0, -50.0], [-10.0, -3.0], 3.0, RED);
        draw_line(&mut img, [f64::NAN, 1.0], [5.0, 5.0], 1.0, RED);
        draw_ring(&mut img, [100.0, 100.0], 5.0, 1.0, RED);
        draw_disc(&mut img, [f64::INFINITY, 3.0], 5.0, RED);
        draw_disc(&mut img, [3.0, 3.0], f64::NAN, RED);
        assert_eq!(count(&img, Rgb([0, 0, 0])), 16 * 12);
        // A line from far outside to far outside through the image: only its visible part.
        draw_line(&mut img, [-1e12, 6.0], [1e12, 6.0], 1.0, RED);
        assert_eq!(count(&img, RED), 16);
        let mut empty = RgbImage::new(0, 0);
        draw_line(&mut empty, [0.0, 0.0], [5.0, 5.0], 4.0, RED);
        draw_disc(&mut empty, [0.0, 0.0], 3.0, RED);
    }

    #[test]
    fn rings_and_discs_have_their_radius() {
        let mut img = RgbImage::new(41, 41);
        draw_ring(&mut img, [20.0, 20.0], 10.0, 1.0, RED);
        assert_eq!(*img.get_pixel(30, 20), RED);
        assert_eq!(*img.get_pixel(20, 10), RED);
        assert_eq!(*img.get_pixel(20, 20), Rgb([0, 0, 0]));
        let mut img = RgbImage::new(41, 41);
        draw_disc(&mut img, [20.0, 20.0], 6.0, RED);
        assert_eq!(*img.get_pixel(20, 20), RED);
        assert_eq!(*img.get_pixel(25, 20), RED);
        assert_eq!(*img.get_pixel(28, 20), Rgb([0, 0, 0]));
        let full = count(&img, RED) as f64;
        assert!((full - 36.0 * std::f64::consts::PI).abs() < 25.0, "{full}");
    }
}
