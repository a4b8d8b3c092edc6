//! The rig: what turns a raw sample `(d, α, β)` into a point. All the geometry of pantilt lives
//! here, in f64; the f32 kernels get their constants from [`Rig::kernel_params`].
//!
//! Frame (the seed's): x forward, y right, z up. Positive α turns the beam from +x toward +y,
//! positive β raises it toward +z.

use std::f64::consts::{FRAC_PI_2, PI};
use std::path::Path;

use glam::{DMat4, DVec3, DVec4};
use serde::Deserialize;

use crate::error::{Error, Result};
use crate::types::{Sample, TransformParams};

/// Angles with a larger magnitude than this (in radians, after scale and offset) are invalid:
/// the f32 kernels reduce angles by quarter turns with a 16-bit quarter count, and the accuracy
/// bound holds only within it. 1e5 rad is about 16 000 turns.
pub const MAX_ANGLE_RAD: f64 = 1.0e5;

/// The unit of the raw pan and tilt values (and of `pan_offset`, `tilt_offset`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AngleUnit {
    #[default]
    Deg,
    Rad,
}

impl AngleUnit {
    /// Radians per unit.
    pub fn to_rad(self) -> f64 {
        match self {
            AngleUnit::Deg => PI / 180.0,
            AngleUnit::Rad => 1.0,
        }
    }
    /// A quarter turn in this unit.
    pub fn quarter_turn(self) -> f64 {
        FRAC_PI_2 / self.to_rad()
    }
}

/// The unit of the raw distance values.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DistanceUnit {
    #[default]
    M,
    Cm,
    Mm,
}

impl DistanceUnit {
    /// Metres per unit.
    pub fn to_m(self) -> f64 {
        match self {
            DistanceUnit::M => 1.0,
            DistanceUnit::Cm => 0.01,
            DistanceUnit::Mm => 0.001,
        }
    }
}

/// A pan/tilt rig: the bracket translations of both joints and how raw values map to angles
/// and metres. Read from TOML with [`Rig::load`]; every key is optional.
///
/// ```toml
/// pan_translation = [0.0, 0.0, 0.05]   # p = (px, py, pz), metres
/// tilt_translation = [0.02, 0.0, 0.03] # t = (tx, ty, tz), metres
/// angle_unit = "deg"                   # or "rad"
/// distance_unit = "cm"                 # "m", "cm" or "mm"
/// ```
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Rig {
    /// `p = (px, py, pz)`: the pan joint's translation (seed eq. 3), metres.
    pub pan_translation: [f64; 3],
    /// `t = (tx, ty, tz)`: the tilt joint's translation (seed eq. 4), metres.
    pub tilt_translation: [f64; 3],
    pub angle_unit: AngleUnit,
    pub distance_unit: DistanceUnit,
    /// Servo zero, in `angle_unit`: `α = pan_scale · raw + pan_offset`.
    pub pan_offset: f64,
    /// Servo zero, in `angle_unit`: `β = tilt_scale · raw + tilt_offset`.
    pub tilt_offset: f64,
    /// `angle_unit`s per raw unit (a sign, or degrees per servo step).
    pub pan_scale: f64,
    /// `angle_unit`s per raw unit (a sign, or degrees per servo step).
    pub tilt_scale: f64,
    /// Sensor bias in metres, added after the unit conversion.
    pub distance_offset: f64,
    /// Samples nearer than this (metres) are dropped.
    pub min_range: f64,
    /// Samples farther than this (metres) are dropped.
    pub max_range: f64,
}

impl Default for Rig {
    fn default() -> Self {
        Rig {
            pan_translation: [0.0; 3],
            tilt_translation: [0.0; 3],
            angle_unit: AngleUnit::Deg,
            distance_unit: DistanceUnit::M,
            pan_offset: 0.0,
            tilt_offset: 0.0,
            pan_scale: 1.0,
            tilt_scale: 1.0,
            distance_offset: 0.0,
            min_range: 0.0,
            max_range: f64::INFINITY,
        }
    }
}

/// Why a sample is not turned into a point. The order is the order of the checks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Invalid {
    /// A field is NaN or infinite.
    NonFinite,
    /// The raw distance is zero or negative: the sensor saw no return.
    NoReturn,
    /// An angle's magnitude exceeds [`MAX_ANGLE_RAD`].
    AngleOutOfRange,
    /// Nearer than `min_range`.
    BelowMinRange,
    /// Farther than `max_range`.
    AboveMaxRange,
}

impl Invalid {
    pub const ALL: [Invalid; 5] = [
        Invalid::NonFinite,
        Invalid::NoReturn,
        Invalid::AngleOutOfRange,
        Invalid::BelowMinRange,
        Invalid::AboveMaxRange,
    ];
    /// The reason for a code of [`Rig::reason_code`] (0: none).
    pub fn from_code(code: u8) -> Option<Invalid> {
        code.checked_sub(1).map(|i| Invalid::ALL[i as usize])
    }

    /// A short name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Invalid::NonFinite => "non-finite",
            Invalid::NoReturn => "no return",
            Invalid::AngleOutOfRange => "angle out of range",
            Invalid::BelowMinRange => "below min_range",
            Invalid::AboveMaxRange => "above max_range",
        }
    }
}

impl Rig {
    /// Parses a rig from TOML text; `path` names it in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<Rig> {
        let rig: Rig = toml::from_str(text).map_err(|e| Error::Rig {
            path: path.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        rig.validate().map_err(|e| Error::Rig {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        Ok(rig)
    }

    /// Reads and parses a rig file.
    pub fn load(path: &Path) -> Result<Rig> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Rig::from_toml(&text, path)
    }

    /// Checks that every value can be used: finite translations, non-zero finite scales,
    /// `0 ≤ min_range ≤ max_range`.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str, v: f64| Err(Error::RigValue(format!("{what} = {v} is not allowed")));
        for (name, t) in [
            ("pan_translation", self.pan_translation),
            ("tilt_translation", self.tilt_translation),
        ] {
            for v in t {
                if !v.is_finite() {
                    return bad(name, v);
                }
            }
        }
        for (name, v) in [
            ("pan_scale", self.pan_scale),
            ("tilt_scale", self.tilt_scale),
        ] {
            if !v.is_finite() || v == 0.0 {
                return bad(name, v);
            }
        }
        for (name, v) in [
            ("pan_offset", self.pan_offset),
            ("tilt_offset", self.tilt_offset),
            ("distance_offset", self.distance_offset),
        ] {
            if !v.is_finite() {
                return bad(name, v);
            }
        }
        if self.min_range.is_nan() || self.min_range < 0.0 {
            return bad("min_range", self.min_range);
        }
        if self.max_range.is_nan() || self.max_range < self.min_range {
            return Err(Error::RigValue(format!(
                "max_range = {} is below min_range = {}",
                self.max_range, self.min_range
            )));
        }
        Ok(())
    }

    /// `p` as a vector.
    pub fn p(&self) -> DVec3 {
        DVec3::from(self.pan_translation)
    }
    /// `t` as a vector.
    pub fn t(&self) -> DVec3 {
        DVec3::from(self.tilt_translation)
    }

    /// The pan angle α in radians for a raw pan value.
    pub fn pan_rad(&self, raw: f64) -> f64 {
        (self.pan_scale * raw + self.pan_offset) * self.angle_unit.to_rad()
    }
    /// The tilt angle β in radians for a raw tilt value.
    pub fn tilt_rad(&self, raw: f64) -> f64 {
        (self.tilt_scale * raw + self.tilt_offset) * self.angle_unit.to_rad()
    }
    /// The distance in metres for a raw distance value.
    pub fn distance_m(&self, raw: f64) -> f64 {
        raw * self.distance_unit.to_m() + self.distance_offset
    }

    /// `M_pan(α)`, seed eq. 3: rotation by α about z, then the translation `p`.
    pub fn m_pan(&self, alpha: f64) -> DMat4 {
        let (s, c) = alpha.sin_cos();
        let p = self.p();
        // glam is column-major: each DVec4 below is a column of the seed's matrix.
        DMat4::from_cols(
            DVec4::new(c, s, 0.0, 0.0),
            DVec4::new(-s, c, 0.0, 0.0),
            DVec4::new(0.0, 0.0, 1.0, 0.0),
            DVec4::new(p.x, p.y, p.z, 1.0),
        )
    }

    /// `M_tilt(β)`, seed eq. 4: rotation by β about y (raising +x toward +z), then `t`.
    pub fn m_tilt(&self, beta: f64) -> DMat4 {
        let (s, c) = beta.sin_cos();
        let t = self.t();
        DMat4::from_cols(
            DVec4::new(c, 0.0, s, 0.0),
            DVec4::new(0.0, 1.0, 0.0, 0.0),
            DVec4::new(-s, 0.0, c, 0.0),
            DVec4::new(t.x, t.y, t.z, 1.0),
        )
    }

    /// `M_pan(α) · M_tilt(β)`, seed eq. 5, as the literal matrix product.
    ///
    /// The seed's eq. 8 prints this product with a typo: its row 2, column 3 reads
    /// `sin α · cos β`, but the product is `−sin α · sin β` (row 2 of `R_pan` times column 3 of
    /// `R_tilt`: `sin α · (−sin β) + cos α · 0`). It never shows in points, because column 3
    /// multiplies the 0 in `[d 0 0 1]`, but it matters for anything else built from the matrix
    /// (normals, the inverse, a sensor not on the x axis). Eq. 8 also drops `ty` and `py`; this
    /// product keeps all six translation terms.
    pub fn m_scan(&self, alpha: f64, beta: f64) -> DMat4 {
        self.m_pan(alpha) * self.m_tilt(beta)
    }

    /// The point for distance `d` (metres) at angles α, β (radians) by the closed form of
    /// eq. 5 with all six translation terms (eq. 9 is the special case `ty = py = 0`):
    ///
    /// ```text
    /// x = cos α (d cos β + tx) − sin α · ty + px
    /// y = sin α (d cos β + tx) + cos α · ty + py
    /// z = d sin β + tz + pz
    /// ```
    pub fn point(&self, d: f64, alpha: f64, beta: f64) -> DVec3 {
        let (sa, ca) = alpha.sin_cos();
        let (sb, cb) = beta.sin_cos();
        let (p, t) = (self.p(), self.t());
        let u = d * cb + t.x;
        DVec3::new(
            ca * u - sa * t.y + p.x,
            sa * u + ca * t.y + p.y,
            d * sb + t.z + p.z,
        )
    }

    /// The tilt pivot for pan angle α: `o(α) = R_pan(α)·t + p`. Every point at α lies at
    /// distance `|d|` from it.
    pub fn pivot(&self, alpha: f64) -> DVec3 {
        self.m_pan(alpha).transform_point3(self.t())
    }

    /// The beam's unit direction at α, β: `(cos α cos β, sin α cos β, sin β)`.
    pub fn beam_direction(alpha: f64, beta: f64) -> DVec3 {
        let (sa, ca) = alpha.sin_cos();
        let (sb, cb) = beta.sin_cos();
        DVec3::new(ca * cb, sa * cb, sb)
    }

    /// The raw sample in physical units: (metres, radians, radians), in f64.
    pub fn physical(&self, s: &Sample) -> (f64, f64, f64) {
        (
            self.distance_m(s.distance as f64),
            self.pan_rad(s.pan as f64),
            self.tilt_rad(s.tilt as f64),
        )
    }

    /// Whether a raw sample becomes a point, and if not, why (the first reason of
    /// [`Invalid::ALL`] that applies).
    #[inline]
    pub fn classify(&self, s: &Sample) -> Option<Invalid> {
        Invalid::from_code(self.reason_code(s))
    }

    /// [`Rig::classify`] as a number: 0 for a point, else one more than the reason's place in
    /// [`Invalid::ALL`]. This is the definition, in f64; [`RawLimits`] is its fast form.
    pub fn reason_code(&self, s: &Sample) -> u8 {
        let finite = s.distance.is_finite() & s.pan.is_finite() & s.tilt.is_finite();
        let (d, a, b) = self.physical(s);
        let angles = (a.abs() <= MAX_ANGLE_RAD) & (b.abs() <= MAX_ANGLE_RAD);
        if !finite {
            1
        } else if s.distance <= 0.0 {
            2
        } else if !angles {
            3
        } else if d < self.min_range {
            4
        } else if d > self.max_range {
            5
        } else {
            0
        }
    }

    /// The validity tests of [`Rig::reason_code`] as intervals of raw f32 values.
    pub fn raw_limits(&self) -> RawLimits {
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
        let (pan_lo, pan_hi) = angle(self.pan_scale, &|x| self.pan_rad(x as f64));
        let (tilt_lo, tilt_hi) = angle(self.tilt_scale, &|x| self.tilt_rad(x as f64));
        RawLimits {
            distance_lo: first_true(&|x| self.distance_m(x as f64) >= self.min_range),
            distance_hi: last_true(&|x| self.distance_m(x as f64) <= self.max_range),
            pan_lo,
            pan_hi,
            tilt_lo,
            tilt_hi,
        }
    }

    /// The constants of the f32 kernels (CPU fast path and GPU shader).
    pub fn kernel_params(&self) -> TransformParams {
        let unit = self.angle_unit;
        let quarter = unit.quarter_turn();
        // Offsets are reduced to within half a turn here, in f64, so that adding them to a
        // reduced angle in f32 costs no precision, whatever the offset.
        let turn = 4.0 * quarter;
        let reduce = |o: f64| (o - turn * (o / turn).round()) as f32;
        // Cody–Waite split of the quarter turn: hi and mid have 8 significant bits, so
        // q·hi and q·mid are exact in f32 for quarter counts q < 2^16.
        let hi = round_to_bits(quarter, 8);
        let mid = round_to_bits(quarter - hi, 8);
        let lo = quarter - hi - mid;
        let (p, t) = (self.pan_translation, self.tilt_translation);
        TransformParams {
            pan_translation: [p[0] as f32, p[1] as f32, p[2] as f32, 0.0],
            tilt_translation: [t[0] as f32, t[1] as f32, t[2] as f32, 0.0],
            pan_scale: self.pan_scale as f32,
            pan_offset: reduce(self.pan_offset),
            tilt_scale: self.tilt_scale as f32,
            tilt_offset: reduce(self.tilt_offset),
            distance_scale: self.distance_unit.to_m() as f32,
            distance_offset: self.distance_offset as f32,
            rad_per_unit: unit.to_rad() as f32,
            inv_quarter: (1.0 / quarter) as f32,
            quarter_hi: hi as f32,
            quarter_mid: mid as f32,
            quarter_lo: lo as f32,
            count: 0,
        }
    }
}

/// [`Rig::reason_code`] with every test on raw f32 values: a raw sample is valid when each of
/// its values lies in its interval (ends included). Infinite ends stand for "no limit" or,
/// reversed, "nothing passes".
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RawLimits {
    pub distance_lo: f32,
    pub distance_hi: f32,
    pub pan_lo: f32,
    pub pan_hi: f32,
    pub tilt_lo: f32,
    pub tilt_hi: f32,
}

impl RawLimits {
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
            5
        };
        code = if s.distance >= self.distance_lo {
            code
        } else {
            4
        };
        code = if angles { code } else { 3 };
        code = if s.distance > 0.0 { code } else { 2 };
        if finite {
            code
        } else {
            1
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

/// A key that orders f32 values (NaN aside) as integers, and back.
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

/// `x` rounded to `bits` significant bits.
fn round_to_bits(x: f64, bits: i32) -> f64 {
    if x == 0.0 {
        return 0.0;
    }
    let e = x.abs().log2().floor() as i32;
    let scale = 2f64.powi(bits - 1 - e);
    (x * scale).round() / scale
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cody_waite_parts_are_short_and_sum_to_the_quarter() {
        for unit in [AngleUnit::Deg, AngleUnit::Rad] {
            let k = Rig {
                angle_unit: unit,
                ..Rig::default()
            }
            .kernel_params();
            for part in [k.quarter_hi, k.quarter_mid] {
                // 8 significant bits: the low 16 bits of the 24-bit mantissa are zero.
                assert_eq!(part.to_bits() & 0xffff, 0, "{part} has more than 8 bits");
            }
            let sum = k.quarter_hi as f64 + k.quarter_mid as f64 + k.quarter_lo as f64;
            assert!((sum - unit.quarter_turn()).abs() < 1e-14 * unit.quarter_turn());
        }
    }
}
