//! The streaming conversion: a reader thread fills chunks of samples ([`crate::stream`]), the
//! calling thread classifies and transforms them, a writer thread writes the points. Chunks
//! are bounded and recycled, so memory stays flat whatever the input size; every sample read
//! is either written or counted as dropped, by reason.

use std::fmt;
use std::path::Path;
use std::str::FromStr;
use std::sync::mpsc::{channel, sync_channel, Receiver, SyncSender};
use std::thread;

use crate::backend::{Backend, BackendKind, Samples};
use crate::cancel::Cancel;
use crate::cpu::transform::CpuKernel;
use crate::error::{Error, Result};
use crate::gpu::GpuOptions;
use crate::io::{self, Batch, Chunk, Field, InputOptions, OutputFormat, OutputOptions, PointSink};
use crate::kernel::{Invalid, KernelParams};
use crate::rig::Rig;
use crate::sample::Point;
use crate::stream::{Chunks, ProgressFn, SourceInfo, DEFAULT_CHUNK};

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
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Frame {
    /// The design document's: x forward, y right, z up.
    #[default]
    Seed,
    /// x forward, y left, z up (ROS REP-103; what CloudCompare and Open3D expect): y negated.
    Flu,
}

impl Frame {
    /// The names [`Frame::from_str`] takes.
    pub const NAMES: [&'static str; 2] = ["seed", "flu"];

    /// A line for a file's header comment saying what the coordinates are.
    pub fn describe(self) -> &'static str {
        match self {
            Frame::Seed => "pantilt: frame seed (x forward, y right, z up), metres",
            Frame::Flu => "pantilt: frame flu (x forward, y left, z up), metres",
        }
    }
}

impl FromStr for Frame {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "seed" => Ok(Frame::Seed),
            "flu" => Ok(Frame::Flu),
            _ => Err(format!("'{s}' is not a frame (seed, flu)")),
        }
    }
}

/// How to convert. `Default` converts with the default rig on the best backend, dropping
/// invalid samples, in the seed frame, writing intensity when the input has it.
#[derive(Clone, Default)]
pub struct ConvertOptions {
    /// The rig that turns samples into points.
    pub rig: Rig,
    /// How to read the input ([`convert_file`] only).
    pub input: InputOptions,
    /// How to write the output ([`convert_file`] only).
    pub output: OutputOptions,
    /// Per-point fields besides x, y, z; `None`: intensity when the input has it
    /// ([`convert_file`] only: [`convert`] writes the fields its sink was opened with).
    pub fields: Option<Vec<Field>>,
    /// What happens to invalid samples.
    pub policy: Policy,
    /// The frame of the points.
    pub frame: Frame,
    /// Where the transform runs ([`convert_file`] only).
    pub backend: BackendKind,
    /// Which GPU, when one is used ([`convert_file`] only).
    pub gpu: GpuOptions,
    /// Which CPU kernel, when the CPU is used ([`convert_file`] only).
    pub cpu_kernel: CpuKernel,
    /// Samples per chunk; 0: [`DEFAULT_CHUNK`].
    pub chunk: usize,
    /// Stops the run (the output is not written).
    pub cancel: Cancel,
    /// Told after each chunk.
    pub progress: Option<ProgressFn>,
}

impl fmt::Debug for ConvertOptions {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ConvertOptions")
            .field("rig", &self.rig)
            .field("input", &self.input)
            .field("output", &self.output)
            .field("fields", &self.fields)
            .field("policy", &self.policy)
            .field("frame", &self.frame)
            .field("backend", &self.backend)
            .field("chunk", &self.chunk)
            .finish_non_exhaustive()
    }
}

/// The books of a run: `read == written + dropped()` always holds at the end.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// Samples read.
    pub read: u64,
    /// Points written.
    pub written: u64,
    /// Of `written`, the invalid samples kept as NaN points ([`Policy::Keep`]).
    pub kept_nan: u64,
    /// Dropped samples, by reason, in the order of [`Invalid::ALL`] (index: reason code − 1).
    pub dropped: [u64; 5],
}

impl Counts {
    /// Samples dropped, all reasons.
    pub fn dropped(&self) -> u64 {
        self.dropped.iter().sum()
    }

    /// Counts one dropped sample.
    pub fn add_dropped(&mut self, why: Invalid) {
        self.dropped[why.code() as usize - 1] += 1;
    }

    /// The dropped counts with their reasons, non-zero ones only.
    pub fn dropped_by_reason(&self) -> Vec<(Invalid, u64)> {
        Invalid::ALL
            .iter()
            .zip(self.dropped)
            .filter(|(_, n)| *n > 0)
            .map(|(&w, n)| (w, n))
            .collect()
    }
}

impl fmt::Display for Counts {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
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

/// Converts the scan at `input` (`-`: standard input) to the point cloud `output`, whose
/// extension picks the format, on the backend `opts.backend` asks for. The output appears only
/// when the run succeeds.
///
/// ```
/// # let dir = tempfile::tempdir()?;
/// # let (scan, cloud) = (dir.path().join("scan.csv"), dir.path().join("scan.ply"));
/// std::fs::write(&scan, "pan,tilt,distance\n0,0,2.5\n90,10,1.2\n")?;
/// let counts = pantilt::convert_file(&scan, &cloud, &pantilt::ConvertOptions::default())?;
/// assert_eq!((counts.read, counts.written), (2, 2));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn convert_file(input: &Path, output: &Path, opts: &ConvertOptions) -> Result<Counts> {
    let mut backend = Backend::open(opts.backend, &opts.gpu, opts.cpu_kernel)?;
    convert_file_on(input, output, &mut backend, opts)
}

/// [`convert_file`] on a backend already open (to convert many files on one GPU context).
pub fn convert_file_on(
    input: &Path,
    output: &Path,
    backend: &mut Backend,
    opts: &ConvertOptions,
) -> Result<Counts> {
    // What the output can hold is checked before any work.
    let format = OutputFormat::from_path(output)?;
    if opts.policy == Policy::Keep && !format.holds_nan() {
        return Err(Error::NanNotHeld {
            path: output.to_owned(),
            format: format.name(),
        });
    }
    let (path, in_opts) = (input.to_owned(), opts.input.clone());
    let mut chunks = Chunks::open(
        Box::new(move || io::open_source(&path, &in_opts)),
        chunk_len(opts),
        &opts.cancel,
    );
    let info = chunks.info()?.clone();
    let fields = opts.fields.clone().unwrap_or_else(|| {
        if info.has_intensity {
            vec![Field::Intensity]
        } else {
            Vec::new()
        }
    });
    let sink = io::open_sink(output, &opts.output, &fields)?;
    run(chunks, &info, sink, backend, opts)
}

/// Converts everything `source` yields into `sink`, writing the sink's fields. On any error,
/// or when `opts.cancel` is cancelled, the sink is dropped unfinished, which removes its
/// temporary file. Of `opts`, this uses the rig, policy, frame, chunk, cancel and progress.
pub fn convert(
    source: Box<dyn io::SampleSource + Send>,
    sink: Box<dyn PointSink>,
    backend: &mut Backend,
    opts: &ConvertOptions,
) -> Result<Counts> {
    let mut chunks = Chunks::new(source, chunk_len(opts), &opts.cancel);
    let info = chunks.info()?.clone();
    run(chunks, &info, sink, backend, opts)
}

fn chunk_len(opts: &ConvertOptions) -> usize {
    if opts.chunk == 0 {
        DEFAULT_CHUNK
    } else {
        opts.chunk
    }
}

/// Messages to the writer thread.
enum ToWriter {
    Batch(Batch),
    /// All batches sent: finish the file.
    Finish,
}

fn run(
    mut chunks: Chunks,
    info: &SourceInfo,
    sink: Box<dyn PointSink>,
    backend: &mut Backend,
    opts: &ConvertOptions,
) -> Result<Counts> {
    let fields = sink.fields().to_vec();
    if fields.contains(&Field::Intensity) && !info.has_intensity {
        return Err(Error::NoIntensity {
            path: info.path.clone(),
        });
    }
    let (to_writer, free, writer) = spawn_writer(sink);
    let k = KernelParams::new(&opts.rig);
    let mut counts = Counts::default();
    // Reason codes (`Rig::reason_code`), one per sample of the chunk.
    let mut why: Vec<u8> = Vec::new();
    let result = (|| -> Result<()> {
        while let Some((chunk, progress)) = chunks.next_chunk()? {
            let first = counts.read;
            let n = chunk.samples.len();
            why.resize(n, 0);
            let mut batch = free.try_recv().unwrap_or_default();
            batch.clear();
            // The transform writes straight into the batch, which is then compacted in place.
            batch.points.resize(n, Point::default());
            let input = Samples {
                samples: &chunk.samples,
                packed: chunk.packed_records(),
            };
            let any_invalid = backend.transform_classify(&k, input, &mut batch.points, &mut why)?;
            if any_invalid && opts.policy == Policy::Strict {
                let i = why.iter().position(|&c| c != 0).unwrap();
                return Err(Error::InvalidSample {
                    path: info.path.clone(),
                    place: info.place(&chunk, i, first + i as u64),
                    reason: Invalid::from_code(why[i]).unwrap(),
                    sample: chunk.samples[i],
                });
            }
            let why = any_invalid.then_some(&why[..]);
            fill_batch(&mut batch, &mut counts, opts, &fields, &chunk, why, first);
            counts.read += n as u64;
            if to_writer.send(ToWriter::Batch(batch)).is_err() {
                break; // the writer failed; its error is reported below
            }
            chunks.recycle(chunk);
            if let Some(p) = &opts.progress {
                p(progress);
            }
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
        .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
    result?;
    written?;
    debug_assert_eq!(counts.read, counts.written + counts.dropped());
    Ok(counts)
}

/// Keeps the chunk's points that are kept (all of them under [`Policy::Keep`], the invalid
/// ones as NaN) in `batch.points`, which holds one point per sample on entry, adds their
/// fields, and counts what is dropped. `why` holds the samples' reason codes, or is `None`
/// when every sample is valid.
fn fill_batch(
    batch: &mut Batch,
    counts: &mut Counts,
    opts: &ConvertOptions,
    fields: &[Field],
    chunk: &Chunk,
    why: Option<&[u8]>,
    first: u64,
) {
    let flip = opts.frame == Frame::Flu;
    if !flip && fields.is_empty() && why.is_none() {
        // The common case: every sample valid, points as computed.
        counts.written += batch.points.len() as u64;
        return;
    }
    let rig = &opts.rig;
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
        for f in fields {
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

/// The writer thread: writes batches, finishes the file on [`ToWriter::Finish`], and drops
/// the sink unfinished (removing its temporary file) if the channel closes without it.
fn spawn_writer(
    mut sink: Box<dyn PointSink>,
) -> (
    SyncSender<ToWriter>,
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
