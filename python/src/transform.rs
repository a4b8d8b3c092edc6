//! `pantilt.transform`: raw samples to points, NaN rows where a sample is invalid (the one
//! rule of every path).

use numpy::{IntoPyArray, PyArrayMethods};
use pantilt::{BackendKind, Point, Rig, Sample};
use pyo3::exceptions::PyMemoryError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;
use rayon::prelude::*;

use crate::arrays::{gather_samples, huge_pages, out_array, samples_array};
use crate::backends::{backend_kind, with_backend};
use crate::errors::{py_err, value_err};
use crate::rig::{rig_of, PyRig};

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
        let mut codes = vec![0u8; samples.len()];
        with_backend(kind, |b| {
            let points: &mut [Point] = bytemuck::cast_slice_mut(out);
            b.transform_into(rig, samples, points, &mut codes)
        })
        .map_err(py_err)?;
        Ok(want_valid.then(|| codes.par_iter().map(|&c| c == 0).collect()))
    })
}

/// A fresh buffer of `n` zeros, or `MemoryError`: zeroed by the allocator (large ones are fresh
/// pages from the kernel, zero until first touched), so that no pass writes it before the
/// transform does. Filling it here (`resize`) touched every page on one thread first: 0.08 s
/// of 16 Mi samples' 0.2 s.
fn fresh(n: usize) -> PyResult<Vec<f32>> {
    let too_big = || PyMemoryError::new_err(format!("cannot allocate {n} floats for the points"));
    if n == 0 {
        return Ok(Vec::new());
    }
    let layout = std::alloc::Layout::array::<f32>(n).map_err(|_| too_big())?;
    // SAFETY: `layout` has a non-zero size; a non-null result is `n` zeroed f32s (zero bits are
    // 0.0), allocated by the global allocator with `Vec<f32>`'s layout, which `from_raw_parts`
    // takes over with length and capacity `n`.
    unsafe {
        let ptr = std::alloc::alloc_zeroed(layout).cast::<f32>();
        if ptr.is_null() {
            return Err(too_big());
        }
        Ok(Vec::from_raw_parts(ptr, n, n))
    }
}

/// Transforms raw samples into points, in metres, in the seed frame (x forward, y right,
/// z up): an (N, 3) float32 array, NaN rows for invalid samples (with `return_valid=True`,
/// also the (N,) bool array of the valid ones). `out`, an (N, 3) float32 C-contiguous array,
/// receives the points instead of a new array (a new array's first touch costs as much as
/// the transform itself).
#[pyfunction]
#[pyo3(signature = (samples=None, rig=None, backend="auto", *, distance=None, pan=None, tilt=None, return_valid=false, out=None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn transform<'py>(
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
    let samples_slice: &[Sample] = match (samples, distance, pan, tilt) {
        (Some(s), None, None, None) => {
            array = samples_array(py, s)?;
            bytemuck::cast_slice(array.as_slice().map_err(|e| value_err(e.to_string()))?)
        }
        _ => {
            gathered = gather_samples(py, samples, distance, pan, tilt)?;
            &gathered
        }
    };
    let n = samples_slice.len();
    let (points, valid) = match out {
        Some(out) => {
            let a = out_array(py, out, samples, n)?;
            let mut rw = a
                .try_readwrite()
                .map_err(|e| value_err(format!("out: {e}")))?;
            let slice = rw.as_slice_mut().map_err(|e| value_err(e.to_string()))?;
            let valid = transform_into(py, samples_slice, &rig, kind, slice, return_valid)?;
            drop(rw);
            (a, valid)
        }
        None => {
            let mut flat = fresh(n * 3)?;
            huge_pages(&mut flat);
            let valid = transform_into(py, samples_slice, &rig, kind, &mut flat, return_valid)?;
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
pub(crate) fn _rust_transform_seconds(
    py: Python<'_>,
    samples: &Bound<'_, PyAny>,
    rig: Option<&PyRig>,
    runs: usize,
    fresh: bool,
) -> PyResult<f64> {
    let a = samples_array(py, samples)?;
    let s: &[Sample] = bytemuck::cast_slice(a.as_slice().map_err(|e| value_err(e.to_string()))?);
    let rig = rig_of(rig);
    py.detach(|| {
        // Fresh buffers as `transform` makes them (zeroed by the allocator, untouched): a
        // `vec![Point::default(); n]` writes every point first, which `transform` never pays.
        let buffers = || Ok::<_, PyErr>((self::fresh(s.len() * 3)?, vec![0u8; s.len()]));
        let (mut out, mut codes) = buffers()?;
        let run = |out: &mut Vec<f32>, codes: &mut Vec<u8>| {
            let points: &mut [Point] = bytemuck::cast_slice_mut(out);
            with_backend(BackendKind::Cpu, |b| {
                b.transform_into(&rig, s, points, codes)
            })
            .map_err(py_err)
        };
        if !fresh {
            run(&mut out, &mut codes)?; // the buffers' first touch, untimed
        }
        let mut times: Vec<f64> = (0..runs.max(1))
            .map(|_| {
                let t = std::time::Instant::now();
                if fresh {
                    (out, codes) = buffers()?;
                }
                run(&mut out, &mut codes).map(|_| t.elapsed().as_secs_f64())
            })
            .collect::<PyResult<_>>()?;
        times.sort_by(f64::total_cmp);
        Ok(times[times.len() / 2])
    })
}
