//! E57 (ASTM E2807), what terrestrial laser scanners and their software exchange, through the
//! `e57` crate: one scan (Data3D) per station, named after its input, with the station's pose
//! as its transform; its points in the station's own frame, right-handed as the standard
//! requires (`flu`: x forward, y left, z up), as `cartesianX/Y/Z` and as
//! `sphericalRange/Azimuth/Elevation` of the same point from the station's origin; the grid's
//! `rowIndex`/`columnIndex` where the scan is a raster (the range image's bins), `intensity`
//! with its limits where asked for, `timeStamp` where the input has a time column, and
//! `cartesianInvalidState` (2 for an invalid sample kept). No coordinate reference system: a site is
//! a local frame.
//!
//! An E57 scan's prototype (which fields it has, the raster's size, the intensity's limits)
//! comes before its points, and is known only once they are all read: each station's points go
//! to an anonymous temporary file beside the output (32 bytes a point), and the scans are
//! written from those at the end. Memory stays bounded at any input size.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use ::e57::{
    DateTime, E57Writer, Quaternion, Record, RecordDataType, RecordName, RecordValue, Transform,
    Translation,
};

use crate::error::{Error, Result};
use crate::io::output::{AtomicOutput, Staged};
use crate::io::sink::WriteError;
use crate::io::sink::{hold_fields, Batch, Field, PointSink, SinkReport, StationMeta};
use crate::range_image::{AngleGrid, Grid};
use crate::rig::Pose;

/// Bytes a point takes in a station's temporary file: x, y, z, pan, tilt, intensity (f32) and
/// time (f64).
const RECORD: usize = 32;

/// Unix time of the GPS epoch (1980-01-06), and the leap seconds GPS time is ahead of UTC
/// since 2017: E57's dates are GPS seconds.
const GPS_EPOCH_UNIX: f64 = 315_964_800.0;
const GPS_LEAP_SECONDS: f64 = 18.0;

/// Times from this many seconds on are taken as Unix time (after 2001-09-09): a clock time
/// without a date (seconds since midnight) or since boot is far smaller, and gives no
/// acquisition date.
const EPOCH_TIMES: f64 = 1.0e9;

/// One station's points, spilled.
struct Spill {
    meta: StationMeta,
    file: BufWriter<File>,
    points: u64,
    invalid: u64,
    angles: AngleGrid,
    intensity: Option<(f32, f32)>,
    time: Option<(f64, f64)>,
}

/// Writes an E57 file.
pub(crate) struct E57Sink {
    out: Option<AtomicOutput>,
    dest: PathBuf,
    folder: PathBuf,
    fields: Vec<Field>,
    stations: Vec<Spill>,
}

impl E57Sink {
    /// A sink writing each station's scan into `out`, with `fields` (intensity only: the
    /// spherical coordinates are range, azimuth and elevation already).
    pub(crate) fn new(out: AtomicOutput, fields: Vec<Field>) -> Result<E57Sink> {
        hold_fields(
            out.shown(),
            "E57",
            &fields,
            &[Field::Intensity],
            "intensity; its spherical coordinates are each point's range, azimuth and \
             elevation from the station",
        )?;
        Ok(E57Sink {
            dest: out.shown().to_owned(),
            folder: out.folder(),
            out: Some(out),
            fields,
            stations: Vec::new(),
        })
    }

    fn io(&self, e: std::io::Error) -> Error {
        Error::io(&self.dest, e)
    }

    fn e57(&self, e: ::e57::Error) -> Error {
        Error::write(&self.dest, WriteError::E57(e))
    }
}

impl PointSink for E57Sink {
    fn path(&self) -> &Path {
        &self.dest
    }

    fn fields(&self) -> &[Field] {
        &self.fields
    }

    fn fills(&self) -> Vec<Field> {
        fills(&self.fields)
    }

    fn wants_time(&self) -> bool {
        true
    }

    fn station_frame(&self) -> bool {
        true
    }

    fn begin_station(&mut self, meta: StationMeta) -> Result<()> {
        let file = tempfile::tempfile_in(&self.folder).map_err(|e| self.io(e))?;
        self.stations.push(Spill {
            meta,
            file: BufWriter::with_capacity(1 << 20, file),
            points: 0,
            invalid: 0,
            angles: AngleGrid::new(),
            intensity: None,
            time: None,
        });
        Ok(())
    }

    fn write(&mut self, batch: &Batch) -> Result<()> {
        if self.stations.is_empty() {
            self.begin_station(StationMeta {
                name: "scan".into(),
                pose: Pose::default(),
                sensor_model: None,
                sensor_serial: None,
            })?;
        }
        let dest = self.dest.clone();
        let s = self.stations.last_mut().expect("a station begun");
        let mut buf = Vec::with_capacity(batch.points.len() * RECORD);
        for (i, p) in batch.points.iter().enumerate() {
            let (pan, tilt) = (batch.pan[i], batch.tilt[i]);
            let intensity = batch.intensity.get(i).copied().unwrap_or(f32::NAN);
            let time = batch.time.get(i).copied().unwrap_or(f64::NAN);
            if p.x.is_nan() {
                s.invalid += 1;
            } else {
                s.angles
                    .add((pan as f64).to_degrees(), (tilt as f64).to_degrees());
                if intensity.is_finite() {
                    let (lo, hi) = s.intensity.get_or_insert((intensity, intensity));
                    (*lo, *hi) = (lo.min(intensity), hi.max(intensity));
                }
            }
            if time.is_finite() {
                let (lo, hi) = s.time.get_or_insert((time, time));
                (*lo, *hi) = (lo.min(time), hi.max(time));
            }
            for v in [p.x, p.y, p.z, pan, tilt, intensity] {
                buf.extend_from_slice(&v.to_le_bytes());
            }
            buf.extend_from_slice(&time.to_le_bytes());
        }
        s.file.write_all(&buf).map_err(|e| Error::io(&dest, e))?;
        s.points += batch.points.len() as u64;
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<(SinkReport, Vec<Staged>)> {
        let (writer, pending) = self.out.take().expect("not finished").into_parts();
        let file = writer
            .into_inner()
            .map_err(|e| Error::io(&self.dest, e.into_error()))?;
        let mut e57 = E57Writer::new(file, &guid()).map_err(|e| self.e57(e))?;
        let mut files = Vec::new();
        let stations = std::mem::take(&mut self.stations);
        // A station with no point here (a split output's value it never held) has no scan.
        for s in stations.into_iter().filter(|s| s.points > 0) {
            let points = s.points;
            files.push((self.dest.clone(), points));
            write_scan(&mut e57, s).map_err(|e| match e {
                Fault::Io(e) => self.io(e),
                Fault::E57(e) => self.e57(e),
            })?;
        }
        e57.finalize().map_err(|e| self.e57(e))?;
        drop(e57);
        let total = files.iter().map(|(_, n)| n).sum();
        let report = SinkReport {
            clamped_intensity: 0,
            files: vec![(self.dest.clone(), total)],
            grid: None,
        };
        Ok((report, vec![pending.closed()]))
    }
}

/// The fields an E57 output's batches need: those written, and each point's angles (its
/// bin in the scan's grid).
pub(crate) fn fills(fields: &[Field]) -> Vec<Field> {
    let mut f = fields.to_vec();
    f.extend([Field::Pan, Field::Tilt]);
    f
}

/// Why a scan could not be written.
enum Fault {
    Io(std::io::Error),
    E57(::e57::Error),
}

impl From<std::io::Error> for Fault {
    fn from(e: std::io::Error) -> Self {
        Fault::Io(e)
    }
}

impl From<::e57::Error> for Fault {
    fn from(e: ::e57::Error) -> Self {
        Fault::E57(e)
    }
}

/// Writes a station's scan from its spilled points.
fn write_scan<T: Read + Write + Seek>(
    e57: &mut E57Writer<T>,
    s: Spill,
) -> std::result::Result<(), Fault> {
    let Spill {
        meta,
        file,
        points,
        invalid,
        angles,
        intensity,
        time,
    } = s;
    // A raster: its grid's bins hold about one point each (a scattered scan's grid would be
    // mostly empty, or not a grid at all).
    let grid: Option<Grid> = angles
        .grid(None, None)
        .ok()
        .filter(|g| (g.width as u64) * (g.height as u64) <= 2 * (points - invalid).max(1));
    let layout = Layout {
        grid,
        intensity,
        time,
    };
    let mut pc = e57.add_pointcloud(&guid(), layout.prototype())?;
    pc.set_name(Some(meta.name.clone()));
    pc.set_description(Some(format!(
        "{}: converted by pantilt {}",
        meta.name,
        env!("CARGO_PKG_VERSION")
    )));
    pc.set_transform(Some(transform(&meta.pose)));
    pc.set_sensor_model(meta.sensor_model.clone());
    pc.set_sensor_serial(meta.sensor_serial.clone());
    if let Some((lo, hi)) = time.filter(|(lo, _)| *lo >= EPOCH_TIMES) {
        let gps = |t: f64| DateTime {
            gps_time: t - GPS_EPOCH_UNIX + GPS_LEAP_SECONDS,
            atomic_reference: false,
        };
        pc.set_acquisition_start(Some(gps(lo)));
        pc.set_acquisition_end(Some(gps(hi)));
    }
    let mut file = file.into_inner().map_err(|e| e.into_error())?;
    file.seek(SeekFrom::Start(0))?;
    let mut read = BufReader::with_capacity(1 << 20, file);
    let mut record = [0u8; RECORD];
    for _ in 0..points {
        read.read_exact(&mut record)?;
        pc.add_point(layout.values(&record))?;
    }
    pc.finalize()?;
    Ok(())
}

/// A scan's records: Cartesian and spherical coordinates with their invalid states, the
/// grid's row and column where it is a raster, and the intensity and time where the points
/// have them (with their ranges).
struct Layout {
    grid: Option<Grid>,
    intensity: Option<(f32, f32)>,
    time: Option<(f64, f64)>,
}

impl Layout {
    /// The E57 prototype of the records.
    fn prototype(&self) -> Vec<Record> {
        let mut prototype = vec![
            Record::CARTESIAN_X_F32,
            Record::CARTESIAN_Y_F32,
            Record::CARTESIAN_Z_F32,
            Record::SPHERICAL_RANGE_F32,
            Record::SPHERICAL_AZIMUTH_F32,
            Record::SPHERICAL_ELEVATION_F32,
        ];
        // Always there, valid points or not: libE57Format's readers (pye57's read_scan) ask for
        // it with the coordinates.
        prototype.push(Record::CARTESIAN_INVALID_STATE);
        prototype.push(Record::SPHERICAL_INVALID_STATE);
        if let Some(g) = &self.grid {
            prototype.push(Record {
                name: RecordName::RowIndex,
                data_type: RecordDataType::Integer {
                    min: 0,
                    max: g.height as i64 - 1,
                },
            });
            prototype.push(Record {
                name: RecordName::ColumnIndex,
                data_type: RecordDataType::Integer {
                    min: 0,
                    max: g.width as i64 - 1,
                },
            });
        }
        if let Some((lo, hi)) = self.intensity {
            prototype.push(Record {
                name: RecordName::Intensity,
                data_type: RecordDataType::Single {
                    min: Some(lo),
                    max: Some(hi),
                },
            });
        }
        if let Some((lo, hi)) = self.time {
            prototype.push(Record {
                name: RecordName::TimeStamp,
                data_type: RecordDataType::Double {
                    min: Some(lo),
                    max: Some(hi),
                },
            });
        }
        prototype
    }

    /// One spilled point's values in the prototype's order: an invalid sample (NaN
    /// coordinates) kept in its place with zero coordinates and the invalid state 2, its
    /// intensity and time at their ranges' low ends where it has none.
    fn values(&self, record: &[u8; RECORD]) -> Vec<RecordValue> {
        let f = |i: usize| f32::from_le_bytes(record[4 * i..4 * i + 4].try_into().unwrap());
        let (x, y, z, pan, tilt, v) = (f(0), f(1), f(2), f(3), f(4), f(5));
        let t = f64::from_le_bytes(record[24..32].try_into().unwrap());
        let valid = !x.is_nan();
        let mut values = Vec::with_capacity(12);
        if valid {
            let (x, y, z) = (x as f64, y as f64, z as f64);
            let range = (x * x + y * y + z * z).sqrt();
            let azimuth = y.atan2(x);
            let elevation = if range > 0.0 { (z / range).asin() } else { 0.0 };
            values.extend(
                [x, y, z, range, azimuth, elevation].map(|v| RecordValue::Single(v as f32)),
            );
        } else {
            values.extend([0.0f32; 6].map(RecordValue::Single));
        }
        // 0: a valid point; 2: none (an invalid sample kept in its place).
        let state = RecordValue::Integer(if valid { 0 } else { 2 });
        values.push(state.clone());
        values.push(state);
        if let Some(g) = &self.grid {
            let (col, row) = if valid {
                g.bin((pan as f64).to_degrees(), (tilt as f64).to_degrees())
            } else {
                (0, 0)
            };
            values.push(RecordValue::Integer(row as i64));
            values.push(RecordValue::Integer(col as i64));
        }
        if let Some((lo, _)) = self.intensity {
            values.push(RecordValue::Single(if v.is_finite() { v } else { lo }));
        }
        if let Some((lo, _)) = self.time {
            values.push(RecordValue::Double(if t.is_finite() { t } else { lo }));
        }
        values
    }
}

/// The scan's transform: the station's pose, which is in the seed's left-handed frame,
/// mirrored into the right-handed `flu` frame the points are in: `F·R·F` with
/// `F = diag(1, −1, 1)` (yaw and roll change sign), and the position's y negated.
fn transform(pose: &Pose) -> Transform {
    let f = glam::DMat3::from_diagonal(glam::DVec3::new(1.0, -1.0, 1.0));
    let q = glam::DQuat::from_mat3(&(f * pose.rotation() * f)).normalize();
    let [x, y, z] = pose.position;
    Transform {
        rotation: Quaternion {
            w: q.w,
            x: q.x,
            y: q.y,
            z: q.z,
        },
        translation: Translation { x, y: -y, z },
    }
}

/// A new GUID, in E57's braced form.
fn guid() -> String {
    uuid::Uuid::new_v4().braced().to_string()
}
