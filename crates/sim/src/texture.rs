//! Procedural textures written for this project (wood, brushed metal, printed plastic,
//! cardboard, fabric, circuit board, clutter, skin, ...), generated once from a seed and
//! sampled with wrap-around. Each is designed to give the feature detectors what a real
//! surface of that kind gives: ORB corners on prints, traces and clutter, straight edges on
//! boards and boxes, little texture on metal and screws.

use serde::{Deserialize, Serialize};

mod messy;

/// A texture: `width x height` texels (powers of two), packed `0x00RRGGBB`, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Texture {
    width_log2: u32,
    height_log2: u32,
    texels: Vec<u32>,
}

/// The procedural texture families, each with a palette.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TextureKind {
    /// Wood grain, stretched along u; `light`/`dark` ring colours.
    Wood {
        /// Light ring colour.
        light: [u8; 3],
        /// Dark ring colour.
        dark: [u8; 3],
    },
    /// Brushed metal: streaks along u around a base grey/tint.
    BrushedMetal {
        /// Base colour.
        base: [u8; 3],
    },
    /// Plastic with a printed pattern (labels, bars, squares): many corners.
    PrintedPlastic {
        /// Plastic colour.
        base: [u8; 3],
        /// Ink colour.
        ink: [u8; 3],
    },
    /// Cardboard: fibres, a printed border and tape.
    Cardboard,
    /// Woven fabric.
    Fabric {
        /// Thread colour.
        base: [u8; 3],
    },
    /// Circuit board: green solder mask, copper traces, pads and black chips.
    CircuitBoard,
    /// Background clutter: overlapping coloured boxes, discs and bars.
    Clutter,
    /// Skin for the demonstrator's hand.
    Skin,
    /// A nearly uniform colour with faint noise (low-texture objects).
    Plain {
        /// The colour.
        base: [u8; 3],
    },
    /// Painted wall: faint large-scale noise.
    Wall,
    /// A super messy background (the `background-messy` variation): layered saturated
    /// boxes, discs, rings, stripes and bars in a high-contrast palette.
    Messy,
}

/// Integer hash (splitmix64-style) of a lattice point with a seed.
fn hash(seed: u64, x: i64, y: i64) -> u64 {
    let mut z = seed
        ^ (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn unit(seed: u64, x: i64, y: i64) -> f32 {
    (hash(seed, x, y) >> 40) as f32 / (1u64 << 24) as f32
}

/// Smooth value noise in `[0, 1]`, lattice period `period` (texels), tiling over `wrap`.
fn value_noise(seed: u64, x: f32, y: f32, period: f32, wrap_x: i64, wrap_y: i64) -> f32 {
    let (fx, fy) = (x / period, y / period);
    let (x0, y0) = (fx.floor(), fy.floor());
    let (tx, ty) = (fx - x0, fy - y0);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let (ix, iy) = (x0 as i64, y0 as i64);
    let wx = (wrap_x as f32 / period).round().max(1.0) as i64;
    let wy = (wrap_y as f32 / period).round().max(1.0) as i64;
    let at = |i: i64, j: i64| unit(seed, i.rem_euclid(wx), j.rem_euclid(wy));
    let a = at(ix, iy) + (at(ix + 1, iy) - at(ix, iy)) * sx;
    let b = at(ix, iy + 1) + (at(ix + 1, iy + 1) - at(ix, iy + 1)) * sx;
    a + (b - a) * sy
}

fn mix(a: [u8; 3], b: [u8; 3], t: f32) -> [f32; 3] {
    let t = t.clamp(0.0, 1.0);
    [0, 1, 2].map(|i| f32::from(a[i]) * (1.0 - t) + f32::from(b[i]) * t)
}

fn pack(c: [f32; 3]) -> u32 {
    let q = |v: f32| v.clamp(0.0, 255.0) as u32;
    (q(c[0]) << 16) | (q(c[1]) << 8) | q(c[2])
}

fn scale(c: [f32; 3], s: f32) -> [f32; 3] {
    c.map(|v| v * s)
}

impl Texture {
    /// Width in texels.
    pub fn width(&self) -> u32 {
        1 << self.width_log2
    }

    /// Height in texels.
    pub fn height(&self) -> u32 {
        1 << self.height_log2
    }

    /// Raw texels, packed `0x00RRGGBB`.
    pub fn texels(&self) -> &[u32] {
        &self.texels
    }

    pub(crate) fn log2_sizes(&self) -> (u32, u32) {
        (self.width_log2, self.height_log2)
    }

    /// Samples the texel nearest to `(u, v)` (texture coordinates, 1.0 = one repeat), wrapping.
    pub fn sample(&self, u: f32, v: f32) -> u32 {
        let w = self.width() as f32;
        let h = self.height() as f32;
        let x = ((u * w) as i32 as u32) & (self.width() - 1);
        let y = ((v * h) as i32 as u32) & (self.height() - 1);
        self.texels[((y << self.width_log2) | x) as usize]
    }

    /// A single-colour texture.
    pub fn solid(rgb: [u8; 3]) -> Self {
        Self {
            width_log2: 0,
            height_log2: 0,
            texels: vec![pack(rgb.map(f32::from))],
        }
    }

    /// Generates a texture of a kind from a seed (deterministic: same seed, same texels).
    pub fn generate(kind: TextureKind, seed: u64) -> Self {
        let (wl, hl) = match kind {
            TextureKind::CircuitBoard | TextureKind::Clutter | TextureKind::Messy => (9, 9),
            TextureKind::Wood { .. } | TextureKind::BrushedMetal { .. } => (9, 8),
            _ => (8, 8),
        };
        let (w, h) = (1i64 << wl, 1i64 << hl);
        let mut texels = vec![0u32; (w * h) as usize];
        let field = |x: i64, y: i64| -> [f32; 3] {
            let (xf, yf) = (x as f32, y as f32);
            let n = |s: u64, p: f32| value_noise(seed ^ s, xf, yf, p, w, h);
            match kind {
                TextureKind::Wood { light, dark } => {
                    let warp = n(1, 64.0) * 1.4 + n(2, 16.0) * 0.25;
                    let rings =
                        ((yf / h as f32 * 9.0 + warp) * std::f32::consts::TAU).sin() * 0.5 + 0.5;
                    let streak = value_noise(seed ^ 3, xf, yf * 16.0, 32.0, w, h * 16);
                    let t = rings.powf(2.5) * 0.75 + streak * 0.25;
                    mix(light, dark, t)
                }
                TextureKind::BrushedMetal { base } => {
                    let streak = value_noise(seed ^ 4, xf, yf * 24.0, 48.0, w, h * 24);
                    let fine = unit(seed ^ 5, x / 4, y);
                    scale(base.map(f32::from), 0.85 + 0.2 * streak + 0.06 * fine)
                }
                TextureKind::PrintedPlastic { base, ink } => {
                    let mut c = scale(base.map(f32::from), 0.96 + 0.06 * n(6, 32.0));
                    // A printed label: a frame, bars of "text" and a few solid squares.
                    let (u, v) = (x % 128, y % 128);
                    let cell = (x / 128) * 7 + (y / 128) * 13;
                    let frame = (8..=119).contains(&u)
                        && (8..=119).contains(&v)
                        && !((14..=113).contains(&u) && (14..=113).contains(&v));
                    let bars = (24..104).contains(&u)
                        && (v - 24) % 16 < 6
                        && (24..96).contains(&v)
                        && (u - 24) < 30 + ((hash(seed, cell, v / 16) % 50) as i64);
                    let square = (24..52).contains(&u) && (100..110).contains(&v)
                        || (80..104).contains(&u) && (98..108).contains(&v);
                    if frame || bars || square {
                        c = ink.map(f32::from);
                    }
                    c
                }
                TextureKind::Cardboard => {
                    let fib = value_noise(seed ^ 7, xf * 0.25, yf * 3.0, 3.0, w / 4, h * 3);
                    let mut c = scale([184.0, 146.0, 98.0], 0.88 + 0.18 * n(8, 40.0) + 0.08 * fib);
                    let (u, v) = (x % 256, y % 256);
                    if (100..140).contains(&u) {
                        c = scale([205.0, 180.0, 140.0], 0.95 + 0.05 * fib); // tape
                    } else if (u % 64 < 3 && v > 16 && v < 240) || (v % 64 < 3 && u > 16 && u < 240)
                    {
                        c = [70.0, 52.0, 38.0]; // printed grid
                    }
                    c
                }
                TextureKind::Fabric { base } => {
                    let warp = ((xf * 0.8).sin() * 0.5 + 0.5) * ((yf * 0.8).cos() * 0.5 + 0.5);
                    let weave = if (x / 3 + y / 3) % 2 == 0 { 0.9 } else { 1.05 };
                    let c = scale(
                        base.map(f32::from),
                        weave * (0.85 + 0.25 * warp) * (0.9 + 0.2 * n(9, 24.0)),
                    );
                    // Seams every 128 texels give a few straight edges.
                    if x % 128 < 2 || y % 128 < 2 {
                        scale(c, 0.55)
                    } else {
                        c
                    }
                }
                TextureKind::CircuitBoard => circuit(seed, x, y),
                TextureKind::Clutter => clutter(seed, x, y),
                TextureKind::Messy => messy::messy(seed, x, y),
                TextureKind::Skin => {
                    let c = mix(
                        [224, 172, 140],
                        [196, 136, 108],
                        n(10, 48.0) * 0.7 + n(11, 8.0) * 0.3,
                    );
                    scale(c, 0.97 + 0.06 * unit(seed ^ 12, x, y))
                }
                TextureKind::Plain { base } => {
                    scale(base.map(f32::from), 0.97 + 0.05 * n(13, 64.0))
                }
                TextureKind::Wall => scale(
                    [206.0, 204.0, 196.0],
                    0.9 + 0.12 * n(14, 96.0) + 0.03 * n(15, 6.0),
                ),
            }
        };
        for y in 0..h {
            for x in 0..w {
                texels[(y * w + x) as usize] = pack(field(x, y));
            }
        }
        Self {
            width_log2: wl,
            height_log2: hl,
            texels,
        }
    }
}

/// Circuit board: traces on a 16-texel Manhattan grid, pads at their ends, chips.
fn circuit(seed: u64, x: i64, y: i64) -> [f32; 3] {
    let mask = [28.0, 96.0, 52.0];
    let copper = [196.0, 150.0, 70.0];
    let chip = [30.0, 30.0, 34.0];
    let silk = [230.0, 230.0, 220.0];
    // Chips: one per 128-cell, at a hashed position.
    let (cx, cy) = (x / 128, y / 128);
    let hsh = hash(seed ^ 21, cx, cy);
    let (ox, oy) = (16 + (hsh % 40) as i64, 16 + ((hsh >> 8) % 40) as i64);
    let (cw, ch) = (
        40 + ((hsh >> 16) % 30) as i64,
        24 + ((hsh >> 24) % 30) as i64,
    );
    let (lx, ly) = (x % 128, y % 128);
    if lx >= ox && lx < ox + cw && ly >= oy && ly < oy + ch {
        // Pin-1 dot in silk.
        if (lx - ox - 5).pow(2) + (ly - oy - 5).pow(2) < 6 {
            return silk;
        }
        return chip;
    }
    // Chip legs.
    if ly >= oy
        && ly < oy + ch
        && ((lx >= ox - 4 && lx < ox) || (lx >= ox + cw && lx < ox + cw + 4))
        && (ly - oy) % 6 < 3
    {
        return [200.0, 200.0, 205.0];
    }
    // Traces: horizontal on even grid rows, vertical on even columns, hashed on/off per cell.
    let (gx, gy) = (x / 16, y / 16);
    let (fx, fy) = (x % 16, y % 16);
    let on_h = hash(seed ^ 22, gx, gy).is_multiple_of(3) && (7..10).contains(&fy);
    let on_v = hash(seed ^ 23, gx, gy).is_multiple_of(4) && (7..10).contains(&fx);
    let pad =
        hash(seed ^ 24, gx, gy).is_multiple_of(5) && (4..12).contains(&fx) && (4..12).contains(&fy);
    if pad {
        if (6..10).contains(&fx) && (6..10).contains(&fy) {
            return [20.0, 20.0, 20.0];
        }
        return copper;
    }
    if on_h || on_v {
        return copper;
    }
    let v = 0.92 + 0.08 * unit(seed ^ 25, x / 2, y / 2);
    scale(mask, v)
}

/// Clutter: a dense arrangement of coloured axis-aligned boxes, discs and dark bars.
fn clutter(seed: u64, x: i64, y: i64) -> [f32; 3] {
    let palette: [[f32; 3]; 8] = [
        [180.0, 60.0, 50.0],
        [60.0, 110.0, 170.0],
        [220.0, 190.0, 70.0],
        [70.0, 140.0, 80.0],
        [150.0, 150.0, 150.0],
        [90.0, 70.0, 120.0],
        [230.0, 230.0, 225.0],
        [40.0, 40.0, 45.0],
    ];
    let mut c = [120.0, 112.0, 100.0];
    // Several layers of 64-cells, each holding one shape; later layers overwrite.
    for layer in 0..3i64 {
        let size = 96 - 24 * layer;
        let (gx, gy) = ((x + layer * 37) / size, (y + layer * 53) / size);
        let (lx, ly) = ((x + layer * 37) % size, (y + layer * 53) % size);
        let hsh = hash(seed ^ (31 + layer as u64), gx, gy);
        let col = palette[(hsh % 8) as usize];
        let (ox, oy) = (
            (hsh >> 8) % (size as u64 / 3),
            (hsh >> 16) % (size as u64 / 3),
        );
        let (w, h) = (
            size / 3 + ((hsh >> 24) % (size as u64 / 2)) as i64,
            size / 3 + ((hsh >> 32) % (size as u64 / 2)) as i64,
        );
        let (rx, ry) = (lx - ox as i64, ly - oy as i64);
        match (hsh >> 40) % 3 {
            0 if rx >= 0 && ry >= 0 && rx < w && ry < h => c = col,
            1 => {
                let r = w.min(h) / 2;
                if (rx - r).pow(2) + (ry - r).pow(2) < r * r {
                    c = col;
                }
            }
            2 if rx >= 0 && rx < w && (0..5).contains(&ry) => c = [35.0, 35.0, 40.0],
            _ => {}
        }
    }
    scale(c, 0.94 + 0.08 * unit(seed ^ 39, x / 2, y / 2))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_and_seed_dependent() {
        let k = TextureKind::Wood {
            light: [200, 160, 110],
            dark: [120, 80, 50],
        };
        let a = Texture::generate(k, 1);
        assert_eq!(a, Texture::generate(k, 1));
        assert_ne!(a, Texture::generate(k, 2));
        assert_eq!(a.texels().len(), (a.width() * a.height()) as usize);
    }

    #[test]
    fn sampling_wraps() {
        let t = Texture::generate(TextureKind::Clutter, 3);
        assert_eq!(t.sample(0.25, 0.5), t.sample(1.25, -0.5));
    }

    #[test]
    fn textured_kinds_have_contrast_plain_has_little() {
        let spread = |t: &Texture| {
            let l: Vec<f32> = t
                .texels()
                .iter()
                .map(|p| ((p >> 8) & 0xff) as f32)
                .collect();
            let m = l.iter().sum::<f32>() / l.len() as f32;
            (l.iter().map(|v| (v - m).powi(2)).sum::<f32>() / l.len() as f32).sqrt()
        };
        let board = Texture::generate(TextureKind::CircuitBoard, 1);
        let clutter = Texture::generate(TextureKind::Clutter, 1);
        let plain = Texture::generate(
            TextureKind::Plain {
                base: [150, 150, 150],
            },
            1,
        );
        let messy = Texture::generate(TextureKind::Messy, 1);
        assert!(spread(&board) > 20.0 && spread(&clutter) > 20.0);
        assert!(
            spread(&messy) > spread(&clutter),
            "the messy background is busier"
        );
        assert!(spread(&plain) < 5.0);
    }
}
