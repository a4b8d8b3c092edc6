//! The command line: clap definitions, with their doc comments as `--help`.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use pantilt::io::{Columns, Field, InputFormat, Layout};
use pantilt::pipeline::Frame;
use pantilt::BackendKind;

/// Pan/tilt lidar samples to point clouds and depth images, on the GPU or the CPU.
#[derive(Parser, Debug)]
#[command(name = "pantilt", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Convert a scan (raw binary or text) to a point cloud (.ply, .pcd, .las, .xyz).
    Convert(Convert),
    /// Describe a scan: sample counts, invalid samples by reason, ranges, bounding box.
    Info(Info),
    /// Scan a built-in room with a box in it, convert it, and write the cloud.
    Demo(Demo),
    /// List the GPU adapters wgpu finds, and the one pantilt would use.
    Adapters,
}

/// Where samples come from and how to read them.
#[derive(Args, Debug, Clone)]
pub struct Input {
    /// The scan: `.bin` (raw records, see --layout), `.csv`/`.txt` (text), or `-` for
    /// standard input (text unless --layout or --format raw is given).
    pub input: PathBuf,

    /// The rig file (TOML): translations, units, offsets, scales, range limits.
    #[arg(long, value_name = "RIG.toml")]
    pub rig: Option<PathBuf>,

    /// Read the input as this format whatever its extension.
    #[arg(long, value_enum)]
    pub format: Option<InputFormat>,

    /// Raw record layout: a preset (f32, f64, f32i, f64i) or fields such as
    /// `distance:u16,pan:i16,tilt:i16` (little-endian). Default: f32 distance, pan, tilt.
    #[arg(long, value_parser = parse_layout)]
    pub layout: Option<Layout>,

    /// Text columns by position, for text with no header, e.g. `pan,tilt,distance,strength`.
    #[arg(long)]
    pub columns: Option<Columns>,
}

fn parse_layout(s: &str) -> Result<Layout, String> {
    s.parse::<Layout>().map_err(|e| e.to_string())
}

#[derive(Args, Debug)]
pub struct Convert {
    #[command(flatten)]
    pub input: Input,

    /// The point cloud to write; its extension picks the format (.ply .pcd .las .xyz).
    #[arg(short, long, value_name = "OUTPUT")]
    pub output: PathBuf,

    /// Where the transform runs.
    #[arg(long, value_enum, default_value_t = BackendKind::Auto)]
    pub backend: BackendKind,

    /// Per-point fields to write besides x, y, z (intensity is written by default when the
    /// input has it). Comma separated.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub fields: Option<Vec<Field>>,

    /// The output frame: seed (x forward, y right, z up) or flu (y left, as ROS, CloudCompare
    /// and Open3D expect).
    #[arg(long, value_enum, default_value_t = Frame::Seed)]
    pub frame: Frame,

    /// Write ASCII PLY instead of binary.
    #[arg(long)]
    pub ascii: bool,

    /// Fail on the first invalid sample (non-finite, no return, out of range); write nothing.
    #[arg(long, conflicts_with = "keep_invalid")]
    pub strict: bool,

    /// Keep invalid samples as NaN points (PLY, PCD, XYZ), so an organized scan keeps its grid.
    #[arg(long)]
    pub keep_invalid: bool,

    /// No progress bar and no summary.
    #[arg(short, long)]
    pub quiet: bool,

    /// Samples per chunk (memory per chunk is about 40 bytes a sample).
    #[arg(long, default_value_t = pantilt::pipeline::DEFAULT_CHUNK, hide = true)]
    pub chunk: usize,
}

#[derive(Args, Debug)]
pub struct Info {
    #[command(flatten)]
    pub input: Input,
}

#[derive(Args, Debug)]
pub struct Demo {
    /// The folder to write into (made if missing).
    #[arg(long, default_value = "pantilt-demo")]
    pub out_dir: PathBuf,

    /// Where the transform runs.
    #[arg(long, value_enum, default_value_t = BackendKind::Auto)]
    pub backend: BackendKind,
}
