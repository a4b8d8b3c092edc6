//! `pantilt.calibrate`: the rig's unknown offsets fitted from one scan of a room.

use pantilt::CalibrateOptions;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::errors::value_err;
use crate::images::source_of;
use crate::rig::{rig_of, PyRig};
use crate::signals::Interruptible;

/// A calibration: the fitted `rig`, each fitted term as a dict (`key`, `value`, `sigma`),
/// each term asked for and kept at its start value as a dict (`key`, `value`, `sigma` or
/// None, `why`: a backlash the scan cannot show, a term the planes do not fix), the
/// point-to-plane RMS before and after (metres), the range noise, the planes used, and the
/// raw distances left out of the fit as no surface's (`left_out`: dicts of `raw`, `distance`,
/// `samples`, `share`).
#[pyclass(name = "Calibration", module = "pantilt", frozen, get_all)]
pub(crate) struct PyCalibration {
    rig: PyRig,
    terms: Py<PyList>,
    kept: Py<PyList>,
    rms_before: f64,
    rms_after: f64,
    noise: f64,
    planes: usize,
    left_out: Py<PyList>,
}

/// Fits the rig's unknown offsets (tx, ty, the tilt zero, the range bias, the servos'
/// backlash) from one scan of a room (a file or an (N, 3) array, in the order the samples
/// were taken), starting from `rig`; `fit` names the terms (default all six, a backlash only
/// where the scan sweeps its axis both ways).
#[pyfunction]
#[pyo3(signature = (scan, rig=None, *, fit=None))]
pub(crate) fn calibrate(
    py: Python<'_>,
    scan: &Bound<'_, PyAny>,
    rig: Option<&PyRig>,
    fit: Option<Vec<String>>,
) -> PyResult<PyCalibration> {
    let start = rig_of(rig);
    let open = source_of(py, scan, &start)?;
    let run = Interruptible::new();
    let mut opts = CalibrateOptions {
        cancel: run.cancel.clone(),
        ..CalibrateOptions::default()
    };
    if let Some(fit) = fit {
        opts.fit = fit
            .iter()
            .map(|t| t.parse())
            .collect::<Result<_, _>>()
            .map_err(|e: String| value_err(e))?;
    }
    let cal = run.detach(py, || {
        open().and_then(|s| pantilt::calibrate_source(s, &start, &opts))
    });
    let (cal, _) = run.finish(cal)?;
    let terms = PyList::empty(py);
    for t in &cal.terms {
        let d = PyDict::new(py);
        d.set_item("key", t.term.key())?;
        d.set_item("value", t.value)?;
        d.set_item("sigma", t.sigma)?;
        terms.append(d)?;
    }
    let kept = PyList::empty(py);
    for t in &cal.kept {
        let d = PyDict::new(py);
        d.set_item("key", t.term.key())?;
        d.set_item("value", t.value)?;
        d.set_item("sigma", t.sigma)?;
        d.set_item("why", &t.why)?;
        kept.append(d)?;
    }
    let left_out = PyList::empty(py);
    for p in &cal.left_out {
        let d = PyDict::new(py);
        d.set_item("raw", p.raw)?;
        d.set_item("distance", p.distance)?;
        d.set_item("samples", p.samples)?;
        d.set_item("share", p.share)?;
        left_out.append(d)?;
    }
    Ok(PyCalibration {
        rig: PyRig {
            rig: cal.rig.clone(),
        },
        terms: terms.unbind(),
        kept: kept.unbind(),
        rms_before: cal.rms_before,
        rms_after: cal.rms_after,
        noise: cal.noise,
        planes: cal.planes.len(),
        left_out: left_out.unbind(),
    })
}
