//! The one reader of small files — rig files, site files — which a user may point at anything:
//! `/dev/zero` (endless), a FIFO or `/dev/stdin` from a silent pipe (blocking), a folder. It
//! reads at most a limit, refuses what is not a file's worth of text, and gives up when the
//! run is cancelled (a signal that interrupts the read, or a poll of [`Cancel`]).

use std::io::Read;
use std::path::Path;

use crate::cancel::Cancel;

/// The most bytes a rig or site file may hold: a few hundred are usual.
pub const SMALL_FILE_LIMIT: u64 = 1 << 20;

/// Why a small file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SmallFileError {
    /// The operating system's error.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// More bytes than the limit.
    #[error("it holds more than {limit} bytes, which no {what} does")]
    TooLarge {
        /// The limit, bytes.
        limit: u64,
        /// What the file was to be ("rig file").
        what: &'static str,
    },
    /// Not UTF-8 text.
    #[error("it is not text (UTF-8): byte 0x{byte:02x} at byte {offset}")]
    NotText {
        /// The byte.
        byte: u8,
        /// Its offset.
        offset: usize,
    },
    /// The run was cancelled while the file was read.
    #[error("interrupted")]
    Interrupted,
}

/// The text of the small file `path` (a `what`, for messages), at most `limit` bytes.
pub(crate) fn read_small(
    path: &Path,
    limit: u64,
    what: &'static str,
    cancel: &Cancel,
) -> Result<String, SmallFileError> {
    let file = std::fs::File::open(path)?;
    if file.metadata()?.is_dir() {
        return Err(std::io::Error::other("is a folder").into());
    }
    read_small_from(file, limit, what, cancel)
}

/// [`read_small`] of any reader.
pub(crate) fn read_small_from(
    reader: impl Read,
    limit: u64,
    what: &'static str,
    cancel: &Cancel,
) -> Result<String, SmallFileError> {
    let mut bytes = Vec::new();
    let mut reader = reader.take(limit + 1);
    let mut buf = [0u8; 8192];
    loop {
        cancel.check().map_err(|_| SmallFileError::Interrupted)?;
        match reader.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => bytes.extend_from_slice(&buf[..n]),
            // A signal: the loop looks at the cancel token, then reads on.
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e.into()),
        }
    }
    if bytes.len() as u64 > limit {
        return Err(SmallFileError::TooLarge { limit, what });
    }
    String::from_utf8(bytes).map_err(|e| {
        let offset = e.utf8_error().valid_up_to();
        SmallFileError::NotText {
            byte: e.as_bytes()[offset],
            offset,
        }
    })
}
