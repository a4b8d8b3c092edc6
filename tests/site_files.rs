//! Site files that cannot lie: a pose that is not finite or beyond f32 refused on reading (as a
//! rig's `[pose]` is) and never written, a scan that is no regular file refused at once, a scan
//! named twice refused by name, and scans found relative to the site file wherever its folder
//! is moved.

use std::path::Path;

use crate::common;
use crate::common::{read_ply, run_cli};

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    vec![
        common::cpu(
            "poses_that_are_not_finite_are_refused",
            poses_that_are_not_finite_are_refused,
        ),
        common::cpu(
            "a_scan_that_is_no_file_is_refused_at_once",
            a_scan_that_is_no_file_is_refused_at_once,
        ),
        common::cpu(
            "a_scan_named_twice_is_refused",
            a_scan_named_twice_is_refused,
        ),
        common::cpu(
            "a_moved_project_folder_still_converts",
            a_moved_project_folder_still_converts,
        ),
    ]
}

const SCAN: &str = "distance,pan,tilt\n2.0,0,0\n3.0,10,5\n4.0,-20,-5\n";

/// A station's text in a site file: its scan and its pose.
fn station(scan: &str, position: &str, yaw: &str) -> String {
    format!(
        "[[station]]\nscan = \"{scan}\"\n[station.pose]\nposition = {position}\nyaw = {yaw}\n\n"
    )
}

/// `pantilt convert --site site.toml -o out.ply` in `dir`: refused with a message that holds
/// every one of `words`, and nothing written.
fn refused(dir: &Path, words: &[&str]) {
    let (ok, _, err) = run_cli(&["convert", "--site", "site.toml", "-o", "out.ply"], dir);
    assert!(!ok, "a bad site file converted");
    for w in words {
        assert!(err.contains(w), "'{w}' not in: {err}");
    }
    assert!(
        !dir.join("out.ply").exists(),
        "a refused site left an output"
    );
}

fn poses_that_are_not_finite_are_refused() {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("s0.csv"), SCAN).unwrap();
    std::fs::write(d.path().join("s1.csv"), SCAN).unwrap();
    for (position, yaw, words) in [
        (
            "[0, 0, 0]",
            "nan",
            &["pose.yaw = NaN", "degrees must be finite"][..],
        ),
        (
            "[inf, 0, 0]",
            "0",
            &["pose.position = inf", "metres must be finite"],
        ),
        ("[0, 1e300, 0]", "0", &["pose.position = 1e300", "f32"]),
        ("[0, 0, 0]", "-inf", &["pose.yaw = -inf"]),
    ] {
        let text = station("s0.csv", "[0, 0, 0]", "0") + &station("s1.csv", position, yaw);
        std::fs::write(d.path().join("site.toml"), text).unwrap();
        let mut words = words.to_vec();
        words.extend(["site file 'site.toml'", "station 1"]);
        refused(d.path(), &words);
    }
    // A pitch beyond f32 too.
    let text = station("s0.csv", "[0, 0, 0]", "0")
        + "[[station]]\nscan = \"s1.csv\"\n[station.pose]\npitch = 1e39\n";
    std::fs::write(d.path().join("site.toml"), text).unwrap();
    refused(d.path(), &["pose.pitch = 1e39"]);
    // Never written: the library refuses a site whose pose no site file may hold.
    let good = station("s0.csv", "[0, 0, 0]", "0") + &station("s1.csv", "[1, 0, 0]", "0");
    std::fs::write(d.path().join("site.toml"), good).unwrap();
    let mut site = pantilt::Site::load(&d.path().join("site.toml"), &pantilt::Cancel::default())
        .expect("a good site file loads");
    site.stations[1].pose.roll = f64::NAN;
    let out = d.path().join("out.toml");
    let err = site
        .to_toml(&out)
        .expect_err("a NaN pose was written")
        .chain();
    assert!(
        err.contains("out.toml") && err.contains("station 1: pose.roll = NaN"),
        "{err}"
    );
}

fn a_scan_that_is_no_file_is_refused_at_once() {
    let d = tempfile::tempdir().unwrap();
    let text = "[[station]]\nscan = \"/dev/zero\"\nbytes = 100\n[station.pose]\n";
    std::fs::write(d.path().join("site.toml"), text).unwrap();
    // Read to its end, /dev/zero never returns: that this returns at all is the check.
    refused(d.path(), &["/dev/zero", "not a regular file"]);
}

fn a_scan_named_twice_is_refused() {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("s0.csv"), SCAN).unwrap();
    let text = station("s0.csv", "[0, 0, 0]", "0") + &station("./s0.csv", "[1, 0, 0]", "90");
    std::fs::write(d.path().join("site.toml"), text).unwrap();
    refused(
        d.path(),
        &["station 1: the scan", "s0.csv' is station 0's already"],
    );
}

fn a_moved_project_folder_still_converts() {
    let d = tempfile::tempdir().unwrap();
    let before = d.path().join("project");
    std::fs::create_dir_all(before.join("scans")).unwrap();
    std::fs::write(before.join("scans/s0.csv"), SCAN).unwrap();
    std::fs::write(before.join("scans/s1.csv"), SCAN).unwrap();
    let text =
        station("scans/s0.csv", "[0, 0, 0]", "0") + &station("scans/s1.csv", "[10, 0, 0]", "90");
    std::fs::write(before.join("site.toml"), text).unwrap();
    let after = d.path().join("moved");
    std::fs::rename(&before, &after).unwrap();
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "--site",
            "moved/site.toml",
            "-o",
            "site.ply",
            "-q",
        ],
        d.path(),
    );
    assert!(ok, "the moved site did not convert: {err}");
    let points = read_ply(&d.path().join("site.ply"));
    assert_eq!(points.len(), 6);
    // Station 1 stands 10 m along x, turned a quarter: its first sample (2 m ahead, pan 0)
    // lands at (10, 2, 0) in the site frame (seed frame: +y is to the right of +x).
    let first_of_1 = &points[3];
    let (x, y, z) = (first_of_1["x"], first_of_1["y"], first_of_1["z"]);
    assert!(
        (x - 10.0).abs() < 1e-5 && (y - 2.0).abs() < 1e-5 && z.abs() < 1e-5,
        "({x}, {y}, {z})"
    );
}
