//! What a scan holds — sample counts, invalid samples by reason, the ranges of distance and
//! angles, the cloud's bounding box — read through the same chunk loop, validity test and
//! transform as a conversion, so its counts are the conversion's.

use crate::backend::{Backend, Samples};
use crate::cancel::Cancel;
use crate::convert::Counts;
use crate::error::Result;
use crate::io::source::Source;
use crate::kernel::KernelParams;
use crate::pattern::{PatternTracker, ScanPattern};
use crate::piles::{Pile, PileCounter};
use crate::rig::Rig;
use crate::sample::Point;
use crate::stream::{Chunks, DEFAULT_CHUNK};

/// A running minimum and maximum.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Span {
    /// The least value seen (+∞ when none).
    pub min: f64,
    /// The greatest value seen (−∞ when none).
    pub max: f64,
}

impl Default for Span {
    fn default() -> Self {
        Span {
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
        }
    }
}

impl Span {
    /// Takes in a value.
    pub fn add(&mut self, v: f64) {
        self.min = self.min.min(v);
        self.max = self.max.max(v);
    }

    /// Whether no value was seen.
    pub fn is_empty(&self) -> bool {
        self.min > self.max
    }
}

/// What a scan holds.
#[derive(Clone, Debug, PartialEq)]
pub struct ScanInfo {
    /// Samples read, and how many a conversion would write and drop (by reason).
    pub counts: Counts,
    /// Distances of the valid samples, metres.
    pub distance: Span,
    /// Pan angles of the valid samples, degrees.
    pub pan: Span,
    /// Tilt angles of the valid samples, degrees.
    pub tilt: Span,
    /// The valid points' bounding box, metres, x, y, z (seed frame, the rig's pose applied).
    pub bbox: [Span; 3],
    /// The input's columns (a text header, or a raw layout's fields).
    pub columns: Vec<String>,
    /// The key column (for logs, the one that looks like a run id) and its values with their
    /// sample counts, in the order they first appear (at most [`MAX_RUNS`] values).
    pub runs: Option<(String, Vec<(String, u64)>)>,
    /// More distinct key values than [`MAX_RUNS`] were seen.
    pub more_runs: bool,
    /// How the servos moved, over every sample read (the invalid ones too: the servos moved
    /// all the same).
    pub pattern: ScanPattern,
    /// Raw distances that pass as valid yet look like a sensor's floor or sentinel: one
    /// value held by far more valid samples than any surface gives one ([`PILE_SHARE`](crate::PILE_SHARE)), or
    /// the largest value of a 16-bit integer. Most held first.
    pub piles: Vec<Pile>,
}

/// The most distinct run values [`scan_info`] lists.
pub const MAX_RUNS: usize = 100;

/// Reads `source` to the end and describes it.
pub fn scan_info(
    source: Source,
    rig: &Rig,
    backend: &mut Backend,
    cancel: &Cancel,
) -> Result<ScanInfo> {
    let mut info = ScanInfo {
        counts: Counts::default(),
        distance: Span::default(),
        pan: Span::default(),
        tilt: Span::default(),
        bbox: [Span::default(); 3],
        columns: Vec::new(),
        runs: None,
        more_runs: false,
        pattern: PatternTracker::default().finish(),
        piles: Vec::new(),
    };
    let mut piles = PileCounter::new();
    let mut pattern = PatternTracker::default();
    let source = if rig.has_backlash() {
        source.with_sweeps()
    } else {
        source
    };
    let mut chunks = Chunks::new(source, DEFAULT_CHUNK, cancel);
    let source_info = chunks.info()?.clone();
    let (rig, units) = chunks.rig_for(rig)?;
    let rig = &rig;
    info.counts.units.push(units);
    info.columns = source_info.columns.clone();
    let k = KernelParams::new(rig);
    let mut runs: Vec<(std::sync::Arc<str>, u64)> = Vec::new();
    let mut seen: std::collections::HashMap<std::sync::Arc<str>, usize> = Default::default();
    let (mut points, mut codes) = (Vec::new(), Vec::new());
    while let Some((chunk, _)) = chunks.next_chunk()? {
        let n = chunk.samples.len();
        points.resize(n, Point::default());
        codes.resize(n, 0);
        let input = Samples::of(&chunk);
        backend.transform_classify(&k, input, &mut points, &mut codes)?;
        info.counts.read += n as u64;
        for key in chunk.keys.iter().flatten() {
            match seen.get(key) {
                Some(&i) => runs[i].1 += 1,
                None if runs.len() < MAX_RUNS => {
                    seen.insert(key.clone(), runs.len());
                    runs.push((key.clone(), 1));
                }
                None => info.more_runs = true,
            }
        }
        for s in &chunk.samples {
            pattern.push(
                rig.pan_rad(s.pan as f64).to_degrees(),
                rig.tilt_rad(s.tilt as f64).to_degrees(),
            );
        }
        for (i, ((s, p), &code)) in chunk.samples.iter().zip(&points).zip(&codes).enumerate() {
            if code != 0 {
                info.counts.dropped[code as usize - 1] += 1;
                continue;
            }
            info.counts.written += 1;
            piles.add(s.distance);
            let sweep = chunk.sweeps().map_or(crate::sample::Sweep::NONE, |w| w[i]);
            let (d, a, b) = rig.physical_at(s, sweep);
            info.distance.add(d);
            info.pan.add(a.to_degrees());
            info.tilt.add(b.to_degrees());
            for (span, v) in info.bbox.iter_mut().zip([p.x, p.y, p.z]) {
                span.add(v as f64);
            }
        }
        chunks.recycle(chunk);
    }
    info.counts.add_report(chunks.report());
    info.pattern = pattern.finish();
    info.piles = piles.finish(rig, info.distance.min, info.distance.max);
    info.runs = source_info.key_column.map(|name| {
        let values = runs.into_iter().map(|(k, n)| (k.to_string(), n)).collect();
        (name, values)
    });
    Ok(info)
}
