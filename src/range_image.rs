//! The range image a pan/tilt rig natively makes: one column per pan bin, one row per tilt
//! bin, seen from behind the scanner — top row the highest tilt, left column the most negative
//! pan (positive pan turns right). Each pixel is the distance in millimetres, 0 where no
//! sample fell, the nearest where several did.

use std::collections::BTreeSet;

use crate::cancel::Cancel;
use crate::cpu::transform::classify;
use crate::depth_image::DepthImage;
use crate::error::{RangeImageError, Result};
use crate::io::SampleSource;
use crate::kernel::RawLimits;
use crate::rig::Rig;
use crate::stream::{Chunks, DEFAULT_CHUNK};

/// Angles are binned in degrees; distinct values are told apart at this resolution.
const QUANTUM_DEG: f64 = 1e-4;
/// Past this many distinct angles the scan is not a raster: give the steps.
const MAX_DISTINCT: usize = 200_000;
/// The largest image side.
const MAX_SIDE: f64 = 16384.0;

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

/// Builds the range image in two passes over the input (`open` opens it afresh each time):
/// the first finds the angle ranges and steps, the second fills the pixels.
pub fn range_image(
    open: &dyn Fn() -> Result<Box<dyn SampleSource + Send>>,
    rig: &Rig,
    opts: &RangeImageOptions,
) -> Result<RangeImage> {
    let first = open()?;
    let rig = &rig
        .with_header_units(&first.header_units())
        .map_err(|source| crate::Error::RigForInput {
            path: first.path().to_owned(),
            source,
        })?;
    let limits = RawLimits::new(rig);
    let (mut pan, mut tilt) = (Survey::new(), Survey::new());
    for_valid(first, rig, &limits, &opts.cancel, &mut |_, a, b| {
        pan.add(a);
        tilt.add(b);
    })?;
    if pan.min > pan.max {
        return Err(RangeImageError::NoValidSample.into());
    }
    let pan_step = match opts.pan_step {
        Some(s) => s,
        None => pan.step("pan")?,
    };
    let tilt_step = match opts.tilt_step {
        Some(s) => s,
        None => tilt.step("tilt")?,
    };
    for (axis, step) in [("pan", pan_step), ("tilt", tilt_step)] {
        if !(step.is_finite() && step > 0.0) {
            return Err(RangeImageError::BadStep { axis, step }.into());
        }
    }
    let side = |span: f64, step: f64, axis: &'static str| -> Result<u32> {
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
    };
    let grid = Grid {
        pan0: pan.min,
        tilt_top: tilt.max,
        pan_step,
        tilt_step,
        width: side(pan.max - pan.min, pan_step, "pan")?,
        height: side(tilt.max - tilt.min, tilt_step, "tilt")?,
    };
    let mut pixels = vec![0u16; grid.width as usize * grid.height as usize];
    let mut stats = RangeStats::default();
    let invalid = for_valid(open()?, rig, &limits, &opts.cancel, &mut |d, a, b| {
        let col = ((a - grid.pan0) / grid.pan_step).round() as usize;
        let row = ((grid.tilt_top - b) / grid.tilt_step).round() as usize;
        let mm = (d * 1000.0).round();
        if mm > 65535.0 {
            stats.saturated += 1;
        }
        let mm = mm.clamp(1.0, 65535.0) as u16;
        let px = &mut pixels[row.min(grid.height as usize - 1) * grid.width as usize
            + col.min(grid.width as usize - 1)];
        if *px == 0 {
            stats.placed += 1;
            *px = mm;
        } else {
            stats.shared += 1;
            *px = (*px).min(mm);
        }
    })?;
    stats.invalid = invalid;
    stats.samples = stats.placed + stats.shared + invalid;
    Ok(RangeImage {
        grid,
        millimetres: pixels,
        stats,
    })
}

/// Calls `f(d metres, pan degrees, tilt degrees)` for each valid sample (the shared validity
/// test); returns how many were invalid.
fn for_valid(
    source: Box<dyn SampleSource + Send>,
    rig: &Rig,
    limits: &RawLimits,
    cancel: &Cancel,
    f: &mut dyn FnMut(f64, f64, f64),
) -> Result<u64> {
    let mut chunks = Chunks::new(source, DEFAULT_CHUNK, cancel);
    let mut codes = Vec::new();
    let mut invalid = 0;
    while let Some((chunk, _)) = chunks.next_chunk()? {
        codes.resize(chunk.samples.len(), 0);
        classify(limits, &chunk.samples, &mut codes);
        for (s, &code) in chunk.samples.iter().zip(&codes) {
            if code != 0 {
                invalid += 1;
                continue;
            }
            let (d, a, b) = rig.physical(s);
            f(d, a.to_degrees(), b.to_degrees());
        }
        chunks.recycle(chunk);
    }
    Ok(invalid)
}
