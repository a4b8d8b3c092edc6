//! Text scans as microcontrollers print them and serial terminals capture them: comma,
//! semicolon, tab or space separated; a header row naming the columns (any order, other
//! columns ignored, units in brackets honoured) or, when there is none, the names given in
//! [`crate::InputOptions::columns`]; blank lines and `#` comments skipped; LF, CRLF or CR line
//! ends; a UTF-8 byte-order mark; quoted cells; decimal commas; the header printed again
//! before each run; and now and then a line the serial link mangled, which is a *bad line*
//! ([`BadLines`]). Line numbers are 1-based and count every line, header included.
//!
//! The reader is written here rather than with the `csv` crate because a serial log is not
//! CSV: fields separated by runs of spaces, comments after the values, CR-only line ends and
//! headers in the middle of the data all need handling of their own.

use std::collections::HashMap;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::io::source::{BadLine, BadLines, Chunk, Input, InputOptions, KeyColumn, ReadReport};
use crate::io::source::{SampleSource, BAD_LINE_EXAMPLES};
use crate::rig::{AngleUnit, DistanceUnit, HeaderUnits};
use crate::sample::Sample;
use crate::sample::{Place, Sweep, SweepTracker};
use crate::schedule::Axis;

/// What is wrong with a line of a text scan.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TextError {
    /// A field the scan uses is not a number.
    #[error("field {field} ('{name}') is '{value}', not a number")]
    NotANumber {
        /// The field's 1-based position.
        field: usize,
        /// Its column's name.
        name: String,
        /// What the field holds.
        value: String,
    },
    /// A field the scan uses holds a number beyond f32's range (±3.4e38; `1e309` and beyond
    /// are beyond f64's too, and count the same).
    #[error("field {field} ('{name}') is {value}, beyond the range of a 32-bit float")]
    BeyondF32 {
        /// The field's 1-based position.
        field: usize,
        /// Its column's name.
        name: String,
        /// The number as written.
        value: String,
    },
    /// A reading past the end of the schedule's grid, which does not repeat.
    #[error(
        "the log goes on past the schedule's grid of {grid} samples (repeat = true in the \
         schedule reads each grid as a run)"
    )]
    PastSchedule {
        /// Samples in the grid.
        grid: u64,
    },
    /// More fields than there are columns.
    #[error("the line holds {count} fields, but {} {expected} columns", named_by.names())]
    FieldCount {
        /// Fields on the line.
        count: usize,
        /// Columns named.
        expected: usize,
        /// What named them.
        named_by: NamedBy,
    },
    /// Too few fields to reach a column the scan uses.
    #[error("the line holds {count} field(s), but column '{name}' is field {field} ({} {expected} columns)", named_by.names())]
    TooFewFields {
        /// Fields on the line.
        count: usize,
        /// The last used column's name.
        name: String,
        /// Its 1-based position.
        field: usize,
        /// Columns named.
        expected: usize,
        /// What named them.
        named_by: NamedBy,
    },
    /// A line longer than [`MAX_LINE`] bytes (a serial log's lines are under 100): read no
    /// further, so that memory stays bounded.
    #[error("the line is longer than {limit} bytes: not a line of a scan")]
    LineTooLong {
        /// The limit, bytes.
        limit: usize,
    },
    /// Bytes that are not UTF-8 text.
    #[error("byte 0x{byte:02x} at column {column} is not text (UTF-8)")]
    NotText {
        /// The byte.
        byte: u8,
        /// Its 1-based column.
        column: usize,
    },
    /// The first line with content holds numbers and no columns were named.
    #[error(
        "the first line '{line}' is data, not a header naming the columns pan, tilt, distance"
    )]
    NoHeader {
        /// The line.
        line: String,
    },
    /// The header (or the column names given) lacks a column the scan needs, or names one
    /// twice.
    #[error(transparent)]
    Columns(#[from] ColumnsError),
    /// A header in the middle of the data that is not the scan's header.
    #[error("the line '{header}' is a header, but not the header '{first}' of line {first_line}")]
    OtherHeader {
        /// This line's columns.
        header: String,
        /// The scan's header.
        first: String,
        /// Its line.
        first_line: u64,
    },
    /// The column names given disagree with the header the input has.
    #[error("the header '{header}' disagrees with the columns given, '{columns}'")]
    ColumnsDisagree {
        /// The input's header.
        header: String,
        /// The names given.
        columns: String,
    },
    /// A column to select or split by that the header does not name.
    #[error("no column '{column}' (columns: {columns})")]
    NoSuchColumn {
        /// The column asked for.
        column: String,
        /// The columns there are.
        columns: String,
    },
    /// A unit in a header name that pantilt does not know.
    #[error("column '{column}' names the unit '{unit}', which is not one of {}", quantity.units())]
    UnknownUnit {
        /// The column.
        column: String,
        /// Its unit.
        unit: String,
        /// What the column measures.
        quantity: Quantity,
    },
    /// The pan and tilt columns name different angle units.
    #[error("columns '{first}' and '{second}' name different angle units")]
    UnitsDisagree {
        /// One column.
        first: String,
        /// The other.
        second: String,
    },
}

/// What is wrong with a list of column names.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ColumnsError {
    /// A needed column is missing.
    #[error("no '{missing}' column (columns: {columns})")]
    Missing {
        /// The column missing.
        missing: &'static str,
        /// The columns there are, joined with ", ".
        columns: String,
    },
    /// A column named for a role ([`ColumnName`]) that the header does not hold.
    #[error("no column '{name}' for the {role} (columns: {columns})")]
    NotThere {
        /// The name given.
        name: String,
        /// The role it was to fill.
        role: &'static str,
        /// The columns there are, joined with ", ".
        columns: String,
    },
    /// A column for an angle that the schedule gives.
    #[error(
        "the column '{column}' holds the {role}, which the schedule gives as its slow axis: \
         drop one (only the fast axis may be logged)"
    )]
    Scheduled {
        /// The column.
        column: String,
        /// `pan` or `tilt`.
        role: &'static str,
    },
    /// Two columns name the same role (`d` and `range` are both the distance).
    #[error("columns '{first}' and '{name}' both name the {role}")]
    Twice {
        /// The first column.
        first: String,
        /// The second.
        name: String,
        /// What both name.
        role: &'static str,
    },
}

/// What a text column measures, for its unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    /// The distance: m, cm, mm.
    Distance,
    /// Pan and tilt: deg, rad.
    Angle,
    /// Time: s, ms, us, ns.
    Time,
}

impl Quantity {
    /// The units pantilt knows for it.
    pub fn units(self) -> &'static str {
        match self {
            Quantity::Distance => "m, cm, mm",
            Quantity::Angle => "deg, rad",
            Quantity::Time => "s, ms, us, ns",
        }
    }
}

/// What named a text scan's columns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NamedBy {
    /// Its header.
    Header,
    /// The names given ([`crate::InputOptions::columns`]).
    Given,
}

impl NamedBy {
    fn names(self) -> &'static str {
        match self {
            NamedBy::Header => "the header names",
            NamedBy::Given => "the column names given name",
        }
    }
}

/// The longest line read, bytes (a serial log's lines are under 100).
pub const MAX_LINE: usize = 1 << 20;

/// How far a read of a line got.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Part {
    /// To its end, consumed.
    End,
    /// Not to its end yet.
    More,
    /// To the input's end; `any`: with bytes of a last line.
    Eof { any: bool },
    /// Nothing more for now, at a line's start: a live input ([`crate::capture`]) has handed
    /// out all it holds, and the chunk so far is to go out.
    Stall,
}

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
struct Mapping {
    distance: usize,
    /// `None` where a schedule gives the angle.
    pan: Option<usize>,
    tilt: Option<usize>,
    intensity: Option<usize>,
    time: Option<usize>,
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
fn name_and_unit(name: &str) -> (String, Option<String>) {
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
fn role_of(name: &str, given: &[ColumnName]) -> Option<Known> {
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
fn time_scale(name: &str) -> std::result::Result<f64, TextError> {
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
    fn from_names<S: AsRef<str>>(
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
    fn units(&self, names: &[String]) -> std::result::Result<HeaderUnits, TextError> {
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
    fn same_roles(&self, other: &Mapping) -> bool {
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

    fn last(&self) -> usize {
        [Some(self.distance), self.pan, self.tilt]
            .into_iter()
            .flatten()
            .chain(self.intensity)
            .chain(self.time)
            .max()
            .unwrap()
    }
}

/// How fields are separated.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Delimiter {
    Char(char),
    Whitespace,
}

impl Delimiter {
    fn detect(line: &str) -> Delimiter {
        for c in [',', ';', '\t'] {
            if line.contains(c) {
                return Delimiter::Char(c);
            }
        }
        Delimiter::Whitespace
    }

    fn from_option(c: char) -> Delimiter {
        if c == ' ' {
            Delimiter::Whitespace
        } else {
            Delimiter::Char(c)
        }
    }

    /// The line's fields, unquoted and trimmed, into `out`. A quoted cell may hold the
    /// delimiter; `""` in it is a quote.
    fn split<'a>(self, line: &'a str, out: &mut Vec<std::borrow::Cow<'a, str>>) {
        out.clear();
        match self {
            Delimiter::Whitespace => out.extend(line.split_whitespace().map(|t| unquote(t).into())),
            Delimiter::Char(c) if !line.contains('"') => {
                out.extend(line.split(c).map(|t| unquote(t.trim()).into()))
            }
            Delimiter::Char(c) => split_quoted(line, c, out),
        }
    }
}

/// [`Delimiter::split`] of a line with quotes in it.
fn split_quoted<'a>(line: &'a str, c: char, out: &mut Vec<std::borrow::Cow<'a, str>>) {
    let mut field = String::new();
    let (mut quoted, mut chars) = (false, line.chars().peekable());
    while let Some(ch) = chars.next() {
        match ch {
            '"' if quoted && chars.peek() == Some(&'"') => {
                field.push('"');
                chars.next();
            }
            '"' => quoted = !quoted,
            ch if ch == c && !quoted => {
                out.push(std::mem::take(&mut field).trim().to_owned().into())
            }
            ch => field.push(ch),
        }
    }
    out.push(field.trim().to_owned().into());
}

/// A cell without one pair of surrounding quotes (`"pan"`, `'0'`).
fn unquote(t: &str) -> &str {
    let b = t.as_bytes();
    if b.len() >= 2 && (b[0] == b'"' || b[0] == b'\'') && b[b.len() - 1] == b[0] {
        &t[1..t.len() - 1]
    } else {
        t
    }
}

/// A number as text: `.` or `,` (for semicolon, tab or space separated European exports) as
/// the decimal mark. Finite values beyond f32 are reported, not turned into infinities.
/// What one line of data holds.
struct Row {
    sample: Sample,
    /// NaN without an intensity column.
    intensity: f32,
    /// Seconds; NaN without a time column.
    time: f64,
    key: Option<Arc<str>>,
    sweep: Sweep,
}

/// A time cell in seconds, as f64 (seconds since boot in milliseconds outgrow f32's 24 bits
/// within hours): a number in the column's unit (`scale` seconds each), or a clock time
/// `HH:MM:SS(.fff)`, seconds since midnight. Anything else is no time (NaN), not a bad line:
/// the time is not part of the sample, and a column named `time` may hold dates pantilt does
/// not read.
fn time_cell(tok: &str, comma: bool, scale: f64) -> f64 {
    let num = |t: &str| {
        if comma && t.contains(',') {
            t.replace(',', ".").parse::<f64>().ok()
        } else {
            t.parse::<f64>().ok()
        }
    };
    if let Some(v) = num(tok).filter(|v| v.is_finite()) {
        return v * scale;
    }
    let parts: Vec<&str> = tok.trim().split(':').collect();
    let clock = match parts[..] {
        [h, m, s] => {
            let (h, m) = (h.parse::<u32>().ok(), m.parse::<u32>().ok());
            match (h, m, num(s)) {
                (Some(h), Some(m), Some(s)) if h < 24 && m < 60 && (0.0..61.0).contains(&s) => {
                    Some(h as f64 * 3600.0 + m as f64 * 60.0 + s)
                }
                _ => None,
            }
        }
        _ => None,
    };
    clock.unwrap_or(f64::NAN)
}

/// A used cell's value. One rule for numbers beyond f32: a number too large for a 32-bit float
/// (`1e308`, and `1e309`, which is beyond f64 too) is no value pantilt can use, and makes the
/// line bad; `inf` and `nan` written as such are values, and make the sample invalid
/// (non-finite), as they do in raw records.
fn number(tok: &str, comma: bool) -> std::result::Result<f32, NumberError> {
    let parsed = if comma && tok.contains(',') {
        tok.replace(',', ".").parse::<f64>()
    } else {
        tok.parse::<f64>()
    };
    let v = parsed.map_err(|_| NumberError::NotANumber)?;
    let written_infinite = || {
        let t = tok.trim_start_matches(['+', '-']).to_ascii_lowercase();
        t == "inf" || t == "infinity"
    };
    if v.abs() > f32::MAX as f64 && !(v.is_infinite() && written_infinite()) {
        return Err(NumberError::BeyondF32);
    }
    Ok(v as f32)
}

enum NumberError {
    NotANumber,
    BeyondF32,
}

/// A cell's value for comparing and grouping: numbers as numbers (`21`, `21.0` and `2.1e1`
/// are all `21`), other text as written.
pub(crate) fn normalize(v: &str) -> String {
    let v = unquote(v.trim());
    match v.parse::<f64>() {
        Ok(x) if x.is_finite() => format!("{x}"),
        _ => v.to_owned(),
    }
}

/// Interns the values of the key column, so that a chunk holds a pointer per sample.
#[derive(Default)]
pub(crate) struct Keys(HashMap<String, Arc<str>>);

impl Keys {
    pub(crate) fn get(&mut self, normalized: String) -> Arc<str> {
        self.0
            .entry(normalized)
            .or_insert_with_key(|k| Arc::from(k.as_str()))
            .clone()
    }
}

/// The header, once known: the columns and what they hold.
struct Format {
    delimiter: Delimiter,
    /// Whether the delimiter was seen on a line of data or a header (a first line that is
    /// neither, a banner before `--columns` data, does not decide it).
    delimiter_known: bool,
    mapping: Mapping,
    names: Vec<String>,
    /// Whether the names are the header's or the ones given.
    named_by: NamedBy,
    /// The header's fields (unquoted, trimmed), to recognize it when it is printed again.
    header: Option<Vec<String>>,
    /// The header's line.
    header_line: u64,
    /// The line that set the format.
    first_line: u64,
    /// Which column each filter compares, and the value it wants.
    filters: Vec<(usize, String)>,
    /// The key column's position and name.
    key: Option<(usize, String)>,
    units: HeaderUnits,
    /// Seconds per unit of the time column, when there is one.
    time_scale: f64,
    /// The last column is `run`, the grid of a repeated schedule, which no line prints.
    virtual_run: bool,
}

/// The most banner lines skipped before a header: past them the file is not a scan.
const MAX_BANNER_LINES: u64 = 64;

/// How much of a bad line a report quotes.
const QUOTED: usize = 200;

/// What stops the reader: the input's own failure, or a line's (wrapped with the file and
/// the line at the boundary, [`TextSource::wrap`]).
enum Fault {
    Io(std::io::Error),
    Line(TextError),
}

impl From<TextError> for Fault {
    fn from(e: TextError) -> Fault {
        Fault::Line(e)
    }
}

impl From<ColumnsError> for Fault {
    fn from(e: ColumnsError) -> Fault {
        Fault::Line(e.into())
    }
}

type Step<T> = std::result::Result<T, Fault>;

/// Whether `start` refused a line as it refuses a banner: text (a number-only line is data)
/// that lacks a column the scan needs. [`TextSource::names_no_column`] tells a banner from a
/// header with a misspelled column.
fn is_banner(e: &TextError) -> bool {
    matches!(e, TextError::Columns(ColumnsError::Missing { .. }))
}

/// Reads a text scan line by line.
pub(crate) struct TextSource {
    input: Input,
    path: PathBuf,
    opts: InputOptions,
    format: Option<Format>,
    /// Whether numbers use a decimal comma (given, or seen on the first data line).
    comma: Option<bool>,
    line: u64,
    buf: Vec<u8>,
    /// The line in `buf` was longer than [`MAX_LINE`]; `buf` holds its start.
    overlong: bool,
    /// The rest of an overlong line is still to be read past.
    rest: bool,
    /// A data line read while looking for the header, still to be parsed.
    pending: bool,
    /// A CR ended the last line; an LF right after it ends nothing more.
    after_cr: bool,
    report: ReadReport,
    keys: Keys,
    /// Follows the servos' sweeps over every row (filtered ones too), when asked for.
    sweeps: Option<SweepTracker>,
    /// The lines that held a reading so far, bad ones too: the next one's place in the
    /// schedule's grid.
    position: u64,
    /// A live input's "nothing more for now" ends the chunk (it holds samples); otherwise the
    /// read waits on.
    may_stall: bool,
}

impl TextSource {
    /// Opens the scan and reads up to its header (or, with `opts.columns`, its first line with
    /// content), which sets the delimiter and the columns.
    pub(crate) fn new(input: Input, path: PathBuf, opts: &InputOptions) -> Result<Self> {
        let mut s = TextSource {
            input,
            path,
            opts: opts.clone(),
            format: None,
            comma: opts.decimal.map(|c| c == ','),
            line: 0,
            buf: Vec::new(),
            overlong: false,
            rest: false,
            pending: false,
            may_stall: false,
            after_cr: false,
            report: ReadReport::default(),
            keys: Keys::default(),
            sweeps: opts.sweeps.then(SweepTracker::default),
            position: 0,
        };
        s.find_header().map_err(|f| s.wrap(f))?;
        Ok(s)
    }

    fn find_header(&mut self) -> Step<()> {
        // Lines of text before the header that name none of the scan's columns are a
        // banner or a prompt (`LIDAR-Lite v3 scanner`, `Press any key`), skipped. If no
        // header follows, the error is the last such line's: most likely a header with a
        // misspelled column, and otherwise the banner the user must see.
        let mut banner: Option<(u64, TextError)> = None;
        while self.next_line()? {
            if self.overlong {
                return Err(TextError::LineTooLong { limit: MAX_LINE }.into());
            }
            let buf = std::mem::take(&mut self.buf);
            let content = self.content(&buf).map(|c| c.map(str::to_owned));
            self.buf = buf;
            let content = match content {
                // Noise before the header (a board's reset, a wrong baud's first bytes): a
                // banner, as long as a header follows.
                Err(Fault::Line(e @ TextError::NotText { .. }))
                    if self.report.banner_lines < MAX_BANNER_LINES =>
                {
                    self.report.banner_lines += 1;
                    banner = Some((self.line, e));
                    continue;
                }
                other => other?,
            };
            let Some(content) = content else { continue };
            match self.start(&content) {
                Ok(header) => {
                    self.pending = !header;
                    return Ok(());
                }
                Err(Fault::Line(e))
                    if is_banner(&e)
                        && self.names_no_column(&content)
                        && self.report.banner_lines < MAX_BANNER_LINES =>
                {
                    self.report.banner_lines += 1;
                    banner = Some((self.line, e));
                }
                // Data after banners and no header: the last banner says what is missing.
                Err(Fault::Line(e @ TextError::NoHeader { .. })) => {
                    return Err(self.banner_or(banner, e));
                }
                Err(e) => return Err(e),
            }
        }
        match banner {
            Some((line, e)) => {
                self.line = line;
                Err(e.into())
            }
            None => Ok(()),
        }
    }

    /// The last banner's error (at its line), or `e` where there was none.
    fn banner_or(&mut self, banner: Option<(u64, TextError)>, e: TextError) -> Fault {
        match banner {
            Some((line, b)) => {
                self.line = line;
                b.into()
            }
            None => e.into(),
        }
    }

    /// The error of a fault, with the file and the line it happened at.
    fn wrap(&self, fault: Fault) -> Error {
        match fault {
            Fault::Io(e) => Error::io(&self.path, e),
            Fault::Line(source) => Error::Text {
                path: self.path.clone(),
                line: self.line,
                source,
            },
        }
    }

    /// Whether no field of the line names a column pantilt knows (distance, pan, tilt,
    /// intensity and their other names): a banner, not a header.
    fn names_no_column(&self, content: &str) -> bool {
        let (_, tokens) = self.first_fields(content);
        !tokens
            .iter()
            .any(|t| role_of(t, &self.opts.column_names).is_some())
    }

    /// A line before the format is known: the delimiter given or the one it shows, and its
    /// fields.
    fn first_fields(&self, content: &str) -> (Delimiter, Vec<String>) {
        let delimiter = self
            .opts
            .delimiter
            .map_or_else(|| Delimiter::detect(content), Delimiter::from_option);
        let mut tokens = Vec::new();
        delimiter.split(content, &mut tokens);
        (
            delimiter,
            tokens.into_iter().map(|t| t.into_owned()).collect(),
        )
    }

    /// The line's text without comment and surrounding blanks; `None` when nothing is left.
    fn content<'a>(&self, buf: &'a [u8]) -> Step<Option<&'a str>> {
        let text = std::str::from_utf8(buf).map_err(|e| {
            let at = e.valid_up_to();
            TextError::NotText {
                byte: buf[at],
                column: at + 1,
            }
        })?;
        let text = if self.line == 1 {
            text.trim_start_matches('\u{feff}')
        } else {
            text
        };
        let content = text.split('#').next().unwrap_or("").trim();
        Ok((!content.is_empty()).then_some(content))
    }

    /// Reads the next line, ended by LF, CRLF or CR, into `self.buf` (its first
    /// [`MAX_LINE`] bytes, and `self.overlong` set if there were more); false at the end of
    /// the input. An overlong line is given as soon as it is known to be one, its rest read
    /// past at the next call: a line that never ends (`/dev/zero` read as text) is an error
    /// at once, not a read without end.
    fn next_line(&mut self) -> Step<bool> {
        self.buf.clear();
        self.overlong = false;
        if std::mem::take(&mut self.rest) {
            while self.read_line_part(false)? == Part::More {}
        }
        match self.read_line_part(true)? {
            Part::End => {
                self.line += 1;
                Ok(true)
            }
            Part::More => {
                // Overlong: the rest of it at the next call.
                self.line += 1;
                self.rest = true;
                Ok(true)
            }
            Part::Eof { any } => {
                // A last line with no line end.
                if any {
                    self.line += 1;
                }
                Ok(any)
            }
            // No line, for now: the chunk goes out as it is, and the next one reads on.
            Part::Stall => Ok(false),
        }
    }

    /// Reads up to a line end (consumed), into `self.buf` where `keep`, else past it. Stops
    /// early, `More`, once the line is known to be longer than [`MAX_LINE`] (a part read
    /// past: after one buffer).
    fn read_line_part(&mut self, keep: bool) -> Step<Part> {
        let mut any = false;
        loop {
            let available = match self.input.fill_buf() {
                Ok(b) => b,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                // A live input's pause. Only at a line's start (a live input hands out whole
                // lines), and only where a chunk waits to go out: else read on, which waits.
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    if self.may_stall && keep && !any && self.buf.is_empty() {
                        return Ok(Part::Stall);
                    }
                    continue;
                }
                Err(e) => return Err(Fault::Io(e)),
            };
            if available.is_empty() {
                return Ok(Part::Eof { any });
            }
            let mut start = 0;
            if std::mem::take(&mut self.after_cr) && available[0] == b'\n' {
                start = 1; // the LF of a CRLF split across two reads
            }
            let take = |buf: &mut Vec<u8>, overlong: &mut bool, bytes: &[u8]| {
                if !keep {
                    return;
                }
                let room = MAX_LINE.saturating_sub(buf.len());
                if bytes.len() > room {
                    *overlong = true;
                }
                buf.extend_from_slice(&bytes[..bytes.len().min(room)]);
            };
            match available[start..]
                .iter()
                .position(|&b| b == b'\n' || b == b'\r')
            {
                Some(at) => {
                    let end = start + at;
                    take(&mut self.buf, &mut self.overlong, &available[start..end]);
                    let cr = available[end] == b'\r';
                    let consumed = if cr && available.get(end + 1) == Some(&b'\n') {
                        end + 2
                    } else {
                        self.after_cr = cr && end + 1 == available.len();
                        end + 1
                    };
                    self.input.consume(consumed);
                    return Ok(Part::End);
                }
                None => {
                    take(&mut self.buf, &mut self.overlong, &available[start..]);
                    let n = available.len();
                    self.input.consume(n);
                    any = true;
                    if self.overlong || !keep {
                        return Ok(Part::More);
                    }
                }
            }
        }
    }

    /// Sets the delimiter and the columns from the first line with content. Returns whether
    /// that line was a header (and so holds no sample).
    fn start(&mut self, content: &str) -> Step<bool> {
        let (delimiter, tokens) = self.first_fields(content);
        let numeric = |t: &String| number(t, delimiter != Delimiter::Char(',')).is_ok();
        let is_header = tokens.iter().any(|t| !numeric(t));
        let given = &self.opts.column_names;
        let scheduled = self.opts.schedule.map(|s| s.fast);
        let mut names = match &self.opts.columns {
            Some(c) => {
                // A first line that names the columns must give them the same roles.
                if is_header {
                    if let Ok(header) = Mapping::from_names(&tokens, given, scheduled) {
                        if !header.same_roles(&Mapping::from_names(&c.0, given, scheduled)?) {
                            return Err(TextError::ColumnsDisagree {
                                header: tokens.join(","),
                                columns: c.0.join(","),
                            }
                            .into());
                        }
                    }
                }
                if is_header && tokens.len() == c.0.len() {
                    // The header, in the owner's own names: its units still count.
                    c.0.iter()
                        .zip(&tokens)
                        .map(|(name, token)| {
                            match (name_and_unit(name).1, name_and_unit(token).1) {
                                (None, Some(unit)) => format!("{} ({unit})", name.trim()),
                                _ => name.clone(),
                            }
                        })
                        .collect()
                } else {
                    c.0.clone()
                }
            }
            None if is_header => tokens.clone(),
            // A log of one number a line, the angles the schedule's.
            None if scheduled.is_some() && tokens.len() == 1 => vec!["distance".to_owned()],
            None => {
                return Err(TextError::NoHeader {
                    line: content.to_owned(),
                }
                .into())
            }
        };
        // A repeated schedule's grids are its runs: a column `run` (1, 2, ...) that the log
        // does not print, for --split-by, --where and info.
        let virtual_run = self.opts.schedule.is_some_and(|s| s.repeat)
            && !names
                .iter()
                .any(|n| name_and_unit(n).0.eq_ignore_ascii_case("run"));
        if virtual_run {
            names.push("run".to_owned());
        }
        let mapping = Mapping::from_names(&names, given, scheduled)?;
        let units = mapping.units(&names)?;
        let time_scale = match mapping.time {
            Some(k) => time_scale(&names[k])?,
            None => 1.0,
        };
        let column = |name: &str| -> std::result::Result<usize, TextError> {
            let want = name.trim();
            names
                .iter()
                .position(|n| name_and_unit(n).0.eq_ignore_ascii_case(want) || n.trim() == want)
                .ok_or_else(|| TextError::NoSuchColumn {
                    column: want.to_owned(),
                    columns: names.join(", "),
                })
        };
        let filters = self
            .opts
            .filters
            .iter()
            .map(|f| Ok((column(&f.column)?, normalize(&f.value))))
            .collect::<std::result::Result<Vec<_>, TextError>>()?;
        let key = match &self.opts.key_column {
            KeyColumn::None => None,
            KeyColumn::Named(name) => Some((column(name)?, name.trim().to_owned())),
            KeyColumn::RunLike => run_like(&names, &mapping).map(|k| (k, names[k].clone())),
        };
        let header_here = is_header
            && match &self.opts.columns {
                None => true,
                Some(c) => tokens.len() == c.0.len() || self.mapping_ok(&tokens),
            };
        self.format = Some(Format {
            delimiter,
            delimiter_known: self.opts.delimiter.is_some() || !is_header || header_here,
            mapping,
            named_by: if self.opts.columns.is_some() {
                NamedBy::Given
            } else {
                NamedBy::Header
            },
            header: header_here.then(|| tokens.clone()),
            header_line: if header_here { self.line } else { 0 },
            first_line: self.line,
            names,
            filters,
            key,
            units,
            time_scale,
            virtual_run,
        });
        if is_header && !header_here {
            // With --columns, a first line that is text but no header is a bad line.
            return Ok(false);
        }
        Ok(is_header)
    }

    /// Whether `tokens` name the columns a scan needs (with the names given for roles).
    fn mapping_ok(&self, tokens: &[String]) -> bool {
        Mapping::from_names(
            tokens,
            &self.opts.column_names,
            self.opts.schedule.map(|s| s.fast),
        )
        .is_ok()
    }

    /// Counts a bad line, or fails on it (as the options say).
    fn bad_line(&mut self, reason: TextError, content: &str) -> Step<()> {
        if self.opts.bad_lines == BadLines::Fail {
            return Err(reason.into());
        }
        self.report.bad_lines += 1;
        let mut quoted: String = content.chars().take(QUOTED).collect();
        if quoted.len() < content.len() {
            quoted += "...";
        }
        let bad = BadLine {
            path: self.path.clone(),
            place: Place::Line(self.line),
            content: quoted,
            reason: reason.to_string(),
        };
        if self.report.bad_line_examples.len() < BAD_LINE_EXAMPLES {
            self.report.bad_line_examples.push(bad.clone());
        }
        self.report.last_bad_line = Some(bad);
        Ok(())
    }
}

/// The first column that looks like a run id (`run`, `runId`, `scan`, `pass`, `sweep`,
/// `station`, `id`), other than the ones the transform uses.
fn run_like(names: &[String], m: &Mapping) -> Option<usize> {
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

impl SampleSource for TextSource {
    fn track_sweeps(&mut self) {
        self.sweeps.get_or_insert_with(SweepTracker::default);
    }
    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<usize> {
        chunk.clear();
        let (with_intensity, with_key, with_time) = match &self.format {
            Some(f) => (
                f.mapping.intensity.is_some(),
                f.key.is_some(),
                f.mapping.time.is_some(),
            ),
            None => return Ok(0), // nothing but blank lines and comments
        };
        let mut intensity = chunk.intensity.take().unwrap_or_default();
        let mut time = chunk.time.take().unwrap_or_default();
        let mut keys = chunk.keys.take().unwrap_or_default();
        let mut lines = chunk.lines.take().unwrap_or_default();
        let mut sweeps = chunk.sweeps.take().unwrap_or_default();
        loop {
            if chunk.samples.len() >= max {
                break;
            }
            self.may_stall = !chunk.samples.is_empty();
            if !(std::mem::take(&mut self.pending) || self.next_line().map_err(|f| self.wrap(f))?) {
                break;
            }
            let buf = std::mem::take(&mut self.buf);
            let parsed = self.parse(&buf);
            self.buf = buf;
            let parsed = parsed.map_err(|f| self.wrap(f))?;
            let Some(Row {
                sample,
                intensity: i,
                time: t,
                key,
                sweep,
            }) = parsed
            else {
                continue;
            };
            chunk.samples.push(sample);
            if self.sweeps.is_some() {
                sweeps.push(sweep);
            }
            lines.push(self.line);
            if with_intensity {
                intensity.push(i);
            }
            if with_time {
                time.push(t);
            }
            if let Some(k) = key {
                keys.push(k);
            }
        }
        chunk.intensity = with_intensity.then_some(intensity);
        chunk.time = with_time.then_some(time);
        chunk.keys = with_key.then_some(keys);
        chunk.lines = Some(lines);
        chunk.sweeps = self.sweeps.is_some().then_some(sweeps);
        Ok(chunk.samples.len())
    }

    fn has_intensity(&self) -> bool {
        self.format
            .as_ref()
            .is_some_and(|f| f.mapping.intensity.is_some())
    }
    fn path(&self) -> &Path {
        &self.path
    }
    fn bytes_read(&self) -> u64 {
        self.input.get_ref().count
    }
    fn header_units(&self) -> HeaderUnits {
        self.format
            .as_ref()
            .map(|f| f.units.clone())
            .unwrap_or_default()
    }
    fn columns(&self) -> Vec<String> {
        self.format
            .as_ref()
            .map(|f| f.names.clone())
            .unwrap_or_default()
    }
    fn key_column(&self) -> Option<String> {
        self.format.as_ref()?.key.as_ref().map(|k| k.1.clone())
    }
    fn report(&self) -> ReadReport {
        self.report.clone()
    }
}

impl TextSource {
    /// One line: its sample, intensity, time and key, or `None` for a line with no sample
    /// (blank, a comment, the header again, a bad line skipped, a row the filters leave out).
    fn parse(&mut self, buf: &[u8]) -> Step<Option<Row>> {
        if self.overlong {
            self.position += 1;
            let start = String::from_utf8_lossy(&buf[..buf.len().min(QUOTED)]).into_owned();
            self.bad_line(TextError::LineTooLong { limit: MAX_LINE }, &start)?;
            return Ok(None);
        }
        let content = match self.content(buf) {
            // Bytes that are not text (a wrong baud, a glitch on the link): a bad line.
            Err(Fault::Line(e @ TextError::NotText { .. })) => {
                self.position += 1;
                let start = String::from_utf8_lossy(&buf[..buf.len().min(QUOTED)]).into_owned();
                self.bad_line(e, &start)?;
                return Ok(None);
            }
            other => other?,
        };
        let Some(content) = content else {
            return Ok(None);
        };
        let f = self
            .format
            .as_mut()
            .expect("the first line with content sets the format");
        if !f.delimiter_known && self.line > f.first_line {
            f.delimiter = Delimiter::detect(content);
            f.delimiter_known = true;
        }
        let f = self.format.as_ref().unwrap();
        let mut tokens = Vec::with_capacity(f.names.len());
        f.delimiter.split(content, &mut tokens);
        if let Some(h) = &f.header {
            if tokens.len() == h.len() && tokens.iter().zip(h).all(|(t, h)| t == h) {
                self.report.repeated_headers += 1;
                return Ok(None);
            }
        }
        // A line with a reading, a bad one too: the servos moved for it.
        let position = self.position;
        self.position += 1;
        if let Some(s) = self.opts.schedule.filter(|_| f.virtual_run) {
            tokens.push(std::borrow::Cow::Owned(
                (position / s.grid() + 1).to_string(),
            ));
        }
        let m = f.mapping;
        let expected = f.names.len();
        if tokens.len() != expected {
            let reason = if tokens.len() <= m.last() {
                TextError::TooFewFields {
                    count: tokens.len(),
                    name: f.names[m.last()].clone(),
                    field: m.last() + 1,
                    expected,
                    named_by: f.named_by,
                }
            } else {
                TextError::FieldCount {
                    count: tokens.len(),
                    expected,
                    named_by: f.named_by,
                }
            };
            let other_header = self.other_header(&tokens);
            if let Some(e) = other_header {
                return Err(e);
            }
            self.bad_line(reason, content)?;
            return Ok(None);
        }
        let comma = match self.comma {
            Some(c) => c,
            // A decimal comma, where commas do not separate fields, shows on the first data
            // line.
            None => {
                let c = f.delimiter != Delimiter::Char(',')
                    && [Some(m.distance), m.pan, m.tilt]
                        .iter()
                        .flatten()
                        .any(|&k| tokens[k].contains(','));
                self.comma = Some(c);
                c
            }
        };
        let mut vals = [f32::NAN; 4];
        for (slot, k) in [Some(m.distance), m.pan, m.tilt, m.intensity]
            .into_iter()
            .enumerate()
        {
            let Some(k) = k else { continue };
            match number(&tokens[k], comma) {
                Ok(v) => vals[slot] = v,
                Err(e) => {
                    if let Some(e) = self.other_header(&tokens) {
                        return Err(e);
                    }
                    let (name, value) = (f.names[k].clone(), tokens[k].to_string());
                    let reason = match e {
                        NumberError::NotANumber => TextError::NotANumber {
                            field: k + 1,
                            name,
                            value,
                        },
                        NumberError::BeyondF32 => TextError::BeyondF32 {
                            field: k + 1,
                            name,
                            value,
                        },
                    };
                    self.bad_line(reason, content)?;
                    return Ok(None);
                }
            }
        }
        if let Some(schedule) = &self.opts.schedule {
            let Some((pan, tilt)) = schedule.angles(position) else {
                return Err(TextError::PastSchedule {
                    grid: schedule.grid(),
                }
                .into());
            };
            // A logged fast axis keeps its column's value.
            if m.pan.is_none() {
                vals[1] = pan as f32;
            }
            if m.tilt.is_none() {
                vals[2] = tilt as f32;
            }
        }
        // Every row moves the servos, the ones the filters leave out too.
        let sweep = self
            .sweeps
            .as_mut()
            .map_or(Sweep::NONE, |t| t.next(vals[1], vals[2]));
        let f = self.format.as_ref().unwrap();
        if !f
            .filters
            .iter()
            .all(|(k, want)| normalize(&tokens[*k]) == *want)
        {
            self.report.unselected += 1;
            return Ok(None);
        }
        let key = f.key.as_ref().map(|(k, _)| normalize(&tokens[*k]));
        let key = key.map(|k| self.keys.get(k));
        let time = m
            .time
            .map_or(f64::NAN, |k| time_cell(&tokens[k], comma, f.time_scale));
        Ok(Some(Row {
            sample: Sample::new(vals[0], vals[1], vals[2]),
            intensity: vals[3],
            time,
            key,
            sweep,
        }))
    }

    /// The error for a line that is a header other than the scan's, if it is one.
    fn other_header(&self, tokens: &[std::borrow::Cow<'_, str>]) -> Option<Fault> {
        let names: Vec<String> = tokens.iter().map(|t| t.to_string()).collect();
        let f = self.format.as_ref()?;
        let text = names.iter().all(|t| number(t, false).is_err());
        (text && self.mapping_ok(&names)).then(|| {
            TextError::OtherHeader {
                header: names.join(","),
                first: f.names.join(","),
                first_line: f.header_line,
            }
            .into()
        })
    }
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
}
