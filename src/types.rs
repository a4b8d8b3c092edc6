//! Plain data shared by every path: the raw sample, the point, and the kernel form of the rig.
//! These are `#[repr(C)]` and `Pod` because the GPU reads and writes them byte for byte.

use bytemuck::{Pod, Zeroable};

/// One raw sample as a rig records it, in the rig's units (see [`crate::Rig`]):
/// the distance, the pan angle α and the tilt angle β. This is also the `.bin` record layout
/// (three little-endian f32, 12 bytes).
///
/// Keep in sync with `Sample` in `shaders/transform.wgsl` (read there as three f32 per sample).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Sample {
    pub distance: f32,
    pub pan: f32,
    pub tilt: f32,
}

impl Sample {
    pub const fn new(distance: f32, pan: f32, tilt: f32) -> Self {
        Sample {
            distance,
            pan,
            tilt,
        }
    }
}

/// A point in metres, in the seed's frame (x forward, y right, z up). 12 bytes, tightly packed:
/// the GPU writes it as three f32, never as `vec3<f32>` (which WGSL aligns to 16 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Point {
    pub x: f32,
    pub y: f32,
    pub z: f32,
}

impl Point {
    pub const fn new(x: f32, y: f32, z: f32) -> Self {
        Point { x, y, z }
    }
    pub const NAN: Point = Point::new(f32::NAN, f32::NAN, f32::NAN);
}

/// The rig reduced to what the f32 kernels need, made by [`crate::Rig::kernel_params`] and used
/// unchanged by the CPU fast path and the GPU shader, so both compute the same thing.
///
/// Angles: `α = pan_scale · raw + pan_offset` in the rig's angle unit, reduced by quarter turns
/// (`quarter_hi + quarter_mid + quarter_lo`, a Cody–Waite split so `q · quarter` stays exact),
/// then multiplied by `rad_per_unit`. Distance: `d = distance_scale · raw + distance_offset`.
///
/// Keep in sync with `TransformParams` in `shaders/transform.wgsl` (80 bytes, uniform layout).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct TransformParams {
    /// `p = (px, py, pz)`, the pan joint's translation; `w` unused.
    pub pan_translation: [f32; 4],
    /// `t = (tx, ty, tz)`, the tilt joint's translation; `w` unused.
    pub tilt_translation: [f32; 4],
    pub pan_scale: f32,
    /// Reduced to within half a turn, so it adds no large-angle rounding.
    pub pan_offset: f32,
    pub tilt_scale: f32,
    pub tilt_offset: f32,
    pub distance_scale: f32,
    pub distance_offset: f32,
    pub rad_per_unit: f32,
    pub inv_quarter: f32,
    pub quarter_hi: f32,
    pub quarter_mid: f32,
    pub quarter_lo: f32,
    /// Samples in this dispatch (GPU only; the CPU uses the slice length).
    pub count: u32,
}

/// Where the distance, pan and tilt lie in a packed raw record, for the GPU to decode records
/// itself (made by `io::raw::Layout::record_layout`). Each field is a byte offset and a kind:
/// 0 u8, 1 i8, 2 u16, 3 i16, 4 u32, 5 i32, 6 f32, all little-endian.
///
/// Keep in sync with `RecordLayout` in `shaders/transform_packed_main.wgsl` (32 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct RecordLayout {
    pub record_len: u32,
    pub distance_at: u32,
    pub distance_kind: u32,
    pub pan_at: u32,
    pub pan_kind: u32,
    pub tilt_at: u32,
    pub tilt_kind: u32,
    pub _pad: u32,
}

const _: () = assert!(std::mem::size_of::<RecordLayout>() == 32);
const _: () = assert!(std::mem::size_of::<Sample>() == 12);
const _: () = assert!(std::mem::size_of::<Point>() == 12);
const _: () = assert!(std::mem::size_of::<TransformParams>() == 80);
