// Entry point of the transform stage; prepended with transform.wgsl.
// Samples are three f32 each (d, α, β), points three f32 each (x, y, z): flat arrays, because
// WGSL's vec3<f32> is 16-byte aligned and the host layout is 12 bytes.

@group(0) @binding(0) var<uniform> params: KernelParams;
@group(0) @binding(1) var<storage, read> samples: array<f32>;
@group(0) @binding(2) var<storage, read_write> points: array<f32>;
@group(0) @binding(3) var<storage, read> sweeps: array<u32>;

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
    var sweep = 0u;
    if HAS_BACKLASH {
        sweep = sweep_byte(sweeps[i >> 2u], i);
    }
    let p = transform_sample(
        samples[3u * i],
        samples[3u * i + 1u],
        samples[3u * i + 2u],
        sweep,
        params,
    );
    points[3u * i] = p.x;
    points[3u * i + 1u] = p.y;
    points[3u * i + 2u] = p.z;
}
