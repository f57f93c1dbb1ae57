//! The constraint errors (`geotask-geometry`, thesis eq. 7.2-7.4) on points in normalised
//! image coordinates, and the pixel <-> normalised conversion (eq. 7.1).

use geotask_geometry::{ImageSize, PlForm, Point, ll_error, pl_error, pp_error};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::error::to_py_err;

fn point(p: [f64; 2]) -> PyResult<Point> {
    Point::new(p[0], p[1]).map_err(to_py_err)
}

/// Point-to-point error `y2 - y1` (two rows; normalised image units).
#[pyfunction(name = "pp_error")]
pub fn pp(y1: [f64; 2], y2: [f64; 2]) -> PyResult<(f64, f64)> {
    let [x, y] = pp_error(point(y1)?, point(y2)?);
    Ok((x, y))
}

/// Point-to-line error of `y1` against the line through `y2`, `y3` (one row): the signed
/// distance in normalised units (`form="normalised"`, the default), or the thesis's eq. 7.3
/// as printed, `y1 . (y2 x y3)` (`form="unnormalised"`). A zero-length line is an error.
#[pyfunction(name = "pl_error")]
#[pyo3(signature = (y1, y2, y3, form = "normalised"))]
pub fn pl(y1: [f64; 2], y2: [f64; 2], y3: [f64; 2], form: &str) -> PyResult<f64> {
    let form = match form {
        "normalised" => PlForm::Normalised,
        "unnormalised" => PlForm::Unnormalised,
        other => {
            return Err(PyValueError::new_err(format!(
                "form {other:?}: expected \"normalised\" or \"unnormalised\""
            )));
        }
    };
    pl_error(point(y1)?, point(y2)?, point(y3)?, form).map_err(to_py_err)
}

/// Line-to-line (parallel) error: the sine of the angle from the line through `y1, y2` to
/// the line through `y3, y4` (one row; zero iff parallel). A zero-length line is an error.
#[pyfunction(name = "ll_error")]
pub fn ll(y1: [f64; 2], y2: [f64; 2], y3: [f64; 2], y4: [f64; 2]) -> PyResult<f64> {
    ll_error(point(y1)?, point(y2)?, point(y3)?, point(y4)?).map_err(to_py_err)
}

/// A pixel position `(u, v)` of a `width` x `height` image in normalised coordinates
/// (`-1` at the left/top edge, `1` at the right/bottom edge; eq. 7.1).
#[pyfunction]
pub fn normalise(uv: [f64; 2], width: u32, height: u32) -> PyResult<(f64, f64)> {
    let size = ImageSize::new(width, height).map_err(to_py_err)?;
    let p = size.normalise(uv[0], uv[1]).map_err(to_py_err)?;
    Ok((p.x, p.y))
}

/// A normalised point of a `width` x `height` image in pixels (the inverse of `normalise`).
#[pyfunction]
pub fn to_pixels(xy: [f64; 2], width: u32, height: u32) -> PyResult<(f64, f64)> {
    let size = ImageSize::new(width, height).map_err(to_py_err)?;
    Ok(size.to_pixels(point(xy)?))
}
