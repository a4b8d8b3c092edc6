//! What the CPU and GPU kernels share, in one place: the uniform they both read
//! ([`KernelParams`]) and its derivation from a [`Rig`], the sine and cosine polynomials, the
//! angle reduction's constants, the workgroup size, the packed-record layout, and the validity
//! test ([`validity`]). The WGSL gets every number from [`wgsl_prelude`], generated from the
//! constants here, so no coefficient is written twice; `tests/shaders.rs` holds each WGSL
//! struct to its Rust twin's offsets and sizes with naga's layouter.
//!
//! The CPU twins of the shaders live in [`crate::cpu`], the shaders in `shaders/`.

pub(crate) mod validity;

use bytemuck::{Pod, Zeroable};

use crate::rig::Rig;
pub use validity::{RawLimits, MAX_ANGLE_RAD};

use crate::sample::{Invalid, Sweep};

/// Invocations per workgroup of every compute stage (`@workgroup_size(WORKGROUP_SIZE)`).
pub const WORKGROUP_SIZE: u32 = 256;

/// The odd minimax polynomial of Cephes' `sinf` on [−π/4, π/4]:
/// `sin x ≈ x + x·z·(S[0] + z·(S[1] + z·S[2]))` with `z = x²`.
pub const SIN: [f32; 3] = [-1.666_665_5e-1, 8.332_161e-3, -1.951_529_6e-4];

/// The even minimax polynomial of Cephes' `cosf` on [−π/4, π/4]:
/// `cos x ≈ 1 − z/2 + z²·(C[0] + z·(C[1] + z·C[2]))` with `z = x²`.
pub const COS: [f32; 3] = [4.166_664_6e-2, -1.388_731_6e-3, 2.443_315_7e-5];

/// Significant bits of the high and middle parts of the Cody–Waite split of a quarter turn:
/// with 8, `q · hi` and `q · mid` are exact in f32 for quarter counts `q < 2¹⁶`, which is what
/// bounds valid angles to [`MAX_ANGLE_RAD`].
pub const SPLIT_BITS: i32 = 8;

/// The rig reduced to what the f32 kernels need, made by [`KernelParams::new`] and read
/// unchanged by the CPU transform, the CPU render and every shader, so that all of them
/// compute the same points and keep the same samples.
///
/// Angles: `α = pan_scale · raw + pan_offset` in the rig's angle unit, reduced by quarter turns
/// (`quarter_hi + quarter_mid + quarter_lo`, a Cody–Waite split so `q · quarter` stays exact),
/// then multiplied by `rad_per_unit`. Distance: `d = distance_scale · raw + distance_offset`.
/// The station's pose, when it has one, maps the point into the world frame:
/// `x_world = pose_x.xyz · X' + pose_x.w`, and so on.
///
/// With backlash, the offsets depend on which way each servo last moved ([`Sweep`]): the
/// kernels take `pan_offsets[sweep.pan()]` and `tilt_offsets[sweep.tilt()]`, each the servo
/// zero less the half dead band on the side the servo came from, reduced as the offsets are.
///
/// Keep in sync with `KernelParams` in `shaders/transform.wgsl` (208 bytes, uniform layout;
/// `tests/shaders.rs` compares the two).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct KernelParams {
    /// `p = (px, py, pz)`, the pan joint's translation, metres; `w` unused.
    pub pan_translation: [f32; 4],
    /// `t = (tx, ty, tz)`, the tilt joint's translation, metres; `w` unused.
    pub tilt_translation: [f32; 4],
    /// Angle units per raw pan unit.
    pub pan_scale: f32,
    /// The pan servo's zero, reduced to within half a turn, so it adds no large-angle rounding.
    pub pan_offset: f32,
    /// Angle units per raw tilt unit.
    pub tilt_scale: f32,
    /// The tilt servo's zero, reduced to within half a turn.
    pub tilt_offset: f32,
    /// Metres per raw distance unit.
    pub distance_scale: f32,
    /// Sensor bias, metres.
    pub distance_offset: f32,
    /// Radians per angle unit.
    pub rad_per_unit: f32,
    /// Quarter turns per angle unit.
    pub inv_quarter: f32,
    /// The quarter turn's high part ([`SPLIT_BITS`] significant bits).
    pub quarter_hi: f32,
    /// The quarter turn's middle part ([`SPLIT_BITS`] significant bits; 0 in degrees).
    pub quarter_mid: f32,
    /// The rest of the quarter turn (0 in degrees).
    pub quarter_lo: f32,
    /// Samples in this dispatch (GPU only; the CPU uses the slice length).
    pub count: u32,
    /// The pose's first row: the rotation's row and the position's x.
    pub pose_x: [f32; 4],
    /// The pose's second row.
    pub pose_y: [f32; 4],
    /// The pose's third row.
    pub pose_z: [f32; 4],
    /// 1 when the rig has a pose to apply, 0 for the scanner's own frame.
    pub has_pose: u32,
    /// 1 when a servo has backlash: the offsets then come from `pan_offsets` and
    /// `tilt_offsets` by each sample's sweep.
    pub has_backlash: u32,
    /// To the 16-byte boundary where WGSL puts `limits` (it has no member for this).
    pub pad0: [u32; 2],
    /// Which raw samples are valid: the one validity test of every path (32 bytes: it ends
    /// on the 16-byte boundary where WGSL puts `pan_offsets`).
    pub limits: RawLimits,
    /// The pan offset by the pan's sweep code (still, rose, fell; the fourth unused), each
    /// reduced to within half a turn.
    pub pan_offsets: [f32; 4],
    /// The tilt offset by the tilt's sweep code.
    pub tilt_offsets: [f32; 4],
}

const _: () = assert!(std::mem::size_of::<KernelParams>() == 208);

impl KernelParams {
    /// The constants of the f32 kernels for `rig`.
    pub fn new(rig: &Rig) -> KernelParams {
        let unit = rig.angle_unit();
        let quarter = unit.quarter_turn();
        // Offsets are reduced to within half a turn here, in f64, so that adding them to a
        // reduced angle in f32 costs no precision, whatever the offset.
        let turn = 4.0 * quarter;
        let reduce = |o: f64| (o - turn * (o / turn).round()) as f32;
        let hi = round_to_bits(quarter, SPLIT_BITS);
        let mid = round_to_bits(quarter - hi, SPLIT_BITS);
        let lo = quarter - hi - mid;
        // The offset after each sweep code: less half the dead band on the side the servo
        // came from, the commanded angle's change being the raw value's times the scale's sign.
        let swept = |offset: f64, scale: f64, backlash: f64| {
            let by = |code: u8| offset - Sweep::sign(code) * scale.signum() * backlash / 2.0;
            [
                reduce(by(Sweep::STILL)),
                reduce(by(Sweep::ROSE)),
                reduce(by(Sweep::FELL)),
                reduce(offset),
            ]
        };
        let (p, t) = (rig.pan_translation, rig.tilt_translation);
        let r = rig.pose.rotation();
        let at = rig.pose.position;
        let row = |i: usize| {
            let v = r.row(i);
            [v.x as f32, v.y as f32, v.z as f32, at[i] as f32]
        };
        KernelParams {
            pan_translation: [p[0] as f32, p[1] as f32, p[2] as f32, 0.0],
            tilt_translation: [t[0] as f32, t[1] as f32, t[2] as f32, 0.0],
            pan_scale: rig.pan_scale as f32,
            pan_offset: reduce(rig.pan_offset),
            tilt_scale: rig.tilt_scale as f32,
            tilt_offset: reduce(rig.tilt_offset),
            distance_scale: rig.distance_unit().to_m() as f32,
            distance_offset: rig.distance_offset as f32,
            rad_per_unit: unit.to_rad() as f32,
            inv_quarter: (1.0 / quarter) as f32,
            quarter_hi: hi as f32,
            quarter_mid: mid as f32,
            quarter_lo: lo as f32,
            count: 0,
            pose_x: row(0),
            pose_y: row(1),
            pose_z: row(2),
            has_pose: !rig.pose.is_identity() as u32,
            has_backlash: rig.has_backlash() as u32,
            pad0: [0; 2],
            limits: RawLimits::new(rig),
            pan_offsets: swept(rig.pan_offset, rig.pan_scale, rig.pan_backlash),
            tilt_offsets: swept(rig.tilt_offset, rig.tilt_scale, rig.tilt_backlash),
        }
    }

    /// Whether the rig has angle offsets, its servos' backlash included (and so the kernels
    /// run the second reduction).
    #[inline(always)]
    pub fn has_offsets(&self) -> bool {
        self.pan_offset != 0.0 || self.tilt_offset != 0.0 || self.has_backlash != 0
    }

    /// The pan and tilt offsets of a sample after `sweep`.
    #[inline(always)]
    pub fn offsets(&self, sweep: Sweep) -> (f32, f32) {
        (
            self.pan_offsets[sweep.pan() as usize],
            self.tilt_offsets[sweep.tilt() as usize],
        )
    }

    /// Whether the quarter turn needs its Cody–Waite tail (radians; not degrees, where 90 is
    /// exact in f32 and the kernels skip two multiply-adds).
    #[inline(always)]
    pub fn has_split(&self) -> bool {
        self.quarter_mid != 0.0 || self.quarter_lo != 0.0
    }
}

/// Where the distance, pan and tilt lie in a packed raw record, for the GPU to decode records
/// itself (made by `io::Layout::record_layout`). Each field is a byte offset and a kind
/// ([`RecordLayout::KINDS`]), little-endian.
///
/// Keep in sync with `RecordLayout` in `shaders/transform_packed_main.wgsl` (32 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct RecordLayout {
    /// Bytes per record.
    pub record_len: u32,
    /// Byte offset of the distance in a record.
    pub distance_at: u32,
    /// The distance's kind.
    pub distance_kind: u32,
    /// Byte offset of the pan angle.
    pub pan_at: u32,
    /// The pan angle's kind.
    pub pan_kind: u32,
    /// Byte offset of the tilt angle.
    pub tilt_at: u32,
    /// The tilt angle's kind.
    pub tilt_kind: u32,
    /// Uniform structs are multiples of 16 bytes.
    pub pad: u32,
}

const _: () = assert!(std::mem::size_of::<RecordLayout>() == 32);

impl RecordLayout {
    /// The field types the shader decodes, by kind number (the kind is the index).
    pub const KINDS: [&'static str; 7] = ["u8", "i8", "u16", "i16", "u32", "i32", "f32"];
}

/// Packed raw records and where their fields lie: the first `layout.record_len` bytes are the
/// first sample, and so on.
#[derive(Clone, Copy, Debug)]
pub struct PackedRecords<'a> {
    /// Where the fields lie.
    pub layout: &'a RecordLayout,
    /// At least one whole record per sample.
    pub bytes: &'a [u8],
}

/// The WGSL constants of every shader, generated from this module's: prepended to each stage
/// by `gpu::shaders`. Floats are written with the `f` suffix in the shortest form that reads
/// back to the same f32, so the shader's numbers are bit for bit the CPU's.
pub fn wgsl_prelude() -> String {
    let f = |x: f32| format!("{x:?}f");
    let mut s = String::from(
        "// Generated by src/kernel/mod.rs (wgsl_prelude): the kernels' shared constants.\n",
    );
    s += &format!("const WORKGROUP_SIZE: u32 = {WORKGROUP_SIZE}u;\n");
    for (name, c) in [("SIN", SIN), ("COS", COS)] {
        for (i, v) in c.iter().enumerate() {
            s += &format!("const {name}{i}: f32 = {};\n", f(*v));
        }
    }
    for (i, kind) in RecordLayout::KINDS.iter().enumerate() {
        s += &format!("const KIND_{}: u32 = {i}u;\n", kind.to_uppercase());
    }
    for why in Invalid::ALL {
        s += &format!("const {}: u32 = {}u;\n", why.wgsl_name(), why.code());
    }
    s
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

/// The layout of a `#[repr(C)]` struct shared with WGSL: its size and each field's offset, by
/// name, for `tests/shaders.rs` to compare with naga's layout of the WGSL struct.
#[doc(hidden)]
#[derive(Debug)]
pub struct HostLayout {
    pub name: &'static str,
    pub size: usize,
    pub fields: Vec<(&'static str, usize)>,
}

macro_rules! host_layout {
    ($ty:ty, $name:literal, [$($field:ident),* $(,)?]) => {
        HostLayout {
            name: $name,
            size: std::mem::size_of::<$ty>(),
            fields: vec![$((stringify!($field), std::mem::offset_of!($ty, $field))),*],
        }
    };
}

/// Every struct the host shares with WGSL, with the WGSL struct's name.
#[doc(hidden)]
pub fn host_layouts() -> Vec<HostLayout> {
    vec![
        host_layout!(
            KernelParams,
            "KernelParams",
            [
                pan_translation,
                tilt_translation,
                pan_scale,
                pan_offset,
                tilt_scale,
                tilt_offset,
                distance_scale,
                distance_offset,
                rad_per_unit,
                inv_quarter,
                quarter_hi,
                quarter_mid,
                quarter_lo,
                count,
                pose_x,
                pose_y,
                pose_z,
                has_pose,
                has_backlash,
                limits,
                pan_offsets,
                tilt_offsets,
            ]
        ),
        host_layout!(
            RawLimits,
            "RawLimits",
            [
                distance_lo,
                distance_hi,
                pan_lo,
                pan_hi,
                tilt_lo,
                tilt_hi,
                sentinel0,
                sentinel1,
            ]
        ),
        host_layout!(
            RecordLayout,
            "RecordLayout",
            [
                record_len,
                distance_at,
                distance_kind,
                pan_at,
                pan_kind,
                tilt_at,
                tilt_kind,
                pad,
            ]
        ),
        host_layout!(
            crate::camera::CameraParams,
            "Camera",
            [eye, right, down, forward, focal, cx, cy, near, far, width, height, point_size,]
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::AngleUnit;

    #[test]
    fn cody_waite_parts_are_short_and_sum_to_the_quarter() {
        for unit in [AngleUnit::Deg, AngleUnit::Rad] {
            let k = KernelParams::new(&Rig {
                angle_unit: Some(unit),
                ..Rig::default()
            });
            for part in [k.quarter_hi, k.quarter_mid] {
                // 8 significant bits: the low 16 bits of the 24-bit mantissa are zero.
                assert_eq!(part.to_bits() & 0xffff, 0, "{part} has more than 8 bits");
            }
            let sum = k.quarter_hi as f64 + k.quarter_mid as f64 + k.quarter_lo as f64;
            assert!((sum - unit.quarter_turn()).abs() < 1e-14 * unit.quarter_turn());
        }
    }
}
