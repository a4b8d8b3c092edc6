//! The input options of the command line as Python keywords (`format`, `layout`, `columns`,
//! `column`, `delimiter`, `decimal`, `on_bad_line`, `where`), parsed by the library's own
//! parsers: one home for every function that reads a scan.

use pantilt::{parse_text_char, Filter, InputOptions};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

use crate::errors::value_err;

/// The input options of the command line, as keyword arguments.
#[allow(clippy::too_many_arguments)]
pub(crate) fn input_options(
    format: Option<&str>,
    layout: Option<&str>,
    columns: Option<&str>,
    column: Option<&Bound<'_, PyDict>>,
    delimiter: Option<&str>,
    decimal: Option<&str>,
    on_bad_line: &str,
    where_: Option<&Bound<'_, PyAny>>,
) -> PyResult<InputOptions> {
    let one_char = |name: &str, s: Option<&str>| -> PyResult<Option<char>> {
        s.map(|s| parse_text_char(s).map_err(|e| value_err(format!("{name}: {e}"))))
            .transpose()
    };
    Ok(InputOptions {
        format: format.map(|f| f.parse()).transpose().map_err(value_err)?,
        layout: layout
            .map(|l| l.parse())
            .transpose()
            .map_err(|e: pantilt::LayoutError| value_err(e.to_string()))?,
        columns: columns
            .map(|c| c.parse())
            .transpose()
            .map_err(|e: pantilt::ColumnsError| {
                value_err(format!("columns '{}': {e}", columns.unwrap_or("")))
            })?,
        column_names: column_names(column)?,
        delimiter: one_char("delimiter", delimiter)?,
        decimal: one_char("decimal", decimal)?,
        bad_lines: on_bad_line
            .parse()
            .map_err(|e| value_err(format!("on_bad_line: {e}")))?,
        filters: filters(where_)?,
        ..InputOptions::default()
    })
}

/// `column=`: a dict of role to the header's name of its column (`{"pan": "Rotation"}`).
fn column_names(column: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<pantilt::ColumnName>> {
    let Some(d) = column else {
        return Ok(Vec::new());
    };
    d.iter()
        .map(|(role, name)| {
            let (role, name): (String, String) = (role.extract()?, name.extract()?);
            format!("{role}={name}")
                .parse()
                .map_err(|e: String| value_err(format!("column: {e}")))
        })
        .collect()
}

/// `where=`: a dict of column to value, a `"COLUMN=VALUE"` string, or a list of them.
fn filters(where_: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<Filter>> {
    let Some(w) = where_ else {
        return Ok(Vec::new());
    };
    let mut filters = Vec::new();
    if let Ok(d) = w.cast::<PyDict>() {
        for (k, v) in d.iter() {
            let column: String = k.extract().map_err(|_| {
                value_err(format!(
                    "where: the column {} is not a name",
                    k.repr().map(|r| r.to_string()).unwrap_or_default()
                ))
            })?;
            if v.is_none() {
                return Err(value_err(format!(
                    "where: the value for '{column}' is None: give the value its rows must hold"
                )));
            }
            filters.push(Filter {
                column,
                value: v.str()?.to_string(),
            });
        }
    } else if let Ok(s) = w.cast::<PyString>() {
        filters.push(s.to_cow()?.parse::<Filter>().map_err(value_err)?);
    } else {
        for item in w.try_iter()? {
            let s: String = item?.extract().map_err(|_| {
                value_err("where must be a dict, a \"COLUMN=VALUE\" string, or a list of them")
            })?;
            filters.push(s.parse::<Filter>().map_err(value_err)?);
        }
    }
    Ok(filters)
}
