//! `pantilt.info`: what a scan holds — counts, ranges, the cloud's box, the runs of a log and
//! how the servos moved (serpentine or one-way) — as `pantilt info` prints it.

use std::path::PathBuf;

use pantilt::{AxisPattern, Backend, InputOptions, KeyColumn, Span};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::counts::{counts_of, PyCounts};
use crate::options::input_options;
use crate::rig::{rig_of, PyRig};
use crate::signals::Interruptible;

/// A point's x, y, z.
type Xyz = (f64, f64, f64);

/// What a scan holds: `counts` (a `Counts`: read, valid as `written`, dropped by reason, bad
/// lines...), the `distance` (metres), `pan` and `tilt` (degrees) ranges of its valid samples
/// and their points' `bbox` (each a (least, most) pair, None when no sample is valid; the box a
/// pair of (x, y, z)), its `columns`, the values of its run column with their samples
/// (`runs`, a dict, and `run_column`), and `pattern`: for "pan" and "tilt", a dict of `kind`
/// ("serpentine", "one-way", "irregular", "still"), `sweeps`, `positions` (least, median,
/// most), `step` (degrees, the commonest move), `turns`, `fly_backs`, `wraps`; and `piles`: raw distances that pass as
/// valid yet look like a sensor's floor or sentinel, each a dict of `raw` (the log's unit),
/// `distance` (metres), `samples`, `share` (of the valid samples), `integer_max` (65535 or
/// 32767) and `end` ("least", "greatest" or None).
#[pyclass(name = "Info", module = "pantilt", frozen, get_all)]
pub(crate) struct PyInfo {
    counts: Py<PyCounts>,
    distance: Option<(f64, f64)>,
    pan: Option<(f64, f64)>,
    tilt: Option<(f64, f64)>,
    bbox: Option<(Xyz, Xyz)>,
    columns: Vec<String>,
    run_column: Option<String>,
    runs: Py<PyDict>,
    pattern: Py<PyDict>,
    piles: Vec<Py<PyDict>>,
}

#[pymethods]
impl PyInfo {
    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let counts = self.counts.borrow(py);
        let kind = |axis: &str| -> PyResult<String> {
            let p = self.pattern.bind(py).get_item(axis)?;
            Ok(match p {
                Some(d) => d.get_item("kind")?.extract()?,
                None => String::new(),
            })
        };
        Ok(format!(
            "Info(read={}, valid={}, pan={}, tilt={})",
            counts.read,
            counts.written,
            kind("pan")?,
            kind("tilt")?
        ))
    }
}

fn span(s: &Span) -> Option<(f64, f64)> {
    (!s.is_empty()).then_some((s.min, s.max))
}

fn axis_dict<'py>(py: Python<'py>, a: &AxisPattern) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("kind", a.kind.name())?;
    d.set_item("sweeps", a.sweeps)?;
    d.set_item(
        "positions",
        (a.positions[0], a.positions[1], a.positions[2]),
    )?;
    d.set_item("step", a.step)?;
    d.set_item("turns", a.turns)?;
    d.set_item("fly_backs", a.fly_backs)?;
    d.set_item("wraps", a.wraps)?;
    Ok(d)
}

/// Reads the scan at `path` to the end and describes it, as `pantilt info` does (bad lines
/// counted and skipped unless `on_bad_line="error"`; the input options are `read`'s).
#[pyfunction]
#[pyo3(signature = (path, rig=None, *, format=None, layout=None, columns=None, column=None, delimiter=None, decimal=None, on_bad_line="skip", r#where=None, scan_topic=None, joint=None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn info(
    py: Python<'_>,
    path: PathBuf,
    rig: Option<&PyRig>,
    format: Option<&str>,
    layout: Option<&str>,
    columns: Option<&str>,
    column: Option<&Bound<'_, PyDict>>,
    delimiter: Option<&str>,
    decimal: Option<&str>,
    on_bad_line: &str,
    r#where: Option<&Bound<'_, PyAny>>,
    scan_topic: Option<String>,
    joint: Option<String>,
) -> PyResult<PyInfo> {
    let opts = InputOptions {
        key_column: KeyColumn::RunLike,
        topic: scan_topic,
        joint,
        ..input_options(
            format,
            layout,
            columns,
            column,
            delimiter,
            decimal,
            on_bad_line,
            r#where,
        )?
    };
    let rig = rig_of(rig);
    let run = Interruptible::new();
    let info = run.detach(py, || {
        let source = pantilt::Source::open_for(&path, &opts, &rig)?;
        pantilt::scan_info(source, &rig, &mut Backend::cpu(), &run.cancel)
    });
    let info = run.finish(info)?;
    let runs = PyDict::new(py);
    let mut run_column = None;
    if let Some((column, values)) = &info.runs {
        run_column = Some(column.clone());
        for (value, n) in values {
            runs.set_item(value, n)?;
        }
    }
    let pattern = PyDict::new(py);
    pattern.set_item("pan", axis_dict(py, &info.pattern.pan)?)?;
    pattern.set_item("tilt", axis_dict(py, &info.pattern.tilt)?)?;
    let b = &info.bbox;
    let bbox = (!b[0].is_empty()).then_some((
        (b[0].min, b[1].min, b[2].min),
        (b[0].max, b[1].max, b[2].max),
    ));
    let piles = info
        .piles
        .iter()
        .map(|p| {
            let d = PyDict::new(py);
            d.set_item("raw", p.raw)?;
            d.set_item("distance", p.distance)?;
            d.set_item("samples", p.samples)?;
            d.set_item("share", p.share)?;
            d.set_item("integer_max", p.integer_max)?;
            d.set_item(
                "end",
                p.end.map(|e| match e {
                    pantilt::End::Least => "least",
                    pantilt::End::Greatest => "greatest",
                }),
            )?;
            Ok(d.unbind())
        })
        .collect::<PyResult<Vec<_>>>()?;
    Ok(PyInfo {
        counts: Py::new(py, counts_of(py, &info.counts, &path)?)?,
        distance: span(&info.distance),
        pan: span(&info.pan),
        tilt: span(&info.tilt),
        bbox,
        columns: info.columns.clone(),
        run_column,
        runs: runs.unbind(),
        pattern: pattern.unbind(),
        piles,
    })
}
