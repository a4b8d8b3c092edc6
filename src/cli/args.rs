//! The flags: clap definitions, with their doc comments as `--help`. Values with a library
//! type are parsed by that type (`FromStr`), so their names have one home.

use std::path::PathBuf;
use std::str::FromStr;

use clap::builder::{PossibleValuesParser, TypedValueParser};
use clap::{Args, Parser, Subcommand};

use pantilt::{
    parse_size, parse_text_char, parse_vec3, BackendKind, BadLines, CalibrateOptions, Camera,
    ColumnName, Columns, DVec3, Dof, Field, Filter, Frame, InputFormat, LasVersion, Layout,
    Schedule,
};

/// Pan/tilt lidar samples to point clouds and depth images, on the GPU or the CPU.
#[derive(Parser, Debug)]
#[command(name = "pantilt", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Convert a scan (raw binary or text) to a point cloud (.ply .pcd .las .laz .copc.laz .e57
    /// .xyz .mcap).
    Convert(Convert),
    /// Capture a scan from the rig's serial port as it is taken: the raw log written as bytes
    /// arrive, the point cloud when it ends (Ctrl-C, --until, or the port going away).
    Capture(Capture),
    /// Describe a scan: sample counts, invalid samples by reason, ranges, bounding box.
    Info(Info),
    /// Render a depth image of a scan from any viewpoint (offscreen, GPU or CPU).
    Render(Render),
    /// Make the scan's own range image: one pixel per pan/tilt bin.
    RangeImage(RangeImage),
    /// Fit the rig's unknown offsets (tx, ty, tilt zero, range bias) from one scan of a room.
    Calibrate(Calibrate),
    /// Place several stations of one site from their scans alone: a site file of poses.
    Register(Register),
    /// Scan a built-in room with a box in it, convert it, and write the cloud and images.
    Demo(Demo),
    /// List the GPU adapters wgpu finds, and the one pantilt would use.
    Adapters,
    /// Measure every stage on this machine beside its memory-copy ceiling.
    Bench(Bench),
}

/// A parser for a library type from its names (shown in `--help` and in errors).
fn named<T>(names: &'static [&'static str]) -> impl TypedValueParser<Value = T>
where
    T: FromStr + Clone + Send + Sync + 'static,
    T::Err: std::fmt::Debug,
{
    PossibleValuesParser::new(names).map(|s| s.parse::<T>().expect("one of the names"))
}

fn parse_layout(s: &str) -> Result<Layout, String> {
    s.parse::<Layout>().map_err(|e| e.to_string())
}

fn parse_column_name(s: &str) -> Result<ColumnName, String> {
    s.parse::<ColumnName>()
}

fn parse_schedule(s: &str) -> Result<Schedule, String> {
    s.parse::<Schedule>()
}

fn parse_columns(s: &str) -> Result<Columns, String> {
    s.parse::<Columns>().map_err(|e| format!("'{s}': {e}"))
}

fn parse_filter(s: &str) -> Result<Filter, String> {
    s.parse::<Filter>()
}

fn parse_grid(s: &str) -> Result<(u64, u64), String> {
    let (w, h) = parse_size(s)?;
    Ok((w as u64, h as u64))
}

/// The scan: `.bin`/`.raw` (raw records, see --layout), an MCAP file or ROS 2 bag folder
/// (LaserScan and JointState), other names text, or `-` for standard input (text unless
/// --layout or --format raw is given).
#[derive(Args, Debug, Clone)]
pub struct Input {
    /// The scan: `.bin`/`.raw` (raw records, see --layout), an MCAP file or ROS 2 bag folder
    /// (LaserScan and JointState), other names text, or `-` for standard input (text unless
    /// --layout or --format raw is given).
    pub input: PathBuf,

    /// The rig file (TOML): translations, units, offsets, scales, range limits, pose.
    #[arg(long, value_name = "RIG.toml")]
    pub rig: Option<PathBuf>,

    #[command(flatten)]
    pub read: Read,
}

/// How to read the input.
#[derive(Args, Debug, Clone)]
pub struct Read {
    /// Read the input as this format whatever its extension.
    #[arg(long, value_parser = named::<InputFormat>(&InputFormat::NAMES))]
    pub format: Option<InputFormat>,

    /// Raw record layout: a preset (f32, f64, f32i, f64i) or fields such as
    /// `distance:u16,pan:i16,tilt:i16` (little-endian). Default: f32 distance, pan, tilt.
    #[arg(long, value_parser = parse_layout)]
    pub layout: Option<Layout>,

    /// Text columns by position, for text with no header, e.g. `pan,tilt,distance,strength`
    /// (a first line that names columns must name these).
    #[arg(long, value_parser = parse_columns)]
    pub columns: Option<Columns>,

    /// Text: the header's column that holds a role, where the owner named it their own way,
    /// e.g. `--column pan=Rotation --column "tilt=Angle (degrees)"` (repeatable; roles:
    /// distance, pan, tilt, intensity, time; the name with or without its unit; the header's
    /// units still count).
    #[arg(long = "column", value_name = "ROLE=NAME", value_parser = parse_column_name)]
    pub column_names: Vec<ColumnName>,

    /// Text of distances alone: the angles the firmware steps through, the rig file's
    /// [schedule] keys on one line (it overrides the rig's), e.g. `--schedule 'fast = "tilt",
    /// tilt = { start = 90, step = -1.011236, count = 178 }, pan = { start = 0, step =
    /// 1.011236, count = 178 }, serpentine = true'`.
    #[arg(long, value_name = "TOML", value_parser = parse_schedule)]
    pub schedule: Option<Schedule>,

    /// A ROS 2 recording (an MCAP file or a bag folder of sensor_msgs/msg/LaserScan and
    /// JointState): the LaserScan topic, where it has several (`--topic` names an MCAP
    /// output's).
    #[arg(long = "scan-topic", value_name = "TOPIC")]
    pub scan_topic: Option<String>,

    /// A ROS 2 recording: the joint (of its JointState messages) that turns the lidar, whose
    /// position is the pan, where they name several. The beam angle is the tilt.
    #[arg(long, value_name = "NAME")]
    pub joint: Option<String>,

    /// Text: the field separator (a character, `tab` or `space`); default: detected.
    #[arg(long, value_parser = parse_text_char)]
    pub delimiter: Option<char>,

    /// Text: the decimal mark (`.` or `,`); default: `,` where the data shows one and commas
    /// do not separate fields.
    #[arg(long, value_parser = parse_text_char)]
    pub decimal: Option<char>,

    /// What a bad line does (a line the serial link mangled, a number beyond a 32-bit float):
    /// error stops at the first, naming its file, line, field and value; warn skips and
    /// lists them (the first 20); skip only counts them. Default: error (capture: warn, so
    /// that one mangled line does not end a scan).
    #[arg(long, value_parser = named::<BadLines>(&BadLines::NAMES))]
    pub on_bad_line: Option<BadLines>,

    /// Keep only rows where COLUMN holds VALUE (repeatable; all must hold; numbers compare as
    /// numbers, so `runId=21` matches 21 and 21.0). Text columns, or named raw fields.
    #[arg(long = "where", value_name = "COLUMN=VALUE", value_parser = parse_filter)]
    pub filters: Vec<Filter>,
}

impl Read {
    /// What a bad line does: as given, else stop at the first.
    pub fn bad_lines(&self) -> BadLines {
        self.on_bad_line.unwrap_or(BadLines::Fail)
    }
}

/// Where a job runs.
#[derive(Args, Debug, Clone)]
pub struct Where {
    /// Where the work runs: a hardware GPU when there is one (auto), the CPU, or any GPU
    /// adapter, lavapipe included (gpu).
    #[arg(long, value_parser = named::<BackendKind>(&BackendKind::NAMES), default_value = "auto")]
    pub backend: BackendKind,

    /// Say why the backend was chosen.
    #[arg(short, long)]
    pub verbose: bool,
}

/// What to write, and how: the point cloud and its format's options (convert, capture).
#[derive(Args, Debug, Clone)]
pub struct Write {
    /// The point cloud to write; its extension picks the format (.ply .pcd .las .laz .copc.laz
    /// .e57 .xyz .mcap).
    #[arg(short, long, value_name = "OUTPUT")]
    pub output: PathBuf,

    /// One output per distinct value of this column, named STEM-VALUE.EXT beside --output
    /// (`-o scan.ply --split-by runId` writes scan-21.ply, scan-22.ply, ...).
    #[arg(long, value_name = "COLUMN")]
    pub split_by: Option<String>,

    /// Per-point fields to write besides x, y, z (intensity is written by default when the
    /// input has it; station is the input's position among several). Comma separated.
    #[arg(long, value_parser = named::<Field>(&Field::NAMES), value_delimiter = ',')]
    pub fields: Option<Vec<Field>>,

    /// The output frame: seed (x forward, y right, z up) or flu (y left, as ROS, CloudCompare
    /// and Open3D expect). Default: flu for .mcap (what ROS 2 expects), else seed.
    #[arg(long, value_parser = named::<Frame>(&Frame::NAMES))]
    pub frame: Option<Frame>,

    /// MCAP: the topic of the PointCloud2 messages (default /pantilt/points).
    #[arg(long, help_heading = "MCAP output")]
    pub topic: Option<String>,

    /// MCAP: the frame_id of each message's header (default pantilt).
    #[arg(long, help_heading = "MCAP output")]
    pub frame_id: Option<String>,

    /// MCAP: samples per message: message k of an input holds its samples k·N to (k+1)·N
    /// (default: one message per input; a message is held in memory until written).
    #[arg(long, value_name = "N", help_heading = "MCAP output")]
    pub message_samples: Option<u64>,

    /// MCAP: samples per second, for the timestamps of inputs without a time column (`time`,
    /// `millis`, `time (ms)`, which stamp each message with its first point's time): each
    /// message is stamped with its first sample's index over this rate (default: time 0).
    #[arg(long, value_name = "HZ", help_heading = "MCAP output")]
    pub rate: Option<f64>,

    /// Write ASCII PLY or PCD instead of binary.
    #[arg(long)]
    pub ascii: bool,

    /// The LAS version: 1.4 (point format 6, the default), or 1.2 (point format 1) for
    /// viewers that read only 1.2.
    #[arg(long, value_parser = named::<LasVersion>(&LasVersion::NAMES))]
    pub las_version: Option<LasVersion>,

    /// PCD: write an organized cloud of this many points a row and rows (their product must
    /// be the points written). With --keep-invalid, a raster scan's grid is found by itself.
    #[arg(long, value_name = "WIDTHxHEIGHT", value_parser = parse_grid)]
    pub grid: Option<(u64, u64)>,

    /// Fail on the first invalid sample (non-finite, no return, out of range); write nothing.
    #[arg(long, conflicts_with = "keep_invalid")]
    pub strict: bool,

    /// Keep invalid samples as NaN points (PLY, PCD, XYZ), so an organized scan keeps its grid
    /// (a PCD of a raster scan is written organized).
    #[arg(long)]
    pub keep_invalid: bool,
}

#[derive(Args, Debug)]
pub struct Convert {
    /// The scans: `.bin`/`.raw` (raw records, see --layout), MCAP files or ROS 2 bag folders
    /// (LaserScan and JointState), other names text, or `-` for standard input. Several scans (stations, each with its rig's pose) merge into one
    /// cloud.
    #[arg(
        required_unless_present = "site",
        conflicts_with = "site",
        value_name = "INPUT"
    )]
    pub inputs: Vec<PathBuf>,

    /// A site file (`pantilt register`): its stations' scans, rigs, read options and poses,
    /// instead of inputs and --rig.
    #[arg(long, value_name = "SITE.toml", conflicts_with = "rig")]
    pub site: Option<PathBuf>,

    /// The rig file (TOML): translations, units, offsets, scales, range limits, pose. One for
    /// all inputs, or one per input, in order.
    #[arg(long, value_name = "RIG.toml")]
    pub rig: Vec<PathBuf>,

    #[command(flatten)]
    pub read: Read,

    #[command(flatten)]
    pub write: Write,

    #[command(flatten)]
    pub run: Where,

    /// No progress bar and no summary.
    #[arg(short, long)]
    pub quiet: bool,

    /// Samples per chunk (memory per chunk is about 40 bytes a sample).
    #[arg(long, default_value_t = pantilt::DEFAULT_CHUNK, hide = true)]
    pub chunk: usize,
}

/// What ends a capture: `samples=N`, `idle=SECONDS` or `done`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum UntilArg {
    Samples(u64),
    Idle(f64),
    Done,
}

fn parse_until(s: &str) -> Result<UntilArg, String> {
    let bad = || format!("'{s}' is not samples=N, idle=SECONDS or done");
    if s.trim() == "done" {
        return Ok(UntilArg::Done);
    }
    let (what, value) = s.split_once('=').ok_or_else(bad)?;
    match what.trim() {
        "samples" => value
            .trim()
            .parse()
            .map(UntilArg::Samples)
            .map_err(|_| bad()),
        "idle" => match value.trim().trim_end_matches('s').parse::<f64>() {
            Ok(v) if v.is_finite() && v > 0.0 && v < 1e9 => Ok(UntilArg::Idle(v)),
            _ => Err(bad()),
        },
        _ => Err(bad()),
    }
}

#[derive(Args, Debug)]
pub struct Capture {
    /// The rig's port: a serial port (/dev/ttyUSB0, /dev/ttyACM0, COM3), or any character
    /// device or FIFO (a pseudo-terminal is one).
    pub port: PathBuf,

    /// The serial port's speed, bits per second (8N1, raw). Ignored by a FIFO.
    #[arg(long, default_value_t = 115_200)]
    pub baud: u32,

    /// The rig file (TOML): translations, units, offsets, scales, range limits, pose.
    #[arg(long, value_name = "RIG.toml")]
    pub rig: Option<PathBuf>,

    #[command(flatten)]
    pub read: Read,

    #[command(flatten)]
    pub write: Write,

    /// The raw log: every byte the port sends, written as it arrives (`pantilt convert` of
    /// it gives the same outputs). Default: OUTPUT's stem with `.log`; never over a file.
    #[arg(long, value_name = "RAW", conflicts_with = "no_log")]
    pub log: Option<PathBuf>,

    /// Keep no raw log.
    #[arg(long)]
    pub no_log: bool,

    /// End the capture once this many samples are read (`samples=N`), the port has been
    /// silent this long (`idle=SECONDS`), or a raster scan is done (`done`: its slow axis
    /// swept its range and turns back, as the next pass or a parked servo moves it);
    /// repeatable, the first to come ends it. Ctrl-C and the port going away end it too.
    #[arg(long, value_name = "samples=N|idle=SECONDS|done", value_parser = parse_until)]
    pub until: Vec<UntilArg>,

    /// Text to send once the port is open (a sketch that waits for a start command); `\n`
    /// and `\r` are line ends.
    #[arg(long, value_name = "TEXT")]
    pub send: Option<String>,

    /// When the port goes away (a USB unplug), wait for it to come back and go on.
    #[arg(long)]
    pub reconnect: bool,

    /// Serve the room as it is scanned to Foxglove (its WebSocket protocol) at ADDR (default
    /// 127.0.0.1:8765; 0.0.0.0:8765 shares it on the network): the points so far, the beam,
    /// the range image, the scanner's frame and a status topic. It only publishes.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub live: Option<String>,

    #[command(flatten)]
    pub run: Where,

    /// No live status line and no summary.
    #[arg(short, long)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct Info {
    #[command(flatten)]
    pub input: Input,

    /// No warnings (the report itself is printed).
    #[arg(short, long)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct Demo {
    /// The folder to write into (made if missing).
    #[arg(long, default_value = "pantilt-demo")]
    pub out_dir: PathBuf,

    /// Instead: play the built-in room's scan into a pseudo-terminal as a hobby rig's serial
    /// port prints it, and capture it with the live view at ADDR (default 127.0.0.1:8765):
    /// watch it in Foxglove without hardware. Ctrl-C ends it.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub live: Option<String>,

    /// With --live: the rig's samples a second.
    #[arg(long, value_name = "HZ", default_value_t = 1500.0, requires = "live")]
    pub rate: f64,

    #[command(flatten)]
    pub run: Where,
}

#[derive(Args, Debug)]
pub struct Render {
    /// The scan: `.bin`/`.raw` (raw records, see --layout), an MCAP file or ROS 2 bag folder
    /// (LaserScan and JointState), other names text, or `-` for standard input (text unless
    /// --layout or --format raw is given).
    #[arg(required_unless_present = "site", conflicts_with = "site")]
    pub input: Option<PathBuf>,

    /// The rig file (TOML): translations, units, offsets, scales, range limits, pose.
    #[arg(long, value_name = "RIG.toml", conflicts_with = "site")]
    pub rig: Option<PathBuf>,

    /// A site file (`pantilt register`): every station's scan drawn by its pose into one
    /// image, the nearest point winning each pixel (the camera in the site's frame).
    #[arg(long, value_name = "SITE.toml")]
    pub site: Option<PathBuf>,

    #[command(flatten)]
    pub read: Read,

    /// The depth image: `.png` is 16-bit millimetres (0: no point), `.tif`/`.tiff` 32-bit
    /// float metres.
    #[arg(short, long, value_name = "DEPTH.png")]
    pub output: PathBuf,

    /// The camera position, metres, in the seed frame (x forward, y right, z up).
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub eye: DVec3,

    /// The point the camera looks at.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub look_at: DVec3,

    /// The camera's up direction.
    #[arg(long, value_parser = parse_vec3, default_value = "0,0,1", allow_hyphen_values = true)]
    pub up: DVec3,

    /// Horizontal field of view, degrees.
    #[arg(long, default_value_t = Camera::FOV_DEG)]
    pub fov: f64,

    /// Image size in pixels (default 640x480).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(u32, u32)>,

    /// Each point covers a square of this many pixels a side, closing holes in sparse scans.
    #[arg(long, default_value_t = 1)]
    pub point_size: u32,

    /// Points farther than this (metres along the view axis) are not drawn. 16-bit PNG holds
    /// at most 65.535 m (farther pixels are written as 65535, and counted).
    #[arg(long, default_value_t = Camera::FAR)]
    pub far: f64,

    /// Also write an 8-bit colour picture of the depth (turbo, near blue to far red; black:
    /// no point).
    #[arg(long, value_name = "COLOR.png")]
    pub preview: Option<PathBuf>,

    #[command(flatten)]
    pub run: Where,

    /// No summary.
    #[arg(short, long)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct RangeImage {
    #[command(flatten)]
    pub input: Input,

    /// The range image: `.png` is 16-bit millimetres (0: no sample), `.tif`/`.tiff` 32-bit
    /// float metres.
    #[arg(short, long, value_name = "RANGE.png")]
    pub output: PathBuf,

    /// Degrees per column (default: the step the scan's pan angles show, found in a first
    /// pass). With --tilt-step too, the input is read once: standard input works.
    #[arg(long)]
    pub pan_step: Option<f64>,

    /// Degrees per row (default: the step the scan's tilt angles show).
    #[arg(long)]
    pub tilt_step: Option<f64>,

    /// Also write an 8-bit colour picture of it (a 16-bit millimetre PNG looks black in most
    /// viewers).
    #[arg(long, value_name = "COLOR.png")]
    pub preview: Option<PathBuf>,

    /// No summary.
    #[arg(short, long)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct Calibrate {
    #[command(flatten)]
    pub input: Input,

    /// The fitted rig file to write: the start rig (--rig) with the fitted values.
    #[arg(short, long, value_name = "FITTED.toml")]
    pub output: PathBuf,

    /// Also write the report as JSON: each term's value and sigma, the residuals, the planes.
    #[arg(long, value_name = "REPORT.json")]
    pub report: Option<PathBuf>,

    /// The terms to fit, comma separated (default: all six; a backlash only where the scan
    /// sweeps its axis both ways).
    #[arg(long, value_parser = named::<pantilt::Term>(&pantilt::Term::NAMES), value_delimiter = ',')]
    pub fit: Option<Vec<pantilt::Term>>,

    /// The first plane search's inlier distance, metres (wide enough for the start rig's
    /// errors).
    #[arg(long, default_value_t = CalibrateOptions::default().threshold, hide = true)]
    pub threshold: f64,

    /// No progress bar and no summary.
    #[arg(short, long)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct Register {
    /// The scans, one per station (files: a site names its scans). Station 0's world frame
    /// (its rig's [pose], else its own) is the site's.
    #[arg(required = true, value_name = "SCAN")]
    pub inputs: Vec<PathBuf>,

    /// The rig file (TOML): one for all scans, or one per scan, in order. A rig's [pose]
    /// gives station 0's place, and every station's pitch and roll with --dof 4.
    #[arg(long, value_name = "RIG.toml")]
    pub rig: Vec<PathBuf>,

    #[command(flatten)]
    pub read: Read,

    /// The site file to write (TOML): each station's scan, rig, read options and pose.
    #[arg(short, long, value_name = "SITE.toml")]
    pub output: PathBuf,

    /// Also write the report as JSON: each station's pose, sigmas, rms and overlap.
    #[arg(long, value_name = "REPORT.json")]
    pub report: Option<PathBuf>,

    /// Register the scans into this site (a site file), keeping its stations' poses as they
    /// are: the output holds its stations, then the new ones.
    #[arg(long, value_name = "SITE.toml")]
    pub add: Option<PathBuf>,

    /// Also draw the site's plan (PNG): every station's walls from above in its colour, its
    /// position and heading marked. Doubled walls mean a wrong pose.
    #[arg(long, value_name = "SITE.png")]
    pub preview: Option<PathBuf>,

    /// Degrees of freedom: 4 (yaw and a shift; pitch and roll from the rigs) or 6 (pitch and
    /// roll too, for a scanner that was not levelled).
    #[arg(long, value_parser = named::<Dof>(&Dof::NAMES), default_value = "4")]
    pub dof: Dof,

    /// No progress bar and no summary.
    #[arg(short, long)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct Bench {
    /// Samples per stage.
    #[arg(long, default_value_t = 16 << 20)]
    pub samples: usize,

    /// Timed runs per stage (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub runs: usize,

    /// Skip the GPU stages.
    #[arg(long)]
    pub no_gpu: bool,
}
