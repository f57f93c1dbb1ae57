//! Low-level 8-bit image operations used by ORB: bilinear down-scaling for the scale
//! pyramid and the 7x7 Gaussian (sigma 2) that BRIEF samples. Row-slice code written so the
//! compiler vectorises the inner loops; no per-pixel allocation.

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
/// 1/128 steps, rounded. Preconditions: all sizes non-zero.
pub(crate) fn resize_bilinear(src: &Plane, new_w: usize, new_h: usize) -> Plane {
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
    // Vertical blend first over the whole source row (vectorises), then one horizontal
    // gather per output pixel.
    let mut vrow = vec![0u16; src.width];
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
        let dst = &mut out[y * new_w..(y + 1) * new_w];
        let last = src.width - 1;
        for ((d, &i), &wx) in dst.iter_mut().zip(&xi).zip(&xw) {
            let a = u32::from(vrow[i]);
            let b = u32::from(vrow[(i + 1).min(last)]);
            let v = a * (128 - u32::from(wx)) + b * u32::from(wx);
            *d = ((v + (1 << 13)) >> 14) as u8;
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
/// ORB applies before its binary tests (Rublee et al. 2011, section 4).
pub(crate) fn gaussian7(src: &Plane) -> Plane {
    let (w, h) = (src.width, src.height);
    // Horizontal pass into `tmp` (rounded to u8).
    let mut tmp = vec![0u8; w * h];
    let mut padded = vec![0u8; w + 6];
    let mut acc = vec![0u16; w];
    for y in 0..h {
        let row = src.row(y);
        padded[3..3 + w].copy_from_slice(row);
        for k in 0..3 {
            padded[k] = row[reflect101(k as isize - 3, w)];
            padded[w + 3 + k] = row[reflect101((w + k) as isize, w)];
        }
        acc.fill(128);
        for (t, &g) in GAUSS7.iter().enumerate() {
            let s = &padded[t..t + w];
            for (a, &v) in acc.iter_mut().zip(s) {
                *a += g * u16::from(v);
            }
        }
        for (d, &a) in tmp[y * w..(y + 1) * w].iter_mut().zip(&acc) {
            *d = (a >> 8) as u8;
        }
    }
    // Vertical pass.
    let mut out = vec![0u8; w * h];
    for y in 0..h {
        acc.fill(128);
        for (t, &g) in GAUSS7.iter().enumerate() {
            let sy = reflect101(y as isize + t as isize - 3, h);
            let s = &tmp[sy * w..(sy + 1) * w];
            for (a, &v) in acc.iter_mut().zip(s) {
                *a += g * u16::from(v);
            }
        }
        for (d, &a) in out[y * w..(y + 1) * w].iter_mut().zip(&acc) {
            *d = (a >> 8) as u8;
        }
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

    #[test]
    fn reflect_indices() {
        assert_eq!(reflect101(-1, 5), 1);
        assert_eq!(reflect101(-3, 5), 3);
        assert_eq!(reflect101(5, 5), 3);
        assert_eq!(reflect101(7, 5), 1);
        assert_eq!(reflect101(-2, 2), 0);
    }
}
