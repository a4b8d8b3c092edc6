//! `pantilt convert`.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use pantilt::io::{BadLines, KeyColumn};
use pantilt::{
    Backend, Cancel, ConvertOptions, Counts, Frame, InputOptions, McapOptions, OutputOptions,
    Policy, Rig, Station,
};

use super::args::{Convert, OnBadLine, Read, Where};
use super::env::Env;
use super::progress;

/// The rig file's rig, or the default rig.
pub fn load_rig(path: Option<&Path>) -> Result<Rig> {
    Ok(match path {
        Some(p) => Rig::load(p)?,
        None => Rig::default(),
    })
}

/// How to read the input.
pub fn input_options(r: &Read) -> InputOptions {
    InputOptions {
        format: r.format,
        layout: r.layout.clone(),
        columns: r.columns.clone(),
        delimiter: r.delimiter,
        decimal: r.decimal,
        bad_lines: match r.on_bad_line {
            OnBadLine::Error => BadLines::Fail,
            OnBadLine::Warn | OnBadLine::Skip => BadLines::Skip,
        },
        filters: r.filters.clone(),
        key_column: KeyColumn::None,
    }
}

/// Opens the backend the flags ask for, saying why with `--verbose`.
pub fn open_backend(run: &Where, env: &Env) -> Result<Backend> {
    let backend = Backend::open(run.backend, &env.gpu, env.cpu_kernel)
        .with_context(|| format!("--backend {}", run.backend))?;
    if let Some(note) = backend.note().filter(|_| run.verbose) {
        eprintln!("pantilt: {note}");
    }
    Ok(backend)
}

/// One rig per input: the one `--rig` for all, or one `--rig` each.
fn stations(c: &Convert) -> Result<Vec<Station>> {
    let rigs: Vec<Rig> = match c.rig.len() {
        0 => vec![Rig::default(); c.inputs.len()],
        1 => vec![load_rig(Some(&c.rig[0]))?; c.inputs.len()],
        n if n == c.inputs.len() => c
            .rig
            .iter()
            .map(|p| load_rig(Some(p)))
            .collect::<Result<_>>()?,
        n => anyhow::bail!(
            "{n} --rig files for {} inputs: give one for all, or one per input",
            c.inputs.len()
        ),
    };
    Ok(c.inputs
        .iter()
        .zip(rigs)
        .map(|(path, rig)| Station {
            path: path.clone(),
            rig,
        })
        .collect())
}

pub fn run(c: Convert, env: &Env, cancel: &Cancel) -> Result<()> {
    let stations = stations(&c)?;
    let bar = progress::bar(&c.inputs[0], c.quiet || c.inputs.len() > 1);
    let mcap = pantilt::io::extension(&c.output).as_deref() == Some("mcap");
    // ROS 2 expects REP-103's frame (x forward, y left, z up).
    let frame = c
        .frame
        .unwrap_or(if mcap { Frame::Flu } else { Frame::Seed });
    let opts = ConvertOptions {
        input: input_options(&c.read),
        output: OutputOptions {
            ascii: c.ascii,
            comment: frame.describe().into(),
            las_version: c.las_version,
            grid: c.grid,
            mcap: McapOptions {
                topic: c.topic.clone(),
                frame_id: c.frame_id.clone(),
                message_samples: c.message_samples,
                rate: c.rate,
            },
        },
        fields: c.fields.clone(),
        split_by: c.split_by.clone(),
        policy: if c.strict {
            Policy::Strict
        } else if c.keep_invalid {
            Policy::Keep
        } else {
            Policy::Drop
        },
        frame,
        chunk: c.chunk,
        cancel: cancel.clone(),
        progress: bar.as_ref().map(|(_, report)| report.clone()),
        ..ConvertOptions::default()
    };
    let mut backend = open_backend(&c.run, env)?;
    let t = Instant::now();
    let counts = pantilt::convert_files(&stations, &c.output, &mut backend, &opts);
    if let Some((bar, _)) = bar {
        bar.finish_and_clear();
    }
    let inputs: Vec<String> = c
        .inputs
        .iter()
        .map(|p| format!("'{}'", p.display()))
        .collect();
    let counts = counts.with_context(|| {
        format!(
            "converting {} to '{}'",
            inputs.join(", "),
            c.output.display()
        )
    })?;
    if c.read.on_bad_line == OnBadLine::Warn {
        warn_bad_lines(&counts);
    }
    if counts.written == 0 {
        let why = if counts.read == 0 {
            "the input holds no sample"
        } else {
            "every sample was dropped"
        };
        if c.strict {
            anyhow::bail!("no points written: {why}");
        }
        eprintln!("pantilt: warning: no points written: {why}");
    }
    if !c.quiet {
        for units in &counts.units_from_header {
            if let Some((column, unit)) = &units.distance {
                eprintln!(
                    "pantilt: distances in {}, as the header's '{column}' says",
                    unit.name()
                );
            }
            if let Some((column, unit)) = &units.angle {
                eprintln!(
                    "pantilt: angles in {}, as the header's '{column}' says",
                    unit.name()
                );
            }
        }
        let files = match counts.outputs.len() {
            1 => format!("'{}'", counts.outputs[0].0.display()),
            n => format!("{n} files"),
        };
        eprintln!(
            "pantilt: wrote {} points to {files} in {:.2} s on {}\npantilt: {counts}",
            counts.written,
            t.elapsed().as_secs_f64(),
            backend.describe()
        );
        if counts.outputs.len() > 1 {
            for (path, n) in &counts.outputs {
                eprintln!("  {}: {n} points", path.display());
            }
        }
        if let Some((w, h)) = counts.grid {
            eprintln!("pantilt: organized as {w} points a row, {h} rows");
        }
    }
    Ok(())
}

/// `--on-bad-line warn`: each bad line skipped (the first ones), then how many more.
fn warn_bad_lines(counts: &Counts) {
    for b in &counts.bad_line_examples {
        eprintln!("pantilt: warning: skipped a bad line: {b}");
    }
    let more = counts.bad_lines - counts.bad_line_examples.len() as u64;
    if more > 0 {
        eprintln!("pantilt: warning: ... and {more} more bad lines");
    }
}
