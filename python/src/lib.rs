//! `pantilt._native`: the library's jobs for numpy arrays, one file per job (as rerun's
//! bindings are laid out): the rig, arrays in and out, the backends, transform, files (read
//! and convert), images (render and range images), calibration, info, and what they share:
//! the input options, the counts, the errors and Ctrl-C handling. Every function checks its arguments, releases the GIL for the work,
//! and raises `ValueError` (or `OSError` for a file that cannot be read or written,
//! `MemoryError`, `KeyboardInterrupt`) with the message the command line prints.
//! `pantilt/__init__.py` re-exports it; `pantilt/_native.pyi` types it.

mod arrays;
mod backends;
mod calibrate;
mod capture;
mod counts;
mod errors;
mod files;
mod images;
mod info;
mod options;
mod rig;
mod signals;
mod site;
mod transform;

use pyo3::prelude::*;

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<rig::PyRig>()?;
    m.add_class::<counts::PyCounts>()?;
    m.add_class::<images::PyRangeImage>()?;
    m.add_class::<calibrate::PyCalibration>()?;
    m.add_class::<info::PyInfo>()?;
    m.add_class::<site::PySite>()?;
    m.add_class::<capture::PyCapture>()?;
    m.add("BadLineWarning", m.py().get_type::<files::BadLineWarning>())?;
    m.add_function(wrap_pyfunction!(transform::transform, m)?)?;
    m.add_function(wrap_pyfunction!(transform::_rust_transform_seconds, m)?)?;
    m.add_function(wrap_pyfunction!(files::read, m)?)?;
    m.add_function(wrap_pyfunction!(files::convert, m)?)?;
    m.add_function(wrap_pyfunction!(capture::capture, m)?)?;
    m.add_function(wrap_pyfunction!(images::render, m)?)?;
    m.add_function(wrap_pyfunction!(images::range_image, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate::calibrate, m)?)?;
    m.add_function(wrap_pyfunction!(info::info, m)?)?;
    m.add_function(wrap_pyfunction!(site::register, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
