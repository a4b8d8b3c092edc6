//! `pantilt.Counts`: what a read, a conversion or a capture did, as the command line's
//! summary says it.

use std::path::{Path, PathBuf};

use pantilt::{Counts, HeaderUnits, UnitSource, UnitsUsed};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// What a read or a conversion did.
#[pyclass(name = "Counts", module = "pantilt", frozen)]
pub(crate) struct PyCounts {
    /// Samples read.
    #[pyo3(get)]
    pub(crate) read: u64,
    /// Points written (a read: 0).
    #[pyo3(get)]
    pub(crate) written: u64,
    /// Of `written`, invalid samples kept as NaN points.
    #[pyo3(get)]
    kept_nan: u64,
    /// Dropped samples by reason ("non-finite", "no return", ...).
    #[pyo3(get)]
    dropped: Vec<(String, u64)>,
    /// Bad lines skipped.
    #[pyo3(get)]
    bad_lines: u64,
    /// Headers printed again, skipped.
    #[pyo3(get)]
    repeated_headers: u64,
    /// Banner lines before the header, skipped.
    #[pyo3(get)]
    banner_lines: u64,
    /// Rows `where` left out.
    #[pyo3(get)]
    unselected: u64,
    /// Each file written and its points.
    #[pyo3(get)]
    outputs: Vec<(PathBuf, u64)>,
    /// The units each input was read with: `{"distance": ("cm", "header 'distance (cm)'"),
    /// "angle": ("deg", "assumed")}` per input.
    #[pyo3(get)]
    units: Vec<Py<PyDict>>,
    #[pyo3(get)]
    summary: String,
    /// The first input and the units its header names, for `Rig.with_units`.
    #[pyo3(get)]
    pub(crate) path: PathBuf,
    pub(crate) header: HeaderUnits,
}

#[pymethods]
impl PyCounts {
    fn __repr__(&self) -> String {
        format!("Counts({})", self.summary)
    }
    fn __str__(&self) -> String {
        self.summary.clone()
    }
}

/// One input's units as a dict of (unit, where it came from).
fn units_dict<'py>(py: Python<'py>, u: &UnitsUsed) -> PyResult<Py<PyDict>> {
    let from = |s: &UnitSource| match s {
        UnitSource::Rig => "rig".to_owned(),
        UnitSource::Header(c) => format!("header '{c}'"),
        UnitSource::Assumed => "assumed".to_owned(),
    };
    let d = PyDict::new(py);
    d.set_item("distance", (u.distance.0.name(), from(&u.distance.1)))?;
    d.set_item("angle", (u.angle.0.name(), from(&u.angle.1)))?;
    Ok(d.unbind())
}

/// The units a header named, back from what a run used.
fn header_of(u: Option<&UnitsUsed>) -> HeaderUnits {
    let Some(u) = u else {
        return HeaderUnits::default();
    };
    HeaderUnits {
        distance: match &u.distance.1 {
            UnitSource::Header(c) => Some((c.clone(), u.distance.0)),
            _ => None,
        },
        angle: match &u.angle.1 {
            UnitSource::Header(c) => Some((c.clone(), u.angle.0)),
            _ => None,
        },
        // A recording's own range is read with it again (Python's read() then transform).
        range: None,
    }
}

pub(crate) fn counts_of(py: Python<'_>, c: &Counts, path: &Path) -> PyResult<PyCounts> {
    Ok(PyCounts {
        read: c.read,
        written: c.written,
        kept_nan: c.kept_nan,
        dropped: c
            .dropped_by_reason()
            .into_iter()
            .map(|(why, n)| (why.to_string(), n))
            .collect(),
        bad_lines: c.bad_lines,
        repeated_headers: c.repeated_headers,
        banner_lines: c.banner_lines,
        unselected: c.unselected,
        outputs: c.outputs.clone(),
        units: c
            .units
            .iter()
            .map(|u| units_dict(py, u))
            .collect::<PyResult<_>>()?,
        summary: c.describe("where"),
        path: path.to_owned(),
        header: header_of(c.units.first()),
    })
}
