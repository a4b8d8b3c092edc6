//! Plain text, one point a line: `x y z` and any fields, space separated.

use crate::error::Result;
use crate::io::atomic::AtomicOutput;
use crate::io::{write_text, Batch, OutputOptions, PointSink};

pub struct XyzSink {
    out: AtomicOutput,
    opts: OutputOptions,
    buf: Vec<u8>,
}

impl XyzSink {
    pub fn new(out: AtomicOutput, opts: &OutputOptions) -> Result<XyzSink> {
        Ok(XyzSink {
            out,
            opts: opts.clone(),
            buf: Vec::new(),
        })
    }
}

impl PointSink for XyzSink {
    fn write(&mut self, batch: &Batch) -> Result<()> {
        write_text(&mut self.out, &mut self.buf, batch, &self.opts.fields)
    }

    fn finish(self: Box<Self>) -> Result<()> {
        self.out.commit()
    }
}
