//! One validity test everywhere. `Rig::reason_code` (f64, on the physical values) defines
//! which samples become points; every path — the conversion's raw-value limits and its AVX2
//! kernel, the shader's `reason_code` that the GPU render runs, the CPU render, `info` and
//! `range-image` — must give its answer for every sample, above all for those on and beside
//! each limit, for random rigs with encoder-count scales and offsets of many turns.

use crate::common;

use std::path::Path;

use crate::common::{gpu, random_rig, random_samples, rng, run_cli};
use pantilt::cpu::reference;
use pantilt::hooks::cpu as fast;
use pantilt::hooks::KernelParams;
use pantilt::CpuKernel;
use pantilt::{AngleUnit, Backend, Camera, DVec3, Point, Renderer, Rig, Sample, Sensor};
use rand::rngs::StdRng;
use rand::Rng;

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    let mut trials = vec![
        common::cpu(
            "the_fast_test_classifies_exactly_as_the_f64_definition",
            the_fast_test_classifies_exactly_as_the_f64_definition,
        ),
        common::gpu_test(
            "the_shader_classifies_exactly_as_the_f64_definition",
            the_shader_classifies_exactly_as_the_f64_definition,
        ),
    ];
    trials.extend(common::both(
        "render_draws_exactly_the_samples_the_definition_keeps",
        render_draws_exactly_the_samples_the_definition_keeps,
    ));
    trials.extend(common::both(
        "convert_info_render_and_range_image_agree_on_the_edge_cases",
        convert_info_render_and_range_image_agree_on_the_edge_cases,
    ));
    trials
}

/// A random rig whose limits are where samples fall: encoder-count scales, angle offsets of
/// up to ten turns, range limits.
fn edge_rig(rng: &mut StdRng, round: usize) -> Rig {
    let mut rig = random_rig(rng, round.is_multiple_of(2));
    let turn = 4.0 * rig.angle_unit().quarter_turn();
    if round % 4 < 2 {
        // Encoder counts: scales far from ±1.
        rig.pan_scale *= rng.random_range(1e-3..1e2);
        rig.tilt_scale *= rng.random_range(1e-3..1e2);
    }
    if round.is_multiple_of(3) {
        rig.pan_offset = rng.random_range(-10.0..10.0) * turn;
        rig.tilt_offset = rng.random_range(-10.0..10.0) * turn;
    }
    rig.min_range = if rng.random_bool(0.7) {
        rng.random_range(0.0..2.0)
    } else {
        0.0
    };
    rig.max_range = if rng.random_bool(0.7) {
        rig.min_range + rng.random_range(0.0..50.0)
    } else {
        f64::INFINITY
    };
    // A sensor now and then: its range narrows the rig's, its sentinels are tested alone.
    if rng.random_bool(0.5) {
        rig.sensor = Some(Sensor::ALL[rng.random_range(0..Sensor::ALL.len())]);
    }
    rig
}

/// Samples on and beside each of the rig's limits, values every rig minds or none does, and
/// random ones.
fn edge_samples(rng: &mut StdRng, rig: &Rig, random: usize, mixed: usize) -> Vec<Sample> {
    let l = KernelParams::new(rig).limits;
    let ends = [
        l.distance_lo,
        l.distance_hi,
        l.pan_lo,
        l.pan_hi,
        l.tilt_lo,
        l.tilt_hi,
    ];
    let mut samples_at_zero = Vec::new();
    let mut values = vec![
        0.0,
        -0.0,
        1.0,
        -1.0,
        f32::MIN_POSITIVE / 4.0,
        f32::MAX,
        -f32::MAX,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
    ];
    for e in ends.into_iter().filter(|e| e.is_finite()) {
        values.extend([e, e.next_up(), e.next_down(), -e]);
    }
    // Each sentinel and its neighbours, with valid angles too.
    for e in [l.sentinel0, l.sentinel1]
        .into_iter()
        .filter(|e| e.is_finite())
    {
        for d in [e, e.next_up(), e.next_down()] {
            values.push(d);
            samples_at_zero.push(d);
        }
    }
    let mut samples = random_samples(rng, rig, random);
    for _ in 0..mixed {
        let mut pick = || values[rng.random_range(0..values.len())];
        samples.push(Sample::new(pick(), pick(), pick()));
    }
    for &v in &values {
        samples.push(Sample::new(v, 0.0, 0.0));
        samples.push(Sample::new(1.0, v, 0.0));
        samples.push(Sample::new(1.0, 0.0, v));
    }
    // Each distance end with angles that are valid (the neighbours of 0 are, for every rig
    // whose offsets are within the angle limit).
    for e in [l.distance_lo, l.distance_hi]
        .into_iter()
        .filter(|e| e.is_finite())
    {
        for d in [e, e.next_up(), e.next_down()] {
            samples.push(Sample::new(d, 0.0, 0.0));
        }
    }
    samples.extend(
        samples_at_zero
            .into_iter()
            .map(|d| Sample::new(d, 0.0, 0.0)),
    );
    samples
}

fn definition(rig: &Rig, samples: &[Sample]) -> Vec<u8> {
    samples.iter().map(|s| rig.reason_code(s)).collect()
}

fn the_fast_test_classifies_exactly_as_the_f64_definition() {
    let (mut rng, seed) = rng("fast-validity");
    for round in 0..200 {
        let rig = edge_rig(&mut rng, round);
        let samples = edge_samples(&mut rng, &rig, 500, 2000);
        let want = definition(&rig, &samples);
        let k = KernelParams::new(&rig);
        let mut codes = vec![9; samples.len()];
        let any = k.limits.codes(&samples, &mut codes);
        for (i, s) in samples.iter().enumerate() {
            assert_eq!(
                codes[i], want[i],
                "PANTILT_SEED={seed} rig {rig:?} limits {:?} sample {s:?}",
                k.limits
            );
        }
        assert_eq!(any, want.iter().any(|&c| c != 0));
        // The conversion classifies inside the transform (the AVX2 kernel from the values it
        // loaded): the same codes with either kernel.
        for kernel in [CpuKernel::Fastest, CpuKernel::Portable] {
            let mut fused = vec![9; samples.len()];
            let mut points = vec![Point::default(); samples.len()];
            let any = fast::transform_classify(kernel, &k, &samples, None, &mut points, &mut fused);
            assert_eq!(fused, want, "PANTILT_SEED={seed} {kernel:?} rig {rig:?}");
            assert_eq!(any, want.iter().any(|&c| c != 0));
        }
    }
}

/// Runs the shader's `reason_code` over `samples` in a compute pass of its own.
fn shader_codes(rig: &Rig, samples: &[Sample]) -> Vec<u8> {
    use wgpu::util::DeviceExt;
    let gpu = gpu();
    let device = &gpu.device;
    let source = format!(
        "{}\n{}",
        pantilt::hooks::shaders::library(),
        r#"
@group(0) @binding(0) var<uniform> params: KernelParams;
@group(0) @binding(1) var<storage, read> samples: array<f32>;
@group(0) @binding(2) var<storage, read_write> codes: array<u32>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    let i = id.x;
    if i >= params.count {
        return;
    }
    codes[i] = reason_code(samples[3u * i], samples[3u * i + 1u], samples[3u * i + 2u], params.limits);
}
"#
    );
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("reason_code test"),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: None,
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    });
    let k = KernelParams {
        count: samples.len() as u32,
        ..KernelParams::new(rig)
    };
    use wgpu::BufferUsages as U;
    let init = |contents: &[u8], usage| {
        device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: None,
            contents,
            usage,
        })
    };
    let params = init(bytemuck::bytes_of(&k), U::UNIFORM);
    let input = init(bytemuck::cast_slice(samples), U::STORAGE);
    let bytes = (samples.len() * 4) as u64;
    let buffer = |usage| {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size: bytes,
            usage,
            mapped_at_creation: false,
        })
    };
    let codes = buffer(U::STORAGE | U::COPY_SRC);
    let readback = buffer(U::MAP_READ | U::COPY_DST);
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
                resource: input.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 2,
                resource: codes.as_entire_binding(),
            },
        ],
    });
    let mut encoder = device.create_command_encoder(&Default::default());
    {
        let mut pass = encoder.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind_group, &[]);
        pass.dispatch_workgroups(samples.len().div_ceil(256) as u32, 1, 1);
    }
    encoder.copy_buffer_to_buffer(&codes, 0, &readback, 0, bytes);
    gpu.queue.submit([encoder.finish()]);
    readback.slice(..).map_async(wgpu::MapMode::Read, |_| {});
    device.poll(wgpu::PollType::wait_indefinitely()).unwrap();
    let words: Vec<u32> =
        bytemuck::cast_slice(&readback.slice(..).get_mapped_range().unwrap()).to_vec();
    words.into_iter().map(|w| w as u8).collect()
}

fn the_shader_classifies_exactly_as_the_f64_definition() {
    let (mut rng, seed) = rng("shader-validity");
    // Fewer rigs than on the CPU: lavapipe compiles the shader again for each new uniform.
    for round in 0..24 {
        let rig = edge_rig(&mut rng, round);
        let samples = edge_samples(&mut rng, &rig, 500, 2000);
        let want = definition(&rig, &samples);
        let got = shader_codes(&rig, &samples);
        for (i, s) in samples.iter().enumerate() {
            assert_eq!(
                got[i],
                want[i],
                "PANTILT_SEED={seed} rig {rig:?} limits {:?} sample {s:?}",
                KernelParams::new(&rig).limits
            );
        }
    }
}

/// Whether rendering `s` alone, with a camera half a metre in front of its point looking at
/// it, draws anything. The point is the f32 kernel's, invalid or not (at angles of 1e5 rad
/// with a large scale, f32 puts it metres from the f64 point, within the stated bound).
fn draws(backend: &Backend, rig: &Rig, s: &Sample) -> Option<bool> {
    let mut q = [Point::default()];
    fast::transform(CpuKernel::Fastest, &KernelParams::new(rig), &[*s], &mut q);
    let q = q[0];
    let p = DVec3::new(q.x as f64, q.y as f64, q.z as f64);
    if !p.is_finite() || p.length() > 1e4 {
        return None; // no camera can be put in front of it
    }
    let camera = Camera {
        far: 10.0,
        ..Camera::looking(p - DVec3::new(0.5, 0.0, 0.0), p, 8, 8)
    };
    let mut r = Renderer::new(backend, &camera, rig).unwrap();
    r.draw(&[*s]).unwrap();
    Some(r.finish().unwrap().filled() > 0)
}

fn render_draws_exactly_the_samples_the_definition_keeps(kind: &'static str) {
    let backend = match kind {
        "gpu" => Backend::gpu(gpu()),
        _ => Backend::cpu(),
    };
    let (mut rng, seed) = rng("render-validity");
    let mut checked = [0usize; 2];
    for round in 0..6 {
        let rig = edge_rig(&mut rng, round);
        let samples = edge_samples(&mut rng, &rig, 20, 40);
        for s in &samples {
            let Some(drawn) = draws(&backend, &rig, s) else {
                continue;
            };
            let valid = rig.reason_code(s) == 0;
            assert_eq!(
                drawn,
                valid,
                "PANTILT_SEED={seed} {kind}: sample {s:?} of rig {rig:?}: drawn {drawn}, \
                 reason {:?}",
                rig.classify(s)
            );
            checked[valid as usize] += 1;
        }
    }
    assert!(checked[0] > 50 && checked[1] > 50, "{checked:?}");
}

/// Runs `pantilt` in `dir`, which must succeed; its stdout and stderr.
fn ok(dir: &Path, args: &[&str]) -> (String, String) {
    let (ok, out, err) = run_cli(args, dir);
    assert!(ok, "{args:?}: {err}");
    (out, err)
}

/// The cases a user found: a rig in radians with a pan offset of ten turns, where a pan of
/// 99 970 puts the angle past the limit; a 330 cm reading beside a 3.3 m `max_range`
/// (3.3000000000000003 m in f64, 3.3 in f32). Each alone in a file: `convert` drops it,
/// `info` counts it invalid, `render` draws nothing though the camera looks right at it, and
/// `range-image` places nothing; its valid neighbour is kept by all four.
fn convert_info_render_and_range_image_agree_on_the_edge_cases(backend: &'static str) {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let turns = 10.0 * std::f64::consts::TAU;
    let cases: [(&str, String, Sample, Sample); 2] = [
        (
            "turns",
            format!("angle_unit = \"rad\"\npan_offset = {turns}\n"),
            Sample::new(2.0, 99_970.0, 0.0),
            Sample::new(2.0, 99_930.0, 0.0),
        ),
        (
            "range",
            "distance_unit = \"cm\"\nmax_range = 3.3\n".to_owned(),
            Sample::new(330.0, 0.0, 0.0),
            Sample::new(329.0, 0.0, 0.0),
        ),
    ];
    for (name, toml, invalid, valid) in cases {
        let rig_file = format!("{name}.toml");
        std::fs::write(d.join(&rig_file), &toml).unwrap();
        let rig = Rig::from_toml(&toml, Path::new(&rig_file)).unwrap();
        assert!(rig.classify(&invalid).is_some() && rig.classify(&valid).is_none());
        for (tag, s, keeps) in [("invalid", invalid, false), ("valid", valid, true)] {
            let scan = format!("{name}-{tag}.bin");
            std::fs::write(d.join(&scan), bytemuck::bytes_of(&s)).unwrap();
            let common = ["--rig", rig_file.as_str(), "--backend", backend];
            let mut args = vec!["convert", &scan, "-o", "out.ply"];
            args.extend(common);
            let (_, err) = ok(d, &args);
            let written = if keeps { "written 1" } else { "written 0" };
            assert!(err.contains(written), "{name} {tag}: {err}");
            let (out, _) = ok(d, &["info", &scan, "--rig", &rig_file]);
            let valid_count = if keeps { "(1 valid" } else { "(0 valid" };
            assert!(out.contains(valid_count), "{name} {tag}: {out}");
            // A camera half a metre before the sample's point, looking at it.
            let p = reference::transform_sample(&rig, &s);
            let eye = p - DVec3::new(0.5, 0.0, 0.0);
            let (eye, at) = (
                format!("{},{},{}", eye.x, eye.y, eye.z),
                format!("{},{},{}", p.x, p.y, p.z),
            );
            let mut args = vec![
                "render",
                &scan,
                "-o",
                "d.png",
                "--eye",
                &eye,
                "--look-at",
                &at,
                "--size",
                "8x8",
            ];
            args.extend(common);
            let (_, err) = ok(d, &args);
            let filled = if keeps {
                "(1 pixels filled)"
            } else {
                "(0 pixels filled)"
            };
            assert!(err.contains(filled), "{name} {tag} on {backend}: {err}");
            let (ok_range, _, err) = run_cli(
                &["range-image", &scan, "--rig", &rig_file, "-o", "r.png"],
                d,
            );
            if keeps {
                assert!(ok_range && err.contains("1 pixels"), "{name} {tag}: {err}");
            } else {
                assert!(
                    !ok_range && err.contains("no valid sample"),
                    "{name} {tag}: {err}"
                );
            }
        }
    }
    let _ = AngleUnit::Rad;
}
