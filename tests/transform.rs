//! The fast CPU path and the GPU path against the f64 reference, on fresh random inputs.

use crate::common;

use crate::common::{cpu, gpu, gpu_test, random_pose, random_rig, random_samples, rng, tolerance};
use crate::common::{sweeps, with_backlash};
use pantilt::cpu::reference;
use pantilt::hooks::cpu as fast;
use pantilt::hooks::GpuTransform;
use pantilt::hooks::KernelParams;
use pantilt::CpuKernel;
use pantilt::{AngleUnit, Point, Rig, Sample};

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    vec![
        cpu(
            "fast_matches_reference_on_random_rigs_and_samples",
            fast_matches_reference_on_random_rigs_and_samples,
        ),
        gpu_test(
            "gpu_matches_reference_on_random_rigs_and_samples",
            gpu_matches_reference_on_random_rigs_and_samples,
        ),
        gpu_test(
            "gpu_chunks_and_2d_dispatch_cover_every_sample",
            gpu_chunks_and_2d_dispatch_cover_every_sample,
        ),
        gpu_test("gpu_and_fast_agree_closely", gpu_and_fast_agree_closely),
        cpu(
            "nan_samples_give_nan_points_and_do_not_disturb_neighbours",
            nan_samples_give_nan_points_and_do_not_disturb_neighbours,
        ),
        cpu(
            "every_cpu_kernel_is_bit_identical_to_one_sample_at_a_time",
            every_cpu_kernel_is_bit_identical_to_one_sample_at_a_time,
        ),
        gpu_test(
            "gpu_decodes_packed_records_as_the_cpu_does",
            gpu_decodes_packed_records_as_the_cpu_does,
        ),
        gpu_test(
            "backlash_follows_every_sample_through_readers_and_chunks",
            backlash_follows_every_sample_through_readers_and_chunks,
        ),
    ]
}

/// Both CPU kernels that ship.
const KERNELS: [CpuKernel; 2] = [CpuKernel::Fastest, CpuKernel::Portable];

/// Checks `got` against the f64 reference point by point (the capture's points in order: a
/// servo's backlash follows from the samples before); returns the worst error/tolerance.
fn check(what: &str, seed: u64, rig: &Rig, samples: &[Sample], got: &[Point]) -> f64 {
    assert_eq!(got.len(), samples.len(), "{what}: one point per sample");
    let mut worst = 0.0f64;
    let reference = reference::transform_f64(rig, samples);
    for (i, ((s, p), want)) in samples.iter().zip(got).zip(reference).enumerate() {
        let err = (glam::DVec3::new(p.x as f64, p.y as f64, p.z as f64) - want).length();
        let tol = tolerance(rig, s);
        assert!(
            err <= tol,
            "{what} (PANTILT_SEED={seed}): sample {i} {s:?} with {rig:?}\n  got  {p:?}\n  want \
             {want:?}\n  error {err:.3e} m > tolerance {tol:.3e} m"
        );
        worst = worst.max(err / tol);
    }
    worst
}

const SIZES: [usize; 6] = [1, 255, 256, 257, 1000, 4099];

/// A random rig for round `round`: calibrated on odd rounds, on every third round placed as a
/// station up to 1 km away, and with servo backlash on three rounds in four.
fn posed_rig(rng: &mut rand::rngs::StdRng, round: usize) -> Rig {
    let mut rig = random_rig(rng, round % 2 == 1);
    if round % 3 == 2 {
        rig.pose = random_pose(rng, 1000.0);
    }
    if round % 4 != 3 {
        with_backlash(rng, &mut rig);
    }
    rig
}

fn fast_matches_reference_on_random_rigs_and_samples() {
    let (mut rng, seed) = rng("fast_matches_reference");
    for kernel in KERNELS {
        let mut worst = 0.0f64;
        for (round, n) in SIZES.iter().chain(&[100_000]).enumerate() {
            let rig = posed_rig(&mut rng, round);
            let samples = random_samples(&mut rng, &rig, *n);
            let mut out = vec![Point::default(); *n];
            let sweeps = sweeps(&rig, &samples);
            let k = KernelParams::new(&rig);
            fast::transform_swept(kernel, &k, &samples, sweeps.as_deref(), &mut out);
            let what = format!("cpu {kernel:?}");
            worst = worst.max(check(&what, seed, &rig, &samples, &out));
        }
        common::note(&format!(
            "cpu {kernel:?}: worst error is {worst:.3} of the tolerance"
        ));
    }
}

fn gpu_matches_reference_on_random_rigs_and_samples() {
    let gpu = gpu();
    let (mut rng, seed) = rng("gpu_matches_reference");
    let mut stage = GpuTransform::new(gpu);
    let mut worst = 0.0f64;
    for (round, n) in SIZES.iter().chain(&[100_000]).enumerate() {
        let rig = posed_rig(&mut rng, round);
        let samples = random_samples(&mut rng, &rig, *n);
        let mut out = vec![Point::default(); *n];
        let sweeps = sweeps(&rig, &samples);
        stage
            .transform_swept(
                &KernelParams::new(&rig),
                &samples,
                sweeps.as_deref(),
                &mut out,
            )
            .unwrap();
        worst = worst.max(check("gpu", seed, &rig, &samples, &out));
    }
    common::note(&format!("gpu: worst error is {worst:.3} of the tolerance"));
}

fn gpu_chunks_and_2d_dispatch_cover_every_sample() {
    let (gpu, staging) = (gpu(), common::gpu_staging());
    assert!(!staging.mapped);
    let (mut rng, seed) = rng("gpu_chunks_and_2d_dispatch");
    for gpu in [gpu, staging] {
        let what = format!("gpu chunked, mapped buffers: {}", gpu.mapped);
        let mut stage = GpuTransform::new(gpu);
        // Chunks of 1000 samples (4 workgroups, the last partial), at most 3 workgroups per
        // dimension: every chunk dispatches a 2-D grid, and the input spans several chunks,
        // which take the two buffer sets in turn with two chunks in flight.
        stage.set_limits_for_test(1000, 3);
        for n in [1, 999, 1000, 1001, 3500, 9999] {
            let mut rig = random_rig(&mut rng, true);
            with_backlash(&mut rng, &mut rig);
            let samples = random_samples(&mut rng, &rig, n);
            let mut out = vec![Point::new(-7.0, -7.0, -7.0); n];
            let sweeps = sweeps(&rig, &samples);
            let k = KernelParams::new(&rig);
            stage
                .transform_swept(&k, &samples, sweeps.as_deref(), &mut out)
                .unwrap();
            check(&what, seed, &rig, &samples, &out);
        }
    }
}

fn gpu_and_fast_agree_closely() {
    // Both paths run the same operations in the same order; they differ only where the
    // driver contracts a multiply-add. Their gap is far inside either's tolerance.
    let gpu = gpu();
    let (mut rng, seed) = rng("gpu_and_fast_agree");
    let mut rig = random_rig(&mut rng, true);
    with_backlash(&mut rng, &mut rig);
    let samples = random_samples(&mut rng, &rig, 50_000);
    let k = KernelParams::new(&rig);
    let (mut a, mut b) = (
        vec![Point::default(); samples.len()],
        vec![Point::default(); samples.len()],
    );
    let sweeps = sweeps(&rig, &samples);
    fast::transform_swept(CpuKernel::Fastest, &k, &samples, sweeps.as_deref(), &mut a);
    GpuTransform::new(gpu)
        .transform_swept(&k, &samples, sweeps.as_deref(), &mut b)
        .unwrap();
    for (i, s) in samples.iter().enumerate() {
        let gap = ((a[i].x - b[i].x) as f64)
            .hypot((a[i].y - b[i].y) as f64)
            .hypot((a[i].z - b[i].z) as f64);
        let tol = tolerance(&rig, s);
        assert!(
            gap <= tol,
            "PANTILT_SEED={seed}: sample {i}: cpu {:?} gpu {:?}",
            a[i],
            b[i]
        );
    }
}

fn nan_samples_give_nan_points_and_do_not_disturb_neighbours() {
    let rig = Rig::default();
    let samples = [
        Sample::new(1.0, 0.0, 0.0),
        Sample::new(f32::NAN, 0.0, 0.0),
        Sample::new(1.0, f32::INFINITY, 0.0),
        Sample::new(1.0, 90.0, 0.0),
    ];
    for kernel in KERNELS {
        let mut out = vec![Point::default(); 4];
        fast::transform(kernel, &KernelParams::new(&rig), &samples, &mut out);
        assert!(out[1].x.is_nan() && out[2].x.is_nan());
        assert!((out[0].x - 1.0).abs() < 1e-6 && (out[3].y - 1.0).abs() < 1e-6);
    }
}

fn every_cpu_kernel_is_bit_identical_to_one_sample_at_a_time() {
    // Each kernel that ships, on every processor this runs on: the portable loop gives the
    // bytes of the unfused formula one sample at a time (the same on every machine); the
    // AVX2 + FMA kernel, where the processor has both, the bytes of exact `mul_add`s. The
    // transform-and-classify pass gives the same points as the transform alone.
    let (mut rng, seed) = rng("vector_vs_scalar");
    for kernel in KERNELS {
        // Every specialization: with and without angle offsets, degrees and radians, a pose,
        // servo backlash (and with it, each sample alone: a chunk of one sample).
        for round in 0..16 {
            let mut rig = random_rig(&mut rng, round % 2 == 1);
            rig.angle_unit = Some([AngleUnit::Deg, AngleUnit::Rad][(round / 2) % 2]);
            if (8..12).contains(&round) {
                rig.pose = random_pose(&mut rng, 1000.0);
            }
            if round >= 12 {
                with_backlash(&mut rng, &mut rig);
            }
            let samples = random_samples(&mut rng, &rig, 10_007);
            let k = KernelParams::new(&rig);
            let n = samples.len();
            let (mut a, mut b, mut c, mut d) = (
                vec![Point::default(); n],
                vec![Point::default(); n],
                vec![Point::default(); n],
                vec![Point::default(); n],
            );
            let sweeps = sweeps(&rig, &samples);
            let sw = sweeps.as_deref();
            fast::transform_swept(kernel, &k, &samples, sw, &mut a);
            fast::transform_scalar(&k, &samples, sw, &mut b, kernel.fuses());
            fast::transform_classify(kernel, &k, &samples, sw, &mut c, &mut vec![0; n]);
            for i in 0..n {
                let one = sw.map(|w| &w[i..i + 1]);
                fast::transform_swept(kernel, &k, &samples[i..i + 1], one, &mut d[i..i + 1]);
            }
            let bits = |p: &Point| [p.x, p.y, p.z].map(f32::to_bits);
            for (i, ((p, q), r)) in a.iter().zip(&b).zip(&c).enumerate() {
                assert_eq!(
                    bits(p),
                    bits(q),
                    "PANTILT_SEED={seed}: {kernel:?} round {round} sample {i} {:?}",
                    samples[i]
                );
                assert_eq!(
                    bits(p),
                    bits(&d[i]),
                    "PANTILT_SEED={seed}: {kernel:?} round {round}: sample {i} alone"
                );
                let same_nan = p.x.is_nan() && r.x.is_nan();
                assert!(
                    bits(p) == bits(r) || same_nan,
                    "{kernel:?} classify pass, sample {i}"
                );
            }
        }
    }
}

/// Packed records decoded by the shader give the points of the samples the CPU's decoder makes
/// of the same records, bit for bit: every field type, fields in any order and at any byte
/// offset, records whose total length is not a whole number of words, several pieces in
/// flight, mapped and staging buffers.
fn gpu_decodes_packed_records_as_the_cpu_does() {
    use pantilt::hooks::Scalar;
    use pantilt::{Chunk, InputOptions, Layout, Source};
    use rand::seq::SliceRandom;
    use rand::Rng;
    let (gpu, staging) = (gpu(), common::gpu_staging());
    let (mut rng, seed) = rng("gpu_packed");
    let types = ["u8", "i8", "u16", "i16", "u32", "i32", "f32"];
    // One stage per context, reused: records of every length go through the same buffers.
    let mut stages = [gpu, staging].map(|g| {
        let mut stage = GpuTransform::new(g);
        stage.set_limits_for_test(1000, 65535);
        stage
    });
    // Few rounds: lavapipe recompiles the shader for each new rig (it inlines uniform values).
    // The first layout is the native one (three f32 in order), whose records are the samples
    // already: it has no packed records, and a random shuffle produces it now and then.
    for round in 0..13 {
        let stage = &mut stages[round % 2];
        let spec = if round == 0 {
            "distance:f32,pan:f32,tilt:f32".to_owned()
        } else {
            let mut fields: Vec<String> = ["distance", "pan", "tilt"]
                .iter()
                .map(|name| format!("{name}:{}", types[rng.random_range(0..types.len())]))
                .collect();
            for _ in 0..rng.random_range(0..3) {
                let extra = ["skip:u8", "skip:u16", "skip:f64"];
                fields.push(extra[rng.random_range(0..extra.len())].to_owned());
            }
            if round % 3 == 0 {
                fields.push("intensity:u16".to_owned());
            }
            fields.shuffle(&mut rng);
            fields.join(",")
        };
        let layout: Layout = spec.parse().unwrap();
        let n = [1, 3, 255, 1001, 4099][round % 5];
        // Random bytes, but 32-bit integers kept within ±2^24, where every driver converts
        // them to f32 exactly, and f32 fields kept finite and moderate.
        let mut bytes = Vec::new();
        for _ in 0..n {
            for ty in pantilt::hooks::layout_types(&layout) {
                match ty {
                    Scalar::F32 => bytes.extend(rng.random_range(-1e4f32..1e4).to_le_bytes()),
                    Scalar::U32 | Scalar::I32 => {
                        bytes.extend(rng.random_range(0..1u32 << 24).to_le_bytes())
                    }
                    _ => bytes.extend((0..ty.size()).map(|_| rng.random::<u8>())),
                }
            }
        }
        let opts = InputOptions {
            layout: Some(layout.clone()),
            ..InputOptions::default()
        };
        let input = std::io::Cursor::new(bytes);
        let mut source = Source::from_reader(input, "t.bin".as_ref(), &opts).unwrap();
        let mut chunk = Chunk::default();
        assert_eq!(source.read_chunk(&mut chunk, n).unwrap(), n);
        let what = format!(
            "PANTILT_SEED={seed} layout {spec}, {n} records, mapped buffers {}",
            stage.gpu().mapped
        );
        let Some(packed) = pantilt::hooks::packed_records(&chunk) else {
            // Only the native layout has no packed records: the shader decodes every other
            // (distance, pan and tilt are never f64 here).
            assert_eq!(spec, "distance:f32,pan:f32,tilt:f32", "{what}");
            continue;
        };
        let mut rig = random_rig(&mut rng, true);
        if round % 2 == 1 {
            with_backlash(&mut rng, &mut rig);
        }
        let k = KernelParams::new(&rig);
        let (mut decoded, mut from_samples) =
            (vec![Point::default(); n], vec![Point::default(); n]);
        let sweeps = sweeps(&rig, &chunk.samples);
        let sw = sweeps.as_deref();
        stage
            .transform_packed(&k, packed, sw, &mut decoded)
            .unwrap();
        stage
            .transform_swept(&k, &chunk.samples, sw, &mut from_samples)
            .unwrap();
        for (i, (a, b)) in decoded.iter().zip(&from_samples).enumerate() {
            let bits = |p: &Point| [p.x, p.y, p.z].map(f32::to_bits);
            assert_eq!(
                bits(a),
                bits(b),
                "{what}: record {i}: {:?}",
                chunk.samples[i]
            );
        }
    }
}

/// A servo's backlash through the whole command: a serial log (a bad line, invalid samples,
/// rows left out by --where) and raw records, converted on the CPU and the GPU in chunks of
/// one sample, of seven and of the default size, give the f64 reference's points of the
/// capture (every sample moving the servos, the invalid and the left-out ones too, the bad
/// line not); the CPU's bytes are the same for every chunking. The rig's pan scale is
/// negative: the sign follows the commanded angle, with no other setting.
fn backlash_follows_every_sample_through_readers_and_chunks() {
    use rand::Rng;
    let (mut rng, seed) = rng("backlash_readers");
    let rig = Rig {
        pan_scale: -1.0,
        pan_backlash: rng.random_range(0.6..2.0),
        tilt_backlash: rng.random_range(0.6..2.0),
        tilt_translation: [0.03, 0.01, 0.04],
        ..Rig::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("rig.toml"),
        format!(
            "pan_scale = -1.0\npan_backlash = {}\ntilt_backlash = {}\n\
             tilt_translation = [0.03, 0.01, 0.04]\n",
            rig.pan_backlash, rig.tilt_backlash
        ),
    )
    .unwrap();
    // A serpentine of 9 rows of 31, now and then a sample out of range, two runs.
    let mut samples = Vec::new();
    let mut runs = Vec::new();
    for row in 0..9 {
        for i in 0..31 {
            let i = if row % 2 == 1 { 30 - i } else { i };
            let d = if rng.random_bool(0.1) {
                0.0
            } else {
                rng.random_range(0.5..9.0)
            };
            samples.push(Sample::new(
                d,
                -45.0 + 3.0 * i as f32,
                40.0 - 5.0 * row as f32,
            ));
            runs.push(rng.random_range(1..=2u8));
        }
    }
    let mut csv = String::from("distance,pan,tilt,run\n");
    for (i, (s, run)) in samples.iter().zip(&runs).enumerate() {
        csv += &format!("{},{},{},{run}\n", s.distance, s.pan, s.tilt);
        if i == 100 {
            csv += "3.2,9\u{fffd}7,,1\n"; // mangled by the serial link: no sample
        }
    }
    std::fs::write(d.join("log.csv"), csv).unwrap();
    std::fs::write(d.join("scan.bin"), bytemuck::cast_slice(&samples)).unwrap();
    let reference = reference::transform_f64(&rig, &samples);
    let want = |keep: &dyn Fn(usize) -> bool| -> Vec<(usize, glam::DVec3)> {
        (0..samples.len())
            .filter(|&i| samples[i].distance > 0.0 && keep(i))
            .map(|i| (i, reference[i]))
            .collect()
    };
    let read = |name: &str| -> Vec<[f32; 3]> {
        std::fs::read_to_string(d.join(name))
            .unwrap()
            .lines()
            .map(|l| {
                let v: Vec<f32> = l.split(' ').map(|x| x.parse().unwrap()).collect();
                [v[0], v[1], v[2]]
            })
            .collect()
    };
    for (input, extra, keep) in [
        (
            "log.csv",
            &["--where", "run=1", "--on-bad-line", "skip"][..],
            &(|i: usize| runs[i] == 1) as &dyn Fn(usize) -> bool,
        ),
        ("scan.bin", &[][..], &|_: usize| true),
    ] {
        let want = want(keep);
        let mut cpu_bytes: Option<Vec<u8>> = None;
        for backend in ["cpu", "gpu"] {
            for chunk in ["1", "7", "0"] {
                let what = format!(
                    "PANTILT_SEED={seed} {input} on the {backend}, chunks of {chunk}: {rig:?}"
                );
                let mut args = vec![
                    "convert",
                    input,
                    "--rig",
                    "rig.toml",
                    "-o",
                    "out.xyz",
                    "--backend",
                    backend,
                    "--chunk",
                    chunk,
                ];
                args.extend(extra);
                let (ok, _, err) = common::run_cli(&args, d);
                assert!(ok, "{what}: {err}");
                let got = read("out.xyz");
                assert_eq!(got.len(), want.len(), "{what}: points");
                for (p, (i, w)) in got.iter().zip(&want) {
                    let err =
                        (glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) - *w).length();
                    let tol = tolerance(&rig, &samples[*i]);
                    assert!(
                        err <= tol,
                        "{what}: sample {i} {:?}: {p:?} against {w:?}",
                        samples[*i]
                    );
                }
                let bytes = std::fs::read(d.join("out.xyz")).unwrap();
                if backend == "cpu" {
                    match &cpu_bytes {
                        Some(b) => assert!(*b == bytes, "{what}: not the bytes of chunks of 1"),
                        None => cpu_bytes = Some(bytes),
                    }
                }
            }
        }
    }
}
