//! The transform stage on the GPU: `shaders/transform_main.wgsl` (and `transform_packed_main.wgsl`
//! for packed records), CPU twin `cpu::transform::transform`.
//! Samples go up in chunks that fit one storage binding; buffers are made once and reused.

use std::sync::Arc;

use crate::error::Result;
use crate::gpu::{
    bind_buffers, buffer, buffer_entry, compute_pipeline, encode_dispatch, max_chunk, max_chunk_of,
    Gpu,
};
use crate::kernel::{KernelParams, PackedRecords, RecordLayout};
use crate::sample::{Point, Sample, Sweep};

/// The pipeline and its bind-group layout, built once per [`Gpu`].
pub(crate) struct TransformPipeline {
    pub layout: wgpu::BindGroupLayout,
    pub pipeline: crate::gpu::Pipelines,
}

impl TransformPipeline {
    /// The stage on decoded samples (`packed` false) or on packed records.
    pub(crate) fn new(device: &wgpu::Device, packed: bool) -> Self {
        use wgpu::BufferBindingType as B;
        let mut entries = vec![
            buffer_entry(0, B::Uniform),
            buffer_entry(1, B::Storage { read_only: true }),
            buffer_entry(2, B::Storage { read_only: false }),
        ];
        // The sweeps come last: binding 3, or 4 after the record layout.
        let (label, source) = if packed {
            entries.push(buffer_entry(3, B::Uniform));
            entries.push(buffer_entry(4, B::Storage { read_only: true }));
            ("transform_packed", crate::gpu::shaders::transform_packed())
        } else {
            entries.push(buffer_entry(3, B::Storage { read_only: true }));
            ("transform", crate::gpu::shaders::transform())
        };
        let (layout, pipeline) = compute_pipeline(device, label, source, &entries);
        TransformPipeline { layout, pipeline }
    }
}

/// What a call uploads: decoded samples, or packed records for the shader to decode.
#[derive(Clone, Copy)]
enum Input<'a> {
    Samples(&'a [Sample]),
    Packed {
        layout: &'a RecordLayout,
        bytes: &'a [u8],
    },
}

impl<'a> Input<'a> {
    /// Bytes per sample uploaded.
    fn record_len(&self) -> usize {
        match self {
            Input::Samples(_) => 12,
            Input::Packed { layout, .. } => layout.record_len as usize,
        }
    }

    /// The bytes of samples `from..from + n`.
    fn bytes(&self, from: usize, n: usize) -> &'a [u8] {
        let len = self.record_len();
        let all: &'a [u8] = match *self {
            Input::Samples(s) => bytemuck::cast_slice(s),
            Input::Packed { bytes, .. } => bytes,
        };
        &all[from * len..(from + n) * len]
    }
}

/// Buffers for pieces of up to `capacity` samples. With mapped storage buffers the samples
/// are written and the points read in place; otherwise through a staging upload and a
/// readback copy.
struct Buffers {
    /// Samples, and bytes of input, that the buffers hold.
    capacity: usize,
    capacity_bytes: usize,
    params: wgpu::Buffer,
    /// The samples, or the packed records.
    samples: wgpu::Buffer,
    points: wgpu::Buffer,
    /// `None` when `points` itself is mapped.
    readback: Option<wgpu::Buffer>,
    /// The packed records' [`RecordLayout`].
    record_layout: wgpu::Buffer,
    /// The samples' sweeps, one byte each (read where the rig has backlash).
    sweeps: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    packed_bind_group: wgpu::BindGroup,
}

/// Sets of buffers used in turn: while one piece computes, the previous piece's points are
/// read back and the next piece's samples written.
const SLOTS: usize = 2;

/// A call is cut into at least this many pieces when that leaves each at least
/// [`MIN_PIECE`] samples, so that the pieces' transfers and compute overlap.
const PIECES: usize = 16;

/// The smallest piece worth its own submission.
const MIN_PIECE: usize = 1 << 16;

/// Transforms samples on a [`Gpu`]. Holds its buffers between calls.
pub struct GpuTransform {
    gpu: Arc<Gpu>,
    slots: Vec<Buffers>,
    /// The samples [`GpuTransform::stage_for_compute`] left in the first slot, and their
    /// kernel constants.
    staged: (usize, KernelParams),
    max_chunk: usize,
    max_groups_per_dim: u32,
}

impl GpuTransform {
    /// The stage on `gpu`; its buffers are made at the first call.
    pub fn new(gpu: Arc<Gpu>) -> Self {
        let limits = gpu.device.limits();
        GpuTransform {
            max_groups_per_dim: limits.max_compute_workgroups_per_dimension,
            gpu,
            slots: Vec::new(),
            staged: (0, KernelParams::default()),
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
    #[cfg(feature = "test-util")]
    #[doc(hidden)]
    pub fn set_limits_for_test(&mut self, max_chunk: usize, max_groups_per_dim: u32) {
        self.max_chunk = self.max_chunk.min(max_chunk.max(1));
        self.max_groups_per_dim = self.max_groups_per_dim.min(max_groups_per_dim.max(1));
        self.slots.clear();
    }

    /// The samples per piece for a call of `n` samples of `record_len` bytes each.
    fn piece_len(&self, n: usize, record_len: usize) -> usize {
        let fit = max_chunk_of(&self.gpu.device.limits(), record_len);
        n.div_ceil(PIECES)
            .max(MIN_PIECE)
            .min(n)
            .min(self.max_chunk)
            .min(fit)
            .max(1)
    }

    /// Makes sure every slot holds at least `n` samples of `record_len` bytes each.
    fn ensure_slots(&mut self, n: usize, record_len: usize) {
        let n = n.max(1);
        // Whole words: the records are read as u32s and uploaded in multiples of 4 bytes, and
        // the packed shader reads one word past a field's first (see `bits_at`).
        let need = (n * record_len.max(12)).next_multiple_of(4) + 4;
        if self
            .slots
            .first()
            .is_some_and(|b| b.capacity >= n && b.capacity_bytes >= need)
        {
            return;
        }
        let device = &self.gpu.device;
        let bytes = (n * 12) as u64;
        let buffer = |label, size, usage| buffer(device, label, size, usage);
        use wgpu::BufferUsages as U;
        let mapped = self.gpu.mapped;
        self.slots = (0..SLOTS)
            .map(|_| {
                let params = buffer(
                    "params",
                    std::mem::size_of::<KernelParams>() as u64,
                    U::UNIFORM | U::COPY_DST,
                );
                let record_layout = buffer(
                    "record layout",
                    std::mem::size_of::<RecordLayout>() as u64,
                    U::UNIFORM | U::COPY_DST,
                );
                let input = need as u64;
                let sweep_bytes = n.next_multiple_of(4) as u64;
                let (samples, sweeps, points, readback) = if mapped {
                    (
                        buffer("samples", input, U::STORAGE | U::MAP_WRITE),
                        buffer("sweeps", sweep_bytes, U::STORAGE | U::MAP_WRITE),
                        buffer("points", bytes, U::STORAGE | U::MAP_READ),
                        None,
                    )
                } else {
                    (
                        buffer("samples", input, U::STORAGE | U::COPY_DST),
                        buffer("sweeps", sweep_bytes, U::STORAGE | U::COPY_DST),
                        buffer("points", bytes, U::STORAGE | U::COPY_SRC),
                        Some(buffer("readback", bytes, U::MAP_READ | U::COPY_DST)),
                    )
                };
                let bind_group = bind_buffers(
                    device,
                    "transform",
                    &self.gpu.transform.layout,
                    &[&params, &samples, &points, &sweeps],
                );
                let packed_bind_group = bind_buffers(
                    device,
                    "transform_packed",
                    &self.gpu.transform_packed.layout,
                    &[&params, &samples, &points, &record_layout, &sweeps],
                );
                Buffers {
                    capacity: n,
                    capacity_bytes: need,
                    params,
                    samples,
                    points,
                    readback,
                    record_layout,
                    sweeps,
                    bind_group,
                    packed_bind_group,
                }
            })
            .collect();
    }

    /// Transforms `samples` into `out` (same length), piece by piece, two pieces in flight:
    /// piece i+1 is uploaded and submitted before piece i is read back.
    pub fn transform(
        &mut self,
        k: &KernelParams,
        samples: &[Sample],
        out: &mut [Point],
    ) -> Result<()> {
        self.transform_swept(k, samples, None, out)
    }

    /// [`GpuTransform::transform`] with each sample's sweep, for a rig whose servos have
    /// backlash (`k.has_backlash`; without sweeps every sample is taken as not yet moved).
    pub fn transform_swept(
        &mut self,
        k: &KernelParams,
        samples: &[Sample],
        sweeps: Option<&[Sweep]>,
        out: &mut [Point],
    ) -> Result<()> {
        assert_eq!(samples.len(), out.len(), "one output point per sample");
        self.run(k, Input::Samples(samples), sweeps, out)
    }

    /// [`GpuTransform::transform_swept`] of the first `out.len()` records of `packed`, decoded
    /// by the shader: the upload is the records' bytes, not 12 bytes a sample. The points are
    /// those of the samples the CPU's decoder makes of the same records.
    pub fn transform_packed(
        &mut self,
        k: &KernelParams,
        packed: PackedRecords,
        sweeps: Option<&[Sweep]>,
        out: &mut [Point],
    ) -> Result<()> {
        let len = packed.layout.record_len as usize;
        assert!(
            packed.bytes.len() >= out.len() * len,
            "one record per output point"
        );
        let input = Input::Packed {
            layout: packed.layout,
            bytes: &packed.bytes[..out.len() * len],
        };
        self.run(k, input, sweeps, out)
    }

    fn run(
        &mut self,
        k: &KernelParams,
        input: Input,
        sweeps: Option<&[Sweep]>,
        out: &mut [Point],
    ) -> Result<()> {
        if out.is_empty() {
            return Ok(());
        }
        if let Some(s) = sweeps {
            assert_eq!(s.len(), out.len(), "one sweep per sample");
        }
        // Sweeps are read only where the servos have backlash.
        let sweeps = sweeps.filter(|_| k.has_backlash != 0);
        let piece = self.piece_len(out.len(), input.record_len());
        self.ensure_slots(piece, input.record_len());
        // The piece submitted and not yet read back: its slot, its points, its submission.
        let mut in_flight: Option<(usize, &mut [Point], wgpu::SubmissionIndex)> = None;
        // The submission that last used each slot.
        let mut last_use: [Option<wgpu::SubmissionIndex>; SLOTS] = Default::default();
        for (i, o) in out.chunks_mut(piece).enumerate() {
            let slot = i % SLOTS;
            // The slot's last piece was read back already, so this does not wait.
            let from = i * piece;
            let piece_sweeps = sweeps.map(|s| &s[from..from + o.len()]);
            let index = self.submit(
                slot,
                k,
                input,
                piece_sweeps,
                from,
                o.len(),
                last_use[slot].take(),
            )?;
            if let Some((slot, points, index)) = in_flight.take() {
                self.read(slot, points, index)?;
            }
            last_use[slot] = Some(index.clone());
            in_flight = Some((slot, o, index));
        }
        if let Some((slot, points, index)) = in_flight {
            self.read(slot, points, index)?;
        }
        Ok(())
    }

    /// Uploads samples `from..from + n` of `input` (and their `sweeps`) into `slot` and
    /// submits their transform (and, without mapped buffers, the copy of the points to the
    /// readback buffer).
    #[allow(clippy::too_many_arguments)]
    fn submit(
        &self,
        slot: usize,
        k: &KernelParams,
        input: Input,
        sweeps: Option<&[Sweep]>,
        from: usize,
        n: usize,
        last_use: Option<wgpu::SubmissionIndex>,
    ) -> Result<wgpu::SubmissionIndex> {
        let (gpu, b) = (&self.gpu, &self.slots[slot]);
        let params = KernelParams {
            count: n as u32,
            ..*k
        };
        gpu.queue
            .write_buffer(&b.params, 0, bytemuck::bytes_of(&params));
        let (pipeline, bind_group) = match input {
            Input::Samples(_) => (gpu.transform.pipeline.get(k), &b.bind_group),
            Input::Packed { layout, .. } => {
                gpu.queue
                    .write_buffer(&b.record_layout, 0, bytemuck::bytes_of(layout));
                (gpu.transform_packed.pipeline.get(k), &b.packed_bind_group)
            }
        };
        if let Some(s) = sweeps {
            gpu.upload(&b.sweeps, bytemuck::cast_slice(s), last_use.clone())?;
        }
        gpu.upload(&b.samples, input.bytes(from, n), last_use)?;
        let mut encoder = gpu.device.create_command_encoder(&Default::default());
        encode_dispatch(
            gpu,
            &mut encoder,
            pipeline,
            bind_group,
            n,
            self.max_groups_per_dim,
        )?;
        if let Some(readback) = &b.readback {
            encoder.copy_buffer_to_buffer(&b.points, 0, readback, 0, (n * 12) as u64);
        }
        Ok(gpu.queue.submit([encoder.finish()]))
    }

    /// Reads the points of the piece submitted as `index` from `slot` into `out`.
    fn read(&self, slot: usize, out: &mut [Point], index: wgpu::SubmissionIndex) -> Result<()> {
        let b = &self.slots[slot];
        let from = b.readback.as_ref().unwrap_or(&b.points);
        self.gpu
            .read_back(from, bytemuck::cast_slice_mut(out), Some(index))
    }

    /// Uploads the first [`max_chunk`](Self::max_chunk) of `samples` (at most) for
    /// [`compute_only`](Self::compute_only); returns how many.
    pub fn stage_for_compute(&mut self, k: &KernelParams, samples: &[Sample]) -> Result<usize> {
        let n = samples.len().min(self.max_chunk);
        self.ensure_slots(n, 12);
        let (gpu, b) = (&self.gpu, &self.slots[0]);
        let params = KernelParams {
            count: n as u32,
            ..*k
        };
        gpu.queue
            .write_buffer(&b.params, 0, bytemuck::bytes_of(&params));
        gpu.upload(&b.samples, bytemuck::cast_slice(&samples[..n]), None)?;
        gpu.wait()?;
        self.staged = (n, *k);
        Ok(n)
    }

    /// Dispatches the shader over the samples [`stage_for_compute`](Self::stage_for_compute)
    /// left on the device, and waits: the compute-alone rate, for benchmarks.
    pub fn compute_only(&mut self) -> Result<()> {
        let (gpu, b) = (&self.gpu, &self.slots[0]);
        let (n, k) = self.staged;
        let mut encoder = gpu.device.create_command_encoder(&Default::default());
        encode_dispatch(
            gpu,
            &mut encoder,
            gpu.transform.pipeline.get(&k),
            &b.bind_group,
            n,
            self.max_groups_per_dim,
        )?;
        gpu.queue.submit([encoder.finish()]);
        gpu.wait()
    }
}
