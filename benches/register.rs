//! `pantilt register`'s work on generated sites of the workshop room (sites of hobby stations,
//! 1 cm noise): four stations of about 30 k samples each (the goal: under a second), and with
//! `PANTILT_BENCH_BIG=1` ten of about 1 Mi each (the goal: under 30 s). Reading the files is
//! `convert`'s, benched in `stages`; this is registration from the points on.

use criterion::{criterion_group, criterion_main, Criterion};
use pantilt::hooks::scene::{scan_angles, Furnished, RasterScan};
use pantilt::{Backend, Point, Pose, RegisterOptions, Rig, StationPoints};

/// Spots clear of the workshop's furniture, metres apart, at assorted yaws.
const SPOTS: [([f64; 3], f64); 10] = [
    ([0.0, 0.0, 0.0], 0.0),
    ([2.5, 1.0, 0.1], 40.0),
    ([-2.0, 1.0, -0.1], -75.0),
    ([3.0, -1.5, 0.0], 160.0),
    ([-1.0, -2.0, 0.05], 100.0),
    ([0.5, 2.8, 0.0], -140.0),
    ([-3.2, 2.5, 0.0], 15.0),
    ([4.0, 0.0, -0.05], -30.0),
    ([1.5, -0.2, 0.1], 65.0),
    ([-3.3, -0.3, 0.0], 120.0),
];

fn site(stations: usize, step: f64) -> Vec<StationPoints> {
    let room = Furnished::workshop();
    let angles = RasterScan {
        pan: (-180.0, 180.0 - step),
        tilt: (-60.0, 60.0),
        step,
    }
    .angles();
    SPOTS[..stations]
        .iter()
        .enumerate()
        .map(|(k, (position, yaw))| {
            let pose = Pose {
                position: *position,
                yaw: *yaw,
                ..Pose::default()
            };
            let truth = Rig {
                pose,
                ..Rig::default()
            };
            let (samples, _) = scan_angles(&angles, &truth, &room, 0.01, k as u64);
            let points: Vec<Point> = Backend::cpu()
                .transform(&Rig::default(), &samples)
                .unwrap()
                .into_iter()
                .filter(|p| p.x.is_finite())
                .collect();
            StationPoints {
                name: format!("station {k}"),
                points,
                pose: Pose::default(),
            }
        })
        .collect()
}

fn register(c: &mut Criterion) {
    let mut g = c.benchmark_group("register");
    g.sample_size(10);
    // 300 × 101 angles: 30 300 samples a station.
    let small = site(4, 1.2);
    g.bench_function("4 stations x 30k", |b| {
        b.iter(|| pantilt::register_points(&small, &RegisterOptions::default()).unwrap())
    });
    if std::env::var("PANTILT_BENCH_BIG").is_ok() {
        // 1800 × 601 angles: 1.08 M samples a station.
        let big = site(10, 0.2);
        g.bench_function("10 stations x 1M", |b| {
            b.iter(|| pantilt::register_points(&big, &RegisterOptions::default()).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, register);
criterion_main!(benches);
