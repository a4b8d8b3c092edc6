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

pub fn run(d: Demo, env: &Env, cancel: &Cancel, stop: &Cancel) -> Result<()> {
    std::fs::create_dir_all(&d.out_dir)
        .with_context(|| format!("cannot make the folder '{}'", d.out_dir.display()))?;
    if let Some(addr) = &d.live {
        return live(&d, addr, env, cancel, stop);
    }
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

/// `demo --live`: the built-in room's scan, a degree a step, printed as a hobby rig's sketch
/// prints it (a banner, a header, `pan,tilt,distance` lines) into a pseudo-terminal at
/// `d.rate` lines a second, and captured from its other end with the live view, as a user
/// would capture a rig: `pantilt capture PORT --rig rig.toml -o live.ply --live ADDR`.
#[cfg(unix)]
fn live(d: &Demo, addr: &str, env: &Env, cancel: &Cancel, stop: &Cancel) -> Result<()> {
    use clap::Parser;
    use std::io::Write;

    if !(d.rate.is_finite() && d.rate > 0.0) {
        anyhow::bail!("--rate {}: give the samples a second, above 0", d.rate);
    }
    let rig = demo_rig();
    let scan = RasterScan {
        step: 1.0,
        ..RasterScan::default()
    };
    let samples = scan.scan(&rig, &Scene::default());
    let rig_file = d.out_dir.join("rig.toml");
    write_whole(&rig_file, demo_rig_toml(&rig).as_bytes())?;
    let (mut rig_end, port_end) =
        serialport::TTYPort::pair().context("--live: a pseudo-terminal for the demo's rig")?;
    let port = serialport::SerialPort::name(&port_end).context("the pseudo-terminal's name")?;
    let mut lines = vec![
        "pantilt demo rig: a room with a box in it, scanned a degree a step\n".to_owned(),
        "pan,tilt,distance\n".to_owned(),
    ];
    lines.extend(
        samples
            .iter()
            .map(|s| format!("{},{},{:.3}\n", s.pan, s.tilt, s.distance)),
    );
    let rate = d.rate;
    // The rig: writes until every line is out, or nobody has read for a while (the capture
    // ended). Its end of the port stays open meanwhile (its closing would be an unplug), and
    // so does this end until the capture has it.
    let player = std::thread::spawn(move || {
        let _open = port_end;
        let start = Instant::now();
        for (i, line) in lines.iter().enumerate() {
            let (mut at, stuck) = (0, Instant::now());
            let line = line.as_bytes();
            while at < line.len() {
                match rig_end.write(&line[at..]) {
                    Ok(n) => at += n,
                    Err(_) if stuck.elapsed() < std::time::Duration::from_secs(10) => {}
                    Err(_) => return,
                }
            }
            let due = std::time::Duration::from_secs_f64(i as f64 / rate);
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        // Held open until the capture has read it all (it ends at the sample count).
        std::thread::sleep(std::time::Duration::from_secs(3600));
    });
    println!(
        "pantilt demo: playing {} samples at {rate} a second into {port} (about {:.0} s), as a \
         rig's serial port prints them",
        samples.len(),
        samples.len() as f64 / rate
    );
    let out = d.out_dir.join("live.ply");
    let count = format!("samples={}", samples.len());
    let backend = d.run.backend.to_string();
    let argv = [
        "pantilt".as_ref(),
        "capture".as_ref(),
        port.as_ref(),
        "--rig".as_ref(),
        rig_file.as_os_str(),
        "-o".as_ref(),
        out.as_os_str(),
        "--no-log".as_ref(),
        "--live".as_ref(),
        addr.as_ref(),
        "--until".as_ref(),
        count.as_ref(),
        "--backend".as_ref(),
        backend.as_ref(),
    ];
    let super::args::Command::Capture(c) = super::args::Cli::try_parse_from(argv)?.command else {
        unreachable!("parsed as a capture")
    };
    let result = super::capture::run(c, env, cancel, stop);
    drop(player); // detached: it ends with the process
    result
}

#[cfg(not(unix))]
fn live(_: &Demo, _: &str, _: &Env, _: &Cancel, _: &Cancel) -> Result<()> {
    anyhow::bail!("demo --live plays its scan into a pseudo-terminal, which needs a Unix system")
}
