//! A trained task function ranking a frame's candidate constraints, through the library code
//! the closed loop uses (`geotask_system::learned`): the run loaded and checked as the
//! learned provider loads it, the frame's candidates detected with the run's own feature
//! settings, the network's ranking, and each instance's image points.

use std::path::PathBuf;

use geotask_system::learned::{LearnedConstraint, instance_nodes, instance_points};
use geotask_taskfn::Ranking;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::array::f32_array;
use crate::error::to_py_err;
use crate::features::image_arg;
use crate::json;

/// A trained run (a directory with `run.json`, `config.json`, `model.bpk`, as
/// `cargo xtask train` writes it), ready to rank frames. Loading refuses a run whose saved
/// feature settings are not the ones its network was trained on.
#[pyclass(module = "geotask", name = "TaskFunction", frozen)]
pub struct TaskFunction {
    inner: LearnedConstraint,
}

#[pymethods]
impl TaskFunction {
    /// Loads the run in directory `run`.
    #[new]
    fn new(py: Python<'_>, run: PathBuf) -> PyResult<Self> {
        let inner = py
            .detach(|| LearnedConstraint::load(&run, 0))
            .map_err(to_py_err)?;
        Ok(Self { inner })
    }

    /// The run directory.
    #[getter]
    fn run(&self) -> PathBuf {
        self.inner.run.clone()
    }

    /// The constraint type: "pp", "pl" or "ll".
    #[getter]
    fn kind(&self) -> &'static str {
        self.inner.kind.short_name()
    }

    /// The run's candidate settings (ORB, segments, caps, keypoint selection), as saved in
    /// its `run.json`.
    #[getter]
    fn settings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json::record(py, &self.inner.settings)
    }

    /// The frame's candidates as the run detects them (grey by the training conversion, the
    /// patches in colour for a colour run, which then needs an (H, W, 3) frame, ORB +
    /// segments, the run's selection and caps), in the order the instances' `pair`
    /// indexes them: a dict with `keypoints` (M, 2) and `segments` (S, 4) float32 pixels.
    fn candidates<'py>(
        &self,
        py: Python<'py>,
        frame: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (gray, rgb) = image_arg(frame, "frame")?;
        let detection = py
            .detach(|| self.inner.detect(&gray, rgb.as_ref()))
            .map_err(to_py_err)?;
        let features = &detection.features;
        let out = PyDict::new(py);
        let kp: Vec<f32> = features
            .keypoints
            .iter()
            .flat_map(|k| [k.keypoint.x, k.keypoint.y])
            .collect();
        out.set_item(
            "keypoints",
            f32_array(py, &kp, &[features.keypoints.len(), 2])?,
        )?;
        let seg: Vec<f32> = features
            .segments
            .iter()
            .flat_map(|s| [s.segment.x0, s.segment.y0, s.segment.x1, s.segment.y1])
            .collect();
        out.set_item(
            "segments",
            f32_array(py, &seg, &[features.segments.len(), 4])?,
        )?;
        Ok(out)
    }

    /// Ranks the candidate constraints of `frame` ((H, W, 3) RGB or (H, W) grey uint8, the
    /// size the run was trained on: 640x480 for the simulator's runs), best first.
    ///
    /// Returns one dict per instance (the first `limit`, all when None): `rank` (0 = best),
    /// `instance` (index in the frame's admissible space), `pair` (its index pair:
    /// keypoints for PP, keypoint and segment for PL, segments for LL, into `candidates`),
    /// `b` (the task-relevance factor the ranking sorts by), `g` (softmax weight),
    /// `error_norm` (geometric error norm, normalised units), `selected` (among the run's
    /// top-p), `points` (the instance's image points in pixels: PP two points, PL the point
    /// and the line's ends, LL four line ends) and `nodes` (their candidate indices,
    /// keypoints first, then segment ends `M + 2 s + e`).
    #[pyo3(signature = (frame, limit = None))]
    fn rank<'py>(
        &self,
        py: Python<'py>,
        frame: &Bound<'py, PyAny>,
        limit: Option<usize>,
    ) -> PyResult<Bound<'py, PyList>> {
        let (gray, rgb) = image_arg(frame, "frame")?;
        let inner = &self.inner;
        let (detection, ranking): (_, Ranking) = py
            .detach(|| {
                let detection = inner.detect(&gray, rgb.as_ref())?;
                let ranking = inner.rank(&detection)?;
                Ok::<_, geotask_system::Error>((detection, ranking))
            })
            .map_err(to_py_err)?;
        let keypoints = detection.features.keypoints.len();
        let out = PyList::empty(py);
        let count = limit.unwrap_or(usize::MAX).min(ranking.instances.len());
        for (rank, inst) in ranking.instances.iter().take(count).enumerate() {
            let points =
                instance_points(inner.kind, inst.pair, &detection.features).map_err(to_py_err)?;
            let nodes = instance_nodes(inner.kind, inst.pair, keypoints);
            let d = PyDict::new(py);
            d.set_item("rank", rank)?;
            d.set_item("instance", inst.instance)?;
            d.set_item("pair", (inst.pair[0], inst.pair[1]))?;
            d.set_item("b", inst.b)?;
            d.set_item("g", inst.g)?;
            d.set_item("error_norm", inst.error_norm)?;
            d.set_item("selected", rank < ranking.top_p)?;
            let pts: Vec<(f64, f64)> = points.iter().map(|p| (p.px[0], p.px[1])).collect();
            d.set_item("points", pts)?;
            d.set_item("nodes", nodes)?;
            out.append(d)?;
        }
        Ok(out)
    }

    fn __repr__(&self) -> String {
        format!(
            "TaskFunction(run={:?}, kind={:?})",
            self.inner.run.display().to_string(),
            self.inner.kind.short_name()
        )
    }
}
