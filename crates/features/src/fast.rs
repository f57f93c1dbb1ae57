//! FAST-9 corner detection (Rosten & Drummond 2006) with 3x3 non-maximum suppression.
//!
//! A pixel is a corner when 9 contiguous pixels of the 16 on the Bresenham circle of radius 3
//! are all brighter than `centre + t` or all darker than `centre - t`. The score (used for
//! non-maximum suppression) is the largest `t` for which the pixel is still a corner.
//!
//! Speed: rows go in blocks of 32 pixels, one byte lane each, under `pulp`'s instruction-set
//! dispatch (AVX2 where the CPU has it; no `unsafe`). A branch-free pre-test on the 8 compass
//! and diagonal circle pixels (every 9-arc of one polarity contains two neighbouring compass
//! pixels and two neighbouring diagonal pixels of that polarity) skips blocks with no
//! survivor; the others get the segment test and score of all 32 lanes at once
//! (`block_scores`), and suppression is a second vectorised pass over the score map.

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

/// The score of a corner: the largest threshold at which it is still a FAST-9 corner,
/// `max over arcs of 9 of min |centre - ring|` (one polarity per arc), minus one.
/// Sliding minima of 9 by doubling (2, 4, 8, then one more), branch-free. The reference
/// for [`block_scores`], which computes the same for [`LANES`] pixels at once.
#[cfg(test)]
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

/// Pixels handled together by the segment test: one AVX2 register of bytes (two SSE2 ones).
const LANES: usize = 32;
/// One byte per pixel of a block of [`LANES`] neighbouring pixels of a row.
type Block = [u8; LANES];

/// `min(a, b)` lane by lane.
#[inline(always)]
fn vmin(a: &Block, b: &Block) -> Block {
    let mut o = [0u8; LANES];
    for ((o, &a), &b) in o.iter_mut().zip(a).zip(b) {
        *o = a.min(b);
    }
    o
}

/// `max(a, b)` lane by lane.
#[inline(always)]
fn vmax(a: &Block, b: &Block) -> Block {
    let mut o = [0u8; LANES];
    for ((o, &a), &b) in o.iter_mut().zip(a).zip(b) {
        *o = a.max(b);
    }
    o
}

/// `max over the 16 arcs of 9 of min(e[arc])` lane by lane, for the 16 circle values `e`
/// (sliding minima of 2, 4, 8, then 9 over the circle unrolled to 24 entries).
#[inline(always)]
fn best_arc(e: &[Block; 16]) -> Block {
    let at = |k: usize| &e[k % 16];
    let mut m2 = [[0u8; LANES]; 23];
    for (k, m) in m2.iter_mut().enumerate() {
        *m = vmin(at(k), at(k + 1));
    }
    let mut m4 = [[0u8; LANES]; 21];
    for (k, m) in m4.iter_mut().enumerate() {
        *m = vmin(&m2[k], &m2[k + 2]);
    }
    let mut best = [0u8; LANES];
    for k in 0..16 {
        best = vmax(&best, &vmin(&vmin(&m4[k], &m4[k + 4]), at(k + 8)));
    }
    best
}

/// The segment test and score of a block of [`LANES`] pixels `c` with circle values `ring`:
/// per lane 0 when the pixel is not a FAST-9 corner at threshold `t`, else its score
/// (the largest threshold at which it still is one, at least 1). With the brighter and
/// darker margins clamped at 0 (`ring - c` and `c - ring`, saturating), a 9-arc brighter
/// than `c + t` exists exactly when the best arc's minimum bright margin exceeds `t`, and
/// that minimum is the score plus one; likewise for darker.
#[inline(always)]
fn block_scores(c: &Block, ring: &[Block; 16], t: u8) -> Block {
    let mut bright = [[0u8; LANES]; 16];
    let mut dark = [[0u8; LANES]; 16];
    for ((b, d), r) in bright.iter_mut().zip(dark.iter_mut()).zip(ring) {
        for (((b, d), &r), &c) in b.iter_mut().zip(d.iter_mut()).zip(r).zip(c) {
            *b = r.saturating_sub(c);
            *d = c.saturating_sub(r);
        }
    }
    let best = vmax(&best_arc(&bright), &best_arc(&dark));
    let mut out = [0u8; LANES];
    for (o, &b) in out.iter_mut().zip(&best) {
        *o = if b > t { (b - 1).max(1) } else { 0 };
    }
    out
}

/// The pre-test of a block: per lane non-zero when two neighbouring compass pixels and two
/// neighbouring diagonal pixels (circle indices 0, 4, 8, 12 and 2, 6, 10, 14) are all
/// brighter than `c + t`, or all darker than `c - t` — necessary for a 9-arc of one
/// polarity, which always contains such pairs.
#[inline(always)]
fn block_pretest(c: &Block, ring: &[Block; 16], t: u8) -> bool {
    let mut any = 0u8;
    for i in 0..LANES {
        let v = c[i];
        let hi = v.saturating_add(t);
        let lo = v.saturating_sub(t);
        let mut b = [0u8; 8];
        let mut d = [0u8; 8];
        for j in 0..8 {
            let p = ring[2 * j][i];
            b[j] = u8::from(p > hi);
            d[j] = u8::from(p < lo);
        }
        // Compass pixels are b[0], b[2], b[4], b[6]; diagonal ones b[1], b[3], b[5], b[7].
        let pairs = |m: &[u8; 8], a: usize| {
            (m[a] & m[a + 2]) | (m[a + 2] & m[a + 4]) | (m[a + 4] & m[a + 6]) | (m[a + 6] & m[a])
        };
        any |= (pairs(&b, 0) & pairs(&b, 1)) | (pairs(&d, 0) & pairs(&d, 1));
    }
    any != 0
}

/// Detects FAST-9 corners of `img` with threshold `threshold`, keeping only corners whose
/// `x` and `y` lie at least `margin` pixels from every border (`margin >= 3`), after 3x3
/// non-maximum suppression (a corner survives only if its score is strictly greater than
/// all 8 neighbours' scores). Corners come out in raster order.
pub(crate) fn detect(img: &Plane, threshold: u8, margin: usize, out: &mut Vec<Corner>) {
    detect_with(img, threshold, margin, true, out);
}

/// [`detect`] with suppression optional (`nms == false` returns every segment-test corner),
/// run under `pulp`'s instruction-set dispatch (AVX2 where the CPU has it), so the block
/// loops compile to 32-byte vector instructions.
pub(crate) fn detect_with(
    img: &Plane,
    threshold: u8,
    margin: usize,
    nms: bool,
    out: &mut Vec<Corner>,
) {
    pulp::Arch::new().dispatch(Detect {
        img,
        threshold,
        margin,
        nms,
        out,
    });
}

/// [`detect_with`]'s arguments as a [`pulp::WithSimd`] operation.
struct Detect<'a> {
    img: &'a Plane,
    threshold: u8,
    margin: usize,
    nms: bool,
    out: &'a mut Vec<Corner>,
}

impl pulp::WithSimd for Detect<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        detect_impl(self.img, self.threshold, self.margin, self.nms, self.out);
    }
}

/// The body of [`detect_with`]: per row, blocks of [`LANES`] pixels go through the
/// pre-test, then those with a survivor through [`block_scores`]; a block past the row's
/// end is zero-padded and its extra lanes ignored.
#[inline(always)]
fn detect_impl(img: &Plane, threshold: u8, margin: usize, nms: bool, out: &mut Vec<Corner>) {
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
    let t = threshold;
    let offsets: [isize; 16] = CIRCLE.map(|(dx, dy)| dy as isize * w as isize + dx as isize);

    let mut scores = vec![0u8; w * h];
    let data = &img.data;
    for y in y_lo..y_hi {
        let mut x0 = x_lo;
        while x0 < x_hi {
            let len = (x_hi - x0).min(LANES);
            let idx = y * w + x0;
            // The pre-test reads only the even circle pixels; the odd ones are loaded for
            // the blocks that pass it.
            let mut c = [0u8; LANES];
            let mut ring = [[0u8; LANES]; 16];
            let load = |b: &mut Block, at: usize| {
                if len == LANES {
                    b.copy_from_slice(&data[at..at + LANES]);
                } else {
                    b[..len].copy_from_slice(&data[at..at + len]);
                }
            };
            load(&mut c, idx);
            for k in (0..16).step_by(2) {
                load(&mut ring[k], idx.wrapping_add_signed(offsets[k]));
            }
            if block_pretest(&c, &ring, t) {
                for k in (1..16).step_by(2) {
                    load(&mut ring[k], idx.wrapping_add_signed(offsets[k]));
                }
                let s = block_scores(&c, &ring, t);
                scores[idx..idx + len].copy_from_slice(&s[..len]);
            }
            x0 += len;
        }
    }
    // Suppression row by row over the score map, 32 pixels at a time: a corner survives
    // when its score is strictly above its 8 neighbours' (zero where no corner). Survivors
    // come out as bits, so the loop visits only them.
    for y in margin..h - margin {
        let row = |dy: usize| &scores[(y + dy - 1) * w..(y + dy) * w];
        let (up, mid, dn) = (row(0), row(1), row(2));
        let mut x0 = margin;
        while x0 < w - margin {
            let len = (w - margin - x0).min(LANES);
            let mut keep = [0u8; LANES];
            if len == LANES {
                let centre = &mid[x0..x0 + LANES];
                if centre.iter().all(|&s| s == 0) {
                    x0 += LANES;
                    continue;
                }
                let at = |r: &'_ [u8], dx: usize| {
                    let mut b = [0u8; LANES];
                    b.copy_from_slice(&r[x0 + dx - 1..x0 + dx - 1 + LANES]);
                    b
                };
                let mut c = [0u8; LANES];
                c.copy_from_slice(centre);
                let (n0, n1, n2, n3) = (at(up, 0), at(up, 1), at(up, 2), at(mid, 0));
                let (n4, n5, n6, n7) = (at(mid, 2), at(dn, 0), at(dn, 1), at(dn, 2));
                for i in 0..LANES {
                    let top = n0[i].max(n1[i]).max(n2[i]).max(n3[i]);
                    let top = top.max(n4[i]).max(n5[i]).max(n6[i]).max(n7[i]);
                    let s = c[i];
                    keep[i] = u8::from(s != 0 && (!nms || s > top));
                }
            } else {
                for (j, k) in keep[..len].iter_mut().enumerate() {
                    let x = x0 + j;
                    let s = mid[x];
                    let top = [
                        up[x - 1],
                        up[x],
                        up[x + 1],
                        mid[x - 1],
                        mid[x + 1],
                        dn[x - 1],
                        dn[x],
                        dn[x + 1],
                    ]
                    .into_iter()
                    .fold(0, u8::max);
                    *k = u8::from(s != 0 && (!nms || s > top));
                }
            }
            // Eight 0/1 bytes to eight bits: each lands at its own bit of the product's top
            // byte.
            let mut bits = 0u32;
            for (q, eight) in keep.chunks_exact(8).enumerate() {
                let mut word = [0u8; 8];
                word.copy_from_slice(eight);
                let byte = u64::from_le_bytes(word).wrapping_mul(0x0102_0408_1020_4080) >> 56;
                bits |= (byte as u32) << (8 * q);
            }
            while bits != 0 {
                let j = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                out.push(Corner {
                    x: (x0 + j) as u32,
                    y: y as u32,
                    score: mid[x0 + j],
                });
            }
            x0 += len;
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
    fn block_scores_match_the_per_pixel_score_and_test() {
        // Blocks of noisy pixels around extreme centres too, at thresholds 0..=255.
        let img = noise_plane(LANES * 17 * 8, 1, 5);
        let mut corners = 0;
        for (n, chunk) in img.data.chunks_exact(LANES * 17).enumerate() {
            let mut c: Block = [0; LANES];
            c.copy_from_slice(&chunk[..LANES]);
            c[0] = 0;
            c[1] = 255;
            let ring: [Block; 16] = std::array::from_fn(|k| {
                let mut b = [0; LANES];
                b.copy_from_slice(&chunk[LANES * (k + 1)..LANES * (k + 2)]);
                b
            });
            for t in [0u8, 1, 7, 20, 60, 200, 255] {
                let got = block_scores(&c, &ring, t);
                let pre = block_pretest(&c, &ring, t);
                for i in 0..LANES {
                    let r: [u8; 16] = std::array::from_fn(|k| ring[k][i]);
                    let plane = Plane::new(
                        7,
                        7,
                        (0..49)
                            .map(|j| {
                                let (x, y) = (j % 7, j / 7);
                                CIRCLE
                                    .iter()
                                    .position(|&(dx, dy)| (3 + dx, 3 + dy) == (x, y))
                                    .map_or(c[i], |k| r[k])
                            })
                            .collect(),
                    );
                    let want = if is_corner_reference(&plane, 3, 3, t) {
                        score(c[i], &r).max(1)
                    } else {
                        0
                    };
                    assert_eq!(got[i], want, "block {n} lane {i} t {t}");
                    assert!(pre || want == 0, "pre-test rejected a corner");
                    corners += usize::from(want != 0);
                }
            }
        }
        assert!(corners > 100, "{corners}");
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
