//! Line segments by an LSD-style detector (Grompone von Gioi, Jakubowicz, Morel & Randall,
//! "LSD: a fast line segment detector with a false detection control", IEEE PAMI 2010;
//! IPOL 2012), with subpixel endpoints.
//!
//! Steps: Gaussian down-scaling (x0.8, sigma = 0.6 / 0.8), 2x2 gradients and level-line
//! angles, pixels with gradient norm below `quant / sin(tau)` discarded, seeds taken in
//! decreasing gradient order (1024 bins), region growing over 8-neighbours whose
//! level-line angle is within `tau` of the region's, a rectangle fitted to each region
//! (gradient-weighted centroid and principal axis of the inertia matrix), and the
//! a-contrario validation: the rectangle is kept when its number of false alarms
//! `NFA = (N M)^(5/2) 11 * B(n, k, p)` is at most `10^(-log_eps)` (`n` pixels in the
//! rectangle, `k` of them aligned within `p = tau / pi`). With the default `log_eps = 0`
//! a white-noise image yields on average at most one false segment (that is the
//! documented false-alarm rate). Where the aligned density of the rectangle is below
//! `density_threshold`, the region is shrunk around its seed, as in LSD's refinement; LSD's
//! final "rectangle improvement" search is not done, so a few weak segments that LSD
//! would rescue are rejected.
//!
//! Endpoint convention: pixel centres at integer coordinates of the input image.

use crate::error::{Error, Result};
use crate::gray::check_size;
use image::GrayImage;
use serde::{Deserialize, Serialize};

/// Segment detector settings; `Default` gives LSD's published defaults plus a length
/// floor and a cap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LsdParams {
    /// Down-scaling factor applied first (default 0.8, range (0, 1]).
    pub scale: f32,
    /// Gaussian sigma is `sigma_scale / scale` (default 0.6, range (0, 5]).
    pub sigma_scale: f32,
    /// Bound on the gradient quantisation error in grey levels (default 2, > 0).
    pub quant: f32,
    /// Angle tolerance `tau` in radians (default 22.5 degrees, range (0, pi/2)).
    pub angle_tolerance_rad: f32,
    /// Detection threshold `-log10(NFA)` must exceed (default 0, i.e. NFA <= 1).
    pub log_eps: f32,
    /// Minimal share of aligned points in a rectangle (default 0.7, range (0, 1]).
    pub density_threshold: f32,
    /// Segments shorter than this (input pixels) are dropped (default 10, >= 0).
    pub min_length_px: f32,
    /// At most this many segments, longest first (default 200, >= 1).
    pub max_segments: usize,
}

impl Default for LsdParams {
    fn default() -> Self {
        Self {
            scale: 0.8,
            sigma_scale: 0.6,
            quant: 2.0,
            angle_tolerance_rad: 22.5f32.to_radians(),
            log_eps: 0.0,
            density_threshold: 0.7,
            min_length_px: 10.0,
            max_segments: 200,
        }
    }
}

impl LsdParams {
    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |field: &'static str, reason: String| Err(Error::InvalidParameter { field, reason });
        if !(self.scale > 0.0 && self.scale <= 1.0) {
            return bad("scale", format!("{} not in (0, 1]", self.scale));
        }
        if !(self.sigma_scale > 0.0 && self.sigma_scale <= 5.0) {
            return bad("sigma_scale", format!("{} not in (0, 5]", self.sigma_scale));
        }
        if !(self.quant > 0.0 && self.quant.is_finite()) {
            return bad("quant", format!("{} is not positive", self.quant));
        }
        if !(self.angle_tolerance_rad > 0.0
            && self.angle_tolerance_rad < std::f32::consts::FRAC_PI_2)
        {
            return bad(
                "angle_tolerance_rad",
                format!("{} not in (0, pi/2)", self.angle_tolerance_rad),
            );
        }
        if !self.log_eps.is_finite() {
            return bad("log_eps", format!("{} is not finite", self.log_eps));
        }
        if !(self.density_threshold > 0.0 && self.density_threshold <= 1.0) {
            return bad(
                "density_threshold",
                format!("{} not in (0, 1]", self.density_threshold),
            );
        }
        if !(self.min_length_px >= 0.0 && self.min_length_px.is_finite()) {
            return bad(
                "min_length_px",
                format!("{} is not a non-negative length", self.min_length_px),
            );
        }
        if self.max_segments == 0 {
            return bad("max_segments", "must be at least 1".to_string());
        }
        Ok(())
    }
}

/// A detected segment from `(x0, y0)` to `(x1, y1)` in input-image pixels. The direction
/// `p0 -> p1` keeps the brighter side on the left (image y grows downwards).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// First endpoint, column.
    pub x0: f32,
    /// First endpoint, row.
    pub y0: f32,
    /// Second endpoint, column.
    pub x1: f32,
    /// Second endpoint, row.
    pub y1: f32,
    /// Width of the fitted rectangle in input pixels.
    pub width_px: f32,
    /// `-log10(NFA)`: larger is more significant.
    pub significance: f32,
}

impl Segment {
    /// Euclidean length in pixels.
    pub fn length_px(&self) -> f32 {
        (self.x1 - self.x0).hypot(self.y1 - self.y0)
    }
}

/// The LSD-style detector.
#[derive(Debug, Clone)]
pub struct LineDetector {
    params: LsdParams,
}

const NOTDEF: f32 = -1024.0;

/// A fitted rectangle in scaled-image coordinates.
#[derive(Debug, Clone, Copy)]
struct Rect {
    x1: f64,
    y1: f64,
    x2: f64,
    y2: f64,
    width: f64,
    theta: f64,
    dx: f64,
    dy: f64,
}

impl LineDetector {
    /// Validates the parameters.
    pub fn new(params: LsdParams) -> Result<Self> {
        params.validate()?;
        Ok(Self { params })
    }

    /// The parameters in use.
    pub fn params(&self) -> &LsdParams {
        &self.params
    }

    /// Detects segments, longest first, at most `max_segments`.
    ///
    /// # Errors
    /// Size limits as [`check_size`]. Images smaller than 3x3 and constant images give
    /// no segments.
    pub fn detect(&self, img: &GrayImage) -> Result<Vec<Segment>> {
        let (w0, h0) = img.dimensions();
        check_size(w0, h0)?;
        let p = &self.params;
        let scale = f64::from(p.scale);
        let (data, w, h) = scaled(img, scale, f64::from(p.sigma_scale));
        if w < 3 || h < 3 {
            return Ok(Vec::new());
        }
        let tau = f64::from(p.angle_tolerance_rad);
        let prob = tau / std::f64::consts::PI;
        let rho = f64::from(p.quant) / tau.sin();
        // Gradient with the 2x2 mask; angles of the level line.
        let mut angles = vec![NOTDEF; w * h];
        let mut mags = vec![0f32; w * h];
        let mut max_mag = 0f32;
        // Row by row: the norms in one loop the compiler vectorises, then the angles (a
        // libm call each) only where the norm passes the threshold.
        let mut gxs = vec![0f32; w];
        let mut gys = vec![0f32; w];
        for y in 0..h - 1 {
            let (top, bot) = (&data[y * w..(y + 1) * w], &data[(y + 1) * w..(y + 2) * w]);
            let row_mags = &mut mags[y * w..y * w + w - 1];
            let cells = top.iter().zip(&top[1..]).zip(bot.iter().zip(&bot[1..]));
            let out = row_mags.iter_mut().zip(gxs.iter_mut().zip(gys.iter_mut()));
            for ((m, (gx, gy)), ((&a, &b), (&c, &d))) in out.zip(cells) {
                let com1 = d - a;
                let com2 = b - c;
                *gx = com1 + com2;
                *gy = com1 - com2;
                *m = ((*gx * *gx + *gy * *gy) / 4.0).sqrt();
            }
            let row_angles = &mut angles[y * w..y * w + w - 1];
            for ((ang, &m), (&gx, &gy)) in row_angles
                .iter_mut()
                .zip(&*row_mags)
                .zip(gxs.iter().zip(&gys))
            {
                if f64::from(m) > rho {
                    *ang = gx.atan2(-gy);
                    max_mag = max_mag.max(m);
                }
            }
        }
        // Pseudo-ordering: 1024 bins of gradient norm, strongest first.
        let n_bins = 1024usize;
        // A counting sort: `order` lists the pixels bin by bin, each bin in pixel order.
        let mut bin_of = vec![u16::MAX; w * h];
        let mut starts = vec![0usize; n_bins + 1];
        if max_mag > 0.0 {
            for ((b, &a), &m) in bin_of.iter_mut().zip(&angles).zip(&mags) {
                if a != NOTDEF {
                    let k = ((f64::from(m) / f64::from(max_mag)) * n_bins as f64) as usize;
                    let k = k.min(n_bins - 1);
                    *b = k as u16;
                    starts[k + 1] += 1;
                }
            }
        }
        for k in 0..n_bins {
            starts[k + 1] += starts[k];
        }
        let mut order = vec![0u32; starts[n_bins]];
        let mut fill = starts.clone();
        for (i, &b) in bin_of.iter().enumerate() {
            if b != u16::MAX {
                order[fill[usize::from(b)]] = i as u32;
                fill[usize::from(b)] += 1;
            }
        }
        let log_nt = 5.0 * ((w as f64).log10() + (h as f64).log10()) / 2.0 + 11f64.log10();
        let min_reg = (-log_nt / prob.log10()).ceil() as usize;
        // Pixels without a level-line angle never join a region: mark them used up front.
        let mut used: Vec<bool> = angles.iter().map(|&a| a == NOTDEF).collect();
        let mut region: Vec<u32> = Vec::new();
        let mut segments = Vec::new();
        for k in (0..n_bins).rev() {
            for &seed in &order[starts[k]..starts[k + 1]] {
                let seed = seed as usize;
                if used[seed] {
                    continue;
                }
                let reg_angle = grow(seed, &angles, w, h, tau, &mut used, &mut region);
                if region.len() < min_reg {
                    continue;
                }
                let Some(mut rect) = fit_rect(&region, &mags, &angles, w, reg_angle, tau) else {
                    continue;
                };
                // Refinement: shrink the region around the seed until dense enough.
                let mut tries = 0;
                // Pixel and aligned counts of the current rectangle: its density, and, for
                // the final one, its NFA (one scan per rectangle).
                let mut counts = rect_counts(&rect, &angles, w, h, tau);
                while density(counts) < f64::from(p.density_threshold) {
                    tries += 1;
                    if tries > 8
                        || !shrink(&mut region, seed, w, &mut used)
                        || region.len() < min_reg
                    {
                        rect.width = -1.0;
                        break;
                    }
                    match fit_rect(&region, &mags, &angles, w, reg_angle, tau) {
                        Some(r) => {
                            rect = r;
                            counts = rect_counts(&rect, &angles, w, h, tau);
                        }
                        None => {
                            rect.width = -1.0;
                            break;
                        }
                    }
                }
                if rect.width < 0.0 {
                    continue;
                }
                let significance = -(log_nt + log10_binomial_tail(counts.0, counts.1, prob));
                if significance <= f64::from(p.log_eps) {
                    continue;
                }
                let to_input = |v: f64| (v / scale) as f32;
                let s = Segment {
                    x0: to_input(rect.x1 + 0.5),
                    y0: to_input(rect.y1 + 0.5),
                    x1: to_input(rect.x2 + 0.5),
                    y1: to_input(rect.y2 + 0.5),
                    width_px: to_input(rect.width),
                    significance: significance as f32,
                };
                if s.length_px() >= p.min_length_px && s.length_px().is_finite() {
                    segments.push(s);
                }
            }
        }
        segments.sort_by(|a, b| {
            b.length_px()
                .total_cmp(&a.length_px())
                .then(a.y0.total_cmp(&b.y0))
                .then(a.x0.total_cmp(&b.x0))
        });
        segments.truncate(p.max_segments);
        Ok(segments)
    }
}

/// Gaussian blur (sigma = `sigma_scale / scale`, separable, clamped border) then
/// sampling at `x / scale`, as LSD's Gaussian sub-sampler. Returns the float image.
fn scaled(img: &GrayImage, scale: f64, sigma_scale: f64) -> (Vec<f32>, usize, usize) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let src: Vec<f32> = img.as_raw().iter().map(|&v| f32::from(v)).collect();
    if scale >= 1.0 {
        return (src, w, h);
    }
    let sigma = sigma_scale / scale;
    let r = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f32> = {
        let k: Vec<f64> = (-r..=r)
            .map(|i| (-((i * i) as f64) / (2.0 * sigma * sigma)).exp())
            .collect();
        let s: f64 = k.iter().sum();
        k.iter().map(|v| (v / s) as f32).collect()
    };
    // Both passes add the taps in kernel order to a zero start, exactly as a per-pixel
    // loop with clamped reads would; written tap by tap over whole rows (horizontal: over a
    // row padded with `r` copies of its end pixels each side) so the loops vectorise.
    let taps = kernel.len();
    let mut tmp = vec![0f32; w * h];
    let mut padded = vec![0f32; w + taps - 1];
    let ru = r as usize;
    for (row, dst) in src.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
        padded[..ru].fill(row[0]);
        padded[ru..ru + w].copy_from_slice(row);
        padded[ru + w..].fill(row[w - 1]);
        for (t, &kv) in kernel.iter().enumerate() {
            for (d, &v) in dst.iter_mut().zip(&padded[t..t + w]) {
                *d += kv * v;
            }
        }
    }
    let mut blurred = vec![0f32; w * h];
    for (y, dst) in blurred.chunks_exact_mut(w).enumerate() {
        for (t, &kv) in kernel.iter().enumerate() {
            let sy = (y as isize + t as isize - r).clamp(0, h as isize - 1) as usize;
            for (d, &v) in dst.iter_mut().zip(&tmp[sy * w..(sy + 1) * w]) {
                *d += kv * v;
            }
        }
    }
    let nw = ((w as f64) * scale).ceil() as usize;
    let nh = ((h as f64) * scale).ceil() as usize;
    let mut out = vec![0f32; nw * nh];
    // Column taps once: left and right source column and the right weight.
    let cols: Vec<(usize, usize, f32)> = (0..nw)
        .map(|x| {
            let sx = (x as f64 / scale).min((w - 1) as f64);
            let x0 = sx.floor() as usize;
            (x0, (x0 + 1).min(w - 1), (sx - x0 as f64) as f32)
        })
        .collect();
    for y in 0..nh {
        let sy = (y as f64 / scale).min((h - 1) as f64);
        let y0 = sy.floor() as usize;
        let y1 = (y0 + 1).min(h - 1);
        let fy = (sy - y0 as f64) as f32;
        for (x, &(x0, x1, fx)) in cols.iter().enumerate() {
            let top = blurred[y0 * w + x0] * (1.0 - fx) + blurred[y0 * w + x1] * fx;
            let bot = blurred[y1 * w + x0] * (1.0 - fx) + blurred[y1 * w + x1] * fx;
            out[y * nw + x] = top * (1.0 - fy) + bot * fy;
        }
    }
    (out, nw, nh)
}

/// Absolute angle difference folded into `[0, pi]`.
#[inline]
fn angle_diff(a: f64, b: f64) -> f64 {
    // Inputs are within [-pi, 2 pi], so one subtraction replaces a floating modulo.
    let mut d = (a - b).abs();
    while d > std::f64::consts::TAU {
        d -= std::f64::consts::TAU;
    }
    if d > std::f64::consts::PI {
        d = std::f64::consts::TAU - d;
    }
    d
}

/// A region pixel: column in the low 16 bits, row in the high 16 (sides are at most
/// `MAX_IMAGE_SIDE` = 8192), so region loops need no division by the width.
#[inline]
fn pack(x: usize, y: usize) -> u32 {
    ((y << 16) | x) as u32
}

/// The column and row of a packed region pixel.
#[inline]
fn unpack(p: u32) -> (usize, usize) {
    ((p & 0xffff) as usize, (p >> 16) as usize)
}

/// Region growing from `seed`; returns the region's mean angle. Marks pixels used.
fn grow(
    seed: usize,
    angles: &[f32],
    w: usize,
    h: usize,
    tau: f64,
    used: &mut [bool],
    region: &mut Vec<u32>,
) -> f64 {
    region.clear();
    region.push(pack(seed % w, seed / w));
    used[seed] = true;
    let a0 = f64::from(angles[seed]);
    let (mut sx, mut sy) = (a0.cos(), a0.sin());
    let mut reg_angle = a0;
    let mut i = 0;
    // `used` is also set where the angle is undefined (see `detect`), so one test screens a
    // neighbour. Neighbours in row-major order, as LSD visits them.
    let mut visit = |q: usize, x: usize, y: usize, region: &mut Vec<u32>| {
        if used[q] {
            return;
        }
        let a = f64::from(angles[q]);
        if angle_diff(a, reg_angle) < tau {
            used[q] = true;
            region.push(pack(x, y));
            sx += a.cos();
            sy += a.sin();
            reg_angle = sy.atan2(sx);
        }
    };
    while i < region.len() {
        let (px, py) = unpack(region[i]);
        if px > 0 && py > 0 && px + 1 < w && py + 1 < h {
            let p = py * w + px;
            for (q, x, y) in [
                (p - w - 1, px - 1, py - 1),
                (p - w, px, py - 1),
                (p - w + 1, px + 1, py - 1),
                (p - 1, px - 1, py),
                (p + 1, px + 1, py),
                (p + w - 1, px - 1, py + 1),
                (p + w, px, py + 1),
                (p + w + 1, px + 1, py + 1),
            ] {
                visit(q, x, y, region);
            }
        } else {
            let (px, py) = (px as isize, py as isize);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (x, y) = (px + dx, py + dy);
                    if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
                        continue;
                    }
                    let (x, y) = (x as usize, y as usize);
                    visit(y * w + x, x, y, region);
                }
            }
        }
        i += 1;
    }
    reg_angle
}

/// The rectangle approximating a region (LSD `region2rect`).
fn fit_rect(
    region: &[u32],
    mags: &[f32],
    _angles: &[f32],
    w: usize,
    reg_angle: f64,
    tau: f64,
) -> Option<Rect> {
    let (mut sum, mut cx, mut cy) = (0f64, 0f64, 0f64);
    for &p in region {
        let (x, y) = unpack(p);
        let m = f64::from(mags[y * w + x]);
        cx += x as f64 * m;
        cy += y as f64 * m;
        sum += m;
    }
    if sum <= 0.0 {
        return None;
    }
    cx /= sum;
    cy /= sum;
    let (mut ixx, mut iyy, mut ixy) = (0f64, 0f64, 0f64);
    for &p in region {
        let (x, y) = unpack(p);
        let m = f64::from(mags[y * w + x]);
        let (dx, dy) = (x as f64 - cx, y as f64 - cy);
        ixx += dy * dy * m;
        iyy += dx * dx * m;
        ixy -= dx * dy * m;
    }
    ixx /= sum;
    iyy /= sum;
    ixy /= sum;
    // Smallest eigenvalue's eigenvector gives the main direction.
    let lambda = 0.5 * (ixx + iyy - ((ixx - iyy) * (ixx - iyy) + 4.0 * ixy * ixy).sqrt());
    let mut theta = if ixx.abs() > iyy.abs() {
        (lambda - ixx).atan2(ixy)
    } else {
        ixy.atan2(lambda - iyy)
    };
    if angle_diff(theta, reg_angle) > tau {
        theta += std::f64::consts::PI;
    }
    let (dx, dy) = (theta.cos(), theta.sin());
    let (mut l_min, mut l_max, mut w_min, mut w_max) = (0f64, 0f64, 0f64, 0f64);
    for &p in region {
        let (x, y) = unpack(p);
        let (ox, oy) = (x as f64 - cx, y as f64 - cy);
        let l = ox * dx + oy * dy;
        let wv = -ox * dy + oy * dx;
        l_min = l_min.min(l);
        l_max = l_max.max(l);
        w_min = w_min.min(wv);
        w_max = w_max.max(wv);
    }
    // Region pixels are squares: their centres lie half a pixel inside the region's ends.
    l_min -= 0.5;
    l_max += 0.5;
    let width = (w_max - w_min).max(1.0);
    Some(Rect {
        x1: cx + l_min * dx,
        y1: cy + l_min * dy,
        x2: cx + l_max * dx,
        y2: cy + l_max * dy,
        width,
        theta,
        dx,
        dy,
    })
}

/// Calls `f(aligned)` for every pixel whose centre lies in the rectangle: row by row, the
/// column interval is the intersection of the two slabs `|l| <= L` and `|w| <= W`.
fn for_each_in_rect(
    r: &Rect,
    angles: &[f32],
    w: usize,
    h: usize,
    tau: f64,
    mut f: impl FnMut(bool),
) {
    let half_w = r.width / 2.0;
    let (mx, my) = ((r.x1 + r.x2) / 2.0, (r.y1 + r.y2) / 2.0);
    let half_l = (r.x2 - r.x1).hypot(r.y2 - r.y1) / 2.0 + 0.5;
    let ext = half_l + half_w + 1.0;
    let y_lo = (my - ext).floor().max(0.0) as usize;
    let y_hi = ((my + ext).ceil().max(0.0) as usize).min(h - 1);
    // Slab |a * ox + b * oy| <= m as an interval of ox for fixed oy.
    let slab = |a: f64, b: f64, m: f64, oy: f64| -> Option<(f64, f64)> {
        if a.abs() < 1e-12 {
            return ((b * oy).abs() <= m).then_some((f64::NEG_INFINITY, f64::INFINITY));
        }
        let (p, q) = ((-m - b * oy) / a, (m - b * oy) / a);
        Some((p.min(q), p.max(q)))
    };
    for y in y_lo..=y_hi {
        let oy = y as f64 - my;
        let (Some(i1), Some(i2)) = (slab(r.dx, r.dy, half_l, oy), slab(-r.dy, r.dx, half_w, oy))
        else {
            continue;
        };
        let lo = (i1.0.max(i2.0) + mx).ceil().max(0.0);
        let hi = (i1.1.min(i2.1) + mx).floor().min((w - 1) as f64);
        if hi < lo {
            continue;
        }
        for x in lo as usize..=hi as usize {
            let a = angles[y * w + x];
            let aligned = a != NOTDEF && angle_diff(f64::from(a), r.theta) < tau;
            f(aligned);
        }
    }
}

/// The number of pixels in the rectangle and of those aligned with it (the `n` and `k` of
/// LSD's `rect_nfa`).
fn rect_counts(r: &Rect, angles: &[f32], w: usize, h: usize, tau: f64) -> (u64, u64) {
    let (mut n, mut k) = (0u64, 0u64);
    for_each_in_rect(r, angles, w, h, tau, |a| {
        n += 1;
        k += u64::from(a);
    });
    (n, k)
}

/// Share of aligned pixels among the rectangle's pixels, from [`rect_counts`].
fn density((n, k): (u64, u64)) -> f64 {
    if n == 0 { 0.0 } else { k as f64 / n as f64 }
}

/// Drops the region points farthest from the seed (radius x0.75). False when nothing left.
fn shrink(region: &mut Vec<u32>, seed: usize, w: usize, used: &mut [bool]) -> bool {
    let (sx, sy) = ((seed % w) as f64, (seed / w) as f64);
    let dist2 = |p: u32| {
        let (x, y) = unpack(p);
        let (dx, dy) = (x as f64 - sx, y as f64 - sy);
        dx * dx + dy * dy
    };
    // Radius x0.75, i.e. squared radius x0.5625.
    let rad2 = region.iter().map(|&p| dist2(p)).fold(0.0, f64::max) * 0.5625;
    if rad2 < 1.0 {
        return false;
    }
    region.retain(|&p| {
        let keep = dist2(p) <= rad2;
        if !keep {
            let (x, y) = unpack(p);
            used[y * w + x] = false;
        }
        keep
    });
    !region.is_empty()
}

/// `log10 sum_{i=k}^{n} C(n, i) p^i (1 - p)^(n - i)`.
pub(crate) fn log10_binomial_tail(n: u64, k: u64, p: f64) -> f64 {
    if k == 0 {
        return 0.0;
    }
    if k > n {
        return f64::NEG_INFINITY;
    }
    let (nf, kf) = (n as f64, k as f64);
    let ln_term = libm::lgamma(nf + 1.0) - libm::lgamma(kf + 1.0) - libm::lgamma(nf - kf + 1.0)
        + kf * p.ln()
        + (nf - kf) * (1.0 - p).ln();
    // Sum the tail relative to its first term.
    let mut rel = 1.0;
    let mut term = 1.0;
    let mut i = kf;
    while i < nf {
        term *= (nf - i) / (i + 1.0) * p / (1.0 - p);
        rel += term;
        if term < rel * 1e-12 {
            break;
        }
        i += 1.0;
    }
    (ln_term + rel.ln()) / std::f64::consts::LN_10
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic;

    fn dist_point_segment(px: f32, py: f32, s: &Segment) -> f32 {
        let (dx, dy) = (s.x1 - s.x0, s.y1 - s.y0);
        let t = (((px - s.x0) * dx + (py - s.y0) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
        (px - s.x0 - t * dx).hypot(py - s.y0 - t * dy)
    }

    #[test]
    fn binomial_tail_matches_direct_sums() {
        // P(X >= 3), X ~ B(5, 0.5) = 0.5.
        assert!((log10_binomial_tail(5, 3, 0.5) - 0.5f64.log10()).abs() < 1e-12);
        assert_eq!(log10_binomial_tail(10, 0, 0.1), 0.0);
        let p: f64 = 0.125;
        assert!((log10_binomial_tail(4, 4, p) - 4.0 * p.log10()).abs() < 1e-12);
        assert!(log10_binomial_tail(3, 5, p).is_infinite());
    }

    #[test]
    fn polygon_edges_are_found_with_accurate_endpoints() {
        // A quadrilateral with non-axis-aligned edges at subpixel vertex positions.
        let verts = [
            (120.3f32, 90.7f32),
            (480.6, 130.2),
            (450.1, 380.9),
            (150.8, 340.4),
        ];
        let img = synthetic::polygon(640, 480, &verts, 200, 50);
        let det = LineDetector::new(LsdParams::default()).unwrap();
        let segs = det.detect(&img).unwrap();
        assert!(segs.len() >= 4, "{segs:?}");
        for e in 0..4 {
            let (a, b) = (verts[e], verts[(e + 1) % 4]);
            // The longest segment along this edge: both endpoints within 1.5 px of the
            // true vertices.
            let s = segs
                .iter()
                .filter(|s| {
                    dist_point_segment(
                        s.x0,
                        s.y0,
                        &Segment {
                            x0: a.0,
                            y0: a.1,
                            x1: b.0,
                            y1: b.1,
                            width_px: 0.0,
                            significance: 0.0,
                        },
                    ) < 1.5
                        && dist_point_segment(
                            s.x1,
                            s.y1,
                            &Segment {
                                x0: a.0,
                                y0: a.1,
                                x1: b.0,
                                y1: b.1,
                                width_px: 0.0,
                                significance: 0.0,
                            },
                        ) < 1.5
                })
                .max_by(|p, q| p.length_px().total_cmp(&q.length_px()))
                .unwrap_or_else(|| panic!("edge {e} not found in {segs:?}"));
            let ends = [(s.x0, s.y0), (s.x1, s.y1)];
            for v in [a, b] {
                let d = ends
                    .iter()
                    .map(|e| (e.0 - v.0).hypot(e.1 - v.1))
                    .fold(f32::MAX, f32::min);
                assert!(
                    d < 1.5,
                    "edge {e}: endpoint {d:.2} px from vertex {v:?}: {s:?}"
                );
            }
        }
        assert_eq!(det.detect(&img).unwrap(), segs, "deterministic");
    }

    #[test]
    fn pure_noise_gives_almost_nothing() {
        let det = LineDetector::new(LsdParams::default()).unwrap();
        let mut total = 0;
        for seed in 0..4 {
            total += det
                .detect(&synthetic::gaussian_noise(256, 256, 128.0, 30.0, seed))
                .unwrap()
                .len();
            total += det
                .detect(&synthetic::noise(256, 256, seed + 100))
                .unwrap()
                .len();
        }
        // NFA <= 1 bounds the mean number of false detections per image by 1.
        assert!(total <= 8, "{total} false segments on 8 noise images");
    }

    #[test]
    fn degenerate_images_and_params() {
        let det = LineDetector::new(LsdParams::default()).unwrap();
        assert!(det.detect(&GrayImage::new(1, 1)).unwrap().is_empty());
        assert!(
            det.detect(&GrayImage::from_pixel(100, 80, image::Luma([7])))
                .unwrap()
                .is_empty()
        );
        assert!(det.detect(&GrayImage::new(0, 4)).is_err());
        assert!(
            LineDetector::new(LsdParams {
                scale: 0.0,
                ..Default::default()
            })
            .is_err()
        );
        assert!(
            LineDetector::new(LsdParams {
                max_segments: 0,
                ..Default::default()
            })
            .is_err()
        );
        let capped = LineDetector::new(LsdParams {
            max_segments: 2,
            ..Default::default()
        })
        .unwrap();
        let segs = capped.detect(&synthetic::texture(320, 240, 4)).unwrap();
        assert_eq!(segs.len(), 2);
        assert!(segs[0].length_px() >= segs[1].length_px());
    }
}
