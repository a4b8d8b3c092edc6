// The depth render, a compute-shader rasterizer: each invocation transforms one raw sample
// (transform.wgsl and camera.wgsl, prepended), projects it through a pinhole camera and keeps the nearest
// depth per pixel on the f32 bits (positive floats order as their bits), kept inverted with
// atomicMax so that the zeroed buffer a render starts with is empty everywhere.
// It keeps the samples every other path keeps (reason_code, the shared validity test).
// Points never leave the device. CPU twin: src/cpu/render.rs.

@group(0) @binding(0) var<uniform> params: KernelParams;
@group(0) @binding(1) var<storage, read> samples: array<f32>;
// !bits of the nearest depth per pixel; 0: nothing drawn.
@group(0) @binding(2) var<storage, read_write> depth: array<atomic<u32>>;
@group(0) @binding(3) var<uniform> camera: Camera;
@group(0) @binding(4) var<storage, read> sweeps: array<u32>;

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
    // Every test is made before the one branch that writes: lanes that disagree cost nothing.
    let valid = reason_code(d_raw, pan, tilt, params.limits) == 0u;
    var sweep = 0u;
    if HAS_BACKLASH {
        sweep = sweep_byte(sweeps[i >> 2u], i);
    }
    let p = transform_sample(d_raw, pan, tilt, sweep, params);
    let v = p - camera.eye.xyz;
    let z = dot(v, camera.forward.xyz);
    let u = camera.cx + camera.focal * (dot(v, camera.right.xyz) / z);
    let w = camera.cy + camera.focal * (dot(v, camera.down.xyz) / z);
    // Far off-screen points are dropped before the conversion to integers.
    let reach = f32(camera.width + camera.height + camera.point_size);
    let seen = valid & (z > camera.near) & (z <= camera.far) & (abs(u) <= reach)
        & (abs(w) <= reach);
    let keep = ~bitcast<u32>(z);
    let half = i32(camera.point_size / 2u);
    // Converted only where in reach (else 0): NaN or a huge value never meets the conversion.
    let col0 = i32(floor(select(0.0, u, seen))) - half;
    let row0 = i32(floor(select(0.0, w, seen))) - half;
    if camera.point_size == 1u {
        // One pixel: the common case, without the loops.
        if seen & (u32(col0) < camera.width) & (u32(row0) < camera.height) {
            atomicMax(&depth[u32(row0) * camera.width + u32(col0)], keep);
        }
        return;
    }
    if !seen {
        return;
    }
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
            atomicMax(&depth[u32(row) * camera.width + u32(col)], keep);
        }
    }
}
