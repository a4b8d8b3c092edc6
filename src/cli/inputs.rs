//! What every command reads: its rig files, the input options of its flags, and the run's
//! files (inputs and outputs) for the library's one output check.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use pantilt::{Cancel, Files, InputOptions, KeyColumn, Rig, Site, Station};

use super::args::Read;

/// The rig file's rig (read within the cancel token's reach: a FIFO that sends nothing does
/// not hold the run), or the default rig.
pub fn load_rig(path: Option<&Path>, cancel: &Cancel) -> Result<Rig> {
    Ok(match path {
        Some(p) => Rig::load_with(p, cancel)?,
        None => Rig::default(),
    })
}

/// One rig file per input (none: the default rig): the one `--rig` for all, or one each.
pub fn rig_paths(rigs: &[PathBuf], inputs: usize) -> Result<Vec<Option<PathBuf>>> {
    pantilt::rigs_per_scan(rigs, inputs).context("--rig")
}

/// The rigs of `paths` ([`rig_paths`]).
pub fn load_rigs(paths: &[Option<PathBuf>], cancel: &Cancel) -> Result<Vec<Rig>> {
    paths
        .iter()
        .map(|p| load_rig(p.as_deref(), cancel))
        .collect()
}

/// One rig per input: the one `--rig` for all, or one `--rig` each.
pub fn rigs(rigs: &[PathBuf], inputs: usize, cancel: &Cancel) -> Result<Vec<Rig>> {
    load_rigs(&rig_paths(rigs, inputs)?, cancel)
}

/// What a command reads of a site file (`--site`, `--add`): the site, its stations, and the
/// files it reads beside its scans (itself and its rig files), which no output may be.
pub struct SiteInput {
    pub site: Option<Site>,
    pub stations: Vec<Station>,
    pub reads: Vec<PathBuf>,
}

/// The site file at `path`, if one is given, read and checked.
pub fn site(path: Option<&PathBuf>, cancel: &Cancel) -> Result<SiteInput> {
    let Some(path) = path else {
        return Ok(SiteInput {
            site: None,
            stations: Vec::new(),
            reads: Vec::new(),
        });
    };
    let site = Site::load(path, cancel)?;
    let reads = std::iter::once(path)
        .chain(site.rig_files())
        .cloned()
        .collect();
    Ok(SiteInput {
        stations: site.stations(cancel)?,
        site: Some(site),
        reads,
    })
}

/// How to read the input.
pub fn input_options(r: &Read) -> InputOptions {
    InputOptions {
        format: r.format,
        layout: r.layout.clone(),
        columns: r.columns.clone(),
        column_names: r.column_names.clone(),
        // Else the rig file's [schedule] (Source::open_for).
        schedule: r.schedule,
        delimiter: r.delimiter,
        decimal: r.decimal,
        bad_lines: r.bad_lines(),
        filters: r.filters.clone(),
        key_column: KeyColumn::None,
        sweeps: false,
        topic: r.scan_topic.clone(),
        joint: r.joint.clone(),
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
