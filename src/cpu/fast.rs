//! The production CPU path: f32, branch-free, split over threads with rayon. CPU twin of
//! `shaders/transform.wgsl`: the functions below have the shader's names and do its operations
//! in its order, so the two can be read side by side.

use rayon::prelude::*;

use crate::types::{Point, Sample, TransformParams};

/// Samples per rayon task: big enough to amortize scheduling, small enough to balance.
const TASK: usize = 16 * 1024;

/// Rounds to the nearest integer, ties to even, for |x| < 2^22 — what WGSL's `round` does.
/// The add-and-subtract form vectorizes where `f32::round` (a libm call without SSE4.1) does not.
#[inline(always)]
fn round(x: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5 · 2^23
    (x + MAGIC) - MAGIC
}

/// A quarter count and the remainder, in the rig's angle unit.
#[inline(always)]
fn reduce(a: f32, k: &TransformParams) -> (i32, f32) {
    let q = round(a * k.inv_quarter);
    let r = ((a - q * k.quarter_hi) - q * k.quarter_mid) - q * k.quarter_lo;
    (q as i32, r)
}

/// `(sin, cos)` of `x + q·π/2`, for |x| ≤ π/4 (a little beyond is fine).
#[inline(always)]
pub fn sincos_quadrant(x: f32, q: i32) -> (f32, f32) {
    let z = x * x;
    let s = x + x * z * (-1.666_665_5e-1 + z * (8.332_161e-3 + z * -1.951_529_6e-4));
    let c = 1.0 - 0.5 * z + z * z * (4.166_664_6e-2 + z * (-1.388_731_6e-3 + z * 2.443_315_7e-5));
    let swap = (q & 1) != 0;
    let (s1, c1) = if swap { (c, s) } else { (s, c) };
    (
        if (q & 2) != 0 { -s1 } else { s1 },
        if (q.wrapping_add(1) & 2) != 0 {
            -c1
        } else {
            c1
        },
    )
}

/// `(sin, cos)` of `scale·raw + offset` (rig units), reduced twice so that neither a large raw
/// angle nor the offset loses precision.
#[inline(always)]
fn angle_sincos(raw: f32, scale: f32, offset: f32, k: &TransformParams) -> (f32, f32) {
    let (qa, ra) = reduce(scale * raw, k);
    let (qb, rb) = reduce(ra + offset, k);
    // Wrapping, as WGSL's i32 does: a non-finite angle saturates q and must not panic.
    sincos_quadrant(rb * k.rad_per_unit, qa.wrapping_add(qb))
}

/// One sample to one point: the closed form of seed eq. 5 with all six translation terms.
#[inline(always)]
pub fn transform_sample(d_raw: f32, pan: f32, tilt: f32, k: &TransformParams) -> Point {
    let d = d_raw * k.distance_scale + k.distance_offset;
    let (sa, ca) = angle_sincos(pan, k.pan_scale, k.pan_offset, k);
    let (sb, cb) = angle_sincos(tilt, k.tilt_scale, k.tilt_offset, k);
    let [px, py, pz, _] = k.pan_translation;
    let [tx, ty, tz, _] = k.tilt_translation;
    let u = d * cb + tx;
    Point::new(
        ca * u - sa * ty + px,
        sa * u + ca * ty + py,
        d * sb + tz + pz,
    )
}

/// Transforms `samples` into `out` (same length) on all cores.
pub fn transform(k: &TransformParams, samples: &[Sample], out: &mut [Point]) {
    assert_eq!(samples.len(), out.len(), "one output point per sample");
    out.par_chunks_mut(TASK)
        .zip(samples.par_chunks(TASK))
        .for_each(|(out, samples)| transform_serial(k, samples, out));
}

/// Transforms on the calling thread alone.
pub fn transform_serial(k: &TransformParams, samples: &[Sample], out: &mut [Point]) {
    for (o, s) in out.iter_mut().zip(samples) {
        *o = transform_sample(s.distance, s.pan, s.tilt, k);
    }
}
