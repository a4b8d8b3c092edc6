//! Opening a rig's port ([`open_port`]): a serial port through the `serialport` crate (raw,
//! 8N1, exclusively), else a FIFO or a character device as a file. The command line and the
//! Python package open their ports here; [`crate::capture`] itself takes any byte stream.

use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// How long a read of the serial port waits before the capture looks whether it ended.
const PORT_TIMEOUT: Duration = Duration::from_millis(100);

/// How long a non-blocking FIFO's read waits when it has nothing.
const FIFO_WAIT: Duration = Duration::from_millis(1);

/// A port that cannot be captured from.
#[derive(Debug, thiserror::Error)]
pub enum PortError {
    /// Nothing at the path.
    #[error("the port '{}' does not exist (is the rig plugged in?)", .0.display())]
    NotFound(PathBuf),
    /// A folder or a regular file.
    #[error("the port '{}' is {what}, not a serial port, character device or FIFO{advice}", path.display())]
    NotAPort {
        /// The path.
        path: PathBuf,
        /// What it is.
        what: &'static str,
        /// What to do instead.
        advice: &'static str,
    },
    /// Another program holds it.
    #[error("the port '{}' is busy: another program has it open (a serial monitor?)", .0.display())]
    Busy(PathBuf),
    /// The baud is refused.
    #[error("the port '{}' refuses {baud} baud ({why})", path.display())]
    Baud {
        /// The path.
        path: PathBuf,
        /// The baud asked.
        baud: u32,
        /// What the system said.
        why: String,
    },
    /// Not allowed.
    #[error("the port '{}' cannot be opened: {why} (on Linux, join the group that owns it: `sudo usermod -aG dialout $USER`, then log in again)", path.display())]
    Permission {
        /// The path.
        path: PathBuf,
        /// What the system said.
        why: String,
    },
    /// A FIFO nobody writes to yet.
    #[error("the FIFO '{}' has no writer: start the program that writes to it first", .0.display())]
    NoWriter(PathBuf),
    /// A start command for a port that is only read.
    #[error("the port '{}' is not a serial port: nothing can be sent to it", .0.display())]
    CannotSend(PathBuf),
    /// Anything else.
    #[error("the port '{}' cannot be opened: {why}", path.display())]
    Other {
        /// The path.
        path: PathBuf,
        /// What the system said.
        why: String,
    },
}

/// Opens the rig's port: a serial port (raw, 8N1, at `baud`; exclusively, so that a second
/// program is refused), else a character device or a FIFO as a file (a FIFO must have its
/// writer already); and sends `send` to it once open (a sketch that waits for a start
/// command). A FIFO is read without blocking, so that a capture can end while it is silent.
pub fn open_port(
    path: &Path,
    baud: u32,
    send: Option<&[u8]>,
) -> Result<Box<dyn Read + Send>, PortError> {
    let other = |e: &dyn std::fmt::Display| PortError::Other {
        path: path.to_owned(),
        why: e.to_string(),
    };
    let meta = std::fs::metadata(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => PortError::NotFound(path.to_owned()),
        _ => other(&e),
    })?;
    if meta.is_dir() || meta.is_file() {
        return Err(PortError::NotAPort {
            path: path.to_owned(),
            what: if meta.is_dir() {
                "a folder"
            } else {
                "a regular file"
            },
            advice: if meta.is_file() {
                " (a recorded log converts with `pantilt convert`)"
            } else {
                ""
            },
        });
    }
    #[cfg(unix)]
    if std::os::unix::fs::FileTypeExt::is_fifo(&meta.file_type()) {
        if send.is_some() {
            return Err(PortError::CannotSend(path.to_owned()));
        }
        return open_fifo(path);
    }
    match serialport::new(path.to_string_lossy(), baud)
        .timeout(PORT_TIMEOUT)
        .open_native()
    {
        Ok(mut port) => {
            if let Some(text) = send {
                port.write_all(text)
                    .and_then(|()| port.flush())
                    .map_err(|e| other(&format!("sending to it: {e}")))?;
            }
            Ok(Box::new(port))
        }
        Err(e) => {
            let why = e.to_string();
            if why.contains("Inappropriate ioctl") || why.contains("Not a typewriter") {
                // Not a terminal: a character device, read as a file.
                if send.is_some() {
                    return Err(PortError::CannotSend(path.to_owned()));
                }
                return Ok(Box::new(File::open(path).map_err(|e| other(&e))?));
            }
            if why.contains("busy")
                || why.contains("exclusive lock")
                || why.contains("Resource temporarily unavailable")
            {
                return Err(PortError::Busy(path.to_owned()));
            }
            let path = path.to_owned();
            Err(match e.kind() {
                serialport::ErrorKind::InvalidInput => PortError::Baud { path, baud, why },
                serialport::ErrorKind::Io(std::io::ErrorKind::PermissionDenied) => {
                    PortError::Permission { path, why }
                }
                _ if why.contains("ermission") => PortError::Permission { path, why },
                _ => PortError::Other { path, why },
            })
        }
    }
}

#[cfg(unix)]
fn open_fifo(path: &Path) -> Result<Box<dyn Read + Send>, PortError> {
    let other = |e: std::io::Error| PortError::Other {
        path: path.to_owned(),
        why: e.to_string(),
    };
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    // O_NONBLOCK (Linux's value): the open does not wait for a writer, and a read with no
    // writer says so (0) where one with a silent writer would wait. Elsewhere the open waits
    // for a writer, and reads block.
    #[cfg(target_os = "linux")]
    std::os::unix::fs::OpenOptionsExt::custom_flags(&mut options, 0o4000);
    let mut file = options.open(path).map_err(other)?;
    let mut first = vec![0u8; 64 << 10];
    let n = match file.read(&mut first) {
        Ok(0) => return Err(PortError::NoWriter(path.to_owned())),
        Ok(n) => n,
        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => 0,
        Err(e) => return Err(other(e)),
    };
    first.truncate(n);
    Ok(Box::new(std::io::Cursor::new(first).chain(Fifo(file))))
}

/// A non-blocking FIFO whose empty reads wait a moment (the capture reads again).
#[cfg(unix)]
struct Fifo(File);

#[cfg(unix)]
impl Read for Fifo {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self.0.read(buf) {
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(FIFO_WAIT);
                Err(e)
            }
            other => other,
        }
    }
}
