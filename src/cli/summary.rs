//! What every command says besides its result: the units it read with, the bad lines it
//! skipped, the rows the filters left out.

use pantilt::{BadLine, BadLines, InputSummary, ReadReport, UnitSource, UnitsUsed};

/// The units read with, where they came from the header or were assumed (a unit the rig
/// sets says nothing).
pub fn units(units: &[UnitsUsed]) {
    for u in units {
        if let (d, UnitSource::Header(column)) = &u.distance {
            eprintln!(
                "pantilt: distances in {}, as the header's '{column}' says",
                d.name()
            );
        }
        if let (a, UnitSource::Header(column)) = &u.angle {
            eprintln!(
                "pantilt: angles in {}, as the header's '{column}' says",
                a.name()
            );
        }
    }
    // Degrees are what servos speak; metres for a rangefinder that prints centimetres make a
    // cloud a hundred times too large: said whenever the distance's unit was assumed.
    let distance_assumed = |u: &&UnitsUsed| u.distance.1 == UnitSource::Assumed;
    let assumed: Vec<String> = units
        .iter()
        .filter(distance_assumed)
        .map(|u| format!("'{}'", u.path.display()))
        .collect();
    if let Some(u) = units.iter().find(distance_assumed) {
        let mut what = Vec::new();
        if u.distance.1 == UnitSource::Assumed {
            what.push("distances in metres (distance_unit)");
        }
        if u.angle.1 == UnitSource::Assumed {
            what.push("angles in degrees (angle_unit)");
        }
        eprintln!(
            "pantilt: {} assumed for {}: neither a rig file nor the header names them (set \
             them in the rig file, or name them in the header: `distance (cm)`)",
            what.join(" and "),
            assumed.join(", ")
        );
    }
}

/// The bad lines skipped: with `warn`, each of the first ones and how many more; with `skip`,
/// how many.
pub fn bad_lines(policy: BadLines, total: u64, examples: &[BadLine]) {
    match policy {
        BadLines::Warn => {
            for b in examples {
                eprintln!("pantilt: warning: skipped a bad line: {b}");
            }
            let more = total - examples.len() as u64;
            if more > 0 {
                eprintln!("pantilt: warning: ... and {more} more bad lines");
            }
        }
        BadLines::Skip if total > 0 => {
            eprintln!("pantilt: skipped {total} bad line{}", plural(total));
        }
        _ => {}
    }
}

/// What a job that reads (a render, a range image, a calibration) says of its input.
pub fn input(policy: BadLines, s: &InputSummary) {
    if let Some(u) = &s.units {
        units(std::slice::from_ref(u));
    }
    report(policy, &s.report);
}

/// Bad lines, banners, repeated headers and rows left out.
pub fn report(policy: BadLines, r: &ReadReport) {
    bad_lines(policy, r.bad_lines, &r.bad_line_examples);
    if r.unselected > 0 {
        eprintln!(
            "pantilt: {} row{} left out by --where",
            r.unselected,
            plural(r.unselected)
        );
    }
}

/// Why a run found nothing to write: the rows `--where` left out, the bad lines, the
/// invalid samples.
pub fn why_empty(read: u64, unselected: u64, bad_lines: u64) -> String {
    if read > 0 {
        return "every sample was dropped as invalid".into();
    }
    let mut why = String::from("the input holds no sample");
    if unselected > 0 {
        why += &format!(
            " that --where keeps ({unselected} row{} left out)",
            plural(unselected)
        );
    }
    if bad_lines > 0 {
        why += &format!("; {bad_lines} bad line{} skipped", plural(bad_lines));
    }
    why
}

pub fn plural(n: u64) -> &'static str {
    if n == 1 {
        ""
    } else {
        "s"
    }
}
