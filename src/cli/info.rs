//! `pantilt info`: what a scan (or a serial log) holds, and what `convert` would write.

use anyhow::Result;
use pantilt::{BadLines, Cancel, KeyColumn, Span, UnitSource};

use super::args::Info;
use super::env::Env;
use super::inputs::{input_options, load_rig};
use super::summary;

fn show(span: &Span, unit: &str) -> String {
    if span.is_empty() {
        "none".into()
    } else {
        format!("{:.4} .. {:.4} {unit}", span.min, span.max)
    }
}

/// One [`pantilt::Pile`] in words: the value, its share, and the rig key that would make it
/// invalid.
fn pile(p: &pantilt::Pile, rig: &pantilt::Rig, units: &[pantilt::UnitsUsed]) -> String {
    let unit = units.first().map_or(rig.distance_unit(), |u| u.distance.0);
    let what = match (p.integer_max, p.end) {
        (true, _) => ", the largest 16-bit integer: a sensor's \"no reading\"?",
        (false, Some(pantilt::End::Least)) => ", the least distance: a sensor's floor?",
        (false, Some(pantilt::End::Greatest)) => ", the greatest distance: a sensor's ceiling?",
        (false, None) => ": a sentinel?",
    };
    let mut keys: Vec<String> = pantilt::Sensor::printing(p.raw, unit)
        .into_iter()
        .map(|(s, means)| format!("sensor = \"{s}\" ({means})"))
        .collect();
    match p.end {
        Some(pantilt::End::Least) => keys.push(format!("min_range above {:.4} m", p.distance)),
        Some(pantilt::End::Greatest) => keys.push(format!("max_range below {:.4} m", p.distance)),
        None => {}
    }
    let fix = if keys.is_empty() {
        String::new()
    } else {
        format!(" {} in the rig file makes it invalid", keys.join(" or "))
    };
    format!(
        "{} {} ({:.4} m) in {:.1} % of the valid samples ({}){what}{fix}",
        p.raw,
        unit.name(),
        p.distance,
        100.0 * p.share,
        p.samples
    )
}

/// How much of a schedule's grid `positions` lines covered, in words.
fn coverage(s: &pantilt::Schedule, positions: u64) -> String {
    let grid = s.grid();
    let row = match s.fast {
        pantilt::Axis::Pan => s.pan.count,
        pantilt::Axis::Tilt => s.tilt.count,
    };
    let (grids, rest) = (positions / grid, positions % grid);
    let whole = match (grids, s.repeat) {
        (0, _) => String::new(),
        (1, false) => "the whole grid".to_owned(),
        (n, _) => format!("{n} whole grid{}", summary::plural(n)),
    };
    let partial = (rest > 0).then(|| {
        let rows = rest / row;
        let last = match rest % row {
            0 => String::new(),
            n => format!(" and {n} of {row} in the next"),
        };
        format!(
            "{rest} of a grid's {grid} positions: a partial scan of {rows} whole row{}{last}",
            summary::plural(rows)
        )
    });
    match (whole.is_empty(), partial) {
        (_, None) => format!("{positions} positions, {whole} of {grid}"),
        (true, Some(p)) => format!("{positions} positions, {p}"),
        (false, Some(p)) => format!("{positions} positions, {whole} and {p}"),
    }
}

pub fn run(i: Info, env: &Env, cancel: &Cancel) -> Result<()> {
    let rig = load_rig(i.input.rig.as_deref(), cancel)?;
    // A report: bad lines are counted and shown, not fatal; a run-id column is tallied.
    let opts = pantilt::InputOptions {
        bad_lines: BadLines::Skip,
        key_column: KeyColumn::RunLike,
        ..input_options(&i.input.read)
    };
    let source = pantilt::Source::open_for(&i.input.input, &opts, &rig)?;
    // The CPU, as a conversion on a machine without a GPU: the same counts on any backend.
    let mut backend = pantilt::Backend::cpu_with(env.cpu_kernel);
    let info = pantilt::scan_info(source, &rig, &mut backend, cancel)?;
    let c = &info.counts;
    println!("input:    {}", i.input.input.display());
    if !info.columns.is_empty() {
        println!("columns:  {}", info.columns.join(", "));
    }
    let from = |s: &UnitSource| match s {
        UnitSource::Rig => "the rig file".to_owned(),
        UnitSource::Header(column) => format!("'{column}'"),
        UnitSource::Assumed => "assumed: neither the rig file nor the header names it".into(),
    };
    for u in &c.units {
        println!(
            "units:    distance in {} ({}), angles in {} ({})",
            u.distance.0.name(),
            from(&u.distance.1),
            u.angle.0.name(),
            from(&u.angle.1)
        );
    }
    println!(
        "samples:  {} ({} valid, {} invalid)",
        c.read,
        c.written,
        c.dropped()
    );
    for (why, n) in c.dropped_by_reason() {
        println!("  {why}: {n}");
    }
    if let Some((column, runs)) = &info.runs {
        let more = if info.more_runs { ", and more" } else { "" };
        println!("runs:     {} values of '{column}'{more}", runs.len());
        for (value, n) in runs {
            println!("  {column}={value}: {n} samples");
        }
    }
    if c.bad_lines > 0 || c.repeated_headers > 0 || c.banner_lines > 0 {
        println!(
            "lines:    {} bad, {} repeated headers, {} banner lines before the header",
            c.bad_lines, c.repeated_headers, c.banner_lines
        );
        for b in &c.bad_line_examples {
            println!("  bad: {b}");
        }
        let more = c.bad_lines - c.bad_line_examples.len() as u64;
        if more > 0 {
            println!("  ... and {more} more bad lines");
        }
    }
    if c.unselected > 0 {
        println!("rows:     {} left out by --where", c.unselected);
    }
    if let Some(s) = opts.schedule.or(rig.schedule) {
        // Every line that holds a reading is a position: the bad ones and those --where left
        // out moved the servos too.
        println!(
            "schedule: {}",
            coverage(&s, c.read + c.bad_lines + c.unselected)
        );
    }
    println!("distance: {}", show(&info.distance, "m"));
    for p in &info.piles {
        println!("piles:    {}", pile(p, &rig, &info.counts.units));
    }
    println!("pan:      {}", show(&info.pan, "deg"));
    println!("tilt:     {}", show(&info.tilt, "deg"));
    let [pan, tilt] = info.pattern.describe();
    println!("pattern:  pan {pan}\n          tilt {tilt}");
    println!(
        "bbox:     x {}\n          y {}\n          z {}",
        show(&info.bbox[0], "m"),
        show(&info.bbox[1], "m"),
        show(&info.bbox[2], "m")
    );
    let bad = match i.input.read.bad_lines() {
        BadLines::Fail if c.bad_lines > 0 => format!(
            " (it fails at the first of the {} bad lines unless --on-bad-line skip or warn)",
            c.bad_lines
        ),
        policy if c.bad_lines > 0 => format!(
            ", skipping {} bad line{} (--on-bad-line {})",
            c.bad_lines,
            summary::plural(c.bad_lines),
            policy.name()
        ),
        _ => String::new(),
    };
    println!(
        "convert:  would write {} points, dropping {} invalid samples{bad}",
        c.written,
        c.dropped()
    );
    if !i.quiet && c.units.iter().any(|u| u.assumed()) {
        summary::units(&c.units);
    }
    Ok(())
}
