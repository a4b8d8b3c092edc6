//! Plain text, one point a line: `x y z` and any fields, space separated.

use crate::error::Result;
use crate::io::encode::write_text;
use crate::io::output::{AtomicOutput, Staged};
use crate::io::sink::{Batch, Field, OutputOptions, PointSink, SinkReport};

/// Writes a XYZ file.
pub(crate) struct XyzSink {
    out: AtomicOutput,
    fields: Vec<Field>,
    buf: Vec<u8>,
    count: u64,
}

impl XyzSink {
    /// A sink writing x, y, z and `fields` into `out`.
    pub(crate) fn new(
        out: AtomicOutput,
        _opts: &OutputOptions,
        fields: Vec<Field>,
    ) -> Result<XyzSink> {
        Ok(XyzSink {
            out,
            fields,
            buf: Vec::new(),
            count: 0,
        })
    }
}

impl PointSink for XyzSink {
    fn path(&self) -> &std::path::Path {
        self.out.shown()
    }

    fn fields(&self) -> &[Field] {
        &self.fields
    }

    fn write(&mut self, batch: &Batch) -> Result<()> {
        self.count += batch.points.len() as u64;
        write_text(&mut self.out, &mut self.buf, batch, &self.fields)
    }

    fn finish(self: Box<Self>) -> Result<(SinkReport, Vec<Staged>)> {
        let dest = self.out.shown().to_owned();
        let staged = self.out.finish()?;
        let report = SinkReport {
            files: vec![(dest, self.count)],
            ..SinkReport::default()
        };
        Ok((report, vec![staged]))
    }
}
