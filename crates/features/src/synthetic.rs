//! Seeded procedural test images (textures, rendered edges, noise) for tests, benches and
//! demos — nothing is fetched at run time. Same seed, same pixels.

use image::GrayImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A photograph-like texture: a smooth background, `~w*h/2000` overlapping rectangles and
/// discs of random grey levels (corners and edges at many scales), then fine noise of
/// +-6 grey levels. Sizes of zero give an empty image.
pub fn texture(width: u32, height: u32, seed: u64) -> GrayImage {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (w, h) = (width as usize, height as usize);
    let mut buf = vec![0f32; w * h];
    let gx: f32 = rng.random_range(-0.2..0.2);
    let gy: f32 = rng.random_range(-0.2..0.2);
    for y in 0..h {
        for x in 0..w {
            buf[y * w + x] = 128.0 + gx * x as f32 + gy * y as f32;
        }
    }
    let shapes = (w * h / 2000).max(4);
    let max_r = (w.min(h) as f32 / 6.0).max(2.0);
    for _ in 0..shapes {
        let cx = rng.random_range(0.0..w.max(1) as f32);
        let cy = rng.random_range(0.0..h.max(1) as f32);
        let r = rng.random_range(2.0..max_r) * rng.random_range(0.2f32..1.0);
        let level: f32 = rng.random_range(0.0..255.0);
        let disc = rng.random_bool(0.4);
        let (x0, x1) = ((cx - r).max(0.0) as usize, ((cx + r) as usize + 1).min(w));
        let (y0, y1) = ((cy - r).max(0.0) as usize, ((cy + r) as usize + 1).min(h));
        let ar: f32 = rng.random_range(0.4..1.0);
        for y in y0..y1 {
            for x in x0..x1 {
                let (dx, dy) = (x as f32 - cx, (y as f32 - cy) / ar);
                if !disc && dy.abs() <= r || disc && dx * dx + dy * dy <= r * r {
                    buf[y * w + x] = level;
                }
            }
        }
    }
    let data = buf
        .iter()
        .map(|&v| {
            (v + rng.random_range(-6.0f32..6.0))
                .round()
                .clamp(0.0, 255.0) as u8
        })
        .collect();
    GrayImage::from_raw(width, height, data).unwrap_or_default()
}

/// Uniform white noise in `0..=255`.
pub fn noise(width: u32, height: u32, seed: u64) -> GrayImage {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let data = (0..width as usize * height as usize)
        .map(|_| rng.random::<u8>())
        .collect();
    GrayImage::from_raw(width, height, data).unwrap_or_default()
}

/// Gaussian-distributed noise of standard deviation `sigma` around a constant `mean`.
pub fn gaussian_noise(width: u32, height: u32, mean: f32, sigma: f32, seed: u64) -> GrayImage {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let data = (0..width as usize * height as usize)
        .map(|_| {
            let u1: f32 = rng.random::<f32>().max(1e-12);
            let u2: f32 = rng.random::<f32>();
            let g = (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos();
            (mean + sigma * g).round().clamp(0.0, 255.0) as u8
        })
        .collect();
    GrayImage::from_raw(width, height, data).unwrap_or_default()
}

/// A filled convex polygon (vertices in pixels, either winding) of grey `inside` on a
/// background `outside`, antialiased by 4x4 supersampling so its edges sit at subpixel
/// positions — straight edges of known geometry for the segment detector.
pub fn polygon(
    width: u32,
    height: u32,
    vertices: &[(f32, f32)],
    inside: u8,
    outside: u8,
) -> GrayImage {
    let n = vertices.len();
    let area: f32 = (0..n)
        .map(|i| {
            let (a, b) = (vertices[i], vertices[(i + 1) % n]);
            a.0 * b.1 - b.0 * a.1
        })
        .sum();
    let sign = if area >= 0.0 { 1.0 } else { -1.0 };
    let contains = |x: f32, y: f32| {
        n >= 3
            && (0..n).all(|i| {
                let (a, b) = (vertices[i], vertices[(i + 1) % n]);
                sign * ((b.0 - a.0) * (y - a.1) - (b.1 - a.1) * (x - a.0)) >= 0.0
            })
    };
    let mut img = GrayImage::new(width, height);
    for (x, y, px) in img.enumerate_pixels_mut() {
        let mut hits = 0u32;
        for sy in 0..4 {
            for sx in 0..4 {
                // Pixel (x, y) covers [x - 0.5, x + 0.5] (centres at integers).
                let fx = x as f32 - 0.5 + (sx as f32 + 0.5) / 4.0;
                let fy = y as f32 - 0.5 + (sy as f32 + 0.5) / 4.0;
                hits += u32::from(contains(fx, fy));
            }
        }
        let v = (f32::from(outside) * (16 - hits) as f32 + f32::from(inside) * hits as f32) / 16.0;
        px.0[0] = v.round() as u8;
    }
    img
}
