//! Raw distances that pass as valid yet are no surface's: a value a sensor prints for "too
//! near" or "no reading", held by far more samples than any surface gives one range. `info`
//! names them; `calibrate` leaves them out of its fit.

use crate::rig::Rig;

/// A raw distance many valid samples share: a sensor's floor or sentinel, not a surface.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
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
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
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

/// Counts the raw distances of valid samples, one at a time, in bounded memory, and says
/// which are piles.
pub(crate) struct PileCounter {
    frequent: Frequent,
    /// The 16-bit integer maxima, counted exactly: named at any share.
    integer_max: [(f32, u64); 2],
}

impl PileCounter {
    pub(crate) fn new() -> PileCounter {
        PileCounter {
            frequent: Frequent::new(),
            integer_max: [(65535.0, 0), (32767.0, 0)],
        }
    }

    /// Takes in a valid sample's raw distance.
    pub(crate) fn add(&mut self, raw: f32) {
        self.frequent.add(raw);
        for m in &mut self.integer_max {
            m.1 += u64::from(raw == m.0);
        }
    }

    /// The piles among the distances taken in, most held first; `least` and `greatest` are
    /// the valid distances' ends, metres (with `rig`'s unit and offset, as [`Pile::distance`]).
    pub(crate) fn finish(&self, rig: &Rig, least: f64, greatest: f64) -> Vec<Pile> {
        let (frequent, exact) = (&self.frequent, &self.integer_max);
        let valid = frequent.seen;
        if valid == 0 {
            return Vec::new();
        }
        let end = |d: f64| {
            if d == least {
                Some(End::Least)
            } else if d == greatest {
                Some(End::Greatest)
            } else {
                None
            }
        };
        let mut counts: Vec<u64> = frequent.counters.values().copied().collect();
        counts.sort_unstable_by(|a, b| b.cmp(a));
        // Shares mean little in a handful of samples or of values (a test pattern of five
        // distances): there only the 16-bit maxima are named.
        let fewest = match counts.get(7) {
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
                    .filter(|&(raw, n)| n as f64 >= fewest && !exact.iter().any(|e| e.0 == raw)),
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
}
