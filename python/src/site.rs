//! `pantilt.register`: the poses of several stations of one site, as a `Site` that
//! `convert(site=...)` takes and `Site.save` writes as the command line's site file.

use std::path::PathBuf;

use pantilt::{Cancel, RegisterOptions, Rig, Site, Station};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::errors::value_err;
use crate::options::input_options;
use crate::signals::Interruptible;

/// The stations of a site, placed: `stations` is a list of dicts (`scan`, `rig`, `pose`:
/// `position`, `yaw`, `pitch`, `roll`; `sigma`: the same keys, one-sigma; `rms`, `overlap`
/// and `points`), `noise` the residuals' robust sigma in metres.
#[pyclass(name = "Site", module = "pantilt", frozen)]
pub(crate) struct PySite {
    pub(crate) site: Site,
    #[pyo3(get)]
    stations: Py<PyList>,
    #[pyo3(get)]
    noise: f64,
}

#[pymethods]
impl PySite {
    /// The site file's text, for a file at `path` (scans and rigs relative to its folder).
    fn to_toml(&self, path: PathBuf) -> PyResult<String> {
        self.site.to_toml(&path).map_err(crate::errors::py_err)
    }

    /// Writes the site file at `path` (what `pantilt convert --site` reads).
    fn save(&self, path: PathBuf) -> PyResult<()> {
        let text = self.site.to_toml(&path).map_err(crate::errors::py_err)?;
        std::fs::write(&path, text).map_err(|e| crate::errors::py_err(pantilt::Error::io(&path, e)))
    }

    /// Reads a site file (checked: every scan there and unchanged).
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<PySite> {
        let site = Site::load(&path, &Cancel::default()).map_err(crate::errors::py_err)?;
        Python::attach(|py| of_site(py, site, None))
    }

    fn __repr__(&self) -> String {
        format!("pantilt.Site({} stations)", self.site.stations.len())
    }
}

fn pose_dict<'py>(
    py: Python<'py>,
    position: [f64; 3],
    yaw: f64,
    pitch: f64,
    roll: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("position", position.to_vec())?;
    d.set_item("yaw", yaw)?;
    d.set_item("pitch", pitch)?;
    d.set_item("roll", roll)?;
    Ok(d)
}

fn of_site(py: Python<'_>, site: Site, reg: Option<&pantilt::Registration>) -> PyResult<PySite> {
    let stations = PyList::empty(py);
    for (k, s) in site.stations.iter().enumerate() {
        let d = PyDict::new(py);
        d.set_item("scan", &s.scan)?;
        d.set_item("rig", &s.rig)?;
        let p = &s.pose;
        d.set_item("pose", pose_dict(py, p.position, p.yaw, p.pitch, p.roll)?)?;
        match s.sigma {
            Some(g) => d.set_item("sigma", pose_dict(py, g.position, g.yaw, g.pitch, g.roll)?)?,
            None => d.set_item("sigma", py.None())?,
        }
        if let Some(placed) = reg.map(|r| &r.stations[k]) {
            d.set_item("rms", placed.rms)?;
            d.set_item("overlap", placed.overlap)?;
            d.set_item("points", placed.points)?;
        }
        stations.append(d)?;
    }
    Ok(PySite {
        noise: reg.map_or(f64::NAN, |r| r.noise),
        stations: stations.unbind(),
        site,
    })
}

/// Places the stations of one site from their scans alone (`pantilt register`): `scans` are
/// files, `rigs` rig files (one for all, or one per scan; a rig's [pose] gives station 0's
/// place and, with `dof=4`, every station's pitch and roll). `add`: a `Site` (or a site
/// file's path) to place the scans into, its stations' poses kept. A scene that looks the same
/// under two poses, or stations that share nothing, raise `ValueError` saying so.
#[pyfunction]
#[pyo3(signature = (scans, rigs=None, *, dof=4, add=None, format=None, layout=None, columns=None, column=None, delimiter=None, decimal=None, on_bad_line="error", r#where=None, scan_topic=None, joint=None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn register(
    py: Python<'_>,
    scans: Vec<PathBuf>,
    rigs: Option<Vec<PathBuf>>,
    dof: u32,
    add: Option<&Bound<'_, PyAny>>,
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
) -> PyResult<PySite> {
    let dof: pantilt::Dof = dof.to_string().parse().map_err(value_err)?;
    let input = pantilt::InputOptions {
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
    let rig_files = pantilt::rigs_per_scan(&rigs.unwrap_or_default(), scans.len())
        .map_err(crate::errors::py_err)?;
    let site = add.map(site_of).transpose()?;
    let run = Interruptible::new();
    let cancel = run.cancel.clone();
    let result = run.detach(py, || -> pantilt::Result<(Site, pantilt::Registration)> {
        let known = match &site {
            Some(site) => site.stations(&cancel)?,
            None => Vec::new(),
        };
        let stations = scans
            .iter()
            .zip(&rig_files)
            .map(|(path, rig)| {
                Ok(Station {
                    path: path.clone(),
                    rig: match rig {
                        Some(p) => Rig::load_with(p, &cancel)?,
                        None => Rig::default(),
                    },
                    input: None,
                })
            })
            .collect::<pantilt::Result<Vec<_>>>()?;
        let opts = RegisterOptions {
            dof,
            input: input.clone(),
            cancel: cancel.clone(),
            ..RegisterOptions::default()
        };
        let reg = pantilt::register_adding(&known, &stations, &opts)?;
        let new: Vec<_> = scans
            .iter()
            .cloned()
            .zip(rig_files.iter().cloned())
            .map(|(s, r)| (s, r, input.clone()))
            .collect();
        let placed = Site::adding(site.as_ref(), &new, &reg)?;
        Ok((placed, reg))
    });
    let (site, reg) = run.finish(result)?;
    of_site(py, site, Some(&reg))
}

/// A `pantilt.Site`, or a site file's path, as the library's site.
pub(crate) fn site_of(obj: &Bound<'_, PyAny>) -> PyResult<pantilt::Site> {
    if let Ok(s) = obj.cast::<PySite>() {
        return Ok(s.get().site.clone());
    }
    let path: PathBuf = obj
        .extract()
        .map_err(|_| value_err("site must be a pantilt.Site or a site file's path"))?;
    pantilt::Site::load(&path, &pantilt::Cancel::default()).map_err(crate::errors::py_err)
}
