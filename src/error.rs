//! The library's one error type. Every variant says what went wrong and where — the file, the
//! line or byte, the value — with the underlying cause as its [`source`](std::error::Error::source),
//! so that printing the chain ([`Error::chain`], or `{:#}` with an error-reporting crate) shows
//! each cause once.

use std::path::PathBuf;

use crate::kernel::Invalid;
use crate::sample::Sample;

/// Everything that can go wrong in pantilt's library.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An I/O error on a named file (`-`: standard input or output).
    #[error("{}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },

    /// A rig file that cannot be used.
    #[error("rig file '{}'", path.display())]
    RigFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        #[source]
        source: RigError,
    },

    /// A rig (made in code) whose values cannot be used.
    #[error(transparent)]
    Rig(#[from] RigError),

    /// A line of a text scan that cannot be read. `line` is 1-based and counts every line.
    #[error("{}:{line}", path.display())]
    Text {
        /// The scan.
        path: PathBuf,
        /// The line, 1-based.
        line: u64,
        /// What is wrong with it.
        #[source]
        source: TextError,
    },

    /// A raw file whose length is not a whole number of records.
    #[error(
        "{}: {stray} stray byte(s) at byte {offset}: the file is not a whole number of \
         {record_len}-byte records ({records} whole records before them)", path.display()
    )]
    StrayBytes {
        /// The file.
        path: PathBuf,
        /// Where the partial record starts.
        offset: u64,
        /// Its length.
        stray: usize,
        /// Bytes per record.
        record_len: usize,
        /// Whole records before it.
        records: u64,
    },

    /// A raw record layout that cannot be used.
    #[error("layout '{spec}': {message}")]
    Layout {
        /// The layout as written.
        spec: String,
        /// What is wrong with it.
        message: String,
    },

    /// An invalid sample where the policy is to fail on the first one.
    #[error(
        "{}: {place}: the sample is invalid ({reason}): distance {}, pan {}, tilt {}",
        path.display(), sample.distance, sample.pan, sample.tilt
    )]
    InvalidSample {
        /// The input.
        path: PathBuf,
        /// Where the sample is in it.
        place: Place,
        /// Why it is invalid.
        reason: Invalid,
        /// The raw sample.
        sample: Sample,
    },

    /// No GPU adapter was found, or none that was asked for.
    #[error("no GPU adapter {wanted} (adapters seen: {seen})")]
    NoAdapter {
        /// What was looked for.
        wanted: String,
        /// The adapters there are, or "none".
        seen: String,
    },

    /// The GPU device could not be opened.
    #[error("{adapter}: cannot open the device")]
    OpenDevice {
        /// The adapter.
        adapter: String,
        /// wgpu's reason.
        #[source]
        source: wgpu::RequestDeviceError,
    },

    /// The GPU failed while working (device lost, out of memory, validation, a hang).
    #[error("GPU error on {adapter}: {message}")]
    Gpu {
        /// The adapter.
        adapter: String,
        /// What the driver or wgpu reported.
        message: String,
    },

    /// A camera that cannot render.
    #[error(transparent)]
    Camera(#[from] CameraError),

    /// A path whose extension names no format pantilt writes.
    #[error("'{}': unknown {what} extension '{ext}': use {expected}", path.display())]
    UnknownExtension {
        /// The path.
        path: PathBuf,
        /// Its extension (empty when it has none).
        ext: String,
        /// What the file was to be ("output", "depth image", ...).
        what: &'static str,
        /// The extensions that work.
        expected: &'static str,
    },

    /// A per-point field the output format has no place for.
    #[error("'{}': {format} has no place for the field '{field}' (it holds {holds})", path.display())]
    FieldNotHeld {
        /// The output.
        path: PathBuf,
        /// Its format's name.
        format: &'static str,
        /// The field.
        field: &'static str,
        /// The fields it can hold.
        holds: &'static str,
    },

    /// Invalid samples kept as NaN points in a format that cannot hold them.
    #[error("'{}': {format} cannot hold NaN points (invalid samples kept): use .ply, .pcd or .xyz", path.display())]
    NanNotHeld {
        /// The output.
        path: PathBuf,
        /// Its format's name.
        format: &'static str,
    },

    /// A field asked for twice, which readers reject.
    #[error("the field '{field}' is asked for twice")]
    DuplicateField {
        /// The field.
        field: &'static str,
    },

    /// A text form asked of a format that has none.
    #[error("'{}': {format} has no text form", path.display())]
    NoTextForm {
        /// The output.
        path: PathBuf,
        /// Its format's name.
        format: &'static str,
    },

    /// An output that is one of the inputs.
    #[error("'{}' is an input of this run: writing it would destroy it", path.display())]
    OutputIsInput {
        /// The file.
        path: PathBuf,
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

    /// An output split by a column, of an input that does not carry it.
    #[error("{}: the input has no column to split by", path.display())]
    NoSplitColumn {
        /// The input.
        path: PathBuf,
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

    /// A rig that cannot be used for an input (its header names a unit the rig contradicts).
    #[error("{}", path.display())]
    RigForInput {
        /// The input.
        path: PathBuf,
        /// What is wrong.
        #[source]
        source: RigError,
    },

    /// An intensity field asked of an input that has none.
    #[error("{}: the input has no intensity (or strength) column to write", path.display())]
    NoIntensity {
        /// The input.
        path: PathBuf,
    },

    /// A sample index too large for the format's 32-bit index field.
    #[error("sample index {index} does not fit the 32-bit index field")]
    IndexOverflow {
        /// The index.
        index: u64,
    },

    /// A point LAS cannot store.
    #[error(
        "'{}': the point ({}, {}, {}) cannot be stored in LAS (NaN, or farther than {limit:.0} m at \
         a 0.1 mm scale)", path.display(), point[0], point[1], point[2]
    )]
    LasPoint {
        /// The output.
        path: PathBuf,
        /// The point, metres.
        point: [f64; 3],
        /// The largest coordinate LAS holds at pantilt's scale, metres.
        limit: f64,
    },

    /// The LAS writer failed.
    #[error("'{}'", path.display())]
    Las {
        /// The output.
        path: PathBuf,
        /// The las crate's error.
        #[source]
        source: las::Error,
    },

    /// The MCAP writer failed.
    #[error("'{}'", path.display())]
    Mcap {
        /// The output.
        path: PathBuf,
        /// The mcap crate's error.
        #[source]
        source: mcap::McapError,
    },

    /// An MCAP option that cannot be written.
    #[error("'{}': {what}", path.display())]
    McapOption {
        /// The output.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },

    /// An image could not be encoded.
    #[error("'{}': cannot encode the image", path.display())]
    Encode {
        /// The output.
        path: PathBuf,
        /// The encoder's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },

    /// A range image that cannot be made.
    #[error(transparent)]
    RangeImage(#[from] RangeImageError),

    /// A calibration that refuses rather than guesses.
    #[error(transparent)]
    Calibration(crate::calibrate::CalibrationError),

    /// The run was cancelled (a signal, or [`crate::Cancel::cancel`]) before it finished;
    /// nothing was written.
    #[error("interrupted: the output was not written")]
    Interrupted,
}

/// `Result` with pantilt's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Wraps an I/O error with the path it happened on.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// The error and its causes, outermost first, joined with ": " — what the command line
    /// prints.
    pub fn chain(&self) -> String {
        let mut s = self.to_string();
        let mut cause = std::error::Error::source(self);
        while let Some(c) = cause {
            s += ": ";
            s += &c.to_string();
            cause = c.source();
        }
        s
    }
}

/// Where a sample is in its input, for messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Place {
    /// A text line, 1-based.
    Line(u64),
    /// A raw record's first byte.
    Byte(u64),
    /// The sample's 0-based position, where nothing better is known.
    Index(u64),
}

impl std::fmt::Display for Place {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Place::Line(l) => write!(f, "line {l}"),
            Place::Byte(b) => write!(f, "byte {b}"),
            Place::Index(i) => write!(f, "sample {i}"),
        }
    }
}

/// What is wrong with a rig.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RigError {
    /// Not TOML, an unknown key, or a value of the wrong type. Not a `source`: the message
    /// is the parser's, and a chain of causes would print it twice.
    #[error("{}", .0.to_string().trim_end())]
    Toml(toml::de::Error),
    /// A value that parsed but cannot be used (a zero scale, a non-finite offset, ...).
    #[error("{key} = {value} is not allowed ({why})")]
    Value {
        /// The key.
        key: &'static str,
        /// Its value.
        value: f64,
        /// What is allowed.
        why: &'static str,
    },
    /// The rig sets a unit and the input's header names another.
    #[error("the rig sets {key} = \"{rig}\" but the header's column '{column}' says {header}")]
    UnitConflict {
        /// `distance_unit` or `angle_unit`.
        key: &'static str,
        /// The rig's unit.
        rig: &'static str,
        /// The header's column.
        column: String,
        /// The header's unit.
        header: &'static str,
    },
    /// `max_range` below `min_range`.
    #[error("max_range = {max} is below min_range = {min}")]
    Range {
        /// `min_range`.
        min: f64,
        /// `max_range`.
        max: f64,
    },
}

/// What is wrong with a line of a text scan.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TextError {
    /// A field the scan uses is not a number.
    #[error("field {field} ('{name}') is '{value}', not a number")]
    NotANumber {
        /// The field's 1-based position.
        field: usize,
        /// Its column's name.
        name: String,
        /// What the field holds.
        value: String,
    },
    /// A field the scan uses holds a finite number beyond f32's range.
    #[error("field {field} ('{name}') is {value:e}, beyond the range of a 32-bit float")]
    BeyondF32 {
        /// The field's 1-based position.
        field: usize,
        /// Its column's name.
        name: String,
        /// Its value.
        value: f64,
    },
    /// More fields than the header's columns.
    #[error("{count} fields, but the header has {expected} columns")]
    FieldCount {
        /// Fields on the line.
        count: usize,
        /// Columns in the header.
        expected: usize,
    },
    /// Too few fields to reach a column the scan uses.
    #[error("{count} field(s), but column '{name}' is field {field}")]
    TooFewFields {
        /// Fields on the line.
        count: usize,
        /// The last used column's name.
        name: String,
        /// Its 1-based position.
        field: usize,
    },
    /// Bytes that are not UTF-8 text.
    #[error("byte 0x{byte:02x} at column {column} is not text (UTF-8)")]
    NotText {
        /// The byte.
        byte: u8,
        /// Its 1-based column.
        column: usize,
    },
    /// The first line with content holds numbers and no columns were named.
    #[error(
        "the first line '{line}' is data, not a header naming the columns pan, tilt, distance"
    )]
    NoHeader {
        /// The line.
        line: String,
    },
    /// The header (or the column names given) lacks a column the scan needs, or names one
    /// twice.
    #[error(transparent)]
    Columns(#[from] ColumnsError),
    /// A header in the middle of the data that is not the scan's header.
    #[error("the line '{header}' is a header, but not the header '{first}' of line {first_line}")]
    OtherHeader {
        /// This line's columns.
        header: String,
        /// The scan's header.
        first: String,
        /// Its line.
        first_line: u64,
    },
    /// The column names given disagree with the header the input has.
    #[error("the header '{header}' disagrees with the columns given, '{columns}'")]
    ColumnsDisagree {
        /// The input's header.
        header: String,
        /// The names given.
        columns: String,
    },
    /// A column to select or split by that the header does not name.
    #[error("no column '{column}' (columns: {columns})")]
    NoSuchColumn {
        /// The column asked for.
        column: String,
        /// The columns there are.
        columns: String,
    },
    /// A unit in a header name that pantilt does not know.
    #[error("column '{column}' names the unit '{unit}', which is not one of {known}")]
    UnknownUnit {
        /// The column.
        column: String,
        /// Its unit.
        unit: String,
        /// The units pantilt knows for it.
        known: &'static str,
    },
    /// The pan and tilt columns name different angle units.
    #[error("columns '{first}' and '{second}' name different angle units")]
    UnitsDisagree {
        /// One column.
        first: String,
        /// The other.
        second: String,
    },
}

/// What is wrong with a list of column names.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ColumnsError {
    /// A needed column is missing.
    #[error("no '{missing}' column (columns: {columns})")]
    Missing {
        /// The column missing.
        missing: &'static str,
        /// The columns there are, joined with ", ".
        columns: String,
    },
    /// Two columns name the same role (`d` and `range` are both the distance).
    #[error("columns '{first}' and '{name}' both name the {role}")]
    Twice {
        /// The first column.
        first: String,
        /// The second.
        name: String,
        /// What both name.
        role: &'static str,
    },
}

/// A camera that cannot render.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CameraError {
    /// A position or direction is not finite.
    #[error("the camera's eye, look-at point and up direction must be finite")]
    NotFinite,
    /// The eye is the point looked at.
    #[error("the eye {eye} equals the look-at point: the camera has no view direction")]
    NoViewDirection {
        /// The eye, `x,y,z`.
        eye: String,
    },
    /// Up is parallel to the view direction.
    #[error(
        "the up direction {up} is parallel to the view direction {forward}: choose another up"
    )]
    UpParallel {
        /// Up, `x,y,z`.
        up: String,
        /// The view direction, `x,y,z`.
        forward: String,
    },
    /// A field of view outside (0, 180) degrees.
    #[error("the field of view {fov} must be between 0 and 180 degrees")]
    FieldOfView {
        /// Degrees.
        fov: f64,
    },
    /// An image side outside 1..=16384 pixels.
    #[error("the image size {width}x{height}: each side must be 1 to 16384 pixels")]
    Size {
        /// Pixels.
        width: u32,
        /// Pixels.
        height: u32,
    },
    /// Near and far planes out of order.
    #[error("near {near} and far {far} must satisfy 0 < near < far")]
    NearFar {
        /// Metres.
        near: f64,
        /// Metres.
        far: f64,
    },
    /// A point size outside 1..=64 pixels.
    #[error("the point size {size} must be 1 to 64 pixels")]
    PointSize {
        /// Pixels.
        size: u32,
    },
    /// More pixels than the GPU's largest storage binding holds.
    #[error(
        "{width}x{height} pixels do not fit this GPU's largest storage binding ({limit} bytes)"
    )]
    TooLargeForGpu {
        /// Pixels.
        width: u32,
        /// Pixels.
        height: u32,
        /// Bytes.
        limit: u64,
    },
}

/// A range image that cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RangeImageError {
    /// No sample is valid.
    #[error("the scan has no valid sample to place")]
    NoValidSample,
    /// Too many distinct angles to find a grid step.
    #[error(
        "the scan has more than {max} distinct {axis} angles, so it is not a raster scan: \
         give the {axis} step"
    )]
    NotARaster {
        /// "pan" or "tilt".
        axis: &'static str,
        /// The most distinct angles looked at.
        max: usize,
    },
    /// A step that is not a positive number.
    #[error("the {axis} step {step} must be a positive number of degrees")]
    BadStep {
        /// "pan" or "tilt".
        axis: &'static str,
        /// Degrees.
        step: f64,
    },
    /// A step that makes the image too large.
    #[error(
        "a {axis} step of {step} degrees over {span:.3} degrees makes {pixels} pixels (at most \
         {max}): give a larger {axis} step"
    )]
    TooLarge {
        /// "pan" or "tilt".
        axis: &'static str,
        /// Degrees.
        step: f64,
        /// Degrees.
        span: f64,
        /// Pixels that would be needed.
        pixels: f64,
        /// The largest side.
        max: f64,
    },
}
