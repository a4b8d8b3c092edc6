//! What each column of a text scan holds: the names pantilt knows (and the owner's own, given
//! for a role), the unit in a name (`Distance (cm)`, `pan_deg`), and which field is which.

use std::str::FromStr;

use super::tokens::unquote;
use super::{ColumnsError, Quantity, TextError};
use crate::rig::{AngleUnit, DistanceUnit, HeaderUnits};
use crate::schedule::Axis;

/// Column names by position (`pan,tilt,distance,...`), for text without a header. Names other
/// than the known ones (`distance`/`dist`/`range`/`d`, `pan`/`alpha`, `tilt`/`beta`,
/// `intensity`/`strength`, `time`/`timestamp`/`millis`/`micros`) are columns to ignore (or to
/// select and split by).
#[derive(Clone, Debug, PartialEq)]
pub struct Columns(pub Vec<String>);

impl std::fmt::Display for Columns {
    /// The names, comma separated (what [`Columns::from_str`] reads back).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0.join(","))
    }
}

impl FromStr for Columns {
    type Err = ColumnsError;
    fn from_str(s: &str) -> std::result::Result<Columns, ColumnsError> {
        let names: Vec<String> = s.split(',').map(|n| n.trim().to_owned()).collect();
        // Pan and tilt, or neither or one where a schedule gives them: which one, the input
        // says.
        if let Err(e) = Mapping::from_names(&names, &[], None) {
            let scheduled =
                [Axis::Pan, Axis::Tilt].map(|a| Mapping::from_names(&names, &[], Some(a)));
            if scheduled.iter().all(|m| m.is_err()) {
                return Err(e);
            }
        }
        Ok(Columns(names))
    }
}

/// Which field holds what.
#[derive(Clone, Copy, Debug)]
pub(super) struct Mapping {
    pub(super) distance: usize,
    /// `None` where a schedule gives the angle.
    pub(super) pan: Option<usize>,
    pub(super) tilt: Option<usize>,
    pub(super) intensity: Option<usize>,
    pub(super) time: Option<usize>,
}

/// What a text column holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColumnRole {
    /// The distance.
    Distance,
    /// The pan angle.
    Pan,
    /// The tilt angle.
    Tilt,
    /// The return's strength.
    Intensity,
    /// The sample's time.
    Time,
}

use ColumnRole as Known;

impl ColumnRole {
    /// The names [`ColumnName`]'s text takes before its `=`.
    pub const NAMES: [&'static str; 5] = ["distance", "pan", "tilt", "intensity", "time"];

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Known::Distance => "distance",
            Known::Pan => "pan",
            Known::Tilt => "tilt",
            Known::Intensity => "intensity",
            Known::Time => "time",
        }
    }
}

/// A header's column chosen for a role, where the owner named it their own way
/// (`pan=Rotation`, `tilt=Angle (degrees)`): that column holds the role (its unit, in brackets
/// or as a suffix, still read), and a column that would hold it by its own name does not.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ColumnName {
    /// The role.
    pub role: ColumnRole,
    /// The header's name of the column: the whole name (`Angle (degrees)`) or the name
    /// without its unit (`Angle`), in any case.
    pub name: String,
}

impl ColumnName {
    /// Whether `column`, a header's name, is this one.
    fn names(&self, column: &str) -> bool {
        let (want, column) = (self.name.trim(), unquote(column.trim()));
        column.eq_ignore_ascii_case(want) || name_and_unit(column).0.eq_ignore_ascii_case(want)
    }
}

impl std::fmt::Display for ColumnName {
    /// `role=name` (what [`ColumnName::from_str`] reads back).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}={}", self.role.name(), self.name)
    }
}

impl FromStr for ColumnName {
    type Err = String;
    /// `role=name`: `pan=Rotation`, `distance=Distance (mm)`.
    fn from_str(s: &str) -> std::result::Result<ColumnName, String> {
        let Some((role, name)) = s.split_once('=') else {
            return Err(format!(
                "'{s}' is not ROLE=NAME (a role of {} and a column's name)",
                ColumnRole::NAMES.join(", ")
            ));
        };
        let role = match role.trim().to_ascii_lowercase().as_str() {
            "distance" => ColumnRole::Distance,
            "pan" => ColumnRole::Pan,
            "tilt" => ColumnRole::Tilt,
            "intensity" => ColumnRole::Intensity,
            "time" => ColumnRole::Time,
            other => {
                return Err(format!(
                    "'{other}' is not a role (one of {})",
                    ColumnRole::NAMES.join(", ")
                ))
            }
        };
        if name.trim().is_empty() {
            return Err(format!("'{s}' names no column"));
        }
        Ok(ColumnName {
            role,
            name: name.trim().to_owned(),
        })
    }
}

/// The unit suffixes a column's name may end with (`distance_cm`, `z_angle_deg`).
const UNIT_SUFFIXES: [&str; 9] = ["m", "cm", "mm", "deg", "rad", "s", "ms", "us", "ns"];

/// A column name without quotes, and the unit in brackets after it (`Distance (cm)`,
/// `tilt[deg]`) or as its suffix (`distance_cm`, `pan_deg`), if any.
pub(super) fn name_and_unit(name: &str) -> (String, Option<String>) {
    let name = unquote(name.trim());
    match name.find(['(', '[']) {
        Some(at) => {
            let unit = name[at + 1..]
                .trim_end_matches([')', ']'])
                .trim()
                .to_owned();
            (name[..at].trim().to_owned(), Some(unit))
        }
        None => {
            let name = name.trim();
            let suffix = name.rsplit_once('_').filter(|(bare, unit)| {
                !bare.is_empty() && UNIT_SUFFIXES.contains(&unit.to_ascii_lowercase().as_str())
            });
            match suffix {
                Some((bare, unit)) => (bare.to_owned(), Some(unit.to_ascii_lowercase())),
                None => (name.to_owned(), None),
            }
        }
    }
}

/// The role of the column named `name`: the one `given` names it for, else the one its own
/// name says unless `given` names another column for that role.
pub(super) fn role_of(name: &str, given: &[ColumnName]) -> Option<Known> {
    if let Some(g) = given.iter().find(|g| g.names(name)) {
        return Some(g.role);
    }
    known(name).filter(|r| !given.iter().any(|g| g.role == *r))
}

fn known(name: &str) -> Option<Known> {
    match name_and_unit(name).0.to_ascii_lowercase().as_str() {
        "distance" | "dist" | "range" | "d" => Some(Known::Distance),
        "pan" | "alpha" => Some(Known::Pan),
        "tilt" | "beta" => Some(Known::Tilt),
        "intensity" | "strength" => Some(Known::Intensity),
        "time" | "timestamp" | "stamp" | "millis" | "micros" | "time_ms" | "time_us" => {
            Some(Known::Time)
        }
        _ => None,
    }
}

/// Seconds per unit of a time column: the unit in its name (`time (ms)`), or the one its name
/// implies (`millis`, `time_ms`: milliseconds; `micros`, `time_us`: microseconds), else
/// seconds.
pub(super) fn time_scale(name: &str) -> std::result::Result<f64, TextError> {
    let (bare, unit) = name_and_unit(name);
    let implied = match bare.to_ascii_lowercase().as_str() {
        "millis" | "time_ms" => "ms",
        "micros" | "time_us" => "us",
        _ => "s",
    };
    let unit = unit.filter(|u| !u.is_empty()).unwrap_or(implied.to_owned());
    match unit.as_str() {
        "s" => Ok(1.0),
        "ms" => Ok(1e-3),
        "us" | "µs" => Ok(1e-6),
        "ns" => Ok(1e-9),
        _ => Err(TextError::UnknownUnit {
            column: name.trim().to_owned(),
            unit,
            quantity: Quantity::Time,
        }),
    }
}

impl Mapping {
    /// Which field holds what, by the names of the fields and the names `given` for roles.
    pub(super) fn from_names<S: AsRef<str>>(
        names: &[S],
        given: &[ColumnName],
        scheduled: Option<Axis>,
    ) -> std::result::Result<Mapping, ColumnsError> {
        let columns = || {
            names
                .iter()
                .map(|n| n.as_ref())
                .collect::<Vec<_>>()
                .join(", ")
        };
        if let Some(g) = given
            .iter()
            .find(|g| !names.iter().any(|n| g.names(n.as_ref())))
        {
            return Err(ColumnsError::NotThere {
                name: g.name.clone(),
                role: g.role.name(),
                columns: columns(),
            });
        }
        let mut slots: [Option<usize>; 5] = [None; 5];
        let roles = [
            Known::Distance,
            Known::Pan,
            Known::Tilt,
            Known::Intensity,
            Known::Time,
        ];
        for (k, name) in names.iter().enumerate() {
            let Some(role) = role_of(name.as_ref(), given) else {
                continue;
            };
            let slot = &mut slots[roles.iter().position(|&r| r == role).unwrap()];
            if role == Known::Time && slot.is_some() {
                continue; // `timestamp,millis`: the first one stamps, the other is kept aside
            }
            if let Some(first) = *slot {
                return Err(ColumnsError::Twice {
                    first: names[first].as_ref().to_owned(),
                    name: name.as_ref().to_owned(),
                    role: role.name(),
                });
            }
            *slot = Some(k);
        }
        let need = |v: Option<usize>, missing: &'static str| {
            v.ok_or_else(|| ColumnsError::Missing {
                missing,
                columns: columns(),
            })
        };
        // An angle comes from its column, or from the schedule where the log has none; a
        // schedule's fast axis may be logged (a sweep's angle printed, the rows the
        // firmware's), its slow one not.
        let angle = |v: Option<usize>, role: &'static str, axis: Axis| match (v, scheduled) {
            (Some(k), Some(fast)) if fast != axis => Err(ColumnsError::Scheduled {
                column: names[k].as_ref().to_owned(),
                role,
            }),
            (v, Some(_)) => Ok(v),
            (v, None) => need(v, role).map(Some),
        };
        Ok(Mapping {
            distance: need(slots[0], "distance")?,
            pan: angle(slots[1], "pan", Axis::Pan)?,
            tilt: angle(slots[2], "tilt", Axis::Tilt)?,
            intensity: slots[3],
            time: slots[4],
        })
    }

    /// The units the header names for the distance and the angles.
    pub(super) fn units(&self, names: &[String]) -> std::result::Result<HeaderUnits, TextError> {
        let unit = |k: usize| name_and_unit(&names[k]).1.filter(|u| !u.is_empty());
        let mut units = HeaderUnits::default();
        if let Some(u) = unit(self.distance) {
            let d = DistanceUnit::from_header(&u).ok_or_else(|| TextError::UnknownUnit {
                column: names[self.distance].clone(),
                unit: u.clone(),
                quantity: Quantity::Distance,
            })?;
            units.distance = Some((names[self.distance].clone(), d));
        }
        for k in [self.pan, self.tilt].into_iter().flatten() {
            let Some(u) = unit(k) else { continue };
            let a = AngleUnit::from_header(&u).ok_or_else(|| TextError::UnknownUnit {
                column: names[k].clone(),
                unit: u.clone(),
                quantity: Quantity::Angle,
            })?;
            match &units.angle {
                Some((first, b)) if *b != a => {
                    return Err(TextError::UnitsDisagree {
                        first: first.clone(),
                        second: names[k].clone(),
                    })
                }
                Some(_) => {}
                None => units.angle = Some((names[k].clone(), a)),
            }
        }
        Ok(units)
    }

    /// Whether both put each role in the same field.
    pub(super) fn same_roles(&self, other: &Mapping) -> bool {
        (
            self.distance,
            self.pan,
            self.tilt,
            self.intensity,
            self.time,
        ) == (
            other.distance,
            other.pan,
            other.tilt,
            other.intensity,
            other.time,
        )
    }

    /// The last field a sample uses.
    pub(super) fn last(&self) -> usize {
        [Some(self.distance), self.pan, self.tilt]
            .into_iter()
            .flatten()
            .chain(self.intensity)
            .chain(self.time)
            .max()
            .unwrap()
    }
}

/// The first column that looks like a run id (`run`, `runId`, `scan`, `pass`, `sweep`,
/// `station`, `id`), other than the ones the transform uses.
pub(super) fn run_like(names: &[String], m: &Mapping) -> Option<usize> {
    let used = [Some(m.distance), m.pan, m.tilt, m.intensity, m.time];
    names.iter().enumerate().position(|(k, n)| {
        let n = name_and_unit(n).0.to_ascii_lowercase();
        !used.contains(&Some(k))
            && (["run", "scan", "pass", "sweep", "station"]
                .iter()
                .any(|w| n.starts_with(w))
                || n == "id"
                || n.ends_with("_id"))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_in_brackets_and_suffixes() {
        let split = |n: &str| name_and_unit(n);
        assert_eq!(
            split("Distance (mm)"),
            ("Distance".into(), Some("mm".into()))
        );
        assert_eq!(split("tilt[deg]"), ("tilt".into(), Some("deg".into())));
        assert_eq!(split("distance_cm"), ("distance".into(), Some("cm".into())));
        assert_eq!(split("z_angle_DEG"), ("z_angle".into(), Some("deg".into())));
        assert_eq!(split("time_ms"), ("time".into(), Some("ms".into())));
        // Not a unit: kept whole. A bare unit is a name, not an empty name with a unit.
        assert_eq!(split("beam_index"), ("beam_index".into(), None));
        assert_eq!(split("_m"), ("_m".into(), None));
        assert_eq!(split("\"Range (m)\""), ("Range".into(), Some("m".into())));
    }

    #[test]
    fn column_names_parse_and_match() {
        let c: ColumnName = "tilt=Angle (degrees)".parse().unwrap();
        assert_eq!(
            (c.role, c.name.as_str()),
            (ColumnRole::Tilt, "Angle (degrees)")
        );
        assert_eq!(c.to_string(), "tilt=Angle (degrees)");
        assert!(c.names("Angle (degrees)") && c.names("angle (DEGREES)"));
        let bare: ColumnName = " pan = rotation ".parse().unwrap();
        assert!(bare.names("Rotation") && bare.names("\"Rotation (deg)\""));
        assert!(!bare.names("Rotations"));
        for bad in ["pan", "heading=x", "pan=", "=x"] {
            assert!(bad.parse::<ColumnName>().is_err(), "{bad}");
        }
    }

    #[test]
    fn a_named_column_takes_its_role_from_the_one_named_so() {
        let names = ["slice", "tilt_deg", "beam_angle_deg", "range_m"];
        let given: Vec<ColumnName> = ["pan=tilt_deg", "tilt=beam_angle_deg"]
            .iter()
            .map(|g| g.parse().unwrap())
            .collect();
        let m = Mapping::from_names(&names, &given, None).unwrap();
        assert_eq!((m.distance, m.pan, m.tilt), (3, Some(1), Some(2)));
        // Without the names the stand's angle is the tilt, and no column is the pan.
        assert!(matches!(
            Mapping::from_names(&names, &[], None),
            Err(ColumnsError::Missing { missing: "pan", .. })
        ));
        let absent: Vec<ColumnName> = vec!["pan=turn".parse().unwrap()];
        assert!(matches!(
            Mapping::from_names(&names, &absent, None),
            Err(ColumnsError::NotThere { role: "pan", .. })
        ));
    }

    #[test]
    fn the_known_names_and_their_others() {
        let roles = |n: &[&str]| {
            n.iter()
                .map(|n| role_of(n, &[]).map(ColumnRole::name))
                .collect::<Vec<_>>()
        };
        assert_eq!(
            roles(&["Range (cm)", "ALPHA", "beta", "strength", "millis", "temp"]),
            [
                Some("distance"),
                Some("pan"),
                Some("tilt"),
                Some("intensity"),
                Some("time"),
                None
            ]
        );
        // A name given for a role takes it from the column named so by default.
        let given: Vec<ColumnName> = vec!["distance=lidar".parse().unwrap()];
        assert_eq!(role_of("distance", &given), None);
        assert_eq!(role_of("Lidar (mm)", &given), Some(ColumnRole::Distance));
    }

    #[test]
    fn a_time_column_is_in_the_unit_its_name_says_or_implies() {
        assert_eq!(time_scale("time"), Ok(1.0));
        assert_eq!(time_scale("millis"), Ok(1e-3));
        assert_eq!(time_scale("micros"), Ok(1e-6));
        assert_eq!(time_scale("timestamp (ns)"), Ok(1e-9));
        assert_eq!(time_scale("time [µs]"), Ok(1e-6));
        assert!(matches!(
            time_scale("time (h)"),
            Err(TextError::UnknownUnit {
                quantity: Quantity::Time,
                ..
            })
        ));
    }

    #[test]
    fn the_units_a_header_names_and_their_disagreement() {
        let names: Vec<String> = ["pan (deg)", "tilt (deg)", "distance (cm)"]
            .map(String::from)
            .into();
        let m = Mapping::from_names(&names, &[], None).unwrap();
        let units = m.units(&names).unwrap();
        assert_eq!(units.distance.map(|d| d.1), Some(DistanceUnit::Cm));
        assert_eq!(units.angle.map(|a| a.1), Some(AngleUnit::Deg));
        let mixed: Vec<String> = ["pan (deg)", "tilt (rad)", "d"].map(String::from).into();
        let m = Mapping::from_names(&mixed, &[], None).unwrap();
        assert!(matches!(
            m.units(&mixed),
            Err(TextError::UnitsDisagree { .. })
        ));
        let odd: Vec<String> = ["pan", "tilt", "d (furlong)"].map(String::from).into();
        let m = Mapping::from_names(&odd, &[], None).unwrap();
        assert!(matches!(
            m.units(&odd),
            Err(TextError::UnknownUnit {
                quantity: Quantity::Distance,
                ..
            })
        ));
    }

    #[test]
    fn columns_twice_missing_or_scheduled_are_named() {
        assert!(matches!(
            Mapping::from_names(&["d", "range", "pan", "tilt"], &[], None),
            Err(ColumnsError::Twice {
                role: "distance",
                ..
            })
        ));
        // Two time columns: the first stamps the samples, the other is kept aside.
        let m = Mapping::from_names(&["pan", "tilt", "d", "timestamp", "millis"], &[], None);
        assert_eq!(m.unwrap().time, Some(3));
        // The schedule's slow axis may not be logged; its fast one may.
        assert!(matches!(
            Mapping::from_names(&["pan", "d"], &[], Some(Axis::Tilt)),
            Err(ColumnsError::Scheduled { role: "pan", .. })
        ));
        let m = Mapping::from_names(&["pan", "d"], &[], Some(Axis::Pan)).unwrap();
        assert_eq!((m.pan, m.tilt, m.last()), (Some(0), None, 1));
        // Column names given on their own: pan and tilt, or a schedule's one.
        assert!("pan,tilt,d".parse::<Columns>().is_ok());
        assert!("d,pan".parse::<Columns>().is_ok());
        assert!(matches!(
            "pan,tilt,x".parse::<Columns>(),
            Err(ColumnsError::Missing {
                missing: "distance",
                ..
            })
        ));
    }

    #[test]
    fn a_run_like_column_is_one_the_transform_does_not_use() {
        let names: Vec<String> = ["scan_id", "pan", "tilt", "d"].map(String::from).into();
        let m = Mapping::from_names(&names, &[], None).unwrap();
        assert_eq!(run_like(&names, &m), Some(0));
        let names: Vec<String> = ["pan", "tilt", "d", "temp"].map(String::from).into();
        let m = Mapping::from_names(&names, &[], None).unwrap();
        assert_eq!(run_like(&names, &m), None);
    }
}
