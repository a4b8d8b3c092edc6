//! What every command reads: its rig files, the input options of its flags, and the run's
//! files (inputs and outputs) for the library's one output check.

use std::path::{Path, PathBuf};

use anyhow::Result;
use pantilt::{Cancel, Files, InputOptions, KeyColumn, Rig};

use super::args::Read;

/// The rig file's rig (read within the cancel token's reach: a FIFO that sends nothing does
/// not hold the run), or the default rig.
pub fn load_rig(path: Option<&Path>, cancel: &Cancel) -> Result<Rig> {
    Ok(match path {
        Some(p) => Rig::load_with(p, cancel)?,
        None => Rig::default(),
    })
}

/// One rig per input: the one `--rig` for all, or one `--rig` each.
pub fn rigs(rigs: &[PathBuf], inputs: usize, cancel: &Cancel) -> Result<Vec<Rig>> {
    Ok(match rigs.len() {
        0 => vec![Rig::default(); inputs],
        1 => vec![load_rig(Some(&rigs[0]), cancel)?; inputs],
        n if n == inputs => rigs
            .iter()
            .map(|p| load_rig(Some(p), cancel))
            .collect::<Result<_>>()?,
        n => {
            anyhow::bail!("{n} --rig files for {inputs} inputs: give one for all, or one per input")
        }
    })
}

/// How to read the input.
pub fn input_options(r: &Read) -> InputOptions {
    InputOptions {
        format: r.format,
        layout: r.layout.clone(),
        columns: r.columns.clone(),
        delimiter: r.delimiter,
        decimal: r.decimal,
        bad_lines: r.on_bad_line,
        filters: r.filters.clone(),
        key_column: KeyColumn::None,
        sweeps: false,
    }
}

/// The files of a run that reads `inputs` (scans, `-`) and `rigs`.
pub fn files<'a>(
    inputs: impl IntoIterator<Item = &'a PathBuf>,
    rigs: impl IntoIterator<Item = &'a PathBuf>,
) -> Files {
    let files = Files::new();
    for p in inputs.into_iter().chain(rigs) {
        files.input(p);
    }
    files
}
