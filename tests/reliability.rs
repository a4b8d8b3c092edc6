//! Promises kept under stress: every sample counted on every backend whatever the chunking,
//! failed writes and signals leave no partial file, concurrent runs, extreme numbers, and a
//! lost GPU device.

mod common;

use std::io::{Read, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Arc;

use common::{gpu, pantilt, random_samples, read_ply, rng, tolerance};
use pantilt::cpu::{fast, reference};
use pantilt::gpu::{Gpu, GpuTransform};
use pantilt::io::atomic::{AtomicOutput, FailAfter};
use pantilt::io::{self, InputOptions, OutputOptions};
use pantilt::pipeline::{self, Options};
use pantilt::{Backend, BackendKind, Point, Rig, Sample};
use rand::Rng;

/// Hands out its bytes a few at a time, so chunk and buffer edges fall inside records and
/// inside text lines.
struct Trickle {
    bytes: Vec<u8>,
    at: usize,
    step: usize,
}

impl Read for Trickle {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.step = self.step % 7 + 1;
        let n = self.step.min(buf.len()).min(self.bytes.len() - self.at);
        buf[..n].copy_from_slice(&self.bytes[self.at..self.at + n]);
        self.at += n;
        Ok(n)
    }
}

fn backends() -> Vec<BackendKind> {
    let mut b = vec![BackendKind::Cpu];
    if gpu().is_some() {
        b.push(BackendKind::Gpu);
    }
    b
}

/// A scan with invalid samples of every kind mixed in.
fn mixed_scan(rng: &mut rand::rngs::StdRng, n: usize) -> Vec<Sample> {
    let rig = Rig::default();
    let mut s = random_samples(rng, &rig, n);
    for x in s.iter_mut() {
        match rng.random_range(0..20) {
            0 => x.distance = 0.0,
            1 => x.distance = -0.0,
            2 => x.pan = f32::NAN,
            3 => x.tilt = f32::NEG_INFINITY,
            4 => x.distance = 80.0, // beyond max_range below
            _ => {}
        }
    }
    s
}

fn convert_bytes(
    bytes: Vec<u8>,
    name: &str,
    kind: BackendKind,
    chunk: usize,
    out: &Path,
) -> pipeline::Counts {
    let rig = Rig {
        max_range: 60.0,
        ..Rig::default()
    };
    let input = io::input(Box::new(Trickle {
        bytes,
        at: 0,
        step: 0,
    }));
    let source = io::source_from(input, Path::new(name), &InputOptions::default()).unwrap();
    let sink = io::open_sink(out, &OutputOptions::default()).unwrap();
    let mut backend = Backend::new(kind).unwrap();
    let opts = Options {
        chunk,
        ..Options::default()
    };
    pipeline::convert(source, &rig, &mut backend, sink, &opts, &mut |_, _| {}).unwrap()
}

#[test]
fn every_sample_is_counted_whatever_the_chunking_and_backend() {
    let (mut rng, seed) = rng("conservation");
    let samples = mixed_scan(&mut rng, 5000);
    let raw: Vec<u8> = bytemuck::cast_slice(&samples).to_vec();
    let mut text = String::from("distance,pan,tilt\n");
    for s in &samples {
        text += &format!("{},{},{}\n", s.distance, s.pan, s.tilt);
    }
    let rig = Rig {
        max_range: 60.0,
        ..Rig::default()
    };
    let expect_written = samples.iter().filter(|s| rig.classify(s).is_none()).count() as u64;
    let dir = tempfile::tempdir().unwrap();
    let mut first: Option<Vec<_>> = None;
    for kind in backends() {
        for chunk in [1, 7, 256, 4999, 100_000] {
            for (name, bytes) in [("s.bin", raw.clone()), ("s.csv", text.clone().into_bytes())] {
                let out = dir.path().join("out.ply");
                let c = convert_bytes(bytes, name, kind, chunk, &out);
                let what = format!("PANTILT_SEED={seed} {kind:?} chunk {chunk} {name}");
                assert_eq!(c.read, samples.len() as u64, "{what}");
                assert_eq!(c.read, c.written + c.dropped(), "{what}: {c}");
                assert_eq!(c.written, expect_written, "{what}");
                let pts: Vec<_> = read_ply(&out)
                    .iter()
                    .map(|v| [v["x"], v["y"], v["z"]])
                    .collect();
                assert_eq!(pts.len() as u64, c.written);
                match &first {
                    None => first = Some(pts),
                    Some(f) => {
                        for (a, b) in f.iter().zip(&pts) {
                            let d = (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max);
                            assert!(d < 2e-5 + 5e-7 * a[0].abs().max(a[1].abs()), "{what}");
                        }
                    }
                }
            }
        }
    }
}

/// No temporary files in `dir`.
fn no_partials(dir: &Path) {
    let left: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".partial"))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}

#[test]
fn a_write_that_fails_part_way_leaves_the_old_output() {
    let (mut rng, _) = rng("failing_writer");
    let samples = random_samples(&mut rng, &Rig::default(), 200_000);
    let dir = tempfile::tempdir().unwrap();
    for ext in ["ply", "pcd", "las", "xyz"] {
        for limit in [0u64, 100, 1_000_000] {
            let dest = dir.path().join(format!("out.{ext}"));
            std::fs::write(&dest, b"the old cloud").unwrap();
            let out = AtomicOutput::create_with(&dest, |f| {
                Box::new(FailAfter {
                    file: f,
                    left: limit,
                })
            })
            .unwrap();
            let result = io::sink_into(out, &OutputOptions::default()).and_then(|sink| {
                let bytes = bytemuck::cast_slice(&samples).to_vec();
                let input = io::input(Box::new(std::io::Cursor::new(bytes)));
                let source = io::source_from(input, Path::new("s.bin"), &InputOptions::default())?;
                let mut backend = Backend::new(BackendKind::Cpu)?;
                pipeline::convert(
                    source,
                    &Rig::default(),
                    &mut backend,
                    sink,
                    &Options::default(),
                    &mut |_, _| {},
                )
            });
            let err = result.expect_err("the disk is full").to_string();
            assert!(err.contains(&format!("out.{ext}")), "{ext}/{limit}: {err}");
            assert!(
                err.to_lowercase().contains("no space") || err.contains("write failed"),
                "{ext}/{limit}: {err}"
            );
            assert_eq!(
                std::fs::read(&dest).unwrap(),
                b"the old cloud",
                "{ext}/{limit}"
            );
            no_partials(dir.path());
        }
    }
}

#[test]
fn a_full_tmpfs_gives_a_clear_error_and_no_partial_file() {
    let dir = tempfile::tempdir().unwrap();
    let mnt = dir.path().join("small");
    std::fs::create_dir(&mnt).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=256k", "tmpfs"])
        .arg(&mnt)
        .output();
    match mounted {
        Ok(o) if o.status.success() => {}
        other => {
            eprintln!("SKIPPING the real full-disk check: cannot mount a tmpfs here ({other:?}); the injected-failure test covers the same path");
            return;
        }
    }
    let samples: Vec<Sample> = (0..100_000)
        .map(|i| Sample::new(2.0, (i % 360) as f32, 0.0))
        .collect();
    std::fs::write(dir.path().join("s.bin"), bytemuck::cast_slice(&samples)).unwrap();
    std::fs::write(mnt.join("out.ply"), b"old").unwrap();
    let (ok, _, err) = pantilt(
        &[
            "convert",
            "s.bin",
            "-o",
            mnt.join("out.ply").to_str().unwrap(),
        ],
        dir.path(),
    );
    let listing: Vec<_> = std::fs::read_dir(&mnt)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    let old = std::fs::read(mnt.join("out.ply")).unwrap();
    let _ = Command::new("umount").arg(&mnt).status();
    assert!(!ok && err.contains("No space left"), "{err}");
    assert_eq!(old, b"old");
    assert_eq!(listing.len(), 1, "only the old output remains: {listing:?}");
}

#[test]
fn sigint_and_sigterm_stop_a_conversion_cleanly() {
    for signal in ["INT", "TERM"] {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("out.ply"), b"old").unwrap();
        let mut child = Command::new(env!("CARGO_BIN_EXE_pantilt"))
            .args(["convert", "-", "-o", "out.ply", "--chunk", "10"])
            .current_dir(dir.path())
            .stdin(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut stdin = child.stdin.take().unwrap();
        stdin.write_all(b"pan,tilt,distance\n").unwrap();
        for i in 0..500 {
            writeln!(stdin, "{i},1,2").unwrap();
        }
        stdin.flush().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(500));
        // The conversion is waiting for more input, with a partial file open.
        let status = Command::new("kill")
            .args([&format!("-{signal}"), &child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
        let out = child.wait_with_output().unwrap();
        drop(stdin);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "SIG{signal}: {err}");
        assert!(err.contains("interrupted"), "SIG{signal}: {err}");
        assert_eq!(std::fs::read(dir.path().join("out.ply")).unwrap(), b"old");
        no_partials(dir.path());
    }
}

#[test]
fn several_conversions_at_once() {
    let (mut rng, _) = rng("concurrent");
    let dir = tempfile::tempdir().unwrap();
    let scans: Vec<Vec<Sample>> = (0..4)
        .map(|_| random_samples(&mut rng, &Rig::default(), 100_000))
        .collect();
    for (i, s) in scans.iter().enumerate() {
        std::fs::write(
            dir.path().join(format!("s{i}.bin")),
            bytemuck::cast_slice(s),
        )
        .unwrap();
    }
    std::thread::scope(|scope| {
        for i in 0..4 {
            let d = dir.path();
            scope.spawn(move || {
                let (ok, _, err) = pantilt(
                    &["convert", &format!("s{i}.bin"), "-o", &format!("s{i}.ply")],
                    d,
                );
                assert!(ok, "{err}");
            });
        }
    });
    for (i, s) in scans.iter().enumerate() {
        let got = read_ply(&dir.path().join(format!("s{i}.ply")));
        let valid: Vec<&Sample> = s
            .iter()
            .filter(|x| Rig::default().classify(x).is_none())
            .collect();
        assert_eq!(got.len(), valid.len());
        for (g, x) in got.iter().zip(valid) {
            let w = reference::transform_sample(&Rig::default(), x);
            assert!((g["x"] - w.x).abs() <= tolerance(&Rig::default(), x));
        }
    }
}

#[test]
fn extreme_numbers_are_within_the_bound_or_invalid() {
    let (mut rng, seed) = rng("numerics");
    let rig = Rig {
        angle_unit: pantilt::AngleUnit::Rad,
        ..Rig::default()
    };
    let mut samples = vec![
        Sample::new(f32::MIN_POSITIVE / 4.0, 0.5, 0.5), // subnormal distance
        Sample::new(-0.0, 0.0, 0.0),
        Sample::new(1.0, -0.0, -0.0),
        Sample::new(1.0, f32::MIN_POSITIVE / 8.0, -f32::MIN_POSITIVE / 8.0),
        Sample::new(1e5, 1e4, -1e4),
        Sample::new(1e-3, -1e4, 1e4),
        Sample::new(1.0, 2e5, 0.0), // beyond the angle limit: invalid
    ];
    for _ in 0..20_000 {
        let d = 10f32.powf(rng.random_range(-3.0..5.0));
        samples.push(Sample::new(
            d,
            rng.random_range(-1e4..1e4),
            rng.random_range(-1e4..1e4),
        ));
    }
    let k = rig.kernel_params();
    let mut paths: Vec<(&str, Vec<Point>)> = vec![];
    let mut cpu = vec![Point::default(); samples.len()];
    fast::transform(&k, &samples, &mut cpu);
    paths.push(("cpu", cpu));
    if let Some(g) = gpu() {
        let mut out = vec![Point::default(); samples.len()];
        GpuTransform::new(g)
            .transform(&k, &samples, &mut out)
            .unwrap();
        paths.push(("gpu", out));
    }
    for (name, out) in &paths {
        for (i, (s, p)) in samples.iter().zip(out).enumerate() {
            if rig.classify(s).is_some() {
                continue;
            }
            let w = reference::transform_sample(&rig, s);
            let err = ((p.x as f64 - w.x).powi(2)
                + (p.y as f64 - w.y).powi(2)
                + (p.z as f64 - w.z).powi(2))
            .sqrt();
            assert!(
                err <= tolerance(&rig, s),
                "PANTILT_SEED={seed} {name} sample {i} {s:?}: error {err:e}"
            );
        }
    }
    assert_eq!(
        rig.classify(&samples[1]),
        Some(pantilt::Invalid::NoReturn),
        "-0 is no return"
    );
    assert_eq!(
        rig.classify(&samples[6]),
        Some(pantilt::Invalid::AngleOutOfRange)
    );
    assert_eq!(
        rig.classify(&samples[0]),
        None,
        "a subnormal distance is a (tiny) return"
    );
}

#[test]
fn a_lost_gpu_device_is_an_error_not_a_hang() {
    if gpu().is_none() {
        return;
    }
    let g = Arc::new(Gpu::new().unwrap());
    let mut stage = GpuTransform::new(g.clone());
    let s = vec![Sample::new(1.0, 2.0, 3.0); 1000];
    let mut out = vec![Point::default(); 1000];
    stage
        .transform(&Rig::default().kernel_params(), &s, &mut out)
        .unwrap();
    g.device.destroy();
    let err = stage
        .transform(&Rig::default().kernel_params(), &s, &mut out)
        .expect_err("device destroyed");
    assert!(err.to_string().starts_with("GPU error"), "{err}");
}

#[test]
fn auto_without_an_adapter_gives_the_cpu_result() {
    let dir = tempfile::tempdir().unwrap();
    let samples: Vec<Sample> = (0..5000)
        .map(|i| Sample::new(1.0 + i as f32 * 0.01, i as f32, (i % 90) as f32))
        .collect();
    std::fs::write(dir.path().join("s.bin"), bytemuck::cast_slice(&samples)).unwrap();
    let run = |args: &[&str], env: Option<(&str, &str)>| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_pantilt"));
        c.args(args).current_dir(dir.path());
        if let Some((k, v)) = env {
            c.env(k, v);
        }
        let o = c.output().unwrap();
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let (ok, err) = run(
        &["convert", "s.bin", "-o", "auto.ply"],
        Some(("WGPU_BACKEND", "metal")),
    );
    assert!(ok && err.contains("using the CPU"), "{err}");
    let (ok, _) = run(
        &["convert", "s.bin", "-o", "cpu.ply", "--backend", "cpu"],
        None,
    );
    assert!(ok);
    assert_eq!(
        std::fs::read(dir.path().join("auto.ply")).unwrap(),
        std::fs::read(dir.path().join("cpu.ply")).unwrap()
    );
    let (ok, err) = run(
        &["convert", "s.bin", "-o", "gpu.ply", "--backend", "gpu"],
        Some(("WGPU_BACKEND", "metal")),
    );
    assert!(!ok && err.contains("mesa-vulkan-drivers"), "{err}");
}

/// The conversion's validity test runs on raw f32 values against limits derived once from the
/// rig (`Rig::raw_limits`); it must give the f64 definition's answer (`Rig::reason_code`) for
/// every sample, above all for those on and beside each limit.
#[test]
fn raw_limits_classify_exactly_as_the_f64_definition() {
    let (mut rng, seed) = rng("raw-limits");
    for round in 0..200 {
        let mut rig = common::random_rig(&mut rng, round % 2 == 0);
        if round % 4 < 2 {
            // Encoder counts: scales far from ±1.
            rig.pan_scale *= rng.random_range(1e-3..1e2);
            rig.tilt_scale *= rng.random_range(1e-3..1e2);
        }
        rig.min_range = if rng.random_bool(0.7) {
            rng.random_range(0.0..2.0)
        } else {
            0.0
        };
        rig.max_range = if rng.random_bool(0.7) {
            rig.min_range + rng.random_range(0.0..50.0)
        } else {
            f64::INFINITY
        };
        let limits = rig.raw_limits();
        let ends = [
            limits.distance_lo,
            limits.distance_hi,
            limits.pan_lo,
            limits.pan_hi,
            limits.tilt_lo,
            limits.tilt_hi,
        ];
        // Each end, its neighbours, and values no rig should mind or every rig should.
        let mut values = vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            f32::MIN_POSITIVE / 4.0,
            f32::MAX,
            -f32::MAX,
        ];
        values.extend([f32::INFINITY, f32::NEG_INFINITY, f32::NAN]);
        for e in ends.into_iter().filter(|e| e.is_finite()) {
            values.extend([e, e.next_up(), e.next_down(), -e]);
        }
        let mut samples = random_samples(&mut rng, &rig, 500);
        for _ in 0..2000 {
            let mut pick = || values[rng.random_range(0..values.len())];
            samples.push(Sample::new(pick(), pick(), pick()));
        }
        for &v in &values {
            samples.push(Sample::new(v, 0.0, 0.0));
            samples.push(Sample::new(1.0, v, 0.0));
            samples.push(Sample::new(1.0, 0.0, v));
        }
        let mut codes = vec![0; samples.len()];
        let any = limits.codes(&samples, &mut codes);
        for (s, &c) in samples.iter().zip(&codes) {
            assert_eq!(
                c,
                rig.reason_code(s),
                "PANTILT_SEED={seed} rig {rig:?} limits {limits:?} sample {s:?}"
            );
        }
        assert_eq!(any, codes.iter().any(|&c| c != 0));
        // The conversion's CPU path classifies inside the transform (its AVX2 kernel from the
        // values it loaded): the same codes, and the same points as the transform alone.
        let k = rig.kernel_params();
        let (mut fused_codes, mut points, mut alone) = (
            vec![9; samples.len()],
            vec![Point::default(); samples.len()],
            vec![Point::default(); samples.len()],
        );
        let fused_any =
            fast::transform_classify(&k, &limits, &samples, &mut points, &mut fused_codes);
        fast::transform(&k, &samples, &mut alone);
        assert_eq!(fused_codes, codes, "PANTILT_SEED={seed} rig {rig:?}");
        assert_eq!(fused_any, any);
        // Bit for bit, except that a NaN is any NaN: which operand's NaN an FMA passes on
        // depends on the instruction form the compiler picked (invalid samples are written as
        // the one `Point::NAN` anyway).
        let same = |a: f32, b: f32| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
        for (i, (a, b)) in points.iter().zip(&alone).enumerate() {
            let ok = same(a.x, b.x) && same(a.y, b.y) && same(a.z, b.z);
            assert!(
                ok,
                "PANTILT_SEED={seed} sample {i} {:?}: {a:?} {b:?}",
                samples[i]
            );
        }
    }
}
