//! The depth render on the GPU: `shaders/render_main.wgsl`, CPU twin `cpu::render`. Raw
//! samples go up chunk by chunk; transform, projection and the nearest-depth test all run in
//! one dispatch, and only the finished depth buffer comes back.

use std::sync::Arc;

/// A type's size as a buffer size.
fn size_of<T>() -> u64 {
    std::mem::size_of::<T>() as u64
}

use crate::camera::CameraParams;
use crate::cpu::render::EMPTY;
use crate::error::{CameraError, Result};
use crate::gpu::{
    bind_buffers, buffer, buffer_entry, compute_pipeline, encode_dispatch, max_chunk, Gpu,
};
use crate::kernel::KernelParams;
use crate::sample::Sample;

/// The depth pipeline and its layout, built once per [`Gpu`].
pub(crate) struct DepthPipeline {
    pub layout: wgpu::BindGroupLayout,
    pub pipeline: wgpu::ComputePipeline,
}

impl DepthPipeline {
    pub fn new(device: &wgpu::Device) -> Self {
        use wgpu::BufferBindingType as B;
        let (layout, pipeline) = compute_pipeline(
            device,
            "depth",
            crate::gpu::shaders::depth(),
            &[
                buffer_entry(0, B::Uniform),
                buffer_entry(1, B::Storage { read_only: true }),
                buffer_entry(2, B::Storage { read_only: false }),
                buffer_entry(3, B::Uniform),
            ],
        );
        DepthPipeline { layout, pipeline }
    }
}

/// One depth image being drawn on the GPU.
pub struct GpuDepth {
    gpu: Arc<Gpu>,
    pixels: usize,
    params: wgpu::Buffer,
    camera: wgpu::Buffer,
    depth: wgpu::Buffer,
    samples: Option<(usize, wgpu::Buffer, wgpu::BindGroup)>,
    max_chunk: usize,
    max_groups_per_dim: u32,
}

impl GpuDepth {
    /// An empty depth image for `cam`.
    pub fn new(gpu: Arc<Gpu>, cam: &CameraParams) -> Result<GpuDepth> {
        let device = &gpu.device;
        let limits = device.limits();
        let pixels = cam.width as usize * cam.height as usize;
        let depth_bytes = (pixels * 4) as u64;
        if depth_bytes > limits.max_storage_buffer_binding_size {
            return Err(CameraError::TooLargeForGpu {
                width: cam.width,
                height: cam.height,
                limit: limits.max_storage_buffer_binding_size,
            }
            .into());
        }
        let buffer = |label, size, usage| buffer(device, label, size, usage);
        use wgpu::BufferUsages as U;
        let params = buffer(
            "params",
            size_of::<KernelParams>(),
            U::UNIFORM | U::COPY_DST,
        );
        let camera = buffer(
            "camera",
            size_of::<CameraParams>(),
            U::UNIFORM | U::COPY_DST,
        );
        let depth = buffer("depth", depth_bytes, U::STORAGE | U::COPY_SRC | U::COPY_DST);
        gpu.queue.write_buffer(&camera, 0, bytemuck::bytes_of(cam));
        gpu.queue
            .write_buffer(&depth, 0, bytemuck::cast_slice(&vec![EMPTY; pixels]));
        Ok(GpuDepth {
            max_chunk: max_chunk(&limits),
            max_groups_per_dim: limits.max_compute_workgroups_per_dimension,
            gpu,
            pixels,
            params,
            camera,
            depth,
            samples: None,
        })
    }

    fn bind(&mut self, n: usize) -> &(usize, wgpu::Buffer, wgpu::BindGroup) {
        if self.samples.as_ref().is_none_or(|s| s.0 < n) {
            let device = &self.gpu.device;
            let buf = buffer(
                device,
                "samples",
                (n.max(1) * 12) as u64,
                wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            );
            let bg = bind_buffers(
                device,
                "depth",
                &self.gpu.depth.layout,
                &[&self.params, &buf, &self.depth, &self.camera],
            );
            self.samples = Some((n.max(1), buf, bg));
        }
        self.samples.as_ref().unwrap()
    }

    /// Draws raw samples into the image.
    pub fn draw(&mut self, k: &KernelParams, samples: &[Sample]) -> Result<()> {
        let chunk = self.max_chunk.min(samples.len()).max(1);
        for s in samples.chunks(chunk) {
            let n = s.len();
            let max_groups = self.max_groups_per_dim;
            let gpu = self.gpu.clone();
            let params = KernelParams {
                count: n as u32,
                ..*k
            };
            gpu.queue
                .write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
            let (_, buf, bg) = self.bind(n);
            gpu.queue.write_buffer(buf, 0, bytemuck::cast_slice(s));
            let mut encoder = gpu.device.create_command_encoder(&Default::default());
            encode_dispatch(&gpu, &mut encoder, &gpu.depth.pipeline, bg, n, max_groups)?;
            gpu.queue.submit([encoder.finish()]);
            // Waiting here bounds the staging memory of queued uploads to one chunk.
            gpu.wait()?;
        }
        Ok(())
    }

    /// The depth buffer as f32 bits per pixel ([`EMPTY`] where nothing was drawn).
    pub fn finish(self) -> Result<Vec<u32>> {
        let gpu = &self.gpu;
        let bytes = (self.pixels * 4) as u64;
        let readback = buffer(
            &gpu.device,
            "depth readback",
            bytes,
            wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        );
        let mut encoder = gpu.device.create_command_encoder(&Default::default());
        encoder.copy_buffer_to_buffer(&self.depth, 0, &readback, 0, bytes);
        gpu.queue.submit([encoder.finish()]);
        let mut out = vec![0u32; self.pixels];
        gpu.read_back(&readback, bytemuck::cast_slice_mut(&mut out), None)?;
        Ok(out)
    }
}
