//! A line of data: its fields to a sample (the angles from the schedule where it gives them),
//! its intensity, time and key; the header again, a mangled line and a row the filters leave
//! out each counted as such.

use std::borrow::Cow;
use std::sync::Arc;

use super::lines::{self, MAX_LINE};
use super::number::{number, time_cell, NumberError};
use super::tokens::{normalize, Delimiter};
use super::{Fault, Step, TextError, TextSource, QUOTED};
use crate::sample::{Sample, Sweep};

/// What one line of data holds.
pub(super) struct Row {
    pub(super) sample: Sample,
    /// NaN without an intensity column.
    pub(super) intensity: f32,
    /// Seconds; NaN without a time column.
    pub(super) time: f64,
    /// The key column's value, interned.
    pub(super) key: Option<Arc<str>>,
    pub(super) sweep: Sweep,
}

impl TextSource {
    /// One line: its sample, intensity, time and key, or `None` for a line with no sample
    /// (blank, a comment, the header again, a bad line skipped, a row the filters leave out).
    pub(super) fn parse(&mut self, buf: &[u8]) -> Step<Option<Row>> {
        let Some(content) = self.text_of(buf)? else {
            return Ok(None);
        };
        let Some(mut tokens) = self.fields(content) else {
            self.report.repeated_headers += 1;
            return Ok(None);
        };
        // A line with a reading, a bad one too: the servos moved for it.
        let position = self.position;
        self.position += 1;
        let f = self.format.as_ref().unwrap();
        if let Some(s) = self.opts.schedule.filter(|_| f.virtual_run) {
            tokens.push(Cow::Owned((position / s.grid() + 1).to_string()));
        }
        // The decimal mark as the first line of the columns' count shows it.
        let values = match self.field_count(&tokens) {
            Some(reason) => Err(reason),
            None => {
                let comma = self.decimal_comma(&tokens);
                self.values(&tokens, comma).map(|v| (v, comma))
            }
        };
        let (mut vals, comma) = match values {
            Ok(values) => values,
            Err(reason) => {
                if let Some(e) = self.other_header(&tokens) {
                    return Err(e);
                }
                self.bad_line(reason, content)?;
                return Ok(None);
            }
        };
        let f = self.format.as_ref().unwrap();
        let m = f.mapping;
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

    /// The line's text (without comment and blanks), or `None` for a line with none: blank,
    /// a comment, or a bad line (overlong, or bytes that are not text: a wrong baud, a glitch
    /// on the link), counted as a line with a reading.
    fn text_of<'a>(&mut self, buf: &'a [u8]) -> Step<Option<&'a str>> {
        // An overlong line is bad as it stands: its megabyte is not checked for text first.
        let bad = if self.lines.overlong {
            TextError::LineTooLong { limit: MAX_LINE }
        } else {
            match lines::content(buf, self.lines.line) {
                Err(e @ TextError::NotText { .. }) => e,
                other => return Ok(other?),
            }
        };
        self.position += 1;
        let start = String::from_utf8_lossy(&buf[..buf.len().min(QUOTED)]).into_owned();
        self.bad_line(bad, &start)?;
        Ok(None)
    }

    /// The fields of a line with content, or `None` where it is the header printed again.
    /// The delimiter is the one the first line of data shows, where the first line did not
    /// settle it.
    fn fields<'a>(&mut self, content: &'a str) -> Option<Vec<Cow<'a, str>>> {
        let f = self
            .format
            .as_mut()
            .expect("the first line with content sets the format");
        if !f.delimiter_known && self.lines.line > f.first_line {
            f.delimiter = Delimiter::detect(content);
            f.delimiter_known = true;
        }
        let mut tokens = Vec::with_capacity(f.names.len());
        f.delimiter.split(content, &mut tokens);
        let again = f
            .header
            .as_ref()
            .is_some_and(|h| tokens.len() == h.len() && tokens.iter().zip(h).all(|(t, h)| t == h));
        (!again).then_some(tokens)
    }

    /// Why a line's fields are not the columns' count, if they are not.
    fn field_count(&self, tokens: &[Cow<'_, str>]) -> Option<TextError> {
        let f = self.format.as_ref()?;
        let (count, expected, last) = (tokens.len(), f.names.len(), f.mapping.last());
        (count != expected).then(|| {
            if count <= last {
                TextError::TooFewFields {
                    count,
                    name: f.names[last].clone(),
                    field: last + 1,
                    expected,
                    named_by: f.named_by,
                }
            } else {
                TextError::FieldCount {
                    count,
                    expected,
                    named_by: f.named_by,
                }
            }
        })
    }

    /// Whether numbers use a decimal comma: given, or (where commas do not separate fields)
    /// shown by the first data line's distance or angles (`tokens`: as many as the columns).
    fn decimal_comma(&mut self, tokens: &[Cow<'_, str>]) -> bool {
        if let Some(c) = self.comma {
            return c;
        }
        let f = self.format.as_ref().unwrap();
        let m = f.mapping;
        let c = f.delimiter != Delimiter::Char(',')
            && [Some(m.distance), m.pan, m.tilt]
                .iter()
                .flatten()
                .any(|&k| tokens[k].contains(','));
        self.comma = Some(c);
        c
    }

    /// The distance, pan, tilt and intensity of a line (NaN for a column the scan lacks), or
    /// why one is no value.
    fn values(&self, tokens: &[Cow<'_, str>], comma: bool) -> Result<[f32; 4], TextError> {
        let f = self.format.as_ref().unwrap();
        let m = f.mapping;
        let mut vals = [f32::NAN; 4];
        for (slot, k) in [Some(m.distance), m.pan, m.tilt, m.intensity]
            .into_iter()
            .enumerate()
        {
            let Some(k) = k else { continue };
            vals[slot] = number(&tokens[k], comma).map_err(|e| match e {
                NumberError::NotANumber => TextError::NotANumber {
                    field: k + 1,
                    name: f.names[k].clone(),
                    value: tokens[k].to_string(),
                },
                NumberError::BeyondF32 => TextError::BeyondF32 {
                    field: k + 1,
                    name: f.names[k].clone(),
                    value: tokens[k].to_string(),
                },
            })?;
        }
        Ok(vals)
    }

    /// The error for a line that is a header other than the scan's, if it is one.
    fn other_header(&self, tokens: &[Cow<'_, str>]) -> Option<Fault> {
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
    use std::path::PathBuf;

    use crate::io::source::{BadLines, Chunk, InputOptions, SampleSource};
    use crate::io::text::{TextError, TextSource};

    /// The samples (distance, pan, tilt) and lines of `text` read with `opts`, and the source.
    fn read(text: &str, opts: &InputOptions) -> (Vec<[f32; 3]>, Vec<u64>, TextSource) {
        let input = crate::io::source::input(Box::new(std::io::Cursor::new(text.to_owned())));
        let mut source = TextSource::new(input, PathBuf::from("scan.csv"), opts).unwrap();
        let mut chunk = Chunk::default();
        let (mut samples, mut lines) = (Vec::new(), Vec::new());
        while source.read_chunk(&mut chunk, 2).unwrap() > 0 {
            samples.extend(chunk.samples.iter().map(|s| [s.distance, s.pan, s.tilt]));
            lines.extend(chunk.lines.as_ref().unwrap());
        }
        (samples, lines, source)
    }

    fn warn() -> InputOptions {
        InputOptions {
            bad_lines: BadLines::Warn,
            ..InputOptions::default()
        }
    }

    #[test]
    fn the_header_again_and_a_mangled_line_are_counted_and_lines_keep_their_numbers() {
        let text = "pan,tilt,distance\n0,0,1.5\npan,tilt,distance\n1,0,x\n2,0,2.5\n1,2\n";
        let (samples, lines, source) = read(text, &warn());
        assert_eq!(samples, [[1.5, 0.0, 0.0], [2.5, 2.0, 0.0]]);
        assert_eq!(lines, [2, 5]);
        let report = source.report();
        assert_eq!((report.repeated_headers, report.bad_lines), (1, 2));
        let first = &report.bad_line_examples[0];
        assert_eq!(first.content, "1,0,x");
        assert_eq!(
            first.reason, "field 3 ('distance') is 'x', not a number",
            "{first:?}"
        );
        assert!(report.bad_line_examples[1]
            .reason
            .contains("holds 2 field(s)"));
    }

    #[test]
    fn a_decimal_comma_shows_where_commas_do_not_separate_fields() {
        let (samples, ..) = read("pan;tilt;distance\n10,5;-2,25;1,5\n", &warn());
        assert_eq!(samples, [[1.5, 10.5, -2.25]]);
        let (samples, ..) = read("pan\ttilt\tdistance\n10.5\t-2.25\t1.5\n", &warn());
        assert_eq!(samples, [[1.5, 10.5, -2.25]]);
    }

    #[test]
    fn a_bad_line_fails_the_read_by_default_naming_its_line() {
        let input = crate::io::source::input(Box::new(std::io::Cursor::new(
            "pan,tilt,distance\n0,0,1\n0,0,1e39\n".to_owned(),
        )));
        let opts = InputOptions::default();
        let mut source = TextSource::new(input, PathBuf::from("scan.csv"), &opts).unwrap();
        let e = source.read_chunk(&mut Chunk::default(), 10).unwrap_err();
        assert!(
            matches!(&e, crate::Error::Text {
                path,
                line: 3,
                source: TextError::BeyondF32 { field: 3, value, .. },
            } if path.ends_with("scan.csv") && value == "1e39"),
            "{e:?}"
        );
    }
}
