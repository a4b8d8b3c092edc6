//! Promises kept under stress: every sample counted on every backend whatever the chunking,
//! failed writes and signals leave no partial file, concurrent runs, extreme numbers, and a
//! lost GPU device.

use crate::common;

use std::io::{Read, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Arc;

use crate::common::{gpu, random_samples, read_ply, rng, run_cli, tolerance};
use pantilt::cpu::reference;
use pantilt::hooks::cpu as fast;
use pantilt::hooks::GpuTransform;
use pantilt::hooks::KernelParams;
use pantilt::hooks::{AtomicOutput, FailAfter};
use pantilt::CpuKernel;
use pantilt::{Backend, ConvertOptions, Gpu, GpuOptions, Point, Rig, Sample};
use pantilt::{InputOptions, OutputOptions, Source};
use rand::Rng;

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    let mut trials = vec![
        common::cpu(
            "a_write_that_fails_part_way_leaves_the_old_output",
            a_write_that_fails_part_way_leaves_the_old_output,
        ),
        common::cpu(
            "a_full_tmpfs_gives_a_clear_error_and_no_partial_file",
            a_full_tmpfs_gives_a_clear_error_and_no_partial_file,
        ),
        common::cpu(
            "sigint_and_sigterm_stop_a_conversion_cleanly",
            sigint_and_sigterm_stop_a_conversion_cleanly,
        ),
        common::cpu("several_conversions_at_once", several_conversions_at_once),
        common::gpu_test(
            "a_lost_gpu_device_is_an_error_not_a_hang",
            a_lost_gpu_device_is_an_error_not_a_hang,
        ),
        common::cpu(
            "auto_without_an_adapter_gives_the_cpu_result",
            auto_without_an_adapter_gives_the_cpu_result,
        ),
    ];
    trials.extend(common::both(
        "every_sample_is_counted_whatever_the_chunking_and_backend",
        every_sample_is_counted_whatever_the_chunking_and_backend,
    ));
    trials.extend(common::both(
        "extreme_numbers_are_within_the_bound_or_invalid",
        extreme_numbers_are_within_the_bound_or_invalid,
    ));
    trials
}

/// The backend a test runs on, by name.
fn backend(kind: &str) -> Backend {
    match kind {
        "gpu" => Backend::gpu(gpu()),
        _ => Backend::cpu(),
    }
}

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
    backend: &mut Backend,
    chunk: usize,
    out: &Path,
) -> pantilt::Counts {
    let rig = Rig {
        max_range: 60.0,
        ..Rig::default()
    };
    let input = Trickle {
        bytes,
        at: 0,
        step: 0,
    };
    let source = Source::from_reader(input, Path::new(name), &InputOptions::default()).unwrap();
    let sink = pantilt::open_sink(out, &OutputOptions::default(), &[]).unwrap();
    let opts = ConvertOptions {
        rig,
        chunk,
        ..ConvertOptions::default()
    };
    pantilt::convert(source, sink, backend, &opts).unwrap()
}

fn every_sample_is_counted_whatever_the_chunking_and_backend(kind: &'static str) {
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
    let mut backend = backend(kind);
    {
        for chunk in [1, 7, 256, 4999, 100_000] {
            for (name, bytes) in [("s.bin", raw.clone()), ("s.csv", text.clone().into_bytes())] {
                let out = dir.path().join("out.ply");
                let c = convert_bytes(bytes, name, &mut backend, chunk, &out);
                let what = format!("PANTILT_SEED={seed} {kind} chunk {chunk} {name}");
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

fn a_write_that_fails_part_way_leaves_the_old_output() {
    let (mut rng, _) = rng("failing_writer");
    let samples = random_samples(&mut rng, &Rig::default(), 200_000);
    let dir = tempfile::tempdir().unwrap();
    for ext in ["ply", "pcd", "las", "laz", "copc.laz", "xyz", "e57"] {
        // The last limit falls within the file (a compressed one is a few hundred kB).
        let late = if ext.ends_with("laz") {
            100_000
        } else {
            1_000_000
        };
        for limit in [0u64, 100, late] {
            let dest = dir.path().join(format!("out.{ext}"));
            std::fs::write(&dest, b"the old cloud").unwrap();
            let out = AtomicOutput::create_with(&dest, |f| {
                Box::new(FailAfter {
                    file: f,
                    left: limit,
                })
            })
            .unwrap();
            let result =
                pantilt::hooks::sink_into(out, &OutputOptions::default(), &[]).and_then(|sink| {
                    let bytes = bytemuck::cast_slice(&samples).to_vec();
                    let input = std::io::Cursor::new(bytes);
                    let source =
                        Source::from_reader(input, Path::new("s.bin"), &InputOptions::default())?;
                    let opts = ConvertOptions {
                        frame: pantilt::Frame::for_output(None, &dest),
                        ..ConvertOptions::default()
                    };
                    pantilt::convert(source, sink, &mut Backend::cpu(), &opts)
                });
            let err = common::chain(&result.expect_err("the disk is full"));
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
    let (ok, _, err) = run_cli(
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

fn sigint_and_sigterm_stop_a_conversion_cleanly() {
    for (signal, before_any_byte) in [
        ("INT", false),
        ("TERM", false),
        ("INT", true),
        ("TERM", true),
    ] {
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
        // Either some samples are through, with a partial file open, or the conversion waits
        // on a serial port or a FIFO that has sent nothing yet.
        if !before_any_byte {
            stdin.write_all(b"pan,tilt,distance\n").unwrap();
            for i in 0..500 {
                writeln!(stdin, "{i},1,2").unwrap();
            }
            stdin.flush().unwrap();
        }
        std::thread::sleep(std::time::Duration::from_millis(500));
        let status = Command::new("kill")
            .args([&format!("-{signal}"), &child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
        let what = format!("SIG{signal}, before any byte: {before_any_byte}");
        // It must stop by itself, input still open: give it 5 s, then end it and fail.
        let start = std::time::Instant::now();
        while child.try_wait().unwrap().is_none() {
            if start.elapsed() > std::time::Duration::from_secs(5) {
                let _ = child.kill();
                panic!("{what}: still running 5 s after the signal");
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        drop(stdin);
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{what}: {err}");
        assert!(err.contains("interrupted"), "{what}: {err}");
        assert_eq!(std::fs::read(dir.path().join("out.ply")).unwrap(), b"old");
        no_partials(dir.path());
    }
}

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
                let (ok, _, err) = run_cli(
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

fn extreme_numbers_are_within_the_bound_or_invalid(kind: &'static str) {
    let (mut rng, seed) = rng("numerics");
    let rig = Rig {
        angle_unit: Some(pantilt::AngleUnit::Rad),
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
    let k = KernelParams::new(&rig);
    let mut paths: Vec<(String, Vec<Point>)> = vec![];
    if kind == "gpu" {
        let mut out = vec![Point::default(); samples.len()];
        GpuTransform::new(gpu())
            .transform(&k, &samples, &mut out)
            .unwrap();
        paths.push(("gpu".into(), out));
    } else {
        for kernel in [CpuKernel::Fastest, CpuKernel::Portable] {
            let mut out = vec![Point::default(); samples.len()];
            fast::transform(kernel, &k, &samples, &mut out);
            paths.push((format!("cpu {kernel:?}"), out));
        }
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

fn a_lost_gpu_device_is_an_error_not_a_hang() {
    gpu();
    let g = Arc::new(Gpu::new(&GpuOptions::default()).unwrap());
    let mut stage = GpuTransform::new(g.clone());
    let s = vec![Sample::new(1.0, 2.0, 3.0); 1000];
    let mut out = vec![Point::default(); 1000];
    let k = KernelParams::new(&Rig::default());
    stage.transform(&k, &s, &mut out).unwrap();
    g.device.destroy();
    let err = stage
        .transform(&k, &s, &mut out)
        .expect_err("device destroyed");
    assert!(err.to_string().starts_with("GPU error"), "{err}");
}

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
        &["convert", "s.bin", "-o", "auto.ply", "--verbose"],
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
