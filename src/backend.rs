//! Choosing where the transform runs: `auto`, `cpu` or `gpu`.

use std::str::FromStr;
use std::sync::Arc;

use crate::cpu::transform::{self as cpu, CpuKernel};
use crate::error::Result;
use crate::gpu::{Gpu, GpuOptions, GpuTransform};
use crate::kernel::{KernelParams, PackedRecords};
use crate::rig::Rig;
use crate::sample::{Point, Sample, Sweep, SweepTracker};

use rayon::prelude::*;

/// Which backend to use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BackendKind {
    /// A hardware GPU when there is one, else the CPU. lavapipe and other software adapters
    /// are passed over: on the same cores the CPU path is faster.
    #[default]
    Auto,
    /// The CPU (f32, all cores).
    Cpu,
    /// The GPU (any adapter, lavapipe included); an error when there is none.
    Gpu,
}

impl BackendKind {
    /// The names [`BackendKind::from_str`] takes.
    pub const NAMES: [&'static str; 3] = ["auto", "cpu", "gpu"];
}

impl FromStr for BackendKind {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "auto" => Ok(BackendKind::Auto),
            "cpu" => Ok(BackendKind::Cpu),
            "gpu" => Ok(BackendKind::Gpu),
            _ => Err(format!("'{s}' is not a backend (auto, cpu, gpu)")),
        }
    }
}

impl std::fmt::Display for BackendKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(Self::NAMES[*self as usize])
    }
}

/// A ready transform backend: the CPU with a kernel, or a GPU context with its buffers.
pub struct Backend {
    inner: Inner,
    /// Why `auto` chose the CPU, when it looked for a GPU.
    note: Option<String>,
}

enum Inner {
    Cpu(CpuKernel),
    Gpu(Box<GpuTransform>),
}

/// Samples as the compute stages take them: decoded, and (for packed raw records) the records
/// themselves, which a discrete GPU decodes to save upload bytes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Samples<'a> {
    /// The decoded samples.
    pub(crate) samples: &'a [Sample],
    /// The same samples as packed records, when they came as such.
    pub(crate) packed: Option<PackedRecords<'a>>,
    /// Their sweeps, where the rig's servos have backlash.
    pub(crate) sweeps: Option<&'a [Sweep]>,
}

impl<'a> From<&'a [Sample]> for Samples<'a> {
    fn from(samples: &'a [Sample]) -> Self {
        Samples {
            samples,
            packed: None,
            sweeps: None,
        }
    }
}

impl<'a> Samples<'a> {
    /// A chunk's samples as the compute stages take them.
    pub(crate) fn of(chunk: &'a crate::io::source::Chunk) -> Samples<'a> {
        Samples {
            samples: &chunk.samples,
            packed: chunk.packed_records(),
            sweeps: chunk.sweeps(),
        }
    }
}

impl Backend {
    /// The CPU with its fastest kernel.
    pub fn cpu() -> Backend {
        Backend::cpu_with(CpuKernel::default())
    }

    /// The CPU with `kernel`.
    pub fn cpu_with(kernel: CpuKernel) -> Backend {
        Backend {
            inner: Inner::Cpu(kernel),
            note: None,
        }
    }

    /// A GPU context already open.
    pub fn gpu(gpu: Arc<Gpu>) -> Backend {
        Backend {
            inner: Inner::Gpu(Box::new(GpuTransform::new(gpu))),
            note: None,
        }
    }

    /// Opens the backend `kind` asks for, the GPU chosen by `gpu`; the CPU, where it is chosen,
    /// runs `kernel`.
    pub fn open(kind: BackendKind, gpu: &GpuOptions, kernel: CpuKernel) -> Result<Backend> {
        match kind {
            BackendKind::Cpu => Ok(Backend::cpu_with(kernel)),
            BackendKind::Gpu => Ok(Backend::gpu(Arc::new(Gpu::new(gpu)?))),
            BackendKind::Auto => {
                let cpu = |why: String| Backend {
                    note: Some(format!("using the CPU: {why}")),
                    ..Backend::cpu_with(kernel)
                };
                if let Some(why) = Gpu::surely_absent(gpu) {
                    return Ok(cpu(why));
                }
                // Look at the adapter before opening a device: opening lavapipe only to pass
                // it over would cost more than the adapter query.
                let adapter = match Gpu::adapter(gpu) {
                    Ok(a) => a,
                    Err(e) => return Ok(cpu(e.to_string())),
                };
                let info = adapter.get_info();
                if !Gpu::is_hardware_adapter(&info) {
                    return Ok(cpu(format!(
                        "the only GPU adapter is {} ({:?}), a software one",
                        info.name, info.device_type
                    )));
                }
                match Gpu::open(&adapter, gpu) {
                    Ok(g) => Ok(Backend::gpu(Arc::new(g))),
                    Err(e) => Ok(cpu(e.chain())),
                }
            }
        }
    }

    /// Why `auto` chose the CPU, when it looked for a GPU and did not use one.
    pub fn note(&self) -> Option<&str> {
        self.note.as_deref()
    }

    /// One line saying what runs the transform.
    pub fn describe(&self) -> String {
        match &self.inner {
            Inner::Cpu(k) => format!(
                "cpu ({} threads{})",
                rayon::current_num_threads(),
                if k.fuses() { "" } else { ", portable kernel" }
            ),
            Inner::Gpu(g) => format!("gpu: {}", g.gpu().describe()),
        }
    }

    /// The GPU context, when this backend has one.
    pub fn gpu_context(&self) -> Option<&Arc<Gpu>> {
        match &self.inner {
            Inner::Cpu(_) => None,
            Inner::Gpu(g) => Some(g.gpu()),
        }
    }

    /// The CPU kernel, when this backend is the CPU.
    pub fn cpu_kernel(&self) -> Option<CpuKernel> {
        match &self.inner {
            Inner::Cpu(k) => Some(*k),
            Inner::Gpu(_) => None,
        }
    }

    /// [`Backend::transform`] into `out` (one point per sample), and the reason code
    /// of every sample into `codes` ([`crate::Invalid::code`], 0 for a point); whether any sample is
    /// invalid. Invalid samples' points are NaN: the one rule of every path (Python's NaN
    /// rows too). The samples are one capture, in order: with servo backlash each sample's
    /// angles depend on the ones before it.
    pub fn transform_into(
        &mut self,
        rig: &Rig,
        samples: &[Sample],
        out: &mut [Point],
        codes: &mut [u8],
    ) -> Result<bool> {
        assert_eq!(samples.len(), out.len(), "one point per sample");
        let k = KernelParams::new(rig);
        let sweeps = rig.has_backlash().then(|| SweepTracker::of(samples));
        let input = Samples {
            sweeps: sweeps.as_deref(),
            ..Samples::from(samples)
        };
        let any = self.transform_classify(&k, input, out, codes)?;
        if any {
            // In parallel: on one core this pass over every sample would take as long as
            // the transform.
            const PIECE: usize = 1 << 16;
            out.par_chunks_mut(PIECE)
                .zip(codes.par_chunks(PIECE))
                .for_each(|(points, codes)| {
                    for (p, _) in points.iter_mut().zip(codes).filter(|(_, c)| **c != 0) {
                        *p = Point::NAN;
                    }
                });
        }
        Ok(any)
    }

    /// Transforms raw samples into points (metres, the seed frame, the rig's pose applied),
    /// one per sample, in order; an invalid sample (no return, out of range, non-finite: see
    /// [`Rig::classify`]) gives a NaN point, as every path does.
    pub fn transform(&mut self, rig: &Rig, samples: &[Sample]) -> Result<Vec<Point>> {
        let mut out = vec![Point::default(); samples.len()];
        let mut codes = vec![0; samples.len()];
        self.transform_into(rig, samples, &mut out, &mut codes)?;
        Ok(out)
    }

    /// The points of raw samples with the kernel constants `k`, and the reason code of every
    /// sample into `codes` (`k.limits`); whether any sample is invalid. Invalid samples' points
    /// are whatever the arithmetic gives: the caller drops them. On the GPU the CPU classifies
    /// meanwhile, and a GPU whose transfers are copies (a discrete GPU: no mapped buffers)
    /// decodes packed records itself, so it is sent the records' bytes, not 12 a sample. Where
    /// buffers are mapped (lavapipe, integrated GPUs) nothing crosses a bus and the shader's
    /// decoding would only add work (lavapipe: 21.1 against 32.7 M samples/s with 6-byte
    /// records), so the decoded samples are sent.
    pub(crate) fn transform_classify(
        &mut self,
        k: &KernelParams,
        input: Samples,
        out: &mut [Point],
        codes: &mut [u8],
    ) -> Result<bool> {
        let (samples, sweeps) = (input.samples, input.sweeps);
        match &mut self.inner {
            Inner::Cpu(kernel) => Ok(cpu::transform_classify(
                *kernel, k, samples, sweeps, out, codes,
            )),
            Inner::Gpu(g) => {
                let mapped = g.gpu().mapped;
                let (done, any) = rayon::join(
                    || match input.packed {
                        Some(packed) if !mapped => g.transform_packed(k, packed, sweeps, out),
                        _ => g.transform_swept(k, samples, sweeps, out),
                    },
                    || cpu::classify(&k.limits, samples, codes),
                );
                done.map(|()| any)
            }
        }
    }
}
