//! Site files: the stations of a site, each its scan, its rig file, the options that read it
//! and its pose in the site frame, as `pantilt register` writes them and `convert --site`
//! reads them. The site's pose replaces the rig file's `[pose]` (it is never applied twice).
//!
//! ```toml
//! [[station]]
//! scan = "north.csv"          # relative to the site file's folder where it can be
//! rig = "rig.toml"
//! bytes = 1843210             # the scan as registered: a changed scan is refused
//! crc32 = "9a3c01fe"         # (both optional: a site file written by hand may leave them out)
//! on_bad_line = "warn"        # and format, layout, columns, column, delimiter, decimal, where,
//!                              # schedule (as --schedule takes it), scan_topic, joint
//!
//! [station.pose]
//! position = [2.1385, -0.4123, 0.0021] # sigma [0.0004, 0.0005, 0.0003] m
//! yaw = 91.2734                        # sigma 0.0061°
//! pitch = 0.0
//! roll = 0.0
//! ```

use std::io::Read;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::cancel::Cancel;
use crate::convert::Station;
use crate::error::{Error, Result};
use crate::io::small_file::{read_small, SmallFileError, SMALL_FILE_LIMIT};
use crate::io::source::{BadLines, Filter, InputFormat, InputOptions};
use crate::io::text::ColumnName;
use crate::register::{PoseSigma, Registration};
use crate::rig::{Pose, Rig, RigError};
use crate::schedule::Schedule;
use crate::values::parse_text_char;

/// What is wrong with a site file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SiteError {
    /// It cannot be read.
    #[error(transparent)]
    Read(SmallFileError),
    /// It is not a site file (TOML syntax, an unknown key, a value of the wrong type).
    #[error("{0}")]
    Syntax(String),
    /// It names no station.
    #[error("it names no [[station]]")]
    NoStations,
    /// A station's value that cannot be used.
    #[error("station {station}: {key}: {message}")]
    Value {
        /// The station, 0-based.
        station: usize,
        /// The key.
        key: &'static str,
        /// Why.
        message: String,
    },
    /// A station's scan that is missing.
    #[error("station {station}: the scan '{}' cannot be read: {problem}", scan.display())]
    ScanMissing {
        /// The station.
        station: usize,
        /// The scan.
        scan: PathBuf,
        /// What the system said (in the message, not a cause that would print twice).
        problem: std::io::Error,
    },
    /// A station's scan that is not the one registered.
    #[error(
        "station {station}: the scan '{}' changed since it was registered ({what}): register \
         it again",
        scan.display()
    )]
    ScanChanged {
        /// The station.
        station: usize,
        /// The scan.
        scan: PathBuf,
        /// Its size or checksum, then and now.
        what: String,
    },
    /// A station's pose that cannot be used (NaN, infinite, beyond f32), checked as a rig's.
    #[error("station {station}: {problem}")]
    Pose {
        /// The station.
        station: usize,
        /// What is wrong with the pose (in the message, not a cause that would print twice).
        problem: RigError,
    },
    /// A scan that two stations name.
    #[error("station {station}: the scan '{}' is station {first}'s already", scan.display())]
    ScanTwice {
        /// The first station that names it.
        first: usize,
        /// The station that names it again.
        station: usize,
        /// The scan.
        scan: PathBuf,
    },
    /// A station's rig file that cannot be used.
    #[error("station {station}: {source}")]
    Rig {
        /// The station.
        station: usize,
        /// Why.
        source: Box<Error>,
    },
}

/// A station of a site.
#[derive(Clone, Debug)]
pub struct SiteStation {
    /// The scan (resolved against the site file's folder when read from one).
    pub scan: PathBuf,
    /// Its rig file, if any.
    pub rig: Option<PathBuf>,
    /// How to read the scan.
    pub input: InputOptions,
    /// Its pose in the site frame.
    pub pose: Pose,
    /// Its pose's one-sigma uncertainties, where a registration gave them.
    pub sigma: Option<PoseSigma>,
    /// The scan's size and CRC-32 when it was registered.
    pub bytes: u64,
    /// The scan's CRC-32 (IEEE).
    pub crc32: u32,
}

/// The stations of a site, in order (station 0's world frame is the site frame).
#[derive(Clone, Debug)]
pub struct Site {
    /// The stations.
    pub stations: Vec<SiteStation>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileToml {
    #[serde(default)]
    station: Vec<StationToml>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StationToml {
    scan: PathBuf,
    rig: Option<PathBuf>,
    /// Optional: a site file written by hand may leave the scan unchecked.
    bytes: Option<u64>,
    crc32: Option<String>,
    format: Option<String>,
    layout: Option<String>,
    columns: Option<String>,
    /// The `--column ROLE=NAME` choices.
    #[serde(default)]
    column: Vec<String>,
    delimiter: Option<String>,
    decimal: Option<String>,
    on_bad_line: Option<String>,
    #[serde(rename = "where", default)]
    filters: Vec<String>,
    schedule: Option<String>,
    scan_topic: Option<String>,
    joint: Option<String>,
    pose: Pose,
}

/// A scan's size and CRC-32; a scan that is not a regular file (a device, a pipe: `/dev/zero`
/// would be read for ever) has neither.
pub(crate) fn fingerprint(path: &Path) -> std::io::Result<(u64, u32)> {
    let mut f = std::fs::File::open(path)?;
    if !f.metadata()?.is_file() {
        return Err(std::io::Error::other(
            "it is not a regular file (a site file checks its scans by size and CRC-32)",
        ));
    }
    let mut h = crc32fast::Hasher::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut bytes = 0u64;
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        bytes += n as u64;
        h.update(&buf[..n]);
    }
    Ok((bytes, h.finalize()))
}

impl Site {
    /// The site of `scans` (each with its rig file and read options) placed by `reg`.
    pub fn from_registration(
        scans: &[(PathBuf, Option<PathBuf>, InputOptions)],
        reg: &Registration,
    ) -> Result<Site> {
        let stations = scans
            .iter()
            .zip(&reg.stations)
            .map(|((scan, rig, input), placed)| {
                let (bytes, crc32) = fingerprint(scan).map_err(|e| Error::io(scan, e))?;
                Ok(SiteStation {
                    scan: scan.clone(),
                    rig: rig.clone(),
                    input: input.clone(),
                    pose: placed.pose,
                    sigma: Some(placed.sigma),
                    bytes,
                    crc32,
                })
            })
            .collect::<Result<_>>()?;
        Ok(Site { stations })
    }

    /// The site of `known` (its stations kept as they are, sigmas and all) and the `new`
    /// scans (each with its rig file and read options) that `reg` placed after them, as
    /// [`crate::register_adding`] gives it.
    pub fn adding(
        known: Option<&Site>,
        new: &[(PathBuf, Option<PathBuf>, InputOptions)],
        reg: &Registration,
    ) -> Result<Site> {
        let kept = known.map_or(&[][..], |s| &s.stations[..]);
        let scans: Vec<_> = kept
            .iter()
            .map(|s| (s.scan.clone(), s.rig.clone(), s.input.clone()))
            .chain(new.iter().cloned())
            .collect();
        let mut site = Site::from_registration(&scans, reg)?;
        // The known stations are not fitted again: their sigmas are the site's.
        for (s, was) in site.stations.iter_mut().zip(kept) {
            s.sigma = was.sigma;
        }
        Ok(site)
    }

    /// The files the site names beside its scans (its rig files): no output may be one.
    pub fn rig_files(&self) -> impl Iterator<Item = &PathBuf> {
        self.stations.iter().filter_map(|s| s.rig.as_ref())
    }

    /// Reads and checks the site file at `path`: its keys, that every scan is there and is
    /// the one registered.
    pub fn load(path: &Path, cancel: &Cancel) -> Result<Site> {
        let err = |source| Error::SiteFile {
            path: path.to_owned(),
            source,
        };
        let text =
            read_small(path, SMALL_FILE_LIMIT, "site file", cancel).map_err(|e| match e {
                SmallFileError::Interrupted => Error::Interrupted,
                e => err(SiteError::Read(e)),
            })?;
        let file: FileToml =
            toml::from_str(&text).map_err(|e| err(SiteError::Syntax(e.to_string())))?;
        if file.station.is_empty() {
            return Err(err(SiteError::NoStations));
        }
        let folder = path.parent().unwrap_or(Path::new(""));
        let stations = file
            .station
            .into_iter()
            .enumerate()
            .map(|(k, s)| station(k, s, folder).map_err(err))
            .collect::<Result<_>>()?;
        let site = Site { stations };
        site.check().map_err(err)?;
        Ok(site)
    }

    /// What every site file holds, on reading and before writing: each pose usable (finite,
    /// within f32, as a rig's `[pose]`), no scan named twice (by the file it is, however named).
    fn check(&self) -> std::result::Result<(), SiteError> {
        let mut seen = std::collections::HashMap::new();
        for (k, s) in self.stations.iter().enumerate() {
            s.pose.check().map_err(|problem| SiteError::Pose {
                station: k,
                problem,
            })?;
            let file = std::fs::canonicalize(&s.scan).unwrap_or_else(|_| absolute(&s.scan));
            if let Some(&first) = seen.get(&file) {
                return Err(SiteError::ScanTwice {
                    first,
                    station: k,
                    scan: s.scan.clone(),
                });
            }
            seen.insert(file, k);
        }
        Ok(())
    }

    /// The stations to convert: each scan with its rig (read now) whose `[pose]` is the
    /// site's, and its read options.
    pub fn stations(&self, cancel: &Cancel) -> Result<Vec<Station>> {
        self.stations
            .iter()
            .map(|s| {
                let rig = match &s.rig {
                    Some(p) => Rig::load_with(p, cancel)?,
                    None => Rig::default(),
                };
                Ok(Station {
                    path: s.scan.clone(),
                    rig: Rig {
                        pose: s.pose,
                        ..rig
                    },
                    input: Some(s.input.clone()),
                })
            })
            .collect()
    }

    /// The site file's text, for a file at `path` (scans and rigs relative to its folder); a
    /// site that no site file may hold (a pose that is not finite, a scan twice) is an error
    /// that names `path`.
    pub fn to_toml(&self, path: &Path) -> Result<String> {
        self.check().map_err(|source| Error::SiteFile {
            path: path.to_owned(),
            source,
        })?;
        let folder = absolute(path.parent().unwrap_or(Path::new("")));
        let rel = |p: &Path| -> String {
            let p = absolute(p);
            let r = pathdiff::diff_paths(&p, &folder).unwrap_or(p);
            toml_string(&r.to_string_lossy())
        };
        let mut out = format!(
            "# pantilt site: {} stations; each pose (position in metres, angles in degrees) is the\n\
             # station's in the site frame (station 0's world frame) and replaces its rig's [pose].\n",
            self.stations.len()
        );
        for (k, s) in self.stations.iter().enumerate() {
            out += &format!("\n# station {k}\n[[station]]\nscan = {}\n", rel(&s.scan));
            if let Some(r) = &s.rig {
                out += &format!("rig = {}\n", rel(r));
            }
            out += &format!("bytes = {}\ncrc32 = \"{:08x}\"\n", s.bytes, s.crc32);
            let i = &s.input;
            if let Some(f) = i.format {
                out += &format!("format = \"{}\"\n", f.name());
            }
            if let Some(l) = &i.layout {
                out += &format!("layout = {}\n", toml_string(&l.to_string()));
            }
            if let Some(c) = &i.columns {
                out += &format!("columns = {}\n", toml_string(&c.to_string()));
            }
            if !i.column_names.is_empty() {
                let c: Vec<String> = i
                    .column_names
                    .iter()
                    .map(|c| toml_string(&c.to_string()))
                    .collect();
                out += &format!("column = [{}]\n", c.join(", "));
            }
            if let Some(d) = i.delimiter {
                out += &format!("delimiter = {}\n", toml_string(&char_name(d)));
            }
            if let Some(d) = i.decimal {
                out += &format!("decimal = {}\n", toml_string(&char_name(d)));
            }
            if i.bad_lines != BadLines::default() {
                out += &format!("on_bad_line = \"{}\"\n", i.bad_lines.name());
            }
            if !i.filters.is_empty() {
                let f: Vec<String> = i
                    .filters
                    .iter()
                    .map(|f| toml_string(&f.to_string()))
                    .collect();
                out += &format!("where = [{}]\n", f.join(", "));
            }
            if let Some(schedule) = &i.schedule {
                out += &format!("schedule = {}\n", toml_string(&schedule.to_string()));
            }
            if let Some(t) = &i.topic {
                out += &format!("scan_topic = {}\n", toml_string(t));
            }
            if let Some(j) = &i.joint {
                out += &format!("joint = {}\n", toml_string(j));
            }
            let p = &s.pose;
            let sg = s.sigma.unwrap_or_default();
            let lines = [
                (
                    format!(
                        "position = [{:.6}, {:.6}, {:.6}]",
                        p.position[0], p.position[1], p.position[2]
                    ),
                    format!(
                        "sigma [{:.6}, {:.6}, {:.6}] m",
                        sg.position[0], sg.position[1], sg.position[2]
                    ),
                ),
                (
                    format!("yaw = {:.6}", p.yaw),
                    format!("sigma {:.6}°", sg.yaw),
                ),
                (
                    format!("pitch = {:.6}", p.pitch),
                    format!("sigma {:.6}°", sg.pitch),
                ),
                (
                    format!("roll = {:.6}", p.roll),
                    format!("sigma {:.6}°", sg.roll),
                ),
            ];
            out += "\n[station.pose]\n";
            for (line, sigma) in lines {
                if s.sigma.is_some() {
                    out += &format!("{line:<40} # {sigma}\n");
                } else {
                    out += &format!("{line}\n");
                }
            }
        }
        Ok(out)
    }
}

fn absolute(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_owned())
}

fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_owned()).to_string()
}

fn char_name(c: char) -> String {
    match c {
        '\t' => "tab".into(),
        ' ' => "space".into(),
        c => c.to_string(),
    }
}

/// A station of the file, checked: its options parsed by their own parsers, its scan there
/// and unchanged.
fn station(k: usize, s: StationToml, folder: &Path) -> std::result::Result<SiteStation, SiteError> {
    let value = |key: &'static str, message: String| SiteError::Value {
        station: k,
        key,
        message,
    };
    let resolve = |p: PathBuf| if p.is_absolute() { p } else { folder.join(p) };
    let scan = resolve(s.scan);
    let rig = s.rig.map(resolve);
    let crc32 = s
        .crc32
        .as_ref()
        .map(|c| {
            u32::from_str_radix(c, 16)
                .map_err(|_| value("crc32", format!("'{c}' is not 8 hex digits")))
        })
        .transpose()?;
    let input = InputOptions {
        format: s
            .format
            .map(|f| f.parse::<InputFormat>().map_err(|e| value("format", e)))
            .transpose()?,
        layout: s
            .layout
            .map(|l| {
                l.parse()
                    .map_err(|e: crate::LayoutError| value("layout", e.to_string()))
            })
            .transpose()?,
        columns: s
            .columns
            .map(|c| {
                c.parse()
                    .map_err(|e: crate::ColumnsError| value("columns", e.to_string()))
            })
            .transpose()?,
        column_names: s
            .column
            .iter()
            .map(|c| c.parse::<ColumnName>().map_err(|e| value("column", e)))
            .collect::<std::result::Result<_, _>>()?,
        delimiter: s
            .delimiter
            .map(|d| parse_text_char(&d).map_err(|e| value("delimiter", e)))
            .transpose()?,
        decimal: s
            .decimal
            .map(|d| parse_text_char(&d).map_err(|e| value("decimal", e)))
            .transpose()?,
        bad_lines: s
            .on_bad_line
            .map(|b| b.parse::<BadLines>().map_err(|e| value("on_bad_line", e)))
            .transpose()?
            .unwrap_or_default(),
        filters: s
            .filters
            .iter()
            .map(|f| f.parse::<Filter>().map_err(|e| value("where", e)))
            .collect::<std::result::Result<_, _>>()?,
        schedule: s
            .schedule
            .map(|t| t.parse::<Schedule>().map_err(|e| value("schedule", e)))
            .transpose()?,
        topic: s.scan_topic,
        joint: s.joint,
        ..InputOptions::default()
    };
    let (bytes, crc) = fingerprint(&scan).map_err(|problem| SiteError::ScanMissing {
        station: k,
        scan: scan.clone(),
        problem,
    })?;
    let what = match (s.bytes, crc32) {
        (Some(then), _) if then != bytes => Some(format!("{then} bytes then, {bytes} now")),
        (_, Some(then)) if then != crc => Some(format!("CRC-32 {then:08x} then, {crc:08x} now")),
        _ => None,
    };
    if let Some(what) = what {
        return Err(SiteError::ScanChanged {
            station: k,
            scan,
            what,
        });
    }
    Ok(SiteStation {
        scan,
        rig,
        input,
        pose: s.pose,
        sigma: None,
        bytes,
        crc32: crc,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scans_fingerprint_is_its_size_and_crc32_and_a_device_has_none() {
        let dir = tempfile::tempdir().unwrap();
        let scan = dir.path().join("s.csv");
        // CRC-32's check value: the IEEE polynomial's CRC of "123456789".
        std::fs::write(&scan, b"123456789").unwrap();
        assert_eq!(fingerprint(&scan).unwrap(), (9, 0xCBF4_3926));
        std::fs::write(&scan, b"").unwrap();
        assert_eq!(fingerprint(&scan).unwrap(), (0, 0));
        let e = fingerprint(Path::new("/dev/zero")).unwrap_err();
        assert!(e.to_string().contains("not a regular file"), "{e}");
        assert!(fingerprint(dir.path()).is_err(), "a folder");
    }

    #[test]
    fn strings_are_written_as_toml_reads_them_back() {
        for s in [
            "s0.csv",
            "a \"quoted\" name",
            "back\\slash",
            "tab\there",
            "ünïcode",
        ] {
            let text = format!("v = {}", toml_string(s));
            let back: toml::Table = text.parse().unwrap();
            assert_eq!(back["v"].as_str(), Some(s), "{text}");
        }
        assert_eq!(
            [char_name('\t'), char_name(' '), char_name(';')],
            ["tab", "space", ";"]
        );
    }
}
