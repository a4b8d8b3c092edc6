//! Arrays in and out: any float or integer numpy array (or list) as the library's samples,
//! copied only when it is not C-contiguous float32 already, and the arrays that receive the
//! points.

use numpy::{
    IntoPyArray, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyUntypedArrayMethods,
};
use pantilt::Sample;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors::value_err;

/// `obj` as a numpy array of numbers (any float or integer dtype), with its shape; `what`
/// names it in the error for any other dtype.
pub(crate) fn numeric_array<'py>(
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
pub(crate) fn contiguous_f32<'py, D: numpy::ndarray::Dimension>(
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
pub(crate) fn samples_array<'py>(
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
pub(crate) fn gather_samples<'py>(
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

/// Asks Linux to back a large fresh (not yet touched) buffer with 2 MiB pages: its first
/// touch then faults once per 2 MiB instead of once per 4 KiB.
pub(crate) fn huge_pages<T>(buf: &mut [T]) {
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

/// `out` as the (N, 3) float32 C-contiguous writable array a transform fills, not sharing
/// memory with `samples` (the array the samples were read from).
pub(crate) fn out_array<'py>(
    py: Python<'py>,
    out: &Bound<'py, PyAny>,
    samples: Option<&Bound<'py, PyAny>>,
    n: usize,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let a = out.cast::<PyArray2<f32>>().map_err(|_| {
        let what = out
            .getattr("dtype")
            .and_then(|d| d.str())
            .map(|d| format!("an array of dtype {d}"))
            .unwrap_or_else(|_| {
                out.get_type()
                    .name()
                    .map(|n| n.to_string())
                    .unwrap_or_default()
            });
        value_err(format!(
            "out must be a float32 numpy array of shape ({n}, 3), not {what}: \
             np.empty(({n}, 3), np.float32) makes one"
        ))
    })?;
    let shape = a.shape();
    if shape != [n, 3] {
        return Err(value_err(format!(
            "out must have shape ({n}, 3), one row per sample, not ({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    if !a.is_c_contiguous() {
        return Err(value_err(format!(
            "out must be C-contiguous (row after row), not Fortran-ordered or strided: \
             np.empty(({n}, 3), np.float32) makes one"
        )));
    }
    if let Some(s) = samples {
        let np = py.import("numpy")?;
        if np
            .call_method1("shares_memory", (out, s))?
            .extract::<bool>()?
        {
            return Err(value_err(
                "out must not share memory with the samples: the points would overwrite \
                 them while they are read",
            ));
        }
    }
    Ok(a.clone())
}

/// Samples read into memory as an (N, 3) float32 array, without a copy.
pub(crate) fn samples_into_array(
    py: Python<'_>,
    samples: Vec<Sample>,
) -> PyResult<Bound<'_, PyArray2<f32>>> {
    let n = samples.len();
    let mut samples = std::mem::ManuallyDrop::new(samples);
    let (ptr, len, cap) = (samples.as_mut_ptr(), samples.len(), samples.capacity());
    // SAFETY: a `Sample` is `#[repr(C)]` three f32 (12 bytes, alignment 4), so the buffer of
    // `cap` samples is exactly the allocation of `3 · cap` f32 with the same alignment, and
    // its first `3 · len` floats are initialized; the original vector is not dropped.
    let flat = unsafe { Vec::from_raw_parts(ptr as *mut f32, 3 * len, 3 * cap) };
    flat.into_pyarray(py).reshape([n, 3])
}
