//! The `geotask` Python module (pyo3, the stable ABI from Python 3.9): the library's image
//! features on NumPy arrays, the constraint errors, a trained task function's ranking of a
//! frame and the UVS controller's step (crates/python/README.md; type stubs in
//! `geotask.pyi`, the smoke test in `tests/test_smoke.py`).
//!
//! Orchestration only: every computation is the library crates' own code, called as the
//! closed loop calls it. Errors are `geotask.GeotaskError` (the crate error's message),
//! wrong argument types `TypeError`, wrong shapes `ValueError`; nothing panics across the
//! boundary. Long computations release the GIL.

mod array;
mod error;
mod features;
mod geometry;
mod json;
mod taskfn;
mod uvs;

use geotask_features::{KltParams, LsdParams, OrbParams};
use geotask_uvs::UvsParams;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// The default settings of one of the library's parameter sets, as a dict whose keys the
/// functions' `params` argument accepts: "orb", "lsd", "klt" or "uvs" (the UVS defaults
/// for controlled joints `[0]`; the joints are given to the controller itself).
#[pyfunction]
fn default_params<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    match name {
        "orb" => json::record(py, &OrbParams::default()),
        "lsd" => json::record(py, &LsdParams::default()),
        "klt" => json::record(py, &KltParams::default()),
        "uvs" => json::record(py, &UvsParams::new(vec![0])),
        other => Err(PyValueError::new_err(format!(
            "unknown parameter set {other:?} (known: orb, lsd, klt, uvs)"
        ))),
    }
}

// The workspace denies unsafe code. pyo3's `#[pymodule]`, `#[pyfunction]` and `#[pyclass]`
// expand to FFI glue with `unsafe` blocks of their own, which the lint does not flag (clippy
// with `-D warnings` passes), so nothing is allowed here; the crate's own code has none.
/// The geotask library from Python: features, constraint errors, task-function ranking, UVS.
#[pymodule]
fn geotask(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("GeotaskError", m.py().get_type::<error::GeotaskError>())?;
    m.add_function(wrap_pyfunction!(default_params, m)?)?;
    m.add_function(wrap_pyfunction!(features::to_gray, m)?)?;
    m.add_function(wrap_pyfunction!(features::load_image, m)?)?;
    m.add_function(wrap_pyfunction!(features::orb, m)?)?;
    m.add_function(wrap_pyfunction!(features::lsd, m)?)?;
    m.add_function(wrap_pyfunction!(features::klt, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::pp, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::pl, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::ll, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::normalise, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::to_pixels, m)?)?;
    m.add_class::<taskfn::TaskFunction>()?;
    m.add_class::<uvs::UvsController>()?;
    Ok(())
}
