//! The command line end to end, in a temporary folder: `convert` of CSV scans (degrees,
//! centimetres) and raw scans (radians) against an independent f64 eq. 5, on every backend.

mod common;

use common::{eq5, pantilt, promise, read_ply, rng};
use rand::Rng;

fn main() {
    let mut trials = vec![
        common::cpu(
            "demo_runs_and_says_what_it_wrote",
            demo_runs_and_says_what_it_wrote,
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
    trials.extend(common::both(
        "convert_csv_in_degrees_and_centimetres",
        convert_csv_in_degrees_and_centimetres,
    ));
    trials.extend(common::both(
        "convert_raw_in_radians",
        convert_raw_in_radians,
    ));
    common::main(trials);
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
    let (ok, _, err) = pantilt(&["convert", "s.csv", "--rig", "bad.toml", "-o", "s.ply"], d);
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
    let (ok, _, err) = pantilt(&args, dir);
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
    let (ok, out, err) = pantilt(&["demo", "--backend", "cpu"], dir.path());
    assert!(ok, "{err}");
    let cloud = dir.path().join("pantilt-demo/scan.ply");
    assert!(out.contains("pantilt-demo/scan.ply"), "{out}");
    let points = read_ply(&cloud);
    assert_eq!(points.len(), 1440 * 481);
    // Every point lies on the room's walls or the box: within the room, to f32 rounding.
    for p in &points {
        assert!(p["x"] >= -3.0001 && p["x"] <= 4.0001 && p["z"] >= -1.0001 && p["z"] <= 1.5001);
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
