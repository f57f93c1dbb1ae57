//! FAST-9 corner detection (Rosten & Drummond 2006) with 3x3 non-maximum suppression.
//!
//! A pixel is a corner when 9 contiguous pixels of the 16 on the Bresenham circle of radius 3
//! are all brighter than `centre + t` or all darker than `centre - t`. The score (used for
//! non-maximum suppression) is the largest `t` for which the pixel is still a corner.
//!
//! Speed: each row first goes through a branch-free pre-test on the 8 compass and diagonal
//! circle pixels (every 9-arc of one polarity contains two neighbouring compass pixels and
//! two neighbouring diagonal pixels of that polarity), written over equal-length row slices
//! so it vectorises; only survivors get the full 16-pixel test.

use crate::imgproc::Plane;

/// The 16 circle offsets `(dx, dy)`, clockwise from the top.
pub(crate) const CIRCLE: [(i32, i32); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];

/// A FAST corner at integer pixel `(x, y)` with its score.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Corner {
    /// Column in pixels.
    pub x: u32,
    /// Row in pixels.
    pub y: u32,
    /// The largest threshold at which the pixel is still a corner (>= the threshold used).
    pub score: u8,
}

/// FAST-9 corners of a grey image with threshold `threshold` (OpenCV's default is 20),
/// 3x3 non-maximum suppression when `nms` is set, in raster order. Corners lie at least
/// 3 pixels from every border; images smaller than 7x7 give none.
///
/// # Errors
/// [`crate::Error::EmptyImage`] / [`crate::Error::ImageTooLarge`] for sizes outside the
/// crate's limits.
pub fn fast9(img: &image::GrayImage, threshold: u8, nms: bool) -> crate::Result<Vec<Corner>> {
    crate::gray::check_size(img.width(), img.height())?;
    let plane = Plane::new(
        img.width() as usize,
        img.height() as usize,
        img.as_raw().clone(),
    );
    let mut out = Vec::new();
    detect_with(&plane, threshold, 3, nms, &mut out);
    Ok(out)
}

/// Whether a 16-bit circular mask holds 9 contiguous set bits.
#[inline]
fn has_arc9(mask: u16) -> bool {
    let m = u32::from(mask) | (u32::from(mask) << 16);
    let mut r = m & (m >> 1); // runs of 2
    r &= r >> 2; // runs of 4
    r &= r >> 4; // runs of 8
    r &= m >> 8; // runs of 9
    r != 0
}

/// The score of a corner: the largest threshold at which it is still a FAST-9 corner,
/// `max over arcs of 9 of min |centre - ring|` (one polarity per arc), minus one.
/// Sliding minima of 9 by doubling (2, 4, 8, then one more), branch-free.
#[inline]
fn score(centre: u8, ring: &[u8; 16]) -> u8 {
    let c = i16::from(centre);
    let mut d = [0i16; 32];
    for k in 0..16 {
        let v = c - i16::from(ring[k]);
        d[k] = v;
        d[k + 16] = v;
    }
    // lo[k] = min(d[k..k+9]), hi[k] = max(d[k..k+9]) for k in 0..16.
    let mut lo2 = [0i16; 31];
    let mut hi2 = [0i16; 31];
    for k in 0..31 {
        lo2[k] = d[k].min(d[k + 1]);
        hi2[k] = d[k].max(d[k + 1]);
    }
    let mut lo4 = [0i16; 29];
    let mut hi4 = [0i16; 29];
    for k in 0..29 {
        lo4[k] = lo2[k].min(lo2[k + 2]);
        hi4[k] = hi2[k].max(hi2[k + 2]);
    }
    let mut best_dark = i16::MIN;
    let mut best_bright = i16::MIN;
    for k in 0..16 {
        let lo = lo4[k].min(lo4[k + 4]).min(d[k + 8]);
        let hi = hi4[k].max(hi4[k + 4]).max(d[k + 8]);
        best_dark = best_dark.max(lo);
        best_bright = best_bright.max(-hi);
    }
    (best_dark.max(best_bright) - 1).clamp(0, 255) as u8
}

/// Detects FAST-9 corners of `img` with threshold `threshold`, keeping only corners whose
/// `x` and `y` lie at least `margin` pixels from every border (`margin >= 3`), after 3x3
/// non-maximum suppression (a corner survives only if its score is strictly greater than
/// all 8 neighbours' scores). Corners come out in raster order.
pub(crate) fn detect(img: &Plane, threshold: u8, margin: usize, out: &mut Vec<Corner>) {
    detect_with(img, threshold, margin, true, out);
}

/// [`detect`] with suppression optional (`nms == false` returns every segment-test corner).
pub(crate) fn detect_with(
    img: &Plane,
    threshold: u8,
    margin: usize,
    nms: bool,
    out: &mut Vec<Corner>,
) {
    out.clear();
    let (w, h) = (img.width, img.height);
    let margin = margin.max(3);
    if w < 2 * margin + 1 || h < 2 * margin + 1 {
        return;
    }
    // Scores are computed one pixel further out than `margin` so suppression at the edge of
    // the kept region sees its neighbours; FAST itself needs 3 pixels.
    let y_lo = (margin - 1).max(3);
    let y_hi = (h - margin + 1).min(h - 3); // exclusive
    let x_lo = (margin - 1).max(3);
    let x_hi = (w - margin + 1).min(w - 3);
    let n = x_hi - x_lo;
    let t = threshold;
    let ws = w as isize;
    let offsets: [isize; 16] = CIRCLE.map(|(dx, dy)| dy as isize * ws + dx as isize);

    let mut scores = vec![0u8; w * h];
    let mut flags = vec![0u8; n];
    let mut candidates: Vec<Corner> = Vec::with_capacity(4096);
    let data = &img.data;
    for y in y_lo..y_hi {
        let row = |dy: isize| {
            let r = (y as isize + dy) as usize;
            &data[r * w..(r + 1) * w]
        };
        let (up3, up2, cur, dn2, dn3) = (row(-3), row(-2), row(0), row(2), row(3));
        let c = &cur[x_lo..x_lo + n];
        let p0 = &up3[x_lo..x_lo + n];
        let p8 = &dn3[x_lo..x_lo + n];
        let p4 = &cur[x_lo + 3..x_lo + 3 + n];
        let p12 = &cur[x_lo - 3..x_lo - 3 + n];
        let p2 = &up2[x_lo + 2..x_lo + 2 + n];
        let p10 = &dn2[x_lo - 2..x_lo - 2 + n];
        let p6 = &dn2[x_lo + 2..x_lo + 2 + n];
        let p14 = &up2[x_lo - 2..x_lo - 2 + n];
        for i in 0..n {
            let v = c[i];
            let b = |p: u8| p.saturating_sub(v) > t;
            let d = |p: u8| v.saturating_sub(p) > t;
            // Necessary for a 9-arc of one polarity: two neighbouring compass pixels and
            // two neighbouring diagonal pixels of that polarity.
            let (b0, b2, b4, b6) = (b(p0[i]), b(p2[i]), b(p4[i]), b(p6[i]));
            let (b8, b10, b12, b14) = (b(p8[i]), b(p10[i]), b(p12[i]), b(p14[i]));
            let (d0, d2, d4, d6) = (d(p0[i]), d(p2[i]), d(p4[i]), d(p6[i]));
            let (d8, d10, d12, d14) = (d(p8[i]), d(p10[i]), d(p12[i]), d(p14[i]));
            let bright = ((b0 & b4) | (b4 & b8) | (b8 & b12) | (b12 & b0))
                & ((b2 & b6) | (b6 & b10) | (b10 & b14) | (b14 & b2));
            let dark = ((d0 & d4) | (d4 & d8) | (d8 & d12) | (d12 & d0))
                & ((d2 & d6) | (d6 & d10) | (d10 & d14) | (d14 & d2));
            flags[i] = u8::from(bright | dark);
        }
        let base = y * w;
        let mut full_test = |x: usize| {
            let idx = base + x;
            let v = data[idx];
            let mut ring = [0u8; 16];
            for (r, &o) in ring.iter_mut().zip(&offsets) {
                *r = data[(idx as isize + o) as usize];
            }
            let mut bright = 0u16;
            let mut dark = 0u16;
            for (k, &p) in ring.iter().enumerate() {
                bright |= u16::from(p.saturating_sub(v) > t) << k;
                dark |= u16::from(v.saturating_sub(p) > t) << k;
            }
            if has_arc9(bright) || has_arc9(dark) {
                let s = score(v, &ring).max(1);
                scores[idx] = s;
                candidates.push(Corner {
                    x: x as u32,
                    y: y as u32,
                    score: s,
                });
            }
        };
        let chunks = flags.chunks_exact(8);
        let tail_start = n - chunks.remainder().len();
        for (c, chunk) in chunks.enumerate() {
            let mut word = [0u8; 8];
            word.copy_from_slice(chunk);
            let mut bits = u64::from_le_bytes(word);
            while bits != 0 {
                let j = (bits.trailing_zeros() / 8) as usize;
                bits &= !(0xffu64 << (8 * j));
                full_test(x_lo + c * 8 + j);
            }
        }
        for (j, &f) in flags.iter().enumerate().skip(tail_start) {
            if f != 0 {
                full_test(x_lo + j);
            }
        }
    }
    for c in candidates {
        let (x, y) = (c.x as usize, c.y as usize);
        if x < margin || y < margin || x >= w - margin || y >= h - margin {
            continue;
        }
        let i = y * w + x;
        let s = c.score;
        let neighbours = [
            i - w - 1,
            i - w,
            i - w + 1,
            i - 1,
            i + 1,
            i + w - 1,
            i + w,
            i + w + 1,
        ];
        if !nms || neighbours.iter().all(|&j| scores[j] < s) {
            out.push(c);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference segment test: brute force over all 16 starting points.
    fn is_corner_reference(img: &Plane, x: usize, y: usize, t: u8) -> bool {
        let v = i32::from(img.data[y * img.width + x]);
        let ring: Vec<i32> = CIRCLE
            .iter()
            .map(|&(dx, dy)| {
                i32::from(img.data[(y as i32 + dy) as usize * img.width + (x as i32 + dx) as usize])
            })
            .collect();
        (0..16).any(|s| (0..9).all(|k| ring[(s + k) % 16] > v + i32::from(t)))
            || (0..16).any(|s| (0..9).all(|k| ring[(s + k) % 16] < v - i32::from(t)))
    }

    fn noise_plane(w: usize, h: usize, seed: u64) -> Plane {
        let mut s = seed;
        let data = (0..w * h)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (s >> 56) as u8
            })
            .collect();
        Plane::new(w, h, data)
    }

    #[test]
    fn arc_mask() {
        assert!(has_arc9(0b0000_0001_1111_1111));
        assert!(!has_arc9(0b0000_0000_1111_1111));
        assert!(has_arc9(0b1111_0000_0001_1111)); // wraps around
        assert!(!has_arc9(0b1111_0000_0000_1111));
        assert!(has_arc9(0xffff));
    }

    #[test]
    fn pre_test_and_full_test_match_the_reference() {
        let img = noise_plane(64, 48, 7);
        let t = 20;
        // Without suppression the set of segment-test corners must equal the reference; we
        // check through the score map indirectly: every reference corner must have a
        // non-zero score and vice versa.
        let mut all = Vec::new();
        detect_with(&img, t, 3, false, &mut all);
        let mut reference = Vec::new();
        for y in 3..45 {
            for x in 3..61 {
                if is_corner_reference(&img, x, y, t) {
                    reference.push((x as u32, y as u32));
                }
            }
        }
        let got: Vec<(u32, u32)> = all.iter().map(|c| (c.x, c.y)).collect();
        assert!(!reference.is_empty());
        assert_eq!(got, reference);
        let mut kept = Vec::new();
        detect(&img, t, 3, &mut kept);
        assert!(!kept.is_empty() && kept.len() < all.len());
    }

    #[test]
    fn score_is_the_largest_threshold() {
        let img = noise_plane(40, 40, 3);
        for y in 3..37 {
            for x in 3..37 {
                let idx = y * 40 + x;
                let ring: [u8; 16] = CIRCLE.map(|(dx, dy)| {
                    img.data[(y as i32 + dy) as usize * 40 + (x as i32 + dx) as usize]
                });
                let s = score(img.data[idx], &ring);
                if is_corner_reference(&img, x, y, 0) {
                    assert!(
                        is_corner_reference(&img, x, y, s),
                        "corner at its own score"
                    );
                    if s < 255 {
                        assert!(!is_corner_reference(&img, x, y, s + 1));
                    }
                }
            }
        }
    }

    #[test]
    fn a_bright_square_has_corners_only_at_its_corners() {
        // Mild noise breaks the exact score ties of a perfect square (which strict 3x3
        // suppression, as in OpenCV, would remove entirely).
        let noise = noise_plane(40, 40, 11);
        let mut data = vec![10u8; 40 * 40];
        for y in 12..28 {
            for x in 12..28 {
                data[y * 40 + x] = 200;
            }
        }
        for (d, n) in data.iter_mut().zip(&noise.data) {
            *d = d.saturating_add(n % 4);
        }
        let mut out = Vec::new();
        detect(&Plane::new(40, 40, data), 20, 3, &mut out);
        let corners = [(12i64, 12i64), (27, 12), (12, 27), (27, 27)];
        for c in &out {
            let near = corners
                .iter()
                .any(|&(x, y)| (i64::from(c.x) - x).abs() <= 2 && (i64::from(c.y) - y).abs() <= 2);
            assert!(near, "{c:?}");
        }
        assert!(!out.is_empty());
    }

    #[test]
    fn constant_and_tiny_images_have_none() {
        let mut out = Vec::new();
        detect(&Plane::new(30, 30, vec![128; 900]), 20, 3, &mut out);
        assert!(out.is_empty());
        detect(&Plane::new(5, 5, vec![0; 25]), 20, 3, &mut out);
        assert!(out.is_empty());
    }
}
