//! Low-level 8-bit image operations used by ORB: bilinear down-scaling for the scale
//! pyramid and the 7x7 Gaussian (sigma 2) that BRIEF samples. Row-slice and fixed-block code
//! written so the compiler vectorises the inner loops, run under `pulp`'s instruction-set
//! dispatch (AVX2 where the CPU has it); no per-pixel allocation.

/// A row-major 8-bit image plane (`data.len() == width * height`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Plane {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl Plane {
    /// A plane over an existing buffer (the caller guarantees the length).
    pub fn new(width: usize, height: usize, data: Vec<u8>) -> Self {
        debug_assert_eq!(data.len(), width * height);
        Self {
            width,
            height,
            data,
        }
    }

    /// Row `y` as a slice.
    #[inline]
    pub fn row(&self, y: usize) -> &[u8] {
        &self.data[y * self.width..(y + 1) * self.width]
    }
}

/// Bilinear resize to `new_w x new_h` with the half-pixel convention
/// `src = (dst + 0.5) * scale - 0.5` (OpenCV's `INTER_LINEAR`), fixed-point weights in
/// 1/128 steps, rounded. Preconditions: all sizes non-zero. Runs under `pulp`'s
/// instruction-set dispatch (AVX2 where the CPU has it).
pub(crate) fn resize_bilinear(src: &Plane, new_w: usize, new_h: usize) -> Plane {
    pulp::Arch::new().dispatch(Resize { src, new_w, new_h })
}

/// [`resize_bilinear`] as a [`pulp::WithSimd`] operation.
struct Resize<'a> {
    src: &'a Plane,
    new_w: usize,
    new_h: usize,
}

impl pulp::WithSimd for Resize<'_> {
    type Output = Plane;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Plane {
        resize_impl(self.src, self.new_w, self.new_h)
    }
}

/// Output pixels per block of the horizontal pass.
const HB: usize = 16;
/// The most distinct source shifts a block may need to take the vector path (a scale of
/// 1.2 needs at most 5 for 16 pixels); blocks needing more take the scalar path.
const MAX_SHIFTS: usize = 8;

/// One block of [`HB`] output pixels of the horizontal pass: lane `i` reads the blended
/// row at `base + sel[i] + i` and one to its right, so the block is `MAX_SHIFTS` or fewer
/// contiguous loads, each kept in the lanes whose shift it is.
struct HBlock {
    base: usize,
    shifts: usize,
    sel: [u8; HB],
    /// The right neighbours' weights (0..=128).
    wx: [u16; HB],
}

/// The separable blend: per output row the two source rows blended over the whole width
/// (`vrow`, exact in 16 bits), then per output pixel its two neighbours in `vrow`. The
/// result is the exact four-tap sum rounded once, whatever the order of the two passes.
#[inline(always)]
fn resize_impl(src: &Plane, new_w: usize, new_h: usize) -> Plane {
    let sx = src.width as f64 / new_w as f64;
    let sy = src.height as f64 / new_h as f64;
    // Horizontal taps: left index and weight of the right neighbour (0..=128).
    let mut xi = Vec::with_capacity(new_w);
    let mut xw = Vec::with_capacity(new_w);
    for x in 0..new_w {
        let f = ((x as f64 + 0.5) * sx - 0.5).max(0.0);
        let mut i = f.floor() as usize;
        let mut w = ((f - i as f64) * 128.0).round() as u16;
        if i + 1 >= src.width {
            i = src.width - 1;
            w = 0;
        }
        xi.push(i);
        xw.push(w);
    }
    // `vrow` has one extra entry repeating the last, so `vrow[i + 1]` always exists and
    // equals the clamped right neighbour.
    let vlen = src.width + 1;
    let blocks: Vec<Option<HBlock>> = xi
        .chunks_exact(HB)
        .zip(xw.chunks_exact(HB))
        .map(|(taps, ws)| {
            let base = taps
                .iter()
                .enumerate()
                .map(|(i, &t)| t as isize - i as isize)
                .min()?;
            let base = usize::try_from(base).ok()?;
            let mut sel = [0u8; HB];
            let mut shifts = 0;
            for (i, (s, &t)) in sel.iter_mut().zip(taps).enumerate() {
                let d = t - i - base;
                shifts = shifts.max(d + 1);
                *s = u8::try_from(d).ok()?;
            }
            let mut wx = [0u16; HB];
            wx.copy_from_slice(ws);
            (shifts <= MAX_SHIFTS && base + shifts + HB <= vlen).then_some(HBlock {
                base,
                shifts,
                sel,
                wx,
            })
        })
        .collect();
    let mut vrow = vec![0u16; vlen];
    let mut out = vec![0u8; new_w * new_h];
    for y in 0..new_h {
        let f = ((y as f64 + 0.5) * sy - 0.5).max(0.0);
        let mut i = f.floor() as usize;
        let mut w = ((f - i as f64) * 128.0).round() as u16;
        if i + 1 >= src.height {
            i = src.height - 1;
            w = 0;
        }
        let r0 = src.row(i);
        let r1 = src.row((i + 1).min(src.height - 1));
        for ((v, &a), &b) in vrow.iter_mut().zip(r0).zip(r1) {
            *v = u16::from(a) * (128 - w) + u16::from(b) * w;
        }
        vrow[src.width] = vrow[src.width - 1];
        let dst = &mut out[y * new_w..(y + 1) * new_w];
        let scalar = |d: &mut u8, i: usize, wx: u16| {
            let v =
                u32::from(vrow[i]) * (128 - u32::from(wx)) + u32::from(vrow[i + 1]) * u32::from(wx);
            *d = ((v + (1 << 13)) >> 14) as u8;
        };
        let mut dchunks = dst.chunks_exact_mut(HB);
        for (((d, blk), taps), ws) in (&mut dchunks)
            .zip(&blocks)
            .zip(xi.chunks_exact(HB))
            .zip(xw.chunks_exact(HB))
        {
            let Some(blk) = blk else {
                for ((d, &i), &wx) in d.iter_mut().zip(taps).zip(ws) {
                    scalar(d, i, wx);
                }
                continue;
            };
            let mut l = [0u16; HB];
            let mut r = [0u16; HB];
            // Exactly one shift is each lane's, so masked ORs gather without branches.
            for s in 0..blk.shifts {
                let at = blk.base + s;
                let (a, b) = (&vrow[at..at + HB], &vrow[at + 1..at + 1 + HB]);
                let s = s as u8;
                for ((((l, r), &a), &b), &k) in l.iter_mut().zip(&mut r).zip(a).zip(b).zip(&blk.sel)
                {
                    let m = u16::from(k == s).wrapping_neg();
                    *l |= a & m;
                    *r |= b & m;
                }
            }
            let mut o = [0u8; HB];
            for (((o, &l), &r), &wx) in o.iter_mut().zip(&l).zip(&r).zip(&blk.wx) {
                let wx = u32::from(wx);
                let v = u32::from(l) * (128 - wx) + u32::from(r) * wx;
                *o = ((v + (1 << 13)) >> 14) as u8;
            }
            d.copy_from_slice(&o);
        }
        let done = new_w - dchunks.into_remainder().len();
        for ((d, &i), &wx) in dst[done..].iter_mut().zip(&xi[done..]).zip(&xw[done..]) {
            scalar(d, i, wx);
        }
    }
    Plane::new(new_w, new_h, out)
}

/// The integer 7-tap Gaussian, sigma 2, scaled to sum 256.
const GAUSS7: [u16; 7] = [18, 34, 49, 54, 49, 34, 18];

/// Reflect-101 index (`-1 -> 1`, `n -> n - 2`) for offsets of at most `n - 1` past an edge.
#[inline]
fn reflect101(i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    let mut i = i;
    loop {
        if i < 0 {
            i = -i;
        } else if i >= n {
            i = 2 * n - 2 - i;
        } else {
            return i as usize;
        }
    }
}

/// 7x7 Gaussian blur with sigma 2 (separable, integer, reflect-101 border), the smoothing
/// ORB applies before its binary tests (Rublee et al. 2011, section 4). Runs under `pulp`'s
/// instruction-set dispatch (AVX2 where the CPU has it).
pub(crate) fn gaussian7(src: &Plane) -> Plane {
    pulp::Arch::new().dispatch(Gauss7(src))
}

/// [`gaussian7`] as a [`pulp::WithSimd`] operation.
struct Gauss7<'a>(&'a Plane);

impl pulp::WithSimd for Gauss7<'_> {
    type Output = Plane;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Plane {
        gaussian7_impl(self.0)
    }
}

/// One output row of a 7-tap pass: `out[x] = (128 + sum_t GAUSS7[t] * taps[t][x]) >> 8`
/// over seven equally long input rows (the sum fits 16 bits: 255 * 256 + 128), the
/// symmetric taps summed before their one multiplication.
#[inline(always)]
fn taps7(out: &mut [u8], taps: [&[u8]; 7]) {
    let n = out.len();
    let [t0, t1, t2, t3, t4, t5, t6] = taps.map(|t| &t[..n]);
    let g = GAUSS7;
    let p = |a: u8, b: u8| u16::from(a) + u16::from(b);
    for i in 0..n {
        let acc = 128
            + g[0] * p(t0[i], t6[i])
            + g[1] * p(t1[i], t5[i])
            + g[2] * p(t2[i], t4[i])
            + g[3] * u16::from(t3[i]);
        out[i] = (acc >> 8) as u8;
    }
}

/// The body of [`gaussian7`]: a horizontal pass into a rounded 8-bit buffer (each row
/// padded by three reflected pixels a side), then a vertical pass.
#[inline(always)]
fn gaussian7_impl(src: &Plane) -> Plane {
    let (w, h) = (src.width, src.height);
    let mut tmp = vec![0u8; w * h];
    let mut padded = vec![0u8; w + 6];
    for (y, dst) in tmp.chunks_exact_mut(w).enumerate() {
        let row = src.row(y);
        padded[3..3 + w].copy_from_slice(row);
        for k in 0..3 {
            padded[k] = row[reflect101(k as isize - 3, w)];
            padded[w + 3 + k] = row[reflect101((w + k) as isize, w)];
        }
        let p = &padded[..];
        taps7(dst, std::array::from_fn(|t| &p[t..t + w]));
    }
    let mut out = vec![0u8; w * h];
    for (y, dst) in out.chunks_exact_mut(w).enumerate() {
        let tmp = &tmp[..];
        taps7(
            dst,
            std::array::from_fn(|t| {
                let sy = reflect101(y as isize + t as isize - 3, h);
                &tmp[sy * w..(sy + 1) * w]
            }),
        );
    }
    Plane::new(w, h, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_sums_to_one_and_keeps_constants() {
        assert_eq!(GAUSS7.iter().sum::<u16>(), 256);
        let p = Plane::new(9, 5, vec![77; 45]);
        assert_eq!(gaussian7(&p).data, vec![77; 45]);
        let p = Plane::new(1, 1, vec![5]);
        assert_eq!(gaussian7(&p).data, vec![5]);
    }

    #[test]
    fn resize_keeps_constants_and_ramps() {
        let p = Plane::new(12, 10, vec![200; 120]);
        let r = resize_bilinear(&p, 10, 8);
        assert!(r.data.iter().all(|&v| v == 200));
        // A horizontal ramp stays monotone.
        let data: Vec<u8> = (0..10)
            .flat_map(|_| (0..12).map(|x| (x * 20) as u8))
            .collect();
        let r = resize_bilinear(&Plane::new(12, 10, data), 10, 8);
        for row in r.data.chunks(10) {
            assert!(row.windows(2).all(|w| w[0] <= w[1]));
        }
    }

    /// The four-tap formula pixel by pixel, as the resize was first written.
    fn resize_reference(src: &Plane, new_w: usize, new_h: usize) -> Plane {
        let tap = |dst: usize, n_src: usize, n_dst: usize| {
            let f = ((dst as f64 + 0.5) * (n_src as f64 / n_dst as f64) - 0.5).max(0.0);
            let i = f.floor() as usize;
            if i + 1 >= n_src {
                (n_src - 1, 0u32)
            } else {
                (i, ((f - i as f64) * 128.0).round() as u32)
            }
        };
        let mut out = vec![0u8; new_w * new_h];
        for y in 0..new_h {
            let (iy, wy) = tap(y, src.height, new_h);
            let iy1 = (iy + 1).min(src.height - 1);
            for x in 0..new_w {
                let (ix, wx) = tap(x, src.width, new_w);
                let ix1 = (ix + 1).min(src.width - 1);
                let p = |yy: usize, xx: usize| u32::from(src.data[yy * src.width + xx]);
                let v = (p(iy, ix) * (128 - wy) + p(iy1, ix) * wy) * (128 - wx)
                    + (p(iy, ix1) * (128 - wy) + p(iy1, ix1) * wy) * wx;
                out[y * new_w + x] = ((v + (1 << 13)) >> 14) as u8;
            }
        }
        Plane::new(new_w, new_h, out)
    }

    #[test]
    fn resize_equals_the_four_tap_formula() {
        let mut s = 9u64;
        let mut noise = |n: usize| -> Vec<u8> {
            (0..n)
                .map(|_| {
                    s = s
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    (s >> 56) as u8
                })
                .collect()
        };
        // Pyramid steps of 1.2 (the vector path), factors up to 4 (the scalar fallback),
        // an upscale and one-pixel sides.
        for (w, h, nw, nh) in [
            (640, 480, 533, 400),
            (533, 400, 444, 333),
            (97, 64, 81, 53),
            (120, 90, 30, 23),
            (40, 30, 50, 37),
            (1, 9, 1, 7),
            (17, 1, 14, 1),
        ] {
            let p = Plane::new(w, h, noise(w * h));
            assert_eq!(
                resize_bilinear(&p, nw, nh),
                resize_reference(&p, nw, nh),
                "{w}x{h} -> {nw}x{nh}"
            );
        }
    }

    #[test]
    fn reflect_indices() {
        assert_eq!(reflect101(-1, 5), 1);
        assert_eq!(reflect101(-3, 5), 3);
        assert_eq!(reflect101(5, 5), 3);
        assert_eq!(reflect101(7, 5), 1);
        assert_eq!(reflect101(-2, 2), 0);
    }
}
