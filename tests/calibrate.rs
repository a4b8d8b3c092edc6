//! Self-calibration from a room scan: truth drawn fresh each run (tx, ty, the tilt servo's zero,
//! the range bias), rooms scanned by ray casting with a survey-grade and a hobby rangefinder,
//! the fit started from zeros. The hobby fit's sigmas are compared with the best possible: the
//! Cramér–Rao bound of a fit that knows which surface every point hit and the noise, computed
//! here from the true geometry, independently of the library's fit.

use crate::common;

use crate::common::{rng, run_cli};
use glam::DVec3;
use nalgebra::{DMatrix, Matrix3, Vector3};
use pantilt::hooks::scene::{scan_angles, Aabb, GridScan, Plane, RasterScan, Scene, Surfaces};
use pantilt::{CalibrateOptions, DistanceUnit, Rig, Sample, Sensor, Term};
use rand::rngs::StdRng;
use rand::Rng;

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    vec![
        common::cpu(
            "survey_grade_scan_recovers_the_offsets",
            survey_grade_scan_recovers_the_offsets,
        ),
        common::cpu(
            "hobby_scan_reports_honest_sigmas",
            hobby_scan_reports_honest_sigmas,
        ),
        common::cpu("random_ranges_are_refused", random_ranges_are_refused),
        common::cpu(
            "far_starts_recover_or_are_refused_never_wrong",
            far_starts_recover_or_are_refused_never_wrong,
        ),
        common::cpu(
            "parallel_walls_keep_what_they_cannot_fix",
            parallel_walls_keep_what_they_cannot_fix,
        ),
        common::cpu(
            "real_rooms_fit_from_a_zero_start_or_refuse",
            real_rooms_fit_from_a_zero_start_or_refuse,
        ),
        common::cpu(
            "serpentine_scans_recover_the_backlash",
            serpentine_scans_recover_the_backlash,
        ),
        common::cpu(
            "a_tilt_serpentine_recovers_the_tilt_backlash",
            a_tilt_serpentine_recovers_the_tilt_backlash,
        ),
        common::cpu(
            "a_one_way_scan_says_backlash_cannot_be_seen",
            a_one_way_scan_says_backlash_cannot_be_seen,
        ),
        common::cpu(
            "sparse_scans_fit_what_their_planes_fix",
            sparse_scans_fit_what_their_planes_fix,
        ),
        common::cpu(
            "the_command_line_writes_a_rig_convert_accepts",
            the_command_line_writes_a_rig_convert_accepts,
        ),
        common::cpu(
            "steered_fits_are_right_or_refused",
            steered_fits_are_right_or_refused,
        ),
        common::cpu(
            "a_sensor_floor_and_sentinels_are_left_out",
            a_sensor_floor_and_sentinels_are_left_out,
        ),
        // A known defect, not yet mended (issue 33): run with --ignored.
        common::ignored(
            "beams_through_windows_fit_the_room",
            beams_through_windows_fit_the_room,
        ),
    ]
}

/// A rig of the ranges: tx −4..−1.5 cm, ty 0.5..2 cm, the tilt zero off by 1–3°
/// (either way), the range bias −1..−3 cm; degrees and metres.
fn truth(rng: &mut StdRng) -> Rig {
    let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    Rig {
        tilt_translation: [
            rng.random_range(-0.04..-0.015),
            rng.random_range(0.005..0.02),
            0.0,
        ],
        tilt_offset: sign * rng.random_range(1.0..3.0),
        distance_offset: rng.random_range(-0.03..-0.01),
        ..Rig::default()
    }
}

/// A room of six walls with a box on its floor, of random size around the scanner: one it has
/// never seen.
fn random_room(rng: &mut StdRng) -> Scene {
    use pantilt::hooks::scene::Aabb;
    let floor = -rng.random_range(0.8..1.3);
    let ahead = rng.random_range(1.3..2.2);
    let (half_w, half_d) = (rng.random_range(0.25..0.5), rng.random_range(0.25..0.5));
    let side = rng.random_range(-0.8..0.8);
    Scene {
        room: Aabb {
            min: DVec3::new(
                -rng.random_range(2.0..3.5),
                -rng.random_range(2.0..3.5),
                floor,
            ),
            max: DVec3::new(
                rng.random_range(3.0..5.0),
                rng.random_range(2.0..3.5),
                rng.random_range(1.1..1.8),
            ),
        },
        obstacle: Aabb {
            min: DVec3::new(ahead, side - half_w, floor),
            max: DVec3::new(
                ahead + 2.0 * half_d,
                side + half_w,
                floor + rng.random_range(0.5..1.1),
            ),
        },
    }
}

fn scan(step: f64) -> RasterScan {
    RasterScan {
        pan: (-90.0, 90.0),
        tilt: (-40.0, 60.0),
        step,
    }
}

/// The RMS distance of a rig's cloud of `samples` from the surfaces they hit, over the points
/// there are (a beam that returned nothing has none).
fn rms_to_surfaces(rig: &Rig, samples: &[Sample], planes: &[Plane]) -> f64 {
    let points = pantilt::Backend::cpu().transform(rig, samples).unwrap();
    let (n, s) = points
        .iter()
        .map(|p| DVec3::new(p.x as f64, p.y as f64, p.z as f64))
        .zip(planes)
        .filter(|(x, _)| x.is_finite())
        .fold((0usize, 0.0f64), |(n, s), (x, pl)| {
            (n + 1, s + pl.distance(x).powi(2))
        });
    (s / n as f64).sqrt()
}

/// Asserts that the calibrated rig brings the cloud nearer its surfaces than the start rig
/// (every term zero) did.
fn nearer_than_the_start(
    what: &str,
    cal: &pantilt::Calibration,
    samples: &[Sample],
    planes: &[Plane],
) {
    let (fitted, start) = (
        rms_to_surfaces(&cal.rig, samples, planes),
        rms_to_surfaces(&Rig::default(), samples, planes),
    );
    assert!(
        fitted < start,
        "{what}: RMS {fitted} m, {start} m at the start"
    );
}

/// The RMS distance of a rig's cloud from the surfaces it hit once the cloud is moved by the
/// translation that fits it to them best: where a scanner stands is no part of its rig, and an
/// error in the bracket's offset that is within its tolerance moves the whole cloud nearly
/// rigidly (0.8 mm of tx, 2.3 sigma, added 5.4 % to a survey scan's 1.44 mm RMS to the
/// surfaces; 3.5 % once placed).
fn rms_to_surfaces_wherever_it_stands(rig: &Rig, samples: &[Sample], planes: &[Plane]) -> f64 {
    let points: Vec<DVec3> = pantilt::Backend::cpu()
        .transform(rig, samples)
        .unwrap()
        .iter()
        .map(|p| DVec3::new(p.x as f64, p.y as f64, p.z as f64))
        .collect();
    // Least squares over t of sum (distance(p) + n·t)^2: (sum n n^T) t = -sum n distance(p).
    let (mut a, mut b) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
    for (p, pl) in points.iter().zip(planes) {
        let n = Vector3::new(pl.normal.x, pl.normal.y, pl.normal.z);
        a += n * n.transpose();
        b -= n * pl.distance(*p);
    }
    let t = a.lu().solve(&b).expect("the room's planes face three ways");
    let t = DVec3::new(t.x, t.y, t.z);
    let s: f64 = points
        .iter()
        .zip(planes)
        .map(|(p, pl)| pl.distance(*p + t).powi(2))
        .sum();
    (s / points.len() as f64).sqrt()
}

fn term(cal: &pantilt::Calibration, t: Term) -> (f64, f64) {
    let f = cal
        .terms
        .iter()
        .find(|f| f.term == t)
        .unwrap_or_else(|| panic!("{t:?} not fitted: {:?}", cal.kept));
    (f.value, f.sigma)
}

/// The four terms any room scan fixes (the backlash terms need a serpentine).
const STATIC: [Term; 4] = [
    Term::TiltX,
    Term::TiltY,
    Term::TiltOffset,
    Term::DistanceOffset,
];

fn survey_grade_scan_recovers_the_offsets() {
    let (mut rng, seed) = rng("calibrate-survey");
    let truth = truth(&mut rng);
    // The demo's room (its sigmas are steady from run to run); the hobby test scans rooms it
    // has never seen.
    let room = Scene::default();
    let (samples, planes) = scan(0.5).scan_with_noise(&truth, &room, 0.002, seed);
    let cal = pantilt::calibrate(&samples, &Rig::default(), &CalibrateOptions::default())
        .unwrap_or_else(|e| panic!("PANTILT_SEED={seed}: {}", e.chain()));
    let what = format!("PANTILT_SEED={seed} truth {truth:?} room {room:?}");
    // The tolerances: tx, ty within 1 mm, the tilt zero within 0.01°, the range bias
    // within 0.5 mm. For tx the best possible fit of this scan (the Cramér–Rao bound, computed
    // independently below) has a sigma of about 0.35 mm, so 1 mm is 2.9 sigma and by chance alone
    // about one scan in 250 misses it. The fit's errors run at 1.03-1.13 of those best
    // possible sigmas (RMS over 30 runs; its own sigmas at 1.04), so 3.5 of them, the bound
    // this test first had, failed about one CI run in 200 across the four terms (it did once).
    // The test allows the larger of the tolerance and 4.5 best possible sigmas: at 1.13 that
    // is 4.0 real sigmas, 0.03% of runs by chance, and a bias of a millimetre still fails it.
    let best = best_possible(&truth, &samples, &planes, 0.002, &STATIC, 50);
    for (k, (t, tol)) in [
        (Term::TiltX, 0.001),
        (Term::TiltY, 0.001),
        (Term::TiltOffset, 0.01),
        (Term::DistanceOffset, 0.0005),
    ]
    .into_iter()
    .enumerate()
    {
        let (v, s) = term(&cal, t);
        let err = v - t.get(&truth);
        common::note(&format!(
            "survey {t:?}: error {err:.2e}, sigma {s:.2e}, best possible {:.2e}",
            best[k]
        ));
        let bound = f64::max(tol, 4.5 * best[k]);
        assert!(
            err.abs() <= bound,
            "{what}: {t:?} {v} off by {err:e} (bound {bound:e}, sigma {s:e})"
        );
    }
    // The fitted cloud lies nearly as close to the true surfaces as the true rig's does,
    // wherever each cloud stands (the rig does not say where the scanner is, and an error of
    // the bracket within the bounds above moves the whole cloud nearly rigidly). The excess
    // of the squared RMS over the true rig's comes from the fit's own errors: over 119 fresh
    // runs it averaged 1.1 % of the true rig's and was dominated by one direction (its largest
    // was 7.3 times its mean, as a chi-square of one degree of freedom); 8 % on the RMS is 15
    // times that mean, about one run in 10 000 by chance. (Without the placing, the excess
    // was 7 % once in 60 runs: the 5 % this test first had failed about one CI run in 50.)
    let floor = rms_to_surfaces_wherever_it_stands(&truth, &samples, &planes);
    let fitted = rms_to_surfaces_wherever_it_stands(&cal.rig, &samples, &planes);
    common::note(&format!(
        "survey: RMS to the surfaces {fitted:.5} m, the true rig's {floor:.5} m, ratio {:.4}",
        fitted / floor
    ));
    assert!(
        fitted <= 1.08 * floor,
        "{what}: RMS {fitted} against the true rig's {floor}"
    );
    assert!(cal.rms_after < cal.rms_before);
}

fn hobby_scan_reports_honest_sigmas() {
    let (mut rng, seed) = rng("calibrate-hobby");
    let truth = truth(&mut rng);
    let sigma = 0.01;
    let room = random_room(&mut rng);
    let (samples, planes) = scan(1.0).scan_with_noise(&truth, &room, sigma, seed);
    let cal = pantilt::calibrate(&samples, &Rig::default(), &CalibrateOptions::default())
        .unwrap_or_else(|e| panic!("PANTILT_SEED={seed}: {}", e.chain()));
    let best = best_possible(&truth, &samples, &planes, sigma, &STATIC, 50);
    for (k, t) in STATIC.into_iter().enumerate() {
        let (v, s) = term(&cal, t);
        let err = v - t.get(&truth);
        common::note(&format!(
            "hobby {t:?}: error {err:.2e}, sigma {s:.2e}, best possible {:.2e}",
            best[k]
        ));
        // Within 4 of its own sigmas: an honest sigma misses that in 0.006% of fits, so the
        // four terms fail a run by chance once in 4000 (3.5 sigmas: once in 500).
        assert!(
            err.abs() <= 4.0 * s,
            "PANTILT_SEED={seed}: {t:?} off by {err:e}, more than 4 × its sigma {s:e}"
        );
        assert!(
            s <= 1.5 * best[k] && s >= best[k] / 1.5,
            "PANTILT_SEED={seed}: {t:?} sigma {s:e} against the best possible {:e}",
            best[k]
        );
    }
}

/// The sigmas of a fit of `terms` that knows which surface every sample hit and the noise:
/// the Cramér–Rao bound with each plane's three parameters as nuisance,
/// `σ² · (A − Σ Bⱼ Cⱼ⁻¹ Bⱼᵀ)⁻¹`, with the derivatives at the truth (planes hit by fewer than
/// `least` samples left out, as the fit leaves them). The noise is the rangefinder's, along
/// each beam: a point's distance from its plane has the noise times the cosine `q` of the
/// incidence, so each point counts `1/q²`. A backlash's derivative is the angle's times `−s/2`,
/// `s` the sign of the last change of the commanded angle, followed here in degrees.
fn best_possible(
    truth: &Rig,
    samples: &[Sample],
    planes: &[Plane],
    sigma: f64,
    terms: &[Term],
    least: usize,
) -> Vec<f64> {
    let m = terms.len();
    let mut labels: Vec<(Plane, Vec<usize>)> = Vec::new();
    for (i, p) in planes.iter().enumerate() {
        match labels.iter_mut().find(|(q, _)| q == p) {
            Some((_, v)) => v.push(i),
            None => labels.push((*p, vec![i])),
        }
    }
    // The signs of the last changes of the commanded angles, sample by sample.
    let mut signs = Vec::with_capacity(samples.len());
    let (mut last, mut sign) = (None::<(f32, f32)>, (0.0f64, 0.0f64));
    for s in samples {
        if let Some((p, t)) = last {
            if s.pan != p {
                sign.0 = f64::from(s.pan - p).signum();
            }
            if s.tilt != t {
                sign.1 = f64::from(s.tilt - t).signum();
            }
        }
        last = Some((s.pan, s.tilt));
        signs.push(sign);
    }
    let mut s = DMatrix::<f64>::zeros(m, m);
    for (plane, members) in &labels {
        if members.len() < least {
            continue;
        }
        let n = Vector3::new(plane.normal.x, plane.normal.y, plane.normal.z);
        let a = if n.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let u = n.cross(&a).normalize();
        let v = n.cross(&u);
        let mut b = DMatrix::<f64>::zeros(m, 3);
        let mut c = Matrix3::<f64>::zeros();
        for &i in members {
            // The true angles: the commanded ones less half the backlash.
            let (d, al0, be0) = truth.physical(&samples[i]);
            let (sp, st) = signs[i];
            let al = al0 - sp * (truth.pan_backlash / 2.0).to_radians();
            let be = be0 - st * (truth.tilt_backlash / 2.0).to_radians();
            let (sa, ca) = al.sin_cos();
            let (sb, cb) = be.sin_cos();
            let x = truth.point(d, al, be);
            let x = Vector3::new(x.x, x.y, x.z);
            let p = Vector3::from(truth.pan_translation);
            let d_tilt = d * 1f64.to_radians() * Vector3::new(-ca * sb, -sa * sb, cb);
            let d_pan = 1f64.to_radians() * Vector3::new(-(x.y - p.y), x.x - p.x, 0.0);
            let dx: Vec<Vector3<f64>> = terms
                .iter()
                .map(|t| match t {
                    Term::TiltX => Vector3::new(ca, sa, 0.0),
                    Term::TiltY => Vector3::new(-sa, ca, 0.0),
                    Term::TiltOffset => d_tilt,
                    Term::DistanceOffset => Vector3::new(ca * cb, sa * cb, sb),
                    Term::PanBacklash => -sp / 2.0 * d_pan,
                    Term::TiltBacklash => -st / 2.0 * d_tilt,
                })
                .collect();
            let q = n.dot(&Vector3::new(ca * cb, sa * cb, sb));
            if q.abs() < 0.15 {
                continue; // grazing: the fit leaves these out too
            }
            let g = DMatrix::from_iterator(m, 1, dx.iter().map(|d| n.dot(d) / q));
            let h = Vector3::new(u.dot(&x), v.dot(&x), 1.0) / q;
            s += &g * g.transpose();
            b += &g * DMatrix::from_row_slice(1, 3, h.as_slice());
            c += h * h.transpose();
        }
        let Some(ci) = c.try_inverse() else {
            continue;
        };
        s -= &b * DMatrix::from_column_slice(3, 3, ci.as_slice()) * b.transpose();
    }
    let inv = s.try_inverse().unwrap();
    (0..m).map(|k| sigma * inv[(k, k)].sqrt()).collect()
}

/// A truth with a hobby servo's pan backlash, 0.6–2°.
fn with_pan_backlash(rng: &mut StdRng) -> Rig {
    Rig {
        pan_backlash: rng.random_range(0.6..2.0),
        ..truth(rng)
    }
}

/// The pan-serpentine scan of the seed author's scanner: rows along pan, each the other way.
fn serpentine(pan_step: f64, tilt_step: f64) -> GridScan {
    GridScan {
        pan: (-90.0, 90.0),
        tilt: (-40.0, 60.0),
        pan_step,
        tilt_step,
        serpentine: true,
    }
}

/// Survey grade (2 mm, 0.5°) recovers the pan backlash within 0.02°; hobby grade (1 cm, 1°)
/// within 4 of its sigmas; both clouds, converted with the fitted rig, lie within 1.3× the
/// range noise of the true surfaces (with the backlash left out, several times that).
fn serpentine_scans_recover_the_backlash() {
    let (mut rng, seed) = rng("calibrate-backlash");
    for (grade, noise, step, room) in [
        ("survey", 0.002, 0.5, Scene::default()),
        ("hobby", 0.01, 1.0, random_room(&mut rng)),
    ] {
        let truth = with_pan_backlash(&mut rng);
        let (samples, planes) = serpentine(step, step).scan_with_noise(&truth, &room, noise, seed);
        let what = format!("PANTILT_SEED={seed} {grade}: truth {truth:?}");
        let cal = pantilt::calibrate(&samples, &Rig::default(), &CalibrateOptions::default())
            .unwrap_or_else(|e| panic!("{what}: {}", e.chain()));
        let (v, s) = term(&cal, Term::PanBacklash);
        let err = v - truth.pan_backlash;
        common::note(&format!(
            "{grade} pan_backlash: error {err:.2e}°, sigma {s:.2e}°"
        ));
        if grade == "survey" {
            assert!(err.abs() <= 0.02, "{what}: pan_backlash {v} ± {s}");
        }
        for t in STATIC.into_iter().chain([Term::PanBacklash]) {
            let (v, s) = term(&cal, t);
            let err = v - t.get(&truth);
            assert!(
                err.abs() <= 4.0 * s,
                "{what}: {t:?} {v} off by {err:e}, more than 4 × its sigma {s:e}"
            );
        }
        // The tilt sweeps one way (row after row down): its backlash cannot be seen.
        let kept = cal.kept.iter().find(|k| k.term == Term::TiltBacklash);
        assert!(
            kept.is_some_and(|k| k.why.contains("cannot be seen")),
            "{what}: {:?}",
            cal.kept
        );
        let fitted = rms_to_surfaces(&cal.rig, &samples, &planes);
        let without = rms_to_surfaces(
            &Rig {
                pan_backlash: 0.0,
                ..cal.rig.clone()
            },
            &samples,
            &planes,
        );
        common::note(&format!(
            "{grade}: RMS to the surfaces {fitted:.5} m fitted, {without:.5} m without the \
             backlash (noise {noise} m)"
        ));
        assert!(
            fitted <= 1.3 * noise,
            "{what}: RMS {fitted} m against the noise {noise} m"
        );
    }
}

/// The scans real hobby rigs take (measured on a LIDAR-Lite on servos: a 4° pan backlash,
/// 4 cm range noise, a 1° grid), calibrated from the rig file their owner writes (every term
/// zero): the backlash, which these scans show plainly, is fitted, the cloud comes nearer its
/// surfaces, and every term written lies within 5.5 sigmas of the truth. Not 4: at this noise
/// the sigmas run small (seeds 1-150: 568 fitted terms' errors over their sigmas had an RMS of
/// 1.30, four beyond 4 and a largest of 5.14, a ty of seed 9; the line search before the
/// round's cost was fixed, on the same seeds: 1.29, three beyond 4, the largest 4.46, seed 9's
/// ty 4.15). The terms the planes do not settle between passes are kept and named.
fn real_rooms_fit_from_a_zero_start_or_refuse() {
    let (mut rng, seed) = rng("calibrate-real-rooms");
    let truth = Rig {
        pan_backlash: rng.random_range(3.5..4.5),
        ..truth(&mut rng)
    };
    let room = random_room(&mut rng);
    let (samples, planes) = serpentine(1.0, 1.0).scan_with_noise(&truth, &room, 0.04, seed);
    let what = format!("PANTILT_SEED={seed}: truth {truth:?}");
    let cal = pantilt::calibrate(&samples, &Rig::default(), &CalibrateOptions::default())
        .unwrap_or_else(|e| panic!("{what}: refused: {}", e.chain()));
    let kept: Vec<_> = cal.kept.iter().map(|k| (k.term, &k.why)).collect();
    let z: Vec<String> = cal
        .terms
        .iter()
        .map(|f| format!("{:.2}", (f.value - f.term.get(&truth)) / f.sigma))
        .collect();
    common::note(&format!("errors over sigmas: {}", z.join(" ")));
    for f in &cal.terms {
        let err = f.value - f.term.get(&truth);
        assert!(
            err.abs() <= 5.5 * f.sigma,
            "{what}: {:?} = {} off by {err:e}, sigma {:e}: a wrong rig (kept {kept:?})",
            f.term,
            f.value,
            f.sigma
        );
    }
    common::note(&format!("{what}: fitted {:?}, kept {kept:?}", cal.terms));
    assert!(
        cal.terms.iter().any(|f| f.term == Term::PanBacklash),
        "{what}: the backlash not fitted: {kept:?}"
    );
    nearer_than_the_start(&what, &cal, &samples, &planes);
}

/// Columns along tilt, each the other way (a tilting 2D lidar's nodding): the tilt backlash is
/// seen and fitted with the tilt's zero, the pan's (one way) not.
fn a_tilt_serpentine_recovers_the_tilt_backlash() {
    let (mut rng, seed) = rng("calibrate-tilt-backlash");
    let truth = Rig {
        tilt_backlash: rng.random_range(0.6..2.0),
        ..truth(&mut rng)
    };
    let mut angles = Vec::new();
    for (column, pan) in (-90..=90).step_by(1).enumerate() {
        for j in 0..=100 {
            let j = if column % 2 == 1 { 100 - j } else { j };
            angles.push((pan as f64, -40.0 + j as f64));
        }
    }
    let sigma = 0.005;
    let (samples, planes) = scan_angles(&angles, &truth, &Scene::default(), sigma, seed);
    let what = format!("PANTILT_SEED={seed}: truth {truth:?}");
    let cal = pantilt::calibrate(&samples, &Rig::default(), &CalibrateOptions::default())
        .unwrap_or_else(|e| panic!("{what}: {}", e.chain()));
    let terms = [
        Term::TiltX,
        Term::TiltY,
        Term::TiltOffset,
        Term::DistanceOffset,
        Term::TiltBacklash,
    ];
    let best = best_possible(&truth, &samples, &planes, sigma, &terms, 50);
    for (k, t) in terms.into_iter().enumerate() {
        let (v, s) = term(&cal, t);
        let err = v - t.get(&truth);
        common::note(&format!(
            "tilt serpentine {t:?}: error {err:.2e}, sigma {s:.2e}, best possible {:.2e}",
            best[k]
        ));
        assert!(
            err.abs() <= 4.0 * s,
            "{what}: {t:?} {v} off by {err:e}, sigma {s:e}"
        );
        assert!(
            s <= 1.5 * best[k] && s >= best[k] / 1.5,
            "{what}: {t:?} sigma {s:e} against the best possible {:e}",
            best[k]
        );
    }
    assert!(cal.kept.iter().any(|k| k.term == Term::PanBacklash));
    let fitted = rms_to_surfaces(&cal.rig, &samples, &planes);
    assert!(fitted <= 1.3 * sigma, "{what}: RMS {fitted}");
}

/// A one-way raster (rows flying back) hides a backlash in the angle's zero: calibrate says it
/// cannot be seen, keeps it, fits the rest, and succeeds (the command line too, exit 0).
fn a_one_way_scan_says_backlash_cannot_be_seen() {
    let (mut rng, seed) = rng("calibrate-one-way");
    let truth = with_pan_backlash(&mut rng);
    let scan = GridScan {
        serpentine: false,
        ..serpentine(1.0, 1.0)
    };
    let (samples, _) = scan.scan_with_noise(&truth, &Scene::default(), 0.005, seed);
    let what = format!("PANTILT_SEED={seed}: truth {truth:?}");
    let cal = pantilt::calibrate(&samples, &Rig::default(), &CalibrateOptions::default())
        .unwrap_or_else(|e| panic!("{what}: {}", e.chain()));
    for t in [Term::PanBacklash, Term::TiltBacklash] {
        let kept = cal.kept.iter().find(|k| k.term == t);
        assert!(
            kept.is_some_and(|k| k.why.contains("cannot be seen") && k.value == 0.0),
            "{what}: {t:?}: {:?}",
            cal.kept
        );
    }
    for t in STATIC {
        let (v, s) = term(&cal, t);
        assert!(
            (v - t.get(&truth)).abs() <= 4.0 * s,
            "{what}: {t:?} {v} ± {s}"
        );
    }
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("raster.bin"), bytemuck::cast_slice(&samples)).unwrap();
    let (ok, _, err) = run_cli(&["calibrate", "raster.bin", "-o", "fitted.toml"], d);
    assert!(ok, "{what}: {err}");
    assert!(
        err.contains("pan_backlash") && err.contains("cannot be seen"),
        "{err}"
    );
    let (ok, _, err) = run_cli(&["calibrate", "raster.bin", "-q", "-o", "q.toml"], d);
    assert!(
        ok && err.contains("warning: pan_backlash not fitted"),
        "{err}"
    );
    let fitted = std::fs::read_to_string(d.join("fitted.toml")).unwrap();
    assert!(fitted.contains("cannot be seen"), "{fitted}");
}

/// A sparse scan as the seed author's (3° × 5°, 1 cm, about 800 samples): each term either
/// fitted with a sigma within 1.5× the best possible and an error within 4 of it, or kept
/// with its sigma named; the whole calibration refused only when no plane is found.
fn sparse_scans_fit_what_their_planes_fix() {
    let (mut rng, seed) = rng("calibrate-sparse");
    let (mut fitted, mut kept) = (0, 0);
    for round in 0..3 {
        let truth = truth(&mut rng);
        let room = if round == 0 {
            Scene::default()
        } else {
            random_room(&mut rng)
        };
        let scan = GridScan {
            pan: (-60.0, 60.0),
            tilt: (-40.0, 60.0),
            pan_step: 3.0,
            tilt_step: 5.0,
            serpentine: true,
        };
        let sigma = 0.01;
        let (samples, planes) = scan.scan_with_noise(&truth, &room, sigma, seed + round);
        let what = format!(
            "PANTILT_SEED={seed} round {round}: {} samples",
            samples.len()
        );
        let opts = CalibrateOptions {
            fit: STATIC.to_vec(),
            ..CalibrateOptions::default()
        };
        let cal = pantilt::calibrate(&samples, &Rig::default(), &opts)
            .unwrap_or_else(|e| panic!("{what}: {}", e.chain()));
        let terms: Vec<Term> = cal.terms.iter().map(|t| t.term).collect();
        // The planes the fit may use: 20 points or more in a scan this sparse.
        let best = best_possible(&truth, &samples, &planes, sigma, &terms, 20);
        for (k, f) in cal.terms.iter().enumerate() {
            let err = f.value - f.term.get(&truth);
            common::note(&format!(
                "sparse round {round} {:?}: error {err:.2e}, sigma {:.2e}, best possible {:.2e}",
                f.term, f.sigma, best[k]
            ));
            // 4.5 sigmas, as the survey test: a run checks about 12 terms, and 4 sigmas would
            // fail 1 run in 1 300 by chance alone. A sparse scan's small surfaces (a box face
            // of 40 points) also take a point or two of the faces beside them: over 800 runs
            // tx missed 4 sigmas twice (4.1 and 4.2), never 4.5.
            assert!(
                err.abs() <= 4.5 * f.sigma,
                "{what}: {:?} off by {err:e}, sigma {:e}",
                f.term,
                f.sigma
            );
            assert!(
                f.sigma <= 1.5 * best[k] && f.sigma >= best[k] / 1.5,
                "{what}: {:?} sigma {:e} against the best possible {:e}",
                f.term,
                f.sigma,
                best[k]
            );
        }
        for k in &cal.kept {
            assert!(
                k.sigma.is_some() && k.why.contains("sigma would be"),
                "{what}: {k:?}"
            );
        }
        fitted += cal.terms.len();
        kept += cal.kept.len();
    }
    common::note(&format!("sparse: {fitted} terms fitted, {kept} kept"));
    assert!(
        fitted >= 6,
        "PANTILT_SEED={seed}: only {fitted} of 12 terms fitted"
    );
}

fn random_ranges_are_refused() {
    let (mut rng, seed) = rng("calibrate-random");
    let samples: Vec<Sample> = scan(1.0)
        .angles()
        .into_iter()
        .map(|(p, t)| Sample::new(rng.random_range(0.5..20.0), p as f32, t as f32))
        .collect();
    let err = pantilt::calibrate(&samples, &Rig::default(), &CalibrateOptions::default())
        .expect_err("no planes in random ranges");
    assert!(
        matches!(err, pantilt::Error::Calibration(_)),
        "PANTILT_SEED={seed}: {}",
        err.chain()
    );
}

/// Planes that cannot fix every term: a corridor (two parallel walls, seen from many pan
/// angles, fixes all four) and a bare floor (which cannot tell where along it a point moved:
/// the tilt bracket's tx and ty are kept, named with their sigmas, the others fitted).
fn parallel_walls_keep_what_they_cannot_fix() {
    let (mut rng, seed) = rng("calibrate-corridor");
    for scene in ["corridor", "floor"] {
        let truth = truth(&mut rng);
        let mut samples = Vec::new();
        for (pan, tilt) in scan(0.5).angles() {
            let (a, b) = (pan.to_radians(), tilt.to_radians());
            let o = truth.pivot(a);
            let dir = Rig::beam_direction(a, b);
            let s = match scene {
                // Walls at y = ±1.5 m.
                "corridor" if dir.y > 0.0 => (1.5 - o.y) / dir.y,
                "corridor" => (-1.5 - o.y) / dir.y,
                // A floor 1 m down.
                _ => (-1.0 - o.z) / dir.z,
            };
            // Reached within 10 m.
            if !(s > 0.0 && s < 10.0) {
                continue;
            }
            let d = s + 0.002 * rng.random_range(-1.0..1.0);
            let raw_b = tilt - truth.tilt_offset;
            samples.push(Sample::new(
                (d - truth.distance_offset) as f32,
                pan as f32,
                raw_b as f32,
            ));
        }
        let what = format!("PANTILT_SEED={seed} {scene}");
        let cal = pantilt::calibrate(&samples, &Rig::default(), &CalibrateOptions::default())
            .unwrap_or_else(|e| panic!("{what}: {}", e.chain()));
        let poor: Vec<Term> = cal
            .kept
            .iter()
            .filter(|k| k.sigma.is_some())
            .map(|k| k.term)
            .collect();
        for k in cal.kept.iter().filter(|k| k.sigma.is_some()) {
            assert!(
                k.why.contains("sigma would be") && k.why.contains("one direction"),
                "{what}: {k:?}"
            );
        }
        if scene == "floor" {
            assert!(
                poor.contains(&Term::TiltX) && poor.contains(&Term::TiltY),
                "{what}: {:?}",
                cal.kept
            );
        }
        common::note(&format!("{scene}: kept {poor:?}"));
        for f in &cal.terms {
            let err = f.value - f.term.get(&truth);
            assert!(
                err.abs() <= 4.0 * f.sigma,
                "{what}: {:?} off by {err:e}, sigma {:e}",
                f.term,
                f.sigma
            );
        }
    }
}

fn the_command_line_writes_a_rig_convert_accepts() {
    let (mut rng, seed) = rng("calibrate-cli");
    let truth = truth(&mut rng);
    let (samples, _) = scan(1.0).scan_with_noise(&truth, &Scene::default(), 0.005, seed);
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("room.bin"), bytemuck::cast_slice(&samples)).unwrap();
    std::fs::write(
        d.join("start.toml"),
        "# a ruler's guess\ntilt_translation = [0.0, 0.0, 0.0]\n",
    )
    .unwrap();
    let (ok, _, err) = run_cli(
        &[
            "calibrate",
            "room.bin",
            "--rig",
            "start.toml",
            "-o",
            "fitted.toml",
            "--report",
            "r.json",
        ],
        d,
    );
    assert!(ok, "PANTILT_SEED={seed}: {err}");
    assert!(err.contains("not observable from a static scan"), "{err}");
    let fitted = Rig::load(&d.join("fitted.toml")).unwrap();
    assert!(
        (fitted.tilt_offset - truth.tilt_offset).abs() < 0.1,
        "{fitted:?} vs {truth:?}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("r.json")).unwrap()).unwrap();
    for key in [
        "tilt_translation_x",
        "tilt_translation_y",
        "tilt_offset",
        "distance_offset",
    ] {
        assert!(
            report[key]["value"].is_f64() && report[key]["sigma"].is_f64(),
            "{key}: {report}"
        );
    }
    assert!(report["rms_after"].as_f64().unwrap() < report["rms_before"].as_f64().unwrap());
    let (ok, _, err) = run_cli(
        &[
            "convert",
            "room.bin",
            "--rig",
            "fitted.toml",
            "-o",
            "room.ply",
        ],
        d,
    );
    assert!(ok, "{err}");
    // A refusal writes no rig file, and --fit can leave a term out.
    let noise: Vec<Sample> = samples
        .iter()
        .map(|s| Sample::new(rng.random_range(0.5..20.0), s.pan, s.tilt))
        .collect();
    std::fs::write(d.join("noise.bin"), bytemuck::cast_slice(&noise)).unwrap();
    let (ok, _, err) = run_cli(
        &[
            "calibrate",
            "noise.bin",
            "-o",
            "no.toml",
            "--report",
            "no.json",
        ],
        d,
    );
    assert!(!ok && !d.join("no.toml").exists(), "{err}");
    // The refusal's report holds what failed, with its figures.
    let refused: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("no.json")).unwrap()).unwrap();
    let why = refused["why"]["refusal"].as_str().unwrap_or_default();
    assert!(
        !why.is_empty() && err.contains(refused["refused"].as_str().unwrap()),
        "{refused}\n{err}"
    );
    assert_eq!(
        refused["fit"].as_array().map(Vec::len),
        Some(6),
        "{refused}"
    );
    // A rangefinder with no bias: the other three terms alone.
    let unbiased = Rig {
        distance_offset: 0.0,
        ..truth.clone()
    };
    let (samples, _) = scan(1.0).scan_with_noise(&unbiased, &Scene::default(), 0.005, seed);
    std::fs::write(d.join("unbiased.bin"), bytemuck::cast_slice(&samples)).unwrap();
    let (ok, _, err) = run_cli(
        &[
            "calibrate",
            "unbiased.bin",
            "--fit",
            "tx,ty,tilt_offset",
            "-o",
            "three.toml",
        ],
        d,
    );
    assert!(
        ok && err.contains("tilt_translation_y") && !err.contains("distance_offset "),
        "{err}"
    );
    let three = Rig::load(&d.join("three.toml")).unwrap();
    assert_eq!(three.distance_offset, 0.0);
}

/// A start far from the tilt servo's zero: up to 50° off the fit recovers; from 60° and more
/// it either recovers (terms the passes do not settle kept and named) or refuses (the fit did
/// not converge), and never reports a wrong rig with confident sigmas (the case: tx =
/// −1.47 ± 0.007 m from 60° off).
fn far_starts_recover_or_are_refused_never_wrong() {
    let (mut rng, seed) = rng("calibrate-far-start");
    let truth = truth(&mut rng);
    let (samples, _) = scan(1.0).scan_with_noise(&truth, &Scene::default(), 0.01, seed);
    let mut refused = 0;
    for off in [50.0, -50.0, 60.0, -60.0, 75.0, -75.0] {
        let start = Rig {
            tilt_offset: truth.tilt_offset + off,
            ..Rig::default()
        };
        let what = format!("PANTILT_SEED={seed} start {off:+}° off");
        match pantilt::calibrate(&samples, &start, &CalibrateOptions::default()) {
            Ok(cal) => {
                // Every term written is right; a term the passes did not settle is kept at
                // the start's value and says so (no sigma is claimed for it).
                for t in STATIC {
                    if let Some(k) = cal.kept.iter().find(|k| k.term == t) {
                        assert!(
                            off.abs() > 50.0 && k.why.contains("do not settle"),
                            "{what}: {t:?} kept: {}",
                            k.why
                        );
                        continue;
                    }
                    let (v, s) = term(&cal, t);
                    let err = v - t.get(&truth);
                    assert!(
                        err.abs() <= 4.0 * s,
                        "{what}: {t:?} {v} off by {err:e}, sigma {s:e}"
                    );
                }
            }
            Err(e) => {
                assert!(off.abs() > 50.0, "{what}: refused: {}", e.chain());
                assert!(
                    matches!(
                        e,
                        pantilt::Error::Calibration(
                            pantilt::CalibrationError::NotConverged { .. }
                                | pantilt::CalibrationError::PoorFit { .. }
                        )
                    ),
                    "{what}: {}",
                    e.chain()
                );
                // What to try next as the figures say: points far from their planes (the
                // start too far off), or as near as the noise allows (planes that do not fix
                // the terms together).
                assert!(
                    e.chain().contains("start rig is too far off")
                        || e.chain().contains("not flat")
                        || e.chain().contains("as near as the noise"),
                    "{}",
                    e.chain()
                );
                refused += 1;
            }
        }
    }
    common::note(&format!("far starts: {refused} of 4 beyond 50° refused"));
}

/// Fits steered with `--fit` to what the scan cannot tell, or with the other terms wrong:
/// each is refused by name, or its terms are within four sigmas of the truth. Never a rig
/// the checks would refuse. The shapes are what real rigs showed: a floor-like scene (its
/// planes within 2° of one another) fitted for tx and ty; a range bias fitted with the tilt
/// zero on a scan whose 4° pan backlash the start rig leaves out; a 5 cm noise sensor (a
/// TFMini's 4 cm, and more) fitted for its tilt zero alone.
fn steered_fits_are_right_or_refused() {
    let (_, seed) = rng("calibrate-steered");
    steered_fits(seed);
    // Seeds that once wrote a wrong rig, replayed every run: a floor-like scene's ty 7.4 cm
    // (14 sigmas) off, its points farther from their planes than the start's (2.31 → 2.54 mm).
    ONCE_WRONG.into_iter().for_each(steered_fits);
}

/// Seeds of [`steered_fits`] that once wrote a wrong rig.
const ONCE_WRONG: [u64; 1] = [1797956418576273868];

fn steered_fits(seed: u64) {
    let mut rng = <StdRng as rand::SeedableRng>::seed_from_u64(seed);
    let judge = |what: &str, truth: &Rig, got: pantilt::Result<pantilt::Calibration>| match got {
        Ok(cal) => {
            for f in &cal.terms {
                let err = f.value - f.term.get(truth);
                assert!(
                    err.abs() <= 4.0 * f.sigma,
                    "{what}: {:?} = {} off by {err:e}, sigma {:e}: a wrong rig written",
                    f.term,
                    f.value,
                    f.sigma
                );
            }
            common::note(&format!("{what}: fitted {:?}", cal.terms));
            true
        }
        Err(e) => {
            common::note(&format!("{what}: refused: {}", e.chain()));
            false
        }
    };
    // A floor and two planes within 2° of it.
    let truth = truth(&mut rng);
    let planes = [
        DVec3::new(0.0, 0.0, 1.0),
        DVec3::new(2f64.to_radians().sin(), 0.0, 2f64.to_radians().cos()),
        DVec3::new(0.0, -1.5f64.to_radians().sin(), 1.5f64.to_radians().cos()),
    ];
    let mut samples = Vec::new();
    for (pan, tilt) in scan(0.5).angles() {
        let (a, b) = (pan.to_radians(), tilt.to_radians());
        let o = truth.pivot(a);
        let dir = Rig::beam_direction(a, b);
        // Each plane over its own third of the pan range, 1 m below the pivot.
        let n = planes[((pan + 90.0) / 60.1) as usize % 3];
        let s = (-1.0 - n.dot(o)) / n.dot(dir);
        if !(s > 0.0 && s < 10.0) {
            continue;
        }
        let d = s + 0.003 * rng.random_range(-1.0..1.0);
        samples.push(Sample::new(
            (d - truth.distance_offset) as f32,
            pan as f32,
            (tilt - truth.tilt_offset) as f32,
        ));
    }
    let opts = |fit: &[Term]| CalibrateOptions {
        fit: fit.to_vec(),
        ..CalibrateOptions::default()
    };
    let floor = pantilt::calibrate(
        &samples,
        &Rig::default(),
        &opts(&[Term::TiltX, Term::TiltY]),
    );
    if let Err(e) = &floor {
        // Refused: for what the figures show (the terms left at the start's values), not for
        // a guess.
        let text = e.chain();
        assert!(
            !text.contains("tens of degrees")
                && (!text.contains("did not converge") || text.contains("tilt_offset = 0")),
            "PANTILT_SEED={seed}: {text}"
        );
    }
    judge(
        &format!("PANTILT_SEED={seed} floor-like, --fit tx,ty"),
        &truth,
        floor,
    );
    // The same with the other terms right in the start rig.
    let start = Rig {
        tilt_translation: [0.0, 0.0, 0.0],
        ..truth.clone()
    };
    judge(
        &format!("PANTILT_SEED={seed} floor-like, --fit tx,ty from the true others"),
        &truth,
        pantilt::calibrate(&samples, &start, &opts(&[Term::TiltX, Term::TiltY])),
    );
    // A 4° pan backlash the start rig leaves out, fitted for the tilt zero and range bias.
    let backlashed = Rig {
        pan_backlash: 4.0,
        ..truth.clone()
    };
    let (samples, _) =
        serpentine(1.0, 1.0).scan_with_noise(&backlashed, &random_room(&mut rng), 0.01, seed);
    judge(
        &format!("PANTILT_SEED={seed} 4° backlash, --fit tilt_offset,distance_offset"),
        &backlashed,
        pantilt::calibrate(
            &samples,
            &Rig::default(),
            &opts(&[Term::TiltOffset, Term::DistanceOffset]),
        ),
    );
    // A 5 cm noise sensor, its tilt zero alone (the other terms right in the start rig): its
    // points lie over 3 cm from their planes, and that is its noise, not a bent scan.
    let (samples, _) = scan(1.0).scan_with_noise(&truth, &random_room(&mut rng), 0.05, seed);
    let start = Rig {
        tilt_offset: 0.0,
        ..truth.clone()
    };
    let fitted = judge(
        &format!("PANTILT_SEED={seed} 5 cm noise, --fit tilt_offset"),
        &truth,
        pantilt::calibrate(&samples, &start, &opts(&[Term::TiltOffset])),
    );
    assert!(
        fitted,
        "PANTILT_SEED={seed}: a noisy sensor's tilt zero was refused"
    );
}

/// A TFMini's log as it prints it (centimetres, whole ones), with what real TFMini rooms held:
/// a quarter of the samples at its 30 cm floor (anything nearer, or a dark surface) and some
/// at 65535 (no signal), from a rig file that names no sensor. The fit leaves both raw values
/// out, says so with their counts, and fits the rig it fits where `sensor = "TFMini"` makes
/// them invalid: each term within 4 sigmas of the truth.
fn a_sensor_floor_and_sentinels_are_left_out() {
    let (mut rng, seed) = rng("calibrate-floor");
    let truth = truth(&mut rng);
    let room = random_room(&mut rng);
    let (mut samples, _) = scan(1.0).scan_with_noise(&truth, &room, 0.01, seed);
    let (mut floor, mut none) = (0u64, 0u64);
    for s in &mut samples {
        // Whole centimetres, as the sensor prints them.
        s.distance = (s.distance * 100.0).round();
        let u: f64 = rng.random();
        if u < 0.25 {
            s.distance = 30.0;
            floor += 1;
        } else if u < 0.27 {
            s.distance = 65535.0;
            none += 1;
        }
    }
    let cm = Rig {
        distance_unit: Some(DistanceUnit::Cm),
        ..Rig::default()
    };
    let what = format!("PANTILT_SEED={seed}: truth {truth:?}");
    let opts = CalibrateOptions {
        fit: STATIC.to_vec(),
        ..CalibrateOptions::default()
    };
    let cal = pantilt::calibrate(&samples, &cm, &opts)
        .unwrap_or_else(|e| panic!("{what}: refused: {}", e.chain()));
    let left: Vec<(f32, u64)> = cal.left_out.iter().map(|p| (p.raw, p.samples)).collect();
    assert!(
        left.contains(&(30.0, floor)) && left.contains(&(65535.0, none)) && left.len() == 2,
        "{what}: left out {left:?}, the floor held {floor}, 65535 {none}"
    );
    let summary = cal.summary(&cm);
    assert!(
        summary.contains(&format!(
            "left out of the fit: raw distance 30 (0.3000 m) in {floor}"
        )),
        "{what}: {summary}"
    );
    for t in STATIC {
        let (v, s) = term(&cal, t);
        let err = v - t.get(&truth);
        assert!(
            err.abs() <= 4.0 * s,
            "{what}: {t:?} {v} off by {err:e}, more than 4 × its sigma {s:e}"
        );
    }
    // The rig that names the sensor drops the same samples as invalid: the same fit.
    let named = Rig {
        sensor: Some(Sensor::TfMini),
        ..cm.clone()
    };
    let by_sensor = pantilt::calibrate(&samples, &named, &opts)
        .unwrap_or_else(|e| panic!("{what}: with the sensor named, refused: {}", e.chain()));
    assert!(
        by_sensor.left_out.is_empty(),
        "{what}: {:?}",
        by_sensor.left_out
    );
    for (a, b) in cal.terms.iter().zip(&by_sensor.terms) {
        assert!(
            a.term == b.term && (a.value - b.value).abs() <= 1e-9 * (1.0 + a.value.abs()),
            "{what}: {a:?} left out, {b:?} with the sensor named"
        );
    }
}

/// A room with windows, as real rooms have: beams through the window in the wall ahead go on
/// to a facade across the street (12 m beyond the wall, seen through the frame), beams through
/// the skylight return nothing (no finite range: an invalid sample).
struct Windowed {
    room: Scene,
    /// Each window (a thin box across its wall) and how far beyond its wall the beams through
    /// it land, metres (`None`: they return nothing).
    windows: Vec<(Aabb, Option<f64>)>,
}

impl Windowed {
    fn of(room: Scene) -> Windowed {
        let r = room.room;
        let across = |x: f64| (x - 0.01, x + 0.01);
        let (x0, x1) = across(r.max.x);
        let (z0, z1) = across(r.max.z);
        Windowed {
            room,
            windows: vec![
                // 1.2 × 1 m in the wall ahead, its sill at the scanner's height.
                (
                    Aabb {
                        min: DVec3::new(x0, -0.9, 0.0),
                        max: DVec3::new(x1, 0.3, 1.0),
                    },
                    Some(12.0),
                ),
                // 1 × 1 m in the ceiling.
                (
                    Aabb {
                        min: DVec3::new(0.5, -0.5, z0),
                        max: DVec3::new(1.5, 0.5, z1),
                    },
                    None,
                ),
            ],
        }
    }
}

impl Surfaces for Windowed {
    fn surface(&self, o: DVec3, dir: DVec3) -> (f64, Plane) {
        let (d, plane) = self.room.surface(o, dir);
        let hit = o + d * dir;
        match self.windows.iter().find(|(w, _)| w.contains(hit)) {
            None => (d, plane),
            Some((_, None)) => (f64::INFINITY, plane),
            Some((_, Some(gap))) => {
                let far = d + gap / dir.dot(plane.normal).abs();
                let at = o + far * dir;
                (
                    far,
                    Plane {
                        normal: plane.normal,
                        offset: -plane.normal.dot(at),
                    },
                )
            }
        }
    }
}

/// Beams through windows (a facade 12 m beyond one, nothing through the skylight) neither
/// bend the fit nor stop it: each term within 4 sigmas of the truth, the skylight's samples
/// counted invalid, and the cloud nearer its surfaces than the start rig's.
///
/// It fails today, so the default run leaves it out (`cargo test --test suite -- --ignored
/// calibrate::beams_through_windows`): on seeds 1–30, 5, 14, 18 and 25 write wrong rigs, a
/// bracket term 4.9 to 15 sigmas off (seed 14: tx 50 mm off, sigma 3.4 mm; its cloud 29 mm
/// from the true surfaces where the true rig's is 7 mm), all four passing without the facade
/// (the beams through its window returning nothing instead). A plane's points are assigned
/// wherever its infinite plane runs, and a strip of the facade 15 m out crossing a side wall's
/// plane is held to that wall with a long lever. Bounding each plane's points to 1.5 times the
/// 95th percentile of its inliers' ranges mends all 30, but moved the real scans' outcomes
/// (one scan of a rig gained a 7 cm bracket term its other scan does not show), as each change
/// of the assignment tried did: not landed.
fn beams_through_windows_fit_the_room() {
    let (mut rng, seed) = rng("calibrate-windows");
    let truth = truth(&mut rng);
    let room = Windowed::of(random_room(&mut rng));
    let (samples, planes) = scan(1.0).scan_with_noise(&truth, &room, 0.01, seed);
    let through = samples.iter().filter(|s| !s.distance.is_finite()).count();
    let facade = planes
        .iter()
        .zip(&samples)
        .filter(|(p, s)| s.distance.is_finite() && p.distance(DVec3::ZERO).abs() > 10.0)
        .count();
    let what = format!("PANTILT_SEED={seed}: truth {truth:?}");
    assert!(
        through > 100 && facade > 100,
        "{what}: {through} beams through the skylight, {facade} onto the facade"
    );
    let opts = CalibrateOptions {
        fit: STATIC.to_vec(),
        ..CalibrateOptions::default()
    };
    let cal = pantilt::calibrate(&samples, &Rig::default(), &opts)
        .unwrap_or_else(|e| panic!("{what}: refused: {}", e.chain()));
    common::note(&format!(
        "windows: {through} beams through the skylight, {facade} onto the facade; fitted {:?}",
        cal.terms
    ));
    for t in STATIC {
        let (v, s) = term(&cal, t);
        let err = v - t.get(&truth);
        assert!(
            err.abs() <= 4.0 * s,
            "{what}: {t:?} {v} off by {err:e}, more than 4 × its sigma {s:e}"
        );
    }
    // Over the samples that returned (the skylight's have no point).
    nearer_than_the_start(&what, &cal, &samples, &planes);
}
