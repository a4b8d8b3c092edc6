//! Logs of distances alone, the angles the firmware's order: a rig file's `[schedule]`. Logs
//! in the shapes real rigs print (a TFMini on two steppers, 178 × 178 serpentine, move then
//! measure; a LIDAR-Lite on a 400-step pan stepper with a tilt servo up 1° a turn, banners,
//! blank lines and a mangled reading among them) against the f64 reference (seed eq. 5) fed
//! the angles the firmware moved to, worked out here from its loops, not from the schedule.

use rand::Rng;

use crate::common;
use crate::common::{near_reference, ply_points as points, rng, run_cli};

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    vec![
        common::cpu(
            "a_serpentine_stepper_log_of_distances_alone",
            a_serpentine_stepper_log_of_distances_alone,
        ),
        common::cpu(
            "a_one_way_turn_log_counts_every_reading",
            a_one_way_turn_log_counts_every_reading,
        ),
        common::cpu(
            "schedules_that_do_not_fit_are_refused",
            schedules_that_do_not_fit_are_refused,
        ),
        common::cpu(
            "a_log_without_its_schedule_is_hinted_its_row",
            a_log_without_its_schedule_is_hinted_its_row,
        ),
    ]
}

/// A log of distances alone and no schedule: the error says what it is, and the hint gives
/// the row its ranges repeat with (a stepper's 400 steps a turn through a furnished room).
fn a_log_without_its_schedule_is_hinted_its_row() {
    let dir = tempfile::tempdir().unwrap();
    // A room with a box beside the scanner, by ray casting: not mirror-symmetric, or its
    // turn's two halves would be mirror images of each other, which the ranges alone cannot
    // tell from a serpentine of half turns.
    use pantilt::hooks::scene::{Aabb, Scene};
    let scene = Scene {
        room: Aabb {
            min: pantilt::DVec3::new(-3.0, -2.5, -1.0),
            max: pantilt::DVec3::new(4.0, 3.2, 1.5),
        },
        obstacle: Aabb {
            min: pantilt::DVec3::new(1.8, 0.3, -1.0),
            max: pantilt::DVec3::new(2.4, 1.1, 0.2),
        },
    };
    let room = |p: f64, t: f64| {
        let (p, t) = (p.to_radians(), t.to_radians());
        let dir = pantilt::DVec3::new(t.cos() * p.cos(), t.cos() * p.sin(), t.sin());
        scene.cast(pantilt::DVec3::ZERO, dir)
    };
    let log: String = (0..400 * 12)
        .map(|n| {
            format!(
                "{}\n",
                (room((n % 400) as f64 * 0.9, (n / 400) as f64) * 100.0).round()
            )
        })
        .collect();
    std::fs::write(dir.path().join("turns.log"), log).unwrap();
    let (ok, _, err) = run_cli(&["info", "turns.log"], dir.path());
    assert!(!ok);
    assert!(
        err.contains("a log of distances alone?")
            && err.contains(
                "its ranges repeat every 400 samples (a guess from the ranges alone): count = \
                 400 for the fast axis",
            ),
        "{err}"
    );
}

fn a_serpentine_stepper_log_of_distances_alone() {
    let (mut rng, _) = rng("schedule-tfmini");
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("rig.toml"),
        "distance_unit = \"cm\"\n\n[schedule]\nfast = \"tilt\"\n\
         tilt = { start = 90.0, step = -1.011236, count = 178 }\n\
         pan = { start = 0.0, step = 1.011236, count = 178 }\nserpentine = true\n",
    )
    .unwrap();
    // The firmware: for each column, the pan steps once; then the tilt steps and the TFMini
    // measures, 178 times, down from 90° in even columns, back up from where it ended in odd.
    let s = 1.011236;
    let (mut log, mut want) = (String::new(), Vec::new());
    let mut tilt = 90.0;
    for column in 0..178 {
        let pan = (column + 1) as f64 * s;
        let dir = if column % 2 == 0 { -1.0 } else { 1.0 };
        for _ in 0..178 {
            tilt += dir * s;
            let cm: u32 = rng.random_range(31..1200);
            log += &format!("{cm}\n");
            want.push((pan, tilt, cm as f64 / 100.0));
        }
    }
    std::fs::write(dir.path().join("LengthData.txt"), log).unwrap();
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "LengthData.txt",
            "--rig",
            "rig.toml",
            "-o",
            "out.ply",
            "--backend",
            "cpu",
            "-q",
        ],
        dir.path(),
    );
    assert!(ok, "{err}");
    near_reference(&points(dir.path()), &want, "TFMini serpentine");
    // The command line's --schedule overrides the rig file's (here one of another grid).
    std::fs::write(
        dir.path().join("other.toml"),
        "distance_unit = \"cm\"\n\n[schedule]\nfast = \"pan\"\n\
         pan = { start = 0.0, step = 1.0, count = 100 }\n\
         tilt = { start = 0.0, step = 1.0, count = 100 }\n",
    )
    .unwrap();
    let schedule = "fast = \"tilt\", tilt = { start = 90, step = -1.011236, count = 178 }, \
                    pan = { start = 0, step = 1.011236, count = 178 }, serpentine = true";
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "LengthData.txt",
            "--rig",
            "other.toml",
            "--schedule",
            schedule,
            "-o",
            "out.ply",
            "--backend",
            "cpu",
            "-q",
        ],
        dir.path(),
    );
    assert!(ok, "{err}");
    near_reference(&points(dir.path()), &want, "--schedule");
    // info sees the scheduled angles as logged ones.
    let (ok, out, err) = run_cli(&["info", "LengthData.txt", "--rig", "rig.toml"], dir.path());
    assert!(ok, "{err}");
    assert!(
        out.contains("samples:  31684")
            && out.contains("serpentine, 178 sweeps of 178 positions")
            && out.contains("schedule: 31684 positions, the whole grid of 31684"),
        "{out}"
    );
}

fn a_one_way_turn_log_counts_every_reading() {
    let (mut rng, _) = rng("schedule-turns");
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("rig.toml"),
        "distance_unit = \"cm\"\nmin_range = 0.05\n\n[schedule]\nfast = \"pan\"\n\
         pan = { start = -0.9, step = 0.9, count = 400 }\n\
         tilt = { start = 9.0, step = 1.0, count = 5 }\n",
    )
    .unwrap();
    // A banner and blank lines hold no reading; a mangled reading still moved the stepper;
    // `1` is the LIDAR-Lite's no return. The log stops part-way through its last turn.
    let (mut log, mut want) = ("LIDAR scanner v2\nready\n\n".to_owned(), Vec::new());
    for n in 0..(4 * 400 + 123) {
        let (pan, tilt) = ((n % 400) as f64 * 0.9, 10.0 + (n / 400) as f64);
        match n {
            777 => log += "52.7.1\n",
            900 => log += "1\n",
            _ => {
                let cm: u32 = rng.random_range(20..4000);
                log += &format!("{cm}\n");
                want.push((pan, tilt, cm as f64 / 100.0));
            }
        }
        if n % 400 == 399 {
            log += "\n";
        }
    }
    std::fs::write(dir.path().join("turns.log"), log).unwrap();
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "turns.log",
            "--rig",
            "rig.toml",
            "-o",
            "out.ply",
            "--backend",
            "cpu",
            "--on-bad-line",
            "skip",
        ],
        dir.path(),
    );
    assert!(ok, "{err}");
    assert!(
        err.contains("dropped 1 (below min_range 1), 1 bad line"),
        "{err}"
    );
    near_reference(&points(dir.path()), &want, "one-way turns");
    // info says how much of the grid the log covered: the bad line was a position too.
    let (ok, out, err) = run_cli(
        &[
            "info",
            "turns.log",
            "--rig",
            "rig.toml",
            "--on-bad-line",
            "skip",
        ],
        dir.path(),
    );
    assert!(ok, "{err}");
    assert!(
        out.contains(
            "schedule: 1723 positions, 1723 of a grid's 2000 positions: a partial scan of 4 \
             whole rows and 123 of 400 in the next"
        ),
        "{out}"
    );
}

fn schedules_that_do_not_fit_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let rig = |schedule: &str| format!("[schedule]\n{schedule}\n");
    let grid = "fast = \"pan\"\npan = { start = 0.0, step = 1.0, count = 3 }\n\
                tilt = { start = 0.0, step = 1.0, count = 2 }";
    std::fs::write(dir.path().join("six.txt"), "1\n2\n3\n4\n5\n6\n").unwrap();
    std::fs::write(dir.path().join("seven.txt"), "1\n2\n3\n4\n5\n6\n7\n").unwrap();
    std::fs::write(dir.path().join("angles.csv"), "tilt,distance\n1,2\n2,2\n").unwrap();
    for (schedule, input, words) in [
        (
            grid.replace("count = 3", "count = 0"),
            "six.txt",
            &["schedule.pan.count = 0", "rig file 'rig.toml'"][..],
        ),
        (
            grid.replace("step = 1.0, count = 2", "step = 0.0, count = 2"),
            "six.txt",
            &["schedule.tilt.step = 0"],
        ),
        (
            format!("{grid}\nfast = \"tilt\""),
            "six.txt",
            &["rig file 'rig.toml'", "fast"],
        ),
        (
            grid.to_owned(),
            "seven.txt",
            &["seven.txt:7", "past the schedule's grid of 6 samples"],
        ),
        (
            grid.to_owned(),
            "angles.csv",
            &["column 'tilt' holds the tilt, which the schedule gives as its slow axis"],
        ),
    ] {
        std::fs::write(dir.path().join("rig.toml"), rig(&schedule)).unwrap();
        let (ok, _, err) = run_cli(
            &["convert", input, "--rig", "rig.toml", "-o", "out.ply"],
            dir.path(),
        );
        assert!(!ok, "{schedule} {input}: converted");
        for w in words {
            assert!(err.contains(w), "'{w}' not in: {err}");
        }
        assert!(!dir.path().join("out.ply").exists());
    }
    // Repeated, the seventh reading starts the grid again.
    std::fs::write(
        dir.path().join("rig.toml"),
        rig(&format!("{grid}\nrepeat = true")),
    )
    .unwrap();
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "seven.txt",
            "--rig",
            "rig.toml",
            "-o",
            "out.xyz",
            "-q",
        ],
        dir.path(),
    );
    assert!(ok, "{err}");
    let xyz = std::fs::read_to_string(dir.path().join("out.xyz")).unwrap();
    let lines: Vec<&str> = xyz.lines().collect();
    assert_eq!(lines.len(), 7);
    // Sample 7 at the first sample's angles (pan 1°, tilt 1°), 7 m away where it was 1 m.
    let p = |l: &str| -> Vec<f64> { l.split(' ').map(|v| v.parse().unwrap()).collect() };
    let (a, b) = (p(lines[0]), p(lines[6]));
    for k in 0..3 {
        assert!((b[k] - 7.0 * a[k]).abs() < 1e-5, "{a:?} {b:?}");
    }
    // A log of the fast axis's angle and the distance: the rows are the schedule's.
    std::fs::write(
        dir.path().join("sweeps.csv"),
        "pan,distance\n0.5,2\n1.5,2\n2.5,3\n0.25,4\n",
    )
    .unwrap();
    std::fs::write(dir.path().join("rig.toml"), rig(grid)).unwrap();
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "sweeps.csv",
            "--rig",
            "rig.toml",
            "-o",
            "out.ply",
            "--backend",
            "cpu",
            "-q",
        ],
        dir.path(),
    );
    assert!(ok, "{err}");
    let want = [
        (0.5, 1.0, 2.0),
        (1.5, 1.0, 2.0),
        (2.5, 1.0, 3.0),
        (0.25, 2.0, 4.0),
    ];
    near_reference(&points(dir.path()), &want, "a logged fast axis");
    std::fs::write(
        dir.path().join("rig.toml"),
        rig(&format!("{grid}\nrepeat = true")),
    )
    .unwrap();
    // Each grid is a run: `run` (1, 2, ...), a column no line prints, splits and selects.
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "seven.txt",
            "--rig",
            "rig.toml",
            "--split-by",
            "run",
            "-o",
            "grid.xyz",
            "-q",
        ],
        dir.path(),
    );
    assert!(ok, "{err}");
    let count = |name: &str| {
        std::fs::read_to_string(dir.path().join(name))
            .unwrap_or_else(|e| panic!("{name}: {e}"))
            .lines()
            .count()
    };
    assert_eq!((count("grid-1.xyz"), count("grid-2.xyz")), (6, 1));
    let (ok, out, err) = run_cli(&["info", "seven.txt", "--rig", "rig.toml"], dir.path());
    assert!(ok, "{err}");
    assert!(
        out.contains("runs:     2 values of 'run'") && out.contains("run=2: 1 samples"),
        "{out}"
    );
    // A reading and its strength a line, named by position: the schedule gives the angles.
    std::fs::write(
        dir.path().join("strength.txt"),
        "1 90\n2 80\n3 70\n4 60\n5 50\n6 40\n",
    )
    .unwrap();
    std::fs::write(dir.path().join("rig.toml"), rig(grid)).unwrap();
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "strength.txt",
            "--rig",
            "rig.toml",
            "--columns",
            "distance,intensity",
            "-o",
            "out.xyz",
            "-q",
        ],
        dir.path(),
    );
    assert!(ok, "{err}");
    // The same points, each with its intensity after them.
    let again = std::fs::read_to_string(dir.path().join("out.xyz")).unwrap();
    let xyz: Vec<String> = again
        .lines()
        .map(|l| l.split(' ').take(3).collect::<Vec<_>>().join(" "))
        .collect();
    assert_eq!(xyz, lines[..6]);
    assert!(again.lines().next().unwrap().ends_with(" 90"), "{again}");
}
