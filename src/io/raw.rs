//! Raw binary records, little-endian, of a layout the user names: the `.bin` default is three
//! f32 `(distance, pan, tilt)`; rigs that send packed integers (a u16 distance in mm, i16 servo
//! steps) name their fields, and the rig's units and scales decode them.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use crate::error::{Error, Result};
use crate::io::{Chunk, Input, Packed, SampleSource};
use crate::kernel::RecordLayout;
use crate::sample::Sample;

/// What a field of a record is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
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
/// `pan`, `tilt`, `intensity` (or `strength`) and `skip`, and types `u8 i8 u16 i16 u32 i32 f32
/// f64`; or one of the presets `f32` (the default), `f64`, `f32i`, `f64i` (distance, pan, tilt
/// and, for `i`, intensity).
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// The fields, in record order.
    pub fields: Vec<(Role, Scalar)>,
    /// The layout as written.
    pub spec: String,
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

    /// Where the distance, pan and tilt lie, for the GPU to decode the records itself; `None`
    /// for the native f32 layout (its records are the samples already) and where one of the
    /// three is f64 (WGSL has no f64).
    pub fn record_layout(&self) -> Option<RecordLayout> {
        if self.is_native() {
            return None;
        }
        let mut l = RecordLayout {
            record_len: self.record_len() as u32,
            ..RecordLayout::default()
        };
        let mut at = 0;
        for &(role, ty) in &self.fields {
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
                Role::Intensity | Role::Skip => None,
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
    type Err = Error;

    fn from_str(spec: &str) -> Result<Layout> {
        let err = |message: String| Error::Layout {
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
                other => {
                    return Err(err(format!(
                        "unknown field name '{other}' (use distance, pan, tilt, intensity, skip)"
                    )))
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

/// Reads raw records chunk by chunk.
pub struct RawSource {
    input: Input,
    path: PathBuf,
    layout: Layout,
    bytes: Vec<u8>,
    records: u64,
}

impl RawSource {
    /// A reader of `layout` records from `input`, named `path` in messages.
    pub fn new(input: Input, path: PathBuf, layout: Layout) -> Self {
        RawSource {
            input,
            path,
            layout,
            bytes: Vec::new(),
            records: 0,
        }
    }

    /// Fills `buf` as far as the input allows; returns the bytes read.
    fn fill(&mut self, buf: &mut [u8]) -> Result<usize> {
        let mut filled = 0;
        while filled < buf.len() {
            match self.input.read(&mut buf[filled..]) {
                Ok(0) => break,
                Ok(n) => filled += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(Error::io(&self.path, e)),
            }
        }
        Ok(filled)
    }

    fn stray(&self, whole: usize, got: usize) -> Error {
        let len = self.layout.record_len();
        Error::StrayBytes {
            path: self.path.clone(),
            offset: (self.records + whole as u64) * len as u64,
            stray: got % len,
            record_len: len,
            records: self.records + whole as u64,
        }
    }
}

impl SampleSource for RawSource {
    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<usize> {
        let len = self.layout.record_len();
        if self.layout.is_native() {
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
            return Ok(whole);
        }
        chunk.clear();
        // The records stay with the chunk when the GPU can decode them (it then uploads them
        // instead of the samples); the buffer comes back with the recycled chunk.
        let gpu_layout = self.layout.record_layout();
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
        chunk.samples.reserve(whole);
        for rec in bytes[..whole * len].chunks_exact(len) {
            let mut s = Sample::default();
            let mut at = 0;
            for &(role, ty) in &self.layout.fields {
                let v = ty.read(&rec[at..]) as f32;
                at += ty.size();
                match role {
                    Role::Distance => s.distance = v,
                    Role::Pan => s.pan = v,
                    Role::Tilt => s.tilt = v,
                    Role::Intensity => intensity.as_mut().unwrap().push(v),
                    Role::Skip => {}
                }
            }
            chunk.samples.push(s);
        }
        chunk.intensity = intensity;
        match gpu_layout {
            Some(layout) => chunk.packed = Some(Packed { layout, bytes }),
            None => self.bytes = bytes,
        }
        self.records += whole as u64;
        Ok(whole)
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
}
