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

use crate::error::{ColumnsError, Error, Result, TextError};
use crate::io::{BadLine, BadLines, Chunk, Input, InputOptions, KeyColumn, ReadReport};
use crate::io::{SampleSource, BAD_LINE_EXAMPLES};
use crate::rig::{AngleUnit, DistanceUnit, HeaderUnits};
use crate::sample::Sample;

/// Column names by position (`pan,tilt,distance,...`), for text without a header. Names other
/// than the known ones (`distance`/`dist`/`range`/`d`, `pan`/`alpha`, `tilt`/`beta`,
/// `intensity`/`strength`, `time`/`timestamp`/`millis`/`micros`) are columns to ignore (or to
/// select and split by).
#[derive(Clone, Debug, PartialEq)]
pub struct Columns(pub Vec<String>);

impl FromStr for Columns {
    type Err = ColumnsError;
    fn from_str(s: &str) -> std::result::Result<Columns, ColumnsError> {
        let names: Vec<String> = s.split(',').map(|n| n.trim().to_owned()).collect();
        Mapping::from_names(&names)?;
        Ok(Columns(names))
    }
}

/// Which field holds what.
#[derive(Clone, Copy, Debug)]
struct Mapping {
    distance: usize,
    pan: usize,
    tilt: usize,
    intensity: Option<usize>,
    time: Option<usize>,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Known {
    Distance,
    Pan,
    Tilt,
    Intensity,
    Time,
}

impl Known {
    fn name(self) -> &'static str {
        match self {
            Known::Distance => "distance",
            Known::Pan => "pan",
            Known::Tilt => "tilt",
            Known::Intensity => "intensity",
            Known::Time => "time",
        }
    }
}

/// A column name without quotes, and the unit in brackets after it (`Distance (cm)`,
/// `tilt[deg]`), if any.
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
        None => (name.trim().to_owned(), None),
    }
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
            known: "s, ms, us, ns",
        }),
    }
}

impl Mapping {
    fn from_names<S: AsRef<str>>(names: &[S]) -> std::result::Result<Mapping, ColumnsError> {
        let mut slots: [Option<usize>; 5] = [None; 5];
        let roles = [
            Known::Distance,
            Known::Pan,
            Known::Tilt,
            Known::Intensity,
            Known::Time,
        ];
        for (k, name) in names.iter().enumerate() {
            let Some(role) = known(name.as_ref()) else {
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
                columns: names
                    .iter()
                    .map(|n| n.as_ref())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
        };
        Ok(Mapping {
            distance: need(slots[0], "distance")?,
            pan: need(slots[1], "pan")?,
            tilt: need(slots[2], "tilt")?,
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
                known: "m, cm, mm",
            })?;
            units.distance = Some((names[self.distance].clone(), d));
        }
        for k in [self.pan, self.tilt] {
            let Some(u) = unit(k) else { continue };
            let a = AngleUnit::from_header(&u).ok_or_else(|| TextError::UnknownUnit {
                column: names[k].clone(),
                unit: u.clone(),
                known: "deg, rad",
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

    fn last(&self) -> usize {
        [self.distance, self.pan, self.tilt]
            .into_iter()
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

fn number(tok: &str, comma: bool) -> std::result::Result<f32, NumberError> {
    let parsed = if comma && tok.contains(',') {
        tok.replace(',', ".").parse::<f64>()
    } else {
        tok.parse::<f64>()
    };
    let v = parsed.map_err(|_| NumberError::NotANumber)?;
    if v.is_finite() && v.abs() > f32::MAX as f64 {
        return Err(NumberError::BeyondF32(v));
    }
    Ok(v as f32)
}

enum NumberError {
    NotANumber,
    BeyondF32(f64),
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
}

/// The most banner lines skipped before a header: past them the file is not a scan.
const MAX_BANNER_LINES: u64 = 64;

/// Whether `start` refused a line as it refuses a banner: text (a number-only line is data)
/// that lacks a column the scan needs. [`TextSource::names_no_column`] tells a banner from a
/// header with a misspelled column.
fn is_banner(e: &Error) -> bool {
    matches!(
        e,
        Error::Text {
            source: TextError::Columns(ColumnsError::Missing { .. }),
            ..
        }
    )
}

/// Reads a text scan line by line.
pub struct TextSource {
    input: Input,
    path: PathBuf,
    opts: InputOptions,
    format: Option<Format>,
    /// Whether numbers use a decimal comma (given, or seen on the first data line).
    comma: Option<bool>,
    line: u64,
    buf: Vec<u8>,
    /// A data line read while looking for the header, still to be parsed.
    pending: bool,
    /// A CR ended the last line; an LF right after it ends nothing more.
    after_cr: bool,
    report: ReadReport,
    keys: Keys,
}

impl TextSource {
    /// Opens the scan and reads up to its header (or, with `opts.columns`, its first line with
    /// content), which sets the delimiter and the columns.
    pub fn new(input: Input, path: PathBuf, opts: &InputOptions) -> Result<Self> {
        let mut s = TextSource {
            input,
            path,
            opts: opts.clone(),
            format: None,
            comma: opts.decimal.map(|c| c == ','),
            line: 0,
            buf: Vec::new(),
            pending: false,
            after_cr: false,
            report: ReadReport::default(),
            keys: Keys::default(),
        };
        // Lines of text before the header that name none of the scan's columns are a
        // banner or a prompt (`LIDAR-Lite v3 scanner`, `Press any key`), skipped. If no
        // header follows, the error is the last such line's: most likely a header with a
        // misspelled column, and otherwise the banner the user must see.
        let mut banner: Option<Error> = None;
        while s.next_line()? {
            let buf = std::mem::take(&mut s.buf);
            let content = s.content(&buf)?.map(str::to_owned);
            s.buf = buf;
            let Some(content) = content else { continue };
            match s.start(&content) {
                Ok(header) => {
                    s.pending = !header;
                    return Ok(s);
                }
                Err(e)
                    if is_banner(&e)
                        && s.names_no_column(&content)
                        && s.report.banner_lines < MAX_BANNER_LINES =>
                {
                    s.report.banner_lines += 1;
                    banner = Some(e);
                }
                // Data after banners and no header: the last banner says what is missing.
                Err(
                    e @ Error::Text {
                        source: TextError::NoHeader { .. },
                        ..
                    },
                ) => return Err(banner.unwrap_or(e)),
                Err(e) => return Err(e),
            }
        }
        match banner {
            Some(e) => Err(e),
            None => Ok(s),
        }
    }

    /// Whether no field of the line names a column pantilt knows (distance, pan, tilt,
    /// intensity and their other names): a banner, not a header.
    fn names_no_column(&self, content: &str) -> bool {
        let (_, tokens) = self.first_fields(content);
        !tokens.iter().any(|t| known(t).is_some())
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
    fn content<'a>(&self, buf: &'a [u8]) -> Result<Option<&'a str>> {
        let text = std::str::from_utf8(buf).map_err(|e| {
            let at = e.valid_up_to();
            self.error(TextError::NotText {
                byte: buf[at],
                column: at + 1,
            })
        })?;
        let text = if self.line == 1 {
            text.trim_start_matches('\u{feff}')
        } else {
            text
        };
        let content = text.split('#').next().unwrap_or("").trim();
        Ok((!content.is_empty()).then_some(content))
    }

    fn error(&self, source: TextError) -> Error {
        Error::Text {
            path: self.path.clone(),
            line: self.line,
            source,
        }
    }

    /// Reads the next line, ended by LF, CRLF or CR, into `self.buf`; false at the end of the
    /// input.
    fn next_line(&mut self) -> Result<bool> {
        self.buf.clear();
        let mut any = false;
        loop {
            let available = match self.input.fill_buf() {
                Ok(b) => b,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(Error::io(&self.path, e)),
            };
            if available.is_empty() {
                break;
            }
            let mut start = 0;
            if std::mem::take(&mut self.after_cr) && available[0] == b'\n' {
                start = 1; // the LF of a CRLF split across two reads
            }
            match available[start..]
                .iter()
                .position(|&b| b == b'\n' || b == b'\r')
            {
                Some(at) => {
                    let end = start + at;
                    self.buf.extend_from_slice(&available[start..end]);
                    let cr = available[end] == b'\r';
                    let consumed = if cr && available.get(end + 1) == Some(&b'\n') {
                        end + 2
                    } else {
                        self.after_cr = cr && end + 1 == available.len();
                        end + 1
                    };
                    self.input.consume(consumed);
                    self.line += 1;
                    return Ok(true);
                }
                None => {
                    self.buf.extend_from_slice(&available[start..]);
                    let n = available.len();
                    self.input.consume(n);
                    any = true;
                }
            }
        }
        // A last line with no line end.
        if any {
            self.line += 1;
        }
        Ok(any)
    }

    /// Sets the delimiter and the columns from the first line with content. Returns whether
    /// that line was a header (and so holds no sample).
    fn start(&mut self, content: &str) -> Result<bool> {
        let (delimiter, tokens) = self.first_fields(content);
        let numeric = |t: &String| number(t, delimiter != Delimiter::Char(',')).is_ok();
        let is_header = tokens.iter().any(|t| !numeric(t));
        let names = match &self.opts.columns {
            Some(c) => {
                // A first line that names the columns must name the same ones.
                if is_header && Mapping::from_names(&tokens).is_ok() {
                    let same = tokens.len() == c.0.len()
                        && tokens
                            .iter()
                            .zip(&c.0)
                            .all(|(a, b)| a.trim().eq_ignore_ascii_case(b.trim()));
                    if !same {
                        return Err(self.error(TextError::ColumnsDisagree {
                            header: tokens.join(","),
                            columns: c.0.join(","),
                        }));
                    }
                }
                c.0.clone()
            }
            None if is_header => tokens.clone(),
            None => {
                return Err(self.error(TextError::NoHeader {
                    line: content.to_owned(),
                }))
            }
        };
        let mapping = Mapping::from_names(&names).map_err(|m| self.error(m.into()))?;
        let units = mapping.units(&names).map_err(|e| self.error(e))?;
        let time_scale = match mapping.time {
            Some(k) => time_scale(&names[k]).map_err(|e| self.error(e))?,
            None => 1.0,
        };
        let column = |name: &str| -> Result<usize> {
            let want = name.trim();
            names
                .iter()
                .position(|n| name_and_unit(n).0.eq_ignore_ascii_case(want) || n.trim() == want)
                .ok_or_else(|| {
                    self.error(TextError::NoSuchColumn {
                        column: want.to_owned(),
                        columns: names.join(", "),
                    })
                })
        };
        let filters = self
            .opts
            .filters
            .iter()
            .map(|f| Ok((column(&f.column)?, normalize(&f.value))))
            .collect::<Result<Vec<_>>>()?;
        let key = match &self.opts.key_column {
            KeyColumn::None => None,
            KeyColumn::Named(name) => Some((column(name)?, name.trim().to_owned())),
            KeyColumn::RunLike => run_like(&names, &mapping).map(|k| (k, names[k].clone())),
        };
        let header_here = is_header && (self.opts.columns.is_none() || mapping_ok(&tokens));
        self.format = Some(Format {
            delimiter,
            delimiter_known: self.opts.delimiter.is_some() || !is_header || header_here,
            mapping,
            header: header_here.then(|| tokens.clone()),
            header_line: if header_here { self.line } else { 0 },
            first_line: self.line,
            names,
            filters,
            key,
            units,
            time_scale,
        });
        if is_header && !header_here {
            // With --columns, a first line that is text but no header is a bad line.
            return Ok(false);
        }
        Ok(is_header)
    }

    /// Counts a bad line, or fails on it (as the options say).
    fn bad_line(&mut self, reason: TextError, content: &str) -> Result<()> {
        if self.opts.bad_lines == BadLines::Fail {
            return Err(self.error(reason));
        }
        self.report.bad_lines += 1;
        if self.report.bad_line_examples.len() < BAD_LINE_EXAMPLES {
            self.report.bad_line_examples.push(BadLine {
                path: self.path.clone(),
                line: self.line,
                content: content.to_owned(),
                reason: reason.to_string(),
            });
        }
        Ok(())
    }
}

fn mapping_ok(tokens: &[String]) -> bool {
    Mapping::from_names(tokens).is_ok()
}

/// The first column that looks like a run id (`run`, `runId`, `scan`, `pass`, `sweep`,
/// `station`, `id`), other than the ones the transform uses.
fn run_like(names: &[String], m: &Mapping) -> Option<usize> {
    let used = [
        Some(m.distance),
        Some(m.pan),
        Some(m.tilt),
        m.intensity,
        m.time,
    ];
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
        while chunk.samples.len() < max
            && (std::mem::take(&mut self.pending) || self.next_line()?)
        {
            let buf = std::mem::take(&mut self.buf);
            let parsed = self.parse(&buf)?;
            self.buf = buf;
            let Some(Row {
                sample,
                intensity: i,
                time: t,
                key,
            }) = parsed
            else {
                continue;
            };
            chunk.samples.push(sample);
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
    fn parse(&mut self, buf: &[u8]) -> Result<Option<Row>> {
        let Some(content) = self.content(buf)? else {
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
        let m = f.mapping;
        let expected = f.names.len();
        if tokens.len() != expected {
            let reason = if tokens.len() <= m.last() {
                TextError::TooFewFields {
                    count: tokens.len(),
                    name: f.names[m.last()].clone(),
                    field: m.last() + 1,
                }
            } else {
                TextError::FieldCount {
                    count: tokens.len(),
                    expected,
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
                    && [m.distance, m.pan, m.tilt]
                        .iter()
                        .any(|&k| tokens[k].contains(','));
                self.comma = Some(c);
                c
            }
        };
        let mut vals = [f32::NAN; 4];
        for (slot, k) in [Some(m.distance), Some(m.pan), Some(m.tilt), m.intensity]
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
                        NumberError::BeyondF32(v) => TextError::BeyondF32 {
                            field: k + 1,
                            name,
                            value: v,
                        },
                    };
                    self.bad_line(reason, content)?;
                    return Ok(None);
                }
            }
        }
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
        }))
    }

    /// The error for a line that is a header other than the scan's, if it is one.
    fn other_header(&self, tokens: &[std::borrow::Cow<'_, str>]) -> Option<Error> {
        let names: Vec<String> = tokens.iter().map(|t| t.to_string()).collect();
        let f = self.format.as_ref()?;
        let text = names.iter().all(|t| number(t, false).is_err());
        (text && mapping_ok(&names)).then(|| {
            self.error(TextError::OtherHeader {
                header: names.join(","),
                first: f.names.join(","),
                first_line: f.header_line,
            })
        })
    }
}
