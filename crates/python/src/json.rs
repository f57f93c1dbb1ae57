//! Settings and records as plain Python values: the crates' serde forms (JSON) turned into
//! dicts, lists, numbers and strings, and a dict of overrides applied to a settings struct's
//! defaults with the struct's own field names.

use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value;

/// A JSON value as the Python value `json.loads` would give.
pub fn to_py<'py>(py: Python<'py>, value: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match value {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => b.into_pyobject(py)?.to_owned().into_any(),
        Value::Number(n) => {
            if let Some(i) = n.as_u64() {
                i.into_pyobject(py)?.into_any()
            } else if let Some(i) = n.as_i64() {
                i.into_pyobject(py)?.into_any()
            } else {
                n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any()
            }
        }
        Value::String(s) => s.into_pyobject(py)?.into_any(),
        Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(to_py(py, item)?)?;
            }
            list.into_any()
        }
        Value::Object(map) => {
            let dict = PyDict::new(py);
            for (k, v) in map {
                dict.set_item(k, to_py(py, v)?)?;
            }
            dict.into_any()
        }
    })
}

/// A serialisable record as a Python value.
pub fn record<'py, T: Serialize>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    let json = serde_json::to_value(value).map_err(|e| PyValueError::new_err(e.to_string()))?;
    to_py(py, &json)
}

/// A Python value (dicts, lists, numbers, strings, None) as JSON, through `json.dumps`.
pub fn from_py(obj: &Bound<'_, PyAny>) -> PyResult<Value> {
    let text: String = obj
        .py()
        .import("json")?
        .call_method1("dumps", (obj,))?
        .extract()?;
    serde_json::from_str(&text).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// `defaults` with the entries of the dict `overrides` replacing the fields they name (a
/// field's whole value: nested settings are given whole). A name that is not a field is an
/// error naming the known ones.
pub fn merge(defaults: Value, overrides: Value, what: &str) -> Result<Value, String> {
    let Value::Object(mut fields) = defaults else {
        return Err(format!("{what}: the defaults are not a record"));
    };
    match overrides {
        Value::Null => {}
        Value::Object(given) => {
            for (name, value) in given {
                match fields.get_mut(&name) {
                    Some(slot) => *slot = value,
                    None => {
                        let known: Vec<&str> = fields.keys().map(String::as_str).collect();
                        return Err(format!(
                            "{what}: unknown parameter {name:?} (known: {})",
                            known.join(", ")
                        ));
                    }
                }
            }
        }
        other => return Err(format!("{what}: parameters must be a dict, got {other}")),
    }
    Ok(Value::Object(fields))
}

/// Settings of type `T`: `defaults` with the optional dict `params` applied ([`merge`]).
pub fn settings<T: Serialize + DeserializeOwned>(
    defaults: &T,
    params: Option<&Bound<'_, PyAny>>,
    what: &str,
) -> PyResult<T> {
    let base = serde_json::to_value(defaults).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let overrides = match params {
        Some(p) if !p.is_none() => {
            if !p.is_instance_of::<PyDict>() {
                return Err(PyTypeError::new_err(format!(
                    "{what}: parameters must be a dict"
                )));
            }
            from_py(p)?
        }
        _ => Value::Null,
    };
    let merged = merge(base, overrides, what).map_err(PyValueError::new_err)?;
    serde_json::from_value(merged).map_err(|e| PyValueError::new_err(format!("{what}: {e}")))
}
