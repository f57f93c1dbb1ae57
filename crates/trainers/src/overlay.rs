//! Pictures of a ranking (thesis Fig. 5.12): a frame with its top-5 instances drawn thin and the
//! top-1 drawn thick, so a person can see which constraint the task function selects.
//!
//! Colours: top-1 in green (thick, with ringed points), ranks 2-5 in yellow, orange, magenta,
//! cyan (thin). PP instances are a line between their two keypoints, PL a keypoint, its
//! segment and the perpendicular foot, LL the two segments. Drawn with the workspace's
//! antialiased primitives (`geotask_features::overlay`).

use geotask_features::overlay::{draw_disc, draw_line, draw_ring};
use geotask_geometry::{ConstraintKind, ImageSize, Point};
use geotask_taskfn::{FrameInput, RankedInstance};
use image::{Rgb, RgbImage};

/// Colour of the top-1 instance.
pub const TOP1: Rgb<u8> = Rgb([40, 255, 40]);
/// Colours of ranks 2 to 5.
pub const RUNNERS_UP: [Rgb<u8>; 4] = [
    Rgb([255, 230, 0]),
    Rgb([255, 140, 0]),
    Rgb([255, 0, 200]),
    Rgb([0, 220, 255]),
];

/// Draws `ranked` (best first; only the first five are drawn) of `frame` onto `image`, whose
/// size the frame's normalised coordinates refer to. Instances whose indices are not in the
/// frame are skipped (they cannot come from a ranking of this frame).
pub fn draw_ranking(
    image: &mut RgbImage,
    kind: ConstraintKind,
    frame: &FrameInput,
    ranked: &[RankedInstance],
) {
    let Ok(size) = ImageSize::new(image.width(), image.height()) else {
        return;
    };
    let px = |p: Point| {
        let (x, y) = size.to_pixels(p);
        [x, y]
    };
    let shown = ranked.len().min(5);
    // Runners-up first, so the top-1 is drawn on top.
    for rank in (0..shown).rev() {
        let inst = &ranked[rank];
        let (colour, width) = if rank == 0 {
            (TOP1, 3.0)
        } else {
            (RUNNERS_UP[rank - 1], 1.0)
        };
        let [a, b] = inst.pair.map(usize::from);
        let point = |i: usize| frame.points.get(i).map(|&p| px(p));
        let seg = |k: usize| frame.segments.get(k).map(|s| (px(s[0]), px(s[1])));
        match kind {
            ConstraintKind::PointToPoint => {
                if let (Some(pa), Some(pb)) = (point(a), point(b)) {
                    draw_line(image, pa, pb, width, colour);
                    for p in [pa, pb] {
                        draw_disc(image, p, width + 1.0, colour);
                        if rank == 0 {
                            draw_ring(image, p, 7.0, 1.0, colour);
                        }
                    }
                }
            }
            ConstraintKind::PointToLine => {
                if let (Some(p), Some((s0, s1))) = (point(a), seg(b)) {
                    draw_line(image, s0, s1, width, colour);
                    draw_disc(image, p, width + 1.0, colour);
                    if rank == 0 {
                        draw_ring(image, p, 7.0, 1.0, colour);
                    }
                    // Foot of the perpendicular on the segment's line.
                    let (dx, dy) = (s1[0] - s0[0], s1[1] - s0[1]);
                    let len2 = dx * dx + dy * dy;
                    if len2 > 1e-9 {
                        let t = ((p[0] - s0[0]) * dx + (p[1] - s0[1]) * dy) / len2;
                        let foot = [s0[0] + t * dx, s0[1] + t * dy];
                        draw_line(image, p, foot, 1.0, colour);
                    }
                }
            }
            ConstraintKind::LineToLine => {
                if let (Some((a0, a1)), Some((b0, b1))) = (seg(a), seg(b)) {
                    draw_line(image, a0, a1, width, colour);
                    draw_line(image, b0, b1, width, colour);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use geotask_taskfn::NodeRows;

    fn instance(pair: [u16; 2]) -> RankedInstance {
        RankedInstance {
            instance: 0,
            pair,
            b: 1.0,
            g: 1.0,
            error_norm: 0.1,
            z: vec![],
        }
    }

    #[test]
    fn top1_is_drawn_in_its_colour_between_its_points() {
        let frame = FrameInput {
            feature_settings: 0,
            points: vec![
                Point::new(-0.5, 0.0).unwrap(),
                Point::new(0.5, 0.0).unwrap(),
                Point::new(0.0, 0.8).unwrap(),
            ],
            segments: vec![],
            rows: NodeRows {
                dim: 1,
                values: vec![0.0; 3],
            },
        };
        let mut img = RgbImage::new(64, 48);
        draw_ranking(
            &mut img,
            ConstraintKind::PointToPoint,
            &frame,
            &[instance([0, 1]), instance([1, 2]), instance([7, 9])],
        );
        // Midpoint of points 0 and 1 is (32, 24): on the top-1 line.
        assert_eq!(*img.get_pixel(32, 24), TOP1);
        // The 2nd instance's own point (32, 43) is in its colour, and its line (from (48, 24)
        // to (32, 43)), away from the top-1, mostly so (antialiased: 2 pixels share a row).
        assert_eq!(*img.get_pixel(32, 43), RUNNERS_UP[0]);
        let weight = |x: u32, y: u32| f64::from(img.get_pixel(x, y)[0]) / 255.0;
        let row: f64 = (38..=42).map(|x| weight(x, 33)).sum();
        assert!((row - 1.0).abs() < 0.02, "{row}");
        // Far from everything: untouched.
        assert_eq!(*img.get_pixel(2, 2), Rgb([0, 0, 0]));
    }
}
