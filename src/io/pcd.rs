//! PCD v0.7, binary: float32 `x y z` and optional fields, one row (`HEIGHT 1`). WIDTH and
//! POINTS are patched in at the end, padded with spaces so the header keeps its length.

use std::io::Write;

use crate::error::Result;
use crate::io::atomic::AtomicOutput;
use crate::io::{write_binary, Batch, Field, OutputOptions, PointSink};

const COUNT_WIDTH: usize = 20;

/// Writes a PCD file.
pub struct PcdSink {
    out: AtomicOutput,
    opts: OutputOptions,
    fields: Vec<Field>,
    count: u64,
    buf: Vec<u8>,
}

fn header(n: u64, opts: &OutputOptions, fields: &[Field]) -> String {
    let mut names = vec!["x", "y", "z"];
    let mut types = vec!["F", "F", "F"];
    for f in fields {
        names.push(f.name());
        types.push(if *f == Field::Index { "U" } else { "F" });
    }
    let k = names.len();
    let pad = " ".repeat(COUNT_WIDTH - n.to_string().len());
    let mut h = String::from("# .PCD v0.7 - Point Cloud Data file format\n");
    if !opts.comment.is_empty() {
        h += &format!("# {}\n", opts.comment.replace('\n', " "));
    }
    h += "VERSION 0.7\n";
    h += &format!("FIELDS {}\n", names.join(" "));
    h += &format!("SIZE {}\n", vec!["4"; k].join(" "));
    h += &format!("TYPE {}\n", types.join(" "));
    h += &format!("COUNT {}\n", vec!["1"; k].join(" "));
    h += &format!("WIDTH {n}{pad}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n");
    h += &format!("POINTS {n}{pad}\nDATA binary\n");
    h
}

impl PcdSink {
    /// A sink writing x, y, z and `fields` into `out`.
    pub fn new(mut out: AtomicOutput, opts: &OutputOptions, fields: Vec<Field>) -> Result<PcdSink> {
        let h = header(0, opts, &fields);
        out.file.write_all(h.as_bytes()).map_err(|e| out.err(e))?;
        Ok(PcdSink {
            out,
            opts: opts.clone(),
            fields,
            count: 0,
            buf: Vec::new(),
        })
    }
}

impl PointSink for PcdSink {
    fn fields(&self) -> &[Field] {
        &self.fields
    }

    fn write(&mut self, batch: &Batch) -> Result<()> {
        write_binary(&mut self.out, &mut self.buf, batch, &self.fields)?;
        self.count += batch.points.len() as u64;
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<()> {
        let h = header(self.count, &self.opts, &self.fields);
        self.out.patch(0, h.as_bytes())?;
        self.out.commit()
    }
}
