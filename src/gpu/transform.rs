//! The transform stage on the GPU: `shaders/transform.wgsl`, CPU twin `cpu::fast::transform`.
//! Samples go up in chunks that fit one storage binding; buffers are made once and reused.

use std::sync::Arc;

use crate::error::Result;
use crate::gpu::{
    bind_buffers, buffer, buffer_entry, compute_pipeline, encode_dispatch, max_chunk, Gpu,
};
use crate::types::{Point, Sample, TransformParams};

/// The pipeline and its bind-group layout, built once per [`Gpu`].
pub(crate) struct TransformPipeline {
    pub layout: wgpu::BindGroupLayout,
    pub pipeline: wgpu::ComputePipeline,
}

impl TransformPipeline {
    pub fn new(device: &wgpu::Device) -> Self {
        use wgpu::BufferBindingType as B;
        let (layout, pipeline) = compute_pipeline(
            device,
            "transform",
            crate::gpu::shaders::transform(),
            &[
                buffer_entry(0, B::Uniform),
                buffer_entry(1, B::Storage { read_only: true }),
                buffer_entry(2, B::Storage { read_only: false }),
            ],
        );
        TransformPipeline { layout, pipeline }
    }
}

/// Buffers for chunks of up to `capacity` samples. With mapped storage buffers the samples
/// are written and the points read in place; otherwise through a staging upload and a
/// readback copy.
struct Buffers {
    capacity: usize,
    params: wgpu::Buffer,
    samples: wgpu::Buffer,
    points: wgpu::Buffer,
    /// `None` when `points` itself is mapped.
    readback: Option<wgpu::Buffer>,
    bind_group: wgpu::BindGroup,
}

/// Transforms samples on a [`Gpu`]. Holds its buffers between calls.
pub struct GpuTransform {
    gpu: Arc<Gpu>,
    buffers: Option<Buffers>,
    max_chunk: usize,
    max_groups_per_dim: u32,
}

impl GpuTransform {
    pub fn new(gpu: Arc<Gpu>) -> Self {
        let limits = gpu.device.limits();
        GpuTransform {
            max_groups_per_dim: limits.max_compute_workgroups_per_dimension,
            gpu,
            buffers: None,
            max_chunk: max_chunk(&limits),
        }
    }

    /// The context this stage runs on.
    pub fn gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    /// The most samples one dispatch takes (set by the storage binding limit).
    pub fn max_chunk(&self) -> usize {
        self.max_chunk
    }

    /// Lowers the chunk size and the workgroups per dimension, so that tests reach the
    /// chunking and 2-D dispatch paths with small inputs. Values above the device's are ignored.
    pub fn set_limits_for_test(&mut self, max_chunk: usize, max_groups_per_dim: u32) {
        self.max_chunk = self.max_chunk.min(max_chunk.max(1));
        self.max_groups_per_dim = self.max_groups_per_dim.min(max_groups_per_dim.max(1));
        self.buffers = None;
    }

    fn buffers(&mut self, n: usize) -> &Buffers {
        if self.buffers.as_ref().is_none_or(|b| b.capacity < n) {
            let device = &self.gpu.device;
            let bytes = (n.max(1) * 12) as u64;
            let buffer = |label, size, usage| buffer(device, label, size, usage);
            use wgpu::BufferUsages as U;
            let mapped = self.gpu.mapped;
            let params = buffer("params", 80, U::UNIFORM | U::COPY_DST);
            let (samples, points, readback) = if mapped {
                (
                    buffer("samples", bytes, U::STORAGE | U::MAP_WRITE),
                    buffer("points", bytes, U::STORAGE | U::MAP_READ),
                    None,
                )
            } else {
                (
                    buffer("samples", bytes, U::STORAGE | U::COPY_DST),
                    buffer("points", bytes, U::STORAGE | U::COPY_SRC),
                    Some(buffer("readback", bytes, U::MAP_READ | U::COPY_DST)),
                )
            };
            let bind_group = bind_buffers(
                device,
                "transform",
                &self.gpu.transform.layout,
                &[&params, &samples, &points],
            );
            self.buffers = Some(Buffers {
                capacity: n.max(1),
                params,
                samples,
                points,
                readback,
                bind_group,
            });
        }
        self.buffers.as_ref().unwrap()
    }

    /// Transforms `samples` into `out` (same length), chunk by chunk.
    pub fn transform(
        &mut self,
        k: &TransformParams,
        samples: &[Sample],
        out: &mut [Point],
    ) -> Result<()> {
        assert_eq!(samples.len(), out.len(), "one output point per sample");
        let chunk = self.max_chunk.min(samples.len()).max(1);
        for (s, o) in samples.chunks(chunk).zip(out.chunks_mut(chunk)) {
            self.transform_chunk(k, s, o)?;
        }
        Ok(())
    }

    fn transform_chunk(
        &mut self,
        k: &TransformParams,
        samples: &[Sample],
        out: &mut [Point],
    ) -> Result<()> {
        let n = samples.len();
        let max_groups = self.max_groups_per_dim;
        let gpu = self.gpu.clone();
        let b = self.buffers(n);
        let params = TransformParams {
            count: n as u32,
            ..*k
        };
        gpu.queue
            .write_buffer(&b.params, 0, bytemuck::bytes_of(&params));
        match &b.readback {
            None => gpu.write_mapped(&b.samples, bytemuck::cast_slice(samples))?,
            Some(_) => gpu
                .queue
                .write_buffer(&b.samples, 0, bytemuck::cast_slice(samples)),
        }
        let mut encoder = gpu.device.create_command_encoder(&Default::default());
        encode_dispatch(
            &mut encoder,
            &gpu.transform.pipeline,
            &b.bind_group,
            n,
            max_groups,
        )?;
        let bytes = (n * 12) as u64;
        let from = match &b.readback {
            Some(readback) => {
                encoder.copy_buffer_to_buffer(&b.points, 0, readback, 0, bytes);
                readback
            }
            None => &b.points,
        };
        gpu.queue.submit([encoder.finish()]);
        gpu.read_back(from, bytemuck::cast_slice_mut(out))
    }

    /// Dispatches the shader over the first `n` samples already on the device and waits:
    /// the compute-alone rate, for benchmarks.
    pub fn compute_only(&mut self, k: &TransformParams, n: usize) -> Result<()> {
        let n = n.min(self.max_chunk);
        let max_groups = self.max_groups_per_dim;
        let gpu = self.gpu.clone();
        let b = self.buffers(n);
        let params = TransformParams {
            count: n as u32,
            ..*k
        };
        gpu.queue
            .write_buffer(&b.params, 0, bytemuck::bytes_of(&params));
        let mut encoder = gpu.device.create_command_encoder(&Default::default());
        encode_dispatch(
            &mut encoder,
            &gpu.transform.pipeline,
            &b.bind_group,
            n,
            max_groups,
        )?;
        gpu.queue.submit([encoder.finish()]);
        gpu.wait()
    }
}
