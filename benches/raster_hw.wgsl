// The hardware-pipeline alternative to shaders/render_main.wgsl, for the raster_choice bench
// only: a vertex shader pulls each raw sample from a storage buffer, transforms and projects
// it (the same functions), and the depth attachment keeps the nearest; the fragment shader
// writes the depth in metres to an R32Float target. Prepended with the prelude,
// shaders/transform.wgsl and shaders/camera.wgsl (gpu::shaders::render_library).

@group(0) @binding(0) var<uniform> params: KernelParams;
@group(0) @binding(1) var<storage, read> samples: array<f32>;
@group(0) @binding(2) var<uniform> camera: Camera;

struct Out {
    @builtin(position) position: vec4<f32>,
    @location(0) depth: f32,
}

@vertex
fn vs(@builtin(vertex_index) i: u32) -> Out {
    let p = transform_sample(samples[3u * i], samples[3u * i + 1u], samples[3u * i + 2u], 0u, params);
    let v = p - camera.eye.xyz;
    let z = dot(v, camera.forward.xyz);
    var out: Out;
    out.depth = z;
    if !(z > camera.near && z <= camera.far)
        || reason_code(samples[3u * i], samples[3u * i + 1u], samples[3u * i + 2u], params.limits) != 0u {
        out.position = vec4<f32>(2.0, 2.0, 2.0, 1.0); // outside the clip volume
        return out;
    }
    let u = camera.cx + camera.focal * (dot(v, camera.right.xyz) / z);
    let w = camera.cy + camera.focal * (dot(v, camera.down.xyz) / z);
    out.position = vec4<f32>(
        u / f32(camera.width) * 2.0 - 1.0,
        1.0 - w / f32(camera.height) * 2.0,
        z / camera.far,
        1.0,
    );
    return out;
}

@fragment
fn fs(in: Out) -> @location(0) vec4<f32> {
    return vec4<f32>(in.depth, 0.0, 0.0, 0.0);
}
