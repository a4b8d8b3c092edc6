// Entry point of the transform stage for packed raw records; prepended with transform.wgsl.
// Each invocation decodes its record's distance, pan and tilt as the CPU's decoder does
// (src/io/raw.rs: the integer's value, rounded once to f32), then transforms it exactly as
// transform_main.wgsl does. The records are read as words: a field may start at any byte.

// Keep in sync with `RecordLayout` in src/kernel/mod.rs (32 bytes). Kinds: KIND_U8 ...
// KIND_F32 (the prelude), little-endian.
struct RecordLayout {
    record_len: u32,
    distance_at: u32,
    distance_kind: u32,
    pan_at: u32,
    pan_kind: u32,
    tilt_at: u32,
    tilt_kind: u32,
    pad: u32,
}

@group(0) @binding(0) var<uniform> params: KernelParams;
@group(0) @binding(1) var<storage, read> records: array<u32>;
@group(0) @binding(2) var<storage, read_write> points: array<f32>;
@group(0) @binding(3) var<uniform> record: RecordLayout;
@group(0) @binding(4) var<storage, read> sweeps: array<u32>;

// The 32 bits starting at byte `at`: two words shifted together. The buffer has a word of
// slack past the last record, so the second word always exists.
fn bits_at(at: u32) -> u32 {
    let w = at >> 2u;
    let shift = (at & 3u) * 8u;
    let lo = records[w] >> shift;
    // A shift by 32 is not allowed in WGSL: with shift 0 the second word adds nothing.
    let hi = select(records[w + 1u] << (32u - shift), 0u, shift == 0u);
    return lo | hi;
}

// The field of `kind` at byte `at`, with no branches: the bits, cut to the field's width,
// sign-extended for the signed kinds, then converted (or reinterpreted, for f32).
fn field(at: u32, kind: u32) -> f32 {
    let width = select(select(32u, 16u, kind <= KIND_I16), 8u, kind <= KIND_I8);
    // The signed kinds are the odd ones.
    let signed = (kind & 1u) == 1u;
    let up = bits_at(at) << (32u - width);
    let u = up >> (32u - width);
    let i = bitcast<i32>(up) >> (32u - width);
    let v = select(f32(u), f32(i), signed);
    return select(v, bitcast<f32>(bits_at(at)), kind == KIND_F32);
}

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
    let at = i * record.record_len;
    var sweep = 0u;
    if HAS_BACKLASH {
        sweep = sweep_byte(sweeps[i >> 2u], i);
    }
    let p = transform_sample(
        field(at + record.distance_at, record.distance_kind),
        field(at + record.pan_at, record.pan_kind),
        field(at + record.tilt_at, record.tilt_kind),
        sweep,
        params,
    );
    points[3u * i] = p.x;
    points[3u * i + 1u] = p.y;
    points[3u * i + 2u] = p.z;
}
