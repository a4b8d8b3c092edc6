//! The streaming conversion: a reader thread fills chunks of samples ([`crate::stream`]), the
//! calling thread classifies and transforms them, a writer thread writes the points. Chunks
//! are bounded and recycled, so memory stays flat whatever the input size; every sample read
//! is either written or counted as dropped, by reason.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::mpsc::{channel, sync_channel, Receiver, SyncSender};
use std::thread;

use crate::backend::{Backend, BackendKind, Samples};
use crate::cancel::Cancel;
use crate::cpu::transform::CpuKernel;
use crate::error::{Error, Result};
use crate::gpu::GpuOptions;
use crate::io::output::{commit_all, AtomicOutput, Files, Staged, Target};
use crate::io::sink::{
    self, Batch, Field, OutputFormat, OutputOptions, PointSink, Sink, SinkReport, StationMeta,
    WriteError,
};
use crate::io::source::{
    BadLine, Chunk, InputOptions, KeyColumn, ReadReport, Source, BAD_LINE_EXAMPLES,
};
use crate::kernel::KernelParams;
use crate::rig::{Rig, UnitsUsed};
use crate::sample::{Invalid, Place, Point, Sample, Sweep};
use crate::stream::{Chunks, Opener, Progress, ProgressFn, SourceInfo, DEFAULT_CHUNK};

/// Why a scan cannot be converted as asked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ScanError {
    /// An invalid sample where the policy is to fail on the first one.
    #[error(
        "{place}: the sample is invalid ({reason}): distance {}, pan {}, tilt {}",
        sample.distance, sample.pan, sample.tilt
    )]
    InvalidSample {
        /// Where the sample is in the input.
        place: Place,
        /// Why it is invalid.
        reason: Invalid,
        /// The raw sample.
        sample: Sample,
    },
    /// An intensity field asked of an input that has none.
    #[error("the input has no intensity (or strength) column to write")]
    NoIntensity,
    /// An output split by a column, of an input that does not carry it.
    #[error("the input has no column to split by")]
    NoSplitColumn,
}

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

    /// The frame of an output at `path` given the one asked for, if any: `flu` for the
    /// formats whose standards or viewers are right-handed (ROS 2's MCAP, REP-103; E57; COPC,
    /// for Potree and QGIS), else `seed`.
    pub fn for_output(asked: Option<Frame>, path: &Path) -> Frame {
        let right_handed = matches!(
            sink::OutputFormat::from_path(path),
            Ok(sink::OutputFormat::Mcap | sink::OutputFormat::E57 | sink::OutputFormat::Copc)
        );
        asked.unwrap_or(if right_handed {
            Frame::Flu
        } else {
            Frame::Seed
        })
    }

    /// Its name, as [`Frame::from_str`] takes it.
    pub fn name(self) -> &'static str {
        Frame::NAMES[self as usize]
    }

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
    /// The rig that turns samples into points (of every input, in [`convert_files`], unless
    /// its [`Station`] gives its own).
    pub rig: Rig,
    /// How to read the inputs ([`convert_file`] and [`convert_files`]).
    pub input: InputOptions,
    /// How to write the output ([`convert_file`] and [`convert_files`]).
    pub output: OutputOptions,
    /// Per-point fields besides x, y, z; `None`: intensity when the (first) input has it
    /// ([`convert_file`] and [`convert_files`]: [`convert`] writes the fields its sink was
    /// opened with).
    pub fields: Option<Vec<Field>>,
    /// One output per distinct value of this column, named `STEM-VALUE.EXT` beside the
    /// output ([`convert_file`] and [`convert_files`]).
    pub split_by: Option<String>,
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
    /// Shown each chunk's samples and the points written of them, as they are converted (a
    /// live view of a capture).
    pub observe: Option<ObserveFn>,
    /// Files the run reads besides its scans (rig and site files), which no output may be
    /// ([`convert_files`]).
    pub also_reads: Vec<PathBuf>,
}

impl fmt::Debug for ConvertOptions {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ConvertOptions")
            .field("rig", &self.rig)
            .field("input", &self.input)
            .field("output", &self.output)
            .field("fields", &self.fields)
            .field("split_by", &self.split_by)
            .field("policy", &self.policy)
            .field("frame", &self.frame)
            .field("backend", &self.backend)
            .field("chunk", &self.chunk)
            .finish_non_exhaustive()
    }
}

/// What [`ConvertOptions::observe`] is shown after each chunk.
#[derive(Clone, Copy, Debug)]
pub struct Observed<'a> {
    /// The chunk's samples, as read.
    pub samples: &'a [Sample],
    /// The points written of them, in the output's frame (the invalid samples' left out, or
    /// NaN where they are kept).
    pub points: &'a [Point],
    /// The samples' intensity, where the input has one.
    pub intensity: Option<&'a [f32]>,
    /// Where the run is after the chunk.
    pub progress: Progress,
    /// The last bad line skipped so far, if any.
    pub last_bad_line: Option<&'a BadLine>,
}

/// A [`ConvertOptions::observe`] callback. Shared, so options holding one can be cloned.
pub type ObserveFn = std::sync::Arc<dyn Fn(&Observed<'_>) + Send + Sync>;

/// The rig file of each of `scans` scans from the rig files given: none (the default rig),
/// one for all, or one each; any other count is an error.
pub fn rigs_per_scan(rigs: &[PathBuf], scans: usize) -> Result<Vec<Option<PathBuf>>> {
    match rigs.len() {
        0 => Ok(vec![None; scans]),
        1 => Ok(vec![Some(rigs[0].clone()); scans]),
        n if n == scans => Ok(rigs.iter().cloned().map(Some).collect()),
        n => Err(Error::RigCount { rigs: n, scans }),
    }
}

/// One input of a merged cloud: a scan and the rig (with its pose) that took it.
#[derive(Clone, Debug)]
pub struct Station {
    /// The scan (`-`: standard input).
    pub path: PathBuf,
    /// Its rig.
    pub rig: Rig,
    /// How to read it, where it differs from the others (a site's stations each keep their
    /// own); `None`: [`ConvertOptions::input`].
    pub input: Option<InputOptions>,
}

/// The books of a run: `read == written + dropped()` always holds at the end, and every data
/// row of a text input is a sample read, a bad line, or a row the filters left out.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// Samples read.
    pub read: u64,
    /// Points written.
    pub written: u64,
    /// Of `written`, the invalid samples kept as NaN points ([`Policy::Keep`]).
    pub kept_nan: u64,
    /// Dropped samples, by reason, in the order of [`Invalid::ALL`] (index: reason code − 1).
    pub dropped: [u64; Invalid::ALL.len()],
    /// Bad lines skipped ([`crate::BadLines`]).
    pub bad_lines: u64,
    /// The first of them.
    pub bad_line_examples: Vec<BadLine>,
    /// Lines equal to the header, skipped.
    pub repeated_headers: u64,
    /// Lines of text before the header, skipped (banners and prompts).
    pub banner_lines: u64,
    /// Rows (records) the filters left out.
    pub unselected: u64,
    /// LAS intensities outside 0..65535 or with a fraction, clamped and rounded.
    pub clamped_intensity: u64,
    /// The units each input was read with, and where each came from (the rig, the header,
    /// or assumed).
    pub units: Vec<UnitsUsed>,
    /// Each file written and its points (one, or one per value with `split_by`).
    pub outputs: Vec<(PathBuf, u64)>,
    /// The organized grid a PCD was written with (points per row, rows), when it has one.
    pub grid: Option<(u64, u64)>,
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

    /// Takes in what a source saw besides samples.
    pub(crate) fn add_report(&mut self, r: ReadReport) {
        self.bad_lines += r.bad_lines;
        let room = BAD_LINE_EXAMPLES.saturating_sub(self.bad_line_examples.len());
        self.bad_line_examples
            .extend(r.bad_line_examples.into_iter().take(room));
        self.repeated_headers += r.repeated_headers;
        self.banner_lines += r.banner_lines;
        self.unselected += r.unselected;
    }
}

impl Counts {
    /// The books in one line: `read 7, written 2, dropped 5 (non-finite 2, ...), 1 bad line;
    /// ...`, with `filters` naming the caller's row filter (`--where` on the command line).
    pub fn describe(&self, filters: &str) -> String {
        let mut f = format!(
            "read {}, written {}, dropped {}",
            self.read,
            self.written,
            self.dropped()
        );
        let why = self.dropped_by_reason();
        if !why.is_empty() {
            let parts: Vec<String> = why.iter().map(|(w, n)| format!("{w} {n}")).collect();
            f += &format!(" ({})", parts.join(", "));
        }
        let s = |n: u64| if n == 1 { "" } else { "s" };
        f += &format!(", {} bad line{}", self.bad_lines, s(self.bad_lines));
        if self.repeated_headers > 0 {
            let n = self.repeated_headers;
            f += &format!("; {n} repeated header{} skipped", s(n));
        }
        if self.banner_lines > 0 {
            let n = self.banner_lines;
            f += &format!("; {n} banner line{} before the header skipped", s(n));
        }
        if self.unselected > 0 {
            let n = self.unselected;
            f += &format!("; {n} row{} left out by {filters}", s(n));
        }
        if self.kept_nan > 0 {
            f += &format!("; {} invalid kept as NaN points", self.kept_nan);
        }
        if self.clamped_intensity > 0 {
            let n = self.clamped_intensity;
            f += &format!(
                "; {n} intensit{} clamped to LAS's 0..65535",
                if n == 1 { "y" } else { "ies" }
            );
        }
        f
    }
}

impl fmt::Display for Counts {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.describe("the filters"))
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
    let station = Station {
        path: input.to_owned(),
        rig: opts.rig.clone(),
        input: None,
    };
    convert_files(&[station], output, backend, opts)
}

/// Converts several scans, each with its own rig and pose, into one cloud in their shared
/// world frame (the `station` field holds each point's input, by position).
pub fn convert_files(
    stations: &[Station],
    output: &Path,
    backend: &mut Backend,
    opts: &ConvertOptions,
) -> Result<Counts> {
    convert_stations(
        stations,
        Some(output),
        backend,
        opts,
        |station, input, rig| {
            let (path, input, rig) = (station.path.clone(), input.clone(), rig.clone());
            Box::new(move || Source::open_for(&path, &input, &rig))
        },
    )
}

/// Checks, before any work, what [`convert_files`] checks before it reads: that `output`'s
/// format holds what `opts` asks, and that it is none of the inputs nor a file it may not
/// replace. Nothing is written. (A capture checks so before it opens its port.)
pub fn check_output(stations: &[Station], output: &Path, opts: &ConvertOptions) -> Result<()> {
    claim(stations, output, opts).map(|_| ())
}

/// The output's format, the run's files with the inputs known, and the output claimed (a
/// split's outputs are claimed as their names appear).
fn claim(
    stations: &[Station],
    output: &Path,
    opts: &ConvertOptions,
) -> Result<(OutputFormat, Files, Option<Target>)> {
    assert!(!stations.is_empty(), "at least one input");
    let format = sink::check(output, &opts.output, opts.fields.as_deref().unwrap_or(&[]))?;
    if opts.policy == Policy::Keep && !format.holds_nan() {
        return Err(Error::write(
            output,
            WriteError::NanNotHeld {
                format: format.name(),
            },
        ));
    }
    let files = Files::new();
    for path in stations.iter().map(|s| &s.path).chain(&opts.also_reads) {
        files.input(path);
    }
    let claimed = match &opts.split_by {
        Some(_) => None,
        None => Some(files.claim_target(output, format.writes(&opts.output), format.name())?),
    };
    Ok((format, files, claimed))
}

/// [`convert_files`], each station's source opened by `open` (given the station, the
/// options it is read with, and its rig) on the reader thread: a file, or a live capture's
/// stream ([`crate::capture`]). With no `output`, the points are converted (and observed)
/// and written nowhere.
pub(crate) fn convert_stations(
    stations: &[Station],
    output: Option<&Path>,
    backend: &mut Backend,
    opts: &ConvertOptions,
    open_source: impl Fn(&Station, &InputOptions, &Rig) -> Opener,
) -> Result<Counts> {
    let claimed = output.map(|o| claim(stations, o, opts)).transpose()?;
    let mut input = opts.input.clone();
    if let Some(column) = &opts.split_by {
        input.key_column = KeyColumn::Named(column.clone());
    }
    input.sweeps |= stations.iter().any(|s| s.rig.has_backlash());
    let open = |station: &Station| {
        let mut input = match &station.input {
            // A station's own options, with what this run asks of every input.
            Some(own) => InputOptions {
                key_column: input.key_column.clone(),
                sweeps: input.sweeps,
                ..own.clone()
            },
            None => input.clone(),
        };
        input.sweeps |= station.rig.has_backlash();
        Chunks::open(
            open_source(station, &input, &station.rig),
            chunk_len(opts),
            &opts.cancel,
        )
    };
    let mut first = open(&stations[0]);
    let has_intensity = first.info()?.has_intensity;
    let fields = opts.fields.clone().unwrap_or_else(|| {
        if has_intensity {
            vec![Field::Intensity]
        } else {
            Vec::new()
        }
    });
    let sink: Box<dyn PointSink> = match (output, claimed, &opts.split_by) {
        (Some(output), Some((_, files, _)), Some(column)) => {
            sink::open_split(&files, output, &opts.output, &fields, column)?
        }
        (Some(_), Some((format, _, Some(target))), None) => {
            sink::sink_into(AtomicOutput::create(target)?, format, &opts.output, &fields)?
        }
        (None, _, _) => Box::new(sink::Discard),
        _ => unreachable!("claimed above"),
    };
    let mut first = Some(first);
    let inputs = stations.iter().enumerate().map(|(i, s)| {
        let chunks = match (i, first.take()) {
            (0, Some(c)) => c,
            _ => open(s),
        };
        (chunks, s.rig.clone())
    });
    run(inputs, sink, backend, opts)
}

/// Converts everything `source` yields into `sink`, writing the sink's fields. On any error,
/// or when `opts.cancel` is cancelled, the sink is dropped unfinished, which removes its
/// temporary file. Of `opts`, this uses the rig, policy, frame, chunk, cancel and progress.
pub fn convert(
    source: Source,
    sink: Sink,
    backend: &mut Backend,
    opts: &ConvertOptions,
) -> Result<Counts> {
    let source = if opts.rig.has_backlash() {
        source.with_sweeps()
    } else {
        source
    };
    let chunks = Chunks::new(source, chunk_len(opts), &opts.cancel);
    run(
        std::iter::once((chunks, opts.rig.clone())),
        sink.0,
        backend,
        opts,
    )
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
    /// The next batches are this station's.
    Station(StationMeta),
    /// All batches sent: finish the file, organized as this grid when one is known.
    Finish(Option<(u64, u64)>),
}

/// Converts each input in turn (with its rig) into `sink`.
fn run(
    inputs: impl Iterator<Item = (Chunks, Rig)>,
    sink: Box<dyn PointSink>,
    backend: &mut Backend,
    opts: &ConvertOptions,
) -> Result<Counts> {
    let output = sink.path().to_owned();
    let fields = sink.fills();
    let asked = sink.fields().to_vec();
    let wants_time = sink.wants_time();
    let splitting = sink.splits();
    // A format that records each scan with its pose takes the points in the station's own
    // frame, right-handed.
    let station_frame = sink.station_frame();
    if station_frame && opts.frame != Frame::Flu {
        return Err(Error::write(
            &output,
            WriteError::FrameNotHeld {
                format: "E57",
                asked: opts.frame.name(),
                needs: Frame::Flu.name(),
            },
        ));
    }
    let (to_writer, free, writer) = spawn_writer(sink);
    let mut counts = Counts::default();
    let mut raster = RasterShape::default();
    let result = (|| -> Result<()> {
        for (station, (mut chunks, rig)) in inputs.enumerate() {
            let info = chunks.info()?.clone();
            let scan_error = |source| Error::Scan {
                path: info.path.clone(),
                source,
            };
            if asked.contains(&Field::Intensity) && !info.has_intensity {
                return Err(scan_error(ScanError::NoIntensity));
            }
            if splitting && info.key_column.is_none() {
                return Err(scan_error(ScanError::NoSplitColumn));
            }
            let (mut rig, units) = chunks.rig_for(&rig)?;
            counts.units.push(units);
            if station_frame {
                let meta = StationMeta {
                    name: info
                        .path
                        .file_name()
                        .map_or_else(|| "scan".into(), |n| n.to_string_lossy().into_owned()),
                    pose: std::mem::take(&mut rig.pose),
                    // The rig's `sensor` where it names no model of its own.
                    sensor_model: (rig.sensor_model.clone())
                        .or_else(|| rig.sensor.map(|s| s.name().to_owned())),
                    sensor_serial: rig.sensor_serial.clone(),
                };
                if to_writer.send(ToWriter::Station(meta)).is_err() {
                    break; // the writer failed; its error is reported at the end
                }
            }
            let job = Job {
                rig: &rig,
                k: KernelParams::new(&rig),
                opts,
                fields: &fields,
                wants_time,
                station: station as u32,
                info: &info,
            };
            job.convert(
                &mut chunks,
                backend,
                &to_writer,
                &free,
                &mut counts,
                &mut raster,
            )?;
            counts.add_report(chunks.report());
        }
        Ok(())
    })();
    // A grid given must hold every point; one found is used where invalid samples were kept.
    let result = result.and_then(|()| match opts.output.grid {
        Some((w, h)) if w.checked_mul(h) != Some(counts.written) => Err(Error::write(
            &output,
            WriteError::GridMismatch {
                width: w,
                height: h,
                points: counts.written,
            },
        )),
        Some(grid) => Ok(Some(grid)),
        None if opts.policy == Policy::Keep => Ok(raster.grid()),
        None => Ok(None),
    });
    if let Ok(grid) = &result {
        let _ = to_writer.send(ToWriter::Finish(*grid));
    }
    drop(to_writer);
    let written = writer
        .join()
        .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
    result?;
    let (report, staged) = written?;
    // Every output is complete: they appear together, unless the run was stopped meanwhile.
    opts.cancel.check()?;
    commit_all(staged)?;
    counts.clamped_intensity = report.clamped_intensity;
    counts.outputs = report.files;
    counts.grid = report.grid;
    debug_assert_eq!(counts.read, counts.written + counts.dropped());
    Ok(counts)
}

/// The conversion of one input.
struct Job<'a> {
    rig: &'a Rig,
    k: KernelParams,
    opts: &'a ConvertOptions,
    fields: &'a [Field],
    /// Whether the sink takes each point's time.
    wants_time: bool,
    station: u32,
    info: &'a SourceInfo,
}

impl Job<'_> {
    #[allow(clippy::too_many_arguments)]
    fn convert(
        &self,
        chunks: &mut Chunks,
        backend: &mut Backend,
        to_writer: &SyncSender<ToWriter>,
        free: &Receiver<Batch>,
        counts: &mut Counts,
        raster: &mut RasterShape,
    ) -> Result<()> {
        // Reason codes (`Rig::reason_code`), one per sample of the chunk.
        let mut why: Vec<u8> = Vec::new();
        let first_of_input = counts.read;
        while let Some((chunk, progress)) = chunks.next_chunk()? {
            let first = counts.read - first_of_input;
            let n = chunk.samples.len();
            why.resize(n, 0);
            let mut batch = free.try_recv().unwrap_or_default();
            batch.clear();
            // The transform writes straight into the batch, which is then compacted in place.
            batch.points.resize(n, Point::default());
            let input = Samples::of(&chunk);
            let any_invalid =
                backend.transform_classify(&self.k, input, &mut batch.points, &mut why)?;
            if any_invalid && self.opts.policy == Policy::Strict {
                let i = why.iter().position(|&c| c != 0).unwrap();
                return Err(Error::Scan {
                    path: self.info.path.clone(),
                    source: ScanError::InvalidSample {
                        place: self.info.place(&chunk, i, first + i as u64),
                        reason: Invalid::from_code(why[i]).unwrap(),
                        sample: chunk.samples[i],
                    },
                });
            }
            if self.opts.policy == Policy::Keep {
                for s in &chunk.samples {
                    raster.add(s);
                }
            }
            let why = any_invalid.then_some(&why[..]);
            self.fill_batch(&mut batch, counts, &chunk, why, first);
            counts.read += n as u64;
            if let Some(observe) = &self.opts.observe {
                observe(&Observed {
                    samples: &chunk.samples,
                    points: &batch.points,
                    intensity: chunk.intensity.as_deref(),
                    progress,
                    last_bad_line: chunks.last_bad_line(),
                });
            }
            if to_writer.send(ToWriter::Batch(batch)).is_err() {
                break; // the writer failed; its error is reported at the end
            }
            chunks.recycle(chunk);
            if let Some(p) = &self.opts.progress {
                p(progress);
            }
        }
        Ok(())
    }

    /// Keeps the chunk's points that are kept (all of them under [`Policy::Keep`], the invalid
    /// ones as NaN) in `batch.points`, which holds one point per sample on entry, adds their
    /// fields, and counts what is dropped. `why` holds the samples' reason codes, or is `None`
    /// when every sample is valid.
    fn fill_batch(
        &self,
        batch: &mut Batch,
        counts: &mut Counts,
        chunk: &Chunk,
        why: Option<&[u8]>,
        first: u64,
    ) {
        let flip = self.opts.frame == Frame::Flu;
        let keys = chunk.keys.as_ref();
        if !flip && self.fields.is_empty() && why.is_none() && keys.is_none() && !self.wants_time {
            // The common case: every sample valid, points as computed.
            counts.written += batch.points.len() as u64;
            return;
        }
        let rig = self.rig;
        let mut kept = 0;
        for i in 0..chunk.samples.len() {
            let code = why.map_or(0, |w| w[i]);
            let p = match (code, self.opts.policy) {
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
            if let Some(k) = keys {
                batch.keys.push(k[i].clone());
            }
            if self.wants_time {
                batch
                    .time
                    .push(chunk.time.as_ref().map_or(f64::NAN, |t| t[i]));
            }
            let s = &chunk.samples[i];
            let sweep = chunk.sweeps().map_or(Sweep::NONE, |w| w[i]);
            for f in self.fields {
                match f {
                    Field::Intensity => batch
                        .intensity
                        .push(chunk.intensity.as_ref().map_or(f32::NAN, |v| v[i])),
                    Field::Range => batch.range.push(rig.distance_m(s.distance as f64) as f32),
                    Field::Pan => batch.pan.push(rig.pan_rad_at(s.pan as f64, sweep) as f32),
                    Field::Tilt => batch
                        .tilt
                        .push(rig.tilt_rad_at(s.tilt as f64, sweep) as f32),
                    Field::Index => batch.index.push(first + i as u64),
                    Field::Station => batch.station.push(self.station),
                }
            }
        }
        batch.points.truncate(kept);
        counts.written += kept as u64;
    }
}

/// Whether the samples, in order, form a raster: runs of the same length along one axis
/// (the fast one) while the other holds still, run after run. Streaming, constant memory.
#[derive(Clone, Debug, Default)]
struct RasterShape {
    first: Option<(f32, f32)>,
    /// Whether tilt is the axis that holds still within a run (pan varies fastest).
    slow_is_tilt: Option<bool>,
    /// The slow axis's value in the current run.
    slow: f32,
    /// Samples per run (known once the first run ends) and in the current run.
    run_len: Option<u64>,
    current: u64,
    runs: u64,
    broken: bool,
}

impl RasterShape {
    fn add(&mut self, s: &crate::sample::Sample) {
        if self.broken {
            return;
        }
        let Some((p0, t0)) = self.first else {
            self.first = Some((s.pan, s.tilt));
            self.current = 1;
            return;
        };
        let slow_is_tilt = match self.slow_is_tilt {
            Some(t) => t,
            None => {
                // The second sample tells which axis moves.
                let t = if s.tilt == t0 && s.pan != p0 {
                    true
                } else if s.pan == p0 && s.tilt != t0 {
                    false
                } else {
                    self.broken = true;
                    return;
                };
                self.slow_is_tilt = Some(t);
                self.slow = if t { t0 } else { p0 };
                t
            }
        };
        let slow = if slow_is_tilt { s.tilt } else { s.pan };
        if slow == self.slow {
            self.current += 1;
            if self.run_len.is_some_and(|n| self.current > n) {
                self.broken = true;
            }
            return;
        }
        // A new run begins: the one before must have had the first run's length.
        match self.run_len {
            None => self.run_len = Some(self.current),
            Some(n) if n != self.current => {
                self.broken = true;
                return;
            }
            Some(_) => {}
        }
        self.runs += 1;
        self.slow = slow;
        self.current = 1;
    }

    /// (samples per run, runs), when every run had the same length, and there are at least
    /// two of each.
    fn grid(&self) -> Option<(u64, u64)> {
        let n = self.run_len?;
        (!self.broken && self.current == n && n >= 2).then_some((n, self.runs + 1))
    }
}

/// The writer thread: writes batches, finishes the file on [`ToWriter::Finish`], and drops
/// the sink unfinished (removing its temporary file) if the channel closes without it.
/// What the writer thread ends with: the sink's report and its complete outputs.
type Finished = Result<(SinkReport, Vec<Staged>)>;

fn spawn_writer(
    mut sink: Box<dyn PointSink>,
) -> (
    SyncSender<ToWriter>,
    Receiver<Batch>,
    thread::JoinHandle<Finished>,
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
                ToWriter::Station(meta) => sink.begin_station(meta)?,
                ToWriter::Finish(grid) => {
                    if let Some((w, h)) = grid {
                        sink.set_grid(w, h);
                    }
                    return sink.finish();
                }
            }
        }
        Ok((SinkReport::default(), Vec::new()))
    });
    (tx, free_rx, handle)
}
