//! `pantilt.Rig`: the rig file's keys as keyword arguments and attributes, checked as a rig
//! file's are.

use std::path::{Path, PathBuf};

use pantilt::Rig;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString};

use crate::counts::PyCounts;
use crate::errors::{py_err, value_err};
use crate::signals::Interruptible;

/// A rig: its keys are those of the rig file (`pan_translation`, `tilt_translation`,
/// `angle_unit`, `distance_unit`, `pan_offset`, `tilt_offset`, `pan_scale`, `tilt_scale`,
/// `distance_offset`, `pan_backlash`, `tilt_backlash`, `min_range`, `max_range`, `sensor`,
/// `sensor_model`, `sensor_serial`, `pose`, `schedule` and `columns` as dicts), checked as the rig
/// file's are.
#[pyclass(name = "Rig", module = "pantilt", frozen, eq)]
#[derive(Clone, PartialEq)]
pub(crate) struct PyRig {
    pub(crate) rig: Rig,
}

/// A Python value as a TOML value (numbers, strings, booleans, sequences, dicts).
fn toml_value(key: &str, v: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    if let Ok(b) = v.cast::<pyo3::types::PyBool>() {
        return Ok(toml::Value::Boolean(b.is_true()));
    }
    if let Ok(i) = v.extract::<i64>() {
        return Ok(toml::Value::Integer(i));
    }
    if let Ok(f) = v.extract::<f64>() {
        return Ok(toml::Value::Float(f));
    }
    if let Ok(s) = v.cast::<PyString>() {
        return Ok(toml::Value::String(s.to_cow()?.into_owned()));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut table = toml::Table::new();
        for (k, item) in d.iter() {
            let k: String = k.extract()?;
            let value = toml_value(&format!("{key}.{k}"), &item)?;
            table.insert(k, value);
        }
        return Ok(toml::Value::Table(table));
    }
    if v.hasattr("__len__")? && v.hasattr("__iter__")? {
        let mut items = Vec::new();
        for item in v.try_iter()? {
            items.push(toml_value(key, &item?)?);
        }
        return Ok(toml::Value::Array(items));
    }
    Err(value_err(format!(
        "the rig key {key} = {} is not a number, a string, a list or a dict",
        v.repr()?
    )))
}

#[pymethods]
impl PyRig {
    /// `Rig(pan_translation=[0, 0, 0.08], angle_unit="deg", ...)`: the rig file's keys.
    #[new]
    #[pyo3(signature = (**keys))]
    fn new(keys: Option<&Bound<'_, PyDict>>) -> PyResult<PyRig> {
        let mut table = toml::Table::new();
        if let Some(keys) = keys {
            for (k, v) in keys.iter() {
                let k: String = k.extract()?;
                let value = toml_value(&k, &v)?;
                table.insert(k, value);
            }
        }
        // Deserialized from the table itself, not from its text: the message is then serde's
        // alone ("unknown field `x`, expected one of ..."), without a TOML excerpt.
        let parse = |t: toml::Table| toml::Value::Table(t).try_into::<Rig>();
        let rig = parse(table.clone()).map_err(|e| {
            // serde names an unknown key but not the key of a bad value: find it alone.
            let key = table.iter().find_map(|(k, v)| {
                let alone = toml::Table::from_iter([(k.clone(), v.clone())]);
                parse(alone).is_err().then_some(k)
            });
            match key {
                Some(k) if !e.message().contains("unknown field") => {
                    value_err(format!("Rig(): {k}: {}", e.message()))
                }
                _ => value_err(format!("Rig(): {}", e.message())),
            }
        })?;
        rig.validate().map_err(py_err)?;
        Ok(PyRig { rig })
    }

    /// The rig of a rig file (TOML; at most 1 MiB, read so that Ctrl-C stops it).
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<PyRig> {
        let run = Interruptible::new();
        let rig = run.detach(py, || Rig::load_with(&path, &run.cancel));
        run.finish(rig).map(|rig| PyRig { rig })
    }

    /// The rig of a rig file's text.
    #[staticmethod]
    fn from_toml(text: &str) -> PyResult<PyRig> {
        Rig::from_toml(text, Path::new("<text>"))
            .map(|rig| PyRig { rig })
            .map_err(py_err)
    }

    /// The rig file's text.
    fn to_toml(&self) -> String {
        self.rig.to_toml()
    }

    /// The rig's keys and values, as a dict (`pose` a dict of its own; a unit not set is
    /// absent).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let table = toml::Table::try_from(&self.rig).map_err(|e| value_err(e.to_string()))?;
        let d = PyDict::new(py);
        for (k, v) in &table {
            d.set_item(k, py_value(py, v)?)?;
        }
        Ok(d)
    }

    /// A key's value (`rig.tilt_translation`, `rig.pose["yaw"]`); the optional keys
    /// (`angle_unit`, `distance_unit`, `sensor`, `sensor_model`, `sensor_serial`, `schedule`,
    /// `columns`)
    /// are None where the rig sets none.
    fn __getattr__<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
        let d = self.to_dict(py)?;
        if let Some(v) = d.get_item(name)? {
            return Ok(v);
        }
        const OPTIONAL: [&str; 7] = [
            "angle_unit",
            "distance_unit",
            "sensor",
            "sensor_model",
            "sensor_serial",
            "schedule",
            "columns",
        ];
        if OPTIONAL.contains(&name) {
            return Ok(py.None().into_bound(py));
        }
        Err(pyo3::exceptions::PyAttributeError::new_err(format!(
            "a Rig has no key '{name}'"
        )))
    }

    /// The rig with the units a scan's header names (`distance (cm)`), as
    /// `read(..., return_counts=True)` reports them: what `convert` applies by itself. A unit
    /// the rig sets and the header contradicts is a `ValueError`.
    fn with_units(&self, counts: &PyCounts) -> PyResult<PyRig> {
        self.rig
            .with_header_units(&counts.header)
            .map(|rig| PyRig { rig })
            .map_err(|e| value_err(format!("{}: {e}", counts.path.display())))
    }

    /// Pickles as its rig file's text, so that a rig travels to other processes (Dask's
    /// process pool, a `dask.distributed` cluster, `multiprocessing`).
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        let from_toml = py.get_type::<PyRig>().getattr("from_toml")?;
        Ok((from_toml, (self.to_toml(),)))
    }

    /// The keys that differ from the default rig.
    fn __repr__(&self) -> PyResult<String> {
        let table = |r: &Rig| toml::Table::try_from(r).map_err(|e| value_err(e.to_string()));
        let (mine, default) = (table(&self.rig)?, table(&Rig::default())?);
        let keys: Vec<String> = mine
            .iter()
            .filter(|(k, v)| default.get(*k) != Some(v))
            .map(|(k, v)| format!("{k}={}", python_literal(v)))
            .collect();
        Ok(format!("Rig({})", keys.join(", ")))
    }
}

/// A TOML value as a Python value.
fn py_value<'py>(py: Python<'py>, v: &toml::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        toml::Value::String(s) => s.into_pyobject(py)?.into_any(),
        toml::Value::Integer(i) => i.into_pyobject(py)?.into_any(),
        toml::Value::Float(f) => f.into_pyobject(py)?.into_any(),
        toml::Value::Boolean(b) => b.into_pyobject(py)?.to_owned().into_any(),
        toml::Value::Array(a) => {
            let items = a
                .iter()
                .map(|x| py_value(py, x))
                .collect::<PyResult<Vec<_>>>()?;
            PyList::new(py, items)?.into_any()
        }
        toml::Value::Table(t) => {
            let d = PyDict::new(py);
            for (k, x) in t {
                d.set_item(k, py_value(py, x)?)?;
            }
            d.into_any()
        }
        toml::Value::Datetime(d) => d.to_string().into_pyobject(py)?.into_any(),
    })
}

/// A TOML value as Python would write it.
fn python_literal(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => format!("{s:?}"),
        toml::Value::Boolean(b) => if *b { "True" } else { "False" }.into(),
        toml::Value::Array(a) => {
            let items: Vec<String> = a.iter().map(python_literal).collect();
            format!("[{}]", items.join(", "))
        }
        toml::Value::Table(t) => {
            let items: Vec<String> = t
                .iter()
                .map(|(k, v)| format!("{k:?}: {}", python_literal(v)))
                .collect();
            format!("{{{}}}", items.join(", "))
        }
        other => other.to_string(),
    }
}

pub(crate) fn rig_of(rig: Option<&PyRig>) -> Rig {
    rig.map_or_else(Rig::default, |r| r.rig.clone())
}
