//! Helpers shared by the integration tests: the harness (GPU tests reported as ignored where
//! no adapter exists, failures that name their random seed), seeded random inputs, the GPU,
//! and tolerances derived from f32 rounding.
#![allow(dead_code)]

use std::cell::RefCell;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Arc, OnceLock};

pub use libtest_mimic::Trial;
use libtest_mimic::{Arguments, Failed};
use pantilt::{AngleUnit, DistanceUnit, Gpu, GpuOptions, Rig, Sample, Sweep, SweepTracker};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// f32's unit roundoff, 2^-24.
pub const U: f64 = 1.0 / 16_777_216.0;

thread_local! {
    /// The seeds the running test drew, for its failure message.
    static SEEDS: RefCell<Vec<(String, u64)>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f`; on a panic, fails with its message and the seeds it drew.
fn guarded(f: impl FnOnce()) -> Result<(), Failed> {
    SEEDS.with(|s| s.borrow_mut().clear());
    let result = catch_unwind(AssertUnwindSafe(f));
    let seeds = SEEDS.with(|s| s.take());
    result.map_err(|panic| {
        let msg = panic
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "panicked".into());
        let replay: Vec<String> = seeds
            .iter()
            .map(|(what, seed)| format!("{what}: PANTILT_SEED={seed}"))
            .collect();
        if replay.is_empty() {
            Failed::from(msg)
        } else {
            Failed::from(format!("{msg}\n(replay with {})", replay.join(", ")))
        }
    })
}

/// A test's full name: the file that declares it, then its own (`register::corridor`), so
/// that one file's tests can be chosen by a filter and names need be unique only in a file.
#[track_caller]
fn named(name: &str) -> String {
    let file = std::panic::Location::caller().file();
    let stem = std::path::Path::new(file)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("tests");
    format!("{stem}::{name}")
}

/// A test that needs no GPU.
#[track_caller]
pub fn cpu(name: &str, f: fn()) -> Trial {
    Trial::test(named(name), move || guarded(f))
}

/// A test that needs a GPU adapter: reported as ignored where there is none, unless
/// `PANTILT_REQUIRE_GPU=1` (CI), where it runs and fails.
#[track_caller]
pub fn gpu_test(name: &str, f: fn()) -> Trial {
    Trial::test(named(name), move || guarded(f)).with_ignored_flag(!gpu_runs())
}

/// A test run once per backend, `name [cpu]` and `name [gpu]`; the GPU one as [`gpu_test`].
#[track_caller]
pub fn both(name: &str, f: fn(&'static str)) -> Vec<Trial> {
    let name = named(name);
    vec![
        Trial::test(format!("{name} [cpu]"), move || guarded(|| f("cpu"))),
        Trial::test(format!("{name} [gpu]"), move || guarded(|| f("gpu")))
            .with_ignored_flag(!gpu_runs()),
    ]
}

/// A test that the default run skips (`--ignored` runs it), such as bounded fuzzing.
#[track_caller]
pub fn ignored(name: &str, f: fn()) -> Trial {
    Trial::test(named(name), move || guarded(f)).with_ignored_flag(true)
}

/// The harness: runs the trials as `cargo test` runs tests (filters, `--ignored`,
/// `--test-threads`), and exits with its status.
pub fn main(trials: Vec<Trial>) {
    libtest_mimic::run(&Arguments::from_args(), trials).exit();
}

/// Whether GPU tests run: an adapter exists, or CI requires one (and they then fail).
fn gpu_runs() -> bool {
    required() || gpu_context().is_ok()
}

fn required() -> bool {
    std::env::var("PANTILT_REQUIRE_GPU").is_ok_and(|v| v == "1")
}

fn gpu_context() -> &'static Result<Arc<Gpu>, String> {
    static GPU: OnceLock<Result<Arc<Gpu>, String>> = OnceLock::new();
    GPU.get_or_init(|| {
        Gpu::new(&GpuOptions::default())
            .map(Arc::new)
            .map_err(|e| e.chain())
    })
}

/// A fresh seed per run (or `PANTILT_SEED`), named in the test's failure message so that a
/// failure can be replayed.
pub fn rng(test: &str) -> (StdRng, u64) {
    let seed = std::env::var("PANTILT_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos() as u64
        });
    SEEDS.with(|s| s.borrow_mut().push((test.to_owned(), seed)));
    (StdRng::seed_from_u64(seed), seed)
}

/// The GPU of GPU tests (see [`gpu_test`]); a missing adapter fails the test.
pub fn gpu() -> Arc<Gpu> {
    match gpu_context() {
        Ok(g) => g.clone(),
        Err(e) => panic!("no GPU adapter for a GPU test: {e}"),
    }
}

/// The test GPU opened a second time without mapped storage buffers, so that transfers go
/// through staging copies as on a discrete GPU.
pub fn gpu_staging() -> Arc<Gpu> {
    gpu();
    static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| {
        let opts = GpuOptions {
            mapped_buffers: false,
            ..GpuOptions::default()
        };
        Arc::new(Gpu::open(&Gpu::adapter(&opts).unwrap(), &opts).unwrap())
    })
    .clone()
}

/// Prints a figure worth seeing (the worst error against its bound, ...) when
/// `PANTILT_TEST_VERBOSE=1`, so that a plain test run stays quiet.
pub fn note(line: &str) {
    if std::env::var("PANTILT_TEST_VERBOSE").is_ok_and(|v| v == "1") {
        eprintln!("{line}");
    }
}

/// A random rig with all six translation terms non-zero (up to 0.2 m), either angle unit and
/// any distance unit; scales of ±1 and offsets when `calibrated`.
pub fn random_rig(rng: &mut StdRng, calibrated: bool) -> Rig {
    let mut t = || [0; 3].map(|_| rng.random_range(-0.2..0.2));
    let (p, tt) = (t(), t());
    let mut rig = Rig {
        pan_translation: p,
        tilt_translation: tt,
        angle_unit: Some(if rng.random_bool(0.5) {
            AngleUnit::Deg
        } else {
            AngleUnit::Rad
        }),
        distance_unit: Some(
            [DistanceUnit::M, DistanceUnit::Cm, DistanceUnit::Mm][rng.random_range(0..3)],
        ),
        ..Rig::default()
    };
    if calibrated {
        let turn = 4.0 * rig.angle_unit().quarter_turn();
        rig.pan_scale = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        rig.tilt_scale = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        rig.pan_offset = rng.random_range(-turn..turn);
        rig.tilt_offset = rng.random_range(-turn / 4.0..turn / 4.0);
        rig.distance_offset = rng.random_range(-0.05..0.05);
    }
    rig
}

/// Gives `rig`'s servos a random backlash of up to 2° each (one of them, now and then, none).
pub fn with_backlash(rng: &mut rand::rngs::StdRng, rig: &mut Rig) {
    let most = 2f64.to_radians() / rig.angle_unit().to_rad();
    let mut b = || {
        if rng.random_bool(0.2) {
            0.0
        } else {
            rng.random_range(0.0..most)
        }
    };
    (rig.pan_backlash, rig.tilt_backlash) = (b(), b());
}

/// The sweeps of a capture, where its rig has backlash (the readers' and the backend's).
pub fn sweeps(rig: &Rig, samples: &[Sample]) -> Option<Vec<Sweep>> {
    rig.has_backlash().then(|| SweepTracker::of(samples))
}

/// Random raw samples for `rig`: distances from 1 cm to 100 m (in the rig's unit), angles
/// mostly within a turn, a quarter of them far outside ±π (up to ±1e4 rad).
pub fn random_samples(rng: &mut StdRng, rig: &Rig, n: usize) -> Vec<Sample> {
    let unit = rig.angle_unit().to_rad();
    let half_turn = std::f64::consts::PI / unit;
    let far = 1.0e4 / unit;
    (0..n)
        .map(|_| {
            let d_m: f64 = 10f64.powf(rng.random_range(-2.0..2.0));
            let angle = |rng: &mut StdRng| {
                if rng.random_bool(0.25) {
                    rng.random_range(-far..far)
                } else {
                    rng.random_range(-half_turn..half_turn)
                }
            };
            let (a, b) = (angle(rng), angle(rng));
            Sample::new(
                (d_m / rig.distance_unit().to_m()) as f32,
                a as f32,
                b as f32,
            )
        })
        .collect()
}

/// A random station pose: any yaw, pitch and roll, and a position up to `reach` metres away.
pub fn random_pose(rng: &mut StdRng, reach: f64) -> pantilt::Pose {
    let mut c = || rng.random_range(-reach..reach);
    pantilt::Pose {
        position: [c(), c(), c()],
        yaw: rng.random_range(-180.0..180.0),
        pitch: rng.random_range(-90.0..90.0),
        roll: rng.random_range(-180.0..180.0),
    }
}

/// An independent f64 world point: `Rz(yaw)·Ry(pitch)·Rx(roll)·x + position` written out with
/// plain arrays, in the senses of the scanner's own pan (about z) and tilt (about y).
pub fn posed(pose: &pantilt::Pose, x: [f64; 3]) -> [f64; 3] {
    let (sy, cy) = pose.yaw.to_radians().sin_cos();
    let (sp, cp) = pose.pitch.to_radians().sin_cos();
    let (sr, cr) = pose.roll.to_radians().sin_cos();
    let rz = [[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]];
    let ry = [[cp, 0.0, -sp], [0.0, 1.0, 0.0], [sp, 0.0, cp]];
    let rx = [[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]];
    let apply = |m: [[f64; 3]; 3], v: [f64; 3]| {
        [0, 1, 2].map(|r| m[r][0] * v[0] + m[r][1] * v[1] + m[r][2] * v[2])
    };
    let v = apply(rz, apply(ry, apply(rx, x)));
    [0, 1, 2].map(|i| v[i] + pose.position[i])
}

/// The bound in metres on an f32 kernel's error for one sample, against the f64 reference.
///
/// Each coordinate is a short sum of terms no larger than `R = |d| + |t| + |p|`: the cos and
/// sin from the polynomial are within 3 ulp (2^-24 relative units) of the truth, the distance
/// conversion and the five products and sums each round once, and the f32 copies of `t`, `p`
/// and the offsets round once — 16 u·R covers them with margin. A scaled angle (scale ≠ ±1)
/// adds the rounding of `scale·raw`, u·|scale·raw| radians, times `d`. A pose adds, for each
/// of the three world coordinates, the rounding of the f32 rotation's nine entries and of its
/// products and sums (terms up to `|X'| ≤ R`) and of the position (`|position|`): 16 u·R +
/// 4 u·|position| more covers them.
pub fn tolerance(rig: &Rig, s: &Sample) -> f64 {
    let d = (s.distance as f64 * rig.distance_unit().to_m()).abs() + rig.distance_offset.abs();
    let r = d
        + glam::DVec3::from(rig.tilt_translation).length()
        + glam::DVec3::from(rig.pan_translation).length();
    let scaled = |scale: f64, raw: f32| {
        if scale.abs() == 1.0 {
            0.0
        } else {
            (scale * raw as f64).abs() * rig.angle_unit().to_rad()
        }
    };
    let pose = if rig.pose.is_identity() {
        0.0
    } else {
        16.0 * U * r + 4.0 * U * glam::DVec3::from(rig.pose.position).length()
    };
    16.0 * U * r + U * d * (scaled(rig.pan_scale, s.pan) + scaled(rig.tilt_scale, s.tilt)) + pose
}

/// An independent f64 implementation of seed eq. 5 — plain 4×4 arrays, nothing from pantilt:
/// `M_pan(α) · M_tilt(β) · [d 0 0 1]ᵀ` with `p` and `t`, α and β in radians, d in metres.
pub fn eq5(p: [f64; 3], t: [f64; 3], d: f64, alpha: f64, beta: f64) -> [f64; 3] {
    let (sa, ca) = alpha.sin_cos();
    let (sb, cb) = beta.sin_cos();
    let pan = [
        [ca, -sa, 0.0, p[0]],
        [sa, ca, 0.0, p[1]],
        [0.0, 0.0, 1.0, p[2]],
        [0.0, 0.0, 0.0, 1.0],
    ];
    let tilt = [
        [cb, 0.0, -sb, t[0]],
        [0.0, 1.0, 0.0, t[1]],
        [sb, 0.0, cb, t[2]],
        [0.0, 0.0, 0.0, 1.0],
    ];
    let mut m = [[0.0; 4]; 4];
    for r in 0..4 {
        for c in 0..4 {
            m[r][c] = (0..4).map(|k| pan[r][k] * tilt[k][c]).sum();
        }
    }
    let x = [d, 0.0, 0.0, 1.0];
    let row = |r: usize| (0..4).map(|k| m[r][k] * x[k]).sum::<f64>();
    [row(0), row(1), row(2)]
}

/// The product's accuracy promise for a converted point: 2e-5 m + 5e-7 · d.
pub fn promise(d: f64) -> f64 {
    2e-5 + 5e-7 * d.abs()
}

/// Runs the `pantilt` binary; returns (success, stdout, stderr).
pub fn run_cli(args: &[&str], dir: &std::path::Path) -> (bool, String, String) {
    run_cli_env(args, dir, &[])
}

/// [`run_cli`] with environment variables set.
pub fn run_cli_env(
    args: &[&str],
    dir: &std::path::Path,
    env: &[(&str, &str)],
) -> (bool, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_pantilt"))
        .args(args)
        .envs(env.iter().copied())
        .current_dir(dir)
        .output()
        .expect("the pantilt binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The error and its causes, as the command line prints them.
pub fn chain(e: &pantilt::Error) -> String {
    e.chain()
}

/// Reads a PLY's vertices with ply-rs-bw, an independent reader: x, y, z and every other
/// scalar property by name.
pub fn read_ply(path: &std::path::Path) -> Vec<std::collections::HashMap<String, f64>> {
    use ply_rs_bw::ply::Property;
    let mut f = std::fs::File::open(path).unwrap();
    let parser = ply_rs_bw::parser::Parser::<ply_rs_bw::ply::DefaultElement>::new();
    let ply = parser.read_ply(&mut f).expect("ply-rs-bw reads the file");
    ply.payload
        .get("vertex")
        .map(|v| {
            v.iter()
                .map(|e| {
                    e.iter()
                        .map(|(k, p)| {
                            let v = match p {
                                Property::Float(x) => *x as f64,
                                Property::Double(x) => *x,
                                Property::UInt(x) => *x as f64,
                                Property::Int(x) => *x as f64,
                                other => panic!("unexpected property {other:?}"),
                            };
                            (k.clone(), v)
                        })
                        .collect()
                })
                .collect()
        })
        .unwrap_or_default()
}

/// Each point of `got` (x, y, z), of a rig without brackets, within the f32 kernel's bound of
/// eq. 5 at (pan°, tilt°, d m) (16 u·d, [`tolerance`]), plus the angle's own rounding to f32
/// (u·|angle| rad times d) and the PLY's f32 rounding (u·d).
pub fn near_reference(got: &[[f64; 3]], want: &[(f64, f64, f64)], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: points");
    for (i, (g, &(p, t, d))) in got.iter().zip(want).enumerate() {
        let w = eq5([0.0; 3], [0.0; 3], d, p.to_radians(), t.to_radians());
        let e = (0..3).map(|k| (g[k] - w[k]).powi(2)).sum::<f64>().sqrt();
        let angles = (p.abs() + t.abs()).to_radians();
        let bound = U * d * (17.0 + angles);
        assert!(
            e <= bound,
            "{what}: sample {i} at pan {p}, tilt {t}: {g:?} vs {w:?}, {e:e} m"
        );
    }
}

/// The points of `dir/out.ply`.
pub fn ply_points(dir: &std::path::Path) -> Vec<[f64; 3]> {
    read_ply(&dir.join("out.ply"))
        .iter()
        .map(|v| [v["x"], v["y"], v["z"]])
        .collect()
}
