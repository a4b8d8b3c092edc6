//! The transform on every path, 1e3 to 16 Mi samples: the f64 reference, the CPU fast path,
//! and the GPU (end to end: upload, compute, readback). `PANTILT_BENCH_QUICK=1` keeps to
//! small sizes.

use std::sync::Arc;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use pantilt::cpu::{fast, reference};
use pantilt::gpu::{Gpu, GpuTransform};
use pantilt::{Point, Rig, Sample};

fn sizes() -> Vec<usize> {
    if std::env::var("PANTILT_BENCH_QUICK").is_ok() {
        vec![1_000, 100_000]
    } else {
        vec![1_000, 100_000, 1 << 20, 16 << 20]
    }
}

fn samples(n: usize) -> Vec<Sample> {
    (0..n)
        .map(|i| {
            let f = i as f32;
            Sample::new(
                1.0 + (f * 0.37) % 30.0,
                (f * 0.13) % 360.0 - 180.0,
                (f * 0.071) % 120.0 - 60.0,
            )
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let rig = Rig {
        tilt_translation: [0.03, 0.01, 0.04],
        pan_translation: [0.0, 0.0, 0.08],
        ..Rig::default()
    };
    let k = rig.kernel_params();
    let gpu = Gpu::new().ok().map(Arc::new);
    let mut g = c.benchmark_group("transform");
    g.sample_size(10);
    for n in sizes() {
        let s = samples(n);
        let mut out = vec![Point::default(); n];
        g.throughput(Throughput::Elements(n as u64));
        if n <= 1 << 20 {
            g.bench_with_input(BenchmarkId::new("cpu_reference", n), &s, |b, s| {
                b.iter(|| reference::transform(&rig, s, &mut out))
            });
        }
        g.bench_with_input(BenchmarkId::new("cpu_fast", n), &s, |b, s| {
            b.iter(|| fast::transform(&k, s, &mut out))
        });
        if let Some(gpu) = &gpu {
            let mut stage = GpuTransform::new(gpu.clone());
            g.bench_with_input(BenchmarkId::new("gpu_end_to_end", n), &s, |b, s| {
                b.iter(|| stage.transform(&k, s, &mut out).unwrap())
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
