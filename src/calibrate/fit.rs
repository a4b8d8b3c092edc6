//! The fit: Gauss–Newton on each point's range error from its plane, the planes eliminated by a
//! Schur complement, with robust weights, and the covariance of the terms.
//!
//! Memory: per valid sample the fit holds the sample (12 bytes), its sweep (1), the sines and
//! cosines of its start angles (16), its plane (4), its weight (4) and its residual (4): 41
//! bytes. Points are
//! never held for the whole scan: each pass transforms its block of samples with the CPU
//! kernel (the points every conversion writes) into a small buffer of its own, and the plane
//! search looks at a fixed subsample.

use nalgebra::{DMatrix, DVector, Matrix3, SMatrix, SVector, SymmetricEigen, Vector3};
use rayon::prelude::*;

use super::{
    CalibrateOptions, Calibration, CalibrationError, FittedTerm, KeptTerm, PlaneFit, Term,
    NOT_OBSERVABLE,
};
use crate::cancel::Cancel;
use crate::cpu::transform::{transform_serial, CpuKernel};
use crate::error::Result;
use crate::geom::planes::MIN_PLANE_POINTS;
use crate::geom::planes::{assign, find_planes, plane_from_moments, tangent_basis};
use crate::geom::robust::{psi_prime, rho, robust_scale, weight};
use crate::kernel::KernelParams;
use crate::rig::{Pose, Rig};
use crate::sample::{Point, Sample, Sweep};

/// Samples per block of a pass (a block's points are 48 KiB, in a core's cache).
/// A plane as the fit holds it: its unit normal `n` and offset `c`, `n · x + c = 0`.
type Plane = (Vector3<f64>, f64);

const BLOCK: usize = 4096;

/// The plane search looks at about this many points, spread over the whole scan: RANSAC's
/// hypotheses need no more, and the fit itself weighs every sample.
pub(super) const PLANE_SEARCH: usize = 40_000;

/// The most terms a fit has: the sums are fixed-size blocks (the unused rows stay zero), so
/// that summing over a million points allocates nothing.
const TERMS: usize = Term::ALL.len();

/// The normal equations' sums over the points, before the planes are eliminated: the terms'
/// block `a` and right side `g`, and each plane's blocks with the terms (`b`), with itself
/// (`c`) and its right side (`e`), in its normal's two free directions and offset.
#[derive(Clone)]
struct Sums {
    a: SMatrix<f64, TERMS, TERMS>,
    g: SVector<f64, TERMS>,
    b: Vec<SMatrix<f64, TERMS, 3>>,
    c: Vec<Matrix3<f64>>,
    e: Vec<Vector3<f64>>,
}

impl Sums {
    fn zero(planes: usize) -> Sums {
        Sums {
            a: SMatrix::zeros(),
            g: SVector::zeros(),
            b: vec![SMatrix::zeros(); planes],
            c: vec![Matrix3::zeros(); planes],
            e: vec![Vector3::zeros(); planes],
        }
    }

    /// One point of plane `l`, weight `w`, residual `ri`, with the residual's derivatives by
    /// the terms (`g`) and by its plane (`h`).
    fn add(&mut self, l: usize, w: f64, ri: f64, g: &SVector<f64, TERMS>, h: &Vector3<f64>) {
        let wg = w * g;
        self.a += wg * g.transpose();
        self.g += ri * wg;
        self.b[l] += wg * h.transpose();
        self.c[l] += w * h * h.transpose();
        self.e[l] += w * ri * h;
    }

    fn merge(mut self, other: Sums) -> Sums {
        self.a += other.a;
        self.g += other.g;
        for (j, (b, (c, e))) in other.b.iter().zip(other.c.iter().zip(&other.e)).enumerate() {
            self.b[j] += b;
            self.c[j] += c;
            self.e[j] += e;
        }
        self
    }

    /// The equations of the first `m` terms with the planes eliminated (the Schur complement;
    /// a plane with too few points to fix it is left out).
    fn eliminate(self, m: usize, bases: Vec<(Vector3<f64>, Vector3<f64>)>) -> Equations {
        let (mut s, mut rhs) = (self.a, self.g);
        for ((b, c), e) in self.b.iter().zip(&self.c).zip(&self.e) {
            let Some(ci) = c.try_inverse() else {
                continue;
            };
            let bc = b * ci;
            s -= bc * b.transpose();
            rhs -= bc * e;
        }
        Equations {
            s: s.view((0, 0), (m, m)).into_owned(),
            rhs: DVector::from_column_slice(&rhs.as_slice()[..m]),
            b: self
                .b
                .iter()
                .map(|b| DMatrix::from_fn(m, 3, |i, k| b[(i, k)]))
                .collect(),
            c: self.c,
            e: self.e,
            bases,
        }
    }
}

/// Normal equations of the fit: the terms' (planes eliminated) and each plane's blocks.
struct Equations {
    s: DMatrix<f64>,
    rhs: DVector<f64>,
    b: Vec<DMatrix<f64>>,
    c: Vec<Matrix3<f64>>,
    e: Vec<Vector3<f64>>,
    bases: Vec<(Vector3<f64>, Vector3<f64>)>,
}

/// The most the points may lie from their planes after a fit, metres (RMS), or [`FLAT`]
/// times the noise neighbouring samples show where that is more: beyond both the surfaces are
/// not flat, or the fit did not find them.
const POOR_FIT: f64 = 0.03;
const FLAT: f64 = 2.5;
/// The most range noise a sensor calibrated here may have, metres: the flatness bound grows
/// with a noise up to it (a TFMini's is 4 cm), never with a scan of random ranges' metres.
const MAX_NOISE: f64 = 0.1;
/// The most a fit may move the range bias from the start rig, metres: no rangefinder is off by
/// more (a LIDAR-Lite's is a few centimetres); a fit that moves it further took up an error
/// it does not model.
pub(super) const MAX_RANGE_BIAS: f64 = 0.2;
/// The largest share of the samples a fitted rig may make invalid: a range bias that puts a
/// quarter of the scan below the sensor's least range is no calibration.
const MAX_NEWLY_INVALID: f64 = 0.02;
/// A fit's gain is judged once it moves its terms this many sigmas (Mahalanobis) from the
/// start; below, the move is within the noise and needs no gain.
const MIN_MOVE: f64 = 5.0;
/// How much less than its sigmas explain a fit's gain may be. A model that holds gains about
/// what they explain: over 271 fits of the calibration tests (seeds 1–15) that moved their
/// terms 5 sigmas or more, 0.77 to 2.2 times (median 1.15; 0.77 where a start far off makes
/// the model's curvature change along the way); the random ranges of
/// `calibrate::the_command_line_writes_a_rig_convert_accepts`, whose chance planes a fit bends,
/// 0.28.
const SHORTFALL: f64 = 2.0;

/// The valid samples of a calibration and what does not change between iterations.
struct Scan {
    samples: Vec<Sample>,
    /// Which way each servo last moved before each sample (its backlash's side).
    sweeps: Vec<Sweep>,
    /// cos α₀, sin α₀, cos β₀, sin β₀ with the start rig, its backlash applied (f32: the
    /// beam's direction to 1e-7, a micrometre at 10 m).
    trig: Vec<[f32; 4]>,
}

impl Scan {
    /// The samples with their sweeps and the sines and cosines of their angles in `rig`.
    fn new(samples: Vec<Sample>, sweeps: Vec<Sweep>, rig: &Rig) -> Result<Scan> {
        let mut trig = Vec::new();
        trig.try_reserve_exact(samples.len())
            .map_err(|_| out_of_memory(samples.len()))?;
        samples
            .par_iter()
            .zip(&sweeps)
            .map(|(s, &w)| {
                let (_, a, b) = rig.physical_at(s, w);
                let ((sa, ca), (sb, cb)) = (a.sin_cos(), b.sin_cos());
                [ca as f32, sa as f32, cb as f32, sb as f32]
            })
            .collect_into_vec(&mut trig);
        Ok(Scan {
            samples,
            sweeps,
            trig,
        })
    }
}

/// The sines and cosines of the changes of the angles from the start rig's, by a sample's
/// sweep code (see [`Sweep`]): the tilt offset moves every tilt, a backlash each side of its
/// axis its own way.
#[derive(Clone, Copy)]
struct Shifts {
    pan: [(f64, f64); 4],
    tilt: [(f64, f64); 4],
}

/// The least cosine of the incidence at which a point counts: at grazing angles a range error
/// moves a point far along its plane and hardly off it, and mixed returns abound.
const GRAZING: f64 = 0.15;

/// The longest step a Gauss–Newton iteration tries, in its own lengths (see [`Fit::solve`]).
const MAX_STRETCH: f64 = 8.0;

/// How a pass weighs a sample.
#[derive(Clone, Copy)]
enum Weights {
    /// Each sample on a plane alike.
    OnPlane,
    /// The fit's robust weights.
    Robust,
    /// Each sample the fit weighs (a weight above 0) alike.
    Used,
}

/// Calibrates `start` from its valid `samples` and their `sweeps` ([`super::calibrate`]),
/// fitting `terms` (the others asked for are in `kept`; `seen` says which axes' backlash the
/// scan shows). A term whose sigma is beyond what is trusted is kept too, and the others
/// fitted again without it.
pub(super) fn run(
    samples: Vec<Sample>,
    sweeps: Vec<Sweep>,
    start: &Rig,
    terms: &[Term],
    mut kept: Vec<KeptTerm>,
    seen: [bool; 2],
    opts: &CalibrateOptions,
) -> Result<Calibration> {
    // The fit is in the scanner's frame: a pose moves planes rigidly.
    let start_frame = Rig {
        pose: Pose::default(),
        ..start.clone()
    };
    let scan = Scan::new(samples, sweeps, &start_frame)?;
    let local = local_noise(&scan, &start_frame);
    // The terms every observable error needs: with all of them free the fit must leave no
    // more than the noise.
    let observable: Vec<Term> = Term::ALL
        .into_iter()
        .filter(|t| t.backlash_axis().is_none_or(|axis| seen[axis]))
        .collect();
    let mut terms = terms.to_vec();
    let mut unseen = Vec::new();
    let mut unsettled = FirstRefusal::default();
    // Where the next fit starts, by term (the start rig's values otherwise): passes that did
    // not settle are resumed once from where they got, a nearer start (a tilt zero 60° off
    // settles there), and after that the terms that still move are kept.
    let mut resume: Vec<(Term, f64)> = Vec::new();
    let mut resumed = false;
    loop {
        if terms.is_empty() {
            let why: Vec<String> = kept
                .iter()
                .map(|t| format!("{}: {}", t.term.key(), t.why))
                .collect();
            // After terms kept for not settling, the first refusal stands (the rest were
            // kept for their sigmas in a fit the planes did not settle).
            let why = why.join("; ");
            return Err(unsettled.refuse(CalibrationError::NoTermFitted { why }.into()));
        }
        // Every observable term free, or kept for want of information (so moving the points
        // little).
        let all_free = observable
            .iter()
            .all(|t| terms.contains(t) || unseen.contains(t));
        let mut fit = Fit::new(&scan, &start_frame, &terms)?;
        for (k, t) in terms.iter().enumerate() {
            if let Some(&(_, v)) = resume.iter().find(|(r, _)| r == t) {
                fit.theta[k] = v;
            }
        }
        let hint = |e| {
            if all_free {
                e
            } else {
                subset_hint(e, &observable, &terms, start)
            }
        };
        let blind = match fit.passes(opts, local) {
            Ok(Passes::Settled) => None,
            Ok(Passes::Blind(k)) => Some(k),
            Ok(Passes::Unsettled {
                moved,
                error,
                theta,
            }) => {
                resume = terms.iter().copied().zip(theta).collect();
                if !resumed {
                    resumed = true;
                    continue;
                }
                // The term that moved most between the passes is kept at the start's value
                // and the others fitted without it, as a term the planes cannot see is: a real
                // room's planes fix a backlash but not brackets and a range bias that a
                // servo's scale error bends them as much as (measured on real scans). One at a
                // time: the others settle once it is out (the backlash of a real scan moved
                // 2.3 sigmas between passes while its tilt zero moved 8).
                let error = hint(error);
                // Points far from their planes against the neighbours' noise with these terms
                // free: a fit of fewer brings them no nearer, and the flatness check refuses
                // it (a Hokuyo's scan, 38 mm against 3 mm, was refused term by term in 18 s).
                if fit.off_its_planes(local) {
                    return Err(unsettled.refuse(error));
                }
                if terms.len() == 1 {
                    return Err(unsettled.refuse(error));
                }
                drop(fit);
                let t = terms.remove(moved.term);
                unseen.push(t);
                unsettled.keep(error, t);
                kept.push(moved.kept(t, start));
                continue;
            }
            Err(e) => return Err(unsettled.refuse(hint(e))),
        };
        // The term least pinned down, if any is beyond what is trusted, is kept and the
        // others fitted without it: a term the planes cannot see wanders (beyond any bracket,
        // even) and bends the others' values.
        let sigmas = fit.sigmas();
        let worst = blind.or_else(|| least_pinned(&terms, &sigmas, start));
        let Some(k) = worst else {
            // The fit must leave no more than the noise, a subset's too: terms fixed wrong
            // leave their bending, which the fitted ones take up (a floor's ty 30 cm off,
            // its sigma 9 mm from points 58 mm off their planes that agree to 3 mm).
            if let Err(e) = fit.check_converged(local) {
                return Err(unsettled.refuse(hint(e)));
            }
            return fit
                .report(start, kept, local)
                .map_err(|e| unsettled.refuse(e));
        };
        let (nplanes, spread) = (fit.nplanes, spread(&fit.planes));
        drop(fit);
        let t = terms.remove(k);
        unseen.push(t);
        kept.push(kept_for_sigma(t, sigmas[k], start, nplanes, &spread));
    }
}

/// The term whose sigma is farthest beyond what is trusted (an undefined one first), if any
/// is beyond.
fn least_pinned(terms: &[Term], sigmas: &[f64], start: &Rig) -> Option<usize> {
    let ratio = |k: usize| {
        if sigmas[k].is_nan() {
            f64::INFINITY
        } else {
            sigmas[k] / terms[k].limit(start)
        }
    };
    (0..terms.len())
        .filter(|&k| ratio(k) > 1.0)
        .max_by(|&a, &b| ratio(a).total_cmp(&ratio(b)))
}

/// A term kept from the start rig for its sigma, which would be beyond what is trusted, from
/// `nplanes` planes (`spread` what they lack).
fn kept_for_sigma(t: Term, sigma: f64, start: &Rig, nplanes: usize, spread: &str) -> KeptTerm {
    KeptTerm {
        term: t,
        value: t.get(start),
        sigma: Some(sigma),
        why: format!(
            "its sigma would be {} {} (at most {:.1e} is trusted) from {} planes{}",
            if sigma.is_finite() {
                format!("{sigma:.3e}")
            } else {
                "unbounded".into()
            },
            t.unit(start),
            t.limit(start),
            nplanes,
            spread
        ),
    }
}

/// The refusal of the first fit whose passes did not settle, and the terms kept since for
/// that: a fit without them must succeed, or that refusal is the answer (a fit of fewer terms
/// refused for what they bend says less than why the first did not settle).
#[derive(Default)]
struct FirstRefusal {
    first: Option<(crate::Error, Vec<&'static str>)>,
}

impl FirstRefusal {
    /// Term `t` kept for the passes' disagreement `error` (the first one stands).
    fn keep(&mut self, error: crate::Error, t: Term) {
        self.first
            .get_or_insert_with(|| (error, Vec::new()))
            .1
            .push(t.key());
    }

    /// The refusal to give for `e`: the first unsettled fit's, saying what the fit without
    /// the terms kept for it found, where there was one; else `e`.
    fn refuse(&mut self, e: crate::Error) -> crate::Error {
        let Some((first, dropped)) = self.first.take() else {
            return e;
        };
        match first {
            crate::Error::Calibration(CalibrationError::NotConverged {
                why,
                used,
                samples,
                next,
            }) => CalibrationError::NotConverged {
                why,
                used,
                samples,
                next: format!(
                    "{next} (kept at the start's values, {} left a fit that was refused too: \
                     {})",
                    dropped.join(", "),
                    short(&e)
                ),
            }
            .into(),
            first => first,
        }
    }
}

/// A later refusal, said after the first: its reason without what to do next.
fn short(e: &crate::Error) -> String {
    match e {
        crate::Error::Calibration(CalibrationError::NotConverged { why, .. }) => why.clone(),
        e => e.to_string(),
    }
}

/// A refusal of a fit of some terms (`--fit`), told what to do next: the terms left out keep
/// the start rig's values, and when those are wrong the fitted ones cannot settle.
fn subset_hint(e: crate::Error, observable: &[Term], terms: &[Term], start: &Rig) -> crate::Error {
    match e {
        crate::Error::Calibration(CalibrationError::NotConverged {
            why, used, samples, ..
        }) => {
            let fixed: Vec<String> = observable
                .iter()
                .filter(|t| !terms.contains(t))
                .map(|t| format!("{} = {:.6}", t.key(), t.get(start)))
                .collect();
            CalibrationError::NotConverged {
                why,
                used,
                samples,
                next: format!(
                    "the terms not fitted keep the start rig's values ({}); if one is wrong, \
                     the fitted ones take up its error and cannot settle: fit it too, or \
                     give its value in the start rig",
                    fixed.join(", ")
                ),
            }
            .into()
        }
        e => e,
    }
}

/// The range noise neighbouring samples show, independent of any plane: 1.4826 × the median
/// absolute second difference of the ranges of consecutive samples (along the scan's fast
/// axis; the median passes over edges and row turns), over √6. On a flat surface scanned in
/// small steps the second difference of the true ranges is far below the noise's.
fn local_noise(scan: &Scan, rig: &Rig) -> f64 {
    let d: Vec<f64> = scan
        .samples
        .iter()
        .map(|s| rig.distance_m(s.distance as f64))
        .collect();
    let dd: Vec<f32> = d
        .windows(3)
        .map(|w| (w[0] - 2.0 * w[1] + w[2]) as f32)
        .collect();
    robust_scale(&dd) / 6f64.sqrt()
}

fn out_of_memory(samples: usize) -> crate::Error {
    crate::Error::OutOfMemory {
        path: "<calibration>".into(),
        samples: samples as u64,
        bytes: (samples * 40) as u64,
    }
}

/// A buffer of `n` values, or the error that memory cannot hold them.
fn buffer<T: Clone>(n: usize, value: T) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| out_of_memory(n))?;
    v.resize(n, value);
    Ok(v)
}

/// Sigmas two passes may differ by and agree. Not one: in a sparse scan (800 samples) a few
/// samples that change planes between passes move a term by about a sigma, and a fit that
/// settled on pieces of the room moves by many.
const AGREE: f64 = 2.0;

/// How the passes of plane search and fit ended.
enum Passes {
    /// Two passes agreed.
    Settled,
    /// The first round showed the planes cannot see this term (its index).
    Blind(usize),
    /// The last two passes disagreed: the term that moved most, and the refusal if no fit
    /// without it settles either.
    Unsettled {
        moved: Moved,
        error: crate::Error,
        /// The terms' values after the last pass.
        theta: Vec<f64>,
    },
}

/// A term that moved between two passes: its index, from `then` to `now`, `sigma` its sigma.
struct Moved {
    term: usize,
    then: f64,
    now: f64,
    sigma: f64,
}

impl Moved {
    /// Term `t`, which moved so, kept from the start rig.
    fn kept(&self, t: Term, start: &Rig) -> KeptTerm {
        KeptTerm {
            term: t,
            value: t.get(start),
            sigma: Some(self.sigma),
            why: format!(
                "two passes of plane search and fit put it at {:.4} then {:.4} {} (sigma \
                 {:.1e}): the room's planes do not settle it",
                self.then,
                self.now,
                t.unit(start),
                self.sigma
            ),
        }
    }
}

/// The state of the fit.
struct Fit<'a> {
    scan: &'a Scan,
    start: &'a Rig,
    terms: &'a [Term],
    /// The terms' current values.
    theta: Vec<f64>,
    /// Each sample's plane (`u32::MAX`: none).
    labels: Vec<u32>,
    nplanes: usize,
    /// Each sample's weight from the last iteration.
    weights: Vec<f32>,
    /// Each sample's residual at the current values (NaN: on no plane, or grazing).
    residuals: Vec<f32>,
    /// The robust noise estimate, metres.
    noise: f64,
    /// S⁻¹ · s², the covariance of the terms.
    covariance: Option<DMatrix<f64>>,
    /// The planes of the last iteration.
    planes: Vec<Plane>,
}

impl<'a> Fit<'a> {
    fn new(scan: &'a Scan, start: &'a Rig, terms: &'a [Term]) -> Result<Fit<'a>> {
        let n = scan.samples.len();
        Ok(Fit {
            scan,
            start,
            terms,
            theta: terms.iter().map(|t| t.get(start)).collect(),
            labels: buffer(n, u32::MAX)?,
            nplanes: 0,
            weights: buffer(n, 1.0)?,
            residuals: buffer(n, f32::NAN)?,
            noise: f64::INFINITY,
            covariance: None,
            planes: Vec::new(),
        })
    }

    fn rig(&self, theta: &[f64]) -> Rig {
        let mut rig = self.start.clone();
        for (t, v) in self.terms.iter().zip(theta) {
            t.set(&mut rig, *v);
        }
        rig
    }

    /// Finds the planes and fits the terms, in passes: planes in the cloud with the wide
    /// threshold, then in the fitted cloud with a narrower one. A start far off (a tilt zero
    /// tens of degrees away) can settle on pieces of the room's surfaces and a fit that cannot
    /// straighten them: the next pass, from the fitted cloud with the wide threshold again,
    /// must land within two sigmas of each term of the one before, or the fit did not converge.
    /// A term the first round already shows the planes cannot see (a sigma ten times what is
    /// trusted) stops the passes: it is returned, to be kept and the others fitted without
    /// it, before it wanders and bends the cloud past finding its planes again.
    fn passes(&mut self, opts: &CalibrateOptions, local: f64) -> Result<Passes> {
        const PASSES: usize = 3;
        let min_points = (self.scan.samples.len() / 50).max(MIN_PLANE_POINTS);
        let rounds = |pass: usize| if pass == 0 { 3 } else { 2 };
        let total: usize = (0..2).map(rounds).sum();
        let (mut done, mut previous) = (0, None::<Vec<f64>>);
        for pass in 0..PASSES {
            let mut tau = opts.threshold;
            for round in 0..rounds(pass) {
                opts.cancel.check()?;
                if let Some(p) = &opts.progress {
                    p(done.min(total - 1), total);
                }
                done += 1;
                let planes = self.find_planes(tau, min_points);
                // No fixed floor of planes or samples: what the planes found carry decides
                // each term (its sigma), and none found is the only refusal here.
                if planes.is_empty() {
                    return Err(CalibrationError::TooFewPlanes {
                        found: 0,
                        need: 1,
                        min_points,
                    }
                    .into());
                }
                self.nplanes = planes.len();
                self.assign(&planes, tau);
                self.solve(&opts.cancel, pass == 0 && round == 0)?;
                if pass == 0 && round == 0 {
                    let blind = self
                        .sigmas()
                        .iter()
                        .zip(self.terms)
                        .map(|(s, t)| s / t.limit(self.start))
                        .enumerate()
                        .filter(|(_, r)| r.is_nan() || *r > 10.0)
                        .max_by(|a, b| a.1.total_cmp(&b.1));
                    if let Some((k, _)) = blind {
                        return Ok(Passes::Blind(k));
                    }
                }
                tau = (6.0 * self.noise).max(0.005).min(tau);
            }
            if let Some(before) = &previous {
                let moved = self.moved_since(before);
                if moved <= AGREE {
                    break;
                }
                if pass + 1 == PASSES {
                    return Ok(self.unsettled(before, moved, local));
                }
            }
            previous = Some(self.theta.clone());
        }
        if let Some(p) = &opts.progress {
            p(total, total);
        }
        Ok(Passes::Settled)
    }

    /// The passes' outcome when the last two disagree (`before` the one before, `moved` the
    /// largest change in sigmas): the term that moved most, and the refusal if no fit without
    /// it settles.
    /// What to try next follows from the figures: points much farther from their planes than
    /// neighbouring samples from each other say the planes are not the room's (a start far
    /// off, or an error no term models bending them); points as near as the noise allows say
    /// the planes are the room's but do not fix these terms together.
    fn unsettled(&self, before: &[f64], moved: f64, local: f64) -> Passes {
        let side_by_side: Vec<String> = self
            .terms
            .iter()
            .zip(before.iter().zip(&self.theta))
            .map(|(t, (a, b))| format!("{} {a:.4} then {b:.4} {}", t.key(), t.unit(self.start)))
            .collect();
        let next = if self.off_its_planes(local) {
            format!(
                "the points lie {:.1} mm from their planes where neighbouring samples agree to \
                 {:.1} mm: the start rig is too far off for its planes to be found, or an error \
                 no term models (a servo's scale, a skipped step) bends them; start from a \
                 nearer rig, or fit fewer terms (--fit)",
                self.noise * 1e3,
                local * 1e3
            )
        } else {
            format!(
                "the points lie {:.1} mm from their planes, as near as the noise ({:.1} mm) \
                 allows: the planes are the room's, but too few or too alike to fix these terms \
                 together; fit fewer (--fit), or give the unsettled ones in the start rig",
                self.noise * 1e3,
                local * 1e3
            )
        };
        let error = self.not_converged(
            format!(
                "two passes of plane search and fit still disagree by {moved:.1} sigma ({}; {} \
                 planes, the points {:.1} mm from them)",
                side_by_side.join(", "),
                self.nplanes,
                self.noise * 1e3
            ),
            next,
        );
        let by = self.moves(before);
        let k = (0..by.len())
            .max_by(|&a, &b| by[a].total_cmp(&by[b]))
            .unwrap_or(0);
        let moved = Moved {
            term: k,
            then: before[k],
            now: self.theta[k],
            sigma: self.sigma(k),
        };
        Passes::Unsettled {
            moved,
            error,
            theta: self.theta.clone(),
        }
    }

    /// Each term's sigma from the fit's covariance: infinite for a term the planes say nothing
    /// about (the normal matrix singular along it).
    fn sigmas(&self) -> Vec<f64> {
        let m = self.terms.len();
        if let Some(c) = &self.covariance {
            let sigmas: Vec<f64> = (0..m).map(|k| c[(k, k)].max(0.0).sqrt()).collect();
            if sigmas.iter().all(|s| s.is_finite()) {
                return sigmas;
            }
        }
        // Singular: along each null direction, the term with the largest share of it is the
        // one the planes cannot see (unbounded); the others are told after it is dropped.
        let eq = self.normal_equations(Weights::Used);
        let eig = SymmetricEigen::new(eq.s);
        let top = eig.eigenvalues.iter().fold(0.0f64, |a, &b| a.max(b.abs()));
        let mut sigmas = vec![0.0f64; m];
        for (j, &ev) in eig.eigenvalues.iter().enumerate() {
            if ev.abs() <= 1e-12 * top {
                let v = eig.eigenvectors.column(j);
                let k = v.iamax();
                sigmas[k] = f64::INFINITY;
            }
        }
        if sigmas.iter().all(|s| s.is_finite()) {
            // Not singular by this test, yet no covariance: all unbounded.
            sigmas.fill(f64::INFINITY);
        }
        sigmas
    }

    /// Runs `f(first sample, points)` on every block of samples, in parallel, with the points
    /// of the rig of `theta` (the CPU transform kernel), and gathers what it returns.
    fn blocks<T: Send>(&self, theta: &[f64], f: impl Fn(usize, &[Point]) -> T + Sync) -> Vec<T> {
        let k = KernelParams::new(&self.rig(theta));
        self.scan
            .samples
            .par_chunks(BLOCK)
            .zip(self.scan.sweeps.par_chunks(BLOCK))
            .enumerate()
            .map_init(
                || vec![Point::default(); BLOCK],
                |points, (b, (samples, sweeps))| {
                    let points = &mut points[..samples.len()];
                    transform_serial(CpuKernel::Fastest, &k, samples, Some(sweeps), points);
                    f(b * BLOCK, points)
                },
            )
            .collect()
    }

    /// The planes of the cloud at the current values, found in a subsample of it.
    fn find_planes(&self, tau: f64, min_points: usize) -> Vec<Plane> {
        let stride = (self.scan.samples.len() / PLANE_SEARCH).max(1);
        let few: Vec<Sample> = self.scan.samples.iter().step_by(stride).copied().collect();
        let sweeps: Vec<Sweep> = self.scan.sweeps.iter().step_by(stride).copied().collect();
        let k = KernelParams::new(&self.rig(&self.theta));
        let mut points = vec![Point::default(); few.len()];
        crate::cpu::transform::transform_swept(
            CpuKernel::Fastest,
            &k,
            &few,
            Some(&sweeps),
            &mut points,
        );
        find_planes(&points, tau, (min_points / stride).max(MIN_PLANE_POINTS))
    }

    /// Each sample's plane at the current values.
    fn assign(&mut self, planes: &[Plane], tau: f64) {
        let labels = self.blocks(&self.theta, |_, points| assign(points, planes, tau));
        for (dst, src) in self.labels.chunks_mut(BLOCK).zip(labels) {
            dst.copy_from_slice(&src);
        }
    }

    /// The weight of sample `i` as a pass weighs it.
    fn weight_of(&self, i: usize, how: Weights) -> f64 {
        if self.labels[i] == u32::MAX {
            return 0.0;
        }
        match how {
            Weights::OnPlane => 1.0,
            Weights::Robust => self.weights[i] as f64,
            Weights::Used => f64::from(u8::from(self.weights[i] > 0.0)),
        }
    }

    /// Each plane's weighted total-least-squares fit to its points with the rig of `theta`.
    fn fit_planes(&self, theta: &[f64], how: Weights) -> Vec<Plane> {
        let np = self.nplanes;
        let zero = || vec![(0.0f64, Vector3::zeros(), Matrix3::zeros()); np];
        let acc = self
            .blocks(theta, |first, points| {
                let mut acc = zero();
                for (j, p) in points.iter().enumerate() {
                    let w = self.weight_of(first + j, how);
                    if w == 0.0 {
                        continue;
                    }
                    let x = Vector3::new(p.x as f64, p.y as f64, p.z as f64);
                    let a = &mut acc[self.labels[first + j] as usize];
                    a.0 += w;
                    a.1 += w * x;
                    a.2 += w * x * x.transpose();
                }
                acc
            })
            .into_iter()
            .fold(zero(), |mut x, y| {
                for (a, b) in x.iter_mut().zip(y) {
                    a.0 += b.0;
                    a.1 += b.1;
                    a.2 += b.2;
                }
                x
            });
        acc.into_iter()
            .map(|(w, sum, outer)| plane_from_moments(w, sum, outer))
            .collect()
    }

    /// The beam's direction at sample `i` with its angles shifted from the start rig's by
    /// `shifts`, in the scanner's frame; and the cosine and sine of its pan angle.
    fn beam(&self, i: usize, shifts: &Shifts) -> (Vector3<f64>, f64, f64) {
        let [ca0, sa0, cb0, sb0] = self.scan.trig[i].map(f64::from);
        let w = self.scan.sweeps[i];
        let (sd, cd) = shifts.pan[w.pan() as usize];
        let (ca, sa) = (ca0 * cd - sa0 * sd, sa0 * cd + ca0 * sd);
        let (sd, cd) = shifts.tilt[w.tilt() as usize];
        let (cb, sb) = (cb0 * cd - sb0 * sd, sb0 * cd + cb0 * sd);
        (Vector3::new(ca * cb, sa * cb, sb), ca, sa)
    }

    /// The change of term `t` in `theta` from the start rig, 0 when it is not fitted.
    fn change(&self, theta: &[f64], t: Term) -> f64 {
        self.terms
            .iter()
            .position(|x| *x == t)
            .map_or(0.0, |k| theta[k] - t.get(self.start))
    }

    /// The angles' changes from the start rig's at `theta`, radians, by sweep code: `−s · Δb
    /// / 2` for a backlash (the sign `s` of the last change of the commanded angle, the raw
    /// value's times the scale's), and the tilt offset's change.
    fn shifts(&self, theta: &[f64]) -> Shifts {
        let to_rad = self.start.angle_unit().to_rad();
        let by_code = |offset: f64, backlash: f64, scale: f64| {
            [0u8, 1, 2, 3].map(|code| {
                let s = Sweep::sign(code) * scale.signum();
                ((offset - s * backlash / 2.0) * to_rad).sin_cos()
            })
        };
        Shifts {
            pan: by_code(
                0.0,
                self.change(theta, Term::PanBacklash),
                self.start.pan_scale,
            ),
            tilt: by_code(
                self.change(theta, Term::TiltOffset),
                self.change(theta, Term::TiltBacklash),
                self.start.tilt_scale,
            ),
        }
    }

    /// Sample `i`'s residual as a range error: how far along its beam its point `p` lies from
    /// its plane (point-to-plane distance over the cosine of the incidence), which has the
    /// rangefinder's noise whatever the angle; NaN for a sample on no plane or hitting it at a
    /// grazing angle (cosine below [`GRAZING`]).
    fn residual(&self, i: usize, p: &Point, planes: &[Plane], shifts: &Shifts) -> f64 {
        let l = self.labels[i];
        if l == u32::MAX {
            return f64::NAN;
        }
        let (n, c) = &planes[l as usize];
        let q = n.dot(&self.beam(i, shifts).0);
        if q.abs() < GRAZING {
            return f64::NAN;
        }
        (n.x * p.x as f64 + n.y * p.y as f64 + n.z * p.z as f64 + c) / q
    }

    /// Sample `i`'s residual as [`Fit::residual`] gives it, for a sample that has one at the
    /// current values (`self.residuals[i]` finite), without the grazing test: costs that are
    /// compared must sum over the same samples. (A step of a fit whose planes the model does
    /// not fit brought 3 000 samples of 270 000 out of grazing, outliers each adding up to
    /// Tukey's ceiling, and no step was ever better: 50 iterations of 1/256 steps, 49 s.)
    fn residual_again(
        &self,
        i: usize,
        p: &Point,
        planes: &[Plane],
        shifts: &Shifts,
    ) -> Option<f64> {
        if !self.residuals[i].is_finite() {
            return None;
        }
        let (n, c) = &planes[self.labels[i] as usize];
        let q = n.dot(&self.beam(i, shifts).0);
        Some((n.x * p.x as f64 + n.y * p.y as f64 + n.z * p.z as f64 + c) / q)
    }

    /// Every sample's residual at the current values, into `self.residuals`: afresh (`fresh`:
    /// a sample on no plane or grazing its plane has none), or for the samples that had one.
    fn update_residuals(&mut self, fresh: bool) {
        let shifts = self.shifts(&self.theta);
        let planes = &self.planes;
        let blocks = self.blocks(&self.theta, |first, points| {
            points
                .iter()
                .enumerate()
                .map(|(j, p)| {
                    let i = first + j;
                    let r = if fresh {
                        self.residual(i, p, planes, &shifts)
                    } else {
                        self.residual_again(i, p, planes, &shifts)
                            .unwrap_or(f64::NAN)
                    };
                    r as f32
                })
                .collect::<Vec<f32>>()
        });
        for (dst, src) in self.residuals.chunks_mut(BLOCK).zip(blocks) {
            dst.copy_from_slice(&src);
        }
    }

    /// Term `k`'s sigma from the last covariance (infinite before there is one).
    fn sigma(&self, k: usize) -> f64 {
        self.covariance
            .as_ref()
            .map_or(f64::INFINITY, |c| c[(k, k)].max(0.0).sqrt())
    }

    /// Each term's change from `before`, in its sigmas.
    fn moves(&self, before: &[f64]) -> Vec<f64> {
        self.theta
            .iter()
            .zip(before)
            .enumerate()
            .map(|(k, (now, then))| (now - then).abs() / self.sigma(k).max(1e-12))
            .collect()
    }

    /// Whether the points lie farther from their planes (the fit's noise) than [`FLAT`] times
    /// the noise neighbouring samples show (`local`): the planes are not the room's, or an
    /// error no term models bends them.
    fn off_its_planes(&self, local: f64) -> bool {
        self.noise > FLAT * local
    }

    /// The largest change of a term from `before`, in its sigmas.
    fn moved_since(&self, before: &[f64]) -> f64 {
        self.moves(before).into_iter().fold(0.0, f64::max)
    }

    /// The summed squared residuals (range errors, as the fit weighs them) of the samples the
    /// fit weighs (the same ones at any `theta`), with the rig of `theta` and `planes`.
    fn squares(&self, theta: &[f64], planes: &[Plane]) -> f64 {
        let shifts = self.shifts(theta);
        self.blocks(theta, |first, points| {
            points
                .iter()
                .enumerate()
                .filter(|(j, _)| self.weight_of(first + j, Weights::Used) > 0.0)
                .filter_map(|(j, p)| self.residual_again(first + j, p, planes, &shifts))
                .map(|r| r * r)
                .sum::<f64>()
        })
        .into_iter()
        .sum()
    }

    /// The refusal of a fit that did not converge, with what it used.
    fn not_converged(&self, why: String, next: String) -> crate::Error {
        let used = self.weights.iter().filter(|&&w| w > 0.0).count();
        CalibrationError::NotConverged {
            why,
            used,
            samples: self.scan.samples.len(),
            next,
        }
        .into()
    }

    /// Refuses a fit that converged on the wrong surfaces: points farther from their planes
    /// than neighbouring samples are from each other (the fit's noise against `local`, the
    /// noise the scan itself shows; in a subset, what the terms not fitted bend), or a term
    /// outside any physical bracket.
    fn check_converged(&self, local: f64) -> Result<()> {
        let next = || {
            "the start rig is too far off for its planes to be found: start from a nearer one"
                .to_string()
        };
        if self.off_its_planes(local) {
            return Err(self.not_converged(
                format!(
                    "its points lie {:.1} mm from their planes (robust sigma) where neighbouring \
                     samples agree to {:.1} mm",
                    self.noise * 1e3,
                    local * 1e3
                ),
                next(),
            ));
        }
        for (t, v) in self.terms.iter().zip(&self.theta) {
            if let Some(bracket) = t.bracket() {
                if v.abs() > bracket {
                    return Err(self.not_converged(
                        format!(
                            "{} = {v:.3} m is beyond any bracket (at most {bracket} m)",
                            t.key()
                        ),
                        next(),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The robust cost of the rig of `theta` and `planes` at the fit's noise, over the samples
    /// that have a residual at the current values.
    fn cost(&self, theta: &[f64], planes: &[Plane], huber: bool) -> f64 {
        let shifts = self.shifts(theta);
        self.blocks(theta, |first, points| {
            points
                .iter()
                .enumerate()
                .filter_map(|(j, p)| self.residual_again(first + j, p, planes, &shifts))
                .map(|r| rho(r, self.noise, huber))
                .sum::<f64>()
        })
        .into_iter()
        .sum()
    }

    /// Gauss–Newton on the terms and the planes together (the planes eliminated from the
    /// terms' equations by a Schur complement, then stepped themselves), with Tukey weights
    /// (Huber in the first iterations of the first round), from planes fitted to the points
    /// by least squares.
    fn solve(&mut self, cancel: &Cancel, first_round: bool) -> Result<()> {
        let m = self.terms.len();
        self.planes = self.fit_planes(&self.theta, Weights::OnPlane);
        // The round minimizes one cost: the noise scale and the samples that have a residual
        // (on a plane, not grazing it) are those of its start. Re-estimated at each iteration,
        // the scale and the samples moved the cost under the steps: on a real scan whose
        // planes the model does not fit, each step lowered its own cost and the next one's
        // was higher, and the terms wandered for 50 iterations a round.
        self.update_residuals(true);
        self.noise = robust_scale(&self.residuals);
        for iteration in 0..50 {
            cancel.check()?;
            if iteration > 0 {
                self.update_residuals(false);
            }
            let huber = first_round && iteration < 3;
            self.reweigh(huber);
            let eq = self.normal_equations(Weights::Robust);
            let Some(cholesky) = eq.s.clone().cholesky() else {
                // Singular: a term the planes say nothing about; the conditioning check names
                // it.
                self.covariance = None;
                return Ok(());
            };
            let step = cholesky.solve(&(-&eq.rhs));
            // Each plane's step given the terms': Δpⱼ = −Cⱼ⁻¹ (eⱼ + Bⱼᵀ Δθ).
            let plane_steps: Vec<Vector3<f64>> = (0..self.nplanes)
                .map(|j| {
                    let bt = eq.b[j].transpose() * &step;
                    let rhs = eq.e[j] + Vector3::new(bt[0], bt[1], bt[2]);
                    eq.c[j]
                        .try_inverse()
                        .map_or(Vector3::zeros(), |ci| -(ci * rhs))
                })
                .collect();
            // The step is measured in the Gauss–Newton sigmas of the weighted normal matrix
            // (noise² · S⁻¹), which the sandwich covariance (computed once, at the end: a
            // second pass over every sample) differs from by a factor near one.
            let inverse = cholesky.inverse();
            let sigmas: Vec<f64> = (0..m)
                .map(|k| self.noise * inverse[(k, k)].max(0.0).sqrt())
                .collect();
            let Some((scale, theta, planes)) =
                self.line_search(&step, &plane_steps, &eq.bases, huber)
            else {
                if huber {
                    // The first round's Huber iterations end here; Tukey's follow.
                    continue;
                }
                break;
            };
            let moved = step
                .iter()
                .zip(&sigmas)
                .map(|(d, s)| (scale * d).abs() / s.max(1e-12))
                .fold(0.0f64, f64::max);
            (self.theta, self.planes) = (theta, planes);
            if moved < 1e-3 && !(huber && iteration < 2) {
                break;
            }
        }
        // The residuals of the values the fit ends with, their noise, weights and covariance.
        self.update_residuals(true);
        self.noise = robust_scale(&self.residuals);
        self.reweigh(false);
        self.covariance = Some(self.covariance(m));
        Ok(())
    }

    /// Each sample's weight from its residual at the fit's noise (Huber's or Tukey's).
    fn reweigh(&mut self, huber: bool) {
        let noise = self.noise;
        self.weights
            .par_iter_mut()
            .zip(&self.residuals)
            .for_each(|(w, &r)| *w = weight(r as f64, noise, huber) as f32);
    }

    /// The step's length, in its own lengths, and the values it leads to: halved while it
    /// makes the robust cost worse; after a full step that is better, doubled while it is
    /// better still, since IRLS creeps along a shallow valley (a real scan's tilt zero moved a
    /// fortieth of its sigma an iteration, for 50 iterations a round). `None` where no halving
    /// makes it better: the round's cost is as low as it goes.
    fn line_search(
        &self,
        step: &DVector<f64>,
        plane_steps: &[Vector3<f64>],
        bases: &[(Vector3<f64>, Vector3<f64>)],
        huber: bool,
    ) -> Option<(f64, Vec<f64>, Vec<Plane>)> {
        let at = |scale: f64| {
            let theta: Vec<f64> = self
                .theta
                .iter()
                .zip(step.iter())
                .map(|(t, d)| t + scale * d)
                .collect();
            let planes: Vec<Plane> = self
                .planes
                .iter()
                .zip(plane_steps)
                .zip(bases)
                .map(|(((n, c), d), (u, v))| {
                    (
                        (n + scale * (d.x * u + d.y * v)).normalize(),
                        c + scale * d.z,
                    )
                })
                .collect();
            (self.cost(&theta, &planes, huber), theta, planes)
        };
        let now = self.cost(&self.theta, &self.planes, huber);
        let mut scale = 1.0;
        let mut best = None;
        for _ in 0..8 {
            let trial = at(scale);
            if trial.0 <= now {
                best = Some(trial);
                break;
            }
            scale *= 0.5;
        }
        let (mut cost, mut theta, mut planes) = best?;
        if scale == 1.0 {
            while scale < MAX_STRETCH {
                let trial = at(2.0 * scale);
                if trial.0 >= cost {
                    break;
                }
                scale *= 2.0;
                (cost, theta, planes) = trial;
            }
        }
        Some((scale, theta, planes))
    }

    /// The covariance of the terms: Huber's estimate for an M-estimator,
    /// `Σψ(r)²/(n − p) / (Σψ′(r)/n)² · S₁⁻¹`, with `S₁` the unweighted normal matrix (planes
    /// eliminated) of the points the fit weighs.
    fn covariance(&self, m: usize) -> DMatrix<f64> {
        let eq = self.normal_equations(Weights::Used);
        let factor = self.variance_factor(m);
        eq.s.try_inverse().map_or_else(
            || DMatrix::from_element(m, m, f64::INFINITY),
            |i| i * factor,
        )
    }

    /// The variance a unit of the normal matrix of the samples the fit weighs stands for (an
    /// M-estimator's sandwich, with `m` terms): `S⁻¹ ×` it is the terms' covariance, and a move
    /// `Δθ` lowers their summed squared residuals by `Δθᵀ S Δθ`, that is by `d²` times it.
    fn variance_factor(&self, m: usize) -> f64 {
        let s = self.noise;
        let (psi2, dpsi, n) = self
            .residuals
            .par_iter()
            .zip(&self.weights)
            .filter(|(r, &w)| w > 0.0 && r.is_finite())
            .map(|(&r, &w)| {
                let u = r as f64 / s;
                let psi = u * w as f64;
                (psi * psi, psi_prime(u), 1.0)
            })
            .reduce(|| (0.0, 0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2));
        let dof = (n - m as f64 - 3.0 * self.nplanes as f64).max(1.0);
        s * s * (psi2 / dof) / (dpsi / n).powi(2)
    }

    /// The normal equations of the residuals at the current values, weighed `how`: the
    /// terms' matrix with the planes eliminated (`S`), its right side, and each plane's blocks.
    fn normal_equations(&self, how: Weights) -> Equations {
        let m = self.terms.len();
        let np = self.nplanes;
        let planes = &self.planes;
        // Each plane's tangent basis, for the derivatives by its normal's two free directions.
        let bases: Vec<(Vector3<f64>, Vector3<f64>)> =
            planes.iter().map(|(n, _)| tangent_basis(n)).collect();
        let to_rad = self.start.angle_unit().to_rad();
        let shifts = self.shifts(&self.theta);
        let dist_shift = self.change(&self.theta, Term::DistanceOffset);
        let pivot = self.start.p();
        let pivot = Vector3::from(pivot);
        // A backlash's angle change per unit of it: −s / 2, s the commanded angle's sign.
        let per_backlash = |code: u8, scale: f64| -Sweep::sign(code) * scale.signum() / 2.0;
        let acc = self
            .blocks(&self.theta, |first, points| {
                let mut acc = Sums::zero(np);
                for (j, p) in points.iter().enumerate() {
                    let i = first + j;
                    let (w, ri) = (self.weight_of(i, how), self.residuals[i] as f64);
                    if w == 0.0 || !ri.is_finite() {
                        continue;
                    }
                    let l = self.labels[i] as usize;
                    let (beam, ca, sa) = self.beam(i, &shifts);
                    let (cb, sb) = ((beam.x * beam.x + beam.y * beam.y).sqrt(), beam.z);
                    let sweep = self.scan.sweeps[i];
                    let d =
                        self.start.distance_m(self.scan.samples[i].distance as f64) + dist_shift;
                    let (n, _) = &planes[l];
                    // The residual is e = (n · x + c) / q with q = n · beam: its exact
                    // derivatives (q changes with the tilt and with the normal; leaving that out
                    // would bias the fit by a multiple of the noise's variance).
                    let q = n.dot(&beam);
                    let x = Vector3::new(p.x as f64, p.y as f64, p.z as f64);
                    // By the tilt (one unit of the rig's angle): the point moves d along the
                    // beam's derivative, and q with it.
                    let d_beam = to_rad * Vector3::new(-ca * sb, -sa * sb, cb);
                    let by_tilt = n.dot(&d_beam) * (d - ri) / q;
                    // By the pan: everything turns about z through the pan pivot.
                    let about_z = |v: Vector3<f64>| Vector3::new(-v.y, v.x, 0.0);
                    let by_pan =
                        to_rad * (n.dot(&about_z(x - pivot)) - ri * n.dot(&about_z(beam))) / q;
                    let mut g = SVector::<f64, TERMS>::zeros();
                    for (k, t) in self.terms.iter().enumerate() {
                        g[k] = match t {
                            Term::TiltX => n.dot(&Vector3::new(ca, sa, 0.0)) / q,
                            Term::TiltY => n.dot(&Vector3::new(-sa, ca, 0.0)) / q,
                            Term::TiltOffset => by_tilt,
                            Term::DistanceOffset => 1.0,
                            Term::PanBacklash => {
                                by_pan * per_backlash(sweep.pan(), self.start.pan_scale)
                            }
                            Term::TiltBacklash => {
                                by_tilt * per_backlash(sweep.tilt(), self.start.tilt_scale)
                            }
                        };
                    }
                    let (u, v) = &bases[l];
                    let h = Vector3::new(
                        u.dot(&x) - ri * u.dot(&beam),
                        v.dot(&x) - ri * v.dot(&beam),
                        1.0,
                    ) / q;
                    acc.add(l, w, ri, &g, &h);
                }
                acc
            })
            .into_iter()
            .fold(Sums::zero(np), Sums::merge);
        acc.eliminate(m, bases)
    }

    /// The RMS point-to-plane distance (the residuals of the fit are range errors) of the
    /// samples the fit weighs, with the rig of `theta` and `planes`; and their number.
    fn rms(&self, theta: &[f64], planes: &[Plane]) -> (f64, usize) {
        let (sum, n) = self
            .blocks(theta, |first, points| {
                let (mut sum, mut n) = (0.0, 0usize);
                for (j, p) in points.iter().enumerate() {
                    if self.weight_of(first + j, Weights::Used) == 0.0 {
                        continue;
                    }
                    let (nrm, c) = &planes[self.labels[first + j] as usize];
                    sum +=
                        (nrm.x * p.x as f64 + nrm.y * p.y as f64 + nrm.z * p.z as f64 + c).powi(2);
                    n += 1;
                }
                (sum, n)
            })
            .into_iter()
            .fold((0.0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        ((sum / n.max(1) as f64).sqrt(), n)
    }

    /// The calibration, once the fitted rig passes what a rig must: points on flat surfaces
    /// (against `local`, the noise neighbouring samples show), plausible values, and a gain
    /// that bears its sigmas out.
    fn report(&self, start: &Rig, kept: Vec<KeptTerm>, local: f64) -> Result<Calibration> {
        let planes = self.planes.clone();
        let (rms_after, used) = self.rms(&self.theta, &planes);
        let before_theta: Vec<f64> = self.terms.iter().map(|t| t.get(start)).collect();
        let before_planes = self.fit_planes(&before_theta, Weights::Robust);
        let (rms_before, _) = self.rms(&before_theta, &before_planes);
        let mut per_plane = vec![(0usize, 0.0f64); self.nplanes];
        for ((&l, &w), &r) in self.labels.iter().zip(&self.weights).zip(&self.residuals) {
            if l != u32::MAX && w > 0.0 && r.is_finite() {
                per_plane[l as usize].0 += 1;
                per_plane[l as usize].1 += (r as f64).powi(2);
            }
        }
        let plane_fits: Vec<PlaneFit> = planes
            .iter()
            .zip(&per_plane)
            .map(|((n, c), &(count, sum))| PlaneFit {
                normal: [n.x, n.y, n.z],
                offset: *c,
                points: count,
                rms: (sum / count.max(1) as f64).sqrt(),
            })
            .collect();
        // Flat surfaces leave the range noise: 3 cm, or 2.5 times what neighbouring samples
        // show for a noisier sensor (a TFMini's 4 cm) of at most 10 cm; neighbours that
        // disagree by more are no scan of surfaces (random ranges' are metres apart).
        let flat = if local <= MAX_NOISE {
            POOR_FIT.max(FLAT * local)
        } else {
            POOR_FIT
        };
        if rms_after > flat {
            return Err(CalibrationError::PoorFit {
                rms: rms_after,
                local,
                limit: flat,
            }
            .into());
        }
        let terms: Vec<FittedTerm> = self
            .terms
            .iter()
            .zip(self.sigmas())
            .zip(&self.theta)
            .map(|((t, sigma), &value)| FittedTerm {
                term: *t,
                start: t.get(start),
                value,
                sigma,
            })
            .collect();
        let mut rig = start.clone();
        for t in &terms {
            t.term.set(&mut rig, t.value);
        }
        self.check_plausible(&terms, &rig)?;
        let gain = self.squares(&before_theta, &before_planes) - self.squares(&self.theta, &planes);
        self.check_gain(&terms, gain, (rms_before, rms_after))?;
        Ok(Calibration {
            rig,
            terms,
            rms_before,
            rms_after,
            noise: self.noise,
            planes: plane_fits,
            points: used,
            samples: self.scan.samples.len(),
            kept,
            left_out: Vec::new(),
            not_observable: NOT_OBSERVABLE.to_vec(),
        })
    }
}

impl Fit<'_> {
    /// Refuses a rig no sensor has: a range bias moved by more than [`MAX_RANGE_BIAS`], or
    /// values that make more than [`MAX_NEWLY_INVALID`] of the samples the fit used invalid (a
    /// range bias that puts them below the sensor's least range): the fit bent the scan onto
    /// the wrong surfaces, whatever its sigmas say.
    fn check_plausible(&self, terms: &[FittedTerm], rig: &Rig) -> Result<()> {
        let figures = || {
            terms
                .iter()
                .map(|t| format!("{} = {:.6} ± {:.6}", t.term.key(), t.value, t.sigma))
                .collect::<Vec<_>>()
                .join(", ")
        };
        if let Some(t) = terms
            .iter()
            .find(|t| t.term == Term::DistanceOffset && (t.value - t.start).abs() > MAX_RANGE_BIAS)
        {
            return Err(CalibrationError::Implausible {
                why: format!(
                    "{} moved {:.3} m from the start rig's {:.3} m, where no rangefinder's bias \
                     is {MAX_RANGE_BIAS} m",
                    t.term.key(),
                    t.value - t.start,
                    t.start
                ),
                terms: figures(),
            }
            .into());
        }
        let limits = KernelParams::new(rig).limits;
        let invalid = self
            .scan
            .samples
            .par_iter()
            .filter(|s| limits.code(s) != 0)
            .count();
        let n = self.scan.samples.len();
        if invalid as f64 > MAX_NEWLY_INVALID * n as f64 {
            return Err(CalibrationError::Implausible {
                why: format!(
                    "the fitted rig makes {invalid} of the {n} valid samples invalid (outside \
                     the range limits {:?} m)",
                    rig.range()
                ),
                terms: figures(),
            }
            .into());
        }
        Ok(())
    }

    /// Refuses a fit whose gain does not bear out its sigmas. With the model right, moving the
    /// terms from the start to the fit by `d` sigmas (Mahalanobis, through the covariance)
    /// lowers the summed squared residuals by about `d²` times the variance the covariance
    /// stands on ([`variance_factor`](Self::variance_factor)); far
    /// less means the points did not come nearer their planes for what the sigmas claim:
    /// the terms took up an error they do not model (a term left out, a backlash), along a
    /// direction the planes barely see. So does a fit whose points' RMS from their planes did
    /// not fall.
    fn check_gain(&self, terms: &[FittedTerm], fall: f64, rms: (f64, f64)) -> Result<()> {
        let Some(c) = &self.covariance else {
            return Ok(());
        };
        let Some(inverse) = c.clone().try_inverse() else {
            return Ok(());
        };
        let step = DVector::from_iterator(terms.len(), terms.iter().map(|t| t.value - t.start));
        let d2 = (step.transpose() * inverse * &step)[(0, 0)];
        let gain = fall / self.variance_factor(terms.len());
        // Nor is a rig that leaves the points farther from their planes than the start's, by
        // the figures the summary prints, whatever the robust squares' fall (a floor-like
        // scene's ty 7.4 cm, 14 sigmas, off: RMS 2.31 → 2.54 mm, the squares 2169 noise
        // variances lower).
        if d2 > MIN_MOVE * MIN_MOVE && rms.1 >= rms.0 {
            return Err(CalibrationError::Farther {
                sigmas: d2.sqrt(),
                before: rms.0,
                after: rms.1,
            }
            .into());
        }
        if d2 > MIN_MOVE * MIN_MOVE && gain < d2 / SHORTFALL {
            return Err(CalibrationError::NoGain {
                sigmas: d2.sqrt(),
                before: rms.0,
                after: rms.1,
                gain,
                explained: d2,
            }
            .into());
        }
        Ok(())
    }
}

/// Words on what the planes' normals lack, for a refusal.
fn spread(planes: &[Plane]) -> String {
    let m: Matrix3<f64> = planes.iter().map(|(n, _)| n * n.transpose()).sum();
    let eig = SymmetricEigen::new(m);
    let mut ev: Vec<f64> = eig.eigenvalues.iter().copied().collect();
    ev.sort_by(f64::total_cmp);
    if ev[1] < 0.05 * planes.len() as f64 {
        ": their normals all lie along one direction (walls all parallel?): scan more of the \
         room, or leave the term out with --fit"
            .into()
    } else {
        ": the scene is too small or too sparse for it: scan more of the room, or leave the \
         term out with --fit"
            .into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Numbers in -1..1 from a fixed seed (an LCG: the test needs spread, not quality).
    struct Draw(u64);

    impl Draw {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }
    }

    /// The planes eliminated from the sums give the terms' step the whole system gives: the
    /// terms and every plane's three unknowns solved together, densely.
    #[test]
    fn eliminating_the_planes_gives_the_whole_systems_step() {
        let (m, planes) = (3, 4);
        let mut draw = Draw(7);
        let mut sums = Sums::zero(planes);
        let n = m + 3 * planes;
        let (mut whole, mut right) = (DMatrix::<f64>::zeros(n, n), DVector::<f64>::zeros(n));
        for k in 0..400 {
            let l = k % planes;
            let (w, ri) = (0.5 + draw.next().abs(), draw.next());
            let mut g = SVector::<f64, TERMS>::zeros();
            for t in 0..m {
                g[t] = draw.next();
            }
            let h = Vector3::new(draw.next(), draw.next(), 1.0);
            sums.add(l, w, ri, &g, &h);
            let mut row = DVector::<f64>::zeros(n);
            row.rows_mut(0, m).copy_from(&g.rows(0, m));
            row.rows_mut(m + 3 * l, 3).copy_from(&h);
            whole += w * &row * row.transpose();
            right += w * ri * row;
        }
        // Summed in two halves and merged, as the blocks are.
        let (a, b) = (sums.clone(), Sums::zero(planes));
        let eq = a
            .merge(b)
            .eliminate(m, vec![(Vector3::x(), Vector3::y()); planes]);
        let step = eq.s.clone().lu().solve(&eq.rhs).unwrap();
        let all = whole.lu().solve(&right).unwrap();
        for t in 0..m {
            assert!(
                (step[t] - all[t]).abs() <= 1e-9 * (1.0 + all[t].abs()),
                "term {t}: {} eliminated, {} whole",
                step[t],
                all[t]
            );
        }
        assert_eq!((eq.b.len(), eq.b[0].shape()), (planes, (m, 3)));
    }
}
