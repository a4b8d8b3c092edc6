//! `pantilt range-image`.

use std::path::Path;

use anyhow::Result;
use pantilt::{Cancel, RangeImageOptions};

use super::args::RangeImage;
use super::inputs::{input_options, load_rig};
use super::render::{image_outputs, put_images};
use super::summary;

pub fn run(r: RangeImage, cancel: &Cancel) -> Result<()> {
    let one_pass = r.pan_step.is_some() && r.tilt_step.is_some();
    if r.input.input == Path::new("-") && !one_pass {
        anyhow::bail!(
            "range-image finds the grid in a first pass over its input and fills it in a \
             second: give --pan-step and --tilt-step to read standard input once, or a file"
        );
    }
    let mut outputs = image_outputs(
        std::slice::from_ref(&r.input.input),
        r.input.rig.as_slice(),
        &r.output,
        r.preview.as_deref(),
    )?;
    let rig = load_rig(r.input.rig.as_deref(), cancel)?;
    let opts = input_options(&r.input.read);
    let open = || pantilt::Source::open_for(&r.input.input, &opts, &rig);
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
    put_images(
        &mut outputs,
        &image,
        &r.output,
        r.preview.as_deref(),
        cancel,
    )?;
    outputs.commit()?;
    if r.quiet {
        return Ok(());
    }
    summary::input(r.input.read.bad_lines(), &range.input);
    let (g, s) = (&range.grid, &range.stats);
    eprintln!(
        "pantilt: wrote a {}x{} range image to '{}' (pan {:.4}..{:.4} deg step {}, tilt \
         {:.4}..{:.4} deg step {}): {} samples, {} pixels, {} shared a pixel, {} invalid",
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
    );
    if s.saturated > 0 {
        eprintln!(
            "pantilt: warning: {} sample{} beyond 65.535 m stored as 65535 mm, the most the \
             range image holds",
            s.saturated,
            summary::plural(s.saturated)
        );
    }
    if r.preview.is_none() {
        eprintln!(
            "pantilt: the image is 16-bit millimetres, which most viewers show as black: \
             --preview range-preview.png writes a colour picture"
        );
    }
    Ok(())
}
