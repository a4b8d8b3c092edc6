//! One output per value of a column: `-o scan.ply` split by `runId` writes `scan-21.ply`,
//! `scan-22.ply`, ... beside it. Outputs open as their values first appear (each checked then,
//! before its first byte, as every output is), so memory stays bounded; at most
//! [`MAX_OUTPUTS`] are kept open. Two values never share a file: a name already taken (`a/b`
//! and `a_b` both make `a_b`, and `A` and `a` are one file where case does not count) gets a
//! suffix, `scan-a_b~2.ply`.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::io::output::{Files, Staged};
use crate::io::sink::{
    open_in, Batch, Field, OutputFormat, OutputOptions, PointSink, SinkReport, StationMeta,
    WriteError,
};

/// The most outputs a split keeps open (file descriptors and their buffers, 1 MiB each).
pub(crate) const MAX_OUTPUTS: usize = 256;

/// The longest value kept whole in a name; a longer one is cut and given a hash of itself.
const MAX_VALUE_CHARS: usize = 64;

/// Writes each point to the output of its key.
pub(crate) struct SplitSink {
    files: Files,
    template: PathBuf,
    opts: OutputOptions,
    fields: Vec<Field>,
    /// The fields each output's batches need ([`PointSink::fills`]).
    fills: Vec<Field>,
    /// Whether the outputs take each point's time (MCAP, E57).
    wants_time: bool,
    /// Whether the outputs take each station's points in its own frame (E57), and the
    /// station the points are of now, for outputs opened later.
    station_frame: bool,
    station: Option<StationMeta>,
    column: String,
    /// The outputs in the order their values appeared.
    outputs: Vec<(Arc<str>, Box<dyn PointSink>)>,
    by_key: HashMap<Arc<str>, usize>,
    /// The file names taken, lowercase.
    taken: HashSet<String>,
    /// Points per output for the batch being written, reused.
    parts: Vec<Batch>,
}

impl SplitSink {
    /// Splits by `column` the points bound for `template` (`STEM.EXT`), writing x, y, z and
    /// `fields` to each output, each claimed in `files`.
    pub(crate) fn new(
        files: &Files,
        template: &Path,
        format: OutputFormat,
        opts: &OutputOptions,
        fields: &[Field],
        column: &str,
    ) -> SplitSink {
        SplitSink {
            files: files.clone(),
            template: template.to_owned(),
            opts: opts.clone(),
            fields: fields.to_vec(),
            fills: match format {
                OutputFormat::Mcap => crate::io::mcap::fills(fields),
                OutputFormat::E57 => crate::io::e57::fills(fields),
                _ => fields.to_vec(),
            },
            wants_time: matches!(format, OutputFormat::Mcap | OutputFormat::E57),
            station_frame: format == OutputFormat::E57,
            station: None,
            column: column.to_owned(),
            outputs: Vec::new(),
            by_key: HashMap::new(),
            taken: HashSet::new(),
            parts: Vec::new(),
        }
    }

    /// `STEM-VALUE.EXT` beside the template, the value kept to characters every file system
    /// takes (and to [`MAX_VALUE_CHARS`]), with a suffix where the name is taken.
    fn path_for(&mut self, value: &str) -> PathBuf {
        let (stem, ext) = stem_and_extension(&self.template);
        let mut safe: String = value
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_' | '+') {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        if safe.is_empty() || safe.chars().all(|c| c == '.') {
            safe = safe.replace('.', "_") + "_";
        }
        if safe.chars().count() > MAX_VALUE_CHARS {
            let head: String = safe.chars().take(MAX_VALUE_CHARS - 17).collect();
            safe = format!("{head}_{:016x}", fnv1a(value));
        }
        let name = |suffix: &str| match &ext {
            Some(ext) => format!("{stem}-{safe}{suffix}.{ext}"),
            None => format!("{stem}-{safe}{suffix}"),
        };
        let mut candidate = name("");
        let mut k = 2;
        while self.taken.contains(&candidate.to_lowercase()) {
            candidate = name(&format!("~{k}"));
            k += 1;
        }
        self.taken.insert(candidate.to_lowercase());
        self.template.with_file_name(candidate)
    }

    fn output(&mut self, key: &Arc<str>) -> Result<usize> {
        if let Some(&i) = self.by_key.get(key) {
            return Ok(i);
        }
        if self.outputs.len() == MAX_OUTPUTS {
            let first: Vec<&str> = self.outputs.iter().take(5).map(|(k, _)| &**k).collect();
            return Err(Error::write(
                &self.template,
                WriteError::TooManySplits {
                    column: self.column.clone(),
                    max: MAX_OUTPUTS,
                    first: format!("{}, ...", first.join(", ")),
                },
            ));
        }
        let path = self.path_for(key);
        let mut sink = open_in(&self.files, &path, &self.opts, &self.fields)?;
        if let Some(station) = &self.station {
            sink.begin_station(station.clone())?;
        }
        self.outputs.push((key.clone(), sink));
        self.parts.push(Batch::default());
        let i = self.outputs.len() - 1;
        self.by_key.insert(key.clone(), i);
        Ok(i)
    }
}

/// A name's stem and extension, `.copc.laz` counting as one extension.
pub(crate) fn stem_and_extension(path: &Path) -> (String, Option<String>) {
    let name = path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let lower = name.to_lowercase();
    if lower.ends_with(".copc.laz") && name.len() > ".copc.laz".len() {
        let at = name.len() - ".copc.laz".len();
        return (name[..at].to_owned(), Some(name[at + 1..].to_owned()));
    }
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path.extension().map(|e| e.to_string_lossy().into_owned());
    (stem, ext)
}

/// A stable 64-bit hash of a value, for names cut short.
fn fnv1a(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

impl PointSink for SplitSink {
    fn path(&self) -> &std::path::Path {
        &self.template
    }

    fn fields(&self) -> &[Field] {
        &self.fields
    }

    fn fills(&self) -> Vec<Field> {
        self.fills.clone()
    }

    fn wants_time(&self) -> bool {
        self.wants_time
    }

    fn splits(&self) -> bool {
        true
    }

    fn station_frame(&self) -> bool {
        self.station_frame
    }

    fn begin_station(&mut self, station: StationMeta) -> Result<()> {
        for (_, sink) in &mut self.outputs {
            sink.begin_station(station.clone())?;
        }
        self.station = Some(station);
        Ok(())
    }

    fn write(&mut self, batch: &Batch) -> Result<()> {
        assert_eq!(batch.keys.len(), batch.points.len(), "one key per point");
        for part in &mut self.parts {
            part.points.clear();
            part.clear();
        }
        for (i, key) in batch.keys.iter().enumerate() {
            let o = self.output(key)?;
            let part = &mut self.parts[o];
            part.points.push(batch.points[i]);
            if self.wants_time {
                part.time.push(batch.time[i]);
            }
            for f in &self.fills {
                match f {
                    Field::Intensity => part.intensity.push(batch.intensity[i]),
                    Field::Range => part.range.push(batch.range[i]),
                    Field::Pan => part.pan.push(batch.pan[i]),
                    Field::Tilt => part.tilt.push(batch.tilt[i]),
                    Field::Index => part.index.push(batch.index[i]),
                    Field::Station => part.station.push(batch.station[i]),
                }
            }
        }
        for ((_, sink), part) in self.outputs.iter_mut().zip(&self.parts) {
            if !part.points.is_empty() {
                sink.write(part)?;
            }
        }
        Ok(())
    }

    fn finish(self: Box<Self>) -> Result<(SinkReport, Vec<Staged>)> {
        let mut report = SinkReport::default();
        let mut staged = Vec::new();
        for (_, sink) in self.outputs {
            let (r, s) = sink.finish()?;
            report.add(r);
            staged.extend(s);
        }
        Ok((report, staged))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_that_sanitize_alike_get_names_of_their_own() {
        let mut s = SplitSink::new(
            &Files::new(),
            Path::new("d/s.xyz"),
            OutputFormat::Xyz,
            &OutputOptions::default(),
            &[],
            "run",
        );
        let names: Vec<PathBuf> = [
            "a/b",
            "a_b",
            "A_B",
            "a?b",
            "",
            "..",
            "x".repeat(300).as_str(),
        ]
        .iter()
        .map(|v| s.path_for(v))
        .collect();
        let lower: HashSet<String> = names
            .iter()
            .map(|p| p.to_string_lossy().to_lowercase())
            .collect();
        assert_eq!(lower.len(), names.len(), "{names:?}");
        assert_eq!(names[0], Path::new("d/s-a_b.xyz"));
        assert_eq!(names[1], Path::new("d/s-a_b~2.xyz"));
        assert!(names.iter().all(|p| p.file_name().unwrap().len() < 100));
        assert_eq!(
            stem_and_extension(Path::new("scan.copc.laz")),
            ("scan".into(), Some("copc.laz".into()))
        );
    }
}
