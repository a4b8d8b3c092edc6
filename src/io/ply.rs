//! PLY: binary little-endian (default) or ASCII, float32 `x y z` and optional fields. The
//! vertex count is patched in at the end, so the input can stream with its size unknown.

use std::io::Write;

use crate::error::Result;
use crate::io::encode::{write_binary, write_text};
use crate::io::output::{AtomicOutput, Staged};
use crate::io::sink::{Batch, Field, OutputOptions, PointSink, SinkReport};

/// Digits reserved for the vertex count (u64::MAX has 20).
const COUNT_WIDTH: usize = 20;

/// Writes a PLY file.
pub(crate) struct PlySink {
    out: AtomicOutput,
    opts: OutputOptions,
    fields: Vec<Field>,
    count: u64,
    buf: Vec<u8>,
}

/// The header for `n` vertices. Its length does not depend on `n`: a comment line of spaces
/// makes up for the digits, so the final header can overwrite the first in place.
fn header(n: u64, opts: &OutputOptions, fields: &[Field]) -> String {
    let digits = n.to_string();
    let mut h = String::from("ply\n");
    h += if opts.ascii {
        "format ascii 1.0\n"
    } else {
        "format binary_little_endian 1.0\n"
    };
    if !opts.comment.is_empty() {
        h += &format!("comment {}\n", opts.comment.replace('\n', " "));
    }
    h += &format!(
        "comment pantilt{}\n",
        " ".repeat(COUNT_WIDTH - digits.len())
    );
    h += &format!("element vertex {digits}\n");
    h += "property float x\nproperty float y\nproperty float z\n";
    for f in fields {
        let ty = if f.is_integer() { "uint" } else { "float" };
        h += &format!("property {ty} {}\n", f.name());
    }
    h += "end_header\n";
    h
}

impl PlySink {
    /// A sink writing x, y, z and `fields` into `out`.
    pub(crate) fn new(
        mut out: AtomicOutput,
        opts: &OutputOptions,
        fields: Vec<Field>,
    ) -> Result<PlySink> {
        let h = header(0, opts, &fields);
        out.file.write_all(h.as_bytes()).map_err(|e| out.err(e))?;
        Ok(PlySink {
            out,
            opts: opts.clone(),
            fields,
            count: 0,
            buf: Vec::new(),
        })
    }
}

impl PointSink for PlySink {
    fn path(&self) -> &std::path::Path {
        self.out.shown()
    }

    fn fields(&self) -> &[Field] {
        &self.fields
    }

    fn write(&mut self, batch: &Batch) -> Result<()> {
        let fields = &self.fields;
        if self.opts.ascii {
            write_text(&mut self.out, &mut self.buf, batch, fields)?;
        } else {
            write_binary(&mut self.out, &mut self.buf, batch, fields)?;
        }
        self.count += batch.points.len() as u64;
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<(SinkReport, Vec<Staged>)> {
        let h = header(self.count, &self.opts, &self.fields);
        self.out.patch(0, h.as_bytes())?;
        let dest = self.out.shown().to_owned();
        let staged = self.out.finish()?;
        let report = SinkReport {
            files: vec![(dest, self.count)],
            ..SinkReport::default()
        };
        Ok((report, vec![staged]))
    }
}
