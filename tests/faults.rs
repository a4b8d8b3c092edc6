//! Bad input gives a clear error naming the file, line or byte and the value; a failed run
//! leaves no output (and an existing one as it was); invalid samples are counted by reason.

use crate::common;

use crate::common::{read_ply, run_cli};

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    vec![
        common::cpu(
            "csv_errors_name_line_field_and_value",
            csv_errors_name_line_field_and_value,
        ),
        common::cpu(
            "raw_file_with_stray_bytes_names_them",
            raw_file_with_stray_bytes_names_them,
        ),
        common::cpu("missing_paths_are_named", missing_paths_are_named),
        common::cpu(
            "rig_file_errors_name_the_key_and_value",
            rig_file_errors_name_the_key_and_value,
        ),
        common::cpu(
            "invalid_samples_are_dropped_and_counted_by_reason",
            invalid_samples_are_dropped_and_counted_by_reason,
        ),
        common::cpu(
            "strict_fails_on_the_first_invalid_sample",
            strict_fails_on_the_first_invalid_sample,
        ),
        common::cpu(
            "keep_invalid_keeps_the_grid_with_nan_points",
            keep_invalid_keeps_the_grid_with_nan_points,
        ),
        common::cpu(
            "unknown_output_extension_is_an_error",
            unknown_output_extension_is_an_error,
        ),
        common::cpu(
            "files_of_other_kinds_are_named_as_such",
            files_of_other_kinds_are_named_as_such,
        ),
    ]
}

fn dir_with(files: &[(&str, &[u8])]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for (name, bytes) in files {
        std::fs::write(dir.path().join(name), bytes).unwrap();
    }
    dir
}

/// Runs a conversion that must fail; returns its stderr. The existing output stays as it was.
fn fails(dir: &std::path::Path, args: &[&str]) -> String {
    std::fs::write(dir.join("old.ply"), b"previous output").unwrap();
    let mut all = vec!["convert", "-o", "old.ply"];
    all.extend_from_slice(args);
    let (ok, _, err) = run_cli(&all, dir);
    assert!(!ok, "{args:?} should fail");
    assert_eq!(
        std::fs::read(dir.join("old.ply")).unwrap(),
        b"previous output"
    );
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("partial"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

fn csv_errors_name_line_field_and_value() {
    let csv = b"pan,tilt,distance\n1,2,3\n\n# note\n4,x5,6\n";
    let dir = dir_with(&[("s.csv", csv)]);
    let err = fails(dir.path(), &["s.csv"]);
    assert!(
        err.contains("s.csv:5: field 2 ('tilt') is 'x5', not a number"),
        "{err}"
    );

    std::fs::write(dir.path().join("short.csv"), b"pan,tilt,distance\n1,2\n").unwrap();
    let err = fails(dir.path(), &["short.csv"]);
    assert!(
        err.contains("short.csv:2: the line holds 2 field(s), but column 'distance' is field 3"),
        "{err}"
    );

    std::fs::write(dir.path().join("nohead.csv"), b"pan,tilt,rng_mm\n").unwrap();
    let err = fails(dir.path(), &["nohead.csv"]);
    assert!(
        err.contains("nohead.csv:1") && err.contains("no 'distance' column"),
        "{err}"
    );

    std::fs::write(
        dir.path().join("bin.csv"),
        b"pan,tilt,distance\n1,2,\xff3\n",
    )
    .unwrap();
    let err = fails(dir.path(), &["bin.csv"]);
    assert!(err.contains("bin.csv:2: byte 0xff at column 5"), "{err}");
}

fn raw_file_with_stray_bytes_names_them() {
    let dir = dir_with(&[("s.bin", &[0u8; 12 * 10 + 5])]);
    let err = fails(dir.path(), &["s.bin"]);
    assert!(
        err.contains("s.bin: 5 stray byte(s) at byte 120") && err.contains("12-byte records"),
        "{err}"
    );
}

fn missing_paths_are_named() {
    let dir = dir_with(&[("s.bin", &[0u8; 12])]);
    let err = fails(dir.path(), &["nope.bin"]);
    assert!(err.contains("nope.bin"), "{err}");
    let (ok, _, err) = run_cli(&["convert", "s.bin", "-o", "no/such/dir/x.ply"], dir.path());
    assert!(!ok && err.contains("no/such/dir"), "{err}");
    let err = fails(dir.path(), &["s.bin", "--rig", "missing.toml"]);
    assert!(err.contains("missing.toml"), "{err}");
}

fn rig_file_errors_name_the_key_and_value() {
    let dir = dir_with(&[
        ("s.bin", &[0u8; 12]),
        ("typo.toml", b"pan_transltion = [0, 0, 0.1]\n"),
        ("unit.toml", b"angle_unit = \"grad\"\n"),
        ("range.toml", b"min_range = 2.0\nmax_range = 1.0\n"),
    ]);
    let err = fails(dir.path(), &["s.bin", "--rig", "typo.toml"]);
    assert!(
        err.contains("typo.toml") && err.contains("pan_transltion"),
        "{err}"
    );
    let err = fails(dir.path(), &["s.bin", "--rig", "unit.toml"]);
    assert!(err.contains("unit.toml") && err.contains("grad"), "{err}");
    let err = fails(dir.path(), &["s.bin", "--rig", "range.toml"]);
    assert!(
        err.contains("max_range = 1 is below min_range = 2"),
        "{err}"
    );
}

fn raw(samples: &[[f32; 3]]) -> Vec<u8> {
    samples
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect()
}

const MIXED: [[f32; 3]; 7] = [
    [1.0, 0.0, 0.0],
    [0.0, 10.0, 0.0],          // no return
    [f32::NAN, 0.0, 0.0],      // non-finite
    [2.0, f32::INFINITY, 0.0], // non-finite
    [0.05, 0.0, 0.0],          // below min_range
    [50.0, 0.0, 0.0],          // above max_range
    [3.0, 90.0, 0.0],
];

fn invalid_samples_are_dropped_and_counted_by_reason() {
    let dir = dir_with(&[
        ("s.bin", &raw(&MIXED)),
        ("rig.toml", b"min_range = 0.1\nmax_range = 40.0\n"),
    ]);
    let (ok, _, err) = run_cli(
        &["convert", "s.bin", "--rig", "rig.toml", "-o", "s.ply"],
        dir.path(),
    );
    assert!(ok, "{err}");
    assert!(
        err.contains("read 7, written 2, dropped 5 (non-finite 2, no return 1, below min_range 1, above max_range 1)"),
        "{err}"
    );
    assert_eq!(read_ply(&dir.path().join("s.ply")).len(), 2);

    let (ok, out, _) = run_cli(&["info", "s.bin", "--rig", "rig.toml"], dir.path());
    assert!(
        ok && out.contains("7 (2 valid, 5 invalid)") && out.contains("no return: 1"),
        "{out}"
    );
}

fn strict_fails_on_the_first_invalid_sample() {
    let dir = dir_with(&[("s.bin", &raw(&MIXED))]);
    let err = fails(dir.path(), &["s.bin", "--strict"]);
    assert!(
        err.contains("s.bin: byte 12: the sample is invalid (no return): distance 0, pan 10"),
        "{err}"
    );
}

fn keep_invalid_keeps_the_grid_with_nan_points() {
    let dir = dir_with(&[("s.bin", &raw(&MIXED))]);
    let (ok, _, err) = run_cli(
        &["convert", "s.bin", "--keep-invalid", "-o", "s.ply"],
        dir.path(),
    );
    assert!(ok, "{err}");
    assert!(
        err.contains("written 7, dropped 0, 0 bad lines; 3 invalid kept as NaN points"),
        "{err}"
    );
    let v = read_ply(&dir.path().join("s.ply"));
    assert_eq!(v.len(), 7);
    assert!(v[1]["x"].is_nan() && v[2]["x"].is_nan() && v[3]["x"].is_nan());
    assert!((v[6]["y"] - 3.0).abs() < 1e-6);
    // LAS cannot hold NaN: an error that says so, and no file.
    let (ok, _, err) = run_cli(
        &["convert", "s.bin", "--keep-invalid", "-o", "s.las"],
        dir.path(),
    );
    assert!(!ok && err.contains("NaN"), "{err}");
    assert!(!dir.path().join("s.las").exists());
}

fn unknown_output_extension_is_an_error() {
    let dir = dir_with(&[("s.bin", &[0u8; 12])]);
    let (ok, _, err) = run_cli(&["convert", "s.bin", "-o", "s.obj"], dir.path());
    assert!(
        !ok && err.contains("unknown output extension 'obj'"),
        "{err}"
    );
}

/// A file of another kind passed as a scan (a ROS 1 bag, a point cloud, a compressed log) is
/// named as what it is, by every command that reads scans, before any is read as text; told
/// how to read it (`--format`, `--layout`), pantilt reads it as asked.
fn files_of_other_kinds_are_named_as_such() {
    let dir = dir_with(&[
        ("room.bag", b"#ROSBAG V2.0\nE\x00\x00\x00\xea\x01op=\x03"),
        ("cloud.las", b"LASF\x00\x00\x00\x00\x01\x04"),
        ("log.csv.gz", b"\x1f\x8b\x08\x00\x00\x00\x00\x00"),
        (
            "cloud.ply",
            b"ply\nformat ascii 1.0\nelement vertex 0\nend_header\n",
        ),
    ]);
    for (file, kind) in [
        ("room.bag", "a ROS 1 bag"),
        ("cloud.las", "a LAS or LAZ point cloud"),
        ("log.csv.gz", "gzip-compressed"),
        ("cloud.ply", "a PLY point cloud"),
    ] {
        let err = fails(dir.path(), &[file]);
        assert!(
            err.contains(&format!("{file}: {kind}, not a scan pantilt reads")),
            "{err}"
        );
        for args in [&["info", file][..], &["range-image", file, "-o", "r.png"]] {
            let (ok, _, err) = run_cli(args, dir.path());
            assert!(!ok && err.contains(kind), "{args:?}: {err}");
        }
        assert!(!dir.path().join("r.png").exists());
    }
    // Raw records asked for are read as raw records, whatever their first bytes.
    let bytes: Vec<u8> = [1.0f32, 0.0, 0.0]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let mut gz_like = b"\x1f\x8b\x08\x00".to_vec();
    gz_like.extend_from_slice(&bytes[4..]);
    std::fs::write(dir.path().join("odd.bin"), &gz_like).unwrap();
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "odd.bin",
            "--format",
            "raw",
            "-o",
            "odd.ply",
            "--keep-invalid",
            "-q",
        ],
        dir.path(),
    );
    assert!(ok, "{err}");
    assert_eq!(read_ply(&dir.path().join("odd.ply")).len(), 1);
}
