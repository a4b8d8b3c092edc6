//! `pantilt calibrate`: the rig's unknown offsets from one scan of a room, as a rig file.

use std::time::Instant;

use anyhow::{Context, Result};
use pantilt::{CalibrateOptions, Calibration, Cancel, Outputs, Rig, Term};

use super::args::Calibrate;
use super::inputs::{files, input_options, load_rig};
use super::{progress, summary};

pub fn run(c: Calibrate, cancel: &Cancel) -> Result<()> {
    // Every output is checked before the fit: against the scan, the start rig (which `-o`
    // may replace: updating a rig file in place is asked for on purpose), and each other.
    let same_as_output = |p: &std::path::Path| {
        let id = |p: &std::path::Path| p.canonicalize().ok();
        id(p).is_some() && id(p) == id(&c.output)
    };
    let rig_input = c.input.rig.iter().filter(|r| !same_as_output(r));
    let files = files([&c.input.input], rig_input);
    let mut outputs = Outputs::new(&files);
    outputs.claim(&c.output, "TOML")?;
    if let Some(report) = &c.report {
        outputs.claim(report, "JSON")?;
    }
    let start = load_rig(c.input.rig.as_deref(), cancel)?;
    let source = pantilt::Source::open_for(&c.input.input, &input_options(&c.input.read), &start)?;
    let bar = progress::bar(&c.input.input, c.quiet);
    let opts = CalibrateOptions {
        fit: c.fit.clone().unwrap_or_else(|| Term::ALL.to_vec()),
        threshold: c.threshold,
        cancel: cancel.clone(),
        reading: bar.as_ref().map(|(_, report)| report.clone()),
        progress: bar.as_ref().map(|(bar, _)| progress::rounds(bar)),
    };
    let t = Instant::now();
    let result = pantilt::calibrate_source(source, &start, &opts);
    if let Some((bar, _)) = bar {
        bar.finish_and_clear();
    }
    let context = || format!("calibrating from '{}'", c.input.input.display());
    let (cal, read) = match (result, &c.report) {
        (Ok(done), _) => done,
        (Err(pantilt::Error::Calibration(refusal)), Some(report)) => {
            // A refusal's report: what failed, its figures and what was asked, for the owner
            // or a program to read; no rig file.
            let json = serde_json::json!({
                "refused": refusal.to_string(),
                "why": refusal,
                "fit": opts.fit.iter().map(|t| t.key()).collect::<Vec<_>>(),
                "start": start.to_toml(),
            });
            outputs.put(report, serde_json::to_string_pretty(&json)?.into_bytes())?;
            outputs.commit()?;
            if !c.quiet {
                eprintln!(
                    "pantilt: wrote the refusal and its figures to '{}'",
                    report.display()
                );
            }
            return Err(pantilt::Error::Calibration(refusal)).with_context(context);
        }
        (Err(e), _) => return Err(e).with_context(context),
    };
    let seconds = t.elapsed().as_secs_f64();
    outputs.put(&c.output, cal.rig_file(&start).into_bytes())?;
    if let Some(report) = &c.report {
        let json = serde_json::to_string_pretty(&report_json(&cal, &start))?;
        outputs.put(report, json.into_bytes())?;
    }
    cancel.check()?;
    outputs.commit()?;
    // A term asked for and kept is said even with -q (the summary says it otherwise): the rig
    // file holds its start value.
    for t in cal.kept.iter().filter(|_| c.quiet) {
        eprintln!(
            "pantilt: warning: {} not fitted, kept at {} {}: {}",
            t.term.key(),
            t.value,
            t.term.unit(&start),
            t.why
        );
    }
    if !c.quiet {
        summary::input(c.input.read.bad_lines(), &read);
        eprint!("{}", cal.summary(&start));
        eprintln!("pantilt: calibrated in {seconds:.2} s");
        eprintln!("pantilt: wrote the fitted rig to '{}'", c.output.display());
        if let Some(report) = &c.report {
            eprintln!("pantilt: wrote the report to '{}'", report.display());
        }
    }
    Ok(())
}

/// The JSON report: each fitted term as `{"value": v, "sigma": s}` under its key.
fn report_json(cal: &Calibration, start: &Rig) -> serde_json::Value {
    let mut terms = serde_json::Map::new();
    for t in &cal.terms {
        terms.insert(
            t.term.key().into(),
            serde_json::json!({
                "value": t.value,
                "sigma": t.sigma,
                "start": t.start,
                "unit": t.term.unit(start),
            }),
        );
    }
    let mut report = serde_json::json!({
        "kept": cal
            .kept
            .iter()
            .map(|t| serde_json::json!({
                "term": t.term.key(),
                "value": t.value,
                "sigma": t.sigma,
                "unit": t.term.unit(start),
                "why": t.why,
            }))
            .collect::<Vec<_>>(),
        "rms_before": cal.rms_before,
        "rms_after": cal.rms_after,
        "noise": cal.noise,
        "planes": cal.planes,
        "points": cal.points,
        "samples": cal.samples,
        "left_out": cal.left_out,
        "not_observable": cal
            .not_observable
            .iter()
            .map(|(keys, why)| serde_json::json!({"terms": keys, "why": why}))
            .collect::<Vec<_>>(),
    });
    report.as_object_mut().unwrap().extend(terms);
    report
}
