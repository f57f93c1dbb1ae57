//! The three geometric constraints (thesis 2.2, 7.2.4; DECISIONS §1-§5) and tasks that stack
//! them.
//!
//! Modelled the way ViSP models visual features: each constraint has a dimension (its DOF)
//! and a signed error; a [`Task`] is a conjunction that stacks the errors of its constraints
//! into one vector, which is all a controller sees.

use crate::coords::{Line, MIN_LINE_LENGTH, Point};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// The constraint types of the thesis.
///
/// Named `pp`, `pl`, `ll` in files and on the command line (with the `clap` feature,
/// `clap::ValueEnum`, which also accepts the long names `point-to-point`, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum ConstraintKind {
    /// Point-to-point: `[y1], [y2]`, error `y2 - y1`.
    #[serde(rename = "pp")]
    #[cfg_attr(feature = "clap", value(name = "pp", alias = "point-to-point"))]
    PointToPoint,
    /// Point-to-line: `[y1], [y2, y3]`, signed distance of `y1` to the line `y2 x y3`.
    #[serde(rename = "pl")]
    #[cfg_attr(feature = "clap", value(name = "pl", alias = "point-to-line"))]
    PointToLine,
    /// Line-to-line parallel: `[y1, y2], [y3, y4]`, sine of the angle between the lines.
    #[serde(rename = "ll")]
    #[cfg_attr(feature = "clap", value(name = "ll", alias = "line-to-line"))]
    LineToLine,
}

impl ConstraintKind {
    /// All kinds, in the order PP, PL, LL.
    pub const ALL: [ConstraintKind; 3] = [Self::PointToPoint, Self::PointToLine, Self::LineToLine];

    /// Number of rows this constraint contributes to a task's stacked error (its DOF).
    pub fn dim(self) -> usize {
        match self {
            Self::PointToPoint => 2,
            Self::PointToLine | Self::LineToLine => 1,
        }
    }

    /// Number of image points the constraint is defined on (its graph's node count).
    pub fn point_count(self) -> usize {
        match self {
            Self::PointToPoint => 2,
            Self::PointToLine => 3,
            Self::LineToLine => 4,
        }
    }

    /// Short lowercase name: `pp`, `pl`, `ll`.
    pub fn short_name(self) -> &'static str {
        match self {
            Self::PointToPoint => "pp",
            Self::PointToLine => "pl",
            Self::LineToLine => "ll",
        }
    }
}

/// Which form of the point-to-line error to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlForm {
    /// `y1 . l / sqrt(a^2 + b^2)`: a signed distance in normalised image units, independent
    /// of the line's length (DECISIONS §2; the default).
    #[default]
    Normalised,
    /// The thesis's eq. 7.3 as printed, `y1 . (y2 x y3)`: scales with the segment length.
    Unnormalised,
}

/// PP error `y2 - y1` (2 rows). Swapping the points flips the sign.
#[inline]
pub fn pp_error(y1: Point, y2: Point) -> [f64; 2] {
    [y2.x - y1.x, y2.y - y1.y]
}

/// PL error of point `y1` against the line through `y2`, `y3` (1 row).
///
/// Precondition: `y2 != y3` (else [`Error::ZeroLengthLine`]). Swapping `y2`, `y3` flips the sign.
#[inline]
pub fn pl_error(y1: Point, y2: Point, y3: Point, form: PlForm) -> Result<f64> {
    let l = Line::through_unchecked(y2, y3);
    let norm = (l.a * l.a + l.b * l.b).sqrt();
    if norm.is_nan() || norm < MIN_LINE_LENGTH {
        return Err(line_error(norm, "pl line"));
    }
    let d = l.a * y1.x + l.b * y1.y + l.c;
    let e = match form {
        PlForm::Normalised => d / norm,
        PlForm::Unnormalised => d,
    };
    checked(e, "pl error")
}

/// LL-parallel error: `n1 x n2` with `n_i` the unit normal `(a, b)` of line `i` — the sine of
/// the angle between the line through `y1, y2` and the line through `y3, y4` (1 row;
/// DECISIONS §3: the thesis's eq. 7.4 after dropping `c`). Zero iff the lines are parallel.
#[inline]
pub fn ll_error(y1: Point, y2: Point, y3: Point, y4: Point) -> Result<f64> {
    // Direction vectors; the normal (a, b) = (-dy, dx) rotates both by 90 degrees, which
    // leaves their 2D cross product unchanged, so the cross of directions is used directly.
    let (d1x, d1y) = (y2.x - y1.x, y2.y - y1.y);
    let (d2x, d2y) = (y4.x - y3.x, y4.y - y3.y);
    // Squared lengths: one square root per instance instead of two `hypot` calls.
    let q1 = d1x * d1x + d1y * d1y;
    let q2 = d2x * d2x + d2y * d2y;
    const MIN_SQ: f64 = MIN_LINE_LENGTH * MIN_LINE_LENGTH;
    if q1.is_nan() || q1 < MIN_SQ {
        return Err(line_error(q1, "ll first line"));
    }
    if q2.is_nan() || q2 < MIN_SQ {
        return Err(line_error(q2, "ll second line"));
    }
    checked((d1x * d2y - d1y * d2x) / (q1 * q2).sqrt(), "ll error")
}

fn line_error(norm: f64, field: &'static str) -> Error {
    if norm.is_finite() {
        Error::ZeroLengthLine { field }
    } else {
        Error::NonFinite { field, value: norm }
    }
}

#[inline]
fn checked(e: f64, field: &'static str) -> Result<f64> {
    if e.is_finite() {
        Ok(e)
    } else {
        Err(Error::NonFinite { field, value: e })
    }
}

/// One geometric constraint on concrete image points (normalised coordinates).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Constraint {
    /// Point `a` should coincide with point `b`.
    Pp {
        /// First point (`y1`).
        a: Point,
        /// Second point (`y2`).
        b: Point,
    },
    /// Point `point` should lie on the line through `line[0]`, `line[1]`.
    Pl {
        /// The point (`y1`).
        point: Point,
        /// The line's two points (`y2`, `y3`).
        line: [Point; 2],
        /// Which error form.
        #[serde(default)]
        form: PlForm,
    },
    /// The line through `first` should be parallel to the line through `second`.
    Ll {
        /// First line (`y1`, `y2`).
        first: [Point; 2],
        /// Second line (`y3`, `y4`).
        second: [Point; 2],
    },
}

impl Constraint {
    /// The constraint's type.
    pub fn kind(&self) -> ConstraintKind {
        match self {
            Self::Pp { .. } => ConstraintKind::PointToPoint,
            Self::Pl { .. } => ConstraintKind::PointToLine,
            Self::Ll { .. } => ConstraintKind::LineToLine,
        }
    }

    /// Rows contributed to the stacked error.
    pub fn dim(&self) -> usize {
        self.kind().dim()
    }

    /// Writes the signed error into `out` (length [`Constraint::dim`]).
    pub fn error_into(&self, out: &mut [f64]) -> Result<()> {
        if out.len() != self.dim() {
            return Err(Error::LengthMismatch {
                what: "constraint error output",
                expected: self.dim(),
                actual: out.len(),
            });
        }
        match *self {
            Self::Pp { a, b } => {
                let e = pp_error(a, b);
                out[0] = checked(e[0], "pp error")?;
                out[1] = checked(e[1], "pp error")?;
            }
            Self::Pl { point, line, form } => out[0] = pl_error(point, line[0], line[1], form)?,
            Self::Ll { first, second } => {
                out[0] = ll_error(first[0], first[1], second[0], second[1])?
            }
        }
        Ok(())
    }

    /// The constraint's image points in prior node order (PP: a, b; PL: point, line ends;
    /// LL: first line's ends, second line's ends).
    pub fn points(&self) -> Vec<Point> {
        match *self {
            Self::Pp { a, b } => vec![a, b],
            Self::Pl { point, line, .. } => vec![point, line[0], line[1]],
            Self::Ll { first, second } => vec![first[0], first[1], second[0], second[1]],
        }
    }

    /// The same constraint on other points (same order as [`Constraint::points`]).
    pub fn with_points(&self, points: &[Point]) -> Result<Self> {
        let need = self.kind().point_count();
        if points.len() != need {
            return Err(Error::LengthMismatch {
                what: "constraint points",
                expected: need,
                actual: points.len(),
            });
        }
        Ok(match *self {
            Self::Pp { .. } => Self::Pp {
                a: points[0],
                b: points[1],
            },
            Self::Pl { form, .. } => Self::Pl {
                point: points[0],
                line: [points[1], points[2]],
                form,
            },
            Self::Ll { .. } => Self::Ll {
                first: [points[0], points[1]],
                second: [points[2], points[3]],
            },
        })
    }

    /// The signed error as a vector of length [`Constraint::dim`].
    pub fn error(&self) -> Result<Vec<f64>> {
        let mut out = vec![0.0; self.dim()];
        self.error_into(&mut out)?;
        Ok(out)
    }

    /// Euclidean norm of the error (what learning uses; independent of point order).
    pub fn error_norm(&self) -> Result<f64> {
        let mut out = [0.0; 2];
        let d = self.dim();
        self.error_into(&mut out[..d])?;
        Ok(out[..d].iter().map(|e| e * e).sum::<f64>().sqrt())
    }
}

/// A conjunction of constraints (thesis 2.2.3): the task error is the stacked error vector.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Task {
    /// The constraints, stacked in this order.
    pub constraints: Vec<Constraint>,
}

impl Task {
    /// A task from its constraints.
    pub fn new(constraints: Vec<Constraint>) -> Self {
        Self { constraints }
    }

    /// Total rows of the stacked error (e.g. hammering PP + LL = 3).
    pub fn dim(&self) -> usize {
        self.constraints.iter().map(Constraint::dim).sum()
    }

    /// Writes the stacked error into `out` (length [`Task::dim`]).
    pub fn error_into(&self, out: &mut [f64]) -> Result<()> {
        if out.len() != self.dim() {
            return Err(Error::LengthMismatch {
                what: "task error output",
                expected: self.dim(),
                actual: out.len(),
            });
        }
        let mut row = 0;
        for c in &self.constraints {
            let d = c.dim();
            c.error_into(&mut out[row..row + d])?;
            row += d;
        }
        Ok(())
    }

    /// The stacked error vector.
    pub fn error(&self) -> Result<Vec<f64>> {
        let mut out = vec![0.0; self.dim()];
        self.error_into(&mut out)?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The command-line name of each kind is its file name (serde) and its `short_name`.
    #[cfg(feature = "clap")]
    #[test]
    fn command_line_names_are_the_file_names() {
        use clap::ValueEnum;
        for kind in ConstraintKind::ALL {
            let name = kind.to_possible_value().map(|v| v.get_name().to_owned());
            assert_eq!(name.as_deref(), Some(kind.short_name()));
            let json = serde_json::to_value(kind).unwrap_or_default();
            assert_eq!(json.as_str(), Some(kind.short_name()));
            assert_eq!(ConstraintKind::from_str(kind.short_name(), false), Ok(kind));
        }
        assert_eq!(
            ConstraintKind::from_str("point-to-line", false),
            Ok(ConstraintKind::PointToLine)
        );
        assert!(ConstraintKind::from_str("pq", false).is_err());
    }

    fn p(x: f64, y: f64) -> Point {
        Point { x, y }
    }

    fn coord() -> impl Strategy<Value = f64> {
        -1.5f64..1.5
    }

    fn point() -> impl Strategy<Value = Point> {
        (coord(), coord()).prop_map(|(x, y)| p(x, y))
    }

    /// Two points at least 0.05 apart (a usable line).
    fn line() -> impl Strategy<Value = [Point; 2]> {
        (point(), point())
            .prop_filter("distinct", |(a, b)| (a.x - b.x).hypot(a.y - b.y) > 0.05)
            .prop_map(|(a, b)| [a, b])
    }

    #[test]
    fn known_values() {
        assert_eq!(
            pp_error(p(0.1, 0.2), p(0.4, -0.2)),
            [0.30000000000000004, -0.4]
        );
        // Point (0, 1) against the x axis: distance 1 in either form up to the length factor.
        let d = pl_error(p(0.0, 1.0), p(-1.0, 0.0), p(1.0, 0.0), PlForm::Normalised).unwrap();
        assert!((d.abs() - 1.0).abs() < 1e-12);
        let u = pl_error(p(0.0, 1.0), p(-1.0, 0.0), p(1.0, 0.0), PlForm::Unnormalised).unwrap();
        assert!(
            (u.abs() - 2.0).abs() < 1e-12,
            "unnormalised scales with the length 2"
        );
        // 30 degrees between the lines.
        let s = ll_error(
            p(0.0, 0.0),
            p(1.0, 0.0),
            p(0.0, 0.0),
            p(30f64.to_radians().cos(), 0.5),
        )
        .unwrap();
        assert!((s - 0.5).abs() < 1e-12);
    }

    #[test]
    fn task_stacks_hammering_rows() {
        let t = Task::new(vec![
            Constraint::Pp {
                a: p(0.0, 0.0),
                b: p(0.1, 0.2),
            },
            Constraint::Ll {
                first: [p(0.0, 0.0), p(1.0, 0.0)],
                second: [p(0.0, 0.0), p(0.0, 1.0)],
            },
        ]);
        assert_eq!(t.dim(), 3);
        let e = t.error().unwrap();
        assert!(
            (e[0] - 0.1).abs() < 1e-15 && (e[1] - 0.2).abs() < 1e-15 && (e[2] - 1.0).abs() < 1e-12
        );
        let mut short = [0.0; 2];
        assert!(matches!(
            t.error_into(&mut short),
            Err(Error::LengthMismatch { .. })
        ));
    }

    #[test]
    fn points_round_trip() {
        let c = Constraint::Ll {
            first: [p(0.0, 0.0), p(1.0, 0.0)],
            second: [p(0.2, 0.1), p(0.3, 0.9)],
        };
        assert_eq!(c.with_points(&c.points()).unwrap(), c);
        assert!(c.with_points(&c.points()[..3]).is_err());
    }

    #[test]
    fn degenerate_lines_are_errors_not_nan() {
        let a = p(0.3, 0.3);
        assert!(matches!(
            pl_error(p(0.0, 0.0), a, a, PlForm::Normalised),
            Err(Error::ZeroLengthLine { .. })
        ));
        assert!(matches!(
            ll_error(a, a, p(0.0, 0.0), p(1.0, 0.0)),
            Err(Error::ZeroLengthLine { .. })
        ));
        assert!(matches!(
            ll_error(p(0.0, 0.0), p(1.0, 0.0), a, a),
            Err(Error::ZeroLengthLine { .. })
        ));
        let nan = p(f64::NAN, 0.0);
        assert!(pl_error(nan, p(0.0, 0.0), p(1.0, 0.0), PlForm::Normalised).is_err());
        assert!(matches!(
            ll_error(nan, a, p(0.0, 0.0), p(1.0, 0.0)),
            Err(Error::NonFinite { .. })
        ));
        let c = Constraint::Pp { a: nan, b: a };
        assert!(matches!(c.error(), Err(Error::NonFinite { .. })));
    }

    proptest! {
        #[test]
        fn pp_zero_iff_coincident(a in point(), b in point()) {
            let e = pp_error(a, b);
            let zero = e[0] == 0.0 && e[1] == 0.0;
            prop_assert_eq!(zero, a == b);
            prop_assert_eq!(pp_error(a, a), [0.0, 0.0]);
        }

        #[test]
        fn pl_zero_iff_on_line(l in line(), t in -2.0f64..2.0, off in 0.01f64..1.0) {
            let dir = (l[1].x - l[0].x, l[1].y - l[0].y);
            let on = p(l[0].x + t * dir.0, l[0].y + t * dir.1);
            let len = dir.0.hypot(dir.1);
            let normal = (-dir.1 / len, dir.0 / len);
            let off_line = p(on.x + off * normal.0, on.y + off * normal.1);
            let e_on = pl_error(on, l[0], l[1], PlForm::Normalised).unwrap();
            let e_off = pl_error(off_line, l[0], l[1], PlForm::Normalised).unwrap();
            prop_assert!(e_on.abs() < 1e-9);
            prop_assert!((e_off.abs() - off).abs() < 1e-9, "distance {} vs {}", e_off, off);
        }

        #[test]
        fn ll_zero_iff_parallel(l in line(), shift in point(), scale in 0.1f64..3.0, turn in 0.05f64..3.09) {
            let d = (l[1].x - l[0].x, l[1].y - l[0].y);
            let par = [shift, p(shift.x + scale * d.0, shift.y + scale * d.1)];
            prop_assert!(ll_error(l[0], l[1], par[0], par[1]).unwrap().abs() < 1e-9);
            let (s, c) = turn.sin_cos();
            let rot = [shift, p(shift.x + scale * (c * d.0 - s * d.1), shift.y + scale * (s * d.0 + c * d.1))];
            let e = ll_error(l[0], l[1], rot[0], rot[1]).unwrap();
            prop_assert!((e - s).abs() < 1e-9, "sine of the angle: {} vs {}", e, s);
        }

        #[test]
        fn swaps_flip_sign_keep_norm(a in point(), l in line(), m in line()) {
            // PP: swapping the points.
            let e = pp_error(a, l[0]);
            let f = pp_error(l[0], a);
            prop_assert_eq!([e[0], e[1]], [-f[0], -f[1]]);
            // PL: swapping the line's endpoints.
            let e = pl_error(a, l[0], l[1], PlForm::Normalised).unwrap();
            let f = pl_error(a, l[1], l[0], PlForm::Normalised).unwrap();
            prop_assert!((e + f).abs() < 1e-12);
            // LL: swapping one line's endpoints, and swapping the two lines.
            let e = ll_error(l[0], l[1], m[0], m[1]).unwrap();
            let f = ll_error(l[1], l[0], m[0], m[1]).unwrap();
            let g = ll_error(m[0], m[1], l[0], l[1]).unwrap();
            prop_assert!((e + f).abs() < 1e-12);
            prop_assert!((e.abs() - g.abs()).abs() < 1e-12);
        }

        #[test]
        fn normalised_pl_invariant_to_sliding_endpoints(a in point(), l in line(), s in -2.0f64..2.0, t in -2.0f64..2.0) {
            prop_assume!((s - t).abs() > 0.05);
            let d = (l[1].x - l[0].x, l[1].y - l[0].y);
            let q0 = p(l[0].x + s * d.0, l[0].y + s * d.1);
            let q1 = p(l[0].x + t * d.0, l[0].y + t * d.1);
            let e = pl_error(a, l[0], l[1], PlForm::Normalised).unwrap();
            let f = pl_error(a, q0, q1, PlForm::Normalised).unwrap();
            // Same line, same distance; the sign follows the order of the slid points.
            let expected = if t > s { e } else { -e };
            prop_assert!((f - expected).abs() < 1e-9, "{} vs {}", f, expected);
        }
    }
}
