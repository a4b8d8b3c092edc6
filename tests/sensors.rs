//! Sensors' own limits (a rig file's `sensor`): a TFMini's 65535 (no signal) and 30 cm floor, a
//! LIDAR-Lite's 1 cm, each invalid with a reason of its own; the datasheet's range narrowing
//! the rig's; `info` naming a pile-up and the key that makes it invalid. Logs in the shape the
//! real rigs print them, the valid points against the f64 reference fed the firmware's angles.

use rand::Rng;

use crate::common;
use crate::common::{near_reference, ply_points, rng, run_cli};
use pantilt::{DistanceUnit, Invalid, Rig, Sample, Sensor};

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    vec![
        common::cpu(
            "a_tfmini_rooms_sentinels_and_floor_are_invalid_with_their_reason",
            a_tfmini_rooms_sentinels_and_floor_are_invalid_with_their_reason,
        ),
        common::cpu(
            "a_sensor_narrows_the_rigs_range_in_any_unit",
            a_sensor_narrows_the_rigs_range_in_any_unit,
        ),
        common::cpu(
            "an_unknown_sensor_is_refused_with_the_known_ones",
            an_unknown_sensor_is_refused_with_the_known_ones,
        ),
    ]
}

const SCHEDULE: &str = "[schedule]\nfast = \"tilt\"\n\
                        tilt = { start = 90.0, step = -1.011236, count = 178 }\n\
                        pan = { start = 0.0, step = 1.011236, count = 178 }\nserpentine = true\n";

fn convert(dir: &std::path::Path, rig: &str) -> String {
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "room.txt",
            "--rig",
            rig,
            "-o",
            "out.ply",
            "--backend",
            "cpu",
        ],
        dir,
    );
    assert!(ok, "{err}");
    err
}

/// A TFMini room as the stepper rig logs it (distances alone, 178 × 178 serpentine): a quarter
/// of the samples at its 30 cm floor, some 65535 for no signal, a few past its 12 m. Without
/// `sensor` they pass as ranges and `info` names both values with the key that drops them;
/// with it they are invalid with their own reason, counted, and the rest are the reference's.
fn a_tfmini_rooms_sentinels_and_floor_are_invalid_with_their_reason() {
    let (mut rng, seed) = rng("sensor-tfmini");
    let dir = tempfile::tempdir().unwrap();
    let s = 1.011236;
    let (mut log, mut want) = (String::new(), Vec::new());
    let (mut floor, mut no_signal, mut far) = (0, 0, 0);
    let mut tilt = 90.0;
    for column in 0..178 {
        let pan = (column + 1) as f64 * s;
        let way = if column % 2 == 0 { -1.0 } else { 1.0 };
        for _ in 0..178 {
            tilt += way * s;
            let cm: u32 = match rng.random_range(0.0..1.0) {
                x if x < 0.23 => {
                    floor += 1;
                    30
                }
                x if x < 0.28 => {
                    no_signal += 1;
                    65535
                }
                x if x < 0.29 => {
                    far += 1;
                    rng.random_range(1201..1500)
                }
                _ => rng.random_range(31..1200),
            };
            log += &format!("{cm}\n");
            if (31..=1200).contains(&cm) {
                want.push((pan, tilt, cm as f64 / 100.0));
            }
        }
    }
    let what = format!("PANTILT_SEED={seed}");
    std::fs::write(dir.path().join("room.txt"), log).unwrap();
    std::fs::write(
        dir.path().join("bare.toml"),
        format!("distance_unit = \"cm\"\n\n{SCHEDULE}"),
    )
    .unwrap();
    std::fs::write(
        dir.path().join("tfmini.toml"),
        format!("distance_unit = \"cm\"\nsensor = \"TFMini\"\n\n{SCHEDULE}"),
    )
    .unwrap();

    // Without the sensor: everything passes, and info says what to do about the two values.
    let (ok, out, err) = run_cli(&["info", "room.txt", "--rig", "bare.toml"], dir.path());
    assert!(ok, "{err}");
    assert!(
        out.contains("samples:  31684 (31684 valid, 0 invalid)"),
        "{what}: {out}"
    );
    let piles: Vec<&str> = out.lines().filter(|l| l.starts_with("piles:")).collect();
    assert_eq!(piles.len(), 2, "{what}: {out}");
    let share = |n: usize| format!("{:.1} %", 100.0 * n as f64 / 31684.0);
    assert!(
        piles[0].contains("30 cm (0.3000 m)")
            && piles[0].contains(&format!("{} of the valid samples ({floor})", share(floor)))
            && piles[0].contains("the least distance")
            && piles[0].contains("sensor = \"TFMini\" (too near: the sensor's floor)")
            && piles[0].contains("min_range above 0.3000 m"),
        "{what}: {}",
        piles[0]
    );
    assert!(
        piles[1].contains("65535 cm (655.3500 m)")
            && piles[1].contains(&format!("({no_signal})"))
            && piles[1].contains("largest 16-bit integer")
            && piles[1].contains("sensor = \"TFMini\" (no signal)")
            && piles[1].contains("sensor = \"TFMini Plus\" (no signal)")
            && piles[1].contains("max_range below 655.3500 m"),
        "{what}: {}",
        piles[1]
    );

    // With it: each counted under its reason, nothing else lost, the rest as the firmware
    // moved.
    let err = convert(dir.path(), "tfmini.toml");
    assert!(
        err.contains(&format!(
            "dropped {} (the sensor's sentinel {}, above max_range {far})",
            floor + no_signal + far,
            floor + no_signal
        )),
        "{what}: {err}"
    );
    near_reference(&ply_points(dir.path()), &want, &what);
    let (ok, out, err) = run_cli(&["info", "room.txt", "--rig", "tfmini.toml"], dir.path());
    assert!(ok, "{err}");
    assert!(!out.contains("piles:"), "{what}: {out}");
    assert!(
        out.contains(&format!("  the sensor's sentinel: {}", floor + no_signal)),
        "{what}: {out}"
    );
}

/// The datasheet's range narrows the rig's `min_range`..`max_range` (never widens it); a
/// sentinel is what the sensor prints, so it follows the log's unit and is tested before the
/// offset; a value of another unit that merely has the same digits is no sentinel.
fn a_sensor_narrows_the_rigs_range_in_any_unit() {
    let at = |rig: &Rig, d: f32| rig.classify(&Sample::new(d, 10.0, 5.0));
    let cm = Rig {
        distance_unit: Some(DistanceUnit::Cm),
        sensor: Some(Sensor::TfMini),
        ..Rig::default()
    };
    assert_eq!(at(&cm, 30.0), Some(Invalid::Sentinel));
    assert_eq!(at(&cm, 65535.0), Some(Invalid::Sentinel));
    assert_eq!(at(&cm, 29.0), Some(Invalid::BelowMinRange));
    assert_eq!(at(&cm, 31.0), None);
    assert_eq!(at(&cm, 1200.0), None);
    assert_eq!(at(&cm, 1201.0), Some(Invalid::AboveMaxRange));
    // A rig's own limits narrow the sensor's further; a sentinel outranks them.
    let narrow = Rig {
        min_range: 0.5,
        max_range: 8.0,
        ..cm.clone()
    };
    assert_eq!(at(&narrow, 40.0), Some(Invalid::BelowMinRange));
    assert_eq!(at(&narrow, 801.0), Some(Invalid::AboveMaxRange));
    assert_eq!(at(&narrow, 30.0), Some(Invalid::Sentinel));
    let wide = Rig {
        max_range: 100.0,
        ..cm.clone()
    };
    assert_eq!(at(&wide, 1201.0), Some(Invalid::AboveMaxRange));
    // The same sensor logged in millimetres and in metres; an offset moves no sentinel.
    let mm = Rig {
        distance_unit: Some(DistanceUnit::Mm),
        distance_offset: 0.02,
        ..cm.clone()
    };
    assert_eq!(at(&mm, 300.0), Some(Invalid::Sentinel));
    assert_eq!(at(&mm, 655350.0), Some(Invalid::Sentinel));
    assert_eq!(at(&mm, 8000.0), None);
    assert_eq!(at(&mm, 65535.0), Some(Invalid::AboveMaxRange));
    let m = Rig {
        distance_unit: Some(DistanceUnit::M),
        ..cm.clone()
    };
    assert_eq!(at(&m, "0.30".parse().unwrap()), Some(Invalid::Sentinel));
    assert_eq!(at(&m, "655.35".parse().unwrap()), Some(Invalid::Sentinel));
    // The LIDAR-Lite's 1 cm is its no return, not merely too near.
    let lite = Rig {
        distance_unit: Some(DistanceUnit::Cm),
        sensor: Some(Sensor::LidarLiteV3),
        ..Rig::default()
    };
    assert_eq!(at(&lite, 1.0), Some(Invalid::Sentinel));
    assert_eq!(at(&lite, 4.0), Some(Invalid::BelowMinRange));
    assert_eq!(at(&lite, 4000.0), None);
    // The rig file reads the name in any spelling and writes it back as it is known.
    let rig = Rig::from_toml("sensor = \"lidar_lite_V3\"", "rig.toml".as_ref()).unwrap();
    assert_eq!(rig.sensor, Some(Sensor::LidarLiteV3));
    assert!(
        rig.to_toml().contains("sensor = \"LIDAR-Lite v3\""),
        "{}",
        rig.to_toml()
    );
}

fn an_unknown_sensor_is_refused_with_the_known_ones() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("room.txt"), "100\n200\n").unwrap();
    std::fs::write(
        dir.path().join("rig.toml"),
        format!("distance_unit = \"cm\"\nsensor = \"HC-SR04\"\n\n{SCHEDULE}"),
    )
    .unwrap();
    let (ok, _, err) = run_cli(
        &["convert", "room.txt", "--rig", "rig.toml", "-o", "out.ply"],
        dir.path(),
    );
    assert!(!ok, "converted with an unknown sensor");
    for w in [
        "rig.toml",
        "'HC-SR04'",
        "TFMini, TFMini Plus",
        "Hokuyo URG-04LX",
    ] {
        assert!(err.contains(w), "'{w}' not in: {err}");
    }
    assert_eq!(
        err.matches("is not a sensor").count(),
        1,
        "said once: {err}"
    );
    assert!(!dir.path().join("out.ply").exists());
}
