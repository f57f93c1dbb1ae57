//! NumPy arrays across the boundary through Python's own `numpy` module: an input is made
//! C-contiguous by `numpy.ascontiguousarray` and copied out with `tobytes()`, an output is
//! `numpy.frombuffer` over a `bytearray` the module fills (writable, owned by Python).
//!
//! Why not the numpy crate: it turns on default features of ndarray, num-complex and
//! num-integer that the workspace's build does not, so depending on it would build burn a
//! second time (Cargo.toml's comment). The cost is one copy each way, which is small beside
//! what is computed on an image (a 640x480 RGB frame is 0.9 MB).

use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyByteArray, PyBytes, PyDict};

/// An input array: its shape and its elements' bytes in C order, native endian.
pub struct Raw {
    /// The array's shape.
    pub shape: Vec<usize>,
    /// Its elements, C order.
    pub bytes: Vec<u8>,
}

/// `obj` as a C-contiguous array of `dtype`. With `convert`, anything NumPy can turn into
/// that dtype is accepted (lists, other float widths); without, the dtype must already be
/// `dtype` (images: a float image is refused, not silently truncated).
pub fn read(obj: &Bound<'_, PyAny>, dtype: &str, convert: bool) -> PyResult<Raw> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let arr = if convert {
        let kwargs = PyDict::new(py);
        kwargs.set_item("dtype", dtype)?;
        np.call_method("ascontiguousarray", (obj,), Some(&kwargs))?
    } else {
        np.call_method1("ascontiguousarray", (obj,))?
    };
    let name: String = arr.getattr("dtype")?.getattr("name")?.extract()?;
    if name != dtype {
        return Err(PyTypeError::new_err(format!(
            "expected an array of {dtype}, got {name}"
        )));
    }
    let shape: Vec<usize> = arr.getattr("shape")?.extract()?;
    let bytes = arr.call_method0("tobytes")?;
    let bytes = bytes.cast::<PyBytes>()?.as_bytes().to_vec();
    Ok(Raw { shape, bytes })
}

/// An `(n, k)` float array (anything convertible to float64), as rows.
pub fn read_rows<const K: usize>(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<[f64; K]>> {
    let raw = read(obj, "float64", true)?;
    // A single row of K values is accepted as (1, K).
    let n = match raw.shape.as_slice() {
        [n, k] if *k == K => *n,
        [k] if *k == K => 1,
        [0] => 0,
        other => {
            return Err(PyValueError::new_err(format!(
                "{what}: expected an array of shape (n, {K}), got {other:?}"
            )));
        }
    };
    let values = f64s(&raw.bytes);
    let mut rows = Vec::with_capacity(n);
    for chunk in values.chunks_exact(K) {
        let mut row = [0.0; K];
        row.copy_from_slice(chunk);
        rows.push(row);
    }
    Ok(rows)
}

/// A one-dimensional float array (anything convertible to float64).
pub fn read_vector(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<f64>> {
    let raw = read(obj, "float64", true)?;
    if raw.shape.len() != 1 {
        return Err(PyValueError::new_err(format!(
            "{what}: expected a one-dimensional array, got shape {:?}",
            raw.shape
        )));
    }
    Ok(f64s(&raw.bytes))
}

/// A two-dimensional float array (anything convertible to float64): rows, columns and the
/// values in row-major order.
pub fn read_matrix(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(usize, usize, Vec<f64>)> {
    let raw = read(obj, "float64", true)?;
    match raw.shape.as_slice() {
        [r, c] => Ok((*r, *c, f64s(&raw.bytes))),
        other => Err(PyValueError::new_err(format!(
            "{what}: expected a two-dimensional array, got shape {other:?}"
        ))),
    }
}

fn f64s(bytes: &[u8]) -> Vec<f64> {
    bytes
        .chunks_exact(8)
        .map(|c| {
            let mut b = [0u8; 8];
            b.copy_from_slice(c);
            f64::from_ne_bytes(b)
        })
        .collect()
}

/// A new NumPy array of `dtype` and `shape` over `bytes` (native endian, C order).
fn array<'py>(
    py: Python<'py>,
    bytes: &[u8],
    dtype: &str,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    let np = py.import("numpy")?;
    let buffer = PyByteArray::new(py, bytes);
    let kwargs = PyDict::new(py);
    kwargs.set_item("dtype", dtype)?;
    np.call_method("frombuffer", (buffer,), Some(&kwargs))?
        .call_method1("reshape", (shape.to_vec(),))
}

/// A float32 array.
pub fn f32_array<'py>(
    py: Python<'py>,
    values: &[f32],
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_ne_bytes()).collect();
    array(py, &bytes, "float32", shape)
}

/// A float64 array.
pub fn f64_array<'py>(
    py: Python<'py>,
    values: &[f64],
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_ne_bytes()).collect();
    array(py, &bytes, "float64", shape)
}

/// A uint32 array.
pub fn u32_array<'py>(
    py: Python<'py>,
    values: &[u32],
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_ne_bytes()).collect();
    array(py, &bytes, "uint32", shape)
}

/// A uint8 array.
pub fn u8_array<'py>(
    py: Python<'py>,
    values: &[u8],
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    array(py, values, "uint8", shape)
}

/// A bool array.
pub fn bool_array<'py>(
    py: Python<'py>,
    values: &[bool],
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    let bytes: Vec<u8> = values.iter().map(|&v| u8::from(v)).collect();
    array(py, &bytes, "bool", shape)
}
