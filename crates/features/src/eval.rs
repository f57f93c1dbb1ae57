//! The standard homography protocol for keypoint detectors (Mikolajczyk & Schmid 2005;
//! Rublee et al. 2011), as `bench/reference/orb_opencv.py` runs it for OpenCV: each image is
//! warped by several random homographies (rotation within +-30 degrees, scale 0.75-1.3,
//! translation within +-30 px, perspective terms within +-2e-4, about the image centre),
//! with bilinear sampling and black outside; then
//!
//! - repeatability = share of the first view's keypoints (mapped by `H`) that have a
//!   second-view keypoint within 2.5 px,
//! - matching score = share of cross-checked Hamming matches whose second-view keypoint
//!   lies within 2.5 px of the mapped first-view keypoint,
//!
//! both over `max(min(n1, n2), 1)` where `n1` / `n2` count the keypoints of each view that
//! map inside the other view. The homographies come from a seeded ChaCha8 generator, so
//! the draws are deterministic but not numpy's.

use crate::error::{Error, Result};
use crate::matching::{MatchParams, match_hamming};
use crate::orb::{Descriptor, Keypoint, Orb};
use image::GrayImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Correspondence tolerance of the protocol in pixels.
pub const TOLERANCE_PX: f64 = 2.5;

/// A 3x3 homography mapping first-view pixels to second-view pixels (row-major).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Homography(pub [[f64; 3]; 3]);

impl Homography {
    /// Maps a pixel; `None` when it goes to infinity (or is not finite).
    pub fn apply(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let h = &self.0;
        let w = h[2][0] * x + h[2][1] * y + h[2][2];
        if w.abs() < 1e-12 {
            return None;
        }
        let u = (h[0][0] * x + h[0][1] * y + h[0][2]) / w;
        let v = (h[1][0] * x + h[1][1] * y + h[1][2]) / w;
        (u.is_finite() && v.is_finite()).then_some((u, v))
    }

    /// The inverse homography.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a singular matrix.
    pub fn inverse(&self) -> Result<Self> {
        let m = &self.0;
        let c = |r0: usize, r1: usize, c0: usize, c1: usize| {
            m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0]
        };
        let cof = [
            [c(1, 2, 1, 2), -c(0, 2, 1, 2), c(0, 1, 1, 2)],
            [-c(1, 2, 0, 2), c(0, 2, 0, 2), -c(0, 1, 0, 2)],
            [c(1, 2, 0, 1), -c(0, 2, 0, 1), c(0, 1, 0, 1)],
        ];
        let det = m[0][0] * cof[0][0] + m[0][1] * cof[1][0] + m[0][2] * cof[2][0];
        if det.abs() <= 1e-15 || !det.is_finite() {
            return Err(Error::InvalidParameter {
                field: "homography",
                reason: format!("singular (determinant {det})"),
            });
        }
        Ok(Self(cof.map(|row| row.map(|v| v / det))))
    }

    /// A random homography of the protocol about the centre `(cx, cy)`.
    pub fn random(rng: &mut impl Rng, cx: f64, cy: f64) -> Self {
        let a = rng.random_range(-30.0f64..30.0).to_radians();
        let s = rng.random_range(0.75f64..1.3);
        let (r00, r01, r10, r11) = (s * a.cos(), -s * a.sin(), s * a.sin(), s * a.cos());
        let tx = rng.random_range(-30.0..30.0);
        let ty = rng.random_range(-30.0..30.0);
        let p0 = rng.random_range(-2e-4..2e-4);
        let p1 = rng.random_range(-2e-4..2e-4);
        Self([
            [r00, r01, cx - (r00 * cx + r01 * cy) + tx],
            [r10, r11, cy - (r10 * cx + r11 * cy) + ty],
            [p0, p1, 1.0],
        ])
    }
}

/// Warps `img` by `h` into an image of the same size: `dst(p) = src(h^-1 p)`, bilinear,
/// black (0) outside the source — OpenCV's `warpPerspective` defaults.
///
/// # Errors
/// [`Error::InvalidParameter`] for a singular homography.
pub fn warp(img: &GrayImage, h: &Homography) -> Result<GrayImage> {
    let inv = h.inverse()?;
    let (w, hh) = img.dimensions();
    let src = img.as_raw();
    let (wu, hu) = (w as usize, hh as usize);
    let mut out = GrayImage::new(w, hh);
    for (x, y, px) in out.enumerate_pixels_mut() {
        let Some((sx, sy)) = inv.apply(f64::from(x), f64::from(y)) else {
            continue;
        };
        if sx <= -1.0 || sy <= -1.0 || sx >= wu as f64 || sy >= hu as f64 {
            continue;
        }
        let (x0, y0) = (sx.floor(), sy.floor());
        let (fx, fy) = (sx - x0, sy - y0);
        let at = |xi: f64, yi: f64| {
            if xi < 0.0 || yi < 0.0 || xi >= wu as f64 || yi >= hu as f64 {
                0.0
            } else {
                f64::from(src[yi as usize * wu + xi as usize])
            }
        };
        let v = at(x0, y0) * (1.0 - fx) * (1.0 - fy)
            + at(x0 + 1.0, y0) * fx * (1.0 - fy)
            + at(x0, y0 + 1.0) * (1.0 - fx) * fy
            + at(x0 + 1.0, y0 + 1.0) * fx * fy;
        px.0[0] = v.round().clamp(0.0, 255.0) as u8;
    }
    Ok(out)
}

/// Scores of one image pair.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairScores {
    /// Repeatability in `[0, 1]`.
    pub repeatability: f64,
    /// Matching score in `[0, 1]`.
    pub matching_score: f64,
    /// Keypoints in the first view.
    pub keypoints_first: usize,
    /// Keypoints in the second view.
    pub keypoints_second: usize,
}

/// Scores a pair of views related by `h` (first -> second) of size `width x height`.
///
/// # Errors
/// [`Error::LengthMismatch`] when keypoints and descriptors differ in number;
/// [`Error::InvalidParameter`] for a singular `h`.
pub fn score_pair(
    first: (&[Keypoint], &[Descriptor]),
    second: (&[Keypoint], &[Descriptor]),
    h: &Homography,
    width: u32,
    height: u32,
) -> Result<PairScores> {
    for (k, d) in [first, second] {
        if k.len() != d.len() {
            return Err(Error::LengthMismatch {
                what: "descriptors per keypoint",
                expected: k.len(),
                actual: d.len(),
            });
        }
    }
    let inv = h.inverse()?;
    let (w, hh) = (f64::from(width), f64::from(height));
    let inside =
        |p: Option<(f64, f64)>| p.filter(|&(x, y)| x >= 0.0 && x < w && y >= 0.0 && y < hh);
    let mapped: Vec<Option<(f64, f64)>> = first
        .0
        .iter()
        .map(|k| h.apply(f64::from(k.x), f64::from(k.y)))
        .collect();
    let n1 = mapped.iter().filter(|p| inside(**p).is_some()).count();
    let in2: Vec<bool> = second
        .0
        .iter()
        .map(|k| inside(inv.apply(f64::from(k.x), f64::from(k.y))).is_some())
        .collect();
    let n2 = in2.iter().filter(|&&b| b).count();
    let n = n1.min(n2).max(1) as f64;
    let near = |p: (f64, f64), k: &Keypoint| {
        (p.0 - f64::from(k.x)).hypot(p.1 - f64::from(k.y)) < TOLERANCE_PX
    };
    let repeated = mapped
        .iter()
        .filter_map(|p| inside(*p))
        .filter(|&p| second.0.iter().zip(&in2).any(|(k, &ok)| ok && near(p, k)))
        .count();
    let matches = match_hamming(first.1, second.1, &MatchParams::default())?;
    let good = matches
        .iter()
        .filter(|m| mapped[m.query].is_some_and(|p| near(p, &second.0[m.train])))
        .count();
    Ok(PairScores {
        repeatability: repeated as f64 / n,
        matching_score: good as f64 / n,
        keypoints_first: first.0.len(),
        keypoints_second: second.0.len(),
    })
}

/// The protocol's result for one image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageEval {
    /// The image's name (file name).
    pub name: String,
    /// Mean repeatability over the homographies.
    pub repeatability: f64,
    /// Mean matching score over the homographies.
    pub matching_score: f64,
    /// Each homography and its scores.
    pub pairs: Vec<(Homography, PairScores)>,
}

/// The protocol's result over a set of images.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Per image, in input order.
    pub images: Vec<ImageEval>,
    /// Mean repeatability over all pairs.
    pub repeatability: f64,
    /// Mean matching score over all pairs.
    pub matching_score: f64,
}

/// Runs the protocol: `n_homographies` warps per image from `seed`.
///
/// # Errors
/// Errors of [`Orb::detect_and_describe`] and [`warp`]; [`Error::InvalidParameter`] when
/// there are no images or no homographies.
pub fn evaluate(
    orb: &Orb,
    images: &[(String, GrayImage)],
    n_homographies: usize,
    seed: u64,
) -> Result<EvalReport> {
    if images.is_empty() || n_homographies == 0 {
        return Err(Error::InvalidParameter {
            field: "images / n_homographies",
            reason: "the protocol needs at least one image and one homography".to_string(),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(images.len());
    let (mut sum_r, mut sum_m, mut count) = (0.0, 0.0, 0usize);
    for (name, img) in images {
        let (k1, d1) = orb.detect_and_describe(img)?;
        let (w, h) = img.dimensions();
        let mut pairs = Vec::with_capacity(n_homographies);
        for _ in 0..n_homographies {
            let hm = Homography::random(&mut rng, f64::from(w) / 2.0, f64::from(h) / 2.0);
            let warped = warp(img, &hm)?;
            let (k2, d2) = orb.detect_and_describe(&warped)?;
            let s = score_pair((&k1, &d1), (&k2, &d2), &hm, w, h)?;
            sum_r += s.repeatability;
            sum_m += s.matching_score;
            count += 1;
            pairs.push((hm, s));
        }
        let n = pairs.len() as f64;
        out.push(ImageEval {
            name: name.clone(),
            repeatability: pairs.iter().map(|p| p.1.repeatability).sum::<f64>() / n,
            matching_score: pairs.iter().map(|p| p.1.matching_score).sum::<f64>() / n,
            pairs,
        });
    }
    Ok(EvalReport {
        images: out,
        repeatability: sum_r / count as f64,
        matching_score: sum_m / count as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::orb::OrbParams;
    use crate::synthetic;

    #[test]
    fn inverse_round_trips() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..20 {
            let h = Homography::random(&mut rng, 320.0, 240.0);
            let inv = h.inverse().unwrap();
            let (u, v) = h.apply(100.0, 200.0).unwrap();
            let (x, y) = inv.apply(u, v).unwrap();
            assert!((x - 100.0).abs() < 1e-9 && (y - 200.0).abs() < 1e-9);
        }
        assert!(Homography([[0.0; 3]; 3]).inverse().is_err());
    }

    #[test]
    fn identity_warp_is_exact_and_scores_are_perfect() {
        let img = synthetic::texture(320, 240, 8);
        let id = Homography([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        assert_eq!(warp(&img, &id).unwrap(), img);
        let orb = Orb::new(OrbParams::default()).unwrap();
        let (k, d) = orb.detect_and_describe(&img).unwrap();
        let s = score_pair((&k, &d), (&k, &d), &id, 320, 240).unwrap();
        assert_eq!(s.repeatability, 1.0);
        assert!(s.matching_score > 0.95, "{s:?}");
    }

    #[test]
    fn the_protocol_runs_and_is_deterministic() {
        let orb = Orb::new(OrbParams::default()).unwrap();
        let imgs = vec![("t".to_string(), synthetic::texture(320, 240, 1))];
        let r = evaluate(&orb, &imgs, 2, 11).unwrap();
        assert_eq!(r.images[0].pairs.len(), 2);
        assert!(r.repeatability > 0.2 && r.repeatability <= 1.0, "{r:?}");
        assert!(
            r.matching_score > 0.1 && r.matching_score <= r.repeatability + 1e-9,
            "{r:?}"
        );
        assert_eq!(evaluate(&orb, &imgs, 2, 11).unwrap(), r);
        assert!(evaluate(&orb, &[], 2, 11).is_err());
    }
}
