//! Depth images: the scanned scene against its analytic depth, GPU against CPU on random
//! clouds and cameras, the camera's edge cases, and the range image.

mod common;

use common::{gpu, rng};
use glam::DVec3;
use pantilt::gpu::GpuDepth;
use pantilt::scene::{demo_rig, RasterScan, Scene};
use pantilt::{
    Backend, Camera, DepthImage, KernelParams, RangeImageOptions, Renderer, Rig, Sample,
};
use rand::Rng;

fn main() {
    let mut trials = vec![
        common::gpu_test(
            "gpu_matches_cpu_on_random_clouds_and_cameras",
            gpu_matches_cpu_on_random_clouds_and_cameras,
        ),
        common::cpu("camera_edge_cases", camera_edge_cases),
        common::cpu(
            "range_image_of_a_raster_scan_has_one_pixel_per_sample",
            range_image_of_a_raster_scan_has_one_pixel_per_sample,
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
    common::main(trials);
}

/// Both images into target/render-failures/, for a person to look at.
fn save(name: &str, images: &[(&str, &DepthImage)]) -> String {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("render-failures");
    std::fs::create_dir_all(&dir).unwrap();
    let mut paths = Vec::new();
    for (tag, img) in images {
        let p = dir.join(format!("{name}-{tag}.png"));
        img.write_preview(&p).unwrap();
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
    for round in 0..6 {
        let rig = common::random_rig(&mut rng, round % 2 == 1);
        let samples = common::random_samples(&mut rng, &rig, 50_000);
        let eye = DVec3::new(
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
        );
        let look = DVec3::new(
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
        let params = cam.params().unwrap();
        let mut stage = GpuDepth::new(gpu.clone(), &params).unwrap();
        stage.draw(&KernelParams::new(&rig), &samples).unwrap();
        let g = DepthImage::from_bits(params.width, params.height, &stage.finish().unwrap());
        // Same operations in the same order, but a driver may fuse a multiply-add: depths
        // then differ in the last bits (the f32 bound of the transform, 16 u·R, with R up to
        // 100 m plus the eye's distance: 2e-4 m), and now and then a point crosses a pixel
        // edge. Pixels count as equal within that bound; at most 0.5% may differ otherwise.
        let tol = 16.0 * common::U * (100.0 + 0.4 + eye.length());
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
            "round {round}: {differ} of {} pixels differ beyond f32 rounding",
            cpu.metres.len()
        ));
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
    let run = |args: &[&str]| common::pantilt(args, dir.path());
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
}
