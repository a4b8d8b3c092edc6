//! The point records binary PLY and PCD share, and the text lines of XYZ and ASCII PLY and
//! PCD: one encoder each, so the formats write the same bytes for the same points.

use std::io::Write;

use crate::error::{Error, Result};
use crate::io::output::AtomicOutput;
use crate::io::sink::{Batch, Field, WriteError};

/// The sample index as the 32-bit field binary formats hold.
pub(crate) fn index_u32(index: u64) -> std::result::Result<u32, WriteError> {
    u32::try_from(index).map_err(|_| WriteError::Overflow {
        what: "sample index",
        value: index,
        bits: 32,
    })
}

/// Appends point `i` of `batch` as packed little-endian binary: x, y, z as f32, then each
/// field (f32, or u32 for the index and station) — the record of binary PLY, binary PCD and
/// PointCloud2.
pub(crate) fn push_binary(
    buf: &mut Vec<u8>,
    batch: &Batch,
    i: usize,
    fields: &[Field],
) -> std::result::Result<(), WriteError> {
    let p = batch.points[i];
    for v in [p.x, p.y, p.z] {
        buf.extend_from_slice(&v.to_le_bytes());
    }
    for &f in fields {
        match f {
            Field::Index => buf.extend_from_slice(&index_u32(batch.index[i])?.to_le_bytes()),
            Field::Station => buf.extend_from_slice(&batch.station[i].to_le_bytes()),
            _ => buf.extend_from_slice(&(batch.value(f, i) as f32).to_le_bytes()),
        }
    }
    Ok(())
}

/// Writes `batch` as packed binary records ([`push_binary`]) to `out`, through `buf`. With no
/// fields, x, y, z as f32 is exactly the points' memory, written with no copy.
pub(crate) fn write_binary(
    out: &mut AtomicOutput,
    buf: &mut Vec<u8>,
    batch: &Batch,
    fields: &[Field],
) -> Result<()> {
    let bytes: &[u8] = if fields.is_empty() && cfg!(target_endian = "little") {
        bytemuck::cast_slice(&batch.points)
    } else {
        buf.clear();
        for i in 0..batch.points.len() {
            push_binary(buf, batch, i, fields).map_err(|e| Error::write(out.shown(), e))?;
        }
        buf
    };
    out.file.write_all(bytes).map_err(|e| out.err(e))
}

/// Writes `batch` as text lines ([`push_text`]) to `out`, through `buf`.
pub(crate) fn write_text(
    out: &mut AtomicOutput,
    buf: &mut Vec<u8>,
    batch: &Batch,
    fields: &[Field],
) -> Result<()> {
    buf.clear();
    for i in 0..batch.points.len() {
        push_text(buf, batch, i, fields);
    }
    out.file.write_all(buf).map_err(|e| out.err(e))
}

/// Appends point `i` of `batch` as a text line: `x y z [fields]`, each float in the shortest
/// form that reads back to the same f32.
fn push_text(buf: &mut Vec<u8>, batch: &Batch, i: usize, fields: &[Field]) {
    let p = batch.points[i];
    let _ = write!(buf, "{} {} {}", p.x, p.y, p.z);
    for &f in fields {
        let _ = match f {
            Field::Index => write!(buf, " {}", batch.index[i]),
            Field::Station => write!(buf, " {}", batch.station[i]),
            _ => write!(buf, " {}", batch.value(f, i) as f32),
        };
    }
    buf.push(b'\n');
}
