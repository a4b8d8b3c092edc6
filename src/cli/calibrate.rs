//! `pantilt calibrate`: the rig's unknown offsets from one scan of a room, as a rig file.

use std::fmt::Write as _;
use std::time::Instant;

use anyhow::{Context, Result};
use pantilt::io::atomic::write_whole;
use pantilt::{CalibrateOptions, Calibration, Cancel, Rig, Term};

use super::args::Calibrate;
use super::convert::{input_options, load_rig};

pub fn run(c: Calibrate, cancel: &Cancel) -> Result<()> {
    let start = load_rig(c.input.rig.as_deref())?;
    let source = pantilt::open_source(&c.input.input, &input_options(&c.input.read))?;
    let opts = CalibrateOptions {
        fit: c.fit.clone().unwrap_or_else(|| Term::ALL.to_vec()),
        threshold: c.threshold,
        cancel: cancel.clone(),
    };
    let t = Instant::now();
    let cal = pantilt::calibrate_source(source, &start, &opts)
        .with_context(|| format!("calibrating from '{}'", c.input.input.display()))?;
    let seconds = t.elapsed().as_secs_f64();
    let summary = summary(&cal, &start);
    eprint!("{summary}");
    eprintln!("pantilt: calibrated in {seconds:.2} s");
    let toml = fitted_toml(&cal, &summary)?;
    write_whole(&c.output, toml.as_bytes())?;
    eprintln!("pantilt: wrote the fitted rig to '{}'", c.output.display());
    if let Some(report) = &c.report {
        let json = serde_json::to_string_pretty(&report_json(&cal, &start))?;
        write_whole(report, json.as_bytes())?;
        eprintln!("pantilt: wrote the report to '{}'", report.display());
    }
    Ok(())
}

/// The report in words: each term, the residuals, the planes, what was not fitted.
pub fn summary(cal: &Calibration, start: &Rig) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "pantilt: {} planes, {} of {} points used; RMS point-to-plane {:.2} mm before, {:.2} mm \
         after (noise {:.2} mm)",
        cal.planes.len(),
        cal.points,
        cal.samples,
        cal.rms_before * 1e3,
        cal.rms_after * 1e3,
        cal.noise * 1e3
    );
    for t in &cal.terms {
        let unit = t.term.unit(start);
        let _ = writeln!(
            s,
            "  {:<20} {:>12.6} {unit} ± {:.6} (1 sigma; start {})",
            t.term.key(),
            t.value,
            t.sigma,
            t.start
        );
    }
    let _ = writeln!(
        s,
        "  not observable from a static scan, kept from the start rig:"
    );
    for (keys, why) in &cal.not_observable {
        let _ = writeln!(s, "    {keys}: {why}");
    }
    s
}

/// The start rig with the fitted values, and the report's figures as comments.
fn fitted_toml(cal: &Calibration, summary: &str) -> Result<String> {
    let mut s = String::from("# Fitted by `pantilt calibrate`.\n");
    for line in summary.lines() {
        let line = line.trim_start_matches("pantilt: ");
        let _ = writeln!(s, "# {line}");
    }
    s += &toml::to_string(&cal.rig).context("writing the fitted rig")?;
    Ok(s)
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
        "rms_before": cal.rms_before,
        "rms_after": cal.rms_after,
        "noise": cal.noise,
        "planes": cal.planes,
        "points": cal.points,
        "samples": cal.samples,
        "not_observable": cal
            .not_observable
            .iter()
            .map(|(keys, why)| serde_json::json!({"terms": keys, "why": why}))
            .collect::<Vec<_>>(),
    });
    report.as_object_mut().unwrap().extend(terms);
    report
}
