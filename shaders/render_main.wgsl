// The depth render, a compute-shader rasterizer: each invocation transforms one raw sample
// (transform.wgsl and camera.wgsl, prepended), projects it through a pinhole camera and keeps the nearest
// depth per pixel with atomicMin on the f32 bits (positive floats order as their bits).
// It keeps the samples every other path keeps (reason_code, the shared validity test).
// Points never leave the device. CPU twin: src/cpu/render.rs.

@group(0) @binding(0) var<uniform> params: KernelParams;
@group(0) @binding(1) var<storage, read> samples: array<f32>;
@group(0) @binding(2) var<storage, read_write> depth: array<atomic<u32>>;
@group(0) @binding(3) var<uniform> camera: Camera;

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) local: u32,
) {
    let i = flat_index(wg, nwg, local);
    if i >= params.count {
        return;
    }
    let d_raw = samples[3u * i];
    let pan = samples[3u * i + 1u];
    let tilt = samples[3u * i + 2u];
    if reason_code(d_raw, pan, tilt, params.limits) != 0u {
        return;
    }
    let p = transform_sample(d_raw, pan, tilt, params);
    let v = p - camera.eye.xyz;
    let z = dot(v, camera.forward.xyz);
    if !(z > camera.near && z <= camera.far) {
        return;
    }
    let u = camera.cx + camera.focal * (dot(v, camera.right.xyz) / z);
    let w = camera.cy + camera.focal * (dot(v, camera.down.xyz) / z);
    // Far off-screen points: skip before converting to integers.
    let reach = f32(camera.width + camera.height + camera.point_size);
    if abs(u) > reach || abs(w) > reach {
        return;
    }
    let half = i32(camera.point_size / 2u);
    let col0 = i32(floor(u)) - half;
    let row0 = i32(floor(w)) - half;
    let bits = bitcast<u32>(z);
    for (var dy = 0; dy < i32(camera.point_size); dy++) {
        let row = row0 + dy;
        if row < 0 || row >= i32(camera.height) {
            continue;
        }
        for (var dx = 0; dx < i32(camera.point_size); dx++) {
            let col = col0 + dx;
            if col < 0 || col >= i32(camera.width) {
                continue;
            }
            atomicMin(&depth[u32(row) * camera.width + u32(col)], bits);
        }
    }
}
