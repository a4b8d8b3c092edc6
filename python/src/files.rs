//! `pantilt.read` and `pantilt.convert`: files in, a file or samples out, with every input
//! option of the command line as a keyword, parsed by the library's own parsers.

use std::path::PathBuf;

use pantilt::{
    BadLine, BadLines, ConvertOptions, Counts, Field, Frame, InputOptions, InputSummary,
    McapOptions, OutputOptions, Policy, Rig, Station,
};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString, PyTuple};

use crate::arrays::samples_into_array;
use crate::backends::{backend_kind, with_backend};
use crate::counts::{counts_of, PyCounts};
use crate::errors::value_err;
use crate::options::input_options;
use crate::rig::PyRig;
use crate::signals::Interruptible;
use crate::site::{site_of, PySite};

pyo3::create_exception!(
    pantilt,
    BadLineWarning,
    pyo3::exceptions::PyUserWarning,
    "A line of a scan skipped with on_bad_line=\"warn\" (a line the serial link mangled)."
);

/// `fields=`: a comma-separated string (`"range,pan"`) or a list of names.
fn fields(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Vec<Field>>> {
    let Some(obj) = obj else { return Ok(None) };
    if let Ok(s) = obj.cast::<PyString>() {
        return Field::parse_list(&s.to_cow()?)
            .map(Some)
            .map_err(|e| value_err(format!("fields: {e}")));
    }
    let mut all = Vec::new();
    for item in obj
        .try_iter()
        .map_err(|_| value_err("fields must be a string or a list of names"))?
    {
        let name: String = item?
            .extract()
            .map_err(|_| value_err("fields must be a string or a list of names"))?;
        all.push(
            name.parse::<Field>()
                .map_err(|e| value_err(format!("fields: {e}")))?,
        );
    }
    Ok(Some(all))
}

/// A read's summary as the counts of a conversion that writes nothing.
fn read_counts(s: &InputSummary) -> Counts {
    let r = &s.report;
    Counts {
        read: s.samples,
        bad_lines: r.bad_lines,
        bad_line_examples: r.bad_line_examples.clone(),
        repeated_headers: r.repeated_headers,
        banner_lines: r.banner_lines,
        unselected: r.unselected,
        units: s.units.iter().cloned().collect(),
        ..Counts::default()
    }
}

/// `on_bad_line="warn"`: each bad line skipped (the first ones) as a `BadLineWarning` naming
/// its file, line, field and value, then how many more.
fn warn_bad_lines(
    py: Python<'_>,
    policy: BadLines,
    total: u64,
    examples: &[BadLine],
) -> PyResult<()> {
    if policy != BadLines::Warn {
        return Ok(());
    }
    let category = py.get_type::<BadLineWarning>();
    for b in examples {
        let msg = std::ffi::CString::new(format!("skipped a bad line: {b}")).unwrap_or_default();
        PyErr::warn(py, &category, &msg, 2)?;
    }
    let more = total.saturating_sub(examples.len() as u64);
    if more > 0 {
        let msg = std::ffi::CString::new(format!(
            "... and {more} more bad lines skipped ({total} in all)"
        ))
        .unwrap_or_default();
        PyErr::warn(py, &category, &msg, 2)?;
    }
    Ok(())
}

/// Reads a scan file (raw records or text, as the command line does) into its raw samples:
/// an (N, 3) float32 array of (distance, pan, tilt) in the units the scan was recorded in.
/// A header's units (`distance (cm)`) are not applied to the samples: with
/// `return_counts=True` the call returns `(samples, counts)`, whose `units` say what the header
/// names, and `rig.with_units(counts)` is the rig that applies them (as `convert` does by
/// itself). `on_bad_line="warn"` warns once per bad line (`BadLineWarning`, the first 20), then
/// how many more; Ctrl-C stops the read with `KeyboardInterrupt`; an input larger than memory
/// raises `MemoryError`.
#[pyfunction]
#[pyo3(signature = (path, *, format=None, layout=None, columns=None, column=None, delimiter=None, decimal=None, on_bad_line="error", r#where=None, scan_topic=None, joint=None, return_counts=false))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn read<'py>(
    py: Python<'py>,
    path: PathBuf,
    format: Option<&str>,
    layout: Option<&str>,
    columns: Option<&str>,
    column: Option<&Bound<'_, PyDict>>,
    delimiter: Option<&str>,
    decimal: Option<&str>,
    on_bad_line: &str,
    r#where: Option<&Bound<'py, PyAny>>,
    scan_topic: Option<String>,
    joint: Option<String>,
    return_counts: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let opts = InputOptions {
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
    let run = Interruptible::new();
    let read = run.detach(py, || pantilt::read_samples(&path, &opts, &run.cancel));
    let (samples, summary) = run.finish(read)?;
    let counts = read_counts(&summary);
    warn_bad_lines(
        py,
        opts.bad_lines,
        counts.bad_lines,
        &counts.bad_line_examples,
    )?;
    let array = samples_into_array(py, samples)?.into_any();
    if !return_counts {
        return Ok(array);
    }
    let counts = Bound::new(py, counts_of(py, &counts, &path)?)?.into_any();
    Ok(PyTuple::new(py, [array, counts])?.into_any())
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
pub(crate) fn rigs_of(obj: &Bound<'_, PyAny>) -> PyResult<Vec<Rig>> {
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

/// What `convert` converts: a site (a pantilt.Site, or a site file's path, as `site=` or as
/// the inputs themselves), or the inputs with their rigs (one for all, or one each).
type ToConvert = (Option<pantilt::Site>, Vec<PathBuf>, Vec<Rig>);

fn what_to_convert(
    inputs: &Bound<'_, PyAny>,
    site: Option<&Bound<'_, PyAny>>,
    rig: Option<&Bound<'_, PyAny>>,
) -> PyResult<ToConvert> {
    let site = match (site, inputs.cast::<PySite>()) {
        (Some(s), _) if !inputs.is_none() => {
            return Err(value_err(format!(
                "give inputs or site=, not both (site={})",
                s.repr()?
            )))
        }
        (Some(s), _) => Some(site_of(s)?),
        (None, Ok(s)) => Some(s.get().site.clone()),
        (None, Err(_)) => None,
    };
    if site.is_some() && rig.is_some() {
        return Err(value_err(
            "a site's stations have their own rigs: give rig= or a site, not both",
        ));
    }
    let paths: Vec<PathBuf> = match &site {
        Some(s) => s.stations.iter().map(|s| s.scan.clone()).collect(),
        None => one_or_many(inputs)?,
    };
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
    Ok((site, paths, rigs))
}

/// Converts scans to a point cloud file, as `pantilt convert` does; the extension of
/// `output` picks the format (.ply .pcd .las .xyz .mcap). An option given for a format it
/// does not apply to (`las_version` for a PLY) is a `ValueError`; Ctrl-C stops the run with
/// `KeyboardInterrupt` and leaves no output.
#[pyfunction]
#[pyo3(signature = (inputs, output, *, rig=None, backend="auto", fields=None, frame=None, keep_invalid=false, strict=false, split_by=None, ascii=false, las_version=None, grid=None, topic=None, frame_id=None, message_samples=None, rate=None, format=None, layout=None, columns=None, column=None, delimiter=None, decimal=None, on_bad_line="error", r#where=None, scan_topic=None, joint=None, site=None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn convert(
    py: Python<'_>,
    inputs: &Bound<'_, PyAny>,
    output: PathBuf,
    rig: Option<&Bound<'_, PyAny>>,
    backend: &str,
    fields: Option<&Bound<'_, PyAny>>,
    frame: Option<&str>,
    keep_invalid: bool,
    strict: bool,
    split_by: Option<String>,
    ascii: bool,
    las_version: Option<&str>,
    grid: Option<(u64, u64)>,
    topic: Option<String>,
    frame_id: Option<String>,
    message_samples: Option<u64>,
    rate: Option<f64>,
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
    site: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyCounts> {
    let (site, paths, rigs) = what_to_convert(inputs, site, rig)?;
    if strict && keep_invalid {
        return Err(value_err("strict and keep_invalid exclude each other"));
    }
    let asked = frame
        .map(|f| f.parse::<Frame>().map_err(value_err))
        .transpose()?;
    let frame = Frame::for_output(asked, &output);
    let input = InputOptions {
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
    let bad_lines = input.bad_lines;
    let run = Interruptible::new();
    let opts = ConvertOptions {
        input,
        output: OutputOptions {
            ascii,
            comment: frame.describe().into(),
            las_version: las_version
                .map(|v| v.parse())
                .transpose()
                .map_err(value_err)?,
            grid,
            mcap: McapOptions {
                topic,
                frame_id,
                message_samples,
                rate,
            },
        },
        fields: self::fields(fields)?,
        split_by,
        policy: if strict {
            Policy::Strict
        } else if keep_invalid {
            Policy::Keep
        } else {
            Policy::Drop
        },
        frame,
        cancel: run.cancel.clone(),
        ..ConvertOptions::default()
    };
    let kind = backend_kind(backend)?;
    let stations: Vec<Station> = match &site {
        Some(site) => site.stations(&run.cancel).map_err(crate::errors::py_err)?,
        None => paths
            .iter()
            .cloned()
            .zip(rigs)
            .map(|(path, rig)| Station {
                path,
                rig,
                input: None,
            })
            .collect(),
    };
    let counts = run.detach(py, || {
        with_backend(kind, |b| {
            pantilt::convert_files(&stations, &output, b, &opts)
        })
    });
    let counts = run.finish(counts)?;
    warn_bad_lines(py, bad_lines, counts.bad_lines, &counts.bad_line_examples)?;
    counts_of(py, &counts, &paths[0])
}
