//! MCAP files of ROS 2 `sensor_msgs/msg/PointCloud2` messages, CDR-encoded with the `ros2msg`
//! schema, as `ros2 bag play`, Foxglove and `rosbags` read them: x, y, z float32 and the
//! chosen fields (float32, or uint32 for the index and the station), one message per input or
//! one per `message_samples` samples of an input, stamped with their first point's time (a
//! text input's time column) or their first sample's index at `rate`. A message is held in
//! memory until it is written, so `message_samples` also bounds the memory a long scan takes.

use std::collections::BTreeMap;
use std::path::PathBuf;

use tempfile::TempPath;

use crate::error::{Error, Result};
use crate::io::atomic::{commit_parts, AtomicOutput, OutputWriter};
use crate::io::{push_binary, Batch, Field, OutputOptions, PointSink, SinkReport};

/// What an MCAP output holds besides the points.
#[derive(Clone, Debug, PartialEq)]
pub struct McapOptions {
    /// The topic of the messages.
    pub topic: String,
    /// The `frame_id` of each message's header.
    pub frame_id: String,
    /// Samples per message: message k of an input holds the points of its samples
    /// `k·N .. (k+1)·N` (fewer where samples were dropped); `None`: one message per input.
    pub message_samples: Option<u64>,
    /// Samples per second, for the timestamps of inputs without a time column: a message is
    /// stamped with the index of its first sample (`k·N`) in its input over this rate;
    /// `None`: at time 0. Where the input has a time column (`time`, `millis`, ...), a message
    /// is stamped with its first point's time instead.
    pub rate: Option<f64>,
}

impl Default for McapOptions {
    fn default() -> Self {
        McapOptions {
            topic: "/pantilt/points".into(),
            frame_id: "pantilt".into(),
            message_samples: None,
            rate: None,
        }
    }
}

/// The message definition, as ROS 2's `ros2msg` schema encoding wants it: the message, then
/// each type it uses after a line of `=`.
const SCHEMA: &str = "\
std_msgs/Header header
uint32 height
uint32 width
sensor_msgs/PointField[] fields
bool is_bigendian
uint32 point_step
uint32 row_step
uint8[] data
bool is_dense
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: sensor_msgs/PointField
uint8 INT8=1
uint8 UINT8=2
uint8 INT16=3
uint8 UINT16=4
uint8 INT32=5
uint8 UINT32=6
uint8 FLOAT32=7
uint8 FLOAT64=8
string name
uint32 offset
uint8 datatype
uint32 count
";

/// `sensor_msgs/PointField` data types.
const UINT32: u8 = 6;
const FLOAT32: u8 = 7;

/// A CDR (XCDR1, little-endian) message being encoded: primitives are aligned to their size
/// from the start of the payload, after the 4-byte encapsulation header.
struct Cdr(Vec<u8>);

impl Cdr {
    fn new() -> Cdr {
        // CDR_LE, options 0.
        Cdr(vec![0, 1, 0, 0])
    }
    fn align(&mut self, n: usize) {
        while !(self.0.len() - 4).is_multiple_of(n) {
            self.0.push(0);
        }
    }
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u32(&mut self, v: u32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
    }
    fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.0.extend_from_slice(b);
    }
}

/// Writes an MCAP file.
pub struct McapSink {
    writer: Option<mcap::Writer<OutputWriter>>,
    temp: Option<TempPath>,
    dest: PathBuf,
    opts: McapOptions,
    fields: Vec<Field>,
    channel: u16,
    /// The points of the message being filled, as PointCloud2 data.
    data: Vec<u8>,
    /// Points in `data`, and whether any is NaN.
    in_message: u64,
    dense: bool,
    /// The message being filled: its input, and its window of samples (index / N).
    window: Option<(u32, u64)>,
    /// Its first point's time, seconds (NaN: the input has no time column).
    first_time: f64,
    /// Points written before the message being filled, and messages written.
    count: u64,
    messages: u32,
    grid: Option<(u64, u64)>,
}

impl McapSink {
    /// A sink writing x, y, z and `fields` into `out`.
    pub fn new(out: AtomicOutput, opts: &OutputOptions, fields: Vec<Field>) -> Result<McapSink> {
        let m = opts.mcap.clone();
        let dest = out.dest().to_owned();
        let bad = |what: String| Error::McapOption {
            path: dest.clone(),
            what,
        };
        if !m.topic.starts_with('/') || m.topic.len() < 2 || m.topic.contains(char::is_whitespace) {
            return Err(bad(format!(
                "the topic '{}' is not a ROS 2 topic name (one like /pantilt/points)",
                m.topic
            )));
        }
        if m.message_samples == Some(0) {
            return Err(bad(
                "message_samples = 0: a message must hold at least one sample".into(),
            ));
        }
        if let Some(rate) = m.rate.filter(|r| !(r.is_finite() && *r > 0.0)) {
            return Err(bad(format!("the rate {rate} Hz is not a positive number")));
        }
        let (file, temp, dest) = out.into_parts();
        let err = |e: mcap::McapError| mcap_err(&dest, e);
        let options = mcap::WriteOptions::new()
            .profile("ros2")
            .library(format!("pantilt {}", env!("CARGO_PKG_VERSION")));
        let mut writer = options.create(file).map_err(err)?;
        let schema = writer
            .add_schema("sensor_msgs/msg/PointCloud2", "ros2msg", SCHEMA.as_bytes())
            .map_err(err)?;
        let channel = writer
            .add_channel(schema, &m.topic, "cdr", &BTreeMap::new())
            .map_err(err)?;
        Ok(McapSink {
            writer: Some(writer),
            temp: Some(temp),
            dest,
            opts: m,
            fields,
            channel,
            data: Vec::new(),
            in_message: 0,
            dense: true,
            window: None,
            first_time: f64::NAN,
            count: 0,
            messages: 0,
            grid: None,
        })
    }

    /// Bytes per point: x, y, z and each field, four bytes each.
    fn point_step(&self) -> u32 {
        4 * (3 + self.fields.len() as u32)
    }

    /// Writes the points gathered as one message.
    fn flush_message(&mut self) -> Result<()> {
        let n = self.in_message;
        let (height, width) = match self.grid {
            // The whole cloud in one message: organized as the scan was.
            Some((w, h)) if w * h == n && self.messages == 0 => (h as u32, w as u32),
            _ => (1, n as u32),
        };
        let first_sample = match (self.window, self.opts.message_samples) {
            (Some((_, k)), Some(per)) => k * per,
            _ => 0,
        };
        let seconds = if self.first_time.is_finite() {
            self.first_time
        } else {
            self.opts.rate.map_or(0.0, |r| first_sample as f64 / r)
        };
        // ROS time is unsigned from the epoch: a negative time (a clock that wrapped) is 0,
        // and the cast saturates beyond 584 years.
        let nanos = (seconds * 1e9).round().max(0.0) as u64;
        let mut m = Cdr::new();
        m.i32((nanos / 1_000_000_000) as i32);
        m.u32((nanos % 1_000_000_000) as u32);
        m.string(&self.opts.frame_id);
        m.u32(height);
        m.u32(width);
        let names = ["x", "y", "z"]
            .into_iter()
            .chain(self.fields.iter().map(|f| f.name()));
        let types = [FLOAT32; 3].into_iter().chain(self.fields.iter().map(|f| {
            if f.is_integer() {
                UINT32
            } else {
                FLOAT32
            }
        }));
        m.u32(3 + self.fields.len() as u32);
        for (i, (name, ty)) in names.zip(types).enumerate() {
            m.string(name);
            m.u32(4 * i as u32);
            m.u8(ty);
            m.u32(1);
        }
        m.u8(0); // little-endian
        m.u32(self.point_step());
        m.u32(self.point_step() * width);
        m.bytes(&self.data);
        m.u8(u8::from(self.dense));
        let header = mcap::records::MessageHeader {
            channel_id: self.channel,
            sequence: self.messages,
            log_time: nanos,
            publish_time: nanos,
        };
        let w = self.writer.as_mut().expect("not finished");
        w.write_to_known_channel(&header, &m.0)
            .map_err(|e| mcap_err(&self.dest, e))?;
        self.messages += 1;
        self.count += n;
        (self.in_message, self.dense) = (0, true);
        self.data.clear();
        Ok(())
    }
}

/// The fields an MCAP file's batches need: those written, and each point's input and sample
/// index, which place it in its message.
pub(crate) fn fills(fields: &[Field]) -> Vec<Field> {
    let mut all = fields.to_vec();
    for f in [Field::Index, Field::Station] {
        if !all.contains(&f) {
            all.push(f);
        }
    }
    all
}

fn mcap_err(dest: &std::path::Path, source: mcap::McapError) -> Error {
    Error::Mcap {
        path: dest.to_owned(),
        source,
    }
}

impl PointSink for McapSink {
    fn fields(&self) -> &[Field] {
        &self.fields
    }

    fn set_grid(&mut self, width: u64, height: u64) {
        self.grid = Some((width, height));
    }

    fn fills(&self) -> Vec<Field> {
        fills(&self.fields)
    }

    fn wants_time(&self) -> bool {
        true
    }

    fn write(&mut self, batch: &Batch) -> Result<()> {
        let per = self.opts.message_samples.unwrap_or(u64::MAX);
        for (i, p) in batch.points.iter().enumerate() {
            let window = Some((batch.station[i], batch.index[i] / per));
            if window != self.window {
                if self.in_message > 0 {
                    self.flush_message()?;
                }
                self.window = window;
            }
            if self.in_message == 0 {
                self.first_time = batch.time[i];
            }
            push_binary(&mut self.data, batch, i, &self.fields)?;
            self.dense &= p.x.is_finite() && p.y.is_finite() && p.z.is_finite();
            self.in_message += 1;
        }
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<SinkReport> {
        // The last points, or one empty message for an empty cloud: a reader finds the topic.
        if self.in_message > 0 || self.messages == 0 {
            self.flush_message()?;
        }
        let mut w = self.writer.take().expect("not finished");
        w.finish().map_err(|e| mcap_err(&self.dest, e))?;
        let mut file = w.into_inner();
        std::io::Write::flush(&mut file).map_err(|e| Error::io(&self.dest, e))?;
        drop(file);
        commit_parts(self.temp.take().unwrap(), &self.dest)?;
        Ok(SinkReport {
            files: vec![(self.dest.clone(), self.count)],
            grid: self.grid.filter(|_| self.messages == 1),
            ..SinkReport::default()
        })
    }
}
