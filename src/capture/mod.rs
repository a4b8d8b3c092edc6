//! A live capture: a rig's byte stream (a serial port, a pseudo-terminal, a FIFO, any
//! [`Read`]) read on its own thread, every byte written to the raw log as it arrives, and
//! handed to the readers as whole lines (or whole records), so that chunks go out while the
//! scan goes on ([`Tap`]). [`capture`] converts it as [`crate::convert_files`] converts a
//! file: the outputs are the same as `convert` gives of the log afterwards, byte for byte.
//!
//! The readers see a live input's pauses as [`std::io::ErrorKind::WouldBlock`] at a line's
//! (a record's) start: the chunk read so far goes out, and the next read waits.

#[cfg(feature = "serial")]
mod port;
mod scan_end;
mod view;

#[cfg(feature = "serial")]
pub use port::{open_port, PortError};
pub use view::{LivePoint, LiveView, Newest, LIVE_VOXEL, MAX_LIVE_POINTS};

use std::collections::VecDeque;
use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread;
use std::time::{Duration, Instant};

use crate::backend::Backend;
use crate::cancel::Cancel;
use crate::convert::{self, ConvertOptions, Counts, Observed, Station};
use crate::error::Result;
use crate::io::source::{InputFormat, Source};

/// How long a chunk gathers samples once it has one, at most: what the live view lags by,
/// and few enough chunks a second (20) that a fast rig's chunks stay large.
pub const LIVE_CHUNK: Duration = Duration::from_millis(50);

/// How often a reconnecting capture tries the port again.
const RECONNECT_EVERY: Duration = Duration::from_millis(250);

/// How often the log is made durable (`fsync`): a kill loses nothing written, a power cut
/// at most this much.
const SYNC_EVERY: Duration = Duration::from_secs(1);

/// How a capture ends, besides the port going away and [`CaptureOptions::stop`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Until {
    /// Once this many samples are read (the lines already received are kept: a few more).
    pub samples: Option<u64>,
    /// Once the port has sent nothing for this long (after its first byte).
    pub idle: Option<Duration>,
    /// Once a raster scan is done: its slow axis (the one that steps once a row) has swept
    /// its range and turns back, as a sketch that starts its next pass, or parks the servo
    /// at its start, moves it. (A scan that just stops ends with `idle`.)
    pub done: bool,
}

/// Why a capture ended.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case", tag = "ended")]
pub enum Ended {
    /// [`CaptureOptions::stop`] (Ctrl-C on the command line).
    Stopped,
    /// [`Until::samples`] samples were read.
    Samples {
        /// The count asked for.
        samples: u64,
    },
    /// The raster scan was done ([`Until::done`]).
    Done,
    /// The port sent nothing for [`Until::idle`].
    Idle {
        /// Seconds of silence.
        seconds: f64,
    },
    /// The port came to its end (a FIFO's writer closed it) or failed (a USB unplug).
    PortGone {
        /// The port.
        port: PathBuf,
        /// What the system said.
        reason: String,
    },
}

impl Ended {
    /// Whether the capture ended as the user asked (not by losing its port).
    pub fn as_asked(&self) -> bool {
        !matches!(self, Ended::PortGone { .. })
    }

    /// In words, for a summary.
    pub fn describe(&self) -> String {
        match self {
            Ended::Stopped => "stopped".to_owned(),
            Ended::Samples { samples } => format!("{samples} samples read, as asked"),
            Ended::Done => "the scan was done (its slow axis turned back)".to_owned(),
            Ended::Idle { seconds } => format!("the port was silent for {seconds} s"),
            Ended::PortGone { port, reason } => {
                format!("the port '{}' went away ({reason})", port.display())
            }
        }
    }
}

/// Told, on the port's thread, when the port goes away (`false`, with why) and comes back
/// (`true`), in a reconnecting capture.
pub type PortFn = Arc<dyn Fn(bool, &str) + Send + Sync>;

/// How to capture.
#[derive(Clone, Default)]
pub struct CaptureOptions {
    /// What ends it, besides the port's end and `stop`.
    pub until: Until,
    /// Ends the capture as its port's end would: what arrived is converted and written.
    /// ([`ConvertOptions::cancel`] still cancels: nothing is written.)
    pub stop: Cancel,
    /// When the port goes away, wait for it to come back ([`capture`]'s `reopen`) and go on.
    pub reconnect: bool,
    /// Told when a reconnecting capture's port goes away and comes back.
    pub on_port: Option<PortFn>,
}

impl std::fmt::Debug for CaptureOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CaptureOptions")
            .field("until", &self.until)
            .field("reconnect", &self.reconnect)
            .finish_non_exhaustive()
    }
}

/// Opens the port again, after it went away.
pub type Reopen = Box<dyn FnMut() -> std::io::Result<Box<dyn Read + Send>> + Send>;

/// What a capture did.
#[derive(Clone, Debug)]
pub struct Captured {
    /// What the conversion read and wrote.
    pub counts: Counts,
    /// Why it ended.
    pub ended: Ended,
    /// Bytes received (all in the log, where there is one).
    pub bytes: u64,
    /// How often the port came back after it went away.
    pub reconnects: u32,
}

/// Where the tap is: for a live status line.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TapStatus {
    /// Bytes received.
    pub bytes: u64,
    /// Whether the port is open now (false while a reconnecting capture waits for it).
    pub connected: bool,
    /// How often the port came back.
    pub reconnects: u32,
}

/// How the byte stream is cut into what the readers take whole.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Framing {
    /// Text: lines (ended by LF or CR).
    Lines,
    /// Raw records of this many bytes.
    Records(usize),
}

/// The state shared by the port's thread and the readers.
struct State {
    /// Whole lines (records) not yet read.
    ready: VecDeque<u8>,
    /// Bytes after the last whole line (record).
    partial: Vec<u8>,
    /// Set once the capture ended: nothing more is taken from the port.
    ended: Option<Ended>,
    status: TapStatus,
    /// When the port last sent anything; `None` before its first byte.
    last_byte: Option<Instant>,
    log: Option<Log>,
    /// The log's write failure, which ends the capture (nothing may be lost unsaid).
    log_failed: Option<(PathBuf, std::io::Error)>,
}

struct Log {
    file: File,
    path: PathBuf,
    synced: Instant,
}

struct Shared {
    state: Mutex<State>,
    /// Told when bytes arrive or the capture ends.
    moved: Condvar,
    framing: Framing,
    port: PathBuf,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Ends the capture (the first reason holds): the partial line goes to the readers as a
    /// last line, as `convert` of the log reads it.
    fn end(&self, state: &mut State, why: Ended) {
        if state.ended.is_none() {
            let partial = std::mem::take(&mut state.partial);
            state.ready.extend(partial);
            state.ended = Some(why);
            if let Some(log) = &mut state.log {
                let _ = log.file.sync_data();
            }
        }
        self.moved.notify_all();
    }
}

impl State {
    /// Takes bytes from the port: into the log, then to the readers up to the last whole
    /// line (record).
    fn take(&mut self, bytes: &[u8], framing: Framing) {
        if let Some(log) = &mut self.log {
            if let Err(e) = log.file.write_all(bytes) {
                self.log_failed = Some((log.path.clone(), e));
            } else if log.synced.elapsed() >= SYNC_EVERY {
                let _ = log.file.sync_data();
                log.synced = Instant::now();
            }
        }
        self.status.bytes += bytes.len() as u64;
        self.last_byte = Some(Instant::now());
        let whole = match framing {
            Framing::Lines => bytes
                .iter()
                .rposition(|&b| b == b'\n' || b == b'\r')
                .map_or(0, |at| at + 1),
            Framing::Records(len) => {
                let total = self.partial.len() + bytes.len();
                (total - total % len).saturating_sub(self.partial.len())
            }
        };
        if whole > 0 {
            let partial = std::mem::take(&mut self.partial);
            self.ready.extend(partial);
            self.ready.extend(&bytes[..whole]);
        }
        self.partial.extend_from_slice(&bytes[whole..]);
    }
}

/// A live byte stream: a port read on its own thread into the log and the readers.
pub struct Tap {
    shared: Arc<Shared>,
}

impl Tap {
    /// Starts reading `port` (named `name` in messages) on its own thread, writing every
    /// byte to `log` as it arrives. With `reopen`, a port that goes away is opened again
    /// until it comes back or the capture is stopped.
    pub fn start(
        port: Box<dyn Read + Send>,
        name: &Path,
        log: Option<(File, PathBuf)>,
        framing: Framing,
        reopen: Option<(Reopen, Option<PortFn>)>,
    ) -> Tap {
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                ready: VecDeque::new(),
                partial: Vec::new(),
                ended: None,
                status: TapStatus {
                    connected: true,
                    ..TapStatus::default()
                },
                last_byte: None,
                log: log.map(|(file, path)| Log {
                    file,
                    path,
                    synced: Instant::now(),
                }),
                log_failed: None,
            }),
            moved: Condvar::new(),
            framing,
            port: name.to_owned(),
        });
        let on_thread = shared.clone();
        // Detached: a read blocked on a silent FIFO cannot be interrupted; it ends at the
        // port's next byte, or with the process.
        thread::spawn(move || read_port(port, reopen, &on_thread));
        Tap { shared }
    }

    /// Ends the capture (as `why` says) unless it has ended already.
    pub fn stop(&self, why: Ended) {
        let mut state = self.shared.lock();
        self.shared.end(&mut state, why);
    }

    /// Where it is now.
    pub fn status(&self) -> TapStatus {
        self.shared.lock().status
    }

    /// Why it ended, once it has.
    pub fn ended(&self) -> Option<Ended> {
        self.shared.lock().ended.clone()
    }

    /// The bytes, as the readers take them: whole lines (records), a pause at a line's start
    /// as `WouldBlock` once a chunk has gathered for [`LIVE_CHUNK`], the end once the capture
    /// ended (by `stop`, `until`, or the port).
    pub fn reader(&self, stop: &Cancel, until: Until) -> LiveReader {
        LiveReader {
            shared: self.shared.clone(),
            stop: stop.clone(),
            idle: until.idle,
            gathering: None,
        }
    }
}

/// The port's thread: reads until the capture ends, the port goes away (and does not come
/// back), or the log fails.
fn read_port(
    mut port: Box<dyn Read + Send>,
    mut reopen: Option<(Reopen, Option<PortFn>)>,
    shared: &Shared,
) {
    let mut buf = vec![0u8; 64 << 10];
    loop {
        let got = port.read(&mut buf);
        let mut state = shared.lock();
        if state.ended.is_some() {
            return; // what arrives after the end is not the capture's
        }
        let gone = match got {
            Ok(0) => "it came to its end".to_owned(),
            Ok(n) => {
                state.take(&buf[..n], shared.framing);
                if let Some((path, e)) = state.log_failed.take() {
                    let why = Ended::PortGone {
                        port: shared.port.clone(),
                        reason: format!("the log '{}' could not be written: {e}", path.display()),
                    };
                    shared.end(&mut state, why);
                    return;
                }
                shared.moved.notify_all();
                continue;
            }
            Err(e) if is_wait(&e) => continue,
            Err(e) => e.to_string(),
        };
        let Some((open, told)) = reopen.as_mut() else {
            let why = Ended::PortGone {
                port: shared.port.clone(),
                reason: gone,
            };
            shared.end(&mut state, why);
            return;
        };
        state.status.connected = false;
        drop(state);
        drop(port);
        if let Some(tell) = told {
            tell(false, &gone);
        }
        port = loop {
            thread::sleep(RECONNECT_EVERY);
            if shared.lock().ended.is_some() {
                return;
            }
            if let Ok(p) = open() {
                break p;
            }
        };
        let mut state = shared.lock();
        state.status.connected = true;
        state.status.reconnects += 1;
        drop(state);
        if let Some(tell) = told {
            tell(true, "");
        }
    }
}

/// A read that only waited (a port's timeout, a signal, a non-blocking FIFO with no data).
fn is_wait(e: &std::io::Error) -> bool {
    use std::io::ErrorKind::{Interrupted, TimedOut, WouldBlock};
    matches!(e.kind(), TimedOut | Interrupted | WouldBlock)
}

/// The readers' side of a [`Tap`].
pub struct LiveReader {
    shared: Arc<Shared>,
    stop: Cancel,
    idle: Option<Duration>,
    /// When the chunk being read got its first bytes.
    gathering: Option<Instant>,
}

impl Read for LiveReader {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if buf.is_empty() {
            return Ok(0);
        }
        let shared = self.shared.clone();
        let mut state = shared.lock();
        loop {
            if !state.ready.is_empty() {
                let n = buf.len().min(state.ready.len());
                for (b, r) in buf.iter_mut().zip(state.ready.drain(..n)) {
                    *b = r;
                }
                self.gathering.get_or_insert_with(Instant::now);
                return Ok(n);
            }
            if state.ended.is_some() {
                return Ok(0);
            }
            if self.stop.is_cancelled() {
                shared.end(&mut state, Ended::Stopped);
                continue;
            }
            if let (Some(idle), Some(last)) = (self.idle, state.last_byte) {
                if last.elapsed() >= idle {
                    let seconds = idle.as_secs_f64();
                    shared.end(&mut state, Ended::Idle { seconds });
                    continue;
                }
            }
            // A chunk that has gathered long enough goes out now.
            let mut wait = Duration::from_millis(50);
            if let Some(since) = self.gathering {
                match LIVE_CHUNK.checked_sub(since.elapsed()) {
                    Some(left) if !left.is_zero() => wait = wait.min(left),
                    _ => {
                        self.gathering = None;
                        return Err(std::io::ErrorKind::WouldBlock.into());
                    }
                }
            }
            state = shared
                .moved
                .wait_timeout(state, wait)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }
}

/// A capture's input: the port, what opens it again, and the raw log its bytes go to.
pub struct Port {
    /// The byte stream (a serial port, a FIFO, a pipe).
    pub reader: Box<dyn Read + Send>,
    /// Its name in messages, and an input no output may be.
    pub name: PathBuf,
    /// Opens it again after it went away (with [`CaptureOptions::reconnect`]).
    pub reopen: Option<Reopen>,
    /// The raw log, open for writing, and its path.
    pub log: Option<(File, PathBuf)>,
}

/// Captures `port` into `output` as [`convert::convert_files`] converts a scan with `opts`,
/// writing every byte received to the port's log as it arrives, until `capture` says (or the
/// port goes away). The outputs are committed at the end, as `convert`'s are; the log is
/// written as it goes. With no `output` the points are only observed
/// ([`ConvertOptions::observe`]).
pub fn capture(
    port: Port,
    output: Option<&Path>,
    backend: &mut Backend,
    opts: &ConvertOptions,
    capture: &CaptureOptions,
) -> Result<Captured> {
    let Port {
        reader: port,
        name,
        reopen,
        log,
    } = port;
    let name = name.as_path();
    let framing = match opts.input.resolved_format(name) {
        InputFormat::Raw => {
            Framing::Records(opts.input.layout.clone().unwrap_or_default().record_len())
        }
        InputFormat::Text => Framing::Lines,
    };
    let reopen = reopen
        .filter(|_| capture.reconnect)
        .map(|r| (r, capture.on_port.clone()));
    let tap = Tap::start(port, name, log, framing, reopen);
    let reader = Mutex::new(Some(tap.reader(&capture.stop, capture.until)));
    let station = Station {
        path: name.to_owned(),
        rig: opts.rig.clone(),
        input: None,
    };
    let mut opts = opts.clone();
    if let Some(most) = capture.until.samples {
        // The progress after each chunk ends the capture at the count.
        let (inner, stop) = (
            opts.progress.take(),
            Tap {
                shared: tap.shared.clone(),
            },
        );
        opts.progress = Some(Arc::new(move |p| {
            if p.samples >= most {
                stop.stop(Ended::Samples { samples: most });
            }
            if let Some(inner) = &inner {
                inner(p);
            }
        }));
    }
    if capture.until.done {
        // Each chunk's angles, in order, as they are converted.
        let (inner, stop) = (
            opts.observe.take(),
            Tap {
                shared: tap.shared.clone(),
            },
        );
        let end = Mutex::new(scan_end::ScanEnd::default());
        opts.observe = Some(Arc::new(move |o: &Observed<'_>| {
            let mut end = end.lock().unwrap_or_else(|p| p.into_inner());
            if o.samples.iter().any(|s| end.push(s.pan, s.tilt)) {
                stop.stop(Ended::Done);
            }
            if let Some(inner) = &inner {
                inner(o);
            }
        }));
    }
    let counts = convert::convert_stations(&[station], output, backend, &opts, |_, input, rig| {
        let reader = reader.lock().unwrap().take().expect("one live input");
        let (name, input) = (name.to_owned(), input.for_rig(rig));
        Box::new(move || Source::from_reader(reader, &name, &input))
    })?;
    let ended = tap.ended().unwrap_or_else(|| Ended::PortGone {
        port: name.to_owned(),
        reason: "it came to its end".to_owned(),
    });
    let status = tap.status();
    Ok(Captured {
        counts,
        ended,
        bytes: status.bytes,
        reconnects: status.reconnects,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> State {
        State {
            ready: VecDeque::new(),
            partial: Vec::new(),
            ended: None,
            status: TapStatus::default(),
            last_byte: None,
            log: None,
            log_failed: None,
        }
    }

    #[test]
    fn lines_go_out_whole() {
        let mut s = state();
        s.take(b"pan,tilt,dist\n1,2", Framing::Lines);
        assert_eq!(
            s.ready.iter().copied().collect::<Vec<_>>(),
            b"pan,tilt,dist\n"
        );
        assert_eq!(s.partial, b"1,2");
        s.take(b",3\r", Framing::Lines);
        assert_eq!(s.ready.len(), 14 + 6);
        assert!(s.partial.is_empty());
        s.take(b"\n", Framing::Lines); // the LF of a CRLF split across two reads
        assert_eq!(s.ready.len(), 14 + 7);
    }

    #[test]
    fn records_go_out_whole() {
        let mut s = state();
        s.take(&[0; 5], Framing::Records(4));
        assert_eq!((s.ready.len(), s.partial.len()), (4, 1));
        s.take(&[0; 2], Framing::Records(4));
        assert_eq!((s.ready.len(), s.partial.len()), (4, 3));
        s.take(&[0; 9], Framing::Records(4));
        assert_eq!((s.ready.len(), s.partial.len()), (16, 0));
    }
}
