//! The fused (AVX2 + FMA) transform written with `std::arch` intrinsics: the same operations
//! in the same order as `transform_sample_with::<_, _, true>`, so its results are bit for bit
//! those of [`super::transform_sample_fused`] (tested). Every helper is a `#[target_feature]`
//! function, so the compiler enforces that they run only where AVX2 and FMA are. It exists for speed: the compiler's
//! vectorization of the loop runs one group of 8 samples at a time, and one sample's chain of
//! dependent operations is long enough that the processor then waits on it; here each
//! iteration carries two independent groups, and the records are (de)interleaved with a few
//! in-lane shuffles instead of the compiler's permutes. 1.4× the compiler's version here
//! (`pantilt bench`: 274 against 198 M samples/s on one core).

use std::arch::x86_64::*;

use crate::kernel::{KernelParams, RawLimits, COS, SIN};
use crate::sample::{Invalid, Point, Sample, Sweep};

/// Samples per iteration: two groups of eight.
pub(crate) const STEP: usize = 16;

/// The kernel constants, broadcast once per call.
struct Consts {
    dscale: __m256,
    doff: __m256,
    pan_scale: __m256,
    pan_offset: __m256,
    tilt_scale: __m256,
    tilt_offset: __m256,
    inv_quarter: __m256,
    hi: __m256,
    mid: __m256,
    lo: __m256,
    rad: __m256,
    p: [__m256; 3],
    t: [__m256; 3],
    /// The rows of the station's pose, when the rig has one.
    pose: Option<[[__m256; 4]; 3]>,
    /// The offsets by sweep code (`k.pan_offsets`, `k.tilt_offsets` in lanes 0–3), for a
    /// lane-wise lookup where the servos have backlash.
    pan_offsets: __m256,
    tilt_offsets: __m256,
}

#[target_feature(enable = "avx2,fma")]
#[inline]
fn splat(x: f32) -> __m256 {
    _mm256_set1_ps(x)
}

/// Eight samples (96 bytes at `p`) as three vectors: distances, pans, tilts.
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn load(p: *const f32) -> (__m256, __m256, __m256) {
    let m03 = _mm256_insertf128_ps(
        _mm256_castps128_ps256(_mm_loadu_ps(p)),
        _mm_loadu_ps(p.add(12)),
        1,
    );
    let m14 = _mm256_insertf128_ps(
        _mm256_castps128_ps256(_mm_loadu_ps(p.add(4))),
        _mm_loadu_ps(p.add(16)),
        1,
    );
    let m25 = _mm256_insertf128_ps(
        _mm256_castps128_ps256(_mm_loadu_ps(p.add(8))),
        _mm_loadu_ps(p.add(20)),
        1,
    );
    let xy = _mm256_shuffle_ps::<0b10_01_11_10>(m14, m25);
    let yz = _mm256_shuffle_ps::<0b01_00_10_01>(m03, m14);
    let x = _mm256_shuffle_ps::<0b10_00_11_00>(m03, xy);
    let y = _mm256_shuffle_ps::<0b11_01_10_00>(yz, xy);
    let z = _mm256_shuffle_ps::<0b11_00_11_01>(yz, m25);
    (x, y, z)
}

/// Three vectors of x, y, z as eight points (96 bytes at `p`).
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn store(p: *mut f32, x: __m256, y: __m256, z: __m256) {
    let rxy = _mm256_shuffle_ps::<0b10_00_10_00>(x, y);
    let ryz = _mm256_shuffle_ps::<0b11_01_11_01>(y, z);
    let rzx = _mm256_shuffle_ps::<0b11_01_10_00>(z, x);
    let r03 = _mm256_shuffle_ps::<0b10_00_10_00>(rxy, rzx);
    let r14 = _mm256_shuffle_ps::<0b11_01_10_00>(ryz, rxy);
    let r25 = _mm256_shuffle_ps::<0b11_01_11_01>(rzx, ryz);
    _mm_storeu_ps(p, _mm256_castps256_ps128(r03));
    _mm_storeu_ps(p.add(4), _mm256_castps256_ps128(r14));
    _mm_storeu_ps(p.add(8), _mm256_castps256_ps128(r25));
    _mm_storeu_ps(p.add(12), _mm256_extractf128_ps::<1>(r03));
    _mm_storeu_ps(p.add(16), _mm256_extractf128_ps::<1>(r14));
    _mm_storeu_ps(p.add(20), _mm256_extractf128_ps::<1>(r25));
}

/// `reduce::<SPLIT, true>`: the quarter count and the remainder.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn reduce<const SPLIT: bool>(a: __m256, c: &Consts) -> (__m256i, __m256) {
    let magic = splat(super::MAGIC);
    let t = _mm256_add_ps(_mm256_mul_ps(a, c.inv_quarter), magic);
    let q = _mm256_sub_ps(t, magic);
    let qi = _mm256_sub_epi32(
        _mm256_castps_si256(t),
        _mm256_set1_epi32(super::MAGIC.to_bits() as i32),
    );
    let r = _mm256_fnmadd_ps(q, c.hi, a);
    if !SPLIT {
        return (qi, r);
    }
    (qi, _mm256_fnmadd_ps(q, c.lo, _mm256_fnmadd_ps(q, c.mid, r)))
}

/// The reductions of `angle_sincos::<OFFSET, SPLIT, true>`: radians within about ±π/4 and a
/// quarter count.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn angle<const OFFSET: bool, const SPLIT: bool>(
    raw: __m256,
    scale: __m256,
    offset: __m256,
    c: &Consts,
) -> (__m256, __m256i) {
    let (qa, ra) = reduce::<SPLIT>(_mm256_mul_ps(scale, raw), c);
    if !OFFSET {
        return (_mm256_mul_ps(ra, c.rad), qa);
    }
    let (qb, rb) = reduce::<SPLIT>(_mm256_add_ps(ra, offset), c);
    (_mm256_mul_ps(rb, c.rad), _mm256_add_epi32(qa, qb))
}

/// `sincos_quadrant::<true>`.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn sincos(x: __m256, q: __m256i) -> (__m256, __m256) {
    let z = _mm256_mul_ps(x, x);
    let ps = _mm256_fmadd_ps(
        z,
        _mm256_fmadd_ps(z, splat(SIN[2]), splat(SIN[1])),
        splat(SIN[0]),
    );
    let s = _mm256_fmadd_ps(_mm256_mul_ps(x, z), ps, x);
    let pc = _mm256_fmadd_ps(
        z,
        _mm256_fmadd_ps(z, splat(COS[2]), splat(COS[1])),
        splat(COS[0]),
    );
    let c = _mm256_fmadd_ps(
        _mm256_mul_ps(z, z),
        pc,
        _mm256_fmadd_ps(splat(-0.5), z, splat(1.0)),
    );
    let one = _mm256_set1_epi32(1);
    let two = _mm256_set1_epi32(2);
    let swap = _mm256_castsi256_ps(_mm256_cmpeq_epi32(_mm256_and_si256(q, one), one));
    let s1 = _mm256_blendv_ps(s, c, swap);
    let c1 = _mm256_blendv_ps(c, s, swap);
    // Bit 1 of q (of q + 1 for the cosine) moved to the sign bit: negation, exactly.
    let sign_s = _mm256_slli_epi32::<30>(_mm256_and_si256(q, two));
    let sign_c = _mm256_slli_epi32::<30>(_mm256_and_si256(_mm256_add_epi32(q, one), two));
    (
        _mm256_xor_ps(s1, _mm256_castsi256_ps(sign_s)),
        _mm256_xor_ps(c1, _mm256_castsi256_ps(sign_c)),
    )
}

/// Eight samples' offsets by their sweeps (eight bytes at `p`): `offsets` of `super`.
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn swept_offsets(c: &Consts, p: *const u8) -> (__m256, __m256) {
    let codes = _mm256_cvtepu8_epi32(_mm_loadl_epi64(p as *const __m128i));
    let three = _mm256_set1_epi32(3);
    let pan = _mm256_and_si256(codes, three);
    let tilt = _mm256_and_si256(_mm256_srli_epi32::<2>(codes), three);
    (
        _mm256_permutevar8x32_ps(c.pan_offsets, pan),
        _mm256_permutevar8x32_ps(c.tilt_offsets, tilt),
    )
}

/// `transform_sample_with::<OFFSET, SPLIT, true>` on eight samples, with their offsets.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn group<const OFFSET: bool, const SPLIT: bool>(
    c: &Consts,
    (d_raw, pan, tilt): (__m256, __m256, __m256),
    (pan_offset, tilt_offset): (__m256, __m256),
) -> (__m256, __m256, __m256) {
    let d = _mm256_fmadd_ps(d_raw, c.dscale, c.doff);
    let (xa, qa) = angle::<OFFSET, SPLIT>(pan, c.pan_scale, pan_offset, c);
    let (xb, qb) = angle::<OFFSET, SPLIT>(tilt, c.tilt_scale, tilt_offset, c);
    let (sa, ca) = sincos(xa, qa);
    let (sb, cb) = sincos(xb, qb);
    let u = _mm256_fmadd_ps(d, cb, c.t[0]);
    (
        _mm256_add_ps(_mm256_fmsub_ps(ca, u, _mm256_mul_ps(sa, c.t[1])), c.p[0]),
        _mm256_add_ps(_mm256_fmadd_ps(sa, u, _mm256_mul_ps(ca, c.t[1])), c.p[1]),
        _mm256_add_ps(_mm256_fmadd_ps(d, sb, c.t[2]), c.p[2]),
    )
}

/// The reason codes of eight samples ([`RawLimits::code`], the same tests and the same order
/// of precedence), as 32-bit lanes.
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(crate) fn reason_codes(l: &RawLimits, (d, pan, tilt): (__m256, __m256, __m256)) -> __m256i {
    let finite = |x: __m256| {
        let abs = _mm256_and_si256(_mm256_castps_si256(x), _mm256_set1_epi32(0x7fff_ffff));
        _mm256_cmpgt_epi32(_mm256_set1_epi32(0x7f80_0000), abs)
    };
    let all_finite = _mm256_and_si256(_mm256_and_si256(finite(d), finite(pan)), finite(tilt));
    let within = |x: __m256, lo: f32, hi: f32| {
        _mm256_and_ps(
            _mm256_cmp_ps::<_CMP_GE_OQ>(x, splat(lo)),
            _mm256_cmp_ps::<_CMP_LE_OQ>(x, splat(hi)),
        )
    };
    let angles = _mm256_and_ps(
        within(pan, l.pan_lo, l.pan_hi),
        within(tilt, l.tilt_lo, l.tilt_hi),
    );
    // From the last reason to the first, as `RawLimits::code`: keep `code` where the test
    // passes, else take the reason's number.
    let keep = |code: __m256i, pass: __m256, reason: Invalid| {
        let reason = _mm256_set1_epi32(reason.code() as i32);
        _mm256_blendv_epi8(reason, code, _mm256_castps_si256(pass))
    };
    let mut code = _mm256_setzero_si256();
    code = keep(
        code,
        _mm256_cmp_ps::<_CMP_LE_OQ>(d, splat(l.distance_hi)),
        Invalid::AboveMaxRange,
    );
    code = keep(
        code,
        _mm256_cmp_ps::<_CMP_GE_OQ>(d, splat(l.distance_lo)),
        Invalid::BelowMinRange,
    );
    code = keep(code, angles, Invalid::AngleOutOfRange);
    // Unordered not-equal: a NaN sentinel (none) lets every distance pass.
    let no_sentinel = _mm256_and_ps(
        _mm256_cmp_ps::<_CMP_NEQ_UQ>(d, splat(l.sentinel0)),
        _mm256_cmp_ps::<_CMP_NEQ_UQ>(d, splat(l.sentinel1)),
    );
    code = keep(code, no_sentinel, Invalid::Sentinel);
    let positive = _mm256_cmp_ps::<_CMP_GT_OQ>(d, splat(0.0));
    code = keep(code, positive, Invalid::NoReturn);
    keep(code, _mm256_castsi256_ps(all_finite), Invalid::NonFinite)
}

/// Eight 32-bit codes as eight bytes at `p`.
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn store_codes(p: *mut u8, code: __m256i) {
    let words = _mm_packs_epi32(
        _mm256_castsi256_si128(code),
        _mm256_extracti128_si256::<1>(code),
    );
    _mm_storel_epi64(p as *mut __m128i, _mm_packus_epi16(words, words));
}

/// Transforms the first `samples.len() / STEP * STEP` samples, and writes their reason codes
/// (`k.limits`) into `codes` when given, from the values already loaded; returns how many, and
/// whether any of them is invalid.
#[target_feature(enable = "avx2,fma")]
pub(crate) fn transform(
    k: &KernelParams,
    samples: &[Sample],
    sweeps: Option<&[Sweep]>,
    out: &mut [Point],
    mut codes: Option<&mut [u8]>,
) -> (usize, bool) {
    assert_eq!(samples.len(), out.len(), "one output point per sample");
    if let Some(codes) = &codes {
        assert_eq!(codes.len(), samples.len(), "one code per sample");
    }
    let dst = out.as_mut_ptr() as *mut f32;
    let mut any = _mm256_setzero_si256();
    let n = for_each_group(k, samples, sweeps, |i, raw, (x, y, z)| {
        // SAFETY: `for_each_group` gives i + 8 <= samples.len(), the length of out and codes.
        unsafe {
            if let Some(codes) = codes.as_mut() {
                let code = reason_codes(&k.limits, raw);
                any = _mm256_or_si256(any, code);
                store_codes(codes.as_mut_ptr().add(i), code);
            }
            store(dst.add(3 * i), x, y, z);
        }
    });
    (n, _mm256_testz_si256(any, any) == 0)
}

/// Eight samples' raw values (distances, pans, tilts) or points (x, y, z).
pub(crate) type Lanes = (__m256, __m256, __m256);

/// Calls `f(i, raw, point)` for each group of eight samples from `i` in the first
/// `samples.len() / STEP * STEP`, in order, with the point placed by the station's pose when
/// the rig has one, and the offsets by each sample's sweep when its servos have backlash;
/// returns how many samples that is. The one loop of the AVX2 kernel: the conversion stores
/// what it gives, the render projects it.
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(crate) fn for_each_group(
    k: &KernelParams,
    samples: &[Sample],
    sweeps: Option<&[Sweep]>,
    f: impl FnMut(usize, Lanes, Lanes),
) -> usize {
    let [px, py, pz, _] = k.pan_translation;
    let [tx, ty, tz, _] = k.tilt_translation;
    let c = Consts {
        dscale: splat(k.distance_scale),
        doff: splat(k.distance_offset),
        pan_scale: splat(k.pan_scale),
        pan_offset: splat(k.pan_offset),
        tilt_scale: splat(k.tilt_scale),
        tilt_offset: splat(k.tilt_offset),
        inv_quarter: splat(k.inv_quarter),
        hi: splat(k.quarter_hi),
        mid: splat(k.quarter_mid),
        lo: splat(k.quarter_lo),
        rad: splat(k.rad_per_unit),
        p: [splat(px), splat(py), splat(pz)],
        t: [splat(tx), splat(ty), splat(tz)],
        pose: (k.has_pose != 0).then(|| {
            let row = |r: &[f32; 4]| [splat(r[0]), splat(r[1]), splat(r[2]), splat(r[3])];
            [row(&k.pose_x), row(&k.pose_y), row(&k.pose_z)]
        }),
        pan_offsets: _mm256_setr_ps(
            k.pan_offsets[0],
            k.pan_offsets[1],
            k.pan_offsets[2],
            k.pan_offsets[3],
            0.0,
            0.0,
            0.0,
            0.0,
        ),
        tilt_offsets: _mm256_setr_ps(
            k.tilt_offsets[0],
            k.tilt_offsets[1],
            k.tilt_offsets[2],
            k.tilt_offsets[3],
            0.0,
            0.0,
            0.0,
            0.0,
        ),
    };
    let sweeps = sweeps.filter(|_| k.has_backlash != 0);
    if let Some(s) = sweeps {
        assert!(
            s.len() >= samples.len() / STEP * STEP,
            "one sweep per sample"
        );
    }
    // The sweeps' lookup only where the servos have backlash: the loop without it is the
    // loop of a rig without.
    match (k.has_offsets(), k.has_split(), sweeps) {
        (false, false, None) => run::<false, false, false>(&c, samples, &[], f),
        (false, true, None) => run::<false, true, false>(&c, samples, &[], f),
        (true, false, None) => run::<true, false, false>(&c, samples, &[], f),
        (true, true, None) => run::<true, true, false>(&c, samples, &[], f),
        (false, false, Some(s)) => run::<false, false, true>(&c, samples, s, f),
        (false, true, Some(s)) => run::<false, true, true>(&c, samples, s, f),
        (true, false, Some(s)) => run::<true, false, true>(&c, samples, s, f),
        (true, true, Some(s)) => run::<true, true, true>(&c, samples, s, f),
    }
}

#[target_feature(enable = "avx2,fma")]
#[inline]
fn run<const OFFSET: bool, const SPLIT: bool, const SWEPT: bool>(
    c: &Consts,
    samples: &[Sample],
    sweeps: &[Sweep],
    mut f: impl FnMut(usize, Lanes, Lanes),
) -> usize {
    let n = samples.len() / STEP * STEP;
    let src = samples.as_ptr() as *const f32;
    let rig_offsets = (c.pan_offset, c.tilt_offset);
    let mut i = 0;
    while i < n {
        // SAFETY: i + STEP <= n <= samples.len(): 16 samples of 12 bytes.
        let (a, b) = unsafe { (load(src.add(3 * i)), load(src.add(3 * i + 24))) };
        // SAFETY: as above, 16 sweeps of a byte (checked by the caller).
        let (oa, ob) = if SWEPT {
            unsafe {
                let p = sweeps.as_ptr().add(i) as *const u8;
                (swept_offsets(c, p), swept_offsets(c, p.add(8)))
            }
        } else {
            (rig_offsets, rig_offsets)
        };
        // Both groups' loads first, then both computations, so that their independent
        // chains overlap.
        let (pa, pb) = (
            group::<OFFSET, SPLIT>(c, a, oa),
            group::<OFFSET, SPLIT>(c, b, ob),
        );
        let (pa, pb) = match &c.pose {
            Some(pose) => (place(pose, pa), place(pose, pb)),
            None => (pa, pb),
        };
        f(i, a, pa);
        f(i + 8, b, pb);
        i += STEP;
    }
    n
}

/// `place::<true>`: the points in the world frame of the station's pose.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn place(pose: &[[__m256; 4]; 3], (x, y, z): Lanes) -> Lanes {
    let row = |r: &[__m256; 4]| {
        _mm256_add_ps(
            _mm256_fmadd_ps(r[2], z, _mm256_fmadd_ps(r[1], y, _mm256_mul_ps(r[0], x))),
            r[3],
        )
    };
    (row(&pose[0]), row(&pose[1]), row(&pose[2]))
}
