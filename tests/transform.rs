//! The fast CPU path and the GPU path against the f64 reference, on fresh random inputs.

mod common;

use common::{gpu, random_rig, random_samples, rng, tolerance};
use pantilt::cpu::{fast, reference};
use pantilt::gpu::GpuTransform;
use pantilt::{Point, Rig, Sample};

/// Checks `got` against the f64 reference point by point; returns the worst error/tolerance.
fn check(what: &str, seed: u64, rig: &Rig, samples: &[Sample], got: &[Point]) -> f64 {
    assert_eq!(got.len(), samples.len(), "{what}: one point per sample");
    let mut worst = 0.0f64;
    for (i, (s, p)) in samples.iter().zip(got).enumerate() {
        let want = reference::transform_sample(rig, s);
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

#[test]
fn fast_matches_reference_on_random_rigs_and_samples() {
    let (mut rng, seed) = rng("fast_matches_reference");
    let mut worst = 0.0f64;
    for (round, n) in SIZES.iter().chain(&[100_000]).enumerate() {
        let rig = random_rig(&mut rng, round % 2 == 1);
        let samples = random_samples(&mut rng, &rig, *n);
        let mut out = vec![Point::default(); *n];
        fast::transform(&rig.kernel_params(), &samples, &mut out);
        worst = worst.max(check("cpu fast", seed, &rig, &samples, &out));
    }
    eprintln!("cpu fast: worst error is {worst:.3} of the tolerance");
}

#[test]
fn gpu_matches_reference_on_random_rigs_and_samples() {
    let Some(gpu) = gpu() else { return };
    let (mut rng, seed) = rng("gpu_matches_reference");
    let mut stage = GpuTransform::new(gpu);
    let mut worst = 0.0f64;
    for (round, n) in SIZES.iter().chain(&[100_000]).enumerate() {
        let rig = random_rig(&mut rng, round % 2 == 1);
        let samples = random_samples(&mut rng, &rig, *n);
        let mut out = vec![Point::default(); *n];
        stage
            .transform(&rig.kernel_params(), &samples, &mut out)
            .unwrap();
        worst = worst.max(check("gpu", seed, &rig, &samples, &out));
    }
    eprintln!("gpu: worst error is {worst:.3} of the tolerance");
}

#[test]
fn gpu_chunks_and_2d_dispatch_cover_every_sample() {
    let Some(gpu) = gpu() else { return };
    let staging = common::gpu_staging().unwrap();
    assert!(!staging.maps_buffers());
    let (mut rng, seed) = rng("gpu_chunks_and_2d_dispatch");
    for gpu in [gpu, staging] {
        let what = format!("gpu chunked, mapped buffers: {}", gpu.maps_buffers());
        let mut stage = GpuTransform::new(gpu);
        // Chunks of 1000 samples (4 workgroups, the last partial), at most 3 workgroups per
        // dimension: every chunk dispatches a 2-D grid, and the input spans several chunks,
        // which take the two buffer sets in turn with two chunks in flight.
        stage.set_limits_for_test(1000, 3);
        for n in [1, 999, 1000, 1001, 3500, 9999] {
            let rig = random_rig(&mut rng, true);
            let samples = random_samples(&mut rng, &rig, n);
            let mut out = vec![Point::new(-7.0, -7.0, -7.0); n];
            stage
                .transform(&rig.kernel_params(), &samples, &mut out)
                .unwrap();
            check(&what, seed, &rig, &samples, &out);
        }
    }
}

#[test]
fn gpu_and_fast_agree_closely() {
    // Both paths run the same operations in the same order; they differ only where the
    // driver contracts a multiply-add. Their gap is far inside either's tolerance.
    let Some(gpu) = gpu() else { return };
    let (mut rng, seed) = rng("gpu_and_fast_agree");
    let rig = random_rig(&mut rng, true);
    let samples = random_samples(&mut rng, &rig, 50_000);
    let k = rig.kernel_params();
    let (mut a, mut b) = (
        vec![Point::default(); samples.len()],
        vec![Point::default(); samples.len()],
    );
    fast::transform(&k, &samples, &mut a);
    GpuTransform::new(gpu)
        .transform(&k, &samples, &mut b)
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

#[test]
fn nan_samples_give_nan_points_and_do_not_disturb_neighbours() {
    let rig = Rig::default();
    let samples = [
        Sample::new(1.0, 0.0, 0.0),
        Sample::new(f32::NAN, 0.0, 0.0),
        Sample::new(1.0, f32::INFINITY, 0.0),
        Sample::new(1.0, 90.0, 0.0),
    ];
    let mut out = vec![Point::default(); 4];
    fast::transform(&rig.kernel_params(), &samples, &mut out);
    assert!(out[1].x.is_nan() && out[2].x.is_nan());
    assert!((out[0].x - 1.0).abs() < 1e-6 && (out[3].y - 1.0).abs() < 1e-6);
}

#[test]
fn the_vector_path_is_bit_identical_to_one_sample_at_a_time() {
    // The AVX2 builds (chosen at run time) compute the same operations as one sample at a
    // time in the baseline build: unfused, the same bytes on every x86-64 machine; fused
    // (AVX2 and FMA), the same bytes as exact `mul_add`s.
    let (mut rng, seed) = rng("vector_vs_scalar");
    for round in 0..4 {
        let rig = random_rig(&mut rng, round % 2 == 1);
        let samples = random_samples(&mut rng, &rig, 10_007);
        let k = rig.kernel_params();
        let (mut a, mut b) = (
            vec![Point::default(); samples.len()],
            vec![Point::default(); samples.len()],
        );
        fast::transform(&k, &samples, &mut a);
        fast::transform_scalar(&k, &samples, &mut b, fast::fuses());
        let same = a
            .iter()
            .zip(&b)
            .all(|(p, q)| [p.x, p.y, p.z].map(f32::to_bits) == [q.x, q.y, q.z].map(f32::to_bits));
        assert!(same, "PANTILT_SEED={seed}: round {round} differs");
    }
}
