//! `pantilt._native`: the library's jobs for numpy arrays. Every function checks its
//! arguments, releases the GIL for the work, and raises `ValueError` (or `OSError` for a
//! file that cannot be read or written) with the message the command line prints.
//! `pantilt/__init__.py` re-exports it; `pantilt/_native.pyi` types it.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use numpy::{
    IntoPyArray, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyUntypedArrayMethods,
};
use pantilt::io::{BadLines, Filter, InputOptions, McapOptions, OutputOptions, SampleSource};
use pantilt::{
    Backend, BackendKind, CalibrateOptions, Camera, ConvertOptions, CpuKernel, DVec3, Field, Frame,
    GpuOptions, KernelParams, Policy, RangeImageOptions, Renderer, Rig, Sample, Station,
};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString, PyTuple};
use rayon::prelude::*;

/// A pantilt error as Python's: `OSError` (with its errno, so that a missing file is a
/// `FileNotFoundError`) for a file, else `ValueError`; the message is the command line's.
fn py_err(e: pantilt::Error) -> PyErr {
    let message = e.chain();
    if let pantilt::Error::Io { source, .. } = &e {
        if let Some(code) = source.raw_os_error() {
            return PyOSError::new_err((code, message));
        }
        return PyOSError::new_err(message);
    }
    PyValueError::new_err(message)
}

fn value_err(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

// ---------------------------------------------------------------------------------------
// The rig

/// A rig: its keys are those of the rig file (`pan_translation`, `tilt_translation`,
/// `angle_unit`, `distance_unit`, `pan_offset`, `tilt_offset`, `pan_scale`, `tilt_scale`,
/// `distance_offset`, `min_range`, `max_range`, and `pose` as a dict), checked as the rig
/// file's are.
#[pyclass(name = "Rig", module = "pantilt", frozen, eq)]
#[derive(Clone, PartialEq)]
struct PyRig {
    rig: Rig,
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

    /// The rig of a rig file (TOML).
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<PyRig> {
        Rig::load(&path).map(|rig| PyRig { rig }).map_err(py_err)
    }

    /// The rig of a rig file's text.
    #[staticmethod]
    fn from_toml(text: &str) -> PyResult<PyRig> {
        Rig::from_toml(text, Path::new("<text>"))
            .map(|rig| PyRig { rig })
            .map_err(py_err)
    }

    /// The rig file's text.
    fn to_toml(&self) -> PyResult<String> {
        toml::to_string(&self.rig).map_err(|e| value_err(e.to_string()))
    }

    /// Pickles as its rig file's text, so that a rig travels to other processes (Dask's
    /// process pool, a `dask.distributed` cluster, `multiprocessing`).
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        let from_toml = py.get_type::<PyRig>().getattr("from_toml")?;
        Ok((from_toml, (self.to_toml()?,)))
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

fn rig_of(rig: Option<&PyRig>) -> Rig {
    rig.map_or_else(Rig::default, |r| r.rig.clone())
}

// ---------------------------------------------------------------------------------------
// Samples in

/// `obj` as a numpy array of numbers (any float or integer dtype), with its shape; `what`
/// names it in the error for any other dtype.
fn numeric_array<'py>(
    py: Python<'py>,
    what: &str,
    obj: &Bound<'py, PyAny>,
) -> PyResult<(Bound<'py, PyAny>, Vec<usize>)> {
    let a = py.import("numpy")?.call_method1("asarray", (obj,))?;
    let kind: String = a.getattr("dtype")?.getattr("kind")?.extract()?;
    if !matches!(kind.as_str(), "f" | "i" | "u") {
        let dtype = a.getattr("dtype")?.str()?.to_string();
        return Err(value_err(format!(
            "{what} must hold numbers (float or integer), not dtype {dtype}"
        )));
    }
    let shape = a.getattr("shape")?.extract()?;
    Ok((a, shape))
}

/// `a` as a C-contiguous float32 array: itself when it is one already, else numpy's copy.
fn contiguous_f32<'py, D: numpy::ndarray::Dimension>(
    py: Python<'py>,
    a: Bound<'py, PyAny>,
) -> PyResult<numpy::PyReadonlyArray<'py, f32, D>> {
    let np = py.import("numpy")?;
    let kwargs = PyDict::new(py);
    kwargs.set_item("dtype", np.getattr("float32")?)?;
    np.call_method("ascontiguousarray", (a,), Some(&kwargs))?
        .extract()
}

/// Samples as the library takes them: a C-contiguous (N, 3) float32 array, copied only when
/// `obj` is not one already (another float or integer dtype, another order, a list).
fn samples_array<'py>(
    py: Python<'py>,
    obj: &Bound<'py, PyAny>,
) -> PyResult<PyReadonlyArray2<'py, f32>> {
    let (a, shape) = numeric_array(py, "samples", obj)?;
    if shape.len() != 2 || shape[1] != 3 {
        return Err(value_err(format!(
            "samples must be an (N, 3) array of (distance, pan, tilt), not shape {shape:?}"
        )));
    }
    contiguous_f32(py, a)
}

/// One 1-D column of samples as float32.
fn column<'py>(
    py: Python<'py>,
    name: &str,
    obj: &Bound<'py, PyAny>,
) -> PyResult<PyReadonlyArray1<'py, f32>> {
    let (a, shape) = numeric_array(py, name, obj)?;
    if shape.len() != 1 {
        return Err(value_err(format!(
            "{name} must be a 1-D array of numbers, not shape {shape:?}"
        )));
    }
    contiguous_f32(py, a)
}

/// The samples of a call: `samples` (N, 3), or the three columns.
fn gather_samples<'py>(
    py: Python<'py>,
    samples: Option<&Bound<'py, PyAny>>,
    distance: Option<&Bound<'py, PyAny>>,
    pan: Option<&Bound<'py, PyAny>>,
    tilt: Option<&Bound<'py, PyAny>>,
) -> PyResult<Vec<Sample>> {
    match (samples, distance, pan, tilt) {
        (Some(s), None, None, None) => {
            let a = samples_array(py, s)?;
            let flat = a.as_slice().map_err(|e| value_err(e.to_string()))?;
            Ok(bytemuck::cast_slice::<f32, Sample>(flat).to_vec())
        }
        (None, Some(d), Some(p), Some(t)) => {
            let (d, p, t) = (
                column(py, "distance", d)?,
                column(py, "pan", p)?,
                column(py, "tilt", t)?,
            );
            let (d, p, t) = (
                d.as_slice().map_err(|e| value_err(e.to_string()))?,
                p.as_slice().map_err(|e| value_err(e.to_string()))?,
                t.as_slice().map_err(|e| value_err(e.to_string()))?,
            );
            if d.len() != p.len() || d.len() != t.len() {
                return Err(value_err(format!(
                    "distance, pan and tilt must have one length, not {}, {} and {}",
                    d.len(),
                    p.len(),
                    t.len()
                )));
            }
            Ok(d.iter()
                .zip(p)
                .zip(t)
                .map(|((&d, &p), &t)| Sample::new(d, p, t))
                .collect())
        }
        _ => Err(value_err(
            "give either samples (an (N, 3) array) or all three of distance=, pan= and tilt=",
        )),
    }
}

// ---------------------------------------------------------------------------------------
// Backends

fn backend_kind(name: &str) -> PyResult<BackendKind> {
    name.parse::<BackendKind>().map_err(value_err)
}

/// One open backend per kind for the process: opening a GPU costs far more than a call.
static BACKENDS: Mutex<Vec<(BackendKind, Backend)>> = Mutex::new(Vec::new());

/// Runs `f` with the process's backend of `kind`, opened at its first use.
fn with_backend<T>(
    kind: BackendKind,
    f: impl FnOnce(&mut Backend) -> pantilt::Result<T>,
) -> PyResult<T> {
    let mut open = BACKENDS.lock().unwrap_or_else(|e| e.into_inner());
    let at = match open.iter().position(|(k, _)| *k == kind) {
        Some(at) => at,
        None => {
            let b = Backend::open(kind, &GpuOptions::default(), CpuKernel::default())
                .map_err(py_err)?;
            open.push((kind, b));
            open.len() - 1
        }
    };
    f(&mut open[at].1).map_err(py_err)
}

// ---------------------------------------------------------------------------------------
// transform

/// Asks Linux to back a large fresh (not yet touched) buffer with 2 MiB pages: its first
/// touch then faults once per 2 MiB instead of once per 4 KiB.
fn huge_pages<T>(buf: &mut [T]) {
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        let (start, len) = (buf.as_mut_ptr() as usize, std::mem::size_of_val(buf));
        let first = start.next_multiple_of(HUGE);
        let end = (start + len) / HUGE * HUGE;
        if end > first {
            // SAFETY: the range lies inside `buf`; the advice changes no contents.
            unsafe { libc::madvise(first as *mut libc::c_void, end - first, libc::MADV_HUGEPAGE) };
        }
    }
    let _ = buf;
}

/// Writes the points of `samples` (metres) into `out`, (N, 3) float32 (invalid samples give
/// NaN rows), and returns, when asked, which are valid.
fn transform_into(
    py: Python<'_>,
    samples: &[Sample],
    rig: &Rig,
    kind: BackendKind,
    out: &mut [f32],
    want_valid: bool,
) -> PyResult<Option<Vec<bool>>> {
    py.detach(|| {
        let k = KernelParams::new(rig);
        let mut codes = vec![0u8; samples.len()];
        with_backend(kind, |b| {
            let points: &mut [pantilt::Point] = bytemuck::cast_slice_mut(out);
            b.transform_classify(&k, pantilt::Samples::from(samples), points, &mut codes)
        })?;
        // These passes would take as long as the transform on one core over every sample:
        // in parallel, and the NaN pass only where some sample is invalid.
        const PIECE: usize = 1 << 16;
        if codes.par_iter().any(|&c| c != 0) {
            out.par_chunks_mut(3 * PIECE)
                .zip(codes.par_chunks(PIECE))
                .for_each(|(points, codes)| {
                    for (p, _) in points
                        .chunks_exact_mut(3)
                        .zip(codes)
                        .filter(|(_, c)| **c != 0)
                    {
                        p.fill(f32::NAN);
                    }
                });
        }
        Ok(want_valid.then(|| codes.par_iter().map(|&c| c == 0).collect()))
    })
}

/// `out` as the (N, 3) float32 C-contiguous writable array a transform fills.
fn out_array<'py>(out: &Bound<'py, PyAny>, n: usize) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let a = out.cast::<PyArray2<f32>>().map_err(|_| {
        value_err("out must be a float32 numpy array of shape (N, 3), C-contiguous")
    })?;
    if a.shape() != [n, 3] || !a.is_c_contiguous() {
        return Err(value_err(format!(
            "out must be a C-contiguous float32 array of shape ({n}, 3), not shape {:?}{}",
            a.shape(),
            if a.is_c_contiguous() {
                ""
            } else {
                ", not C-contiguous"
            }
        )));
    }
    Ok(a.clone())
}

/// Transforms raw samples into points, in metres, in the seed frame (x forward, y right,
/// z up): an (N, 3) float32 array, NaN rows for invalid samples (with `return_valid=True`,
/// also the (N,) bool array of the valid ones). `out`, an (N, 3) float32 C-contiguous array,
/// receives the points instead of a new array (a new array's first touch costs as much as
/// the transform itself).
#[pyfunction]
#[pyo3(signature = (samples=None, rig=None, backend="auto", *, distance=None, pan=None, tilt=None, return_valid=false, out=None))]
#[allow(clippy::too_many_arguments)]
fn transform<'py>(
    py: Python<'py>,
    samples: Option<&Bound<'py, PyAny>>,
    rig: Option<&PyRig>,
    backend: &str,
    distance: Option<&Bound<'py, PyAny>>,
    pan: Option<&Bound<'py, PyAny>>,
    tilt: Option<&Bound<'py, PyAny>>,
    return_valid: bool,
    out: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let kind = backend_kind(backend)?;
    let rig = rig_of(rig);
    // The common case reads the array's own memory, without a copy.
    let (array, gathered);
    let samples: &[Sample] = match (samples, distance, pan, tilt) {
        (Some(s), None, None, None) => {
            array = samples_array(py, s)?;
            bytemuck::cast_slice(array.as_slice().map_err(|e| value_err(e.to_string()))?)
        }
        _ => {
            gathered = gather_samples(py, samples, distance, pan, tilt)?;
            &gathered
        }
    };
    let n = samples.len();
    let (points, valid) = match out {
        Some(out) => {
            let a = out_array(out, n)?;
            let mut rw = a
                .try_readwrite()
                .map_err(|e| value_err(format!("out: {e}")))?;
            let slice = rw.as_slice_mut().map_err(|e| value_err(e.to_string()))?;
            let valid = transform_into(py, samples, &rig, kind, slice, return_valid)?;
            drop(rw);
            (a, valid)
        }
        None => {
            let mut flat = vec![0f32; n * 3];
            huge_pages(&mut flat);
            let valid = transform_into(py, samples, &rig, kind, &mut flat, return_valid)?;
            (flat.into_pyarray(py).reshape([n, 3])?, valid)
        }
    };
    if let Some(valid) = valid {
        let valid = valid.into_pyarray(py);
        return Ok(PyTuple::new(py, [points.into_any(), valid.into_any()])?.into_any());
    }
    Ok(points.into_any())
}

/// The Rust API's time for transforming `samples` (seconds, median of `runs`), measured in
/// the same process as the benchmark's reference: into buffers allocated afresh each run
/// (`fresh`, what `transform` without `out` does) or allocated once.
#[pyfunction]
#[pyo3(signature = (samples, rig=None, runs=5, fresh=false))]
fn _rust_transform_seconds(
    py: Python<'_>,
    samples: &Bound<'_, PyAny>,
    rig: Option<&PyRig>,
    runs: usize,
    fresh: bool,
) -> PyResult<f64> {
    let a = samples_array(py, samples)?;
    let s: &[Sample] = bytemuck::cast_slice(a.as_slice().map_err(|e| value_err(e.to_string()))?);
    let k = KernelParams::new(&rig_of(rig));
    py.detach(|| {
        let buffers = || (vec![0f32; 3 * s.len()], vec![0u8; s.len()]);
        let (mut out, mut codes) = buffers();
        let run = |out: &mut Vec<f32>, codes: &mut Vec<u8>| {
            with_backend(BackendKind::Cpu, |b| {
                let points: &mut [pantilt::Point] = bytemuck::cast_slice_mut(out);
                b.transform_classify(&k, pantilt::Samples::from(s), points, codes)
            })
        };
        if !fresh {
            run(&mut out, &mut codes)?; // the buffers' first touch, untimed
        }
        let mut times: Vec<f64> = (0..runs.max(1))
            .map(|_| {
                let t = std::time::Instant::now();
                if fresh {
                    (out, codes) = buffers();
                }
                run(&mut out, &mut codes).map(|_| t.elapsed().as_secs_f64())
            })
            .collect::<PyResult<_>>()?;
        times.sort_by(f64::total_cmp);
        Ok(times[times.len() / 2])
    })
}

// ---------------------------------------------------------------------------------------
// Files

/// The input options of the command line, as keyword arguments.
#[allow(clippy::too_many_arguments)]
fn input_options(
    format: Option<&str>,
    layout: Option<&str>,
    columns: Option<&str>,
    delimiter: Option<&str>,
    decimal: Option<&str>,
    on_bad_line: &str,
    where_: Option<&Bound<'_, PyAny>>,
) -> PyResult<InputOptions> {
    let one_char = |name: &str, s: Option<&str>| -> PyResult<Option<char>> {
        match s {
            None => Ok(None),
            Some("tab") => Ok(Some('\t')),
            Some("space") => Ok(Some(' ')),
            Some(s) if s.chars().count() == 1 => Ok(s.chars().next()),
            Some(s) => Err(value_err(format!(
                "{name} must be one character, 'tab' or 'space', not {s:?}"
            ))),
        }
    };
    let mut filters = Vec::new();
    if let Some(w) = where_ {
        if let Ok(d) = w.cast::<PyDict>() {
            for (k, v) in d.iter() {
                let text = format!("{}={}", k.str()?, v.str()?);
                filters.push(text.parse::<Filter>().map_err(value_err)?);
            }
        } else if let Ok(s) = w.cast::<PyString>() {
            filters.push(s.to_cow()?.parse::<Filter>().map_err(value_err)?);
        } else {
            for item in w.try_iter()? {
                let s: String = item?.extract()?;
                filters.push(s.parse::<Filter>().map_err(value_err)?);
            }
        }
    }
    Ok(InputOptions {
        format: format.map(|f| f.parse()).transpose().map_err(value_err)?,
        layout: layout
            .map(|l| l.parse())
            .transpose()
            .map_err(|e: pantilt::Error| py_err(e))?,
        columns: columns
            .map(|c| c.parse())
            .transpose()
            .map_err(|e: pantilt::ColumnsError| value_err(e.to_string()))?,
        delimiter: one_char("delimiter", delimiter)?,
        decimal: one_char("decimal", decimal)?,
        bad_lines: match on_bad_line {
            "error" => BadLines::Fail,
            "warn" | "skip" => BadLines::Skip,
            other => {
                return Err(value_err(format!(
                    "on_bad_line must be 'error', 'warn' or 'skip', not {other:?}"
                )))
            }
        },
        filters,
        ..InputOptions::default()
    })
}

/// Every sample a source yields.
fn read_all(mut source: Box<dyn SampleSource + Send>) -> pantilt::Result<Vec<Sample>> {
    let mut all = Vec::new();
    let mut chunk = pantilt::io::Chunk::default();
    while source.read_chunk(&mut chunk, 1 << 18)? > 0 {
        all.extend_from_slice(&chunk.samples);
    }
    Ok(all)
}

/// Reads a scan file (raw records or text, as the command line does) into its raw samples:
/// an (N, 3) float32 array of (distance, pan, tilt) in the rig's units.
#[pyfunction]
#[pyo3(signature = (path, *, format=None, layout=None, columns=None, delimiter=None, decimal=None, on_bad_line="error", r#where=None))]
#[allow(clippy::too_many_arguments)]
fn read<'py>(
    py: Python<'py>,
    path: PathBuf,
    format: Option<&str>,
    layout: Option<&str>,
    columns: Option<&str>,
    delimiter: Option<&str>,
    decimal: Option<&str>,
    on_bad_line: &str,
    r#where: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let opts = input_options(
        format,
        layout,
        columns,
        delimiter,
        decimal,
        on_bad_line,
        r#where,
    )?;
    let samples = py
        .detach(|| pantilt::open_source(&path, &opts).and_then(read_all))
        .map_err(py_err)?;
    let n = samples.len();
    let flat: Vec<f32> = bytemuck::cast_slice(&samples).to_vec();
    flat.into_pyarray(py).reshape([n, 3])
}

/// What a conversion did.
#[pyclass(name = "Counts", module = "pantilt", frozen, get_all)]
struct PyCounts {
    /// Samples read.
    read: u64,
    /// Points written.
    written: u64,
    /// Of `written`, invalid samples kept as NaN points.
    kept_nan: u64,
    /// Dropped samples by reason ("non-finite", "no return", ...).
    dropped: Vec<(String, u64)>,
    /// Bad lines skipped.
    bad_lines: u64,
    /// Headers printed again, skipped.
    repeated_headers: u64,
    /// Banner lines before the header, skipped.
    banner_lines: u64,
    /// Each file written and its points.
    outputs: Vec<(PathBuf, u64)>,
    summary: String,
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

fn one_or_many<T: for<'a, 'py> FromPyObject<'a, 'py>>(obj: &Bound<'_, PyAny>) -> PyResult<Vec<T>> {
    if obj.cast::<PyList>().is_ok() || obj.cast::<PyTuple>().is_ok() {
        obj.try_iter()?
            .map(|i| i?.extract::<T>().map_err(Into::into))
            .collect()
    } else {
        Ok(vec![obj.extract::<T>().map_err(Into::into)?])
    }
}

/// One rig, or a list or tuple of them.
fn rigs_of(obj: &Bound<'_, PyAny>) -> PyResult<Vec<Rig>> {
    let one = |o: &Bound<'_, PyAny>| -> PyResult<Rig> {
        o.cast::<PyRig>().map(|r| r.get().rig.clone()).map_err(|_| {
            value_err(format!(
                "rig must be a pantilt.Rig, not {}",
                o.repr().map(|r| r.to_string()).unwrap_or_default()
            ))
        })
    };
    if obj.cast::<PyList>().is_ok() || obj.cast::<PyTuple>().is_ok() {
        obj.try_iter()?.map(|i| one(&i?)).collect()
    } else {
        Ok(vec![one(obj)?])
    }
}

/// Converts scans to a point cloud file, as `pantilt convert` does; the extension of
/// `output` picks the format (.ply .pcd .las .xyz .mcap).
#[pyfunction]
#[pyo3(signature = (inputs, output, *, rig=None, backend="auto", fields=None, frame=None, keep_invalid=false, strict=false, split_by=None, ascii=false, las_version="1.4", grid=None, topic="/pantilt/points", frame_id="pantilt", message_samples=None, rate=None, format=None, layout=None, columns=None, delimiter=None, decimal=None, on_bad_line="error", r#where=None))]
#[allow(clippy::too_many_arguments)]
fn convert(
    py: Python<'_>,
    inputs: &Bound<'_, PyAny>,
    output: PathBuf,
    rig: Option<&Bound<'_, PyAny>>,
    backend: &str,
    fields: Option<Vec<String>>,
    frame: Option<&str>,
    keep_invalid: bool,
    strict: bool,
    split_by: Option<String>,
    ascii: bool,
    las_version: &str,
    grid: Option<(u64, u64)>,
    topic: &str,
    frame_id: &str,
    message_samples: Option<u64>,
    rate: Option<f64>,
    format: Option<&str>,
    layout: Option<&str>,
    columns: Option<&str>,
    delimiter: Option<&str>,
    decimal: Option<&str>,
    on_bad_line: &str,
    r#where: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyCounts> {
    let paths: Vec<PathBuf> = one_or_many(inputs)?;
    if paths.is_empty() {
        return Err(value_err("no input to convert"));
    }
    let rigs: Vec<Rig> = match rig {
        None => vec![Rig::default(); paths.len()],
        Some(r) => {
            let rigs = rigs_of(r)?;
            match rigs.len() {
                1 => vec![rigs[0].clone(); paths.len()],
                n if n == paths.len() => rigs,
                n => {
                    return Err(value_err(format!(
                        "{n} rigs for {} inputs: give one for all, or one per input",
                        paths.len()
                    )))
                }
            }
        }
    };
    if strict && keep_invalid {
        return Err(value_err("strict and keep_invalid exclude each other"));
    }
    let mcap = pantilt::io::extension(&output).as_deref() == Some("mcap");
    let frame = match frame {
        Some(f) => f.parse::<Frame>().map_err(value_err)?,
        // ROS 2 expects REP-103's frame (x forward, y left, z up).
        None if mcap => Frame::Flu,
        None => Frame::Seed,
    };
    let fields = fields
        .map(|f| {
            f.iter()
                .map(|s| s.parse::<Field>())
                .collect::<Result<Vec<_>, _>>()
        })
        .transpose()
        .map_err(value_err)?;
    let opts = ConvertOptions {
        input: input_options(
            format,
            layout,
            columns,
            delimiter,
            decimal,
            on_bad_line,
            r#where,
        )?,
        output: OutputOptions {
            ascii,
            comment: frame.describe().into(),
            las_version: las_version.parse().map_err(value_err)?,
            grid,
            mcap: McapOptions {
                topic: topic.into(),
                frame_id: frame_id.into(),
                message_samples,
                rate,
            },
        },
        fields,
        split_by,
        policy: if strict {
            Policy::Strict
        } else if keep_invalid {
            Policy::Keep
        } else {
            Policy::Drop
        },
        frame,
        ..ConvertOptions::default()
    };
    let kind = backend_kind(backend)?;
    let stations: Vec<Station> = paths
        .into_iter()
        .zip(rigs)
        .map(|(path, rig)| Station { path, rig })
        .collect();
    let counts = py.detach(|| {
        with_backend(kind, |b| {
            pantilt::convert_files(&stations, &output, b, &opts)
        })
    })?;
    Ok(PyCounts {
        read: counts.read,
        written: counts.written,
        kept_nan: counts.kept_nan,
        dropped: counts
            .dropped_by_reason()
            .into_iter()
            .map(|(why, n)| (why.to_string(), n))
            .collect(),
        bad_lines: counts.bad_lines,
        repeated_headers: counts.repeated_headers,
        banner_lines: counts.banner_lines,
        outputs: counts.outputs.clone(),
        summary: counts.to_string(),
    })
}

// ---------------------------------------------------------------------------------------
// Images

fn vec3(name: &str, v: &Bound<'_, PyAny>) -> PyResult<DVec3> {
    let v: Vec<f64> = v
        .extract()
        .map_err(|_| value_err(format!("{name} must be three numbers")))?;
    match v[..] {
        [x, y, z] => Ok(DVec3::new(x, y, z)),
        _ => Err(value_err(format!(
            "{name} must be three numbers, not {}",
            v.len()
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
/// the depth along the view axis in metres, NaN where no point fell. Row 0 is the top.
#[pyfunction]
#[pyo3(signature = (samples, rig, eye, look_at, up=None, fov=60.0, size=(640, 480), point_size=1, *, far=65.535, backend="auto"))]
#[allow(clippy::too_many_arguments)]
fn render<'py>(
    py: Python<'py>,
    samples: &Bound<'py, PyAny>,
    rig: Option<&PyRig>,
    eye: &Bound<'py, PyAny>,
    look_at: &Bound<'py, PyAny>,
    up: Option<&Bound<'py, PyAny>>,
    fov: f64,
    size: (u32, u32),
    point_size: u32,
    far: f64,
    backend: &str,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let camera = Camera {
        up: up.map(|u| vec3("up", u)).transpose()?.unwrap_or(DVec3::Z),
        fov_deg: fov,
        point_size,
        far,
        ..Camera::looking(vec3("eye", eye)?, vec3("look_at", look_at)?, size.0, size.1)
    };
    let kind = backend_kind(backend)?;
    let rig = rig_of(rig);
    let a = samples_array(py, samples)?;
    let s: &[Sample] = bytemuck::cast_slice(a.as_slice().map_err(|e| value_err(e.to_string()))?);
    let image = py.detach(|| {
        with_backend(kind, |b| {
            let mut r = Renderer::new(b, &camera, &rig)?;
            r.draw(s)?;
            r.finish()
        })
    })?;
    image_array(py, image.width, image.height, image.metres)
}

/// Opens a scan's samples afresh each call, for the jobs that read it twice.
type Opener = Box<dyn Fn() -> pantilt::Result<Box<dyn SampleSource + Send>> + Send + Sync>;

/// A scan's samples as a source the streaming jobs read: a file, or an array.
fn source_of(py: Python<'_>, scan: &Bound<'_, PyAny>) -> PyResult<Opener> {
    if let Ok(path) = scan.extract::<PathBuf>() {
        if scan.cast::<PyString>().is_ok() || scan.hasattr("__fspath__")? {
            return Ok(Box::new(move || {
                pantilt::open_source(&path, &InputOptions::default())
            }));
        }
    }
    let a = samples_array(py, scan)?;
    // One copy, shared by every pass (a range image reads the scan twice).
    let bytes: std::sync::Arc<[u8]> =
        bytemuck::cast_slice(a.as_slice().map_err(|e| value_err(e.to_string()))?).into();
    Ok(Box::new(move || {
        let input = pantilt::io::input(Box::new(std::io::Cursor::new(bytes.clone())));
        pantilt::io::source_from(input, Path::new("<array>.bin"), &InputOptions::default())
    }))
}

/// A range image: `metres` (H, W) float32, NaN where no sample fell; `grid`, where each
/// pixel lies in pan and tilt (degrees); `stats`, what was placed.
#[pyclass(name = "RangeImage", module = "pantilt", frozen, get_all)]
struct PyRangeImage {
    metres: Py<PyArray2<f32>>,
    grid: Py<PyDict>,
    stats: Py<PyDict>,
}

/// The scan's own range image (a file or an (N, 3) array of samples): one column per pan
/// bin, one row per tilt bin, seen from behind the scanner. With both steps given, the scan
/// is read once.
#[pyfunction]
#[pyo3(signature = (scan, rig=None, *, pan_step=None, tilt_step=None))]
fn range_image(
    py: Python<'_>,
    scan: &Bound<'_, PyAny>,
    rig: Option<&PyRig>,
    pan_step: Option<f64>,
    tilt_step: Option<f64>,
) -> PyResult<PyRangeImage> {
    let open = source_of(py, scan)?;
    let rig = rig_of(rig);
    let opts = RangeImageOptions {
        pan_step,
        tilt_step,
        ..RangeImageOptions::default()
    };
    let range = py
        .detach(|| pantilt::range_image(&|| open(), &rig, &opts))
        .map_err(py_err)?;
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

// ---------------------------------------------------------------------------------------
// Calibration

/// A calibration: the fitted `rig`, each fitted term as a dict (`key`, `value`, `sigma`),
/// the point-to-plane RMS before and after (metres), the range noise, the planes used.
#[pyclass(name = "Calibration", module = "pantilt", frozen, get_all)]
struct PyCalibration {
    rig: PyRig,
    terms: Py<PyList>,
    rms_before: f64,
    rms_after: f64,
    noise: f64,
    planes: usize,
}

/// Fits the rig's unknown offsets (tx, ty, the tilt zero, the range bias) from one scan of
/// a room (a file or an (N, 3) array), starting from `rig`; `fit` names the terms
/// (default all four).
#[pyfunction]
#[pyo3(signature = (scan, rig=None, *, fit=None))]
fn calibrate(
    py: Python<'_>,
    scan: &Bound<'_, PyAny>,
    rig: Option<&PyRig>,
    fit: Option<Vec<String>>,
) -> PyResult<PyCalibration> {
    let open = source_of(py, scan)?;
    let start = rig_of(rig);
    let mut opts = CalibrateOptions::default();
    if let Some(fit) = fit {
        opts.fit = fit
            .iter()
            .map(|t| t.parse())
            .collect::<Result<_, _>>()
            .map_err(|e: String| value_err(e))?;
    }
    let cal = py
        .detach(|| open().and_then(|s| pantilt::calibrate_source(s, &start, &opts)))
        .map_err(py_err)?;
    let terms = PyList::empty(py);
    for t in &cal.terms {
        let d = PyDict::new(py);
        d.set_item("key", t.term.key())?;
        d.set_item("value", t.value)?;
        d.set_item("sigma", t.sigma)?;
        terms.append(d)?;
    }
    Ok(PyCalibration {
        rig: PyRig {
            rig: cal.rig.clone(),
        },
        terms: terms.unbind(),
        rms_before: cal.rms_before,
        rms_after: cal.rms_after,
        noise: cal.noise,
        planes: cal.planes.len(),
    })
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyRig>()?;
    m.add_class::<PyCounts>()?;
    m.add_class::<PyRangeImage>()?;
    m.add_class::<PyCalibration>()?;
    m.add_function(wrap_pyfunction!(transform, m)?)?;
    m.add_function(wrap_pyfunction!(read, m)?)?;
    m.add_function(wrap_pyfunction!(convert, m)?)?;
    m.add_function(wrap_pyfunction!(render, m)?)?;
    m.add_function(wrap_pyfunction!(range_image, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate, m)?)?;
    m.add_function(wrap_pyfunction!(_rust_transform_seconds, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
