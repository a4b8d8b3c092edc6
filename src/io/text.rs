//! Text scans as microcontrollers print them: comma, semicolon, tab or space separated, with a
//! header row naming the columns (any order, other columns ignored) or, when there is none,
//! the names given in [`crate::InputOptions::columns`]; blank lines and `#` comments are
//! skipped. Line numbers in errors are 1-based and count every line, header included.

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use crate::error::{ColumnsError, Error, Result, TextError};
use crate::io::{Chunk, Input, SampleSource};
use crate::sample::Sample;

/// Column names by position (`pan,tilt,distance,...`), for text without a header. Names other
/// than the known ones (`distance`/`dist`/`range`/`d`, `pan`/`alpha`, `tilt`/`beta`,
/// `intensity`/`strength`) are columns to ignore.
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
}

enum Known {
    Distance,
    Pan,
    Tilt,
    Intensity,
}

fn known(name: &str) -> Option<Known> {
    // "Distance (cm)", "\"pan\"", "tilt[deg]": the word before any unit or quote.
    let word = name
        .trim()
        .trim_matches(|c| c == '"' || c == '\'')
        .split(['(', '['])
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    match word.as_str() {
        "distance" | "dist" | "range" | "d" => Some(Known::Distance),
        "pan" | "alpha" => Some(Known::Pan),
        "tilt" | "beta" => Some(Known::Tilt),
        "intensity" | "strength" => Some(Known::Intensity),
        _ => None,
    }
}

impl Mapping {
    fn from_names<S: AsRef<str>>(names: &[S]) -> std::result::Result<Mapping, ColumnsError> {
        let (mut d, mut p, mut t, mut i) = (None, None, None, None);
        for (k, name) in names.iter().enumerate() {
            let slot = match known(name.as_ref()) {
                Some(Known::Distance) => &mut d,
                Some(Known::Pan) => &mut p,
                Some(Known::Tilt) => &mut t,
                Some(Known::Intensity) => &mut i,
                None => continue,
            };
            if slot.is_some() {
                return Err(ColumnsError::Twice {
                    name: name.as_ref().to_owned(),
                });
            }
            *slot = Some(k);
        }
        let listed = || {
            names
                .iter()
                .map(|n| n.as_ref())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let need = |v: Option<usize>, missing: &'static str| {
            v.ok_or_else(|| ColumnsError::Missing {
                missing,
                columns: listed(),
            })
        };
        Ok(Mapping {
            distance: need(d, "distance")?,
            pan: need(p, "pan")?,
            tilt: need(t, "tilt")?,
            intensity: i,
        })
    }
}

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

    fn split<'a>(self, line: &'a str) -> Box<dyn Iterator<Item = &'a str> + 'a> {
        match self {
            Delimiter::Char(c) => Box::new(line.split(c).map(str::trim)),
            Delimiter::Whitespace => Box::new(line.split_whitespace()),
        }
    }
}

/// Reads a text scan line by line.
pub struct TextSource {
    input: Input,
    path: PathBuf,
    columns: Option<Columns>,
    /// Set by the first line with content.
    format: Option<(Delimiter, Mapping, Vec<String>)>,
    line: u64,
    buf: Vec<u8>,
    /// A data line read while looking for the header, still to be parsed.
    pending: bool,
}

impl TextSource {
    /// Opens the scan and reads up to its first line with content, which sets the delimiter
    /// and the columns.
    pub fn new(input: Input, path: PathBuf, columns: Option<Columns>) -> Result<Self> {
        let mut s = TextSource {
            input,
            path,
            columns,
            format: None,
            line: 0,
            buf: Vec::new(),
            pending: false,
        };
        while s.next_line()? {
            let buf = std::mem::take(&mut s.buf);
            if let Some(content) = s.content(&buf)? {
                let content = content.to_owned();
                s.pending = !s.start(&content)?;
                s.buf = buf;
                break;
            }
        }
        Ok(s)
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

    /// Reads the next line into `self.buf`; false at the end of the input.
    fn next_line(&mut self) -> Result<bool> {
        self.buf.clear();
        let n = self
            .input
            .read_until(b'\n', &mut self.buf)
            .map_err(|e| Error::io(&self.path, e))?;
        if n > 0 {
            self.line += 1;
        }
        Ok(n > 0)
    }

    /// Sets the delimiter and the columns from the first line with content. Returns whether
    /// that line was a header (and so holds no sample).
    fn start(&mut self, content: &str) -> Result<bool> {
        let delim = Delimiter::detect(content);
        let tokens: Vec<String> = delim.split(content).map(str::to_owned).collect();
        let is_header = tokens.iter().any(|t| t.parse::<f64>().is_err());
        let names = match (&self.columns, is_header) {
            (Some(c), _) => c.0.clone(),
            (None, true) => tokens,
            (None, false) => {
                return Err(self.error(TextError::NoHeader {
                    line: content.to_owned(),
                }))
            }
        };
        let mapping = Mapping::from_names(&names).map_err(|m| self.error(m.into()))?;
        self.format = Some((delim, mapping, names));
        Ok(is_header)
    }
}

impl SampleSource for TextSource {
    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<usize> {
        chunk.clear();
        let mut intensity: Option<Vec<f32>> = None;
        while chunk.samples.len() < max
            && (std::mem::take(&mut self.pending) || self.next_line()?)
        {
            let buf = std::mem::take(&mut self.buf);
            let Some(content) = self.content(&buf)? else {
                self.buf = buf;
                continue;
            };
            let Some((delim, m, names)) = self.format.as_ref() else {
                unreachable!("the first line with content sets the format")
            };
            let mut vals = [f32::NAN; 4];
            let mut seen = 0usize;
            for (k, tok) in delim.split(content).enumerate() {
                let slot = if k == m.distance {
                    0
                } else if k == m.pan {
                    1
                } else if k == m.tilt {
                    2
                } else if Some(k) == m.intensity {
                    3
                } else {
                    continue;
                };
                vals[slot] = tok.parse::<f32>().map_err(|_| {
                    self.error(TextError::NotANumber {
                        field: k + 1,
                        name: names.get(k).cloned().unwrap_or_else(|| "?".into()),
                        value: tok.to_owned(),
                    })
                })?;
                seen += 1;
            }
            let wanted = 3 + m.intensity.is_some() as usize;
            if seen < wanted {
                let count = delim.split(content).count();
                let last = [Some(m.distance), Some(m.pan), Some(m.tilt), m.intensity]
                    .into_iter()
                    .flatten()
                    .max()
                    .unwrap();
                return Err(self.error(TextError::TooFewFields {
                    count,
                    name: names[last].clone(),
                    field: last + 1,
                }));
            }
            chunk.samples.push(Sample::new(vals[0], vals[1], vals[2]));
            chunk.lines.get_or_insert_with(Vec::new).push(self.line);
            if m.intensity.is_some() {
                intensity.get_or_insert_with(Vec::new).push(vals[3]);
            }
            self.buf = buf;
        }
        if self.has_intensity() {
            chunk.intensity = Some(intensity.unwrap_or_default());
        }
        Ok(chunk.samples.len())
    }

    fn has_intensity(&self) -> bool {
        self.format
            .as_ref()
            .is_some_and(|f| f.1.intensity.is_some())
    }
    fn path(&self) -> &Path {
        &self.path
    }
    fn bytes_read(&self) -> u64 {
        self.input.get_ref().count
    }
}
