//! Registration of sites: stations placed at random spots of a furnished room (several metres
//! apart, any yaw) and scanned by ray casting, the poses found from the scans alone. A
//! station's error is the displacement of its own points placed by the fitted pose against the
//! same points placed by the true one (RMS over its points: the range noise does not count),
//! in the frame of station 0.

use crate::common;

use crate::common::{note, rng, run_cli};
use glam::{DMat3, DVec3};
use pantilt::hooks::scene::{scan_angles, Aabb, Furnished, Plane, RasterScan, Surfaces};
use pantilt::{
    Backend, Dof, Point, Pose, RegisterError, RegisterOptions, Registration, Rig, Sample,
    StationPoints,
};
use rand::rngs::StdRng;
use rand::Rng;

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    vec![
        common::cpu("hobby_site_of_four_stations", hobby_site_of_four_stations),
        common::cpu(
            "survey_site_of_three_stations",
            survey_site_of_three_stations,
        ),
        common::cpu("unlevelled_site_with_six_dof", unlevelled_site_with_six_dof),
        common::cpu("a_bare_room_is_ambiguous", a_bare_room_is_ambiguous),
        common::cpu(
            "stations_of_two_rooms_are_refused",
            stations_of_two_rooms_are_refused,
        ),
        common::cpu(
            "scenes_back_to_back_are_refused_in_every_order",
            scenes_back_to_back_are_refused_in_every_order,
        ),
        common::cpu(
            "rooms_sharing_a_wall_are_refused_in_every_order",
            rooms_sharing_a_wall_are_refused_in_every_order,
        ),
        common::cpu("a_cave_without_planes", a_cave_without_planes),
        common::ignored(
            "cave_sigmas_are_honest_over_a_hundred_stations",
            cave_sigmas_are_honest_over_a_hundred_stations,
        ),
        common::cpu(
            "a_bare_corridor_fixes_no_shift_along_it",
            a_bare_corridor_fixes_no_shift_along_it,
        ),
        common::cpu(
            "site_file_round_trip_and_input_order",
            site_file_round_trip_and_input_order,
        ),
    ]
}

/// The rig every station is scanned with (known brackets, as after `pantilt calibrate`).
fn rig() -> Rig {
    Rig {
        tilt_translation: [0.02, 0.0, 0.03],
        ..Rig::default()
    }
}

/// Station spots in `room`: a metre from the walls, half a metre from furniture, 2.5 m from
/// one another; any yaw; pitch and roll up to `tilt` degrees.
fn spots(rng: &mut StdRng, room: &Furnished, n: usize, tilt: f64) -> Vec<Pose> {
    let mut out: Vec<Pose> = Vec::new();
    let mut tries = 0;
    while out.len() < n {
        // The first spots can leave no room for the rest: start again.
        tries += 1;
        if tries % 10_000 == 0 {
            out.clear();
        }
        let p = DVec3::new(
            rng.random_range(room.room.min.x + 1.0..room.room.max.x - 1.0),
            rng.random_range(room.room.min.y + 1.0..room.room.max.y - 1.0),
            rng.random_range(-0.2..0.3),
        );
        let clear = room.boxes.iter().all(|b| {
            let grown = Aabb {
                min: b.min - DVec3::splat(0.5),
                max: b.max + DVec3::splat(0.5),
            };
            !grown.contains(p)
        });
        let apart = out
            .iter()
            .all(|q| (DVec3::from(q.position) - p).length() > 2.5);
        if clear && apart {
            out.push(Pose {
                position: p.into(),
                yaw: rng.random_range(-180.0..180.0),
                pitch: if tilt > 0.0 {
                    rng.random_range(-tilt..tilt)
                } else {
                    0.0
                },
                roll: if tilt > 0.0 {
                    rng.random_range(-tilt..tilt)
                } else {
                    0.0
                },
            });
        }
    }
    out
}

/// A whole turn of pan, tilt −60..60°, every `step` degrees.
fn scan(step: f64) -> RasterScan {
    RasterScan {
        pan: (-180.0, 180.0 - step),
        tilt: (-60.0, 60.0),
        step,
    }
}

/// The samples of a station at `pose` in `room`.
fn station_samples(
    room: &impl Surfaces,
    pose: &Pose,
    step: f64,
    noise: f64,
    seed: u64,
) -> Vec<Sample> {
    let truth = Rig {
        pose: *pose,
        ..rig()
    };
    scan_angles(&scan(step).angles(), &truth, room, noise, seed).0
}

/// The station's points in its scanner's frame, finite ones.
fn points(samples: &[Sample]) -> Vec<Point> {
    Backend::cpu()
        .transform(&rig(), samples)
        .unwrap()
        .into_iter()
        .filter(|p| p.x.is_finite())
        .collect()
}

fn rotation(p: &Pose) -> DMat3 {
    p.rotation()
}

fn place(p: &Pose, x: DVec3) -> DVec3 {
    rotation(p) * x + DVec3::from(p.position)
}

/// Station `s`'s true pose in the site frame (station 0's).
fn site_pose(truth: &[Pose], s: usize) -> (DMat3, DVec3) {
    let (r0, p0) = (rotation(&truth[0]), DVec3::from(truth[0].position));
    let (rs, ps) = (rotation(&truth[s]), DVec3::from(truth[s].position));
    (r0.transpose() * rs, r0.transpose() * (ps - p0))
}

/// Each station's RMS displacement, its position and yaw errors over their sigmas (the
/// position's worst axis), and its position error, metres.
fn errors(
    truth: &[Pose],
    reg: &Registration,
    clouds: &[Vec<Point>],
) -> Vec<(f64, f64, f64, DVec3)> {
    (0..truth.len())
        .map(|s| {
            let (r, t) = site_pose(truth, s);
            let fit = &reg.stations[s].pose;
            let sum: f64 = clouds[s]
                .iter()
                .map(|p| {
                    let x = DVec3::new(p.x as f64, p.y as f64, p.z as f64);
                    (place(fit, x) - (r * x + t)).length_squared()
                })
                .sum();
            let rms = (sum / clouds[s].len() as f64).sqrt();
            let sigma = &reg.stations[s].sigma;
            let dp = DVec3::from(fit.position) - t;
            let pos = if s == 0 {
                0.0
            } else {
                (0..3)
                    .map(|k| dp[k].abs() / sigma.position[k])
                    .fold(0.0, f64::max)
            };
            let true_yaw = r.x_axis.y.atan2(r.x_axis.x).to_degrees();
            let dyaw = (fit.yaw - true_yaw + 540.0).rem_euclid(360.0) - 180.0;
            let yaw = if s == 0 { 0.0 } else { dyaw.abs() / sigma.yaw };
            (rms, pos, yaw, dp)
        })
        .collect()
}

struct Site {
    truth: Vec<Pose>,
    clouds: Vec<Vec<Point>>,
}

fn site(rng: &mut StdRng, room: &Furnished, n: usize, step: f64, noise: f64, tilt: f64) -> Site {
    let truth = spots(rng, room, n, tilt);
    let clouds = truth
        .iter()
        .enumerate()
        .map(|(k, p)| {
            points(&station_samples(
                room,
                p,
                step,
                noise,
                rng.random::<u64>() ^ k as u64,
            ))
        })
        .collect();
    Site { truth, clouds }
}

fn stations(site: &Site) -> Vec<StationPoints> {
    site.clouds
        .iter()
        .enumerate()
        .map(|(k, c)| StationPoints {
            name: format!("station{k}"),
            points: c.clone(),
            pose: Pose::default(),
        })
        .collect()
}

fn register(site: &Site, dof: Dof) -> pantilt::Result<Registration> {
    register_told(site, dof, None)
}

/// [`register`], telling `progress` of each step.
fn register_told(
    site: &Site,
    dof: Dof,
    progress: Option<pantilt::RegisterProgress>,
) -> pantilt::Result<Registration> {
    let opts = RegisterOptions {
        dof,
        progress,
        ..RegisterOptions::default()
    };
    let mut st = stations(site);
    if dof == Dof::Four {
        // The rigs know their pitch and roll (zero here: levelled), and nothing else.
        for (s, t) in st.iter_mut().zip(&site.truth) {
            s.pose.pitch = t.pitch;
            s.pose.roll = t.roll;
        }
        // Station 0's rig pose is the site frame: its own frame.
        st[0].pose = Pose::default();
    }
    pantilt::register_points(&st, &opts)
}

fn check_site(
    name: &str,
    rms_limit: f64,
    sigmas: Option<(f64, f64)>,
    site: &Site,
    reg: &Registration,
    seed: u64,
) {
    let errs = errors(&site.truth, reg, &site.clouds);
    for (s, (rms, pos, yaw, dp)) in errs.iter().enumerate() {
        let st = &reg.stations[s];
        note(&format!(
            "{name}: station {s}: rms error {:.2} mm, position error {pos:.2} sigma, yaw error \
             {yaw:.2} sigma (position error {:.2?} mm, sigma {:.2?} mm, {:.4}°); rms {:.2} mm, \
             overlap {:.0}%",
            rms * 1e3,
            (*dp * 1e3).to_array(),
            st.sigma.position.map(|v| v * 1e3),
            st.sigma.yaw,
            st.rms * 1e3,
            st.overlap * 100.0
        ));
        assert!(
            *rms < rms_limit,
            "seed {seed}: {name}: station {s} is {:.2} mm off (limit {:.1} mm): {:?} vs truth {:?}",
            rms * 1e3,
            rms_limit * 1e3,
            st.pose,
            site.truth[s]
        );
        if let Some((kp, ky)) = sigmas {
            assert!(
                *pos < kp && *yaw < ky,
                "seed {seed}: {name}: station {s}'s error is {pos:.1} sigmas in position and \
                 {yaw:.1} in yaw (limits {kp} and {ky}): sigma {:?}",
                st.sigma
            );
        }
    }
}

fn hobby_site_of_four_stations() {
    let (mut rng, seed) = rng("hobby_site_of_four_stations");
    let room = Furnished::workshop();
    let site = site(&mut rng, &room, 4, 1.0, 0.01, 0.0);
    let reg = register(&site, Dof::Four).unwrap_or_else(|e| panic!("seed {seed}: {}", e.chain()));
    // Within 3 mm (over 747 stations of seeds 471–720, at most 2.0 mm), position and yaw
    // within 4 sigmas. The horizontal sigmas hold a systematic term (2 % of the residual RMS,
    // place.rs's SYSTEMATIC) chosen on seeds 471–620; on 621–720 the worst of 297 stations was
    // 3.4 sigmas.
    check_site("hobby", 0.003, Some((4.0, 4.0)), &site, &reg, seed);
}

fn survey_site_of_three_stations() {
    let (mut rng, seed) = rng("survey_site_of_three_stations");
    let room = Furnished::workshop();
    let site = site(&mut rng, &room, 3, 0.5, 0.002, 0.0);
    // Progress is told of every step, from every thread, and ends at the last.
    let told = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let tell = told.clone();
    let progress: pantilt::RegisterProgress =
        std::sync::Arc::new(move |done, steps| tell.lock().unwrap().push((done, steps)));
    let reg = register_told(&site, Dof::Four, Some(progress))
        .unwrap_or_else(|e| panic!("seed {seed}: {}", e.chain()));
    let mut told = told.lock().unwrap().clone();
    told.sort();
    // Three stations: three read (in memory here), three pairs, the joint refinement; each
    // count told once.
    let last = told.last().copied();
    let all = told.len();
    told.dedup_by_key(|t| t.0);
    assert!(
        last == Some((7, 7)) && told.iter().all(|t| t.1 == 7) && told.len() == all,
        "seed {seed}: progress told {told:?}"
    );
    check_site("survey", 0.002, None, &site, &reg, seed);
}

fn unlevelled_site_with_six_dof() {
    let (mut rng, seed) = rng("unlevelled_site_with_six_dof");
    let room = Furnished::workshop();
    let site = site(&mut rng, &room, 3, 1.0, 0.005, 3.0);
    let reg = register(&site, Dof::Six).unwrap_or_else(|e| panic!("seed {seed}: {}", e.chain()));
    check_site("unlevelled", 0.004, None, &site, &reg, seed);
}

fn a_bare_room_is_ambiguous() {
    let (mut rng, seed) = rng("a_bare_room_is_ambiguous");
    let room = Furnished {
        boxes: Vec::new(),
        ..Furnished::workshop()
    };
    let site = site(&mut rng, &room, 2, 1.0, 0.01, 0.0);
    match register(&site, Dof::Four) {
        Err(pantilt::Error::Register(RegisterError::Ambiguous { candidates, .. })) => {
            assert!(candidates.len() >= 2, "seed {seed}: {candidates:?}");
            // The true pose and its half turn about the room's centre are both there.
            let yaws: Vec<f64> = candidates.iter().map(|c| c.pose.yaw).collect();
            let half = yaws.iter().any(|a| {
                yaws.iter()
                    .any(|b| ((a - b).rem_euclid(360.0) - 180.0).abs() < 3.0)
            });
            assert!(
                half,
                "seed {seed}: no two candidates half a turn apart: {yaws:?}"
            );
        }
        Err(e) => panic!("seed {seed}: refused, but not as ambiguous: {}", e.chain()),
        Ok(reg) => panic!("seed {seed}: a bare room gave one answer: {reg:?}"),
    }
}

fn stations_of_two_rooms_are_refused() {
    let (mut rng, seed) = rng("stations_of_two_rooms_are_refused");
    let a = Furnished::workshop();
    // Another room: smaller, its furniture elsewhere.
    let b = Furnished {
        room: Aabb {
            min: DVec3::new(-2.5, -2.0, -1.1),
            max: DVec3::new(3.0, 2.5, 1.3),
        },
        boxes: vec![
            Aabb {
                min: DVec3::new(-2.5, 1.2, -1.1),
                max: DVec3::new(-1.0, 2.5, 0.6),
            },
            Aabb {
                min: DVec3::new(1.2, -1.2, -1.1),
                max: DVec3::new(2.0, -0.6, -0.3),
            },
        ],
    };
    let one = site(&mut rng, &a, 1, 1.0, 0.01, 0.0);
    let two = site(&mut rng, &b, 1, 1.0, 0.01, 0.0);
    let both = Site {
        truth: [one.truth, two.truth].concat(),
        clouds: [one.clouds, two.clouds].concat(),
    };
    match register(&both, Dof::Four) {
        Err(pantilt::Error::Register(RegisterError::Disconnected { groups, .. })) => {
            assert_eq!(groups, vec![vec![0], vec![1]], "seed {seed}");
        }
        Err(pantilt::Error::Register(RegisterError::Ambiguous { .. })) => {}
        Err(e) => panic!("seed {seed}: refused, but not as two scenes: {}", e.chain()),
        Ok(reg) => panic!("seed {seed}: two rooms were registered as one: {reg:?}"),
    }
}

/// A corridor 20 × 2.4 × 2.6 m, somewhere else than the workshop: its long walls are as flat
/// as the workshop's, so that one of them fits the back of a workshop wall.
fn corridor() -> Furnished {
    let b = |min: [f64; 3], max: [f64; 3]| Aabb {
        min: DVec3::from(min),
        max: DVec3::from(max),
    };
    Furnished {
        room: b([-10.0, -1.2, -1.2], [10.0, 1.2, 1.4]),
        boxes: vec![
            b([-6.0, 0.7, -1.2], [-5.2, 1.2, 0.4]),  // a cabinet
            b([2.0, -1.2, -1.2], [2.6, -0.8, -0.3]), // a crate
            b([7.0, 0.9, -1.2], [7.3, 1.2, 1.4]),    // a pillar
        ],
    }
}

/// The room next door to the workshop, through its east wall (15 cm thick): its west wall is
/// the other face of the workshop's east one.
fn next_door() -> Furnished {
    let b = |min: [f64; 3], max: [f64; 3]| Aabb {
        min: DVec3::from(min),
        max: DVec3::from(max),
    };
    Furnished {
        room: b([5.15, -3.0, -1.2], [11.0, 4.0, 1.4]),
        boxes: vec![
            b([9.5, -3.0, -1.2], [11.0, -1.8, 0.6]), // a wardrobe in a corner
            b([6.5, 2.6, -1.2], [8.0, 4.0, -0.4]),   // a bed
            b([8.2, 0.2, -1.2], [8.8, 0.9, -0.5]),   // a box
        ],
    }
}

/// Two stations of the workshop and one of `other` (a scene that shares nothing the scanner
/// sees with it), scanned on a 1.5° grid, registered in every order of the three inputs: each
/// is refused as not one scene, and no group it names joins the two. (Before surfaces had a
/// side, 5 of 16 seeds joined them in some order.) A lidar sees no wall from behind, so a pose that
/// puts one station's wall on the back of another's is no fit, however well the faces match.
fn refused_as_two_scenes(name: &str, other: &Furnished) {
    let (mut rng, seed) = rng(name);
    let room = Furnished::workshop();
    let here = site(&mut rng, &room, 2, 1.5, 0.01, 0.0);
    let there = site(&mut rng, other, 1, 1.5, 0.01, 0.0);
    let all = Site {
        truth: [here.truth, there.truth].concat(),
        clouds: [here.clouds, there.clouds].concat(),
    };
    let orders = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    for order in orders {
        let site = Site {
            truth: order.iter().map(|&k| all.truth[k]).collect(),
            clouds: order.iter().map(|&k| all.clouds[k].clone()).collect(),
        };
        // Station k of this order is station order[k] of the scene: 0 and 1 the workshop's.
        // No group may hold both scenes (the workshop's two stations may fail to pair, on
        // a 1.5° grid now and then: a refusal too, not a wrong answer).
        let workshop = |k: usize| order[k] < 2;
        match register(&site, Dof::Four) {
            Err(pantilt::Error::Register(RegisterError::Disconnected { groups, .. })) => {
                assert!(
                    groups
                        .iter()
                        .all(|g| g.iter().all(|&k| workshop(k) == workshop(g[0]))),
                    "seed {seed}: {name}, order {order:?}: a group of both scenes: {groups:?}"
                );
            }
            Err(e) => panic!(
                "seed {seed}: {name}, order {order:?}: refused, but not as two scenes: {}",
                e.chain()
            ),
            Ok(reg) => {
                let placed: Vec<String> = reg
                    .stations
                    .iter()
                    .map(|s| format!("{:?} overlap {:.2}", s.pose, s.overlap))
                    .collect();
                panic!(
                    "seed {seed}: {name}, order {order:?}: two scenes registered as one: {placed:#?}"
                )
            }
        }
    }
}

fn scenes_back_to_back_are_refused_in_every_order() {
    refused_as_two_scenes(
        "scenes_back_to_back_are_refused_in_every_order",
        &corridor(),
    );
}

fn rooms_sharing_a_wall_are_refused_in_every_order() {
    refused_as_two_scenes(
        "rooms_sharing_a_wall_are_refused_in_every_order",
        &next_door(),
    );
}

/// A cave's chamber: no plane anywhere. An ellipsoid of 10 × 7 × 3.6 m whose rock bulges and
/// recedes by up to half a metre in lumps a metre or two across, leaning one way (no turn maps
/// it onto itself).
struct Cave;

impl Cave {
    /// Negative inside the chamber, positive in the rock.
    fn rock(&self, x: DVec3) -> f64 {
        let shell = DVec3::new(x.x / 5.0, x.y / 3.5, x.z / 1.8).length() - 1.0;
        let lumps = 0.08 * (1.9 * x.x + 0.3).sin() * (1.3 * x.y - 0.8).cos()
            + 0.05 * (2.7 * x.y + 1.1 * x.z).sin()
            + 0.04 * (3.3 * x.x - 2.1 * x.z + 0.5).cos()
            + 0.02 * x.x;
        shell + lumps
    }
}

impl Surfaces for Cave {
    /// Marched in 3 cm steps to the rock, then bisected to a micrometre.
    fn surface(&self, o: DVec3, dir: DVec3) -> (f64, Plane) {
        let (mut lo, mut hi) = (0.0, 0.03);
        while self.rock(o + hi * dir) < 0.0 {
            lo = hi;
            hi += 0.03;
            if hi > 30.0 {
                return (
                    f64::INFINITY,
                    Plane {
                        normal: DVec3::Z,
                        offset: 0.0,
                    },
                );
            }
        }
        while hi - lo > 1e-6 {
            let mid = 0.5 * (lo + hi);
            if self.rock(o + mid * dir) < 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let x = o + lo * dir;
        let e = 1e-5;
        let g = DVec3::new(
            self.rock(x + DVec3::X * e) - self.rock(x - DVec3::X * e),
            self.rock(x + DVec3::Y * e) - self.rock(x - DVec3::Y * e),
            self.rock(x + DVec3::Z * e) - self.rock(x - DVec3::Z * e),
        )
        .normalize();
        (
            lo,
            Plane {
                normal: g,
                offset: -g.dot(x),
            },
        )
    }
}

/// Three stations 2 m apart or more in the cave, at any yaw, scanned as a hobby rig does
/// (1 cm noise, a 1° grid).
fn cave_site(rng: &mut StdRng) -> Site {
    let cave = Cave;
    let mut truth: Vec<Pose> = Vec::new();
    let mut tries = 0;
    while truth.len() < 3 {
        // Two spots can leave no room for a third (1.2 m either side of the middle, seed
        // 29 once): start again.
        tries += 1;
        if tries % 1000 == 0 {
            truth.clear();
        }
        let p = DVec3::new(
            rng.random_range(-2.5..2.5),
            rng.random_range(-1.2..1.2),
            rng.random_range(-0.2..0.3),
        );
        if truth
            .iter()
            .all(|q| (DVec3::from(q.position) - p).length() > 2.0)
        {
            truth.push(Pose {
                position: p.into(),
                yaw: rng.random_range(-180.0..180.0),
                ..Pose::default()
            });
        }
    }
    let clouds = truth
        .iter()
        .map(|p| points(&station_samples(&cave, p, 1.0, 0.01, rng.random())))
        .collect();
    Site { truth, clouds }
}

/// A cave shows no walls for the plane search: its stations are placed by their local
/// features, each held to the other's rock by the quadric of its neighbours (a plane through
/// their centroid sits inside a curved wall: with it, 40 stations of seeds 1–20 were 2.6 mm
/// off (RMS) and up to 6 sigmas), within 2 mm and 5 sigmas. (Over the 100 stations of seeds
/// 1–50 they were 0.37 mm off (RMS), at most 0.90; the worst position axis 3.7 sigmas, the
/// worst yaw 4.2: a fresh seed every run, so the bound leaves that margin, and
/// `cave_sigmas_are_honest_over_a_hundred_stations` holds the distribution.)
fn a_cave_without_planes() {
    let (mut rng, seed) = rng("a_cave_without_planes");
    let site = cave_site(&mut rng);
    let reg = register(&site, Dof::Four).unwrap_or_else(|e| panic!("seed {seed}: {}", e.chain()));
    check_site("cave", 0.002, Some((5.0, 5.0)), &site, &reg, seed);
}

/// The sigmas of cave stations are honest: over 100 stations (50 sites) the errors' RMS over
/// the sigmas is within 0.8–1.25 on each axis and in yaw, none beyond 4. A minute's run, so
/// the default run leaves it out: `cargo test --test suite -- --ignored register::cave_sigmas`.
fn cave_sigmas_are_honest_over_a_hundred_stations() {
    let (mut rng, seed) = rng("cave_sigmas_are_honest_over_a_hundred_stations");
    const SITES: usize = 50;
    // Errors over sigmas: x, y, z, yaw.
    let mut z: [Vec<f64>; 4] = Default::default();
    let mut worst_mm = 0.0f64;
    for k in 0..SITES {
        let site = cave_site(&mut rng);
        let reg = register(&site, Dof::Four)
            .unwrap_or_else(|e| panic!("seed {seed}, site {k}: {}", e.chain()));
        let errs = errors(&site.truth, &reg, &site.clouds);
        for (s, (rms, _, _, dp)) in errs.iter().enumerate().skip(1) {
            let st = &reg.stations[s];
            for a in 0..3 {
                z[a].push(dp[a] / st.sigma.position[a]);
            }
            let (r, _) = site_pose(&site.truth, s);
            let true_yaw = r.x_axis.y.atan2(r.x_axis.x).to_degrees();
            let dyaw = (st.pose.yaw - true_yaw + 540.0).rem_euclid(360.0) - 180.0;
            z[3].push(dyaw / st.sigma.yaw);
            worst_mm = worst_mm.max(rms * 1e3);
        }
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let max = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let names = ["x", "y", "z", "yaw"];
    note(&format!(
        "cave sigmas over {} stations: errors' RMS over sigmas {}; at most {}; the worst station \
         {worst_mm:.2} mm off",
        z[0].len(),
        names
            .iter()
            .zip(&z)
            .map(|(n, v)| format!("{n} {:.2}", rms(v)))
            .collect::<Vec<_>>()
            .join(", "),
        names
            .iter()
            .zip(&z)
            .map(|(n, v)| format!("{n} {:.2}", max(v)))
            .collect::<Vec<_>>()
            .join(", "),
    ));
    for (n, v) in names.iter().zip(&z) {
        assert!(
            (0.8..=1.25).contains(&rms(v)) && max(v) < 4.0,
            "seed {seed}: the errors' RMS over the {n} sigmas is {:.2} (0.8–1.25), at most {:.2} \
             (under 4)",
            rms(v),
            max(v)
        );
    }
}

/// A bare corridor (2.4 m wide, its ends beyond the sensor's 8 m): its walls, floor and
/// ceiling fix every pose term but the shift along it. Three stations 2–3 m apart along it are
/// refused as degenerate, naming that direction, or placed with a sigma along it at least as
/// large as the error there.
fn a_bare_corridor_fixes_no_shift_along_it() {
    let (mut rng, seed) = rng("a_bare_corridor_fixes_no_shift_along_it");
    let corridor = Furnished {
        room: Aabb {
            min: DVec3::new(-40.0, -1.2, -1.2),
            max: DVec3::new(40.0, 1.2, 1.4),
        },
        // A cable tray along one wall: no half turn maps the corridor onto itself, and
        // nothing marks a place along it.
        boxes: vec![Aabb {
            min: DVec3::new(-40.0, 0.9, 1.1),
            max: DVec3::new(40.0, 1.2, 1.4),
        }],
    };
    let truth: Vec<Pose> = (0..3)
        .map(|k| Pose {
            position: [
                2.5 * k as f64 + rng.random_range(-0.4..0.4),
                rng.random_range(-0.4..0.4),
                rng.random_range(-0.2..0.3),
            ],
            yaw: rng.random_range(-180.0..180.0),
            ..Pose::default()
        })
        .collect();
    const RANGE: f32 = 8.0;
    let clouds = truth
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let mut c = points(&station_samples(&corridor, p, 1.0, 0.01, seed ^ k as u64));
            c.retain(|p| (p.x * p.x + p.y * p.y + p.z * p.z).sqrt() < RANGE);
            c
        })
        .collect();
    let site = Site { truth, clouds };
    // The corridor's axis in station 0's frame (levelled: the rigs are).
    let yaw0 = site.truth[0].yaw.to_radians();
    let along = DVec3::new(yaw0.cos(), -yaw0.sin(), 0.0);
    match register(&site, Dof::Four) {
        Err(pantilt::Error::Register(RegisterError::Degenerate { direction, .. })) => {
            let cos = DVec3::from(direction).dot(along).abs();
            note(&format!(
                "corridor: refused as degenerate along {direction:.3?}, {:.2}° off the axis",
                cos.min(1.0).acos().to_degrees()
            ));
            assert!(
                cos > 3f64.to_radians().cos(),
                "seed {seed}: the shift named, {direction:.3?}, is not along the corridor \
                 {along:.3?}"
            );
        }
        Ok(reg) => {
            let errs = errors(&site.truth, &reg, &site.clouds);
            for (s, (_, _, _, dp)) in errs.iter().enumerate().skip(1) {
                let st = &reg.stations[s];
                let off = dp.dot(along).abs();
                note(&format!(
                    "corridor: station {s} placed {:.1} mm off along the corridor, weakest sigma \
                     {:.1} mm",
                    off * 1e3,
                    st.weakest.sigma * 1e3
                ));
                assert!(
                    off <= 3.0 * st.weakest.sigma,
                    "seed {seed}: station {s} is {:.1} mm off along the corridor, its weakest \
                     sigma {:.1} mm",
                    off * 1e3,
                    st.weakest.sigma * 1e3
                );
            }
        }
        Err(e) => panic!("seed {seed}: refused, but not as degenerate: {}", e.chain()),
    }
}

/// Text scans of a site, and the command line: register writes a site file, convert --site
/// gives the cloud that rig files with those poses give, and registering with the inputs
/// shuffled (the same first station) moves no relative pose by more than its sigma.
fn site_file_round_trip_and_input_order() {
    let (mut rng, seed) = rng("site_file_round_trip_and_input_order");
    let room = Furnished::workshop();
    let truth = spots(&mut rng, &room, 3, 0.0);
    let dir = tempfile::tempdir().unwrap();
    let mut names = Vec::new();
    for (k, pose) in truth.iter().enumerate() {
        let samples = station_samples(&room, pose, 1.0, 0.01, seed ^ k as u64);
        let mut text = String::from("# scan from the serial port\npan,tilt,distance\n");
        for s in &samples {
            text += &format!("{:.2},{:.2},{:.4}\n", s.pan, s.tilt, s.distance);
        }
        let name = format!("s{k}.csv");
        std::fs::write(dir.path().join(&name), text).unwrap();
        names.push(name);
    }
    std::fs::write(
        dir.path().join("rig.toml"),
        "tilt_translation = [0.02, 0.0, 0.03]\n",
    )
    .unwrap();
    let register = |order: &[usize], site: &str| {
        let mut args = vec!["register"];
        for &k in order {
            args.push(&names[k]);
        }
        args.extend([
            "--rig",
            "rig.toml",
            "-o",
            site,
            "--report",
            "report.json",
            "--preview",
            "plan.png",
            "-q",
        ]);
        let (ok, _, err) = run_cli(&args, dir.path());
        assert!(ok, "seed {seed}: register failed: {err}");
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap())
                .unwrap();
        report["stations"].as_array().unwrap().clone()
    };
    let a = register(&[0, 1, 2], "site.toml");
    // The plan shows each station's walls in its colour, and its position marked.
    let plan = image::open(dir.path().join("plan.png")).unwrap().to_rgb8();
    for (k, colour) in [[0u8, 114, 178], [213, 94, 0], [0, 158, 115]]
        .iter()
        .enumerate()
    {
        let n = plan.pixels().filter(|p| p.0 == *colour).count();
        assert!(
            n > 1000,
            "seed {seed}: the plan has {n} pixels of station {k}'s colour"
        );
    }
    let b = register(&[0, 2, 1], "shuffled.toml");
    // --add: station 2 into a site of stations 0 and 1, whose poses stay as the file has them.
    register(&[0, 1], "two.toml");
    let (ok, _, err) = run_cli(
        &[
            "register",
            &names[2],
            "--rig",
            "rig.toml",
            "--add",
            "two.toml",
            "-o",
            "added.toml",
            "--report",
            "added.json",
            "-q",
        ],
        dir.path(),
    );
    assert!(ok, "seed {seed}: register --add failed: {err}");
    let added: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("added.json")).unwrap()).unwrap();
    let poses = |name: &str| -> Vec<toml::Value> {
        let text = std::fs::read_to_string(dir.path().join(name)).unwrap();
        let site: toml::Table = text.parse().unwrap();
        let stations = site["station"].as_array().unwrap();
        stations.iter().map(|s| s["pose"].clone()).collect()
    };
    let (two, three) = (poses("two.toml"), poses("added.toml"));
    assert_eq!(
        three[..2],
        two[..],
        "seed {seed}: --add moved a site's station"
    );
    for i in 0..3 {
        let d = added["stations"][2]["pose"]["position"][i]
            .as_f64()
            .unwrap()
            - a[2]["pose"]["position"][i].as_f64().unwrap();
        assert!(
            d.abs() < 3e-3,
            "seed {seed}: the added station is {d} m from the whole site's"
        );
    }
    // The site file is an input of --add, never its output.
    let (ok, _, err) = run_cli(
        &[
            "register", &names[2], "--add", "two.toml", "-o", "two.toml", "-q",
        ],
        dir.path(),
    );
    assert!(!ok && err.contains("two.toml"), "{err}");
    // Station 1 of the first is station 2 of the second.
    for (ka, kb) in [(1, 2), (2, 1)] {
        let (sa, sb) = (&a[ka], &b[kb]);
        let f = |v: &serde_json::Value, k: &str| v["pose"][k].as_f64().unwrap();
        let g = |v: &serde_json::Value, k: &str| v["sigma"][k].as_f64().unwrap();
        let dyaw = (f(sa, "yaw") - f(sb, "yaw") + 540.0).rem_euclid(360.0) - 180.0;
        assert!(
            dyaw.abs() <= g(sa, "yaw").max(g(sb, "yaw")),
            "seed {seed}: station {ka}'s yaw moved by {dyaw}° with the order"
        );
        for i in 0..3 {
            let d = sa["pose"]["position"][i].as_f64().unwrap()
                - sb["pose"]["position"][i].as_f64().unwrap();
            let s = sa["sigma"]["position"][i]
                .as_f64()
                .unwrap()
                .max(sb["sigma"]["position"][i].as_f64().unwrap());
            assert!(
                d.abs() <= s,
                "seed {seed}: station {ka}'s position moved by {d} m with the order (sigma {s})"
            );
        }
    }
    // Each placed station's weakest direction: a unit vector, its sigma at least each axis's
    // (the covariance's largest axis bounds its diagonal).
    for st in &a[1..] {
        let w = &st["weakest"];
        let d: Vec<f64> = (0..3)
            .map(|i| w["direction"][i].as_f64().unwrap())
            .collect();
        let norm = d.iter().map(|x| x * x).sum::<f64>().sqrt();
        let largest = (0..3)
            .map(|i| st["sigma"]["position"][i].as_f64().unwrap())
            .fold(0.0, f64::max);
        let sigma = w["sigma"].as_f64().unwrap();
        assert!(
            (norm - 1.0).abs() < 1e-9 && sigma >= largest * (1.0 - 1e-9) && sigma < 3.0 * largest,
            "seed {seed}: weakest {w} against the axes' sigmas {}",
            st["sigma"]
        );
    }
    // convert --site against rig files holding the site's poses.
    let (ok, _, err) = run_cli(
        &["convert", "--site", "site.toml", "-o", "site.xyz", "-q"],
        dir.path(),
    );
    assert!(ok, "seed {seed}: convert --site failed: {err}");
    let mut args: Vec<String> = vec!["convert".into()];
    args.extend(names.iter().cloned());
    for (k, s) in a.iter().enumerate() {
        let p = &s["pose"];
        let rig = format!(
            "tilt_translation = [0.02, 0.0, 0.03]\n[pose]\nposition = [{}, {}, {}]\nyaw = {}\npitch = {}\nroll = {}\n",
            p["position"][0], p["position"][1], p["position"][2], p["yaw"], p["pitch"], p["roll"]
        );
        let name = format!("posed{k}.toml");
        std::fs::write(dir.path().join(&name), rig).unwrap();
        args.extend(["--rig".into(), name]);
    }
    args.extend(["-o".into(), "rigs.xyz".into(), "-q".into()]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (ok, _, err) = run_cli(&args, dir.path());
    assert!(ok, "seed {seed}: convert with posed rigs failed: {err}");
    let read = |n: &str| -> Vec<[f64; 3]> {
        std::fs::read_to_string(dir.path().join(n))
            .unwrap()
            .lines()
            .filter(|l| !l.starts_with('#') && !l.is_empty())
            .map(|l| {
                let v: Vec<f64> = l
                    .split_whitespace()
                    .take(3)
                    .map(|x| x.parse().unwrap())
                    .collect();
                [v[0], v[1], v[2]]
            })
            .collect()
    };
    // render --site: every station in one depth buffer, as the nearest of their own renders.
    let camera = [
        "--eye",
        "0,0,0.2",
        "--look-at",
        "1,0.3,0",
        "--backend",
        "cpu",
        "-q",
    ];
    let (ok, _, err) = run_cli(
        &[
            &["render", "--site", "site.toml", "-o", "site_depth.png"][..],
            &camera,
        ]
        .concat(),
        dir.path(),
    );
    assert!(ok, "seed {seed}: render --site failed: {err}");
    let depth = |n: &str| {
        image::open(dir.path().join(n))
            .unwrap()
            .to_luma16()
            .into_raw()
    };
    let mut nearest: Vec<u16> = Vec::new();
    for (k, name) in names.iter().enumerate() {
        let (rig, out) = (format!("posed{k}.toml"), format!("s{k}_depth.png"));
        let (ok, _, err) = run_cli(
            &[&["render", name, "--rig", &rig, "-o", &out][..], &camera].concat(),
            dir.path(),
        );
        assert!(ok, "seed {seed}: render failed: {err}");
        let d = depth(&out);
        if nearest.is_empty() {
            nearest = d;
        } else {
            for (a, b) in nearest.iter_mut().zip(d) {
                if b > 0 && (*a == 0 || b < *a) {
                    *a = b;
                }
            }
        }
    }
    let site_depth = depth("site_depth.png");
    assert!(
        site_depth.iter().filter(|d| **d > 0).count() > 1000,
        "seed {seed}"
    );
    // The rigs hold the report's poses, the site file the same to 1e-6: a point that moves by
    // that much may cross a pixel's border, so a few pixels may differ, never many.
    let filled = site_depth.iter().filter(|d| **d > 0).count();
    let differ = site_depth
        .iter()
        .zip(&nearest)
        .filter(|(a, b)| a != b)
        .count();
    assert!(
        differ * 200 < filled,
        "seed {seed}: render --site differs from the stations' nearest in {differ} of {filled} pixels"
    );
    let (x, y) = (read("site.xyz"), read("rigs.xyz"));
    assert_eq!(x.len(), y.len(), "seed {seed}");
    // The site file writes poses to 1e-6 m and 1e-6°: at 10 m, 2e-7 m of turn.
    let worst = x
        .iter()
        .zip(&y)
        .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(worst < 1e-4, "seed {seed}: the clouds differ by {worst} m");
    // A station's scan of more samples than registration holds (an endless stream) is
    // refused, naming it, with the library's cap lowered to below the scans' size.
    let stations: Vec<pantilt::Station> = names
        .iter()
        .map(|n| pantilt::Station {
            path: dir.path().join(n),
            rig: Rig::default(),
            input: None,
        })
        .collect();
    let opts = RegisterOptions {
        max_samples: Some(5000),
        ..RegisterOptions::default()
    };
    match pantilt::register(&stations, &opts) {
        Err(e @ pantilt::Error::TooManySamples { .. }) => {
            let text = e.to_string();
            assert!(text.contains("s0.csv") && text.contains("5000"), "{text}");
        }
        other => panic!("seed {seed}: a scan over the cap gave {other:?}"),
    }
    // A scan changed since is refused, naming it.
    std::fs::write(dir.path().join(&names[1]), "pan,tilt,distance\n0,0,1\n").unwrap();
    let (ok, _, err) = run_cli(
        &["convert", "--site", "site.toml", "-o", "again.xyz", "-q"],
        dir.path(),
    );
    assert!(
        !ok && err.contains("s1.csv") && err.contains("changed"),
        "{err}"
    );
    assert!(!dir.path().join("again.xyz").exists());
}
