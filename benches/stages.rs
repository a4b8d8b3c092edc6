//! Every stage, 1e3 to 16 Mi samples: the transform (f64 reference, CPU fast path, GPU end
//! to end and compute alone), the depth render (CPU and GPU, 1920×1080), and a whole-file
//! conversion (raw f32 → binary PLY through the streaming pipeline). `PANTILT_BENCH_QUICK=1`
//! keeps to small sizes. `pantilt bench` gives the same figures beside a memory-copy ceiling.

use std::sync::Arc;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use glam::DVec3;
use pantilt::cpu::reference;
use pantilt::hooks::cpu as fast;
use pantilt::hooks::scene::synthetic;
use pantilt::hooks::GpuTransform;
use pantilt::hooks::KernelParams;
use pantilt::CpuKernel;
use pantilt::{Backend, Camera, ConvertOptions, Gpu, GpuOptions, Point, Renderer, Rig};

fn sizes() -> Vec<usize> {
    if std::env::var("PANTILT_BENCH_QUICK").is_ok() {
        vec![1_000, 100_000]
    } else {
        vec![1_000, 100_000, 1 << 20, 16 << 20]
    }
}

fn rig() -> Rig {
    Rig {
        tilt_translation: [0.03, 0.01, 0.04],
        pan_translation: [0.0, 0.0, 0.08],
        ..Rig::default()
    }
}

fn gpu() -> Option<Arc<Gpu>> {
    Gpu::new(&GpuOptions::default()).ok().map(Arc::new)
}

fn transform(c: &mut Criterion) {
    let rig = rig();
    let k = KernelParams::new(&rig);
    let gpu = gpu();
    let mut g = c.benchmark_group("transform");
    g.sample_size(10);
    for n in sizes() {
        let s = synthetic(n);
        let mut out = vec![Point::default(); n];
        g.throughput(Throughput::Elements(n as u64));
        if n <= 1 << 20 {
            g.bench_with_input(BenchmarkId::new("cpu_reference", n), &s, |b, s| {
                b.iter(|| reference::transform(&rig, s, &mut out))
            });
        }
        g.bench_with_input(BenchmarkId::new("cpu_fast", n), &s, |b, s| {
            b.iter(|| fast::transform(CpuKernel::Fastest, &k, s, &mut out))
        });
        if let Some(gpu) = &gpu {
            let mut stage = GpuTransform::new(gpu.clone());
            g.bench_with_input(BenchmarkId::new("gpu_end_to_end", n), &s, |b, s| {
                b.iter(|| stage.transform(&k, s, &mut out).unwrap())
            });
            let m = stage.stage_for_compute(&k, &s).unwrap();
            g.throughput(Throughput::Elements(m as u64));
            g.bench_function(BenchmarkId::new("gpu_compute_alone", m), |b| {
                b.iter(|| stage.compute_only().unwrap())
            });
        }
    }
    g.finish();
}

fn render(c: &mut Criterion) {
    let rig = rig();
    let cam = Camera::looking(DVec3::ZERO, DVec3::X, 1920, 1080);
    let mut backends = vec![("cpu", Backend::cpu())];
    if let Some(gpu) = gpu() {
        backends.push(("gpu", Backend::gpu(gpu)));
    }
    let mut g = c.benchmark_group("render_1920x1080");
    g.sample_size(10);
    for n in sizes() {
        let s = synthetic(n);
        g.throughput(Throughput::Elements(n as u64));
        for (name, backend) in &backends {
            g.bench_with_input(BenchmarkId::new(*name, n), &s, |b, s| {
                b.iter(|| {
                    let mut r = Renderer::new(backend, &cam, &rig).unwrap();
                    r.draw(s).unwrap();
                    r.finish().unwrap()
                })
            });
        }
    }
    g.finish();
}

fn convert(c: &mut Criterion) {
    let rig = rig();
    let dir = tempfile::tempdir().unwrap();
    let mut g = c.benchmark_group("convert_raw_to_ply");
    g.sample_size(10);
    for n in sizes() {
        let input = dir.path().join(format!("s{n}.bin"));
        std::fs::write(&input, bytemuck::cast_slice(&synthetic(n))).unwrap();
        let output = dir.path().join("out.ply");
        g.throughput(Throughput::Elements(n as u64));
        let opts = ConvertOptions {
            rig: rig.clone(),
            ..ConvertOptions::default()
        };
        let mut backend = Backend::cpu();
        g.bench_function(BenchmarkId::new("cpu", n), |b| {
            b.iter(|| pantilt::convert_file_on(&input, &output, &mut backend, &opts).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, transform, render, convert);
criterion_main!(benches);
