//! How a scan moved its servos: along each axis, its sweeps (runs of moves the same way), its
//! step, its turns and fly-backs, and so whether it is serpentine (each row swept the other
//! way, which shows a servo's backlash) or one-way (which hides it in the angle's zero).
//! Read from the samples in the order they were taken, every sample the capture holds.

use crate::sample::Sweep;
#[cfg(test)]
use crate::sample::SweepTracker;

/// What an axis's moves make.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PatternKind {
    /// The axis never moved.
    Still,
    /// Every sweep goes the same way (rows flying back between them, or the slow axis of a
    /// raster).
    OneWay,
    /// Sweeps go both ways in turn, as a serpentine scan's rows do.
    Serpentine,
    /// Neither: moves both ways with no rows (random angles, hand-held).
    Irregular,
}

impl PatternKind {
    /// Its name in words.
    pub fn name(self) -> &'static str {
        match self {
            PatternKind::Still => "still",
            PatternKind::OneWay => "one-way",
            PatternKind::Serpentine => "serpentine",
            PatternKind::Irregular => "irregular",
        }
    }
}

/// How one axis moved.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct AxisPattern {
    /// What its moves make.
    pub kind: PatternKind,
    /// Its sweeps: runs of at least one step the same way (fly-backs not counted).
    pub sweeps: u64,
    /// Positions (steps + 1) of its sweeps: the least, the median, the most; 0 when none.
    pub positions: [u64; 3],
    /// The median step of its sweeps, degrees of the commanded angle (0 when none).
    pub step: f64,
    /// Sweeps that went the other way from the one before.
    pub turns: u64,
    /// Single moves of more than three steps between sweeps: a raster's returns.
    pub fly_backs: u64,
    /// Samples after a rise of the commanded angle, and after a fall.
    pub after: [u64; 2],
}

/// How a scan moved both servos.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ScanPattern {
    /// The pan servo.
    pub pan: AxisPattern,
    /// The tilt servo.
    pub tilt: AxisPattern,
}

impl ScanPattern {
    /// One line for each axis, in words.
    pub fn describe(&self) -> [String; 2] {
        [&self.pan, &self.tilt].map(|a| {
            let mut s = a.kind.name().to_string();
            if a.sweeps > 0 {
                let [least, median, most] = a.positions;
                let positions = if least == most {
                    format!("{median}")
                } else {
                    format!("{median} (from {least} to {most})")
                };
                s += &format!(
                    ", {} sweep{} of {positions} positions, {:.3}° steps",
                    a.sweeps,
                    if a.sweeps == 1 { "" } else { "s" },
                    a.step
                );
                if a.turns > 0 {
                    s += &format!(", {} turns", a.turns);
                }
                if a.fly_backs > 0 {
                    s += &format!(", {} fly-backs", a.fly_backs);
                }
            }
            s
        })
    }
}

/// The most runs an axis keeps for [`PatternTracker`]: beyond it the axis is irregular.
const MAX_RUNS: usize = 1 << 20;

/// A run of moves one way.
#[derive(Clone, Copy, Debug)]
struct Run {
    rising: bool,
    moves: u64,
    span: f64,
}

/// Follows one axis's commanded angles.
#[derive(Clone, Debug, Default)]
struct AxisTracker {
    last: Option<f64>,
    runs: Vec<Run>,
    overflow: bool,
    after: [u64; 2],
    code: u8,
}

impl AxisTracker {
    fn push(&mut self, v: f64) {
        if v.is_finite() {
            if let Some(last) = self.last.filter(|&l| l != v) {
                let rising = v > last;
                self.code = if rising { Sweep::ROSE } else { Sweep::FELL };
                let full = self.runs.len() >= MAX_RUNS;
                match self.runs.last_mut() {
                    Some(r) if r.rising == rising => {
                        r.moves += 1;
                        r.span += (v - last).abs();
                    }
                    _ if full => self.overflow = true,
                    _ => self.runs.push(Run {
                        rising,
                        moves: 1,
                        span: (v - last).abs(),
                    }),
                }
            }
            self.last = Some(v);
        }
        match self.code {
            Sweep::ROSE => self.after[0] += 1,
            Sweep::FELL => self.after[1] += 1,
            _ => {}
        }
    }

    fn finish(&self) -> AxisPattern {
        let mut pattern = AxisPattern {
            kind: PatternKind::Still,
            sweeps: 0,
            positions: [0; 3],
            step: 0.0,
            turns: 0,
            fly_backs: 0,
            after: self.after,
        };
        if self.runs.is_empty() {
            return pattern;
        }
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        // The step: the median step of the runs of several moves (a lone move may be a
        // fly-back), or of all runs where none has several.
        let several: Vec<f64> = self
            .runs
            .iter()
            .filter(|r| r.moves > 1)
            .map(|r| r.span / r.moves as f64)
            .collect();
        let step = if several.is_empty() {
            median(self.runs.iter().map(|r| r.span).collect())
        } else {
            median(several)
        };
        let (sweeps, fly_backs): (Vec<Run>, Vec<Run>) = self
            .runs
            .iter()
            .partition(|r| r.moves > 1 || r.span <= 3.0 * step);
        let mut positions: Vec<u64> = sweeps.iter().map(|r| r.moves + 1).collect();
        positions.sort_unstable();
        pattern.sweeps = sweeps.len() as u64;
        pattern.fly_backs = fly_backs.len() as u64;
        pattern.step = step;
        pattern.turns = sweeps
            .windows(2)
            .filter(|w| w[0].rising != w[1].rising)
            .count() as u64;
        if let (Some(&least), Some(&most)) = (positions.first(), positions.last()) {
            pattern.positions = [least, positions[positions.len() / 2], most];
        }
        let moves = |rising: bool| -> u64 {
            sweeps
                .iter()
                .filter(|r| r.rising == rising)
                .map(|r| r.moves)
                .sum()
        };
        let (up, down) = (moves(true), moves(false));
        // Rows: sweeps of several steps (random angles rise or fall two steps running at
        // most, mostly).
        let rows = pattern.positions[1] >= 4;
        pattern.kind = if self.overflow {
            PatternKind::Irregular
        } else if up == 0 || down == 0 {
            PatternKind::OneWay
        } else if !rows {
            PatternKind::Irregular
        } else if up.min(down) * 4 >= up + down {
            PatternKind::Serpentine
        } else if up.min(down) * 10 <= up + down {
            PatternKind::OneWay
        } else {
            PatternKind::Irregular
        };
        pattern
    }
}

/// Follows a scan's commanded angles (degrees), sample by sample, in the order they were
/// taken.
#[derive(Clone, Debug, Default)]
pub(crate) struct PatternTracker {
    axes: [AxisTracker; 2],
}

impl PatternTracker {
    /// Takes the next sample's commanded pan and tilt, degrees.
    pub(crate) fn push(&mut self, pan: f64, tilt: f64) {
        self.axes[0].push(pan);
        self.axes[1].push(tilt);
    }

    /// The pattern of the samples so far.
    pub(crate) fn finish(&self) -> ScanPattern {
        ScanPattern {
            pan: self.axes[0].finish(),
            tilt: self.axes[1].finish(),
        }
    }
}

/// Whether the samples of `sweeps` came after moves of each axis both ways, enough of each
/// for the difference to show: at least a tenth of those after a move, and ten samples, after
/// the rarer way. A serpentine scan's fast axis does; a one-way raster's does not (its
/// fly-backs leave one sample a row after a fall), nor does any scan's slow axis.
pub(crate) fn both_ways(sweeps: &[Sweep]) -> [bool; 2] {
    let mut after = [[0u64; 2]; 2];
    for s in sweeps {
        for (axis, code) in [s.pan(), s.tilt()].into_iter().enumerate() {
            match code {
                Sweep::ROSE => after[axis][0] += 1,
                Sweep::FELL => after[axis][1] += 1,
                _ => {}
            }
        }
    }
    after.map(|[up, down]| {
        let rarer = up.min(down);
        rarer >= 10 && rarer * 10 >= up + down
    })
}

/// The sweeps of raw angles, for tests of [`both_ways`].
#[cfg(test)]
fn sweeps_of(angles: &[(f32, f32)]) -> Vec<Sweep> {
    let mut t = SweepTracker::default();
    angles.iter().map(|&(a, b)| t.next(a, b)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rows along pan at tilts 60, 55, ...: serpentine or one-way.
    fn grid(serpentine: bool) -> Vec<(f32, f32)> {
        let mut v = Vec::new();
        for row in 0..9 {
            let tilt = 60.0 - 5.0 * row as f32;
            for i in 0..41 {
                let pan = -60.0 + 3.0 * i as f32;
                let pan = if serpentine && row % 2 == 1 {
                    -pan
                } else {
                    pan
                };
                v.push((pan, tilt));
            }
        }
        v
    }

    fn pattern(angles: &[(f32, f32)]) -> ScanPattern {
        let mut t = PatternTracker::default();
        for &(a, b) in angles {
            t.push(a as f64, b as f64);
        }
        t.finish()
    }

    #[test]
    fn a_serpentine_scan_is_named_and_measured() {
        let p = pattern(&grid(true));
        assert_eq!(p.pan.kind, PatternKind::Serpentine);
        assert_eq!(p.pan.sweeps, 9);
        assert_eq!(p.pan.positions, [41, 41, 41]);
        assert_eq!(p.pan.turns, 8);
        assert!((p.pan.step - 3.0).abs() < 1e-9);
        assert_eq!(p.tilt.kind, PatternKind::OneWay);
        assert_eq!(p.tilt.sweeps, 1);
        assert_eq!(p.tilt.positions, [9, 9, 9]);
        assert!((p.tilt.step - 5.0).abs() < 1e-9);
        assert_eq!(both_ways(&sweeps_of(&grid(true))), [true, false]);
        assert!(p.describe()[0].starts_with("serpentine, 9 sweeps of 41 positions"));
    }

    #[test]
    fn a_raster_is_one_way_with_fly_backs() {
        let p = pattern(&grid(false));
        assert_eq!(p.pan.kind, PatternKind::OneWay);
        assert_eq!(p.pan.sweeps, 9);
        assert_eq!(p.pan.fly_backs, 8);
        assert_eq!(p.pan.turns, 0);
        assert_eq!(both_ways(&sweeps_of(&grid(false))), [false, false]);
    }

    #[test]
    fn random_angles_are_irregular_and_a_fixed_axis_still() {
        let mut x = 12345u32;
        let angles: Vec<(f32, f32)> = (0..2000)
            .map(|_| {
                x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
                ((x >> 16) as f32 / 65536.0 * 90.0, 10.0)
            })
            .collect();
        let p = pattern(&angles);
        assert_eq!(p.pan.kind, PatternKind::Irregular);
        assert_eq!(p.tilt.kind, PatternKind::Still);
        assert_eq!(both_ways(&sweeps_of(&angles)), [true, false]);
    }
}
