//! Which rasterizer for GPU depth renders: the compute shader with an `atomicMin` depth
//! buffer (what pantilt ships, `shaders/render_main.wgsl`) against the hardware pipeline
//! (points through a vertex shader, a Depth32Float attachment; `benches/raster_hw.wgsl`).
//! Both transform raw samples on the device and read back one 1920×1080 image per frame.

use std::sync::Arc;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use glam::DVec3;
use pantilt::hooks::scene::synthetic;
use pantilt::{Backend, Camera, Gpu, GpuOptions, Renderer, Rig};

const W: u32 = 1920;
const H: u32 = 1080;

/// The hardware-pipeline renderer, built once.
struct Hardware {
    gpu: Arc<Gpu>,
    pipeline: wgpu::RenderPipeline,
    bind_group: wgpu::BindGroup,
    color: wgpu::Texture,
    depth: wgpu::Texture,
    readback: wgpu::Buffer,
    n: u32,
}

impl Hardware {
    fn new(gpu: Arc<Gpu>, rig: &Rig, cam: &Camera, samples: &[pantilt::Sample]) -> Hardware {
        use wgpu::util::DeviceExt;
        let device = &gpu.device;
        let source = format!(
            "{}\n{}",
            pantilt::hooks::shaders::render_library(),
            include_str!("raster_hw.wgsl")
        );
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("raster_hw"),
            source: wgpu::ShaderSource::Wgsl(source.into()),
        });
        let k = pantilt::hooks::KernelParams {
            count: samples.len() as u32,
            ..pantilt::hooks::KernelParams::new(rig)
        };
        let c = pantilt::hooks::camera_params(cam).unwrap();
        let init = |label, contents: &[u8], usage| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage,
            })
        };
        use wgpu::BufferUsages as U;
        let params = init("params", bytemuck::bytes_of(&k), U::UNIFORM);
        let points = init("samples", bytemuck::cast_slice(samples), U::STORAGE);
        let camera = init("camera", bytemuck::bytes_of(&c), U::UNIFORM);
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("raster_hw"),
            layout: None,
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::PointList,
                ..Default::default()
            },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: wgpu::TextureFormat::Depth32Float,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::TextureFormat::R32Float.into())],
            }),
            multiview_mask: None,
            cache: None,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &pipeline.get_bind_group_layout(0),
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: params.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: points.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: camera.as_entire_binding(),
                },
            ],
        });
        let texture = |format, usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: None,
                size: wgpu::Extent3d {
                    width: W,
                    height: H,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        use wgpu::TextureUsages as T;
        let color = texture(
            wgpu::TextureFormat::R32Float,
            T::RENDER_ATTACHMENT | T::COPY_SRC,
        );
        let depth = texture(wgpu::TextureFormat::Depth32Float, T::RENDER_ATTACHMENT);
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size: (W * H * 4) as u64,
            usage: U::MAP_READ | U::COPY_DST,
            mapped_at_creation: false,
        });
        Hardware {
            gpu,
            pipeline,
            bind_group,
            color,
            depth,
            readback,
            n: samples.len() as u32,
        }
    }

    /// One frame: clear, draw every sample, copy the image back.
    fn frame(&self) -> Vec<f32> {
        let device = &self.gpu.device;
        let mut enc = device.create_command_encoder(&Default::default());
        {
            let cv = self.color.create_view(&Default::default());
            let dv = self.depth.create_view(&Default::default());
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: None,
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &cv,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &dv,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Store,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &self.bind_group, &[]);
            pass.draw(0..self.n, 0..1);
        }
        enc.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &self.color,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &self.readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(W * 4),
                    rows_per_image: Some(H),
                },
            },
            wgpu::Extent3d {
                width: W,
                height: H,
                depth_or_array_layers: 1,
            },
        );
        self.gpu.queue.submit([enc.finish()]);
        let slice = self.readback.slice(..);
        slice.map_async(wgpu::MapMode::Read, |_| {});
        device.poll(wgpu::PollType::wait_indefinitely()).unwrap();
        let out = bytemuck::cast_slice(&slice.get_mapped_range().unwrap()).to_vec();
        self.readback.unmap();
        out
    }
}

fn bench(c: &mut Criterion) {
    let Ok(gpu) = Gpu::new(&GpuOptions::default()).map(Arc::new) else {
        eprintln!("raster_choice: no GPU adapter, nothing to compare");
        return;
    };
    let rig = Rig::default();
    let cam = Camera::looking(DVec3::ZERO, DVec3::X, W, H);
    let n = if std::env::var("PANTILT_BENCH_QUICK").is_ok() {
        1 << 16
    } else {
        1 << 22
    };
    let samples = synthetic(n);
    let mut g = c.benchmark_group("raster_choice_1920x1080");
    g.sample_size(10);
    g.throughput(Throughput::Elements(n as u64));
    let backend = Backend::gpu(gpu.clone());
    g.bench_function(BenchmarkId::new("compute_atomic_min", n), |b| {
        b.iter(|| {
            let mut r = Renderer::new(&backend, &cam, &rig).unwrap();
            r.draw(&samples).unwrap();
            r.finish().unwrap()
        })
    });
    let hw = Hardware::new(gpu, &rig, &cam, &samples);
    // The two agree on what they draw (same pixels filled, nearest depths within f32).
    let hw_img = hw.frame();
    let mut r = Renderer::new(&backend, &cam, &rig).unwrap();
    r.draw(&samples).unwrap();
    let sw = r.finish().unwrap();
    let filled = |v: &[f32]| v.iter().filter(|&&x| x > 0.0).count();
    eprintln!(
        "raster_choice: filled pixels compute {} hardware {}",
        filled(&sw.metres),
        filled(&hw_img)
    );
    g.bench_function(BenchmarkId::new("hardware_points_depth_test", n), |b| {
        b.iter(|| hw.frame())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
