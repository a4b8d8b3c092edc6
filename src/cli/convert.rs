//! `pantilt convert`.

use std::time::Instant;

use anyhow::{Context, Result};
use pantilt::{
    Backend, Cancel, ConvertOptions, Frame, McapOptions, OutputOptions, Policy, Station,
};

use super::args::{Convert, Where};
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

pub fn run(c: Convert, env: &Env, cancel: &Cancel) -> Result<()> {
    let site = site(c.site.as_ref(), cancel)?;
    // Every file the run reads, which no output may be.
    let reads: Vec<std::path::PathBuf> = c.rig.iter().chain(&site.reads).cloned().collect();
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
    let inputs: Vec<std::path::PathBuf> = stations.iter().map(|s| s.path.clone()).collect();
    let bar = progress::bar(&inputs[0], c.quiet || inputs.len() > 1);
    let frame = Frame::for_output(c.frame, &c.output);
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
        also_reads: reads,
        ..ConvertOptions::default()
    };
    let mut backend = open_backend(&c.run, env)?;
    let t = Instant::now();
    let counts = pantilt::convert_files(&stations, &c.output, &mut backend, &opts);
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
            c.output.display()
        )
    })?;
    if !c.quiet {
        summary::bad_lines(
            c.read.on_bad_line,
            counts.bad_lines,
            &counts.bad_line_examples,
        );
    }
    if counts.written == 0 {
        let why = summary::why_empty(counts.read, counts.unselected, counts.bad_lines);
        if c.strict {
            anyhow::bail!("no points written: {why}");
        }
        eprintln!("pantilt: warning: no points written: {why}");
    }
    if !c.quiet {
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
