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

use std::str::FromStr;

use glam::DVec3;
use nalgebra::{DMatrix, DVector, Matrix3, Matrix4, Matrix4x3, SymmetricEigen, Vector3, Vector4};
use rayon::prelude::*;

use crate::cancel::Cancel;
use crate::cpu::transform::{self as cpu, CpuKernel};
use crate::error::{Error, Result};
use crate::kernel::KernelParams;
use crate::rig::{Pose, Rig};
use crate::sample::{Point, Sample};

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
}

impl Term {
    /// The terms a static scan can fit, the default set.
    pub const ALL: [Term; 4] = [
        Term::TiltX,
        Term::TiltY,
        Term::TiltOffset,
        Term::DistanceOffset,
    ];

    /// The names [`Term::from_str`] takes (and `--fit` lists).
    pub const NAMES: [&'static str; 4] = ["tx", "ty", "tilt_offset", "distance_offset"];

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
        }
    }

    /// Its value in `rig`, in the rig file's units.
    pub fn get(self, rig: &Rig) -> f64 {
        match self {
            Term::TiltX => rig.tilt_translation[0],
            Term::TiltY => rig.tilt_translation[1],
            Term::TiltOffset => rig.tilt_offset,
            Term::DistanceOffset => rig.distance_offset,
        }
    }

    fn set(self, rig: &mut Rig, v: f64) {
        match self {
            Term::TiltX => rig.tilt_translation[0] = v,
            Term::TiltY => rig.tilt_translation[1] = v,
            Term::TiltOffset => rig.tilt_offset = v,
            Term::DistanceOffset => rig.distance_offset = v,
        }
    }

    /// Its unit in `rig`'s file: metres, or the rig's angle unit.
    pub fn unit(self, rig: &Rig) -> &'static str {
        match self {
            Term::TiltOffset => rig.angle_unit().name(),
            _ => "m",
        }
    }

    /// The largest sigma of a term the calibration reports rather than refuses (1 cm; 0.5°),
    /// in the rig's units: beyond it the scan cannot tell the term from the noise.
    fn limit(self, rig: &Rig) -> f64 {
        match self {
            Term::TiltOffset => 0.5f64.to_radians() / rig.angle_unit().to_rad(),
            _ => 0.01,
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
            other => Err(format!(
                "'{other}' is not a term a static scan can fit ({}; the others are not \
                 observable from a static scan)",
                Term::NAMES.join(", ")
            )),
        }
    }
}

/// How to calibrate.
#[derive(Clone, Debug)]
pub struct CalibrateOptions {
    /// The terms to fit (by default all four).
    pub fit: Vec<Term>,
    /// The first plane search's inlier distance, metres: wide enough for the start rig's
    /// errors (several centimetres of bending at room distances).
    pub threshold: f64,
    /// Stops the run.
    pub cancel: Cancel,
}

impl Default for CalibrateOptions {
    fn default() -> Self {
        CalibrateOptions {
            fit: Term::ALL.to_vec(),
            threshold: 0.08,
            cancel: Cancel::default(),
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
pub const NOT_OBSERVABLE: [(&str, &str); 3] = [
    (
        "pan_translation, tilt_translation[2] (tz)",
        "they move the whole cloud rigidly (only tz + pz shifts z), which keeps every plane flat",
    ),
    ("pan_offset", "it turns the whole cloud about z"),
    (
        "pan_scale, tilt_scale and a range scale",
        "they keep planes planar (to first order)",
    ),
];

/// What a calibration found.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Calibration {
    /// The start rig with the fitted values.
    pub rig: Rig,
    /// The fitted terms.
    pub terms: Vec<FittedTerm>,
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
    /// Valid samples read.
    pub samples: usize,
    /// Terms kept from the start rig, and why.
    pub not_observable: Vec<(&'static str, &'static str)>,
}

/// Why a calibration refuses.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CalibrationError {
    /// Too few valid samples to find planes in.
    #[error("the scan has {valid} valid samples: at least {need} are needed to find planes")]
    TooFewSamples {
        /// Valid samples.
        valid: usize,
        /// The least number.
        need: usize,
    },
    /// Too few planes: the scene is not a room of flat surfaces.
    #[error(
        "found {found} plane(s) of at least {min_points} points in the scan: at least {need} \
         are needed (walls, floor, ceiling, table tops): scan a room, not an open space or \
         clutter"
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
        "the points lie {rms:.3} m from their planes after the fit: the surfaces are not flat \
         enough to calibrate against"
    )]
    PoorFit {
        /// RMS distance, metres.
        rms: f64,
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
}

/// [`calibrate`] with the samples `source` yields (held in memory: the fit goes over them
/// many times; 12 bytes a sample).
pub fn calibrate_source(
    source: Box<dyn crate::io::SampleSource + Send>,
    start: &Rig,
    opts: &CalibrateOptions,
) -> Result<Calibration> {
    let mut chunks = crate::stream::Chunks::new(source, crate::stream::DEFAULT_CHUNK, &opts.cancel);
    let info = chunks.info()?.clone();
    let start = start
        .with_header_units(&info.header_units)
        .map_err(|source| Error::RigForInput {
            path: info.path.clone(),
            source,
        })?;
    let mut samples = Vec::new();
    while let Some((chunk, _)) = chunks.next_chunk()? {
        samples.extend_from_slice(&chunk.samples);
        chunks.recycle(chunk);
    }
    calibrate(&samples, &start, opts)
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

/// The valid samples of a calibration and what does not change between iterations.
struct Scan {
    samples: Vec<Sample>,
    /// cos α, sin α, cos β₀, sin β₀, d₀ with the start rig.
    angles: Vec<[f64; 5]>,
}

/// Calibrates `start` from `samples` (raw, in `start`'s units), fitting `opts.fit`.
pub fn calibrate(samples: &[Sample], start: &Rig, opts: &CalibrateOptions) -> Result<Calibration> {
    if opts.fit.is_empty() {
        return Err(CalibrationError::NothingToFit.into());
    }
    // The fit is in the scanner's frame: a pose moves planes rigidly.
    let start_frame = Rig {
        pose: Pose::default(),
        ..start.clone()
    };
    let limits = KernelParams::new(start).limits;
    let valid: Vec<Sample> = samples
        .iter()
        .filter(|s| limits.code(s) == 0)
        .copied()
        .collect();
    const NEED: usize = 1000;
    if valid.len() < NEED {
        return Err(CalibrationError::TooFewSamples {
            valid: valid.len(),
            need: NEED,
        }
        .into());
    }
    let angles = valid
        .par_iter()
        .map(|s| {
            let (d, a, b) = start_frame.physical(s);
            let ((sa, ca), (sb, cb)) = (a.sin_cos(), b.sin_cos());
            [ca, sa, cb, sb, d]
        })
        .collect();
    let scan = Scan {
        samples: valid,
        angles,
    };
    let mut fit = Fit::new(&scan, &start_frame, &opts.fit);
    let min_points = (scan.samples.len() / 50).max(200);
    // Planes in the start cloud with the wide threshold, then twice in the fitted cloud with a
    // narrower one.
    let mut tau = opts.threshold;
    for round in 0..3 {
        opts.cancel.check()?;
        let points = fit.points(&fit.theta);
        let planes = find_planes(&points, tau, min_points);
        if planes.len() < 3 {
            return Err(CalibrationError::TooFewPlanes {
                found: planes.len(),
                need: 3,
                min_points,
            }
            .into());
        }
        let labels = assign(&points, &planes, tau);
        fit.labels = labels;
        fit.nplanes = planes.len();
        fit.solve(&opts.cancel, round == 0)?;
        tau = (6.0 * fit.noise).max(0.005).min(tau);
    }
    fit.report(start)
}

/// The state of the fit.
struct Fit<'a> {
    scan: &'a Scan,
    start: &'a Rig,
    terms: &'a [Term],
    /// The terms' current values.
    theta: Vec<f64>,
    /// Each point's plane (`u32::MAX`: none).
    labels: Vec<u32>,
    nplanes: usize,
    /// Each point's weight from the last iteration.
    weights: Vec<f64>,
    /// The robust noise estimate, metres.
    noise: f64,
    /// S⁻¹ · s², the covariance of the terms.
    covariance: Option<DMatrix<f64>>,
    /// The planes of the last iteration.
    planes: Vec<(Vector3<f64>, f64)>,
}

impl<'a> Fit<'a> {
    fn new(scan: &'a Scan, start: &'a Rig, terms: &'a [Term]) -> Fit<'a> {
        Fit {
            scan,
            start,
            terms,
            theta: terms.iter().map(|t| t.get(start)).collect(),
            labels: Vec::new(),
            nplanes: 0,
            weights: vec![1.0; scan.samples.len()],
            noise: f64::INFINITY,
            covariance: None,
            planes: Vec::new(),
        }
    }

    fn rig(&self, theta: &[f64]) -> Rig {
        let mut rig = self.start.clone();
        for (t, v) in self.terms.iter().zip(theta) {
            t.set(&mut rig, *v);
        }
        rig
    }

    /// The points of every sample with the rig of `theta`: the CPU transform kernel.
    fn points(&self, theta: &[f64]) -> Vec<Point> {
        let k = KernelParams::new(&self.rig(theta));
        let mut out = vec![Point::default(); self.scan.samples.len()];
        cpu::transform(CpuKernel::Fastest, &k, &self.scan.samples, &mut out);
        out
    }

    /// Each plane's weighted total-least-squares fit to its points.
    fn fit_planes(&self, points: &[Point], weights: &[f64]) -> Vec<(Vector3<f64>, f64)> {
        let mut acc = vec![(0.0f64, Vector3::zeros(), Matrix3::zeros()); self.nplanes];
        for ((p, &l), &w) in points.iter().zip(&self.labels).zip(weights) {
            if l == u32::MAX || w == 0.0 {
                continue;
            }
            let x = Vector3::new(p.x as f64, p.y as f64, p.z as f64);
            let a = &mut acc[l as usize];
            a.0 += w;
            a.1 += w * x;
            a.2 += w * x * x.transpose();
        }
        acc.into_iter()
            .map(|(w, sum, outer)| plane_from_moments(w, sum, outer))
            .collect()
    }

    /// The beam's direction at each sample with the terms' current values, in the
    /// scanner's frame.
    fn beam(&self, i: usize, shift: (f64, f64)) -> Vector3<f64> {
        let [ca, sa, cb0, sb0, _] = self.scan.angles[i];
        let (sd, cd) = shift;
        let (cb, sb) = (cb0 * cd - sb0 * sd, sb0 * cd + cb0 * sd);
        Vector3::new(ca * cb, sa * cb, sb)
    }

    /// sin and cos of the tilt offset's change from the start rig, radians.
    fn tilt_shift(&self, theta: &[f64]) -> (f64, f64) {
        let to_rad = self.start.angle_unit().to_rad();
        self.terms
            .iter()
            .position(|t| *t == Term::TiltOffset)
            .map_or(0.0, |k| {
                (theta[k] - Term::TiltOffset.get(self.start)) * to_rad
            })
            .sin_cos()
    }

    /// Each point's residual as a range error: how far along its beam the point lies from
    /// its plane (point-to-plane distance over the cosine of the incidence), which has the
    /// rangefinder's noise whatever the angle; NaN for points on no plane or hitting it at a
    /// grazing angle (cosine below [`GRAZING`]).
    fn residuals(
        &self,
        theta: &[f64],
        points: &[Point],
        planes: &[(Vector3<f64>, f64)],
    ) -> Vec<f64> {
        let shift = self.tilt_shift(theta);
        (0..points.len())
            .into_par_iter()
            .with_min_len(4096)
            .map(|i| {
                let l = self.labels[i];
                if l == u32::MAX {
                    return f64::NAN;
                }
                let (n, c) = &planes[l as usize];
                let q = n.dot(&self.beam(i, shift));
                if q.abs() < GRAZING {
                    return f64::NAN;
                }
                let p = &points[i];
                (n.x * p.x as f64 + n.y * p.y as f64 + n.z * p.z as f64 + c) / q
            })
            .collect()
    }

    /// Gauss–Newton on the terms and the planes together (the planes eliminated from the
    /// terms' equations by a Schur complement, then stepped themselves), with Tukey weights
    /// (Huber in the first iterations of the first round), from planes fitted to the points
    /// by least squares.
    fn solve(&mut self, cancel: &Cancel, first_round: bool) -> Result<()> {
        let m = self.terms.len();
        let all: Vec<f64> = self
            .labels
            .iter()
            .map(|&l| if l == u32::MAX { 0.0 } else { 1.0 })
            .collect();
        let points = self.points(&self.theta);
        self.planes = self.fit_planes(&points, &all);
        for iteration in 0..50 {
            cancel.check()?;
            let points = self.points(&self.theta);
            let r = self.residuals(&self.theta, &points, &self.planes);
            self.noise = robust_scale(&r);
            let huber = first_round && iteration < 3;
            self.weights = r.iter().map(|&r| weight(r, self.noise, huber)).collect();
            let eq = self.normal_equations(&points, &r, &self.weights);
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
            self.covariance = Some(self.covariance(&points, &r, m));
            let sigmas: Vec<f64> = (0..m)
                .map(|k| {
                    self.covariance
                        .as_ref()
                        .map_or(1.0, |c| c[(k, k)].max(0.0).sqrt())
                })
                .collect();
            // Halve the step while it makes the robust cost worse.
            let cost = |theta: &[f64], planes: &[(Vector3<f64>, f64)]| {
                self.residuals(theta, &self.points(theta), planes)
                    .iter()
                    .filter(|r| r.is_finite())
                    .map(|&r| rho(r, self.noise, huber))
                    .sum::<f64>()
            };
            let now = cost(&self.theta, &self.planes);
            let mut scale = 1.0;
            let mut next = (self.theta.clone(), self.planes.clone());
            for _ in 0..8 {
                let theta: Vec<f64> = self
                    .theta
                    .iter()
                    .zip(step.iter())
                    .map(|(t, d)| t + scale * d)
                    .collect();
                let planes: Vec<(Vector3<f64>, f64)> = self
                    .planes
                    .iter()
                    .zip(&plane_steps)
                    .zip(&eq.bases)
                    .map(|(((n, c), d), (u, v))| {
                        (
                            (n + scale * (d.x * u + d.y * v)).normalize(),
                            c + scale * d.z,
                        )
                    })
                    .collect();
                let better = cost(&theta, &planes) <= now;
                next = (theta, planes);
                if better {
                    break;
                }
                scale *= 0.5;
            }
            let moved = step
                .iter()
                .zip(&sigmas)
                .map(|(d, s)| (scale * d).abs() / s.max(1e-12))
                .fold(0.0f64, f64::max);
            (self.theta, self.planes) = next;
            if moved < 1e-3 && !(huber && iteration < 2) {
                break;
            }
        }
        Ok(())
    }

    /// The covariance of the terms: Huber's estimate for an M-estimator,
    /// `Σψ(r)²/(n − p) / (Σψ′(r)/n)² · S₁⁻¹`, with `S₁` the unweighted normal matrix (planes
    /// eliminated) of the points the fit weighs.
    fn covariance(&self, points: &[Point], r: &[f64], m: usize) -> DMatrix<f64> {
        let used: Vec<f64> = self
            .weights
            .iter()
            .map(|&w| if w > 0.0 { 1.0 } else { 0.0 })
            .collect();
        let eq = self.normal_equations(points, r, &used);
        let s = self.noise;
        let (mut psi2, mut dpsi, mut n) = (0.0, 0.0, 0.0);
        for (&ri, &w) in r.iter().zip(&self.weights) {
            if w > 0.0 && ri.is_finite() {
                let u = ri / s;
                let psi = u * w;
                psi2 += psi * psi;
                dpsi += psi_prime(u);
                n += 1.0;
            }
        }
        let dof = (n - m as f64 - 3.0 * self.nplanes as f64).max(1.0);
        let factor = s * s * (psi2 / dof) / (dpsi / n).powi(2);
        eq.s.try_inverse().map_or_else(
            || DMatrix::from_element(m, m, f64::INFINITY),
            |i| i * factor,
        )
    }

    /// The weighted normal equations of the residuals `r`: the terms' matrix with the planes
    /// eliminated (`S`), its right side, and each plane's blocks.
    fn normal_equations(&self, points: &[Point], r: &[f64], weights: &[f64]) -> Equations {
        let m = self.terms.len();
        let np = self.nplanes;
        let planes = &self.planes;
        // Fixed-size blocks (at most four terms; the unused rows stay zero), so that the
        // sums over a million points allocate nothing.
        #[derive(Clone)]
        struct Acc {
            a: Matrix4<f64>,
            g: Vector4<f64>,
            b: Vec<Matrix4x3<f64>>,
            c: Vec<Matrix3<f64>>,
            e: Vec<Vector3<f64>>,
        }
        let zero = || Acc {
            a: Matrix4::zeros(),
            g: Vector4::zeros(),
            b: vec![Matrix4x3::zeros(); np],
            c: vec![Matrix3::zeros(); np],
            e: vec![Vector3::zeros(); np],
        };
        // Each plane's tangent basis, for the derivatives by its normal's two free directions.
        let bases: Vec<(Vector3<f64>, Vector3<f64>)> =
            planes.iter().map(|(n, _)| tangent_basis(n)).collect();
        let to_rad = self.start.angle_unit().to_rad();
        let shift = self.tilt_shift(&self.theta);
        let dist_shift = self
            .terms
            .iter()
            .position(|t| *t == Term::DistanceOffset)
            .map_or(0.0, |k| {
                self.theta[k] - Term::DistanceOffset.get(self.start)
            });
        // Per block of points a local sum, added up at the end (a by-value fold would move the
        // sums once a point).
        const BLOCK: usize = 8192;
        let acc = (0..points.len().div_ceil(BLOCK))
            .into_par_iter()
            .map(|block| {
                let mut acc = zero();
                for i in block * BLOCK..((block + 1) * BLOCK).min(points.len()) {
                    let (l, w, ri) = (self.labels[i], weights[i], r[i]);
                    if l == u32::MAX || w == 0.0 || !ri.is_finite() {
                        continue;
                    }
                    let l = l as usize;
                    let [ca, sa, _, _, d0] = self.scan.angles[i];
                    let beam = self.beam(i, shift);
                    let (cb, sb) = ((beam.x * beam.x + beam.y * beam.y).sqrt(), beam.z);
                    let d = d0 + dist_shift;
                    let (n, _) = &planes[l];
                    // The residual is e = (n · x + c) / q with q = n · beam: its exact derivatives
                    // (q changes with the tilt and with the normal; leaving that out would bias
                    // the fit by a multiple of the noise's variance).
                    let q = n.dot(&beam);
                    let d_beam = to_rad * Vector3::new(-ca * sb, -sa * sb, cb);
                    let mut g = Vector4::<f64>::zeros();
                    for (k, t) in self.terms.iter().enumerate() {
                        g[k] = match t {
                            Term::TiltX => n.dot(&Vector3::new(ca, sa, 0.0)) / q,
                            Term::TiltY => n.dot(&Vector3::new(-sa, ca, 0.0)) / q,
                            Term::TiltOffset => n.dot(&d_beam) * (d - ri) / q,
                            Term::DistanceOffset => 1.0,
                        };
                    }
                    let p = &points[i];
                    let x = Vector3::new(p.x as f64, p.y as f64, p.z as f64);
                    let (u, v) = &bases[l];
                    let h = Vector3::new(
                        u.dot(&x) - ri * u.dot(&beam),
                        v.dot(&x) - ri * v.dot(&beam),
                        1.0,
                    ) / q;
                    let wg = w * g;
                    acc.a += wg * g.transpose();
                    acc.g += ri * wg;
                    acc.b[l] += wg * h.transpose();
                    acc.c[l] += w * h * h.transpose();
                    acc.e[l] += w * ri * h;
                }
                acc
            })
            .reduce(zero, |mut x, y| {
                x.a += y.a;
                x.g += y.g;
                for j in 0..np {
                    x.b[j] += y.b[j];
                    x.c[j] += y.c[j];
                    x.e[j] += y.e[j];
                }
                x
            });
        let mut s = acc.a;
        let mut rhs = acc.g;
        for j in 0..np {
            let Some(ci) = acc.c[j].try_inverse() else {
                continue;
            };
            let bc = acc.b[j] * ci;
            s -= bc * acc.b[j].transpose();
            rhs -= bc * acc.e[j];
        }
        Equations {
            s: s.view((0, 0), (m, m)).into_owned(),
            rhs: DVector::from_column_slice(&rhs.as_slice()[..m]),
            b: acc
                .b
                .iter()
                .map(|b| DMatrix::from_fn(m, 3, |i, k| b[(i, k)]))
                .collect(),
            c: acc.c,
            e: acc.e,
            bases,
        }
    }

    fn report(&self, start: &Rig) -> Result<Calibration> {
        let points = self.points(&self.theta);
        let planes = self.planes.clone();
        let r = self.residuals(&self.theta, &points, &planes);
        let used: Vec<usize> = (0..r.len()).filter(|&i| self.weights[i] > 0.0).collect();
        // RMS point-to-plane distances (the residuals of the fit are range errors).
        let rms = |points: &[Point], planes: &[(Vector3<f64>, f64)]| {
            let s: f64 = used
                .iter()
                .map(|&i| {
                    let (n, c) = &planes[self.labels[i] as usize];
                    let p = &points[i];
                    (n.x * p.x as f64 + n.y * p.y as f64 + n.z * p.z as f64 + c).powi(2)
                })
                .sum();
            (s / used.len().max(1) as f64).sqrt()
        };
        let rms_after = rms(&points, &planes);
        let before_theta: Vec<f64> = self.terms.iter().map(|t| t.get(start)).collect();
        let before = self.points(&before_theta);
        let before_planes = self.fit_planes(&before, &self.weights);
        let rms_before = rms(&before, &before_planes);
        let plane_fits: Vec<PlaneFit> = (0..self.nplanes)
            .map(|j| {
                let on: Vec<f64> = used
                    .iter()
                    .filter(|&&i| self.labels[i] == j as u32)
                    .map(|&i| r[i])
                    .collect();
                let (n, c) = planes[j];
                PlaneFit {
                    normal: [n.x, n.y, n.z],
                    offset: c,
                    points: on.len(),
                    rms: (on.iter().map(|r| r * r).sum::<f64>() / on.len().max(1) as f64).sqrt(),
                }
            })
            .collect();
        if rms_after > 0.03 {
            return Err(CalibrationError::PoorFit { rms: rms_after }.into());
        }
        let covariance = self.covariance.clone();
        let mut terms = Vec::new();
        for (k, t) in self.terms.iter().enumerate() {
            let sigma = covariance
                .as_ref()
                .map_or(f64::INFINITY, |c| c[(k, k)].max(0.0).sqrt());
            let limit = t.limit(start);
            // NaN or infinite (a singular fit) is refused too.
            if sigma.is_nan() || sigma > limit {
                return Err(CalibrationError::PoorlyConditioned {
                    key: t.key(),
                    sigma,
                    limit,
                    unit: t.unit(start),
                    planes: self.nplanes,
                    why: spread(&planes),
                }
                .into());
            }
            terms.push(FittedTerm {
                term: *t,
                start: t.get(start),
                value: self.theta[k],
                sigma,
            });
        }
        let mut rig = start.clone();
        for t in &terms {
            t.term.set(&mut rig, t.value);
        }
        Ok(Calibration {
            rig,
            terms,
            rms_before,
            rms_after,
            noise: self.noise,
            planes: plane_fits,
            points: used.len(),
            samples: self.scan.samples.len(),
            not_observable: NOT_OBSERVABLE.to_vec(),
        })
    }
}

/// Words on what the planes' normals lack, for a refusal.
fn spread(planes: &[(Vector3<f64>, f64)]) -> String {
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

/// The plane `n · x + c = 0` of the weighted points whose weight sum, weighted sum and
/// weighted outer products are given: the normal is the eigenvector of the least eigenvalue
/// of their covariance.
fn plane_from_moments(w: f64, sum: Vector3<f64>, outer: Matrix3<f64>) -> (Vector3<f64>, f64) {
    if w <= 0.0 {
        return (Vector3::z(), 0.0);
    }
    let mean = sum / w;
    let cov = outer / w - mean * mean.transpose();
    let eig = SymmetricEigen::new(cov);
    let k = eig.eigenvalues.imin();
    let n: Vector3<f64> = eig.eigenvectors.column(k).into();
    (n, -n.dot(&mean))
}

/// Two unit vectors that complete `n` to an orthonormal basis.
fn tangent_basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let a = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = n.cross(&a).normalize();
    (u, n.cross(&u))
}

/// The least cosine of the incidence at which a point counts: at grazing angles a range error
/// moves a point far along its plane and hardly off it, and mixed returns abound.
const GRAZING: f64 = 0.15;

/// 1.4826 × the median absolute residual: the noise's sigma, robust to outliers.
fn robust_scale(r: &[f64]) -> f64 {
    let mut a: Vec<f64> = r
        .iter()
        .filter(|x| x.is_finite())
        .map(|x| x.abs())
        .collect();
    if a.is_empty() {
        return 1.0;
    }
    let mid = a.len() / 2;
    let (_, median, _) = a.select_nth_unstable_by(mid, f64::total_cmp);
    (1.4826 * *median).max(1e-6)
}

/// Tukey's biweight constant (95% efficient at Gaussian noise), and Huber's.
const TUKEY: f64 = 4.685;
const HUBER: f64 = 1.345;

/// The IRLS weight of residual `r` at scale `s`.
fn weight(r: f64, s: f64, huber: bool) -> f64 {
    if !r.is_finite() {
        return 0.0;
    }
    let u = r.abs() / s;
    if huber {
        if u <= HUBER {
            1.0
        } else {
            HUBER / u
        }
    } else if u < TUKEY {
        let t = 1.0 - (u / TUKEY).powi(2);
        t * t
    } else {
        0.0
    }
}

/// ψ′ at `u` (residual over scale) of the loss the weights come from (Tukey's).
fn psi_prime(u: f64) -> f64 {
    if u.abs() < TUKEY {
        let t = (u / TUKEY).powi(2);
        (1.0 - t) * (1.0 - 5.0 * t)
    } else {
        0.0
    }
}

/// The robust loss of `r` at scale `s`.
fn rho(r: f64, s: f64, huber: bool) -> f64 {
    let u = r.abs() / s;
    if huber {
        if u <= HUBER {
            0.5 * u * u
        } else {
            HUBER * u - 0.5 * HUBER * HUBER
        }
    } else if u < TUKEY {
        let t = 1.0 - (u / TUKEY).powi(2);
        TUKEY * TUKEY / 6.0 * (1.0 - t * t * t)
    } else {
        TUKEY * TUKEY / 6.0
    }
}

/// Planes in the cloud, largest first: sequential RANSAC on a subsample, each hypothesis
/// from three points near one another (so that small surfaces are found as well as walls),
/// refined by a least-squares fit to its inliers.
fn find_planes(points: &[Point], tau: f64, min_points: usize) -> Vec<(Vector3<f64>, f64)> {
    const SUBSAMPLE: usize = 40_000;
    const MAX_PLANES: usize = 24;
    const CELL: f64 = 0.3;
    let stride = (points.len() / SUBSAMPLE).max(1);
    let pts: Vec<DVec3> = points
        .iter()
        .step_by(stride)
        .map(|p| DVec3::new(p.x as f64, p.y as f64, p.z as f64))
        .filter(|p| p.is_finite())
        .collect();
    let need = (min_points / stride).max(30);
    let mut active = vec![true; pts.len()];
    let mut rng = SplitMix(0x5eed_1234_abcd);
    let mut planes = Vec::new();
    let cell = |p: DVec3| {
        (
            (p.x / CELL).floor() as i32,
            (p.y / CELL).floor() as i32,
            (p.z / CELL).floor() as i32,
        )
    };
    while planes.len() < MAX_PLANES {
        let idx: Vec<usize> = (0..pts.len()).filter(|&i| active[i]).collect();
        if idx.len() < need {
            break;
        }
        let mut grid: std::collections::HashMap<(i32, i32, i32), Vec<usize>> = Default::default();
        for &i in &idx {
            grid.entry(cell(pts[i])).or_default().push(i);
        }
        let mut best: Option<(usize, DVec3, f64)> = None;
        let mut near = Vec::new();
        for _ in 0..400 {
            let i = idx[rng.below(idx.len())];
            let (cx, cy, cz) = cell(pts[i]);
            near.clear();
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        if let Some(v) = grid.get(&(cx + dx, cy + dy, cz + dz)) {
                            near.extend_from_slice(v);
                        }
                    }
                }
            }
            if near.len() < 3 {
                continue;
            }
            let (j, k) = (near[rng.below(near.len())], near[rng.below(near.len())]);
            let normal = (pts[j] - pts[i]).cross(pts[k] - pts[i]);
            if normal.length() < 1e-4 {
                continue;
            }
            let n = normal.normalize();
            let c = -n.dot(pts[i]);
            let count = idx
                .iter()
                .filter(|&&q| (n.dot(pts[q]) + c).abs() < tau)
                .count();
            if best.is_none_or(|b| count > b.0) {
                best = Some((count, n, c));
            }
        }
        let Some((count, n, c)) = best else { break };
        if count < need {
            break;
        }
        // Refine by least squares on the inliers, then take them out.
        let inliers: Vec<usize> = idx
            .iter()
            .copied()
            .filter(|&q| (n.dot(pts[q]) + c).abs() < tau)
            .collect();
        let (mut w, mut sum, mut outer) = (0.0, Vector3::zeros(), Matrix3::zeros());
        for &q in &inliers {
            let x = Vector3::new(pts[q].x, pts[q].y, pts[q].z);
            w += 1.0;
            sum += x;
            outer += x * x.transpose();
        }
        let (n, c) = plane_from_moments(w, sum, outer);
        let n3 = DVec3::new(n.x, n.y, n.z);
        for &q in &idx {
            if (n3.dot(pts[q]) + c).abs() < tau {
                active[q] = false;
            }
        }
        planes.push((n, c));
    }
    planes
}

/// Each point's plane: the nearest within `tau`, unless another is also within it (points
/// at corners and edges are left out); `u32::MAX` for none.
fn assign(points: &[Point], planes: &[(Vector3<f64>, f64)], tau: f64) -> Vec<u32> {
    points
        .par_iter()
        .map(|p| {
            let x = Vector3::new(p.x as f64, p.y as f64, p.z as f64);
            let mut within = planes
                .iter()
                .enumerate()
                .map(|(j, (n, c))| (j, (n.dot(&x) + c).abs()))
                .filter(|(_, d)| *d < tau);
            match (within.next(), within.next()) {
                (Some((j, _)), None) => j as u32,
                _ => u32::MAX,
            }
        })
        .collect()
}

/// A small deterministic generator for RANSAC's picks (splitmix64), so that a calibration
/// gives the same answer every time.
struct SplitMix(u64);

impl SplitMix {
    fn below(&mut self, n: usize) -> usize {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z % n as u64) as usize
    }
}

impl From<CalibrationError> for Error {
    fn from(e: CalibrationError) -> Error {
        Error::Calibration(e)
    }
}
