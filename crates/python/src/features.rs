//! Image features on NumPy arrays (`geotask-features`): ORB keypoints and descriptors, LSD
//! segments, KLT tracking between two grey frames, and the grey conversion training uses.

use geotask_features::{
    KltParams, KltTracker, LineDetector, LsdParams, Orb, OrbParams, TrackStatus, check_size,
    rgb_to_gray,
};
use image::{GrayImage, RgbImage};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::array::{self, bool_array, f32_array, u8_array, u32_array};
use crate::error::to_py_err;
use crate::json;

/// An image argument in grey: `(H, W)` (or `(H, W, 1)`) uint8 as is, `(H, W, 3)` RGB and
/// `(H, W, 4)` RGBA (alpha ignored) by the Rec. 601 conversion training used on the demos'
/// frames (`geotask_features::rgb_to_gray`).
pub fn gray_arg(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<GrayImage> {
    Ok(image_arg(obj, what)?.0)
}

/// An image argument in grey (as [`gray_arg`]) and, for an RGB or RGBA array, in colour
/// too (what a run trained on colour patches cuts its patches from).
pub fn image_arg(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(GrayImage, Option<RgbImage>)> {
    let raw = array::read(obj, "uint8", false)?;
    let (h, w, c) = match raw.shape.as_slice() {
        [h, w] => (*h, *w, 1),
        [h, w, c] if matches!(c, 1 | 3 | 4) => (*h, *w, *c),
        other => {
            return Err(PyValueError::new_err(format!(
                "{what}: expected an (H, W) grey or (H, W, 3) RGB uint8 array, got shape {other:?}"
            )));
        }
    };
    let (width, height) = (dim(w, what)?, dim(h, what)?);
    check_size(width, height).map_err(to_py_err)?;
    let size_error = || PyValueError::new_err(format!("{what}: {w}x{h} does not fit its data"));
    let rgb = match c {
        1 => {
            let gray = GrayImage::from_raw(width, height, raw.bytes).ok_or_else(size_error)?;
            return Ok((gray, None));
        }
        3 => RgbImage::from_raw(width, height, raw.bytes),
        _ => RgbImage::from_raw(
            width,
            height,
            raw.bytes
                .chunks_exact(4)
                .flat_map(|p| [p[0], p[1], p[2]])
                .collect(),
        ),
    }
    .ok_or_else(size_error)?;
    Ok((rgb_to_gray(&rgb), Some(rgb)))
}

fn dim(n: usize, what: &str) -> PyResult<u32> {
    u32::try_from(n).map_err(|_| PyValueError::new_err(format!("{what}: side {n} is too large")))
}

fn gray_array<'py>(py: Python<'py>, gray: &GrayImage) -> PyResult<Bound<'py, PyAny>> {
    u8_array(
        py,
        gray.as_raw(),
        &[gray.height() as usize, gray.width() as usize],
    )
}

/// An image in grey as an (H, W) uint8 array, by the conversion training used (Rec. 601
/// luma, rounded, as OpenCV's `COLOR_RGB2GRAY`). A grey image comes back unchanged.
#[pyfunction]
pub fn to_gray<'py>(py: Python<'py>, image: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let gray = gray_arg(image, "image")?;
    gray_array(py, &gray)
}

/// Reads an image file (PNG or JPEG) as an (H, W, 3) RGB uint8 array.
#[pyfunction]
pub fn load_image<'py>(py: Python<'py>, path: std::path::PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let img = image::open(&path).map_err(|e| {
        crate::error::GeotaskError::new_err(format!("reading {}: {e}", path.display()))
    })?;
    let rgb = img.to_rgb8();
    check_size(rgb.width(), rgb.height()).map_err(to_py_err)?;
    u8_array(
        py,
        rgb.as_raw(),
        &[rgb.height() as usize, rgb.width() as usize, 3],
    )
}

/// ORB keypoints and their 256-bit descriptors of an image (OpenCV's `ORB_create()`
/// defaults; `params` overrides fields by name, see `default_params("orb")`).
///
/// Returns a dict of arrays, one row per keypoint, strongest first: `xy` (N, 2) float32
/// pixels, `angle_rad`, `response`, `size_px` (N,) float32, `octave` (N,) uint32 and
/// `descriptors` (N, 32) uint8.
#[pyfunction]
#[pyo3(signature = (image, params = None))]
pub fn orb<'py>(
    py: Python<'py>,
    image: &Bound<'py, PyAny>,
    params: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let gray = gray_arg(image, "image")?;
    let params: OrbParams = json::settings(&OrbParams::default(), params, "orb")?;
    let (keypoints, descriptors) = py
        .detach(|| Orb::new(params)?.detect_and_describe(&gray))
        .map_err(to_py_err)?;
    let n = keypoints.len();
    let out = PyDict::new(py);
    let xy: Vec<f32> = keypoints.iter().flat_map(|k| [k.x, k.y]).collect();
    out.set_item("xy", f32_array(py, &xy, &[n, 2])?)?;
    let angle: Vec<f32> = keypoints.iter().map(|k| k.angle_rad).collect();
    out.set_item("angle_rad", f32_array(py, &angle, &[n])?)?;
    let response: Vec<f32> = keypoints.iter().map(|k| k.response).collect();
    out.set_item("response", f32_array(py, &response, &[n])?)?;
    let size: Vec<f32> = keypoints.iter().map(|k| k.size_px).collect();
    out.set_item("size_px", f32_array(py, &size, &[n])?)?;
    let octave: Vec<u32> = keypoints.iter().map(|k| k.octave).collect();
    out.set_item("octave", u32_array(py, &octave, &[n])?)?;
    let bits: Vec<u8> = descriptors.iter().flat_map(|d| d.0).collect();
    out.set_item(
        "descriptors",
        u8_array(py, &bits, &[n, geotask_features::DESCRIPTOR_BYTES])?,
    )?;
    Ok(out)
}

/// LSD-style line segments of an image, longest first (`params` overrides fields by name,
/// see `default_params("lsd")`).
///
/// Returns a dict of arrays: `segments` (N, 4) float32 `[x0, y0, x1, y1]` pixels (the
/// brighter side on the left of `p0 -> p1`), `width_px` and `significance` (N,) float32
/// (`-log10(NFA)`).
#[pyfunction]
#[pyo3(signature = (image, params = None))]
pub fn lsd<'py>(
    py: Python<'py>,
    image: &Bound<'py, PyAny>,
    params: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let gray = gray_arg(image, "image")?;
    let params: LsdParams = json::settings(&LsdParams::default(), params, "lsd")?;
    let segments = py
        .detach(|| LineDetector::new(params)?.detect(&gray))
        .map_err(to_py_err)?;
    let n = segments.len();
    let out = PyDict::new(py);
    let ends: Vec<f32> = segments
        .iter()
        .flat_map(|s| [s.x0, s.y0, s.x1, s.y1])
        .collect();
    out.set_item("segments", f32_array(py, &ends, &[n, 4])?)?;
    let width: Vec<f32> = segments.iter().map(|s| s.width_px).collect();
    out.set_item("width_px", f32_array(py, &width, &[n])?)?;
    let significance: Vec<f32> = segments.iter().map(|s| s.significance).collect();
    out.set_item("significance", f32_array(py, &significance, &[n])?)?;
    Ok(out)
}

/// The name of a track's outcome.
fn status_name(status: TrackStatus) -> &'static str {
    match status {
        TrackStatus::Tracked => "tracked",
        TrackStatus::OutOfImage => "out_of_image",
        TrackStatus::LowTexture => "low_texture",
        TrackStatus::Diverged => "diverged",
        TrackStatus::LargeResidual => "large_residual",
        TrackStatus::ForwardBackward => "forward_backward",
    }
}

/// Pyramidal Lucas-Kanade tracking of `points` ((N, 2) pixels) from frame `prev` to frame
/// `next` (same size; grey or RGB as for `orb`), with a forward-backward check (OpenCV's
/// `calcOpticalFlowPyrLK` defaults; `params` overrides fields by name, see
/// `default_params("klt")`).
///
/// Returns a dict: `xy` (N, 2) float32 new positions (the old one where lost), `tracked`
/// (N,) bool, `status` (list of N names: tracked, out_of_image, low_texture, diverged,
/// large_residual, forward_backward), `fb_error_px` and `mean_residual` (N,) float32 (NaN
/// where not computed).
#[pyfunction]
#[pyo3(signature = (prev, next, points, params = None))]
pub fn klt<'py>(
    py: Python<'py>,
    prev: &Bound<'py, PyAny>,
    next: &Bound<'py, PyAny>,
    points: &Bound<'py, PyAny>,
    params: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let a = gray_arg(prev, "prev")?;
    let b = gray_arg(next, "next")?;
    let points: Vec<[f32; 2]> = array::read_rows::<2>(points, "points")?
        .into_iter()
        .map(|[x, y]| [x as f32, y as f32])
        .collect();
    let params: KltParams = json::settings(&KltParams::default(), params, "klt")?;
    let tracks = py
        .detach(|| {
            let tracker = KltTracker::new(params)?;
            let (pa, pb) = (tracker.pyramid(&a)?, tracker.pyramid(&b)?);
            tracker.track(&pa, &pb, &points)
        })
        .map_err(to_py_err)?;
    let n = tracks.len();
    let out = PyDict::new(py);
    let xy: Vec<f32> = tracks.iter().flat_map(|t| [t.x, t.y]).collect();
    out.set_item("xy", f32_array(py, &xy, &[n, 2])?)?;
    let tracked: Vec<bool> = tracks.iter().map(|t| t.is_tracked()).collect();
    out.set_item("tracked", bool_array(py, &tracked, &[n])?)?;
    let status: Vec<&str> = tracks.iter().map(|t| status_name(t.status)).collect();
    out.set_item("status", status)?;
    let fb: Vec<f32> = tracks.iter().map(|t| t.fb_error_px).collect();
    out.set_item("fb_error_px", f32_array(py, &fb, &[n])?)?;
    let residual: Vec<f32> = tracks.iter().map(|t| t.mean_residual).collect();
    out.set_item("mean_residual", f32_array(py, &residual, &[n])?)?;
    Ok(out)
}
