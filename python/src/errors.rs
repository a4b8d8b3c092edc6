//! pantilt's errors as Python's: `OSError` with its errno (so that a missing file is a
//! `FileNotFoundError`) for a file, `MemoryError` for an input that memory cannot hold,
//! `KeyboardInterrupt` for a run Ctrl-C stopped, else `ValueError`; the message is the
//! command line's.

use pyo3::exceptions::{PyKeyboardInterrupt, PyMemoryError, PyOSError, PyValueError};
use pyo3::PyErr;

/// A pantilt error as Python's.
pub(crate) fn py_err(e: pantilt::Error) -> PyErr {
    let message = e.chain();
    match &e {
        pantilt::Error::Interrupted => return PyKeyboardInterrupt::new_err(message),
        pantilt::Error::OutOfMemory { .. } => return PyMemoryError::new_err(message),
        _ => {}
    }
    if let Some(os) = e.os_error() {
        return match os.raw_os_error() {
            Some(code) => PyOSError::new_err((code, message)),
            None => PyOSError::new_err(message),
        };
    }
    PyValueError::new_err(message)
}

/// A `ValueError`.
pub(crate) fn value_err(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}
