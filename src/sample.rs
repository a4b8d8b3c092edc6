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

/// Why a sample is not turned into a point. The order is the order of the checks: a sample
/// gets the first reason that applies. Each reason's code (its discriminant) is what every
/// kernel writes per sample, 0 meaning a point; the WGSL gets them from the generated prelude.
#[repr(u8)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Invalid {
    /// A field is NaN or infinite.
    NonFinite = 1,
    /// The raw distance is zero or negative: the sensor saw no return.
    NoReturn = 2,
    /// The raw distance is a value the rig's sensor prints for no reading
    /// ([`crate::Rig::sentinels`]: a TFMini's 65535).
    Sentinel = 3,
    /// An angle's magnitude exceeds [`crate::MAX_ANGLE_RAD`].
    AngleOutOfRange = 4,
    /// Nearer than `min_range` (or the sensor's range).
    BelowMinRange = 5,
    /// Farther than `max_range` (or the sensor's range).
    AboveMaxRange = 6,
}

impl Invalid {
    /// Every reason, in the order of the checks (reason code − 1).
    pub const ALL: [Invalid; 6] = [
        Invalid::NonFinite,
        Invalid::NoReturn,
        Invalid::Sentinel,
        Invalid::AngleOutOfRange,
        Invalid::BelowMinRange,
        Invalid::AboveMaxRange,
    ];

    /// The reason for a reason code (0, a valid sample, and unknown codes: `None`).
    pub fn from_code(code: u8) -> Option<Invalid> {
        code.checked_sub(1)
            .and_then(|i| Invalid::ALL.get(i as usize))
            .copied()
    }

    /// The reason's code: one more than its place in [`Invalid::ALL`].
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The name of the reason's constant in the WGSL prelude (`REASON_NO_RETURN`).
    pub(crate) fn wgsl_name(self) -> &'static str {
        match self {
            Invalid::NonFinite => "REASON_NON_FINITE",
            Invalid::NoReturn => "REASON_NO_RETURN",
            Invalid::Sentinel => "REASON_SENTINEL",
            Invalid::AngleOutOfRange => "REASON_ANGLE_OUT_OF_RANGE",
            Invalid::BelowMinRange => "REASON_BELOW_MIN_RANGE",
            Invalid::AboveMaxRange => "REASON_ABOVE_MAX_RANGE",
        }
    }

    /// A short name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Invalid::NonFinite => "non-finite",
            Invalid::NoReturn => "no return",
            Invalid::Sentinel => "the sensor's sentinel",
            Invalid::AngleOutOfRange => "angle out of range",
            Invalid::BelowMinRange => "below min_range",
            Invalid::AboveMaxRange => "above max_range",
        }
    }
}

impl std::fmt::Display for Invalid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Which way each servo last moved before a sample, as its reader saw the raw values in the
/// capture's order: the pan's way in bits 0–1 and the tilt's in bits 2–3, each
/// [`Sweep::STILL`] (it has not moved yet), [`Sweep::ROSE`] (its raw value last grew) or
/// [`Sweep::FELL`]. A hobby servo's backlash ([`crate::Rig::pan_backlash`]) depends on it:
/// its horn stops short of the command on the side it came from.
#[repr(transparent)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Pod, Zeroable)]
pub struct Sweep(pub u8);

impl Sweep {
    /// Not moved yet (both axes), the sweep of a capture's first sample.
    pub const NONE: Sweep = Sweep(0);
    /// An axis's code: not moved yet.
    pub const STILL: u8 = 0;
    /// An axis's code: its raw value last grew.
    pub const ROSE: u8 = 1;
    /// An axis's code: its raw value last fell.
    pub const FELL: u8 = 2;

    /// The sweep of a pan and a tilt code.
    pub const fn new(pan: u8, tilt: u8) -> Sweep {
        Sweep((pan & 3) | ((tilt & 3) << 2))
    }

    /// The pan's code.
    pub const fn pan(self) -> u8 {
        self.0 & 3
    }

    /// The tilt's code.
    pub const fn tilt(self) -> u8 {
        (self.0 >> 2) & 3
    }

    /// The sign of an axis's last move: +1 (grew), −1 (fell), 0 (still).
    pub const fn sign(code: u8) -> f64 {
        match code {
            Sweep::ROSE => 1.0,
            Sweep::FELL => -1.0,
            _ => 0.0,
        }
    }
}

/// Follows a capture's samples in order and gives each its [`Sweep`]. Every sample the capture
/// holds moves it — the ones later dropped as invalid or left out by a filter too (the servo
/// moved all the same) — but a non-finite angle does not, and a bad line is no sample.
#[derive(Clone, Debug, Default)]
pub struct SweepTracker {
    last: [Option<f32>; 2],
    code: [u8; 2],
}

impl SweepTracker {
    /// The sweep of the next sample, whose raw angles are `pan` and `tilt`.
    pub fn next(&mut self, pan: f32, tilt: f32) -> Sweep {
        for (axis, v) in [pan, tilt].into_iter().enumerate() {
            if !v.is_finite() {
                continue;
            }
            if let Some(last) = self.last[axis] {
                if v > last {
                    self.code[axis] = Sweep::ROSE;
                } else if v < last {
                    self.code[axis] = Sweep::FELL;
                }
            }
            self.last[axis] = Some(v);
        }
        Sweep::new(self.code[0], self.code[1])
    }

    /// The sweeps of a whole capture, in order, from its first sample.
    pub fn of(samples: &[Sample]) -> Vec<Sweep> {
        let mut t = SweepTracker::default();
        samples.iter().map(|s| t.next(s.pan, s.tilt)).collect()
    }
}

/// Where a sample is in its input, for messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Place {
    /// A text line, 1-based.
    Line(u64),
    /// A raw record's first byte.
    Byte(u64),
    /// The sample's 0-based position, where nothing better is known.
    Index(u64),
}

impl std::fmt::Display for Place {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Place::Line(l) => write!(f, "line {l}"),
            Place::Byte(b) => write!(f, "byte {b}"),
            Place::Index(i) => write!(f, "sample {i}"),
        }
    }
}

const _: () = assert!(std::mem::size_of::<Sample>() == 12);
const _: () = assert!(std::mem::size_of::<Point>() == 12);
