//! Where points go: the output formats, the options that say how to write them (and which
//! option holds for which format), the per-point fields, and the sinks that take points chunk
//! by chunk ([`Sink`]), each writing its file through [`crate::io::output`].

use std::path::{Path, PathBuf};
use std::str::FromStr;

use crate::error::{Error, Result};
use crate::io::mcap::McapOptions;
use crate::io::output::{AtomicOutput, Files, Staged, Writes};
use crate::io::source::extension;
use crate::io::{copc, e57, las, mcap, pcd, ply, split, xyz};
use crate::sample::Point;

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
        Field::NAMES[self as usize]
    }

    /// A comma-separated list of names (`range,pan`), as the command line and Python take
    /// it.
    pub fn parse_list(s: &str) -> std::result::Result<Vec<Field>, String> {
        s.split(',')
            .filter(|n| !n.trim().is_empty())
            .map(|n| n.trim().parse())
            .collect()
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
pub(crate) struct Batch {
    /// The points.
    pub(crate) points: Vec<Point>,
    /// Intensity per point, when written.
    pub(crate) intensity: Vec<f32>,
    /// Range per point, metres, when written.
    pub(crate) range: Vec<f32>,
    /// Pan angle per point, radians, when written.
    pub(crate) pan: Vec<f32>,
    /// Tilt angle per point, radians, when written.
    pub(crate) tilt: Vec<f32>,
    /// Sample index per point, when written.
    pub(crate) index: Vec<u64>,
    /// Station (input) per point, when written.
    pub(crate) station: Vec<u32>,
    /// Time per point, seconds (NaN where the input has no time column), when the sink asks
    /// for it ([`PointSink::wants_time`]).
    pub(crate) time: Vec<f64>,
    /// The key column's value per point, when the output is split by it.
    pub(crate) keys: Vec<std::sync::Arc<str>>,
}

impl Batch {
    /// Empties the fields. `points` keeps its length: the next chunk overwrites it (resizing
    /// only when the chunk size changes), which saves zeroing it each time.
    pub(crate) fn clear(&mut self) {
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
    pub(crate) fn value(&self, field: Field, i: usize) -> f64 {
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

/// What a writer does. `finish` completes the file (its temporary file, committed by the run
/// with its others); dropping a sink without `finish` removes everything it wrote.
pub(crate) trait PointSink: Send {
    /// The output's path as given (a split's: the template).
    fn path(&self) -> &Path;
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
    /// Whether the sink takes each station's points in the station's own frame, its pose
    /// apart ([`PointSink::begin_station`]): a format that records each scan with its pose.
    fn station_frame(&self) -> bool {
        false
    }
    /// The next batches are those of this station (each input is one, in order).
    fn begin_station(&mut self, station: StationMeta) -> Result<()> {
        let _ = station;
        Ok(())
    }
    /// Writes a batch (its fields are [`PointSink::fields`]).
    fn write(&mut self, batch: &Batch) -> Result<()>;
    /// The points form an organized grid, `width` points a row (the scan's fast axis) and
    /// `height` rows; formats with a place for it record it.
    fn set_grid(&mut self, width: u64, height: u64) {
        let _ = (width, height);
    }
    /// Completes the file (headers, counts): staged, to be committed with the run's others.
    fn finish(self: Box<Self>) -> Result<(SinkReport, Vec<Staged>)>;
}

/// What a format that records each scan knows of its station.
#[derive(Clone, Debug)]
pub(crate) struct StationMeta {
    /// Its input's file name.
    pub(crate) name: String,
    /// Where it stands (the rig's pose, in the seed frame).
    pub(crate) pose: crate::rig::Pose,
    /// The rig's sensor model and serial, where it names them.
    pub(crate) sensor_model: Option<String>,
    pub(crate) sensor_serial: Option<String>,
}

/// An open point cloud output ([`open_sink`]), for [`crate::convert`].
pub struct Sink(pub(crate) Box<dyn PointSink>);

impl std::fmt::Debug for Sink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Sink({:?})", self.0.fields())
    }
}

/// A sink that writes nothing: a capture watched, not recorded (its chunks observed, its raw
/// log kept).
pub(crate) struct Discard;

impl PointSink for Discard {
    fn path(&self) -> &Path {
        Path::new("")
    }
    fn fields(&self) -> &[Field] {
        &[]
    }
    fn write(&mut self, _: &Batch) -> Result<()> {
        Ok(())
    }
    fn finish(self: Box<Self>) -> Result<(SinkReport, Vec<Staged>)> {
        Ok((SinkReport::default(), Vec::new()))
    }
}

/// What a sink did besides writing the points.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub(crate) struct SinkReport {
    /// LAS intensities outside 0..65535 or with a fraction, clamped and rounded.
    pub(crate) clamped_intensity: u64,
    /// The files written, with their points.
    pub(crate) files: Vec<(PathBuf, u64)>,
    /// The grid the file records (PCD), if any.
    pub(crate) grid: Option<(u64, u64)>,
}

impl SinkReport {
    /// Adds another sink's report (split outputs).
    pub(crate) fn add(&mut self, other: SinkReport) {
        self.clamped_intensity += other.clamped_intensity;
        self.files.extend(other.files);
    }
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
    /// LAZ: the LAS points compressed (LASzip).
    Laz,
    /// Text, one point a line.
    Xyz,
    /// MCAP of ROS 2 PointCloud2 messages.
    Mcap,
    /// E57 (ASTM E2807): one scan per station, with its pose.
    E57,
    /// COPC 1.0: LAZ in octree nodes, for streaming viewers (`.copc.laz`).
    Copc,
}

impl OutputFormat {
    /// Every format.
    pub const ALL: [OutputFormat; 8] = [
        OutputFormat::Ply,
        OutputFormat::Pcd,
        OutputFormat::Las,
        OutputFormat::Laz,
        OutputFormat::Xyz,
        OutputFormat::Mcap,
        OutputFormat::E57,
        OutputFormat::Copc,
    ];

    /// The format of `path`, by its extension.
    pub fn from_path(path: &Path) -> Result<OutputFormat> {
        let copc = path
            .file_name()
            .is_some_and(|n| n.to_string_lossy().to_lowercase().ends_with(".copc.laz"));
        if copc {
            return Ok(OutputFormat::Copc);
        }
        match extension(path).as_deref() {
            Some("ply") => Ok(OutputFormat::Ply),
            Some("pcd") => Ok(OutputFormat::Pcd),
            Some("las") => Ok(OutputFormat::Las),
            Some("laz") => Ok(OutputFormat::Laz),
            Some("xyz" | "txt") => Ok(OutputFormat::Xyz),
            Some("mcap") => Ok(OutputFormat::Mcap),
            Some("e57") => Ok(OutputFormat::E57),
            other => Err(Error::write(
                path,
                WriteError::UnknownExtension {
                    ext: other.unwrap_or("").to_owned(),
                    what: "output",
                    expected: ".ply, .pcd, .las, .laz, .copc.laz, .xyz, .mcap or .e57",
                },
            )),
        }
    }

    /// The format's name for messages.
    pub fn name(self) -> &'static str {
        match self {
            OutputFormat::Ply => "PLY",
            OutputFormat::Pcd => "PCD",
            OutputFormat::Las => "LAS",
            OutputFormat::Laz => "LAZ",
            OutputFormat::Xyz => "XYZ",
            OutputFormat::Mcap => "MCAP",
            OutputFormat::E57 => "E57",
            OutputFormat::Copc => "COPC",
        }
    }

    /// Whether NaN points (invalid samples kept) can be stored.
    pub fn holds_nan(self) -> bool {
        !matches!(
            self,
            OutputFormat::Las | OutputFormat::Laz | OutputFormat::Copc
        )
    }

    /// How its writer writes the file, with these options (ASCII PLY is written front to
    /// back once its point count is known at the end: it is kept aside until then).
    pub fn writes(self, opts: &OutputOptions) -> Writes {
        match self {
            OutputFormat::Xyz => Writes::FrontToBack,
            OutputFormat::Ply if opts.ascii => Writes::FrontToBack,
            _ => Writes::Seeking,
        }
    }
}

/// An output option that holds for some formats only: given for another, it is refused
/// rather than ignored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputOption {
    /// [`OutputOptions::ascii`].
    Ascii,
    /// [`OutputOptions::las_version`].
    LasVersion,
    /// [`OutputOptions::grid`].
    Grid,
    /// [`McapOptions::topic`].
    Topic,
    /// [`McapOptions::frame_id`].
    FrameId,
    /// [`McapOptions::message_samples`].
    MessageSamples,
    /// [`McapOptions::rate`].
    Rate,
}

impl OutputOption {
    /// The option's name: the field's, Python's keyword (the command line's flag with `-`).
    pub fn name(self) -> &'static str {
        match self {
            OutputOption::Ascii => "ascii",
            OutputOption::LasVersion => "las_version",
            OutputOption::Grid => "grid",
            OutputOption::Topic => "topic",
            OutputOption::FrameId => "frame_id",
            OutputOption::MessageSamples => "message_samples",
            OutputOption::Rate => "rate",
        }
    }

    /// The one table of which option holds for which format.
    pub fn formats(self) -> &'static [OutputFormat] {
        use OutputFormat::*;
        match self {
            OutputOption::Ascii => &[Ply, Pcd, Xyz],
            OutputOption::LasVersion => &[Las, Laz],
            OutputOption::Grid => &[Pcd, Mcap],
            OutputOption::Topic
            | OutputOption::FrameId
            | OutputOption::MessageSamples
            | OutputOption::Rate => &[Mcap],
        }
    }
}

/// How to write an output, beyond its fields. Options left `None` (or `false`) take the
/// format's default; one given for a format it does not hold for is refused
/// ([`OutputOption::formats`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OutputOptions {
    /// PLY and PCD: text instead of binary little-endian.
    pub ascii: bool,
    /// A comment for the header, where the format has one.
    pub comment: String,
    /// LAS: the version (and point format) written; `None`: 1.4.
    pub las_version: Option<LasVersion>,
    /// PCD (and a one-message MCAP): an organized grid, points per row and rows (their
    /// product must be the number of points); `None`: found from the scan when invalid
    /// samples are kept as NaN points.
    pub grid: Option<(u64, u64)>,
    /// MCAP: the topic, frame id, points per message and timestamps.
    pub mcap: McapOptions,
}

impl OutputOptions {
    /// The options given (set to other than their defaults).
    pub fn given(&self) -> Vec<OutputOption> {
        let m = &self.mcap;
        [
            (self.ascii, OutputOption::Ascii),
            (self.las_version.is_some(), OutputOption::LasVersion),
            (self.grid.is_some(), OutputOption::Grid),
            (m.topic.is_some(), OutputOption::Topic),
            (m.frame_id.is_some(), OutputOption::FrameId),
            (m.message_samples.is_some(), OutputOption::MessageSamples),
            (m.rate.is_some(), OutputOption::Rate),
        ]
        .into_iter()
        .filter_map(|(given, o)| given.then_some(o))
        .collect()
    }

    /// Refuses an option given for a format it does not hold for, and a grid no file holds
    /// (a side beyond the 32-bit fields of PCD and PointCloud2, or more points than a u64).
    pub(crate) fn check(&self, format: OutputFormat) -> std::result::Result<(), WriteError> {
        if let Some((width, height)) = self.grid {
            let fits = |v: u64| v > 0 && v <= u32::MAX as u64;
            if !fits(width) || !fits(height) || width.checked_mul(height).is_none() {
                return Err(WriteError::GridTooLarge { width, height });
            }
        }
        match self
            .given()
            .into_iter()
            .find(|o| !o.formats().contains(&format))
        {
            Some(option) => Err(WriteError::NotFor {
                option: option.name(),
                format: format.name(),
                holds: option
                    .formats()
                    .iter()
                    .map(|f| f.name())
                    .collect::<Vec<_>>()
                    .join(", "),
            }),
            None => Ok(()),
        }
    }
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

/// Why an output cannot be written as asked.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WriteError {
    /// A path whose extension names no format pantilt writes.
    #[error("unknown {what} extension '{ext}': use {expected}")]
    UnknownExtension {
        /// Its extension (empty when it has none).
        ext: String,
        /// What the file was to be ("point cloud", "depth image", ...).
        what: &'static str,
        /// The extensions that work.
        expected: &'static str,
    },
    /// A per-point field the output format has no place for.
    #[error("{format} has no place for the field '{field}' (it holds {holds})")]
    FieldNotHeld {
        /// Its format's name.
        format: &'static str,
        /// The field.
        field: &'static str,
        /// The fields it can hold.
        holds: &'static str,
    },
    /// Invalid samples kept as NaN points in a format that cannot hold them.
    #[error(
        "{format} cannot hold NaN points (invalid samples kept): use .ply, .pcd, .xyz or .e57"
    )]
    NanNotHeld {
        /// Its format's name.
        format: &'static str,
    },
    /// A field asked for twice, which readers reject.
    #[error("the field '{field}' is asked for twice")]
    DuplicateField {
        /// The field.
        field: &'static str,
    },
    /// An option given for a format it does not hold for.
    #[error("the option '{option}' does not apply to {format} (it applies to {holds})")]
    NotFor {
        /// The option's name.
        option: &'static str,
        /// The output's format.
        format: &'static str,
        /// The formats it holds for.
        holds: String,
    },
    /// An output that is one of the inputs.
    #[error("it is an input of this run: writing it would destroy it")]
    IsAnInput,
    /// An output that is another output of the same run.
    #[error("it is also the output '{}' of this run: one would overwrite the other", other.display())]
    IsAnotherOutput {
        /// The other output, as given.
        other: PathBuf,
    },
    /// A FIFO or device node where the format must seek in its file.
    #[error(
        "it is {what}, and {format} is written by seeking back into its file: write a regular file"
    )]
    SpecialFile {
        /// "a FIFO" or "a device node".
        what: &'static str,
        /// The format.
        format: &'static str,
    },
    /// A folder or socket where a file is to be written.
    #[error("it is {what}, not a file")]
    NotAFile {
        /// "a folder" or "a socket".
        what: &'static str,
    },
    /// An output whose folder does not exist.
    #[error("the output folder '{}' does not exist", folder.display())]
    NoFolder {
        /// The folder.
        folder: PathBuf,
    },
    /// An output whose folder is a file (`-o scan.csv/site.toml`).
    #[error("'{}' is a file, not a folder", file.display())]
    FolderIsAFile {
        /// The file, the output folder or one above it.
        file: PathBuf,
    },
    /// A grid given for an organized cloud that does not hold its points.
    #[error("a grid of {width}x{height} does not hold the {points} points written")]
    GridMismatch {
        /// Points per row.
        width: u64,
        /// Rows.
        height: u64,
        /// Points written.
        points: u64,
    },
    /// A grid whose sides do not fit the formats' 32-bit fields.
    #[error(
        "a grid of {width}x{height} cannot be written: each side must be 1 to 4294967295 points"
    )]
    GridTooLarge {
        /// Points per row.
        width: u64,
        /// Rows.
        height: u64,
    },
    /// More distinct values of the split column than outputs pantilt keeps open.
    #[error(
        "column '{column}' has more than {max} distinct values: splitting by it would write \
         more than {max} files (the first {max} were {first})"
    )]
    TooManySplits {
        /// The column.
        column: String,
        /// The most outputs open at once.
        max: usize,
        /// The first values, for the message.
        first: String,
    },
    /// A number too large for the format's integer field.
    #[error("{what} {value} does not fit the format's {bits}-bit field")]
    Overflow {
        /// What it is ("sample index", "station").
        what: &'static str,
        /// Its value.
        value: u64,
        /// The field's width.
        bits: u32,
    },
    /// A point LAS cannot store.
    #[error(
        "the point ({}, {}, {}) cannot be stored in LAS (NaN, or farther than {limit:.0} m at \
         a 0.1 mm scale)", point[0], point[1], point[2]
    )]
    LasPoint {
        /// The point, metres.
        point: [f64; 3],
        /// The largest coordinate LAS holds at pantilt's scale, metres.
        limit: f64,
    },
    /// The LAS writer failed.
    #[error(transparent)]
    Las(::las::Error),
    /// The MCAP writer failed.
    #[error(transparent)]
    Mcap(::mcap::McapError),
    /// The E57 writer failed.
    #[error(transparent)]
    E57(::e57::Error),
    /// A frame a format's standard does not allow.
    #[error(
        "{format} is written in the {needs} frame (its standard is right-handed), not {asked}"
    )]
    FrameNotHeld {
        /// Its format's name.
        format: &'static str,
        /// The frame asked for.
        asked: &'static str,
        /// The frame it is written in.
        needs: &'static str,
    },
    /// An MCAP option or message that cannot be written.
    #[error("{0}")]
    McapOption(String),
    /// An image could not be encoded.
    #[error("cannot encode the image")]
    Encode(#[source] Box<dyn std::error::Error + Send + Sync>),
}

/// Refuses the first of `fields` a format does not hold (`held`), naming what it holds: the one
/// test of every writer with a fixed set of fields.
pub(crate) fn hold_fields(
    dest: &Path,
    format: &'static str,
    fields: &[Field],
    held: &[Field],
    holds: &'static str,
) -> Result<()> {
    match fields.iter().find(|f| !held.contains(f)) {
        Some(f) => Err(Error::write(
            dest,
            WriteError::FieldNotHeld {
                format,
                field: f.name(),
                holds,
            },
        )),
        None => Ok(()),
    }
}

/// Opens the sink for `path`, by extension, writing x, y, z and `fields`, in a run of its own
/// (for [`crate::convert`]; [`crate::convert_files`] checks its outputs against its inputs).
pub fn open_sink(path: &Path, opts: &OutputOptions, fields: &[Field]) -> Result<Sink> {
    open_in(&Files::new(), path, opts, fields).map(Sink)
}

/// Opens the sink for `path` as an output of the run whose files `files` knows.
pub(crate) fn open_in(
    files: &Files,
    path: &Path,
    opts: &OutputOptions,
    fields: &[Field],
) -> Result<Box<dyn PointSink>> {
    let format = check(path, opts, fields)?;
    let target = files.claim_target(path, format.writes(opts), format.name())?;
    sink_into(AtomicOutput::create(target)?, format, opts, fields)
}

/// What is refused before a file is made: an option the format does not take, a field
/// asked for twice. Returns the format.
pub(crate) fn check(path: &Path, opts: &OutputOptions, fields: &[Field]) -> Result<OutputFormat> {
    let format = OutputFormat::from_path(path)?;
    let refuse = |e| Err(Error::write(path, e));
    if let Some(f) = fields
        .iter()
        .enumerate()
        .find_map(|(i, f)| fields[..i].contains(f).then_some(f))
    {
        return refuse(WriteError::DuplicateField { field: f.name() });
    }
    if let Err(e) = opts.check(format) {
        return refuse(e);
    }
    Ok(format)
}

/// The sink of `format` into an output already made.
pub(crate) fn sink_into(
    out: AtomicOutput,
    format: OutputFormat,
    opts: &OutputOptions,
    fields: &[Field],
) -> Result<Box<dyn PointSink>> {
    let fields = fields.to_vec();
    Ok(match format {
        OutputFormat::Ply => Box::new(ply::PlySink::new(out, opts, fields)?),
        OutputFormat::Pcd => Box::new(pcd::PcdSink::new(out, opts, fields)?),
        OutputFormat::Las => Box::new(las::LasSink::new(out, opts, fields, false)?),
        OutputFormat::Laz => Box::new(las::LasSink::new(out, opts, fields, true)?),
        OutputFormat::Xyz => Box::new(xyz::XyzSink::new(out, opts, fields)?),
        OutputFormat::Mcap => Box::new(mcap::McapSink::new(out, opts, fields)?),
        OutputFormat::E57 => Box::new(e57::E57Sink::new(out, fields)?),
        OutputFormat::Copc => Box::new(copc::CopcSink::new(out, fields)?),
    })
}

/// The sink of a split output: one file per value of `column`, each claimed in `files` when
/// its value first appears.
pub(crate) fn open_split(
    files: &Files,
    template: &Path,
    opts: &OutputOptions,
    fields: &[Field],
    column: &str,
) -> Result<Box<dyn PointSink>> {
    let format = check(template, opts, fields)?;
    Ok(Box::new(split::SplitSink::new(
        files, template, format, opts, fields, column,
    )))
}
