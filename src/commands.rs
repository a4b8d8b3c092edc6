//! What each subcommand does: wiring the library to files and the terminal.

use std::io::IsTerminal;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};

use glam::DVec3;
use pantilt::camera::Camera;
use pantilt::depth::{DepthImage, Renderer};
use pantilt::io::{self, Field, InputOptions, OutputFormat, OutputOptions};
use pantilt::pipeline::{self, Counts, Options, Policy};
use pantilt::{Backend, BackendKind, Rig};

use crate::cli::{Bench, Cli, Command, Convert, Demo, Info, Input, RangeImage, Render};

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Convert(c) => convert(c),
        Command::Info(i) => info(i),
        Command::Render(r) => render(r),
        Command::RangeImage(r) => range_image(r),
        Command::Demo(d) => demo(d),
        Command::Adapters => adapters(),
        Command::Bench(b) => bench(b),
    }
}

fn load_rig(path: Option<&Path>) -> Result<Rig> {
    Ok(match path {
        Some(p) => Rig::load(p)?,
        None => Rig::default(),
    })
}

fn input_options(i: &Input) -> InputOptions {
    InputOptions {
        format: i.format,
        layout: i.layout.clone(),
        columns: i.columns.clone(),
    }
}

/// A progress bar on stderr when it is a terminal, else nothing.
fn progress_bar(input: &Path, quiet: bool) -> Option<ProgressBar> {
    if quiet || !std::io::stderr().is_terminal() {
        return None;
    }
    let bar = match io::input_size(input) {
        Some(size) => ProgressBar::new(size).with_style(
            ProgressStyle::with_template(
                "{bar:40} {bytes}/{total_bytes} {msg} ({elapsed}, {eta} left)",
            )
            .unwrap(),
        ),
        None => ProgressBar::new_spinner().with_style(
            ProgressStyle::with_template("{spinner} {bytes} read, {msg} ({elapsed})").unwrap(),
        ),
    };
    Some(bar)
}

fn open_backend(kind: BackendKind, quiet: bool) -> Result<Backend> {
    let backend = Backend::open(kind, &mut |note| {
        if !quiet {
            eprintln!("pantilt: {note}");
        }
    })
    .with_context(|| format!("--backend {}", format!("{kind:?}").to_lowercase()))?;
    Ok(backend)
}

/// One conversion, file to file: the pipeline with a progress bar. The fields written are
/// `opts.fields`, plus intensity when the input has it and no fields were chosen.
#[allow(clippy::too_many_arguments)]
fn run_conversion(
    input: &Path,
    in_opts: &InputOptions,
    rig: &Rig,
    backend: &mut Backend,
    output: &Path,
    out_opts: OutputOptions,
    opts: &Options,
    quiet: bool,
) -> Result<Counts> {
    let source = io::open_source(input, in_opts)?;
    let mut out_opts = out_opts;
    let mut opts = opts.clone();
    if source.has_intensity() && opts.fields.is_empty() {
        opts.fields.push(Field::Intensity);
    }
    out_opts.fields = opts.fields.clone();
    let format = OutputFormat::from_path(output)?;
    if opts.policy == Policy::Keep && !format.holds_nan() {
        anyhow::bail!(
            "--keep-invalid: '{}' is LAS, which cannot hold NaN points; use .ply, .pcd or .xyz",
            output.display()
        );
    }
    let sink = io::open_sink(output, &out_opts)?;
    let bar = progress_bar(input, quiet);
    let counts = pipeline::convert(source, rig, backend, sink, &opts, &mut |n, bytes| {
        if let Some(b) = &bar {
            b.set_position(bytes);
            b.set_message(format!("{n} samples"));
        }
    });
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    counts.with_context(|| format!("converting '{}' to '{}'", input.display(), output.display()))
}

fn convert(c: Convert) -> Result<()> {
    let rig = load_rig(c.input.rig.as_deref())?;
    let mut backend = open_backend(c.backend, c.quiet)?;
    let policy = if c.strict {
        Policy::Strict
    } else if c.keep_invalid {
        Policy::Keep
    } else {
        Policy::Drop
    };
    let opts = Options {
        chunk: c.chunk,
        policy,
        frame: c.frame,
        fields: c.fields.clone().unwrap_or_default(),
    };
    let out_opts = OutputOptions {
        ascii: c.ascii,
        comment: frame_comment(c.frame),
        ..Default::default()
    };
    let t = Instant::now();
    let counts = run_conversion(
        &c.input.input,
        &input_options(&c.input),
        &rig,
        &mut backend,
        &c.output,
        out_opts,
        &opts,
        c.quiet,
    )?;
    if !c.quiet {
        eprintln!(
            "pantilt: wrote {} points to '{}' in {:.2} s on {}\npantilt: {counts}",
            counts.written,
            c.output.display(),
            t.elapsed().as_secs_f64(),
            backend.describe()
        );
    }
    Ok(())
}

fn frame_comment(frame: pipeline::Frame) -> String {
    match frame {
        pipeline::Frame::Seed => "pantilt: frame seed (x forward, y right, z up), metres".into(),
        pipeline::Frame::Flu => "pantilt: frame flu (x forward, y left, z up), metres".into(),
    }
}

/// Running minimum and maximum.
#[derive(Clone, Copy)]
struct Span(f64, f64);

impl Span {
    const EMPTY: Span = Span(f64::INFINITY, f64::NEG_INFINITY);
    fn add(&mut self, v: f64) {
        self.0 = self.0.min(v);
        self.1 = self.1.max(v);
    }
    fn show(&self, unit: &str) -> String {
        if self.0 > self.1 {
            "none".into()
        } else {
            format!("{:.4} .. {:.4} {unit}", self.0, self.1)
        }
    }
}

fn info(i: Info) -> Result<()> {
    let rig = load_rig(i.input.rig.as_deref())?;
    let mut source = io::open_source(&i.input.input, &input_options(&i.input))?;
    let k = rig.kernel_params();
    let mut counts = Counts::default();
    let (mut d, mut a, mut b) = (Span::EMPTY, Span::EMPTY, Span::EMPTY);
    let mut bbox = [Span::EMPTY; 3];
    let mut chunk = io::Chunk::default();
    let mut points = Vec::new();
    while source.read_chunk(&mut chunk, pipeline::DEFAULT_CHUNK)? > 0 {
        points.resize(chunk.samples.len(), pantilt::Point::default());
        pantilt::cpu::fast::transform(&k, &chunk.samples, &mut points);
        for (s, p) in chunk.samples.iter().zip(&points) {
            counts.read += 1;
            if let Some(why) = rig.classify(s) {
                counts.add_dropped(why);
                continue;
            }
            counts.written += 1;
            let (dm, ar, br) = rig.physical(s);
            d.add(dm);
            a.add(ar.to_degrees());
            b.add(br.to_degrees());
            for (span, v) in bbox.iter_mut().zip([p.x, p.y, p.z]) {
                span.add(v as f64);
            }
        }
    }
    println!("input:    {}", i.input.input.display());
    println!(
        "samples:  {} ({} valid, {} invalid)",
        counts.read,
        counts.written,
        counts.dropped()
    );
    for (why, n) in counts.dropped_by_reason() {
        println!("  {why}: {n}");
    }
    println!("distance: {}", d.show("m"));
    println!("pan:      {}", a.show("deg"));
    println!("tilt:     {}", b.show("deg"));
    println!(
        "bbox:     x {}\n          y {}\n          z {}",
        bbox[0].show("m"),
        bbox[1].show("m"),
        bbox[2].show("m")
    );
    Ok(())
}

fn demo(d: Demo) -> Result<()> {
    use pantilt::scene::{demo_rig, RasterScan, Scene};
    std::fs::create_dir_all(&d.out_dir)
        .with_context(|| format!("cannot make the folder '{}'", d.out_dir.display()))?;
    let rig = demo_rig();
    let scene = Scene::default();
    let scan = RasterScan::default();
    let samples = scan.scan(&rig, &scene);
    let raw = d.out_dir.join("scan.bin");
    let rig_file = d.out_dir.join("rig.toml");
    write_file(&raw, bytemuck::cast_slice(&samples))?;
    write_file(&rig_file, demo_rig_toml(&rig).as_bytes())?;
    let mut backend = open_backend(d.backend, false)?;
    let cloud = d.out_dir.join("scan.ply");
    let t = Instant::now();
    let counts = run_conversion(
        &raw,
        &InputOptions::default(),
        &rig,
        &mut backend,
        &cloud,
        OutputOptions {
            comment: frame_comment(pipeline::Frame::Seed),
            ..Default::default()
        },
        &Options::default(),
        false,
    )?;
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
    let depth = render_scan(&raw, &InputOptions::default(), &rig, &backend, &camera)?;
    let (depth_png, preview) = (
        d.out_dir.join("depth.png"),
        d.out_dir.join("depth-preview.png"),
    );
    depth.write_png_mm(&depth_png)?;
    depth.write_preview(&preview)?;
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
    let range_png = d.out_dir.join("range.png");
    let open = || io::open_source(&raw, &InputOptions::default());
    let (grid, pixels, _) = pantilt::range_image::range_image(&open, &rig, None, None)?;
    let range = DepthImage {
        width: grid.width,
        height: grid.height,
        metres: pixels.iter().map(|&mm| mm as f32 / 1000.0).collect(),
    };
    range.write_png_mm(&range_png)?;
    range.write_preview(&d.out_dir.join("range-preview.png"))?;
    println!(
        "  range image: {}  ({}x{}, one pixel per pan/tilt step) and range-preview.png",
        range_png.display(),
        grid.width,
        grid.height
    );
    println!(
        "  again by hand: pantilt convert {} --rig {} -o scan.ply",
        raw.display(),
        rig_file.display()
    );
    Ok(())
}

/// Streams a scan through a renderer.
fn render_scan(
    input: &Path,
    in_opts: &InputOptions,
    rig: &Rig,
    backend: &Backend,
    camera: &Camera,
) -> Result<DepthImage> {
    let mut source = io::open_source(input, in_opts)?;
    let mut renderer = Renderer::new(backend, camera, rig)?;
    let mut chunk = io::Chunk::default();
    while source.read_chunk(&mut chunk, pipeline::DEFAULT_CHUNK)? > 0 {
        if pipeline::STOP.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(pantilt::Error::Interrupted.into());
        }
        renderer.draw(rig, &chunk.samples)?;
    }
    Ok(renderer.finish()?)
}

/// Whether a depth image goes to TIFF (float metres) rather than PNG (16-bit mm), by the
/// extension; any other extension is an error.
fn depth_is_tiff(path: &Path) -> Result<bool> {
    match io::extension(path).as_deref() {
        Some("png") => Ok(false),
        Some("tif" | "tiff") => Ok(true),
        other => anyhow::bail!(
            "'{}': unknown depth image extension '{}': use .png (16-bit mm) or .tif (float metres)",
            path.display(),
            other.unwrap_or("")
        ),
    }
}

fn write_depth(image: &DepthImage, path: &Path) -> Result<()> {
    if depth_is_tiff(path)? {
        image.write_tiff(path)?;
    } else {
        image.write_png_mm(path)?;
    }
    Ok(())
}

fn render(r: Render) -> Result<()> {
    let rig = load_rig(r.input.rig.as_deref())?;
    let camera = Camera {
        eye: r.eye,
        look_at: r.look_at,
        up: r.up,
        fov_deg: r.fov,
        width: r.size.0,
        height: r.size.1,
        near: 1e-3,
        far: r.far,
        point_size: r.point_size,
    };
    camera.basis()?;
    // Check the extension before the work.
    if !matches!(
        io::extension(&r.output).as_deref(),
        Some("png" | "tif" | "tiff")
    ) {
        write_depth(&DepthImage::from_bits(1, 1, &[0]), &r.output)?;
    }
    let backend = open_backend(r.backend, r.quiet)?;
    let t = Instant::now();
    let image = render_scan(
        &r.input.input,
        &input_options(&r.input),
        &rig,
        &backend,
        &camera,
    )
    .with_context(|| format!("rendering '{}'", r.input.input.display()))?;
    write_depth(&image, &r.output)?;
    if let Some(p) = &r.preview {
        image.write_preview(p)?;
    }
    if !r.quiet {
        eprintln!(
            "pantilt: wrote a {}x{} depth image to '{}' ({} pixels filled) in {:.2} s on {}",
            image.width,
            image.height,
            r.output.display(),
            image.filled(),
            t.elapsed().as_secs_f64(),
            backend.describe()
        );
    }
    Ok(())
}

fn range_image(r: RangeImage) -> Result<()> {
    if r.input.input == Path::new("-") {
        anyhow::bail!(
            "range-image reads its input twice (angles, then pixels): give a file, not '-'"
        );
    }
    let rig = load_rig(r.input.rig.as_deref())?;
    let opts = input_options(&r.input);
    let open = || io::open_source(&r.input.input, &opts);
    let (grid, pixels, stats) =
        pantilt::range_image::range_image(&open, &rig, r.pan_step, r.tilt_step)?;
    let image = DepthImage {
        width: grid.width,
        height: grid.height,
        metres: pixels.iter().map(|&mm| mm as f32 / 1000.0).collect(),
    };
    image.write_png_mm(&r.output)?;
    if let Some(p) = &r.preview {
        image.write_preview(p)?;
    }
    eprintln!(
        "pantilt: wrote a {}x{} range image to '{}' (pan {:.4}..{:.4} deg step {}, tilt {:.4}..{:.4} deg step {}): \
         {} samples, {} pixels, {} shared a pixel, {} invalid, {} beyond 65.535 m",
        grid.width,
        grid.height,
        r.output.display(),
        grid.pan0,
        grid.pan0 + (grid.width - 1) as f64 * grid.pan_step,
        grid.pan_step,
        grid.tilt_top - (grid.height - 1) as f64 * grid.tilt_step,
        grid.tilt_top,
        grid.tilt_step,
        stats.samples,
        stats.placed,
        stats.shared,
        stats.invalid,
        stats.saturated
    );
    Ok(())
}

/// The demo's camera: from behind and above the scanner, looking at the box.
pub fn demo_camera() -> Camera {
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

/// Writes a whole small file atomically.
fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let mut out = io::atomic::AtomicOutput::create(path)?;
    out.file.write_all(bytes).map_err(|e| out.err(e))?;
    out.commit()?;
    Ok(())
}

fn adapters() -> Result<()> {
    let list = pantilt::gpu::adapter_list();
    if list.is_empty() {
        println!("no GPU adapters found");
    }
    for a in &list {
        println!("adapter: {a}");
    }
    match Backend::new(BackendKind::Gpu) {
        Ok(b) => println!("--backend gpu uses: {}", b.describe()),
        Err(e) => println!("--backend gpu: {e}"),
    }
    let auto = open_backend(BackendKind::Auto, false)?;
    println!("--backend auto uses: {}", auto.describe());
    Ok(())
}

fn bench(b: Bench) -> Result<()> {
    let gpu = if b.no_gpu {
        None
    } else {
        match pantilt::gpu::Gpu::new() {
            Ok(g) => Some(std::sync::Arc::new(g)),
            Err(e) => {
                eprintln!("pantilt bench: no GPU stages: {e}");
                None
            }
        }
    };
    eprintln!(
        "pantilt bench: {} samples, median of {} runs, {} threads",
        b.samples,
        b.runs,
        rayon::current_num_threads()
    );
    let rows = pantilt::bench::run(b.samples, b.runs, gpu, &mut |line| eprintln!("  {line}"))?;
    println!("{}", pantilt::bench::table(&rows));
    Ok(())
}
