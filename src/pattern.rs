//! How a scan moved its servos: along each axis, its sweeps (runs of moves the same way), its
//! step, its turns, fly-backs and wraps, and so whether it is serpentine (each row swept the
//! other way, which shows a servo's backlash) or one-way (which hides it in the angle's zero).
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
    /// Its sweeps: runs of at least one step the same way (fly-backs and wraps not counted).
    pub sweeps: u64,
    /// Positions its sweeps sampled: the least, the median, the most; 0 when none. A turning
    /// point sampled once belongs to the sweep that reached it (a firmware that moves, then
    /// measures, sweeps 178 positions down and 178 back up, not 179).
    pub positions: [u64; 3],
    /// The commonest move, degrees of the commanded angle (0 when none): the grid's step,
    /// which positions that were never sampled (a lidar's missing bins) do not widen.
    pub step: f64,
    /// Sweeps that went the other way from the one before.
    pub turns: u64,
    /// Single moves of more than three steps between sweeps: a raster's returns.
    pub fly_backs: u64,
    /// Single moves a whole number of turns less about a step: a stepper that keeps turning
    /// (359.1° back to 0°), read as angles that wrap.
    pub wraps: u64,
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
                if a.wraps > 0 {
                    s += &format!(", {} wraps", a.wraps);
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
    /// Its start was sampled once, as the last position of the run before.
    shared: bool,
}

/// Moves are tallied by size in buckets this wide, degrees: finer than any servo's step,
/// coarser than the rounding of angles printed with five decimals.
const STEP_BUCKET: f64 = 1e-4;

/// The most move sizes [`AxisTracker`] tallies; random angles have more, and no step.
const MAX_STEP_SIZES: usize = 4096;

/// Follows one axis's commanded angles.
#[derive(Clone, Debug, Default)]
struct AxisTracker {
    last: Option<f64>,
    /// Samples at `last` after the one that reached it.
    held: u64,
    runs: Vec<Run>,
    overflow: bool,
    after: [u64; 2],
    code: u8,
    /// Moves by size bucket: how many, and their sum.
    sizes: std::collections::HashMap<i64, (u64, f64)>,
}

impl AxisTracker {
    fn push(&mut self, v: f64) {
        if v.is_finite() {
            if let Some(last) = self.last.filter(|&l| l != v) {
                let rising = v > last;
                let size = (v - last).abs();
                self.code = if rising { Sweep::ROSE } else { Sweep::FELL };
                let full = self.runs.len() >= MAX_RUNS;
                match self.runs.last_mut() {
                    Some(r) if r.rising == rising => {
                        r.moves += 1;
                        r.span += size;
                    }
                    _ if full => self.overflow = true,
                    previous => {
                        let shared = previous.is_some() && self.held == 0;
                        self.runs.push(Run {
                            rising,
                            moves: 1,
                            span: size,
                            shared,
                        })
                    }
                }
                let bucket = (size / STEP_BUCKET).round() as i64;
                let room = self.sizes.len() < MAX_STEP_SIZES;
                match self.sizes.get_mut(&bucket) {
                    Some(t) => *t = (t.0 + 1, t.1 + size),
                    None if room => {
                        self.sizes.insert(bucket, (1, size));
                    }
                    None => {}
                }
                self.held = 0;
            } else if self.last.is_some() {
                self.held += 1;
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
            wraps: 0,
            after: self.after,
        };
        if self.runs.is_empty() {
            return pattern;
        }
        let step = self.step();
        let sweep = |r: &Run| r.moves > 1 || r.span <= 3.0 * step;
        // A lone move within a step and a half of a whole turn (or several) less: a wrap.
        let wrap = |r: &Run| {
            let turns = (r.span / 360.0).round();
            r.moves == 1 && turns >= 1.0 && (turns * 360.0 - r.span).abs() <= 1.5 * step
        };
        let mut positions = Vec::new();
        let mut sweeps: Vec<Run> = Vec::new();
        let mut previous_swept = false;
        for r in &self.runs {
            if sweep(r) {
                // A start sampled once is the turning point of the sweep before.
                positions.push(r.moves + u64::from(!(r.shared && previous_swept)));
                sweeps.push(*r);
            } else if wrap(r) {
                pattern.wraps += 1;
            } else {
                pattern.fly_backs += 1;
            }
            previous_swept = sweep(r);
        }
        positions.sort_unstable();
        pattern.sweeps = sweeps.len() as u64;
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

impl AxisTracker {
    /// The commonest move: the mean of the moves in the fullest bucket of sizes and its two
    /// neighbours (a step printed with rounding straddles two buckets).
    fn step(&self) -> f64 {
        let Some((&mode, _)) = self
            .sizes
            .iter()
            .max_by(|a, b| a.1 .0.cmp(&b.1 .0).then(b.0.cmp(a.0)))
        else {
            return 0.0;
        };
        let (n, sum) = (mode - 1..=mode + 1)
            .filter_map(|k| self.sizes.get(&k))
            .fold((0, 0.0), |(n, s), t| (n + t.0, s + t.1));
        sum / n as f64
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

/// How the ranges of a log of distances alone repeat: a row of the firmware's grid, for a
/// `[schedule]` hint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RowPeriod {
    /// Samples a row.
    pub samples: usize,
    /// Each row the reverse of the one before (a serpentine).
    pub serpentine: bool,
    /// The correlation of the ranges a row apart (Pearson's, −1 to 1).
    pub correlation: f64,
}

/// The row of a log of distances alone, from the ranges alone: neighbouring rows of a scan see
/// nearly the same profile, one way (`d[i]` against `d[i + L]`) or, in a serpentine, mirrored
/// (row `r`'s sample `j` against row `r + 1`'s `L − 1 − j`, or `L − 2 − j` where the firmware
/// moves before it measures and so samples the turning point once). A row's length has a
/// correlation 0.1 above the one-way correlation half a row away (a smooth profile is alike
/// at small lags, and more so at half of them; a row's two halves are not); the row is the
/// most alike such length, or its shortest whole fraction within 0.02 of it (a row's
/// multiples repeat as well). `None` where no length reaches a correlation of 0.5. A guess:
/// a mirror-symmetric room turned through whole turns makes each turn's halves mirror images,
/// which the ranges alone cannot tell from a serpentine of half turns.
pub fn row_period(ranges: &[f64]) -> Option<RowPeriod> {
    const PAIRS: usize = 2000;
    let n = ranges.len();
    let longest = (n / 3).min(4096);
    if longest < 8 {
        return None;
    }
    // Pearson's correlation of the pairs (i, partner(i)) for i evenly over the log.
    let corr = |partner: &dyn Fn(usize) -> Option<usize>| -> f64 {
        let stride = (n / PAIRS).max(1);
        let (mut k, mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for i in (0..n).step_by(stride) {
            let Some(j) = partner(i).filter(|&j| j < n) else {
                continue;
            };
            let (x, y) = (ranges[i], ranges[j]);
            if !(x.is_finite() && y.is_finite()) {
                continue;
            }
            k += 1.0;
            (sx, sy, sxx, syy, sxy) = (sx + x, sy + y, sxx + x * x, syy + y * y, sxy + x * y);
        }
        let var = (sxx - sx * sx / k) * (syy - sy * sy / k);
        if k < 30.0 || var <= 0.0 {
            return 0.0;
        }
        (sxy - sx * sy / k) / var.sqrt()
    };
    let one_way = |l: usize| corr(&|i| Some(i + l));
    let mirrored = |l: usize, o: usize| {
        corr(&|i| {
            let (r, j) = (i / l, i % l);
            (j + o < l).then(|| (r + 1) * l + (l - o - j))
        })
    };
    // Each length's correlations, one way and mirrored, and how far each stands above the
    // one-way correlation half a row away.
    let mut best: Vec<(usize, bool, f64, f64)> = Vec::new();
    for l in 8..=longest {
        let half = one_way(l / 2);
        let c = one_way(l);
        best.push((l, false, c, c - half));
        for o in [1, 2] {
            let c = mirrored(l, o);
            best.push((l, true, c, c - half));
        }
    }
    // The most alike rows, then the shortest whole fraction of them nearly as alike that
    // stands above half a row (a row's multiples repeat as well).
    let &most = best
        .iter()
        .filter(|b| b.3 >= 0.1)
        .max_by(|a, b| a.2.total_cmp(&b.2).then(b.0.cmp(&a.0)))?;
    if most.2 < 0.5 {
        return None;
    }
    let alike = |b: &&(usize, bool, f64, f64)| b.2 >= most.2 - 0.02 && b.3 >= 0.1;
    let &(samples, serpentine, correlation, _) = (2..=8)
        .rev()
        .filter(|k| most.0 % k == 0)
        .find_map(|k| best.iter().filter(|b| b.0 == most.0 / k).find(alike))
        .unwrap_or(&most);
    Some(RowPeriod {
        samples,
        serpentine,
        correlation,
    })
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
    fn a_firmware_that_moves_then_measures_sweeps_without_the_turning_point() {
        // A TFMini on steppers: 178 samples a column, the tilt stepping before each, down from
        // 90° in even columns and back up from where it ended in odd ones.
        let s = 1.011236;
        let (mut angles, mut tilt) = (Vec::new(), 90.0);
        for column in 0..178 {
            let way = if column % 2 == 0 { -1.0 } else { 1.0 };
            for _ in 0..178 {
                tilt += way * s;
                angles.push(((column + 1) as f32 * s as f32, tilt as f32));
            }
        }
        let p = pattern(&angles);
        assert_eq!(p.tilt.kind, PatternKind::Serpentine);
        assert_eq!((p.tilt.sweeps, p.tilt.positions), (178, [178, 178, 178]));
        assert!((p.tilt.step - s).abs() < 1e-4, "{}", p.tilt.step);
        assert_eq!((p.pan.sweeps, p.pan.positions), (1, [178, 178, 178]));
    }

    #[test]
    fn missing_positions_do_not_widen_the_step() {
        // A 0.3516° beam with a third of its bins never sampled, rows flying back.
        let step = 360.0 / 1024.0;
        let mut angles = Vec::new();
        for row in 0..20 {
            for i in 0..300 {
                if (i * 7 + row) % 3 != 0 {
                    angles.push((row as f32, (-50.0 + step * i as f64) as f32));
                }
            }
        }
        let p = pattern(&angles);
        assert!((p.tilt.step - step).abs() < 1e-4, "{}", p.tilt.step);
        assert_eq!(p.tilt.kind, PatternKind::OneWay);
        assert_eq!((p.tilt.sweeps, p.tilt.fly_backs, p.tilt.wraps), (20, 19, 0));
    }

    #[test]
    fn a_stepper_that_keeps_turning_wraps() {
        // 400 steps a turn, 0.9° each, on through five turns; the tilt up 1° a turn.
        let angles: Vec<(f32, f32)> = (0..2000)
            .map(|n| ((n % 400) as f32 * 0.9, (n / 400) as f32))
            .collect();
        let p = pattern(&angles);
        assert_eq!(p.pan.kind, PatternKind::OneWay);
        assert_eq!((p.pan.sweeps, p.pan.wraps, p.pan.fly_backs), (5, 4, 0));
        assert_eq!(p.pan.positions, [400, 400, 400]);
        assert!(
            p.describe()[0].ends_with("0.900° steps, 4 wraps"),
            "{}",
            p.describe()[0]
        );
    }

    /// The range from the centre of a box room, x −3..4, y −2.5..3, z −1..1.5 m, along the
    /// beam at pan `p`, tilt `t` (degrees).
    fn room(p: f64, t: f64) -> f64 {
        let (p, t) = (p.to_radians(), t.to_radians());
        let dir = [t.cos() * p.cos(), t.cos() * p.sin(), t.sin()];
        let (lo, hi) = ([-3.0, -2.5, -1.0], [4.0, 3.0, 1.5]);
        (0..3)
            .filter(|&k| dir[k] != 0.0)
            .map(|k| if dir[k] > 0.0 { hi[k] } else { lo[k] } / dir[k])
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn a_logs_rows_are_found_from_its_ranges() {
        // A TFMini serpentine, moving before it measures: 178 a column, 60 columns.
        let s = 1.011236;
        let (mut ranges, mut tilt) = (Vec::new(), 90.0);
        for column in 0..60 {
            let way = if column % 2 == 0 { -1.0 } else { 1.0 };
            for _ in 0..178 {
                tilt += way * s;
                ranges.push((room((column + 1) as f64 * s, tilt) * 100.0).round());
            }
        }
        let p = row_period(&ranges).expect("a serpentine's rows");
        assert_eq!((p.samples, p.serpentine), (178, true), "{p:?}");
        // A stepper turning 400 steps a turn, the tilt up 1° a turn.
        let ranges: Vec<f64> = (0..400 * 30)
            .map(|n| (room((n % 400) as f64 * 0.9, (n / 400) as f64) * 100.0).round())
            .collect();
        let p = row_period(&ranges).expect("a turn");
        assert_eq!((p.samples, p.serpentine), (400, false), "{p:?}");
        // Noise repeats nowhere.
        let mut x = 7u32;
        let noise: Vec<f64> = (0..20_000)
            .map(|_| {
                x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
                (x >> 16) as f64
            })
            .collect();
        assert_eq!(row_period(&noise), None);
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
