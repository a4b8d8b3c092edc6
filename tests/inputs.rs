//! The inputs real rigs produce: text in every separator, with or without a header, raw
//! records of several layouts, standard input, and chunk boundaries anywhere.

use crate::common;

use std::io::Write;
use std::process::{Command, Stdio};

use crate::common::{eq5, read_ply, run_cli};

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    let mut trials = vec![
        common::cpu(
            "text_in_every_separator_with_comments_and_blank_lines",
            text_in_every_separator_with_comments_and_blank_lines,
        ),
        common::cpu(
            "text_without_a_header_takes_columns",
            text_without_a_header_takes_columns,
        ),
        common::cpu(
            "header_names_with_units_and_aliases",
            header_names_with_units_and_aliases,
        ),
        common::cpu(
            "standard_input_and_any_chunk_size_give_the_same_cloud",
            standard_input_and_any_chunk_size_give_the_same_cloud,
        ),
    ];
    trials.extend(common::both(
        "raw_layouts_decode_with_the_rig_scales",
        raw_layouts_decode_with_the_rig_scales,
    ));
    trials
}

/// Converts `input` (a file in `dir`) with `args` and returns the PLY's points.
fn points(dir: &std::path::Path, input: &str, args: &[&str]) -> Vec<[f64; 3]> {
    points_on("cpu", &[], dir, input, args)
}

/// [`points`] on the backend `backend`, with the environment `env`.
fn points_on(
    backend: &str,
    env: &[(&str, &str)],
    dir: &std::path::Path,
    input: &str,
    args: &[&str],
) -> Vec<[f64; 3]> {
    let mut all = vec!["convert", input, "-o", "out.ply", "--backend", backend];
    all.extend_from_slice(args);
    let (ok, _, err) = common::run_cli_env(&all, dir, env);
    assert!(ok, "{input} {args:?}: {err}");
    read_ply(&dir.join("out.ply"))
        .iter()
        .map(|v| [v["x"], v["y"], v["z"]])
        .collect()
}

fn near(got: &[[f64; 3]], want: &[[f64; 3]]) {
    assert_eq!(got.len(), want.len());
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let e = (0..3).map(|k| (g[k] - w[k]).powi(2)).sum::<f64>().sqrt();
        assert!(e < 2e-5, "point {i}: {g:?} vs {w:?}");
    }
}

/// Samples (pan°, tilt°, d m) and their points on the default rig.
const SAMPLES: [(f64, f64, f64); 4] = [
    (0.0, 0.0, 1.0),
    (90.0, 0.0, 2.0),
    (-45.0, 30.0, 3.5),
    (170.0, -60.0, 0.25),
];

fn want() -> Vec<[f64; 3]> {
    SAMPLES
        .iter()
        .map(|&(p, t, d)| eq5([0.0; 3], [0.0; 3], d, p.to_radians(), t.to_radians()))
        .collect()
}

fn text_in_every_separator_with_comments_and_blank_lines() {
    let dir = tempfile::tempdir().unwrap();
    for (name, sep) in [
        ("c.csv", ","),
        ("t.tsv", "\t"),
        ("s.txt", " "),
        ("m.csv", ";"),
    ] {
        let mut text = format!("# scan from a TFMini\n\ndistance{sep}pan{sep}tilt\n");
        for (i, (p, t, d)) in SAMPLES.iter().enumerate() {
            text += &format!("{d}{sep}{p}{sep}{t}");
            text += if i == 1 {
                "   # a comment after the values\r\n"
            } else {
                "\n"
            };
            text += "\n";
        }
        std::fs::write(dir.path().join(name), text).unwrap();
        near(&points(dir.path(), name, &[]), &want());
    }
}

fn text_without_a_header_takes_columns() {
    let dir = tempfile::tempdir().unwrap();
    let mut text = String::new();
    for (p, t, d) in SAMPLES {
        text += &format!("{} {p} {t} {d} 17\n", 1234);
    }
    std::fs::write(dir.path().join("serial.txt"), &text).unwrap();
    let got = points(
        dir.path(),
        "serial.txt",
        &["--columns", "millis,pan,tilt,distance,strength"],
    );
    near(&got, &want());
    // Without --columns, the error says what to do.
    let (ok, _, err) = run_cli(&["convert", "serial.txt", "-o", "x.ply"], dir.path());
    assert!(
        !ok && err.contains("serial.txt:1") && err.contains("--columns"),
        "{err}"
    );
}

fn header_names_with_units_and_aliases() {
    let dir = tempfile::tempdir().unwrap();
    let mut text = String::from("\"Range (m)\",Alpha[deg],Beta[deg]\n");
    for (p, t, d) in SAMPLES {
        text += &format!("{d},{p},{t}\n");
    }
    std::fs::write(dir.path().join("a.csv"), text).unwrap();
    near(&points(dir.path(), "a.csv", &[]), &want());
}

fn raw_layouts_decode_with_the_rig_scales(backend: &'static str) {
    let dir = tempfile::tempdir().unwrap();
    // A hobby rig: u16 distance in mm, i16 servo steps of 0.1°, pan reversed, a u8 flag.
    std::fs::write(
        dir.path().join("rig.toml"),
        "distance_unit = \"mm\"\npan_scale = -0.1\ntilt_scale = 0.1\n",
    )
    .unwrap();
    let mut bytes = Vec::new();
    for (p, t, d) in SAMPLES {
        bytes.extend_from_slice(&((d * 1000.0).round() as u16).to_le_bytes());
        bytes.extend_from_slice(&((-p * 10.0).round() as i16).to_le_bytes());
        bytes.extend_from_slice(&((t * 10.0).round() as i16).to_le_bytes());
        bytes.push(1);
    }
    std::fs::write(dir.path().join("servo.bin"), &bytes).unwrap();
    // On a GPU without mapped buffers (as a discrete one) the shader decodes these 7-byte
    // records itself; with them, the reader's samples are uploaded.
    let mut runs = vec![vec![]];
    if backend == "gpu" {
        runs.push(vec![("PANTILT_NO_MAPPED_BUFFERS", "1")]);
    }
    for env in runs {
        let got = points_on(
            backend,
            &env,
            dir.path(),
            "servo.bin",
            &[
                "--rig",
                "rig.toml",
                "--layout",
                "distance:u16,pan:i16,tilt:i16,skip:u8",
            ],
        );
        near(&got, &want());
    }

    // f64 records with an intensity field.
    let mut bytes = Vec::new();
    for (p, t, d) in SAMPLES {
        for v in [d, p, t, 42.0] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    std::fs::write(dir.path().join("f64.bin"), &bytes).unwrap();
    near(
        &points_on(backend, &[], dir.path(), "f64.bin", &["--layout", "f64i"]),
        &want(),
    );
    let v = read_ply(&dir.path().join("out.ply"));
    assert!(v.iter().all(|p| p["intensity"] == 42.0));
}

fn standard_input_and_any_chunk_size_give_the_same_cloud() {
    let dir = tempfile::tempdir().unwrap();
    let mut text = String::from("pan,tilt,distance\n");
    for i in 0..1000 {
        text += &format!(
            "{},{},{}\n",
            (i % 360) as f64 - 180.0,
            (i % 90) as f64 - 45.0,
            1.0 + i as f64 * 0.01
        );
    }
    std::fs::write(dir.path().join("s.csv"), &text).unwrap();
    let whole = points(dir.path(), "s.csv", &[]);
    for chunk in ["1", "7", "999", "4096"] {
        assert_eq!(
            points(dir.path(), "s.csv", &["--chunk", chunk]),
            whole,
            "--chunk {chunk}"
        );
    }
    let mut child = Command::new(env!("CARGO_BIN_EXE_pantilt"))
        .args(["convert", "-", "-o", "stdin.ply", "--chunk", "13"])
        .current_dir(dir.path())
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(text.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let got: Vec<[f64; 3]> = read_ply(&dir.path().join("stdin.ply"))
        .iter()
        .map(|v| [v["x"], v["y"], v["z"]])
        .collect();
    assert_eq!(got, whole);
}
