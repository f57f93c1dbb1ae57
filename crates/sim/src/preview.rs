//! Pictures for people: a frame with its ground truth drawn (task-relevant points as rings,
//! edges as lines; green when visible, red when not) and contact sheets of several frames.
//! PNG files are written atomically (temp file + rename).

use std::path::Path;

use image::{Rgb, RgbImage};

use crate::error::{Error, Result};
use crate::raster::RgbFrame;
use crate::task::Body;
use crate::truth::FrameTruth;

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

fn line(img: &mut RgbImage, a: [f64; 2], b: [f64; 2], c: Rgb<u8>) {
    let steps = ((b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil() as i64).clamp(1, 4096);
    for k in 0..=steps {
        let t = k as f64 / steps as f64;
        put(
            img,
            (a[0] + (b[0] - a[0]) * t).round() as i64,
            (a[1] + (b[1] - a[1]) * t).round() as i64,
            c,
        );
    }
}

fn ring(img: &mut RgbImage, cx: f64, cy: f64, r: f64, c: Rgb<u8>) {
    for k in 0..48 {
        let a = f64::from(k) / 48.0 * std::f64::consts::TAU;
        put(
            img,
            (cx + r * a.cos()).round() as i64,
            (cy + r * a.sin()).round() as i64,
            c,
        );
    }
}

/// The frame with its ground truth drawn: tool parts in green/yellow, target parts in
/// cyan/blue, hidden alternatives in red; primary alternatives get a second ring.
pub fn annotate(frame: &RgbFrame, truth: &FrameTruth) -> RgbImage {
    let mut img = frame.to_image();
    let radius = 12.0 * f64::from(frame.width) / 640.0;
    for s in &truth.segments {
        let c = match (s.visible, s.body) {
            (false, _) => Rgb([220, 40, 40]),
            (true, Body::Tool) => Rgb([250, 230, 40]),
            (true, Body::Target) => Rgb([40, 120, 255]),
        };
        line(&mut img, s.endpoints_px[0], s.endpoints_px[1], c);
    }
    for p in &truth.points {
        let c = match (p.visible, p.body) {
            (false, _) => Rgb([220, 40, 40]),
            (true, Body::Tool) => Rgb([40, 230, 60]),
            (true, Body::Target) => Rgb([40, 220, 240]),
        };
        ring(&mut img, p.u_px, p.v_px, radius, c);
        if p.index == 0 {
            ring(&mut img, p.u_px, p.v_px, radius * 0.4, c);
        }
    }
    img
}

/// Tiles images (all the same size) into a sheet `columns` wide, each scaled down by `shrink`
/// (box filter), with a 2-pixel dark gutter.
pub fn contact_sheet(images: &[RgbImage], columns: u32, shrink: u32) -> Result<RgbImage> {
    let first = images.first().ok_or_else(|| Error::InvalidParameter {
        field: "preview.frames".into(),
        reason: "no frames".into(),
    })?;
    let shrink = shrink.max(1);
    let (w, h) = (first.width() / shrink, first.height() / shrink);
    let columns = columns.clamp(1, images.len() as u32);
    let rows = (images.len() as u32).div_ceil(columns);
    let gutter = 2;
    let mut sheet = RgbImage::from_pixel(
        columns * (w + gutter) + gutter,
        rows * (h + gutter) + gutter,
        Rgb([20, 20, 24]),
    );
    for (i, img) in images.iter().enumerate() {
        if img.dimensions() != first.dimensions() {
            return Err(Error::InvalidParameter {
                field: "preview.frames".into(),
                reason: "frames differ in size".into(),
            });
        }
        let (ox, oy) = (
            gutter + (i as u32 % columns) * (w + gutter),
            gutter + (i as u32 / columns) * (h + gutter),
        );
        for y in 0..h {
            for x in 0..w {
                let mut acc = [0u32; 3];
                for dy in 0..shrink {
                    for dx in 0..shrink {
                        let p = img.get_pixel(x * shrink + dx, y * shrink + dy);
                        for c in 0..3 {
                            acc[c] += u32::from(p[c]);
                        }
                    }
                }
                let n = shrink * shrink;
                sheet.put_pixel(ox + x, oy + y, Rgb(acc.map(|v| (v / n) as u8)));
            }
        }
    }
    Ok(sheet)
}

/// Writes a PNG atomically: to `path.tmp`, then renamed over `path`.
pub fn save_png(img: &RgbImage, path: &Path) -> Result<()> {
    let name = path.display().to_string();
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| Error::Io {
            path: dir.display().to_string(),
            source,
        })?;
    }
    let tmp = path.with_extension("png.tmp");
    img.save_with_format(&tmp, image::ImageFormat::Png)
        .map_err(|e| Error::Image {
            path: name.clone(),
            reason: e.to_string(),
        })?;
    std::fs::rename(&tmp, path).map_err(|source| Error::Io { path: name, source })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sheet_layout() {
        let imgs = vec![RgbImage::from_pixel(8, 6, Rgb([200, 0, 0])); 5];
        let s = contact_sheet(&imgs, 3, 2).unwrap();
        assert_eq!(s.dimensions(), (3 * 6 + 2, 2 * 5 + 2));
        assert_eq!(s.get_pixel(3, 3).0, [200, 0, 0]);
        assert!(contact_sheet(&[], 3, 1).is_err());
    }
}
