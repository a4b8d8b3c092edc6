//! Which samples become points: the one validity test of pantilt. [`Rig::reason_code`] is the
//! definition, in f64 on the physical values; [`RawLimits`] is the same test as six intervals
//! of raw f32 values, found once per rig by bisection on the definition itself, so that its
//! answer is the definition's for every f32. Convert, info, the CPU and GPU renders and the
//! range image all classify with these limits (through [`super::KernelParams::limits`]); the
//! AVX2 kernel and `shaders/transform.wgsl` (`reason_code`) are its twins, held to it by the
//! tests.

use bytemuck::{Pod, Zeroable};

use crate::rig::Rig;
use crate::sample::{Invalid, Sample};

/// Angles with a larger magnitude than this (in radians, after scale and offset) are invalid:
/// the f32 kernels reduce angles by quarter turns with a 16-bit quarter count (see
/// [`super::SPLIT_BITS`]), and the accuracy bound holds only within it. 1e5 rad is about
/// 16 000 turns.
pub const MAX_ANGLE_RAD: f64 = 1.0e5;

impl Rig {
    /// Whether a raw sample becomes a point, and if not, why (the first reason of
    /// [`Invalid::ALL`] that applies).
    #[inline]
    pub fn classify(&self, s: &Sample) -> Option<Invalid> {
        Invalid::from_code(self.reason_code(s))
    }

    /// [`Rig::classify`] as a number: 0 for a point, else [`Invalid::code`]. This is the
    /// definition, in f64; [`RawLimits`] is its fast form.
    pub fn reason_code(&self, s: &Sample) -> u8 {
        let finite = s.distance.is_finite() & s.pan.is_finite() & s.tilt.is_finite();
        let (d, a, b) = self.physical(s);
        let angles = (a.abs() <= MAX_ANGLE_RAD) & (b.abs() <= MAX_ANGLE_RAD);
        let (min_range, max_range) = self.range();
        let why = if !finite {
            Invalid::NonFinite
        } else if s.distance <= 0.0 {
            Invalid::NoReturn
        } else if self.sentinels().contains(&s.distance) {
            Invalid::Sentinel
        } else if !angles {
            Invalid::AngleOutOfRange
        } else if d < min_range {
            Invalid::BelowMinRange
        } else if d > max_range {
            Invalid::AboveMaxRange
        } else {
            return 0;
        };
        why.code()
    }
}

/// [`Rig::reason_code`] with every test on raw f32 values: a raw sample is valid when each of
/// its values lies in its interval (ends included) and its distance is no sentinel. Infinite
/// ends stand for "no limit" or, reversed, "nothing passes"; a NaN sentinel for none.
///
/// Keep in sync with `RawLimits` in `shaders/transform.wgsl` (32 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct RawLimits {
    /// The least raw distance at or above `min_range`.
    pub distance_lo: f32,
    /// The greatest raw distance at or below `max_range`.
    pub distance_hi: f32,
    /// The least raw pan within ±[`MAX_ANGLE_RAD`].
    pub pan_lo: f32,
    /// The greatest raw pan within ±[`MAX_ANGLE_RAD`].
    pub pan_hi: f32,
    /// The least raw tilt within ±[`MAX_ANGLE_RAD`].
    pub tilt_lo: f32,
    /// The greatest raw tilt within ±[`MAX_ANGLE_RAD`].
    pub tilt_hi: f32,
    /// The sensor's sentinels as raw distances ([`Rig::sentinels`]; NaN: none).
    pub sentinel0: f32,
    /// The second, as `sentinel0`.
    pub sentinel1: f32,
}

impl RawLimits {
    /// The limits of `rig`'s validity test.
    pub fn new(rig: &Rig) -> RawLimits {
        // Each physical value is a monotone function of its raw value (f64 rounding keeps
        // order), so each test holds on an interval of raw values, found once by bisection
        // on the f64 formula itself: the fast test then gives the same answer for every f32.
        let angle = |scale: f64, to_rad: &dyn Fn(f32) -> f64| {
            let low = |x: f32| to_rad(x) >= -MAX_ANGLE_RAD;
            let high = |x: f32| to_rad(x) <= MAX_ANGLE_RAD;
            if scale > 0.0 {
                (first_true(&low), last_true(&high))
            } else {
                (first_true(&high), last_true(&low))
            }
        };
        let (pan_lo, pan_hi) = angle(rig.pan_scale, &|x| rig.pan_rad(x as f64));
        let (tilt_lo, tilt_hi) = angle(rig.tilt_scale, &|x| rig.tilt_rad(x as f64));
        let (min_range, max_range) = rig.range();
        let [sentinel0, sentinel1] = rig.sentinels();
        RawLimits {
            distance_lo: first_true(&|x| rig.distance_m(x as f64) >= min_range),
            distance_hi: last_true(&|x| rig.distance_m(x as f64) <= max_range),
            pan_lo,
            pan_hi,
            tilt_lo,
            tilt_hi,
            sentinel0,
            sentinel1,
        }
    }

    /// The code [`Rig::reason_code`] gives `s`. Every test is computed and the first failing
    /// one is picked with selects, not branches, so a loop over samples vectorizes: this runs
    /// on every sample of every conversion.
    #[inline(always)]
    pub fn code(&self, s: &Sample) -> u8 {
        let finite = s.distance.is_finite() & s.pan.is_finite() & s.tilt.is_finite();
        let angles = (s.pan >= self.pan_lo)
            & (s.pan <= self.pan_hi)
            & (s.tilt >= self.tilt_lo)
            & (s.tilt <= self.tilt_hi);
        // From the last reason to the first, so that the first that applies is kept.
        let mut code = 0;
        code = if s.distance <= self.distance_hi {
            code
        } else {
            Invalid::AboveMaxRange.code()
        };
        code = if s.distance >= self.distance_lo {
            code
        } else {
            Invalid::BelowMinRange.code()
        };
        code = if angles {
            code
        } else {
            Invalid::AngleOutOfRange.code()
        };
        code = if (s.distance != self.sentinel0) & (s.distance != self.sentinel1) {
            code
        } else {
            Invalid::Sentinel.code()
        };
        code = if s.distance > 0.0 {
            code
        } else {
            Invalid::NoReturn.code()
        };
        if finite {
            code
        } else {
            Invalid::NonFinite.code()
        }
    }

    /// The code of every sample, into `codes` (same length); whether any sample is invalid.
    pub fn codes(&self, samples: &[Sample], codes: &mut [u8]) -> bool {
        assert_eq!(samples.len(), codes.len(), "one code per sample");
        #[inline(always)]
        fn run(limits: &RawLimits, samples: &[Sample], codes: &mut [u8]) -> bool {
            let mut any = 0;
            for (c, s) in codes.iter_mut().zip(samples) {
                *c = limits.code(s);
                any |= *c;
            }
            any != 0
        }
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        fn run_avx2(limits: &RawLimits, samples: &[Sample], codes: &mut [u8]) -> bool {
            run(limits, samples, codes)
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the processor supports AVX2, checked just above.
            return unsafe { run_avx2(self, samples, codes) };
        }
        run(self, samples, codes)
    }
}

/// A key that orders f32 values (NaN aside) as integers, and back. The WGSL twin of the
/// validity test compares these keys (integer comparisons are exact on any GPU, even one that
/// flushes subnormal floats to zero).
fn order_key(x: f32) -> u32 {
    let b = x.to_bits();
    if b & 0x8000_0000 != 0 {
        !b
    } else {
        b | 0x8000_0000
    }
}

fn from_order_key(k: u32) -> f32 {
    f32::from_bits(if k & 0x8000_0000 != 0 {
        k & 0x7fff_ffff
    } else {
        !k
    })
}

/// The least finite f32 for which `p`, false then true along the line, holds: −∞ when it
/// holds for all, +∞ when for none.
fn first_true(p: &dyn Fn(f32) -> bool) -> f32 {
    if p(-f32::MAX) {
        return f32::NEG_INFINITY;
    }
    if !p(f32::MAX) {
        return f32::INFINITY;
    }
    // p(lo) is false and p(hi) true throughout.
    let (mut lo, mut hi) = (order_key(-f32::MAX), order_key(f32::MAX));
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if p(from_order_key(mid)) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    from_order_key(hi)
}

/// The greatest finite f32 for which `p`, true then false along the line, holds: +∞ when it
/// holds for all, −∞ when for none.
fn last_true(p: &dyn Fn(f32) -> bool) -> f32 {
    -first_true(&|x| p(-x))
}
