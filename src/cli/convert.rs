//! `pantilt convert`.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use pantilt::{Backend, Cancel, ConvertOptions, InputOptions, OutputOptions, Policy, Rig};

use super::args::{Convert, Input, Where};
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
pub fn input_options(i: &Input) -> InputOptions {
    InputOptions {
        format: i.format,
        layout: i.layout.clone(),
        columns: i.columns.clone(),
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

pub fn run(c: Convert, env: &Env, cancel: &Cancel) -> Result<()> {
    let bar = progress::bar(&c.input.input, c.quiet);
    let opts = ConvertOptions {
        rig: load_rig(c.input.rig.as_deref())?,
        input: input_options(&c.input),
        output: OutputOptions {
            ascii: c.ascii,
            comment: c.frame.describe().into(),
        },
        fields: c.fields.clone(),
        policy: if c.strict {
            Policy::Strict
        } else if c.keep_invalid {
            Policy::Keep
        } else {
            Policy::Drop
        },
        frame: c.frame,
        chunk: c.chunk,
        cancel: cancel.clone(),
        progress: bar.as_ref().map(|(_, report)| report.clone()),
        ..ConvertOptions::default()
    };
    let mut backend = open_backend(&c.run, env)?;
    let t = Instant::now();
    let counts = pantilt::convert_file_on(&c.input.input, &c.output, &mut backend, &opts);
    if let Some((bar, _)) = bar {
        bar.finish_and_clear();
    }
    let counts = counts.with_context(|| {
        format!(
            "converting '{}' to '{}'",
            c.input.input.display(),
            c.output.display()
        )
    })?;
    if !c.quiet {
        eprintln!(
            "pantilt: wrote {} points to '{}' in {:.2} s on {}\npantilt: {counts}",
            counts.written,
            c.output.display(),
            t.elapsed().as_secs_f64(),
            backend.describe()
        );
    }
    Ok(())
}
