//! The depth render on the GPU: `shaders/render_main.wgsl`, CPU twin `cpu::render`. Raw
//! samples go up piece by piece, each written while the one before draws; transform,
//! projection and the nearest-depth test all run in one dispatch, and only the finished depth
//! buffer comes back.

use std::sync::Arc;

use rayon::prelude::*;

/// A type's size as a buffer size.
fn size_of<T>() -> u64 {
    std::mem::size_of::<T>() as u64
}

use crate::camera::CameraError;
use crate::camera::CameraParams;
use crate::cpu::render::EMPTY;
use crate::error::Result;
use crate::gpu::{
    bind_buffers, buffer, buffer_entry, compute_pipeline, encode_dispatch, max_chunk, Gpu,
};
use crate::kernel::KernelParams;
use crate::sample::{Sample, Sweep};

/// The depth pipeline and its layout, built once per [`Gpu`].
pub(crate) struct DepthPipeline {
    pub layout: wgpu::BindGroupLayout,
    pub pipeline: crate::gpu::Pipelines,
}

impl DepthPipeline {
    pub(crate) fn new(device: &wgpu::Device) -> Self {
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
                buffer_entry(4, B::Storage { read_only: true }),
            ],
        );
        DepthPipeline { layout, pipeline }
    }
}

/// Sets of sample buffers used in turn: while one piece draws, the next is written.
const SLOTS: usize = 2;

/// A call is cut into at least this many pieces when that leaves each at least
/// [`MIN_PIECE`] samples, so that the uploads and the drawing overlap.
const PIECES: usize = 8;

/// The smallest piece worth its own submission.
const MIN_PIECE: usize = 1 << 16;

/// A sample buffer and its bind group.
struct Slot {
    capacity: usize,
    samples: wgpu::Buffer,
    /// The samples' sweeps, one byte each (read where the rig has backlash).
    sweeps: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    /// The submission that last read it.
    last_use: Option<wgpu::SubmissionIndex>,
}

/// One depth image being drawn on the GPU. The buffer holds the inverted depth bits
/// (`!bits`, kept with `atomicMax`), so that the zeros a new buffer starts with are "nothing
/// here": no upload before the first sample.
pub struct GpuDepth {
    gpu: Arc<Gpu>,
    pixels: usize,
    params: wgpu::Buffer,
    camera: wgpu::Buffer,
    depth: wgpu::Buffer,
    slots: Vec<Slot>,
    /// The slot the next piece goes to.
    next: usize,
    /// The samples [`GpuDepth::stage_for_compute`] left in the first slot, and their kernel
    /// constants.
    staged: (usize, KernelParams),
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
        // wgpu zeroes a new buffer: every pixel starts empty.
        let depth = buffer("depth", depth_bytes, U::STORAGE | U::COPY_SRC);
        gpu.queue.write_buffer(&camera, 0, bytemuck::bytes_of(cam));
        Ok(GpuDepth {
            max_chunk: max_chunk(&limits),
            max_groups_per_dim: limits.max_compute_workgroups_per_dimension,
            gpu,
            pixels,
            params,
            camera,
            depth,
            slots: Vec::new(),
            next: 0,
            staged: (0, KernelParams::default()),
        })
    }

    /// Makes sure every slot holds at least `n` samples.
    fn ensure_slots(&mut self, n: usize) -> Result<()> {
        if self.slots.first().is_some_and(|s| s.capacity >= n) {
            return Ok(());
        }
        // Buffers still read by submitted work are dropped only once it is done.
        self.gpu.wait()?;
        let device = &self.gpu.device;
        use wgpu::BufferUsages as U;
        let usage = if self.gpu.mapped {
            U::STORAGE | U::MAP_WRITE
        } else {
            U::STORAGE | U::COPY_DST
        };
        self.slots = (0..SLOTS)
            .map(|_| {
                let samples = buffer(device, "samples", (n * 12) as u64, usage);
                let sweeps = buffer(device, "sweeps", n.next_multiple_of(4) as u64, usage);
                let bind_group = bind_buffers(
                    device,
                    "depth",
                    &self.gpu.depth.layout,
                    &[&self.params, &samples, &self.depth, &self.camera, &sweeps],
                );
                Slot {
                    capacity: n,
                    samples,
                    sweeps,
                    bind_group,
                    last_use: None,
                }
            })
            .collect();
        self.next = 0;
        self.staged = (0, KernelParams::default());
        Ok(())
    }

    /// Draws raw samples into the image, piece by piece, two in flight: a piece is written
    /// while the one before it draws. Returns once the last piece is submitted.
    pub fn draw(&mut self, k: &KernelParams, samples: &[Sample]) -> Result<()> {
        self.draw_swept(k, samples, None)
    }

    /// [`GpuDepth::draw`] with each sample's sweep, for a rig whose servos have backlash.
    pub fn draw_swept(
        &mut self,
        k: &KernelParams,
        samples: &[Sample],
        sweeps: Option<&[Sweep]>,
    ) -> Result<()> {
        if samples.is_empty() {
            return Ok(());
        }
        if let Some(s) = sweeps {
            assert_eq!(s.len(), samples.len(), "one sweep per sample");
        }
        let sweeps = sweeps.filter(|_| k.has_backlash != 0);
        let piece = samples
            .len()
            .div_ceil(PIECES)
            .max(MIN_PIECE)
            .min(samples.len())
            .min(self.max_chunk)
            .max(1);
        self.ensure_slots(piece)?;
        for (p, s) in samples.chunks(piece).enumerate() {
            let gpu = &self.gpu;
            let slot = &mut self.slots[self.next];
            let last_use = slot.last_use.take();
            if !gpu.mapped {
                // Bounds the staging memory of queued uploads to the pieces in flight.
                if let Some(index) = &last_use {
                    gpu.wait_for(Some(index.clone()))?;
                }
            }
            // Mapped, the upload waits for the slot's last piece itself.
            if let Some(sweeps) = sweeps {
                let these = &sweeps[p * piece..p * piece + s.len()];
                gpu.upload(&slot.sweeps, bytemuck::cast_slice(these), last_use.clone())?;
            }
            gpu.upload(&slot.samples, bytemuck::cast_slice(s), last_use)?;
            let params = KernelParams {
                count: s.len() as u32,
                ..*k
            };
            gpu.queue
                .write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
            let mut encoder = gpu.device.create_command_encoder(&Default::default());
            encode_dispatch(
                gpu,
                &mut encoder,
                gpu.depth.pipeline.get(k),
                &slot.bind_group,
                s.len(),
                self.max_groups_per_dim,
            )?;
            slot.last_use = Some(gpu.queue.submit([encoder.finish()]));
            self.next = (self.next + 1) % SLOTS;
        }
        Ok(())
    }

    /// Uploads the first [`max_chunk`](Self::max_chunk) of `samples` (at most) as one piece
    /// for [`compute_only`](Self::compute_only); returns how many.
    pub fn stage_for_compute(&mut self, k: &KernelParams, samples: &[Sample]) -> Result<usize> {
        let n = samples.len().min(self.max_chunk);
        self.ensure_slots(n.max(1))?;
        self.gpu.wait()?;
        let slot = &mut self.slots[0];
        self.gpu
            .upload(&slot.samples, bytemuck::cast_slice(&samples[..n]), None)?;
        let params = KernelParams {
            count: n as u32,
            ..*k
        };
        self.gpu
            .queue
            .write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
        self.gpu.wait()?;
        self.staged = (n, *k);
        Ok(n)
    }

    /// Draws the samples [`stage_for_compute`](Self::stage_for_compute) left on the device
    /// and waits: the compute-alone rate, for benchmarks. The image keeps its nearest depths.
    pub fn compute_only(&mut self) -> Result<()> {
        let (gpu, (n, k)) = (&self.gpu, self.staged);
        let mut encoder = gpu.device.create_command_encoder(&Default::default());
        encode_dispatch(
            gpu,
            &mut encoder,
            gpu.depth.pipeline.get(&k),
            &self.slots[0].bind_group,
            n,
            self.max_groups_per_dim,
        )?;
        gpu.queue.submit([encoder.finish()]);
        gpu.wait()
    }

    /// The most samples one dispatch takes (set by the storage binding limit).
    pub fn max_chunk(&self) -> usize {
        self.max_chunk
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
        // Back from the inverted bits: 0 (empty) becomes EMPTY.
        const _: () = assert!(!0u32 == EMPTY);
        out.par_iter_mut().for_each(|b| *b = !*b);
        Ok(out)
    }
}
