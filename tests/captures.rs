//! Real captures, as a DIY rig's serial log arrives: a byte-order mark, CRLF, banners and
//! prompts, blank lines, a header printed again before each run, lines the serial link
//! mangled; split into runs, filtered, merged from several stations with poses, and written
//! for viewers that read only LAS 1.2. Every point is checked against an independent f64
//! eq. 5 (and pose) of the values the log holds, on the CPU and the GPU.

use crate::common;

use std::collections::HashMap;
use std::path::Path;

use crate::common::{eq5, posed, promise, read_ply, rng, run_cli, run_cli_env};
use rand::rngs::StdRng;
use rand::Rng;

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    let mut trials = vec![
        common::cpu(
            "a_log_with_bad_lines_fails_by_default",
            a_log_with_bad_lines_fails_by_default,
        ),
        common::cpu("warn_lists_the_bad_lines", warn_lists_the_bad_lines),
        common::cpu(
            "where_keeps_the_rows_of_one_run",
            where_keeps_the_rows_of_one_run,
        ),
        common::cpu(
            "info_shows_the_runs_and_the_bad_lines",
            info_shows_the_runs_and_the_bad_lines,
        ),
        common::cpu(
            "every_line_ending_and_a_bom_read_the_same",
            every_line_ending_and_a_bom_read_the_same,
        ),
        common::cpu(
            "another_header_is_an_error_naming_both",
            another_header_is_an_error_naming_both,
        ),
        common::cpu(
            "banners_without_a_hash_are_skipped_and_counted",
            banners_without_a_hash_are_skipped_and_counted,
        ),
        common::cpu("european_csv", european_csv),
        common::cpu("units_in_header_names", units_in_header_names),
        common::cpu(
            "columns_are_checked_against_a_header",
            columns_are_checked_against_a_header,
        ),
        common::cpu(
            "quotes_cr_only_and_alias_clashes",
            quotes_cr_only_and_alias_clashes,
        ),
        common::cpu("strict_names_the_line", strict_names_the_line),
        common::cpu(
            "raw_layouts_select_and_split_by_a_named_field",
            raw_layouts_select_and_split_by_a_named_field,
        ),
        common::cpu("las_1_2_reads_back_as_1_2", las_1_2_reads_back_as_1_2),
        common::cpu(
            "outputs_refused_before_any_work",
            outputs_refused_before_any_work,
        ),
        common::cpu(
            "runs_that_write_nothing_say_so",
            runs_that_write_nothing_say_so,
        ),
        common::cpu("ascii_and_organized_pcd", ascii_and_organized_pcd),
        common::cpu(
            "las_intensity_clamping_is_counted",
            las_intensity_clamping_is_counted,
        ),
        common::cpu(
            "a_read_only_destination_is_named",
            a_read_only_destination_is_named,
        ),
    ];
    trials.push(common::cpu(
        "a_corrupted_line_never_changes_another_lines_point",
        a_corrupted_line_never_changes_another_lines_point,
    ));
    trials.extend(common::both(
        "a_serial_log_splits_into_runs_that_match_the_reference",
        a_serial_log_splits_into_runs_that_match_the_reference,
    ));
    trials.extend(common::both(
        "stations_with_poses_merge_into_one_cloud",
        stations_with_poses_merge_into_one_cloud,
    ));
    trials
}

/// One data row of a log: the run, pan and tilt in degrees, distance in cm, strength.
#[derive(Clone, Copy, Debug)]
struct Row {
    run: u32,
    pan: f64,
    tilt: f64,
    cm: f64,
    strength: f64,
}

/// A serial log as the Arduino IDE's monitor saves it on Windows: a BOM, CRLF, banners and
/// prompts as comments, blank lines, the header before each of two runs, and three lines the
/// serial link mangled (one short, one with a dropped comma, one with a letter in a number).
/// Returns the text, the rows, the mangled lines' numbers, and the data rows in all.
fn serial_log(rng: &mut StdRng) -> (String, Vec<Row>, Vec<u64>) {
    let mut lines: Vec<String> = vec![
        "# pantilt scanner v0.3 (Arduino Nano + LIDAR-Lite v3)".into(),
        "# Ready. Send 's' to start a scan.".into(),
        String::new(),
    ];
    let mut rows = Vec::new();
    let mut bad = Vec::new();
    for run in [21u32, 22] {
        lines.push("runId,pan,tilt,distance,strength".into());
        let n = rng.random_range(150..250);
        for i in 0..n {
            let row = Row {
                run,
                pan: (rng.random_range(-900..900) as f64) / 10.0,
                tilt: (rng.random_range(-400..600) as f64) / 10.0,
                cm: rng.random_range(20..4000) as f64,
                strength: rng.random_range(0..1000) as f64,
            };
            lines.push(format!(
                "{},{},{},{},{}",
                row.run, row.pan, row.tilt, row.cm, row.strength
            ));
            rows.push(row);
            if i % 37 == 5 {
                lines.push(String::new());
            }
            if i == 50 {
                let mangled = match run {
                    21 => vec!["21,20-57,60", "21,209,-4"],
                    _ => vec!["22,10,5,2x1,300"],
                };
                for m in mangled {
                    lines.push(m.into());
                    bad.push(lines.len() as u64);
                }
            }
        }
        lines.push(format!("# scan {run} done: {n} samples"));
    }
    let text = format!("\u{feff}{}\r\n", lines.join("\r\n"));
    (text, rows, bad)
}

const RIG: &str = "distance_unit = \"cm\"\npan_translation = [0.0, 0.0, 0.05]\n\
                   tilt_translation = [0.025, -0.01, 0.03]\n";
const P: [f64; 3] = [0.0, 0.0, 0.05];
const T: [f64; 3] = [0.025, -0.01, 0.03];

fn want(row: &Row) -> [f64; 3] {
    eq5(
        P,
        T,
        row.cm / 100.0,
        row.pan.to_radians(),
        row.tilt.to_radians(),
    )
}

/// Every vertex of `ply` against `rows`, in order, within the promise.
fn check(ply: &Path, rows: &[&Row], what: &str) {
    let got = read_ply(ply);
    assert_eq!(got.len(), rows.len(), "{what}: one point per row");
    for (i, (g, r)) in got.iter().zip(rows).enumerate() {
        let w = want(r);
        let err =
            ((g["x"] - w[0]).powi(2) + (g["y"] - w[1]).powi(2) + (g["z"] - w[2]).powi(2)).sqrt();
        assert!(
            err <= promise(r.cm / 100.0),
            "{what}: point {i} of {r:?}: error {err:e} m"
        );
        assert_eq!(g["intensity"], r.strength, "{what}: point {i}");
    }
}

fn log_dir(rng: &mut StdRng) -> (tempfile::TempDir, Vec<Row>, Vec<u64>) {
    let dir = tempfile::tempdir().unwrap();
    let (text, rows, bad) = serial_log(rng);
    std::fs::write(dir.path().join("log.csv"), text).unwrap();
    std::fs::write(dir.path().join("rig.toml"), RIG).unwrap();
    (dir, rows, bad)
}

fn a_serial_log_splits_into_runs_that_match_the_reference(backend: &'static str) {
    let (mut rng, _) = rng("serial-log");
    let (dir, rows, _) = log_dir(&mut rng);
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "log.csv",
            "--rig",
            "rig.toml",
            "--on-bad-line",
            "skip",
            "--split-by",
            "runId",
            "-o",
            "scan.ply",
            "--backend",
            backend,
        ],
        dir.path(),
    );
    assert!(ok, "{err}");
    assert!(
        err.contains("3 bad lines") && err.contains("1 repeated header skipped"),
        "{err}"
    );
    for run in [21, 22] {
        let of_run: Vec<&Row> = rows.iter().filter(|r| r.run == run).collect();
        check(
            &dir.path().join(format!("scan-{run}.ply")),
            &of_run,
            &format!("{backend} run {run}"),
        );
        assert!(
            err.contains(&format!("scan-{run}.ply: {} points", of_run.len())),
            "{err}"
        );
    }
    assert!(!dir.path().join("scan.ply").exists());
    // Conservation: every data row is a sample read (and written: none is invalid) or one of
    // the 3 bad lines.
    let summary = format!("read {0}, written {0}, dropped 0, 3 bad lines", rows.len());
    assert!(err.contains(&summary), "{err}");
}

fn a_log_with_bad_lines_fails_by_default() {
    let (mut rng, _) = rng("serial-log-default");
    let (dir, _, bad) = log_dir(&mut rng);
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "log.csv",
            "--rig",
            "rig.toml",
            "--split-by",
            "runId",
            "-o",
            "scan.ply",
        ],
        dir.path(),
    );
    assert!(!ok);
    assert!(
        err.contains(&format!(
            "log.csv:{}: the line holds 3 field(s), but column 'strength' is field 5",
            bad[0]
        )),
        "{err}"
    );
    assert!(
        err.contains("--on-bad-line skip"),
        "the hint says how: {err}"
    );
    let written: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("scan"))
        .collect();
    assert!(written.is_empty(), "nothing written: {written:?}");
}

fn warn_lists_the_bad_lines() {
    let (mut rng, _) = rng("serial-log-warn");
    let (dir, rows, bad) = log_dir(&mut rng);
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "log.csv",
            "--rig",
            "rig.toml",
            "--on-bad-line",
            "warn",
            "-o",
            "all.ply",
        ],
        dir.path(),
    );
    assert!(ok, "{err}");
    for (line, content) in bad
        .iter()
        .zip(["21,20-57,60", "21,209,-4", "22,10,5,2x1,300"])
    {
        assert!(
            err.contains(&format!("log.csv:{line}:")) && err.contains(content),
            "line {line}: {err}"
        );
    }
    assert!(
        err.contains("field 4 ('distance') is '2x1', not a number"),
        "{err}"
    );
    check(
        &dir.path().join("all.ply"),
        &rows.iter().collect::<Vec<_>>(),
        "warn",
    );
}

fn where_keeps_the_rows_of_one_run() {
    let (mut rng, _) = rng("serial-log-where");
    let (dir, rows, _) = log_dir(&mut rng);
    // Numbers compare as numbers: 21.0 selects the rows whose runId is 21.
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "log.csv",
            "--rig",
            "rig.toml",
            "--on-bad-line",
            "skip",
            "--where",
            "runId=21.0",
            "-o",
            "r21.ply",
        ],
        dir.path(),
    );
    assert!(ok, "{err}");
    let of_21: Vec<&Row> = rows.iter().filter(|r| r.run == 21).collect();
    check(&dir.path().join("r21.ply"), &of_21, "--where runId=21.0");
    let left_out = rows.len() - of_21.len();
    assert!(
        err.contains(&format!("{left_out} rows left out by --where")),
        "{err}"
    );
    // Two filters must both hold; a column the header lacks is an error that lists them.
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "log.csv",
            "--on-bad-line",
            "skip",
            "--where",
            "run=21",
            "-o",
            "x.ply",
        ],
        dir.path(),
    );
    assert!(
        !ok && err.contains("no column 'run' (columns: runId, pan, tilt"),
        "{err}"
    );
}

fn info_shows_the_runs_and_the_bad_lines() {
    let (mut rng, _) = rng("serial-log-info");
    let (dir, rows, bad) = log_dir(&mut rng);
    let (ok, out, err) = run_cli(&["info", "log.csv", "--rig", "rig.toml"], dir.path());
    assert!(ok, "{err}");
    assert!(
        out.contains("columns:  runId, pan, tilt, distance, strength"),
        "{out}"
    );
    for run in [21, 22] {
        let n = rows.iter().filter(|r| r.run == run).count();
        assert!(out.contains(&format!("runId={run}: {n} samples")), "{out}");
    }
    assert!(out.contains("3 bad, 1 repeated headers"), "{out}");
    assert!(out.contains(&format!("log.csv:{}:", bad[1])), "{out}");
    assert!(
        out.contains(&format!("would write {} points", rows.len())),
        "{out}"
    );
}

/// The same rows with every line ending, a BOM or none, and no final line end: one cloud.
fn every_line_ending_and_a_bom_read_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let rows = ["pan,tilt,distance", "0,0,1", "90,10,2", "-45,-20,3.5"];
    let mut clouds = Vec::new();
    for (name, text) in [
        ("lf", format!("{}\n", rows.join("\n"))),
        ("crlf", format!("{}\r\n", rows.join("\r\n"))),
        ("cr", format!("{}\r", rows.join("\r"))),
        (
            "mixed",
            format!("{}\r\n{}\r{}\n{}", rows[0], rows[1], rows[2], rows[3]),
        ),
        ("bom", format!("\u{feff}{}\r\n", rows.join("\r\n"))),
        ("no-end", rows.join("\n")),
    ] {
        std::fs::write(dir.path().join(format!("{name}.csv")), text).unwrap();
        let out = format!("{name}.ply");
        let (ok, _, err) = run_cli(&["convert", &format!("{name}.csv"), "-o", &out], dir.path());
        assert!(ok, "{name}: {err}");
        assert!(err.contains("read 3, written 3"), "{name}: {err}");
        clouds.push(std::fs::read(dir.path().join(out)).unwrap());
    }
    assert!(
        clouds.windows(2).all(|w| w[0] == w[1]),
        "every ending gives the same cloud"
    );
}

/// A sketch that prints its banner and prompt without `#`: the lines before the header that
/// name no column are skipped and counted; a misspelled header after them is still the error.
fn banners_without_a_hash_are_skipped_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let body = "pan,tilt,distance\r\n0,0,1\r\n90,10,2\r\n";
    let banner =
        "\u{feff}LIDAR-Lite v3 pan/tilt scanner\r\nBaud 115200. Press any key to start...\r\n\r\n";
    std::fs::write(d.join("plain.csv"), body).unwrap();
    std::fs::write(d.join("banner.csv"), format!("{banner}{body}")).unwrap();
    let (ok, _, err) = run_cli(&["convert", "banner.csv", "-o", "b.ply"], d);
    assert!(ok, "{err}");
    assert!(
        err.contains(
            "read 2, written 2, dropped 0, 0 bad lines; 2 banner lines before the header skipped"
        ),
        "{err}"
    );
    let (ok, _, err) = run_cli(&["convert", "plain.csv", "-o", "p.ply"], d);
    assert!(ok && !err.contains("banner"), "{err}");
    assert_eq!(
        std::fs::read(d.join("b.ply")).unwrap(),
        std::fs::read(d.join("p.ply")).unwrap()
    );
    let (ok, out, _) = run_cli(&["info", "banner.csv"], d);
    assert!(
        ok && out.contains("2 banner lines before the header"),
        "{out}"
    );
    // A header with a misspelled column is not a banner: its own line is the error.
    std::fs::write(
        d.join("typo.csv"),
        format!("{banner}pan,tlt,distance\n0,0,1\n"),
    )
    .unwrap();
    let (ok, _, err) = run_cli(&["convert", "typo.csv", "-o", "t.ply"], d);
    assert!(
        !ok && err.contains("typo.csv:4: no 'tilt' column (columns: pan, tlt, distance)"),
        "{err}"
    );
    // Banners and then data with no header: the last banner line says what is missing.
    std::fs::write(d.join("none.csv"), format!("{banner}0,0,1\n")).unwrap();
    let (ok, _, err) = run_cli(&["convert", "none.csv", "-o", "n.ply"], d);
    assert!(
        !ok && err.contains("none.csv:2: no 'distance' column"),
        "{err}"
    );
    assert!(!d.join("t.ply").exists() && !d.join("n.ply").exists());
}

fn another_header_is_an_error_naming_both() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("two.csv"),
        "pan,tilt,distance\n0,0,1\npan,tilt,distance\n1,1,2\npan,tilt,distance,strength\n2,2,3,9\n",
    )
    .unwrap();
    let (ok, _, err) = run_cli(&["convert", "two.csv", "-o", "x.ply"], dir.path());
    assert!(!ok);
    assert!(
        err.contains("two.csv:5: the line 'pan,tilt,distance,strength' is a header, but not the header 'pan,tilt,distance' of line 1"),
        "{err}"
    );
}

fn european_csv() {
    let dir = tempfile::tempdir().unwrap();
    let want = eq5(
        [0.0; 3],
        [0.0; 3],
        1.2,
        12.5f64.to_radians(),
        30.0f64.to_radians(),
    );
    for (name, text, args) in [
        ("detected.csv", "pan;tilt;distance\n12,5;30,0;1,2\n", vec![]),
        (
            "given.txt",
            "12,5;30,0;1,2\n",
            vec![
                "--delimiter",
                ";",
                "--decimal",
                ",",
                "--columns",
                "pan,tilt,distance",
            ],
        ),
    ] {
        std::fs::write(dir.path().join(name), text).unwrap();
        let mut all = vec!["convert", name, "-o", "e.xyz"];
        all.extend(args);
        let (ok, _, err) = run_cli(&all, dir.path());
        assert!(ok, "{name}: {err}");
        let xyz = std::fs::read_to_string(dir.path().join("e.xyz")).unwrap();
        let got: Vec<f64> = xyz.split_whitespace().map(|v| v.parse().unwrap()).collect();
        for k in 0..3 {
            assert!(
                (got[k] - want[k]).abs() < 1e-6,
                "{name}: {got:?} vs {want:?}"
            );
        }
    }
}

fn units_in_header_names() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("units.csv"),
        "Distance (cm),Pan (rad),tilt\n100,1.57,0\n",
    )
    .unwrap();
    let (ok, _, err) = run_cli(&["convert", "units.csv", "-o", "u.xyz"], d);
    assert!(ok, "{err}");
    assert!(
        err.contains("distances in cm, as the header's 'Distance (cm)' says"),
        "{err}"
    );
    assert!(err.contains("angles in rad"), "{err}");
    let xyz = std::fs::read_to_string(d.join("u.xyz")).unwrap();
    let got: Vec<f64> = xyz.split_whitespace().map(|v| v.parse().unwrap()).collect();
    let want = eq5([0.0; 3], [0.0; 3], 1.0, 1.57, 0.0);
    assert!(
        (got[0] - want[0]).abs() < 1e-6 && (got[1] - want[1]).abs() < 1e-6,
        "{got:?}"
    );
    // A rig file that sets another unit is an error naming both; one that sets the same is not.
    std::fs::write(d.join("m.toml"), "distance_unit = \"m\"\n").unwrap();
    let (ok, _, err) = run_cli(
        &["convert", "units.csv", "--rig", "m.toml", "-o", "u.xyz"],
        d,
    );
    assert!(
        !ok && err.contains(
            "the rig sets distance_unit = \"m\" but the header's column 'Distance (cm)' says cm"
        ),
        "{err}"
    );
    std::fs::write(d.join("cm.toml"), "distance_unit = \"cm\"\n").unwrap();
    let (ok, _, err) = run_cli(
        &["convert", "units.csv", "--rig", "cm.toml", "-o", "u.xyz"],
        d,
    );
    assert!(ok, "{err}");
    std::fs::write(
        d.join("furlongs.csv"),
        "Distance (furlongs),pan,tilt\n1,0,0\n",
    )
    .unwrap();
    let (ok, _, err) = run_cli(&["convert", "furlongs.csv", "-o", "u.xyz"], d);
    assert!(
        !ok && err.contains("column 'Distance (furlongs)' names the unit 'furlongs'"),
        "{err}"
    );
}

fn columns_are_checked_against_a_header() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cols = ["--columns", "pan,tilt,distance"];
    std::fs::write(d.join("other.csv"), "tilt,pan,distance\n1,2,3\n").unwrap();
    let mut args = vec!["convert", "other.csv", "-o", "c.xyz"];
    args.extend(cols);
    let (ok, _, err) = run_cli(&args, d);
    assert!(
        !ok && err.contains(
            "the header 'tilt,pan,distance' disagrees with the columns given, 'pan,tilt,distance'"
        ),
        "{err}"
    );
    // The same header is read as the header.
    std::fs::write(d.join("same.csv"), "pan,tilt,distance\n1,2,3\n").unwrap();
    let mut args = vec!["convert", "same.csv", "-o", "c.xyz"];
    args.extend(cols);
    let (ok, _, err) = run_cli(&args, d);
    assert!(ok && err.contains("read 1, written 1"), "{err}");
    // Text that is no header is a bad line, not skipped unread.
    std::fs::write(d.join("banner.csv"), "Scanner ready\n1,2,3\n").unwrap();
    let mut args = vec!["convert", "banner.csv", "-o", "c.xyz"];
    args.extend(cols);
    let (ok, _, err) = run_cli(&args, d);
    assert!(!ok && err.contains("banner.csv:1:"), "{err}");
    args.extend(["--on-bad-line", "skip"]);
    let (ok, _, err) = run_cli(&args, d);
    assert!(
        ok && err.contains("read 1, written 1, dropped 0, 1 bad line"),
        "{err}"
    );
}

fn quotes_cr_only_and_alias_clashes() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("q.csv"),
        "\"pan\",\"tilt\",\"distance\"\r\"0\",\"0\",\"2\"\r",
    )
    .unwrap();
    let (ok, _, err) = run_cli(&["convert", "q.csv", "-o", "q.xyz"], d);
    assert!(ok && err.contains("read 1, written 1"), "{err}");
    let xyz = std::fs::read_to_string(d.join("q.xyz")).unwrap();
    assert_eq!(xyz.trim(), "2 0 0");
    std::fs::write(d.join("alias.csv"), "pan,tilt,d,range\n0,0,1,1\n").unwrap();
    let (ok, _, err) = run_cli(&["convert", "alias.csv", "-o", "q.xyz"], d);
    assert!(
        !ok && err.contains("columns 'd' and 'range' both name the distance"),
        "{err}"
    );
}

fn strict_names_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("st.csv"), "pan,tilt,distance\n0,0,1\n\n0,0,0\n").unwrap();
    let (ok, _, err) = run_cli(&["convert", "st.csv", "--strict", "-o", "s.xyz"], d);
    assert!(
        !ok && err.contains("st.csv: line 4: the sample is invalid (no return)"),
        "{err}"
    );
    std::fs::write(d.join("big.csv"), "pan,tilt,distance\n0,0,1e300\n").unwrap();
    let (ok, _, err) = run_cli(&["convert", "big.csv", "-o", "s.xyz"], d);
    assert!(
        !ok && err.contains(
            "big.csv:2: field 3 ('distance') is 1e300, beyond the range of a 32-bit float"
        ),
        "{err}"
    );
}

fn raw_layouts_select_and_split_by_a_named_field() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("rig.toml"),
        "distance_unit = \"mm\"\npan_scale = 0.01\ntilt_scale = 0.01\n",
    )
    .unwrap();
    let mut bytes = Vec::new();
    let mut want: HashMap<u16, Vec<[f64; 3]>> = HashMap::new();
    for i in 0..300u32 {
        let run = (i / 100) as u16 + 1;
        let (mm, pan, tilt) = (
            500 + i as u16 * 7,
            (i as i16 - 150) * 30,
            (i as i16 % 60) * 50,
        );
        bytes.extend(run.to_le_bytes());
        bytes.extend(mm.to_le_bytes());
        bytes.extend(pan.to_le_bytes());
        bytes.extend(tilt.to_le_bytes());
        let p = eq5(
            [0.0; 3],
            [0.0; 3],
            mm as f64 / 1000.0,
            (pan as f64 * 0.01).to_radians(),
            (tilt as f64 * 0.01).to_radians(),
        );
        want.entry(run).or_default().push(p);
    }
    std::fs::write(d.join("runs.bin"), bytes).unwrap();
    let layout = "run:u16,distance:u16,pan:i16,tilt:i16";
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "runs.bin",
            "--layout",
            layout,
            "--rig",
            "rig.toml",
            "--split-by",
            "run",
            "-o",
            "r.ply",
        ],
        d,
    );
    assert!(ok, "{err}");
    for run in 1..=3u16 {
        let got = read_ply(&d.join(format!("r-{run}.ply")));
        let w = &want[&run];
        assert_eq!(got.len(), w.len());
        for (g, w) in got.iter().zip(w) {
            assert!((g["x"] - w[0]).abs() < 1e-5 && (g["y"] - w[1]).abs() < 1e-5);
        }
    }
    let (ok, _, err) = run_cli(
        &[
            "convert", "runs.bin", "--layout", layout, "--rig", "rig.toml", "--where", "run=2",
            "-o", "two.ply",
        ],
        d,
    );
    assert!(
        ok && err.contains("written 100") && err.contains("200 rows left out"),
        "{err}"
    );
    // --strict names the byte offset of the record, counting the records left out.
    std::fs::write(
        d.join("zero.bin"),
        [1u8, 0, 0, 0, 0, 0, 0, 0, 2, 0, 0, 0, 0, 0, 0, 0],
    )
    .unwrap();
    let (ok, _, err) = run_cli(
        &[
            "convert", "zero.bin", "--layout", layout, "--where", "run=2", "--strict", "-o",
            "z.ply",
        ],
        d,
    );
    assert!(
        !ok && err.contains("zero.bin: byte 8: the sample is invalid (no return)"),
        "{err}"
    );
}

fn las_1_2_reads_back_as_1_2() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("s.csv"),
        "pan,tilt,distance,strength\n0,0,2,100\n90,10,3,200\n",
    )
    .unwrap();
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "s.csv",
            "--las-version",
            "1.2",
            "--fields",
            "intensity,index",
            "-o",
            "s.las",
        ],
        d,
    );
    assert!(ok, "{err}");
    let mut reader = las::Reader::from_path(d.join("s.las")).unwrap();
    let header = reader.header().clone();
    assert_eq!(header.version(), las::Version::new(1, 2));
    assert_eq!(header.point_format().to_u8().unwrap(), 1);
    let points: Vec<las::Point> = reader.points().map(|p| p.unwrap()).collect();
    assert_eq!(points.len(), 2);
    assert!((points[0].x - 2.0).abs() < 1e-4 && points[1].intensity == 200);
    assert_eq!(points[1].gps_time, Some(1.0));
}

fn outputs_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("same.xyz"), "pan tilt distance\n0 0 1\n").unwrap();
    let before = std::fs::read(d.join("same.xyz")).unwrap();
    let (ok, _, err) = run_cli(&["convert", "same.xyz", "-o", "same.xyz"], d);
    assert!(!ok && err.contains("is an input of this run"), "{err}");
    assert_eq!(std::fs::read(d.join("same.xyz")).unwrap(), before);
    let (ok, _, err) = run_cli(&["convert", "same.xyz", "-o", "./same.xyz"], d);
    assert!(!ok && err.contains("is an input of this run"), "{err}");
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "same.xyz",
            "--fields",
            "range,range",
            "-o",
            "x.ply",
        ],
        d,
    );
    assert!(
        !ok && err.contains("the field 'range' is asked for twice"),
        "{err}"
    );
    let (ok, _, err) = run_cli(&["convert", "same.xyz", "--ascii", "-o", "x.las"], d);
    assert!(
        !ok && err.contains("the option 'ascii' does not apply to LAS"),
        "{err}"
    );
    for ext in ["tif", "jpg"] {
        std::fs::write(
            d.join("wall.bin"),
            bytemuck::cast_slice(&[2.0f32, 0.0, 0.0, 2.0, 1.0, 0.0]),
        )
        .unwrap();
        let (ok, _, err) = run_cli(&["range-image", "wall.bin", "-o", &format!("r.{ext}")], d);
        if ext == "tif" {
            assert!(ok, "{err}");
            let mut tif =
                tiff::decoder::Decoder::new(std::fs::File::open(d.join("r.tif")).unwrap()).unwrap();
            assert!(matches!(
                tif.read_image().unwrap(),
                tiff::decoder::DecodingResult::F32(_)
            ));
        } else {
            assert!(
                !ok && err.contains("unknown depth image extension 'jpg'"),
                "{err}"
            );
            assert!(!d.join("r.jpg").exists());
        }
    }
}

fn runs_that_write_nothing_say_so() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("empty.csv"), "").unwrap();
    std::fs::write(d.join("header.csv"), "pan,tilt,distance\n").unwrap();
    std::fs::write(d.join("far.csv"), "pan,tilt,distance\n0,0,100\n").unwrap();
    std::fs::write(d.join("near.toml"), "max_range = 10\n").unwrap();
    for (input, extra, why) in [
        ("empty.csv", vec![], "the input holds no sample"),
        ("header.csv", vec![], "the input holds no sample"),
        (
            "far.csv",
            vec!["--rig", "near.toml"],
            "every sample was dropped",
        ),
    ] {
        let mut args = vec!["convert", input, "-o", "o.ply"];
        args.extend(extra.iter().copied());
        let (ok, _, err) = run_cli(&args, d);
        assert!(
            ok && err.contains(&format!("warning: no points written: {why}")),
            "{input}: {err}"
        );
        args.push("--strict");
        let (ok, _, _) = run_cli(&args, d);
        assert!(!ok, "{input} --strict fails");
    }
}

fn ascii_and_organized_pcd() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A 4 × 3 raster, pan fastest, one sample with no return.
    let mut text = String::from("pan,tilt,distance\n");
    for tilt in [0, 5, 10] {
        for pan in [-10, -5, 0, 5] {
            let d = if (pan, tilt) == (0, 5) { 0 } else { 2 };
            text += &format!("{pan},{tilt},{d}\n");
        }
    }
    std::fs::write(d.join("grid.csv"), text).unwrap();
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "grid.csv",
            "--keep-invalid",
            "--ascii",
            "-o",
            "g.pcd",
        ],
        d,
    );
    assert!(ok, "{err}");
    assert!(err.contains("organized as 4 points a row, 3 rows"), "{err}");
    let pcd = std::fs::read_to_string(d.join("g.pcd")).unwrap();
    assert!(
        pcd.contains("WIDTH 4 ") && pcd.contains("HEIGHT 3 ") && pcd.contains("DATA ascii"),
        "{pcd}"
    );
    let reader = pcd_rs::DynReader::open(d.join("g.pcd")).unwrap();
    let points: Vec<pcd_rs::DynRecord> = reader.collect::<Result<_, _>>().unwrap();
    assert_eq!(points.len(), 12);
    // --grid must hold every point.
    let (ok, _, err) = run_cli(&["convert", "grid.csv", "--grid", "5x2", "-o", "g.pcd"], d);
    assert!(
        !ok && err.contains("a grid of 5x2 does not hold the 11 points written"),
        "{err}"
    );
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "grid.csv",
            "--keep-invalid",
            "--grid",
            "6x2",
            "-o",
            "g.pcd",
        ],
        d,
    );
    assert!(ok && err.contains("6 points a row, 2 rows"), "{err}");
}

fn las_intensity_clamping_is_counted() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("i.csv"),
        "pan,tilt,distance,intensity\n0,0,1,70000\n0,0,1,-3\n0,0,1,12.5\n0,0,1,9\n",
    )
    .unwrap();
    let (ok, _, err) = run_cli(&["convert", "i.csv", "-o", "i.las"], d);
    assert!(
        ok && err.contains("3 intensities clamped to LAS's 0..65535"),
        "{err}"
    );
}

fn a_read_only_destination_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("s.csv"), "pan,tilt,distance\n0,0,1\n").unwrap();
    let ro = d.join("ro");
    std::fs::create_dir(&ro).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
    // Root writes anyway; as root the check is that nothing goes wrong.
    let (ok, _, err) = run_cli_env(&["convert", "s.csv", "-o", "ro/x.ply"], d, &[]);
    if !ok {
        assert!(
            err.contains("ro/x.ply") && !err.contains(".partial"),
            "{err}"
        );
    }
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o755)).unwrap();
}

/// Two stations, each with its rig's pose up to a kilometre out, into one cloud whose points
/// match the independent f64 eq. 5 and pose within the stated bound, with a station field.
fn stations_with_poses_merge_into_one_cloud(backend: &'static str) {
    let (mut rng, seed) = rng("stations");
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut want = Vec::new();
    for station in 0..2 {
        let pose = common::random_pose(&mut rng, 1000.0);
        std::fs::write(
            d.join(format!("s{station}.toml")),
            format!(
                "pan_translation = {P:?}\ntilt_translation = {T:?}\n[pose]\nposition = {:?}\n\
                 yaw = {}\npitch = {}\nroll = {}\n",
                pose.position, pose.yaw, pose.pitch, pose.roll
            ),
        )
        .unwrap();
        let mut csv = String::from("pan,tilt,distance\n");
        for _ in 0..2000 {
            let (pan, tilt, m) = (
                rng.random_range(-180.0..180.0f64),
                rng.random_range(-60.0..80.0f64),
                rng.random_range(0.2..60.0f64),
            );
            let (pan, tilt, m): (f64, f64, f64) = (
                format!("{pan:.3}").parse().unwrap(),
                format!("{tilt:.3}").parse().unwrap(),
                format!("{m:.4}").parse().unwrap(),
            );
            csv += &format!("{pan},{tilt},{m}\n");
            let x = eq5(P, T, m, pan.to_radians(), tilt.to_radians());
            let dist = pose.position.iter().map(|v| v * v).sum::<f64>().sqrt();
            want.push((posed(&pose, x), m, dist, station));
        }
        std::fs::write(d.join(format!("s{station}.csv")), csv).unwrap();
    }
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "s0.csv",
            "s1.csv",
            "--rig",
            "s0.toml",
            "--rig",
            "s1.toml",
            "--fields",
            "station",
            "-o",
            "site.ply",
            "--backend",
            backend,
        ],
        d,
    );
    assert!(ok, "{err}");
    let got = read_ply(&d.join("site.ply"));
    assert_eq!(got.len(), want.len());
    let mut worst = 0.0f64;
    for (i, (g, (w, m, dist, station))) in got.iter().zip(&want).enumerate() {
        let err =
            ((g["x"] - w[0]).powi(2) + (g["y"] - w[1]).powi(2) + (g["z"] - w[2]).powi(2)).sqrt();
        let bound = station_promise(*m, *dist);
        assert!(
            err <= bound,
            "PANTILT_SEED={seed} {backend}: point {i}: error {err:e} m > {bound:e} m"
        );
        worst = worst.max(err / bound);
        assert_eq!(g["station"], *station as f64);
    }
    common::note(&format!(
        "stations on {backend}: worst error {worst:.3} of the promise"
    ));
    // One rig for both inputs also works; a count that is neither is an error.
    let (ok, _, err) = run_cli(
        &[
            "convert", "s0.csv", "s1.csv", "s0.csv", "--rig", "s0.toml", "--rig", "s1.toml", "-o",
            "x.ply",
        ],
        d,
    );
    assert!(
        !ok && err.contains("--rig: 2 rig files for 3 scans"),
        "{err}"
    );
}

/// The README's promise for a station's points: 2e-5 m + 5e-7 · d for the scanner's own
/// frame, plus the rounding of a world position of `dist` metres in f32 (2.4e-7 · dist).
fn station_promise(d: f64, dist: f64) -> f64 {
    promise(d) + 2.4e-7 * dist
}

/// Damage as a serial link does it, at random places after each line's first field (an id
/// kept intact): characters dropped, doubled or replaced, fields run together. Whatever each
/// damaged line becomes (a bad line, or a different sample), every other line's point is the
/// one the clean log gives, bit for bit.
fn a_corrupted_line_never_changes_another_lines_point() {
    let (mut rng, seed) = rng("corruption");
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let n = 3000;
    let mut lines = vec!["strength,pan,tilt,distance".to_owned()];
    for id in 0..n {
        lines.push(format!(
            "{id},{:.2},{:.2},{:.3}",
            rng.random_range(-180.0..180.0f64),
            rng.random_range(-60.0..60.0f64),
            rng.random_range(0.2..30.0f64)
        ));
    }
    let clean = format!("{}\n", lines.join("\n"));
    let mut damaged = lines.clone();
    let mut hit = std::collections::HashSet::new();
    for _ in 0..300 {
        let id = rng.random_range(0..n);
        let line = &mut damaged[id + 1];
        let keep = line.find(',').unwrap() + 1;
        if line.len() <= keep + 1 {
            continue;
        }
        let at = rng.random_range(keep..line.len());
        let mut bytes = line.clone().into_bytes();
        match rng.random_range(0..4) {
            0 => {
                bytes.remove(at);
            }
            1 => bytes.insert(at, bytes[at]),
            2 => bytes[at] = b"x-.,;5"[rng.random_range(0..6)],
            _ => {
                let end = (at + 4).min(bytes.len());
                bytes.drain(at..end);
            }
        }
        *line = String::from_utf8(bytes).unwrap();
        hit.insert(id);
    }
    std::fs::write(d.join("clean.csv"), clean).unwrap();
    std::fs::write(d.join("damaged.csv"), format!("{}\n", damaged.join("\n"))).unwrap();
    for name in ["clean", "damaged"] {
        let (ok, _, err) = run_cli(
            &[
                "convert",
                &format!("{name}.csv"),
                "--on-bad-line",
                "skip",
                "-o",
                &format!("{name}.ply"),
            ],
            d,
        );
        assert!(ok, "{name}: {err}");
    }
    let by_id = |name: &str| -> HashMap<u64, Vec<[u32; 3]>> {
        let mut m: HashMap<u64, Vec<[u32; 3]>> = HashMap::new();
        for v in read_ply(&d.join(format!("{name}.ply"))) {
            let bits = [v["x"], v["y"], v["z"]].map(|c| (c as f32).to_bits());
            m.entry(v["intensity"] as u64).or_default().push(bits);
        }
        m
    };
    let (clean, damaged) = (by_id("clean"), by_id("damaged"));
    assert_eq!(clean.len(), n);
    let mut checked = 0;
    for id in 0..n as u64 {
        if hit.contains(&(id as usize)) {
            assert!(
                damaged.get(&id).is_none_or(|v| v.len() == 1),
                "PANTILT_SEED={seed}"
            );
            continue;
        }
        assert_eq!(
            damaged.get(&id),
            clean.get(&id),
            "PANTILT_SEED={seed}: line of id {id}"
        );
        checked += 1;
    }
    assert!(
        checked > n - 310 && hit.len() > 200,
        "{checked} lines checked, {} hit",
        hit.len()
    );
}
