//! The fit: Gauss–Newton on each point's range error from its plane, the planes eliminated by a
//! Schur complement, with robust weights, and the covariance of the terms.
//!
//! Memory: per valid sample the fit holds the sample (12 bytes), the sines and cosines of its
//! start angles (16), its plane (4), its weight (4) and its residual (4): 40 bytes. Points are
//! never held for the whole scan: each pass transforms its block of samples with the CPU
//! kernel (the points every conversion writes) into a small buffer of its own, and the plane
//! search looks at a fixed subsample.

use nalgebra::{DMatrix, DVector, Matrix3, Matrix4, Matrix4x3, SymmetricEigen, Vector3, Vector4};
use rayon::prelude::*;

use super::planes::{assign, find_planes};
use super::planes::{plane_from_moments, tangent_basis};
use super::robust::{psi_prime, rho, robust_scale, weight};
use super::{
    CalibrateOptions, Calibration, CalibrationError, FittedTerm, PlaneFit, Term, NOT_OBSERVABLE,
};
use crate::cancel::Cancel;
use crate::cpu::transform::{transform_serial, CpuKernel};
use crate::error::Result;
use crate::kernel::KernelParams;
use crate::rig::{Pose, Rig};
use crate::sample::{Point, Sample};

/// Samples per block of a pass (a block's points are 48 KiB, in a core's cache).
const BLOCK: usize = 4096;

/// The plane search looks at about this many points, spread over the whole scan: RANSAC's
/// hypotheses need no more, and the fit itself weighs every sample.
pub(super) const PLANE_SEARCH: usize = 40_000;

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
    /// cos α, sin α, cos β₀, sin β₀ with the start rig (f32: the beam's direction to 1e-7,
    /// a micrometre at 10 m).
    trig: Vec<[f32; 4]>,
}

/// The least cosine of the incidence at which a point counts: at grazing angles a range error
/// moves a point far along its plane and hardly off it, and mixed returns abound.
const GRAZING: f64 = 0.15;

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

/// Calibrates `start` from its valid `samples` ([`super::calibrate`]), which it takes and
/// holds as they are.
pub(super) fn run(
    samples: Vec<Sample>,
    start: &Rig,
    opts: &CalibrateOptions,
) -> Result<Calibration> {
    // The fit is in the scanner's frame: a pose moves planes rigidly.
    let start_frame = Rig {
        pose: Pose::default(),
        ..start.clone()
    };
    let mut trig = Vec::new();
    trig.try_reserve_exact(samples.len())
        .map_err(|_| out_of_memory(samples.len()))?;
    samples
        .par_iter()
        .map(|s| {
            let (_, a, b) = start_frame.physical(s);
            let ((sa, ca), (sb, cb)) = (a.sin_cos(), b.sin_cos());
            [ca as f32, sa as f32, cb as f32, sb as f32]
        })
        .collect_into_vec(&mut trig);
    let scan = Scan { samples, trig };
    let mut fit = Fit::new(&scan, &start_frame, &opts.fit)?;
    let min_points = (scan.samples.len() / 50).max(200);
    // A pass: planes in the cloud with the wide threshold, then in the fitted cloud with a
    // narrower one. A start far off (a tilt zero tens of degrees away) can settle on pieces
    // of the room's surfaces and a fit that cannot straighten them: the next pass, from the
    // fitted cloud with the wide threshold again, must land within a sigma of each term of
    // the one before, or the fit did not converge.
    const PASSES: usize = 3;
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
            let planes = fit.find_planes(tau, min_points);
            if planes.len() < 3 {
                return Err(CalibrationError::TooFewPlanes {
                    found: planes.len(),
                    need: 3,
                    min_points,
                }
                .into());
            }
            fit.nplanes = planes.len();
            fit.assign(&planes, tau);
            fit.solve(&opts.cancel, pass == 0 && round == 0)?;
            tau = (6.0 * fit.noise).max(0.005).min(tau);
        }
        if let Some(before) = &previous {
            let moved = fit.moved_since(before);
            if moved <= 1.0 {
                break;
            }
            if pass + 1 == PASSES {
                return Err(fit.not_converged(format!(
                    "two passes of plane search and fit still disagree by {moved:.1} sigma"
                )));
            }
        }
        previous = Some(fit.theta.clone());
    }
    if let Some(p) = &opts.progress {
        p(total, total);
    }
    fit.check_converged(local_noise(&scan, &start_frame))?;
    fit.report(start)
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
    planes: Vec<(Vector3<f64>, f64)>,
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

    /// Runs `f(first sample, points)` on every block of samples, in parallel, with the points
    /// of the rig of `theta` (the CPU transform kernel), and gathers what it returns.
    fn blocks<T: Send>(&self, theta: &[f64], f: impl Fn(usize, &[Point]) -> T + Sync) -> Vec<T> {
        let k = KernelParams::new(&self.rig(theta));
        self.scan
            .samples
            .par_chunks(BLOCK)
            .enumerate()
            .map_init(
                || vec![Point::default(); BLOCK],
                |points, (b, samples)| {
                    let points = &mut points[..samples.len()];
                    transform_serial(CpuKernel::Fastest, &k, samples, points);
                    f(b * BLOCK, points)
                },
            )
            .collect()
    }

    /// The planes of the cloud at the current values, found in a subsample of it.
    fn find_planes(&self, tau: f64, min_points: usize) -> Vec<(Vector3<f64>, f64)> {
        let stride = (self.scan.samples.len() / PLANE_SEARCH).max(1);
        let few: Vec<Sample> = self.scan.samples.iter().step_by(stride).copied().collect();
        let k = KernelParams::new(&self.rig(&self.theta));
        let mut points = vec![Point::default(); few.len()];
        crate::cpu::transform::transform(CpuKernel::Fastest, &k, &few, &mut points);
        find_planes(&points, tau, (min_points / stride).max(30))
    }

    /// Each sample's plane at the current values.
    fn assign(&mut self, planes: &[(Vector3<f64>, f64)], tau: f64) {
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
    fn fit_planes(&self, theta: &[f64], how: Weights) -> Vec<(Vector3<f64>, f64)> {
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

    /// The beam's direction at sample `i` with the tilt shifted by `shift` (its sine and
    /// cosine) from the start rig's, in the scanner's frame.
    fn beam(&self, i: usize, shift: (f64, f64)) -> Vector3<f64> {
        let [ca, sa, cb0, sb0] = self.scan.trig[i].map(f64::from);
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

    /// Sample `i`'s residual as a range error: how far along its beam its point `p` lies from
    /// its plane (point-to-plane distance over the cosine of the incidence), which has the
    /// rangefinder's noise whatever the angle; NaN for a sample on no plane or hitting it at a
    /// grazing angle (cosine below [`GRAZING`]).
    fn residual(
        &self,
        i: usize,
        p: &Point,
        planes: &[(Vector3<f64>, f64)],
        shift: (f64, f64),
    ) -> f64 {
        let l = self.labels[i];
        if l == u32::MAX {
            return f64::NAN;
        }
        let (n, c) = &planes[l as usize];
        let q = n.dot(&self.beam(i, shift));
        if q.abs() < GRAZING {
            return f64::NAN;
        }
        (n.x * p.x as f64 + n.y * p.y as f64 + n.z * p.z as f64 + c) / q
    }

    /// Every sample's residual at the current values, into `self.residuals`.
    fn update_residuals(&mut self) {
        let shift = self.tilt_shift(&self.theta);
        let planes = &self.planes;
        let blocks = self.blocks(&self.theta, |first, points| {
            points
                .iter()
                .enumerate()
                .map(|(j, p)| self.residual(first + j, p, planes, shift) as f32)
                .collect::<Vec<f32>>()
        });
        for (dst, src) in self.residuals.chunks_mut(BLOCK).zip(blocks) {
            dst.copy_from_slice(&src);
        }
    }

    /// The largest change of a term from `before`, in its sigmas.
    fn moved_since(&self, before: &[f64]) -> f64 {
        self.theta
            .iter()
            .zip(before)
            .enumerate()
            .map(|(k, (now, then))| {
                let sigma = self
                    .covariance
                    .as_ref()
                    .map_or(f64::INFINITY, |c| c[(k, k)].max(0.0).sqrt());
                (now - then).abs() / sigma.max(1e-12)
            })
            .fold(0.0, f64::max)
    }

    /// The refusal of a fit that did not converge, with what it used.
    fn not_converged(&self, why: String) -> crate::Error {
        let used = self.weights.iter().filter(|&&w| w > 0.0).count();
        CalibrationError::NotConverged {
            why,
            used,
            samples: self.scan.samples.len(),
        }
        .into()
    }

    /// Refuses a fit that converged on the wrong surfaces: points farther from their planes
    /// than neighbouring samples are from each other (the fit's noise against `local`, the
    /// noise the scan itself shows), or a term outside any physical bracket.
    fn check_converged(&self, local: f64) -> Result<()> {
        // With every observable term free, a converged fit leaves the noise: much more, and it
        // settled on the wrong surfaces. (A subset leaves what the others bend, which is the
        // user's choice.)
        let all_free = Term::ALL.iter().all(|t| self.terms.contains(t));
        if all_free && self.noise > 2.5 * local {
            return Err(self.not_converged(format!(
                "its points lie {:.1} mm from their planes (robust sigma) where neighbouring \
                 samples agree to {:.1} mm",
                self.noise * 1e3,
                local * 1e3
            )));
        }
        for (t, v) in self.terms.iter().zip(&self.theta) {
            if let Some(bracket) = t.bracket() {
                if v.abs() > bracket {
                    return Err(self.not_converged(format!(
                        "{} = {v:.3} m is beyond any bracket (at most {bracket} m)",
                        t.key()
                    )));
                }
            }
        }
        Ok(())
    }

    /// The robust cost of the rig of `theta` and `planes` at scale `s`.
    fn cost(&self, theta: &[f64], planes: &[(Vector3<f64>, f64)], huber: bool) -> f64 {
        let shift = self.tilt_shift(theta);
        self.blocks(theta, |first, points| {
            points
                .iter()
                .enumerate()
                .map(|(j, p)| self.residual(first + j, p, planes, shift))
                .filter(|r| r.is_finite())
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
        for iteration in 0..50 {
            cancel.check()?;
            self.update_residuals();
            self.noise = robust_scale(&self.residuals);
            let huber = first_round && iteration < 3;
            let noise = self.noise;
            self.weights
                .par_iter_mut()
                .zip(&self.residuals)
                .for_each(|(w, &r)| *w = weight(r as f64, noise, huber) as f32);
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
            self.covariance = Some(self.covariance(m));
            let sigmas: Vec<f64> = (0..m)
                .map(|k| {
                    self.covariance
                        .as_ref()
                        .map_or(1.0, |c| c[(k, k)].max(0.0).sqrt())
                })
                .collect();
            // Halve the step while it makes the robust cost worse.
            let now = self.cost(&self.theta, &self.planes, huber);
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
                let better = self.cost(&theta, &planes, huber) <= now;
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
        // The residuals and weights of the values the fit ends with.
        self.update_residuals();
        Ok(())
    }

    /// The covariance of the terms: Huber's estimate for an M-estimator,
    /// `Σψ(r)²/(n − p) / (Σψ′(r)/n)² · S₁⁻¹`, with `S₁` the unweighted normal matrix (planes
    /// eliminated) of the points the fit weighs.
    fn covariance(&self, m: usize) -> DMatrix<f64> {
        let eq = self.normal_equations(Weights::Used);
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
        let factor = s * s * (psi2 / dof) / (dpsi / n).powi(2);
        eq.s.try_inverse().map_or_else(
            || DMatrix::from_element(m, m, f64::INFINITY),
            |i| i * factor,
        )
    }

    /// The normal equations of the residuals at the current values, weighed `how`: the
    /// terms' matrix with the planes eliminated (`S`), its right side, and each plane's blocks.
    fn normal_equations(&self, how: Weights) -> Equations {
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
        let acc = self
            .blocks(&self.theta, |first, points| {
                let mut acc = zero();
                for (j, p) in points.iter().enumerate() {
                    let i = first + j;
                    let (w, ri) = (self.weight_of(i, how), self.residuals[i] as f64);
                    if w == 0.0 || !ri.is_finite() {
                        continue;
                    }
                    let l = self.labels[i] as usize;
                    let [ca, sa, _, _] = self.scan.trig[i].map(f64::from);
                    let beam = self.beam(i, shift);
                    let (cb, sb) = ((beam.x * beam.x + beam.y * beam.y).sqrt(), beam.z);
                    let d =
                        self.start.distance_m(self.scan.samples[i].distance as f64) + dist_shift;
                    let (n, _) = &planes[l];
                    // The residual is e = (n · x + c) / q with q = n · beam: its exact
                    // derivatives (q changes with the tilt and with the normal; leaving that out
                    // would bias the fit by a multiple of the noise's variance).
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
            .into_iter()
            .fold(zero(), |mut x, y| {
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

    /// The RMS point-to-plane distance (the residuals of the fit are range errors) of the
    /// samples the fit weighs, with the rig of `theta` and `planes`; and their number.
    fn rms(&self, theta: &[f64], planes: &[(Vector3<f64>, f64)]) -> (f64, usize) {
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

    fn report(&self, start: &Rig) -> Result<Calibration> {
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
            points: used,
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
