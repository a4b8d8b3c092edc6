//! `pantilt bench`: the speed of every stage on this machine, in M samples/s, beside the
//! ceiling measured in the same run — a multi-threaded memory copy of the same bytes (12 in,
//! 12 out per sample) — so the figures mean something on any machine.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Result;
use pantilt::cpu::reference;
use pantilt::hooks::cpu::{transform as cpu_transform, transform_serial};
use pantilt::hooks::scene::{packed, room_scan, synthetic};
use pantilt::hooks::{camera_params, packed_records, GpuDepth, GpuTransform, KernelParams};
use pantilt::{Backend, Camera, CpuKernel, Gpu, Point, Renderer, Rig, Sample};
use rayon::prelude::*;

use super::args::Bench;
use super::env::Env;

pub fn run(b: Bench, env: &Env) -> Result<()> {
    let gpu = if b.no_gpu {
        None
    } else {
        match Gpu::new(&env.gpu) {
            Ok(g) => Some(Arc::new(g)),
            Err(e) => {
                eprintln!("pantilt bench: no GPU stages: {}", e.chain());
                None
            }
        }
    };
    eprintln!(
        "pantilt bench: {} samples, median of {} runs, {} threads",
        b.samples,
        b.runs,
        rayon::current_num_threads()
    );
    let rows = measure(b.samples, b.runs, gpu, &mut |line| eprintln!("  {line}"))?;
    println!("{}", table(&rows));
    Ok(())
}

/// One measured stage.
#[derive(Clone, Debug)]
struct Row {
    /// What was measured.
    stage: String,
    /// Samples per run.
    samples: usize,
    /// The median run's wall time.
    median: Duration,
    /// The rate of the row this one is compared with (a render with its transform), measured
    /// in the same run.
    versus: Option<(String, f64)>,
}

impl Row {
    /// Millions of samples per second.
    fn rate(&self) -> f64 {
        self.samples as f64 / self.median.as_secs_f64() / 1e6
    }
}

/// The median wall time of `runs` calls, after one warm-up call.
fn median(runs: usize, mut f: impl FnMut() -> pantilt::Result<()>) -> Result<Duration> {
    f()?;
    let mut t: Vec<Duration> = (0..runs.max(1))
        .map(|_| {
            let s = Instant::now();
            f().map(|_| s.elapsed())
        })
        .collect::<pantilt::Result<_>>()?;
    t.sort();
    Ok(t[t.len() / 2])
}

/// Copies `src` into `dst` on all cores: the memory ceiling of a stage that reads and writes
/// the same bytes.
fn parallel_copy(src: &[Sample], dst: &mut [Point]) {
    let dst: &mut [Sample] = bytemuck::cast_slice_mut(dst);
    dst.par_chunks_mut(1 << 16)
        .zip(src.par_chunks(1 << 16))
        .for_each(|(d, s)| d.copy_from_slice(s));
}

/// Runs every stage on `n` samples, `runs` times each, and returns the rows: the ceiling
/// first.
fn measure(
    n: usize,
    runs: usize,
    gpu: Option<Arc<Gpu>>,
    note: &mut dyn FnMut(&str),
) -> Result<Vec<Row>> {
    let rig = Rig {
        pan_translation: [0.0, 0.0, 0.08],
        tilt_translation: [0.03, 0.01, 0.04],
        ..Rig::default()
    };
    let k = KernelParams::new(&rig);
    let samples = synthetic(n);
    let mut out = vec![Point::default(); n];
    let mut rows = Vec::new();
    let mut row = |stage: &str, samples: usize, median: Duration, note: &mut dyn FnMut(&str)| {
        let r = Row {
            stage: stage.into(),
            samples,
            median,
            versus: None,
        };
        note(&format!("{:<40} {:>9.1} M samples/s", r.stage, r.rate()));
        rows.push(r);
        rows.len() - 1
    };
    let t = median(runs, || {
        parallel_copy(&samples, &mut out);
        Ok(())
    })?;
    row("memory copy of the same bytes (ceiling)", n, t, note);
    let small = n.min(1 << 20);
    let t = median(runs, || {
        reference::transform(&rig, &samples[..small], &mut out[..small]);
        Ok(())
    })?;
    row("cpu reference (f64, 1 thread)", small, t, note);
    let t = median(runs, || {
        transform_serial(CpuKernel::Fastest, &k, &samples, None, &mut out);
        Ok(())
    })?;
    row("cpu fast, 1 thread", n, t, note);
    let threads = rayon::current_num_threads();
    let t = median(runs, || {
        cpu_transform(CpuKernel::Fastest, &k, &samples, &mut out);
        Ok(())
    })?;
    let cpu_transform_row = row(&format!("cpu fast, {threads} threads"), n, t, note);
    let t = median(runs, || {
        cpu_transform(CpuKernel::Portable, &k, &samples, &mut out);
        Ok(())
    })?;
    row(
        &format!("cpu portable kernel (no FMA), {threads} threads"),
        n,
        t,
        note,
    );
    // Renders: the whole job of a `Renderer` (a new image, every sample drawn, the image
    // finished), at a large and a small size (cache misses against contention on few pixels).
    let mut renders = Vec::new();
    let camera = |w, h| Camera {
        fov_deg: 90.0,
        ..Camera::looking(pantilt::DVec3::ZERO, pantilt::DVec3::X, w, h)
    };
    for (w, h) in [(1920, 1080), (64, 64)] {
        let cam = camera(w, h);
        let t = median(runs, || {
            let mut r = Renderer::new(&Backend::cpu(), &cam, &rig)?;
            r.draw(&samples)?;
            r.finish().map(|_| ())
        })?;
        let i = row(
            &format!("cpu depth render {w}x{h}, {threads} threads"),
            n,
            t,
            note,
        );
        renders.push((i, cpu_transform_row));
    }
    let (room, start) = room_scan(n.min(1 << 20));
    let opts = pantilt::CalibrateOptions::default();
    let t = median(runs.min(3), || {
        pantilt::calibrate(&room, &start, &opts).map(|_| ())
    })?;
    row(
        "calibrate 4 terms from a room scan (1 cm noise)",
        room.len(),
        t,
        note,
    );
    if let Some(gpu) = gpu {
        let name = gpu.info.name.clone();
        let mut stage = GpuTransform::new(gpu.clone());
        let t = median(runs, || stage.transform(&k, &samples, &mut out))?;
        let gpu_transform = row(&format!("gpu transform end to end ({name})"), n, t, note);
        let chunk = stage.stage_for_compute(&k, &samples)?;
        let t = median(runs, || stage.compute_only())?;
        let gpu_compute = row(
            &format!("gpu transform compute alone ({name})"),
            chunk,
            t,
            note,
        );
        // Packed records: decoded on the GPU (6 bytes uploaded a sample), and the same
        // records decoded on the CPU beforehand (12 bytes uploaded; the decoding not timed).
        let (packed_rig, chunk) = packed(&samples)?;
        let (pk, records) = (
            KernelParams::new(&packed_rig),
            packed_records(&chunk).unwrap(),
        );
        let t = median(runs, || {
            stage.transform_packed(&pk, records, None, &mut out)
        })?;
        row(
            &format!("gpu transform end to end, 6-byte records decoded on the gpu ({name})"),
            n,
            t,
            note,
        );
        let t = median(runs, || stage.transform(&pk, &chunk.samples, &mut out))?;
        row(
            &format!("gpu transform end to end, the same records decoded first ({name})"),
            n,
            t,
            note,
        );
        drop(stage);
        let backend = Backend::gpu(gpu.clone());
        let cam = camera(1920, 1080);
        let t = median(runs, || {
            let mut r = Renderer::new(&backend, &cam, &rig)?;
            r.draw(&samples)?;
            r.finish().map(|_| ())
        })?;
        let i = row(
            &format!("gpu depth render 1920x1080 end to end ({name})"),
            n,
            t,
            note,
        );
        renders.push((i, gpu_transform));
        let mut depth = GpuDepth::new(gpu, &camera_params(&cam)?)?;
        let chunk = depth.stage_for_compute(&k, &samples)?;
        let t = median(runs, || depth.compute_only())?;
        let i = row(
            &format!("gpu depth render 1920x1080 compute alone ({name})"),
            chunk,
            t,
            note,
        );
        renders.push((i, gpu_compute));
    }
    for (render, transform) in renders {
        let versus = (rows[transform].stage.clone(), rows[transform].rate());
        rows[render].versus = Some(versus);
    }
    Ok(rows)
}

/// The rows as a Markdown table with each rate's share of the ceiling.
fn table(rows: &[Row]) -> String {
    let ceiling = rows.first().map_or(1.0, Row::rate);
    let mut s = String::from(
        "| stage | samples | M samples/s | of the ceiling | of its transform |\n\
         | --- | ---: | ---: | ---: | ---: |\n",
    );
    for r in rows {
        let versus = r.versus.as_ref().map_or(String::new(), |(_, rate)| {
            format!("{:.0}%", 100.0 * r.rate() / rate)
        });
        s += &format!(
            "| {} | {} | {:.1} | {:.0}% | {versus} |\n",
            r.stage,
            r.samples,
            r.rate(),
            100.0 * r.rate() / ceiling
        );
    }
    s
}
