//! `pantilt range-image`.

use std::path::Path;

use anyhow::Result;
use pantilt::{Cancel, DepthFormat, RangeImageOptions};

use super::args::RangeImage;
use super::convert::{input_options, load_rig};

pub fn run(r: RangeImage, cancel: &Cancel) -> Result<()> {
    let one_pass = r.pan_step.is_some() && r.tilt_step.is_some();
    if r.input.input == Path::new("-") && !one_pass {
        anyhow::bail!(
            "range-image finds the grid in a first pass over its input and fills it in a \
             second: give --pan-step and --tilt-step to read standard input once, or a file"
        );
    }
    DepthFormat::from_path(&r.output)?;
    let rig = load_rig(r.input.rig.as_deref())?;
    let opts = input_options(&r.input.read);
    let open = || pantilt::open_source(&r.input.input, &opts);
    let range = pantilt::range_image(
        &open,
        &rig,
        &RangeImageOptions {
            pan_step: r.pan_step,
            tilt_step: r.tilt_step,
            cancel: cancel.clone(),
        },
    )?;
    let image = range.depth_image();
    image.write(&r.output)?;
    if let Some(p) = &r.preview {
        image.write_preview(p)?;
    }
    let (g, s) = (&range.grid, &range.stats);
    eprintln!(
        "pantilt: wrote a {}x{} range image to '{}' (pan {:.4}..{:.4} deg step {}, tilt \
         {:.4}..{:.4} deg step {}): {} samples, {} pixels, {} shared a pixel, {} invalid, {} \
         beyond 65.535 m",
        g.width,
        g.height,
        r.output.display(),
        g.pan0,
        g.pan0 + (g.width - 1) as f64 * g.pan_step,
        g.pan_step,
        g.tilt_top - (g.height - 1) as f64 * g.tilt_step,
        g.tilt_top,
        g.tilt_step,
        s.samples,
        s.placed,
        s.shared,
        s.invalid,
        s.saturated
    );
    Ok(())
}
