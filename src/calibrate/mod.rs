//! Self-calibration of a rig from one scan of an ordinary room: the terms a ruler cannot
//! reach — the tilt bracket's `tx` and `ty`, the tilt servo's true zero and the rangefinder's
//! bias — fitted by making the room's planes (walls, floor, ceiling, table tops, boxes) as
//! flat as they are.
//!
//! The planes are found in the cloud the start rig gives (sequential RANSAC from local
//! samples, with a threshold wide enough for start offsets of several centimetres and a few
//! degrees), then the terms are fitted by Gauss–Newton on the point-to-plane distances, each
//! plane's three parameters eliminated as nuisance (a Schur complement), with Tukey's
//! biweight so that clutter and mixed-pixel returns at edges do not pull the fit; the planes
//! are found again in the improved cloud with a narrower threshold, twice. The points of each
//! iteration are the CPU transform kernel's, from the samples, with the iteration's rig.
//!
//! What a static scan cannot tell (the design notes, section 7): the pan translation `p`, the
//! tilt bracket's `tz` and `pan_offset` move or turn the whole cloud rigidly, and the scales
//! keep planes planar; those are kept from the start rig. The sigmas come from the fit's
//! covariance; a term the planes leave poorly conditioned is refused, not guessed.

mod fit;

use std::str::FromStr;

use crate::cancel::Cancel;
use crate::error::Result;
use crate::io::source::Source;
use crate::kernel::KernelParams;
use crate::piles::{Pile, PileCounter};
use crate::rig::Rig;
use crate::sample::{Sample, Sweep, SweepTracker};
use crate::stream::{collect_swept, Chunks, InputSummary, DEFAULT_CHUNK};

/// A term the calibration can fit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
pub enum Term {
    /// `tilt_translation[0]`, metres.
    TiltX,
    /// `tilt_translation[1]`, metres.
    TiltY,
    /// `tilt_offset`, in the rig's angle unit.
    TiltOffset,
    /// `distance_offset`, metres.
    DistanceOffset,
    /// `pan_backlash`, in the rig's angle unit: seen where the scan sweeps pan both ways.
    PanBacklash,
    /// `tilt_backlash`, in the rig's angle unit: seen where the scan sweeps tilt both ways.
    TiltBacklash,
}

impl Term {
    /// The terms a static scan can fit, the default set (a servo's backlash only where the
    /// scan sweeps its axis both ways: [`KeptTerm`] says when it does not).
    pub const ALL: [Term; 6] = [
        Term::TiltX,
        Term::TiltY,
        Term::TiltOffset,
        Term::DistanceOffset,
        Term::PanBacklash,
        Term::TiltBacklash,
    ];

    /// The names [`Term::from_str`] takes (and `--fit` lists).
    pub const NAMES: [&'static str; 6] = [
        "tx",
        "ty",
        "tilt_offset",
        "distance_offset",
        "pan_backlash",
        "tilt_backlash",
    ];

    /// Its short name.
    pub fn name(self) -> &'static str {
        Term::NAMES[self as usize]
    }

    /// Its key in a calibration report.
    pub fn key(self) -> &'static str {
        match self {
            Term::TiltX => "tilt_translation_x",
            Term::TiltY => "tilt_translation_y",
            Term::TiltOffset => "tilt_offset",
            Term::DistanceOffset => "distance_offset",
            Term::PanBacklash => "pan_backlash",
            Term::TiltBacklash => "tilt_backlash",
        }
    }

    /// The servo axis whose backlash it is (0 pan, 1 tilt), for the backlash terms.
    pub(crate) fn backlash_axis(self) -> Option<usize> {
        match self {
            Term::PanBacklash => Some(0),
            Term::TiltBacklash => Some(1),
            _ => None,
        }
    }

    /// Its value in `rig`, in the rig file's units.
    pub fn get(self, rig: &Rig) -> f64 {
        match self {
            Term::TiltX => rig.tilt_translation[0],
            Term::TiltY => rig.tilt_translation[1],
            Term::TiltOffset => rig.tilt_offset,
            Term::DistanceOffset => rig.distance_offset,
            Term::PanBacklash => rig.pan_backlash,
            Term::TiltBacklash => rig.tilt_backlash,
        }
    }

    pub(crate) fn set(self, rig: &mut Rig, v: f64) {
        match self {
            Term::TiltX => rig.tilt_translation[0] = v,
            Term::TiltY => rig.tilt_translation[1] = v,
            Term::TiltOffset => rig.tilt_offset = v,
            Term::DistanceOffset => rig.distance_offset = v,
            Term::PanBacklash => rig.pan_backlash = v,
            Term::TiltBacklash => rig.tilt_backlash = v,
        }
    }

    /// Its unit in `rig`'s file: metres, or the rig's angle unit.
    pub fn unit(self, rig: &Rig) -> &'static str {
        match self {
            Term::TiltOffset | Term::PanBacklash | Term::TiltBacklash => rig.angle_unit().name(),
            Term::TiltX | Term::TiltY | Term::DistanceOffset => "m",
        }
    }

    /// The largest magnitude a fitted value may have, metres, for the terms that are lengths:
    /// no pan/tilt bracket or range bias is half a metre. Beyond it the fit converged on the
    /// wrong surfaces.
    pub(crate) fn bracket(self) -> Option<f64> {
        match self {
            Term::TiltX | Term::TiltY | Term::DistanceOffset => Some(0.5),
            Term::TiltOffset | Term::PanBacklash | Term::TiltBacklash => None,
        }
    }

    /// The largest sigma of a term the calibration fits rather than keeps from the start rig
    /// (1 cm for a length; 0.5° for the tilt's zero, 0.25° for a backlash, a sixth of a hobby
    /// servo's), in the rig's units: beyond it the scan cannot tell the term from the noise.
    pub(crate) fn limit(self, rig: &Rig) -> f64 {
        let deg = |v: f64| v.to_radians() / rig.angle_unit().to_rad();
        match self {
            Term::TiltOffset => deg(0.5),
            Term::PanBacklash | Term::TiltBacklash => deg(0.25),
            Term::TiltX | Term::TiltY | Term::DistanceOffset => 0.01,
        }
    }
}

impl FromStr for Term {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Term, String> {
        match s.trim() {
            "tx" | "tilt_translation_x" => Ok(Term::TiltX),
            "ty" | "tilt_translation_y" => Ok(Term::TiltY),
            "tilt_offset" => Ok(Term::TiltOffset),
            "distance_offset" => Ok(Term::DistanceOffset),
            "pan_backlash" => Ok(Term::PanBacklash),
            "tilt_backlash" => Ok(Term::TiltBacklash),
            other => Err(format!(
                "'{other}' is not a term a static scan can fit ({}; the others are not \
                 observable from a static scan)",
                Term::NAMES.join(", ")
            )),
        }
    }
}

/// Told how far a calibration is: (rounds done, rounds), after each round of plane search
/// and fit.
pub type FitProgress = std::sync::Arc<dyn Fn(usize, usize) + Send + Sync>;

/// How to calibrate.
#[derive(Clone)]
pub struct CalibrateOptions {
    /// The terms to fit (by default all six), each once. A backlash term the scan cannot
    /// show, or a term whose sigma would be beyond what is trusted, is kept at its start
    /// value and said so ([`Calibration::kept`]).
    pub fit: Vec<Term>,
    /// The first plane search's inlier distance, metres: wide enough for the start rig's
    /// errors (several centimetres of bending at room distances).
    pub threshold: f64,
    /// Stops the run.
    pub cancel: Cancel,
    /// Told after each round of the fit.
    pub progress: Option<FitProgress>,
    /// Told while the scan is read ([`calibrate_source`]).
    pub reading: Option<crate::ProgressFn>,
}

impl std::fmt::Debug for CalibrateOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CalibrateOptions")
            .field("fit", &self.fit)
            .field("threshold", &self.threshold)
            .finish_non_exhaustive()
    }
}

impl Default for CalibrateOptions {
    fn default() -> Self {
        CalibrateOptions {
            fit: Term::ALL.to_vec(),
            threshold: 0.08,
            cancel: Cancel::default(),
            progress: None,
            reading: None,
        }
    }
}

/// A fitted term.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FittedTerm {
    /// Which.
    pub term: Term,
    /// Its value in the start rig.
    pub start: f64,
    /// The fitted value, in the rig file's units.
    pub value: f64,
    /// Its one-sigma uncertainty, from the fit's covariance.
    pub sigma: f64,
}

/// A term asked for and kept at its start value, and why.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct KeptTerm {
    /// Which.
    pub term: Term,
    /// Its value, the start rig's.
    pub value: f64,
    /// The sigma the fit would have given it, where it was tried.
    pub sigma: Option<f64>,
    /// Why, in words.
    pub why: String,
}

/// A plane the fit used.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PlaneFit {
    /// Unit normal, in the scanner's frame.
    pub normal: [f64; 3],
    /// `normal · x + offset = 0`.
    pub offset: f64,
    /// Points on it that the fit weighed.
    pub points: usize,
    /// Their RMS distance from it with the fitted rig, metres.
    pub rms: f64,
}

/// Terms a static scan cannot fix, and why.
pub(crate) const NOT_OBSERVABLE: [(&str, &str); 4] = [
    (
        "pan_translation, tilt_translation[2] (tz)",
        "they move the whole cloud rigidly (only tz + pz shifts z), which keeps every plane flat",
    ),
    ("pan_offset", "it turns the whole cloud about z"),
    (
        "a range scale",
        "it scales the cloud about the scanner, which keeps planes planar (to first order)",
    ),
    (
        "pan_scale, tilt_scale",
        "not fitted: a scale bends a wall seen across its sweep, but at a hobby rig's noise its \
         fit is biased (docs/calibration.md)",
    ),
];

/// What a calibration found.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Calibration {
    /// The start rig with the fitted values.
    pub rig: Rig,
    /// The fitted terms.
    pub terms: Vec<FittedTerm>,
    /// The terms asked for and kept from the start rig: a backlash the scan cannot show, a
    /// term the planes leave beyond the sigma trusted.
    pub kept: Vec<KeptTerm>,
    /// RMS point-to-plane distance of the points used, with the start rig's cloud, metres.
    pub rms_before: f64,
    /// The same with the fitted rig's cloud.
    pub rms_after: f64,
    /// The robust estimate of the range noise (1.4826 × the median absolute residual).
    pub noise: f64,
    /// The planes.
    pub planes: Vec<PlaneFit>,
    /// Points the fit used (on a plane, weighed).
    pub points: usize,
    /// Valid samples the fit took (those of [`Calibration::left_out`] aside).
    pub samples: usize,
    /// Raw distances left out of the fit: valid by the rig, yet held by far more samples than
    /// any surface gives one range (a sensor's floor or sentinel that the rig's `sensor` key
    /// does not name), with their counts.
    pub left_out: Vec<Pile>,
    /// Terms kept from the start rig, and why.
    pub not_observable: Vec<(&'static str, &'static str)>,
}

impl Calibration {
    /// The report in words: each term, the residuals, the planes, what was not fitted.
    pub fn summary(&self, start: &Rig) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "pantilt: {} planes, {} of {} points used; RMS point-to-plane {:.2} mm before, \
             {:.2} mm after (noise {:.2} mm)",
            self.planes.len(),
            self.points,
            self.samples,
            self.rms_before * 1e3,
            self.rms_after * 1e3,
            self.noise * 1e3
        );
        for t in &self.terms {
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
        for t in &self.kept {
            let _ = writeln!(
                s,
                "  {:<20} {:>12.6} {} kept from the start rig: {}",
                t.term.key(),
                t.value,
                t.term.unit(start),
                t.why
            );
        }
        for p in &self.left_out {
            let _ = writeln!(
                s,
                "  left out of the fit: raw distance {} ({:.4} m) in {} samples ({:.1} % of the \
                 valid ones), no surface's range: a sensor's floor or sentinel? (`sensor` or \
                 `min_range`/`max_range` in the rig file makes it invalid)",
                p.raw,
                p.distance,
                p.samples,
                100.0 * p.share
            );
        }
        let _ = writeln!(
            s,
            "  not observable from a static scan, kept from the start rig:"
        );
        for (keys, why) in &self.not_observable {
            let _ = writeln!(s, "    {keys}: {why}");
        }
        s
    }

    /// The fitted rig as a rig file: the start rig with the fitted values, and the report's
    /// figures as comments.
    pub fn rig_file(&self, start: &Rig) -> String {
        use std::fmt::Write as _;
        let mut s = String::from("# Fitted by `pantilt calibrate`.\n");
        for line in self.summary(start).lines() {
            let line = line.trim_start_matches("pantilt: ");
            let _ = writeln!(s, "# {line}");
        }
        s += &self.rig.to_toml();
        s
    }
}

/// Why a calibration refuses. It serializes as its figures under `"refusal"`, the variant's
/// name in snake case (what `--report` writes of a refusal).
#[derive(Debug, Clone, PartialEq, thiserror::Error, serde::Serialize)]
#[serde(tag = "refusal", rename_all = "snake_case")]
#[non_exhaustive]
pub enum CalibrationError {
    /// Too few valid samples to find planes in.
    #[error("the scan has {valid} valid samples: at least {need} are needed to find a plane")]
    TooFewSamples {
        /// Valid samples.
        valid: usize,
        /// The least number.
        need: usize,
    },
    /// Too few planes: the scene is not a room of flat surfaces.
    #[error(
        "found {found} plane(s) of at least {min_points} points in the scan: at least {need} \
         is needed (walls, floor, ceiling, table tops; three or more fix every term): scan a \
         room, not an open space or clutter"
    )]
    TooFewPlanes {
        /// Planes found.
        found: usize,
        /// The least number.
        need: usize,
        /// Points a plane needs.
        min_points: usize,
    },
    /// The planes found do not fit as planes.
    #[error(
        "the points lie {:.1} mm from their planes after the fit (RMS), more than {:.1} mm \
         where neighbouring samples agree to {:.1} mm: the surfaces are not flat enough to \
         calibrate against, or the terms left out bend them (fit them too)",
        rms * 1e3, limit * 1e3, local * 1e3
    )]
    PoorFit {
        /// RMS distance, metres.
        rms: f64,
        /// The range noise neighbouring samples show, metres.
        local: f64,
        /// The most that is accepted, metres.
        limit: f64,
    },
    /// A fitted rig no sensor has.
    #[error(
        "the fit is not plausible: {why} ({terms}): it bent the scan onto the wrong \
             surfaces; fix that term at a value you trust, fit the backlash too, or limit the \
             range"
    )]
    Implausible {
        /// What is implausible, with its figures.
        why: String,
        /// The fitted terms and their sigmas.
        terms: String,
    },
    /// A fit whose gain does not bear out its sigmas.
    #[error(
        "the fit moved its terms {sigmas:.1} sigmas from the start rig, which would lower \
         the squared residuals by {explained:.0} noise variances, but they fell by {gain:.0} \
         (the points' RMS from their planes {:.2} → {:.2} mm): the terms took up an error they do not model (a term \
         left out or fixed wrong, a backlash); fit more terms, or none of these",
        before * 1e3, after * 1e3
    )]
    NoGain {
        /// The move from the start, in sigmas (Mahalanobis).
        sigmas: f64,
        /// RMS distance from the planes with the start rig, metres.
        before: f64,
        /// RMS distance with the fitted rig, metres.
        after: f64,
        /// The fall in squared distances, in noise variances.
        gain: f64,
        /// The fall the sigmas explain.
        explained: f64,
    },
    /// A fit that left the points farther from their planes than the start rig did.
    #[error(
        "the fit moved its terms {sigmas:.1} sigmas from the start rig and left the points \
         farther from their planes (RMS {:.2} → {:.2} mm): the terms took up an error they do \
         not model (a term left out or fixed wrong, a backlash); fit more terms, or none of \
         these", before * 1e3, after * 1e3
    )]
    Farther {
        /// The move from the start, in sigmas (Mahalanobis).
        sigmas: f64,
        /// RMS distance from the planes with the start rig, metres.
        before: f64,
        /// RMS distance with the fitted rig, metres.
        after: f64,
    },
    /// A term the planes cannot pin down.
    #[error(
        "{key} is poorly conditioned: sigma {sigma:.3e} {unit} (at most {limit:.1e} is \
         trusted) from {planes} planes{why}"
    )]
    PoorlyConditioned {
        /// The term's report key.
        key: &'static str,
        /// Its sigma.
        sigma: f64,
        /// The sigma trusted.
        limit: f64,
        /// Its unit.
        unit: &'static str,
        /// Planes used.
        planes: usize,
        /// What the planes lack.
        why: String,
    },
    /// Nothing to fit.
    #[error("no term to fit")]
    NothingToFit,
    /// Every term asked for was kept: the scan shows none of them.
    #[error("no term could be fitted: {why}")]
    NoTermFitted {
        /// Each term and why, in words.
        why: String,
    },
    /// A fit that did not converge: the start rig too far off, or the terms not fitted.
    #[error("the fit did not converge: {why} ({used} of {samples} samples on planes): {next}")]
    NotConverged {
        /// What shows it, with its figures.
        why: String,
        /// Samples the fit weighed.
        used: usize,
        /// Valid samples.
        samples: usize,
        /// What to try next, as the figures suggest.
        next: String,
    },
    /// A term asked for twice.
    #[error("the term {name} is asked for twice")]
    TermTwice {
        /// The term's short name.
        name: &'static str,
    },
}

/// [`calibrate`] with the samples `source` yields (held in memory: the fit goes over them
/// many times; the bytes a valid sample takes at the fit's peak are in docs/calibration.md).
pub fn calibrate_source(
    source: Source,
    start: &Rig,
    opts: &CalibrateOptions,
) -> Result<(Calibration, InputSummary)> {
    check(opts)?;
    // Every sample moves the servos, the invalid ones too: their sweeps are known before
    // those are dropped.
    let mut chunks = Chunks::new(source.with_sweeps(), DEFAULT_CHUNK, &opts.cancel);
    let (start, _) = chunks.rig_for(start)?;
    let (mut samples, sweeps, summary) = collect_swept(&mut chunks, opts.reading.as_ref(), None)?;
    let mut sweeps = sweeps.unwrap_or_else(|| SweepTracker::of(&samples));
    let limits = KernelParams::new(&start).limits;
    // Drop the invalid samples and their sweeps, in place.
    let mut kept = 0;
    for i in 0..samples.len() {
        if limits.code(&samples[i]) == 0 {
            samples[kept] = samples[i];
            sweeps[kept] = sweeps[i];
            kept += 1;
        }
    }
    samples.truncate(kept);
    sweeps.truncate(kept);
    samples.shrink_to_fit();
    sweeps.shrink_to_fit();
    Ok((calibrate_valid(samples, sweeps, &start, opts)?, summary))
}

/// Calibrates `start` from `samples` (raw, in `start`'s units, in the order they were taken:
/// the servos' sweeps follow from it), fitting `opts.fit`.
pub fn calibrate(samples: &[Sample], start: &Rig, opts: &CalibrateOptions) -> Result<Calibration> {
    check(opts)?;
    let limits = KernelParams::new(start).limits;
    let (valid, sweeps): (Vec<Sample>, Vec<Sweep>) = samples
        .iter()
        .zip(SweepTracker::of(samples))
        .filter(|(s, _)| limits.code(s) == 0)
        .map(|(s, w)| (*s, w))
        .unzip();
    calibrate_valid(valid, sweeps, start, opts)
}

/// What is refused before any work: nothing to fit, a term twice.
fn check(opts: &CalibrateOptions) -> Result<()> {
    if opts.fit.is_empty() {
        return Err(CalibrationError::NothingToFit.into());
    }
    if let Some(t) = opts
        .fit
        .iter()
        .enumerate()
        .find_map(|(i, t)| opts.fit[..i].contains(t).then_some(t))
    {
        return Err(CalibrationError::TermTwice { name: t.name() }.into());
    }
    Ok(())
}

/// Calibrates from the valid samples alone and their sweeps, which the fit takes.
fn calibrate_valid(
    valid: Vec<Sample>,
    sweeps: Vec<Sweep>,
    start: &Rig,
    opts: &CalibrateOptions,
) -> Result<Calibration> {
    let seen = crate::pattern::both_ways(&sweeps);
    let (valid, sweeps, left_out) = without_piles(valid, sweeps, start);
    // One plane of the least size a plane may have: below it nothing can be fitted.
    let need = crate::geom::planes::MIN_PLANE_POINTS;
    if valid.len() < need {
        return Err(CalibrationError::TooFewSamples {
            valid: valid.len(),
            need,
        }
        .into());
    }
    let mut terms = Vec::new();
    let mut kept = Vec::new();
    for &t in &opts.fit {
        match t.backlash_axis() {
            Some(axis) if !seen[axis] => kept.push(KeptTerm {
                term: t,
                value: t.get(start),
                sigma: None,
                why: format!(
                    "it cannot be seen: the scan sweeps {} one way only, and a one-way \
                     scan's backlash is a constant part of the angle's zero",
                    ["pan", "tilt"][axis]
                ),
            }),
            _ => terms.push(t),
        }
    }
    let mut cal = fit::run(valid, sweeps, start, &terms, kept, seen, opts)?;
    cal.left_out = left_out;
    Ok(cal)
}

/// The samples without those of the piles among their raw distances (see [`crate::Pile`]),
/// and the piles: a TFMini's 30 cm floor held a quarter of a real room's samples, on a
/// sphere about the scanner that planes fitted through it would take for a surface. Their
/// sweeps were known before (the servos moved all the same).
fn without_piles(
    mut valid: Vec<Sample>,
    mut sweeps: Vec<Sweep>,
    rig: &Rig,
) -> (Vec<Sample>, Vec<Sweep>, Vec<Pile>) {
    let mut counter = PileCounter::new();
    let (mut least, mut greatest) = (f64::INFINITY, f64::NEG_INFINITY);
    for s in &valid {
        counter.add(s.distance);
        let d = rig.distance_m(s.distance as f64);
        (least, greatest) = (least.min(d), greatest.max(d));
    }
    let piles = counter.finish(rig, least, greatest);
    if piles.is_empty() {
        return (valid, sweeps, piles);
    }
    let mut kept = 0;
    for i in 0..valid.len() {
        if !piles.iter().any(|p| p.raw == valid[i].distance) {
            valid[kept] = valid[i];
            sweeps[kept] = sweeps[i];
            kept += 1;
        }
    }
    valid.truncate(kept);
    sweeps.truncate(kept);
    (valid, sweeps, piles)
}
