//! `pantilt.render` and `pantilt.range_image`: depth images of a scan, as arrays.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use numpy::{IntoPyArray, PyArray2, PyArrayMethods};
use pantilt::{Camera, InputOptions, RangeImageOptions, Renderer, Sample, Source, DEFAULT_CHUNK};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

use crate::arrays::samples_array;
use crate::backends::{backend_kind, with_backend};
use crate::errors::value_err;
use crate::rig::{rig_of, PyRig};
use crate::signals::Interruptible;

fn vec3(name: &str, v: &Bound<'_, PyAny>) -> PyResult<pantilt::DVec3> {
    let v: Vec<f64> = v
        .extract()
        .map_err(|_| value_err(format!("{name} must be three numbers")))?;
    match v[..] {
        [x, y, z] => Ok(pantilt::DVec3::new(x, y, z)),
        _ => Err(value_err(format!(
            "{name} must be three numbers, not {}",
            v.len()
        ))),
    }
}

/// `size=`: any sequence of two whole numbers (a tuple, a list, an array).
fn size(v: Option<&Bound<'_, PyAny>>) -> PyResult<(u32, u32)> {
    let Some(v) = v else { return Ok(Camera::SIZE) };
    let wh: Vec<u32> = v
        .extract()
        .map_err(|_| value_err("size must be two whole numbers (width, height)"))?;
    match wh[..] {
        [w, h] => Ok((w, h)),
        _ => Err(value_err(format!(
            "size must be two numbers (width, height), not {}",
            wh.len()
        ))),
    }
}

/// A depth image's metres as an (H, W) float32 array, NaN where no point fell.
fn image_array<'py>(
    py: Python<'py>,
    width: u32,
    height: u32,
    metres: Vec<f32>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let metres: Vec<f32> = metres
        .into_iter()
        .map(|m| if m > 0.0 { m } else { f32::NAN })
        .collect();
    metres
        .into_pyarray(py)
        .reshape([height as usize, width as usize])
}

/// Renders samples through a pinhole camera (positions in the seed frame, metres; `fov` the
/// horizontal field of view in degrees; `size` (width, height)): an (H, W) float32 array of
/// the depth along the view axis in metres, NaN where no point fell. Row 0 is the top. The
/// defaults are the command line's.
#[pyfunction]
#[pyo3(
    signature = (samples, rig, eye, look_at, up=None, fov=Camera::FOV_DEG, size=None, point_size=1, *, far=Camera::FAR, backend="auto"),
    text_signature = "(samples, rig, eye, look_at, up=(0, 0, 1), fov=90.0, size=(640, 480), point_size=1, *, far=65.535, backend='auto')"
)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn render<'py>(
    py: Python<'py>,
    samples: &Bound<'py, PyAny>,
    rig: Option<&PyRig>,
    eye: &Bound<'py, PyAny>,
    look_at: &Bound<'py, PyAny>,
    up: Option<&Bound<'py, PyAny>>,
    fov: f64,
    size: Option<&Bound<'py, PyAny>>,
    point_size: u32,
    far: f64,
    backend: &str,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let (width, height) = self::size(size)?;
    let camera = Camera {
        up: up
            .map(|u| vec3("up", u))
            .transpose()?
            .unwrap_or(pantilt::DVec3::Z),
        fov_deg: fov,
        point_size,
        far,
        ..Camera::looking(vec3("eye", eye)?, vec3("look_at", look_at)?, width, height)
    };
    let kind = backend_kind(backend)?;
    let rig = rig_of(rig);
    let a = samples_array(py, samples)?;
    let s: &[Sample] = bytemuck::cast_slice(a.as_slice().map_err(|e| value_err(e.to_string()))?);
    let run = Interruptible::new();
    let image = run.detach(py, || {
        with_backend(kind, |b| {
            let mut r = Renderer::new(b, &camera, &rig)?;
            for part in s.chunks(4 * DEFAULT_CHUNK) {
                run.cancel.check()?;
                r.draw(part)?;
            }
            r.finish()
        })
    });
    let image = run.finish(image)?;
    image_array(py, image.width, image.height, image.metres)
}

/// Opens a scan's samples afresh each call, for the jobs that read it twice.
pub(crate) type Opener = Box<dyn Fn() -> pantilt::Result<Source> + Send + Sync>;

/// A scan's samples as a source the streaming jobs read: a file, or an array (shared by
/// every pass, not copied again).
/// A file is read as `rig` has it read (its `[schedule]`).
pub(crate) fn source_of(
    py: Python<'_>,
    scan: &Bound<'_, PyAny>,
    rig: &pantilt::Rig,
) -> PyResult<Opener> {
    if let Ok(path) = scan.extract::<PathBuf>() {
        if scan.cast::<PyString>().is_ok() || scan.hasattr("__fspath__")? {
            let rig = rig.clone();
            return Ok(Box::new(move || {
                Source::open_for(&path, &InputOptions::default(), &rig)
            }));
        }
    }
    let a = samples_array(py, scan)?;
    let samples: Arc<[Sample]> =
        bytemuck::cast_slice(a.as_slice().map_err(|e| value_err(e.to_string()))?).into();
    Ok(Box::new(move || {
        Ok(Source::from_samples(samples.clone(), Path::new("<array>")))
    }))
}

/// A range image: `metres` (H, W) float32, NaN where no sample fell; `grid`, where each
/// pixel lies in pan and tilt (degrees); `stats`, what was placed.
#[pyclass(name = "RangeImage", module = "pantilt", frozen, get_all)]
pub(crate) struct PyRangeImage {
    metres: Py<PyArray2<f32>>,
    grid: Py<PyDict>,
    stats: Py<PyDict>,
}

/// The scan's own range image (a file or an (N, 3) array of samples): one column per pan
/// bin, one row per tilt bin, seen from behind the scanner. With both steps given, the scan
/// is read once.
#[pyfunction]
#[pyo3(signature = (scan, rig=None, *, pan_step=None, tilt_step=None))]
pub(crate) fn range_image(
    py: Python<'_>,
    scan: &Bound<'_, PyAny>,
    rig: Option<&PyRig>,
    pan_step: Option<f64>,
    tilt_step: Option<f64>,
) -> PyResult<PyRangeImage> {
    let rig = rig_of(rig);
    let open = source_of(py, scan, &rig)?;
    let run = Interruptible::new();
    let opts = RangeImageOptions {
        pan_step,
        tilt_step,
        cancel: run.cancel.clone(),
    };
    let range = run.detach(py, || pantilt::range_image(&|| open(), &rig, &opts));
    let range = run.finish(range)?;
    let g = range.grid;
    let image = range.depth_image();
    let grid = PyDict::new(py);
    grid.set_item("pan0", g.pan0)?;
    grid.set_item("tilt_top", g.tilt_top)?;
    grid.set_item("pan_step", g.pan_step)?;
    grid.set_item("tilt_step", g.tilt_step)?;
    let s = range.stats;
    let stats = PyDict::new(py);
    for (k, v) in [
        ("samples", s.samples),
        ("placed", s.placed),
        ("invalid", s.invalid),
        ("shared", s.shared),
        ("saturated", s.saturated),
    ] {
        stats.set_item(k, v)?;
    }
    Ok(PyRangeImage {
        metres: image_array(py, image.width, image.height, image.metres)?.unbind(),
        grid: grid.unbind(),
        stats: stats.unbind(),
    })
}
