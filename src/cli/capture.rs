//! `pantilt capture`: opens the port (the library takes any byte stream), names the log,
//! shows the scan's progress as it goes, and says how it ended.

use std::fs::File;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use pantilt::{BadLines, Cancel, CaptureOptions, Ended, Observed, Station, Until};

use super::args::{Capture, UntilArg};
use super::convert::{open_backend, options, report};
use super::env::Env;
use super::inputs::load_rig;
use super::live::Live;

pub fn run(c: Capture, env: &Env, cancel: &Cancel, stop: &Cancel) -> Result<()> {
    let rig = load_rig(c.rig.as_deref(), cancel)?;
    let mut read = c.read.clone();
    // A capture keeps going over a mangled line (the log holds it, and the summary lists it).
    read.on_bad_line.get_or_insert(BadLines::Warn);
    let mut opts = options(&read, &c.write, c.rig.iter().cloned().collect(), cancel);
    opts.rig = rig.clone();
    let output = &c.write.output;
    let station = Station {
        path: c.port.clone(),
        rig,
        input: None,
    };
    // Everything that can be refused is, before the port is opened and the log created.
    pantilt::check_output(std::slice::from_ref(&station), output, &opts)
        .with_context(|| format!("capturing '{}' to '{}'", c.port.display(), output.display()))?;
    let log_path = (!c.no_log).then(|| c.log.clone().unwrap_or_else(|| default_log(output)));
    if let Some(log) = &log_path {
        if same_file(log, output) || same_file(log, &c.port) {
            bail!("--log '{}' is the output or the port", log.display());
        }
    }
    let send = c.send.as_deref().map(unescape);
    let mut backend = open_backend(&c.run, env)?;
    let live = match &c.live {
        Some(addr) => Some(Live::start(addr, &opts.rig, opts.frame)?),
        None => None,
    };
    let port = pantilt::open_port(&c.port, c.baud, send.as_deref())?;
    let log = match &log_path {
        Some(path) => Some((create_log(path)?, path.clone())),
        None => None,
    };
    let (name, baud) = (c.port.clone(), c.baud);
    let reopen: pantilt::Reopen = Box::new(move || {
        pantilt::open_port(&name, baud, send.as_deref()).map_err(std::io::Error::other)
    });
    let until = until_of(&c.until);
    let status = Status::new(&c.port, c.quiet);
    opts.observe = observers(
        status.as_ref().map(Status::observer),
        live.as_ref().map(Live::observer),
    );
    say_start(&c, log_path.as_deref(), live.as_ref());
    let t = Instant::now();
    let port = pantilt::Port {
        reader: port,
        name: c.port.clone(),
        reopen: Some(reopen),
        log,
    };
    let captured = pantilt::capture(
        port,
        Some(output),
        &mut backend,
        &opts,
        &CaptureOptions {
            until,
            stop: stop.clone(),
            reconnect: c.reconnect,
            on_port: Some(port_news(
                &c.port,
                status.clone(),
                live.as_ref().map(Live::port_fn),
            )),
        },
    );
    if let Some(status) = &status {
        status.bar.finish_and_clear();
    }
    if let Some(live) = live {
        live.finish();
    }
    let captured = captured
        .with_context(|| format!("capturing '{}' to '{}'", c.port.display(), output.display()))?;
    if !c.quiet {
        let reconnects = match captured.reconnects {
            0 => String::new(),
            n => format!(", the port back {n} times"),
        };
        eprintln!(
            "pantilt: capture ended: {}; {} bytes in {:.1} s{reconnects}",
            captured.ended.describe(),
            captured.bytes,
            t.elapsed().as_secs_f64()
        );
    }
    report(&captured.counts, &read, &c.write, c.quiet, t, &backend)?;
    if !c.quiet {
        say_after(&c, &captured.counts, log_path.as_deref());
    }
    match captured.ended {
        Ended::PortGone { .. } => bail!(
            "{}: the outputs hold what arrived before",
            captured.ended.describe()
        ),
        _ => Ok(()),
    }
}

/// When the capture is to end, besides Ctrl-C and the port's going.
fn until_of(until: &[UntilArg]) -> Until {
    Until {
        samples: until.iter().find_map(|u| match u {
            UntilArg::Samples(n) => Some(*n),
            _ => None,
        }),
        idle: until.iter().find_map(|u| match u {
            UntilArg::Idle(s) => Some(Duration::from_secs_f64(*s)),
            _ => None,
        }),
        done: until.contains(&UntilArg::Done),
    }
}

/// What the capture says as it starts: the port, the log, and where the live view is (said
/// even when quiet: it is where to look).
fn say_start(c: &Capture, log: Option<&Path>, live: Option<&Live>) {
    if !c.quiet {
        match log {
            Some(log) => eprintln!(
                "pantilt: capturing '{}' at {} baud, every byte to '{}'; Ctrl-C ends it",
                c.port.display(),
                c.baud,
                log.display()
            ),
            None => eprintln!(
                "pantilt: capturing '{}' at {} baud, no raw log; Ctrl-C ends it",
                c.port.display(),
                c.baud
            ),
        }
    }
    if let Some(live) = live {
        eprintln!(
            "pantilt: live view at {}: in Foxglove, Open connection > Foxglove WebSocket \
             (topics {} and more, frame '{}')",
            live.url(),
            super::live::POINTS,
            super::live::SITE_FRAME
        );
    }
}

/// What the capture says after its summary: a likely wrong baud, and where the raw log is.
fn say_after(c: &Capture, counts: &pantilt::Counts, log: Option<&Path>) {
    if counts.bad_lines > 0 && counts.bad_lines >= counts.read {
        eprintln!(
            "pantilt: hint: as many bad lines as samples: is {} baud the sketch's \
             `Serial.begin` speed? (--baud)",
            c.baud
        );
    }
    if let Some(log) = log {
        eprintln!(
            "pantilt: the raw log is '{}' (`pantilt convert` of it gives the same cloud)",
            log.display()
        );
    }
}

/// What a reconnecting capture says when its port goes and comes back (above the status
/// line, where there is one).
fn port_news(
    port: &Path,
    status: Option<Arc<Status>>,
    live: Option<Arc<dyn Fn(&'static str) + Send + Sync>>,
) -> pantilt::PortFn {
    let port = port.display().to_string();
    Arc::new(move |back: bool, why: &str| {
        if let Some(live) = &live {
            live(if back { "open" } else { "waiting" });
        }
        let line = if back {
            format!("pantilt: the port '{port}' is back; capturing on")
        } else {
            format!("pantilt: the port '{port}' went away ({why}); waiting for it to come back")
        };
        match &status {
            Some(s) => s.bar.println(line),
            None => eprintln!("{line}"),
        }
    })
}

/// One observer of the chunks from several.
fn observers(
    a: Option<pantilt::ObserveFn>,
    b: Option<pantilt::ObserveFn>,
) -> Option<pantilt::ObserveFn> {
    match (a, b) {
        (Some(a), Some(b)) => Some(Arc::new(move |o: &Observed<'_>| {
            a(o);
            b(o);
        })),
        (a, b) => a.or(b),
    }
}

/// `scan.ply` → `scan.log` (`scan.copc.laz` → `scan.log`).
fn default_log(output: &Path) -> PathBuf {
    let name = output
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let lower = name.to_lowercase();
    let stem = match lower.strip_suffix(".copc.laz") {
        Some(s) => &name[..s.len()],
        None => output
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("capture"),
    };
    output.with_file_name(format!("{stem}.log"))
}

fn same_file(a: &Path, b: &Path) -> bool {
    let canon = |p: &Path| {
        std::fs::canonicalize(p).ok().or_else(|| {
            let parent = p.parent().filter(|p| !p.as_os_str().is_empty())?;
            Some(std::fs::canonicalize(parent).ok()?.join(p.file_name()?))
        })
    };
    a == b || canon(a).is_some_and(|x| Some(x) == canon(b))
}

/// The log, new: never over a file (an earlier capture's log is the only copy of its scan).
fn create_log(path: &Path) -> Result<File> {
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)
        .map_err(|e| match e.kind() {
            std::io::ErrorKind::AlreadyExists => anyhow::anyhow!(
                "the raw log '{}' exists (an earlier capture's?): name another with --log, \
                 move it, or give --no-log",
                path.display()
            ),
            _ => {
                anyhow::Error::new(e).context(format!("creating the raw log '{}'", path.display()))
            }
        })
}

/// `\n`, `\r`, `\t` and `\\` in `--send`'s text.
fn unescape(text: &str) -> Vec<u8> {
    let mut out = Vec::new();
    let mut chars = text.chars();
    while let Some(ch) = chars.next() {
        let mapped = match ch {
            '\\' => match chars.next() {
                Some('n') => '\n',
                Some('r') => '\r',
                Some('t') => '\t',
                Some(other) => {
                    out.push(b'\\');
                    other
                }
                None => '\\',
            },
            other => other,
        };
        let mut buf = [0; 4];
        out.extend_from_slice(mapped.encode_utf8(&mut buf).as_bytes());
    }
    out
}

/// The live status line: samples, their rate, the newest sample's angles and distance.
struct Status {
    bar: ProgressBar,
    start: Instant,
    shown: Mutex<Instant>,
}

impl Status {
    fn new(port: &Path, quiet: bool) -> Option<Arc<Status>> {
        if quiet || !std::io::stderr().is_terminal() {
            return None;
        }
        let bar = ProgressBar::new_spinner().with_style(
            ProgressStyle::with_template("{spinner} {prefix} {msg} ({elapsed})").unwrap(),
        );
        bar.set_prefix(port.display().to_string());
        bar.set_message("waiting for the rig's first line");
        bar.enable_steady_tick(Duration::from_millis(120));
        Some(Arc::new(Status {
            bar,
            start: Instant::now(),
            shown: Mutex::new(Instant::now() - Duration::from_secs(1)),
        }))
    }

    fn observer(self: &Arc<Status>) -> pantilt::ObserveFn {
        let status = self.clone();
        Arc::new(move |o: &Observed<'_>| status.show(o))
    }

    fn show(&self, o: &Observed<'_>) {
        let mut shown = self.shown.lock().unwrap_or_else(|p| p.into_inner());
        if shown.elapsed() < Duration::from_millis(100) {
            return;
        }
        *shown = Instant::now();
        let Some(s) = o.samples.last() else { return };
        let rate = o.progress.samples as f64 / self.start.elapsed().as_secs_f64().max(1e-3);
        self.bar.set_message(format!(
            "{} samples ({rate:.0}/s), {} bytes; now pan {:.2} tilt {:.2} distance {}",
            o.progress.samples, o.progress.bytes, s.pan, s.tilt, s.distance
        ));
    }
}
