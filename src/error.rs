//! The library's one error type, which only wraps: each kind of failure is declared beside the
//! code that raises it (a rig's in `rig.rs`, a text line's in `io/text/error.rs`, an output's in
//! `io/sink.rs`, ...), and [`Error`] adds the file it happened in. The underlying cause is the
//! [`source`](std::error::Error::source), so that printing the chain ([`Error::chain`], or
//! `{:#}` with an error-reporting crate) shows each cause once.

use std::path::PathBuf;

use crate::calibrate::CalibrationError;
use crate::camera::CameraError;
use crate::convert::ScanError;
use crate::gpu::GpuError;
use crate::io::raw::{LayoutError, RawError};
use crate::io::ros2::Ros2Error;
use crate::io::sink::WriteError;
use crate::io::text::TextError;
use crate::range_image::RangeImageError;
use crate::register::RegisterError;
use crate::rig::RigError;
use crate::site::SiteError;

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

    /// An input that is a file of another kind (a ROS bag, a point cloud, an archive), told by
    /// its first bytes.
    #[error("{}: {kind}, not a scan pantilt reads: {advice}", path.display())]
    NotAScan {
        /// The input.
        path: PathBuf,
        /// What it is.
        kind: &'static str,
        /// What to do instead.
        advice: &'static str,
    },

    /// A schedule that cannot serve an input.
    #[error("{}", path.display())]
    Schedule {
        /// The input.
        path: PathBuf,
        /// What is wrong with the schedule.
        #[source]
        source: crate::schedule::ScheduleError,
    },

    /// A rig file that cannot be read or used.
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

    /// A rig that cannot be used for an input (its header names a unit the rig contradicts).
    #[error("{}", path.display())]
    RigForInput {
        /// The input.
        path: PathBuf,
        /// What is wrong.
        #[source]
        source: RigError,
    },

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

    /// A ROS 2 recording that cannot be read as a tilting lidar's samples.
    #[error("{}", path.display())]
    Ros2 {
        /// The file or bag folder.
        path: PathBuf,
        /// What is wrong with it.
        #[source]
        source: Ros2Error,
    },

    /// Raw records that cannot be read.
    #[error("{}", path.display())]
    Raw {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        #[source]
        source: RawError,
    },

    /// A raw record layout that cannot be used.
    #[error(transparent)]
    Layout(#[from] LayoutError),

    /// A scan that cannot be converted as asked (an invalid sample under `--strict`, a field
    /// the input does not carry).
    #[error("{}", path.display())]
    Scan {
        /// The input.
        path: PathBuf,
        /// What is wrong.
        #[source]
        source: ScanError,
    },

    /// An output that cannot be written as asked (a field its format cannot hold, an input
    /// as the output, a writer's failure).
    #[error("'{}'", path.display())]
    Write {
        /// The output.
        path: PathBuf,
        /// What is wrong.
        #[source]
        source: WriteError,
    },

    /// No GPU, or the GPU failed.
    #[error(transparent)]
    Gpu(#[from] GpuError),

    /// A camera that cannot render.
    #[error(transparent)]
    Camera(#[from] CameraError),

    /// A range image that cannot be made.
    #[error(transparent)]
    RangeImage(#[from] RangeImageError),

    /// A calibration that refuses rather than guesses.
    #[error(transparent)]
    Calibration(#[from] CalibrationError),

    /// A registration that refuses rather than guesses.
    #[error(transparent)]
    Register(#[from] RegisterError),

    /// A site file that cannot be read or used.
    #[error("site file '{}'", path.display())]
    SiteFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        #[source]
        source: SiteError,
    },

    /// More samples than memory holds.
    #[error("{}: not enough memory to hold {samples} samples ({bytes} bytes)", path.display())]
    OutOfMemory {
        /// The input.
        path: PathBuf,
        /// Samples it would take.
        samples: u64,
        /// Bytes.
        bytes: u64,
    },

    /// Rig files that are neither one for all scans nor one each.
    #[error("{rigs} rig files for {scans} scans: give one for all, or one per scan")]
    RigCount {
        /// Rig files given.
        rigs: usize,
        /// Scans.
        scans: usize,
    },

    /// More samples than a command holds of one input (an endless stream, or the wrong file).
    #[error("{}: more than {most} samples: {why}", path.display())]
    TooManySamples {
        /// The input.
        path: PathBuf,
        /// The most it holds.
        most: u64,
        /// Why there is a most.
        why: &'static str,
    },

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

    /// Wraps an output's error with its path.
    pub(crate) fn write(path: impl Into<PathBuf>, source: WriteError) -> Self {
        Error::Write {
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

    /// The operating system's error at the root of this one, if any (a file that cannot be
    /// read, a full disk), for callers that map it to their own (Python's `OSError`).
    pub fn os_error(&self) -> Option<&std::io::Error> {
        let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(self);
        while let Some(c) = cause {
            if let Some(io) = c.downcast_ref::<std::io::Error>() {
                return Some(io);
            }
            // Transparent: its own source is the I/O error's.
            if let Some(crate::io::small_file::SmallFileError::Io(io)) = c.downcast_ref() {
                return Some(io);
            }
            cause = c.source();
        }
        None
    }
}
