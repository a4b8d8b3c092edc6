//! The GPU path: one [`Gpu`] context (adapter, device, queue and every pipeline, built once),
//! and one module per shader stage. Each stage has a CPU twin of the same name in [`crate::cpu`].

mod context;
mod depth;
pub(crate) mod shaders;
mod transform;

pub use context::{adapter_list, Gpu, GpuError, GpuOptions};
pub use depth::GpuDepth;
pub use transform::GpuTransform;

use crate::kernel::{KernelParams, WORKGROUP_SIZE as WORKGROUP};

/// A bind-group layout entry for a buffer at `binding`, seen by compute shaders.
pub(crate) fn buffer_entry(
    binding: u32,
    ty: wgpu::BufferBindingType,
) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

/// A stage's compute pipelines (entry point `main`), one per pair of the shader's pipeline
/// constants `HAS_POSE` (points placed by the station's pose) and `HAS_BACKLASH` (offsets by
/// each sample's sweep), the plain one made at once and the others at their first use.
/// Constants, not branches on the uniform: the pose's branch cost lavapipe a fifth of the
/// transform's speed, pose or none.
pub(crate) struct Pipelines {
    label: &'static str,
    device: wgpu::Device,
    module: wgpu::ShaderModule,
    layout: wgpu::PipelineLayout,
    /// By `pose as usize + 2 * backlash as usize`.
    variants: [std::sync::OnceLock<wgpu::ComputePipeline>; 4],
}

impl Pipelines {
    /// The pipeline for the kernel constants `k`: placed by a pose (`has_pose`) or not,
    /// offsets by sweep (`has_backlash`) or not.
    pub(crate) fn get(&self, k: &KernelParams) -> &wgpu::ComputePipeline {
        let (pose, backlash) = (k.has_pose != 0, k.has_backlash != 0);
        self.variants[pose as usize + 2 * backlash as usize].get_or_init(|| {
            build(
                &self.device,
                self.label,
                &self.layout,
                &self.module,
                pose,
                backlash,
            )
        })
    }
}

/// The pipeline of `module`'s `main`, with `HAS_POSE` and `HAS_BACKLASH` set.
fn build(
    device: &wgpu::Device,
    label: &str,
    layout: &wgpu::PipelineLayout,
    module: &wgpu::ShaderModule,
    pose: bool,
    backlash: bool,
) -> wgpu::ComputePipeline {
    let flag = |b: bool| if b { 1.0 } else { 0.0 };
    device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(label),
        layout: Some(layout),
        module,
        entry_point: Some("main"),
        compilation_options: wgpu::PipelineCompilationOptions {
            constants: &[("HAS_POSE", flag(pose)), ("HAS_BACKLASH", flag(backlash))],
            ..Default::default()
        },
        cache: None,
    })
}

/// A stage's pipelines and their one bind-group layout.
pub(crate) fn compute_pipeline(
    device: &wgpu::Device,
    label: &'static str,
    source: String,
    entries: &[wgpu::BindGroupLayoutEntry],
) -> (wgpu::BindGroupLayout, Pipelines) {
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(label),
        entries,
    });
    let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(label),
        bind_group_layouts: &[Some(&layout)],
        immediate_size: 0,
    });
    let pipelines = Pipelines {
        label,
        device: device.clone(),
        module,
        layout: pipeline_layout,
        variants: Default::default(),
    };
    // The plain pipeline at once: a shader that does not compile fails when the context is
    // made, not at its first use.
    pipelines.get(&KernelParams::default());
    (layout, pipelines)
}

/// The most samples one dispatch takes: whole workgroups of 12-byte records that fit one
/// storage binding, at most 4 Mi samples (48 MiB a buffer) to keep memory bounded.
pub(crate) fn max_chunk(limits: &wgpu::Limits) -> usize {
    max_chunk_of(limits, 12)
}

/// [`max_chunk`] for records of `record_len` bytes (at least 12: the points are 12).
pub(crate) fn max_chunk_of(limits: &wgpu::Limits, record_len: usize) -> usize {
    let binding = limits
        .max_storage_buffer_binding_size
        .min(limits.max_buffer_size);
    ((binding / record_len.max(12) as u64) as usize).min(1 << 22) / WORKGROUP as usize
        * WORKGROUP as usize
}

/// A buffer, not mapped at creation.
pub(crate) fn buffer(
    device: &wgpu::Device,
    label: &str,
    size: u64,
    usage: wgpu::BufferUsages,
) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size,
        usage,
        mapped_at_creation: false,
    })
}

/// A bind group with each buffer of `buffers`, whole, at the binding of its position.
pub(crate) fn bind_buffers(
    device: &wgpu::Device,
    label: &str,
    layout: &wgpu::BindGroupLayout,
    buffers: &[&wgpu::Buffer],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry> = buffers
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry {
            binding: i as u32,
            resource: b.as_entire_binding(),
        })
        .collect();
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(label),
        layout,
        entries: &entries,
    })
}

/// Records a compute pass that runs `pipeline` over `n` samples, one invocation each, in a
/// 2-D grid of at most `max_per_dim` workgroups a side.
pub(crate) fn encode_dispatch(
    gpu: &Gpu,
    encoder: &mut wgpu::CommandEncoder,
    pipeline: &wgpu::ComputePipeline,
    bind_group: &wgpu::BindGroup,
    n: usize,
    max_per_dim: u32,
) -> crate::Result<()> {
    let too_many = || gpu.error(format!("{n} samples are too many for one dispatch"));
    let groups = u32::try_from(n.div_ceil(WORKGROUP as usize)).map_err(|_| too_many())?;
    let (gx, gy) = dispatch_grid(groups, max_per_dim);
    if gx > max_per_dim || gy > max_per_dim {
        return Err(too_many());
    }
    let mut pass = encoder.begin_compute_pass(&Default::default());
    pass.set_pipeline(pipeline);
    pass.set_bind_group(0, bind_group, &[]);
    pass.dispatch_workgroups(gx, gy, 1);
    Ok(())
}

/// Splits `groups` workgroups into a 2-D grid with at most `max_per_dim` in each dimension:
/// `gy = ceil(groups / max)` first, then `gx = ceil(groups / gy)`, so `gx · gy` overshoots
/// by less than one row. The shader skips the invocations past the end.
pub fn dispatch_grid(groups: u32, max_per_dim: u32) -> (u32, u32) {
    if groups == 0 {
        return (0, 0);
    }
    let gy = groups.div_ceil(max_per_dim);
    let gx = groups.div_ceil(gy);
    (gx, gy)
}

#[cfg(test)]
mod tests {
    use super::dispatch_grid;

    #[test]
    fn dispatch_grid_covers_every_group_within_the_limit() {
        for max in [1u32, 2, 7, 65535] {
            for groups in [0u32, 1, 2, 3, 100, 65535, 65536, 1 << 20, u32::MAX / 2] {
                let (gx, gy) = dispatch_grid(groups, max);
                assert!(gx <= max && gy <= max || groups as u64 > max as u64 * max as u64);
                assert!(
                    gx as u64 * gy as u64 >= groups as u64,
                    "{groups} in {gx}x{gy}"
                );
                assert!((gx as u64) * (gy as u64) < groups as u64 + gx as u64 || groups == 0);
            }
        }
    }
}
