//! One output per value of a column: `-o scan.ply` split by `runId` writes `scan-21.ply`,
//! `scan-22.ply`, ... beside it, each atomic (it appears only when the run succeeds). Outputs
//! open as their values first appear, so memory stays bounded; at most [`MAX_OUTPUTS`] are
//! kept open.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::io::{open_sink, Batch, Field, OutputOptions, PointSink, SinkReport};

/// The most outputs a split keeps open (file descriptors and their buffers, 1 MiB each).
pub const MAX_OUTPUTS: usize = 256;

/// Writes each point to the output of its key.
pub struct SplitSink {
    template: PathBuf,
    opts: OutputOptions,
    fields: Vec<Field>,
    /// The fields each output's batches need ([`PointSink::fills`]).
    fills: Vec<Field>,
    /// Whether the outputs take each point's time (MCAP).
    wants_time: bool,
    column: String,
    /// The outputs in the order their values appeared.
    outputs: Vec<(Arc<str>, Box<dyn PointSink>)>,
    by_key: HashMap<Arc<str>, usize>,
    /// Points per output for the batch being written, reused.
    parts: Vec<Batch>,
}

impl SplitSink {
    /// Splits by `column` the points bound for `template` (`STEM.EXT`), writing x, y, z and
    /// `fields` to each output.
    pub fn new(
        template: &Path,
        opts: &OutputOptions,
        fields: &[Field],
        column: &str,
    ) -> Result<SplitSink> {
        // The name's extension picks the format of every output: refuse a bad one now.
        let format = crate::io::OutputFormat::from_path(template)?;
        Ok(SplitSink {
            template: template.to_owned(),
            opts: opts.clone(),
            fields: fields.to_vec(),
            fills: match format {
                crate::io::OutputFormat::Mcap => crate::io::mcap::fills(fields),
                _ => fields.to_vec(),
            },
            wants_time: format == crate::io::OutputFormat::Mcap,
            column: column.to_owned(),
            outputs: Vec::new(),
            by_key: HashMap::new(),
            parts: Vec::new(),
        })
    }

    /// `STEM-VALUE.EXT` beside the template, the value kept to characters every file system
    /// takes.
    pub fn path_for(template: &Path, value: &str) -> PathBuf {
        let stem = template
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let safe: String = value
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_' | '+') {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        let name = match template.extension() {
            Some(ext) => format!("{stem}-{safe}.{}", ext.to_string_lossy()),
            None => format!("{stem}-{safe}"),
        };
        template.with_file_name(name)
    }

    fn output(&mut self, key: &Arc<str>) -> Result<usize> {
        if let Some(&i) = self.by_key.get(key) {
            return Ok(i);
        }
        if self.outputs.len() == MAX_OUTPUTS {
            let first: Vec<&str> = self.outputs.iter().take(5).map(|(k, _)| &**k).collect();
            return Err(Error::TooManySplits {
                column: self.column.clone(),
                max: MAX_OUTPUTS,
                first: format!("{}, ...", first.join(", ")),
            });
        }
        let sink = open_sink(
            &Self::path_for(&self.template, key),
            &self.opts,
            &self.fields,
        )?;
        self.outputs.push((key.clone(), sink));
        self.parts.push(Batch::default());
        let i = self.outputs.len() - 1;
        self.by_key.insert(key.clone(), i);
        Ok(i)
    }
}

impl PointSink for SplitSink {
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

    fn finish(self: Box<Self>) -> Result<SinkReport> {
        let mut report = SinkReport::default();
        for (_, sink) in self.outputs {
            let r = sink.finish()?;
            report.clamped_intensity += r.clamped_intensity;
            report.files.extend(r.files);
        }
        Ok(report)
    }
}
