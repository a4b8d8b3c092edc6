//! PCD v0.7, binary or ASCII: float32 `x y z` and optional fields. One row (`HEIGHT 1`), or an
//! organized grid (`WIDTH` points a row, `HEIGHT` rows) when the scan is one. WIDTH, HEIGHT
//! and POINTS are patched in at the end, padded with spaces so the header keeps its length.

use std::io::Write;

use crate::error::Result;
use crate::io::encode::{write_binary, write_text};
use crate::io::output::{AtomicOutput, Staged};
use crate::io::sink::{Batch, Field, OutputOptions, PointSink, SinkReport};

const COUNT_WIDTH: usize = 20;

/// Writes a PCD file.
pub(crate) struct PcdSink {
    out: AtomicOutput,
    opts: OutputOptions,
    fields: Vec<Field>,
    count: u64,
    grid: Option<(u64, u64)>,
    buf: Vec<u8>,
}

fn header(n: u64, grid: Option<(u64, u64)>, opts: &OutputOptions, fields: &[Field]) -> String {
    let mut names = vec!["x", "y", "z"];
    let mut types = vec!["F", "F", "F"];
    for f in fields {
        names.push(f.name());
        types.push(if f.is_integer() { "U" } else { "F" });
    }
    let k = names.len();
    let (w, h) = grid.unwrap_or((n, 1));
    let pad = |v: u64| " ".repeat(COUNT_WIDTH - v.to_string().len());
    let mut s = String::from("# .PCD v0.7 - Point Cloud Data file format\n");
    if !opts.comment.is_empty() {
        s += &format!("# {}\n", opts.comment.replace('\n', " "));
    }
    s += "VERSION 0.7\n";
    s += &format!("FIELDS {}\n", names.join(" "));
    s += &format!("SIZE {}\n", vec!["4"; k].join(" "));
    s += &format!("TYPE {}\n", types.join(" "));
    s += &format!("COUNT {}\n", vec!["1"; k].join(" "));
    s += &format!("WIDTH {w}{}\nHEIGHT {h}{}\n", pad(w), pad(h));
    s += "VIEWPOINT 0 0 0 1 0 0 0\n";
    s += &format!("POINTS {n}{}\n", pad(n));
    s += if opts.ascii {
        "DATA ascii\n"
    } else {
        "DATA binary\n"
    };
    s
}

impl PcdSink {
    /// A sink writing x, y, z and `fields` into `out`.
    pub(crate) fn new(
        mut out: AtomicOutput,
        opts: &OutputOptions,
        fields: Vec<Field>,
    ) -> Result<PcdSink> {
        let h = header(0, None, opts, &fields);
        out.file.write_all(h.as_bytes()).map_err(|e| out.err(e))?;
        Ok(PcdSink {
            out,
            opts: opts.clone(),
            fields,
            count: 0,
            grid: opts.grid,
            buf: Vec::new(),
        })
    }
}

impl PointSink for PcdSink {
    fn path(&self) -> &std::path::Path {
        self.out.shown()
    }

    fn fields(&self) -> &[Field] {
        &self.fields
    }

    fn write(&mut self, batch: &Batch) -> Result<()> {
        if self.opts.ascii {
            write_text(&mut self.out, &mut self.buf, batch, &self.fields)?;
        } else {
            write_binary(&mut self.out, &mut self.buf, batch, &self.fields)?;
        }
        self.count += batch.points.len() as u64;
        Ok(())
    }

    fn set_grid(&mut self, width: u64, height: u64) {
        self.grid = Some((width, height));
    }

    fn finish(mut self: Box<Self>) -> Result<(SinkReport, Vec<Staged>)> {
        let grid = self
            .grid
            .filter(|(w, h)| w.checked_mul(*h) == Some(self.count));
        let h = header(self.count, grid, &self.opts, &self.fields);
        self.out.patch(0, h.as_bytes())?;
        let dest = self.out.shown().to_owned();
        let staged = self.out.finish()?;
        let report = SinkReport {
            files: vec![(dest, self.count)],
            grid,
            ..SinkReport::default()
        };
        Ok((report, vec![staged]))
    }
}
