//! `pantilt capture --live`: the room as it is scanned, served to Foxglove over its WebSocket
//! protocol (the `foxglove` crate's server). The capture's chunks feed a [`LiveView`]; a
//! thread publishes it at most every [`EVERY`] (and every [`AGAIN`] when nothing changed, so
//! that a viewer that connects late gets the whole cloud so far). The server only publishes:
//! a viewer can watch, not steer (no client publishing, services or parameters).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context as _, Result};
use foxglove::messages::{
    self, packed_element_field::NumericType, Color, FrameTransform, LinePrimitive,
    PackedElementField, Point3, PointCloud, Pose as FoxPose, Quaternion, RawImage, SceneEntity,
    SceneUpdate, Timestamp, Vector3,
};
use foxglove::{Channel, Context, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use pantilt::{Frame, LiveView, Observed, Rig};

/// How often the view is published at most: what it lags the newest sample by.
pub const EVERY: Duration = Duration::from_millis(250);

/// How long the final state is given to leave before the server stops.
const LAST_SEND: Duration = Duration::from_millis(500);

/// How long the server's stop may take to send what is queued.
const STOP_WITHIN: Duration = Duration::from_secs(2);

/// How often it is published when nothing changed.
const AGAIN: Duration = Duration::from_secs(1);

/// The frame the points are in (the site's, as the rig's pose sets it), and the scanner's.
pub const SITE_FRAME: &str = "site";
const SCANNER_FRAME: &str = "pantilt";

/// The topics.
pub const POINTS: &str = "/pantilt/points";
const BEAM: &str = "/pantilt/beam";
const RANGE_IMAGE: &str = "/pantilt/range_image";
const TRANSFORM: &str = "/pantilt/transform";
const STATUS: &str = "/pantilt/status";

/// The status topic's JSON schema.
const STATUS_SCHEMA: &str = r#"{"type":"object","properties":{
"samples":{"type":"integer"},"samples_per_second":{"type":"number"},
"points":{"type":"integer"},"voxel":{"type":["number","null"]},
"bytes":{"type":"integer"},"bad_lines":{"type":"integer"},
"last_bad_line":{"type":["string","null"]},"rows":{"type":["integer","null"]},
"rows_expected":{"type":["integer","null"]},
"pan":{"type":["number","null"]},"tilt":{"type":["number","null"]},
"distance":{"type":["number","null"]},"port":{"type":"string"},
"range_image":{"type":["array","null"]}}}"#;

/// What the status topic says besides the view.
#[derive(Clone, Debug, Default)]
pub struct PortState {
    pub bytes: u64,
    pub bad_lines: u64,
    pub last_bad_line: Option<String>,
    /// "open", "gone", "waiting", "ended".
    pub port: &'static str,
}

struct Shared {
    view: Mutex<LiveView>,
    port: Mutex<PortState>,
    /// Something new since the last publication.
    changed: AtomicBool,
    done: AtomicBool,
    started: Instant,
}

/// The live view's server and publisher.
pub struct Live {
    shared: Arc<Shared>,
    server: Option<WebSocketServerHandle>,
    publisher: Option<JoinHandle<()>>,
    url: String,
    _context: Arc<Context>,
}

struct Channels {
    points: Channel<PointCloud>,
    beam: Channel<SceneUpdate>,
    image: Channel<RawImage>,
    transform: Channel<FrameTransform>,
    status: Arc<RawChannel>,
}

impl Live {
    /// Serves a capture with `rig`, whose observed points are in `frame`, on `addr`
    /// (`HOST:PORT`).
    pub fn start(addr: &str, rig: &Rig, frame: Frame) -> Result<Live> {
        let (host, port) = split_addr(addr)?;
        let context = Context::new();
        let channels = Channels {
            points: context.channel_builder(POINTS).build(),
            beam: context.channel_builder(BEAM).build(),
            image: context.channel_builder(RANGE_IMAGE).build(),
            transform: context.channel_builder(TRANSFORM).build(),
            status: context
                .channel_builder(STATUS)
                .message_encoding("json")
                .schema(Schema::new(
                    "pantilt.Status",
                    "jsonschema",
                    STATUS_SCHEMA.as_bytes(),
                ))
                .build_raw()
                .context("the live view's status topic")?,
        };
        let server = WebSocketServer::new()
            .name("pantilt capture")
            .context(&context)
            .bind(&host, port)
            .start_blocking()
            .map_err(|e| {
                let text = e.to_string();
                if text.contains("in use") || text.contains("AddrInUse") {
                    anyhow::anyhow!(
                        "--live {addr}: the address is in use (another capture, or a Foxglove \
                         bridge?): give another, e.g. --live {host}:{}",
                        port.wrapping_add(1)
                    )
                } else {
                    anyhow::anyhow!("--live {addr}: {text}")
                }
            })?;
        let url = format!("ws://{host}:{}", server.port());
        let shared = Arc::new(Shared {
            view: Mutex::new(LiveView::new(rig, frame)),
            port: Mutex::new(PortState {
                port: "open",
                ..PortState::default()
            }),
            changed: AtomicBool::new(true),
            done: AtomicBool::new(false),
            started: Instant::now(),
        });
        let rig = rig.clone();
        let on_thread = shared.clone();
        let publisher = std::thread::spawn(move || publish_until_done(&on_thread, &channels, &rig));
        Ok(Live {
            shared,
            server: Some(server),
            publisher: Some(publisher),
            url,
            _context: context,
        })
    }

    /// The address a viewer connects to.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// Feeds the view with each chunk as it is converted.
    pub fn observer(&self) -> pantilt::ObserveFn {
        let shared = self.shared.clone();
        Arc::new(move |o: &Observed<'_>| {
            lock(&shared.view).add(o);
            let mut port = lock(&shared.port);
            port.bytes = o.progress.bytes;
            port.bad_lines = o.progress.bad_lines;
            if let Some(b) = o.last_bad_line {
                port.last_bad_line = Some(b.to_string());
            }
            shared.changed.store(true, Ordering::Relaxed);
        })
    }

    /// Says the port's state on the status topic.
    pub fn port(&self, state: &'static str) {
        set_port(&self.shared, state);
    }

    /// [`Live::port`] as a function another thread may hold.
    pub fn port_fn(&self) -> Arc<dyn Fn(&'static str) + Send + Sync> {
        let shared = self.shared.clone();
        Arc::new(move |state| set_port(&shared, state))
    }

    /// Publishes the final view, then stops the server.
    pub fn finish(mut self) {
        self.port("ended");
        self.shared.done.store(true, Ordering::Relaxed);
        if let Some(p) = self.publisher.take() {
            let _ = p.join();
        }
        if let Some(s) = self.server.take() {
            // A graceful stop sends what is queued (the final status) before it closes the
            // connections; a viewer that does not answer is not waited for long.
            let stopping = s.stop();
            let (tx, rx) = std::sync::mpsc::channel();
            std::thread::spawn(move || {
                stopping.wait_blocking();
                let _ = tx.send(());
            });
            let _ = rx.recv_timeout(STOP_WITHIN);
        }
    }
}

fn set_port(shared: &Shared, state: &'static str) {
    lock(&shared.port).port = state;
    shared.changed.store(true, Ordering::Relaxed);
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// `HOST:PORT`, `HOST` (port 8765) or `:PORT` (host 127.0.0.1).
pub fn split_addr(addr: &str) -> Result<(String, u16)> {
    let (host, port) = match addr.rsplit_once(':') {
        Some((h, p)) if !p.contains(']') => (h, p),
        _ => (addr, "8765"),
    };
    let port = port
        .parse::<u16>()
        .with_context(|| format!("--live {addr}: '{port}' is not a port"))?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    let host = if host.is_empty() { "127.0.0.1" } else { host };
    Ok((host.to_owned(), port))
}

fn publish_until_done(shared: &Shared, channels: &Channels, rig: &Rig) {
    let mut last = Instant::now() - AGAIN;
    loop {
        let done = shared.done.load(Ordering::Relaxed);
        let changed = shared.changed.swap(false, Ordering::Relaxed);
        if changed || last.elapsed() >= AGAIN || done {
            publish(shared, channels, rig);
            last = Instant::now();
        }
        if done {
            // The server sends each client's queue on its own tasks: time for the final
            // state to leave before the server stops.
            std::thread::sleep(LAST_SEND);
            return;
        }
        std::thread::sleep(EVERY);
    }
}

fn publish(shared: &Shared, channels: &Channels, rig: &Rig) {
    let now = Timestamp::now();
    // Read under the lock, briefly: the capture's next chunk waits meanwhile.
    let view = lock(&shared.view);
    let mut data = Vec::with_capacity(view.points().len() * 20);
    for p in view.points() {
        for v in [p.xyz[0], p.xyz[1], p.xyz[2], p.range, p.intensity] {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    let (points, samples, voxel) = (view.points().len(), view.samples(), view.voxel());
    let (rows, rows_expected) = (view.rows(), view.rows_expected());
    let (origin, newest, range_image) = (view.origin(), view.newest(), view.range_image());
    drop(view);
    let port = lock(&shared.port).clone();
    // The points: x, y, z, range, intensity, f32 each.
    let field = |name: &str, offset: u32| PackedElementField {
        name: name.to_owned(),
        offset,
        r#type: NumericType::Float32 as i32,
    };
    channels.points.log(&PointCloud {
        timestamp: Some(now),
        frame_id: SITE_FRAME.to_owned(),
        pose: Some(identity()),
        point_stride: 20,
        fields: vec![
            field("x", 0),
            field("y", 4),
            field("z", 8),
            field("range", 12),
            field("intensity", 16),
        ],
        data: data.into(),
    });
    if let Some(end) = newest.and_then(|n| n.point) {
        let point = |p: [f64; 3]| Point3 {
            x: p[0],
            y: p[1],
            z: p[2],
        };
        channels.beam.log(&SceneUpdate {
            deletions: Vec::new(),
            entities: vec![SceneEntity {
                timestamp: Some(now),
                frame_id: SITE_FRAME.to_owned(),
                id: "beam".to_owned(),
                lines: vec![LinePrimitive {
                    r#type: messages::line_primitive::Type::LineStrip as i32,
                    pose: Some(identity()),
                    thickness: 2.0,
                    scale_invariant: true,
                    points: vec![point(origin), point(end.map(f64::from))],
                    color: Some(Color {
                        r: 1.0,
                        g: 0.2,
                        b: 0.1,
                        a: 1.0,
                    }),
                    ..LinePrimitive::default()
                }],
                ..SceneEntity::default()
            }],
        });
    }
    let mut image_size = None;
    if let Some((grid, rgb)) = range_image {
        image_size = Some([grid.width, grid.height]);
        channels.image.log(&RawImage {
            timestamp: Some(now),
            frame_id: SCANNER_FRAME.to_owned(),
            width: grid.width,
            height: grid.height,
            encoding: "rgb8".to_owned(),
            step: grid.width * 3,
            data: rgb.into(),
        });
    }
    channels.transform.log(&scanner_transform(rig, now));
    let elapsed = shared.started.elapsed().as_secs_f64().max(1e-3);
    let status = serde_json::json!({
        "samples": samples,
        "samples_per_second": samples as f64 / elapsed,
        "points": points,
        "voxel": voxel,
        "bytes": port.bytes,
        "bad_lines": port.bad_lines,
        "last_bad_line": port.last_bad_line,
        "rows": rows,
        "rows_expected": rows_expected,
        "pan": newest.map(|n| n.pan),
        "tilt": newest.map(|n| n.tilt),
        "distance": newest.map(|n| n.distance),
        "port": port.port,
        "range_image": image_size,
    });
    channels.status.log(status.to_string().as_bytes());
}

fn identity() -> FoxPose {
    FoxPose {
        position: Some(Vector3::default()),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }),
    }
}

/// The scanner's frame in the site's (FLU): the rig's pose, mirrored as the points are (the
/// y-mirror M turns a rotation R into M·R·M, a quaternion (x, y, z, w) into (−x, y, −z, w)).
fn scanner_transform(rig: &Rig, now: Timestamp) -> FrameTransform {
    let p = rig.pose.position;
    let q = pantilt::glam::DQuat::from_mat3(&rig.pose.rotation());
    FrameTransform {
        timestamp: Some(now),
        parent_frame_id: SITE_FRAME.to_owned(),
        child_frame_id: SCANNER_FRAME.to_owned(),
        translation: Some(Vector3 {
            x: p[0],
            y: -p[1],
            z: p[2],
        }),
        rotation: Some(Quaternion {
            x: -q.x,
            y: q.y,
            z: -q.z,
            w: q.w,
        }),
    }
}
