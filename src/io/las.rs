//! LAS 1.4 point format 6 (the default) or LAS 1.2 point format 1 (for viewers that read only
//! 1.2), plain or compressed as LAZ (LASzip, the `laz` crate, its chunks compressed on all
//! cores). Coordinates are stored as integers at a 0.1 mm scale (±214 km around the origin).
//! Intensity is rounded and clamped to LAS's u16 (and the clamped ones counted); the sample
//! index goes into GPS time, the station into the point source id. LAS has no place for NaN
//! points, range, pan or tilt.
//!
//! The records are encoded here, on all cores, and the header from the `las` crate's raw
//! structures: the crate's point writer (a `las::Point` per point, converted one at a time)
//! took 150 ns a point, most of a conversion's time (BENCHMARKS.md).

use std::io::{Seek, SeekFrom, Write};
use std::path::PathBuf;

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::io::output::{AtomicOutput, OutputWriter, Pending, Staged};
use crate::io::sink::WriteError;
use crate::io::sink::{
    hold_fields, Batch, Field, LasVersion, OutputOptions, PointSink, SinkReport,
};

/// The LAS coordinate scale, metres per integer step.
pub(crate) const SCALE: f64 = 1.0e-4;

/// Points per LAZ chunk (LASzip's default), and chunks compressed at once, across the cores.
const LAZ_CHUNK: u32 = 50_000;
const LAZ_BATCH: usize = 8 * LAZ_CHUNK as usize;

/// The per-point fields LAS, LAZ and COPC hold: the intensity, and the sample's index (as GPS
/// time) and station (as point source ID).
pub(crate) const FIELDS: [Field; 3] = [Field::Intensity, Field::Index, Field::Station];
/// [`FIELDS`] in words, for the message that refuses another.
pub(crate) const FIELDS_HELD: &str = "intensity, index and station";

/// A LAS point record's fields as pantilt fills them.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Record {
    pub(crate) xyz: [i32; 3],
    pub(crate) intensity: u16,
    pub(crate) source: u16,
    pub(crate) time: f64,
}

impl Record {
    /// Point format 6 (30 bytes): one return of one, unclassified.
    pub(crate) fn format6(&self, out: &mut Vec<u8>) {
        for v in self.xyz {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&self.intensity.to_le_bytes());
        out.push(0x11); // return 1 of 1
        out.push(0); // classification flags, scanner channel, scan direction, edge
        out.push(0); // classification
        out.push(0); // user data
        out.extend_from_slice(&0i16.to_le_bytes()); // scan angle
        out.extend_from_slice(&self.source.to_le_bytes());
        out.extend_from_slice(&self.time.to_le_bytes());
    }

    /// Point format 1 (28 bytes): the same in LAS 1.2's layout.
    fn format1(&self, out: &mut Vec<u8>) {
        for v in self.xyz {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&self.intensity.to_le_bytes());
        out.push(0b0000_1001); // return 1 of 1
        out.push(0); // classification
        out.push(0); // scan angle rank
        out.push(0); // user data
        out.extend_from_slice(&self.source.to_le_bytes());
        out.extend_from_slice(&self.time.to_le_bytes());
    }
}

/// The integers of a point at LAS's scale, or the error that it is beyond them.
pub(crate) fn quantize(dest: &std::path::Path, p: [f64; 3]) -> Result<[i32; 3]> {
    let limit = i32::MAX as f64 * SCALE;
    if !p.iter().all(|c| c.abs() < limit) {
        return Err(Error::write(dest, WriteError::LasPoint { point: p, limit }));
    }
    Ok(p.map(|c| (c / SCALE).round() as i32))
}

/// Where the records go.
enum Out {
    Plain(OutputWriter),
    Laz(Box<laz::ParLasZipCompressor<OutputWriter>>),
}

/// Writes a LAS or LAZ file.
pub(crate) struct LasSink {
    out: Option<Out>,
    pending: Option<Pending>,
    dest: PathBuf,
    fields: Vec<Field>,
    v14: bool,
    compressed: bool,
    count: u64,
    min: [i32; 3],
    max: [i32; 3],
    clamped: u64,
    /// Records waiting to be compressed together (LAZ).
    buf: Vec<u8>,
}

impl LasSink {
    /// A sink writing x, y, z and `fields` (intensity, index and station only) into `out`,
    /// LAZ-compressed when `compressed`.
    pub(crate) fn new(
        out: AtomicOutput,
        opts: &OutputOptions,
        fields: Vec<Field>,
        compressed: bool,
    ) -> Result<LasSink> {
        let format = if compressed { "LAZ" } else { "LAS" };
        hold_fields(out.shown(), format, &fields, &FIELDS, FIELDS_HELD)?;
        let v14 = opts.las_version.unwrap_or_default() == LasVersion::V1_4;
        let (mut file, pending) = out.into_parts();
        let dest = pending.shown().to_owned();
        let io = |e| Error::io(&dest, e);
        // The header is written again at the end, with the counts and the box.
        let header = header(v14, compressed, 0, [0; 3], [0; 3]);
        header.write_to(&mut file).map_err(|e| las_err(&dest, e))?;
        let out = if compressed {
            let vlr = laz_vlr(v14);
            laz_vlr_record(&vlr)
                .write_to(&mut file)
                .map_err(|e| las_err(&dest, e))?;
            let compressor = laz::ParLasZipCompressor::new(file, vlr)
                .map_err(|e| io(std::io::Error::other(e)))?;
            Out::Laz(Box::new(compressor))
        } else {
            Out::Plain(file)
        };
        Ok(LasSink {
            out: Some(out),
            pending: Some(pending),
            dest,
            fields,
            v14,
            compressed,
            count: 0,
            min: [i32::MAX; 3],
            max: [i32::MIN; 3],
            clamped: 0,
            buf: Vec::new(),
        })
    }
}

/// The LASzip VLR of the point format.
fn laz_vlr(v14: bool) -> laz::LazVlr {
    let items = laz::LazItemRecordBuilder::default_for_point_format_id(if v14 { 6 } else { 1 }, 0)
        .expect("formats 1 and 6 have LASzip items");
    laz::LazVlrBuilder::new(items)
        .with_fixed_chunk_size(LAZ_CHUNK)
        .build()
}

/// The LASzip VLR as a record.
fn laz_vlr_record(vlr: &laz::LazVlr) -> las::raw::Vlr {
    let mut data = Vec::new();
    vlr.write_to(&mut data).expect("a Vec takes every write");
    las::raw::Vlr {
        user_id: padded(laz::LazVlr::USER_ID),
        record_id: laz::LazVlr::RECORD_ID,
        record_length_after_header: las::raw::vlr::RecordLength::Vlr(data.len() as u16),
        description: padded(laz::LazVlr::DESCRIPTION),
        data,
        ..las::raw::Vlr::default()
    }
}

/// `s` in a zero-padded array, as LAS's text fields are.
pub(crate) fn padded<const N: usize>(s: &str) -> [u8; N] {
    let mut a = [0u8; N];
    let n = s.len().min(N);
    a[..n].copy_from_slice(&s.as_bytes()[..n]);
    a
}

/// The header of a LAS (1.2 or 1.4) or LAZ file of `count` points in the box `min`..`max`
/// (integers), its one VLR LAZ's; COPC's ([`super::copc`]) is the LAZ 1.4 one with its own
/// VLRs and EVLR.
pub(crate) fn header(
    v14: bool,
    compressed: bool,
    count: u64,
    min: [i32; 3],
    max: [i32; 3],
) -> las::raw::Header {
    let version = if v14 {
        las::Version::new(1, 4)
    } else {
        las::Version::new(1, 2)
    };
    let (format, length): (u8, u16) = if v14 { (6, 30) } else { (1, 28) };
    let header_size = version.header_size();
    let vlr_bytes = if compressed {
        let mut b = Vec::new();
        laz_vlr_record(&laz_vlr(v14))
            .write_to(&mut b)
            .expect("a Vec takes every write");
        b.len() as u32
    } else {
        0
    };
    let (lo, hi) = if count == 0 {
        ([0.0; 3], [0.0; 3])
    } else {
        (min.map(|v| v as f64 * SCALE), max.map(|v| v as f64 * SCALE))
    };
    let legacy = if v14 {
        0
    } else {
        count.min(u32::MAX as u64) as u32
    };
    las::raw::Header {
        version,
        // LAS 1.4's point formats 6 and up say their CRS in WKT (none here: a local frame).
        global_encoding: if v14 { 0x10 } else { 0 },
        generating_software: padded("pantilt"),
        header_size,
        offset_to_point_data: header_size as u32 + vlr_bytes,
        number_of_variable_length_records: u32::from(compressed),
        // LAZ marks its point format with bit 7.
        point_data_record_format: format | if compressed { 0x80 } else { 0 },
        point_data_record_length: length,
        number_of_point_records: legacy,
        number_of_points_by_return: [legacy, 0, 0, 0, 0],
        x_scale_factor: SCALE,
        y_scale_factor: SCALE,
        z_scale_factor: SCALE,
        min_x: lo[0],
        min_y: lo[1],
        min_z: lo[2],
        max_x: hi[0],
        max_y: hi[1],
        max_z: hi[2],
        start_of_waveform_data_packet_record: v14.then_some(0),
        evlr: v14.then(las::raw::header::Evlr::default),
        large_file: v14.then(|| las::raw::header::LargeFile {
            number_of_point_records: count,
            number_of_points_by_return: {
                let mut r = [0u64; 15];
                r[0] = count;
                r
            },
        }),
        ..las::raw::Header::default()
    }
}

fn las_err(dest: &std::path::Path, source: las::Error) -> Error {
    Error::write(dest, WriteError::Las(source))
}

impl PointSink for LasSink {
    fn path(&self) -> &std::path::Path {
        &self.dest
    }

    fn fields(&self) -> &[Field] {
        &self.fields
    }

    fn write(&mut self, batch: &Batch) -> Result<()> {
        if !self.v14 && self.count + batch.points.len() as u64 > u32::MAX as u64 {
            return Err(Error::write(
                &self.dest,
                WriteError::Overflow {
                    what: "LAS 1.2 point count",
                    value: self.count + batch.points.len() as u64,
                    bits: 32,
                },
            ));
        }
        let dest = &self.dest;
        let (fields, v14) = (&self.fields, self.v14);
        // Encoded on all cores, in blocks: each block's records, box and clamped count.
        const BLOCK: usize = 8192;
        type Encoded = (Vec<u8>, [i32; 3], [i32; 3], u64);
        let blocks: Vec<Encoded> = batch
            .points
            .par_chunks(BLOCK)
            .enumerate()
            .map(|(b, points)| -> Result<Encoded> {
                let mut bytes = Vec::with_capacity(points.len() * 30);
                let (mut min, mut max, mut clamped) = ([i32::MAX; 3], [i32::MIN; 3], 0u64);
                for (j, p) in points.iter().enumerate() {
                    let i = b * BLOCK + j;
                    let xyz = quantize(dest, [p.x as f64, p.y as f64, p.z as f64])?;
                    let mut r = Record {
                        xyz,
                        ..Record::default()
                    };
                    for f in fields {
                        match f {
                            Field::Intensity => {
                                let v = batch.intensity[i];
                                let held = v.round().clamp(0.0, 65535.0);
                                clamped += u64::from(held != v);
                                r.intensity = held as u16;
                            }
                            Field::Index => r.time = batch.index[i] as f64,
                            Field::Station => {
                                let station = batch.station[i];
                                r.source = u16::try_from(station).map_err(|_| {
                                    let e = WriteError::Overflow {
                                        what: "station",
                                        value: station as u64,
                                        bits: 16,
                                    };
                                    Error::write(dest, e)
                                })?
                            }
                            _ => unreachable!("checked in new"),
                        }
                    }
                    for k in 0..3 {
                        min[k] = min[k].min(xyz[k]);
                        max[k] = max[k].max(xyz[k]);
                    }
                    if v14 {
                        r.format6(&mut bytes);
                    } else {
                        r.format1(&mut bytes);
                    }
                }
                Ok((bytes, min, max, clamped))
            })
            .collect::<Result<_>>()?;
        let io = |e| Error::io(dest, e);
        for (bytes, min, max, clamped) in blocks {
            for k in 0..3 {
                self.min[k] = self.min[k].min(min[k]);
                self.max[k] = self.max[k].max(max[k]);
            }
            self.clamped += clamped;
            match self.out.as_mut().expect("not finished") {
                Out::Plain(w) => w.write_all(&bytes).map_err(io)?,
                Out::Laz(_) => self.buf.extend_from_slice(&bytes),
            }
        }
        if let Out::Laz(c) = self.out.as_mut().expect("not finished") {
            let record = if v14 { 30 } else { 28 };
            if self.buf.len() >= LAZ_BATCH * record {
                c.compress_many(&self.buf).map_err(io)?;
                self.buf.clear();
            }
        }
        self.count += batch.points.len() as u64;
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<(SinkReport, Vec<Staged>)> {
        let dest = self.dest.clone();
        let io = |e| Error::io(&dest, e);
        let mut file = match self.out.take().expect("not finished") {
            Out::Plain(w) => w,
            Out::Laz(mut c) => {
                c.compress_many(&self.buf).map_err(io)?;
                c.done().map_err(|e| io(std::io::Error::other(e)))?;
                c.into_inner()
            }
        };
        let end = file.stream_position().map_err(io)?;
        file.seek(SeekFrom::Start(0)).map_err(io)?;
        header(self.v14, self.compressed, self.count, self.min, self.max)
            .write_to(&mut file)
            .map_err(|e| las_err(&dest, e))?;
        file.seek(SeekFrom::Start(end)).map_err(io)?;
        let staged = self.pending.take().unwrap().finish(file)?;
        let report = SinkReport {
            clamped_intensity: self.clamped,
            files: vec![(self.dest.clone(), self.count)],
            grid: None,
        };
        Ok((report, vec![staged]))
    }
}
