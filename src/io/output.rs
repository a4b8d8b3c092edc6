//! Every file a run writes goes through here, so one set of rules holds for all of them:
//!
//! - **Checked before any work** ([`Files::claim`]): no output is one of the run's inputs (its
//!   scans, rig and site files, standard input) or another of its outputs — the same file by
//!   device and inode where it exists, by canonical path (the folder canonicalized, then the
//!   name) where it does not yet — and its folder exists and takes a new file.
//! - **What is at the path is respected**: a symlink is followed, and its target replaced,
//!   the link kept; a device node or FIFO is written *through* (its bytes are given to it,
//!   nothing replaces it) where the format is written front to back, and refused where its
//!   writer must seek; a folder or a socket is refused.
//! - **Atomic, and together**: each output is written to a temporary file beside its
//!   destination (or, for one written through, kept aside) and only a complete, flushed one is
//!   ever renamed into place; the outputs of one run are committed together once all of them
//!   are complete ([`commit_all`]), written-through ones last. A failed or interrupted run
//!   leaves no output and no temporary file, and [`remove_unfinished_outputs`] removes those of
//!   a process about to exit at once.

use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};

use tempfile::TempPath;

use crate::error::{Error, Result};
use crate::io::sink::WriteError;

/// How a format writes its file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Writes {
    /// From the first byte to the last: it may go into a FIFO or a device.
    FrontToBack,
    /// Seeking back to patch a header or an index: a regular file only.
    Seeking,
}

/// Where an output goes, once checked.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Target {
    /// The path as given, for messages.
    pub(crate) shown: PathBuf,
    /// The file written: the path, or a symlink's target.
    pub(crate) dest: PathBuf,
    /// A FIFO or device node, given the finished bytes at the end instead of replaced.
    pub(crate) through: bool,
}

/// A file's identity: its device and inode where it exists, and its canonical path (where it
/// does not exist yet: its folder's, then its name).
#[derive(Clone, Debug, PartialEq, Eq)]
struct Identity {
    inode: Option<(u64, u64)>,
    canonical: Option<PathBuf>,
}

impl Identity {
    fn of(path: &Path) -> Identity {
        if path == Path::new("-") {
            return Identity {
                inode: stdin_inode(),
                canonical: None,
            };
        }
        let inode = std::fs::metadata(path).ok().map(|m| inode_of(&m));
        let canonical = path.canonicalize().ok().or_else(|| {
            let name = path.file_name()?;
            Some(folder_of(path).canonicalize().ok()?.join(name))
        });
        Identity { inode, canonical }
    }

    fn same(&self, other: &Identity) -> bool {
        match (self.inode, other.inode) {
            (Some(a), Some(b)) => a == b,
            _ => self.canonical.is_some() && self.canonical == other.canonical,
        }
    }
}

#[cfg(unix)]
fn inode_of(m: &std::fs::Metadata) -> (u64, u64) {
    use std::os::unix::fs::MetadataExt;
    (m.dev(), m.ino())
}

#[cfg(not(unix))]
fn inode_of(_: &std::fs::Metadata) -> (u64, u64) {
    (0, 0)
}

/// The file standard input reads (`convert - -o y.ply < y.ply` must not replace it).
#[cfg(unix)]
fn stdin_inode() -> Option<(u64, u64)> {
    use std::os::fd::AsFd;
    let fd = std::io::stdin().as_fd().try_clone_to_owned().ok()?;
    let m = File::from(fd).metadata().ok()?;
    m.is_file().then(|| inode_of(&m))
}

#[cfg(not(unix))]
fn stdin_inode() -> Option<(u64, u64)> {
    None
}

/// The folder a path's file is in (`.` for a bare name).
fn folder_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
        _ => PathBuf::from("."),
    }
}

#[derive(Default)]
struct Known {
    inputs: Vec<Identity>,
    outputs: Vec<(PathBuf, Identity)>,
}

/// The files of one run: what it reads, and the outputs it has claimed, for the one check
/// every output goes through ([`Files::claim`]). Cheap to clone (a split output claims its
/// files as their names appear, from the writer thread).
///
/// The rules: no output is one of the run's inputs (its scans, rig and site files, standard
/// input) or another of its outputs — the same file by device and inode where it exists, by
/// canonical path (the folder canonicalized, then the name) where it does not yet — and its
/// folder exists and takes a new file. A symlink is followed and its target replaced, the
/// link kept; a FIFO or device node is written through (given the finished bytes at the end,
/// never replaced) where the format is written front to back, and refused where its writer
/// must seek; a folder or a socket is refused. Outputs are written to temporary files and
/// renamed into place together once all are complete, the written-through ones last, so a
/// failed or interrupted run leaves none.
#[derive(Clone, Default)]
pub struct Files(Arc<Mutex<Known>>);

impl std::fmt::Debug for Files {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let k = self.lock();
        f.debug_struct("Files")
            .field("inputs", &k.inputs.len())
            .field("outputs", &k.outputs.len())
            .finish()
    }
}

impl Files {
    /// A run that reads nothing yet.
    pub fn new() -> Files {
        Files::default()
    }

    fn lock(&self) -> MutexGuard<'_, Known> {
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Records a file the run reads (`-`: standard input): no output may be it.
    pub fn input(&self, path: &Path) {
        self.lock().inputs.push(Identity::of(path));
    }

    /// Checks `path` as an output of this run written by a format that `writes` (named
    /// `format` in messages), and claims it (the rules are [`Files`]'s).
    pub fn claim(&self, path: &Path, writes: Writes, format: &'static str) -> Result<()> {
        self.claim_target(path, writes, format).map(|_| ())
    }

    pub(crate) fn claim_target(
        &self,
        path: &Path,
        writes: Writes,
        format: &'static str,
    ) -> Result<Target> {
        let refuse = |e: WriteError| Error::write(path, e);
        let mut dest = path.to_owned();
        // A symlink (or a chain of them) is followed: its target is the file written.
        for _ in 0..40 {
            match std::fs::symlink_metadata(&dest) {
                Ok(m) if m.file_type().is_symlink() => {
                    let to = std::fs::read_link(&dest).map_err(|e| Error::io(path, e))?;
                    dest = folder_of(&dest).join(to);
                }
                _ => break,
            }
        }
        let kind = std::fs::metadata(&dest).ok().map(|m| special(&m));
        let through = match kind {
            None | Some(Kind::File) => false,
            Some(Kind::Through(what)) if writes == Writes::Seeking => {
                return Err(refuse(WriteError::SpecialFile { what, format }));
            }
            Some(Kind::Through(_)) => true,
            Some(Kind::Refused(what)) => return Err(refuse(WriteError::NotAFile { what })),
        };
        let id = Identity::of(&dest);
        {
            let known = self.lock();
            if known.inputs.iter().any(|i| i.same(&id)) {
                return Err(refuse(WriteError::IsAnInput));
            }
            if let Some((other, _)) = known.outputs.iter().find(|(_, o)| o.same(&id)) {
                return Err(refuse(WriteError::IsAnotherOutput {
                    other: other.clone(),
                }));
            }
        }
        if !through {
            check_folder(path, &dest)?;
        }
        self.lock().outputs.push((path.to_owned(), id));
        Ok(Target {
            shown: path.to_owned(),
            dest,
            through,
        })
    }
}

/// What is at an output's path.
enum Kind {
    File,
    /// A FIFO or device node, and its name.
    Through(&'static str),
    /// A folder or socket, and its name.
    Refused(&'static str),
}

fn special(m: &std::fs::Metadata) -> Kind {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        let t = m.file_type();
        if t.is_fifo() {
            return Kind::Through("a FIFO");
        }
        if t.is_char_device() || t.is_block_device() {
            return Kind::Through("a device node");
        }
        if t.is_socket() {
            return Kind::Refused("a socket");
        }
    }
    if m.is_dir() {
        Kind::Refused("a folder")
    } else {
        Kind::File
    }
}

/// The destination's folder exists and takes a new file (a temporary one, made and removed
/// now, so that a run that works for minutes does not fail at its end on a folder it cannot
/// write).
fn check_folder(shown: &Path, dest: &Path) -> Result<()> {
    let dir = folder_of(dest);
    if !dir.is_dir() {
        // The nearest folder above that is there: a file where a folder should be is said.
        let file = dir.ancestors().find(|a| a.exists()).filter(|a| !a.is_dir());
        let why = match file {
            Some(file) => WriteError::FolderIsAFile {
                file: file.to_owned(),
            },
            None => WriteError::NoFolder {
                folder: dir.clone(),
            },
        };
        return Err(Error::write(shown, why));
    }
    tempfile::Builder::new()
        .prefix(".pantilt-check.")
        .tempfile_in(&dir)
        .map(drop)
        .map_err(|e| Error::io(shown, without_path(e)))
}

/// Temporary files not yet committed, for [`remove_unfinished_outputs`].
static LIVE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// Held while outputs are renamed into place, so that a forced exit waits for the renames.
static COMMITTING: Mutex<()> = Mutex::new(());

/// Set by [`remove_unfinished_outputs`]: from then on no output is made or committed.
static STOPPED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

fn stopped() -> bool {
    STOPPED.load(std::sync::atomic::Ordering::SeqCst)
}

fn live() -> MutexGuard<'static, Vec<PathBuf>> {
    LIVE.lock().unwrap_or_else(|e| e.into_inner())
}

/// Removes every temporary file of outputs not yet committed, for a process that exits at
/// once (a second signal, or a run that does not stop in time): no partial output is left,
/// and from then on no output is made or committed (a run still going gets
/// [`crate::Error::Interrupted`]). Waits for outputs being renamed into place to be done.
pub fn remove_unfinished_outputs() {
    let _committing = COMMITTING.lock();
    let mut live = live();
    STOPPED.store(true, std::sync::atomic::Ordering::SeqCst);
    for path in live.drain(..) {
        let _ = std::fs::remove_file(path);
    }
}

/// A temporary file, removed on drop unless it was persisted.
struct Temp(Option<TempPath>);

impl Temp {
    fn path(&self) -> &Path {
        self.0.as_deref().expect("not taken")
    }

    /// Renames it to `dest`.
    fn persist(mut self, dest: &Path) -> std::io::Result<()> {
        let path = self.0.take().expect("not taken");
        let name = path.to_path_buf();
        let result = path.persist(dest).map_err(|e| {
            // Put back, so that it is removed.
            self.0 = Some(e.path);
            e.error
        });
        if result.is_ok() {
            live().retain(|p| *p != name);
        }
        result
    }
}

impl Drop for Temp {
    fn drop(&mut self) {
        if let Some(p) = self.0.take() {
            let name = p.to_path_buf();
            drop(p);
            live().retain(|l| *l != name);
        }
    }
}

/// The file an output writes: a real one, or one that fails on purpose (tests). It reads
/// back too: E57's writer checks its pages' CRCs in place.
pub trait OutputFile: std::io::Read + Write + Seek + Send + Sync {}

impl OutputFile for File {}

/// A file that fails with "no space left" once `left` bytes are written: a full disk.
#[cfg(feature = "test-util")]
pub struct FailAfter {
    /// The file written.
    pub file: File,
    /// Bytes it takes before it fails.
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
impl std::io::Read for FailAfter {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.file.read(buf)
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
pub(crate) type OutputWriter = BufWriter<Box<dyn OutputFile>>;

/// An output being written: a buffered temporary file that becomes the destination once
/// finished and committed.
pub struct AtomicOutput {
    /// The temporary file, buffered.
    pub(crate) file: OutputWriter,
    pending: Pending,
}

/// An output's temporary file and its destination, apart from its writer (for writers, like
/// las's, that own the file while they write).
pub(crate) struct Pending {
    temp: Temp,
    target: Target,
}

impl AtomicOutput {
    /// Creates the temporary file of a checked output: beside its destination, or, for one
    /// written through, in the system's temporary folder.
    pub(crate) fn create(target: Target) -> Result<AtomicOutput> {
        Self::create_wrapped(target, |f| Box::new(f))
    }

    /// Like [`create`](Self::create) for a path claimed in a run of its own, the file wrapped
    /// by `wrap` (to inject faults).
    #[cfg(feature = "test-util")]
    pub fn create_with(
        dest: &Path,
        wrap: impl FnOnce(File) -> Box<dyn OutputFile>,
    ) -> Result<AtomicOutput> {
        let target = Files::new().claim_target(dest, Writes::Seeking, "test")?;
        Self::create_wrapped(target, wrap)
    }

    fn create_wrapped(
        target: Target,
        wrap: impl FnOnce(File) -> Box<dyn OutputFile>,
    ) -> Result<AtomicOutput> {
        let dir = if target.through {
            std::env::temp_dir()
        } else {
            folder_of(&target.dest)
        };
        let name = target
            .dest
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("out");
        // Made and registered under the registry's lock, so that no temporary file appears
        // after the process began removing them.
        let mut live = live();
        if stopped() {
            return Err(Error::Interrupted);
        }
        let (file, temp) = tempfile::Builder::new()
            .prefix(&format!(".{name}."))
            .suffix(".partial")
            .tempfile_in(&dir)
            .map_err(|e| Error::io(&target.shown, without_path(e)))?
            .into_parts();
        live.push(temp.to_path_buf());
        drop(live);
        Ok(AtomicOutput {
            file: BufWriter::with_capacity(1 << 20, wrap(file)),
            pending: Pending {
                temp: Temp(Some(temp)),
                target,
            },
        })
    }

    /// The folder its temporary file is in: beside the destination, on the same disk.
    pub(crate) fn folder(&self) -> PathBuf {
        self.pending
            .temp
            .path()
            .parent()
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
    }

    /// The destination path as given, for messages.
    pub(crate) fn shown(&self) -> &Path {
        &self.pending.target.shown
    }

    /// Wraps an I/O error with the destination's name.
    pub(crate) fn err(&self, e: std::io::Error) -> Error {
        Error::io(self.shown(), e)
    }

    /// Writes at an absolute position (to patch a header), then returns to the end.
    pub(crate) fn patch(&mut self, at: u64, bytes: &[u8]) -> Result<()> {
        let d = self.shown().to_owned();
        let io = |e| Error::io(&d, e);
        let end = self.file.stream_position().map_err(io)?;
        self.file.seek(std::io::SeekFrom::Start(at)).map_err(io)?;
        self.file.write_all(bytes).map_err(io)?;
        self.file.seek(std::io::SeekFrom::Start(end)).map_err(io)?;
        Ok(())
    }

    /// Flushes and closes the temporary file: the output is complete, to be committed with
    /// the run's others.
    pub(crate) fn finish(self) -> Result<Staged> {
        self.pending.finish(self.file)
    }

    /// Splits into the writer and the rest, for a writer that owns the file while it writes.
    pub(crate) fn into_parts(self) -> (OutputWriter, Pending) {
        (self.file, self.pending)
    }
}

impl Pending {
    /// The destination as given.
    pub(crate) fn shown(&self) -> &Path {
        &self.target.shown
    }

    /// Flushes and closes `file`, the writer of this output: complete, to be committed.
    pub(crate) fn finish(self, file: OutputWriter) -> Result<Staged> {
        let mut file = file
            .into_inner()
            .map_err(|e| Error::io(self.shown(), e.into_error()))?;
        file.flush().map_err(|e| Error::io(self.shown(), e))?;
        drop(file);
        Ok(self.closed())
    }

    /// The output complete, its file written, flushed and closed by a writer that owned it.
    pub(crate) fn closed(self) -> Staged {
        Staged {
            bytes: Bytes::File(self.temp),
            target: self.target,
        }
    }
}

/// A complete output, waiting to be committed with the run's others.
pub(crate) struct Staged {
    bytes: Bytes,
    target: Target,
}

enum Bytes {
    File(Temp),
    Memory(Vec<u8>),
}

impl std::fmt::Debug for Staged {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Staged({})", self.target.shown.display())
    }
}

impl Staged {
    /// Moves it into place: renamed over the destination (with the old file's permissions,
    /// or 0644), or, for a FIFO or device, its bytes written into it. There is no fsync: the
    /// rename makes the output appear whole or not at all to every reader, which is the
    /// promise; durability across a power cut is left to the filesystem, as `cp` leaves it.
    fn commit(self) -> Result<()> {
        let t = &self.target;
        let io = |e: std::io::Error| Error::io(&t.shown, e);
        match self.bytes {
            Bytes::File(temp) if t.through => {
                let mut from = File::open(temp.path()).map_err(io)?;
                let mut to = std::fs::OpenOptions::new()
                    .write(true)
                    .open(&t.dest)
                    .map_err(io)?;
                std::io::copy(&mut from, &mut to).map_err(io)?;
                to.flush().map_err(io)
            }
            Bytes::Memory(bytes) if t.through => {
                let mut to = std::fs::OpenOptions::new()
                    .write(true)
                    .open(&t.dest)
                    .map_err(io)?;
                to.write_all(&bytes).map_err(io)?;
                to.flush().map_err(io)
            }
            Bytes::Memory(_) => unreachable!("only outputs written through wait in memory"),
            Bytes::File(temp) => {
                // Temporary files are made 0600; the output gets the old file's mode, or a
                // plain 0644.
                #[cfg(unix)]
                {
                    use std::os::unix::fs::PermissionsExt;
                    let mode = std::fs::metadata(&t.dest).map_or(0o644, |m| m.permissions().mode());
                    std::fs::set_permissions(temp.path(), std::fs::Permissions::from_mode(mode))
                        .map_err(io)?;
                }
                temp.persist(&t.dest).map_err(io)
            }
        }
    }
}

/// Commits the complete outputs of one run together: every regular file renamed into place,
/// then the FIFOs and devices given their bytes.
pub(crate) fn commit_all(staged: Vec<Staged>) -> Result<()> {
    let (through, files): (Vec<Staged>, Vec<Staged>) =
        staged.into_iter().partition(|s| s.target.through);
    {
        let _committing = COMMITTING.lock();
        if stopped() {
            return Err(Error::Interrupted);
        }
        for s in files {
            s.commit()?;
        }
    }
    for s in through {
        if stopped() {
            return Err(Error::Interrupted);
        }
        s.commit()?;
    }
    Ok(())
}

/// The whole-file outputs of one run (images, a rig file, a report), checked before the work
/// and committed together after it.
#[derive(Debug)]
pub struct Outputs {
    files: Files,
    claimed: Vec<Target>,
    staged: Vec<Staged>,
}

impl Outputs {
    /// Outputs of the run whose files `files` knows.
    pub fn new(files: &Files) -> Outputs {
        Outputs {
            files: files.clone(),
            claimed: Vec::new(),
            staged: Vec::new(),
        }
    }

    /// Checks and claims `path` (a format written front to back: images, JSON, TOML),
    /// before the work.
    pub fn claim(&mut self, path: &Path, format: &'static str) -> Result<()> {
        let target = self.files.claim_target(path, Writes::FrontToBack, format)?;
        self.claimed.push(target);
        Ok(())
    }

    /// The bytes of the output claimed at `path`: written to its temporary file now
    /// (complete and flushed; a full disk fails here, before any output is committed), or
    /// kept in memory for a FIFO or device, until [`Outputs::commit`].
    pub fn put(&mut self, path: &Path, bytes: Vec<u8>) -> Result<()> {
        let at = self
            .claimed
            .iter()
            .position(|t| t.shown == path)
            .expect("an output is claimed before it is put");
        let target = self.claimed.remove(at);
        if target.through {
            self.staged.push(Staged {
                bytes: Bytes::Memory(bytes),
                target,
            });
            return Ok(());
        }
        let mut out = AtomicOutput::create(target)?;
        out.file.write_all(&bytes).map_err(|e| out.err(e))?;
        self.staged.push(out.finish()?);
        Ok(())
    }

    /// Writes every output put, together: every regular file renamed into place, then the
    /// FIFOs and devices given their bytes.
    pub fn commit(self) -> Result<()> {
        commit_all(self.staged)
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
        // tempfile's own error hides the cause's code: keep its words (`Too many open files
        // (os error 24)`), without the temporary name it appends.
        None => {
            let mut message = e.to_string();
            if let Some(at) = message.find(" at path ") {
                message.truncate(at);
            }
            std::io::Error::new(e.kind(), message)
        }
    }
}
