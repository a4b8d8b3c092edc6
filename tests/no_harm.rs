//! No path can destroy anything: every command against a device node, a FIFO, a symlink and
//! a folder at each of its outputs, and against each of its inputs (and its other outputs) as
//! an output; split outputs that would share a name; outputs whose folder is missing. Every
//! read is bounded (a rig file of /dev/zero, a line without end) and every wait interruptible
//! (a rig FIFO that sends nothing, an output being finished).

use crate::common;

use std::io::Read;
use std::os::unix::fs::FileTypeExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::run_cli;
use pantilt::hooks::scene::{demo_rig, RasterScan, Scene};

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    vec![
        common::cpu(
            "special_files_at_every_output_are_respected",
            special_files_at_every_output_are_respected,
        ),
        common::cpu(
            "no_output_is_an_input_or_another_output",
            no_output_is_an_input_or_another_output,
        ),
        common::cpu(
            "calibrate_may_update_its_rig_file_in_place",
            calibrate_may_update_its_rig_file_in_place,
        ),
        common::cpu(
            "split_values_that_name_alike_get_files_of_their_own",
            split_values_that_name_alike_get_files_of_their_own,
        ),
        common::cpu(
            "outputs_are_checked_before_the_work",
            outputs_are_checked_before_the_work,
        ),
        common::cpu("rig_files_are_read_bounded", rig_files_are_read_bounded),
        common::cpu("a_line_is_at_most_a_mebibyte", a_line_is_at_most_a_mebibyte),
        common::cpu(
            "signals_stop_every_command_within_a_second",
            signals_stop_every_command_within_a_second,
        ),
        common::cpu(
            "values_no_file_can_hold_are_refused",
            values_no_file_can_hold_are_refused,
        ),
        common::cpu("messages_a_user_can_act_on", messages_a_user_can_act_on),
    ]
}

/// A folder with a small scan (`s.csv`, a wall ahead), a raw copy (`s.bin`), and a room scan
/// a calibration takes (`room.bin`, a 2° raster of the demo's room, 5 mm noise).
fn workspace() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut csv = String::from("run,distance,pan,tilt\n");
    let mut raw = Vec::new();
    for p in -10..=10 {
        for t in -5..=5 {
            let d = 3.0 / (p as f64).to_radians().cos();
            csv += &format!("{},{d},{p},{t}\n", if p < 0 { "a/b" } else { "a_b" });
            raw.extend([d as f32, p as f32, t as f32]);
        }
    }
    std::fs::write(d.join("s.csv"), csv).unwrap();
    std::fs::write(d.join("s.bin"), bytemuck::cast_slice(&raw)).unwrap();
    let scan = RasterScan {
        pan: (-90.0, 90.0),
        tilt: (-40.0, 60.0),
        step: 2.0,
    };
    let (room, _) = scan.scan_with_noise(&demo_rig(), &Scene::default(), 0.005, 3);
    std::fs::write(d.join("room.bin"), bytemuck::cast_slice(&room)).unwrap();
    std::fs::write(d.join("start.toml"), "pan_translation = [0, 0, 0.08]\n").unwrap();
    dir
}

/// A device node at `path` (`mknod`, as root), or, where nodes cannot be made, a symlink to
/// /dev/null (followed: the output is then the device all the same).
fn device_at(path: &Path) {
    let made = Command::new("mknod")
        .arg(path)
        .args(["c", "1", "3"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !made {
        std::os::unix::fs::symlink("/dev/null", path).unwrap();
    }
}

fn fifo_at(path: &Path) {
    assert!(Command::new("mkfifo").arg(path).status().unwrap().success());
}

/// Reads a FIFO to its end on a thread, while a command writes it.
fn drain(path: &Path) -> std::thread::JoinHandle<Vec<u8>> {
    let path = path.to_owned();
    std::thread::spawn(move || {
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .unwrap()
            .read_to_end(&mut bytes)
            .unwrap();
        bytes
    })
}

/// What is at `path` now.
fn kind(path: &Path) -> &'static str {
    match std::fs::symlink_metadata(path) {
        Err(_) => "nothing",
        Ok(m) if m.file_type().is_symlink() => "symlink",
        Ok(m) if m.file_type().is_fifo() => "fifo",
        Ok(m) if m.file_type().is_char_device() => "device",
        Ok(m) if m.is_dir() => "folder",
        Ok(_) => "file",
    }
}

/// No temporary file in `dir` (nor in the system's temporary folder from this test's names).
fn no_partials(dir: &Path) {
    let left: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".partial") || n.starts_with(".pantilt-check"))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}

/// Each command with each of its outputs at a special file. Formats written front to back
/// (XYZ, ASCII PLY, PNG, TIFF, JSON, TOML) are written through a FIFO or device, which stays
/// what it was; formats written by seeking (binary PLY, PCD, LAS, MCAP) are refused, naming
/// the format; a folder is refused; a symlink is followed and its target replaced.
fn special_files_at_every_output_are_respected() {
    let dir = workspace();
    let d = dir.path();
    let render = |out: &str, preview: &str| {
        vec![
            "render",
            "s.bin",
            "--eye",
            "0,0,0",
            "--look-at",
            "1,0,0",
            "--size",
            "32x24",
            "-o",
            out,
            "--preview",
            preview,
        ]
        .into_iter()
        .map(String::from)
        .collect::<Vec<_>>()
    };
    // (command with OUT where the special output goes, the output's name, whether written
    // front to back)
    let cases: Vec<(Vec<String>, &str, bool)> = vec![
        (args(&["convert", "s.csv", "-o", "OUT"]), "o.xyz", true),
        (
            args(&["convert", "s.csv", "--ascii", "-o", "OUT"]),
            "o.ply",
            true,
        ),
        (args(&["convert", "s.csv", "-o", "OUT"]), "o.ply", false),
        (args(&["convert", "s.csv", "-o", "OUT"]), "o.pcd", false),
        (args(&["convert", "s.csv", "-o", "OUT"]), "o.las", false),
        (args(&["convert", "s.csv", "-o", "OUT"]), "o.mcap", false),
        (render("OUT", "p.png"), "d.png", true),
        (render("d.tif", "OUT"), "p.png", true),
        (args(&["range-image", "s.bin", "-o", "OUT"]), "r.png", true),
        (
            args(&[
                "calibrate",
                "room.bin",
                "--rig",
                "start.toml",
                "-o",
                "OUT",
                "--report",
                "r.json",
            ]),
            "f.toml",
            true,
        ),
        (
            args(&[
                "calibrate",
                "room.bin",
                "--rig",
                "start.toml",
                "-o",
                "f.toml",
                "--report",
                "OUT",
            ]),
            "r.json",
            true,
        ),
    ];
    for (command, name, front_to_back) in &cases {
        for special in ["device", "fifo", "symlink", "folder"] {
            let out = d.join(name);
            let _ = std::fs::remove_file(&out);
            let _ = std::fs::remove_dir(&out);
            let target = d.join(format!("target-{name}"));
            let _ = std::fs::remove_file(&target);
            match special {
                "device" => device_at(&out),
                "fifo" => fifo_at(&out),
                "symlink" => std::os::unix::fs::symlink(&target, &out).unwrap(),
                _ => std::fs::create_dir(&out).unwrap(),
            }
            let was = kind(&out);
            let argv: Vec<&str> = command
                .iter()
                .map(|a| if a == "OUT" { *name } else { a.as_str() })
                .collect();
            let reader = (special == "fifo" && *front_to_back).then(|| drain(&out));
            let (ok, _, err) = run_cli(&argv, d);
            let what = format!("{argv:?} into {special}");
            match special {
                "folder" => {
                    assert!(
                        !ok && err.contains("it is a folder, not a file"),
                        "{what}: {err}"
                    );
                }
                "symlink" => {
                    assert!(ok, "{what}: {err}");
                    assert_eq!(kind(&out), "symlink", "{what}: the link is kept");
                    assert_eq!(kind(&target), "file", "{what}: its target written");
                    assert!(std::fs::metadata(&target).unwrap().len() > 0, "{what}");
                }
                _ if *front_to_back => {
                    assert!(ok, "{what}: {err}");
                    if let Some(r) = reader {
                        assert!(
                            !r.join().unwrap().is_empty(),
                            "{what}: nothing came through"
                        );
                    }
                }
                _ => {
                    assert!(!ok, "{what}");
                    assert!(
                        err.contains(&format!(
                            "it is {}",
                            if special == "fifo" {
                                "a FIFO"
                            } else {
                                "a device node"
                            }
                        )) && err.contains("is written by seeking back into its file"),
                        "{what}: {err}"
                    );
                }
            }
            assert_eq!(
                kind(&out),
                was,
                "{what}: what was at the path is still there"
            );
            no_partials(d);
            let _ = std::fs::remove_file(&out);
            let _ = std::fs::remove_dir(&out);
        }
    }
}

fn args(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| s.to_string()).collect()
}

/// Every command refuses an output that is one of its inputs (scans, rig files, standard
/// input) or another of its outputs, before any work, leaving every file as it was.
fn no_output_is_an_input_or_another_output() {
    let dir = workspace();
    let d = dir.path();
    std::fs::copy(d.join("s.bin"), d.join("t.png")).unwrap();
    std::fs::write(d.join("rig.xyz"), "pan_translation = [0, 0, 0.1]\n").unwrap();
    std::fs::write(
        d.join("s-1.xyz"),
        "run,distance,pan,tilt\n1,2,0,0\n2,2,1,0\n",
    )
    .unwrap();
    let before = |p: &str| std::fs::read(d.join(p)).unwrap();
    let cases: [(&[&str], &str, &str); 9] = [
        (
            &[
                "render",
                "t.png",
                "--format",
                "raw",
                "--eye",
                "0,0,0",
                "--look-at",
                "1,0,0",
                "-o",
                "t.png",
            ],
            "t.png",
            "is an input",
        ),
        (
            &["range-image", "t.png", "--format", "raw", "-o", "t.png"],
            "t.png",
            "is an input",
        ),
        (
            &[
                "render",
                "s.bin",
                "--eye",
                "0,0,0",
                "--look-at",
                "1,0,0",
                "-o",
                "o.png",
                "--preview",
                "o.png",
            ],
            "s.bin",
            "also the output 'o.png'",
        ),
        (
            &["calibrate", "room.bin", "-o", "room.bin"],
            "room.bin",
            "is an input",
        ),
        (
            &[
                "calibrate",
                "room.bin",
                "-o",
                "f.toml",
                "--report",
                "room.bin",
            ],
            "room.bin",
            "is an input",
        ),
        (
            &[
                "calibrate",
                "room.bin",
                "-o",
                "f.toml",
                "--report",
                "f.toml",
            ],
            "room.bin",
            "also the output 'f.toml'",
        ),
        (
            &[
                "calibrate",
                "room.bin",
                "--rig",
                "start.toml",
                "-o",
                "f.toml",
                "--report",
                "start.toml",
            ],
            "start.toml",
            "is an input",
        ),
        (
            &["convert", "s.csv", "--rig", "rig.xyz", "-o", "rig.xyz"],
            "rig.xyz",
            "is an input",
        ),
        (
            &["convert", "s-1.xyz", "--split-by", "run", "-o", "s.xyz"],
            "s-1.xyz",
            "is an input",
        ),
    ];
    for (argv, kept, says) in cases {
        let was = before(kept);
        let (ok, _, err) = run_cli(argv, d);
        assert!(!ok && err.contains(says), "{argv:?}: {err}");
        assert_eq!(before(kept), was, "{argv:?} changed {kept}");
        no_partials(d);
    }
    assert!(!d.join("f.toml").exists() && !d.join("o.png").exists());
    // Standard input is an input too: its file may not be the output.
    std::fs::copy(d.join("s.bin"), d.join("y.ply")).unwrap();
    let was = before("y.ply");
    let out = Command::new(env!("CARGO_BIN_EXE_pantilt"))
        .args(["convert", "-", "--format", "raw", "-o", "y.ply"])
        .current_dir(d)
        .stdin(std::fs::File::open(d.join("y.ply")).unwrap())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("is an input"),
        "{err}"
    );
    assert_eq!(before("y.ply"), was);
}

/// `calibrate --rig R -o R` updates the rig file in place, which is asked for on purpose.
fn calibrate_may_update_its_rig_file_in_place() {
    let dir = workspace();
    let d = dir.path();
    let (ok, _, err) = run_cli(
        &[
            "calibrate",
            "room.bin",
            "--rig",
            "start.toml",
            "-o",
            "start.toml",
            "-q",
        ],
        d,
    );
    assert!(ok, "{err}");
    let fitted = std::fs::read_to_string(d.join("start.toml")).unwrap();
    assert!(
        fitted.starts_with("# Fitted by `pantilt calibrate`."),
        "{fitted}"
    );
}

/// Runs `a/b` and `a_b` both sanitize to `a_b`: two files, and the summary's counts are what
/// each file holds.
fn split_values_that_name_alike_get_files_of_their_own() {
    let dir = workspace();
    let d = dir.path();
    let (ok, _, err) = run_cli(&["convert", "s.csv", "--split-by", "run", "-o", "s.xyz"], d);
    assert!(ok, "{err}");
    let lines = |p: &str| std::fs::read_to_string(d.join(p)).unwrap().lines().count();
    assert_eq!((lines("s-a_b.xyz"), lines("s-a_b~2.xyz")), (110, 121));
    assert!(
        err.contains("s-a_b.xyz: 110 points") && err.contains("s-a_b~2.xyz: 121 points"),
        "{err}"
    );
    assert!(err.contains("to 2 files"), "{err}");
}

/// A missing folder, an output folder that takes no file, a folder as the output: refused
/// before any work (a calibration fits for minutes), and nothing is written, not even the
/// outputs that could be.
fn outputs_are_checked_before_the_work() {
    let dir = workspace();
    let d = dir.path();
    for argv in [
        &[
            "calibrate",
            "room.bin",
            "-o",
            "f.toml",
            "--report",
            "nofolder/r.json",
        ][..],
        &["calibrate", "room.bin", "-o", "nofolder/f.toml"][..],
        &[
            "render",
            "s.bin",
            "--eye",
            "0,0,0",
            "--look-at",
            "1,0,0",
            "-o",
            "d.png",
            "--preview",
            "nofolder/p.png",
        ][..],
        &[
            "range-image",
            "s.bin",
            "-o",
            "r.png",
            "--preview",
            "nofolder/p.png",
        ][..],
    ] {
        let t = Instant::now();
        let (ok, _, err) = run_cli(argv, d);
        assert!(
            !ok && err.contains("the output folder 'nofolder' does not exist"),
            "{argv:?}: {err}"
        );
        assert!(
            t.elapsed() < Duration::from_secs(2),
            "{argv:?}: checked only after the work"
        );
        for out in ["f.toml", "d.png", "r.png"] {
            assert!(!d.join(out).exists(), "{argv:?} wrote {out}");
        }
    }
    // A file where the folder should be (`-o scan.csv/site.toml`) is said to be one.
    for argv in [
        &["convert", "s.bin", "-o", "s.bin/out.ply"][..],
        &["convert", "s.bin", "-o", "s.bin/deeper/out.ply"][..],
    ] {
        let (ok, _, err) = run_cli(argv, d);
        assert!(
            !ok && err.contains("'s.bin' is a file, not a folder"),
            "{argv:?}: {err}"
        );
    }
    // A folder that takes no file (as a user who is not root: root writes anywhere).
    let ro = d.join("ro");
    std::fs::create_dir(&ro).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
    let root = std::fs::write(ro.join("probe"), b"").is_ok();
    if !root {
        let (ok, _, err) = run_cli(
            &[
                "range-image",
                "s.bin",
                "-o",
                "r.png",
                "--preview",
                "ro/p.png",
            ],
            d,
        );
        assert!(!ok && err.contains("Permission denied"), "{err}");
        assert!(!d.join("r.png").exists());
    }
}

/// `--rig /dev/zero` stops at 1 MiB with an error naming the file and the limit; a rig of
/// text that is not UTF-8 names the byte.
fn rig_files_are_read_bounded() {
    let dir = workspace();
    let d = dir.path();
    let t = Instant::now();
    let (ok, _, err) = run_cli(
        &["convert", "s.csv", "--rig", "/dev/zero", "-o", "o.ply"],
        d,
    );
    assert!(!ok, "{err}");
    assert!(
        err.contains("rig file '/dev/zero': cannot read it: it holds more than 1048576 bytes, which no rig file does"),
        "{err}"
    );
    assert!(t.elapsed() < Duration::from_secs(5));
    std::fs::write(d.join("bin.toml"), [b'a', 0xff, b'b']).unwrap();
    let (ok, _, err) = run_cli(&["convert", "s.csv", "--rig", "bin.toml", "-o", "o.ply"], d);
    assert!(
        !ok && err.contains("it is not text (UTF-8): byte 0xff at byte 1"),
        "{err}"
    );
    assert!(!d.join("o.ply").exists());
}

/// A line of 3 MB without an end: an error naming it, or (skip) a bad line; the lines after
/// it are read.
fn a_line_is_at_most_a_mebibyte() {
    let dir = workspace();
    let d = dir.path();
    let mut log = b"distance,pan,tilt\n1,0,0\n".to_vec();
    log.extend(std::iter::repeat_n(b'7', 3 << 20));
    log.extend(b"\n1,1,0\n");
    std::fs::write(d.join("long.csv"), &log).unwrap();
    let (ok, _, err) = run_cli(&["convert", "long.csv", "-o", "o.xyz"], d);
    assert!(
        !ok && err.contains("long.csv:3: the line is longer than 1048576 bytes"),
        "{err}"
    );
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "long.csv",
            "-o",
            "o.xyz",
            "--on-bad-line",
            "skip",
        ],
        d,
    );
    assert!(ok, "{err}");
    assert!(
        err.contains("read 2, written 2, dropped 0, 1 bad line"),
        "{err}"
    );
    // A line without an end is an error once it passes the limit, not a read without end
    // (a station's scan held whole: no chunk of samples ever came to be counted).
    std::fs::write(d.join("s.csv"), b"distance,pan,tilt\n1,0,0\n").unwrap();
    let t = Instant::now();
    let (ok, _, err) = run_cli(&["register", "/dev/zero", "s.csv", "-o", "site.toml"], d);
    assert!(
        !ok && err.contains("/dev/zero:1: the line is longer than 1048576 bytes"),
        "{err}"
    );
    assert!(t.elapsed() < Duration::from_secs(20));
    assert!(!d.join("site.toml").exists());
}

/// Waits for `child` to end within `limit` of `since`; its status and stderr.
fn ends_within(
    mut child: std::process::Child,
    since: Instant,
    limit: Duration,
    what: &str,
) -> (bool, String) {
    while child.try_wait().unwrap().is_none() {
        if since.elapsed() > limit {
            let _ = child.kill();
            panic!(
                "{what}: still running {:?} after the signal",
                since.elapsed()
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let out = child.wait_with_output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn kill(child: &std::process::Child, signal: &str) {
    let status = Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
}

/// SIGINT or SIGTERM: every command exits within a second, non-zero, leaving no output — a
/// rig FIFO that sends nothing, an MCAP whose one message is being written, a large preview
/// being encoded.
fn signals_stop_every_command_within_a_second() {
    let dir = workspace();
    let d = dir.path();
    fifo_at(&d.join("rig.fifo"));
    // 3 Mi samples of a wall: one MCAP message of 36 MiB, a second or so to finish.
    let n = 3 << 20;
    let big: Vec<f32> = (0..n)
        .flat_map(|i| [2.0f32, (i % 3600) as f32 * 0.1, 0.0])
        .collect();
    std::fs::write(d.join("big.bin"), bytemuck::cast_slice(&big)).unwrap();
    // A 12000² render with a preview: about 1 s to draw and 2 s to encode (the images are
    // encoded after the drawing, which no signal can stop mid-call): signals at 1.5 and 2.3 s
    // come while the outputs are being finished.
    let render: &[&str] = &[
        "render",
        "big.bin",
        "--eye",
        "-1,0,0",
        "--look-at",
        "1,0,0",
        "--size",
        "12000x12000",
        "--point-size",
        "3",
        "-o",
        "d.png",
        "--preview",
        "p.png",
    ];
    let cases: [(&[&str], &str, u64); 5] = [
        (
            &["convert", "s.csv", "--rig", "rig.fifo", "-o", "o.ply"],
            "o.ply",
            300,
        ),
        (&["info", "s.csv", "--rig", "rig.fifo"], "", 300),
        (
            &["convert", "big.bin", "--chunk", "4096", "-o", "o.mcap"],
            "o.mcap",
            30,
        ),
        (render, "d.png", 1500),
        (render, "d.png", 2300),
    ];
    let mut interrupted = 0;
    for (argv, out, after_ms) in cases {
        for signal in ["INT", "TERM"] {
            let child = Command::new(env!("CARGO_BIN_EXE_pantilt"))
                .args(argv)
                .current_dir(d)
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            std::thread::sleep(Duration::from_millis(after_ms));
            let what = format!("SIG{signal} {after_ms} ms into {argv:?}");
            let t = Instant::now();
            kill(&child, signal);
            let (ok, err) = ends_within(child, t, Duration::from_millis(1500), &what);
            if ok {
                // It finished before the signal came: nothing to check but the output.
                assert!(out.is_empty() || d.join(out).exists(), "{what}");
                // Its outputs go, so that the next run's are its own.
                let _ = std::fs::remove_file(d.join(out));
                let _ = std::fs::remove_file(d.join("p.png"));
                continue;
            }
            assert!(err.contains("interrupted"), "{what}: {err}");
            interrupted += 1;
            if !out.is_empty() {
                assert!(!d.join(out).exists(), "{what}: left {out}");
            }
            assert!(!d.join("p.png").exists(), "{what}: left the preview");
            no_partials(d);
        }
    }
    // The signals came while the commands ran (a run that finished first proves nothing).
    assert!(
        interrupted >= 8,
        "only {interrupted} of 10 runs were still running"
    );
}

/// Values no format can hold: a pose beyond f32, MCAP times beyond ROS's int32 seconds, ROS
/// names that are not names, numbers beyond f32 in text and raw records (one rule: a bad
/// line), a 16-bit PNG beyond 65.535 m (said, and counted).
fn values_no_file_can_hold_are_refused() {
    let dir = workspace();
    let d = dir.path();
    std::fs::write(d.join("far.toml"), "[pose]\nposition = [1e300, 0, 0]\n").unwrap();
    let (ok, _, err) = run_cli(&["convert", "s.csv", "--rig", "far.toml", "-o", "o.ply"], d);
    assert!(
        !ok && err.contains("pose.position = 1e300 is not allowed"),
        "{err}"
    );
    // A time after 2038 (int32 seconds), and a rate that stamps the second message there.
    std::fs::write(
        d.join("t.csv"),
        "time,distance,pan,tilt\n1.5,1,0,0\n2200000000.5,1,1,0\n",
    )
    .unwrap();
    let (ok, _, err) = run_cli(
        &["convert", "t.csv", "--message-samples", "1", "-o", "t.mcap"],
        d,
    );
    assert!(
        !ok && err.contains("sample 1 of input 0 would be stamped 2200000000.5 s"),
        "{err}"
    );
    assert!(
        err.contains("a ROS 2 time (int32 seconds from 0) cannot hold"),
        "{err}"
    );
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "s.bin",
            "--message-samples",
            "10",
            "--rate",
            "1e-9",
            "-o",
            "t.mcap",
        ],
        d,
    );
    assert!(!ok && err.contains("cannot hold"), "{err}");
    assert!(!d.join("t.mcap").exists());
    for (flag, bad, why) in [
        ("--topic", "//x", "empty part"),
        ("--topic", "/x/", "empty part"),
        ("--topic", "/1abc", "may not start with a digit"),
        ("--topic", "/ä", "only letters, digits and _"),
        ("--topic", "/x?y", "only letters, digits and _"),
        ("--topic", "x", "must start with /"),
        ("--frame-id", "", "it is empty"),
        ("--frame-id", "/map", "do not start with /"),
        ("--frame-id", "a b", "blank or a control character"),
    ] {
        let (ok, _, err) = run_cli(&["convert", "s.bin", flag, bad, "-o", "n.mcap"], d);
        assert!(!ok && err.contains(why), "{flag} {bad:?}: {err}");
    }
    // Numbers beyond f32: 1e308 (beyond f32) and 1e309 (beyond f64 too) alike are bad lines;
    // `inf` written as such is a value (an invalid sample).
    std::fs::write(
        d.join("big.csv"),
        "distance,pan,tilt\n1,0,0\n1e308,0,0\n1e309,0,0\ninf,0,0\n",
    )
    .unwrap();
    let (ok, _, err) = run_cli(
        &["convert", "big.csv", "-o", "b.xyz", "--on-bad-line", "skip"],
        d,
    );
    assert!(ok, "{err}");
    assert!(
        err.contains("read 2, written 1, dropped 1 (non-finite 1), 2 bad lines"),
        "{err}"
    );
    let (ok, _, err) = run_cli(&["convert", "big.csv", "-o", "b.xyz"], d);
    assert!(
        !ok && err.contains(
            "big.csv:3: field 1 ('distance') is 1e308, beyond the range of a 32-bit float"
        ),
        "{err}"
    );
    let raw: Vec<f64> = vec![1.0, 0.0, 0.0, 1e300, 0.0, 0.0];
    std::fs::write(d.join("wide.bin"), bytemuck::cast_slice(&raw)).unwrap();
    let (ok, _, err) = run_cli(
        &["convert", "wide.bin", "--layout", "f64", "-o", "w.xyz"],
        d,
    );
    assert!(
        !ok && err.contains(
            "wide.bin: byte 24: field 'distance' is 1e300, beyond the range of a 32-bit float"
        ),
        "{err}"
    );
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "wide.bin",
            "--layout",
            "f64",
            "-o",
            "w.xyz",
            "--on-bad-line",
            "skip",
        ],
        d,
    );
    assert!(
        ok && err.contains("read 1, written 1, dropped 0, 1 bad line"),
        "{err}"
    );
    // A 16-bit PNG holds 65.535 m: farther pixels are said and counted.
    let far: Vec<f32> = vec![70.0, 0.0, 0.0, 80.0, 10.0, 0.0];
    std::fs::write(d.join("far.bin"), bytemuck::cast_slice(&far)).unwrap();
    let (ok, _, err) = run_cli(
        &[
            "render",
            "far.bin",
            "--eye",
            "0,0,0",
            "--look-at",
            "1,0,0",
            "--far",
            "100",
            "--size",
            "64x48",
            "-o",
            "f.png",
        ],
        d,
    );
    assert!(ok, "{err}");
    assert!(
        err.contains("2 pixels beyond 65.535 m written as 65535"),
        "{err}"
    );
}

/// Messages a user can act on.
fn messages_a_user_can_act_on() {
    let dir = workspace();
    let d = dir.path();
    let look = ["--eye", "0,0,0", "--look-at", "1,0,0"];
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["calibrate", "room.bin", "--fit", "tx,tx", "-o", "f.toml"],
            "the term tx is asked for twice",
        ),
        (
            [
                &["render", "s.bin", "--up", "0,0,0", "-o", "d.png"][..],
                &look,
            ]
            .concat(),
            "the up direction 0,0,0 has no length",
        ),
        (
            [&["render", "s.bin", "--fov", "0", "-o", "d.png"][..], &look].concat(),
            "the field of view 0 degrees must be more than 0 and less than 180",
        ),
        (
            vec!["range-image", "s.bin", "--pan-step", "1e-3", "-o", "r.png"],
            "give a larger --pan-step",
        ),
    ];
    for (argv, says) in cases {
        let (ok, _, err) = run_cli(&argv, d);
        assert!(!ok && err.contains(says), "{argv:?}: {err}");
    }
    for (rig, says) in [
        (
            "max_range = nan\n",
            "max_range = NaN is not allowed (metres, at least min_range, or inf for no limit)",
        ),
        (
            "min_range = -1e-300\n",
            "min_range = -1e-300 is not allowed",
        ),
    ] {
        std::fs::write(d.join("r.toml"), rig).unwrap();
        let (ok, _, err) = run_cli(&["convert", "s.csv", "--rig", "r.toml", "-o", "o.ply"], d);
        assert!(!ok && err.contains(says), "{rig}: {err}");
        assert!(err.len() < 300, "{err}");
    }
}
