//! The fit: Gauss–Newton on each point's range error from its plane, the planes eliminated by a
//! Schur complement, with robust weights, and the covariance of the terms.

use nalgebra::{DMatrix, DVector, Matrix3, Matrix4, Matrix4x3, SymmetricEigen, Vector3, Vector4};
use rayon::prelude::*;

use super::planes::{assign, find_planes};
use super::planes::{plane_from_moments, tangent_basis};
use super::robust::{psi_prime, rho, robust_scale, weight};
use super::{
    CalibrateOptions, Calibration, CalibrationError, FittedTerm, PlaneFit, Term, NOT_OBSERVABLE,
};
use crate::cancel::Cancel;
use crate::cpu::transform::{self as cpu, CpuKernel};
use crate::error::Result;
use crate::kernel::KernelParams;
use crate::rig::{Pose, Rig};
use crate::sample::{Point, Sample};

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

/// The least cosine of the incidence at which a point counts: at grazing angles a range error
/// moves a point far along its plane and hardly off it, and mixed returns abound.
const GRAZING: f64 = 0.15;

/// Calibrates `start` from `samples` ([`super::calibrate`]).
pub(super) fn run(samples: &[Sample], start: &Rig, opts: &CalibrateOptions) -> Result<Calibration> {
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
