//! Pyramidal Lucas-Kanade point tracking (Lucas & Kanade 1981; Bouguet, "Pyramidal
//! implementation of the Lucas Kanade feature tracker", 2000) with a forward-backward
//! consistency check (Kalal, Mikolajczyk & Matas 2010). Used by the long/short-term tracker
//! (thesis 7.2.4), the hand-tracking baseline and frame-to-frame correspondence.
//!
//! Each point is tracked coarse to fine: at every level the translation of a square window
//! is refined by Gauss-Newton on the brightness-constancy residual, with Scharr gradients of
//! the previous frame (inverse-compositional form: the 2x2 normal matrix is built once per
//! level). A point is flagged lost — never left to drift — when it leaves the image, its
//! window has too little texture (smallest eigenvalue of the normal matrix), the
//! iteration diverges, the window no longer looks alike (mean absolute residual), or
//! tracking it back from the new frame does not return near where it started.
//!
//! Implementation, in the shape of OpenCV's `calcOpticalFlowPyrLK` (read for its choices,
//! not copied): 8-bit pyramid levels (5-tap binomial, halving, rounded), no stored
//! gradients — each window's template and its Scharr derivatives are made from a small
//! block of the previous level once per level; reads past the border reflect (reflect-101)
//! and derivatives there are zero, so the off-image part of a window weighs nothing; an
//! iteration stops when the update is under `epsilon_px` or when two updates cancel
//! (oscillation, stopped half-way back). Windows are flat arrays with a padded row stride,
//! every pass one contiguous loop, and the per-call loop runs under `pulp`'s runtime
//! instruction-set dispatch (AVX2 and FMA where the CPU has them, the baseline otherwise),
//! so no `unsafe` and no per-point allocation.

use crate::error::{Error, Result};
use crate::gray::check_size;
use image::GrayImage;
use serde::{Deserialize, Serialize};

/// Tracker settings. `Default` follows OpenCV's `calcOpticalFlowPyrLK` defaults where
/// they exist (21x21 window, 3 extra levels, 30 iterations, epsilon 0.01).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KltParams {
    /// Half side of the tracked window: the window is `(2r + 1)^2` (default 10, range 2..=50).
    pub window_radius_px: usize,
    /// Pyramid levels above full resolution (default 3, range 0..=8); displacements of up
    /// to about `window_radius_px * 2^max_level` pixels are recoverable.
    pub max_level: usize,
    /// Gauss-Newton iterations per level (default 30, range 1..=1000).
    pub max_iterations: usize,
    /// Stop iterating when the update is shorter than this (default 0.01 px, > 0).
    pub epsilon_px: f32,
    /// Smallest accepted eigenvalue of the normal matrix divided by the window area, **in
    /// OpenCV's scale** (`calcOpticalFlowPyrLK`'s `minEigThreshold`, default 1e-4, >= 0): the
    /// gradients are OpenCV's unnormalised Scharr derivatives of 8-bit intensities and the
    /// sums are divided by 2^20, i.e. [`OPENCV_EIGEN_SCALE`] times the eigenvalue of
    /// `[0, 1]` intensities with per-pixel gradients. A window failing it on a coarse level
    /// skips that level (the displacement carries over); only level 0 loses the point.
    pub min_eigenvalue: f32,
    /// Largest accepted forward-backward distance in pixels (default 1.0, > 0); `None`
    /// skips the backward pass.
    pub max_fb_error_px: Option<f32>,
    /// Largest accepted mean absolute intensity difference over the window, in grey
    /// levels (default 24, > 0).
    pub max_mean_residual: f32,
}

/// OpenCV's minimum-eigenvalue scale relative to ours (see [`KltParams::min_eigenvalue`]):
/// its Scharr derivatives are `32 * 255` times a per-pixel gradient of `[0, 1]` intensities
/// and its sums are scaled by `2^-20`, so `(32 * 255)^2 / 2^20 = 65025 / 1024`.
pub const OPENCV_EIGEN_SCALE: f32 = 65025.0 / 1024.0;

impl Default for KltParams {
    fn default() -> Self {
        Self {
            window_radius_px: 10,
            max_level: 3,
            max_iterations: 30,
            epsilon_px: 0.01,
            min_eigenvalue: 1e-4,
            max_fb_error_px: Some(1.0),
            max_mean_residual: 24.0,
        }
    }
}

impl KltParams {
    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |field: &'static str, reason: String| Err(Error::InvalidParameter { field, reason });
        if !(2..=50).contains(&self.window_radius_px) {
            return bad(
                "window_radius_px",
                format!("{} not in 2..=50", self.window_radius_px),
            );
        }
        if self.max_level > 8 {
            return bad("max_level", format!("{} not in 0..=8", self.max_level));
        }
        if !(1..=1000).contains(&self.max_iterations) {
            return bad(
                "max_iterations",
                format!("{} not in 1..=1000", self.max_iterations),
            );
        }
        if !(self.epsilon_px > 0.0 && self.epsilon_px.is_finite()) {
            return bad(
                "epsilon_px",
                format!("{} is not a positive number", self.epsilon_px),
            );
        }
        if !(self.min_eigenvalue >= 0.0 && self.min_eigenvalue.is_finite()) {
            return bad(
                "min_eigenvalue",
                format!("{} is not a non-negative number", self.min_eigenvalue),
            );
        }
        if let Some(fb) = self.max_fb_error_px
            && !(fb > 0.0 && fb.is_finite())
        {
            return bad("max_fb_error_px", format!("{fb} is not a positive number"));
        }
        if self.max_mean_residual.is_nan() || self.max_mean_residual <= 0.0 {
            return bad(
                "max_mean_residual",
                format!("{} is not positive", self.max_mean_residual),
            );
        }
        Ok(())
    }
}

/// What happened to one tracked point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum TrackStatus {
    /// Found in the new frame.
    Tracked,
    /// The start or end position is outside the image (or not finite).
    OutOfImage,
    /// The window has too little texture to fix a translation.
    LowTexture,
    /// The iteration produced a non-finite or runaway displacement.
    Diverged,
    /// The window in the new frame differs too much from the old one.
    LargeResidual,
    /// Tracking back from the new position misses the start by more than the threshold.
    ForwardBackward,
}

/// The result for one point: its new position (the last good one when lost) and status.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Track {
    /// New column in pixels (the old one when not [`TrackStatus::Tracked`]).
    pub x: f32,
    /// New row in pixels (the old one when not [`TrackStatus::Tracked`]).
    pub y: f32,
    /// Outcome.
    pub status: TrackStatus,
    /// Forward-backward distance in pixels (`NaN` when not computed).
    pub fb_error_px: f32,
    /// Mean absolute intensity difference over the window, grey levels (`NaN` if lost early).
    pub mean_residual: f32,
}

impl Track {
    /// Whether the point was found.
    pub fn is_tracked(&self) -> bool {
        self.status == TrackStatus::Tracked
    }
}

/// One pyramid level: 8-bit intensities, row-major.
#[derive(Debug, Clone)]
struct Level {
    width: usize,
    height: usize,
    data: Vec<u8>,
}

/// The pixel index read for index `i` of a line of `n` pixels: reflect-101
/// (`-1 -> 1`, `n -> n - 2`), repeated for offsets past a whole line.
#[inline(always)]
fn border(i: isize, n: usize) -> usize {
    let n = n as isize;
    if (0..n).contains(&i) {
        i as usize
    } else if n == 1 {
        0
    } else if i < 0 && i > -n {
        (-i) as usize
    } else if i >= n && i < 2 * n - 1 {
        (2 * n - 2 - i) as usize
    } else {
        let period = 2 * n - 2;
        let m = i.rem_euclid(period);
        (if m < n { m } else { period - m }) as usize
    }
}

/// The columns `lo..hi` of a `w`-wide block starting at `x0` that lie on a line of `n`
/// pixels (`lo == hi` when none do).
#[inline(always)]
fn on_line(x0: isize, w: usize, n: usize) -> (usize, usize) {
    let lo = (-x0).clamp(0, w as isize) as usize;
    let hi = (n as isize - x0).clamp(lo as isize, w as isize) as usize;
    (lo, hi)
}

impl Level {
    /// Copies the `w x h` block whose top-left pixel is `(x0, y0)` into `out` (row stride
    /// `w`) as floats, reading outside pixels by reflection ([`border`], OpenCV's default
    /// `BORDER_REFLECT_101`).
    #[inline(always)]
    fn patch(&self, x0: isize, y0: isize, w: usize, h: usize, out: &mut [f32]) {
        let (lo, hi) = on_line(x0, w, self.width);
        for (i, dst) in out.chunks_exact_mut(w).take(h).enumerate() {
            let y = border(y0 + i as isize, self.height);
            let row = &self.data[y * self.width..(y + 1) * self.width];
            if lo < hi {
                let src = &row[(x0 + lo as isize) as usize..(x0 + hi as isize) as usize];
                for (d, &s) in dst[lo..hi].iter_mut().zip(src) {
                    *d = f32::from(s);
                }
            }
            for j in (0..lo).chain(hi..w) {
                dst[j] = f32::from(row[border(x0 + j as isize, self.width)]);
            }
        }
    }

    /// The next level: 5-tap binomial `[1 4 6 4 1] / 16` in both directions with a
    /// replicated border, keeping every other pixel (Burt & Adelson 1983), rounded to 8 bits.
    #[inline(always)]
    fn half(&self) -> Level {
        let (pw, ph) = (self.width, self.height);
        let (nw, nh) = (pw.div_ceil(2), ph.div_ceil(2));
        let row = |y: isize| {
            let y = y.clamp(0, ph as isize - 1) as usize;
            &self.data[y * pw..(y + 1) * pw]
        };
        // Vertical pass over whole rows into `vert[2..pw + 2]`, whose two cells each side
        // replicate the border column; then the horizontal pass over pairs of columns. Sums
        // are at most 16 * 255 = 4080 (vertical) and 16 * 4080 + 128 = 65408 (horizontal,
        // rounded): both fit u16, so wrapping arithmetic never wraps.
        let mut vert = vec![0u16; 2 * nw + 4];
        let mut out = vec![0u8; nw * nh];
        for (y, dst) in out.chunks_exact_mut(nw).enumerate() {
            let c = 2 * y as isize;
            let (r0, r1, r2, r3, r4) = (row(c - 2), row(c - 1), row(c), row(c + 1), row(c + 2));
            let taps = r0.iter().zip(r4).zip(r1.iter().zip(r3)).zip(r2);
            for (v, (((&a, &e), (&b, &d)), &m)) in vert[2..pw + 2].iter_mut().zip(taps) {
                let outer = u16::from(a).wrapping_add(u16::from(e));
                let inner = u16::from(b).wrapping_add(u16::from(d));
                *v = outer
                    .wrapping_add(inner.wrapping_mul(4))
                    .wrapping_add(u16::from(m).wrapping_mul(6));
            }
            let (first, last) = (vert[2], vert[pw + 1]);
            vert[..2].fill(first);
            vert[pw + 2..].fill(last);
            // out[x] = v[2x-2] + 4 v[2x-1] + 6 v[2x] + 4 v[2x+1] + v[2x+2], where pair `x`
            // of `vert` holds v[2x-2] and v[2x-1].
            let (pairs, _) = vert.as_chunks::<2>();
            let taps = pairs.iter().zip(&pairs[1..]).zip(&pairs[2..]);
            for (d, ((p0, p1), p2)) in dst.iter_mut().zip(taps) {
                let s = p0[0]
                    .wrapping_add(p2[0])
                    .wrapping_add(p0[1].wrapping_add(p1[1]).wrapping_mul(4))
                    .wrapping_add(p1[0].wrapping_mul(6))
                    .wrapping_add(128);
                *d = (s >> 8) as u8;
            }
        }
        Level {
            width: nw,
            height: nh,
            data: out,
        }
    }
}

/// An image pyramid prepared for tracking; build once per frame, use as both the "next"
/// frame of one step and the "previous" frame of the following step.
#[derive(Debug, Clone)]
pub struct KltPyramid {
    levels: Vec<Level>,
}

impl KltPyramid {
    /// Builds up to `max_level` halvings (5-tap binomial filter, then every other pixel,
    /// 8-bit levels as OpenCV's `pyrDown`), stopping before a level would be smaller than 8
    /// pixels on a side. Gradients are not stored: the tracker takes them of each window.
    ///
    /// # Errors
    /// Size limits as [`check_size`].
    pub fn build(img: &GrayImage, max_level: usize) -> Result<Self> {
        let (w, h) = img.dimensions();
        check_size(w, h)?;
        let mut levels = vec![Level {
            width: w as usize,
            height: h as usize,
            data: img.as_raw().clone(),
        }];
        for _ in 0..max_level {
            let prev = &levels[levels.len() - 1];
            if prev.width.div_ceil(2) < 8 || prev.height.div_ceil(2) < 8 {
                break;
            }
            let next = pulp::Arch::new().dispatch(Half(prev));
            levels.push(next);
        }
        Ok(Self { levels })
    }

    /// Level-0 width and height in pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.levels[0].width as u32, self.levels[0].height as u32)
    }

    /// Number of levels (1 = full resolution only).
    pub fn n_levels(&self) -> usize {
        self.levels.len()
    }
}

/// OpenCV's minimum-eigenvalue scale for gradient sums of grey levels (`0..=255`, Scharr
/// normalised to per-pixel units): [`OPENCV_EIGEN_SCALE`] / 255^2 = 1 / 1024.
const GREY_EIGEN_SCALE: f32 = OPENCV_EIGEN_SCALE / 65025.0;

/// Lanes of the window sums: the window is stored flat and padded with zeros to a multiple
/// of this, and each sum keeps this many partial sums, so the loops vectorise.
const LANES: usize = 16;

/// Two successive Gauss-Newton updates closer than this to cancelling (per axis, level
/// pixels) end the iteration at their midpoint.
const OSCILLATION_PX: f32 = 0.01;

/// `floor` for the bounded, finite coordinates of the solver (no libm call).
#[inline]
fn floor(x: f32) -> f32 {
    let t = x as i32 as f32;
    if t > x { t - 1.0 } else { t }
}

/// Bilinear weights `[w00, w01, w10, w11]` of the fractional offset `(fx, fy)`.
#[inline]
fn bilinear_weights(fx: f32, fy: f32) -> [f32; 4] {
    [
        (1.0 - fx) * (1.0 - fy),
        fx * (1.0 - fy),
        (1.0 - fx) * fy,
        fx * fy,
    ]
}

/// The per-point working set, allocated once per [`KltTracker::track`] call. Every window
/// array is stored flat with the row stride `stride = side + 3` (the columns past `side`
/// are padding, with zero gradients), so each step is one long contiguous loop:
///
/// - the template (Bouguet's `I`): the previous frame's block around the window, blended
///   once per level to the window's sub-pixel position, then its Scharr derivatives;
///   blending and differentiating are both convolutions, so this equals the derivative
///   image interpolated at the window (what Bouguet's algorithm uses) up to rounding;
/// - the next frame's block under the window (rebuilt only when the window's integer
///   position changes), blended in every iteration.
struct Window {
    /// Window side `2r + 1`.
    side: usize,
    /// Row stride of every array below.
    stride: usize,
    /// Previous-frame block, top-left at one pixel above-left of the blended grid.
    src: Vec<f32>,
    /// `src` blended to the template's sub-pixel offset.
    blended: Vec<f32>,
    /// Derivatives on the integer grid (border windows only), same stride.
    grid_gx: Vec<f32>,
    grid_gy: Vec<f32>,
    /// Template intensities and gradients (`len` long; zero in the padding).
    t: Vec<f32>,
    tgx: Vec<f32>,
    tgy: Vec<f32>,
    /// Template minus the blended next-frame window (scratch of `mismatch`).
    diff: Vec<f32>,
    /// 1 at window pixels, 0 in the padding.
    mask: Vec<f32>,
    /// Next-frame block under the window and its top-left pixel.
    next: Vec<f32>,
    next_at: Option<(isize, isize)>,
}

impl Window {
    fn new(radius: usize) -> Self {
        let side = 2 * radius + 1;
        let stride = side + 3;
        let len = (side * stride).div_ceil(LANES) * LANES;
        // Room for every offset read: blended and the grid are read up to
        // `len + 2 stride + 2`, src a further `stride + 1`.
        let blended_len = len + 2 * stride + LANES;
        let src_len = blended_len + stride + LANES;
        Self {
            side,
            stride,
            src: vec![0.0; src_len],
            blended: vec![0.0; blended_len],
            grid_gx: vec![0.0; len + stride + LANES],
            grid_gy: vec![0.0; len + stride + LANES],
            t: vec![0.0; len],
            tgx: vec![0.0; len],
            tgy: vec![0.0; len],
            diff: vec![0.0; len],
            mask: (0..len)
                .map(|k| {
                    if k < side * stride && k % stride < side {
                        1.0
                    } else {
                        0.0
                    }
                })
                .collect(),
            next: vec![0.0; len + stride + LANES],
            next_at: None,
        }
    }

    /// Fills the template at `(px, py)` of level `la` (this level's pixels) and returns the
    /// normal matrix `[sum gx^2, sum gy^2, sum gx gy]`. Also forgets the next-frame block,
    /// which belongs to another level from now on.
    ///
    /// Derivatives are zero off the level, as in OpenCV's `calcOpticalFlowPyrLK` (its
    /// derivative images have a constant zero border): window pixels past the border then
    /// weigh nothing in the solve, whatever the border rule makes of their intensities.
    #[inline(always)]
    fn template(&mut self, la: &Level, px: f32, py: f32) -> [f32; 3] {
        self.next_at = None;
        let (side, s) = (self.side, self.stride);
        let r = (side / 2) as isize;
        let (fx, fy) = (floor(px), floor(py));
        // The block starts one pixel above-left of the integer grid the window is blended
        // from, which starts at (fx - r, fy - r) and has `side + 1` points a side.
        let (x0, y0) = (fx as isize - r - 1, fy as isize - r - 1);
        let rows = self.src.len() / s;
        la.patch(x0, y0, s, rows, &mut self.src);
        let wt = bilinear_weights(px - fx, py - fy);
        let n = self.blended.len();
        blend_flat(&self.src, s, wt, &mut self.blended[..n]);
        // The window proper starts one row and one column into `blended`.
        let n = self.t.len();
        self.t.copy_from_slice(&self.blended[s + 1..s + 1 + n]);
        let (w, h) = (la.width as isize, la.height as isize);
        let g = side as isize;
        if x0 + 1 >= 0 && y0 + 1 >= 0 && x0 + 1 + g < w && y0 + 1 + g < h {
            // Every grid point is on the level: the Scharr derivative of the blended block
            // is the blend of the grid's derivatives (both are convolutions).
            scharr_flat(&self.blended, s, &mut self.tgx, &mut self.tgy);
        } else {
            // Derivatives on the grid, zero at grid points off the level, then blended.
            let m = self.grid_gx.len();
            scharr_flat(&self.src, s, &mut self.grid_gx[..m], &mut self.grid_gy[..m]);
            let (lo, hi) = on_line(x0 + 1, s, la.width);
            let (top, bottom) = on_line(y0 + 1, m.div_ceil(s), la.height);
            for grid in [&mut self.grid_gx, &mut self.grid_gy] {
                for (i, row) in grid.chunks_mut(s).enumerate() {
                    if i < top || i >= bottom || lo >= hi {
                        row.fill(0.0);
                    } else {
                        let len = row.len();
                        row[..lo.min(len)].fill(0.0);
                        row[hi.min(len)..].fill(0.0);
                    }
                }
            }
            blend_flat(&self.grid_gx, s, wt, &mut self.tgx);
            blend_flat(&self.grid_gy, s, wt, &mut self.tgy);
        }
        // Padding columns and the tail carry no weight (nor, then, the template there).
        for g in [&mut self.tgx, &mut self.tgy] {
            for (g, m) in g.iter_mut().zip(&self.mask) {
                *g *= m;
            }
        }
        let (gx, gy) = (&self.tgx, &self.tgy);
        [dot(gx, gx), dot(gy, gy), dot(gx, gy)]
    }

    /// Prepares the next-frame window at `(qx, qy)` of level `lb` and returns its bilinear
    /// weights; the block is re-read only when the integer position changed.
    #[inline(always)]
    fn target(&mut self, lb: &Level, qx: f32, qy: f32) -> [f32; 4] {
        let r = (self.side / 2) as isize;
        let (fx, fy) = (floor(qx), floor(qy));
        let at = (fx as isize - r, fy as isize - r);
        if self.next_at != Some(at) {
            let rows = self.next.len() / self.stride;
            lb.patch(at.0, at.1, self.stride, rows, &mut self.next);
            self.next_at = Some(at);
        }
        bilinear_weights(qx - fx, qy - fy)
    }

    /// `[sum (T - J) gx, sum (T - J) gy]` over the window, `J` the next-frame block blended
    /// with `wt` (the right-hand side of the Gauss-Newton step).
    #[inline(always)]
    fn mismatch(&mut self, wt: [f32; 4]) -> [f32; 2] {
        // Two passes, each a shape the compiler vectorises: the blended next-frame window
        // minus the template (a map over flat arrays), then lane-wise sums.
        let s = self.stride;
        let n = self.diff.len();
        let q = &self.next;
        let (q00, q01, q10, q11) = (&q[..n], &q[1..n + 1], &q[s..s + n], &q[s + 1..s + 1 + n]);
        for (((((e, t), a), b), c), d) in self
            .diff
            .iter_mut()
            .zip(&self.t)
            .zip(q00)
            .zip(q01)
            .zip(q10)
            .zip(q11)
        {
            *e = t - (wt[0] * a + wt[1] * b + wt[2] * c + wt[3] * d);
        }
        [dot(&self.diff, &self.tgx), dot(&self.diff, &self.tgy)]
    }

    /// `sum |T - J|` over the window pixels (padding excluded by `mask`).
    #[inline(always)]
    fn abs_residual(&mut self, wt: [f32; 4]) -> f32 {
        self.mismatch(wt);
        let mut sum = [0f32; LANES];
        let (e, _) = self.diff.as_chunks::<LANES>();
        let (m, _) = self.mask.as_chunks::<LANES>();
        for (e, m) in e.iter().zip(m) {
            for l in 0..LANES {
                sum[l] += e[l].abs() * m[l];
            }
        }
        sum.iter().sum()
    }
}

/// `sum a[k] b[k]` over whole `LANES` blocks, one partial sum per lane (one sum per loop:
/// the shape the compiler vectorises cleanly).
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; LANES];
    let (a, _) = a.as_chunks::<LANES>();
    let (b, _) = b.as_chunks::<LANES>();
    for (a, b) in a.iter().zip(b) {
        for l in 0..LANES {
            acc[l] += a[l] * b[l];
        }
    }
    acc.iter().sum()
}

/// Scharr derivatives `(3, 10, 3) / 32` of the block `src` (row stride `stride`):
/// `gx[k], gy[k]` are centred on `src[k + stride + 1]`.
#[inline(always)]
fn scharr_flat(src: &[f32], stride: usize, gx: &mut [f32], gy: &mut [f32]) {
    let n = gx.len().min(gy.len());
    let row = |r: usize, c: usize| &src[r * stride + c..r * stride + c + n];
    let (u0, u1, u2) = (row(0, 0), row(0, 1), row(0, 2));
    let (m0, m2) = (row(1, 0), row(1, 2));
    let (d0, d1, d2) = (row(2, 0), row(2, 1), row(2, 2));
    let x_terms = u0
        .iter()
        .zip(u2)
        .zip(m0.iter().zip(m2))
        .zip(d0.iter().zip(d2));
    for ((((u0, u2), (m0, m2)), (d0, d2)), g) in x_terms.zip(gx.iter_mut()) {
        *g = (3.0 * (u2 - u0) + 10.0 * (m2 - m0) + 3.0 * (d2 - d0)) / 32.0;
    }
    let y_terms = u0
        .iter()
        .zip(d0)
        .zip(u1.iter().zip(d1))
        .zip(u2.iter().zip(d2));
    for ((((u0, d0), (u1, d1)), (u2, d2)), g) in y_terms.zip(gy.iter_mut()) {
        *g = (3.0 * (d0 - u0) + 10.0 * (d1 - u1) + 3.0 * (d2 - u2)) / 32.0;
    }
}

/// `out[k]` = the blend with `wt` of `src[k]`, `src[k + 1]`, `src[k + stride]` and
/// `src[k + stride + 1]` (bilinear interpolation at one sub-pixel offset for a whole block).
#[inline(always)]
fn blend_flat(src: &[f32], stride: usize, wt: [f32; 4], out: &mut [f32]) {
    let n = out.len();
    let (a, b) = (&src[..n], &src[1..n + 1]);
    let (c, d) = (&src[stride..stride + n], &src[stride + 1..stride + 1 + n]);
    for ((((o, a), b), c), d) in out.iter_mut().zip(a).zip(b).zip(c).zip(d) {
        *o = wt[0] * a + wt[1] * b + wt[2] * c + wt[3] * d;
    }
}

/// [`KltTracker::track`]'s loop as a [`pulp::WithSimd`] operation: compiled once per
/// instruction set (with everything it calls inlined) and run with the best one the CPU
/// has, so the plain loops below are vectorised with AVX2 and FMA where available.
struct TrackAll<'a> {
    tracker: &'a KltTracker,
    prev: &'a KltPyramid,
    next: &'a KltPyramid,
    points: &'a [[f32; 2]],
}

impl pulp::WithSimd for TrackAll<'_> {
    type Output = Vec<Track>;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Vec<Track> {
        let mut win = Window::new(self.tracker.params.window_radius_px);
        let mut out = Vec::with_capacity(self.points.len());
        for &p in self.points {
            out.push(self.tracker.track_one(self.prev, self.next, p, &mut win));
        }
        out
    }
}

/// [`Level::half`] as a [`pulp::WithSimd`] operation (see [`TrackAll`]).
struct Half<'a>(&'a Level);

impl pulp::WithSimd for Half<'_> {
    type Output = Level;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Level {
        self.0.half()
    }
}

/// A pyramidal Lucas-Kanade tracker. Use [`KltTracker::track`] between two prepared
/// pyramids, or the stateful [`KltTracker::start`] / [`KltTracker::update`] to follow a
/// point set through a video (lost points stay lost, at their last good position).
#[derive(Debug, Clone)]
pub struct KltTracker {
    params: KltParams,
    state: Option<(KltPyramid, Vec<Track>)>,
}

/// Outcome of one single-direction LK solve.
enum Solve {
    Found(f32, f32, f32),
    Lost(TrackStatus),
}

impl KltTracker {
    /// Validates the parameters.
    pub fn new(params: KltParams) -> Result<Self> {
        params.validate()?;
        Ok(Self {
            params,
            state: None,
        })
    }

    /// The parameters in use.
    pub fn params(&self) -> &KltParams {
        &self.params
    }

    /// Builds a pyramid with this tracker's level count.
    pub fn pyramid(&self, img: &GrayImage) -> Result<KltPyramid> {
        KltPyramid::build(img, self.params.max_level)
    }

    /// Tracks `points` (pixels, centres at integers) from `prev` to `next`.
    ///
    /// # Errors
    /// [`Error::SizeMismatch`] when the two frames differ in size.
    pub fn track(
        &self,
        prev: &KltPyramid,
        next: &KltPyramid,
        points: &[[f32; 2]],
    ) -> Result<Vec<Track>> {
        if prev.size() != next.size() {
            let (a, b) = (prev.size(), next.size());
            return Err(Error::SizeMismatch {
                what: "KLT frames",
                first_width: a.0,
                first_height: a.1,
                second_width: b.0,
                second_height: b.1,
            });
        }
        Ok(pulp::Arch::new().dispatch(TrackAll {
            tracker: self,
            prev,
            next,
            points,
        }))
    }

    /// Tracks `points` from frame `prev` to frame `next`, building both pyramids in the
    /// call: the shape of OpenCV's `calcOpticalFlowPyrLK` on two images. To follow points
    /// through a video build each frame's pyramid once ([`KltTracker::pyramid`]) and use
    /// [`KltTracker::track`] or [`KltTracker::update`] instead.
    ///
    /// # Errors
    /// Size limits as [`check_size`]; [`Error::SizeMismatch`] when the frames differ in size.
    pub fn track_frames(
        &self,
        prev: &GrayImage,
        next: &GrayImage,
        points: &[[f32; 2]],
    ) -> Result<Vec<Track>> {
        let (a, b) = (self.pyramid(prev)?, self.pyramid(next)?);
        self.track(&a, &b, points)
    }

    #[inline(always)]
    fn track_one(
        &self,
        prev: &KltPyramid,
        next: &KltPyramid,
        p: [f32; 2],
        win: &mut Window,
    ) -> Track {
        let lost = |status, fb, res| Track {
            x: p[0],
            y: p[1],
            status,
            fb_error_px: fb,
            mean_residual: res,
        };
        match self.solve(prev, next, p, p, win) {
            Solve::Lost(s) => lost(s, f32::NAN, f32::NAN),
            Solve::Found(x, y, res) => {
                if res > self.params.max_mean_residual {
                    return lost(TrackStatus::LargeResidual, f32::NAN, res);
                }
                let mut fb = f32::NAN;
                if let Some(max_fb) = self.params.max_fb_error_px {
                    match self.solve(next, prev, [x, y], p, win) {
                        Solve::Lost(_) => return lost(TrackStatus::ForwardBackward, f32::NAN, res),
                        Solve::Found(bx, by, _) => {
                            fb = (bx - p[0]).hypot(by - p[1]);
                            if fb.is_nan() || fb > max_fb {
                                return lost(TrackStatus::ForwardBackward, fb, res);
                            }
                        }
                    }
                }
                Track {
                    x,
                    y,
                    status: TrackStatus::Tracked,
                    fb_error_px: fb,
                    mean_residual: res,
                }
            }
        }
    }

    /// One coarse-to-fine solve of the window around `p` in `a` against `b`, starting at
    /// the guess `guess` (level-0 pixels).
    #[inline(always)]
    fn solve(
        &self,
        a: &KltPyramid,
        b: &KltPyramid,
        p: [f32; 2],
        guess: [f32; 2],
        win: &mut Window,
    ) -> Solve {
        let (w, h) = (a.levels[0].width as f32, a.levels[0].height as f32);
        let inside = |x: f32, y: f32| {
            x.is_finite() && y.is_finite() && x >= 0.0 && y >= 0.0 && x <= w - 1.0 && y <= h - 1.0
        };
        if !inside(p[0], p[1]) || !inside(guess[0], guess[1]) {
            return Solve::Lost(TrackStatus::OutOfImage);
        }
        let n = win.side * win.side;
        let levels = a.levels.len().min(b.levels.len());
        // Displacement (level-0 pixels) of the guess relative to p, refined level by level.
        let mut d = [guess[0] - p[0], guess[1] - p[1]];
        let max_disp = w.max(h);
        for lvl in (0..levels).rev() {
            let (la, lb) = (&a.levels[lvl], &b.levels[lvl]);
            let s = 1.0 / (1u32 << lvl) as f32;
            let (px, py) = (p[0] * s, p[1] * s);
            let [g11, g22, g12] = win.template(la, px, py);
            let det = g11 * g22 - g12 * g12;
            let min_eig = (g11 + g22 - ((g11 - g22) * (g11 - g22) + 4.0 * g12 * g12).sqrt()) / 2.0;
            let eig = min_eig / n as f32 * GREY_EIGEN_SCALE;
            if eig.is_nan() || eig < self.params.min_eigenvalue || det.is_nan() || det <= 0.0 {
                if lvl == 0 {
                    return Solve::Lost(TrackStatus::LowTexture);
                }
                // As OpenCV: a coarse level without texture is skipped, not fatal.
                continue;
            }
            let mut v = [d[0] * s, d[1] * s];
            let eps2 = self.params.epsilon_px * self.params.epsilon_px;
            let mut last = [f32::NAN; 2];
            for _ in 0..self.params.max_iterations {
                let weights = win.target(lb, px + v[0], py + v[1]);
                let [b1, b2] = win.mismatch(weights);
                let ux = (g22 * b1 - g12 * b2) / det;
                let uy = (g11 * b2 - g12 * b1) / det;
                if !ux.is_finite() || !uy.is_finite() {
                    return Solve::Lost(TrackStatus::Diverged);
                }
                v[0] += ux;
                v[1] += uy;
                if v[0].abs() > max_disp || v[1].abs() > max_disp {
                    return Solve::Lost(TrackStatus::Diverged);
                }
                if ux * ux + uy * uy < eps2 {
                    break;
                }
                // Two updates that nearly cancel mean the iterate oscillates about the
                // optimum (it straddles a pixel boundary, where the bilinear surface has a
                // kink): stop half-way back, at the midpoint of the two iterates (the
                // stopping rule of OpenCV's implementation; tolerance 0.01 px per axis).
                if (ux + last[0]).abs() < OSCILLATION_PX && (uy + last[1]).abs() < OSCILLATION_PX {
                    v[0] -= ux / 2.0;
                    v[1] -= uy / 2.0;
                    break;
                }
                last = [ux, uy];
            }
            d = [v[0] / s, v[1] / s];
        }
        let (x, y) = (p[0] + d[0], p[1] + d[1]);
        if !inside(x, y) {
            return Solve::Lost(TrackStatus::OutOfImage);
        }
        // Mean absolute residual at full resolution, in grey levels. Level 0 always ran
        // (a weak level-0 window is lost above), so the template is level 0's at `p`.
        let weights = win.target(&b.levels[0], x, y);
        Solve::Found(x, y, win.abs_residual(weights) / n as f32)
    }

    /// Starts following `points` from frame `img`; returns nothing but resets the state.
    ///
    /// # Errors
    /// Size limits; [`Error::NonFinite`] for a non-finite point.
    pub fn start(&mut self, img: &GrayImage, points: &[[f32; 2]]) -> Result<()> {
        for p in points {
            for &v in p {
                if !v.is_finite() {
                    return Err(Error::NonFinite {
                        field: "KLT start point",
                        value: f64::from(v),
                    });
                }
            }
        }
        let pyr = self.pyramid(img)?;
        let tracks = points
            .iter()
            .map(|p| Track {
                x: p[0],
                y: p[1],
                status: TrackStatus::Tracked,
                fb_error_px: 0.0,
                mean_residual: 0.0,
            })
            .collect();
        self.state = Some((pyr, tracks));
        Ok(())
    }

    /// Tracks the current point set into `img`, in the order given to
    /// [`KltTracker::start`]. Points lost before stay lost with their old status.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] when `start` was never called; size errors as
    /// [`KltTracker::track`].
    pub fn update(&mut self, img: &GrayImage) -> Result<&[Track]> {
        let Some((prev, tracks)) = self.state.take() else {
            return Err(Error::InvalidParameter {
                field: "KltTracker state",
                reason: "update called before start".to_string(),
            });
        };
        let next = self.pyramid(img)?;
        let live: Vec<[f32; 2]> = tracks
            .iter()
            .filter(|t| t.is_tracked())
            .map(|t| [t.x, t.y])
            .collect();
        let found = match self.track(&prev, &next, &live) {
            Ok(f) => f,
            Err(e) => {
                self.state = Some((prev, tracks));
                return Err(e);
            }
        };
        let mut found = found.into_iter();
        let merged: Vec<Track> = tracks
            .into_iter()
            .map(|t| {
                if t.is_tracked() {
                    found.next().unwrap_or(t)
                } else {
                    t
                }
            })
            .collect();
        self.state = Some((next, merged));
        Ok(self.state.as_ref().map_or(&[], |(_, t)| t.as_slice()))
    }

    /// The current tracks (empty before [`KltTracker::start`]).
    pub fn tracks(&self) -> &[Track] {
        self.state.as_ref().map_or(&[], |(_, t)| t.as_slice())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth band-limited field evaluated at `(x - tx, y - ty)` after rotating by
    /// `angle` about the centre: exact sub-pixel motion, no resampling.
    fn field(w: u32, h: u32, tx: f32, ty: f32, angle: f32) -> GrayImage {
        let waves = [
            (0.21f32, 0.07f32, 0.3f32, 30.0f32),
            (-0.09, 0.23, 1.1, 28.0),
            (0.13, -0.17, 2.0, 25.0),
            (0.31, 0.27, 0.7, 15.0),
            (-0.29, 0.11, 2.9, 15.0),
        ];
        let (cx, cy) = (w as f32 / 2.0, h as f32 / 2.0);
        let (s, c) = angle.sin_cos();
        GrayImage::from_fn(w, h, |x, y| {
            // Inverse map: the content at (x, y) came from R^-1 (p - c - t) + c.
            let (px, py) = (x as f32 - cx - tx, y as f32 - cy - ty);
            let (ux, uy) = (c * px + s * py + cx, -s * px + c * py + cy);
            let v: f32 = waves
                .iter()
                .map(|&(a, b, ph, amp)| amp * (a * ux + b * uy + ph).sin())
                .sum();
            image::Luma([(128.0 + v).round().clamp(0.0, 255.0) as u8])
        })
    }

    fn grid() -> Vec<[f32; 2]> {
        let mut v = Vec::new();
        for j in 0..5 {
            for i in 0..6 {
                v.push([60.0 + 40.0 * i as f32 + 0.3, 50.0 + 35.0 * j as f32 + 0.7]);
            }
        }
        v
    }

    #[test]
    fn subpixel_translations_are_recovered() {
        let tr = KltTracker::new(KltParams::default()).unwrap();
        let a = tr.pyramid(&field(320, 240, 0.0, 0.0, 0.0)).unwrap();
        for &(tx, ty) in &[
            (0.37f32, -0.21f32),
            (2.5, 1.25),
            (-4.3, 3.7),
            (8.0, -0.6),
            (-5.6, -5.6),
        ] {
            let b = tr.pyramid(&field(320, 240, tx, ty, 0.0)).unwrap();
            let out = tr.track(&a, &b, &grid()).unwrap();
            for (p, t) in grid().iter().zip(&out) {
                assert_eq!(t.status, TrackStatus::Tracked, "{tx},{ty}: {t:?}");
                let err = (t.x - p[0] - tx).hypot(t.y - p[1] - ty);
                assert!(err < 0.1, "shift ({tx},{ty}) error {err}");
                assert!(t.fb_error_px < 0.1);
            }
        }
    }

    #[test]
    fn small_rotations_are_recovered() {
        // The window model is a pure translation, so a rotation biases the estimate by
        // about 0.06 px per degree on this texture: under 0.1 px up to half a degree.
        let tr = KltTracker::new(KltParams::default()).unwrap();
        let a = tr.pyramid(&field(320, 240, 0.0, 0.0, 0.0)).unwrap();
        for &(deg, max_err, mean_err) in &[
            (0.5f32, 0.1f32, 0.05f32),
            (-0.5, 0.1, 0.05),
            (1.0, 0.2, 0.1),
            (-3.0, 0.5, 0.3),
        ] {
            let ang = deg.to_radians();
            let b = tr.pyramid(&field(320, 240, 1.5, -0.5, ang)).unwrap();
            let out = tr.track(&a, &b, &grid()).unwrap();
            let (s, c) = ang.sin_cos();
            let mut sum = 0.0;
            for (p, t) in grid().iter().zip(&out) {
                let (dx, dy) = (p[0] - 160.0, p[1] - 120.0);
                let (ex, ey) = (c * dx - s * dy + 160.0 + 1.5, s * dx + c * dy + 120.0 - 0.5);
                assert_eq!(t.status, TrackStatus::Tracked);
                let err = (t.x - ex).hypot(t.y - ey);
                assert!(err < max_err, "rotation {deg} error {err}");
                sum += err;
            }
            assert!(
                sum / (grid().len() as f32) < mean_err,
                "rotation {deg} mean {}",
                sum / 30.0
            );
        }
    }

    #[test]
    fn lost_points_are_flagged() {
        let tr = KltTracker::new(KltParams::default()).unwrap();
        let img = field(320, 240, 0.0, 0.0, 0.0);
        let a = tr.pyramid(&img).unwrap();
        // Occlude the right half with a constant: points there must not be reported tracked.
        let mut occluded = img.clone();
        for (x, _, p) in occluded.enumerate_pixels_mut() {
            if x >= 160 {
                p.0[0] = 200;
            }
        }
        let b = tr.pyramid(&occluded).unwrap();
        let pts = grid();
        let out = tr.track(&a, &b, &pts).unwrap();
        for (p, t) in pts.iter().zip(&out) {
            if p[0] > 185.0 {
                assert!(!t.is_tracked(), "{p:?} {t:?}");
                assert_eq!((t.x, t.y), (p[0], p[1]));
            }
            if p[0] < 80.0 {
                assert!(t.is_tracked(), "{p:?} {t:?}");
            }
        }
        // A constant frame has no texture; off-image and NaN points are out of the image.
        let flat = tr
            .pyramid(&GrayImage::from_pixel(320, 240, image::Luma([90])))
            .unwrap();
        let out = tr
            .track(&flat, &b, &[[100.0, 100.0], [-5.0, 3.0], [f32::NAN, 1.0]])
            .unwrap();
        assert_eq!(out[0].status, TrackStatus::LowTexture);
        assert_eq!(out[1].status, TrackStatus::OutOfImage);
        assert_eq!(out[2].status, TrackStatus::OutOfImage);
        let small = tr.pyramid(&GrayImage::new(100, 100)).unwrap();
        assert!(matches!(
            tr.track(&a, &small, &pts),
            Err(Error::SizeMismatch { .. })
        ));
    }

    /// A quarter-contrast field: texture OpenCV's default threshold accepts.
    fn faint(tx: f32, ty: f32) -> GrayImage {
        let mut img = field(320, 240, tx, ty, 0.0);
        for p in img.pixels_mut() {
            p.0[0] = (128.0 + (f32::from(p.0[0]) - 128.0) * 0.25).round() as u8;
        }
        img
    }

    #[test]
    fn faint_texture_is_kept_as_opencv_keeps_it() {
        // The eigenvalue test is on OpenCV's scale: low-contrast corners that
        // calcOpticalFlowPyrLK keeps under a pure 3-pixel shift are tracked, not LowTexture.
        let tr = KltTracker::new(KltParams::default()).unwrap();
        let a = tr.pyramid(&faint(0.0, 0.0)).unwrap();
        let b = tr.pyramid(&faint(3.0, 0.0)).unwrap();
        let out = tr.track(&a, &b, &grid()).unwrap();
        for (p, t) in grid().iter().zip(&out) {
            assert!(t.is_tracked(), "{p:?} {t:?}");
            assert!((t.x - p[0] - 3.0).hypot(t.y - p[1]) < 0.3, "{p:?} {t:?}");
        }
        // The threshold read on our own [0, 1] scale (the old behaviour) drops them.
        let strict = KltTracker::new(KltParams {
            min_eigenvalue: 1e-4 * OPENCV_EIGEN_SCALE,
            ..Default::default()
        })
        .unwrap();
        let out = strict.track(&a, &b, &grid()).unwrap();
        let low = out
            .iter()
            .filter(|t| t.status == TrackStatus::LowTexture)
            .count();
        assert!(low > grid().len() / 2, "{low}");
    }

    #[test]
    fn stateful_tracking_follows_a_drift() {
        let mut tr = KltTracker::new(KltParams::default()).unwrap();
        assert!(tr.update(&field(320, 240, 0.0, 0.0, 0.0)).is_err());
        tr.start(&field(320, 240, 0.0, 0.0, 0.0), &grid()).unwrap();
        for step in 1..=5 {
            let f = step as f32;
            let out = tr
                .update(&field(320, 240, 1.3 * f, -0.7 * f, 0.0))
                .unwrap()
                .to_vec();
            for (p, t) in grid().iter().zip(&out) {
                assert!(t.is_tracked());
                assert!((t.x - p[0] - 1.3 * f).hypot(t.y - p[1] + 0.7 * f) < 0.15);
            }
        }
        assert_eq!(tr.tracks().len(), grid().len());
        assert!(
            KltTracker::new(KltParams {
                window_radius_px: 1,
                ..Default::default()
            })
            .is_err()
        );
        assert!(
            KltTracker::new(KltParams {
                max_fb_error_px: Some(-1.0),
                ..Default::default()
            })
            .is_err()
        );
    }

    #[test]
    fn points_at_the_border_follow_content_entering_the_frame() {
        // Both frames are crops of one larger field, as a camera sees a pan: new content
        // enters the second frame at its left and top borders. Derivatives are zero off
        // the frame, so windows hanging over the edge are solved from their on-frame part.
        // Forward only: tracked back, the entering content has no counterpart in the
        // first frame, so the backward check is not symmetric at such borders.
        let tr = KltTracker::new(KltParams {
            max_fb_error_px: None,
            ..Default::default()
        })
        .unwrap();
        let (tx, ty) = (2.6f32, 1.8f32);
        let big_a = field(360, 280, 0.0, 0.0, 0.0);
        let big_b = field(360, 280, tx, ty, 0.0);
        let a = image::imageops::crop_imm(&big_a, 20, 20, 320, 240).to_image();
        let b = image::imageops::crop_imm(&big_b, 20, 20, 320, 240).to_image();
        let mut entering = Vec::new();
        let mut leaving = Vec::new();
        for k in 0..6 {
            let t = 30.0 + 35.0 * k as f32;
            entering.extend([[t, 1.0], [t, 3.5], [1.0, t], [3.5, t]]);
            leaving.extend([[t, 238.5], [318.5, t]]);
        }
        let out = tr.track_frames(&a, &b, &entering).unwrap();
        for (p, t) in entering.iter().zip(&out) {
            assert!(t.is_tracked(), "{p:?} {t:?}");
            let err = (t.x - p[0] - tx).hypot(t.y - p[1] - ty);
            assert!(err < 0.1, "{p:?} error {err}");
        }
        // Points whose content leaves the second frame are lost, not left at the edge.
        let out = tr.track_frames(&a, &b, &leaving).unwrap();
        for (p, t) in leaving.iter().zip(&out) {
            assert_eq!(t.status, TrackStatus::OutOfImage, "{p:?} {t:?}");
        }
    }

    #[test]
    fn pyramid_levels_halve_and_keep_constants() {
        for (w, h) in [(320u32, 240u32), (321, 239), (17, 16)] {
            let img = GrayImage::from_pixel(w, h, image::Luma([77]));
            let pyr = KltPyramid::build(&img, 3).unwrap();
            let mut size = (w as usize, h as usize);
            for (k, level) in pyr.levels.iter().enumerate() {
                assert_eq!((level.width, level.height), size, "level {k} of {w}x{h}");
                assert!(level.data.iter().all(|&v| v == 77));
                size = (size.0.div_ceil(2), size.1.div_ceil(2));
            }
        }
        // 17x16 stops before a level under 8 pixels a side: 17x16, 9x8.
        let small = KltPyramid::build(&GrayImage::new(17, 16), 3).unwrap();
        assert_eq!(small.n_levels(), 2);
        // A ramp halves to a ramp (the binomial filter keeps linear functions inside).
        let ramp = GrayImage::from_fn(64, 16, |x, _| image::Luma([(2 * x) as u8]));
        let pyr = KltPyramid::build(&ramp, 1).unwrap();
        let row = &pyr.levels[1].data[..32];
        for x in 1..31 {
            assert_eq!(row[x], (4 * x) as u8, "{row:?}");
        }
    }

    #[test]
    fn track_frames_is_pyramids_then_track() {
        let tr = KltTracker::new(KltParams {
            max_fb_error_px: None,
            ..Default::default()
        })
        .unwrap();
        let (a, b) = (
            field(320, 240, 0.0, 0.0, 0.0),
            field(320, 240, 1.7, 0.4, 0.0),
        );
        let direct = tr.track_frames(&a, &b, &grid()).unwrap();
        let (pa, pb) = (tr.pyramid(&a).unwrap(), tr.pyramid(&b).unwrap());
        let two_step = tr.track(&pa, &pb, &grid()).unwrap();
        for (d, t) in direct.iter().zip(&two_step) {
            assert_eq!((d.x, d.y, d.status), (t.x, t.y, t.status));
        }
        for (p, t) in grid().iter().zip(&direct) {
            assert!(t.is_tracked() && t.fb_error_px.is_nan());
            assert!((t.x - p[0] - 1.7).hypot(t.y - p[1] - 0.4) < 0.1);
        }
        assert!(matches!(
            tr.track_frames(&a, &GrayImage::new(100, 100), &grid()),
            Err(Error::SizeMismatch { .. })
        ));
    }

    #[test]
    fn any_window_on_any_small_image_is_safe() {
        // Windows larger than the image, single-pixel-wide images and points on and past
        // every edge: no panic, and shifts are still found on a textured image.
        let img = field(48, 36, 0.0, 0.0, 0.0);
        let moved = field(48, 36, 1.2, -0.7, 0.0);
        let pts: Vec<[f32; 2]> = (0..12)
            .flat_map(|i| (0..9).map(move |j| [i as f32 * 4.3 - 1.0, j as f32 * 4.4 - 1.0]))
            .collect();
        for r in [2usize, 7, 50] {
            for levels in [0usize, 3, 8] {
                let tr = KltTracker::new(KltParams {
                    window_radius_px: r,
                    max_level: levels,
                    ..Default::default()
                })
                .unwrap();
                let out = tr.track_frames(&img, &moved, &pts).unwrap();
                assert_eq!(out.len(), pts.len());
                let centre = tr.track_frames(&img, &moved, &[[24.0, 18.0]]).unwrap()[0];
                if r >= 7 {
                    assert!(centre.is_tracked(), "r {r} levels {levels}: {centre:?}");
                    let err = (centre.x - 25.2).hypot(centre.y - 17.3);
                    assert!(err < 0.15, "r {r} levels {levels}: error {err}");
                }
            }
        }
        for (w, h) in [(1u32, 1u32), (1, 9), (9, 1), (3, 3)] {
            let tr = KltTracker::new(KltParams::default()).unwrap();
            let a = GrayImage::from_fn(w, h, |x, y| image::Luma([(x * 40 + y * 7) as u8]));
            let out = tr.track_frames(&a, &a, &[[0.0, 0.0], [0.5, 0.5]]).unwrap();
            assert_eq!(out.len(), 2);
        }
    }
}
