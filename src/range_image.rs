//! The range image a pan/tilt rig natively makes: one column per pan bin, one row per tilt
//! bin, seen from behind the scanner — top row the highest tilt, left column the most negative
//! pan (positive pan turns right). Each pixel is the distance in millimetres, 0 where no
//! sample fell, the nearest where several did.

use std::collections::BTreeSet;

use crate::cancel::Cancel;
use crate::cpu::transform::classify;
use crate::depth_image::DepthImage;
use crate::error::Result;
use crate::io::source::Source;
use crate::kernel::RawLimits;
use crate::rig::Rig;
use crate::stream::{Chunks, InputSummary, DEFAULT_CHUNK};

/// Angles are binned in degrees; distinct values are told apart at this resolution.
const QUANTUM_DEG: f64 = 1e-4;
/// Past this many distinct angles the scan is not a raster: give the steps.
const MAX_DISTINCT: usize = 200_000;
/// The largest image side.
const MAX_SIDE: f64 = 16384.0;

/// A range image that cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RangeImageError {
    /// No sample is valid.
    #[error("the scan has no valid sample to place")]
    NoValidSample,
    /// Too many distinct angles to find a grid step.
    #[error(
        "the scan has more than {max} distinct {axis} angles, so it is not a raster scan: \
         give the {axis} step"
    )]
    NotARaster {
        /// "pan" or "tilt".
        axis: &'static str,
        /// The most distinct angles looked at.
        max: usize,
    },
    /// A step that is not a positive number.
    #[error("the {axis} step {step} must be a positive number of degrees")]
    BadStep {
        /// "pan" or "tilt".
        axis: &'static str,
        /// Degrees.
        step: f64,
    },
    /// A step that makes the image too large.
    #[error(
        "a {axis} step of {step} degrees over {span:.3} degrees makes {pixels} pixels (at most \
         {max}): give a larger {axis} step"
    )]
    TooLarge {
        /// "pan" or "tilt".
        axis: &'static str,
        /// Degrees.
        step: f64,
        /// Degrees.
        span: f64,
        /// Pixels that would be needed.
        pixels: f64,
        /// The largest side.
        max: f64,
    },
}

/// The grid: bin centres at `pan0 + col · pan_step` and `tilt_top − row · tilt_step`, degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grid {
    /// The pan angle of column 0, degrees.
    pub pan0: f64,
    /// The tilt angle of row 0, degrees.
    pub tilt_top: f64,
    /// Degrees per column.
    pub pan_step: f64,
    /// Degrees per row.
    pub tilt_step: f64,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
}

/// The angles a scan shows, gathered in a first pass.
#[derive(Clone, Debug)]
struct Survey {
    min: f64,
    max: f64,
    values: BTreeSet<i64>,
}

impl Survey {
    fn new() -> Self {
        Survey {
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
            values: BTreeSet::new(),
        }
    }

    fn add(&mut self, deg: f64) {
        self.min = self.min.min(deg);
        self.max = self.max.max(deg);
        if self.values.len() <= MAX_DISTINCT {
            self.values.insert((deg / QUANTUM_DEG).round() as i64);
        }
    }

    /// The step the scan's own angles show: the median gap between distinct values.
    fn step(&self, axis: &'static str) -> Result<f64> {
        if self.values.len() > MAX_DISTINCT {
            return Err(RangeImageError::NotARaster {
                axis,
                max: MAX_DISTINCT,
            }
            .into());
        }
        let v: Vec<i64> = self.values.iter().copied().collect();
        let mut gaps: Vec<i64> = v.windows(2).map(|w| w[1] - w[0]).collect();
        if gaps.is_empty() {
            return Ok(1.0); // one angle: any step gives one bin
        }
        gaps.sort_unstable();
        Ok(gaps[gaps.len() / 2] as f64 * QUANTUM_DEG)
    }
}

/// The grid of a scan's angles, gathered point by point: what the range image and E57's row
/// and column indices bin the samples by.
#[derive(Clone, Debug)]
pub(crate) struct AngleGrid {
    pan: Survey,
    tilt: Survey,
}

impl AngleGrid {
    pub(crate) fn new() -> Self {
        AngleGrid {
            pan: Survey::new(),
            tilt: Survey::new(),
        }
    }

    /// A pair of angles, degrees, quantized as the grid tells angles apart: a key for a bin.
    pub(crate) fn key(pan_deg: f64, tilt_deg: f64) -> (i64, i64) {
        let q = |deg: f64| (deg / QUANTUM_DEG).round() as i64;
        (q(pan_deg), q(tilt_deg))
    }

    /// The angles, degrees, of a [`AngleGrid::key`].
    pub(crate) fn angles(key: (i64, i64)) -> (f64, f64) {
        (key.0 as f64 * QUANTUM_DEG, key.1 as f64 * QUANTUM_DEG)
    }

    /// Takes a valid sample's angles, degrees.
    pub(crate) fn add(&mut self, pan_deg: f64, tilt_deg: f64) {
        self.pan.add(pan_deg);
        self.tilt.add(tilt_deg);
    }

    /// The grid of the angles taken, at the steps they show or those given.
    pub(crate) fn grid(&self, pan_step: Option<f64>, tilt_step: Option<f64>) -> Result<Grid> {
        if self.pan.min > self.pan.max {
            return Err(RangeImageError::NoValidSample.into());
        }
        let pan_step = match pan_step {
            Some(s) => s,
            None => self.pan.step("pan")?,
        };
        let tilt_step = match tilt_step {
            Some(s) => s,
            None => self.tilt.step("tilt")?,
        };
        for (axis, step) in [("pan", pan_step), ("tilt", tilt_step)] {
            if !(step.is_finite() && step > 0.0) {
                return Err(RangeImageError::BadStep { axis, step }.into());
            }
        }
        Ok(Grid {
            pan0: self.pan.min,
            tilt_top: self.tilt.max,
            pan_step,
            tilt_step,
            width: side(self.pan.max - self.pan.min, pan_step, "pan")?,
            height: side(self.tilt.max - self.tilt.min, tilt_step, "tilt")?,
        })
    }
}

impl Grid {
    /// The (column, row) of the bin of a sample's angles, degrees, within the grid.
    pub(crate) fn bin(&self, pan_deg: f64, tilt_deg: f64) -> (u32, u32) {
        let col = ((pan_deg - self.pan0) / self.pan_step).round().max(0.0) as u32;
        let row = ((self.tilt_top - tilt_deg) / self.tilt_step)
            .round()
            .max(0.0) as u32;
        (col.min(self.width - 1), row.min(self.height - 1))
    }
}

/// Counts of a range image.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RangeStats {
    /// Samples read.
    pub samples: u64,
    /// Pixels filled.
    pub placed: u64,
    /// Invalid samples (the shared validity test), not placed.
    pub invalid: u64,
    /// Samples that fell in an already filled pixel (the nearer one was kept).
    pub shared: u64,
    /// Distances above 65.535 m, written as 65535.
    pub saturated: u64,
}

/// A range image: its grid, its pixels in millimetres (0: no sample), and its counts.
#[derive(Clone, Debug, PartialEq)]
pub struct RangeImage {
    /// Where each pixel lies in pan and tilt.
    pub grid: Grid,
    /// Millimetres per pixel, row by row from the top (0: no sample).
    pub millimetres: Vec<u16>,
    /// What was placed.
    pub stats: RangeStats,
    /// What was read (bad lines skipped, the units).
    pub input: InputSummary,
}

impl RangeImage {
    /// The image as depth in metres.
    pub fn depth_image(&self) -> DepthImage {
        DepthImage::from_millimetres(self.grid.width, self.grid.height, &self.millimetres)
    }
}

/// How to make a range image.
#[derive(Clone, Debug, Default)]
pub struct RangeImageOptions {
    /// Degrees per column; `None`: the step the scan's pan angles show.
    pub pan_step: Option<f64>,
    /// Degrees per row; `None`: the step the scan's tilt angles show.
    pub tilt_step: Option<f64>,
    /// Stops the run.
    pub cancel: Cancel,
}

/// Builds the range image. With both steps given it reads the input once (`open` is called
/// once: standard input works, and memory holds the image, not the input); otherwise in two
/// passes (`open` opens it afresh each time): the first finds the angle ranges and steps, the
/// second fills the pixels.
pub fn range_image(
    open: &dyn Fn() -> Result<Source>,
    rig: &Rig,
    opts: &RangeImageOptions,
) -> Result<RangeImage> {
    for (axis, step) in [("pan", opts.pan_step), ("tilt", opts.tilt_step)] {
        if let Some(step) = step.filter(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(RangeImageError::BadStep { axis, step }.into());
        }
    }
    let open = || -> Result<Source> {
        let source = open()?;
        Ok(if rig.has_backlash() {
            source.with_sweeps()
        } else {
            source
        })
    };
    let mut first = Chunks::new(open()?, DEFAULT_CHUNK, &opts.cancel);
    let (rig, _) = first.rig_for(rig)?;
    let rig = &rig;
    let limits = RawLimits::new(rig);
    if let (Some(pan_step), Some(tilt_step)) = (opts.pan_step, opts.tilt_step) {
        return one_pass(first, rig, &limits, pan_step, tilt_step);
    }
    let mut angles = AngleGrid::new();
    for_valid(&mut first, rig, &limits, &mut |_, a, b| {
        angles.add(a, b);
        Ok(())
    })?;
    let grid = angles.grid(opts.pan_step, opts.tilt_step)?;
    let mut pixels = vec![0u16; grid.width as usize * grid.height as usize];
    let mut stats = RangeStats::default();
    let mut second = Chunks::new(open()?, DEFAULT_CHUNK, &opts.cancel);
    second.rig_for(rig)?;
    let invalid = for_valid(&mut second, rig, &limits, &mut |d, a, b| {
        let (col, row) = grid.bin(a, b);
        let px = &mut pixels[row as usize * grid.width as usize + col as usize];
        keep_nearest(px, d, &mut stats);
        Ok(())
    })?;
    stats.invalid = invalid;
    stats.samples = stats.placed + stats.shared + invalid;
    Ok(RangeImage {
        grid,
        millimetres: pixels,
        stats,
        input: InputSummary {
            units: first.summary().units,
            ..second.summary()
        },
    })
}

/// Pixels per side of a span of `span` degrees in steps of `step`.
fn side(span: f64, step: f64, axis: &'static str) -> Result<u32> {
    let pixels = (span / step).round() + 1.0;
    if pixels > MAX_SIDE {
        return Err(RangeImageError::TooLarge {
            axis,
            step,
            span,
            pixels,
            max: MAX_SIDE,
        }
        .into());
    }
    Ok(pixels as u32)
}

/// Puts a sample `d` metres away into its pixel: the nearest sample is kept.
fn keep_nearest(px: &mut u16, d: f64, stats: &mut RangeStats) {
    let mm = (d * 1000.0).round();
    if mm > 65535.0 {
        stats.saturated += 1;
    }
    let mm = mm.clamp(1.0, 65535.0) as u16;
    if *px == 0 {
        stats.placed += 1;
        *px = mm;
    } else {
        stats.shared += 1;
        *px = (*px).min(mm);
    }
}

/// The range image in one pass, for given steps: bins counted from the first valid sample's
/// angles (so that samples sit at bin centres, as in the two-pass image, whose bins start at
/// the least angles), on a canvas grown as samples fall outside it.
fn one_pass(
    mut chunks: Chunks,
    rig: &Rig,
    limits: &RawLimits,
    pan_step: f64,
    tilt_step: f64,
) -> Result<RangeImage> {
    let mut anchor: Option<(f64, f64)> = None;
    let mut canvas: Option<Canvas> = None;
    let mut stats = RangeStats::default();
    let invalid = for_valid(&mut chunks, rig, limits, &mut |d, a, b| {
        let (a0, b0) = *anchor.get_or_insert((a, b));
        // Columns from the left (pan grows), rows from the top (tilt falls).
        let col = ((a - a0) / pan_step).round() as i64;
        let row = ((b0 - b) / tilt_step).round() as i64;
        let canvas = canvas.get_or_insert_with(|| Canvas::new(col, row));
        keep_nearest(canvas.pixel(col, row, pan_step, tilt_step)?, d, &mut stats);
        Ok(())
    })?;
    let (Some((a0, b0)), Some(canvas)) = (anchor, canvas) else {
        return Err(RangeImageError::NoValidSample.into());
    };
    stats.invalid = invalid;
    stats.samples = stats.placed + stats.shared + invalid;
    let (used, pixels) = canvas.into_used();
    let grid = Grid {
        pan0: a0 + used.c0 as f64 * pan_step,
        tilt_top: b0 - used.r0 as f64 * tilt_step,
        pan_step,
        tilt_step,
        width: used.width() as u32,
        height: used.height() as u32,
    };
    Ok(RangeImage {
        grid,
        millimetres: pixels,
        stats,
        input: chunks.summary(),
    })
}

/// Inclusive bounds of bins: columns `c0..=c1`, rows `r0..=r1`.
#[derive(Clone, Copy)]
struct Bounds {
    c0: i64,
    c1: i64,
    r0: i64,
    r1: i64,
}

impl Bounds {
    fn of(col: i64, row: i64) -> Bounds {
        Bounds {
            c0: col,
            c1: col,
            r0: row,
            r1: row,
        }
    }
    fn with(self, col: i64, row: i64) -> Bounds {
        Bounds {
            c0: self.c0.min(col),
            c1: self.c1.max(col),
            r0: self.r0.min(row),
            r1: self.r1.max(row),
        }
    }
    fn holds(&self, col: i64, row: i64) -> bool {
        (self.c0..=self.c1).contains(&col) && (self.r0..=self.r1).contains(&row)
    }
    fn width(&self) -> usize {
        (self.c1 - self.c0 + 1) as usize
    }
    fn height(&self) -> usize {
        (self.r1 - self.r0 + 1) as usize
    }
}

/// Pixels that grow to take any bin: `room` is what is allocated, `used` the bins drawn.
/// Growth copies the pixels, so the image costs about its own size in memory, whatever the
/// input's.
struct Canvas {
    room: Bounds,
    used: Bounds,
    pixels: Vec<u16>,
}

impl Canvas {
    fn new(col: i64, row: i64) -> Canvas {
        Canvas {
            room: Bounds::of(col, row),
            used: Bounds::of(col, row),
            pixels: vec![0],
        }
    }

    /// The pixel of bin (`col`, `row`); an error when the bins drawn would span more than
    /// [`MAX_SIDE`] pixels.
    fn pixel(&mut self, col: i64, row: i64, pan_step: f64, tilt_step: f64) -> Result<&mut u16> {
        if !self.room.holds(col, row) {
            let used = self.used.with(col, row);
            side((used.width() - 1) as f64 * pan_step, pan_step, "pan")?;
            side((used.height() - 1) as f64 * tilt_step, tilt_step, "tilt")?;
            self.grow(used, col, row);
        }
        self.used = self.used.with(col, row);
        let at = (row - self.room.r0) as usize * self.room.width() + (col - self.room.c0) as usize;
        Ok(&mut self.pixels[at])
    }

    /// New room for `used`, with as much again beyond it on a side that grew (toward `col`,
    /// `row`), so that a scan growing the image line by line copies it a few times, not once
    /// a line.
    fn grow(&mut self, used: Bounds, col: i64, row: i64) {
        let max = MAX_SIDE as i64;
        let extra = |n: usize| (n as i64).min(max - n as i64).max(0);
        let (ew, eh) = (extra(used.width()), extra(used.height()));
        let mut room = used;
        if col < self.room.c0 {
            room.c0 -= ew;
        } else if col > self.room.c1 {
            room.c1 += ew;
        }
        if row < self.room.r0 {
            room.r0 -= eh;
        } else if row > self.room.r1 {
            room.r1 += eh;
        }
        let mut pixels = vec![0u16; room.width() * room.height()];
        let old = self.used;
        for r in old.r0..=old.r1 {
            let from =
                (r - self.room.r0) as usize * self.room.width() + (old.c0 - self.room.c0) as usize;
            let to = (r - room.r0) as usize * room.width() + (old.c0 - room.c0) as usize;
            pixels[to..to + old.width()].copy_from_slice(&self.pixels[from..from + old.width()]);
        }
        (self.room, self.pixels) = (room, pixels);
    }

    /// The bins drawn: their top left bin and their pixels, row by row.
    fn into_used(self) -> (Bounds, Vec<u16>) {
        let (room, used) = (self.room, self.used);
        let mut out = Vec::with_capacity(used.width() * used.height());
        for r in used.r0..=used.r1 {
            let from = (r - room.r0) as usize * room.width() + (used.c0 - room.c0) as usize;
            out.extend_from_slice(&self.pixels[from..from + used.width()]);
        }
        (used, out)
    }
}

/// Calls `f(d metres, pan degrees, tilt degrees)` for each valid sample (the shared validity
/// test); returns how many were invalid.
fn for_valid(
    chunks: &mut Chunks,
    rig: &Rig,
    limits: &RawLimits,
    f: &mut dyn FnMut(f64, f64, f64) -> Result<()>,
) -> Result<u64> {
    let mut codes = Vec::new();
    let mut invalid = 0;
    while let Some((chunk, _)) = chunks.next_chunk()? {
        codes.resize(chunk.samples.len(), 0);
        classify(limits, &chunk.samples, &mut codes);
        for (i, (s, &code)) in chunk.samples.iter().zip(&codes).enumerate() {
            if code != 0 {
                invalid += 1;
                continue;
            }
            let sweep = chunk.sweeps().map_or(crate::sample::Sweep::NONE, |w| w[i]);
            let (d, a, b) = rig.physical_at(s, sweep);
            f(d, a.to_degrees(), b.to_degrees())?;
        }
        chunks.recycle(chunk);
    }
    Ok(invalid)
}
