//! Logs whose owners named their columns their own way, as real rigs print them: a YDLidar's
//! `Quality,Angle (degrees),Distance (mm),Rotation`, `xy_angle_deg,z_angle_deg,distance_cm`,
//! `pan_cmd_deg,tilt_cmd_deg,distance_cm`: converted through `--column ROLE=NAME` with the
//! header's units kept, against the f64 reference (seed eq. 5) fed the same samples; `--columns`
//! by position on a file that has a header; and a `--column` the header lacks refused.

use rand::Rng;

use crate::common;
use crate::common::{near_reference, read_ply, rng, run_cli};

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    vec![
        common::cpu(
            "owners_names_convert_with_their_units",
            owners_names_convert_with_their_units,
        ),
        common::cpu(
            "columns_by_position_keep_the_headers_units",
            columns_by_position_keep_the_headers_units,
        ),
        common::cpu(
            "a_column_the_header_lacks_is_refused",
            a_column_the_header_lacks_is_refused,
        ),
        common::cpu(
            "the_site_file_keeps_the_column_names",
            the_site_file_keeps_the_column_names,
        ),
    ]
}

/// Random samples: (pan°, tilt°, distance m), the distance a whole number of millimetres.
fn samples(n: usize) -> Vec<(f64, f64, f64)> {
    let (mut rng, _) = rng("owner-columns");
    (0..n)
        .map(|_| {
            (
                rng.random_range(-180.0..180.0f64).round(),
                rng.random_range(-90.0..90.0f64).round(),
                rng.random_range(50..12_000) as f64 / 1000.0,
            )
        })
        .collect()
}

/// `yd.csv` in `dir`: `samples` as a YDLidar X2 on a stepper logs them, the scan angle (tilt
/// here) in degrees, the distance in whole mm, the stepper's rotation as pan, the quality a
/// column to ignore.
fn ydlidar_log(dir: &std::path::Path, samples: &[(f64, f64, f64)]) {
    let mut yd = String::from("Quality,Angle (degrees),Distance (mm),Rotation\n");
    for &(p, t, d) in samples {
        yd += &format!("47,{t},{},{p}\n", (d * 1000.0).round());
    }
    std::fs::write(dir.join("yd.csv"), yd).unwrap();
}

/// `convert input -o out.ply args...` in `dir`, the points.
fn convert(dir: &std::path::Path, input: &str, args: &[&str]) -> Vec<[f64; 3]> {
    let mut all = vec!["convert", input, "-o", "out.ply", "--backend", "cpu", "-q"];
    all.extend_from_slice(args);
    let (ok, _, err) = run_cli(&all, dir);
    assert!(ok, "{input} {args:?}: {err}");
    read_ply(&dir.join("out.ply"))
        .iter()
        .map(|v| [v["x"], v["y"], v["z"]])
        .collect()
}

fn owners_names_convert_with_their_units() {
    let dir = tempfile::tempdir().unwrap();
    let s = samples(200);
    ydlidar_log(dir.path(), &s);
    let got = convert(
        dir.path(),
        "yd.csv",
        &[
            "--column",
            "pan=Rotation",
            "--column",
            "tilt=Angle (degrees)",
        ],
    );
    near_reference(&got, &s, "YDLidar header");
    // The name without its unit chooses the column as well.
    let got = convert(
        dir.path(),
        "yd.csv",
        &["--column", "pan=rotation", "--column", "tilt=Angle"],
    );
    near_reference(&got, &s, "names without units");
    // The same names in the rig file's [columns]; the command line's --column overrides a
    // role the rig names.
    std::fs::write(
        dir.path().join("yd.toml"),
        "[columns]\npan = \"Rotation\"\ntilt = \"Quality\"\n",
    )
    .unwrap();
    let got = convert(
        dir.path(),
        "yd.csv",
        &["--rig", "yd.toml", "--column", "tilt=Angle (degrees)"],
    );
    near_reference(&got, &s, "the rig's [columns]");

    // Units as suffixes: `distance_cm` is the distance by its name; the angles are named.
    let mut xy = String::from("xy_angle_deg,z_angle_deg,distance_cm\n");
    for &(p, t, d) in &s {
        xy += &format!("{p},{t},{}\n", d * 100.0);
    }
    std::fs::write(dir.path().join("xy.csv"), xy).unwrap();
    let got = convert(
        dir.path(),
        "xy.csv",
        &["--column", "pan=xy_angle_deg", "--column", "tilt=z_angle"],
    );
    near_reference(&got, &s, "unit suffixes");

    // A column whose own name is a role gives way to the one named for it: `tilt_deg` is the
    // tilting stand's outer axis, named as pan; the beam angle is the tilt.
    let mut stand = String::from("slice,tilt_deg,beam,beam_angle_deg,range_m\n");
    for (k, &(p, t, d)) in s.iter().enumerate() {
        stand += &format!("{k},{p},{k},{t},{d}\n");
    }
    std::fs::write(dir.path().join("stand.csv"), stand).unwrap();
    let got = convert(
        dir.path(),
        "stand.csv",
        &[
            "--column",
            "pan=tilt_deg",
            "--column",
            "tilt=beam_angle_deg",
        ],
    );
    near_reference(&got, &s, "a role's own name overridden");
}

fn columns_by_position_keep_the_headers_units() {
    let dir = tempfile::tempdir().unwrap();
    let s = samples(50);
    ydlidar_log(dir.path(), &s);
    // The header is recognised as one (not a bad line, which `error` would stop at) and its
    // `(mm)` is kept: a distance read as metres would be 1000 times too far.
    let got = convert(
        dir.path(),
        "yd.csv",
        &["--columns", "intensity,tilt,distance,pan"],
    );
    near_reference(&got, &s, "--columns over a header");
    let (ok, out, err) = run_cli(
        &["info", "yd.csv", "--columns", "intensity,tilt,distance,pan"],
        dir.path(),
    );
    assert!(ok, "{err}");
    assert!(
        !out.contains("bad line") && !err.contains("bad line"),
        "{out}{err}"
    );
}

fn a_column_the_header_lacks_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("yd.csv"),
        "Quality,Angle (degrees),Distance (mm),Rotation\n47,1,2000,3\n",
    )
    .unwrap();
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "yd.csv",
            "-o",
            "out.ply",
            "--column",
            "pan=Turn",
            "--column",
            "tilt=Angle",
        ],
        dir.path(),
    );
    assert!(!ok, "a missing column converted");
    for w in [
        "yd.csv",
        "no column 'Turn' for the pan",
        "Quality, Angle (degrees), Distance (mm), Rotation",
    ] {
        assert!(err.contains(w), "'{w}' not in: {err}");
    }
    assert!(!dir.path().join("out.ply").exists());
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "yd.csv",
            "-o",
            "out.ply",
            "--column",
            "heading=Rotation",
        ],
        dir.path(),
    );
    assert!(!ok && err.contains("'heading' is not a role"), "{err}");
}

/// A station registered with `--column` reads its scan the same way from the site file.
fn the_site_file_keeps_the_column_names() {
    let dir = tempfile::tempdir().unwrap();
    let s = samples(30);
    ydlidar_log(dir.path(), &s);
    std::fs::write(
        dir.path().join("site.toml"),
        "[[station]]\nscan = \"yd.csv\"\ncolumn = [\"pan=Rotation\", \"tilt=Angle (degrees)\"]\n\
         [station.pose]\n",
    )
    .unwrap();
    let (ok, _, err) = run_cli(
        &["convert", "--site", "site.toml", "-o", "out.ply", "-q"],
        dir.path(),
    );
    assert!(ok, "{err}");
    let got: Vec<[f64; 3]> = read_ply(&dir.path().join("out.ply"))
        .iter()
        .map(|v| [v["x"], v["y"], v["z"]])
        .collect();
    near_reference(&got, &s, "site file");
    // Written back as it was read.
    let site =
        pantilt::Site::load(&dir.path().join("site.toml"), &pantilt::Cancel::default()).unwrap();
    let text = site.to_toml(&dir.path().join("again.toml")).unwrap();
    assert!(
        text.contains("column = [\"pan=Rotation\", \"tilt=Angle (degrees)\"]"),
        "{text}"
    );
}
