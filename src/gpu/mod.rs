//! The GPU path: one [`Gpu`] context (adapter, device, queue and every pipeline, built once),
//! and one module per shader stage. Each stage has a CPU twin of the same name in [`crate::cpu`].

mod context;
mod depth;
pub(crate) mod shaders;
mod transform;

pub use context::{adapter_list, Gpu, GpuError, GpuOptions};
pub use depth::GpuDepth;
pub use transform::GpuTransform;

use crate::kernel::WORKGROUP_SIZE as WORKGROUP;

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

/// A stage's compute pipelines (entry point `main`): the plain one, and the one that places
/// points by the station's pose (the shader's `HAS_POSE`, a pipeline constant), made at its
/// first use. A constant, not a branch on the uniform: the branch cost lavapipe a fifth of
/// the transform's speed, pose or none.
pub(crate) struct Pipelines {
    label: &'static str,
    device: wgpu::Device,
    module: wgpu::ShaderModule,
    layout: wgpu::PipelineLayout,
    plain: wgpu::ComputePipeline,
    posed: std::sync::OnceLock<wgpu::ComputePipeline>,
}

impl Pipelines {
    /// The pipeline for samples placed by a pose (`KernelParams::has_pose`), or not.
    pub(crate) fn get(&self, pose: bool) -> &wgpu::ComputePipeline {
        if !pose {
            return &self.plain;
        }
        self.posed.get_or_init(|| self.build(true))
    }

    fn build(&self, pose: bool) -> wgpu::ComputePipeline {
        build(&self.device, self.label, &self.layout, &self.module, pose)
    }
}

/// The pipeline of `module`'s `main`, with `HAS_POSE` set to `pose`.
fn build(
    device: &wgpu::Device,
    label: &str,
    layout: &wgpu::PipelineLayout,
    module: &wgpu::ShaderModule,
    pose: bool,
) -> wgpu::ComputePipeline {
    device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(label),
        layout: Some(layout),
        module,
        entry_point: Some("main"),
        compilation_options: wgpu::PipelineCompilationOptions {
            constants: &[("HAS_POSE", if pose { 1.0 } else { 0.0 })],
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
        plain: build(device, label, &pipeline_layout, &module, false),
        module,
        layout: pipeline_layout,
        posed: std::sync::OnceLock::new(),
    };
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
