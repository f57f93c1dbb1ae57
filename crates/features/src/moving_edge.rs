//! Moving-edge line tracking (Bouthemy 1989; the tracker ViSP calls `vpMeLine`, which the
//! thesis's hand-tracking baseline runs beside its KLT point tracker, 5.5): a straight edge
//! is followed by searching, at sample sites along it, for the same edge along the normal in
//! the next frame, and fitting a line to what was found.
//!
//! A point tracker on a segment's endpoints fails where an edge is most often used: the
//! endpoints of a tool's silhouette edge are corners whose windows are half background, and
//! one of them may be hidden (by the gripper, by the tool's own rotation) while the edge
//! itself stays in view. The edge's direction is what a line-to-line constraint measures;
//! the moving-edge tracker measures it from every visible site of the edge.
//!
//! Per frame ([`track_line`]):
//! 1. Sites every `site_step_px` along the previous segment, `end_margin_px` in from its
//!    ends. Each site's edge contrast in the previous frame is the grey-level difference
//!    across the edge, `I(s + n) - I(s - n)` averaged over a short tangential run (`n` the
//!    unit normal); a site below `min_contrast_grey` is not on the edge (hidden or faded)
//!    and is skipped.
//! 2. In the next frame each site is searched along the normal, from its position moved by
//!    the caller's guess of the segment's motion, `search_px` each way in half-pixel steps:
//!    the offset of largest contrast among those of the previous contrast's sign, above
//!    `min_contrast_grey` and within `contrast_ratio` of the previous contrast (ViSP's
//!    likelihood test: the same edge, not another of the other polarity or strength),
//!    refined to a sub-pixel offset by a parabola through its neighbours.
//! 3. A line is fitted to the found sites by least squares, dropping the site farthest from
//!    it while it is more than `max_site_residual_px` off (worst first), down to
//!    `min_sites`.
//! 4. The new endpoints are the guessed endpoints projected onto the fitted line: an edge
//!    fixes its position across itself and its direction, not its motion along itself,
//!    which the caller's guess (a point tracker's, a rigid group's) provides.
//!
//! Preconditions: the edge is straight, longer than `2 end_margin_px + 2 site_step_px`,
//! and moves less than `search_px` across itself beyond the guess between the frames.

use crate::error::{Error, Result};
use image::GrayImage;
use serde::{Deserialize, Serialize};

/// Settings of [`track_line`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MovingEdgeParams {
    /// Distance between sample sites along the edge (default 2 px; ViSP's default sample
    /// step is 10 px on 640-px images, the simulator's tool edges are 20-60 px long).
    pub site_step_px: f64,
    /// Sites start and end this far in from the segment's ends (default 2 px: the corners
    /// are where the silhouette turns).
    pub end_margin_px: f64,
    /// Search range along the normal each way, beyond the guess (default 4 px).
    pub search_px: f64,
    /// Half length of the tangential run over which a site's contrast is averaged
    /// (default 2 px: a 5-pixel oriented mask, ViSP's default mask size).
    pub mask_half_length_px: f64,
    /// Smallest contrast across the edge, grey levels (default 12).
    pub min_contrast_grey: f64,
    /// A found contrast must lie within this factor of the site's previous contrast
    /// (default 2: between half and twice).
    pub contrast_ratio: f64,
    /// Sites farther than this from the fitted line are dropped (default 1 px).
    pub max_site_residual_px: f64,
    /// Fewest sites the line is fitted to (default 4).
    pub min_sites: usize,
}

impl Default for MovingEdgeParams {
    fn default() -> Self {
        Self {
            site_step_px: 2.0,
            end_margin_px: 2.0,
            search_px: 4.0,
            mask_half_length_px: 2.0,
            min_contrast_grey: 12.0,
            contrast_ratio: 2.0,
            max_site_residual_px: 1.0,
            min_sites: 4,
        }
    }
}

impl MovingEdgeParams {
    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |field: &'static str, reason: String| Err(Error::InvalidParameter { field, reason });
        for (field, v) in [
            ("site_step_px", self.site_step_px),
            ("search_px", self.search_px),
            ("mask_half_length_px", self.mask_half_length_px),
            ("min_contrast_grey", self.min_contrast_grey),
            ("max_site_residual_px", self.max_site_residual_px),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("{v} is not a positive number"));
            }
        }
        if !(self.end_margin_px.is_finite() && self.end_margin_px >= 0.0) {
            return bad(
                "end_margin_px",
                format!("{} is not a non-negative number", self.end_margin_px),
            );
        }
        if !(self.contrast_ratio.is_finite() && self.contrast_ratio > 1.0) {
            return bad(
                "contrast_ratio",
                format!("{} must be finite and > 1", self.contrast_ratio),
            );
        }
        if self.min_sites < 2 {
            return bad(
                "min_sites",
                format!("{} must be at least 2", self.min_sites),
            );
        }
        if self.search_px > 50.0 || self.site_step_px > 100.0 {
            return bad(
                "search_px",
                "search_px <= 50 and site_step_px <= 100".into(),
            );
        }
        Ok(())
    }
}

/// The result of following one segment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LineTrack {
    /// The new endpoints (pixels): the guessed endpoints projected onto the fitted line, or
    /// the guess itself when the edge was lost.
    pub endpoints_px: [[f64; 2]; 2],
    /// Whether the edge was found (at least `min_sites` sites on one line).
    pub found: bool,
    /// Sites on the edge in the previous frame (contrast high enough).
    pub sites: usize,
    /// Sites the line was fitted to.
    pub inliers: usize,
}

/// Bilinear sample, `None` off the image.
fn sample(img: &GrayImage, x: f64, y: f64) -> Option<f64> {
    let (w, h) = (f64::from(img.width()), f64::from(img.height()));
    if !(x.is_finite() && y.is_finite() && x >= 0.0 && y >= 0.0 && x <= w - 1.0 && y <= h - 1.0) {
        return None;
    }
    let (fx, fy) = (x.floor(), y.floor());
    let (ax, ay) = (x - fx, y - fy);
    let (i, j) = (fx as u32, fy as u32);
    let (i1, j1) = ((i + 1).min(img.width() - 1), (j + 1).min(img.height() - 1));
    let at = |i: u32, j: u32| f64::from(img.get_pixel(i, j).0[0]);
    let top = at(i, j) * (1.0 - ax) + at(i1, j) * ax;
    let bottom = at(i, j1) * (1.0 - ax) + at(i1, j1) * ax;
    Some(top * (1.0 - ay) + bottom * ay)
}

/// The contrast across the edge at `s` (direction `u`, normal `n`): `I(s + n) - I(s - n)`
/// averaged over the tangential run `s + t u`, `|t| <= half`.
fn contrast(img: &GrayImage, s: [f64; 2], u: [f64; 2], n: [f64; 2], half: f64) -> Option<f64> {
    let steps = half.floor() as i32;
    let mut sum = 0.0;
    for k in -steps..=steps {
        let t = f64::from(k);
        let c = [s[0] + t * u[0], s[1] + t * u[1]];
        let plus = sample(img, c[0] + n[0], c[1] + n[1])?;
        let minus = sample(img, c[0] - n[0], c[1] - n[1])?;
        sum += plus - minus;
    }
    Some(sum / f64::from(2 * steps + 1))
}

/// Least-squares line through `pts` (at least two): a point on it and its unit direction.
fn fit_line(pts: &[[f64; 2]]) -> Option<([f64; 2], [f64; 2])> {
    let n = pts.len() as f64;
    if pts.len() < 2 {
        return None;
    }
    let m = pts
        .iter()
        .fold([0.0, 0.0], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in pts {
        let (dx, dy) = (p[0] - m[0], p[1] - m[1]);
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    // The direction of largest spread: the principal axis of the scatter.
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let d = [angle.cos(), angle.sin()];
    (sxx + syy > 1e-9 && d.iter().all(|v| v.is_finite())).then_some((m, d))
}

fn residual(p: [f64; 2], line: ([f64; 2], [f64; 2])) -> f64 {
    let (m, d) = line;
    ((p[0] - m[0]) * d[1] - (p[1] - m[1]) * d[0]).abs()
}

fn project(p: [f64; 2], line: ([f64; 2], [f64; 2])) -> [f64; 2] {
    let (m, d) = line;
    let t = (p[0] - m[0]) * d[0] + (p[1] - m[1]) * d[1];
    [m[0] + t * d[0], m[1] + t * d[1]]
}

/// Follows the edge along the segment `previous` of frame `prev` into frame `next`, where
/// the caller guesses the segment's endpoints at `guess` (module docs).
///
/// # Errors
/// [`Error::SizeMismatch`] for frames of different sizes, [`Error::NonFinite`] for a
/// non-finite endpoint, [`Error::InvalidParameter`] for bad settings.
pub fn track_line(
    prev: &GrayImage,
    next: &GrayImage,
    previous: [[f64; 2]; 2],
    guess: [[f64; 2]; 2],
    params: &MovingEdgeParams,
) -> Result<LineTrack> {
    params.validate()?;
    if prev.dimensions() != next.dimensions() {
        let (a, b) = (prev.dimensions(), next.dimensions());
        return Err(Error::SizeMismatch {
            what: "moving-edge frames",
            first_width: a.0,
            first_height: a.1,
            second_width: b.0,
            second_height: b.1,
        });
    }
    for v in previous.iter().chain(&guess).flatten() {
        if !v.is_finite() {
            return Err(Error::NonFinite {
                field: "moving-edge endpoint",
                value: *v,
            });
        }
    }
    let lost = |sites| LineTrack {
        endpoints_px: guess,
        found: false,
        sites,
        inliers: 0,
    };
    let [a, b] = previous;
    let len = (b[0] - a[0]).hypot(b[1] - a[1]);
    let usable = len - 2.0 * params.end_margin_px;
    if usable <= params.site_step_px {
        return Ok(lost(0));
    }
    let u = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
    let n = [-u[1], u[0]];
    let [ga, gb] = guess;
    let glen = (gb[0] - ga[0]).hypot(gb[1] - ga[1]);
    if glen <= 1e-9 {
        return Ok(lost(0));
    }
    // The guessed segment's frame: each site keeps its fraction along the segment.
    let gu = [(gb[0] - ga[0]) / glen, (gb[1] - ga[1]) / glen];
    let gn = [-gu[1], gu[0]];
    let count = (usable / params.site_step_px).floor() as usize + 1;
    let half = params.mask_half_length_px;
    let mut found = Vec::new();
    let mut sites = 0;
    for k in 0..count {
        let t = params.end_margin_px + k as f64 * params.site_step_px;
        let s = [a[0] + t * u[0], a[1] + t * u[1]];
        let Some(c0) = contrast(prev, s, u, n, half) else {
            continue;
        };
        if c0.abs() < params.min_contrast_grey {
            continue;
        }
        sites += 1;
        let frac = t / len;
        let g = [ga[0] + frac * glen * gu[0], ga[1] + frac * glen * gu[1]];
        // The offsets along the normal, half a pixel apart, and their contrasts.
        let steps = (params.search_px * 2.0).round() as i32;
        let mut best: Option<(i32, f64)> = None;
        let mut values = Vec::with_capacity((2 * steps + 1) as usize);
        for j in -steps..=steps {
            let off = f64::from(j) * 0.5;
            let q = [g[0] + off * gn[0], g[1] + off * gn[1]];
            let c = contrast(next, q, gu, gn, half);
            values.push(c);
            let Some(c) = c else { continue };
            let same_sign = c * c0 > 0.0;
            let ratio = c.abs() / c0.abs();
            if same_sign
                && c.abs() >= params.min_contrast_grey
                && ratio <= params.contrast_ratio
                && ratio >= 1.0 / params.contrast_ratio
                && best.is_none_or(|(_, bc)| c.abs() > bc.abs())
            {
                best = Some((j, c));
            }
        }
        let Some((j, _)) = best else { continue };
        // Sub-pixel: a parabola through the contrast at the best offset and its neighbours.
        let at = |jj: i32| values.get((jj + steps) as usize).copied().flatten();
        let mut off = f64::from(j) * 0.5;
        if let (Some(l), Some(m), Some(r)) = (at(j - 1), at(j), at(j + 1)) {
            let (l, m, r) = (l.abs(), m.abs(), r.abs());
            let denom = l - 2.0 * m + r;
            if denom < 0.0 {
                off += 0.5 * (0.5 * (l - r) / denom).clamp(-0.5, 0.5);
            }
        }
        found.push([g[0] + off * gn[0], g[1] + off * gn[1]]);
    }
    // Worst first: drop the site farthest from the fitted line while it is too far.
    loop {
        if found.len() < params.min_sites {
            return Ok(lost(sites));
        }
        let Some(line) = fit_line(&found) else {
            return Ok(lost(sites));
        };
        let worst = found
            .iter()
            .enumerate()
            .map(|(i, p)| (i, residual(*p, line)))
            .max_by(|x, y| x.1.total_cmp(&y.1));
        match worst {
            Some((i, r)) if r > params.max_site_residual_px => {
                found.swap_remove(i);
            }
            _ => {
                return Ok(LineTrack {
                    endpoints_px: [project(ga, line), project(gb, line)],
                    found: true,
                    sites,
                    inliers: found.len(),
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic;

    /// A textured background with a bright half-plane to the right of the line through `c`
    /// at `angle` (radians from the image's x axis), anti-aliased over one pixel.
    fn edge_image(background: &GrayImage, c: [f64; 2], angle: f64) -> GrayImage {
        let mut img = background.clone();
        let (dx, dy) = (angle.cos(), angle.sin());
        for (x, y, px) in img.enumerate_pixels_mut() {
            let side = (f64::from(x) - c[0]) * dy - (f64::from(y) - c[1]) * dx;
            let a = (side + 0.5).clamp(0.0, 1.0);
            px.0[0] = (a * 230.0 + (1.0 - a) * f64::from(px.0[0])).round() as u8;
        }
        img
    }

    fn angle_of(e: [[f64; 2]; 2]) -> f64 {
        (e[1][1] - e[0][1]).atan2(e[1][0] - e[0][0])
    }

    #[test]
    fn an_edge_is_followed_through_a_rotation_and_a_shift() {
        let bg = synthetic::texture(160, 160, 5);
        let (mut c, mut angle) = ([80.0, 80.0], 1.2f64);
        let seg = |c: [f64; 2], a: f64| {
            [
                [c[0] - 25.0 * a.cos(), c[1] - 25.0 * a.sin()],
                [c[0] + 25.0 * a.cos(), c[1] + 25.0 * a.sin()],
            ]
        };
        let mut tracked = seg(c, angle);
        let params = MovingEdgeParams::default();
        let mut frame = edge_image(&bg, c, angle);
        for _ in 0..20 {
            let (nc, na) = ([c[0] + 0.9, c[1] - 0.4], angle + 0.01);
            let next = edge_image(&bg, nc, na);
            // The guess: no motion at all (the search finds the edge within its range).
            let t = track_line(&frame, &next, tracked, tracked, &params).unwrap();
            assert!(t.found, "{t:?}");
            tracked = t.endpoints_px;
            (c, angle, frame) = (nc, na, next);
        }
        let err = (angle_of(tracked) - angle).abs();
        assert!(err < 0.01, "angle {} vs {angle}", angle_of(tracked));
        // The tracked line passes through the true edge.
        let mid = [
            (tracked[0][0] + tracked[1][0]) / 2.0,
            (tracked[0][1] + tracked[1][1]) / 2.0,
        ];
        let off = ((mid[0] - c[0]) * angle.sin() - (mid[1] - c[1]) * angle.cos()).abs();
        assert!(off < 0.5, "{off}");
    }

    #[test]
    fn a_half_hidden_edge_keeps_its_direction_and_a_vanished_one_is_lost() {
        let bg = synthetic::texture(160, 160, 9);
        let (c, angle) = ([80.0, 80.0], 0.4f64);
        let seg = [
            [c[0] - 30.0 * angle.cos(), c[1] - 30.0 * angle.sin()],
            [c[0] + 30.0 * angle.cos(), c[1] + 30.0 * angle.sin()],
        ];
        let frame = edge_image(&bg, c, angle);
        let mut next = edge_image(&bg, [c[0] + 0.5, c[1] + 0.5], angle);
        // Something flat covers the segment's second half in the new frame.
        for (x, y, px) in next.enumerate_pixels_mut() {
            if f64::from(x) > c[0] + 2.0 && (f64::from(y) - c[1]).abs() < 40.0 {
                px.0[0] = 128;
            }
        }
        let t = track_line(&frame, &next, seg, seg, &MovingEdgeParams::default()).unwrap();
        assert!(t.found && t.inliers < t.sites, "{t:?}");
        assert!((angle_of(t.endpoints_px) - angle).abs() < 0.02);
        // On a frame without the edge nothing is found; the guess is returned.
        let t = track_line(&frame, &bg, seg, seg, &MovingEdgeParams::default()).unwrap();
        assert!(!t.found);
        assert_eq!(t.endpoints_px, seg);
        let bad = [[f64::NAN, 0.0], [1.0, 1.0]];
        assert!(track_line(&frame, &next, bad, seg, &MovingEdgeParams::default()).is_err());
    }
}
