//! The fine stage: point-to-plane ICP over any set of station pairs at once, the poses moved
//! together by Gauss–Newton with Tukey's biweight (Huber's first), so that clutter and what
//! one station sees and another does not weigh nothing. One pair with one station fixed is
//! the pairwise fit; every overlapping pair with station 0 fixed is the joint refinement.
//!
//! A residual is the distance of a source point (station `s`, placed by its pose) from the
//! local plane at the nearest target patch of station `t` (placed by its pose). Increments are
//! left ones in the site frame (`x ↦ x + ω×x + v`), so the four-degree search turns about the
//! site's vertical alone and keeps each rig's pitch and roll as they are.
//!
//! The covariance is the cluster jackknife (CR3 in the econometrics of clustered errors) over
//! cells of `CELL` metres: the residuals of one patch of wall share its errors (sampling, mixed
//! pixels), and a sigma that took them as independent would be several times too small. Each
//! cell's removal moves the poses by `(B − B_g)⁻¹ g_g`, `B` the Hessian of the robust cost (ψ′
//! of Tukey's loss as each residual's curvature: the IRLS weights overstate it by a fifth at
//! Gaussian noise), `B_g` and `g_g` the cell's own part of it and its gradient; the spread of
//! those moves is the covariance. Against the plain sandwich `B⁻¹ M B⁻¹` it counts that a few
//! cells (the one wall that fixes a direction) weigh more than the rest: the sandwich's sigmas
//! came out about 1.3 times too small, the jackknife's about 1.2.

use std::collections::HashMap;

use glam::DVec3;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use super::cloud::Cloud;
use super::rigid::Rigid;
use super::Dof;
use crate::cancel::Cancel;
use crate::error::Result;
use crate::geom::robust::{psi_prime, robust_scale, weight};

/// The sigma of the residuals is never taken below this (metres): a perfect synthetic scan
/// would otherwise weigh the first mismatched patch as an outlier of infinite certainty.
const MIN_SCALE: f64 = 2e-4;
/// The iterations a fit from a start far off weighs by Huber's loss before Tukey's.
pub(crate) const HUBER_FIRST: usize = 2;
/// The fraction of a parameter's least sigma below which its step ends the fit.
const SETTLED: f64 = 0.5;
/// The side of the cells the covariance sums gradients over, metres.
const CELL: f64 = 1.5;
/// The cosine of the largest angle between a source's own normal and its target's: beyond
/// it the two are different surfaces (the wall beside an edge, the far side of a jump, the
/// other face of a wall).
const SAME_SURFACE: f64 = 0.9;

/// The loss a set of normal equations is of.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Loss {
    /// Huber's IRLS weights (a start far off).
    Huber,
    /// Tukey's IRLS weights.
    Tukey,
}

/// A cell of the covariance: its residuals' gradient and Hessian.
type Cell = (DVector<f64>, DMatrix<f64>);
type Cells = HashMap<[i32; 3], Cell>;

/// A source point held to a target's surface.
struct Match {
    edge: u32,
    point: u32,
    r: f64,
    /// ∂r/∂(ω, v) of the source's pose and of the target's.
    js: [f64; 6],
    jt: [f64; 6],
    /// The source point in the site frame.
    x: DVec3,
}

/// What a refinement left.
pub(crate) struct Refined {
    /// The robust sigma of the point-to-plane residuals at the end, metres.
    pub scale: f64,
    /// The covariance of the free stations' increments, in their parameter order: of a
    /// [`Problem::one_step`] only (the end's statistics), none for a fit on the way there.
    pub cov: Option<DMatrix<f64>>,
    /// Per station: the RMS residual of its matched points and the share of its sources
    /// within three sigmas of another station's surface.
    pub rms: Vec<f64>,
    pub overlap: Vec<f64>,
    /// The correspondence distance the fit ended at, metres.
    pub reach: f64,
}

#[derive(Clone, Copy)]
pub(crate) struct Problem<'a> {
    pub clouds: &'a [&'a Cloud],
    /// (source station, target station).
    pub edges: &'a [(usize, usize)],
    pub fixed: &'a [bool],
    pub dof: Dof,
    /// Every k-th source point (1: all).
    pub stride: usize,
    /// The first correspondence distance, metres: how far off the start poses may be.
    pub reach: f64,
    pub max_iterations: usize,
    /// The first iterations weighed by Huber's loss, not Tukey's (a start far off).
    pub huber: usize,
    /// One step only, from poses already settled.
    pub one_step: bool,
    /// Checked before each iteration: a joint fit of big stations takes seconds.
    pub cancel: &'a Cancel,
}

impl Problem<'_> {
    fn params(&self) -> usize {
        self.dof.count()
    }

    /// The free stations' parameter offsets.
    fn slots(&self) -> Vec<Option<usize>> {
        let m = self.params();
        let mut next = 0;
        self.fixed
            .iter()
            .map(|&f| {
                (!f).then(|| {
                    next += m;
                    next - m
                })
            })
            .collect()
    }

    fn matches(&self, poses: &[Rigid], reach: f64) -> Vec<Match> {
        // In parallel over the sources of each edge too: a pair's fit has one edge.
        self.edges
            .par_iter()
            .enumerate()
            .flat_map(|(e, &(s, t))| {
                let (src, tgt) = (self.clouds[s], self.clouds[t]);
                let (ps, pt) = (poses[s], poses[t]);
                let to_t = pt.inverse();
                src.fine
                    .par_iter()
                    .zip(&src.normals)
                    .enumerate()
                    .step_by(self.stride)
                    .filter_map(move |(i, (p, ns))| {
                        if *ns == DVec3::ZERO {
                            return None;
                        }
                        let x = ps.apply(*p);
                        let y = to_t.apply(x);
                        let (patch, _) = tgt.nearest(y, reach)?;
                        let n = pt.r * patch.normal;
                        // Both normals face their own stations: one facing away is the
                        // back of the target's surface, never the same surface (where
                        // both sides are known).
                        let facing = (ps.r * *ns).dot(n);
                        let sided = src.sided[i] && patch.sided;
                        if (if sided { facing } else { facing.abs() }) < SAME_SURFACE {
                            return None;
                        }
                        let (r, g) = patch.distance(y);
                        let g = pt.r * g;
                        let w = x.cross(g);
                        Some(Match {
                            edge: e as u32,
                            point: i as u32,
                            r,
                            js: [w.x, w.y, w.z, g.x, g.y, g.z],
                            jt: [-w.x, -w.y, -w.z, -g.x, -g.y, -g.z],
                            x,
                        })
                    })
            })
            .collect()
    }

    /// A match's nonzero Jacobian terms, `(parameter, ∂r/∂parameter)`, of the free stations of
    /// its edge.
    fn entries(&self, mt: &Match, slots: &[Option<usize>], out: &mut Vec<(usize, f64)>) {
        let m = self.params();
        let (s, t) = self.edges[mt.edge as usize];
        out.clear();
        for (station, j) in [(s, &mt.js), (t, &mt.jt)] {
            if let Some(o) = slots[station] {
                let j = self.pick(j);
                out.extend((0..m).map(|k| (o + k, j[k])));
            }
        }
    }

    /// The parameters of one station's six that the search frees.
    fn pick(&self, j: &[f64; 6]) -> [f64; 6] {
        match self.dof {
            Dof::Four => [j[2], j[3], j[4], j[5], 0.0, 0.0],
            Dof::Six => *j,
        }
    }

    fn normal_equations(
        &self,
        matches: &[Match],
        slots: &[Option<usize>],
        n: usize,
        scale: f64,
        loss: Loss,
    ) -> (DMatrix<f64>, DVector<f64>, f64) {
        let huber = loss == Loss::Huber;
        matches
            .par_chunks(4096)
            .map(|chunk| {
                let mut h = DMatrix::<f64>::zeros(n, n);
                let mut g = DVector::<f64>::zeros(n);
                let mut cost = 0.0;
                let mut entries: Vec<(usize, f64)> = Vec::with_capacity(12);
                for mt in chunk {
                    let w = weight(mt.r, scale, huber);
                    if w == 0.0 {
                        continue;
                    }
                    cost += w * mt.r * mt.r;
                    self.entries(mt, slots, &mut entries);
                    add_terms(&mut g, &mut h, &entries, w * mt.r, w);
                }
                (h, g, cost)
            })
            .reduce(
                || (DMatrix::zeros(n, n), DVector::zeros(n), 0.0),
                |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2),
            )
    }

    /// Moves the free stations' `poses` to the least robust point-to-plane cost.
    pub(crate) fn solve(&self, poses: &mut [Rigid]) -> Result<Refined> {
        let slots = self.slots();
        let n = slots.iter().flatten().count() * self.params();
        let mut reach = self.reach;
        let mut iterations = 0;
        let mut scale = reach;
        // The matches of a last step too small to move them: the end's, without another pass.
        let mut last = None;
        while iterations < self.max_iterations && n > 0 {
            self.cancel.check()?;
            iterations += 1;
            let matches = self.matches(poses, reach);
            let r: Vec<f32> = matches.iter().map(|m| m.r as f32).collect();
            scale = robust_scale(&r).max(MIN_SCALE);
            let loss = if iterations <= self.huber {
                Loss::Huber
            } else {
                Loss::Tukey
            };
            let (h, g, _) = self.normal_equations(&matches, &slots, n, scale, loss);
            let Some(step) = damped_solve(&h, &g) else {
                break;
            };
            let mut largest: f64 = 0.0;
            for (s, slot) in slots.iter().enumerate() {
                let Some(o) = *slot else { continue };
                let (w, v) = self.unpick(&step.as_slice()[o..o + self.params()]);
                largest = largest.max(w.length() * 3.0).max(v.length());
                poses[s] = poses[s].nudged(-w, -v);
            }
            // A start settled on a subsample takes one step on every source, and that
            // step's matches give the end's statistics (it moves them by a fraction of a
            // sigma).
            if self.one_step {
                last = Some(matches);
                break;
            }
            // The reach narrows once the poses settle at it (far matches are wrong ones);
            // narrowed sooner, a start 20 cm off stalls halfway.
            if largest < 1e-3 {
                let narrower = (reach * 0.6).max(10.0 * scale).max(0.05);
                if narrower < 0.95 * reach {
                    reach = narrower;
                    continue;
                }
            }
            if settled(&h, &step, scale) {
                last = Some(matches);
                break;
            }
        }
        let matches = last.unwrap_or_else(|| self.matches(poses, reach));
        Ok(self.finish(matches, &slots, n, scale, reach))
    }

    /// The covariance of the free stations' increments from the matches of the last step.
    fn covariance(
        &self,
        matches: &[Match],
        slots: &[Option<usize>],
        n: usize,
        scale: f64,
    ) -> DMatrix<f64> {
        let (h, _, _) = self.normal_equations(matches, slots, n, scale, Loss::Tukey);
        // Per cell: the gradient and the robust cost's Hessian of its residuals (in parallel
        // over the matches, then in the cells' order, so that the sums are the same each run).
        let cells: Cells = matches
            .par_chunks(8192)
            .map(|chunk| {
                let mut cells = Cells::new();
                let mut entries: Vec<(usize, f64)> = Vec::with_capacity(12);
                for mt in chunk {
                    let w = weight(mt.r, scale, false);
                    if w == 0.0 {
                        continue;
                    }
                    let c = psi_prime(mt.r / scale);
                    // Keyed by place alone: a pair's two edges (s on t, t on s) share the
                    // same points' noise, once as sources and once as targets.
                    let key = (mt.x / CELL).floor().as_ivec3().to_array();
                    let (g, b) = cells
                        .entry(key)
                        .or_insert_with(|| (DVector::zeros(n), DMatrix::zeros(n, n)));
                    self.entries(mt, slots, &mut entries);
                    add_terms(g, b, &entries, w * mt.r, c);
                }
                cells
            })
            .reduce(Cells::new, |mut a, b| {
                for (key, (g, h)) in b {
                    let e = a
                        .entry(key)
                        .or_insert_with(|| (DVector::zeros(n), DMatrix::zeros(n, n)));
                    e.0 += g;
                    e.1 += h;
                }
                a
            });
        let mut cells: Vec<([i32; 3], Cell)> = cells.into_iter().collect();
        cells.sort_by_key(|c| c.0);
        let cells: Vec<Cell> = cells.into_iter().map(|c| c.1).collect();
        let bread: DMatrix<f64> = cells
            .iter()
            .fold(DMatrix::zeros(n, n), |acc, (_, b)| acc + b);
        match (bread.clone().try_inverse(), h.clone().try_inverse()) {
            (Some(bi), Some(hi)) => {
                // The cluster jackknife: how far the poses would move without each cell,
                // (B − B_g)⁻¹ g_g, their spread scaled by (G − 1)/G.
                let groups = cells.len() as f64;
                let spread = cells
                    .par_iter()
                    .map(|(g, b)| {
                        let without = (&bread - b).try_inverse().unwrap_or_else(|| bi.clone());
                        let d = without * g;
                        &d * d.transpose()
                    })
                    .collect::<Vec<_>>()
                    .into_iter()
                    .fold(DMatrix::zeros(n, n), |acc, x| acc + x);
                let jackknife = spread * ((groups - 1.0).max(1.0) / groups.max(1.0));
                // Never below the textbook sigma² H⁻¹ of independent residuals.
                let plain = &hi * (scale * scale);
                DMatrix::from_fn(n, n, |a, b| {
                    if a == b {
                        jackknife[(a, a)].max(plain[(a, a)])
                    } else {
                        jackknife[(a, b)]
                    }
                })
            }
            _ => DMatrix::from_element(n, n, f64::INFINITY),
        }
    }

    fn unpick(&self, d: &[f64]) -> (DVec3, DVec3) {
        match self.dof {
            Dof::Four => (DVec3::new(0.0, 0.0, d[0]), DVec3::new(d[1], d[2], d[3])),
            Dof::Six => (DVec3::new(d[0], d[1], d[2]), DVec3::new(d[3], d[4], d[5])),
        }
    }

    fn finish(
        &self,
        matches: Vec<Match>,
        slots: &[Option<usize>],
        n: usize,
        scale: f64,
        reach: f64,
    ) -> Refined {
        let r: Vec<f32> = matches.iter().map(|m| m.r as f32).collect();
        let scale = if matches.is_empty() {
            scale
        } else {
            robust_scale(&r).max(MIN_SCALE)
        };
        // The covariance only where it is reported: the one step on every source.
        let cov = self
            .one_step
            .then(|| self.covariance(&matches, slots, n, scale));
        // Per station: each source point's best residual over its edges.
        let stations = self.clouds.len();
        let mut best: Vec<Vec<f64>> = self
            .clouds
            .iter()
            .map(|c| vec![f64::INFINITY; c.fine.len()])
            .collect();
        for mt in &matches {
            let s = self.edges[mt.edge as usize].0;
            let e = &mut best[s][mt.point as usize];
            *e = e.min(mt.r.abs());
        }
        let mut rms = vec![0.0; stations];
        let mut overlap = vec![0.0; stations];
        for s in 0..stations {
            let near: Vec<f64> = best[s]
                .iter()
                .copied()
                .filter(|r| *r < 3.0 * scale)
                .collect();
            // Of the sources that lie on a surface (the only ones ever matched).
            let sources = (self.clouds[s].normals.iter().step_by(self.stride))
                .filter(|n| **n != DVec3::ZERO)
                .count()
                .max(1);
            if !near.is_empty() {
                rms[s] = (near.iter().map(|r| r * r).sum::<f64>() / near.len() as f64).sqrt();
            }
            overlap[s] = near.len() as f64 / sources as f64;
        }
        Refined {
            scale,
            cov,
            rms,
            overlap,
            reach,
        }
    }
}

/// Adds a match's terms: `gradient · J` to `g` and `curvature · J Jᵀ` to `h`.
fn add_terms(
    g: &mut DVector<f64>,
    h: &mut DMatrix<f64>,
    entries: &[(usize, f64)],
    gradient: f64,
    curvature: f64,
) {
    for &(a, ja) in entries {
        g[a] += gradient * ja;
        for &(b, jb) in entries {
            h[(a, b)] += curvature * ja * jb;
        }
    }
}

/// Whether the fit has settled: every parameter's step below [`SETTLED`] of its sigma as
/// independent residuals would give it (`scale²·H⁻¹`, the smallest the sigma could be, so
/// the stop is never coarser than the reported sigmas).
fn settled(h: &DMatrix<f64>, step: &DVector<f64>, scale: f64) -> bool {
    let Some(hi) = h.clone().try_inverse() else {
        return false;
    };
    (0..step.len()).all(|k| {
        let sigma2 = scale * scale * hi[(k, k)];
        sigma2.is_finite() && step[k] * step[k] < SETTLED * SETTLED * sigma2
    })
}

/// Solves `H·δ = g` with a little damping (Levenberg's) against a direction the matches do not
/// constrain yet.
fn damped_solve(h: &DMatrix<f64>, g: &DVector<f64>) -> Option<DVector<f64>> {
    let mut a = h.clone();
    for i in 0..a.nrows() {
        a[(i, i)] += 1e-6 * h[(i, i)].max(1e-9);
    }
    a.cholesky().map(|c| c.solve(g))
}
