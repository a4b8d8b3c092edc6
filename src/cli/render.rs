//! `pantilt render`.

use std::time::Instant;

use anyhow::{Context, Result};
use pantilt::{Camera, Cancel, DepthFormat, DepthImage, Outputs};

use super::args::Render;
use super::convert::open_backend;
use super::env::Env;
use super::inputs::{files, input_options, load_rig, site};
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
    let site = site(r.site.as_ref(), cancel)?;
    let stations: Vec<pantilt::Station> = match (site.site, &r.input) {
        (Some(_), _) => site.stations,
        (None, Some(input)) => vec![pantilt::Station {
            path: input.clone(),
            rig: load_rig(r.rig.as_deref(), cancel)?,
            input: None,
        }],
        (None, None) => unreachable!("clap requires an input or --site"),
    };
    // Every file the run reads, which no output may be.
    let reads: Vec<std::path::PathBuf> = r.rig.iter().chain(&site.reads).cloned().collect();
    let inputs: Vec<std::path::PathBuf> = stations.iter().map(|s| s.path.clone()).collect();
    let mut outputs = image_outputs(&inputs, &reads, &r.output, r.preview.as_deref())?;
    let backend = open_backend(&r.run, env)?;
    let t = Instant::now();
    let names: Vec<String> = inputs
        .iter()
        .map(|p| format!("'{}'", p.display()))
        .collect();
    let (image, reads) = pantilt::render_stations(
        &stations,
        &input_options(&r.read),
        &camera,
        &backend,
        cancel,
    )
    .with_context(|| format!("rendering {}", names.join(", ")))?;
    put_images(
        &mut outputs,
        &image,
        &r.output,
        r.preview.as_deref(),
        cancel,
    )?;
    outputs.commit()?;
    if !r.quiet {
        for read in &reads {
            summary::input(r.read.bad_lines(), read);
        }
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
    inputs: &[std::path::PathBuf],
    rigs: &[std::path::PathBuf],
    image: &std::path::Path,
    preview: Option<&std::path::Path>,
) -> Result<Outputs> {
    let format = DepthFormat::from_path(image)?;
    let files = files(inputs, rigs);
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
