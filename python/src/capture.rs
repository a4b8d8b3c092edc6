//! `pantilt.capture`: a rig's port read as the scan is taken, as an iterator of chunks
//! (numpy points with their samples) that a notebook can plot as they come. The capture runs
//! on its own thread (the library's `capture`: every byte to the raw log, the output written
//! at the end); each `next()` waits for the next chunk with the GIL released, running the
//! signal handlers meanwhile: Ctrl-C ends the capture as its port's end would (the output
//! written), then raises `KeyboardInterrupt`.

use std::path::PathBuf;
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pantilt::{
    Backend, Cancel, CaptureOptions, Captured, ConvertOptions, CpuKernel, Frame, GpuOptions,
    InputOptions, Observed, Port, Rig, Until,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::backends::backend_kind;
use crate::counts::{counts_of, PyCounts};
use crate::errors::{py_err, value_err};
use crate::files::rigs_of;
use crate::options::input_options;

/// How often a waiting `next()` runs the signal handlers.
const POLL: Duration = Duration::from_millis(50);

/// A chunk as Python is handed it: the samples as read, and their points (NaN where invalid).
struct Piece {
    samples: Vec<[f32; 3]>,
    points: Vec<[f32; 3]>,
}

/// A capture running: iterate it for `(points, samples)` chunks as they arrive.
#[pyclass(name = "Capture", module = "pantilt")]
pub(crate) struct PyCapture {
    /// (In a mutex: a pyclass is shared between threads, a receiver is not.)
    chunks: std::sync::Mutex<Receiver<Piece>>,
    worker: Option<JoinHandle<pantilt::Result<Captured>>>,
    stop: Cancel,
    port: PathBuf,
    /// Once it ended: why, the bytes received, and the counts.
    ended: Option<(String, u64, Py<PyCounts>)>,
}

impl PyCapture {
    /// The next chunk, waiting up to [`POLL`].
    fn next_piece(&self) -> Result<Piece, RecvTimeoutError> {
        let chunks = self.chunks.lock().unwrap_or_else(|p| p.into_inner());
        chunks.recv_timeout(POLL)
    }

    /// Waits for the capture's thread; its result as Python's.
    fn join(&mut self, py: Python<'_>) -> PyResult<()> {
        let Some(worker) = self.worker.take() else {
            return Ok(());
        };
        let result = py
            .detach(|| worker.join())
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        let captured = result.map_err(py_err)?;
        let counts = Py::new(py, counts_of(py, &captured.counts, &self.port)?)?;
        self.ended = Some((captured.ended.describe(), captured.bytes, counts));
        Ok(())
    }
}

#[pymethods]
impl PyCapture {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    /// The next chunk as it arrives: `(points, samples)`, float32 arrays of shape (n, 3)
    /// (x, y, z in metres, NaN rows for invalid samples; distance, pan, tilt as read).
    #[allow(clippy::type_complexity)]
    fn __next__<'py>(
        &mut self,
        py: Python<'py>,
    ) -> PyResult<Option<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray2<f32>>)>> {
        loop {
            match py.detach(|| self.next_piece()) {
                Ok(piece) => {
                    let n = piece.samples.len();
                    let flat =
                        |rows: Vec<[f32; 3]>| rows.into_iter().flatten().collect::<Vec<f32>>();
                    let points = PyArray1::from_vec(py, flat(piece.points)).reshape([n, 3])?;
                    let samples = PyArray1::from_vec(py, flat(piece.samples)).reshape([n, 3])?;
                    return Ok(Some((points, samples)));
                }
                Err(RecvTimeoutError::Timeout) => {
                    if let Err(interrupt) = py.check_signals() {
                        // Ctrl-C: the capture ends as asked (its output written), then the
                        // exception goes on.
                        self.stop.cancel();
                        self.join(py)?;
                        return Err(interrupt);
                    }
                }
                Err(RecvTimeoutError::Disconnected) => {
                    self.join(py)?;
                    return Ok(None);
                }
            }
        }
    }

    /// Ends the capture (as Ctrl-C would: what arrived is written) and waits for it.
    fn stop(&mut self, py: Python<'_>) -> PyResult<()> {
        self.stop.cancel();
        while py.detach(|| self.next_piece()).is_ok() {}
        self.join(py)
    }

    fn __enter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __exit__(
        &mut self,
        py: Python<'_>,
        _exc_type: Option<&Bound<'_, PyAny>>,
        _exc: Option<&Bound<'_, PyAny>>,
        _tb: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<bool> {
        self.stop(py)?;
        Ok(false)
    }

    /// Why it ended (`None` while it runs).
    #[getter]
    fn ended(&self) -> Option<String> {
        self.ended.as_ref().map(|e| e.0.clone())
    }

    /// Bytes received (`None` while it runs).
    #[getter]
    fn bytes(&self) -> Option<u64> {
        self.ended.as_ref().map(|e| e.1)
    }

    /// What was read and written, as `pantilt.convert` returns it (`None` while it runs).
    #[getter]
    fn counts(&self, py: Python<'_>) -> Option<Py<PyCounts>> {
        self.ended.as_ref().map(|e| e.2.clone_ref(py))
    }
}

/// Each chunk's points aligned with its samples (NaN where invalid), sent to `next()`.
fn pieces(rig: &Rig, to: std::sync::mpsc::Sender<Piece>) -> pantilt::ObserveFn {
    let rig = rig.clone();
    let to = std::sync::Mutex::new(to);
    Arc::new(move |o: &Observed<'_>| {
        let every = o.points.len() == o.samples.len();
        let mut kept = o.points.iter();
        let piece = Piece {
            samples: o
                .samples
                .iter()
                .map(|s| [s.distance, s.pan, s.tilt])
                .collect(),
            points: o
                .samples
                .iter()
                .map(|s| {
                    let valid = rig.classify(s).is_none();
                    match (valid || every).then(|| kept.next()).flatten() {
                        Some(p) if valid => [p.x, p.y, p.z],
                        _ => [f32::NAN; 3],
                    }
                })
                .collect(),
        };
        let _ = to.lock().unwrap_or_else(|p| p.into_inner()).send(piece);
    })
}

/// Captures a rig's port as the scan is taken: iterate the result for `(points, samples)`
/// chunks as they arrive. Every byte goes to `log` as it arrives; the points to `output` at
/// the end (as `pantilt.convert` writes them; `None`: nowhere). It ends on `until_samples`,
/// `until_idle` (seconds), `until_done` (a raster's slow axis turned back), `.stop()`, Ctrl-C,
/// or the port going away (`reconnect=True` waits for it).
#[pyfunction]
#[pyo3(signature = (port, output=None, *, baud=115_200, rig=None, log=None, until_samples=None, until_idle=None, until_done=false, reconnect=false, send=None, frame=None, backend="auto", format=None, layout=None, columns=None, column=None, delimiter=None, decimal=None, on_bad_line="warn", r#where=None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn capture(
    port: PathBuf,
    output: Option<PathBuf>,
    baud: u32,
    rig: Option<&Bound<'_, PyAny>>,
    log: Option<PathBuf>,
    until_samples: Option<u64>,
    until_idle: Option<f64>,
    until_done: bool,
    reconnect: bool,
    send: Option<Vec<u8>>,
    frame: Option<&str>,
    backend: &str,
    format: Option<&str>,
    layout: Option<&str>,
    columns: Option<&str>,
    column: Option<&Bound<'_, PyDict>>,
    delimiter: Option<&str>,
    decimal: Option<&str>,
    on_bad_line: &str,
    r#where: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyCapture> {
    let rig = match rig {
        None => Rig::default(),
        Some(r) => match rigs_of(r)?.as_slice() {
            [one] => one.clone(),
            _ => return Err(value_err("a capture has one rig")),
        },
    };
    let idle = until_idle
        .map(|s| match s.is_finite() && s > 0.0 {
            true => Ok(Duration::from_secs_f64(s)),
            false => Err(value_err(format!("until_idle={s}: seconds, above 0"))),
        })
        .transpose()?;
    let frame = frame
        .map(|f| f.parse::<Frame>().map_err(value_err))
        .transpose()?
        .unwrap_or(Frame::Seed);
    let kind = backend_kind(backend)?;
    let input: InputOptions = input_options(
        format,
        layout,
        columns,
        column,
        delimiter,
        decimal,
        on_bad_line,
        r#where,
    )?;
    let (to, chunks) = channel();
    let stop = Cancel::new();
    let opts = ConvertOptions {
        rig: rig.clone(),
        input,
        frame,
        observe: Some(pieces(&rig, to)),
        ..ConvertOptions::default()
    };
    let stations = [pantilt::Station {
        path: port.clone(),
        rig,
        input: None,
    }];
    if let Some(out) = &output {
        pantilt::check_output(&stations, out, &opts).map_err(py_err)?;
    }
    let reader =
        pantilt::open_port(&port, baud, send.as_deref()).map_err(|e| value_err(e.to_string()))?;
    let log = match &log {
        Some(path) => {
            let file = std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(path)
                .map_err(|e| {
                    value_err(format!(
                        "the raw log '{}': {e} (an earlier capture's log is never written over)",
                        path.display()
                    ))
                })?;
            Some((file, path.clone()))
        }
        None => None,
    };
    let (name, again) = (port.clone(), send.clone());
    let reopen: pantilt::Reopen = Box::new(move || {
        pantilt::open_port(&name, baud, again.as_deref()).map_err(std::io::Error::other)
    });
    let live = Port {
        reader,
        name: port.clone(),
        reopen: Some(reopen),
        log,
    };
    let how = CaptureOptions {
        until: Until {
            samples: until_samples,
            idle,
            done: until_done,
        },
        stop: stop.clone(),
        reconnect,
        on_port: None,
    };
    let worker = std::thread::spawn(move || {
        let mut backend = Backend::open(kind, &GpuOptions::default(), CpuKernel::default())?;
        pantilt::capture(live, output.as_deref(), &mut backend, &opts, &how)
    });
    Ok(PyCapture {
        chunks: std::sync::Mutex::new(chunks),
        worker: Some(worker),
        stop,
        port,
        ended: None,
    })
}
