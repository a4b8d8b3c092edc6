// The pan/tilt transform and the validity test: raw samples (d, α, β in the rig's units) to
// points in metres. CPU twins: src/cpu/transform.rs (same function names, same order of
// operations) and RawLimits::code in src/kernel/validity.rs. Every number comes from the
// generated prelude (src/kernel/mod.rs, wgsl_prelude), prepended by src/gpu/shaders.rs.
//
// The driver's sin/cos are not used: WGSL promises them only to 2^-11 absolute error. Angles
// are reduced by quarter turns (Cody–Waite, exact for quarter counts below 2^16) and evaluated
// with the minimax polynomials of Cephes' sinf/cosf on [-π/4, π/4].

// Keep in sync with `RawLimits` in src/kernel/validity.rs (32 bytes).
struct RawLimits {
    distance_lo: f32,
    distance_hi: f32,
    pan_lo: f32,
    pan_hi: f32,
    tilt_lo: f32,
    tilt_hi: f32,
    // The sensor's sentinels as raw distances; NaN: none.
    sentinel0: f32,
    sentinel1: f32,
}

// Keep in sync with `KernelParams` in src/kernel/mod.rs (208 bytes).
struct KernelParams {
    pan_translation: vec4<f32>,
    tilt_translation: vec4<f32>,
    pan_scale: f32,
    pan_offset: f32,
    tilt_scale: f32,
    tilt_offset: f32,
    distance_scale: f32,
    distance_offset: f32,
    rad_per_unit: f32,
    inv_quarter: f32,
    quarter_hi: f32,
    quarter_mid: f32,
    quarter_lo: f32,
    count: u32,
    // The station's pose, row by row (rotation | position); applied when has_pose is 1.
    pose_x: vec4<f32>,
    pose_y: vec4<f32>,
    pose_z: vec4<f32>,
    has_pose: u32,
    has_backlash: u32,
    // A struct in a uniform starts on a 16-byte boundary (the Rust twin's `pad0`), as does a
    // vec4 (its `pad`).
    @align(16) limits: RawLimits,
    // The offsets by sweep code (still, rose, fell), applied when has_backlash is 1.
    pan_offsets: vec4<f32>,
    tilt_offsets: vec4<f32>,
}

// A quarter count and the remainder, in the rig's angle unit.
struct Reduced {
    q: i32,
    r: f32,
}

// sin and cos of one angle.
struct SinCos {
    s: f32,
    c: f32,
}

// The Cody–Waite tail is skipped where the quarter turn is exact (90 degrees): a uniform
// branch, and subtracting zero would change nothing.
fn reduce(a: f32, k: KernelParams) -> Reduced {
    let q = round(a * k.inv_quarter);
    var r = a - q * k.quarter_hi;
    if k.quarter_mid != 0.0 || k.quarter_lo != 0.0 {
        r = (r - q * k.quarter_mid) - q * k.quarter_lo;
    }
    return Reduced(i32(q), r);
}

// sin and cos of x + q·π/2, for |x| ≤ π/4 (a little beyond is fine).
fn sincos_quadrant(x: f32, q: i32) -> SinCos {
    let z = x * x;
    let s = x + x * z * (SIN0 + z * (SIN1 + z * SIN2));
    let c = 1.0 - 0.5 * z + z * z * (COS0 + z * (COS1 + z * COS2));
    let swap = (q & 1) != 0;
    let s1 = select(s, c, swap);
    let c1 = select(c, s, swap);
    return SinCos(select(s1, -s1, (q & 2) != 0), select(c1, -c1, ((q + 1) & 2) != 0));
}

// sin and cos of scale·raw + offset (rig units), reduced twice so that neither a large raw
// angle nor the offset loses precision. Without offsets (`offsets` false, a uniform branch
// as on the CPU) the second reduction is skipped.
fn angle_sincos(raw: f32, scale: f32, offset: f32, offsets: bool, k: KernelParams) -> SinCos {
    let a = reduce(scale * raw, k);
    if !offsets {
        return sincos_quadrant(a.r * k.rad_per_unit, a.q);
    }
    let b = reduce(a.r + offset, k);
    return sincos_quadrant(b.r * k.rad_per_unit, a.q + b.q);
}

// One sample to one point: the closed form of seed eq. 5 with all six translation terms.
// `sweep` is the sample's sweep (bits 0-1 the pan's code, 2-3 the tilt's), which picks the
// offsets when the rig's servos have backlash (HAS_BACKLASH).
fn transform_sample(d_raw: f32, pan: f32, tilt: f32, sweep: u32, k: KernelParams) -> vec3<f32> {
    let d = d_raw * k.distance_scale + k.distance_offset;
    let offsets = k.pan_offset != 0.0 || k.tilt_offset != 0.0 || HAS_BACKLASH;
    var pan_offset = k.pan_offset;
    var tilt_offset = k.tilt_offset;
    if HAS_BACKLASH {
        pan_offset = k.pan_offsets[sweep & 3u];
        tilt_offset = k.tilt_offsets[(sweep >> 2u) & 3u];
    }
    let a = angle_sincos(pan, k.pan_scale, pan_offset, offsets, k);
    let b = angle_sincos(tilt, k.tilt_scale, tilt_offset, offsets, k);
    let p = k.pan_translation.xyz;
    let t = k.tilt_translation.xyz;
    let u = d * b.c + t.x;
    let x = vec3<f32>(
        a.c * u - a.s * t.y + p.x,
        a.s * u + a.c * t.y + p.y,
        d * b.s + t.z + p.z,
    );
    if !HAS_POSE {
        return x;
    }
    return place(x, k);
}

// Whether samples are placed by the station's pose (KernelParams.has_pose, the CPU's test): a
// pipeline constant, so that the pipeline of a rig without one has no trace of it.
override HAS_POSE: bool = false;

// Whether the servos have backlash (KernelParams.has_backlash): the sweeps are then read and
// pick each sample's offsets. A pipeline constant, as HAS_POSE.
override HAS_BACKLASH: bool = false;

// The sweep of sample i of a piece: one byte a sample, four to a word.
fn sweep_byte(word: u32, i: u32) -> u32 {
    return (word >> ((i & 3u) * 8u)) & 0xffu;
}

// The point in the world frame of the station's pose.
fn place(x: vec3<f32>, k: KernelParams) -> vec3<f32> {
    return vec3<f32>(
        place_row(k.pose_x, x),
        place_row(k.pose_y, x),
        place_row(k.pose_z, x),
    );
}

// One world coordinate: the row's rotation times the point, plus its position.
fn place_row(r: vec4<f32>, x: vec3<f32>) -> f32 {
    return r.x * x.x + r.y * x.y + r.z * x.z + r.w;
}

// A key that orders f32 values (NaN aside) as integers: the comparisons below are on these
// keys, exact on any GPU, even one that flushes subnormal floats to zero.
fn order_key(x: f32) -> u32 {
    let b = bitcast<u32>(x);
    return select(b | 0x80000000u, ~b, (b & 0x80000000u) != 0u);
}

fn within(x: f32, lo: f32, hi: f32) -> bool {
    let key = order_key(x);
    return (key >= order_key(lo)) & (key <= order_key(hi));
}

// The validity test of RawLimits::code: 0 for a point, else the first reason that applies
// (the REASON_ codes of the prelude, in the order of the checks).
// Every test is made and the code chosen from the last reason to the first, without
// branches: lanes of a workgroup that disagree cost nothing extra.
fn reason_code(d_raw: f32, pan: f32, tilt: f32, l: RawLimits) -> u32 {
    let exponent = 0x7f800000u;
    let finite = ((bitcast<u32>(d_raw) & exponent) != exponent)
        & ((bitcast<u32>(pan) & exponent) != exponent)
        & ((bitcast<u32>(tilt) & exponent) != exponent);
    let d = order_key(d_raw);
    var code = select(REASON_ABOVE_MAX_RANGE, 0u, d <= order_key(l.distance_hi));
    code = select(REASON_BELOW_MIN_RANGE, code, d >= order_key(l.distance_lo));
    let angles = within(pan, l.pan_lo, l.pan_hi) & within(tilt, l.tilt_lo, l.tilt_hi);
    code = select(REASON_ANGLE_OUT_OF_RANGE, code, angles);
    // Compared as order keys, exactly; a NaN sentinel's key is no finite distance's.
    let sentinel = (d == order_key(l.sentinel0)) | (d == order_key(l.sentinel1));
    code = select(code, REASON_SENTINEL, sentinel);
    // A return is a positive distance, subnormals included: above +0 in key order.
    code = select(REASON_NO_RETURN, code, d > order_key(0.0));
    return select(REASON_NON_FINITE, code, finite);
}

// The flat sample index of this invocation: dispatches are 2-D past 65535 workgroups.
fn flat_index(wg: vec3<u32>, nwg: vec3<u32>, local: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * WORKGROUP_SIZE + local;
}
