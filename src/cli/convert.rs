//! `pantilt convert`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use pantilt::{
    Backend, Cancel, ConvertOptions, Counts, Frame, McapOptions, OutputOptions, Policy, Station,
};

use super::args::{Convert, Read, Where, Write};
use super::env::Env;
use super::inputs::{input_options, rigs, site};
use super::{progress, summary};

/// Opens the backend the flags ask for, saying why with `--verbose`.
pub fn open_backend(run: &Where, env: &Env) -> Result<Backend> {
    let backend = Backend::open(run.backend, &env.gpu, env.cpu_kernel)
        .with_context(|| format!("--backend {}", run.backend))?;
    if let Some(note) = backend.note().filter(|_| run.verbose) {
        eprintln!("pantilt: {note}");
    }
    Ok(backend)
}

/// The conversion the flags ask for (convert, capture): how to read, what to write.
pub fn options(read: &Read, w: &Write, reads: Vec<PathBuf>, cancel: &Cancel) -> ConvertOptions {
    let frame = Frame::for_output(w.frame, &w.output);
    ConvertOptions {
        input: input_options(read),
        output: OutputOptions {
            ascii: w.ascii,
            comment: frame.describe().into(),
            las_version: w.las_version,
            grid: w.grid,
            mcap: McapOptions {
                topic: w.topic.clone(),
                frame_id: w.frame_id.clone(),
                message_samples: w.message_samples,
                rate: w.rate,
            },
        },
        fields: w.fields.clone(),
        split_by: w.split_by.clone(),
        policy: if w.strict {
            Policy::Strict
        } else if w.keep_invalid {
            Policy::Keep
        } else {
            Policy::Drop
        },
        frame,
        cancel: cancel.clone(),
        also_reads: reads,
        ..ConvertOptions::default()
    }
}

pub fn run(c: Convert, env: &Env, cancel: &Cancel) -> Result<()> {
    let site = site(c.site.as_ref(), cancel)?;
    // Every file the run reads, which no output may be.
    let reads: Vec<PathBuf> = c.rig.iter().chain(&site.reads).cloned().collect();
    let stations: Vec<Station> = match site.site {
        Some(_) => site.stations,
        None => c
            .inputs
            .iter()
            .zip(rigs(&c.rig, c.inputs.len(), cancel)?)
            .map(|(path, rig)| Station {
                path: path.clone(),
                rig,
                input: None,
            })
            .collect(),
    };
    let inputs: Vec<PathBuf> = stations.iter().map(|s| s.path.clone()).collect();
    let bar = progress::bar(&inputs[0], c.quiet || inputs.len() > 1);
    let opts = ConvertOptions {
        chunk: c.chunk,
        progress: bar.as_ref().map(|(_, report)| report.clone()),
        ..options(&c.read, &c.write, reads, cancel)
    };
    let mut backend = open_backend(&c.run, env)?;
    let t = Instant::now();
    let counts = pantilt::convert_files(&stations, &c.write.output, &mut backend, &opts);
    if let Some((bar, _)) = bar {
        bar.finish_and_clear();
    }
    let inputs: Vec<String> = inputs
        .iter()
        .map(|p| format!("'{}'", p.display()))
        .collect();
    let counts = counts.with_context(|| {
        format!(
            "converting {} to '{}'",
            inputs.join(", "),
            c.write.output.display()
        )
    })?;
    report(&counts, &c.read, &c.write, c.quiet, t, &backend)
}

/// The summary of a conversion (convert, capture): bad lines, units, what was written where.
pub fn report(
    counts: &Counts,
    read: &Read,
    w: &Write,
    quiet: bool,
    t: Instant,
    backend: &Backend,
) -> Result<()> {
    if !quiet {
        summary::bad_lines(
            read.bad_lines(),
            counts.bad_lines,
            &counts.bad_line_examples,
        );
    }
    if counts.written == 0 {
        let why = summary::why_empty(counts.read, counts.unselected, counts.bad_lines);
        if w.strict {
            anyhow::bail!("no points written: {why}");
        }
        eprintln!("pantilt: warning: no points written: {why}");
    }
    if !quiet {
        summary::units(&counts.units);
        let files = match counts.outputs.len() {
            1 => format!("'{}'", counts.outputs[0].0.display()),
            n => format!("{n} files"),
        };
        eprintln!(
            "pantilt: wrote {} points to {files} in {:.2} s on {}\npantilt: {}",
            counts.written,
            t.elapsed().as_secs_f64(),
            backend.describe(),
            counts.describe("--where")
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
