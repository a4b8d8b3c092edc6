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
    /// value held by far more valid samples than any surface gives one ([`PILE_SHARE`]), or
    /// the largest value of a 16-bit integer. Most held first.
    pub piles: Vec<Pile>,
}

/// A raw distance many valid samples share (see [`ScanInfo::piles`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pile {
    /// The raw value, in the input's distance unit.
    pub raw: f32,
    /// Its distance, metres (the rig's unit and offset applied).
    pub distance: f64,
    /// Valid samples that hold it (at least: within a 4097th of the valid samples).
    pub samples: u64,
    /// Their share of the valid samples.
    pub share: f64,
    /// It is 65535 or 32767, the largest value of a 16-bit integer: a sensor's "no reading".
    pub integer_max: bool,
    /// It is the least valid distance (a floor: `min_range` above it drops it) or the
    /// greatest (`max_range` below it); `None` for a value between.
    pub end: Option<End>,
}

/// Which end of the valid distances a [`Pile`] is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum End {
    /// The least valid distance.
    Least,
    /// The greatest.
    Greatest,
}

/// The least share of the valid samples one raw distance must hold to be a [`Pile`], and how
/// many times the share of the eighth commonest value (the commonest a surface gives). On
/// the real scans: a LIDAR-Lite log's 1 cm "no return" held 3.6 % against 0.36 % for its
/// commonest distance (10 times), a TFMini's 30 cm floor 23 % of a room; rooms scanned at
/// centimetre resolution give their commonest values 1.3–1.7 % each, side by side (ratios
/// near 1), and a Hokuyo's millimetres 0.7 %.
pub const PILE_SHARE: f64 = 0.01;
/// See [`PILE_SHARE`].
pub const PILE_RATIO: f64 = 4.0;
/// The fewest valid samples, of at least 8 distinct distances, in which a share is judged.
const PILE_LEAST_SAMPLES: u64 = 200;

/// The values a stream holds most often, by Misra–Gries: with `K` counters every value
/// held by more than a `K + 1`th of the stream is among them, each counted short by at most
/// that much. Bounded memory for files larger than memory.
struct Frequent {
    counters: std::collections::HashMap<u32, u64>,
    seen: u64,
}

impl Frequent {
    const K: usize = 4096;

    fn new() -> Frequent {
        Frequent {
            counters: Default::default(),
            seen: 0,
        }
    }

    fn add(&mut self, v: f32) {
        self.seen += 1;
        let key = v.to_bits();
        if let Some(c) = self.counters.get_mut(&key) {
            *c += 1;
        } else if self.counters.len() < Self::K {
            self.counters.insert(key, 1);
        } else {
            // At most one sample in K + 1 comes here: the sweep costs O(1) a sample.
            self.counters.retain(|_, c| {
                *c -= 1;
                *c > 0
            });
        }
    }
}

/// The piles among the valid distances: `frequent` counted their raw values, `exact` the
/// 16-bit integer maxima exactly.
fn piles(frequent: &Frequent, exact: &[(f32, u64)], rig: &Rig, span: &Span) -> Vec<Pile> {
    let valid = frequent.seen;
    if valid == 0 {
        return Vec::new();
    }
    let end = |d: f64| {
        if d == span.min {
            Some(End::Least)
        } else if d == span.max {
            Some(End::Greatest)
        } else {
            None
        }
    };
    let mut counts: Vec<u64> = frequent.counters.values().copied().collect();
    counts.sort_unstable_by(|a, b| b.cmp(a));
    // Shares mean little in a handful of samples or of values (a test pattern of five
    // distances): there only the 16-bit maxima are named.
    let least = match counts.get(7) {
        Some(&background) if valid >= PILE_LEAST_SAMPLES => {
            (PILE_SHARE * valid as f64).max(PILE_RATIO * background as f64)
        }
        _ => f64::INFINITY,
    };
    let mut piles: Vec<Pile> = exact
        .iter()
        .filter(|(_, n)| *n > 0)
        .map(|&(raw, n)| (raw, n))
        .chain(
            frequent
                .counters
                .iter()
                .map(|(&k, &n)| (f32::from_bits(k), n))
                .filter(|&(raw, n)| n as f64 >= least && !exact.iter().any(|e| e.0 == raw)),
        )
        .map(|(raw, n)| {
            let distance = rig.distance_m(raw as f64);
            Pile {
                raw,
                distance,
                samples: n,
                share: n as f64 / valid as f64,
                integer_max: raw == 65535.0 || raw == 32767.0,
                end: end(distance),
            }
        })
        .collect();
    piles.sort_by(|a, b| b.samples.cmp(&a.samples).then(a.raw.total_cmp(&b.raw)));
    piles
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
    let mut frequent = Frequent::new();
    let mut integer_max = [(65535.0f32, 0u64), (32767.0, 0)];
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
            frequent.add(s.distance);
            for m in &mut integer_max {
                m.1 += u64::from(s.distance == m.0);
            }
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
    info.piles = piles(&frequent, &integer_max, rig, &info.distance);
    info.runs = source_info.key_column.map(|name| {
        let values = runs.into_iter().map(|(k, n)| (k.to_string(), n)).collect();
        (name, values)
    });
    Ok(info)
}
