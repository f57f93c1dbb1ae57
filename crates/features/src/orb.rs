//! ORB: oriented FAST keypoints and rotated BRIEF descriptors (Rublee, Rabaud, Konolige &
//! Bradski, "ORB: an efficient alternative to SIFT or SURF", ICCV 2011), the detector and
//! descriptor the thesis used through OpenCV (5.4.2, 7.2.2).
//!
//! Per pyramid level (factor 1.2, 8 levels by default): FAST-9 with non-maximum suppression
//! away from an edge margin, the best `2 n_l` corners by FAST score, then the best `n_l` by
//! Harris response (7x7 block, k = 0.04), intensity-centroid orientation over a circular
//! patch of radius 15, and 256 binary tests on the 7x7/sigma-2 Gaussian-smoothed level,
//! rotated by the keypoint's angle. `n_l` follows OpenCV's geometric split of the total
//! budget over the levels. The test pattern is BRIEF's isotropic Gaussian (Calonder et al.
//! 2010, G II) with sigma = S/2.5 for an S x S patch, resampled to stay inside the patch,
//! drawn from a fixed seed, so the bits are the same on every run and machine; it is not
//! OpenCV's learned pattern.

use crate::error::{Error, Result};
use crate::fast::{self, Corner};
use crate::gray::check_size;
use crate::imgproc::{Plane, gaussian7, resize_bilinear};
use image::GrayImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Number of binary tests (bits) in a descriptor.
pub const DESCRIPTOR_BITS: usize = 256;
/// Bytes in a descriptor.
pub const DESCRIPTOR_BYTES: usize = DESCRIPTOR_BITS / 8;

/// ORB settings. `Default` gives OpenCV's `ORB_create()` defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrbParams {
    /// Total keypoint budget over all levels (default 500, range 1..=100000).
    pub max_features: usize,
    /// Scale ratio between consecutive pyramid levels (default 1.2, range (1, 4]).
    pub scale_factor: f32,
    /// Number of pyramid levels (default 8, range 1..=32).
    pub n_levels: usize,
    /// Keypoints closer than this to a level's border are dropped, so neither the Harris
    /// block, the orientation patch nor the rotated tests read outside (default 31 px;
    /// at least `ceil(patch_size_px / 2 * sqrt 2) + 1`).
    pub edge_threshold_px: usize,
    /// FAST intensity threshold (default 20, range 1..=254).
    pub fast_threshold: u8,
    /// Side of the orientation/BRIEF patch (default 31, odd, range 7..=63).
    pub patch_size_px: usize,
    /// Harris detector constant (default 0.04, range (0, 0.25)).
    pub harris_k: f32,
    /// Seed of the BRIEF test pattern (default 0x0b5e_55ed).
    pub pattern_seed: u64,
}

impl Default for OrbParams {
    fn default() -> Self {
        Self {
            max_features: 500,
            scale_factor: 1.2,
            n_levels: 8,
            edge_threshold_px: 31,
            fast_threshold: 20,
            patch_size_px: 31,
            harris_k: 0.04,
            pattern_seed: 0x0b5e_55ed,
        }
    }
}

impl OrbParams {
    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |field: &'static str, reason: String| Err(Error::InvalidParameter { field, reason });
        if !(1..=100_000).contains(&self.max_features) {
            return bad(
                "max_features",
                format!("{} not in 1..=100000", self.max_features),
            );
        }
        if !(self.scale_factor > 1.0 && self.scale_factor <= 4.0) {
            return bad(
                "scale_factor",
                format!("{} not in (1, 4]", self.scale_factor),
            );
        }
        if !(1..=32).contains(&self.n_levels) {
            return bad("n_levels", format!("{} not in 1..=32", self.n_levels));
        }
        if self.patch_size_px.is_multiple_of(2) || !(7..=63).contains(&self.patch_size_px) {
            return bad(
                "patch_size_px",
                format!("{} is not odd in 7..=63", self.patch_size_px),
            );
        }
        let need = ((self.patch_size_px / 2) as f64 * std::f64::consts::SQRT_2).ceil() as usize + 1;
        if self.edge_threshold_px < need.max(4) || self.edge_threshold_px > 256 {
            return bad(
                "edge_threshold_px",
                format!(
                    "{} not in {}..=256 for patch {}",
                    self.edge_threshold_px,
                    need.max(4),
                    self.patch_size_px
                ),
            );
        }
        if !(1..=254).contains(&self.fast_threshold) {
            return bad(
                "fast_threshold",
                format!("{} not in 1..=254", self.fast_threshold),
            );
        }
        if !(self.harris_k > 0.0 && self.harris_k < 0.25) {
            return bad("harris_k", format!("{} not in (0, 0.25)", self.harris_k));
        }
        Ok(())
    }
}

/// An ORB keypoint in level-0 pixel coordinates (pixel centres at integers).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Keypoint {
    /// Column in level-0 pixels.
    pub x: f32,
    /// Row in level-0 pixels.
    pub y: f32,
    /// Orientation in radians in `[0, 2 pi)`, measured from the +x axis towards +y (image
    /// rows grow downwards, so positive angles turn clockwise on screen).
    pub angle_rad: f32,
    /// Pyramid level the keypoint was found on (0 = full resolution).
    pub octave: u32,
    /// Harris response (OpenCV's normalisation: gradients scaled by `1 / (4 * 7 * 255)`).
    pub response: f32,
    /// Diameter of the described patch in level-0 pixels (`patch_size_px * scale`).
    pub size_px: f32,
}

/// A 256-bit rotated-BRIEF descriptor; bit `i` is byte `i / 8`, bit `i % 8` (LSB first).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Descriptor(pub [u8; DESCRIPTOR_BYTES]);

impl Descriptor {
    /// Hamming distance (number of differing bits), 0..=256.
    #[inline]
    pub fn hamming(&self, other: &Descriptor) -> u32 {
        let mut d = 0;
        for (a, b) in self.0.chunks_exact(8).zip(other.0.chunks_exact(8)) {
            let mut wa = [0u8; 8];
            let mut wb = [0u8; 8];
            wa.copy_from_slice(a);
            wb.copy_from_slice(b);
            d += (u64::from_le_bytes(wa) ^ u64::from_le_bytes(wb)).count_ones();
        }
        d
    }

    /// Bit `i` (0..256); out-of-range indices read as `false`.
    pub fn bit(&self, i: usize) -> bool {
        self.0.get(i / 8).is_some_and(|b| (b >> (i % 8)) & 1 == 1)
    }

    /// The 64 lowercase hex digits of the 32 bytes, byte 0 first.
    pub fn to_hex(&self) -> String {
        use std::fmt::Write;
        let mut s = String::with_capacity(64);
        for b in self.0 {
            // Writing to a String cannot fail.
            let _ = write!(s, "{b:02x}");
        }
        s
    }

    /// Parses [`Descriptor::to_hex`]'s form.
    pub fn from_hex(hex: &str) -> Result<Self> {
        let bad = || Error::InvalidParameter {
            field: "descriptor hex",
            reason: format!("{hex:?} is not 64 hex digits"),
        };
        if hex.len() != 2 * DESCRIPTOR_BYTES || !hex.is_ascii() {
            return Err(bad());
        }
        let mut out = [0u8; DESCRIPTOR_BYTES];
        for (i, o) in out.iter_mut().enumerate() {
            *o = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
        }
        Ok(Self(out))
    }
}

/// The ORB detector/descriptor; construct once, use for many images (it is `Sync`).
#[derive(Debug, Clone)]
pub struct Orb {
    params: OrbParams,
    /// The test points as columns: test `i` compares point `2 i` with point `2 i + 1`.
    pattern_x: Vec<f32>,
    /// The rows of the test points, as `pattern_x`.
    pattern_y: Vec<f32>,
    /// Half-width of the circular orientation patch at each row offset `0..=r`.
    umax: Vec<usize>,
}

/// One pyramid level: its image and its scale relative to level 0.
struct Level {
    image: Plane,
    scale: f32,
}

impl Orb {
    /// Validates the parameters and draws the BRIEF test pattern from `pattern_seed`.
    pub fn new(params: OrbParams) -> Result<Self> {
        params.validate()?;
        let half = (params.patch_size_px / 2) as i32;
        // sigma = S / 2.5 (clamped to the patch): chosen over S/2..S/6.5 by the matching
        // score of the homography protocol on five seeded synthetic textures (not on the
        // evaluation photographs); wider spreads decorrelate the steered tests.
        let sigma = params.patch_size_px as f64 / 2.5;
        let mut rng = ChaCha8Rng::seed_from_u64(params.pattern_seed);
        let mut gauss = || loop {
            // Box-Muller; resample until inside the patch.
            let u1: f64 = rng.random::<f64>().max(1e-300);
            let u2: f64 = rng.random::<f64>();
            let g = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos() * sigma;
            let v = g.round() as i32;
            if v.abs() <= half {
                return v as i8;
            }
        };
        // One binary test: compare the smoothed intensity at `(x0, y0)` with `(x1, y1)`.
        let mut pattern: Vec<[i8; 4]> = Vec::with_capacity(DESCRIPTOR_BITS);
        while pattern.len() < DESCRIPTOR_BITS {
            let t = [gauss(), gauss(), gauss(), gauss()];
            if (t[0], t[1]) != (t[2], t[3]) && !pattern.contains(&t) {
                pattern.push(t);
            }
        }
        let r = half as usize;
        let umax = (0..=r)
            .map(|v| (((r * r - v * v) as f64).sqrt()).floor() as usize)
            .collect();
        let points = || pattern.iter().flat_map(|t| [(t[0], t[1]), (t[2], t[3])]);
        Ok(Self {
            params,
            pattern_x: points().map(|(x, _)| f32::from(x)).collect(),
            pattern_y: points().map(|(_, y)| f32::from(y)).collect(),
            umax,
        })
    }

    /// The parameters this detector was built with.
    pub fn params(&self) -> &OrbParams {
        &self.params
    }

    /// Keypoints only (no smoothing, no binary tests), best-first within each level.
    ///
    /// # Errors
    /// [`Error::EmptyImage`] / [`Error::ImageTooLarge`]. Images too small for the edge
    /// margin, and constant images, give an empty list.
    pub fn detect(&self, img: &GrayImage) -> Result<Vec<Keypoint>> {
        Ok(self.run(img, false)?.0)
    }

    /// Keypoints and their descriptors (same order, same length).
    ///
    /// # Errors
    /// As [`Orb::detect`].
    pub fn detect_and_describe(&self, img: &GrayImage) -> Result<(Vec<Keypoint>, Vec<Descriptor>)> {
        self.run(img, true)
    }

    /// Rotated-BRIEF descriptors at given full-resolution points (pixels), each oriented by
    /// its intensity centroid as ORB orients a keypoint and tested on the level-0 image
    /// smoothed as for keypoints: the ORB-graph's node descriptor for a segment's endpoints,
    /// which ORB's detector need not have found. A point closer than `edge_threshold_px` to a
    /// border (where the rotated pattern would leave the image) is described at the nearest
    /// position that is not.
    ///
    /// # Errors
    /// [`Error::ImageTooSmall`] when the image is narrower or lower than
    /// `2 edge_threshold_px + 1`; [`Error::NonFinite`] for a non-finite coordinate.
    pub fn describe_at(&self, img: &GrayImage, points: &[[f32; 2]]) -> Result<Vec<Descriptor>> {
        let (w, h) = img.dimensions();
        check_size(w, h)?;
        let e = self.params.edge_threshold_px;
        let (wu, hu) = (w as usize, h as usize);
        if wu < 2 * e + 1 || hu < 2 * e + 1 {
            return Err(Error::ImageTooSmall {
                width: w,
                height: h,
                min_side: (2 * e + 1) as u32,
                what: "BRIEF at given points",
            });
        }
        let plane = Plane::new(wu, hu, img.as_raw().clone());
        let smoothed = gaussian7(&plane);
        points
            .iter()
            .map(|&[x, y]| {
                for (field, v) in [("describe x", x), ("describe y", y)] {
                    if !v.is_finite() {
                        return Err(Error::NonFinite {
                            field,
                            value: f64::from(v),
                        });
                    }
                }
                // Rounded and clamped into the admissible interior.
                let cx = (x.round().max(0.0) as usize).clamp(e, wu - 1 - e);
                let cy = (y.round().max(0.0) as usize).clamp(e, hu - 1 - e);
                let angle = self.ic_angle(&plane, cx, cy);
                Ok(self.describe_one(&smoothed, cx, cy, angle))
            })
            .collect()
    }

    /// How many keypoints each level may keep (OpenCV's split: geometric in `1/scale`).
    pub fn level_budgets(&self) -> Vec<usize> {
        let p = &self.params;
        let factor = 1.0 / f64::from(p.scale_factor);
        let mut desired =
            p.max_features as f64 * (1.0 - factor) / (1.0 - factor.powi(p.n_levels as i32));
        let mut out = Vec::with_capacity(p.n_levels);
        let mut sum = 0usize;
        for _ in 0..p.n_levels.saturating_sub(1) {
            let n = desired.round() as usize;
            out.push(n);
            sum += n;
            desired *= factor;
        }
        out.push(p.max_features.saturating_sub(sum));
        out
    }

    fn pyramid(&self, img: &GrayImage) -> Vec<Level> {
        let p = &self.params;
        let (w0, h0) = (img.width() as usize, img.height() as usize);
        let mut levels = vec![Level {
            image: Plane::new(w0, h0, img.as_raw().clone()),
            scale: 1.0,
        }];
        let min_side = 2 * p.edge_threshold_px + 1;
        for l in 1..p.n_levels {
            let scale = p.scale_factor.powi(l as i32);
            let w = (w0 as f32 / scale).round() as usize;
            let h = (h0 as f32 / scale).round() as usize;
            if w < min_side || h < min_side {
                break;
            }
            let prev = &levels[levels.len() - 1].image;
            let image = resize_bilinear(prev, w, h);
            levels.push(Level { image, scale });
        }
        levels
    }

    /// Detection (and description) under `pulp`'s instruction-set dispatch, so the
    /// per-keypoint loops (Harris, orientation, the rotated pattern) are vectorised with
    /// AVX2 where the CPU has it.
    fn run(&self, img: &GrayImage, describe: bool) -> Result<(Vec<Keypoint>, Vec<Descriptor>)> {
        check_size(img.width(), img.height())?;
        Ok(pulp::Arch::new().dispatch(Run {
            orb: self,
            img,
            describe,
        }))
    }

    /// The body of [`Orb::run`] (sizes already checked).
    #[inline(always)]
    fn run_impl(&self, img: &GrayImage, describe: bool) -> (Vec<Keypoint>, Vec<Descriptor>) {
        let p = &self.params;
        let budgets = self.level_budgets();
        let levels = self.pyramid(img);
        let mut keypoints = Vec::with_capacity(p.max_features);
        let mut descriptors = Vec::with_capacity(if describe { p.max_features } else { 0 });
        let mut corners: Vec<Corner> = Vec::new();
        for (l, level) in levels.iter().enumerate() {
            let budget = budgets.get(l).copied().unwrap_or(0);
            if budget == 0 {
                continue;
            }
            fast::detect(
                &level.image,
                p.fast_threshold,
                p.edge_threshold_px,
                &mut corners,
            );
            if corners.is_empty() {
                continue;
            }
            // Best 2n by FAST score (total order: score, then raster position).
            retain_best(&mut corners, 2 * budget, |c| (u32::from(c.score), c.y, c.x));
            let mut scored: Vec<(f32, Corner)> = corners
                .iter()
                .map(|&c| {
                    (
                        harris(&level.image, c.x as usize, c.y as usize, p.harris_k),
                        c,
                    )
                })
                .collect();
            scored.sort_by(|a, b| {
                b.0.total_cmp(&a.0)
                    .then(a.1.y.cmp(&b.1.y))
                    .then(a.1.x.cmp(&b.1.x))
            });
            scored.truncate(budget);
            let smoothed = if describe {
                Some(gaussian7(&level.image))
            } else {
                None
            };
            for (response, c) in scored {
                let angle = self.ic_angle(&level.image, c.x as usize, c.y as usize);
                keypoints.push(Keypoint {
                    x: c.x as f32 * level.scale,
                    y: c.y as f32 * level.scale,
                    angle_rad: angle,
                    octave: l as u32,
                    response,
                    size_px: p.patch_size_px as f32 * level.scale,
                });
                if let Some(s) = &smoothed {
                    descriptors.push(self.describe_one(s, c.x as usize, c.y as usize, angle));
                }
            }
        }
        (keypoints, descriptors)
    }

    /// Intensity-centroid orientation `atan2(m01, m10)` over the circular patch (Rosin 1999;
    /// ORB section 3.2). Precondition: the patch lies inside the image. The moments fit
    /// `i32`: at most 31 * 255 * 63^2 in magnitude for the largest patch.
    #[inline(always)]
    fn ic_angle(&self, img: &Plane, x: usize, y: usize) -> f32 {
        let r = self.umax.len() - 1;
        let mut m10: i32 = 0;
        let mut m01: i32 = 0;
        // Centre row.
        let row = img.row(y);
        for u in 1..=r {
            m10 += u as i32 * (i32::from(row[x + u]) - i32::from(row[x - u]));
        }
        for v in 1..=r {
            let d = self.umax[v];
            let up = &img.row(y - v)[x - d..=x + d];
            let dn = &img.row(y + v)[x - d..=x + d];
            let mut sum_v: i32 = 0;
            for (i, (&a, &b)) in up.iter().zip(dn).enumerate() {
                let u = i as i32 - d as i32;
                let (a, b) = (i32::from(a), i32::from(b));
                sum_v += b - a;
                m10 += u * (a + b);
            }
            m01 += v as i32 * sum_v;
        }
        let a = (m01 as f64).atan2(m10 as f64);
        let a = if a < 0.0 {
            a + std::f64::consts::TAU
        } else {
            a
        };
        (a as f32).rem_euclid(std::f32::consts::TAU)
    }

    /// The 256 rotated binary tests on the smoothed level. Precondition: the keypoint is at
    /// least `edge_threshold_px` from every border (so the rotated pattern stays inside).
    /// The 512 rotated offsets are computed first in one loop over the pattern's columns
    /// (vectorised), then read.
    #[inline(always)]
    fn describe_one(&self, smoothed: &Plane, x: usize, y: usize, angle: f32) -> Descriptor {
        let (s, c) = angle.sin_cos();
        let w = smoothed.width as i32;
        let centre = y * smoothed.width + x;
        let data = &smoothed.data;
        // Round half away from zero by truncation (`f32::round` is a libm call on
        // baseline x86-64).
        let round = |v: f32| (v + 0.5f32.copysign(v)) as i32;
        let mut offsets = [0i32; 2 * DESCRIPTOR_BITS];
        for ((o, &fx), &fy) in offsets.iter_mut().zip(&self.pattern_x).zip(&self.pattern_y) {
            *o = round(fx * s + fy * c) * w + round(fx * c - fy * s);
        }
        let at = |o: i32| data[centre.wrapping_add_signed(o as isize)];
        // Test i's outcome as byte i (0 or 1), then eight bytes to one: in the product
        // below every bit of the eight lands at its own position and bit k of the top
        // byte is byte k.
        let mut bits = [0u8; DESCRIPTOR_BITS];
        for (b, pair) in bits.iter_mut().zip(offsets.chunks_exact(2)) {
            *b = u8::from(at(pair[0]) < at(pair[1]));
        }
        let mut out = [0u8; DESCRIPTOR_BYTES];
        for (byte, eight) in out.iter_mut().zip(bits.chunks_exact(8)) {
            let mut word = [0u8; 8];
            word.copy_from_slice(eight);
            *byte = (u64::from_le_bytes(word).wrapping_mul(0x0102_0408_1020_4080) >> 56) as u8;
        }
        Descriptor(out)
    }
}

/// [`Orb::run`] as a [`pulp::WithSimd`] operation.
struct Run<'a> {
    orb: &'a Orb,
    img: &'a GrayImage,
    describe: bool,
}

impl pulp::WithSimd for Run<'_> {
    type Output = (Vec<Keypoint>, Vec<Descriptor>);

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Self::Output {
        self.orb.run_impl(self.img, self.describe)
    }
}

/// Keeps the `n` largest items under `key` (a total order), sorted best first.
fn retain_best<T, K: Ord>(v: &mut Vec<T>, n: usize, key: impl Fn(&T) -> K) {
    let cmp = |a: &T, b: &T| key(b).cmp(&key(a));
    if v.len() > n && n > 0 {
        v.select_nth_unstable_by(n - 1, cmp);
        v.truncate(n);
    }
    v.sort_unstable_by(cmp);
}

/// The Harris response `det M - k tr(M)^2` of the 7x7 block around `(x, y)`, with 3x3 Sobel
/// gradients scaled as OpenCV's ORB does. Precondition: the block plus one pixel is inside.
#[inline(always)]
fn harris(img: &Plane, x: usize, y: usize, k: f32) -> f32 {
    let w = img.width;
    let d = &img.data;
    let (mut a, mut b, mut c) = (0i64, 0i64, 0i64);
    for yy in y - 3..=y + 3 {
        let r0 = &d[(yy - 1) * w..yy * w];
        let r1 = &d[yy * w..(yy + 1) * w];
        let r2 = &d[(yy + 1) * w..(yy + 2) * w];
        for xx in x - 3..=x + 3 {
            let p = |r: &[u8], i: usize| i32::from(r[i]);
            let ix = (p(r1, xx + 1) - p(r1, xx - 1)) * 2
                + (p(r0, xx + 1) - p(r0, xx - 1))
                + (p(r2, xx + 1) - p(r2, xx - 1));
            let iy = (p(r2, xx) - p(r0, xx)) * 2
                + (p(r2, xx - 1) - p(r0, xx - 1))
                + (p(r2, xx + 1) - p(r0, xx + 1));
            a += i64::from(ix * ix);
            b += i64::from(iy * iy);
            c += i64::from(ix * iy);
        }
    }
    let scale = 1.0 / (4.0 * 7.0 * 255.0);
    let s4 = scale * scale * scale * scale;
    let (a, b, c) = (a as f64, b as f64, c as f64);
    ((a * b - c * c - f64::from(k) * (a + b) * (a + b)) * s4) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic as testimg;

    #[test]
    fn defaults_match_opencv_and_validate() {
        let p = OrbParams::default();
        assert_eq!(
            (
                p.max_features,
                p.n_levels,
                p.edge_threshold_px,
                p.fast_threshold
            ),
            (500, 8, 31, 20)
        );
        assert!(p.validate().is_ok());
        let orb = Orb::new(p).unwrap();
        let b = orb.level_budgets();
        assert_eq!(b.iter().sum::<usize>(), 500);
        assert_eq!(b[0], 109); // 500 * (1 - 1/1.2) / (1 - 1.2^-8), rounded
        assert!(b.windows(2).all(|w| w[0] >= w[1]));
    }

    #[test]
    fn bad_params_are_refused() {
        for p in [
            OrbParams {
                max_features: 0,
                ..Default::default()
            },
            OrbParams {
                scale_factor: 1.0,
                ..Default::default()
            },
            OrbParams {
                scale_factor: f32::NAN,
                ..Default::default()
            },
            OrbParams {
                n_levels: 0,
                ..Default::default()
            },
            OrbParams {
                patch_size_px: 30,
                ..Default::default()
            },
            OrbParams {
                edge_threshold_px: 10,
                ..Default::default()
            },
            OrbParams {
                fast_threshold: 0,
                ..Default::default()
            },
            OrbParams {
                harris_k: -1.0,
                ..Default::default()
            },
        ] {
            assert!(matches!(Orb::new(p), Err(Error::InvalidParameter { .. })));
        }
    }

    #[test]
    fn hex_round_trip_and_hamming() {
        let mut a = Descriptor([0u8; 32]);
        let b = Descriptor([0xffu8; 32]);
        assert_eq!(a.hamming(&b), 256);
        a.0[3] = 0b1010_0000;
        assert_eq!(a.hamming(&Descriptor([0; 32])), 2);
        assert!(a.bit(29) && a.bit(31) && !a.bit(30) && !a.bit(1000));
        assert_eq!(Descriptor::from_hex(&a.to_hex()).unwrap(), a);
        assert!(Descriptor::from_hex("zz").is_err());
        assert!(Descriptor::from_hex(&"g".repeat(64)).is_err());
    }

    #[test]
    fn describing_at_a_level0_keypoint_gives_its_descriptor() {
        let img = testimg::texture(320, 240, 7);
        let orb = Orb::new(OrbParams::default()).unwrap();
        let (k, d) = orb.detect_and_describe(&img).unwrap();
        let level0: Vec<usize> = (0..k.len()).filter(|&i| k[i].octave == 0).collect();
        assert!(level0.len() > 20);
        let at: Vec<[f32; 2]> = level0.iter().map(|&i| [k[i].x, k[i].y]).collect();
        let got = orb.describe_at(&img, &at).unwrap();
        for (&i, g) in level0.iter().zip(&got) {
            assert_eq!(*g, d[i], "keypoint {i}");
        }
        // Near a border: described at the nearest admissible position, not refused.
        let edge = orb.describe_at(&img, &[[0.0, 0.0], [31.0, 31.0]]).unwrap();
        assert_eq!(edge[0], edge[1]);
        assert!(orb.describe_at(&img, &[[f32::NAN, 3.0]]).is_err());
        assert!(
            orb.describe_at(&GrayImage::new(40, 40), &[[20.0, 20.0]])
                .is_err()
        );
    }

    #[test]
    fn textured_image_gives_the_budget_deterministically() {
        let img = testimg::texture(640, 480, 5);
        let orb = Orb::new(OrbParams::default()).unwrap();
        let (k1, d1) = orb.detect_and_describe(&img).unwrap();
        let (k2, d2) = orb.detect_and_describe(&img).unwrap();
        assert_eq!(k1, k2);
        assert_eq!(d1, d2);
        assert_eq!(k1.len(), d1.len());
        assert!(k1.len() > 400 && k1.len() <= 500, "{}", k1.len());
        for k in &k1 {
            assert!(k.x >= 31.0 && k.y >= 31.0 && k.x < 640.0 - 31.0 && k.y < 480.0 - 31.0);
            assert!((0.0..std::f32::consts::TAU).contains(&k.angle_rad));
            assert!(k.response.is_finite() && k.size_px >= 31.0);
        }
        assert!(k1.iter().any(|k| k.octave > 2));
        assert_eq!(orb.detect(&img).unwrap(), k1);
    }

    #[test]
    fn orientation_follows_a_brightness_gradient() {
        // A blob brighter to the right of the keypoint points along +x; rotating the
        // image by 90 degrees turns the angle by 90 degrees.
        let orb = Orb::new(OrbParams::default()).unwrap();
        let mut data = vec![0u8; 64 * 64];
        for y in 0..64 {
            for x in 0..64 {
                data[y * 64 + x] = (x * 4).min(255) as u8;
            }
        }
        let p = Plane::new(64, 64, data.clone());
        let a = orb.ic_angle(&p, 32, 32);
        assert!(a.min(std::f32::consts::TAU - a) < 1e-3, "{a}");
        let mut rot = vec![0u8; 64 * 64];
        for y in 0..64 {
            for x in 0..64 {
                rot[y * 64 + x] = data[x * 64 + y]; // brightness now grows with y
            }
        }
        let a = orb.ic_angle(&Plane::new(64, 64, rot), 32, 32);
        assert!((a - std::f32::consts::FRAC_PI_2).abs() < 1e-3, "{a}");
    }

    #[test]
    fn rotated_image_gives_matching_descriptors() {
        // Rotating the image by 90 degrees maps keypoints exactly; steered BRIEF should
        // give nearly the same bits for corresponding keypoints.
        let img = testimg::texture(320, 320, 9);
        let rot = image::imageops::rotate90(&img);
        let orb = Orb::new(OrbParams {
            n_levels: 1,
            ..Default::default()
        })
        .unwrap();
        let (k1, d1) = orb.detect_and_describe(&img).unwrap();
        let (k2, d2) = orb.detect_and_describe(&rot).unwrap();
        let mut close = 0;
        let mut total = 0;
        for (k, d) in k1.iter().zip(&d1) {
            // rotate90 (clockwise): (x, y) -> (h - 1 - y, x)
            let (ex, ey) = (319.0 - k.y, k.x);
            if let Some((j, _)) = k2
                .iter()
                .enumerate()
                .find(|(_, q)| (q.x - ex).abs() < 0.5 && (q.y - ey).abs() < 0.5)
            {
                total += 1;
                if d.hamming(&d2[j]) < 40 {
                    close += 1;
                }
            }
        }
        assert!(total > 50, "{total}");
        assert!(close as f64 > 0.8 * total as f64, "{close}/{total}");
    }

    #[test]
    fn degenerate_images() {
        let orb = Orb::new(OrbParams::default()).unwrap();
        assert!(orb.detect_and_describe(&GrayImage::new(0, 0)).is_err());
        let (k, d) = orb.detect_and_describe(&GrayImage::new(1, 1)).unwrap();
        assert!(k.is_empty() && d.is_empty());
        let (k, _) = orb.detect_and_describe(&GrayImage::new(50, 50)).unwrap();
        assert!(k.is_empty());
        let (k, _) = orb
            .detect_and_describe(&GrayImage::from_pixel(640, 480, image::Luma([90])))
            .unwrap();
        assert!(k.is_empty());
        assert!(matches!(
            orb.detect(&GrayImage::new(10000, 10)),
            Err(Error::ImageTooLarge { .. })
        ));
    }
}
