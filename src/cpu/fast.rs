//! The production CPU path: f32, branch-free, vectorized, split over threads with rayon. CPU twin of
//! `shaders/transform.wgsl`: the functions below have the shader's names and do its operations
//! in its order, so the two can be read side by side.

use rayon::prelude::*;

#[cfg(target_arch = "x86_64")]
mod avx2;

use crate::rig::RawLimits;
use crate::types::{Point, Sample, TransformParams};

/// Samples per rayon task: big enough to amortize scheduling, small enough to balance.
const TASK: usize = 16 * 1024;

/// 1.5 · 2^23: adding it rounds an f32 below 2^22 to an integer, ties to even.
const MAGIC: f32 = 12_582_912.0;

/// `x` rounded to the nearest integer, ties to even — what WGSL's `round` does — as a float
/// and as an integer, for |x| < 2^22. The integer is read from the bits of `x + MAGIC`, so
/// neither `f32::round` (a libm call without SSE4.1) nor a saturating cast stops the loop from
/// vectorizing. NaN gives NaN and some integer; its point is NaN either way.
#[inline(always)]
fn round(x: f32) -> (f32, i32) {
    let t = x + MAGIC;
    (
        t - MAGIC,
        (t.to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32),
    )
}

/// A quarter count and the remainder, in the rig's angle unit. `SPLIT` is false where the
/// quarter turn is exact in f32 (90 degrees: `quarter_mid = quarter_lo = 0`), and the two
/// terms that would subtract zero are skipped.
#[inline(always)]
fn reduce<const SPLIT: bool, const FMA: bool>(a: f32, k: &TransformParams) -> (i32, f32) {
    let (q, qi) = round(a * k.inv_quarter);
    // q·hi and q·mid are exact, so fusing those two changes nothing; q·lo gains a rounding.
    let r = madd::<FMA>(-q, k.quarter_hi, a);
    if !SPLIT {
        return (qi, r);
    }
    (
        qi,
        madd::<FMA>(-q, k.quarter_lo, madd::<FMA>(-q, k.quarter_mid, r)),
    )
}

/// `a·b + c`, fused (one rounding) when `FMA`, else as the shader writes it (two).
#[inline(always)]
fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// `(sin, cos)` of `x + q·π/2`, for |x| ≤ π/4 (a little beyond is fine).
#[inline(always)]
pub fn sincos_quadrant(x: f32, q: i32) -> (f32, f32) {
    sincos_quadrant_with::<false>(x, q)
}

#[inline(always)]
fn sincos_quadrant_with<const FMA: bool>(x: f32, q: i32) -> (f32, f32) {
    let z = x * x;
    let ps = madd::<FMA>(
        z,
        madd::<FMA>(z, -1.951_529_6e-4, 8.332_161e-3),
        -1.666_665_5e-1,
    );
    let s = madd::<FMA>(x * z, ps, x);
    let pc = madd::<FMA>(
        z,
        madd::<FMA>(z, 2.443_315_7e-5, -1.388_731_6e-3),
        4.166_664_6e-2,
    );
    let c = madd::<FMA>(z * z, pc, madd::<FMA>(-0.5, z, 1.0));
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
/// angle nor the offset loses precision. Without an offset (`OFFSET` false, chosen once per
/// call from the rig, as the shader's uniform branch does) the second reduction is skipped.
#[inline(always)]
fn angle_sincos<const OFFSET: bool, const SPLIT: bool, const FMA: bool>(
    raw: f32,
    scale: f32,
    offset: f32,
    k: &TransformParams,
) -> (f32, f32) {
    let (x, q) = angle_reduce::<OFFSET, SPLIT, FMA>(raw, scale, offset, k);
    sincos_quadrant_with::<FMA>(x, q)
}

/// The first half of [`angle_sincos`]: the angle as radians within about ±π/4 and a quarter
/// count.
#[inline(always)]
fn angle_reduce<const OFFSET: bool, const SPLIT: bool, const FMA: bool>(
    raw: f32,
    scale: f32,
    offset: f32,
    k: &TransformParams,
) -> (f32, i32) {
    let (qa, ra) = reduce::<SPLIT, FMA>(scale * raw, k);
    if !OFFSET {
        return (ra * k.rad_per_unit, qa);
    }
    let (qb, rb) = reduce::<SPLIT, FMA>(ra + offset, k);
    // Wrapping, as WGSL's i32 does: a non-finite angle saturates q and must not panic.
    (rb * k.rad_per_unit, qa.wrapping_add(qb))
}

/// One sample to one point: the closed form of seed eq. 5 with all six translation terms.
#[inline(always)]
pub fn transform_sample(d_raw: f32, pan: f32, tilt: f32, k: &TransformParams) -> Point {
    transform_sample_as::<false>(d_raw, pan, tilt, k)
}

/// [`transform_sample`] with fused multiply-adds (see [`transform`]), computed exactly on
/// any processor (`f32::mul_add`): the one-at-a-time twin of the FMA build.
pub fn transform_sample_fused(d_raw: f32, pan: f32, tilt: f32, k: &TransformParams) -> Point {
    transform_sample_as::<true>(d_raw, pan, tilt, k)
}

/// One sample, the specialization chosen for it alone.
#[inline(always)]
fn transform_sample_as<const FMA: bool>(
    d_raw: f32,
    pan: f32,
    tilt: f32,
    k: &TransformParams,
) -> Point {
    match (has_offsets(k), has_split(k)) {
        (false, false) => transform_sample_with::<false, false, FMA>(d_raw, pan, tilt, k),
        (false, true) => transform_sample_with::<false, true, FMA>(d_raw, pan, tilt, k),
        (true, false) => transform_sample_with::<true, false, FMA>(d_raw, pan, tilt, k),
        (true, true) => transform_sample_with::<true, true, FMA>(d_raw, pan, tilt, k),
    }
}

/// Whether the rig has angle offsets (and so needs the second reduction).
#[inline(always)]
fn has_offsets(k: &TransformParams) -> bool {
    k.pan_offset != 0.0 || k.tilt_offset != 0.0
}

/// Whether the quarter turn needs its Cody–Waite tail (radians; not degrees).
#[inline(always)]
fn has_split(k: &TransformParams) -> bool {
    k.quarter_mid != 0.0 || k.quarter_lo != 0.0
}

#[inline(always)]
fn transform_sample_with<const OFFSET: bool, const SPLIT: bool, const FMA: bool>(
    d_raw: f32,
    pan: f32,
    tilt: f32,
    k: &TransformParams,
) -> Point {
    let d = madd::<FMA>(d_raw, k.distance_scale, k.distance_offset);
    let (sa, ca) = angle_sincos::<OFFSET, SPLIT, FMA>(pan, k.pan_scale, k.pan_offset, k);
    let (sb, cb) = angle_sincos::<OFFSET, SPLIT, FMA>(tilt, k.tilt_scale, k.tilt_offset, k);
    place::<FMA>(d, sa, ca, sb, cb, k)
}

/// The point from the distance in metres and the sines and cosines of both angles.
#[inline(always)]
fn place<const FMA: bool>(
    d: f32,
    sa: f32,
    ca: f32,
    sb: f32,
    cb: f32,
    k: &TransformParams,
) -> Point {
    let [px, py, pz, _] = k.pan_translation;
    let [tx, ty, tz, _] = k.tilt_translation;
    let u = madd::<FMA>(d, cb, tx);
    Point::new(
        madd::<FMA>(ca, u, -(sa * ty)) + px,
        madd::<FMA>(sa, u, ca * ty) + py,
        madd::<FMA>(d, sb, tz) + pz,
    )
}

/// Transforms `samples` into `out` (same length) on all cores.
pub fn transform(k: &TransformParams, samples: &[Sample], out: &mut [Point]) {
    assert_eq!(samples.len(), out.len(), "one output point per sample");
    out.par_chunks_mut(TASK)
        .zip(samples.par_chunks(TASK))
        .for_each(|(out, samples)| transform_serial(k, samples, out));
}

/// [`transform`], and the reason code of every sample into `codes` ([`RawLimits::code`]) in
/// the same task, while its samples are in cache; whether any sample is invalid.
pub fn transform_classify(
    k: &TransformParams,
    limits: &RawLimits,
    samples: &[Sample],
    out: &mut [Point],
    codes: &mut [u8],
) -> bool {
    assert_eq!(samples.len(), out.len(), "one output point per sample");
    out.par_chunks_mut(TASK)
        .zip(codes.par_chunks_mut(TASK))
        .zip(samples.par_chunks(TASK))
        .map(|((out, codes), samples)| {
            #[cfg(target_arch = "x86_64")]
            if fuses() {
                // SAFETY: the processor supports AVX2 and FMA, checked by `fuses`.
                let (done, any) =
                    unsafe { avx2::transform_classify(k, limits, samples, out, codes) };
                transform_serial(k, &samples[done..], &mut out[done..]);
                return limits.codes(&samples[done..], &mut codes[done..]) | any;
            }
            transform_serial(k, samples, out);
            limits.codes(samples, codes)
        })
        .reduce(|| false, |a, b| a | b)
}

/// [`RawLimits::code`] of every sample into `codes`, on all cores; whether any is invalid.
pub fn classify(limits: &RawLimits, samples: &[Sample], codes: &mut [u8]) -> bool {
    codes
        .par_chunks_mut(TASK)
        .zip(samples.par_chunks(TASK))
        .map(|(codes, samples)| limits.codes(samples, codes))
        .reduce(|| false, |a, b| a | b)
}

/// The transform for processors with AVX2 and FMA, chosen at run time: every `a·b + c` is
/// fused, one rounding instead of two, which is no less accurate but differs in the last bits
/// from machines without FMA (and from the shader, whose `*` and `+` the driver may or may
/// not fuse). Whole steps of 16 samples run in the hand-written [`avx2`] kernel, the rest in
/// the compiled loop; both give [`transform_sample_fused`]'s bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn transform_avx2_fma(k: &TransformParams, samples: &[Sample], out: &mut [Point]) {
    // SAFETY: this function only runs where AVX2 and FMA are (its target features).
    let done = unsafe { avx2::transform(k, samples, out) };
    transform_loop::<true>(k, &samples[done..], &mut out[done..])
}

/// The unfused code compiled for AVX2 (for processors with AVX2 and no FMA): the same
/// arithmetic as the baseline build, so the results are bit-identical to it.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn transform_avx2(k: &TransformParams, samples: &[Sample], out: &mut [Point]) {
    transform_loop::<false>(k, samples, out)
}

/// The hot loop, with the offset and Cody–Waite-tail branches taken once outside it.
#[inline(always)]
fn transform_loop<const FMA: bool>(k: &TransformParams, samples: &[Sample], out: &mut [Point]) {
    #[inline(always)]
    fn run<const OFFSET: bool, const SPLIT: bool, const FMA: bool>(
        k: &TransformParams,
        samples: &[Sample],
        out: &mut [Point],
    ) {
        for (o, s) in out.iter_mut().zip(samples) {
            *o = transform_sample_with::<OFFSET, SPLIT, FMA>(s.distance, s.pan, s.tilt, k);
        }
    }
    match (has_offsets(k), has_split(k)) {
        (false, false) => run::<false, false, FMA>(k, samples, out),
        (false, true) => run::<false, true, FMA>(k, samples, out),
        (true, false) => run::<true, false, FMA>(k, samples, out),
        (true, true) => run::<true, true, FMA>(k, samples, out),
    }
}

/// Whether [`transform`] fuses multiply-adds on this processor (AVX2 and FMA), unless
/// `PANTILT_NO_FMA` is set: with it, every x86-64 machine gives the same bits.
pub fn fuses() -> bool {
    static FUSES: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *FUSES.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return std::env::var_os("PANTILT_NO_FMA").is_none();
        }
        false
    })
}

/// Transforms on the calling thread alone.
pub fn transform_serial(k: &TransformParams, samples: &[Sample], out: &mut [Point]) {
    assert_eq!(samples.len(), out.len(), "one output point per sample");
    #[cfg(target_arch = "x86_64")]
    if fuses() {
        // SAFETY: the processor supports AVX2 and FMA, checked by `fuses`.
        unsafe { transform_avx2_fma(k, samples, out) };
        return;
    } else if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the processor supports AVX2, checked just above.
        unsafe { transform_avx2(k, samples, out) };
        return;
    }
    transform_loop::<false>(k, samples, out)
}

/// The same transform one sample at a time in the baseline build, fused or not as `fused`
/// says: what the tests hold [`transform`] to, bit for bit, with `fused` = [`fuses`].
pub fn transform_scalar(k: &TransformParams, samples: &[Sample], out: &mut [Point], fused: bool) {
    for (o, s) in out.iter_mut().zip(samples) {
        *o = if fused {
            transform_sample_fused(s.distance, s.pan, s.tilt, k)
        } else {
            transform_sample(s.distance, s.pan, s.tilt, k)
        };
    }
}
