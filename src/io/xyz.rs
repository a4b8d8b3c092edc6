//! Plain text, one point a line: `x y z` and any fields, space separated.

use std::io::Write;

use crate::error::Result;
use crate::io::atomic::AtomicOutput;
use crate::io::{push_text, Batch, OutputOptions, PointSink};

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
        self.buf.clear();
        for i in 0..batch.points.len() {
            push_text(&mut self.buf, batch, i, &self.opts.fields);
        }
        self.out
            .file
            .write_all(&self.buf)
            .map_err(|e| self.out.err(e))
    }

    fn finish(self: Box<Self>) -> Result<()> {
        self.out.commit()
    }
}
