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
    let on = Inputs {
        k: KernelParams::new(&rig),
        rig,
        samples: synthetic(n),
        runs,
    };
    let mut out = vec![Point::default(); n];
    let mut table = Table {
        rows: Vec::new(),
        note,
    };
    let cpu_transform = cpu_stages(&mut table, &on, &mut out)?;
    // Each render's row with the transform it is compared with.
    let mut renders = cpu_renders(&mut table, &on, cpu_transform)?;
    let (room, start) = room_scan(n.min(1 << 20));
    let opts = pantilt::CalibrateOptions::default();
    let t = median(runs.min(3), || {
        pantilt::calibrate(&room, &start, &opts).map(|_| ())
    })?;
    table.add(
        "calibrate 4 terms from a room scan (1 cm noise)",
        room.len(),
        t,
    );
    if let Some(gpu) = gpu {
        renders.extend(gpu_stages(&mut table, &on, gpu, &mut out)?);
    }
    let mut rows = table.rows;
    for (render, transform) in renders {
        let versus = (rows[transform].stage.clone(), rows[transform].rate());
        rows[render].versus = Some(versus);
    }
    Ok(rows)
}

/// What every stage runs on.
struct Inputs {
    rig: Rig,
    k: KernelParams,
    samples: Vec<Sample>,
    runs: usize,
}

/// The rows so far, each said as it is measured.
struct Table<'a> {
    rows: Vec<Row>,
    note: &'a mut dyn FnMut(&str),
}

impl Table<'_> {
    /// Adds a stage's row and returns its index.
    fn add(&mut self, stage: &str, samples: usize, median: Duration) -> usize {
        let r = Row {
            stage: stage.into(),
            samples,
            median,
            versus: None,
        };
        (self.note)(&format!("{:<40} {:>9.1} M samples/s", r.stage, r.rate()));
        self.rows.push(r);
        self.rows.len() - 1
    }
}

/// The memory ceiling and the CPU transforms; the row of the fast kernel on all cores.
fn cpu_stages(table: &mut Table, on: &Inputs, out: &mut [Point]) -> Result<usize> {
    let (n, runs, samples, k) = (on.samples.len(), on.runs, &on.samples[..], &on.k);
    let t = median(runs, || {
        parallel_copy(samples, out);
        Ok(())
    })?;
    table.add("memory copy of the same bytes (ceiling)", n, t);
    let small = n.min(1 << 20);
    let t = median(runs, || {
        reference::transform(&on.rig, &samples[..small], &mut out[..small]);
        Ok(())
    })?;
    table.add("cpu reference (f64, 1 thread)", small, t);
    let t = median(runs, || {
        transform_serial(CpuKernel::Fastest, k, samples, None, out);
        Ok(())
    })?;
    table.add("cpu fast, 1 thread", n, t);
    let threads = rayon::current_num_threads();
    let t = median(runs, || {
        cpu_transform(CpuKernel::Fastest, k, samples, out);
        Ok(())
    })?;
    let fast = table.add(&format!("cpu fast, {threads} threads"), n, t);
    let t = median(runs, || {
        cpu_transform(CpuKernel::Portable, k, samples, out);
        Ok(())
    })?;
    let portable = format!("cpu portable kernel (no FMA), {threads} threads");
    table.add(&portable, n, t);
    Ok(fast)
}

/// The camera of the renders: 90° across, looking along x.
fn camera(w: u32, h: u32) -> Camera {
    Camera {
        fov_deg: 90.0,
        ..Camera::looking(pantilt::DVec3::ZERO, pantilt::DVec3::X, w, h)
    }
}

/// Renders on the CPU: the whole job of a `Renderer` (a new image, every sample drawn, the
/// image finished), at a large and a small size (cache misses against contention on few
/// pixels); each row with `transform`'s, to compare with.
fn cpu_renders(table: &mut Table, on: &Inputs, transform: usize) -> Result<Vec<(usize, usize)>> {
    let threads = rayon::current_num_threads();
    let mut renders = Vec::new();
    for (w, h) in [(1920, 1080), (64, 64)] {
        let cam = camera(w, h);
        let t = median(on.runs, || {
            let mut r = Renderer::new(&Backend::cpu(), &cam, &on.rig)?;
            r.draw(&on.samples)?;
            r.finish().map(|_| ())
        })?;
        let stage = format!("cpu depth render {w}x{h}, {threads} threads");
        renders.push((table.add(&stage, on.samples.len(), t), transform));
    }
    Ok(renders)
}

/// The GPU's transform (end to end, compute alone, packed records decoded there or before)
/// and depth render; the renders' rows with the transforms they compare with.
fn gpu_stages(
    table: &mut Table,
    on: &Inputs,
    gpu: Arc<Gpu>,
    out: &mut [Point],
) -> Result<Vec<(usize, usize)>> {
    let (n, runs, samples, k) = (on.samples.len(), on.runs, &on.samples[..], &on.k);
    let name = gpu.info.name.clone();
    let mut stage = GpuTransform::new(gpu.clone());
    let t = median(runs, || stage.transform(k, samples, out))?;
    let gpu_transform = table.add(&format!("gpu transform end to end ({name})"), n, t);
    let chunk = stage.stage_for_compute(k, samples)?;
    let t = median(runs, || stage.compute_only())?;
    let gpu_compute = table.add(&format!("gpu transform compute alone ({name})"), chunk, t);
    // Packed records: decoded on the GPU (6 bytes uploaded a sample), and the same records
    // decoded on the CPU beforehand (12 bytes uploaded; the decoding not timed).
    let (packed_rig, chunk) = packed(samples)?;
    let (pk, records) = (
        KernelParams::new(&packed_rig),
        packed_records(&chunk).unwrap(),
    );
    let t = median(runs, || stage.transform_packed(&pk, records, None, out))?;
    let what = format!("gpu transform end to end, 6-byte records decoded on the gpu ({name})");
    table.add(&what, n, t);
    let t = median(runs, || stage.transform(&pk, &chunk.samples, out))?;
    let what = format!("gpu transform end to end, the same records decoded first ({name})");
    table.add(&what, n, t);
    drop(stage);
    let backend = Backend::gpu(gpu.clone());
    let cam = camera(1920, 1080);
    let t = median(runs, || {
        let mut r = Renderer::new(&backend, &cam, &on.rig)?;
        r.draw(samples)?;
        r.finish().map(|_| ())
    })?;
    let render = table.add(
        &format!("gpu depth render 1920x1080 end to end ({name})"),
        n,
        t,
    );
    let mut depth = GpuDepth::new(gpu, &camera_params(&cam)?)?;
    let chunk = depth.stage_for_compute(k, samples)?;
    let t = median(runs, || depth.compute_only())?;
    let what = format!("gpu depth render 1920x1080 compute alone ({name})");
    let compute = table.add(&what, chunk, t);
    Ok(vec![(render, gpu_transform), (compute, gpu_compute)])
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
