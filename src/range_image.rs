//! The range image a pan/tilt rig natively makes: one column per pan bin, one row per tilt
//! bin, seen from behind the scanner — top row the highest tilt, left column the most negative
//! pan (positive pan turns right). Each pixel is the distance in millimetres, 0 where no
//! sample fell, the nearest where several did.

use std::collections::BTreeSet;

use crate::error::{Error, Result};
use crate::io::{Chunk, SampleSource};
use crate::rig::Rig;

/// Angles are binned in degrees; distinct values are told apart at this resolution.
const QUANTUM_DEG: f64 = 1e-4;
/// Past this many distinct angles the scan is not a raster: give the steps.
const MAX_DISTINCT: usize = 200_000;
/// The largest image side.
const MAX_SIDE: f64 = 16384.0;

/// The grid: bin centres at `pan0 + col · pan_step` and `tilt_top − row · tilt_step`, degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grid {
    pub pan0: f64,
    pub tilt_top: f64,
    pub pan_step: f64,
    pub tilt_step: f64,
    pub width: u32,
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
    fn step(&self, what: &str) -> Result<f64> {
        if self.values.len() > MAX_DISTINCT {
            return Err(Error::Output(format!(
                "the scan has more than {MAX_DISTINCT} distinct {what} angles, so it is not a \
                 raster scan: give --{what}-step"
            )));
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
    pub samples: u64,
    pub placed: u64,
    pub invalid: u64,
    /// Samples that fell in an already filled pixel (the nearer one was kept).
    pub shared: u64,
    /// Distances above 65.535 m, written as 65535.
    pub saturated: u64,
}

/// Builds the range image in two passes over the input (`open` opens it afresh each time):
/// the first finds the angle ranges and steps, the second fills the pixels.
pub fn range_image(
    open: &dyn Fn() -> Result<Box<dyn SampleSource + Send>>,
    rig: &Rig,
    pan_step: Option<f64>,
    tilt_step: Option<f64>,
) -> Result<(Grid, Vec<u16>, RangeStats)> {
    let (mut pan, mut tilt) = (Survey::new(), Survey::new());
    for_valid(open, rig, &mut |_, a, b| {
        pan.add(a);
        tilt.add(b);
    })?;
    if pan.min > pan.max {
        return Err(Error::Output(
            "the scan has no valid sample to place".into(),
        ));
    }
    let pan_step = match pan_step {
        Some(s) => s,
        None => pan.step("pan")?,
    };
    let tilt_step = match tilt_step {
        Some(s) => s,
        None => tilt.step("tilt")?,
    };
    for (what, s) in [("pan", pan_step), ("tilt", tilt_step)] {
        if !(s.is_finite() && s > 0.0) {
            return Err(Error::Output(format!(
                "--{what}-step {s} must be a positive number"
            )));
        }
    }
    let side = |span: f64, step: f64, what: &str| -> Result<u32> {
        let n = (span / step).round() + 1.0;
        if n > MAX_SIDE {
            return Err(Error::Output(format!(
                "a {what} step of {step} degrees over {span:.3} degrees makes {n} pixels (at \
                 most {MAX_SIDE}): give a larger --{what}-step"
            )));
        }
        Ok(n as u32)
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
    let invalid = for_valid(open, rig, &mut |d, a, b| {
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
    Ok((grid, pixels, stats))
}

/// Calls `f(d metres, pan degrees, tilt degrees)` for each valid sample; returns how many
/// were invalid.
fn for_valid(
    open: &dyn Fn() -> Result<Box<dyn SampleSource + Send>>,
    rig: &Rig,
    f: &mut dyn FnMut(f64, f64, f64),
) -> Result<u64> {
    let mut source = open()?;
    let mut chunk = Chunk::default();
    let mut invalid = 0;
    while source.read_chunk(&mut chunk, 1 << 20)? > 0 {
        for s in &chunk.samples {
            if rig.classify(s).is_some() {
                invalid += 1;
                continue;
            }
            let (d, a, b) = rig.physical(s);
            f(d, a.to_degrees(), b.to_degrees());
        }
    }
    Ok(invalid)
}
