//! LAS 1.4 point format 6 (the default) or LAS 1.2 point format 1 (for viewers that read only
//! 1.2), through the `las` crate. Coordinates are stored as integers at a 0.1 mm scale (±214 km
//! around the origin). Intensity is rounded and clamped to LAS's u16 (and the clamped ones
//! counted); the sample index goes into GPS time, the station into the point source id. LAS has
//! no place for NaN points, range, pan or tilt.

use std::io::{Seek, SeekFrom, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::io::output::{AtomicOutput, OutputWriter, Pending, Staged};
use crate::io::sink::{Batch, Field, LasVersion, OutputOptions, PointSink, SinkReport, WriteError};

/// The LAS coordinate scale, metres per integer step.
pub(crate) const SCALE: f64 = 1.0e-4;

/// A writer that goes quiet after the first failure or an abort. `las::Writer` closes itself
/// on drop and panics if that fails; after an error we drop it, so its closing writes must
/// succeed — into nothing, since the temporary file is removed anyway.
struct Quiet {
    inner: OutputWriter,
    dead: Arc<AtomicBool>,
}

impl Write for Quiet {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.dead.load(Ordering::Relaxed) {
            return Ok(buf.len());
        }
        self.inner
            .write(buf)
            .inspect_err(|_| self.dead.store(true, Ordering::Relaxed))
    }
    fn flush(&mut self) -> std::io::Result<()> {
        if self.dead.load(Ordering::Relaxed) {
            return Ok(());
        }
        self.inner
            .flush()
            .inspect_err(|_| self.dead.store(true, Ordering::Relaxed))
    }
}

impl Seek for Quiet {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        if self.dead.load(Ordering::Relaxed) {
            return Ok(0);
        }
        self.inner
            .seek(pos)
            .inspect_err(|_| self.dead.store(true, Ordering::Relaxed))
    }
}

/// Writes a LAS file.
pub(crate) struct LasSink {
    writer: Option<las::Writer<Quiet>>,
    dead: Arc<AtomicBool>,
    pending: Option<Pending>,
    dest: PathBuf,
    fields: Vec<Field>,
    count: u64,
    clamped: u64,
}

impl LasSink {
    /// A sink writing x, y, z and `fields` (intensity, index and station only) into `out`.
    pub(crate) fn new(
        out: AtomicOutput,
        opts: &OutputOptions,
        fields: Vec<Field>,
    ) -> Result<LasSink> {
        if let Some(f) = fields
            .iter()
            .find(|f| !matches!(f, Field::Intensity | Field::Index | Field::Station))
        {
            return Err(Error::write(
                out.shown(),
                WriteError::FieldNotHeld {
                    format: "LAS",
                    field: f.name(),
                    holds: "intensity, index and station",
                },
            ));
        }
        let (file, pending) = out.into_parts();
        let dest = pending.shown().to_owned();
        // Both formats hold intensity, GPS time and the point source id.
        let (version, format) = match opts.las_version.unwrap_or_default() {
            LasVersion::V1_2 => ((1, 2), 1),
            LasVersion::V1_4 => ((1, 4), 6),
        };
        let mut builder = las::Builder::from(version);
        builder.point_format = las::point::Format::new(format).expect("formats 1 and 6 exist");
        let t = las::Transform {
            scale: SCALE,
            offset: 0.0,
        };
        builder.transforms = las::Vector { x: t, y: t, z: t };
        builder.generating_software = "pantilt".into();
        let header = builder.into_header().map_err(|e| las_err(&dest, e))?;
        let dead = Arc::new(AtomicBool::new(false));
        let quiet = Quiet {
            inner: file,
            dead: dead.clone(),
        };
        let writer = las::Writer::new(quiet, header).map_err(|e| las_err(&dest, e))?;
        Ok(LasSink {
            writer: Some(writer),
            dead,
            pending: Some(pending),
            dest,
            fields,
            count: 0,
            clamped: 0,
        })
    }
}

fn las_err(dest: &std::path::Path, source: las::Error) -> Error {
    Error::write(dest, WriteError::Las(source))
}

impl PointSink for LasSink {
    fn path(&self) -> &std::path::Path {
        &self.dest
    }

    fn fields(&self) -> &[Field] {
        &self.fields
    }

    fn write(&mut self, batch: &Batch) -> Result<()> {
        let w = self.writer.as_mut().expect("not finished");
        let limit = i32::MAX as f64 * SCALE;
        for (i, p) in batch.points.iter().enumerate() {
            let (x, y, z) = (p.x as f64, p.y as f64, p.z as f64);
            if !(x.abs() < limit && y.abs() < limit && z.abs() < limit) {
                return Err(Error::write(
                    &self.dest,
                    WriteError::LasPoint {
                        point: [x, y, z],
                        limit,
                    },
                ));
            }
            let mut pt = las::Point {
                x,
                y,
                z,
                gps_time: Some(0.0),
                ..Default::default()
            };
            for f in &self.fields {
                match f {
                    Field::Intensity => {
                        let v = batch.intensity[i];
                        let held = v.round().clamp(0.0, 65535.0);
                        if held != v {
                            self.clamped += 1;
                        }
                        pt.intensity = held as u16;
                    }
                    Field::Index => pt.gps_time = Some(batch.index[i] as f64),
                    Field::Station => {
                        let station = batch.station[i];
                        pt.point_source_id = u16::try_from(station).map_err(|_| {
                            let e = WriteError::Overflow {
                                what: "station",
                                value: station as u64,
                                bits: 16,
                            };
                            Error::write(&self.dest, e)
                        })?
                    }
                    _ => unreachable!("checked in new"),
                }
            }
            w.write_point(pt).map_err(|e| las_err(&self.dest, e))?;
        }
        self.count += batch.points.len() as u64;
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<(SinkReport, Vec<Staged>)> {
        let w = self.writer.take().expect("not finished");
        let quiet = w.into_inner().map_err(|e| las_err(&self.dest, e))?;
        if self.dead.load(Ordering::Relaxed) {
            return Err(Error::io(
                &self.dest,
                std::io::Error::other("a write failed"),
            ));
        }
        let staged = self.pending.take().unwrap().finish(quiet.inner)?;
        let report = SinkReport {
            clamped_intensity: self.clamped,
            files: vec![(self.dest.clone(), self.count)],
            grid: None,
        };
        Ok((report, vec![staged]))
    }
}

impl Drop for LasSink {
    fn drop(&mut self) {
        // Not finished: silence the writer so its close on drop cannot fail; the temporary
        // file goes with `temp`.
        self.dead.store(true, Ordering::Relaxed);
    }
}
