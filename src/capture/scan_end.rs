//! When a raster scan is done (`--until done`): its slow axis, the one that steps once a row,
//! has swept its range and turns back (the sketch starts its next pass, or parks the servo
//! at its start). Serpentine and one-way rasters alike: their fast axis turns or flies back
//! every row, which says nothing of the end.

/// Rows the slow axis must have stepped through before a turn of it counts as the end.
const MIN_ROWS: u64 = 2;

/// How many more moves the fast axis makes than the slow one, at least, for the slow one to
/// be known.
const FAST_RATIO: u64 = 4;

/// One axis's moves so far.
#[derive(Clone, Copy, Debug, Default)]
struct Axis {
    /// Moves (changes of the commanded angle between samples).
    moves: u64,
    /// The sign of the first move, and whether a move went the other way since.
    way: f32,
    turned: bool,
}

impl Axis {
    fn step(&mut self, d: f32) {
        if d == 0.0 || !d.is_finite() {
            return;
        }
        self.moves += 1;
        if self.way == 0.0 {
            self.way = d.signum();
        } else if d.signum() != self.way {
            self.turned = true;
        }
    }
}

/// Follows a scan's commanded angles, sample by sample, and says when its raster is done.
#[derive(Clone, Debug, Default)]
pub(crate) struct ScanEnd {
    last: Option<(f32, f32)>,
    axes: [Axis; 2],
}

impl ScanEnd {
    /// Takes the next sample's pan and tilt (as read); whether the scan is done with it (it
    /// is the first of the next pass).
    pub(crate) fn push(&mut self, pan: f32, tilt: f32) -> bool {
        if let Some((p, t)) = self.last.replace((pan, tilt)) {
            self.axes[0].step(pan - p);
            self.axes[1].step(tilt - t);
        }
        self.done()
    }

    /// The slow axis has turned after stepping through rows, while the fast one moved at
    /// least [`FAST_RATIO`] times as often.
    pub(crate) fn done(&self) -> bool {
        let (slow, fast) = self.slow_fast();
        slow.turned && slow.moves > MIN_ROWS && fast.moves >= FAST_RATIO * slow.moves
    }

    /// Rows so far (the slow axis's positions), once the fast axis shows it is a raster.
    pub(crate) fn rows(&self) -> Option<u64> {
        let (slow, fast) = self.slow_fast();
        (slow.moves > 0 && fast.moves >= FAST_RATIO * slow.moves).then_some(slow.moves + 1)
    }

    fn slow_fast(&self) -> (Axis, Axis) {
        let [a, b] = self.axes;
        if a.moves <= b.moves {
            (a, b)
        } else {
            (b, a)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A serpentine raster of `rows` rows of `cols`, tilt slow, from the top down.
    fn serpentine(rows: usize, cols: usize) -> Vec<(f32, f32)> {
        (0..rows)
            .flat_map(|r| {
                (0..cols).map(move |c| {
                    let c = if r % 2 == 0 { c } else { cols - 1 - c };
                    (c as f32 * 2.0 - 60.0, 30.0 - r as f32 * 2.0)
                })
            })
            .collect()
    }

    #[test]
    fn a_raster_is_done_at_the_first_sample_of_its_next_pass() {
        for one_way in [false, true] {
            let mut pass = serpentine(12, 20);
            if one_way {
                pass = (0..12 * 20)
                    .map(|i| ((i % 20) as f32 * 2.0 - 60.0, 30.0 - (i / 20) as f32 * 2.0))
                    .collect();
            }
            let mut end = ScanEnd::default();
            for (i, &(p, t)) in pass.iter().enumerate() {
                assert!(!end.push(p, t), "one_way {one_way}: done at {i}");
            }
            assert_eq!(end.rows(), Some(12));
            // The next pass starts again at the top.
            assert!(end.push(pass[0].0, pass[0].1), "one_way {one_way}");
        }
    }

    #[test]
    fn a_servo_parked_at_its_start_ends_it_and_random_angles_never_do() {
        let mut end = ScanEnd::default();
        for (p, t) in serpentine(5, 30) {
            end.push(p, t);
        }
        assert!(end.push(0.0, 30.0), "parked back at the top");
        let mut end = ScanEnd::default();
        let mut x = 12345u64;
        for _ in 0..10_000 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let (p, t) = ((x >> 40) as f32 / 1e5, (x >> 20 & 0xfffff) as f32 / 1e4);
            assert!(!end.push(p, t));
        }
    }
}
