//! ROS 2 recordings of a tilting 2D lidar: an MCAP file, or a bag folder of them, holding
//! `sensor_msgs/msg/LaserScan` (the lidar's sweeps) and `sensor_msgs/msg/JointState` (the
//! joint that turns it). Each beam is a sample: its range the distance, its angle in the scan
//! (`angle_min + i · angle_increment`) the tilt, and the joint's position the pan, interpolated
//! at the beam's own time (`stamp + i · time_increment`); radians and metres. Beams outside
//! the scan's `range_min`..`range_max` are invalid as below or above the range, NaN and inf
//! ones as non-finite, and beams before the joint's first state or after its last get no pan
//! (non-finite): every beam is counted.
//!
//! The messages are CDR (the ROS 2 wire format); the two types are read by hand, a few
//! fields in order, where a general CDR crate would need the message definitions as Rust
//! types anyway. MCAP chunks must be uncompressed (pantilt builds no C compressors).

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::io::source::{Chunk, InputOptions, SampleSource, Source};
use crate::rig::{AngleUnit, DistanceUnit, HeaderUnits};
use crate::sample::{Sample, SweepTracker};

const LASER_SCAN: &str = "sensor_msgs/msg/LaserScan";
const JOINT_STATE: &str = "sensor_msgs/msg/JointState";
const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// What is wrong with a ROS 2 recording.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Ros2Error {
    /// The MCAP file cannot be read.
    #[error("not a readable MCAP file: {0}")]
    Mcap(String),
    /// A bag folder without MCAP files (a sqlite3 bag).
    #[error(
        "a bag folder without MCAP files: pantilt reads ROS 2 bags stored as MCAP (a sqlite3 \
         bag's .db3: `ros2 bag convert` it, or record with `-s mcap`)"
    )]
    NoMcap,
    /// No LaserScan topic, or the one asked for is not there.
    #[error("no {LASER_SCAN} topic{}; its topics: {topics}", .asked.as_ref().map(|t| format!(" '{t}'")).unwrap_or_default())]
    NoScan {
        /// The topic asked for (`--topic`).
        asked: Option<String>,
        /// The recording's topics, with their types.
        topics: String,
    },
    /// Several LaserScan topics and none chosen.
    #[error("several {LASER_SCAN} topics ({0}): choose one (--scan-topic)")]
    SeveralScans(String),
    /// No JointState with the joint, or several joints and none chosen.
    #[error(
        "{what}: the pan comes from a joint of {JOINT_STATE} (--joint NAME); joints: {joints}"
    )]
    Joint {
        /// What is missing.
        what: String,
        /// The joints the recording's JointState messages name.
        joints: String,
    },
    /// A message that does not hold what its type says.
    #[error("message {index} on '{topic}' is not a whole {kind}: {what}")]
    Message {
        /// Its topic.
        topic: String,
        /// Its place among the topic's messages, from 0.
        index: u64,
        /// Its type.
        kind: &'static str,
        /// What is missing.
        what: &'static str,
    },
}

/// Whether `path` is a ROS 2 recording: a folder with a bag's `metadata.yaml` or MCAP files,
/// or a file that starts as MCAP does.
pub(crate) fn is_recording(path: &Path) -> bool {
    if path.is_dir() {
        return path.join("metadata.yaml").is_file() || !mcap_files(path).is_empty();
    }
    let mut head = [0u8; 8];
    std::fs::File::open(path)
        .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut head))
        .is_ok()
        && head == MAGIC
}

fn mcap_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    files
}

/// A CDR message's fields, read in order (little- or big-endian, as its encapsulation says;
/// each primitive aligned to its size from the end of the 4-byte encapsulation header).
struct Cdr<'a> {
    b: &'a [u8],
    at: usize,
    little: bool,
}

impl<'a> Cdr<'a> {
    fn new(b: &'a [u8]) -> Option<Cdr<'a>> {
        let little = match b.get(..2)? {
            [0, 1] | [0, 3] => true,
            [0, 0] | [0, 2] => false,
            _ => return None,
        };
        Some(Cdr { b, at: 4, little })
    }

    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        self.at = 4 + (self.at - 4).next_multiple_of(N);
        let v: [u8; N] = self.b.get(self.at..self.at + N)?.try_into().ok()?;
        self.at += N;
        Some(if self.little {
            v
        } else {
            let mut v = v;
            v.reverse();
            v
        })
    }

    fn u32(&mut self) -> Option<u32> {
        self.take::<4>().map(u32::from_le_bytes)
    }

    fn f32(&mut self) -> Option<f32> {
        self.take::<4>().map(f32::from_le_bytes)
    }

    fn f64(&mut self) -> Option<f64> {
        self.take::<8>().map(f64::from_le_bytes)
    }

    fn string(&mut self) -> Option<String> {
        let n = self.u32()? as usize;
        let bytes = self.b.get(self.at..self.at.checked_add(n)?)?;
        self.at += n;
        Some(String::from_utf8_lossy(bytes.strip_suffix(&[0]).unwrap_or(bytes)).into_owned())
    }

    /// A sequence's length, bounded by the bytes left (a corrupt length allocates nothing).
    fn len(&mut self, each: usize) -> Option<usize> {
        let n = self.u32()? as usize;
        (n.checked_mul(each)? <= self.b.len().saturating_sub(self.at)).then_some(n)
    }

    /// A header's stamp, seconds; its frame is skipped.
    fn header(&mut self) -> Option<f64> {
        let sec = self.u32()? as i32;
        let nanosec = self.u32()?;
        self.string()?;
        Some(sec as f64 + nanosec as f64 * 1e-9)
    }
}

/// One LaserScan's fields that make samples.
struct Scan {
    stamp: f64,
    angle_min: f32,
    angle_increment: f32,
    time_increment: f32,
    range: (f32, f32),
    ranges: Vec<f32>,
}

fn laser_scan(data: &[u8]) -> Option<Scan> {
    let mut c = Cdr::new(data)?;
    let stamp = c.header()?;
    let angle_min = c.f32()?;
    let _angle_max = c.f32()?;
    let angle_increment = c.f32()?;
    let time_increment = c.f32()?;
    let _scan_time = c.f32()?;
    let range = (c.f32()?, c.f32()?);
    let n = c.len(4)?;
    let ranges = (0..n).map(|_| c.f32()).collect::<Option<Vec<f32>>>()?;
    Some(Scan {
        stamp,
        angle_min,
        angle_increment,
        time_increment,
        range,
        ranges,
    })
}

/// A JointState's stamp and each joint's name and position.
fn joint_state(data: &[u8]) -> Option<(f64, Vec<(String, f64)>)> {
    let mut c = Cdr::new(data)?;
    let stamp = c.header()?;
    let n = c.len(4)?;
    let names = (0..n)
        .map(|_| c.string())
        .collect::<Option<Vec<String>>>()?;
    let m = c.len(8)?;
    let positions = (0..m).map(|_| c.f64()).collect::<Option<Vec<f64>>>()?;
    Some((stamp, names.into_iter().zip(positions).collect()))
}

/// The samples of the recording at `path`, as a source.
pub(crate) fn open(path: &Path, opts: &InputOptions) -> Result<Source> {
    let fail = |source: Ros2Error| Error::Ros2 {
        path: path.to_owned(),
        source,
    };
    let files = if path.is_dir() {
        mcap_files(path)
    } else {
        vec![path.to_owned()]
    };
    if files.is_empty() {
        return Err(fail(Ros2Error::NoMcap));
    }
    let mut rec = Recording::default();
    for file in &files {
        rec.read(file, opts).map_err(|e| match e {
            Fault::Io(e) => Error::io(file, e),
            Fault::Ros2(e) => fail(e),
        })?;
    }
    rec.one_scan_topic(opts).map_err(fail)?;
    let (joint, mut states) = rec.joint(opts).map_err(fail)?;
    states.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut scans = rec.scans;
    scans.sort_by(|a, b| a.1.stamp.total_cmp(&b.1.stamp));
    let range = scans.first().map(|(_, s)| s.range);
    let n: usize = scans.iter().map(|(_, s)| s.ranges.len()).sum();
    let (mut samples, mut time) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for (_, s) in &scans {
        for (i, &r) in s.ranges.iter().enumerate() {
            let t = s.stamp + i as f64 * s.time_increment as f64;
            let beam = s.angle_min as f64 + i as f64 * s.angle_increment as f64;
            samples.push(Sample::new(r, position_at(&states, t), beam as f32));
            time.push(t);
        }
    }
    Ok(Source(Box::new(Ros2Source {
        samples,
        time,
        at: 0,
        path: path.to_owned(),
        sweeps: opts.sweeps.then(SweepTracker::default),
        range: range.map(|(lo, hi)| (lo as f64, hi as f64)),
        columns: vec![
            "range".to_owned(),
            format!("{joint} (joint position)"),
            "beam angle".to_owned(),
            "time".to_owned(),
        ],
    })))
}

/// What stops the reading of one file: its own I/O, or its content.
enum Fault {
    Io(std::io::Error),
    Ros2(Ros2Error),
}

/// The messages a recording holds, over all its files.
#[derive(Default)]
struct Recording {
    /// Each LaserScan, with its topic.
    scans: Vec<(String, Scan)>,
    /// Each joint's positions (stamp, radians), by name, in the order first seen.
    joints: Vec<(String, Vec<(f64, f64)>)>,
    /// Every topic and its message type, in the order first seen.
    topics: Vec<(String, String)>,
    /// Messages read so far on each topic.
    counts: std::collections::HashMap<String, u64>,
}

impl Recording {
    /// Reads the LaserScan (of the topic asked for, or any) and JointState messages of `file`.
    fn read(&mut self, file: &Path, opts: &InputOptions) -> std::result::Result<(), Fault> {
        let mcap_fault = |e: mcap::McapError| Fault::Ros2(Ros2Error::Mcap(e.to_string()));
        let f = std::fs::File::open(file).map_err(Fault::Io)?;
        // SAFETY: the map is read only, and every length in it is checked against the bytes.
        // Were another process to shorten the file while it is mapped, reading the lost pages
        // would stop this one (SIGBUS), as for a mapped raw file; a recorder still appending
        // is safe.
        let map = unsafe { memmap2::Mmap::map(&f) }.map_err(Fault::Io)?;
        for m in mcap::MessageStream::new(&map).map_err(mcap_fault)? {
            let m = m.map_err(mcap_fault)?;
            let kind = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
            let topic = &m.channel.topic;
            if !self.topics.iter().any(|(t, _)| t == topic) {
                self.topics.push((topic.clone(), kind.to_owned()));
            }
            let index = self.counts.entry(topic.clone()).or_default();
            let bad = |kind, what| {
                Fault::Ros2(Ros2Error::Message {
                    topic: topic.clone(),
                    index: *index,
                    kind,
                    what,
                })
            };
            match kind {
                LASER_SCAN if opts.topic.as_ref().is_none_or(|t| t == topic) => {
                    let scan =
                        laser_scan(&m.data).ok_or_else(|| bad(LASER_SCAN, "it ends early"))?;
                    self.scans.push((topic.clone(), scan));
                }
                JOINT_STATE => {
                    let (stamp, states) =
                        joint_state(&m.data).ok_or_else(|| bad(JOINT_STATE, "it ends early"))?;
                    for (name, position) in states {
                        match self.joints.iter_mut().find(|(n, _)| *n == name) {
                            Some((_, v)) => v.push((stamp, position)),
                            None => self.joints.push((name, vec![(stamp, position)])),
                        }
                    }
                }
                _ => {}
            }
            *index += 1;
        }
        Ok(())
    }

    /// Whether the scans are of one topic; refused, naming the topics, where none or several.
    fn one_scan_topic(&self, opts: &InputOptions) -> std::result::Result<(), Ros2Error> {
        let mut scan_topics: Vec<&str> = self.scans.iter().map(|(t, _)| t.as_str()).collect();
        scan_topics.sort_unstable();
        scan_topics.dedup();
        match scan_topics.len() {
            0 => {
                let t: Vec<String> = self
                    .topics
                    .iter()
                    .map(|(t, k)| format!("'{t}' ({k})"))
                    .collect();
                Err(Ros2Error::NoScan {
                    asked: opts.topic.clone(),
                    topics: listed(t),
                })
            }
            1 => Ok(()),
            _ => {
                let t: Vec<String> = scan_topics.iter().map(|t| format!("'{t}'")).collect();
                Err(Ros2Error::SeveralScans(t.join(", ")))
            }
        }
    }

    /// The joint that turns the lidar (the one asked for, or the only one) and its positions.
    fn joint(
        &mut self,
        opts: &InputOptions,
    ) -> std::result::Result<(String, Vec<(f64, f64)>), Ros2Error> {
        let names = || listed(self.joints.iter().map(|(n, _)| format!("'{n}'")).collect());
        let what = match (&opts.joint, self.joints.len()) {
            (Some(want), _) => match self.joints.iter().position(|(n, _)| n == want) {
                Some(k) => return Ok(self.joints.swap_remove(k)),
                None => format!("no joint '{want}'"),
            },
            (None, 1) => return Ok(self.joints.remove(0)),
            (None, 0) => "no JointState".into(),
            (None, _) => "several joints".into(),
        };
        Err(Ros2Error::Joint {
            what,
            joints: names(),
        })
    }
}

/// Names joined with ", ", or "none".
fn listed(names: Vec<String>) -> String {
    if names.is_empty() {
        "none".to_owned()
    } else {
        names.join(", ")
    }
}

/// A joint's position at time `t`, interpolated between its states (sorted by stamp); NaN
/// outside them.
fn position_at(states: &[(f64, f64)], t: f64) -> f32 {
    let k = states.partition_point(|s| s.0 <= t);
    match (k.checked_sub(1).map(|k| states[k]), states.get(k)) {
        (Some(a), _) if a.0 == t => a.1 as f32,
        (Some(a), Some(b)) => (a.1 + (b.1 - a.1) * (t - a.0) / (b.0 - a.0)) as f32,
        _ => f32::NAN,
    }
}

/// A recording's beams, decoded.
struct Ros2Source {
    samples: Vec<Sample>,
    time: Vec<f64>,
    at: usize,
    path: PathBuf,
    sweeps: Option<SweepTracker>,
    /// The scans' `range_min` and `range_max`, metres.
    range: Option<(f64, f64)>,
    columns: Vec<String>,
}

impl SampleSource for Ros2Source {
    fn track_sweeps(&mut self) {
        self.sweeps.get_or_insert_with(SweepTracker::default);
    }
    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<usize> {
        chunk.clear();
        let end = (self.at + max).min(self.samples.len());
        chunk.samples.extend_from_slice(&self.samples[self.at..end]);
        let mut time = chunk.time.take().unwrap_or_default();
        time.extend_from_slice(&self.time[self.at..end]);
        chunk.time = Some(time);
        self.at = end;
        if let Some(tracker) = &mut self.sweeps {
            let mut sweeps = chunk.sweeps.take().unwrap_or_default();
            sweeps.extend(chunk.samples.iter().map(|s| tracker.next(s.pan, s.tilt)));
            chunk.sweeps = Some(sweeps);
        }
        Ok(chunk.samples.len())
    }
    fn has_intensity(&self) -> bool {
        false
    }
    fn path(&self) -> &Path {
        &self.path
    }
    fn bytes_read(&self) -> u64 {
        (self.at * std::mem::size_of::<Sample>()) as u64
    }
    fn header_units(&self) -> HeaderUnits {
        HeaderUnits {
            distance: Some(("LaserScan ranges".to_owned(), DistanceUnit::M)),
            angle: Some(("LaserScan and JointState".to_owned(), AngleUnit::Rad)),
            range: self.range,
        }
    }
    fn columns(&self) -> Vec<String> {
        self.columns.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdr_reads_either_endianness_and_refuses_short_messages() {
        // A header (stamp 3 s + 0.5 s, frame "l"), then one f32 and an f64 (aligned to 8).
        let mut le = vec![0, 1, 0, 0];
        le.extend(3u32.to_le_bytes());
        le.extend(500_000_000u32.to_le_bytes());
        le.extend(2u32.to_le_bytes());
        le.extend(b"l\0");
        le.extend([0, 0]);
        le.extend(1.5f32.to_le_bytes());
        le.extend([0; 4]);
        le.extend(2.25f64.to_le_bytes());
        let mut c = Cdr::new(&le).unwrap();
        assert_eq!(c.header(), Some(3.5));
        assert_eq!((c.f32(), c.f64()), (Some(1.5), Some(2.25)));
        assert_eq!(c.f32(), None);
        let mut be = vec![0, 0, 0, 0];
        be.extend(7u32.to_be_bytes());
        assert_eq!(Cdr::new(&be).unwrap().u32(), Some(7));
        // A sequence longer than the message allocates nothing.
        let mut long = vec![0, 1, 0, 0];
        long.extend(u32::MAX.to_le_bytes());
        assert_eq!(Cdr::new(&long).unwrap().len(4), None);
    }
}
