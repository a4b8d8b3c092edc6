//! The library's one error type. Every variant says what went wrong and where: the file, the
//! line or byte, and the value, so a user can fix the input without reading our code.

use std::path::PathBuf;

/// Everything that can go wrong in pantilt's library.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An I/O error on a named file (or `-` for standard input/output). The cause is part
    /// of the message, not a separate source, so that `{:#}` does not print it twice.
    #[error("{path}: {cause}")]
    Io {
        path: PathBuf,
        cause: std::io::Error,
    },

    /// The rig file is not valid TOML or has a bad key or value.
    #[error("rig file '{path}': {message}")]
    Rig { path: PathBuf, message: String },

    /// A rig value that parsed but makes no sense (a negative range, a zero scale, ...).
    #[error("rig: {0}")]
    RigValue(String),

    /// A text scan line could not be parsed. `line` is 1-based, header included.
    #[error("{path}:{line}: {message}")]
    Text {
        path: PathBuf,
        line: u64,
        message: String,
    },

    /// A raw binary file whose length is not a whole number of records.
    #[error(
        "{path}: {stray} stray byte(s) at byte {offset}: the file is not a whole number of \
         {record_len}-byte records ({records} whole records before them)"
    )]
    StrayBytes {
        path: PathBuf,
        offset: u64,
        stray: usize,
        record_len: usize,
        records: u64,
    },

    /// A raw layout specification that cannot be used.
    #[error("layout '{spec}': {message}")]
    Layout { spec: String, message: String },

    /// `--strict` was given and a sample is invalid.
    #[error("{path}: sample {index} is invalid ({reason}): {detail}")]
    InvalidSample {
        path: PathBuf,
        index: u64,
        reason: &'static str,
        detail: String,
    },

    /// No GPU adapter could be found or the device could not be created.
    #[error("{0}")]
    NoGpu(String),

    /// The GPU failed while working (device lost, out of memory, validation).
    #[error("GPU error: {0}")]
    Gpu(String),

    /// A camera or image request that cannot be rendered.
    #[error("{0}")]
    Camera(String),

    /// An output format problem (unknown extension, a field the format cannot hold, ...).
    #[error("{0}")]
    Output(String),

    /// The run was stopped by a signal before it finished; nothing was written.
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
            cause: source,
        }
    }
}
