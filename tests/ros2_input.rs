//! A tilting 2D lidar recorded by ROS 2: an MCAP file (and a bag folder of one) of
//! `sensor_msgs/msg/LaserScan` with the stand's angle in `sensor_msgs/msg/JointState`, written
//! here with the mcap crate and a CDR encoder of this file's own. Each beam's point against
//! the f64 reference (seed eq. 5) at the joint's position interpolated at the beam's time;
//! out-of-range, NaN and unjointed beams counted by reason; the choices a recording leaves
//! open (several topics, several joints) refused with what there is.

use std::collections::BTreeMap;
use std::path::Path;

use crate::common;
use crate::common::{eq5, ply_points, run_cli};

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    vec![
        common::cpu(
            "a_tilting_lidar_recording_converts_beam_by_beam",
            a_tilting_lidar_recording_converts_beam_by_beam,
        ),
        common::cpu(
            "a_recording_that_leaves_a_choice_is_refused_with_the_choices",
            a_recording_that_leaves_a_choice_is_refused_with_the_choices,
        ),
    ]
}

/// CDR, little-endian: each primitive aligned to its size after the 4-byte encapsulation.
struct Cdr(Vec<u8>);

impl Cdr {
    fn new() -> Cdr {
        Cdr(vec![0, 1, 0, 0])
    }
    fn align(&mut self, n: usize) {
        while !(self.0.len() - 4).is_multiple_of(n) {
            self.0.push(0);
        }
    }
    fn u32(&mut self, v: u32) {
        self.align(4);
        self.0.extend(v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.align(4);
        self.0.extend(v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.align(8);
        self.0.extend(v.to_le_bytes());
    }
    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.0.extend(s.as_bytes());
        self.0.push(0);
    }
    fn header(&mut self, t: f64) {
        self.u32(t.floor() as u32);
        self.u32(((t - t.floor()) * 1e9).round() as u32);
        self.string("laser");
    }
}

struct Beams {
    angle_min: f32,
    increment: f32,
    time_increment: f32,
    range: (f32, f32),
}

const BEAMS: Beams = Beams {
    angle_min: -1.2,
    increment: 0.0125,
    time_increment: 1e-4,
    range: (0.1, 8.0),
};

fn laser_scan(t: f64, ranges: &[f32]) -> Vec<u8> {
    let mut c = Cdr::new();
    c.header(t);
    let b = &BEAMS;
    c.f32(b.angle_min);
    c.f32(b.angle_min + b.increment * (ranges.len() - 1) as f32);
    c.f32(b.increment);
    c.f32(b.time_increment);
    c.f32(0.1);
    c.f32(b.range.0);
    c.f32(b.range.1);
    c.u32(ranges.len() as u32);
    for &r in ranges {
        c.f32(r);
    }
    c.u32(0); // no intensities
    c.0
}

fn joint_state(t: f64, joints: &[(&str, f64)]) -> Vec<u8> {
    let mut c = Cdr::new();
    c.header(t);
    c.u32(joints.len() as u32);
    for (name, _) in joints {
        c.string(name);
    }
    c.u32(joints.len() as u32);
    for (_, p) in joints {
        c.f64(*p);
    }
    c.u32(0); // velocity
    c.u32(0); // effort
    c.0
}

/// The stand's angle at time `t`: a slow nod.
fn stand(t: f64) -> f64 {
    -0.6 + 0.25 * t
}

/// A recording at `path`: JointState at 20 Hz from 0.05 s on (`extra` more joints beside
/// "stand"), LaserScan on each of `topics` at 10 Hz from 0 s, 193 beams each.
fn record(path: &Path, topics: &[&str], extra: &[&str]) -> Vec<(f64, f64, f64, f64)> {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(file)
        .unwrap();
    let scan_schema = w
        .add_schema("sensor_msgs/msg/LaserScan", "ros2msg", b"")
        .unwrap();
    let joint_schema = w
        .add_schema("sensor_msgs/msg/JointState", "ros2msg", b"")
        .unwrap();
    let none = BTreeMap::new();
    let scans: Vec<u16> = topics
        .iter()
        .map(|t| w.add_channel(scan_schema, t, "cdr", &none).unwrap())
        .collect();
    let joints = w
        .add_channel(joint_schema, "/joint_states", "cdr", &none)
        .unwrap();
    let mut write = |channel: u16, sequence: u32, t: f64, data: &[u8]| {
        let nanos = (t * 1e9) as u64;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence,
            log_time: nanos,
            publish_time: nanos,
        };
        w.write_to_known_channel(&header, data).unwrap();
    };
    let mut beams = Vec::new();
    for k in 0..41u32 {
        let t = 0.05 + k as f64 * 0.05;
        let mut states = vec![("stand", stand(t))];
        states.extend(extra.iter().map(|n| (*n, 1.0)));
        write(joints, k, t, &joint_state(t, &states));
    }
    for k in 0..20u32 {
        let t = k as f64 * 0.1;
        let ranges: Vec<f32> = (0..193)
            .map(|i| match (i * 7 + k) % 61 {
                0 => f32::NAN,
                1 => 0.05, // below range_min
                2 => 9.5,  // above range_max
                _ => 1.0 + ((i as f32) * 0.37 + k as f32).sin().abs() * 5.0,
            })
            .collect();
        for &c in &scans {
            write(c, k, t, &laser_scan(t, &ranges));
        }
        for (i, &r) in ranges.iter().enumerate() {
            let tb = t + i as f64 * BEAMS.time_increment as f64;
            let beam = BEAMS.angle_min as f64 + i as f64 * BEAMS.increment as f64;
            beams.push((r as f64, tb, beam, stand(tb)));
        }
    }
    w.finish().unwrap();
    beams
}

fn a_tilting_lidar_recording_converts_beam_by_beam() {
    let dir = tempfile::tempdir().unwrap();
    let beams = record(&dir.path().join("stand.mcap"), &["/scan"], &[]);
    // Valid: a finite range within the scan's limits, at a time the joint's states span.
    let (lo, hi) = (BEAMS.range.0 as f64, BEAMS.range.1 as f64);
    let valid: Vec<&(f64, f64, f64, f64)> = beams
        .iter()
        .filter(|b| b.0.is_finite() && b.0 >= lo && b.0 <= hi && b.1 >= 0.05)
        .collect();
    let nan = beams
        .iter()
        .filter(|b| !b.0.is_finite() || b.1 < 0.05)
        .count();
    let below = beams.iter().filter(|b| b.0 < lo && b.1 >= 0.05).count();
    let above = beams.iter().filter(|b| b.0 > hi && b.1 >= 0.05).count();
    for input in ["stand.mcap", "bag"] {
        if input == "bag" {
            // A bag folder: its metadata and its MCAP file.
            std::fs::create_dir(dir.path().join("bag")).unwrap();
            std::fs::copy(
                dir.path().join("stand.mcap"),
                dir.path().join("bag/bag_0.mcap"),
            )
            .unwrap();
            std::fs::write(
                dir.path().join("bag/metadata.yaml"),
                "rosbag2_bagfile_information:\n",
            )
            .unwrap();
        }
        let (ok, _, err) = run_cli(
            &["convert", input, "-o", "out.ply", "--backend", "cpu"],
            dir.path(),
        );
        assert!(ok, "{input}: {err}");
        assert!(
            err.contains(&format!(
                "read {}, written {}, dropped {} (non-finite {nan}, below min_range {below}, \
                 above max_range {above})",
                beams.len(),
                valid.len(),
                nan + below + above
            )),
            "{input}: {err}"
        );
        let got = ply_points(dir.path());
        assert_eq!(got.len(), valid.len());
        for (g, &&(d, _, beam, pan)) in got.iter().zip(&valid) {
            // The joint's position interpolated in f64 here and in f64 then f32 by the reader:
            // the angles carry f32 rounding (u·|angle|), the kernel 16 u·d, the PLY u·d.
            let w = eq5([0.0; 3], [0.0; 3], d, pan, beam);
            let e = (0..3).map(|k| (g[k] - w[k]).powi(2)).sum::<f64>().sqrt();
            let bound = common::U * d * (18.0 + 2.0 * (pan.abs() + beam.abs()));
            assert!(e <= bound, "{input}: {g:?} vs {w:?}: {e:e} > {bound:e}");
        }
    }
    // info names the units and where they came from.
    let (ok, out, err) = run_cli(&["info", "stand.mcap"], dir.path());
    assert!(ok, "{err}");
    assert!(
        out.contains("distance in m ('LaserScan ranges')")
            && out.contains("angles in rad ('LaserScan and JointState')")
            && out.contains("columns:  range, stand (joint position), beam angle, time"),
        "{out}"
    );
}

fn a_recording_that_leaves_a_choice_is_refused_with_the_choices() {
    let dir = tempfile::tempdir().unwrap();
    record(
        &dir.path().join("two.mcap"),
        &["/scan", "/scan_low"],
        &["wheel"],
    );
    for (args, words) in [
        (
            &[][..],
            &[
                "two.mcap",
                "several sensor_msgs/msg/LaserScan topics ('/scan', '/scan_low')",
                "--scan-topic",
            ][..],
        ),
        (
            &["--scan-topic", "/scan"][..],
            &["several joints", "'stand', 'wheel'", "--joint NAME"][..],
        ),
        (
            &["--scan-topic", "/nothing"][..],
            &[
                "no sensor_msgs/msg/LaserScan topic '/nothing'",
                "'/joint_states' (sensor_msgs/msg/JointState)",
            ][..],
        ),
        (
            &["--scan-topic", "/scan", "--joint", "tilt"][..],
            &["no joint 'tilt'", "'stand', 'wheel'"][..],
        ),
    ] {
        let mut argv = vec!["convert", "two.mcap", "-o", "out.ply"];
        argv.extend_from_slice(args);
        let (ok, _, err) = run_cli(&argv, dir.path());
        assert!(!ok, "{args:?}: converted");
        for w in words {
            assert!(err.contains(w), "{args:?}: '{w}' not in: {err}");
        }
        assert!(!dir.path().join("out.ply").exists());
    }
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "two.mcap",
            "--scan-topic",
            "/scan_low",
            "--joint",
            "stand",
            "-o",
            "out.ply",
        ],
        dir.path(),
    );
    assert!(ok, "{err}");
    // A site file keeps the choices with its station, and writes them back.
    std::fs::write(
        dir.path().join("site.toml"),
        "[[station]]\nscan = \"two.mcap\"\nscan_topic = \"/scan_low\"\njoint = \"stand\"\n\
         [station.pose]\n",
    )
    .unwrap();
    // A bag folder stored as sqlite3 is named as such.
    std::fs::create_dir(dir.path().join("db3")).unwrap();
    std::fs::write(
        dir.path().join("db3/metadata.yaml"),
        "rosbag2_bagfile_information:\n",
    )
    .unwrap();
    std::fs::write(dir.path().join("db3/db3_0.db3"), "SQLite format 3\0").unwrap();
    let (ok, _, err) = run_cli(&["convert", "db3", "-o", "out.ply"], dir.path());
    assert!(
        !ok && err.contains("a bag folder without MCAP files") && err.contains("ros2 bag convert"),
        "{err}"
    );
    let (ok, _, err) = run_cli(
        &["convert", "--site", "site.toml", "-o", "site.ply", "-q"],
        dir.path(),
    );
    assert!(ok, "{err}");
    let site =
        pantilt::Site::load(&dir.path().join("site.toml"), &pantilt::Cancel::default()).unwrap();
    let text = site.to_toml(&dir.path().join("again.toml")).unwrap();
    assert!(
        text.contains("scan_topic = \"/scan_low\"\njoint = \"stand\"\n"),
        "{text}"
    );
}
