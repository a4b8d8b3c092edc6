//! Raw binary records, little-endian, of a layout the user names: the `.bin` default is three
//! f32 `(distance, pan, tilt)`; rigs that send packed integers (a u16 distance in mm, i16 servo
//! steps) name their fields, and the rig's units and scales decode them.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use crate::error::{Error, Result};
use crate::io::source::{
    BadLine, BadLines, Chunk, Input, InputOptions, KeyColumn, MappedSamples, Packed, ReadReport,
    SampleSource, BAD_LINE_EXAMPLES,
};
use crate::io::text::{normalize, Keys};
use crate::kernel::RecordLayout;
use crate::sample::{Place, Sample, SweepTracker};

/// What is wrong with raw records.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RawError {
    /// A file whose length is not a whole number of records.
    #[error(
        "{stray} stray byte(s) at byte {offset}: the file is not a whole number of \
         {record_len}-byte records ({records} whole records before them)"
    )]
    StrayBytes {
        /// Where the partial record starts.
        offset: u64,
        /// Its length.
        stray: usize,
        /// Bytes per record.
        record_len: usize,
        /// Whole records before it.
        records: u64,
    },
    /// A finite value (an f64 field) beyond f32's range, which pantilt cannot use: the record
    /// is bad, as a text line with such a number is.
    #[error("byte {offset}: field '{field}' is {value:e}, beyond the range of a 32-bit float")]
    BeyondF32 {
        /// The record's first byte.
        offset: u64,
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
}

/// A raw record layout that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("layout '{spec}': {message}")]
pub struct LayoutError {
    /// The layout as written.
    pub spec: String,
    /// What is wrong with it.
    pub message: String,
}

/// What a field of a record is.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) enum Role {
    /// The distance.
    Distance,
    /// The pan angle.
    Pan,
    /// The tilt angle.
    Tilt,
    /// The intensity (or strength) value.
    Intensity,
    /// Bytes to skip (padding, a checksum, a field pantilt does not use).
    Skip,
    /// A field with a name of its own (a run id, a timestamp), to select and split by.
    Named(String),
}

/// A little-endian scalar type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum Scalar {
    U8,
    I8,
    U16,
    I16,
    U32,
    I32,
    F32,
    F64,
}

impl Scalar {
    /// Every type.
    pub const ALL: [Scalar; 8] = [
        Scalar::U8,
        Scalar::I8,
        Scalar::U16,
        Scalar::I16,
        Scalar::U32,
        Scalar::I32,
        Scalar::F32,
        Scalar::F64,
    ];

    /// Bytes.
    pub fn size(self) -> usize {
        match self {
            Scalar::U8 | Scalar::I8 => 1,
            Scalar::U16 | Scalar::I16 => 2,
            Scalar::U32 | Scalar::I32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    /// The type's name in layouts.
    pub fn name(self) -> &'static str {
        match self {
            Scalar::U8 => "u8",
            Scalar::I8 => "i8",
            Scalar::U16 => "u16",
            Scalar::I16 => "i16",
            Scalar::U32 => "u32",
            Scalar::I32 => "i32",
            Scalar::F32 => "f32",
            Scalar::F64 => "f64",
        }
    }

    #[inline]
    fn read(self, b: &[u8]) -> f64 {
        match self {
            Scalar::U8 => b[0] as f64,
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U32 => u32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Scalar::I32 => i32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Scalar::F32 => f32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Scalar::F64 => f64::from_le_bytes(b[..8].try_into().unwrap()),
        }
    }
}

/// A record layout: its fields in order. Written as `name:type,...`, with names `distance`,
/// `pan`, `tilt`, `intensity` (or `strength`), `skip`, or any other name for a field to select
/// or split by (`run:u16`), and types `u8 i8 u16 i16 u32 i32 f32 f64`; or one of the presets
/// `f32` (the default), `f64`, `f32i`, `f64i` (distance, pan, tilt and, for `i`, intensity).
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// The fields, in record order.
    pub(crate) fields: Vec<(Role, Scalar)>,
    /// The layout as written.
    pub(crate) spec: String,
}

impl std::fmt::Display for Layout {
    /// The layout as written (what [`Layout::from_str`](std::str::FromStr) reads back).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.spec)
    }
}

impl Default for Layout {
    fn default() -> Self {
        "f32".parse().unwrap()
    }
}

impl Layout {
    /// Bytes per record.
    pub fn record_len(&self) -> usize {
        self.fields.iter().map(|(_, t)| t.size()).sum()
    }

    /// Whether records are exactly [`Sample`]'s bytes, so they can be read with no decoding.
    fn is_native(&self) -> bool {
        self.fields
            == [
                (Role::Distance, Scalar::F32),
                (Role::Pan, Scalar::F32),
                (Role::Tilt, Scalar::F32),
            ]
    }

    fn has_intensity(&self) -> bool {
        self.fields.iter().any(|(r, _)| *r == Role::Intensity)
    }

    /// Whether a field is f64 (whose values may lie beyond f32).
    fn has_f64(&self) -> bool {
        self.fields.iter().any(|(_, t)| *t == Scalar::F64)
    }

    /// The byte offset and type of the field named `name`.
    fn named(&self, name: &str) -> Option<(usize, Scalar)> {
        let mut at = 0;
        for (role, ty) in &self.fields {
            let this = match role {
                Role::Named(n) => n.eq_ignore_ascii_case(name),
                Role::Distance => name.eq_ignore_ascii_case("distance"),
                Role::Pan => name.eq_ignore_ascii_case("pan"),
                Role::Tilt => name.eq_ignore_ascii_case("tilt"),
                Role::Intensity => name.eq_ignore_ascii_case("intensity"),
                Role::Skip => false,
            };
            if this {
                return Some((at, *ty));
            }
            at += ty.size();
        }
        None
    }

    /// The fields' names.
    fn names(&self) -> Vec<String> {
        self.fields
            .iter()
            .map(|(role, ty)| {
                let name = match role {
                    Role::Distance => "distance",
                    Role::Pan => "pan",
                    Role::Tilt => "tilt",
                    Role::Intensity => "intensity",
                    Role::Skip => "skip",
                    Role::Named(n) => n,
                };
                format!("{name}:{}", ty.name())
            })
            .collect()
    }

    /// The layout as written.
    pub fn as_str(&self) -> &str {
        &self.spec
    }

    /// Where the distance, pan and tilt lie, for the GPU to decode the records itself; `None`
    /// for the native f32 layout (its records are the samples already) and where one of the
    /// three is f64 (WGSL has no f64).
    pub(crate) fn record_layout(&self) -> Option<RecordLayout> {
        if self.is_native() {
            return None;
        }
        let mut l = RecordLayout {
            record_len: self.record_len() as u32,
            ..RecordLayout::default()
        };
        let mut at = 0;
        for &(ref role, ty) in &self.fields {
            // The shader's kind number is the type's place in `RecordLayout::KINDS`; f64 has
            // none (WGSL has no f64).
            let kind = RecordLayout::KINDS
                .iter()
                .position(|&k| k == ty.name())
                .map_or(u32::MAX, |k| k as u32);
            let slot = match role {
                Role::Distance => Some((&mut l.distance_at, &mut l.distance_kind)),
                Role::Pan => Some((&mut l.pan_at, &mut l.pan_kind)),
                Role::Tilt => Some((&mut l.tilt_at, &mut l.tilt_kind)),
                Role::Intensity | Role::Skip | Role::Named(_) => None,
            };
            if let Some((field_at, field_kind)) = slot {
                if kind == u32::MAX {
                    return None;
                }
                (*field_at, *field_kind) = (at as u32, kind);
            }
            at += ty.size();
        }
        Some(l)
    }
}

impl FromStr for Layout {
    type Err = LayoutError;

    fn from_str(spec: &str) -> std::result::Result<Layout, LayoutError> {
        let err = |message: String| LayoutError {
            spec: spec.to_owned(),
            message,
        };
        let expanded = match spec.trim() {
            "f32" => "distance:f32,pan:f32,tilt:f32",
            "f64" => "distance:f64,pan:f64,tilt:f64",
            "f32i" => "distance:f32,pan:f32,tilt:f32,intensity:f32",
            "f64i" => "distance:f64,pan:f64,tilt:f64,intensity:f64",
            other => other,
        };
        let mut fields = Vec::new();
        for part in expanded.split(',') {
            let (name, ty) = part
                .trim()
                .split_once(':')
                .ok_or_else(|| err(format!("field '{part}' is not name:type")))?;
            let role = match name.trim().to_ascii_lowercase().as_str() {
                "distance" | "d" | "range" => Role::Distance,
                "pan" => Role::Pan,
                "tilt" => Role::Tilt,
                "intensity" | "strength" => Role::Intensity,
                "skip" | "_" => Role::Skip,
                _ => {
                    let name = name.trim();
                    let word = name
                        .chars()
                        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
                    if name.is_empty() || !word {
                        return Err(err(format!(
                            "field name '{name}' is not a word (letters, digits, _ and -)"
                        )));
                    }
                    Role::Named(name.to_owned())
                }
            };
            let ty = ty.trim().to_ascii_lowercase();
            let Some(scalar) = Scalar::ALL.into_iter().find(|s| s.name() == ty) else {
                return Err(err(format!(
                    "unknown type '{ty}' (use u8 i8 u16 i16 u32 i32 f32 f64)"
                )));
            };
            if role != Role::Skip && fields.iter().any(|(r, _)| *r == role) {
                return Err(err(format!("field '{}' appears twice", name.trim())));
            }
            fields.push((role, scalar));
        }
        for need in [Role::Distance, Role::Pan, Role::Tilt] {
            if !fields.iter().any(|(r, _)| *r == need) {
                return Err(err(format!("no {need:?} field").to_lowercase()));
            }
        }
        Ok(Layout {
            fields,
            spec: spec.to_owned(),
        })
    }
}

impl Role {
    /// The name of a field the transform uses (the distance, the angles, the intensity).
    fn name(&self) -> Option<&'static str> {
        match self {
            Role::Distance => Some("distance"),
            Role::Pan => Some("pan"),
            Role::Tilt => Some("tilt"),
            Role::Intensity => Some("intensity"),
            Role::Skip | Role::Named(_) => None,
        }
    }
}

/// Reads raw records chunk by chunk.
pub(crate) struct RawSource {
    input: Input,
    path: PathBuf,
    layout: Layout,
    bytes: Vec<u8>,
    records: u64,
    /// Each filter's field (offset, type) and the value it wants.
    filters: Vec<(usize, Scalar, String)>,
    /// The key field's offset, type and name.
    key: Option<(usize, Scalar, String)>,
    keys: Keys,
    report: ReadReport,
    bad_lines: BadLines,
    /// Follows the servos' sweeps over every record (filtered ones too), when asked for.
    sweeps: Option<SweepTracker>,
}

impl RawSource {
    /// A reader of the records `opts.layout` describes (the default layout when it names
    /// none) from `input`, named `path` in messages.
    pub(crate) fn new(input: Input, path: PathBuf, opts: &InputOptions) -> Result<Self> {
        let layout = opts.layout.clone().unwrap_or_default();
        let field = |name: &str| {
            layout.named(name).ok_or_else(|| {
                Error::Layout(LayoutError {
                    spec: layout.spec.clone(),
                    message: format!(
                        "no field '{name}' to select or split by (fields: {})",
                        layout.names().join(",")
                    ),
                })
            })
        };
        let filters = opts
            .filters
            .iter()
            .map(|f| {
                let (at, ty) = field(&f.column)?;
                Ok((at, ty, f.normalized()))
            })
            .collect::<Result<Vec<_>>>()?;
        let key = match &opts.key_column {
            KeyColumn::Named(name) => {
                let (at, ty) = field(name)?;
                Some((at, ty, name.trim().to_owned()))
            }
            KeyColumn::RunLike => layout.fields.iter().find_map(|(role, _)| match role {
                Role::Named(n) => {
                    let (at, ty) = layout.named(n)?;
                    Some((at, ty, n.clone()))
                }
                _ => None,
            }),
            KeyColumn::None => None,
        };
        Ok(RawSource {
            input,
            path,
            layout,
            bytes: Vec::new(),
            records: 0,
            filters,
            key,
            keys: Keys::default(),
            report: ReadReport::default(),
            bad_lines: opts.bad_lines,
            sweeps: opts.sweeps.then(SweepTracker::default),
        })
    }

    /// Fills `buf` as far as the input allows; returns the bytes read.
    fn fill(&mut self, buf: &mut [u8]) -> Result<usize> {
        let mut filled = 0;
        while filled < buf.len() {
            match self.input.read(&mut buf[filled..]) {
                Ok(0) => break,
                Ok(n) => filled += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                // A live input's pause ([`crate::capture`]): the whole records so far go out
                // as a chunk; within a record, or before any, the read waits on.
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    if filled > 0 && filled % self.layout.record_len() == 0 {
                        break;
                    }
                }
                Err(e) => return Err(Error::io(&self.path, e)),
            }
        }
        Ok(filled)
    }

    fn stray(&self, whole: usize, got: usize) -> Error {
        let len = self.layout.record_len();
        Error::Raw {
            path: self.path.clone(),
            source: RawError::StrayBytes {
                offset: (self.records + whole as u64) * len as u64,
                stray: got % len,
                record_len: len,
                records: self.records + whole as u64,
            },
        }
    }

    /// A record with a value beyond f32: an error, or counted and skipped (as the bad-line
    /// policy says).
    fn bad_record(&mut self, source: RawError) -> Result<()> {
        if self.bad_lines == BadLines::Fail {
            return Err(Error::Raw {
                path: self.path.clone(),
                source,
            });
        }
        self.report.bad_lines += 1;
        let RawError::BeyondF32 { offset, .. } = source else {
            unreachable!("only values are bad records")
        };
        let bad = BadLine {
            path: self.path.clone(),
            place: Place::Byte(offset),
            content: String::new(),
            reason: source.to_string(),
        };
        if self.report.bad_line_examples.len() < BAD_LINE_EXAMPLES {
            self.report.bad_line_examples.push(bad.clone());
        }
        self.report.last_bad_line = Some(bad);
        Ok(())
    }

    /// Up to `max` records into `chunk`: the samples kept, and the records read.
    fn read_records(&mut self, chunk: &mut Chunk, max: usize) -> Result<(usize, usize)> {
        let len = self.layout.record_len();
        let plain = self.filters.is_empty() && self.key.is_none();
        if self.layout.is_native() && plain {
            // The bytes of the file are the samples: read straight into them (a recycled
            // chunk already has the length, so nothing is zeroed).
            chunk.intensity = None;
            chunk.samples.resize(max, Sample::default());
            let got = self.fill(bytemuck::cast_slice_mut(&mut chunk.samples[..]))?;
            let whole = got / len;
            if got % len != 0 {
                return Err(self.stray(whole, got));
            }
            chunk.samples.truncate(whole);
            self.records += whole as u64;
            chunk.sweeps = self.sweeps.as_mut().map(|tracker| {
                let mut sweeps = chunk.sweeps.take().unwrap_or_default();
                sweeps.clear();
                sweeps.extend(chunk.samples.iter().map(|s| tracker.next(s.pan, s.tilt)));
                sweeps
            });
            return Ok((whole, whole));
        }
        chunk.clear();
        // The records stay with the chunk when the GPU can decode them (it then uploads them
        // instead of the samples), and when every record is a sample; the buffer comes back
        // with the recycled chunk.
        let gpu_layout = self
            .layout
            .record_layout()
            .filter(|_| self.filters.is_empty());
        let mut bytes = match chunk.packed.take() {
            Some(p) => p.bytes,
            None => std::mem::take(&mut self.bytes),
        };
        bytes.resize(max * len, 0);
        let got = self.fill(&mut bytes)?;
        let whole = got / len;
        if got % len != 0 {
            return Err(self.stray(whole, got));
        }
        let mut intensity = self.layout.has_intensity().then(Vec::new);
        let mut keys = self.key.is_some().then(Vec::new);
        // Each sample's record, where some records may give no sample (filters, bad records).
        let mut records = (!self.filters.is_empty() || self.layout.has_f64()).then(Vec::new);
        let mut sweeps = self.sweeps.is_some().then(|| {
            let mut v = chunk.sweeps.take().unwrap_or_default();
            v.clear();
            v
        });
        chunk.samples.reserve(whole);
        for (r, rec) in bytes[..whole * len].chunks_exact(len).enumerate() {
            let value = |at: usize, ty: Scalar| normalize(&ty.read(&rec[at..]).to_string());
            let mut s = Sample::default();
            let mut at = 0;
            let mut beyond = None;
            let mut i = f32::NAN;
            for &(ref role, ty) in &self.layout.fields {
                let wide = ty.read(&rec[at..]);
                if wide.is_finite() && wide.abs() > f32::MAX as f64 && beyond.is_none() {
                    beyond = role.name().map(|field| (field, wide));
                }
                let v = wide as f32;
                at += ty.size();
                match role {
                    Role::Distance => s.distance = v,
                    Role::Pan => s.pan = v,
                    Role::Tilt => s.tilt = v,
                    Role::Intensity => i = v,
                    Role::Skip | Role::Named(_) => {}
                }
            }
            if let Some((field, value)) = beyond {
                let offset = (self.records + r as u64) * len as u64;
                self.bad_record(RawError::BeyondF32 {
                    offset,
                    field,
                    value,
                })?;
                continue;
            }
            // Every record moves the servos, the ones the filters leave out too.
            let sweep = self.sweeps.as_mut().map(|t| t.next(s.pan, s.tilt));
            if !self
                .filters
                .iter()
                .all(|(at, ty, want)| value(*at, *ty) == *want)
            {
                self.report.unselected += 1;
                continue;
            }
            if let (Some(sweeps), Some(sweep)) = (&mut sweeps, sweep) {
                sweeps.push(sweep);
            }
            if let Some(intensity) = &mut intensity {
                intensity.push(i);
            }
            chunk.samples.push(s);
            if let (Some(keys), Some((at, ty, _))) = (&mut keys, &self.key) {
                keys.push(self.keys.get(value(*at, *ty)));
            }
            if let Some(records) = &mut records {
                records.push(self.records + r as u64);
            }
        }
        chunk.intensity = intensity;
        chunk.keys = keys;
        chunk.records = records;
        chunk.sweeps = sweeps;
        match gpu_layout {
            Some(layout) => chunk.packed = Some(Packed { layout, bytes }),
            None => self.bytes = bytes,
        }
        self.records += whole as u64;
        Ok((chunk.samples.len(), whole))
    }
}

impl SampleSource for RawSource {
    fn track_sweeps(&mut self) {
        self.sweeps.get_or_insert_with(SweepTracker::default);
    }
    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<usize> {
        // Filters may leave out every record read: read on, so that 0 means the end.
        loop {
            let (samples, records) = self.read_records(chunk, max)?;
            if samples > 0 || records == 0 {
                return Ok(samples);
            }
        }
    }

    fn has_intensity(&self) -> bool {
        self.layout.has_intensity()
    }
    fn path(&self) -> &Path {
        &self.path
    }
    fn bytes_read(&self) -> u64 {
        self.input.get_ref().count
    }
    fn record_len(&self) -> Option<usize> {
        Some(self.layout.record_len())
    }
    fn columns(&self) -> Vec<String> {
        self.layout.names()
    }
    fn key_column(&self) -> Option<String> {
        self.key.as_ref().map(|k| k.2.clone())
    }
    fn report(&self) -> ReadReport {
        self.report.clone()
    }
    fn mapped(&mut self) -> Result<Option<MappedSamples>> {
        let plain = self.filters.is_empty() && self.key.is_none();
        if !self.layout.is_native() || !plain || self.records > 0 || self.path == Path::new("-") {
            return Ok(None);
        }
        let Ok(file) = std::fs::File::open(&self.path) else {
            return Ok(None);
        };
        let len = match file.metadata() {
            Ok(m) if m.is_file() && m.len() >= MAP_MIN => m.len() as usize,
            _ => return Ok(None),
        };
        let record = self.layout.record_len();
        if len % record != 0 {
            return Err(self.stray(len / record, len));
        }
        match MappedSamples::new(&file) {
            Ok(map) if map.samples().len() == len / record => {
                self.records = (len / record) as u64;
                Ok(Some(map))
            }
            // A file that cannot be mapped, or that changed meanwhile: read it instead.
            _ => Ok(None),
        }
    }
}

/// Files from this size are mapped rather than read, where a job allows it: below it, the
/// copy costs less than setting up the map.
const MAP_MIN: u64 = 16 << 20;
