//! `pantilt render`.

use std::time::Instant;

use anyhow::{Context, Result};
use pantilt::{Camera, Cancel, DepthFormat, DepthImage, Outputs};

use super::args::Render;
use super::convert::open_backend;
use super::env::Env;
use super::inputs::{files, input_options, load_rig};
use super::summary;

pub fn run(r: Render, env: &Env, cancel: &Cancel) -> Result<()> {
    let (width, height) = r.size.unwrap_or(Camera::SIZE);
    let camera = Camera {
        eye: r.eye,
        look_at: r.look_at,
        up: r.up,
        fov_deg: r.fov,
        width,
        height,
        far: r.far,
        point_size: r.point_size,
        ..Camera::looking(r.eye, r.look_at, width, height)
    };
    // The camera and every output are checked before any work.
    camera.basis().map_err(pantilt::Error::from)?;
    let mut outputs = image_outputs(
        &r.input.input,
        r.input.rig.as_ref(),
        &r.output,
        r.preview.as_deref(),
    )?;
    let rig = load_rig(r.input.rig.as_deref(), cancel)?;
    let backend = open_backend(&r.run, env)?;
    let t = Instant::now();
    let source = pantilt::Source::open(&r.input.input, &input_options(&r.input.read))?;
    let (image, read) = pantilt::render(source, &rig, &camera, &backend, cancel)
        .with_context(|| format!("rendering '{}'", r.input.input.display()))?;
    put_images(
        &mut outputs,
        &image,
        &r.output,
        r.preview.as_deref(),
        cancel,
    )?;
    outputs.commit()?;
    if !r.quiet {
        summary::input(r.input.read.on_bad_line, &read);
        eprintln!(
            "pantilt: wrote a {}x{} depth image to '{}' ({} pixels filled) in {:.2} s on {}",
            image.width,
            image.height,
            r.output.display(),
            image.filled(),
            t.elapsed().as_secs_f64(),
            backend.describe()
        );
        saturated(&image, &r.output);
    }
    Ok(())
}

/// The outputs of a command that writes an image and maybe its preview, checked against its
/// input, its rig and each other before any work.
pub fn image_outputs(
    input: &std::path::PathBuf,
    rig: Option<&std::path::PathBuf>,
    image: &std::path::Path,
    preview: Option<&std::path::Path>,
) -> Result<Outputs> {
    let format = DepthFormat::from_path(image)?;
    let files = files([input], rig);
    let mut outputs = Outputs::new(&files);
    outputs.claim(image, format.name())?;
    if let Some(p) = preview {
        DepthFormat::check_preview(p)?;
        outputs.claim(p, "PNG")?;
    }
    Ok(outputs)
}

/// The image and its preview, encoded and staged (nothing appears until the commit).
pub fn put_images(
    outputs: &mut Outputs,
    image: &DepthImage,
    path: &std::path::Path,
    preview: Option<&std::path::Path>,
    cancel: &Cancel,
) -> Result<()> {
    let format = DepthFormat::from_path(path)?;
    let bytes = image.encode(format).map_err(|e| pantilt::Error::Write {
        path: path.to_owned(),
        source: e,
    })?;
    cancel.check()?;
    outputs.put(path, bytes)?;
    if let Some(p) = preview {
        let bytes = image.encode_preview().map_err(|e| pantilt::Error::Write {
            path: p.to_owned(),
            source: e,
        })?;
        cancel.check()?;
        outputs.put(p, bytes)?;
    }
    cancel.check()?;
    Ok(())
}

/// Says how many pixels a 16-bit PNG could not hold.
pub fn saturated(image: &DepthImage, path: &std::path::Path) {
    let n = image.saturated();
    if n > 0 && DepthFormat::from_path(path).ok() == Some(DepthFormat::PngMillimetres) {
        eprintln!(
            "pantilt: warning: {n} pixel{} beyond 65.535 m written as 65535, the most a 16-bit \
             millimetre PNG holds (.tif holds float metres)",
            summary::plural(n as u64)
        );
    }
}
