//! The streaming conversion: a reader thread fills chunks of samples, the calling thread
//! classifies and transforms them, a writer thread writes the points. Chunks are bounded and
//! recycled, so memory stays flat whatever the input size; every sample read is either
//! written or counted as dropped, by reason.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, sync_channel, Receiver, RecvTimeoutError, Sender};
use std::thread;
use std::time::Duration;

use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::io::{Batch, Chunk, Field, PointSink, SampleSource};
use crate::rig::{Invalid, Rig};

use crate::types::{Point, Sample};

/// Set by a signal handler to stop a conversion at the next chunk; the output is not written.
pub static STOP: AtomicBool = AtomicBool::new(false);

/// Samples per chunk by default: 256 Ki samples is 3 MiB in and 3 MiB out, and a run holds
/// about eight chunks in flight.
pub const DEFAULT_CHUNK: usize = 1 << 18;

/// What happens to invalid samples (non-finite, no return, out of range).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Policy {
    /// Drop them and count them by reason.
    #[default]
    Drop,
    /// Fail on the first one; no output is written.
    Strict,
    /// Keep them as NaN points, so that an organized scan keeps its grid.
    Keep,
}

/// The frame the points are written in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Frame {
    /// The design document's: x forward, y right, z up.
    #[default]
    Seed,
    /// x forward, y left, z up (ROS REP-103; what CloudCompare and Open3D expect): y negated.
    Flu,
}

/// How to convert.
#[derive(Clone, Debug)]
pub struct Options {
    pub chunk: usize,
    pub policy: Policy,
    pub frame: Frame,
    pub fields: Vec<Field>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            chunk: DEFAULT_CHUNK,
            policy: Policy::Drop,
            frame: Frame::Seed,
            fields: Vec::new(),
        }
    }
}

/// The books of a run: `read == written + dropped()` always holds at the end.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    pub read: u64,
    pub written: u64,
    /// Of `written`, the invalid samples kept as NaN points (`--keep-invalid`).
    pub kept_nan: u64,
    /// Dropped samples, by reason, in the order of [`Invalid::ALL`] (index: reason code − 1).
    pub dropped: [u64; 5],
}

impl Counts {
    pub fn dropped(&self) -> u64 {
        self.dropped.iter().sum()
    }

    pub fn add_dropped(&mut self, why: Invalid) {
        self.dropped[Invalid::ALL.iter().position(|&w| w == why).unwrap()] += 1;
    }

    /// The dropped counts with their reasons, non-zero ones only.
    pub fn dropped_by_reason(&self) -> Vec<(&'static str, u64)> {
        Invalid::ALL
            .iter()
            .zip(self.dropped)
            .filter(|(_, n)| *n > 0)
            .map(|(w, n)| (w.name(), n))
            .collect()
    }
}

impl std::fmt::Display for Counts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "read {}, written {}, dropped {}",
            self.read,
            self.written,
            self.dropped()
        )?;
        let why = self.dropped_by_reason();
        if !why.is_empty() {
            let parts: Vec<String> = why.iter().map(|(w, n)| format!("{w} {n}")).collect();
            write!(f, " ({})", parts.join(", "))?;
        }
        if self.kept_nan > 0 {
            write!(f, "; {} invalid kept as NaN points", self.kept_nan)?;
        }
        Ok(())
    }
}

/// Progress reports: samples read so far and input bytes consumed.
pub type Progress<'a> = &'a mut dyn FnMut(u64, u64);

/// Messages to the writer thread.
enum ToWriter {
    Batch(Batch),
    /// All batches sent: finish the file.
    Finish,
}

/// Converts everything `source` yields into `sink`. On any error, or when [`STOP`] is set,
/// the sink is dropped unfinished, which removes its temporary file.
pub fn convert(
    source: Box<dyn SampleSource + Send>,
    rig: &Rig,
    backend: &mut Backend,
    sink: Box<dyn PointSink>,
    opts: &Options,
    progress: Progress,
) -> Result<Counts> {
    let path = source.path().to_owned();
    let has_intensity = source.has_intensity();
    if opts.fields.contains(&Field::Intensity) && !has_intensity {
        return Err(Error::Output(format!(
            "{}: the input has no intensity (or strength) column to write",
            path.display()
        )));
    }
    let (chunks, recycle) = spawn_reader(source, opts.chunk.max(1));
    let (to_writer, free, writer) = spawn_writer(sink);

    let k = rig.kernel_params();
    let limits = rig.raw_limits();
    let mut counts = Counts::default();
    // Reason codes ([`Rig::reason_code`]), one per sample of the chunk.
    let mut why: Vec<u8> = Vec::new();
    let result = (|| -> Result<()> {
        loop {
            // Wake every 50 ms to honour a signal even while the reader waits on a pipe.
            let msg = match chunks.recv_timeout(Duration::from_millis(50)) {
                Ok(m) => m,
                Err(RecvTimeoutError::Timeout) => {
                    if STOP.load(Ordering::Relaxed) {
                        return Err(Error::Interrupted);
                    }
                    continue;
                }
                Err(RecvTimeoutError::Disconnected) => break,
            };
            if STOP.load(Ordering::Relaxed) {
                return Err(Error::Interrupted);
            }
            let (chunk, bytes) = msg?;
            let first = counts.read;
            let n = chunk.samples.len();
            why.resize(n, 0);
            let mut batch = free.try_recv().unwrap_or_default();
            batch.clear();
            // The transform writes straight into the batch, which is then compacted in place.
            batch.points.resize(n, Point::default());
            let any_invalid =
                backend.transform_classify(&k, &limits, &chunk, &mut batch.points, &mut why)?;
            if any_invalid && opts.policy == Policy::Strict {
                let i = why.iter().position(|&c| c != 0).unwrap();
                let reason = Invalid::from_code(why[i]).unwrap();
                return Err(invalid_error(
                    &path,
                    first + i as u64,
                    reason,
                    &chunk.samples[i],
                ));
            }
            let why = any_invalid.then_some(&why[..]);
            fill_batch(&mut batch, &mut counts, rig, opts, &chunk, why, first);
            counts.read += n as u64;
            if to_writer.send(ToWriter::Batch(batch)).is_err() {
                break; // the writer failed; its error is reported below
            }
            let _ = recycle.send(chunk);
            progress(counts.read, bytes);
        }
        Ok(())
    })();
    drop(chunks);
    if result.is_ok() {
        let _ = to_writer.send(ToWriter::Finish);
    }
    drop(to_writer);
    let written = writer
        .join()
        .unwrap_or_else(|_| Err(Error::Output("the writer thread panicked".into())));
    result?;
    written?;
    debug_assert_eq!(counts.read, counts.written + counts.dropped());
    Ok(counts)
}

fn invalid_error(path: &std::path::Path, index: u64, why: Invalid, s: &Sample) -> Error {
    Error::InvalidSample {
        path: path.to_owned(),
        index,
        reason: why.name(),
        detail: format!(
            "distance {}, pan {}, tilt {} (--strict stops at any invalid sample)",
            s.distance, s.pan, s.tilt
        ),
    }
}

/// Keeps the chunk's points that are kept (all of them under [`Policy::Keep`], the invalid
/// ones as NaN) in `batch.points`, which holds one point per sample on entry, adds their
/// fields, and counts what is dropped. `why` holds the samples' reason codes, or is `None`
/// when every sample is valid.
fn fill_batch(
    batch: &mut Batch,
    counts: &mut Counts,
    rig: &Rig,
    opts: &Options,
    chunk: &Chunk,
    why: Option<&[u8]>,
    first: u64,
) {
    let flip = opts.frame == Frame::Flu;
    if !flip && opts.fields.is_empty() && why.is_none() {
        // The common case: every sample valid, points as computed.
        counts.written += batch.points.len() as u64;
        return;
    }
    let mut kept = 0;
    for i in 0..chunk.samples.len() {
        let code = why.map_or(0, |w| w[i]);
        let p = match (code, opts.policy) {
            (0, _) => batch.points[i],
            (_, Policy::Keep) => {
                counts.kept_nan += 1;
                Point::NAN
            }
            (code, _) => {
                counts.dropped[code as usize - 1] += 1;
                continue;
            }
        };
        batch.points[kept] = if flip { Point::new(p.x, -p.y, p.z) } else { p };
        kept += 1;
        let s = &chunk.samples[i];
        for f in &opts.fields {
            match f {
                Field::Intensity => batch
                    .intensity
                    .push(chunk.intensity.as_ref().map_or(f32::NAN, |v| v[i])),
                Field::Range => batch.range.push(rig.distance_m(s.distance as f64) as f32),
                Field::Pan => batch.pan.push(rig.pan_rad(s.pan as f64) as f32),
                Field::Tilt => batch.tilt.push(rig.tilt_rad(s.tilt as f64) as f32),
                Field::Index => batch.index.push(first + i as u64),
            }
        }
    }
    batch.points.truncate(kept);
    counts.written += kept as u64;
}

type ChunkMsg = Result<(Chunk, u64)>;

/// The reader thread. It is detached, not joined: when the run ends early it may be blocked
/// on a pipe, and it stops by itself at its next send.
fn spawn_reader(
    mut source: Box<dyn SampleSource + Send>,
    max: usize,
) -> (Receiver<ChunkMsg>, Sender<Chunk>) {
    let (tx, rx) = sync_channel::<ChunkMsg>(2);
    let (recycle_tx, recycle_rx) = channel::<Chunk>();
    thread::spawn(move || loop {
        let mut chunk = recycle_rx.try_recv().unwrap_or_default();
        match source.read_chunk(&mut chunk, max) {
            Ok(0) => break,
            Ok(_) => {
                if tx.send(Ok((chunk, source.bytes_read()))).is_err() {
                    break;
                }
            }
            Err(e) => {
                let _ = tx.send(Err(e));
                break;
            }
        }
    });
    (rx, recycle_tx)
}

/// The writer thread: writes batches, finishes the file on [`ToWriter::Finish`], and drops
/// the sink unfinished (removing its temporary file) if the channel closes without it.
fn spawn_writer(
    mut sink: Box<dyn PointSink>,
) -> (
    std::sync::mpsc::SyncSender<ToWriter>,
    Receiver<Batch>,
    thread::JoinHandle<Result<()>>,
) {
    let (tx, rx) = sync_channel::<ToWriter>(2);
    let (free_tx, free_rx) = channel::<Batch>();
    let handle = thread::spawn(move || {
        for msg in rx {
            match msg {
                ToWriter::Batch(b) => {
                    sink.write(&b)?;
                    let _ = free_tx.send(b);
                }
                ToWriter::Finish => return sink.finish(),
            }
        }
        Ok(())
    });
    (tx, free_rx, handle)
}
