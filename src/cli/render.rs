//! `pantilt render`.

use std::time::Instant;

use anyhow::{Context, Result};
use pantilt::{Camera, Cancel, DepthFormat};

use super::args::Render;
use super::convert::{input_options, load_rig, open_backend};
use super::env::Env;

pub fn run(r: Render, env: &Env, cancel: &Cancel) -> Result<()> {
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
    // The camera and the file names are checked before any work.
    camera.basis().map_err(pantilt::Error::from)?;
    DepthFormat::from_path(&r.output)?;
    let backend = open_backend(&r.run, env)?;
    let t = Instant::now();
    let source = pantilt::open_source(&r.input.input, &input_options(&r.input.read))?;
    let image = pantilt::render(source, &rig, &camera, &backend, cancel)
        .with_context(|| format!("rendering '{}'", r.input.input.display()))?;
    image.write(&r.output)?;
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
