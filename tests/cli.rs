//! The command line end to end, in a temporary folder: `convert` of CSV scans (degrees,
//! centimetres) and raw scans (radians) against an independent f64 eq. 5, on every backend.

use crate::common;

use crate::common::{eq5, promise, read_ply, rng, run_cli};
use rand::Rng;

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    let mut trials = vec![
        common::cpu(
            "demo_runs_and_says_what_it_wrote",
            demo_runs_and_says_what_it_wrote,
        ),
        common::cpu("info_names_the_scan_pattern", info_names_the_scan_pattern),
        common::cpu(
            "e57_from_a_serial_log_with_runs_and_times",
            e57_from_a_serial_log_with_runs_and_times,
        ),
        common::cpu(
            "gpu_backend_without_an_adapter_is_a_clear_error",
            gpu_backend_without_an_adapter_is_a_clear_error,
        ),
        common::cpu(
            "a_bad_rig_file_is_named_and_explained_once",
            a_bad_rig_file_is_named_and_explained_once,
        ),
    ];
    trials.extend([
        common::cpu(
            "columns_that_do_not_fit_the_line_say_so_without_a_skip_hint",
            columns_that_do_not_fit_the_line_say_so_without_a_skip_hint,
        ),
        common::cpu(
            "rows_where_left_out_are_counted_when_nothing_is_written",
            rows_where_left_out_are_counted_when_nothing_is_written,
        ),
        common::cpu(
            "every_reading_command_mentions_the_bad_lines_it_skipped",
            every_reading_command_mentions_the_bad_lines_it_skipped,
        ),
        common::cpu(
            "options_of_another_format_are_refused",
            options_of_another_format_are_refused,
        ),
        common::cpu("quiet_silences_every_command", quiet_silences_every_command),
        common::cpu(
            "units_nobody_named_are_said_to_be_assumed",
            units_nobody_named_are_said_to_be_assumed,
        ),
        common::cpu(
            "a_missing_rig_file_is_named_as_the_rig_file",
            a_missing_rig_file_is_named_as_the_rig_file,
        ),
        common::cpu(
            "units_read_alike_from_a_header_and_a_rig_file",
            units_read_alike_from_a_header_and_a_rig_file,
        ),
        common::cpu(
            "the_library_transform_gives_nan_for_invalid_samples",
            the_library_transform_gives_nan_for_invalid_samples,
        ),
    ]);
    trials.extend(common::both(
        "convert_csv_in_degrees_and_centimetres",
        convert_csv_in_degrees_and_centimetres,
    ));
    trials.extend(common::both(
        "convert_raw_in_radians",
        convert_raw_in_radians,
    ));
    trials
}

/// An unknown key in a rig file: the file, the key and the keys it could be, said once.
fn a_bad_rig_file_is_named_and_explained_once() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("bad.toml"),
        "pan_translation = [0, 0, 0.1]\ntilt_ofset = 3\n",
    )
    .unwrap();
    std::fs::write(d.join("s.csv"), "100,0,0\n").unwrap();
    let (ok, _, err) = run_cli(&["convert", "s.csv", "--rig", "bad.toml", "-o", "s.ply"], d);
    assert!(!ok, "{err}");
    assert!(err.contains("rig file 'bad.toml'"), "{err}");
    assert!(err.contains("unknown field `tilt_ofset`"), "{err}");
    assert!(err.contains("`tilt_offset`"), "{err}");
    assert_eq!(
        err.matches("unknown field").count(),
        1,
        "said more than once: {err}"
    );
    assert!(!d.join("s.ply").exists());
}

const P: [f64; 3] = [0.012, -0.034, 0.081];
const T: [f64; 3] = [0.025, 0.017, 0.043];

fn rig_toml(angle: &str, dist: &str) -> String {
    format!(
        "pan_translation = {P:?}\ntilt_translation = {T:?}\nangle_unit = \"{angle}\"\n\
         distance_unit = \"{dist}\"\n"
    )
}

/// `pantilt convert INPUT --rig rig.toml --backend BACKEND` in `dir`, which must succeed: the
/// cloud written and the summary.
fn convert_on(dir: &std::path::Path, input: &str, backend: &str) -> (std::path::PathBuf, String) {
    let out = format!("{input}-{backend}.ply");
    let args = [
        "convert",
        input,
        "--rig",
        "rig.toml",
        "--backend",
        backend,
        "-o",
        &out,
    ];
    let (ok, _, err) = run_cli(&args, dir);
    assert!(ok, "{backend}: {err}");
    (dir.join(out), err)
}

fn check_points(ply: &std::path::Path, want: &[([f64; 3], f64)], seed: u64) {
    let got = read_ply(ply);
    assert_eq!(got.len(), want.len(), "one vertex per sample, in order");
    for (i, (g, (w, d))) in got.iter().zip(want).enumerate() {
        let err =
            ((g["x"] - w[0]).powi(2) + (g["y"] - w[1]).powi(2) + (g["z"] - w[2]).powi(2)).sqrt();
        assert!(
            err <= promise(*d),
            "PANTILT_SEED={seed}: vertex {i}: got ({}, {}, {}), want {w:?}: error {err:.2e} m",
            g["x"],
            g["y"],
            g["z"]
        );
    }
}

fn convert_csv_in_degrees_and_centimetres(backend: &'static str) {
    let (mut rng, seed) = rng("convert_csv");
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("rig.toml"), rig_toml("deg", "cm")).unwrap();
    // Columns in an unusual order, with one the reader must ignore.
    let mut csv = String::from("tilt,time_ms,distance,pan\n");
    let mut want = Vec::new();
    for i in 0..3000 {
        let (pan, tilt): (f64, f64) = (
            rng.random_range(-180.0..180.0),
            rng.random_range(-90.0..90.0),
        );
        let d_cm: f64 = rng.random_range(1.0..8000.0);
        csv += &format!("{tilt:.4},{},{d_cm:.2},{pan:.4}\n", i * 10);
        // The independent oracle reads the text as f64.
        let (pan, tilt, d_cm): (f64, f64, f64) = (
            format!("{pan:.4}").parse().unwrap(),
            format!("{tilt:.4}").parse().unwrap(),
            format!("{d_cm:.2}").parse().unwrap(),
        );
        want.push((
            eq5(P, T, d_cm / 100.0, pan.to_radians(), tilt.to_radians()),
            d_cm / 100.0,
        ));
    }
    std::fs::write(dir.path().join("scan.csv"), csv).unwrap();
    let (out, err) = convert_on(dir.path(), "scan.csv", backend);
    assert!(
        err.contains("written 3000"),
        "{backend} reports its counts: {err}"
    );
    check_points(&out, &want, seed);
}

fn convert_raw_in_radians(backend: &'static str) {
    let (mut rng, seed) = rng("convert_raw");
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("rig.toml"), rig_toml("rad", "m")).unwrap();
    let mut bytes = Vec::new();
    let mut want = Vec::new();
    for _ in 0..20_000 {
        let d: f32 = rng.random_range(0.05..120.0);
        let far = rng.random_bool(0.2);
        let range = if far { 1.0e4 } else { std::f32::consts::PI };
        let (a, b): (f32, f32) = (
            rng.random_range(-range..range),
            rng.random_range(-range..range),
        );
        for v in [d, a, b] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        want.push((eq5(P, T, d as f64, a as f64, b as f64), d as f64));
    }
    std::fs::write(dir.path().join("scan.bin"), bytes).unwrap();
    let (out, _) = convert_on(dir.path(), "scan.bin", backend);
    check_points(&out, &want, seed);
}

fn demo_runs_and_says_what_it_wrote() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, out, err) = run_cli(&["demo", "--backend", "cpu"], dir.path());
    assert!(ok, "{err}");
    let cloud = dir.path().join("pantilt-demo/scan.ply");
    assert!(out.contains("pantilt-demo/scan.ply"), "{out}");
    let points = read_ply(&cloud);
    assert_eq!(points.len(), 1440 * 481);
    // Every point lies on the room's walls or the box: within the room, to f32 rounding.
    for p in &points {
        assert!(p["x"] >= -3.0001 && p["x"] <= 4.0001 && p["z"] >= -1.0001 && p["z"] <= 1.5001);
    }
    // The fitted rig is the rig file `calibrate` writes: its report as comments, and a rig
    // file that reads back.
    let fitted = std::fs::read_to_string(dir.path().join("pantilt-demo/fitted.toml")).unwrap();
    assert!(
        fitted.starts_with("# Fitted by `pantilt calibrate`."),
        "{fitted}"
    );
    assert!(fitted.contains("#   tilt_offset"), "{fitted}");
    assert!(fitted.contains("#   pan_backlash"), "{fitted}");
    pantilt::Rig::from_toml(&fitted, "fitted.toml".as_ref()).unwrap();
    for image in [
        "depth.png",
        "depth-preview.png",
        "range.png",
        "range-preview.png",
    ] {
        assert!(
            dir.path().join("pantilt-demo").join(image).is_file(),
            "{image}"
        );
    }
}

fn gpu_backend_without_an_adapter_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("s.bin"), [0u8; 12]).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_pantilt"))
        .args(["convert", "s.bin", "--backend", "gpu", "-o", "s.ply"])
        .current_dir(dir.path())
        .env("WGPU_ADAPTER_NAME", "no-such-adapter-anywhere")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no-such-adapter-anywhere"), "{err}");
    assert!(!dir.path().join("s.ply").exists());
    // auto falls back to the CPU and, asked, says why.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_pantilt"))
        .args(["convert", "s.bin", "-o", "s.ply", "--verbose"])
        .current_dir(dir.path())
        .env("WGPU_ADAPTER_NAME", "no-such-adapter-anywhere")
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("using the CPU"));
}

/// A 4-field log read with `--columns distance,pan,tilt`: the message says what `--columns`
/// names against what the line holds (not "the header"), and the hint does not lead to
/// skipping every line.
fn columns_that_do_not_fit_the_line_say_so_without_a_skip_hint() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("log.txt"), "120,10,5,90\n121,11,5,91\n").unwrap();
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "log.txt",
            "--columns",
            "distance,pan,tilt",
            "-o",
            "s.ply",
        ],
        d,
    );
    assert!(!ok);
    assert!(
        err.contains(
            "log.txt:1: the line holds 4 fields, but the column names given name 3 columns"
        ),
        "{err}"
    );
    assert!(!err.contains("header"), "{err}");
    assert!(
        !err.contains("--on-bad-line"),
        "a hint that leads to an empty cloud: {err}"
    );
    assert!(err.contains("give 4 names, one per field"), "{err}");
}

/// `--where` that matches nothing: the warning says how many rows it left out.
fn rows_where_left_out_are_counted_when_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("log.csv"),
        "runId,distance,pan,tilt\n21,1,0,0\n21,1,1,0\n21,1,2,0\n",
    )
    .unwrap();
    let (ok, _, err) = run_cli(
        &["convert", "log.csv", "--where", "runId=22", "-o", "s.ply"],
        d,
    );
    assert!(ok, "{err}");
    assert!(
        err.contains(
            "no points written: the input holds no sample that --where keeps (3 rows left out)"
        ),
        "{err}"
    );
}

/// `render`, `range-image` and `calibrate` with `--on-bad-line skip` say how many bad lines
/// they skipped (`warn`: each of them), and `info --on-bad-line skip` does not say it
/// "fails at the first bad line".
fn every_reading_command_mentions_the_bad_lines_it_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut log = String::from("distance,pan,tilt\n");
    for p in -10..=10 {
        for t in -5..=5 {
            log += &format!("2.0,{p},{t}\n");
        }
    }
    log += "2.0,1x,3\n2.0\n";
    std::fs::write(d.join("log.csv"), &log).unwrap();
    let skip = ["--on-bad-line", "skip"];
    let runs: [&[&str]; 2] = [
        &[
            "render",
            "log.csv",
            "--eye",
            "0,0,0",
            "--look-at",
            "1,0,0",
            "-o",
            "d.png",
        ],
        &["range-image", "log.csv", "-o", "r.png"],
    ];
    for args in runs {
        let (ok, _, err) = run_cli(&[args, &skip[..]].concat(), d);
        assert!(ok, "{args:?}: {err}");
        assert!(err.contains("skipped 2 bad lines"), "{args:?}: {err}");
        let (ok, _, err) = run_cli(&[args, &["--on-bad-line", "warn"][..]].concat(), d);
        assert!(ok, "{args:?}: {err}");
        assert_eq!(
            err.matches("warning: skipped a bad line: log.csv:").count(),
            2,
            "{err}"
        );
    }
    let (ok, out, err) = run_cli(&[&["info", "log.csv"][..], &skip[..]].concat(), d);
    assert!(ok, "{err}");
    assert!(!out.contains("fails at the first"), "{out}");
    assert!(
        out.contains("skipping 2 bad lines (--on-bad-line skip)"),
        "{out}"
    );
    let (ok, out, err) = run_cli(&["info", "log.csv"], d);
    assert!(ok, "{err}");
    assert!(
        out.contains("fails at the first of the 2 bad lines"),
        "{out}"
    );
}

/// An option for one format given for another is refused, naming the option, the format and
/// the formats it applies to: nothing is written.
fn options_of_another_format_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("s.csv"), "distance,pan,tilt\n1,0,0\n1,1,0\n").unwrap();
    for (args, option, format) in [
        (&["--grid", "2x1"][..], "grid", "PLY"),
        (&["--las-version", "1.2"][..], "las_version", "PLY"),
        (&["--topic", "/scan"][..], "topic", "PLY"),
        (&["--frame-id", "lidar"][..], "frame_id", "PLY"),
        (&["--rate", "10"][..], "rate", "PLY"),
        (&["--message-samples", "10"][..], "message_samples", "PLY"),
        (&["--ascii"][..], "ascii", "MCAP"),
        (&["--las-version", "1.2"][..], "las_version", "MCAP"),
    ] {
        let out = if format == "PLY" { "o.ply" } else { "o.mcap" };
        let (ok, _, err) = run_cli(&[&["convert", "s.csv", "-o", out][..], args].concat(), d);
        assert!(!ok, "{args:?}");
        assert!(
            err.contains(&format!("the option '{option}' does not apply to {format}")),
            "{args:?}: {err}"
        );
        assert!(
            err.contains(&format!("--{}", option.replace('_', "-"))),
            "{err}"
        );
        assert!(!d.join(out).exists());
    }
    // Where they apply, they are taken.
    let (ok, _, err) = run_cli(
        &["convert", "s.csv", "--las-version", "1.2", "-o", "o.las"],
        d,
    );
    assert!(ok, "{err}");
}

/// `-q` silences the summary of every command that has one.
fn quiet_silences_every_command() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut csv = String::from("distance,pan,tilt\n");
    for p in -5..=5 {
        for t in -3..=3 {
            csv += &format!("2.0,{p},{t}\n");
        }
    }
    std::fs::write(d.join("s.csv"), csv).unwrap();
    for args in [
        &["convert", "s.csv", "-o", "o.ply", "-q"][..],
        &["range-image", "s.csv", "-o", "r.png", "-q"][..],
        &[
            "render",
            "s.csv",
            "--eye",
            "0,0,0",
            "--look-at",
            "1,0,0",
            "-o",
            "d.png",
            "-q",
        ][..],
        &["info", "s.csv", "-q"][..],
    ] {
        let (ok, _, err) = run_cli(args, d);
        assert!(ok, "{args:?}: {err}");
        assert_eq!(err, "", "{args:?}");
    }
    let (ok, _, _) = run_cli(&["calibrate", "s.csv", "-o", "f.toml", "--quiet"], d);
    assert!(!ok, "a tiny scan has no room to calibrate from");
}

/// No rig file and no unit in the header: the summary says distances were taken as metres.
fn units_nobody_named_are_said_to_be_assumed() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("cm.csv"), "distance,pan,tilt\n51300,0,0\n").unwrap();
    let (ok, _, err) = run_cli(&["convert", "cm.csv", "-o", "o.ply"], d);
    assert!(ok, "{err}");
    assert!(err.contains("distances in metres (distance_unit)"), "{err}");
    assert!(err.contains("assumed for 'cm.csv'"), "{err}");
    // Named by the header, or by the rig file: nothing assumed.
    std::fs::write(d.join("h.csv"), "distance (cm),pan,tilt\n51300,0,0\n").unwrap();
    let (_, _, err) = run_cli(&["convert", "h.csv", "-o", "o.ply"], d);
    assert!(!err.contains("assumed"), "{err}");
    assert!(
        err.contains("distances in cm, as the header's 'distance (cm)' says"),
        "{err}"
    );
    std::fs::write(d.join("rig.toml"), "distance_unit = \"cm\"\n").unwrap();
    let (_, _, err) = run_cli(
        &["convert", "cm.csv", "--rig", "rig.toml", "-o", "o.ply"],
        d,
    );
    assert!(!err.contains("assumed"), "{err}");
}

/// `--rig nope.toml`: the message says it is the rig file that is missing.
fn a_missing_rig_file_is_named_as_the_rig_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("s.csv"), "distance,pan,tilt\n1,0,0\n").unwrap();
    for cmd in [
        &["convert", "s.csv", "-o", "o.ply"][..],
        &["info", "s.csv"][..],
        &["range-image", "s.csv", "-o", "r.png"][..],
    ] {
        let (ok, _, err) = run_cli(&[cmd, &["--rig", "nope.toml"][..]].concat(), d);
        assert!(!ok);
        assert!(
            err.contains("rig file 'nope.toml': cannot read it: No such file or directory"),
            "{cmd:?}: {err}"
        );
    }
}

/// One case rule for units: `CM` in a header and `distance_unit = "CM"` in a rig file are
/// both centimetres.
fn units_read_alike_from_a_header_and_a_rig_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("s.csv"), "distance,pan,tilt\n250,0,0\n").unwrap();
    std::fs::write(d.join("h.csv"), "distance (CM),pan,tilt\n250,0,0\n").unwrap();
    std::fs::write(
        d.join("rig.toml"),
        "distance_unit = \"CM\"\nangle_unit = \"Deg\"\n",
    )
    .unwrap();
    let (ok, _, err) = run_cli(&["convert", "s.csv", "--rig", "rig.toml", "-o", "a.xyz"], d);
    assert!(ok, "{err}");
    let (ok, _, err) = run_cli(&["convert", "h.csv", "-o", "b.xyz"], d);
    assert!(ok, "{err}");
    for f in ["a.xyz", "b.xyz"] {
        let text = std::fs::read_to_string(d.join(f)).unwrap();
        assert!(text.starts_with("2.5 0 0"), "{f}: {text}");
    }
    std::fs::write(d.join("bad.toml"), "distance_unit = \"km\"\n").unwrap();
    let (ok, _, err) = run_cli(&["convert", "s.csv", "--rig", "bad.toml", "-o", "c.xyz"], d);
    assert!(
        !ok && err.contains("'km' is not a distance unit (m, cm, mm)"),
        "{err}"
    );
}

/// `Backend::transform` gives invalid samples NaN points, as Python's NaN rows and every
/// conversion's dropped samples: one rule.
fn the_library_transform_gives_nan_for_invalid_samples() {
    use pantilt::{Backend, Rig, Sample};
    let rig = Rig {
        min_range: 0.5,
        max_range: 10.0,
        ..Rig::default()
    };
    let samples = [
        Sample::new(2.0, 0.0, 0.0),
        Sample::new(0.0, 0.0, 0.0),
        Sample::new(-1.0, 0.0, 0.0),
        Sample::new(0.2, 0.0, 0.0),
        Sample::new(20.0, 0.0, 0.0),
        Sample::new(f32::NAN, 0.0, 0.0),
    ];
    let points = Backend::cpu().transform(&rig, &samples).unwrap();
    assert_eq!(points[0], pantilt::Point::new(2.0, 0.0, 0.0));
    for (s, p) in samples.iter().zip(&points).skip(1) {
        assert!(rig.classify(s).is_some());
        assert!(
            p.x.is_nan() && p.y.is_nan() && p.z.is_nan(),
            "{s:?} gave {p:?}"
        );
    }
}

/// `info` says how the servos moved: a serpentine's rows, steps and turns; a raster's
/// fly-backs; the slow axis one way.
fn info_names_the_scan_pattern() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for serpentine in [true, false] {
        let mut csv = String::from("distance,pan,tilt\n");
        for row in 0..9 {
            for i in 0..31 {
                let i = if serpentine && row % 2 == 1 {
                    30 - i
                } else {
                    i
                };
                csv += &format!("2.5,{},{}\n", -45 + 3 * i, 40 - 5 * row);
            }
        }
        std::fs::write(d.join("scan.csv"), csv).unwrap();
        let (ok, out, err) = run_cli(&["info", "scan.csv"], d);
        assert!(ok, "{err}");
        let want = if serpentine {
            "pattern:  pan serpentine, 9 sweeps of 31 positions, 3.000° steps, 8 turns"
        } else {
            "pattern:  pan one-way, 9 sweeps of 31 positions, 3.000° steps, 8 fly-backs"
        };
        assert!(out.contains(want), "{out}");
        assert!(
            out.contains("tilt one-way, 1 sweep of 9 positions, 5.000° steps"),
            "{out}"
        );
    }
}

/// A log of two runs with a time column to E57, split by run: one file per run (`log-1.e57`),
/// each one scan with the run's samples in the station's right-handed frame, their time
/// stamps, and no grid (scattered angles); read back with the e57 crate's reader.
fn e57_from_a_serial_log_with_runs_and_times() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut csv = String::from("run,millis,distance,pan,tilt\n");
    for i in 0..40 {
        csv += &format!(
            "{},{},{},{},{}\n",
            1 + i / 20,
            1000 + 10 * i,
            2.0 + 0.01 * i as f64,
            (i * 37) % 90,
            (i * 11) % 30
        );
    }
    std::fs::write(d.join("log.csv"), csv).unwrap();
    let (ok, _, err) = run_cli(
        &["convert", "log.csv", "--split-by", "run", "-o", "log.e57"],
        d,
    );
    assert!(ok, "{err}");
    for run in [1u32, 2] {
        let mut reader = e57::E57Reader::from_file(d.join(format!("log-{run}.e57"))).unwrap();
        let clouds = reader.pointclouds();
        assert_eq!(clouds.len(), 1);
        let pc = &clouds[0];
        assert_eq!(pc.records, 20);
        assert_eq!(pc.name.as_deref(), Some("log.csv"));
        assert!(!pc.has_row_column(), "scattered angles make no grid");
        let time = pc
            .prototype
            .iter()
            .position(|r| r.name == e57::RecordName::TimeStamp)
            .expect("a time stamp field");
        let y = pc
            .prototype
            .iter()
            .position(|r| r.name == e57::RecordName::CartesianY)
            .unwrap();
        let rows: Vec<e57::RawValues> = reader
            .pointcloud_raw(pc)
            .unwrap()
            .map(|p| p.unwrap())
            .collect();
        for (k, values) in rows.iter().enumerate() {
            let i = (run as usize - 1) * 20 + k;
            let e57::RecordValue::Double(t) = values[time] else {
                panic!("{:?}", values[time])
            };
            assert!((t - (1.0 + 0.01 * i as f64)).abs() < 1e-9, "{t}");
            // flu: a positive pan (to the right, seed +y) is y < 0.
            let e57::RecordValue::Single(yv) = values[y] else {
                panic!()
            };
            let pan = ((i * 37) % 90) as f32;
            assert!(pan == 0.0 || yv < 0.0, "pan {pan}: y {yv}");
        }
    }
    let (ok, _, err) = run_cli(&["convert", "log.csv", "--frame", "seed", "-o", "s.e57"], d);
    assert!(
        !ok && err.contains("E57 is written in the flu frame"),
        "{err}"
    );
}
