//! The angles a firmware steps through, for logs that print the distance alone: a rig file's
//! `[schedule]`. The firmware moves, then measures: a row's first sample is one `step` past
//! its `start`, and a serpentine scan's next row runs back from where the last one ended.
//!
//! ```toml
//! [schedule]            # a TFMini on two steppers: 178 × 178 samples of one number a line
//! fast = "tilt"         # the axis that moves between samples; the other moves between rows
//! tilt = { start = 90.0, step = -1.011236, count = 178 }
//! pan = { start = 0.0, step = 1.011236, count = 178 }
//! serpentine = true
//! ```
//!
//! Every line that holds a reading is a position of the grid, a bad line too (a mangled
//! reading still moved the servo); blank lines, banners and headers are not.

use serde::{Deserialize, Serialize};

/// One axis of a [`Schedule`], in the rig's `angle_unit`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Steps {
    /// The position before the first move (the fast axis: before each row's first sample; the
    /// slow axis: before the first row).
    pub start: f64,
    /// The move before each sample (fast) or each row (slow), signed.
    pub step: f64,
    /// Samples a row (fast) or rows (slow).
    pub count: u64,
}

/// Which servo a schedule moves between samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// The pan servo.
    Pan,
    /// The tilt servo.
    Tilt,
}

/// The grid a firmware scans, for logs without angle columns.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Schedule {
    /// The axis that moves between samples; the other moves between rows.
    pub fast: Axis,
    /// The pan servo's positions.
    pub pan: Steps,
    /// The tilt servo's positions.
    pub tilt: Steps,
    /// Each row runs back from where the last one ended (false: each row starts again from
    /// `start`).
    #[serde(default)]
    pub serpentine: bool,
    /// The log holds several grids, one after another (each a run); without it a log longer
    /// than one grid is an error.
    #[serde(default)]
    pub repeat: bool,
}

/// What is wrong with a schedule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ScheduleError {
    /// A count of zero, a step of zero or a value that is not finite.
    #[error("schedule.{axis}.{key} = {value} is not allowed ({why})")]
    Value {
        /// `pan` or `tilt`.
        axis: &'static str,
        /// `start`, `step` or `count`.
        key: &'static str,
        /// Its value.
        value: f64,
        /// What is allowed.
        why: &'static str,
    },
    /// A schedule for raw records, which hold their angles.
    #[error("a schedule gives the angles of text logs; raw records hold their own")]
    NotText,
    /// The grid has more positions than a count holds.
    #[error("the schedule's grid of {fast} × {slow} positions is more than 2^63")]
    TooLarge {
        /// Samples a row.
        fast: u64,
        /// Rows.
        slow: u64,
    },
}

impl std::str::FromStr for Schedule {
    type Err = String;

    /// The `[schedule]` table's keys on one line, as the command line's `--schedule` takes
    /// them: `fast = "tilt", tilt = { start = 90, step = -1.011236, count = 178 }, pan = {
    /// start = 0, step = 1.011236, count = 178 }, serpentine = true` (TOML, braces optional).
    fn from_str(text: &str) -> Result<Schedule, String> {
        #[derive(Deserialize)]
        struct Wrapper {
            schedule: Schedule,
        }
        let body = text.trim();
        let table = if body.starts_with('{') {
            body.to_owned()
        } else {
            format!("{{ {body} }}")
        };
        let s = toml::from_str::<Wrapper>(&format!("schedule = {table}"))
            .map_err(|e| format!("'{text}' is not a schedule: {}", e.message()))?
            .schedule;
        s.check().map_err(|e| e.to_string())?;
        Ok(s)
    }
}

impl std::fmt::Display for Schedule {
    /// The keys on one line, as `str::parse` reads them back (a site file's and the
    /// command line's form).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let steps = |s: &Steps| {
            format!(
                "{{ start = {:?}, step = {:?}, count = {} }}",
                s.start, s.step, s.count
            )
        };
        let fast = match self.fast {
            Axis::Pan => "pan",
            Axis::Tilt => "tilt",
        };
        write!(
            f,
            "{{ fast = \"{fast}\", pan = {}, tilt = {}, serpentine = {}, repeat = {} }}",
            steps(&self.pan),
            steps(&self.tilt),
            self.serpentine,
            self.repeat
        )
    }
}

impl Schedule {
    /// The fast axis's steps and the slow one's.
    fn axes(&self) -> (&Steps, &Steps) {
        match self.fast {
            Axis::Pan => (&self.pan, &self.tilt),
            Axis::Tilt => (&self.tilt, &self.pan),
        }
    }

    /// Samples in one grid.
    pub fn grid(&self) -> u64 {
        let (f, s) = self.axes();
        f.count.saturating_mul(s.count)
    }

    /// Checks that the schedule describes a grid: counts and steps not zero, every value
    /// finite and within f32 (the angles are f32 samples).
    pub fn check(&self) -> Result<(), ScheduleError> {
        for (axis, s) in [("pan", &self.pan), ("tilt", &self.tilt)] {
            let bad = |key, value, why| {
                Err(ScheduleError::Value {
                    axis,
                    key,
                    value,
                    why,
                })
            };
            if s.count == 0 {
                return bad(
                    "count",
                    0.0,
                    "a grid has at least one position a row and one row",
                );
            }
            let finite = |v: f64| v.is_finite() && (v as f32).is_finite();
            if !finite(s.start) {
                return bad("start", s.start, "finite, in angle_unit");
            }
            if !finite(s.step) || s.step == 0.0 {
                return bad("step", s.step, "finite and not zero, in angle_unit");
            }
        }
        let (f, s) = self.axes();
        if f.count
            .checked_mul(s.count)
            .is_none_or(|g| g > i64::MAX as u64)
        {
            return Err(ScheduleError::TooLarge {
                fast: f.count,
                slow: s.count,
            });
        }
        Ok(())
    }

    /// The (pan, tilt) the firmware had moved to when it took the sample at `position` (0 is
    /// the log's first reading), in `angle_unit`; `None` past the grid's end unless the
    /// schedule repeats. The schedule must have passed [`Schedule::check`].
    pub fn angles(&self, position: u64) -> Option<(f64, f64)> {
        let (f, s) = self.axes();
        let grid = f.count * s.count;
        if position >= grid && !self.repeat {
            return None;
        }
        let k = position % grid;
        let (row, j) = (k / f.count, k % f.count);
        let fast = if self.serpentine && row % 2 == 1 {
            // Back from the row's end, `start + count · step`, one step before each sample.
            f.start + (f.count - 1 - j) as f64 * f.step
        } else {
            f.start + (j + 1) as f64 * f.step
        };
        let slow = s.start + (row + 1) as f64 * s.step;
        Some(match self.fast {
            Axis::Pan => (fast, slow),
            Axis::Tilt => (slow, fast),
        })
    }

    /// The run (0-based grid) of the sample at `position`.
    pub fn run(&self, position: u64) -> u64 {
        position / self.grid()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tfmini() -> Schedule {
        let steps = |start, step| Steps {
            start,
            step,
            count: 178,
        };
        Schedule {
            fast: Axis::Tilt,
            tilt: steps(90.0, -1.011236),
            pan: steps(0.0, 1.011236),
            serpentine: true,
            repeat: false,
        }
    }

    #[test]
    fn the_command_lines_form_reads_back() {
        let given: Schedule = "fast = \"tilt\", tilt = { start = 90, step = -1.011236, count = \
                               178 }, pan = { start = 0, step = 1.011236, count = 178 }, \
                               serpentine = true"
            .parse()
            .unwrap();
        assert_eq!(given, tfmini());
        assert_eq!(given.to_string().parse::<Schedule>(), Ok(given));
        let zero = "fast = \"pan\", pan = { start = 0, step = 1, count = 0 }, \
                    tilt = { start = 0, step = 1, count = 2 }";
        let e = zero.parse::<Schedule>().unwrap_err();
        assert!(e.contains("schedule.pan.count = 0"), "{e}");
        let e = "fast = \"roll\"".parse::<Schedule>().unwrap_err();
        assert!(e.contains("is not a schedule") && e.contains("roll"), "{e}");
    }

    #[test]
    fn a_serpentine_grid_moves_then_measures() {
        let s = tfmini();
        s.check().unwrap();
        let near = |a: f64, b: f64| (a - b).abs() < 1e-6;
        // Column 0: tilt 88.99 … −90, pan one step.
        let (p, t) = s.angles(0).unwrap();
        assert!(near(p, 1.011236) && near(t, 90.0 - 1.011236), "{p} {t}");
        let (_, t) = s.angles(177).unwrap();
        assert!(near(t, 90.0 - 178.0 * 1.011236), "{t}");
        // Column 1 runs back up: −88.99 … 90, pan two steps.
        let (p, t) = s.angles(178).unwrap();
        assert!(
            near(p, 2.0 * 1.011236) && near(t, 90.0 - 177.0 * 1.011236),
            "{p} {t}"
        );
        let (_, t) = s.angles(2 * 178 - 1).unwrap();
        assert!(near(t, 90.0), "{t}");
        assert_eq!(s.angles(178 * 178), None);
        let again = Schedule { repeat: true, ..s };
        assert_eq!(again.angles(178 * 178), s.angles(0));
        assert_eq!(again.run(178 * 178 + 5), 1);
    }

    #[test]
    fn a_one_way_grid_starts_each_row_again() {
        // A LIDAR-Lite on a 400-step stepper, the tilt servo up 1° a turn.
        let s = Schedule {
            fast: Axis::Pan,
            pan: Steps {
                start: -0.9,
                step: 0.9,
                count: 400,
            },
            tilt: Steps {
                start: 9.0,
                step: 1.0,
                count: 77,
            },
            serpentine: false,
            repeat: false,
        };
        s.check().unwrap();
        assert_eq!(s.angles(0), Some((0.0, 10.0)));
        let (p, t) = s.angles(401).unwrap();
        assert!((p - 0.9).abs() < 1e-9 && t == 11.0, "{p} {t}");
    }

    #[test]
    fn schedules_that_describe_no_grid_are_refused() {
        let good = tfmini();
        let mut zero_count = good;
        zero_count.pan.count = 0;
        let mut zero_step = good;
        zero_step.tilt.step = 0.0;
        let mut nan = good;
        nan.pan.start = f64::NAN;
        let mut huge = good;
        (huge.pan.count, huge.tilt.count) = (u64::MAX / 2, 4);
        for (s, key) in [
            (zero_count, "schedule.pan.count = 0"),
            (zero_step, "schedule.tilt.step = 0"),
            (nan, "schedule.pan.start = NaN"),
            (huge, "more than 2^63"),
        ] {
            let e = s.check().unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        }
    }
}
