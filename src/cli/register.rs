//! `pantilt register`: the poses of several stations of one site, as a site file.

use std::io::IsTerminal;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use pantilt::{Cancel, Outputs, RegisterOptions, Registration, Site, Station};

use super::args::Register;
use super::inputs::{files, input_options, load_rigs, rig_paths, site};

/// The plan's longer side, pixels.
const PREVIEW_SIZE: u32 = 1024;

pub fn run(r: Register, cancel: &Cancel) -> Result<()> {
    let added = site(r.add.as_ref(), cancel)?;
    let known = added.stations;
    // Every file the run reads, which no output may be.
    let reads: Vec<std::path::PathBuf> = r.rig.iter().chain(&added.reads).cloned().collect();
    let scans: Vec<std::path::PathBuf> = known
        .iter()
        .map(|s| s.path.clone())
        .chain(r.inputs.iter().cloned())
        .collect();
    let files = files(&scans, &reads);
    let mut outputs = Outputs::new(&files);
    outputs.claim(&r.output, "TOML")?;
    if let Some(report) = &r.report {
        outputs.claim(report, "JSON")?;
    }
    if let Some(preview) = &r.preview {
        pantilt::DepthFormat::check_preview(preview)?;
        outputs.claim(preview, "PNG")?;
    }
    let input = input_options(&r.read);
    // The rig files once: the stations' rigs are loaded from them, and the site file names
    // them.
    let paths = rig_paths(&r.rig, r.inputs.len())?;
    let stations: Vec<Station> = r
        .inputs
        .iter()
        .zip(load_rigs(&paths, cancel)?)
        .map(|(path, rig)| Station {
            path: path.clone(),
            rig,
            input: None,
        })
        .collect();
    let bar = (!r.quiet && std::io::stderr().is_terminal()).then(|| {
        ProgressBar::new(1).with_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} steps ({elapsed}, {eta} left)")
                .unwrap(),
        )
    });
    let moved = bar.clone();
    let opts = RegisterOptions {
        dof: r.dof,
        input: input.clone(),
        cancel: cancel.clone(),
        progress: moved.map(|b| {
            Arc::new(move |done: usize, of: usize| {
                b.set_length(of as u64);
                b.set_position(done as u64);
            }) as pantilt::RegisterProgress
        }),
        ..RegisterOptions::default()
    };
    let t = Instant::now();
    let result = pantilt::register_adding(&known, &stations, &opts);
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    let names: Vec<String> = scans.iter().map(|p| format!("'{}'", p.display())).collect();
    let reg = result.with_context(|| format!("registering {}", names.join(", ")))?;
    let seconds = t.elapsed().as_secs_f64();
    let new: Vec<_> = r
        .inputs
        .iter()
        .zip(paths)
        .map(|(p, rig)| (p.clone(), rig, input.clone()))
        .collect();
    let site = Site::adding(added.site.as_ref(), &new, &reg)?;
    outputs.put(&r.output, site.to_toml(&r.output)?.into_bytes())?;
    if let Some(report) = &r.report {
        let json = serde_json::to_string_pretty(&report_json(&reg, &scans))?;
        outputs.put(report, json.into_bytes())?;
    }
    if let Some(preview) = &r.preview {
        let png = reg
            .preview_png(PREVIEW_SIZE)
            .map_err(|e| pantilt::Error::Write {
                path: preview.clone(),
                source: e,
            })?;
        outputs.put(preview, png)?;
    }
    cancel.check()?;
    outputs.commit()?;
    if !r.quiet {
        eprintln!(
            "pantilt: registered {} stations in {seconds:.2} s ({} degrees of freedom; noise \
             {:.1} mm), wrote '{}'",
            reg.stations.len(),
            reg.dof.count(),
            reg.noise * 1e3,
            r.output.display()
        );
        eprint!("{}", summary(&reg, &scans));
    }
    Ok(())
}

/// One line a station: pose ± sigma, rms, overlap.
fn summary(reg: &Registration, scans: &[std::path::PathBuf]) -> String {
    let mut out = String::new();
    for (k, (s, scan)) in reg.stations.iter().zip(scans).enumerate() {
        let (p, g) = (&s.pose, &s.sigma);
        out += &format!(
            "  {k} '{}': position ({:.4}, {:.4}, {:.4}) ± ({:.4}, {:.4}, {:.4}) m, yaw {:.3} ± \
             {:.3}°, pitch {:.3} ± {:.3}°, roll {:.3} ± {:.3}°; rms {:.1} mm, overlap {:.0}%\n",
            scan.display(),
            p.position[0],
            p.position[1],
            p.position[2],
            g.position[0],
            g.position[1],
            g.position[2],
            p.yaw,
            g.yaw,
            p.pitch,
            g.pitch,
            p.roll,
            g.roll,
            s.rms * 1e3,
            s.overlap * 100.0
        );
    }
    out
}

fn report_json(reg: &Registration, scans: &[std::path::PathBuf]) -> serde_json::Value {
    let stations: Vec<serde_json::Value> = reg
        .stations
        .iter()
        .zip(scans)
        .map(|(s, scan)| {
            serde_json::json!({
                "scan": scan.display().to_string(),
                "pose": {
                    "position": s.pose.position,
                    "yaw": s.pose.yaw,
                    "pitch": s.pose.pitch,
                    "roll": s.pose.roll,
                },
                "sigma": {
                    "position": s.sigma.position,
                    "yaw": s.sigma.yaw,
                    "pitch": s.sigma.pitch,
                    "roll": s.sigma.roll,
                },
                "weakest": s.weakest,
                "rms": s.rms,
                "overlap": s.overlap,
                "points": s.points,
            })
        })
        .collect();
    serde_json::json!({
        "stations": stations,
        "noise": reg.noise,
        "dof": reg.dof.count(),
    })
}
