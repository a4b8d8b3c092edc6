//! The one chunk loop: a reader thread opens the source and fills bounded chunks of samples,
//! which the caller takes in turn and hands back for reuse. Every streaming job — convert, info,
//! render, range image — reads through it, so each honours the cancel token (checked at least
//! every 50 ms, even while the reader waits on a pipe or a serial port that has sent nothing
//! yet) and reports progress the same way.

use std::path::PathBuf;
use std::sync::mpsc::{channel, sync_channel, Receiver, RecvTimeoutError, Sender};
use std::sync::Arc;
use std::thread;
use std::time::Duration;

use crate::cancel::Cancel;
use crate::error::{Error, Result};
use crate::io::source::{BadLine, Chunk, ReadReport, SampleSource, Source};
use crate::rig::{HeaderUnits, Rig, UnitsUsed};
use crate::sample::{Place, Sample, Sweep};

/// Samples per chunk by default: 256 Ki samples is 3 MiB in and 3 MiB out, and a run holds
/// about eight chunks in flight.
pub const DEFAULT_CHUNK: usize = 1 << 18;

/// How often a wait looks at the cancel token.
const POLL: Duration = Duration::from_millis(50);

/// Where a run is: samples read so far and input bytes consumed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Progress {
    /// Samples read.
    pub samples: u64,
    /// Input bytes consumed.
    pub bytes: u64,
    /// Bad lines (raw records) skipped so far.
    pub bad_lines: u64,
}

/// What a job read from its input besides the samples it used: how many, what the reader saw
/// besides them (bad lines, banners, repeated headers, rows left out), and the units.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct InputSummary {
    /// Samples read.
    pub samples: u64,
    /// What the reader saw besides samples.
    pub report: ReadReport,
    /// The units the input was read with, and where each came from.
    pub units: Option<UnitsUsed>,
}

/// Told of progress after each chunk (a progress bar, a log line). Shared, so options holding
/// one can be cloned.
pub type ProgressFn = Arc<dyn Fn(Progress) + Send + Sync>;

/// What the reader knows of its source once it is open.
#[derive(Clone, Debug)]
pub(crate) struct SourceInfo {
    /// The input's name for messages.
    pub(crate) path: PathBuf,
    /// Whether chunks carry intensity.
    pub(crate) has_intensity: bool,
    /// Bytes per record, for raw records.
    pub(crate) record_len: Option<usize>,
    /// The units a text header names.
    pub(crate) header_units: HeaderUnits,
    /// The input's columns.
    pub(crate) columns: Vec<String>,
    /// The column whose values chunks carry as keys.
    pub(crate) key_column: Option<String>,
}

impl SourceInfo {
    /// Where sample `i` of `chunk`, the `index`-th of the input (0-based), is in the input:
    /// its line for text, its first byte for raw records.
    pub(crate) fn place(&self, chunk: &Chunk, i: usize, index: u64) -> Place {
        if let Some(&line) = chunk.lines.as_ref().and_then(|l| l.get(i)) {
            return Place::Line(line);
        }
        let record = chunk
            .records
            .as_ref()
            .and_then(|r| r.get(i).copied())
            .unwrap_or(index);
        match self.record_len {
            Some(len) => Place::Byte(record * len as u64),
            None => Place::Index(index),
        }
    }
}

enum Msg {
    Open(SourceInfo),
    /// A chunk, the bytes consumed, and the bad lines skipped after it with the last one.
    Chunk(Chunk, u64, u64, Option<BadLine>),
    /// The input is done; what the source saw besides samples.
    Done(ReadReport),
    Failed(Error),
}

/// A function that opens a source, run on the reader thread.
pub(crate) type Opener = Box<dyn FnOnce() -> Result<Source> + Send>;

/// Chunks from a source, read on their own thread.
pub(crate) struct Chunks {
    rx: Receiver<Msg>,
    recycle: Sender<Chunk>,
    cancel: Cancel,
    info: Option<SourceInfo>,
    report: Option<ReadReport>,
    units: Option<UnitsUsed>,
    /// Samples handed out so far.
    read: u64,
    /// The last bad line skipped so far.
    last_bad_line: Option<BadLine>,
}

impl Chunks {
    /// Reads `source` in chunks of up to `max` samples.
    pub(crate) fn new(source: Source, max: usize, cancel: &Cancel) -> Chunks {
        Chunks::open(Box::new(move || Ok(source)), max, cancel)
    }

    /// Opens the source with `open` on the reader thread (so that a source that blocks while
    /// opening, such as a text scan waiting for its header on a pipe, can still be cancelled),
    /// then reads it in chunks of up to `max` samples.
    pub(crate) fn open(open: Opener, max: usize, cancel: &Cancel) -> Chunks {
        let (tx, rx) = sync_channel::<Msg>(2);
        let (recycle_tx, recycle_rx) = channel::<Chunk>();
        let max = max.max(1);
        // Detached, not joined: when the run ends early it may be blocked on a pipe, and it
        // stops by itself at its next send.
        thread::spawn(move || {
            let mut source: Box<dyn SampleSource + Send> = match open() {
                Ok(s) => s.0,
                Err(e) => {
                    let _ = tx.send(Msg::Failed(e));
                    return;
                }
            };
            let info = SourceInfo {
                path: source.path().to_owned(),
                has_intensity: source.has_intensity(),
                record_len: source.record_len(),
                header_units: source.header_units(),
                columns: source.columns(),
                key_column: source.key_column(),
            };
            if tx.send(Msg::Open(info)).is_err() {
                return;
            }
            loop {
                let mut chunk = recycle_rx.try_recv().unwrap_or_default();
                match source.read_chunk(&mut chunk, max) {
                    Ok(0) => {
                        let _ = tx.send(Msg::Done(source.report()));
                        return;
                    }
                    Ok(_) => {
                        let report = source.report();
                        let (bytes, bad) = (source.bytes_read(), report.bad_lines);
                        let msg = Msg::Chunk(chunk, bytes, bad, report.last_bad_line);
                        if tx.send(msg).is_err() {
                            return;
                        }
                    }
                    Err(e) => {
                        let _ = tx.send(Msg::Failed(e));
                        return;
                    }
                }
            }
        });
        Chunks {
            rx,
            recycle: recycle_tx,
            cancel: cancel.clone(),
            info: None,
            report: None,
            units: None,
            read: 0,
            last_bad_line: None,
        }
    }

    /// Waits for the next message, looking at the cancel token meanwhile; `None` at the end.
    fn recv(&self) -> Result<Option<Msg>> {
        loop {
            self.cancel.check()?;
            match self.rx.recv_timeout(POLL) {
                Ok(Msg::Failed(e)) => return Err(e),
                Ok(m) => {
                    self.cancel.check()?;
                    return Ok(Some(m));
                }
                Err(RecvTimeoutError::Timeout) => continue,
                Err(RecvTimeoutError::Disconnected) => return Ok(None),
            }
        }
    }

    /// The source, once open (waits for the reader to open it).
    pub(crate) fn info(&mut self) -> Result<&SourceInfo> {
        if self.info.is_none() {
            match self.recv()? {
                Some(Msg::Open(info)) => self.info = Some(info),
                _ => unreachable!("the reader sends the source first"),
            }
        }
        Ok(self.info.as_ref().unwrap())
    }

    /// The rig to read this input with: `rig` with the units its header names (an error
    /// naming the input where they contradict the rig's), and the units used, with where
    /// each came from. The one prologue of every job.
    pub(crate) fn rig_for(&mut self, rig: &Rig) -> Result<(Rig, UnitsUsed)> {
        let info = self.info()?;
        let (rig, units) = rig
            .units_for(&info.header_units, &info.path)
            .map_err(|source| Error::RigForInput {
                path: info.path.clone(),
                source,
            })?;
        self.units = Some(units.clone());
        Ok((rig, units))
    }

    /// What was read: known once [`Chunks::next_chunk`] has said the input is done.
    pub(crate) fn summary(&self) -> InputSummary {
        InputSummary {
            samples: self.read,
            report: self.report(),
            units: self.units.clone(),
        }
    }

    /// The next chunk and the progress after it; `None` at the end of the input.
    pub(crate) fn next_chunk(&mut self) -> Result<Option<(Chunk, Progress)>> {
        self.info()?;
        match self.recv()? {
            Some(Msg::Chunk(chunk, bytes, bad_lines, last_bad)) => {
                self.last_bad_line = last_bad;
                self.read += chunk.samples.len() as u64;
                let progress = Progress {
                    samples: self.read,
                    bytes,
                    bad_lines,
                };
                Ok(Some((chunk, progress)))
            }
            Some(Msg::Done(report)) => {
                self.report = Some(report);
                Ok(None)
            }
            None => Ok(None),
            Some(_) => unreachable!("the source is sent once"),
        }
    }

    /// What the source saw besides samples: bad lines, repeated headers, rows left out. Known
    /// once [`Chunks::next_chunk`] has said the input is done.
    pub(crate) fn report(&self) -> ReadReport {
        self.report.clone().unwrap_or_default()
    }

    /// The last bad line skipped up to the chunk last handed out.
    pub(crate) fn last_bad_line(&self) -> Option<&BadLine> {
        self.last_bad_line.as_ref()
    }

    /// Hands a chunk back for the reader to fill again.
    pub(crate) fn recycle(&self, chunk: Chunk) {
        let _ = self.recycle.send(chunk);
    }
}

/// Every sample `chunks` yields, in memory, and what was read. Memory is reserved fallibly,
/// chunk by chunk: an input too large for it (`/dev/zero` as f32 records) fails with
/// [`Error::OutOfMemory`] instead of aborting the process.
pub(crate) fn collect(
    chunks: &mut Chunks,
    progress: Option<&ProgressFn>,
) -> Result<(Vec<Sample>, InputSummary)> {
    let (samples, _, summary) = collect_swept(chunks, progress, None)?;
    Ok((samples, summary))
}

/// The most samples of one input a command holds, and why, where it has a most.
pub(crate) type Most = Option<(u64, &'static str)>;

/// [`collect`], and each sample's sweep where the chunks carry them
/// ([`crate::InputOptions::sweeps`]); more than `most` samples is an error naming the input.
pub(crate) fn collect_swept(
    chunks: &mut Chunks,
    progress: Option<&ProgressFn>,
    most: Most,
) -> Result<(Vec<Sample>, Option<Vec<Sweep>>, InputSummary)> {
    let mut all: Vec<Sample> = Vec::new();
    let mut sweeps: Option<Vec<Sweep>> = None;
    while let Some((chunk, done)) = chunks.next_chunk()? {
        if let Some(p) = progress {
            p(done);
        }
        let n = all.len() + chunk.samples.len();
        if let Some((most, why)) = most {
            if n as u64 > most {
                return Err(Error::TooManySamples {
                    path: chunks.info()?.path.clone(),
                    most,
                    why,
                });
            }
        }
        let more = all.try_reserve(chunk.samples.len()).is_ok()
            && chunk.sweeps().is_none_or(|s| {
                sweeps
                    .get_or_insert_with(Vec::new)
                    .try_reserve(s.len())
                    .is_ok()
            });
        if !more {
            return Err(Error::OutOfMemory {
                path: chunks.info()?.path.clone(),
                samples: n as u64,
                bytes: (n * std::mem::size_of::<Sample>()) as u64,
            });
        }
        all.extend_from_slice(&chunk.samples);
        if let (Some(all), Some(s)) = (&mut sweeps, chunk.sweeps()) {
            all.extend_from_slice(s);
        }
        chunks.recycle(chunk);
    }
    Ok((all, sweeps, chunks.summary()))
}

/// Reads the scan at `path` (`-`: standard input) into its raw samples, in the units they
/// were recorded in (a header's units are not applied: they are in the summary's `units`, to
/// give a rig with [`Rig::with_header_units`]), with what was read besides them; `cancel`
/// stops it.
pub fn read_samples(
    path: &std::path::Path,
    opts: &crate::io::source::InputOptions,
    cancel: &Cancel,
) -> Result<(Vec<Sample>, InputSummary)> {
    let (path, opts) = (path.to_owned(), opts.clone());
    let open = Box::new(move || Source::open(&path, &opts));
    let mut chunks = Chunks::open(open, DEFAULT_CHUNK, cancel);
    chunks.rig_for(&Rig::default())?;
    collect(&mut chunks, None)
}
