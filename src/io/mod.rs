//! Reading samples and writing points and images. Sources yield raw samples chunk by chunk
//! ([`SampleSource`]); sinks take points chunk by chunk ([`PointSink`]) and write their file
//! atomically ([`atomic`]), so memory stays bounded whatever the file size and a failed run
//! leaves no file. Readers: [`raw`] records and [`text`] scans. Writers: [`ply`], [`pcd`],
//! [`las`], [`xyz`], and the PNG and TIFF encoders of depth images ([`image`]).

pub mod atomic;
pub mod image;
pub mod las;
pub mod mcap;
pub mod pcd;
pub mod ply;
pub mod raw;
pub mod split;
pub mod text;
pub mod xyz;

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::Path;
use std::str::FromStr;

use crate::error::{Error, Result};
use crate::kernel::{PackedRecords, RecordLayout};
use crate::rig::HeaderUnits;
use crate::sample::{Point, Sample};

pub use mcap::McapOptions;
pub use raw::Layout;
pub use text::Columns;

/// A chunk of samples as read, with the optional intensity column.
#[derive(Default, Debug)]
pub struct Chunk {
    /// The samples.
    pub samples: Vec<Sample>,
    /// One value per sample when the input has an intensity (or strength) field.
    pub intensity: Option<Vec<f32>>,
    /// Each sample's time, seconds, when a text input has a time column (`time`, `millis`).
    pub time: Option<Vec<f64>>,
    /// The records as read, when they are packed raw records the GPU can decode itself:
    /// uploading them costs the record's size per sample instead of 12 bytes.
    pub packed: Option<Packed>,
    /// Each sample's 1-based line, for text inputs (for messages).
    pub lines: Option<Vec<u64>>,
    /// Each sample's value of the key column ([`InputOptions::key_column`]), normalized.
    pub keys: Option<Vec<std::sync::Arc<str>>>,
    /// Each sample's 0-based record, for raw inputs whose filters leave records out.
    pub records: Option<Vec<u64>>,
}

/// Raw records as read, and where their fields lie: the first `record_len` bytes are the
/// chunk's first sample, and so on (`bytes` may run on past the last; it is reused).
#[derive(Debug, Default)]
pub struct Packed {
    /// Where the fields lie.
    pub layout: RecordLayout,
    /// The records.
    pub bytes: Vec<u8>,
}

impl Chunk {
    /// Empties the chunk, keeping its buffers.
    pub fn clear(&mut self) {
        self.samples.clear();
        if let Some(i) = &mut self.intensity {
            i.clear();
        }
        if let Some(t) = &mut self.time {
            t.clear();
        }
        if let Some(l) = &mut self.lines {
            l.clear();
        }
        if let Some(k) = &mut self.keys {
            k.clear();
        }
    }

    /// The packed records as the GPU stage takes them, when the chunk has them.
    pub fn packed_records(&self) -> Option<PackedRecords<'_>> {
        self.packed.as_ref().map(|p| PackedRecords {
            layout: &p.layout,
            bytes: &p.bytes,
        })
    }
}

/// Where samples come from: a raw binary file or a text scan, file or standard input.
pub trait SampleSource {
    /// Replaces `chunk`'s contents with up to `max` samples; 0 means the input is done.
    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<usize>;
    /// Whether chunks carry an intensity column.
    fn has_intensity(&self) -> bool;
    /// The input's name for messages (`-` for standard input).
    fn path(&self) -> &Path;
    /// Bytes consumed so far, for progress.
    fn bytes_read(&self) -> u64;
    /// Bytes per record, for raw records (to name a sample's byte offset in messages).
    fn record_len(&self) -> Option<usize> {
        None
    }
    /// The units a text header names (`Distance (cm)`).
    fn header_units(&self) -> HeaderUnits {
        HeaderUnits::default()
    }
    /// The input's columns (a text header or the names given; a raw layout's fields).
    fn columns(&self) -> Vec<String> {
        Vec::new()
    }
    /// The name of the column whose value chunks carry in `keys`, if any.
    fn key_column(&self) -> Option<String> {
        None
    }
    /// What the source saw besides samples, so far.
    fn report(&self) -> ReadReport {
        ReadReport::default()
    }
    /// The whole input's samples in place, mapped into memory, where it is a large raw file of
    /// samples as stored (f32 distance, pan, tilt; no filters) and nothing was read yet: a job
    /// that only reads the samples (a render) then copies none of them. `None` otherwise.
    fn mapped(&mut self) -> Result<Option<MappedSamples>> {
        Ok(None)
    }
}

/// A raw file's samples mapped into memory ([`SampleSource::mapped`]).
pub struct MappedSamples {
    map: memmap2::Mmap,
}

impl MappedSamples {
    /// Maps `file` (a whole number of 12-byte records, checked by the caller).
    pub(crate) fn new(file: &File) -> std::io::Result<MappedSamples> {
        // SAFETY: the map is read only. Were another process to shorten the file while it is
        // mapped, reading the lost pages would stop this one (SIGBUS); a file that grows (a
        // logger still appending) is safe, and only regular files named by the caller are
        // mapped.
        let map = unsafe { memmap2::Mmap::map(file)? };
        // The pages are read once, in order: read ahead of them.
        #[cfg(unix)]
        let _ = map.advise(memmap2::Advice::Sequential);
        Ok(MappedSamples { map })
    }

    /// The samples.
    pub fn samples(&self) -> &[Sample] {
        bytemuck::cast_slice(&self.map[..])
    }
}

/// What an input holds, when the extension does not say.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputFormat {
    /// Raw binary records (see [`Layout`]).
    Raw,
    /// Text: CSV, tab or space separated, with or without a header.
    Text,
}

impl InputFormat {
    /// The names [`InputFormat::from_str`] takes.
    pub const NAMES: [&'static str; 2] = ["raw", "text"];

    /// The format from a path's extension: `.bin` and `.raw` are raw, anything else text.
    pub fn from_path(path: &Path) -> InputFormat {
        match extension(path).as_deref() {
            Some("bin" | "raw") => InputFormat::Raw,
            _ => InputFormat::Text,
        }
    }
}

impl FromStr for InputFormat {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "raw" => Ok(InputFormat::Raw),
            "text" => Ok(InputFormat::Text),
            _ => Err(format!("'{s}' is not an input format (raw, text)")),
        }
    }
}

/// How to read an input.
#[derive(Clone, Debug, Default)]
pub struct InputOptions {
    /// Overrides the extension's choice.
    pub format: Option<InputFormat>,
    /// The raw record layout (raw inputs; default `distance:f32,pan:f32,tilt:f32`).
    pub layout: Option<Layout>,
    /// Column names for text without a header (a first line that names columns must name
    /// these).
    pub columns: Option<Columns>,
    /// Text: the field separator (`' '` for runs of blanks); `None`: detected from the first
    /// line (`,`, `;`, tab, else blanks).
    pub delimiter: Option<char>,
    /// Text: the decimal mark, `.` or `,`; `None`: `,` where the first data line shows one
    /// and commas do not separate fields.
    pub decimal: Option<char>,
    /// Text: what a bad line does (a mangled line from a serial link).
    pub bad_lines: BadLines,
    /// Keep only the rows (records) where every filter holds.
    pub filters: Vec<Filter>,
    /// A column whose value each sample carries (to split a log into runs).
    pub key_column: KeyColumn,
}

/// What a bad line does: a text line whose field count differs from the header's, or whose
/// used fields are not numbers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BadLines {
    /// Fail at the first one, naming the file, line, field and value.
    #[default]
    Fail,
    /// Skip and count them; the first [`BAD_LINE_EXAMPLES`] are kept in the report.
    Skip,
}

/// How many bad lines a report quotes.
pub const BAD_LINE_EXAMPLES: usize = 20;

/// `COLUMN=VALUE`: keep the rows whose `COLUMN` holds `VALUE`. Numbers compare as numbers
/// (`runId=21` matches `21` and `21.0`), other text as written.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Filter {
    /// The column (a header name, a `--columns` name, or a raw layout field's name).
    pub column: String,
    /// The value it must hold.
    pub value: String,
}

impl FromStr for Filter {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Filter, String> {
        match s.split_once('=') {
            Some((c, v)) if !c.trim().is_empty() => Ok(Filter {
                column: c.trim().to_owned(),
                value: v.trim().to_owned(),
            }),
            _ => Err(format!("'{s}' is not COLUMN=VALUE")),
        }
    }
}

impl Filter {
    /// The value wanted, normalized as cells are compared (numbers as numbers).
    pub fn normalized(&self) -> String {
        text::normalize(&self.value)
    }
}

/// Which column's value each sample carries.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum KeyColumn {
    /// None.
    #[default]
    None,
    /// This one (an error if the input has no such column).
    Named(String),
    /// The first column that looks like a run id (`run`, `runId`, `scan`, `pass`, `station`,
    /// `..._id`), if any: for reports.
    RunLike,
}

/// A bad line that was skipped.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BadLine {
    /// The input.
    pub path: std::path::PathBuf,
    /// The line, 1-based.
    pub line: u64,
    /// What it holds.
    pub content: String,
    /// Why it is bad.
    pub reason: String,
}

impl std::fmt::Display for BadLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}:{}: {}: {}",
            self.path.display(),
            self.line,
            self.reason,
            self.content
        )
    }
}

/// What a source saw besides its samples: lines with no sample in them.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReadReport {
    /// Bad lines skipped.
    pub bad_lines: u64,
    /// The first [`BAD_LINE_EXAMPLES`] of them.
    pub bad_line_examples: Vec<BadLine>,
    /// Lines equal to the header, skipped (the header printed again before a run).
    pub repeated_headers: u64,
    /// Lines of text before the header that name no column of a scan (a sketch's banner or
    /// prompt printed without `#`), skipped.
    pub banner_lines: u64,
    /// Rows the filters left out.
    pub unselected: u64,
}

/// The lowercase extension of a path.
pub fn extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
}

/// A reader that counts the bytes it hands out.
pub struct Counting<R> {
    inner: R,
    /// Bytes handed out so far.
    pub count: u64,
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.count += n as u64;
        Ok(n)
    }
}

/// An open input: buffered, counting the bytes read.
pub type Input = BufReader<Counting<Box<dyn Read + Send>>>;

/// Buffers and counts any reader.
pub fn input(inner: Box<dyn Read + Send>) -> Input {
    BufReader::with_capacity(1 << 20, Counting { inner, count: 0 })
}

/// The bytes of a file, or standard input for `-`, buffered and counted.
pub fn open_bytes(path: &Path) -> Result<Input> {
    let inner: Box<dyn Read + Send> = if path == Path::new("-") {
        Box::new(std::io::stdin())
    } else {
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        if file.metadata().is_ok_and(|m| m.is_dir()) {
            return Err(Error::io(
                path,
                std::io::Error::other("is a folder, not a scan file"),
            ));
        }
        Box::new(file)
    };
    Ok(input(inner))
}

/// The size of an input file, when it has one (for progress).
pub fn input_size(path: &Path) -> Option<u64> {
    (path != Path::new("-"))
        .then(|| std::fs::metadata(path).ok().map(|m| m.len()))
        .flatten()
}

/// Opens a sample source for `path` (`-`: standard input, read as text unless a format or a
/// layout is given).
pub fn open_source(path: &Path, opts: &InputOptions) -> Result<Box<dyn SampleSource + Send>> {
    source_from(open_bytes(path)?, path, opts)
}

/// A sample source over already open bytes; `path` names it in messages and picks the format
/// by extension as [`open_source`] does.
pub fn source_from(
    bytes: Input,
    path: &Path,
    opts: &InputOptions,
) -> Result<Box<dyn SampleSource + Send>> {
    let format = opts.format.unwrap_or(if opts.layout.is_some() {
        InputFormat::Raw
    } else if path == Path::new("-") {
        InputFormat::Text
    } else {
        InputFormat::from_path(path)
    });
    Ok(match format {
        InputFormat::Raw => Box::new(raw::RawSource::new(bytes, path.to_owned(), opts)?),
        InputFormat::Text => Box::new(text::TextSource::new(bytes, path.to_owned(), opts)?),
    })
}

/// A per-point field beyond x, y, z.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Field {
    /// The input's intensity or strength value.
    Intensity,
    /// The measured distance, metres.
    Range,
    /// The pan angle α, radians.
    Pan,
    /// The tilt angle β, radians.
    Tilt,
    /// The sample's 0-based position in its input.
    Index,
    /// The input's 0-based position among the inputs of a merged cloud.
    Station,
}

impl Field {
    /// Every field, in the order of [`Field::NAMES`].
    pub const ALL: [Field; 6] = [
        Field::Intensity,
        Field::Range,
        Field::Pan,
        Field::Tilt,
        Field::Index,
        Field::Station,
    ];
    /// The names [`Field::from_str`] takes.
    pub const NAMES: [&'static str; 6] = ["intensity", "range", "pan", "tilt", "index", "station"];

    /// Whether the field holds whole numbers (written as unsigned integers).
    pub fn is_integer(self) -> bool {
        matches!(self, Field::Index | Field::Station)
    }

    /// The field's name in files and on the command line.
    pub fn name(self) -> &'static str {
        Field::NAMES[Field::ALL.iter().position(|&f| f == self).unwrap()]
    }
}

impl FromStr for Field {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Field::NAMES
            .iter()
            .position(|&n| n == s)
            .map(|i| Field::ALL[i])
            .ok_or_else(|| format!("'{s}' is not a field ({})", Field::NAMES.join(", ")))
    }
}

impl std::fmt::Display for Field {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Points to write, with the fields the sink was opened with, all the same length.
#[derive(Debug, Default)]
pub struct Batch {
    /// The points.
    pub points: Vec<Point>,
    /// Intensity per point, when written.
    pub intensity: Vec<f32>,
    /// Range per point, metres, when written.
    pub range: Vec<f32>,
    /// Pan angle per point, radians, when written.
    pub pan: Vec<f32>,
    /// Tilt angle per point, radians, when written.
    pub tilt: Vec<f32>,
    /// Sample index per point, when written.
    pub index: Vec<u64>,
    /// Station (input) per point, when written.
    pub station: Vec<u32>,
    /// Time per point, seconds (NaN where the input has no time column), when the sink asks
    /// for it ([`PointSink::wants_time`]).
    pub time: Vec<f64>,
    /// The key column's value per point, when the output is split by it.
    pub keys: Vec<std::sync::Arc<str>>,
}

impl Batch {
    /// Empties the fields. `points` keeps its length: the next chunk overwrites it (resizing
    /// only when the chunk size changes), which saves zeroing it each time.
    pub fn clear(&mut self) {
        self.intensity.clear();
        self.range.clear();
        self.pan.clear();
        self.tilt.clear();
        self.index.clear();
        self.station.clear();
        self.time.clear();
        self.keys.clear();
    }

    /// The value of a scalar field at `i`, as f64.
    pub fn value(&self, field: Field, i: usize) -> f64 {
        match field {
            Field::Intensity => self.intensity[i] as f64,
            Field::Range => self.range[i] as f64,
            Field::Pan => self.pan[i] as f64,
            Field::Tilt => self.tilt[i] as f64,
            Field::Index => self.index[i] as f64,
            Field::Station => self.station[i] as f64,
        }
    }
}

/// Where points go. `finish` makes the file appear; dropping a sink without `finish` removes
/// everything it wrote.
pub trait PointSink: Send {
    /// The fields each point carries besides x, y, z: what the conversion fills in.
    fn fields(&self) -> &[Field];
    /// The fields the conversion must fill in each batch: those written, and any the sink
    /// needs for itself (an MCAP file starts a message at each input and sample window).
    fn fills(&self) -> Vec<Field> {
        self.fields().to_vec()
    }
    /// Whether the sink wants each point's time (`Batch::time`): MCAP stamps its messages.
    fn wants_time(&self) -> bool {
        false
    }
    /// Whether the sink splits points by their key (`Batch::keys` must be filled).
    fn splits(&self) -> bool {
        false
    }
    /// Writes a batch (its fields are [`PointSink::fields`]).
    fn write(&mut self, batch: &Batch) -> Result<()>;
    /// The points form an organized grid, `width` points a row (the scan's fast axis) and
    /// `height` rows; formats with a place for it record it.
    fn set_grid(&mut self, width: u64, height: u64) {
        let _ = (width, height);
    }
    /// Completes the file (headers, counts) and moves it into place.
    fn finish(self: Box<Self>) -> Result<SinkReport>;
}

/// What a sink did besides writing the points.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SinkReport {
    /// LAS intensities outside 0..65535 or with a fraction, clamped and rounded.
    pub clamped_intensity: u64,
    /// The files written, with their points.
    pub files: Vec<(std::path::PathBuf, u64)>,
    /// The grid the file records (PCD), if any.
    pub grid: Option<(u64, u64)>,
}

/// An output format, chosen by the extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputFormat {
    /// PLY, binary or ASCII.
    Ply,
    /// PCD v0.7, binary.
    Pcd,
    /// LAS 1.4, point format 6.
    Las,
    /// Text, one point a line.
    Xyz,
    /// MCAP of ROS 2 PointCloud2 messages.
    Mcap,
}

impl OutputFormat {
    /// The format of `path`, by its extension.
    pub fn from_path(path: &Path) -> Result<OutputFormat> {
        match extension(path).as_deref() {
            Some("ply") => Ok(OutputFormat::Ply),
            Some("pcd") => Ok(OutputFormat::Pcd),
            Some("las") => Ok(OutputFormat::Las),
            Some("xyz" | "txt") => Ok(OutputFormat::Xyz),
            Some("mcap") => Ok(OutputFormat::Mcap),
            other => Err(Error::UnknownExtension {
                path: path.to_owned(),
                ext: other.unwrap_or("").to_owned(),
                what: "output",
                expected: ".ply, .pcd, .las, .xyz or .mcap",
            }),
        }
    }

    /// The format's name for messages.
    pub fn name(self) -> &'static str {
        match self {
            OutputFormat::Ply => "PLY",
            OutputFormat::Pcd => "PCD",
            OutputFormat::Las => "LAS",
            OutputFormat::Xyz => "XYZ",
            OutputFormat::Mcap => "MCAP",
        }
    }

    /// Whether NaN points (invalid samples kept) can be stored.
    pub fn holds_nan(self) -> bool {
        !matches!(self, OutputFormat::Las)
    }
}

/// How to write an output, beyond its fields.
#[derive(Clone, Debug, Default)]
pub struct OutputOptions {
    /// PLY and PCD: text instead of binary little-endian (LAS has no text form).
    pub ascii: bool,
    /// A comment for the header, where the format has one.
    pub comment: String,
    /// LAS: the version (and point format) written.
    pub las_version: LasVersion,
    /// PCD: an organized grid, points per row and rows (their product must be the number of
    /// points); `None`: found from the scan when invalid samples are kept as NaN points.
    pub grid: Option<(u64, u64)>,
    /// MCAP: the topic, frame id, points per message and timestamps.
    pub mcap: McapOptions,
}

/// The LAS version written.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LasVersion {
    /// LAS 1.2, point format 1 (intensity, GPS time), for viewers that read only 1.2.
    V1_2,
    /// LAS 1.4, point format 6.
    #[default]
    V1_4,
}

impl LasVersion {
    /// The names [`LasVersion::from_str`] takes.
    pub const NAMES: [&'static str; 2] = ["1.2", "1.4"];
}

impl FromStr for LasVersion {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "1.2" => Ok(LasVersion::V1_2),
            "1.4" => Ok(LasVersion::V1_4),
            _ => Err(format!(
                "'{s}' is not a LAS version pantilt writes (1.2, 1.4)"
            )),
        }
    }
}

/// Opens the sink for `path`, by extension, writing x, y, z and `fields`.
pub fn open_sink(
    path: &Path,
    opts: &OutputOptions,
    fields: &[Field],
) -> Result<Box<dyn PointSink>> {
    check_fields(path, opts, fields)?;
    sink_into(atomic::AtomicOutput::create(path)?, opts, fields)
}

/// What is refused before a file is made: a field asked for twice, text LAS.
fn check_fields(path: &Path, opts: &OutputOptions, fields: &[Field]) -> Result<()> {
    if let Some(f) = fields
        .iter()
        .enumerate()
        .find_map(|(i, f)| fields[..i].contains(f).then_some(f))
    {
        return Err(Error::DuplicateField { field: f.name() });
    }
    if opts.ascii && OutputFormat::from_path(path)? == OutputFormat::Las {
        return Err(Error::NoTextForm {
            path: path.to_owned(),
            format: "LAS",
        });
    }
    Ok(())
}

/// The sink for an atomic output already made, by its destination's extension.
pub fn sink_into(
    out: atomic::AtomicOutput,
    opts: &OutputOptions,
    fields: &[Field],
) -> Result<Box<dyn PointSink>> {
    let path = out.dest().to_owned();
    check_fields(&path, opts, fields)?;
    let fields = fields.to_vec();
    Ok(match OutputFormat::from_path(&path)? {
        OutputFormat::Ply => Box::new(ply::PlySink::new(out, opts, fields)?),
        OutputFormat::Pcd => Box::new(pcd::PcdSink::new(out, opts, fields)?),
        OutputFormat::Las => Box::new(las::LasSink::new(out, opts, fields)?),
        OutputFormat::Xyz => Box::new(xyz::XyzSink::new(out, opts, fields)?),
        OutputFormat::Mcap => Box::new(mcap::McapSink::new(out, opts, fields)?),
    })
}

/// Appends point `i` of `batch` as packed little-endian binary: x, y, z as f32, then each
/// field (f32, or u32 for the index) — the record of both binary PLY and binary PCD.
pub(crate) fn push_binary(
    buf: &mut Vec<u8>,
    batch: &Batch,
    i: usize,
    fields: &[Field],
) -> Result<()> {
    let p = batch.points[i];
    for v in [p.x, p.y, p.z] {
        buf.extend_from_slice(&v.to_le_bytes());
    }
    for &f in fields {
        match f {
            Field::Index => {
                let index = batch.index[i];
                let idx = u32::try_from(index).map_err(|_| Error::IndexOverflow { index })?;
                buf.extend_from_slice(&idx.to_le_bytes());
            }
            Field::Station => buf.extend_from_slice(&batch.station[i].to_le_bytes()),
            _ => buf.extend_from_slice(&(batch.value(f, i) as f32).to_le_bytes()),
        }
    }
    Ok(())
}

/// Writes `batch` as packed binary records ([`push_binary`]) to `out`, through `buf`. With no
/// fields, x, y, z as f32 is exactly the points' memory, written with no copy.
pub(crate) fn write_binary(
    out: &mut atomic::AtomicOutput,
    buf: &mut Vec<u8>,
    batch: &Batch,
    fields: &[Field],
) -> Result<()> {
    use std::io::Write;
    let bytes: &[u8] = if fields.is_empty() && cfg!(target_endian = "little") {
        bytemuck::cast_slice(&batch.points)
    } else {
        buf.clear();
        for i in 0..batch.points.len() {
            push_binary(buf, batch, i, fields)?;
        }
        buf
    };
    out.file.write_all(bytes).map_err(|e| out.err(e))
}

/// Writes `batch` as text lines ([`push_text`]) to `out`, through `buf`.
pub(crate) fn write_text(
    out: &mut atomic::AtomicOutput,
    buf: &mut Vec<u8>,
    batch: &Batch,
    fields: &[Field],
) -> Result<()> {
    use std::io::Write;
    buf.clear();
    for i in 0..batch.points.len() {
        push_text(buf, batch, i, fields);
    }
    out.file.write_all(buf).map_err(|e| out.err(e))
}

/// Appends point `i` of `batch` as a text line: `x y z [fields]`, each float in the shortest
/// form that reads back to the same f32.
pub(crate) fn push_text(buf: &mut Vec<u8>, batch: &Batch, i: usize, fields: &[Field]) {
    use std::io::Write;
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
