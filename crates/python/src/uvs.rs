//! The uncalibrated visual-servoing controller (`geotask-uvs`): one `step` per control
//! period, from the measured joint positions and the stacked task error to a joint-velocity
//! command for the whole arm, through the crate's safety layer.

use geotask_uvs::{ArmLimits, Command, Mode, Observation, UvsParams};
use nalgebra::DMatrix;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::array::{f64_array, read_matrix, read_vector};
use crate::error::to_py_err;
use crate::json;

/// The UVS controller of an arm (thesis 7.2.4): it explores the chosen `joints` to estimate
/// the image Jacobian, then commands `q_dot = -lambda J^+ E`, refined by Broyden updates and
/// re-estimated when needed. `position_limits` has one `(low, high)` pair (rad) or None per
/// arm joint, `speed_limits` one speed (rad/s) per arm joint; `params` overrides fields of
/// the defaults by name (see `default_params("uvs")`).
#[pyclass(module = "geotask", name = "UvsController")]
pub struct UvsController {
    inner: geotask_uvs::UvsController,
}

fn mode_name(mode: Mode) -> &'static str {
    match mode {
        Mode::Exploring => "exploring",
        Mode::Servoing => "servoing",
        Mode::Stopped(_) => "stopped",
    }
}

fn command<'py>(py: Python<'py>, cmd: &Command) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    let n = cmd.q_dot_rad_per_sec.len();
    out.set_item("q_dot", f64_array(py, &cmd.q_dot_rad_per_sec, &[n])?)?;
    out.set_item("mode", mode_name(cmd.telemetry.mode))?;
    out.set_item("telemetry", json::record(py, &cmd.telemetry)?)?;
    Ok(out)
}

#[pymethods]
impl UvsController {
    /// A controller for the `joints` of an arm with these limits.
    #[new]
    #[pyo3(signature = (joints, position_limits, speed_limits, params = None))]
    fn new(
        joints: Vec<usize>,
        position_limits: Vec<Option<(f64, f64)>>,
        speed_limits: Vec<f64>,
        params: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let params: UvsParams = json::settings(&UvsParams::new(joints.clone()), params, "uvs")?;
        if params.joints != joints {
            return Err(PyValueError::new_err(
                "uvs: give the joints as the first argument, not in params",
            ));
        }
        let limits = ArmLimits::new(
            position_limits
                .into_iter()
                .map(|l| l.map(|(lo, hi)| [lo, hi]))
                .collect(),
            speed_limits,
        )
        .map_err(to_py_err)?;
        let inner = geotask_uvs::UvsController::new(params, limits).map_err(to_py_err)?;
        Ok(Self { inner })
    }

    /// One control period: `q` the measured positions of every arm joint (rad), `error` the
    /// stacked task error (normalised image units), or None when the features are lost (the
    /// command is then zero). Returns a dict: `q_dot` (joint velocities for the whole arm,
    /// rad/s, to apply for `dt_secs`), `mode` ("exploring", "servoing" or "stopped") and
    /// `telemetry` (the crate's per-step record: commanded and applied velocities, condition
    /// number, events). An invalid input stops the controller and raises.
    #[pyo3(signature = (q, error = None))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        error: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let q = read_vector(q, "q")?;
        let error = match error {
            Some(e) if !e.is_none() => Some(read_vector(e, "error")?),
            _ => None,
        };
        let cmd = self
            .inner
            .step(Observation {
                q_rad: &q,
                value: error.as_deref(),
            })
            .map_err(to_py_err)?;
        command(py, &cmd)
    }

    /// One period of the calibrated reference with a caller-supplied `jacobian` (rows =
    /// error, columns = the controlled joints): no exploration or Broyden update, the same
    /// gain and safety layer. Returns what `step` returns.
    fn step_calibrated<'py>(
        &mut self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        error: &Bound<'py, PyAny>,
        jacobian: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let q = read_vector(q, "q")?;
        let error = read_vector(error, "error")?;
        let jacobian = matrix(jacobian)?;
        let cmd = self
            .inner
            .step_calibrated(
                Observation {
                    q_rad: &q,
                    value: Some(&error),
                },
                &jacobian,
            )
            .map_err(to_py_err)?;
        command(py, &cmd)
    }

    /// Starts from a known Jacobian (rows = error, columns = the controlled joints) instead
    /// of exploring.
    fn set_jacobian(&mut self, jacobian: &Bound<'_, PyAny>) -> PyResult<()> {
        let jacobian = matrix(jacobian)?;
        self.inner.set_jacobian(jacobian).map_err(to_py_err)
    }

    /// The current Jacobian estimate as an (error rows, controlled joints) float64 array,
    /// or None before the first estimate.
    #[getter]
    fn jacobian<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let Some(j) = self.inner.jacobian() else {
            return Ok(None);
        };
        let (r, c) = j.shape();
        let rows: Vec<f64> = (0..r)
            .flat_map(|i| (0..c).map(move |k| j[(i, k)]))
            .collect();
        Ok(Some(f64_array(py, &rows, &[r, c])?))
    }

    /// "exploring", "servoing" or "stopped".
    #[getter]
    fn mode(&self) -> &'static str {
        mode_name(self.inner.mode())
    }

    /// Why the controller stopped ("diverged", "reestimation_limit", "non_finite"), or None.
    #[getter]
    fn stop_reason<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        match self.inner.mode() {
            Mode::Stopped(reason) => Ok(Some(json::record(py, &reason)?)),
            _ => Ok(None),
        }
    }

    /// Re-estimations of the Jacobian so far.
    #[getter]
    fn reestimations(&self) -> usize {
        self.inner.reestimations()
    }

    /// The controller's parameters (defaults with the overrides applied).
    #[getter]
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json::record(py, self.inner.params())
    }
}

fn matrix(obj: &Bound<'_, PyAny>) -> PyResult<DMatrix<f64>> {
    let (r, c, values) = read_matrix(obj, "jacobian")?;
    Ok(DMatrix::from_row_slice(r, c, &values))
}
