//! The GPU path: one [`Gpu`] context (adapter, device, queue and every pipeline, built once),
//! and one module per shader stage. Each stage has a CPU twin of the same name in [`crate::cpu`].

mod context;
pub mod depth;
pub mod shaders;
pub mod transform;

pub use context::{adapter_list, Gpu};
pub use depth::GpuDepth;
pub use transform::GpuTransform;

/// Workgroup size of every compute stage (`@workgroup_size(256)` in the shaders).
pub const WORKGROUP: u32 = 256;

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

/// A compute pipeline with entry point `main` and its one bind-group layout.
pub(crate) fn compute_pipeline(
    device: &wgpu::Device,
    label: &str,
    source: String,
    entries: &[wgpu::BindGroupLayoutEntry],
) -> (wgpu::BindGroupLayout, wgpu::ComputePipeline) {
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
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(label),
        layout: Some(&pipeline_layout),
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    });
    (layout, pipeline)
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
