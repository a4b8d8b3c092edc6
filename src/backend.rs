//! Choosing where the transform runs: `auto`, `cpu` or `gpu`.

use std::sync::Arc;

use crate::cpu;
use crate::error::Result;
use crate::gpu::{Gpu, GpuTransform};
use crate::io::Chunk;
use crate::rig::{RawLimits, Rig};
use crate::types::{Point, Sample, TransformParams};

/// Which backend the user asked for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendKind {
    /// A hardware GPU when there is one, else the CPU fast path. lavapipe and other software
    /// adapters are passed over: on the same cores the CPU path is faster.
    #[default]
    Auto,
    /// The CPU fast path (f32, all cores).
    Cpu,
    /// The GPU (any adapter, lavapipe included); an error when there is none.
    Gpu,
}

/// A ready transform backend.
pub enum Backend {
    Cpu,
    Gpu(GpuTransform),
}

impl Backend {
    /// Opens the backend `kind` asks for. For `auto`, `note` is told why the CPU was chosen
    /// when a GPU was looked for and not used.
    pub fn open(kind: BackendKind, note: &mut dyn FnMut(&str)) -> Result<Backend> {
        match kind {
            BackendKind::Cpu => Ok(Backend::Cpu),
            BackendKind::Gpu => Ok(Backend::Gpu(GpuTransform::new(Arc::new(Gpu::new()?)))),
            BackendKind::Auto => {
                if let Some(why) = Gpu::surely_absent() {
                    note(&format!("using the CPU: {why}"));
                    return Ok(Backend::Cpu);
                }
                // Look at the adapter before opening a device: opening lavapipe only to pass
                // it over would cost more than the adapter query.
                let gpu = Gpu::adapter().and_then(|adapter| {
                    let info = adapter.get_info();
                    if Gpu::is_hardware_adapter(&info) {
                        Gpu::open(&adapter).map(Some)
                    } else {
                        note(&format!(
                            "using the CPU: the only GPU adapter is {} ({:?}), a software one",
                            info.name, info.device_type
                        ));
                        Ok(None)
                    }
                });
                match gpu {
                    Ok(Some(gpu)) => Ok(Backend::Gpu(GpuTransform::new(Arc::new(gpu)))),
                    Ok(None) => Ok(Backend::Cpu),
                    Err(e) => {
                        note(&format!("using the CPU: {e}"));
                        Ok(Backend::Cpu)
                    }
                }
            }
        }
    }

    /// Opens a backend without notes.
    pub fn new(kind: BackendKind) -> Result<Backend> {
        Backend::open(kind, &mut |_| {})
    }

    /// One line saying what runs the transform.
    pub fn describe(&self) -> String {
        match self {
            Backend::Cpu => format!("cpu ({} threads)", rayon::current_num_threads()),
            Backend::Gpu(g) => format!("gpu: {}", g.gpu().describe()),
        }
    }

    /// The GPU context, when this backend has one.
    pub fn gpu(&self) -> Option<&Arc<Gpu>> {
        match self {
            Backend::Cpu => None,
            Backend::Gpu(g) => Some(g.gpu()),
        }
    }

    /// Transforms raw samples into points with the kernel constants `k`
    /// ([`Rig::kernel_params`]); `out` has one point per sample.
    pub fn transform_into(
        &mut self,
        k: &TransformParams,
        samples: &[Sample],
        out: &mut [Point],
    ) -> Result<()> {
        match self {
            Backend::Cpu => {
                cpu::fast::transform(k, samples, out);
                Ok(())
            }
            Backend::Gpu(g) => g.transform(k, samples, out),
        }
    }

    /// [`Backend::transform_into`] of a chunk, and the reason code of every sample into
    /// `codes` ([`RawLimits::code`]); whether any sample is invalid. On the GPU the CPU
    /// classifies meanwhile, and a GPU whose transfers are copies (a discrete GPU: no mapped
    /// buffers) decodes packed records itself, so it is sent the records' bytes, not 12 a
    /// sample. Where buffers are mapped (lavapipe, integrated GPUs) nothing crosses a bus
    /// and the shader's decoding would only add work (lavapipe: 21.1 against 32.7 M samples/s
    /// with 6-byte records), so the samples the reader decoded are sent.
    pub fn transform_classify(
        &mut self,
        k: &TransformParams,
        limits: &RawLimits,
        chunk: &Chunk,
        out: &mut [Point],
        codes: &mut [u8],
    ) -> Result<bool> {
        let samples = &chunk.samples;
        match self {
            Backend::Cpu => Ok(cpu::fast::transform_classify(
                k, limits, samples, out, codes,
            )),
            Backend::Gpu(g) => {
                let (done, any) = rayon::join(
                    || match &chunk.packed {
                        Some(packed) if !g.gpu().mapped => g.transform_packed(k, packed, out),
                        _ => g.transform(k, samples, out),
                    },
                    || cpu::fast::classify(limits, samples, codes),
                );
                done.map(|()| any)
            }
        }
    }

    /// Transforms raw samples into points, one per sample, in order. Invalid samples are not
    /// filtered here: a NaN sample gives a NaN point (see [`Rig::classify`]).
    pub fn transform(&mut self, rig: &Rig, samples: &[Sample]) -> Result<Vec<Point>> {
        let mut out = vec![Point::default(); samples.len()];
        self.transform_into(&rig.kernel_params(), samples, &mut out)?;
        Ok(out)
    }
}
