//! Normalised image coordinates (thesis eq. 7.1), homogeneous points and lines.

use crate::error::{Error, Result, finite};
use serde::{Deserialize, Serialize};

/// An image size in pixels; both dimensions are non-zero (checked at construction).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct ImageSize {
    width: u32,
    height: u32,
}

impl ImageSize {
    /// A checked image size; a zero dimension is [`Error::ZeroImageSize`].
    pub fn new(width: u32, height: u32) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(Error::ZeroImageSize { width, height });
        }
        Ok(Self { width, height })
    }

    /// Width in pixels.
    pub fn width(self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(self) -> u32 {
        self.height
    }

    /// Normalises a pixel position: `x = 2u/w - 1`, `y = 2v/h - 1` (eq. 7.1), so the image
    /// spans `[-1, 1]` on both axes. Pixel coordinates outside the image are allowed (a
    /// feature can be predicted off-screen) but must be finite.
    pub fn normalise(self, u_px: f64, v_px: f64) -> Result<Point> {
        let u = finite("u_px", u_px)?;
        let v = finite("v_px", v_px)?;
        Ok(Point {
            x: 2.0 * u / f64::from(self.width) - 1.0,
            y: 2.0 * v / f64::from(self.height) - 1.0,
        })
    }

    /// The inverse of [`ImageSize::normalise`]: pixel coordinates `(u, v)` of a point.
    pub fn to_pixels(self, p: Point) -> (f64, f64) {
        (
            (p.x + 1.0) * 0.5 * f64::from(self.width),
            (p.y + 1.0) * 0.5 * f64::from(self.height),
        )
    }
}

/// A point in normalised image coordinates; finite by construction through [`Point::new`].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Point {
    /// Normalised horizontal coordinate (`-1` left edge, `1` right edge).
    pub x: f64,
    /// Normalised vertical coordinate (`-1` top edge, `1` bottom edge).
    pub y: f64,
}

impl Point {
    /// A checked point: non-finite coordinates are [`Error::NonFinite`].
    pub fn new(x: f64, y: f64) -> Result<Self> {
        Ok(Self {
            x: finite("x", x)?,
            y: finite("y", y)?,
        })
    }

    /// The homogeneous form `(x, y, 1)`.
    pub fn homogeneous(self) -> [f64; 3] {
        [self.x, self.y, 1.0]
    }

    /// Whether both coordinates are finite (points built by field access are not checked).
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
}

/// Below this length (normalised units) two points do not define a line.
pub const MIN_LINE_LENGTH: f64 = 1e-12;

/// A homogeneous image line `a x + b y + c = 0` through two points, `l = p0 x p1`.
///
/// The orientation of `(a, b)` follows the order of the two points, so swapping them flips
/// the sign of every signed error built on the line (DECISIONS §4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Line {
    /// Coefficient of `x`.
    pub a: f64,
    /// Coefficient of `y`.
    pub b: f64,
    /// Constant term.
    pub c: f64,
}

impl Line {
    /// The line through `p0` and `p1`; coincident or non-finite points are an error.
    pub fn through(p0: Point, p1: Point) -> Result<Self> {
        if !p0.is_finite() || !p1.is_finite() {
            let bad = [p0.x, p0.y, p1.x, p1.y]
                .into_iter()
                .find(|v| !v.is_finite())
                .unwrap_or(f64::NAN);
            return Err(Error::NonFinite {
                field: "line point",
                value: bad,
            });
        }
        let l = Self::through_unchecked(p0, p1);
        if l.a.hypot(l.b) < MIN_LINE_LENGTH {
            return Err(Error::ZeroLengthLine { field: "line" });
        }
        Ok(l)
    }

    /// `p0 x p1` without checks (the caller guarantees distinct finite points).
    #[inline]
    pub(crate) fn through_unchecked(p0: Point, p1: Point) -> Self {
        // (x0, y0, 1) x (x1, y1, 1)
        Self {
            a: p0.y - p1.y,
            b: p1.x - p0.x,
            c: p0.x * p1.y - p0.y * p1.x,
        }
    }

    /// The unit normal `(a, b) / |(a, b)|`.
    pub fn unit_normal(self) -> [f64; 2] {
        let n = self.a.hypot(self.b);
        [self.a / n, self.b / n]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalisation_maps_corners_and_centre() {
        let s = ImageSize::new(640, 480).unwrap();
        assert_eq!(s.normalise(0.0, 0.0).unwrap(), Point { x: -1.0, y: -1.0 });
        assert_eq!(s.normalise(640.0, 480.0).unwrap(), Point { x: 1.0, y: 1.0 });
        assert_eq!(s.normalise(320.0, 240.0).unwrap(), Point { x: 0.0, y: 0.0 });
        let (u, v) = s.to_pixels(s.normalise(123.5, 77.25).unwrap());
        assert!((u - 123.5).abs() < 1e-12 && (v - 77.25).abs() < 1e-12);
    }

    #[test]
    fn bad_input_is_typed() {
        assert!(matches!(
            ImageSize::new(0, 480),
            Err(Error::ZeroImageSize { .. })
        ));
        let s = ImageSize::new(640, 480).unwrap();
        assert!(matches!(
            s.normalise(f64::NAN, 1.0),
            Err(Error::NonFinite { field: "u_px", .. })
        ));
        assert!(matches!(
            Point::new(0.0, f64::INFINITY),
            Err(Error::NonFinite { field: "y", .. })
        ));
        let p = Point { x: 0.1, y: 0.2 };
        assert!(matches!(
            Line::through(p, p),
            Err(Error::ZeroLengthLine { .. })
        ));
    }

    #[test]
    fn line_contains_its_points() {
        let p0 = Point::new(0.1, -0.3).unwrap();
        let p1 = Point::new(-0.7, 0.4).unwrap();
        let l = Line::through(p0, p1).unwrap();
        for p in [p0, p1] {
            let h = p.homogeneous();
            assert!((l.a * h[0] + l.b * h[1] + l.c * h[2]).abs() < 1e-15);
        }
    }
}
