//! COPC 1.0, the cloud-optimized LAZ that Potree, QGIS, PDAL and CloudCompare stream: LAS 1.4
//! point format 6, LAZ-compressed with one chunk per octree node, the COPC info VLR first and
//! the hierarchy EVLR last. Written here on top of `laz` (no crate writes it soundly: `copc-rs`
//! calls its writer unfinished).
//!
//! The octree: a cube around the cloud, each node split into 128 × 128 × 128 cells. A point
//! belongs to the shallowest level whose cell holding it has no point yet, so each level is a
//! subsample at its spacing (the cube's edge / 128 at the root, halved at each level: the info
//! VLR's `spacing`), and a viewer draws the coarse levels first; a node whose subtree holds at
//! most [`LEAF`] points is a leaf and takes them all (each node is a LAZ chunk, and a chunk of a
//! few points costs its compressor's set-up). That rule is one pass over the points in Morton
//! order (the points of a cell, and of a subtree, are then consecutive at every level), after
//! one that counts each subtree, so the points are sorted by their Morton code: in memory up to
//! [`RUN`] points, and above it in sorted runs of that many spilled to temporary files beside
//! the output and merged. Each level's points go to a temporary file of their own (in Morton
//! order, so each node's points are consecutive), and the nodes are compressed from those.
//! Memory: [`RUN`] × 32 bytes (128 MiB) at most, whatever the cloud's size.

use std::collections::BinaryHeap;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::io::las::{quantize, Record, FIELDS, FIELDS_HELD, SCALE};
use crate::io::output::{AtomicOutput, OutputWriter, Staged};
use crate::io::sink::{hold_fields, Batch, Field, PointSink, SinkReport, WriteError};

/// Cells per axis of a node.
const NODE_BITS: u32 = 7;
/// The deepest level: cells of the cube's edge / 2²⁰ (0.1 mm for a 100 m cloud).
pub(crate) const MAX_LEVEL: u32 = 13;
/// Bits per axis of a point's finest cell.
const CELL_BITS: u32 = NODE_BITS + MAX_LEVEL;
/// A node whose subtree holds at most this many points is a leaf: it holds them all, rather
/// than be split into nodes of a few points each (a LAZ chunk costs its compressor's set-up).
const LEAF: u64 = 16_384;
/// Points sorted in memory at once (a sorted run), 32 bytes each.
pub(crate) const RUN: usize = 1 << 22;

/// A point as it waits: its Morton code, its LAS integers and fields.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord)]
struct Rec {
    key: u64,
    xyz: [i32; 3],
    intensity: u16,
    source: u16,
    /// The GPS time's bits (the sample index, or 0).
    time: u64,
}

impl Rec {
    const SIZE: usize = 32;

    fn write(&self, out: &mut impl Write) -> std::io::Result<()> {
        let mut b = [0u8; Self::SIZE];
        b[0..8].copy_from_slice(&self.key.to_le_bytes());
        for (k, v) in self.xyz.iter().enumerate() {
            b[8 + 4 * k..12 + 4 * k].copy_from_slice(&v.to_le_bytes());
        }
        b[20..22].copy_from_slice(&self.intensity.to_le_bytes());
        b[22..24].copy_from_slice(&self.source.to_le_bytes());
        b[24..32].copy_from_slice(&self.time.to_le_bytes());
        out.write_all(&b)
    }

    /// The next record of `input`, or `None` at its end.
    fn read(input: &mut impl Read) -> std::io::Result<Option<Rec>> {
        let mut b = [0u8; Self::SIZE];
        match input.read_exact(&mut b) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(None),
            Err(e) => return Err(e),
        }
        let i32_at = |o: usize| i32::from_le_bytes(b[o..o + 4].try_into().unwrap());
        Ok(Some(Rec {
            key: u64::from_le_bytes(b[0..8].try_into().unwrap()),
            xyz: [i32_at(8), i32_at(12), i32_at(16)],
            intensity: u16::from_le_bytes(b[20..22].try_into().unwrap()),
            source: u16::from_le_bytes(b[22..24].try_into().unwrap()),
            time: u64::from_le_bytes(b[24..32].try_into().unwrap()),
        }))
    }

    /// Its LAS point format 6 record.
    fn las(&self, out: &mut Vec<u8>) {
        Record {
            xyz: self.xyz,
            intensity: self.intensity,
            source: self.source,
            time: f64::from_bits(self.time),
        }
        .format6(out);
    }
}

/// The octree's cube.
#[derive(Clone, Copy, Debug)]
struct Cube {
    /// Its least corner, metres.
    origin: [f64; 3],
    /// Its edge, metres.
    edge: f64,
}

impl Cube {
    /// A point's finest cell.
    fn cell(&self, xyz: [i32; 3]) -> [u32; 3] {
        let n = (1u64 << CELL_BITS) as f64;
        let max = (1u32 << CELL_BITS) - 1;
        [0, 1, 2].map(|k| {
            let f = (xyz[k] as f64 * SCALE - self.origin[k]) / self.edge * n;
            (f.floor().max(0.0) as u32).min(max)
        })
    }
}

/// The Morton code of a cell: its coordinates' bits interleaved (x lowest).
fn morton([x, y, z]: [u32; 3]) -> u64 {
    fn spread(v: u32) -> u64 {
        let mut v = v as u64 & 0x1f_ffff;
        v = (v | v << 32) & 0x1f_0000_0000_ffff;
        v = (v | v << 16) & 0x1f_0000_ff00_00ff;
        v = (v | v << 8) & 0x100f_00f0_0f00_f00f;
        v = (v | v << 4) & 0x10c3_0c30_c30c_30c3;
        v = (v | v << 2) & 0x1249_2492_4924_9249;
        v
    }
    spread(x) | spread(y) << 1 | spread(z) << 2
}

/// Writes a COPC file.
pub(crate) struct CopcSink {
    out: Option<AtomicOutput>,
    dest: PathBuf,
    folder: PathBuf,
    fields: Vec<Field>,
    spill: Option<BufWriter<File>>,
    count: u64,
    min: [i32; 3],
    max: [i32; 3],
    clamped: u64,
    /// Points sorted in memory at once ([`RUN`]; fewer in tests, for the merge).
    run: usize,
}

impl CopcSink {
    /// A sink writing x, y, z and `fields` (intensity, index and station, as LAS holds them)
    /// into `out`.
    pub(crate) fn new(out: AtomicOutput, fields: Vec<Field>) -> Result<CopcSink> {
        hold_fields(out.shown(), "COPC", &fields, &FIELDS, FIELDS_HELD)?;
        let folder = out.folder();
        let spill = tempfile::tempfile_in(&folder).map_err(|e| out.err(e))?;
        Ok(CopcSink {
            dest: out.shown().to_owned(),
            folder,
            out: Some(out),
            fields,
            spill: Some(BufWriter::with_capacity(1 << 20, spill)),
            count: 0,
            min: [i32::MAX; 3],
            max: [i32::MIN; 3],
            clamped: 0,
            run: RUN,
        })
    }

    fn io(&self, e: std::io::Error) -> Error {
        Error::io(&self.dest, e)
    }
}

impl PointSink for CopcSink {
    fn path(&self) -> &Path {
        &self.dest
    }

    fn fields(&self) -> &[Field] {
        &self.fields
    }

    fn write(&mut self, batch: &Batch) -> Result<()> {
        let mut buf = Vec::with_capacity(batch.points.len() * Rec::SIZE);
        for (i, p) in batch.points.iter().enumerate() {
            let mut rec = Rec {
                xyz: quantize(&self.dest, [p.x as f64, p.y as f64, p.z as f64])?,
                ..Rec::default()
            };
            for f in &self.fields {
                match f {
                    Field::Intensity => {
                        let v = batch.intensity[i];
                        let held = v.round().clamp(0.0, 65535.0);
                        if held != v {
                            self.clamped += 1;
                        }
                        rec.intensity = held as u16;
                    }
                    Field::Index => rec.time = (batch.index[i] as f64).to_bits(),
                    Field::Station => {
                        let station = batch.station[i];
                        rec.source = u16::try_from(station).map_err(|_| {
                            let e = WriteError::Overflow {
                                what: "station",
                                value: station as u64,
                                bits: 16,
                            };
                            Error::write(&self.dest, e)
                        })?
                    }
                    _ => unreachable!("checked in new"),
                }
            }
            for k in 0..3 {
                self.min[k] = self.min[k].min(rec.xyz[k]);
                self.max[k] = self.max[k].max(rec.xyz[k]);
            }
            rec.write(&mut buf).expect("a Vec takes every write");
        }
        let spill = self.spill.as_mut().expect("not finished");
        spill
            .write_all(&buf)
            .map_err(|e| Error::io(&self.dest, e))?;
        self.count += batch.points.len() as u64;
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<(SinkReport, Vec<Staged>)> {
        let out = self.out.take().expect("not finished");
        let (file, pending) = out.into_parts();
        let spill = self.spill.take().expect("not finished");
        let file = write_file(&self, spill, file).map_err(|e| match e {
            Fault::Io(e) => self.io(e),
            Fault::Laz(e) => Error::io(&self.dest, std::io::Error::other(e.to_string())),
        })?;
        let staged = pending.finish(file)?;
        let report = SinkReport {
            clamped_intensity: self.clamped,
            files: vec![(self.dest.clone(), self.count)],
            grid: None,
        };
        Ok((report, vec![staged]))
    }
}

/// Why the file could not be written.
enum Fault {
    Io(std::io::Error),
    Laz(laz::LasZipError),
}

impl From<std::io::Error> for Fault {
    fn from(e: std::io::Error) -> Self {
        Fault::Io(e)
    }
}

impl From<laz::LasZipError> for Fault {
    fn from(e: laz::LasZipError) -> Self {
        Fault::Laz(e)
    }
}

/// An octree node's hierarchy entry.
struct Entry {
    level: u32,
    xyz: [u32; 3],
    offset: u64,
    bytes: u64,
    points: u64,
}

/// The cube around the points: centred on their box, its edge the box's longest side (and a
/// little more, so that the greatest point is inside).
fn cube(min: [i32; 3], max: [i32; 3]) -> Cube {
    let lo = min.map(|v| v as f64 * SCALE);
    let hi = max.map(|v| v as f64 * SCALE);
    let extent = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
    let edge = (extent * (1.0 + 1e-9) + 4.0 * SCALE).max(0.01);
    let origin = [0, 1, 2].map(|k| (lo[k] + hi[k]) / 2.0 - edge / 2.0);
    Cube { origin, edge }
}

/// The points sorted by Morton code, to be gone over more than once: one run in memory, or
/// sorted runs spilled to files and merged.
enum Sorted {
    Memory(Vec<Rec>),
    Runs(Vec<File>),
}

impl Sorted {
    /// Sorts the spilled points.
    fn new(
        sink: &CopcSink,
        spill: BufWriter<File>,
        cube: &Cube,
    ) -> std::result::Result<Sorted, Fault> {
        let mut spill = spill.into_inner().map_err(|e| e.into_error())?;
        spill.seek(SeekFrom::Start(0))?;
        let mut input = BufReader::with_capacity(1 << 20, spill);
        let mut runs = Vec::new();
        let mut run = Vec::with_capacity(sink.run.min(sink.count as usize));
        loop {
            run.clear();
            while run.len() < sink.run {
                match Rec::read(&mut input)? {
                    Some(mut r) => {
                        r.key = morton(cube.cell(r.xyz));
                        run.push(r);
                    }
                    None => break,
                }
            }
            run.sort_unstable();
            let last = run.len() < sink.run;
            if last && runs.is_empty() {
                return Ok(Sorted::Memory(std::mem::take(&mut run)));
            }
            let mut f = BufWriter::with_capacity(1 << 20, tempfile::tempfile_in(&sink.folder)?);
            for r in &run {
                r.write(&mut f)?;
            }
            runs.push(f.into_inner().map_err(|e| e.into_error())?);
            if last {
                return Ok(Sorted::Runs(runs));
            }
        }
    }

    /// The points in order, from the first.
    fn iter(&mut self) -> std::io::Result<Box<dyn Iterator<Item = std::io::Result<Rec>> + '_>> {
        Ok(match self {
            Sorted::Memory(v) => Box::new(v.iter().copied().map(Ok)),
            Sorted::Runs(files) => {
                let mut runs = Vec::with_capacity(files.len());
                for f in files.iter_mut() {
                    f.seek(SeekFrom::Start(0))?;
                    runs.push(BufReader::with_capacity(1 << 16, f.try_clone()?));
                }
                Box::new(Merge::new(runs)?)
            }
        })
    }
}

/// A k-way merge of sorted runs.
struct Merge {
    runs: Vec<BufReader<File>>,
    heap: BinaryHeap<std::cmp::Reverse<(Rec, usize)>>,
}

impl Merge {
    fn new(mut runs: Vec<BufReader<File>>) -> std::io::Result<Merge> {
        let mut heap = BinaryHeap::new();
        for (k, r) in runs.iter_mut().enumerate() {
            if let Some(rec) = Rec::read(r)? {
                heap.push(std::cmp::Reverse((rec, k)));
            }
        }
        Ok(Merge { runs, heap })
    }
}

impl Iterator for Merge {
    type Item = std::io::Result<Rec>;
    fn next(&mut self) -> Option<Self::Item> {
        let std::cmp::Reverse((rec, k)) = self.heap.pop()?;
        match Rec::read(&mut self.runs[k]) {
            Ok(Some(next)) => self.heap.push(std::cmp::Reverse((next, k))),
            Ok(None) => {}
            Err(e) => return Some(Err(e)),
        }
        Some(Ok(rec))
    }
}

/// The nodes worth splitting: those whose subtree holds more than [`LEAF`] points, as
/// (level, node key). In Morton order a node's subtree is a run of consecutive points, so one
/// pass counts every node's, a running count per level.
fn split_nodes(
    points: impl Iterator<Item = std::io::Result<Rec>>,
) -> std::io::Result<Vec<Vec<u64>>> {
    // Each level's, in increasing order (the order they end in).
    let mut split = vec![Vec::new(); MAX_LEVEL as usize + 1];
    let mut current = [(u64::MAX, 0u64); MAX_LEVEL as usize + 1];
    for p in points {
        let p = p?;
        for l in 0..=MAX_LEVEL {
            let node = p.key >> (3 * (CELL_BITS - l));
            let c = &mut current[l as usize];
            if c.0 != node {
                if c.1 > LEAF {
                    split[l as usize].push(c.0);
                }
                *c = (node, 0);
            }
            c.1 += 1;
        }
    }
    for (l, c) in current.iter().enumerate() {
        if c.1 > LEAF {
            split[l].push(c.0);
        }
    }
    Ok(split)
}

/// The level of each point, in Morton order: in a node worth splitting, the shallowest whose
/// cell holding it is still free (the points of a cell are consecutive at every level, so a
/// cell is taken when its first point comes); a node not worth splitting (a leaf) takes every
/// point that reaches it. Each level's points go to a file of their own, still in Morton order.
fn levels(sink: &CopcSink, sorted: &mut Sorted) -> std::result::Result<Vec<(File, u64)>, Fault> {
    let split = split_nodes(sorted.iter()?)?;
    let mut files: Vec<(BufWriter<File>, u64)> = Vec::new();
    let mut taken = [u64::MAX; MAX_LEVEL as usize + 1];
    // Where each level's list of split nodes has got to: the points come in the same order.
    let mut at = [0usize; MAX_LEVEL as usize + 1];
    for p in sorted.iter()? {
        let p = p?;
        let level = (0..=MAX_LEVEL)
            .find(|&l| {
                let node = p.key >> (3 * (CELL_BITS - l));
                let (list, i) = (&split[l as usize], &mut at[l as usize]);
                while *i < list.len() && list[*i] < node {
                    *i += 1;
                }
                if list.get(*i) != Some(&node) {
                    return true; // a leaf
                }
                let cell = p.key >> (3 * (MAX_LEVEL - l));
                let free = taken[l as usize] != cell;
                if free {
                    taken[l as usize] = cell;
                }
                free
            })
            .unwrap_or(MAX_LEVEL) as usize;
        while files.len() <= level {
            let f = tempfile::tempfile_in(&sink.folder)?;
            files.push((BufWriter::with_capacity(1 << 18, f), 0));
        }
        p.write(&mut files[level].0)?;
        files[level].1 += 1;
    }
    files
        .into_iter()
        .map(|(w, n)| {
            let mut f = w.into_inner().map_err(|e| e.into_error())?;
            f.seek(SeekFrom::Start(0))?;
            Ok((f, n))
        })
        .collect()
}

/// A VLR's or EVLR's header: its user, record id, length and description.
fn vlr_header(user: &str, record: u16, length: u64, description: &str, extended: bool) -> Vec<u8> {
    let mut b = Vec::with_capacity(60);
    b.extend_from_slice(&0u16.to_le_bytes());
    let mut id = [0u8; 16];
    id[..user.len()].copy_from_slice(user.as_bytes());
    b.extend_from_slice(&id);
    b.extend_from_slice(&record.to_le_bytes());
    if extended {
        b.extend_from_slice(&length.to_le_bytes());
    } else {
        b.extend_from_slice(&(length as u16).to_le_bytes());
    }
    let mut d = [0u8; 32];
    d[..description.len()].copy_from_slice(description.as_bytes());
    b.extend_from_slice(&d);
    b
}

/// The COPC info VLR's payload.
fn info(cube: &Cube, hierarchy: (u64, u64), time: (f64, f64)) -> Vec<u8> {
    let half = cube.edge / 2.0;
    let mut b = Vec::with_capacity(INFO);
    for v in [
        cube.origin[0] + half,
        cube.origin[1] + half,
        cube.origin[2] + half,
        half,
        cube.edge / (1u32 << NODE_BITS) as f64,
    ] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b.extend_from_slice(&hierarchy.0.to_le_bytes());
    b.extend_from_slice(&hierarchy.1.to_le_bytes());
    b.extend_from_slice(&time.0.to_le_bytes());
    b.extend_from_slice(&time.1.to_le_bytes());
    b.resize(INFO, 0);
    b
}

/// The sizes the file's layout is made of (LAS 1.4 R15, COPC 1.0), bytes: the header, a VLR's
/// header, and the COPC info VLR's payload. The info VLR comes first after the header, as
/// COPC requires.
const LAS_HEADER: u64 = 375;
const VLR_HEADER: u64 = 54;
const INFO: usize = 160;

/// The whole file, into `out`: the header and the info VLR as placeholders, the LAZ VLR, each
/// node's chunk level by level, the hierarchy EVLR, then the header and the info VLR again
/// with what is known at the end.
fn write_file(
    sink: &CopcSink,
    spill: BufWriter<File>,
    mut out: OutputWriter,
) -> std::result::Result<OutputWriter, Fault> {
    let cube = cube(sink.min, sink.max);
    let mut sorted = Sorted::new(sink, spill, &cube)?;
    let levels = levels(sink, &mut sorted)?;
    drop(sorted);
    let (laz_vlr, points_at) = write_preamble(&mut out)?;
    let (entries, time) = write_nodes(&mut out, laz_vlr, levels, &cube)?;
    let evlr_at = out.seek(SeekFrom::End(0))?;
    let hierarchy = write_hierarchy(&mut out, &entries)?;
    let time = if sink.count == 0 { (0.0, 0.0) } else { time };
    out.seek(SeekFrom::Start(0))?;
    header(sink, points_at, evlr_at)
        .write_to(&mut out)
        .map_err(|e| std::io::Error::other(e.to_string()))?;
    out.seek(SeekFrom::Start(LAS_HEADER + VLR_HEADER))?;
    out.write_all(&info(&cube, hierarchy, time))?;
    out.seek(SeekFrom::End(0))?;
    Ok(out)
}

/// The header's and the info VLR's places (zeros, written again at the end), then the LAZ
/// VLR: its record, and where the points begin.
fn write_preamble(out: &mut OutputWriter) -> std::result::Result<(laz::LazVlr, u64), Fault> {
    let items = laz::LazItemRecordBuilder::default_for_point_format_id(6, 0)?;
    let laz_vlr = laz::LazVlrBuilder::new(items)
        .with_variable_chunk_size()
        .build();
    let mut laz_bytes = Vec::new();
    laz_vlr.write_to(&mut laz_bytes)?;
    let points_at = LAS_HEADER + VLR_HEADER + INFO as u64 + VLR_HEADER + laz_bytes.len() as u64;
    out.write_all(&[0u8; LAS_HEADER as usize])?;
    out.write_all(&vlr_header("copc", 1, INFO as u64, "COPC info VLR", false))?;
    out.write_all(&[0u8; INFO])?;
    out.write_all(&vlr_header(
        "laszip encoded",
        22204,
        laz_bytes.len() as u64,
        "lazperf variant",
        false,
    ))?;
    out.write_all(&laz_bytes)?;
    debug_assert_eq!(out.stream_position()?, points_at);
    Ok((laz_vlr, points_at))
}

/// Each node's points, level by level (each level's file in key order, so a node's points
/// are consecutive), one LAZ chunk a node; the hierarchy's entries (a root of no points for a
/// cloud of none: readers expect one), and the points' time range.
fn write_nodes(
    out: &mut OutputWriter,
    laz_vlr: laz::LazVlr,
    levels: Vec<(File, u64)>,
    cube: &Cube,
) -> std::result::Result<(Vec<Entry>, (f64, f64)), Fault> {
    let mut entries = Vec::new();
    let (mut tmin, mut tmax) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut compressor = laz::LasZipCompressor::new(out, laz_vlr)?;
    compressor.reserve_offset_to_chunk_table()?;
    let mut start = compressor.get_mut().stream_position()?;
    let mut chunk = Vec::new();
    let node_of = |r: &Rec, level: u32| r.key >> (3 * (CELL_BITS - level));
    for (level, (file, count)) in levels.into_iter().enumerate() {
        let level = level as u32;
        let mut input = BufReader::with_capacity(1 << 20, file);
        // The node being gathered: its key, its coordinates at its level, its points.
        let mut node: Option<(u64, [u32; 3], u64)> = None;
        for k in 0..=count {
            let r = if k < count {
                Some(Rec::read(&mut input)?.ok_or_else(|| {
                    std::io::Error::new(std::io::ErrorKind::UnexpectedEof, "a level file ended")
                })?)
            } else {
                None
            };
            let key = r.map(|r| node_of(&r, level));
            if let Some((_, xyz, points)) = node.filter(|n| Some(n.0) != key) {
                // That node is complete: its chunk.
                compressor.compress_many(&chunk)?;
                compressor.finish_current_chunk()?;
                let end = compressor.get_mut().stream_position()?;
                entries.push(Entry {
                    level,
                    xyz,
                    offset: start,
                    bytes: end - start,
                    points,
                });
                start = end;
                chunk.clear();
                node = None;
            }
            let Some(r) = r else { break };
            let t = f64::from_bits(r.time);
            (tmin, tmax) = (tmin.min(t), tmax.max(t));
            let n = node.get_or_insert_with(|| {
                let shift = CELL_BITS - level;
                (key.unwrap(), cube.cell(r.xyz).map(|v| v >> shift), 0)
            });
            n.2 += 1;
            r.las(&mut chunk);
        }
    }
    // The chunk table (with an empty last chunk: every node's chunk is finished above).
    compressor.done()?;
    drop(compressor);
    if entries.is_empty() {
        entries.push(Entry {
            level: 0,
            xyz: [0; 3],
            offset: 0,
            bytes: 0,
            points: 0,
        });
    }
    Ok((entries, (tmin, tmax)))
}

/// The hierarchy EVLR (one page: every node's key, chunk and count), at the end of `out`;
/// where its data begins and its length.
fn write_hierarchy(
    out: &mut OutputWriter,
    entries: &[Entry],
) -> std::result::Result<(u64, u64), Fault> {
    /// An entry's bytes: its key (level, x, y, z), offset, byte count and point count.
    const ENTRY: usize = 32;
    let hierarchy: Vec<u8> = entries
        .iter()
        .flat_map(|e| {
            let mut b = Vec::with_capacity(ENTRY);
            b.extend_from_slice(&(e.level as i32).to_le_bytes());
            for v in e.xyz {
                b.extend_from_slice(&(v as i32).to_le_bytes());
            }
            b.extend_from_slice(&e.offset.to_le_bytes());
            b.extend_from_slice(&(e.bytes as i32).to_le_bytes());
            b.extend_from_slice(&(e.points as i32).to_le_bytes());
            b
        })
        .collect();
    out.write_all(&vlr_header(
        "copc",
        1000,
        hierarchy.len() as u64,
        "EPT hierarchy",
        true,
    ))?;
    let at = out.stream_position()?;
    out.write_all(&hierarchy)?;
    Ok((at, hierarchy.len() as u64))
}

/// The LAS 1.4 header, once the counts and the box are known: a LAZ file's header
/// ([`las::header`](super::las::header)) with COPC's two VLRs before the points and its
/// hierarchy as the one EVLR after them.
fn header(sink: &CopcSink, points_at: u64, evlr_at: u64) -> las::raw::Header {
    las::raw::Header {
        offset_to_point_data: points_at as u32,
        number_of_variable_length_records: 2,
        evlr: Some(las::raw::header::Evlr {
            start_of_first_evlr: evlr_at,
            number_of_evlrs: 1,
        }),
        ..super::las::header(true, true, sink.count, sink.min, sink.max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::output::Files;
    use crate::io::output::Writes;
    use crate::sample::Point;

    /// The file of a cloud written with sorted runs of `run` points.
    fn file_of(points: &[Point], run: usize, dir: &Path) -> Vec<u8> {
        let dest = dir.join(format!("run{run}.copc.laz"));
        let target = Files::new()
            .claim_target(&dest, Writes::Seeking, "COPC")
            .unwrap();
        let out = AtomicOutput::create(target).unwrap();
        let mut sink = CopcSink::new(out, vec![]).unwrap();
        sink.run = run;
        for part in points.chunks(777) {
            let batch = Batch {
                points: part.to_vec(),
                ..Batch::default()
            };
            sink.write(&batch).unwrap();
        }
        let (_, staged) = Box::new(sink).finish().unwrap();
        crate::io::output::commit_all(staged).unwrap();
        std::fs::read(&dest).unwrap()
    }

    #[test]
    fn sorted_runs_merged_give_the_file_one_run_gives() {
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 40) as f32 / (1u64 << 24) as f32 * 20.0 - 10.0
        };
        let points: Vec<Point> = (0..20_000)
            .map(|_| Point::new(next(), next(), next() * 0.2))
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let whole = file_of(&points, RUN, dir.path());
        let merged = file_of(&points, 999, dir.path());
        assert!(whole == merged, "the merge changes the file");
        // Nothing of the runs is left beside the output.
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(left.len(), 2);
    }

    #[test]
    fn morton_interleaves_the_bits_x_lowest() {
        assert_eq!(morton([1, 0, 0]), 1);
        assert_eq!(morton([0, 1, 0]), 2);
        assert_eq!(morton([0, 0, 1]), 4);
        assert_eq!(morton([3, 0, 0]), 0b1001);
        let m = (1u32 << CELL_BITS) - 1;
        assert_eq!(morton([m, m, m]), (1u64 << (3 * CELL_BITS)) - 1);
        // Cells of one parent are consecutive: the parent is the code shifted by 3.
        assert_eq!(morton([5, 6, 7]) >> 3, morton([2, 3, 3]));
    }
}
