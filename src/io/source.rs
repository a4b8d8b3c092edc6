//! Where samples come from: a raw file, a text scan or serial log, standard input, or samples
//! already in memory, read chunk by chunk ([`Source`]), with the options that say how to read
//! them ([`InputOptions`]) and what the reader saw besides samples ([`ReadReport`]).

use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::io::raw::{Layout, RawSource};
use crate::io::text::{ColumnName, Columns, TextSource};
use crate::kernel::{PackedRecords, RecordLayout};
use crate::rig::HeaderUnits;
use crate::rig::Rig;
use crate::sample::{Place, Sample, Sweep, SweepTracker};
use crate::schedule::{Schedule, ScheduleError};

/// A chunk of samples as read, with the columns that came with them.
#[derive(Default, Debug)]
pub struct Chunk {
    /// The samples.
    pub samples: Vec<Sample>,
    /// One value per sample when the input has an intensity (or strength) field.
    pub intensity: Option<Vec<f32>>,
    /// Each sample's time, seconds, when a text input has a time column (`time`, `millis`).
    pub time: Option<Vec<f64>>,
    /// Each sample's 1-based line, for text inputs (for messages).
    pub lines: Option<Vec<u64>>,
    /// The records as read, when they are packed raw records the GPU can decode itself:
    /// uploading them costs the record's size per sample instead of 12 bytes.
    pub(crate) packed: Option<Packed>,
    /// Each sample's value of the key column ([`InputOptions::key_column`]), normalized.
    pub(crate) keys: Option<Vec<Arc<str>>>,
    /// Each sample's 0-based record, for raw inputs whose filters leave records out.
    pub(crate) records: Option<Vec<u64>>,
    /// Each sample's sweep (which way each servo last moved, over every row of the input,
    /// filtered ones too), when the options ask for them ([`InputOptions::sweeps`]).
    pub(crate) sweeps: Option<Vec<Sweep>>,
}

/// Raw records as read, and where their fields lie: the first `record_len` bytes are the
/// chunk's first sample, and so on (`bytes` may run on past the last; it is reused).
#[derive(Debug, Default)]
pub(crate) struct Packed {
    /// Where the fields lie.
    pub(crate) layout: RecordLayout,
    /// The records.
    pub(crate) bytes: Vec<u8>,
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
        if let Some(s) = &mut self.sweeps {
            s.clear();
        }
    }

    /// The chunk's sweeps, when it has them.
    pub(crate) fn sweeps(&self) -> Option<&[Sweep]> {
        self.sweeps.as_deref()
    }

    /// The packed records as the GPU stage takes them, when the chunk has them.
    pub(crate) fn packed_records(&self) -> Option<PackedRecords<'_>> {
        self.packed.as_ref().map(|p| PackedRecords {
            layout: &p.layout,
            bytes: &p.bytes,
        })
    }
}

/// What a reader does: raw records, text, samples in memory.
pub(crate) trait SampleSource {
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
    /// Makes chunks carry each sample's sweep from now on (sources made without
    /// [`InputOptions::sweeps`]).
    fn track_sweeps(&mut self) {}
    /// The whole input's samples in place, mapped into memory, where it is a large raw file of
    /// samples as stored (f32 distance, pan, tilt; no filters) and nothing was read yet: a job
    /// that only reads the samples (a render) then copies none of them. `None` otherwise.
    fn mapped(&mut self) -> Result<Option<MappedSamples>> {
        Ok(None)
    }
}

/// An open input, read chunk by chunk: a raw file, a text scan or serial log, standard input,
/// or samples already in memory. Every job takes one ([`crate::convert`], [`crate::render`],
/// [`crate::scan_info`], [`crate::calibrate_source`]).
pub struct Source(pub(crate) Box<dyn SampleSource + Send>);

impl std::fmt::Debug for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Source({})", self.0.path().display())
    }
}

impl Source {
    /// Opens `path` (`-`: standard input, read as text unless a format or a layout is
    /// given); the extension picks raw or text unless `opts.format` says.
    pub fn open(path: &Path, opts: &InputOptions) -> Result<Source> {
        // A ROS 2 recording (an MCAP file or a bag folder), unless told how to read it.
        if opts.format.is_none() && opts.layout.is_none() && crate::io::ros2::is_recording(path) {
            return crate::io::ros2::open(path, opts);
        }
        Source::from_bytes(open_bytes(path)?, path, opts)
    }

    /// [`Source::open`] as `rig` has it read ([`InputOptions::for_rig`]).
    pub fn open_for(path: &Path, opts: &InputOptions, rig: &Rig) -> Result<Source> {
        Source::open(path, &opts.for_rig(rig))
    }

    /// Reads any byte stream as a file of that name would be read (`name` picks raw or text
    /// by its extension, and names the input in messages).
    pub fn from_reader(
        reader: impl Read + Send + 'static,
        name: &Path,
        opts: &InputOptions,
    ) -> Result<Source> {
        Source::from_bytes(input(Box::new(reader)), name, opts)
    }

    /// Samples already in memory (an array a binding was given), shared, not copied; `name`
    /// names them in messages. They are one capture, in order (for servo backlash).
    pub fn from_samples(samples: Arc<[Sample]>, name: &Path) -> Source {
        Source(Box::new(MemorySource {
            samples,
            at: 0,
            path: name.to_owned(),
            sweeps: None,
        }))
    }

    /// Asks for each sample's sweep (see [`InputOptions::sweeps`]), for a source already open
    /// (samples in memory).
    pub(crate) fn with_sweeps(mut self) -> Source {
        self.0.track_sweeps();
        self
    }

    fn from_bytes(mut bytes: Input, path: &Path, opts: &InputOptions) -> Result<Source> {
        // A file of another kind, unless the user said how to read it: its first bytes, read
        // into the buffer and left there for the reader.
        if opts.format.is_none() && opts.layout.is_none() {
            let head = bytes.fill_buf().map_err(|e| Error::io(path, e))?;
            if let Some(k) = crate::io::kind::sniff(head) {
                return Err(Error::NotAScan {
                    path: path.to_owned(),
                    kind: k.kind,
                    advice: k.advice,
                });
            }
        }
        let format = opts.resolved_format(path);
        if let Some(schedule) = &opts.schedule {
            schedule.check().map_err(|e| Error::Schedule {
                path: path.to_owned(),
                source: e,
            })?;
            if format == InputFormat::Raw {
                return Err(Error::Schedule {
                    path: path.to_owned(),
                    source: ScheduleError::NotText,
                });
            }
        }
        Ok(Source(match format {
            InputFormat::Raw => Box::new(RawSource::new(bytes, path.to_owned(), opts)?),
            InputFormat::Text => Box::new(TextSource::new(bytes, path.to_owned(), opts)?),
        }))
    }

    /// Replaces `chunk`'s contents with up to `max` samples; 0 means the input is done.
    pub fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<usize> {
        self.0.read_chunk(chunk, max)
    }

    /// The input's name for messages.
    pub fn path(&self) -> &Path {
        self.0.path()
    }

    /// The input's columns (a text header or the names given; a raw layout's fields).
    pub fn columns(&self) -> Vec<String> {
        self.0.columns()
    }

    /// The units a text header names.
    pub fn header_units(&self) -> HeaderUnits {
        self.0.header_units()
    }

    /// What the reader saw besides samples so far: bad lines, repeated headers, banners,
    /// rows left out by the filters.
    pub fn report(&self) -> ReadReport {
        self.0.report()
    }
}

/// Samples in memory, handed out chunk by chunk.
struct MemorySource {
    samples: Arc<[Sample]>,
    at: usize,
    path: PathBuf,
    /// Follows the sweeps, when they are asked for.
    sweeps: Option<SweepTracker>,
}

impl SampleSource for MemorySource {
    fn track_sweeps(&mut self) {
        self.sweeps.get_or_insert_with(SweepTracker::default);
    }
    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<usize> {
        chunk.clear();
        let end = (self.at + max).min(self.samples.len());
        chunk.samples.extend_from_slice(&self.samples[self.at..end]);
        self.at = end;
        if let Some(tracker) = &mut self.sweeps {
            let mut sweeps = chunk.sweeps.take().unwrap_or_default();
            sweeps.extend(chunk.samples.iter().map(|s| tracker.next(s.pan, s.tilt)));
            chunk.sweeps = Some(sweeps);
        }
        Ok(chunk.samples.len())
    }
    fn has_intensity(&self) -> bool {
        false
    }
    fn path(&self) -> &Path {
        &self.path
    }
    fn bytes_read(&self) -> u64 {
        (self.at * std::mem::size_of::<Sample>()) as u64
    }
}

/// A raw file's samples mapped into memory ([`SampleSource::mapped`]).
pub(crate) struct MappedSamples {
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
    pub(crate) fn samples(&self) -> &[Sample] {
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

    /// Its name.
    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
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
#[derive(Clone, Debug, Default, PartialEq)]
pub struct InputOptions {
    /// Overrides the extension's choice.
    pub format: Option<InputFormat>,
    /// The raw record layout (raw inputs; default `distance:f32,pan:f32,tilt:f32`).
    pub layout: Option<Layout>,
    /// Column names for text without a header (a first line that names columns must name
    /// these).
    pub columns: Option<Columns>,
    /// Text: the header's columns that hold the distance, the angles, the intensity or the
    /// time where the owner named them their own way (`pan=Rotation`); every one must be there.
    pub column_names: Vec<ColumnName>,
    /// Text: the angles of a log that prints none (the distance alone, one reading a line),
    /// from the grid the firmware steps through; a rig file's `[schedule]` where not given.
    pub schedule: Option<Schedule>,
    /// Text: the field separator (`' '` for runs of blanks); `None`: detected from the first
    /// line (`,`, `;`, tab, else blanks). See [`crate::parse_text_char`].
    pub delimiter: Option<char>,
    /// Text: the decimal mark, `.` or `,`; `None`: `,` where the first data line shows one
    /// and commas do not separate fields.
    pub decimal: Option<char>,
    /// What a bad line does (a mangled line from a serial link).
    pub bad_lines: BadLines,
    /// Keep only the rows (records) where every filter holds.
    pub filters: Vec<Filter>,
    /// A column whose value each sample carries (to split a log into runs).
    pub key_column: KeyColumn,
    /// Each sample also carries its sweep, which way each servo last moved (what servo
    /// backlash depends on): the jobs ask for it where the rig has backlash.
    pub sweeps: bool,
    /// A ROS 2 recording: the `sensor_msgs/msg/LaserScan` topic (where it has several).
    pub topic: Option<String>,
    /// A ROS 2 recording: the JointState joint whose position is the pan (where several).
    pub joint: Option<String>,
}

impl InputOptions {
    /// These options as `rig` has its scans read: its `[schedule]` gives the angles of a log
    /// that prints none, unless these have a schedule of their own, and its `[columns]` name
    /// the columns `column_names` do not.
    pub fn for_rig(&self, rig: &Rig) -> InputOptions {
        let mut opts = self.clone();
        if opts.schedule.is_none() {
            opts.schedule = rig.schedule;
        }
        for c in rig.columns.iter().flat_map(|c| c.to_list()) {
            if !opts.column_names.iter().any(|given| given.role == c.role) {
                opts.column_names.push(c);
            }
        }
        opts
    }

    /// How an input named `path` is read: as [`InputOptions::format`] says, else raw where a
    /// layout is given, else as the extension says (standard input: text).
    pub fn resolved_format(&self, path: &Path) -> InputFormat {
        self.format.unwrap_or(if self.layout.is_some() {
            InputFormat::Raw
        } else if path == Path::new("-") {
            InputFormat::Text
        } else {
            InputFormat::from_path(path)
        })
    }
}

/// What a bad line does: a text line whose field count differs from the header's, or whose
/// used fields are not numbers (a line the serial link mangled), or a raw record whose value
/// is beyond a 32-bit float.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BadLines {
    /// Fail at the first one, naming the file, line, field and value.
    #[default]
    Fail,
    /// Skip and count them, and keep the first [`BAD_LINE_EXAMPLES`] in the report for the
    /// caller to show (the library prints nothing; the command line and Python warn).
    Warn,
    /// Skip and count them.
    Skip,
}

impl BadLines {
    /// The names [`BadLines::from_str`] takes: the command line's `--on-bad-line` and
    /// Python's `on_bad_line`.
    pub const NAMES: [&'static str; 3] = ["error", "warn", "skip"];

    /// Its name.
    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }
}

impl FromStr for BadLines {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "error" => Ok(BadLines::Fail),
            "warn" => Ok(BadLines::Warn),
            "skip" => Ok(BadLines::Skip),
            _ => Err(format!(
                "'{s}' is not what a bad line does ({})",
                Self::NAMES.join(", ")
            )),
        }
    }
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

impl std::fmt::Display for Filter {
    /// `COLUMN=VALUE` (what [`Filter::from_str`] reads back).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}={}", self.column, self.value)
    }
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
    pub(crate) fn normalized(&self) -> String {
        crate::io::text::normalize(&self.value)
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

/// A bad line (or raw record) that was skipped.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BadLine {
    /// The input.
    pub path: PathBuf,
    /// Where it is: its line, or a raw record's first byte.
    pub place: Place,
    /// What it holds (its first 200 characters).
    pub content: String,
    /// Why it is bad.
    pub reason: String,
}

impl std::fmt::Display for BadLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let at = match self.place {
            Place::Line(l) => format!("{l}"),
            other => other.to_string(),
        };
        write!(f, "{}:{at}: {}", self.path.display(), self.reason)?;
        if !self.content.is_empty() {
            write!(f, ": {}", self.content)?;
        }
        Ok(())
    }
}

/// What a source saw besides its samples: lines with no sample in them.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReadReport {
    /// Bad lines (and raw records) skipped.
    pub bad_lines: u64,
    /// The first [`BAD_LINE_EXAMPLES`] of them.
    pub bad_line_examples: Vec<BadLine>,
    /// The last of them (a live view shows it).
    pub last_bad_line: Option<BadLine>,
    /// Lines equal to the header, skipped (the header printed again before a run).
    pub repeated_headers: u64,
    /// Lines of text before the header that name no column of a scan (a sketch's banner or
    /// prompt printed without `#`), skipped.
    pub banner_lines: u64,
    /// Rows the filters left out.
    pub unselected: u64,
}

/// The lowercase extension of a path.
pub(crate) fn extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
}

/// A reader that counts the bytes it hands out.
pub(crate) struct Counting<R> {
    inner: R,
    /// Bytes handed out so far.
    pub(crate) count: u64,
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.count += n as u64;
        Ok(n)
    }
}

/// An open input: buffered, counting the bytes read.
pub(crate) type Input = BufReader<Counting<Box<dyn Read + Send>>>;

/// Buffers and counts any reader.
pub(crate) fn input(inner: Box<dyn Read + Send>) -> Input {
    BufReader::with_capacity(1 << 20, Counting { inner, count: 0 })
}

/// The bytes of a file, or standard input for `-`, buffered and counted.
fn open_bytes(path: &Path) -> Result<Input> {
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
        .then(|| std::fs::metadata(path).ok().filter(|m| m.is_file()))
        .flatten()
        .map(|m| m.len())
}

/// Opens a sample source for `path`: [`Source::open`].
pub fn open_source(path: &Path, opts: &InputOptions) -> Result<Source> {
    Source::open(path, opts)
}
