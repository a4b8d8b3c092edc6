//! The raw sample and the point: plain data every path shares. Both are `#[repr(C)]` and
//! `Pod` because the GPU reads and writes them byte for byte.

use bytemuck::{Pod, Zeroable};

/// One raw sample as a rig records it, in the rig's units (see [`crate::Rig`]): the distance,
/// the pan angle α and the tilt angle β. This is also the `.bin` record layout (three
/// little-endian f32, 12 bytes), and what the shaders read as three f32 per sample.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Sample {
    /// The raw distance, in the rig's `distance_unit`.
    pub distance: f32,
    /// The raw pan value (`α = pan_scale · pan + pan_offset`, in the rig's `angle_unit`).
    pub pan: f32,
    /// The raw tilt value (`β = tilt_scale · tilt + tilt_offset`).
    pub tilt: f32,
}

impl Sample {
    /// A sample of raw values.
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
    /// Forward, metres.
    pub x: f32,
    /// Right (seed frame) or left (`Frame::Flu`), metres.
    pub y: f32,
    /// Up, metres.
    pub z: f32,
}

impl Point {
    /// A point.
    pub const fn new(x: f32, y: f32, z: f32) -> Self {
        Point { x, y, z }
    }

    /// The point an invalid sample keeps when invalid samples are kept.
    pub const NAN: Point = Point::new(f32::NAN, f32::NAN, f32::NAN);
}

const _: () = assert!(std::mem::size_of::<Sample>() == 12);
const _: () = assert!(std::mem::size_of::<Point>() == 12);
