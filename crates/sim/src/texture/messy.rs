//! The `background-messy` variation's texture (Table 3.2 (3): "background is changed to a
//! super messy one"): layers of saturated shapes of many sizes — boxes, discs, rings,
//! striped patches and thin bars — in a high-contrast palette over a coarse checker, so the
//! table and the wall are full of corners, edges and colours.

use super::{hash, scale, unit};

const PALETTE: [[f32; 3]; 10] = [
    [20.0, 20.0, 24.0],
    [245.0, 245.0, 240.0],
    [220.0, 30.0, 30.0],
    [250.0, 210.0, 20.0],
    [20.0, 60.0, 200.0],
    [20.0, 160.0, 60.0],
    [210.0, 40.0, 170.0],
    [30.0, 190.0, 210.0],
    [245.0, 120.0, 20.0],
    [90.0, 30.0, 140.0],
];

fn pick(h: u64) -> [f32; 3] {
    PALETTE[(h % PALETTE.len() as u64) as usize]
}

/// The colour of texel `(x, y)`; cells are powers of two, so the texture tiles.
pub(super) fn messy(seed: u64, x: i64, y: i64) -> [f32; 3] {
    let mut c = pick(hash(seed ^ 51, x / 32, y / 32));
    for (layer, size) in [128i64, 64, 64, 32, 32, 16].into_iter().enumerate() {
        let l = layer as i64;
        let (sx, sy) = (x + l * 37, y + l * 53);
        let (gx, gy) = (sx.div_euclid(size), sy.div_euclid(size));
        let (lx, ly) = (sx.rem_euclid(size), sy.rem_euclid(size));
        let h = hash(seed ^ (60 + layer as u64), gx, gy);
        let col = pick(h >> 4);
        let (ox, oy) = ((h >> 12) as i64 % (size / 4), (h >> 20) as i64 % (size / 4));
        let (w, ht) = (
            size / 3 + (h >> 28) as i64 % (size / 2),
            size / 3 + (h >> 36) as i64 % (size / 2),
        );
        let (rx, ry) = (lx - ox, ly - oy);
        let inside = rx >= 0 && ry >= 0 && rx < w && ry < ht;
        let r = w.min(ht) / 2;
        let d2 = (rx - r).pow(2) + (ry - r).pow(2);
        match (h >> 44) % 6 {
            0 if inside => c = col,
            1 if d2 < r * r => c = col,
            2 if d2 < r * r && d2 > (r * 6 / 10).pow(2) => c = col,
            3 if inside => {
                c = if ((rx + ry) / 4) % 2 == 0 {
                    col
                } else {
                    pick(h >> 52)
                }
            }
            4 if rx >= 0 && rx < w && (0..3).contains(&ry) => c = pick(h >> 52),
            _ => {}
        }
    }
    scale(c, 0.93 + 0.1 * unit(seed ^ 59, x / 2, y / 2))
}
