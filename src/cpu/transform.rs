//! The production CPU transform: f32, branch-free, vectorized, split over threads with rayon.
//! CPU twin of `shaders/transform.wgsl`: the functions below have the shader's names and do its
//! operations in its order, so the two can be read side by side. Two kernels ship
//! ([`CpuKernel`]): the hand-written AVX2 + FMA one (`transform/avx2.rs`) where the processor
//! has both, and the portable loop, which gives the same bits on every machine.

use rayon::prelude::*;

#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2;

use crate::kernel::{KernelParams, RawLimits, COS, SIN};
use crate::sample::{Point, Sample, Sweep};

/// Samples per rayon task: big enough to amortize scheduling, small enough to balance.
const TASK: usize = 16 * 1024;

/// 1.5 · 2^23: adding it rounds an f32 below 2^22 to an integer, ties to even.
const MAGIC: f32 = 12_582_912.0;

/// Which CPU kernel runs the transform.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CpuKernel {
    /// Fused multiply-adds in the hand-written AVX2 kernel where the processor has AVX2 and
    /// FMA (one rounding instead of two: as accurate, but the last bits differ from machines
    /// without FMA); the portable loop elsewhere.
    #[default]
    Fastest,
    /// The portable loop, unfused: the same bits on every machine.
    Portable,
}

impl CpuKernel {
    /// Whether this kernel fuses multiply-adds on this processor.
    pub fn fuses(self) -> bool {
        self == CpuKernel::Fastest && has_avx2_fma()
    }
}

/// Whether the processor has AVX2 and FMA (checked once).
fn has_avx2_fma() -> bool {
    static HAS: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *HAS.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        return std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma");
        #[allow(unreachable_code)]
        false
    })
}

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
fn reduce<const SPLIT: bool, const FMA: bool>(a: f32, k: &KernelParams) -> (i32, f32) {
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

/// `(sin, cos)` of `x + q·π/2`, for |x| ≤ π/4 (a little beyond is fine), with the polynomials
/// of [`SIN`] and [`COS`].
#[inline(always)]
fn sincos_quadrant<const FMA: bool>(x: f32, q: i32) -> (f32, f32) {
    let z = x * x;
    let ps = madd::<FMA>(z, madd::<FMA>(z, SIN[2], SIN[1]), SIN[0]);
    let s = madd::<FMA>(x * z, ps, x);
    let pc = madd::<FMA>(z, madd::<FMA>(z, COS[2], COS[1]), COS[0]);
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
    k: &KernelParams,
) -> (f32, f32) {
    let (qa, ra) = reduce::<SPLIT, FMA>(scale * raw, k);
    if !OFFSET {
        return sincos_quadrant::<FMA>(ra * k.rad_per_unit, qa);
    }
    let (qb, rb) = reduce::<SPLIT, FMA>(ra + offset, k);
    // Wrapping, as WGSL's i32 does: a non-finite angle saturates q and must not panic.
    sincos_quadrant::<FMA>(rb * k.rad_per_unit, qa.wrapping_add(qb))
}

/// One sample to one point: the closed form of seed eq. 5 with all six translation terms,
/// unfused — what the portable kernel computes for each sample. `sweep` picks the offsets
/// where the servos have backlash (`k.has_backlash`).
#[inline(always)]
pub fn transform_sample(d_raw: f32, pan: f32, tilt: f32, sweep: Sweep, k: &KernelParams) -> Point {
    transform_sample_as::<false>(d_raw, pan, tilt, sweep, k)
}

/// [`transform_sample`] with every multiply-add fused, computed exactly on any processor
/// (`f32::mul_add`): the one-at-a-time twin of the AVX2 + FMA kernel.
pub fn transform_sample_fused(
    d_raw: f32,
    pan: f32,
    tilt: f32,
    sweep: Sweep,
    k: &KernelParams,
) -> Point {
    transform_sample_as::<true>(d_raw, pan, tilt, sweep, k)
}

/// The offsets of a sample after `sweep`: by sweep where the servos have backlash, else the
/// rig's (the shader's `transform_sample` picks them alike).
#[inline(always)]
fn offsets(k: &KernelParams, sweep: Sweep) -> (f32, f32) {
    if k.has_backlash != 0 {
        k.offsets(sweep)
    } else {
        (k.pan_offset, k.tilt_offset)
    }
}

/// One sample, the specialization chosen for it alone.
#[inline(always)]
fn transform_sample_as<const FMA: bool>(
    d_raw: f32,
    pan: f32,
    tilt: f32,
    sweep: Sweep,
    k: &KernelParams,
) -> Point {
    let o = offsets(k, sweep);
    let x = match (k.has_offsets(), k.has_split()) {
        (false, false) => transform_sample_with::<false, false, FMA>(d_raw, pan, tilt, o, k),
        (false, true) => transform_sample_with::<false, true, FMA>(d_raw, pan, tilt, o, k),
        (true, false) => transform_sample_with::<true, false, FMA>(d_raw, pan, tilt, o, k),
        (true, true) => transform_sample_with::<true, true, FMA>(d_raw, pan, tilt, o, k),
    };
    if k.has_pose == 0 {
        return x;
    }
    place::<FMA>(&x, k)
}

/// The point in the world frame of the station's pose: `shaders/transform.wgsl`'s `place`.
#[inline(always)]
fn place<const FMA: bool>(x: &Point, k: &KernelParams) -> Point {
    #[inline(always)]
    fn row<const FMA: bool>(r: &[f32; 4], x: &Point) -> f32 {
        madd::<FMA>(r[2], x.z, madd::<FMA>(r[1], x.y, r[0] * x.x)) + r[3]
    }
    Point::new(
        row::<FMA>(&k.pose_x, x),
        row::<FMA>(&k.pose_y, x),
        row::<FMA>(&k.pose_z, x),
    )
}

/// [`place`] on every point, in place, after the kernels have transformed them: a pass over
/// points still in cache, so the transform kernels need no pose variants.
#[inline(always)]
fn place_all<const FMA: bool>(k: &KernelParams, out: &mut [Point]) {
    for p in out {
        *p = place::<FMA>(p, k);
    }
}

#[inline(always)]
fn transform_sample_with<const OFFSET: bool, const SPLIT: bool, const FMA: bool>(
    d_raw: f32,
    pan: f32,
    tilt: f32,
    (pan_offset, tilt_offset): (f32, f32),
    k: &KernelParams,
) -> Point {
    let d = madd::<FMA>(d_raw, k.distance_scale, k.distance_offset);
    let (sa, ca) = angle_sincos::<OFFSET, SPLIT, FMA>(pan, k.pan_scale, pan_offset, k);
    let (sb, cb) = angle_sincos::<OFFSET, SPLIT, FMA>(tilt, k.tilt_scale, tilt_offset, k);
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
pub fn transform(kernel: CpuKernel, k: &KernelParams, samples: &[Sample], out: &mut [Point]) {
    transform_swept(kernel, k, samples, None, out)
}

/// [`transform`] with each sample's sweep, for a rig whose servos have backlash (without
/// sweeps every sample is taken as not yet moved).
pub fn transform_swept(
    kernel: CpuKernel,
    k: &KernelParams,
    samples: &[Sample],
    sweeps: Option<&[Sweep]>,
    out: &mut [Point],
) {
    assert_eq!(samples.len(), out.len(), "one output point per sample");
    out.par_chunks_mut(TASK)
        .zip(samples.par_chunks(TASK))
        .enumerate()
        .for_each(|(i, (out, samples))| {
            let sweeps = sweeps.map(|s| &s[i * TASK..i * TASK + samples.len()]);
            serial(kernel, k, samples, sweeps, out, None);
        });
}

/// [`transform_swept`], and the reason code of every sample into `codes`
/// ([`RawLimits::code`] with `k.limits`) in the same task, while its samples are in cache;
/// whether any sample is invalid.
pub fn transform_classify(
    kernel: CpuKernel,
    k: &KernelParams,
    samples: &[Sample],
    sweeps: Option<&[Sweep]>,
    out: &mut [Point],
    codes: &mut [u8],
) -> bool {
    assert_eq!(samples.len(), out.len(), "one output point per sample");
    assert_eq!(samples.len(), codes.len(), "one code per sample");
    out.par_chunks_mut(TASK)
        .zip(codes.par_chunks_mut(TASK))
        .zip(samples.par_chunks(TASK))
        .enumerate()
        .map(|(i, ((out, codes), samples))| {
            let sweeps = sweeps.map(|s| &s[i * TASK..i * TASK + samples.len()]);
            transform_classify_serial(kernel, k, samples, sweeps, out, codes)
        })
        .reduce(|| false, |a, b| a | b)
}

/// [`transform_classify`] on the calling thread alone.
pub fn transform_classify_serial(
    kernel: CpuKernel,
    k: &KernelParams,
    samples: &[Sample],
    sweeps: Option<&[Sweep]>,
    out: &mut [Point],
    codes: &mut [u8],
) -> bool {
    assert_eq!(samples.len(), codes.len(), "one code per sample");
    serial(kernel, k, samples, sweeps, out, Some(codes))
}

/// The transform of one task, and the reason codes when `codes` is given (whether any sample
/// is invalid; false without codes).
fn serial(
    kernel: CpuKernel,
    k: &KernelParams,
    samples: &[Sample],
    sweeps: Option<&[Sweep]>,
    out: &mut [Point],
    mut codes: Option<&mut [u8]>,
) -> bool {
    assert_eq!(samples.len(), out.len(), "one output point per sample");
    if let Some(s) = sweeps {
        assert_eq!(s.len(), samples.len(), "one sweep per sample");
    }
    // Sweeps are read only where the servos have backlash.
    let sweeps = sweeps.filter(|_| k.has_backlash != 0);
    #[cfg(target_arch = "x86_64")]
    if kernel.fuses() {
        // SAFETY: the processor has AVX2 and FMA (`fuses`).
        let (done, any) = unsafe { avx2::transform(k, samples, sweeps, out, codes.as_deref_mut()) };
        // SAFETY: as above.
        unsafe {
            transform_fused_tail(
                k,
                &samples[done..],
                sweeps.map(|s| &s[done..]),
                &mut out[done..],
            )
        };
        if k.has_pose != 0 {
            // The kernel placed its groups' points; the tail's are left.
            // SAFETY: as above.
            unsafe { place_all_fused(k, &mut out[done..]) };
        }
        return codes.is_some_and(|c| k.limits.codes(&samples[done..], &mut c[done..])) | any;
    }
    let _ = kernel;
    transform_loop::<false>(k, samples, sweeps, out);
    if k.has_pose != 0 {
        place_all::<false>(k, out);
    }
    codes.is_some_and(|c| k.limits.codes(samples, c))
}

/// [`place_all`] fused, as the AVX2 + FMA kernel fuses.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn place_all_fused(k: &KernelParams, out: &mut [Point]) {
    place_all::<true>(k, out)
}

/// [`RawLimits::code`] of every sample into `codes`, on all cores; whether any is invalid.
pub fn classify(limits: &RawLimits, samples: &[Sample], codes: &mut [u8]) -> bool {
    codes
        .par_chunks_mut(TASK)
        .zip(samples.par_chunks(TASK))
        .map(|(codes, samples)| limits.codes(samples, codes))
        .reduce(|| false, |a, b| a | b)
}

/// Transforms on the calling thread alone.
pub fn transform_serial(
    kernel: CpuKernel,
    k: &KernelParams,
    samples: &[Sample],
    sweeps: Option<&[Sweep]>,
    out: &mut [Point],
) {
    serial(kernel, k, samples, sweeps, out, None);
}

/// The samples the AVX2 kernel leaves (fewer than its step), fused as it fuses: the compiled
/// loop with FMA enabled, so `mul_add` is one instruction. Both give
/// [`transform_sample_fused`]'s bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn transform_fused_tail(
    k: &KernelParams,
    samples: &[Sample],
    sweeps: Option<&[Sweep]>,
    out: &mut [Point],
) {
    transform_loop::<true>(k, samples, sweeps, out)
}

/// The hot loop, with the offset and Cody–Waite-tail branches taken once outside it. Unfused,
/// it is the portable kernel (baseline SSE2 on x86-64). With sweeps (backlash), each sample's
/// offsets are picked by its sweep, in a loop of its own.
#[inline(always)]
fn transform_loop<const FMA: bool>(
    k: &KernelParams,
    samples: &[Sample],
    sweeps: Option<&[Sweep]>,
    out: &mut [Point],
) {
    #[inline(always)]
    fn run<const OFFSET: bool, const SPLIT: bool, const FMA: bool>(
        k: &KernelParams,
        samples: &[Sample],
        sweeps: Option<&[Sweep]>,
        out: &mut [Point],
    ) {
        match sweeps {
            None => {
                let o = offsets(k, Sweep::NONE);
                for (p, s) in out.iter_mut().zip(samples) {
                    *p = transform_sample_with::<OFFSET, SPLIT, FMA>(
                        s.distance, s.pan, s.tilt, o, k,
                    );
                }
            }
            Some(sweeps) => {
                for ((p, s), &w) in out.iter_mut().zip(samples).zip(sweeps) {
                    let o = offsets(k, w);
                    *p = transform_sample_with::<OFFSET, SPLIT, FMA>(
                        s.distance, s.pan, s.tilt, o, k,
                    );
                }
            }
        }
    }
    match (k.has_offsets(), k.has_split()) {
        (false, false) => run::<false, false, FMA>(k, samples, sweeps, out),
        (false, true) => run::<false, true, FMA>(k, samples, sweeps, out),
        (true, false) => run::<true, false, FMA>(k, samples, sweeps, out),
        (true, true) => run::<true, true, FMA>(k, samples, sweeps, out),
    }
}

/// The same transform one sample at a time, fused or not as `fused` says: what the tests hold
/// [`transform`] to, bit for bit, with `fused` = [`CpuKernel::fuses`].
pub fn transform_scalar(
    k: &KernelParams,
    samples: &[Sample],
    sweeps: Option<&[Sweep]>,
    out: &mut [Point],
    fused: bool,
) {
    for (i, (o, s)) in out.iter_mut().zip(samples).enumerate() {
        let w = sweeps.map_or(Sweep::NONE, |w| w[i]);
        *o = if fused {
            transform_sample_fused(s.distance, s.pan, s.tilt, w, k)
        } else {
            transform_sample(s.distance, s.pan, s.tilt, w, k)
        };
    }
}
