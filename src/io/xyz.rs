//! Plain text, one point a line: `x y z` and any fields, space separated.

use crate::error::Result;
use crate::io::atomic::AtomicOutput;
use crate::io::{write_text, Batch, Field, OutputOptions, PointSink};

/// Writes a XYZ file.
pub struct XyzSink {
    out: AtomicOutput,
    fields: Vec<Field>,
    buf: Vec<u8>,
}

impl XyzSink {
    /// A sink writing x, y, z and `fields` into `out`.
    pub fn new(out: AtomicOutput, _opts: &OutputOptions, fields: Vec<Field>) -> Result<XyzSink> {
        Ok(XyzSink {
            out,
            fields,
            buf: Vec::new(),
        })
    }
}

impl PointSink for XyzSink {
    fn fields(&self) -> &[Field] {
        &self.fields
    }

    fn write(&mut self, batch: &Batch) -> Result<()> {
        write_text(&mut self.out, &mut self.buf, batch, &self.fields)
    }

    fn finish(self: Box<Self>) -> Result<()> {
        self.out.commit()
    }
}
