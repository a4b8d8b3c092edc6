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

mod columns;
mod error;
mod lines;
mod number;
mod rows;
mod tokens;

use std::path::{Path, PathBuf};

pub use columns::{ColumnName, ColumnRole, Columns};
pub use error::{ColumnsError, NamedBy, Quantity, TextError};
pub use lines::MAX_LINE;
pub(crate) use tokens::{normalize, Keys};

use crate::error::{Error, Result};
use crate::io::source::{BadLine, BadLines, Chunk, Input, InputOptions, KeyColumn, ReadReport};
use crate::io::source::{SampleSource, BAD_LINE_EXAMPLES};
use crate::rig::HeaderUnits;
use crate::sample::{Place, SweepTracker};
use columns::{name_and_unit, role_of, run_like, time_scale, Mapping};
use lines::Lines;
use number::number;
use rows::Row;
use tokens::Delimiter;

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
    /// At the line just read.
    Line(TextError),
    /// At an earlier line (the last banner's, where no header followed it).
    At(u64, TextError),
}

impl From<std::io::Error> for Fault {
    fn from(e: std::io::Error) -> Fault {
        Fault::Io(e)
    }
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

/// The last banner's error (at its line), or `e` (at this one) where there was none.
fn banner_or(banner: Option<(u64, TextError)>, e: TextError) -> Fault {
    match banner {
        Some((line, b)) => Fault::At(line, b),
        None => e.into(),
    }
}

/// Reads a text scan line by line.
pub(crate) struct TextSource {
    lines: Lines,
    path: PathBuf,
    opts: InputOptions,
    format: Option<Format>,
    /// Whether numbers use a decimal comma (given, or seen on the first data line).
    comma: Option<bool>,
    /// A data line read while looking for the header, still to be parsed.
    pending: bool,
    report: ReadReport,
    keys: Keys,
    /// Follows the servos' sweeps over every row (filtered ones too), when asked for.
    sweeps: Option<SweepTracker>,
    /// The lines that held a reading so far, bad ones too: the next one's place in the
    /// schedule's grid.
    position: u64,
}

impl TextSource {
    /// Opens the scan and reads up to its header (or, with `opts.columns`, its first line with
    /// content), which sets the delimiter and the columns.
    pub(crate) fn new(input: Input, path: PathBuf, opts: &InputOptions) -> Result<Self> {
        let mut s = TextSource {
            lines: Lines::new(input),
            path,
            opts: opts.clone(),
            format: None,
            comma: opts.decimal.map(|c| c == ','),
            pending: false,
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
        while self.lines.next()? {
            if self.lines.overlong {
                return Err(TextError::LineTooLong { limit: MAX_LINE }.into());
            }
            let content = lines::content(&self.lines.buf, self.lines.line);
            let content = match content.map(|c| c.map(str::to_owned)) {
                // Noise before the header (a board's reset, a wrong baud's first bytes): a
                // banner, as long as a header follows.
                Err(e @ TextError::NotText { .. })
                    if self.report.banner_lines < MAX_BANNER_LINES =>
                {
                    self.report.banner_lines += 1;
                    banner = Some((self.lines.line, e));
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
                    banner = Some((self.lines.line, e));
                }
                // Data after banners and no header: the last banner says what is missing.
                Err(Fault::Line(e @ TextError::NoHeader { .. })) => {
                    return Err(banner_or(banner, e));
                }
                Err(e) => return Err(e),
            }
        }
        match banner {
            Some((line, e)) => Err(Fault::At(line, e)),
            None => Ok(()),
        }
    }

    /// The error of a fault, with the file and the line it happened at.
    fn wrap(&self, fault: Fault) -> Error {
        match fault {
            Fault::Io(e) => Error::io(&self.path, e),
            Fault::Line(source) => self.wrap(Fault::At(self.lines.line, source)),
            Fault::At(line, source) => Error::Text {
                path: self.path.clone(),
                line,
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
            header_line: if header_here { self.lines.line } else { 0 },
            first_line: self.lines.line,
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
            place: Place::Line(self.lines.line),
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
            self.lines.may_stall = !chunk.samples.is_empty();
            let more = std::mem::take(&mut self.pending)
                || (self.lines.next()).map_err(|e| Error::io(&self.path, e))?;
            if !more {
                break;
            }
            let buf = std::mem::take(&mut self.lines.buf);
            let parsed = self.parse(&buf);
            self.lines.buf = buf;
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
            lines.push(self.lines.line);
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
        self.lines.bytes_read()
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
