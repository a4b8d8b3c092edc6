//! Depth images: the scanned scene against its analytic depth, GPU against CPU on random
//! clouds and cameras, the camera's edge cases, and the range image.

use crate::common;

use crate::common::{gpu, rng};
use glam::DVec3;
use pantilt::hooks::scene::{demo_rig, RasterScan, Scene};
use pantilt::hooks::GpuDepth;
use pantilt::hooks::KernelParams;
use pantilt::{Backend, Camera, DepthImage, RangeImageOptions, Renderer, Rig, Sample};
use rand::Rng;

/// This file's tests, for the suite's one harness (`tests/main.rs`).
pub fn trials() -> Vec<common::Trial> {
    let mut trials = vec![
        common::gpu_test(
            "gpu_matches_cpu_on_random_clouds_and_cameras",
            gpu_matches_cpu_on_random_clouds_and_cameras,
        ),
        common::cpu("camera_edge_cases", camera_edge_cases),
        common::cpu(
            "a_large_raw_file_renders_in_place_as_read",
            a_large_raw_file_renders_in_place_as_read,
        ),
        common::cpu(
            "cpu_render_is_the_transform_then_the_projection",
            cpu_render_is_the_transform_then_the_projection,
        ),
        common::cpu(
            "range_image_of_a_raster_scan_has_one_pixel_per_sample",
            range_image_of_a_raster_scan_has_one_pixel_per_sample,
        ),
        common::cpu(
            "range_image_in_one_pass_is_the_two_pass_image",
            range_image_in_one_pass_is_the_two_pass_image,
        ),
        common::cpu(
            "render_and_range_image_from_the_command_line",
            render_and_range_image_from_the_command_line,
        ),
    ];
    trials.extend(common::both(
        "scanned_scene_renders_to_its_analytic_depth",
        scanned_scene_renders_to_its_analytic_depth,
    ));
    trials
}

/// Both images into target/render-failures/, for a person to look at.
fn save(name: &str, images: &[(&str, &DepthImage)]) -> String {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("render-failures");
    std::fs::create_dir_all(&dir).unwrap();
    let mut paths = Vec::new();
    for (tag, img) in images {
        let p = dir.join(format!("{name}-{tag}.png"));
        std::fs::write(&p, img.encode_preview().unwrap()).unwrap();
        paths.push(p.display().to_string());
    }
    paths.join(", ")
}

fn cpu_image(rig: &Rig, cam: &Camera, samples: &[Sample]) -> DepthImage {
    backend_image(&Backend::cpu(), rig, cam, samples)
}

fn backend_image(backend: &Backend, rig: &Rig, cam: &Camera, samples: &[Sample]) -> DepthImage {
    let mut r = Renderer::new(backend, cam, rig).unwrap();
    r.draw(samples).unwrap();
    r.finish().unwrap()
}

/// The unit ray from the eye through image position (u, v) (pixel units, (0, 0) the top
/// left corner).
fn pixel_ray(cam: &Camera, u: f64, v: f64) -> DVec3 {
    let b = cam.basis().unwrap();
    let f = cam.focal();
    (b.forward
        + b.right * ((u - cam.width as f64 / 2.0) / f)
        + b.down * ((v - cam.height as f64 / 2.0) / f))
        .normalize()
}

/// The analytic depth (along the view axis) at image position (u, v), and whether the box
/// is what the ray meets.
fn analytic(scene: &Scene, cam: &Camera, u: f64, v: f64) -> (f64, bool) {
    let dir = pixel_ray(cam, u, v);
    let s = scene.cast(cam.eye, dir);
    let b = cam.basis().unwrap();
    (s * dir.dot(b.forward), scene.hits_obstacle(cam.eye, dir))
}

/// Whether the scanner, whose tilt pivot is a few centimetres from the camera, sees the
/// surface point behind pixel position (u, v): its beam toward the point meets nothing first.
fn scanner_sees(rig: &Rig, scene: &Scene, cam: &Camera, u: f64, v: f64) -> bool {
    let dir = pixel_ray(cam, u, v);
    let point = cam.eye + dir * scene.cast(cam.eye, dir);
    // The pan angle whose pivot lines up with the point (two fixed-point steps suffice for
    // centimetre brackets at metre ranges).
    let mut alpha = point.y.atan2(point.x);
    for _ in 0..2 {
        let o = rig.pivot(alpha);
        alpha = (point.y - o.y).atan2(point.x - o.x);
    }
    let o = rig.pivot(alpha);
    let to = point - o;
    scene.cast(o, to.normalize()) >= to.length() - 1e-3
}

fn scanned_scene_renders_to_its_analytic_depth(kind: &'static str) {
    let rig = demo_rig();
    let scene = Scene::default();
    // A dense scan of the front of the room; the camera sits at the scanner, looking at the
    // front wall (x = 4) with the box (front face at x = 1.8) before it.
    let scan = RasterScan {
        pan: (-30.0, 30.0),
        tilt: (-25.0, 25.0),
        step: 0.1,
    };
    let samples = scan.scan(&rig, &scene);
    let cam = Camera {
        fov_deg: 40.0,
        ..Camera::looking(
            DVec3::new(0.0, 0.0, 0.12),
            DVec3::new(4.0, 0.0, 0.12),
            320,
            240,
        )
    };
    let backend = match kind {
        "gpu" => Backend::gpu(gpu()),
        _ => Backend::cpu(),
    };
    {
        let img = backend_image(&backend, &rig, &cam, &samples);
        let (mut covered, mut filled, mut good, mut box_px, mut box_ok) = (0, 0, 0, 0, 0);
        for y in 0..cam.height {
            for x in 0..cam.width {
                let (u, v) = (x as f64 + 0.5, y as f64 + 0.5);
                let (_, on_box) = analytic(&scene, &cam, u, v);
                if !scanner_sees(&rig, &scene, &cam, u, v) {
                    continue;
                }
                covered += 1;
                let got = img.at(x, y) as f64;
                if got == 0.0 {
                    continue;
                }
                filled += 1;
                // The nearest point seen through the pixel: within 3 mm of the analytic depth
                // somewhere in the pixel's footprint (3 × 3 positions, edges included).
                let err = (0..9)
                    .map(|k| {
                        let (du, dv) = ((k % 3) as f64 * 0.5 - 0.5, (k / 3) as f64 * 0.5 - 0.5);
                        (analytic(&scene, &cam, u + du, v + dv).0 - got).abs()
                    })
                    .fold(f64::INFINITY, f64::min);
                if err <= 3e-3 {
                    good += 1;
                }
                if on_box {
                    box_px += 1;
                    if (got - (1.8 - cam.eye.x)).abs() < 3e-3 {
                        box_ok += 1;
                    }
                }
            }
        }
        let fill = filled as f64 / covered as f64;
        let within = good as f64 / filled as f64;
        let occluded = box_ok as f64 / box_px as f64;
        common::note(&format!("{kind}: fill {fill:.4}, within 3 mm {within:.4}, box pixels {box_px} nearer {occluded:.4}"));
        assert!(
            fill >= 0.97 && within >= 0.99 && occluded >= 0.99 && box_px > 1000,
            "{kind}: fill {fill:.4}, within 3 mm {within:.4}, box {occluded:.4}: {}",
            save(&format!("scene-{kind}"), &[("render", &img)])
        );
    }
}

fn gpu_matches_cpu_on_random_clouds_and_cameras() {
    let gpu = gpu();
    let (mut rng, seed) = rng("render_gpu_vs_cpu");
    // Pixels drawn without and with a pose: the comparison means something for both.
    let mut drawn = [0; 2];
    for round in 0..6 {
        let mut rig = common::random_rig(&mut rng, round % 2 == 1);
        // The camera near the station: the cloud is around it, posed or not.
        let mut station = DVec3::ZERO;
        if round >= 4 {
            // The pipelines placed by a station's pose.
            rig.pose = common::random_pose(&mut rng, 3.0);
            station = DVec3::from(rig.pose.position);
        }
        if round % 3 == 1 {
            common::with_backlash(&mut rng, &mut rig);
        }
        let samples = common::random_samples(&mut rng, &rig, 50_000);
        let eye = station
            + DVec3::new(
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
            );
        let look = station
            + DVec3::new(
                rng.random_range(-5.0..5.0),
                rng.random_range(-5.0..5.0),
                rng.random_range(-5.0..5.0),
            );
        let cam = Camera {
            fov_deg: rng.random_range(20.0..150.0),
            point_size: rng.random_range(1..4),
            far: rng.random_range(5.0..65.0),
            ..Camera::looking(
                eye,
                look,
                rng.random_range(16..300),
                rng.random_range(16..300),
            )
        };
        let cpu = cpu_image(&rig, &cam, &samples);
        let params = pantilt::hooks::camera_params(&cam).unwrap();
        let mut stage = GpuDepth::new(gpu.clone(), &params).unwrap();
        let sweeps = common::sweeps(&rig, &samples);
        stage
            .draw_swept(&KernelParams::new(&rig), &samples, sweeps.as_deref())
            .unwrap();
        let g = DepthImage::from_bits(params.width, params.height, stage.finish().unwrap());
        // Same operations in the same order, but a driver may fuse a multiply-add: depths
        // then differ in the last bits (the f32 bound of the transform, 16 u·R, with R up to
        // 100 m plus the eye's distance: 2e-4 m), and now and then a point crosses a pixel
        // edge. Pixels count as equal within that bound; at most 0.5% may differ otherwise.
        let tol = 16.0 * common::U * (100.0 + 0.4 + (eye - station).length() + station.length());
        let differ = cpu
            .metres
            .iter()
            .zip(&g.metres)
            .filter(|(a, b)| {
                ((**a as f64) - (**b as f64)).abs() > tol || (**a == 0.0) != (**b == 0.0)
            })
            .count();
        let share = differ as f64 / cpu.metres.len() as f64;
        common::note(&format!(
            "round {round}: {differ} of {} pixels differ beyond f32 rounding ({} drawn)",
            cpu.metres.len(),
            cpu.filled()
        ));
        drawn[usize::from(round >= 4)] += cpu.filled();
        assert!(
            share <= 0.005,
            "PANTILT_SEED={seed} round {round}: {differ} of {} pixels differ: {}",
            cpu.metres.len(),
            save(
                &format!("random-{seed}-{round}"),
                &[("cpu", &cpu), ("gpu", &g)]
            )
        );
    }
    assert!(
        drawn.iter().all(|&n| n > 1000),
        "PANTILT_SEED={seed}: drawn {drawn:?}"
    );
}
fn projected_image(
    kernel: pantilt::CpuKernel,
    rig: &Rig,
    cam: &Camera,
    samples: &[Sample],
) -> Vec<u32> {
    let k = KernelParams::new(rig);
    let mut points = vec![pantilt::Point::default(); samples.len()];
    let mut codes = vec![0u8; samples.len()];
    let sweeps = common::sweeps(rig, samples);
    pantilt::hooks::cpu::transform_classify(
        kernel,
        &k,
        samples,
        sweeps.as_deref(),
        &mut points,
        &mut codes,
    );
    let c = pantilt::hooks::camera_params(cam).unwrap();
    let (w, h) = (c.width as i64, c.height as i64);
    let mut bits = vec![u32::MAX; (w * h) as usize];
    let dot = |v: [f32; 3], b: [f32; 4]| v[0] * b[0] + v[1] * b[1] + v[2] * b[2];
    for (p, _) in points.iter().zip(&codes).filter(|(_, &c)| c == 0) {
        let v = [p.x - c.eye[0], p.y - c.eye[1], p.z - c.eye[2]];
        let z = dot(v, c.forward);
        if !(z > c.near && z <= c.far) {
            continue;
        }
        let u = c.cx + c.focal * (dot(v, c.right) / z);
        let t = c.cy + c.focal * (dot(v, c.down) / z);
        let reach = (c.width + c.height + c.point_size) as f32;
        if u.abs() > reach || t.abs() > reach {
            continue;
        }
        let half = (c.point_size / 2) as i64;
        let (col0, row0) = (u.floor() as i64 - half, t.floor() as i64 - half);
        for row in row0..row0 + c.point_size as i64 {
            for col in col0..col0 + c.point_size as i64 {
                if (0..w).contains(&col) && (0..h).contains(&row) {
                    let px = &mut bits[(row * w + col) as usize];
                    *px = (*px).min(z.to_bits());
                }
            }
        }
    }
    bits
}

fn cpu_render_is_the_transform_then_the_projection() {
    let (mut rng, seed) = rng("render_cpu_exact");
    let mut filled = 0;
    for round in 0..12 {
        let mut rig = common::random_rig(&mut rng, round % 2 == 1);
        if round % 3 == 2 {
            rig.pose = common::random_pose(&mut rng, 3.0);
        }
        if round % 4 == 1 {
            common::with_backlash(&mut rng, &mut rig);
        }
        // Any count (the kernels' groups of 16 and blocks of 4096 leave tails), and a few
        // invalid samples.
        let n = [5, 4096 * 3 + 7, 70_001][round % 3];
        let mut samples = common::random_samples(&mut rng, &rig, n);
        for _ in 0..n / 50 + 1 {
            let i = rng.random_range(0..n);
            samples[i].distance = [f32::NAN, -1.0, 0.0, f32::INFINITY][rng.random_range(0..4)];
        }
        let look = DVec3::new(
            rng.random_range(-5.0..5.0),
            rng.random_range(-5.0..5.0),
            rng.random_range(-5.0..5.0),
        );
        let cam = Camera {
            fov_deg: rng.random_range(20.0..150.0),
            point_size: if round < 8 { 1 } else { rng.random_range(2..4) },
            far: rng.random_range(5.0..65.0),
            ..Camera::looking(
                DVec3::new(rng.random_range(-1.0..1.0), 0.0, 0.0),
                look,
                rng.random_range(1..400),
                rng.random_range(1..400),
            )
        };
        for kernel in [pantilt::CpuKernel::Fastest, pantilt::CpuKernel::Portable] {
            let img = backend_image(&Backend::cpu_with(kernel), &rig, &cam, &samples);
            let want = DepthImage::from_bits(
                cam.width,
                cam.height,
                projected_image(kernel, &rig, &cam, &samples),
            );
            let differ = img
                .metres
                .iter()
                .zip(&want.metres)
                .filter(|(a, b)| a.to_bits() != b.to_bits())
                .count();
            assert_eq!(
                differ,
                0,
                "PANTILT_SEED={seed} round {round} {kernel:?}: {differ} of {} pixels differ",
                img.metres.len()
            );
            filled += img.filled();
            if kernel == pantilt::CpuKernel::Fastest {
                // The shared buffer of atomics that images too large for a buffer per worker
                // are drawn into: the same image.
                let mut shared = pantilt::hooks::cpu::CpuDepth::new_shared(
                    kernel,
                    &pantilt::hooks::camera_params(&cam).unwrap(),
                );
                let sweeps = common::sweeps(&rig, &samples);
                shared.draw_swept(&KernelParams::new(&rig), &samples, sweeps.as_deref());
                let shared = DepthImage::from_bits(cam.width, cam.height, shared.finish());
                let differ = shared
                    .metres
                    .iter()
                    .zip(&img.metres)
                    .filter(|(a, b)| a.to_bits() != b.to_bits())
                    .count();
                assert_eq!(
                    differ, 0,
                    "PANTILT_SEED={seed} round {round}: shared buffer, pixels differ"
                );
            }
        }
    }
    // The cameras see enough of the clouds for the comparison to mean something.
    assert!(
        filled > 10_000,
        "PANTILT_SEED={seed}: only {filled} pixels drawn"
    );
}

/// A raw file large enough to be mapped (`SampleSource::mapped`) renders to
/// the image of the same samples drawn from memory, and a partial last record is the same
/// error as when the file is read.
fn a_large_raw_file_renders_in_place_as_read() {
    let (mut rng, seed) = rng("render_mapped");
    let rig = common::random_rig(&mut rng, true);
    let n = 1_500_000; // 18 MB: above the size from which files are mapped
    let samples = common::random_samples(&mut rng, &rig, n);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scan.bin");
    std::fs::write(&path, bytemuck::cast_slice(&samples)).unwrap();
    let cam = Camera {
        fov_deg: 120.0,
        ..Camera::looking(DVec3::ZERO, DVec3::new(1.0, 0.3, 0.2), 200, 150)
    };
    let render = |path: &std::path::Path| {
        let source = pantilt::open_source(path, &Default::default())?;
        pantilt::render(source, &rig, &cam, &Backend::cpu(), &pantilt::Cancel::new())
            .map(|(image, _)| image)
    };
    let mapped = render(&path).unwrap();
    let drawn = cpu_image(&rig, &cam, &samples);
    assert!(
        drawn.filled() > 1000,
        "PANTILT_SEED={seed}: {} pixels",
        drawn.filled()
    );
    assert_eq!(mapped, drawn, "PANTILT_SEED={seed}");
    // Five stray bytes: refused, naming where the partial record starts.
    let mut bytes = std::fs::read(&path).unwrap();
    bytes.extend([1, 2, 3, 4, 5]);
    std::fs::write(&path, &bytes).unwrap();
    let err = render(&path).unwrap_err();
    assert!(
        matches!(
            err,
            pantilt::Error::Raw {
                source: pantilt::RawError::StrayBytes { offset, stray: 5, .. },
                ..
            } if offset == 12 * n as u64
        ),
        "{err}"
    );
}

fn one_point_image(cam: &Camera, p: DVec3) -> DepthImage {
    // A sample whose point is exactly p: the default rig, pan/tilt from p's direction.
    let d = p.length();
    let (a, b) = (p.y.atan2(p.x), (p.z / d).asin());
    let s = Sample::new(d as f32, a.to_degrees() as f32, b.to_degrees() as f32);
    cpu_image(&Rig::default(), cam, &[s])
}

fn camera_edge_cases() {
    let cam = Camera {
        fov_deg: 90.0,
        ..Camera::looking(DVec3::ZERO, DVec3::X, 100, 100)
    };
    // In front, at the centre: column 50, row 50 (the principal point is the image centre).
    let img = one_point_image(&cam, DVec3::new(2.0, 0.0, 0.0));
    assert_eq!(img.filled(), 1);
    assert!((img.at(50, 50) - 2.0).abs() < 1e-6);
    // Right of the view axis (+y, seed frame) is the right of the image; up is the top row.
    let img = one_point_image(&cam, DVec3::new(2.0, 1.01, 1.01));
    assert!(img.at(75, 24) > 0.0, "at column 75, row 24");
    // Behind the eye: nothing.
    assert_eq!(
        one_point_image(&cam, DVec3::new(-2.0, 0.1, 0.0)).filled(),
        0
    );
    // On the image border: 45° right is u = 100, just outside; a hair inside is column 99.
    assert_eq!(
        one_point_image(&cam, DVec3::new(2.0, 2.0001, 0.0)).filled(),
        0
    );
    let img = one_point_image(&cam, DVec3::new(2.0, 1.999, 0.0));
    assert!(img.at(99, 50) > 0.0);
    // The far plane: at it is drawn, beyond it is not.
    let near_far = Camera { far: 10.0, ..cam };
    assert_eq!(
        one_point_image(&near_far, DVec3::new(9.99, 0.0, 0.0)).filled(),
        1
    );
    assert_eq!(
        one_point_image(&near_far, DVec3::new(10.01, 0.0, 0.0)).filled(),
        0
    );
    // Nearest wins.
    let s = [
        Sample::new(3.0, 0.0, 0.0),
        Sample::new(2.0, 0.0, 0.0),
        Sample::new(4.0, 0.0, 0.0),
    ];
    assert!((cpu_image(&Rig::default(), &cam, &s).at(50, 50) - 2.0).abs() < 1e-6);

    let err = Camera::looking(DVec3::ONE, DVec3::ONE, 10, 10)
        .basis()
        .unwrap_err();
    assert!(
        err.to_string().contains("equals the look-at point"),
        "{err}"
    );
    let up = Camera {
        up: DVec3::new(0.0, 0.0, 3.0),
        ..Camera::looking(DVec3::ZERO, DVec3::Z, 10, 10)
    };
    assert!(up.basis().unwrap_err().to_string().contains("parallel"));
    let fov = Camera {
        fov_deg: 180.0,
        ..cam
    };
    assert!(fov.basis().is_err());
}

fn range_image_of_a_raster_scan_has_one_pixel_per_sample() {
    let rig = demo_rig();
    let scan = RasterScan {
        pan: (-40.0, 40.0),
        tilt: (-20.0, 30.0),
        step: 0.5,
    };
    let samples = scan.scan(&rig, &Scene::default());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.bin");
    std::fs::write(&path, bytemuck::cast_slice(&samples)).unwrap();
    let open = || pantilt::open_source(&path, &Default::default());
    let range = pantilt::range_image(&open, &rig, &RangeImageOptions::default()).unwrap();
    let (grid, pixels, stats) = (range.grid, range.millimetres, range.stats);
    assert_eq!((grid.width, grid.height), (161, 101));
    assert!((grid.pan_step - 0.5).abs() < 1e-9 && (grid.tilt_step - 0.5).abs() < 1e-9);
    assert_eq!(stats.placed as usize, samples.len());
    assert_eq!(stats.shared, 0);
    assert!(pixels.iter().all(|&p| p > 0));
    // Top row is the highest tilt, left column the most negative pan: sample (pan −40°,
    // tilt 30°) is pixel (0, 0).
    let first = samples
        .iter()
        .position(|s| s.pan == -40.0 && s.tilt == 30.0)
        .unwrap();
    assert_eq!(pixels[0], (samples[first].distance * 1000.0).round() as u16);
}

/// With both steps given, the range image is made in one pass: for a raster scan in any
/// order (the canvas grows in every direction), with invalid samples and repeats, it is the
/// image the two passes find, pixel for pixel and count for count.
fn range_image_in_one_pass_is_the_two_pass_image() {
    use rand::seq::SliceRandom;
    let (mut rng, seed) = rng("range_one_pass");
    let rig = demo_rig();
    let scan = RasterScan {
        pan: (-60.0, 45.0),
        tilt: (-20.0, 35.0),
        step: 0.25,
    };
    let mut samples = scan.scan(&rig, &Scene::default());
    // A second run over part of the scan, a few corrupted samples, and any order.
    let again: Vec<Sample> = samples
        .iter()
        .step_by(7)
        .map(|s| Sample {
            distance: s.distance * 1.01,
            ..*s
        })
        .collect();
    samples.extend(again);
    // Fifty distinct samples (drawn with repeats, one in a hundred runs corrupted 49).
    for i in rand::seq::index::sample(&mut rng, samples.len(), 50) {
        samples[i].distance = f32::NAN;
    }
    let dir = tempfile::tempdir().unwrap();
    for round in 0..3 {
        if round > 0 {
            samples.shuffle(&mut rng);
        }
        let path = dir.path().join("s.bin");
        std::fs::write(&path, bytemuck::cast_slice(&samples)).unwrap();
        let opened = std::cell::Cell::new(0);
        let open = || {
            opened.set(opened.get() + 1);
            pantilt::open_source(&path, &Default::default())
        };
        let two = pantilt::range_image(&open, &rig, &RangeImageOptions::default()).unwrap();
        assert_eq!(opened.replace(0), 2);
        let steps = RangeImageOptions {
            pan_step: Some(two.grid.pan_step),
            tilt_step: Some(two.grid.tilt_step),
            ..Default::default()
        };
        let one = pantilt::range_image(&open, &rig, &steps).unwrap();
        assert_eq!(opened.get(), 1, "one pass opens the input once");
        let (g1, g2) = (one.grid, two.grid);
        assert_eq!(
            (g1.width, g1.height),
            (g2.width, g2.height),
            "PANTILT_SEED={seed} round {round}"
        );
        assert!(
            (g1.pan0 - g2.pan0).abs() < 1e-9 && (g1.tilt_top - g2.tilt_top).abs() < 1e-9,
            "{g1:?} {g2:?}"
        );
        assert_eq!(one.stats, two.stats, "PANTILT_SEED={seed} round {round}");
        assert_eq!(
            one.millimetres, two.millimetres,
            "PANTILT_SEED={seed} round {round}"
        );
        assert_eq!(one.stats.invalid, 50);
    }
    // A step too fine for the largest image is refused once the bins drawn span too much.
    let path = dir.path().join("s.bin");
    let open = || pantilt::open_source(&path, &Default::default());
    let fine = RangeImageOptions {
        pan_step: Some(0.001),
        tilt_step: Some(0.25),
        ..Default::default()
    };
    let err = pantilt::range_image(&open, &rig, &fine).unwrap_err();
    assert!(err.to_string().contains("pan"), "{err}");
}

fn render_and_range_image_from_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    // A wall 3 m ahead, scanned straight on: depth along the axis is 3000 mm everywhere.
    let scan = RasterScan {
        pan: (-20.0, 20.0),
        tilt: (-15.0, 15.0),
        step: 0.2,
    };
    let samples: Vec<Sample> = scan
        .angles()
        .into_iter()
        .map(|(p, t)| {
            let dir = Rig::beam_direction(p.to_radians(), t.to_radians());
            Sample::new((3.0 / dir.x) as f32, p as f32, t as f32)
        })
        .collect();
    std::fs::write(dir.path().join("wall.bin"), bytemuck::cast_slice(&samples)).unwrap();
    let run = |args: &[&str]| common::run_cli(args, dir.path());
    let (ok, _, err) = run(&[
        "render",
        "wall.bin",
        "-o",
        "d.png",
        "--eye",
        "0,0,0",
        "--look-at",
        "1,0,0",
        "--fov",
        "30",
        "--size",
        "64x48",
        "--preview",
        "p.png",
        "--backend",
        "cpu",
    ]);
    assert!(ok, "{err}");
    let png = image::open(dir.path().join("d.png")).unwrap();
    let img = png.as_luma16().expect("16-bit grayscale");
    assert_eq!(img.dimensions(), (64, 48));
    let filled: Vec<u16> = img.pixels().map(|p| p.0[0]).filter(|&v| v > 0).collect();
    assert!(
        filled.len() > 64 * 48 * 9 / 10,
        "{} pixels filled",
        filled.len()
    );
    assert!(filled.iter().all(|&mm| mm == 3000), "3000 mm everywhere");
    assert!(image::open(dir.path().join("p.png"))
        .unwrap()
        .as_rgb8()
        .is_some());

    let (ok, _, err) = run(&[
        "render",
        "wall.bin",
        "-o",
        "d.tif",
        "--eye",
        "0,0,0",
        "--look-at",
        "1,0,0",
        "--size",
        "8x8",
    ]);
    assert!(ok, "{err}");
    let mut tif =
        tiff::decoder::Decoder::new(std::fs::File::open(dir.path().join("d.tif")).unwrap())
            .unwrap();
    assert_eq!(tif.dimensions().unwrap(), (8, 8));
    let tiff::decoder::DecodingResult::F32(metres) = tif.read_image().unwrap() else {
        panic!("a float TIFF")
    };
    assert!((metres[4 * 8 + 4] - 3.0).abs() < 1e-5, "{}", metres[36]);

    let (ok, _, err) = run(&[
        "render",
        "wall.bin",
        "-o",
        "d.png",
        "--eye",
        "1,1,1",
        "--look-at",
        "1,1,1",
    ]);
    assert!(!ok && err.contains("equals --look-at"), "{err}");
    let (ok, _, err) = run(&[
        "render",
        "wall.bin",
        "-o",
        "d.jpg",
        "--eye",
        "0,0,0",
        "--look-at",
        "1,0,0",
    ]);
    assert!(
        !ok && err.contains("unknown depth image extension 'jpg'"),
        "{err}"
    );
    let (ok, _, err) = run(&[
        "render",
        "wall.bin",
        "-o",
        "d.png",
        "--eye",
        "0,0",
        "--look-at",
        "1,0,0",
    ]);
    assert!(!ok && err.contains("three"), "{err}");

    let (ok, _, err) = run(&["range-image", "wall.bin", "-o", "r.png"]);
    assert!(ok, "{err}");
    let r = image::open(dir.path().join("r.png")).unwrap();
    let r = r.as_luma16().unwrap();
    assert_eq!(r.dimensions(), (201, 151), "one pixel per 0.2° step");
    assert!(r.pixels().all(|p| p.0[0] >= 3000));

    // From standard input: refused without the steps (two passes), the same image with them.
    let piped = |args: &[&str]| {
        use std::io::Write;
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_pantilt"))
            .args(args)
            .current_dir(dir.path())
            .stdin(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let bytes = std::fs::read(dir.path().join("wall.bin")).unwrap();
        // The child may refuse before reading: a closed pipe is then no failure here.
        let _ = child.stdin.take().unwrap().write_all(&bytes);
        let out = child.wait_with_output().unwrap();
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (ok, err) = piped(&["range-image", "-", "--format", "raw", "-o", "s.png"]);
    assert!(!ok && err.contains("--pan-step"), "{err}");
    let (ok, err) = piped(&[
        "range-image",
        "-",
        "--format",
        "raw",
        "-o",
        "s.png",
        "--pan-step",
        "0.2",
        "--tilt-step",
        "0.2",
    ]);
    assert!(ok, "{err}");
    let s = image::open(dir.path().join("s.png")).unwrap();
    assert_eq!(s.as_luma16().unwrap(), r, "the image of the file");
}
