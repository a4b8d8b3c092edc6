//! Every output format, written from the same random scan, read back by an independent
//! reader (ply-rs-bw, pcd-rs, las, plain text parsing) to the same points and fields.

use crate::common;

use crate::common::{eq5, read_ply, rng, run_cli};
use rand::Rng;

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    vec![
        common::cpu(
            "ply_binary_and_ascii_read_back_with_every_field",
            ply_binary_and_ascii_read_back_with_every_field,
        ),
        common::cpu(
            "intensity_is_carried_through_by_default",
            intensity_is_carried_through_by_default,
        ),
        common::cpu("pcd_reads_back_with_pcd_rs", pcd_reads_back_with_pcd_rs),
        common::cpu(
            "the_library_writes_the_fields_its_sink_was_opened_with",
            the_library_writes_the_fields_its_sink_was_opened_with,
        ),
        common::cpu(
            "las_reads_back_with_the_las_crate",
            las_reads_back_with_the_las_crate,
        ),
        common::cpu(
            "las_refuses_fields_it_cannot_hold",
            las_refuses_fields_it_cannot_hold,
        ),
        common::cpu(
            "xyz_text_reads_back_and_flu_negates_y",
            xyz_text_reads_back_and_flu_negates_y,
        ),
        common::cpu(
            "mcap_holds_pointcloud2_messages_in_the_ros_frame",
            mcap_holds_pointcloud2_messages_in_the_ros_frame,
        ),
        common::cpu(
            "mcap_stamps_come_from_a_time_column",
            mcap_stamps_come_from_a_time_column,
        ),
    ]
}

const P: [f64; 3] = [0.01, 0.02, 0.05];
const T: [f64; 3] = [0.03, -0.01, 0.04];

struct Truth {
    xyz: [f64; 3],
    d: f64,
    pan: f64,
    tilt: f64,
    intensity: f64,
}

/// A random CSV scan in degrees and metres with a strength column, and the truth per sample.
fn scan(rng: &mut rand::rngs::StdRng, dir: &std::path::Path, n: usize) -> Vec<Truth> {
    let rig = format!("pan_translation = {P:?}\ntilt_translation = {T:?}\n");
    std::fs::write(dir.join("rig.toml"), rig).unwrap();
    let mut csv = String::from("# a scan with a strength column\npan,tilt,distance,strength\n");
    let mut truth = Vec::new();
    for _ in 0..n {
        let pan = (rng.random_range(-180.0f64..180.0) * 100.0).round() / 100.0;
        let tilt = (rng.random_range(-80.0f64..80.0) * 100.0).round() / 100.0;
        let d = (rng.random_range(0.1f64..40.0) * 1000.0).round() / 1000.0;
        let s = rng.random_range(0..4000) as f64;
        csv += &format!("{pan},{tilt},{d},{s}\n");
        let (a, b) = (pan.to_radians(), tilt.to_radians());
        truth.push(Truth {
            xyz: eq5(P, T, d, a, b),
            d,
            pan: a,
            tilt: b,
            intensity: s,
        });
    }
    std::fs::write(dir.join("scan.csv"), csv).unwrap();
    truth
}

fn close(what: &str, i: usize, got: f64, want: f64, tol: f64) {
    assert!(
        (got - want).abs() <= tol,
        "{what} of point {i}: got {got}, want {want} (±{tol:e})"
    );
}

fn check_xyz(what: &str, i: usize, got: [f64; 3], t: &Truth, tol: f64) {
    for (k, (g, w)) in got.iter().zip(t.xyz).enumerate() {
        close(&format!("{what} coordinate {k}"), i, *g, w, tol);
    }
}

const FIELDS: &str = "intensity,range,pan,tilt,index";

fn convert(dir: &std::path::Path, out: &str, extra: &[&str]) {
    let mut args = vec![
        "convert",
        "scan.csv",
        "--rig",
        "rig.toml",
        "--backend",
        "cpu",
        "-o",
        out,
    ];
    args.extend_from_slice(extra);
    let (ok, _, err) = run_cli(&args, dir);
    assert!(ok, "{out}: {err}");
}

fn ply_binary_and_ascii_read_back_with_every_field() {
    let (mut rng, _) = rng("ply_read_back");
    let dir = tempfile::tempdir().unwrap();
    let truth = scan(&mut rng, dir.path(), 2000);
    for (name, extra) in [("b.ply", vec![]), ("a.ply", vec!["--ascii"])] {
        let mut args = vec!["--fields", FIELDS];
        args.extend(extra);
        convert(dir.path(), name, &args);
        let got = read_ply(&dir.path().join(name));
        assert_eq!(got.len(), truth.len());
        for (i, (g, t)) in got.iter().zip(&truth).enumerate() {
            check_xyz(name, i, [g["x"], g["y"], g["z"]], t, 2e-5);
            close("range", i, g["range"], t.d, 1e-5 * t.d);
            close("pan", i, g["pan"], t.pan, 1e-6);
            close("tilt", i, g["tilt"], t.tilt, 1e-6);
            close("intensity", i, g["intensity"], t.intensity, 0.0);
            close("index", i, g["index"], i as f64, 0.0);
        }
    }
}

fn intensity_is_carried_through_by_default() {
    let (mut rng, _) = rng("intensity_default");
    let dir = tempfile::tempdir().unwrap();
    let truth = scan(&mut rng, dir.path(), 100);
    convert(dir.path(), "s.ply", &[]);
    let got = read_ply(&dir.path().join("s.ply"));
    for (i, (g, t)) in got.iter().zip(&truth).enumerate() {
        close("intensity", i, g["intensity"], t.intensity, 0.0);
    }
}

/// Through the library's streaming pieces the field list has one home, the sink: a
/// conversion writes the fields the sink was opened with (two lists that could disagree made
/// the writer thread panic).
fn the_library_writes_the_fields_its_sink_was_opened_with() {
    use pantilt::{Backend, ConvertOptions, Field, OutputOptions, Rig};
    let (mut rng, _) = rng("sink_fields");
    let dir = tempfile::tempdir().unwrap();
    let truth = scan(&mut rng, dir.path(), 300);
    let rig = Rig::load(&dir.path().join("rig.toml")).unwrap();
    let out = dir.path().join("lib.ply");
    let source = pantilt::open_source(&dir.path().join("scan.csv"), &Default::default()).unwrap();
    let sink = pantilt::open_sink(
        &out,
        &OutputOptions::default(),
        &[Field::Range, Field::Index],
    )
    .unwrap();
    let opts = ConvertOptions {
        rig,
        ..ConvertOptions::default()
    };
    let counts = pantilt::convert(source, sink, &mut Backend::cpu(), &opts).unwrap();
    assert_eq!(counts.written, 300);
    let got = read_ply(&out);
    for (i, (g, t)) in got.iter().zip(&truth).enumerate() {
        close("range", i, g["range"], t.d, 1e-6 * t.d);
        close("index", i, g["index"], i as f64, 0.0);
        assert!(!g.contains_key("intensity"), "only the sink's fields");
    }
}

fn pcd_reads_back_with_pcd_rs() {
    let (mut rng, _) = rng("pcd_read_back");
    let dir = tempfile::tempdir().unwrap();
    let truth = scan(&mut rng, dir.path(), 2000);
    convert(dir.path(), "s.pcd", &["--fields", FIELDS]);
    let reader = pcd_rs::DynReader::open(dir.path().join("s.pcd")).expect("pcd-rs opens it");
    let names: Vec<String> = reader
        .meta()
        .field_defs
        .iter()
        .map(|f| f.name.clone())
        .collect();
    assert_eq!(
        names,
        ["x", "y", "z", "intensity", "range", "pan", "tilt", "index"]
    );
    let records: Vec<_> = reader
        .collect::<Result<_, _>>()
        .expect("pcd-rs reads every record");
    assert_eq!(records.len(), truth.len());
    for (i, (r, t)) in records.iter().zip(&truth).enumerate() {
        let f = |k: usize| -> f64 {
            match &r.0[k] {
                pcd_rs::Field::F32(v) => v[0] as f64,
                pcd_rs::Field::U32(v) => v[0] as f64,
                other => panic!("unexpected field {other:?}"),
            }
        };
        check_xyz("pcd", i, [f(0), f(1), f(2)], t, 2e-5);
        close("intensity", i, f(3), t.intensity, 0.0);
        close("range", i, f(4), t.d, 1e-5 * t.d);
        close("index", i, f(7), i as f64, 0.0);
    }
}

fn las_reads_back_with_the_las_crate() {
    let (mut rng, _) = rng("las_read_back");
    let dir = tempfile::tempdir().unwrap();
    let truth = scan(&mut rng, dir.path(), 2000);
    convert(dir.path(), "s.las", &["--fields", "intensity,index"]);
    let mut reader = las::Reader::from_path(dir.path().join("s.las")).expect("las opens it");
    let header = reader.header().clone();
    assert_eq!(header.version(), las::Version::new(1, 4));
    assert_eq!(header.number_of_points(), truth.len() as u64);
    assert!(
        header.transforms().x.scale <= 1e-4,
        "a scale fine enough for 0.1 mm"
    );
    for (i, (p, t)) in reader.points().zip(&truth).enumerate() {
        let p = p.unwrap();
        // Within the f32 bound plus half the 0.1 mm quantum.
        check_xyz("las", i, [p.x, p.y, p.z], t, 2e-5 + 0.5e-4);
        close("intensity", i, p.intensity as f64, t.intensity, 0.0);
        close("gps_time (index)", i, p.gps_time.unwrap(), i as f64, 0.0);
    }
}

fn las_refuses_fields_it_cannot_hold() {
    let (mut rng, _) = rng("las_fields");
    let dir = tempfile::tempdir().unwrap();
    scan(&mut rng, dir.path(), 10);
    let (ok, _, err) = run_cli(
        &[
            "convert", "scan.csv", "--rig", "rig.toml", "-o", "s.las", "--fields", "range",
        ],
        dir.path(),
    );
    assert!(!ok && err.contains("range"), "{err}");
    assert!(!dir.path().join("s.las").exists());
}

fn xyz_text_reads_back_and_flu_negates_y() {
    let (mut rng, _) = rng("xyz_read_back");
    let dir = tempfile::tempdir().unwrap();
    let truth = scan(&mut rng, dir.path(), 1000);
    convert(dir.path(), "seed.xyz", &["--fields", "index"]);
    convert(
        dir.path(),
        "flu.xyz",
        &["--frame", "flu", "--fields", "index"],
    );
    let read = |name: &str| -> Vec<Vec<f64>> {
        std::fs::read_to_string(dir.path().join(name))
            .unwrap()
            .lines()
            .map(|l| l.split(' ').map(|v| v.parse().unwrap()).collect())
            .collect()
    };
    let (seed, flu) = (read("seed.xyz"), read("flu.xyz"));
    assert_eq!(seed.len(), truth.len());
    for (i, ((s, f), t)) in seed.iter().zip(&flu).zip(&truth).enumerate() {
        check_xyz("xyz", i, [s[0], s[1], s[2]], t, 2e-5);
        assert_eq!(
            (f[0], f[1], f[2], f[3]),
            (s[0], -s[1], s[2], s[3]),
            "flu is seed with y negated"
        );
    }
}

/// Little-endian CDR, read by hand from the message definition (the Python suite reads the
/// same files with rosbags and mcap-ros2-support).
struct Cdr<'a> {
    b: &'a [u8],
    at: usize,
}

impl Cdr<'_> {
    fn align(&mut self, n: usize) {
        // Alignment counts from the payload, after the 4-byte encapsulation header.
        self.at = 4 + (self.at - 4).next_multiple_of(n);
    }
    fn u8(&mut self) -> u8 {
        self.at += 1;
        self.b[self.at - 1]
    }
    fn u32(&mut self) -> u32 {
        self.align(4);
        self.at += 4;
        u32::from_le_bytes(self.b[self.at - 4..self.at].try_into().unwrap())
    }
    fn string(&mut self) -> String {
        let n = self.u32() as usize;
        self.at += n;
        assert_eq!(self.b[self.at - 1], 0, "strings end in NUL");
        String::from_utf8(self.b[self.at - n..self.at - 1].to_vec()).unwrap()
    }
}

/// The log times of an MCAP file's messages, in file order.
fn mcap_log_times(path: &std::path::Path) -> Vec<u64> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap().log_time)
        .collect()
}

/// A capture's own clock stamps the messages: milliseconds since boot, seconds, clock times;
/// `--rate` only where there is none; a column of dates is no time, not bad lines.
fn mcap_stamps_come_from_a_time_column() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let rows = |time: &dyn Fn(usize) -> String| -> String {
        (0..7)
            .map(|i| format!("{},{},{},0\n", time(i), if i == 2 { 0 } else { 1 + i }, i))
            .collect()
    };
    // The millis() of an Arduino: 20 ms apart from 3 600 000 (an hour after boot).
    std::fs::write(
        d.join("ms.csv"),
        format!(
            "millis,distance,pan,tilt\n{}",
            rows(&|i| format!("{}", 3_600_000 + 20 * i))
        ),
    )
    .unwrap();
    let args = ["--message-samples", "3", "--rate", "1000"];
    let (ok, _, err) = run_cli(
        &[&["convert", "ms.csv", "-o", "ms.mcap"][..], &args].concat(),
        d,
    );
    assert!(ok, "{err}");
    // Windows [0,3) [3,6) [6,7): the first *points* are samples 0, 3 and 6 (sample 2 has no
    // return, and a window's stamp is its first point's time).
    let ms = |m: u64| m * 1_000_000;
    assert_eq!(
        mcap_log_times(&d.join("ms.mcap")),
        [ms(3_600_000), ms(3_600_060), ms(3_600_120)]
    );
    // The unit in the header, and a clock time.
    std::fs::write(
        d.join("s.csv"),
        format!(
            "Time (s),distance,pan,tilt\n{}",
            rows(&|i| format!("{}.25", 10 + i))
        ),
    )
    .unwrap();
    let (ok, _, err) = run_cli(
        &[&["convert", "s.csv", "-o", "s.mcap"][..], &args].concat(),
        d,
    );
    assert!(ok, "{err}");
    assert_eq!(
        mcap_log_times(&d.join("s.mcap")),
        [ms(10_250), ms(13_250), ms(16_250)]
    );
    std::fs::write(
        d.join("clock.csv"),
        format!(
            "time,distance,pan,tilt\n{}",
            rows(&|i| format!("13:05:0{i}.5"))
        ),
    )
    .unwrap();
    let (ok, _, err) = run_cli(
        &[&["convert", "clock.csv", "-o", "c.mcap"][..], &args].concat(),
        d,
    );
    assert!(ok, "{err}");
    let clock = |s: u64| ms((13 * 3600 + 5 * 60 + s) * 1000 + 500);
    assert_eq!(
        mcap_log_times(&d.join("c.mcap")),
        [clock(0), clock(3), clock(6)]
    );
    // Dates pantilt does not read: every sample converts, the stamps fall back to --rate.
    std::fs::write(
        d.join("dates.csv"),
        format!("time,distance,pan,tilt\n{}", rows(&|_| "2026-12-14".into())),
    )
    .unwrap();
    let (ok, _, err) = run_cli(
        &[&["convert", "dates.csv", "-o", "dates.mcap"][..], &args].concat(),
        d,
    );
    assert!(
        ok && err.contains("written 6, dropped 1 (no return 1), 0 bad lines"),
        "{err}"
    );
    assert_eq!(mcap_log_times(&d.join("dates.mcap")), [0, ms(3), ms(6)]);
    // A unit pantilt does not know is an error that names the column.
    std::fs::write(d.join("min.csv"), "time (min),distance,pan,tilt\n1,1,0,0\n").unwrap();
    let (ok, _, err) = run_cli(&["convert", "min.csv", "-o", "min.mcap"], d);
    assert!(
        !ok && err.contains(
            "column 'time (min)' names the unit 'min', which is not one of s, ms, us, ns"
        ),
        "{err}"
    );
    // Two time columns: the first stamps.
    std::fs::write(
        d.join("two.csv"),
        format!(
            "millis,micros,distance,pan,tilt\n{}",
            (0..3)
                .map(|i| format!("{},{},1,{i},0\n", 1000 + i, 7))
                .collect::<String>()
        ),
    )
    .unwrap();
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "two.csv",
            "-o",
            "two.mcap",
            "--message-samples",
            "1",
        ],
        d,
    );
    assert!(ok, "{err}");
    assert_eq!(
        mcap_log_times(&d.join("two.mcap")),
        [ms(1000), ms(1001), ms(1002)]
    );
}

fn mcap_holds_pointcloud2_messages_in_the_ros_frame() {
    let (mut rng, _) = rng("mcap_read_back");
    let dir = tempfile::tempdir().unwrap();
    let truth = scan(&mut rng, dir.path(), 1000);
    convert(
        dir.path(),
        "s.mcap",
        &[
            "--fields",
            "intensity,range,index",
            "--message-samples",
            "300",
            "--rate",
            "200",
            "--topic",
            "/rig/cloud",
        ],
    );
    let bytes = std::fs::read(dir.path().join("s.mcap")).unwrap();
    let mut seen = 0;
    for (m, message) in mcap::MessageStream::new(&bytes).unwrap().enumerate() {
        let message = message.unwrap();
        let schema = message.channel.schema.as_ref().unwrap();
        assert_eq!(
            (
                message.channel.topic.as_str(),
                message.channel.message_encoding.as_str()
            ),
            ("/rig/cloud", "cdr")
        );
        assert_eq!(
            (schema.name.as_str(), schema.encoding.as_str()),
            ("sensor_msgs/msg/PointCloud2", "ros2msg")
        );
        // 300 points a message at 200 samples/s: 1.5 s apart.
        assert_eq!(message.log_time, m as u64 * 1_500_000_000);
        let mut c = Cdr {
            b: &message.data,
            at: 4,
        };
        assert_eq!(&message.data[..4], &[0, 1, 0, 0], "CDR little-endian");
        let (sec, nsec) = (c.u32(), c.u32());
        assert_eq!(sec as u64 * 1_000_000_000 + nsec as u64, message.log_time);
        assert_eq!(c.string(), "pantilt");
        let (height, width) = (c.u32(), c.u32());
        assert_eq!((height, width), (1, [300, 300, 300, 100][m]));
        let fields: Vec<(String, u32, u8, u32)> = (0..c.u32())
            .map(|_| (c.string(), c.u32(), c.u8(), c.u32()))
            .collect();
        let want: Vec<(String, u32, u8, u32)> = [
            ("x", 7),
            ("y", 7),
            ("z", 7),
            ("intensity", 7),
            ("range", 7),
            ("index", 6),
        ]
        .iter()
        .enumerate()
        .map(|(i, (n, t))| (n.to_string(), 4 * i as u32, *t, 1))
        .collect();
        assert_eq!(fields, want);
        assert_eq!(c.u8(), 0, "little-endian data");
        let (step, row) = (c.u32(), c.u32());
        assert_eq!((step, row), (24, 24 * width));
        let data = &c.b[c.at + 4..c.at + 4 + c.u32() as usize];
        let f32_at = |i: usize, k: usize| {
            f32::from_le_bytes(data[24 * i + 4 * k..][..4].try_into().unwrap()) as f64
        };
        for i in 0..width as usize {
            let t = &truth[seen + i];
            // The ROS frame (REP-103, flu): y to the left, the seed frame's y negated.
            check_xyz(
                "mcap",
                seen + i,
                [f32_at(i, 0), -f32_at(i, 1), f32_at(i, 2)],
                t,
                2e-5,
            );
            close("intensity", i, f32_at(i, 3), t.intensity, 0.0);
            close("range", i, f32_at(i, 4), t.d, 1e-5 * t.d);
            let index = u32::from_le_bytes(data[24 * i + 20..][..4].try_into().unwrap());
            assert_eq!(index as usize, seen + i);
        }
        seen += width as usize;
    }
    assert_eq!(seen, truth.len());
}
