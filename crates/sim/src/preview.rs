//! Pictures for people: a frame with its ground truth drawn (task-relevant points as rings,
//! edges as lines; green when visible, red when not) and contact sheets of several frames.
//! Drawn with the workspace's primitives (`geotask_features::overlay`: antialiased, 2 px
//! wide at 640 px). PNG files are written atomically (temp file + rename).

use std::path::Path;

use geotask_features::overlay::{draw_line, draw_ring};
use image::{Rgb, RgbImage};

use crate::error::{Error, Result};
use crate::raster::RgbFrame;
use crate::task::Body;
use crate::truth::FrameTruth;

/// The frame with its ground truth drawn: tool parts in green/yellow, target parts in
/// cyan/blue, hidden alternatives in red; primary alternatives get a second ring.
pub fn annotate(frame: &RgbFrame, truth: &FrameTruth) -> RgbImage {
    let mut img = frame.to_image();
    let scale = f64::from(frame.width) / 640.0;
    let (radius, width) = (12.0 * scale, (2.0 * scale).max(1.0));
    for s in &truth.segments {
        let c = match (s.visible, s.body) {
            (false, _) => Rgb([220, 40, 40]),
            (true, Body::Tool) => Rgb([250, 230, 40]),
            (true, Body::Target) => Rgb([40, 120, 255]),
        };
        draw_line(&mut img, s.endpoints_px[0], s.endpoints_px[1], width, c);
    }
    for p in &truth.points {
        let c = match (p.visible, p.body) {
            (false, _) => Rgb([220, 40, 40]),
            (true, Body::Tool) => Rgb([40, 230, 60]),
            (true, Body::Target) => Rgb([40, 220, 240]),
        };
        let centre = [p.u_px, p.v_px];
        draw_ring(&mut img, centre, radius, width, c);
        if p.index == 0 {
            draw_ring(&mut img, centre, radius * 0.4, width, c);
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

/// Writes a PNG atomically (`geotask_atomic`), creating its folder.
pub fn save_png(img: &RgbImage, path: &Path) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| Error::Io {
            path: dir.display().to_string(),
            source,
        })?;
    }
    geotask_atomic::write_via_path(path, |tmp| {
        img.save_with_format(tmp, image::ImageFormat::Png)
            .map_err(std::io::Error::other)
    })
    .map_err(|source| Error::Io {
        path: path.display().to_string(),
        source,
    })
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
