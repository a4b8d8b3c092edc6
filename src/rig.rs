//! The rig: what turns a raw sample `(d, α, β)` into a point. All the geometry of pantilt lives
//! here, in f64, with the rig file's TOML; the f32 kernels get their constants from it through
//! [`crate::kernel::KernelParams::new`], and the validity test is [`crate::kernel::validity`].
//!
//! Frame (the seed's): x forward, y right, z up. Positive α turns the beam from +x toward +y,
//! positive β raises it toward +z. A rig may also hold its scanner's [`Pose`] in a world frame
//! shared by several stations: the world point is `pose · X'`.

use std::f64::consts::{FRAC_PI_2, PI};
use std::path::{Path, PathBuf};

use glam::{DMat3, DMat4, DVec3, DVec4};
use serde::{Deserialize, Serialize};

use crate::cancel::Cancel;
use crate::error::{Error, Result};
use crate::io::small_file::{read_small, SmallFileError, SMALL_FILE_LIMIT};
use crate::io::text::{ColumnName, ColumnRole};
use crate::sample::{Sample, Sweep};
use crate::schedule::{Schedule, ScheduleError};
use crate::sensor::{Sensor, MAX_SENTINELS};

/// The unit of the raw pan and tilt values (and of `pan_offset`, `tilt_offset`). Read the
/// same way from a rig file and a header, in any case: `deg` (`degree`, `degrees`, `°`) or
/// `rad` (`radian`, `radians`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase", try_from = "String")]
pub enum AngleUnit {
    /// Degrees.
    #[default]
    Deg,
    /// Radians.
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
    /// The unit's name in rig files and headers.
    pub fn name(self) -> &'static str {
        match self {
            AngleUnit::Deg => "deg",
            AngleUnit::Rad => "rad",
        }
    }
    /// The unit a header names: `deg` (`degree`, `degrees`, `°`) or `rad` (`radian`,
    /// `radians`).
    pub fn from_header(name: &str) -> Option<AngleUnit> {
        match name.trim().to_ascii_lowercase().as_str() {
            "deg" | "degree" | "degrees" | "°" => Some(AngleUnit::Deg),
            "rad" | "radian" | "radians" => Some(AngleUnit::Rad),
            _ => None,
        }
    }
}

/// The unit of the raw distance values. Read the same way from a rig file and a header, in
/// any case: `m`, `cm`, `mm` (or `metres`, `meters`, ...).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase", try_from = "String")]
pub enum DistanceUnit {
    /// Metres.
    #[default]
    M,
    /// Centimetres.
    Cm,
    /// Millimetres.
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
    /// The unit's name in rig files and headers.
    pub fn name(self) -> &'static str {
        match self {
            DistanceUnit::M => "m",
            DistanceUnit::Cm => "cm",
            DistanceUnit::Mm => "mm",
        }
    }
    /// The unit a header names: `m`, `cm`, `mm` (or `metres`, `meters`, ...).
    pub fn from_header(name: &str) -> Option<DistanceUnit> {
        match name.trim().to_ascii_lowercase().as_str() {
            "m" | "metre" | "metres" | "meter" | "meters" => Some(DistanceUnit::M),
            "cm" | "centimetre" | "centimetres" | "centimeter" | "centimeters" => {
                Some(DistanceUnit::Cm)
            }
            "mm" | "millimetre" | "millimetres" | "millimeter" | "millimeters" => {
                Some(DistanceUnit::Mm)
            }
            _ => None,
        }
    }
}

impl TryFrom<String> for AngleUnit {
    type Error = String;
    fn try_from(s: String) -> std::result::Result<AngleUnit, String> {
        AngleUnit::from_header(&s).ok_or_else(|| format!("'{s}' is not an angle unit (deg, rad)"))
    }
}

impl TryFrom<String> for DistanceUnit {
    type Error = String;
    fn try_from(s: String) -> std::result::Result<DistanceUnit, String> {
        DistanceUnit::from_header(&s)
            .ok_or_else(|| format!("'{s}' is not a distance unit (m, cm, mm)"))
    }
}

/// The units a text input's header names, with the column that names each (or a recording's
/// message type).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HeaderUnits {
    /// The distance column's name and unit.
    pub distance: Option<(String, DistanceUnit)>,
    /// An angle column's name and unit (pan and tilt must agree).
    pub angle: Option<(String, AngleUnit)>,
    /// The distances the input's sensor says it measures, metres (a ROS LaserScan's
    /// `range_min`..`range_max`): they narrow the rig's `min_range`..`max_range`.
    pub range: Option<(f64, f64)>,
}

/// Where a unit an input was read with came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum UnitSource {
    /// The rig sets it.
    Rig,
    /// The input's header names it, in this column (`Distance (cm)`).
    Header(String),
    /// Nobody names it: the default (metres, degrees) was assumed.
    Assumed,
}

/// The units an input was read with, and where each came from: what every job reports, so
/// that a log in centimetres read as metres (a cloud 100 times too large) does not go by
/// without a word.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UnitsUsed {
    /// The input.
    pub path: PathBuf,
    /// The raw distance's unit.
    pub distance: (DistanceUnit, UnitSource),
    /// The raw angles' unit.
    pub angle: (AngleUnit, UnitSource),
}

impl UnitsUsed {
    /// Whether a unit came from the header.
    pub fn from_header(&self) -> bool {
        matches!(self.distance.1, UnitSource::Header(_))
            || matches!(self.angle.1, UnitSource::Header(_))
    }

    /// Whether a unit was assumed.
    pub fn assumed(&self) -> bool {
        self.distance.1 == UnitSource::Assumed || self.angle.1 == UnitSource::Assumed
    }
}

/// Where a scanner stands in a world frame shared by several stations: rotated by `yaw`,
/// `pitch` and `roll` (degrees; intrinsic z-y′-x″, so `R = Rz(yaw) · Ry(pitch) · Rx(roll)`), then
/// moved to `position` (metres). The world point is `R · X' + position`.
///
/// The senses follow the scanner's own: positive yaw turns +x toward +y (as a positive pan
/// does), positive pitch raises +x toward +z (as a positive tilt does), positive roll turns
/// +y toward +z.
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Pose {
    /// The scanner's origin in the world frame, metres.
    pub position: [f64; 3],
    /// Degrees about z.
    pub yaw: f64,
    /// Degrees about the turned y.
    pub pitch: f64,
    /// Degrees about the turned x.
    pub roll: f64,
}

impl Pose {
    /// Checks that the pose can be used, as a rig's `[pose]` and a site file's stations are
    /// checked: its position and angles finite, in f64 and in the f32 the kernels compute with.
    pub(crate) fn check(&self) -> std::result::Result<(), RigError> {
        let bad = |key, value, why| Err(RigError::Value { key, value, why });
        for v in self.position {
            if !finite_in_f32(v) {
                return bad(
                    "pose.position",
                    v,
                    "metres must be finite, within ±3.4e38 (f32)",
                );
            }
        }
        for (key, v) in [
            ("pose.yaw", self.yaw),
            ("pose.pitch", self.pitch),
            ("pose.roll", self.roll),
        ] {
            if !finite_in_f32(v) {
                return bad(key, v, "degrees must be finite, within ±3.4e38 (f32)");
            }
        }
        Ok(())
    }

    /// Whether the pose moves nothing.
    pub fn is_identity(&self) -> bool {
        *self == Pose::default()
    }

    /// `R = Rz(yaw) · Ry(pitch) · Rx(roll)`, with the matrices of `M_pan` (about z) and `M_tilt`
    /// (about y).
    pub fn rotation(&self) -> DMat3 {
        let (sy, cy) = self.yaw.to_radians().sin_cos();
        let (sp, cp) = self.pitch.to_radians().sin_cos();
        let (sr, cr) = self.roll.to_radians().sin_cos();
        // glam is column-major: each vector is a column.
        let rz = DMat3::from_cols(DVec3::new(cy, sy, 0.0), DVec3::new(-sy, cy, 0.0), DVec3::Z);
        let ry = DMat3::from_cols(DVec3::new(cp, 0.0, sp), DVec3::Y, DVec3::new(-sp, 0.0, cp));
        let rx = DMat3::from_cols(DVec3::X, DVec3::new(0.0, cr, sr), DVec3::new(0.0, -sr, cr));
        rz * ry * rx
    }

    /// The pose as a 4×4 matrix: `[R | position]`.
    pub fn matrix(&self) -> DMat4 {
        let r = self.rotation();
        DMat4::from_cols(
            r.x_axis.extend(0.0),
            r.y_axis.extend(0.0),
            r.z_axis.extend(0.0),
            DVec3::from(self.position).extend(1.0),
        )
    }
}

/// A pan/tilt rig: the bracket translations of both joints, how raw values map to angles and
/// metres, and where the scanner stands. Read from TOML with [`Rig::load`]; every key is
/// optional.
///
/// ```toml
/// pan_translation = [0.0, 0.0, 0.05]   # p = (px, py, pz), metres
/// tilt_translation = [0.02, 0.0, 0.03] # t = (tx, ty, tz), metres
/// angle_unit = "deg"                   # or "rad"
/// distance_unit = "cm"                 # "m", "cm" or "mm"
/// sensor = "TFMini"                    # its range, and its 65535 and 30 cm invalid
///
/// [columns]                            # the log's header names them its own way
/// pan = "Rotation"
/// tilt = "Angle (degrees)"
///
/// [pose]                               # where this station stands in a shared frame
/// position = [4.0, 1.5, 0.0]           # metres
/// yaw = 90.0                           # degrees about z, then pitch about y, roll about x
/// ```
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Rig {
    /// `p = (px, py, pz)`: the pan joint's translation (seed eq. 3), metres.
    pub pan_translation: [f64; 3],
    /// `t = (tx, ty, tz)`: the tilt joint's translation (seed eq. 4), metres.
    pub tilt_translation: [f64; 3],
    /// The unit of raw pan and tilt values and of the angle offsets; `None`: degrees, unless
    /// a text input's header names the unit (`Pan (rad)`). See [`Rig::angle_unit`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub angle_unit: Option<AngleUnit>,
    /// The unit of raw distances; `None`: metres, unless a text input's header names the
    /// unit (`Distance (cm)`). See [`Rig::distance_unit`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance_unit: Option<DistanceUnit>,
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
    /// The pan servo's dead band, in `angle_unit` (at least 0): its horn stops short of the
    /// command by half of it on the side it came from, `α = pan_scale · raw + pan_offset −
    /// s · pan_backlash / 2`, `s` the sign of the last change of the commanded angle
    /// `pan_scale · raw` (0 before the first change of an input). A serpentine scan shows it.
    pub pan_backlash: f64,
    /// The tilt servo's dead band, in `angle_unit`, as [`Rig::pan_backlash`].
    pub tilt_backlash: f64,
    /// Samples nearer than this (metres) are dropped (and those nearer than the sensor's
    /// range: see [`Rig::range`]).
    pub min_range: f64,
    /// Samples farther than this (metres) are dropped (and those farther than the sensor's
    /// range).
    pub max_range: f64,
    /// The rangefinder, where pantilt knows its limits: its datasheet's range narrows
    /// `min_range`..`max_range`, and the values it prints for no reading are invalid
    /// ([`crate::Invalid::Sentinel`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor: Option<Sensor>,
    /// The angles of a log that prints the distance alone: the grid the firmware steps
    /// through (see [`Schedule`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub schedule: Option<Schedule>,
    /// The columns of the rig's logs by the names its firmware prints (`[columns]`, as the
    /// command line's `--column`, which overrides a role it names).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub columns: Option<ColumnNames>,
    /// The rangefinder's model ("LIDAR-Lite v3"), for the formats that record it (E57).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_model: Option<String>,
    /// The rangefinder's serial number, for the formats that record it (E57).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_serial: Option<String>,
    /// Where the scanner stands in a shared world frame (identity: the scanner's own frame).
    pub pose: Pose,
}

impl Default for Rig {
    fn default() -> Self {
        Rig {
            pan_translation: [0.0; 3],
            tilt_translation: [0.0; 3],
            angle_unit: None,
            distance_unit: None,
            pan_offset: 0.0,
            tilt_offset: 0.0,
            pan_scale: 1.0,
            tilt_scale: 1.0,
            distance_offset: 0.0,
            pan_backlash: 0.0,
            tilt_backlash: 0.0,
            min_range: 0.0,
            max_range: f64::INFINITY,
            sensor: None,
            sensor_model: None,
            sensor_serial: None,
            pose: Pose::default(),
            schedule: None,
            columns: None,
        }
    }
}

/// A rig file's `[columns]`: the header's name of the column that holds each role, where the
/// firmware names it its own way (`pan = "Rotation"`, `distance = "Distance (mm)"`; a unit in
/// the name is still read).
#[derive(Clone, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct ColumnNames {
    /// The distance's column.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance: Option<String>,
    /// The pan's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pan: Option<String>,
    /// The tilt's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tilt: Option<String>,
    /// The intensity's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub intensity: Option<String>,
    /// The time's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time: Option<String>,
}

impl ColumnNames {
    /// Each role it names, as the command line's `--column` would.
    pub fn to_list(&self) -> Vec<ColumnName> {
        [
            (ColumnRole::Distance, &self.distance),
            (ColumnRole::Pan, &self.pan),
            (ColumnRole::Tilt, &self.tilt),
            (ColumnRole::Intensity, &self.intensity),
            (ColumnRole::Time, &self.time),
        ]
        .into_iter()
        .filter_map(|(role, name)| {
            name.as_ref().map(|name| ColumnName {
                role,
                name: name.clone(),
            })
        })
        .collect()
    }
}

/// What is wrong with a rig.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RigError {
    /// The file cannot be read (missing, not text, endless, interrupted).
    #[error("cannot read it")]
    Read(#[source] SmallFileError),
    /// Not TOML, an unknown key, or a value of the wrong type. Not a `source`: the message
    /// is the parser's, and a chain of causes would print it twice.
    #[error("{}", .0.to_string().trim_end())]
    Toml(toml::de::Error),
    /// A value that parsed but cannot be used (a zero scale, a non-finite offset, ...).
    /// Values print in the shortest form that reads back (`-1e-300`, not 300 digits).
    #[error("{key} = {} is not allowed ({why})", short(*value))]
    Value {
        /// The key.
        key: &'static str,
        /// Its value.
        value: f64,
        /// What is allowed.
        why: &'static str,
    },
    /// A `[schedule]` that describes no grid.
    #[error(transparent)]
    Schedule(ScheduleError),
    /// The rig sets a unit and the input's header names another.
    #[error("the rig sets {key} = \"{rig}\" but the header's column '{column}' says {header}")]
    UnitConflict {
        /// `distance_unit` or `angle_unit`.
        key: &'static str,
        /// The rig's unit.
        rig: &'static str,
        /// The header's column.
        column: String,
        /// The header's unit.
        header: &'static str,
    },
    /// `max_range` below `min_range`.
    #[error("max_range = {} is below min_range = {}", short(*max), short(*min))]
    Range {
        /// `min_range`.
        min: f64,
        /// `max_range`.
        max: f64,
    },
}

/// A number as a person reads it: `1`, `0.05`, and `-1e-300` rather than 300 digits.
pub(crate) fn short(v: f64) -> String {
    let plain = format!("{v}");
    if plain.len() <= 16 {
        plain
    } else {
        format!("{v:e}")
    }
}

/// Whether `v` is finite and stays finite as the f32 the kernels compute with.
fn finite_in_f32(v: f64) -> bool {
    v.is_finite() && (v as f32).is_finite()
}

impl Rig {
    /// Parses a rig from TOML text; `path` names it in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<Rig> {
        let in_file = |source: RigError| Error::RigFile {
            path: path.to_owned(),
            source,
        };
        let rig: Rig = toml::from_str(text).map_err(|e| in_file(RigError::Toml(e)))?;
        rig.check().map_err(in_file)?;
        Ok(rig)
    }

    /// The rig file's text (TOML) of this rig.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a rig is plain data TOML holds")
    }

    /// Reads and parses a rig file (at most [`SMALL_FILE_LIMIT`] bytes).
    pub fn load(path: &Path) -> Result<Rig> {
        Rig::load_with(path, &Cancel::default())
    }

    /// [`Rig::load`], giving up when `cancel` is cancelled while the file is read (a FIFO
    /// that sends nothing).
    pub fn load_with(path: &Path, cancel: &Cancel) -> Result<Rig> {
        let text = read_small(path, SMALL_FILE_LIMIT, "rig file", cancel);
        Rig::from_read(text, path)
    }

    /// A rig file's text as the bounded reader gave it, parsed.
    pub(crate) fn from_read(
        text: std::result::Result<String, SmallFileError>,
        path: &Path,
    ) -> Result<Rig> {
        let text = text.map_err(|e| match e {
            SmallFileError::Interrupted => Error::Interrupted,
            e => Error::RigFile {
                path: path.to_owned(),
                source: RigError::Read(e),
            },
        })?;
        Rig::from_toml(&text, path)
    }

    /// Checks that every value can be used: translations, offsets, scales (not zero), the
    /// pose and `min_range` finite, in f64 and in the f32 the kernels compute with, and
    /// `0 ≤ min_range ≤ max_range` (`max_range` may be infinite, its default).
    pub fn validate(&self) -> Result<()> {
        Ok(self.check()?)
    }

    fn check(&self) -> std::result::Result<(), RigError> {
        let bad = |key, value, why| Err(RigError::Value { key, value, why });
        for (key, t) in [
            ("pan_translation", self.pan_translation),
            ("tilt_translation", self.tilt_translation),
        ] {
            for v in t {
                if !finite_in_f32(v) {
                    return bad(key, v, "metres must be finite, within ±3.4e38 (f32)");
                }
            }
        }
        for (key, v) in [
            ("pan_scale", self.pan_scale),
            ("tilt_scale", self.tilt_scale),
        ] {
            if !finite_in_f32(v) || v as f32 == 0.0 {
                return bad(
                    key,
                    v,
                    "a scale must be finite and not zero, within the range of f32",
                );
            }
        }
        for (key, v) in [
            ("pan_offset", self.pan_offset),
            ("tilt_offset", self.tilt_offset),
            ("distance_offset", self.distance_offset),
        ] {
            if !finite_in_f32(v) {
                return bad(key, v, "an offset must be finite, within ±3.4e38 (f32)");
            }
        }
        self.pose.check()?;
        if let Some(s) = &self.schedule {
            s.check().map_err(RigError::Schedule)?;
        }
        for (key, v) in [
            ("pan_backlash", self.pan_backlash),
            ("tilt_backlash", self.tilt_backlash),
        ] {
            if !finite_in_f32(v) || v < 0.0 {
                return bad(key, v, "a dead band is at least 0, in angle_unit");
            }
        }
        if !finite_in_f32(self.min_range) || self.min_range < 0.0 {
            return bad("min_range", self.min_range, "metres, finite and at least 0");
        }
        if self.max_range.is_nan() {
            return bad(
                "max_range",
                self.max_range,
                "metres, at least min_range, or inf for no limit",
            );
        }
        if self.max_range < self.min_range {
            return Err(RigError::Range {
                min: self.min_range,
                max: self.max_range,
            });
        }
        Ok(())
    }

    /// The unit of raw angles: [`Rig::angle_unit`]'s, or degrees.
    pub fn angle_unit(&self) -> AngleUnit {
        self.angle_unit.unwrap_or_default()
    }

    /// The unit of raw distances: [`Rig::distance_unit`]'s, or metres.
    pub fn distance_unit(&self) -> DistanceUnit {
        self.distance_unit.unwrap_or_default()
    }

    /// The rig with the units a text input's header names (`Distance (cm)`, `Pan (rad)`)
    /// where it sets none; an error that names both where it sets a different one.
    pub fn with_header_units(&self, header: &HeaderUnits) -> std::result::Result<Rig, RigError> {
        let mut rig = self.clone();
        if let Some((column, unit)) = &header.distance {
            match self.distance_unit {
                Some(set) if set != *unit => {
                    return Err(RigError::UnitConflict {
                        key: "distance_unit",
                        rig: set.name(),
                        column: column.clone(),
                        header: unit.name(),
                    })
                }
                _ => rig.distance_unit = Some(*unit),
            }
        }
        if let Some((column, unit)) = &header.angle {
            match self.angle_unit {
                Some(set) if set != *unit => {
                    return Err(RigError::UnitConflict {
                        key: "angle_unit",
                        rig: set.name(),
                        column: column.clone(),
                        header: unit.name(),
                    })
                }
                _ => rig.angle_unit = Some(*unit),
            }
        }
        if let Some((lo, hi)) = header.range {
            rig.min_range = rig.min_range.max(lo);
            rig.max_range = rig.max_range.min(hi).max(rig.min_range);
        }
        Ok(rig)
    }

    /// [`Rig::with_header_units`], and which units the input at `path` is then read with,
    /// and where each came from.
    pub fn units_for(
        &self,
        header: &HeaderUnits,
        path: &Path,
    ) -> std::result::Result<(Rig, UnitsUsed), RigError> {
        let rig = self.with_header_units(header)?;
        let source = |set: bool, column: &Option<String>| match (set, column) {
            (true, _) => UnitSource::Rig,
            (false, Some(c)) => UnitSource::Header(c.clone()),
            (false, None) => UnitSource::Assumed,
        };
        let used = UnitsUsed {
            path: path.to_owned(),
            distance: (
                rig.distance_unit(),
                source(
                    self.distance_unit.is_some(),
                    &header.distance.as_ref().map(|d| d.0.clone()),
                ),
            ),
            angle: (
                rig.angle_unit(),
                source(
                    self.angle_unit.is_some(),
                    &header.angle.as_ref().map(|a| a.0.clone()),
                ),
            ),
        };
        Ok((rig, used))
    }

    /// `p` as a vector.
    pub fn p(&self) -> DVec3 {
        DVec3::from(self.pan_translation)
    }
    /// `t` as a vector.
    pub fn t(&self) -> DVec3 {
        DVec3::from(self.tilt_translation)
    }

    /// The pan angle α in radians for a raw pan value, the servo not having moved yet (no
    /// backlash: the commanded angle).
    pub fn pan_rad(&self, raw: f64) -> f64 {
        self.pan_rad_at(raw, Sweep::NONE)
    }
    /// The tilt angle β in radians for a raw tilt value, the servo not having moved yet.
    pub fn tilt_rad(&self, raw: f64) -> f64 {
        self.tilt_rad_at(raw, Sweep::NONE)
    }

    /// Whether either servo has backlash (and so its angles depend on the sweep).
    pub fn has_backlash(&self) -> bool {
        self.pan_backlash != 0.0 || self.tilt_backlash != 0.0
    }

    /// The pan angle α in radians for a raw pan value after `sweep`: `pan_scale · raw +
    /// pan_offset − s · pan_backlash / 2`, with `s` the sign of the last change of the
    /// commanded angle (the raw value's, times the scale's sign).
    pub fn pan_rad_at(&self, raw: f64, sweep: Sweep) -> f64 {
        let s = Sweep::sign(sweep.pan()) * self.pan_scale.signum();
        (self.pan_scale * raw + self.pan_offset - s * self.pan_backlash / 2.0)
            * self.angle_unit().to_rad()
    }
    /// The tilt angle β in radians for a raw tilt value after `sweep`, as
    /// [`Rig::pan_rad_at`].
    pub fn tilt_rad_at(&self, raw: f64, sweep: Sweep) -> f64 {
        let s = Sweep::sign(sweep.tilt()) * self.tilt_scale.signum();
        (self.tilt_scale * raw + self.tilt_offset - s * self.tilt_backlash / 2.0)
            * self.angle_unit().to_rad()
    }
    /// The distance in metres for a raw distance value.
    pub fn distance_m(&self, raw: f64) -> f64 {
        raw * self.distance_unit().to_m() + self.distance_offset
    }

    /// The distances a sample may have, metres: `min_range`..`max_range`, narrowed to the
    /// sensor's range where the rig names one.
    pub fn range(&self) -> (f64, f64) {
        match self.sensor {
            Some(s) => {
                let (lo, hi) = s.range();
                (self.min_range.max(lo), self.max_range.min(hi))
            }
            None => (self.min_range, self.max_range),
        }
    }

    /// The sensor's sentinels as raw distances of this rig's unit (the f32 a reader parses
    /// them to), NaN where there is none: a sample is a sentinel when its raw distance
    /// equals one of them. Before `distance_offset`: a sentinel is what the sensor prints.
    pub fn sentinels(&self) -> [f32; MAX_SENTINELS] {
        let mut raw = [f32::NAN; MAX_SENTINELS];
        if let Some(s) = self.sensor {
            for (r, t) in raw.iter_mut().zip(s.sentinels()) {
                *r = t.raw(self.distance_unit());
            }
        }
        raw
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

    /// `p` (a point in the scanner's frame) in the world frame of the rig's [`Pose`].
    pub fn world(&self, p: DVec3) -> DVec3 {
        if self.pose.is_identity() {
            return p;
        }
        self.pose.rotation() * p + DVec3::from(self.pose.position)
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

    /// The raw sample in physical units: (metres, radians, radians), in f64, the servos not
    /// having moved yet (the commanded angles).
    pub fn physical(&self, s: &Sample) -> (f64, f64, f64) {
        self.physical_at(s, Sweep::NONE)
    }

    /// The raw sample after `sweep` in physical units: (metres, radians, radians), in f64,
    /// the servos' backlash applied.
    pub fn physical_at(&self, s: &Sample, sweep: Sweep) -> (f64, f64, f64) {
        (
            self.distance_m(s.distance as f64),
            self.pan_rad_at(s.pan as f64, sweep),
            self.tilt_rad_at(s.tilt as f64, sweep),
        )
    }
}
