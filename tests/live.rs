//! Live capture (`pantilt capture`), as a hobby rig's serial port delivers a scan: a
//! pseudo-terminal pair stands for the port, its master end replays a generated serial log
//! line by line at a set rate (banners, a board reset mid-way that prints its banner and
//! header again, a mangled line, bytes that are not UTF-8 as a wrong baud gives, CRLF). The
//! capture's outputs must equal `convert`'s of the log it wrote, the log must be every byte
//! sent, and every way a capture ends must keep what arrived.

use crate::common;

use std::io::{BufRead, BufReader, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::common::{rng, run_cli};
use rand::rngs::StdRng;
use rand::Rng;
use serialport::{SerialPort, TTYPort};

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    vec![
        common::cpu(
            "a_capture_writes_what_convert_of_its_log_writes",
            a_capture_writes_what_convert_of_its_log_writes,
        ),
        common::cpu(
            "raw_records_are_captured_whole",
            raw_records_are_captured_whole,
        ),
        common::cpu(
            "an_unplug_keeps_what_arrived_and_fails",
            an_unplug_keeps_what_arrived_and_fails,
        ),
        common::cpu(
            "a_reconnecting_capture_goes_on_after_an_unplug",
            a_reconnecting_capture_goes_on_after_an_unplug,
        ),
        common::cpu(
            "ctrl_c_ends_a_capture_with_its_outputs",
            ctrl_c_ends_a_capture_with_its_outputs,
        ),
        common::cpu(
            "a_killed_capture_leaves_its_log_complete",
            a_killed_capture_leaves_its_log_complete,
        ),
        common::cpu(
            "until_samples_and_idle_end_a_capture",
            until_samples_and_idle_end_a_capture,
        ),
        common::cpu(
            "chunks_go_out_while_the_scan_goes_on",
            chunks_go_out_while_the_scan_goes_on,
        ),
        common::cpu(
            "until_done_ends_a_raster_within_a_row_of_its_end",
            until_done_ends_a_raster_within_a_row_of_its_end,
        ),
        common::cpu(
            "a_wrong_baud_is_named_as_the_likely_cause",
            a_wrong_baud_is_named_as_the_likely_cause,
        ),
        common::cpu("the_live_demo_plays_and_captures_its_room", the_live_demo),
        common::cpu(
            "bad_ports_are_refused_before_anything_is_written",
            bad_ports,
        ),
    ]
}

/// The range of a ray from the origin to the inside of a 6 × 4 × 2.5 m room around it
/// (pan and tilt in degrees): what a rig in the middle of a room measures.
fn room(pan: f64, tilt: f64) -> f64 {
    let (a, b) = (pan.to_radians(), tilt.to_radians());
    let d = [b.cos() * a.cos(), b.cos() * a.sin(), b.sin()];
    let half = [3.0, 2.0, 1.25];
    (0..3)
        .filter(|&i| d[i].abs() > 1e-9)
        .map(|i| half[i] / d[i].abs())
        .fold(f64::INFINITY, f64::min)
}

/// A serpentine scan's serial log as a sketch prints it: its banner, a header, one line a
/// sample (centimetres), CRLF; a board reset mid-way (the banner and header again), a line
/// the link mangled, a burst of bytes that are not UTF-8. Returns the lines (each with its
/// line end) and how many are samples.
fn serial_log(rng: &mut StdRng, rows: usize, cols: usize) -> (Vec<Vec<u8>>, usize) {
    let banner = [
        b"LIDAR-Lite pan/tilt scanner v0.3\r\n".to_vec(),
        b"Send any key to start...\r\n".to_vec(),
    ];
    let mut lines: Vec<Vec<u8>> = banner.to_vec();
    lines.push(b"pan,tilt,distance\r\n".to_vec());
    let reset_at = rows / 2;
    let mut samples = 0;
    for r in 0..rows {
        if r == reset_at {
            lines.extend(banner.iter().cloned());
            lines.push(b"pan,tilt,distance\r\n".to_vec());
        }
        let tilt = -30.0 + 60.0 * r as f64 / (rows - 1) as f64;
        for c in 0..cols {
            let c = if r % 2 == 0 { c } else { cols - 1 - c };
            let pan = -90.0 + 180.0 * c as f64 / (cols - 1) as f64;
            let cm = (room(pan, tilt) * 100.0 + rng.random_range(-1.0..1.0)).round();
            lines.push(format!("{pan:.1},{tilt:.1},{cm}\r\n").into_bytes());
            samples += 1;
        }
        if r == rows / 3 {
            lines.push(b"12.5,3\xff\xfe,2\r\n".to_vec()); // a wrong baud's burst
            lines.push(b"45.0,-1".to_vec()); // mangled: the rest of the line lost...
            lines.push(b"0.5,ERR\r\n".to_vec()); // ...into the next one's
        }
    }
    (lines, samples)
}

/// A pseudo-terminal pair: the master end (the rig) and the path of the slave end (the
/// port the capture opens).
fn port() -> (TTYPort, PathBuf) {
    // Made while no child of this file's tests is spawned, and closed on exec at once: a
    // child that inherited the master would hold the "cable" plugged in.
    let _spawning = SPAWN.lock().unwrap_or_else(|p| p.into_inner());
    let (mut master, slave) = TTYPort::pair().expect("a pseudo-terminal pair");
    for fd in [master.as_raw_fd(), slave.as_raw_fd()] {
        // SAFETY: fcntl on descriptors this process owns, open for the call.
        assert_eq!(
            unsafe { libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) },
            0
        );
    }
    let path = PathBuf::from(slave.name().expect("the slave end has a name"));
    drop(slave);
    master.set_timeout(Duration::from_millis(200)).unwrap();
    (master, path)
}

/// Writes `lines` to the rig's end at `rate` lines a second; stops early (returning how
/// many lines were written whole) when nobody reads for 5 s.
fn replay(master: &mut TTYPort, lines: &[Vec<u8>], rate: f64) -> usize {
    let t = Instant::now();
    for (i, line) in lines.iter().enumerate() {
        let mut at = 0;
        let stuck = Instant::now();
        while at < line.len() {
            match master.write(&line[at..]) {
                Ok(n) => at += n,
                Err(_) if stuck.elapsed() < Duration::from_secs(5) => {}
                Err(_) => return i,
            }
        }
        let due = Duration::from_secs_f64((i + 1) as f64 / rate);
        if let Some(wait) = due.checked_sub(t.elapsed()) {
            std::thread::sleep(wait);
        }
    }
    lines.len()
}

/// Held while a pseudo-terminal pair is made, and while a child is spawned.
static SPAWN: Mutex<()> = Mutex::new(());

/// A capture running: the child, and its stderr as it comes.
struct Running {
    child: Child,
    stderr: Arc<Mutex<String>>,
    lines: Receiver<String>,
}

/// Starts `pantilt capture ARGS` in `dir` and waits until it says it captures (the port is
/// open).
fn start(args: &[&str], dir: &Path) -> Running {
    let spawning = SPAWN.lock().unwrap_or_else(|p| p.into_inner());
    let mut child = Command::new(env!("CARGO_BIN_EXE_pantilt"))
        .arg("capture")
        .args(args)
        .current_dir(dir)
        .stderr(Stdio::piped())
        .spawn()
        .expect("the pantilt binary runs");
    drop(spawning);
    let stderr = Arc::new(Mutex::new(String::new()));
    let (tx, lines) = channel();
    let (pipe, all) = (child.stderr.take().unwrap(), stderr.clone());
    std::thread::spawn(move || {
        for line in BufReader::new(pipe).lines().map_while(Result::ok) {
            all.lock().unwrap().push_str(&format!("{line}\n"));
            let _ = tx.send(line);
        }
    });
    let mut running = Running {
        child,
        stderr,
        lines,
    };
    running.wait_for("capturing");
    running
}

impl Running {
    /// Waits (up to 30 s) for a line of stderr that holds `text`.
    fn wait_for(&mut self, text: &str) {
        let deadline = Instant::now() + Duration::from_secs(30);
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            match self.lines.recv_timeout(left) {
                Ok(line) if line.contains(text) => return,
                Ok(_) => {}
                Err(_) => break,
            }
        }
        let _ = self.child.kill();
        panic!(
            "no '{text}' from the capture: {}",
            self.stderr.lock().unwrap()
        );
    }

    /// Waits (up to 60 s) for it to exit; (success, stderr).
    fn finish(mut self) -> (bool, String) {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                // The reader thread has the rest of stderr once the pipe closes.
                std::thread::sleep(Duration::from_millis(100));
                return (status.success(), self.stderr.lock().unwrap().clone());
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("the capture did not end: {}", self.stderr.lock().unwrap());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn signal(&self, signal: &str) {
        let ok = Command::new("kill")
            .args([signal, &self.child.id().to_string()])
            .status()
            .unwrap()
            .success();
        assert!(ok, "kill {signal}");
    }
}

fn bytes(lines: &[Vec<u8>]) -> Vec<u8> {
    lines.concat()
}

/// `pantilt convert LOG -o OUT` with `args`, which must succeed.
fn convert(log: &Path, out: &str, args: &[&str], dir: &Path) {
    let log = log.to_str().unwrap();
    let mut all = vec!["convert", log, "-o", out];
    all.extend_from_slice(args);
    let (ok, _, err) = run_cli(&all, dir);
    assert!(ok, "convert of the log: {err}");
}

fn same_file(a: &Path, b: &Path) {
    let (x, y) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
    assert!(
        x == y,
        "'{}' ({} bytes) and '{}' ({} bytes) differ",
        a.display(),
        x.len(),
        b.display(),
        y.len()
    );
}

fn a_capture_writes_what_convert_of_its_log_writes() {
    let (mut rng, _) = rng("a_capture_writes_what_convert_of_its_log_writes");
    let dir = tempfile::tempdir().unwrap();
    let (lines, samples) = serial_log(&mut rng, 24, 37);
    let (mut master, path) = port();
    let rig = dir.path().join("rig.toml");
    std::fs::write(&rig, "distance_unit = \"cm\"\n").unwrap();
    let p = path.to_str().unwrap();
    let running = start(
        &[
            p, "--baud", "57600", "--rig", "rig.toml", "-o", "scan.ply", "--until", "idle=1",
        ],
        dir.path(),
    );
    let sent = replay(&mut master, &lines, 3000.0);
    let (ok, err) = running.finish();
    assert_eq!(sent, lines.len(), "{err}");
    assert!(ok, "{err}");
    assert!(err.contains("silent for 1 s"), "{err}");
    // Every byte sent, in the log: what a wrong baud sent too.
    let log = dir.path().join("scan.log");
    assert_eq!(std::fs::read(&log).unwrap(), bytes(&lines));
    assert!(err.contains(&format!("read {samples}")), "{err}");
    // The wrong baud's line, the two the link joined into one, and the reset's banner (two
    // lines): warned and counted.
    assert!(err.contains(", 4 bad lines"), "{err}");
    // The same cloud from the log, as convert reads it with the capture's defaults.
    convert(
        &log,
        "again.ply",
        &["--rig", "rig.toml", "--on-bad-line", "warn"],
        dir.path(),
    );
    same_file(&dir.path().join("scan.ply"), &dir.path().join("again.ply"));
    // And the points are the room's: each within a centimetre and its rounding of the wall.
    let points = common::read_ply(&dir.path().join("scan.ply"));
    assert_eq!(points.len(), samples);
    for p in &points {
        let (x, y, z) = (p["x"], p["y"], p["z"]);
        let (pan, tilt) = (y.atan2(x).to_degrees(), z.atan2(x.hypot(y)).to_degrees());
        let r = (x * x + y * y + z * z).sqrt();
        assert!((r - room(pan, tilt)).abs() < 0.016, "{x} {y} {z}");
    }
}

fn raw_records_are_captured_whole() {
    let (mut rng, _) = rng("raw_records_are_captured_whole");
    let dir = tempfile::tempdir().unwrap();
    // distance:u16 (mm), pan:i16, tilt:i16 (centidegrees): 6-byte records, written in pieces
    // that cut records anywhere.
    let mut stream = Vec::new();
    let n = 3000;
    for i in 0..n {
        let (pan, tilt) = (
            -90.0 + 180.0 * (i % 60) as f64 / 59.0,
            -30.0 + (i / 60) as f64,
        );
        let mm = (room(pan, tilt) * 1000.0).round() as u16;
        stream.extend_from_slice(&mm.to_le_bytes());
        stream.extend_from_slice(&((pan * 100.0).round() as i16).to_le_bytes());
        stream.extend_from_slice(&((tilt * 100.0).round() as i16).to_le_bytes());
    }
    let mut pieces = Vec::new();
    let mut at = 0;
    while at < stream.len() {
        let len = rng.random_range(1..200).min(stream.len() - at);
        pieces.push(stream[at..at + len].to_vec());
        at += len;
    }
    let rig = dir.path().join("rig.toml");
    std::fs::write(
        &rig,
        "distance_unit = \"mm\"\npan_scale = 0.01\ntilt_scale = 0.01\n",
    )
    .unwrap();
    let (mut master, path) = port();
    let layout = "distance:u16,pan:i16,tilt:i16";
    let p = path.to_str().unwrap();
    let args = [p, "--layout", layout, "--rig", "rig.toml", "-o", "scan.ply"];
    let running = start(&[&args[..], &["--until", "idle=1"]].concat(), dir.path());
    assert_eq!(replay(&mut master, &pieces, 2000.0), pieces.len());
    let (ok, err) = running.finish();
    assert!(ok, "{err}");
    let log = dir.path().join("scan.log");
    assert_eq!(std::fs::read(&log).unwrap(), stream);
    assert!(err.contains(&format!("read {n}")), "{err}");
    convert(
        &log,
        "again.ply",
        &["--layout", layout, "--rig", "rig.toml"],
        dir.path(),
    );
    same_file(&dir.path().join("scan.ply"), &dir.path().join("again.ply"));
}

fn an_unplug_keeps_what_arrived_and_fails() {
    let (mut rng, _) = rng("an_unplug_keeps_what_arrived_and_fails");
    let dir = tempfile::tempdir().unwrap();
    let (lines, _) = serial_log(&mut rng, 10, 20);
    let (mut master, path) = port();
    let p = path.to_str().unwrap();
    let running = start(&[p, "-o", "scan.xyz"], dir.path());
    let half = lines.len() / 2;
    assert_eq!(replay(&mut master, &lines[..half], 5000.0), half);
    std::thread::sleep(Duration::from_millis(300));
    drop(master); // the USB cable pulled
    let (ok, err) = running.finish();
    assert!(!ok, "an unplug is a failure: {err}");
    assert!(err.contains(&format!("the port '{p}' went away")), "{err}");
    assert!(err.contains("the outputs hold what arrived"), "{err}");
    let log = dir.path().join("scan.log");
    assert_eq!(std::fs::read(&log).unwrap(), bytes(&lines[..half]));
    convert(&log, "again.xyz", &["--on-bad-line", "warn"], dir.path());
    same_file(&dir.path().join("scan.xyz"), &dir.path().join("again.xyz"));
    assert!(
        std::fs::metadata(dir.path().join("scan.xyz"))
            .unwrap()
            .len()
            > 0
    );
}

fn a_reconnecting_capture_goes_on_after_an_unplug() {
    let (mut rng, _) = rng("a_reconnecting_capture_goes_on_after_an_unplug");
    let dir = tempfile::tempdir().unwrap();
    let (lines, _) = serial_log(&mut rng, 10, 20);
    // The port by a stable name, as udev's /dev/serial/by-id links are: a new pair behind it
    // after the unplug.
    let link = dir.path().join("rig-port");
    let (mut master, path) = port();
    std::os::unix::fs::symlink(&path, &link).unwrap();
    let running_args = [
        "rig-port",
        "-o",
        "scan.ply",
        "--reconnect",
        "--until",
        "idle=2",
    ];
    let mut running = start(&running_args, dir.path());
    let half = lines.len() / 2;
    assert_eq!(replay(&mut master, &lines[..half], 5000.0), half);
    std::thread::sleep(Duration::from_millis(300));
    drop(master);
    running.wait_for("went away");
    let (mut master, path) = port();
    let relinked = dir.path().join("rig-port.new");
    std::os::unix::fs::symlink(&path, &relinked).unwrap();
    std::fs::rename(&relinked, &link).unwrap();
    running.wait_for("is back");
    assert_eq!(
        replay(&mut master, &lines[half..], 5000.0),
        lines.len() - half
    );
    let (ok, err) = running.finish();
    assert!(ok, "{err}");
    assert!(
        err.contains("the port back 1 times") || err.contains("back 1 time"),
        "{err}"
    );
    let log = dir.path().join("scan.log");
    assert_eq!(std::fs::read(&log).unwrap(), bytes(&lines));
    convert(&log, "again.ply", &["--on-bad-line", "warn"], dir.path());
    same_file(&dir.path().join("scan.ply"), &dir.path().join("again.ply"));
}

fn ctrl_c_ends_a_capture_with_its_outputs() {
    let (mut rng, _) = rng("ctrl_c_ends_a_capture_with_its_outputs");
    let dir = tempfile::tempdir().unwrap();
    let (lines, _) = serial_log(&mut rng, 10, 20);
    let (mut master, path) = port();
    let running = start(&[path.to_str().unwrap(), "-o", "scan.las"], dir.path());
    let some = 60;
    assert_eq!(replay(&mut master, &lines[..some], 2000.0), some);
    std::thread::sleep(Duration::from_millis(300));
    running.signal("-INT");
    let (ok, err) = running.finish();
    assert!(ok, "Ctrl-C ends a capture as asked: {err}");
    assert!(err.contains("capture ended: stopped"), "{err}");
    let log = dir.path().join("scan.log");
    assert_eq!(std::fs::read(&log).unwrap(), bytes(&lines[..some]));
    convert(&log, "again.las", &["--on-bad-line", "warn"], dir.path());
    same_file(&dir.path().join("scan.las"), &dir.path().join("again.las"));
}

fn a_killed_capture_leaves_its_log_complete() {
    let (mut rng, _) = rng("a_killed_capture_leaves_its_log_complete");
    let dir = tempfile::tempdir().unwrap();
    let (lines, _) = serial_log(&mut rng, 10, 20);
    let (mut master, path) = port();
    let running = start(&[path.to_str().unwrap(), "-o", "scan.ply"], dir.path());
    let some = 100;
    assert_eq!(replay(&mut master, &lines[..some], 2000.0), some);
    let log = dir.path().join("scan.log");
    let want = bytes(&lines[..some]);
    // The bytes cross the pseudo-terminal, then the log is written at once: within a second.
    let t = Instant::now();
    while std::fs::metadata(&log).map_or(0, |m| m.len()) < want.len() as u64
        && t.elapsed() < Duration::from_secs(10)
    {
        std::thread::sleep(Duration::from_millis(10));
    }
    running.signal("-KILL");
    let (ok, _) = running.finish();
    assert!(!ok);
    assert_eq!(std::fs::read(&log).unwrap(), want);
    // No output was committed (a kill leaves the hidden partial file, as any killed run).
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !(n.starts_with('.') && n.ends_with(".partial")))
        .collect();
    assert_eq!(names, ["scan.log"]);
}

fn until_samples_and_idle_end_a_capture() {
    let (mut rng, _) = rng("until_samples_and_idle_end_a_capture");
    let dir = tempfile::tempdir().unwrap();
    let (lines, _) = serial_log(&mut rng, 20, 30);
    let (mut master, path) = port();
    let p = path.to_str().unwrap();
    let running = start(&[p, "-o", "scan.ply", "--until", "samples=200"], dir.path());
    let written = replay(&mut master, &lines, 2000.0);
    let (ok, err) = running.finish();
    assert!(ok, "{err}");
    assert!(err.contains("200 samples read, as asked"), "{err}");
    let read: u64 = err
        .split("read ")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or_else(|| panic!("{err}"));
    // Stopped at the chunk that reached the count: at 2 000 lines a second and a chunk every
    // 50 ms, within about 100 more.
    assert!((200..800).contains(&read), "{read} samples: {err}");
    assert!(written < lines.len() || read < 600);
    let log = dir.path().join("scan.log");
    convert(&log, "again.ply", &["--on-bad-line", "warn"], dir.path());
    same_file(&dir.path().join("scan.ply"), &dir.path().join("again.ply"));
    drop(master);

    // --until idle=1: a second after the last line, not at the first pause of a slow rig.
    let dir = tempfile::tempdir().unwrap();
    let (mut master, path) = port();
    let p = path.to_str().unwrap();
    let running = start(&[p, "-o", "scan.ply", "--until", "idle=1"], dir.path());
    replay(&mut master, &lines[..30], 100.0);
    std::thread::sleep(Duration::from_millis(600)); // a pause shorter than the idle time
    replay(&mut master, &lines[30..60], 100.0);
    let last = Instant::now();
    let (ok, err) = running.finish();
    let after = last.elapsed().as_secs_f64();
    assert!(ok, "{err}");
    assert!(
        (0.9..4.0).contains(&after),
        "ended {after:.2} s after the last line"
    );
    let log = dir.path().join("scan.log");
    assert_eq!(std::fs::read(&log).unwrap(), bytes(&lines[..60]));
}

/// The library's live source: chunks reach the observer while the port is still open.
fn chunks_go_out_while_the_scan_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let (reader, mut writer) = std::io::pipe().unwrap();
    let seen = Arc::new(Mutex::new(0usize));
    let on_chunk = seen.clone();
    let opts = pantilt::ConvertOptions {
        input: pantilt::InputOptions {
            bad_lines: pantilt::BadLines::Warn,
            ..Default::default()
        },
        observe: Some(Arc::new(move |o: &pantilt::Observed<'_>| {
            *on_chunk.lock().unwrap() += o.points.len();
        })),
        ..Default::default()
    };
    let stop = pantilt::Cancel::new();
    let capture = pantilt::CaptureOptions {
        stop: stop.clone(),
        ..Default::default()
    };
    let out = dir.path().join("live.ply");
    let thread_out = out.clone();
    let job = std::thread::spawn(move || {
        let mut backend = pantilt::Backend::cpu();
        let port = pantilt::Port {
            reader: Box::new(reader),
            name: "pipe".into(),
            reopen: None,
            log: None,
        };
        pantilt::capture(port, Some(&thread_out), &mut backend, &opts, &capture)
    });
    writer.write_all(b"pan,tilt,distance\n").unwrap();
    for round in 1..=3 {
        for i in 0..50 {
            writeln!(writer, "{},{},{}", i, round, 2.0).unwrap();
        }
        // Each round is seen before the next is sent, the pipe still open.
        let t = Instant::now();
        while *seen.lock().unwrap() < round * 50 && t.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(*seen.lock().unwrap(), round * 50, "round {round}");
    }
    assert!(!out.exists(), "the output appears at the end");
    stop.cancel();
    let captured = job.join().unwrap().unwrap();
    assert_eq!(captured.ended, pantilt::Ended::Stopped);
    assert_eq!(captured.counts.written, 150);
    assert!(out.exists());
    drop(writer);
}

fn until_done_ends_a_raster_within_a_row_of_its_end() {
    let dir = tempfile::tempdir().unwrap();
    // A sketch that scans its serpentine raster over and over: pan fast, tilt slow.
    let (rows, cols) = (8, 61);
    let mut lines = vec![b"pan,tilt,distance\n".to_vec()];
    for _pass in 0..2 {
        for r in 0..rows {
            let tilt = 20.0 - 4.0 * r as f64;
            for c in 0..cols {
                let c = if r % 2 == 0 { c } else { cols - 1 - c };
                let pan = -60.0 + 2.0 * c as f64;
                lines.push(format!("{pan},{tilt},{:.3}\n", room(pan, tilt)).into_bytes());
            }
        }
    }
    let (mut master, path) = port();
    let p = path.to_str().unwrap();
    let running = start(&[p, "-o", "scan.ply", "--until", "done"], dir.path());
    replay(&mut master, &lines, 400.0);
    let (ok, err) = running.finish();
    assert!(ok, "{err}");
    assert!(err.contains("the scan was done"), "{err}");
    let read: usize = err
        .split("read ")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or_else(|| panic!("{err}"));
    // The first sample of the next pass is what tells; a chunk is at most 50 ms (20 samples
    // at 400 a second) and a row is 61.
    let pass = rows * cols;
    assert!(
        (pass + 1..=pass + cols).contains(&read),
        "{read} of a pass of {pass}: {err}"
    );
}

fn the_live_demo() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, out, err) = run_cli(
        &[
            "demo",
            "--live",
            "127.0.0.1:0",
            "--rate",
            "40000",
            "--out-dir",
            "d",
        ],
        dir.path(),
    );
    assert!(ok, "{out}{err}");
    assert!(err.contains("live view at ws://127.0.0.1:"), "{err}");
    assert!(out.contains("samples at 40000 a second"), "{out}");
    // The whole scan, captured as a rig's would be: every sample a point of the room.
    let points = common::read_ply(&dir.path().join("d/live.ply"));
    assert_eq!(points.len(), 361 * 121);
    assert!(
        err.contains(&format!("{} samples read, as asked", 361 * 121)),
        "{err}"
    );
}

/// Bytes a port read at the wrong speed gives: framing noise with the odd newline.
fn wrong_baud_noise(rng: &mut StdRng, n: usize) -> Vec<Vec<u8>> {
    (0..n)
        .map(|_| {
            let mut line: Vec<u8> = (0..rng.random_range(5..30))
                .map(|_| [0x80, 0xfe, 0xf0, 0x30, 0x2c, 0xe0, 0x9f, 0x00][rng.random_range(0..8)])
                .collect();
            line.push(b'\n');
            line
        })
        .collect()
}

fn a_wrong_baud_is_named_as_the_likely_cause() {
    let (mut rng, _) = rng("a_wrong_baud_is_named_as_the_likely_cause");
    let dir = tempfile::tempdir().unwrap();
    // All noise: no header ever comes, and the error says why that may be.
    let (mut master, path) = port();
    let p = path.to_str().unwrap();
    let running = start(&[p, "-o", "scan.ply", "--until", "idle=1"], dir.path());
    let noise = wrong_baud_noise(&mut rng, 200);
    replay(&mut master, &noise, 5000.0);
    let (ok, err) = running.finish();
    assert!(
        !ok && err.contains("serial port read at the wrong speed"),
        "{err}"
    );
    // The sketch's header came at the right speed after a reset, the rest at the wrong one:
    // as many bad lines as samples, and the hint says which flag to check.
    let (mut master, path) = port();
    let p = path.to_str().unwrap();
    let running = start(&[p, "-o", "again.ply", "--until", "idle=1"], dir.path());
    let mut lines = vec![b"pan,tilt,distance\n".to_vec(), b"1,2,3\n".to_vec()];
    lines.extend(wrong_baud_noise(&mut rng, 50));
    replay(&mut master, &lines, 5000.0);
    let (ok, err) = running.finish();
    assert!(ok, "{err}");
    assert!(
        err.contains("read 1,") && err.contains("is 115200 baud the sketch's"),
        "{err}"
    );
}

fn bad_ports() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let nothing_written = |what: &str| {
        let names: Vec<_> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n != "scan.csv" && n != "fifo" && n != "scan.log.old")
            .collect();
        assert!(names.is_empty(), "{what}: {names:?}");
    };
    let (ok, _, err) = run_cli(&["capture", "/dev/ttyNOPE9", "-o", "scan.ply"], d);
    assert!(
        !ok && err.contains("the port '/dev/ttyNOPE9' does not exist"),
        "{err}"
    );
    nothing_written("no port");
    std::fs::write(d.join("scan.csv"), "pan,tilt,distance\n").unwrap();
    let (ok, _, err) = run_cli(&["capture", "scan.csv", "-o", "scan.ply"], d);
    assert!(!ok && err.contains("is a regular file"), "{err}");
    nothing_written("a file");
    let (ok, _, err) = run_cli(&["capture", "/dev/null", "-o", "scan.nope"], d);
    assert!(!ok && err.contains("scan.nope"), "{err}");
    nothing_written("an output of no format");
    let fifo = d.join("fifo");
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let (ok, _, err) = run_cli(&["capture", "fifo", "-o", "scan.ply"], d);
    assert!(!ok && err.contains("has no writer"), "{err}");
    nothing_written("a FIFO with no writer");
    // A port another program holds (the capture opens it exclusively).
    let (_master, path) = port();
    let p = path.to_str().unwrap();
    let held = serialport::new(p, 9600)
        .open_native()
        .expect("the first open");
    let (ok, _, err) = run_cli(&["capture", p, "-o", "scan.ply"], d);
    assert!(!ok && err.contains("is busy"), "{err}");
    nothing_written("a busy port");
    drop(held);
    // The live view's address in use.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let (ok, _, err) = run_cli(&["capture", p, "-o", "scan.ply", "--live", &addr], d);
    assert!(
        !ok && err.contains(&format!("--live {addr}: the address is in use")),
        "{err}"
    );
    nothing_written("an address in use");
    // An earlier capture's log is never written over.
    std::fs::write(d.join("scan.log"), "earlier\n").unwrap();
    let (ok, _, err) = run_cli(&["capture", p, "-o", "scan.ply"], d);
    assert!(
        !ok && err.contains("the raw log 'scan.log' exists"),
        "{err}"
    );
    assert_eq!(std::fs::read(d.join("scan.log")).unwrap(), b"earlier\n");
    std::fs::rename(d.join("scan.log"), d.join("scan.log.old")).unwrap();
    nothing_written("a log that exists");
}
