//! MCAP files of ROS 2 `sensor_msgs/msg/PointCloud2` messages, CDR-encoded with the `ros2msg`
//! schema, as `ros2 bag play`, Foxglove and `rosbags` read them: x, y, z float32 and the
//! chosen fields (float32, or uint32 for the index and the station), one message per input or
//! one per `message_samples` samples of an input, stamped with their first point's time (a
//! text input's time column) or their first sample's index at `rate`. A message is held in
//! memory until it is written, so `message_samples` also bounds the memory a long scan takes.

use std::collections::BTreeMap;
use std::path::PathBuf;

use crate::error::{Error, Result};
use crate::io::encode::push_binary;
use crate::io::output::{AtomicOutput, OutputWriter, Pending, Staged};
use crate::io::sink::{Batch, Field, OutputOptions, PointSink, SinkReport, WriteError};

/// What an MCAP output holds besides the points; `None` takes the default.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct McapOptions {
    /// The topic of the messages (a ROS 2 topic name; default `/pantilt/points`).
    pub topic: Option<String>,
    /// The `frame_id` of each message's header (a tf2 frame id; default `pantilt`).
    pub frame_id: Option<String>,
    /// Samples per message: message k of an input holds the points of its samples
    /// `k·N .. (k+1)·N` (fewer where samples were dropped); `None`: one message per input.
    pub message_samples: Option<u64>,
    /// Samples per second, for the timestamps of inputs without a time column: a message is
    /// stamped with the index of its first sample (`k·N`) in its input over this rate;
    /// `None`: at time 0. Where the input has a time column (`time`, `millis`, ...), a message
    /// is stamped with its first point's time instead.
    pub rate: Option<f64>,
}

impl McapOptions {
    /// The default topic.
    pub const TOPIC: &'static str = "/pantilt/points";
    /// The default frame id.
    pub const FRAME_ID: &'static str = "pantilt";

    /// The topic written.
    pub fn topic(&self) -> &str {
        self.topic.as_deref().unwrap_or(Self::TOPIC)
    }

    /// The frame id written.
    pub fn frame_id(&self) -> &str {
        self.frame_id.as_deref().unwrap_or(Self::FRAME_ID)
    }
}

/// Why `topic` is not a fully qualified ROS 2 topic name, if it is not one: it starts with
/// `/`, does not end with one, and its tokens between slashes are non-empty, of letters,
/// digits and underscores, do not start with a digit, and hold no `__` (ROS 2's rules; a file
/// has no namespace to expand `~` or `{}` in).
fn topic_fault(topic: &str) -> Option<&'static str> {
    let Some(rest) = topic.strip_prefix('/') else {
        return Some("it must start with /");
    };
    if rest.is_empty() {
        return Some("it names nothing after the /");
    }
    for token in rest.split('/') {
        if token.is_empty() {
            return Some("it has an empty part (// or a / at the end)");
        }
        if !token.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Some("its parts may hold only letters, digits and _");
        }
        if token.starts_with(|c: char| c.is_ascii_digit()) {
            return Some("a part may not start with a digit");
        }
        if token.contains("__") {
            return Some("it may not hold __");
        }
    }
    None
}

/// Why `id` is not a tf2 frame id, if it is not one: not empty, no leading `/`, no blanks or
/// control characters.
fn frame_id_fault(id: &str) -> Option<&'static str> {
    if id.is_empty() {
        return Some("it is empty");
    }
    if id.starts_with('/') {
        return Some("tf2 frame ids do not start with /");
    }
    if id.chars().any(|c| c.is_whitespace() || c.is_control()) {
        return Some("it holds a blank or a control character");
    }
    None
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
    /// Appends `v`, aligned; returns where it is (to patch it later).
    fn u32(&mut self, v: u32) -> usize {
        self.align(4);
        let at = self.0.len();
        self.0.extend_from_slice(&v.to_le_bytes());
        at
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
}

/// Writes an MCAP file. The message being filled is one CDR buffer: its header is written
/// when its first point comes (the stamp is that point's), the points are appended to it, and
/// the sizes are patched in when it is written, so a message is held once.
pub(crate) struct McapSink {
    writer: Option<mcap::Writer<OutputWriter>>,
    pending: Option<Pending>,
    dest: PathBuf,
    opts: McapOptions,
    fields: Vec<Field>,
    channel: u16,
    /// The message being filled, as CDR; empty when none is.
    message: Vec<u8>,
    /// Where its width, row step and data length are, to patch at the end.
    at: MessageOffsets,
    /// Its stamp, nanoseconds.
    nanos: u64,
    /// Points in it, and whether any is NaN.
    in_message: u64,
    dense: bool,
    /// The message being filled: its input, and its window of samples (index / N).
    window: Option<(u32, u64)>,
    /// Points written before the message being filled, and messages written.
    count: u64,
    messages: u32,
    grid: Option<(u64, u64)>,
}

/// Byte offsets in a message of the values known only at its end.
#[derive(Clone, Copy, Debug, Default)]
struct MessageOffsets {
    height: usize,
    width: usize,
    row_step: usize,
    data_len: usize,
    data: usize,
}

/// The largest time `builtin_interfaces/Time` holds: int32 seconds.
const MAX_SECONDS: f64 = i32::MAX as f64;

impl McapSink {
    /// A sink writing x, y, z and `fields` into `out`.
    pub(crate) fn new(
        out: AtomicOutput,
        opts: &OutputOptions,
        fields: Vec<Field>,
    ) -> Result<McapSink> {
        let m = opts.mcap.clone();
        let bad = |what: String| Error::write(out.shown(), WriteError::McapOption(what));
        if let Some(why) = topic_fault(m.topic()) {
            return Err(bad(format!(
                "the topic '{}' is not a ROS 2 topic name ({why}; one like {})",
                m.topic().escape_debug(),
                McapOptions::TOPIC
            )));
        }
        if let Some(why) = frame_id_fault(m.frame_id()) {
            return Err(bad(format!(
                "the frame id '{}' is not a tf2 frame id ({why}; one like {})",
                m.frame_id().escape_debug(),
                McapOptions::FRAME_ID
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
        let (file, pending) = out.into_parts();
        let dest = pending.shown().to_owned();
        let err = |e: mcap::McapError| mcap_err(&dest, e);
        let options = mcap::WriteOptions::new()
            .profile("ros2")
            .library(format!("pantilt {}", env!("CARGO_PKG_VERSION")));
        let mut writer = options.create(file).map_err(err)?;
        let schema = writer
            .add_schema("sensor_msgs/msg/PointCloud2", "ros2msg", SCHEMA.as_bytes())
            .map_err(err)?;
        let channel = writer
            .add_channel(schema, m.topic(), "cdr", &BTreeMap::new())
            .map_err(err)?;
        Ok(McapSink {
            writer: Some(writer),
            pending: Some(pending),
            dest,
            opts: m,
            fields,
            channel,
            message: Vec::new(),
            at: MessageOffsets::default(),
            nanos: 0,
            in_message: 0,
            dense: true,
            window: None,
            count: 0,
            messages: 0,
            grid: None,
        })
    }

    /// Bytes per point: x, y, z and each field, four bytes each.
    fn point_step(&self) -> u32 {
        4 * (3 + self.fields.len() as u32)
    }

    /// Starts a message whose first point is `time` seconds (NaN: none), the `index`-th
    /// sample of input `station`: its stamp (the time, or the window's first sample over the
    /// rate) and its header, up to the data.
    fn begin(&mut self, time: f64, station: u32, index: u64) -> Result<()> {
        let first_sample = match (self.window, self.opts.message_samples) {
            (Some((_, k)), Some(per)) => k * per,
            _ => 0,
        };
        let seconds = if time.is_finite() {
            time
        } else {
            self.opts.rate.map_or(0.0, |r| first_sample as f64 / r)
        };
        if !(0.0..=MAX_SECONDS).contains(&seconds) {
            return Err(Error::write(
                &self.dest,
                WriteError::McapOption(format!(
                    "the message of sample {index} of input {station} would be stamped \
                     {seconds} s, which a ROS 2 time (int32 seconds from 0) cannot hold"
                )),
            ));
        }
        self.nanos = (seconds * 1e9).round() as u64;
        let mut m = Cdr::new();
        m.i32((self.nanos / 1_000_000_000) as i32);
        m.u32((self.nanos % 1_000_000_000) as u32);
        m.string(self.opts.frame_id());
        let height = m.u32(0);
        let width = m.u32(0);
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
        let row_step = m.u32(0);
        let data_len = m.u32(0);
        self.at = MessageOffsets {
            height,
            width,
            row_step,
            data_len,
            data: m.0.len(),
        };
        self.message = m.0;
        Ok(())
    }

    /// Writes the message filled so far (or an empty one when none was begun).
    fn flush_message(&mut self) -> Result<()> {
        if self.message.is_empty() {
            self.begin(f64::NAN, 0, 0)?;
        }
        let n = self.in_message;
        let (height, width) = match self.grid {
            // The whole cloud in one message: organized as the scan was.
            Some((w, h)) if w.checked_mul(h) == Some(n) && self.messages == 0 => {
                (h as u32, w as u32)
            }
            _ => (1, n as u32),
        };
        let data = (self.message.len() - self.at.data) as u32;
        let put =
            |m: &mut Vec<u8>, at: usize, v: u32| m[at..at + 4].copy_from_slice(&v.to_le_bytes());
        put(&mut self.message, self.at.height, height);
        put(&mut self.message, self.at.width, width);
        let row_step = self.point_step() * width;
        put(&mut self.message, self.at.row_step, row_step);
        put(&mut self.message, self.at.data_len, data);
        self.message.push(u8::from(self.dense));
        let header = mcap::records::MessageHeader {
            channel_id: self.channel,
            sequence: self.messages,
            log_time: self.nanos,
            publish_time: self.nanos,
        };
        let w = self.writer.as_mut().expect("not finished");
        w.write_to_known_channel(&header, &self.message)
            .map_err(|e| mcap_err(&self.dest, e))?;
        self.messages += 1;
        self.count += n;
        (self.in_message, self.dense) = (0, true);
        self.message = Vec::new();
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
    Error::write(dest, WriteError::Mcap(source))
}

impl PointSink for McapSink {
    fn path(&self) -> &std::path::Path {
        &self.dest
    }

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
        // A PointCloud2's data length and row step are uint32.
        let limit = u32::MAX as u64 / self.point_step() as u64;
        for (i, p) in batch.points.iter().enumerate() {
            let window = Some((batch.station[i], batch.index[i] / per));
            if window != self.window {
                if self.in_message > 0 {
                    self.flush_message()?;
                }
                self.window = window;
            }
            if self.in_message == 0 {
                self.begin(batch.time[i], batch.station[i], batch.index[i])?;
            }
            if self.in_message == limit {
                return Err(Error::write(
                    &self.dest,
                    WriteError::McapOption(format!(
                        "a message of more than {limit} points is more than the 4 GiB a \
                         PointCloud2 holds: give fewer samples per message"
                    )),
                ));
            }
            push_binary(&mut self.message, batch, i, &self.fields)
                .map_err(|e| Error::write(&self.dest, e))?;
            self.dense &= p.x.is_finite() && p.y.is_finite() && p.z.is_finite();
            self.in_message += 1;
        }
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<(SinkReport, Vec<Staged>)> {
        // The last points, or one empty message for an empty cloud: a reader finds the topic.
        if self.in_message > 0 || self.messages == 0 {
            self.flush_message()?;
        }
        let mut w = self.writer.take().expect("not finished");
        w.finish().map_err(|e| mcap_err(&self.dest, e))?;
        let staged = self.pending.take().unwrap().finish(w.into_inner())?;
        let report = SinkReport {
            files: vec![(self.dest.clone(), self.count)],
            grid: self.grid.filter(|_| self.messages == 1),
            ..SinkReport::default()
        };
        Ok((report, vec![staged]))
    }
}
