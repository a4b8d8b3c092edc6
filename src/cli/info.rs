//! `pantilt info`.

use anyhow::Result;
use pantilt::{Cancel, Span};

use super::args::Info;
use super::convert::{input_options, load_rig};
use super::env::Env;

fn show(span: &Span, unit: &str) -> String {
    if span.is_empty() {
        "none".into()
    } else {
        format!("{:.4} .. {:.4} {unit}", span.min, span.max)
    }
}

pub fn run(i: Info, env: &Env, cancel: &Cancel) -> Result<()> {
    let rig = load_rig(i.input.rig.as_deref())?;
    let source = pantilt::open_source(&i.input.input, &input_options(&i.input))?;
    // The CPU, as a conversion on a machine without a GPU: the same counts on any backend.
    let mut backend = pantilt::Backend::cpu_with(env.cpu_kernel);
    let info = pantilt::scan_info(source, &rig, &mut backend, cancel)?;
    let c = &info.counts;
    println!("input:    {}", i.input.input.display());
    println!(
        "samples:  {} ({} valid, {} invalid)",
        c.read,
        c.written,
        c.dropped()
    );
    for (why, n) in c.dropped_by_reason() {
        println!("  {why}: {n}");
    }
    println!("distance: {}", show(&info.distance, "m"));
    println!("pan:      {}", show(&info.pan, "deg"));
    println!("tilt:     {}", show(&info.tilt, "deg"));
    println!(
        "bbox:     x {}\n          y {}\n          z {}",
        show(&info.bbox[0], "m"),
        show(&info.bbox[1], "m"),
        show(&info.bbox[2], "m")
    );
    Ok(())
}
