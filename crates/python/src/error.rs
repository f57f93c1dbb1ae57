//! The crates' errors as Python exceptions: `geotask.GeotaskError` with the error's message
//! (and its causes, where the message does not already name them).

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;

create_exception!(
    geotask,
    GeotaskError,
    PyException,
    "An error of the geotask library (invalid parameters, images, runs, controller inputs)."
);

/// A crate error as a [`GeotaskError`] carrying its message and its chain of causes.
pub fn to_py_err<E: std::error::Error>(e: E) -> PyErr {
    let mut message = e.to_string();
    let mut source = e.source();
    while let Some(cause) = source {
        let text = cause.to_string();
        if !message.contains(&text) {
            message.push_str(": ");
            message.push_str(&text);
        }
        source = cause.source();
    }
    GeotaskError::new_err(message)
}
