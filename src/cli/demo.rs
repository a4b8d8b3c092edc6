//! `pantilt demo`: scans a built-in room, converts it, renders it, and says what it wrote.

use std::time::Instant;

use anyhow::{Context, Result};
use pantilt::hooks::scene::{demo_rig, GridScan, RasterScan, Scene};
use pantilt::{
    Camera, Cancel, ConvertOptions, DVec3, Files, OutputOptions, Outputs, RangeImageOptions, Rig,
};

use super::args::Demo;
use super::convert::open_backend;
use super::env::Env;
use super::render::put_images;

/// Writes a whole file, atomically, as every output is written.
fn write_whole(path: &std::path::Path, bytes: &[u8]) -> Result<()> {
    let mut outputs = Outputs::new(&Files::new());
    outputs.claim(path, "demo file")?;
    outputs.put(path, bytes.to_vec())?;
    Ok(outputs.commit()?)
}

/// Writes a depth image and its preview together.
fn write_images(
    image: &pantilt::DepthImage,
    path: &std::path::Path,
    preview: &std::path::Path,
    cancel: &Cancel,
) -> Result<()> {
    let mut outputs = Outputs::new(&Files::new());
    outputs.claim(path, "PNG")?;
    outputs.claim(preview, "PNG")?;
    put_images(&mut outputs, image, path, Some(preview), cancel)?;
    Ok(outputs.commit()?)
}

/// The demo's camera: from behind and above the scanner, looking at the box.
fn demo_camera() -> Camera {
    Camera {
        fov_deg: 75.0,
        point_size: 3,
        ..Camera::looking(
            DVec3::new(-1.5, -1.2, 0.9),
            DVec3::new(2.1, 0.0, -0.4),
            800,
            600,
        )
    }
}

fn demo_rig_toml(rig: &Rig) -> String {
    format!(
        "# The demo rig: bracket offsets of a few centimetres on both joints.\n\
         pan_translation = {:?}\ntilt_translation = {:?}\nangle_unit = \"deg\"\ndistance_unit = \"m\"\n",
        rig.pan_translation, rig.tilt_translation
    )
}

pub fn run(d: Demo, env: &Env, cancel: &Cancel) -> Result<()> {
    std::fs::create_dir_all(&d.out_dir)
        .with_context(|| format!("cannot make the folder '{}'", d.out_dir.display()))?;
    let rig = demo_rig();
    let scene = Scene::default();
    let scan = RasterScan::default();
    let samples = scan.scan(&rig, &scene);
    let raw = d.out_dir.join("scan.bin");
    let rig_file = d.out_dir.join("rig.toml");
    write_whole(&raw, bytemuck::cast_slice(&samples))?;
    write_whole(&rig_file, demo_rig_toml(&rig).as_bytes())?;
    let mut backend = open_backend(&d.run, env)?;
    let cloud = d.out_dir.join("scan.ply");
    let t = Instant::now();
    let opts = ConvertOptions {
        rig: rig.clone(),
        output: OutputOptions {
            comment: pantilt::Frame::Seed.describe().into(),
            ..OutputOptions::default()
        },
        cancel: cancel.clone(),
        ..ConvertOptions::default()
    };
    let counts = pantilt::convert_file_on(&raw, &cloud, &mut backend, &opts)?;
    println!(
        "pantilt demo: scanned a {:.0} x {:.0} x {:.1} m room with a box in it: {} samples \
         ({} pan x {} tilt steps of {} deg)",
        scene.room.max.x - scene.room.min.x,
        scene.room.max.y - scene.room.min.y,
        scene.room.max.z - scene.room.min.z,
        samples.len(),
        ((scan.pan.1 - scan.pan.0) / scan.step).round() + 1.0,
        ((scan.tilt.1 - scan.tilt.0) / scan.step).round() + 1.0,
        scan.step
    );
    println!(
        "  raw scan:    {}  (f32 distance, pan, tilt; metres, degrees)",
        raw.display()
    );
    println!("  rig:         {}", rig_file.display());
    println!(
        "  point cloud: {}  ({} points, binary PLY, x forward / y right / z up; {:.2} s on {})",
        cloud.display(),
        counts.written,
        t.elapsed().as_secs_f64(),
        backend.describe()
    );
    let camera = demo_camera();
    let t = Instant::now();
    let open = || pantilt::Source::open(&raw, &Default::default());
    let (depth, _) = pantilt::render(open()?, &rig, &camera, &backend, cancel)?;
    let (depth_png, preview) = (
        d.out_dir.join("depth.png"),
        d.out_dir.join("depth-preview.png"),
    );
    write_images(&depth, &depth_png, &preview, cancel)?;
    println!(
        "  depth image: {}  ({}x{}, 16-bit mm, from {:?} looking at {:?}; {:.2} s)",
        depth_png.display(),
        depth.width,
        depth.height,
        camera.eye.to_array(),
        camera.look_at.to_array(),
        t.elapsed().as_secs_f64()
    );
    println!("  preview:     {}  (near blue, far red)", preview.display());
    let range_opts = RangeImageOptions {
        cancel: cancel.clone(),
        ..RangeImageOptions::default()
    };
    let range = pantilt::range_image(&open, &rig, &range_opts)?;
    let range_png = d.out_dir.join("range.png");
    let image = range.depth_image();
    write_images(
        &image,
        &range_png,
        &d.out_dir.join("range-preview.png"),
        cancel,
    )?;
    println!(
        "  range image: {}  ({}x{}, one pixel per pan/tilt step) and range-preview.png",
        range_png.display(),
        range.grid.width,
        range.grid.height
    );
    calibration(&d, cancel)?;
    println!(
        "  again by hand: pantilt convert {} --rig {} -o scan.ply",
        raw.display(),
        rig_file.display()
    );
    Ok(())
}

/// A rig with a tilt servo 1.5° off, a pan servo with a degree of backlash and a rangefinder
/// reading 2 cm short scans the room serpentine (each row the other way) with LIDAR-Lite-class
/// noise (1 cm); its bracket offsets and the three errors are then forgotten and calibrated
/// back from the scan alone.
fn calibration(d: &Demo, cancel: &Cancel) -> Result<()> {
    let truth = Rig {
        tilt_offset: 1.5,
        distance_offset: -0.02,
        pan_backlash: 1.0,
        ..demo_rig()
    };
    let scan = GridScan {
        pan: (-90.0, 90.0),
        tilt: (-40.0, 60.0),
        pan_step: 0.5,
        tilt_step: 0.5,
        serpentine: true,
    };
    let (samples, _) = scan.scan_with_noise(&truth, &Scene::default(), 0.01, 42);
    let room = d.out_dir.join("room.bin");
    write_whole(&room, bytemuck::cast_slice(&samples))?;
    // What a builder knows: the pan joint's height, nothing of the tilt bracket or the errors.
    let start = Rig {
        tilt_translation: [0.0, 0.0, truth.tilt_translation[2]],
        ..demo_rig()
    };
    let start_file = d.out_dir.join("start.toml");
    write_whole(&start_file, start.to_toml().as_bytes())?;
    let t = Instant::now();
    let opts = pantilt::CalibrateOptions {
        cancel: cancel.clone(),
        ..Default::default()
    };
    let cal = pantilt::calibrate(&samples, &start, &opts)?;
    println!(
        "  calibration: {}  ({} samples, serpentine, 1 cm noise; the rig's tx, ty, tilt zero, \
         range bias and pan backlash forgotten and recovered in {:.2} s from {} planes)",
        room.display(),
        samples.len(),
        t.elapsed().as_secs_f64(),
        cal.planes.len()
    );
    println!(
        "    {:<20} {:>10} {:>10} {:>10}",
        "term", "truth", "fitted", "± sigma"
    );
    for f in &cal.terms {
        println!(
            "    {:<20} {:>10.4} {:>10.4} {:>10.4} {}",
            f.term.key(),
            f.term.get(&truth),
            f.value,
            f.sigma,
            f.term.unit(&truth)
        );
    }
    for k in &cal.kept {
        println!("    {:<20} kept: {}", k.term.key(), k.why);
    }
    println!(
        "    RMS distance to the planes: {:.1} mm before, {:.1} mm after",
        cal.rms_before * 1e3,
        cal.rms_after * 1e3
    );
    let fitted = d.out_dir.join("fitted.toml");
    write_whole(&fitted, cal.rig_file(&start).as_bytes())?;
    println!(
        "    fitted rig:  {}  (again by hand: pantilt calibrate {} --rig {} -o fitted.toml)",
        fitted.display(),
        room.display(),
        start_file.display()
    );
    Ok(())
}
