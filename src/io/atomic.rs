//! Atomic output: everything is written to a temporary file in the destination's folder and
//! renamed over the destination only when complete. A failed or interrupted run leaves an
//! existing output as it was and no partial file (the temporary is removed on drop).

use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use tempfile::TempPath;

use crate::error::{Error, Result};

/// The file an output writes: a real one, or one that fails on purpose (tests).
pub trait OutputFile: Write + Seek + Send + Sync {}

impl OutputFile for File {}

/// A file that fails with "no space left" once `left` bytes are written: a full disk.
#[cfg(feature = "test-util")]
#[doc(hidden)]
pub struct FailAfter {
    pub file: File,
    pub left: u64,
}

#[cfg(feature = "test-util")]
impl Write for FailAfter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if buf.len() as u64 > self.left {
            return Err(std::io::Error::from_raw_os_error(28)); // ENOSPC
        }
        let n = self.file.write(buf)?;
        self.left -= n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

#[cfg(feature = "test-util")]
impl Seek for FailAfter {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.file.seek(pos)
    }
}

#[cfg(feature = "test-util")]
impl OutputFile for FailAfter {}

/// The buffered output file.
pub type OutputWriter = BufWriter<Box<dyn OutputFile>>;

/// A buffered temporary file that becomes `dest` on [`AtomicOutput::commit`].
pub struct AtomicOutput {
    /// The temporary file, buffered.
    pub file: OutputWriter,
    temp: TempPath,
    dest: PathBuf,
}

impl AtomicOutput {
    /// Creates the temporary file beside `dest`. The folder must exist.
    pub fn create(dest: &Path) -> Result<AtomicOutput> {
        Self::create_wrapped(dest, |f| Box::new(f))
    }

    /// Like [`create`](Self::create), with the file wrapped by `wrap` (to inject faults).
    #[cfg(feature = "test-util")]
    #[doc(hidden)]
    pub fn create_with(
        dest: &Path,
        wrap: impl FnOnce(File) -> Box<dyn OutputFile>,
    ) -> Result<AtomicOutput> {
        Self::create_wrapped(dest, wrap)
    }

    fn create_wrapped(
        dest: &Path,
        wrap: impl FnOnce(File) -> Box<dyn OutputFile>,
    ) -> Result<AtomicOutput> {
        let dir = match dest.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
            _ => PathBuf::from("."),
        };
        if !dir.is_dir() {
            return Err(Error::io(
                dest,
                std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    format!("the output folder '{}' does not exist", dir.display()),
                ),
            ));
        }
        if dest.is_dir() {
            return Err(Error::io(dest, std::io::Error::other("is a folder")));
        }
        let name = dest.file_name().and_then(|n| n.to_str()).unwrap_or("out");
        let (file, temp) = tempfile::Builder::new()
            .prefix(&format!(".{name}."))
            .suffix(".partial")
            .tempfile_in(&dir)
            .map_err(|e| Error::io(dest, without_path(e)))?
            .into_parts();
        Ok(AtomicOutput {
            file: BufWriter::with_capacity(1 << 20, wrap(file)),
            temp,
            dest: dest.to_owned(),
        })
    }

    /// The destination path, for messages.
    pub fn dest(&self) -> &Path {
        &self.dest
    }

    /// Wraps an I/O error with the destination's name.
    pub fn err(&self, e: std::io::Error) -> Error {
        Error::io(&self.dest, e)
    }

    /// Writes at an absolute position (to patch a header), then returns to the end.
    pub fn patch(&mut self, at: u64, bytes: &[u8]) -> Result<()> {
        let d = self.dest.clone();
        let io = |e| Error::io(&d, e);
        let end = self.file.stream_position().map_err(io)?;
        self.file.seek(std::io::SeekFrom::Start(at)).map_err(io)?;
        self.file.write_all(bytes).map_err(io)?;
        self.file.seek(std::io::SeekFrom::Start(end)).map_err(io)?;
        Ok(())
    }

    /// Flushes and renames the file into place. There is no fsync: the rename makes the
    /// output appear whole or not at all to every reader, which is the promise; durability
    /// across a power cut is left to the filesystem, as `cp` leaves it (an fsync of a large
    /// cloud costs more than the whole conversion).
    pub fn commit(self) -> Result<()> {
        let mut file = self
            .file
            .into_inner()
            .map_err(|e| Error::io(&self.dest, e.into_error()))?;
        file.flush().map_err(|e| Error::io(&self.dest, e))?;
        drop(file);
        commit_parts(self.temp, &self.dest)
    }

    /// Splits into the writer and a guard that removes the temporary file unless committed
    /// with [`commit_parts`] (for writers, like las's, that take ownership of the file).
    pub fn into_parts(self) -> (OutputWriter, TempPath, PathBuf) {
        (self.file, self.temp, self.dest)
    }
}

/// The operating system's error inside one of tempfile's, whose message names the temporary
/// file: the user gave the destination, and the message names that instead.
fn without_path(e: std::io::Error) -> std::io::Error {
    let os = e
        .get_ref()
        .and_then(|inner| inner.source())
        .and_then(|s| s.downcast_ref::<std::io::Error>())
        .and_then(std::io::Error::raw_os_error)
        .or_else(|| e.raw_os_error());
    match os {
        Some(code) => std::io::Error::from_raw_os_error(code),
        None => std::io::Error::from(e.kind()),
    }
}

/// Renames a temporary file, whose writer has been flushed and closed, into place.
pub fn commit_parts(temp: TempPath, dest: &Path) -> Result<()> {
    // Temporary files are made 0600; the output gets the old file's mode, or a plain 0644.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(dest).map_or(0o644, |m| m.permissions().mode());
        std::fs::set_permissions(&temp, std::fs::Permissions::from_mode(mode))
            .map_err(|e| Error::io(dest, e))?;
    }
    temp.persist(dest).map_err(|e| Error::io(dest, e.error))?;
    Ok(())
}

/// Writes a whole small file (an image, a rig file) atomically: it appears complete or not at
/// all.
pub fn write_whole(dest: &Path, bytes: &[u8]) -> Result<()> {
    let mut out = AtomicOutput::create(dest)?;
    out.file.write_all(bytes).map_err(|e| out.err(e))?;
    out.commit()
}
