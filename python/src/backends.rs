//! One open backend per kind for the process: opening a GPU costs far more than a call.

use std::sync::Mutex;

use pantilt::{Backend, BackendKind, CpuKernel, GpuOptions};
use pyo3::PyResult;

use crate::errors::value_err;

/// The backend a `backend=` keyword names.
pub(crate) fn backend_kind(name: &str) -> PyResult<BackendKind> {
    name.parse::<BackendKind>().map_err(value_err)
}

static BACKENDS: Mutex<Vec<(BackendKind, Backend)>> = Mutex::new(Vec::new());

/// Runs `f` with the process's backend of `kind`, opened at its first use.
pub(crate) fn with_backend<T>(
    kind: BackendKind,
    f: impl FnOnce(&mut Backend) -> pantilt::Result<T>,
) -> pantilt::Result<T> {
    let mut open = BACKENDS.lock().unwrap_or_else(|e| e.into_inner());
    let at = match open.iter().position(|(k, _)| *k == kind) {
        Some(at) => at,
        None => {
            let b = Backend::open(kind, &GpuOptions::default(), CpuKernel::default())?;
            open.push((kind, b));
            open.len() - 1
        }
    };
    f(&mut open[at].1)
}
