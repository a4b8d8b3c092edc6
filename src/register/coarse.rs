//! The coarse stage, with no initial guess: a station's pose relative to one already placed,
//! from the room's planes. Stations stand nearly level, so a pair of vertical planes (a wall
//! seen by both) gives a yaw, two pairs of non-parallel walls the horizontal shift, a pair of
//! floors or ceilings the height. Every hypothesis is scored by the planes it brings onto
//! planes, the best by the points they bring onto surfaces less those they put in space the
//! other station saw empty.

use glam::{DMat3, DVec3};
use rayon::prelude::*;

use super::cloud::{Cloud, Feature, HORIZONTAL, VERTICAL};
use super::rigid::Rigid;

/// Normals within this of one another are one direction (cosine of 4°).
const PARALLEL: f64 = 0.9976;
/// Offsets within this bring two planes onto one another, metres.
const OFFSET: f64 = 0.06;
/// Hypotheses kept after the plane score, and the points each is scored on.
const KEEP: usize = 16;
const SCORE_POINTS: usize = 1000;

/// A plane in the site frame.
#[derive(Clone, Copy)]
struct SitePlane {
    n: DVec3,
    c: f64,
    support: usize,
}

fn placed(f: &Feature, r: DMat3, t: DVec3) -> SitePlane {
    let n = r * f.normal;
    SitePlane {
        n,
        c: f.offset - n.dot(t),
        support: f.support,
    }
}

/// Up to `limit` distinct poses of station `j` (whose rig levels it by `level`) against
/// station `i` placed at `ti`, best first.
pub(crate) fn candidates(
    ci: &Cloud,
    ti: &Rigid,
    cj: &Cloud,
    level: DMat3,
    limit: usize,
) -> Vec<Rigid> {
    let a: Vec<SitePlane> = ci.features.iter().map(|f| placed(f, ti.r, ti.t)).collect();
    let b: Vec<SitePlane> = cj
        .features
        .iter()
        .map(|f| placed(f, level, DVec3::ZERO))
        .collect();
    let vert = |p: &&SitePlane| p.n.z.abs() < VERTICAL;
    let (va, vb): (Vec<&SitePlane>, Vec<&SitePlane>) = (
        a.iter().filter(vert).collect(),
        b.iter().filter(vert).collect(),
    );
    let mut hypotheses: Vec<(f64, Rigid)> = Vec::new();
    for yaw in yaws(&va, &vb) {
        let rz = DMat3::from_rotation_z(yaw);
        let r = rz * level;
        let turned: Vec<SitePlane> = b.iter().map(|p| placed_again(p, rz)).collect();
        // Pairs of planes facing the same way: candidate correspondences.
        let pairs: Vec<(&SitePlane, &SitePlane)> = a
            .iter()
            .flat_map(|pa| turned.iter().map(move |pb| (pa, pb)))
            .filter(|(pa, pb)| pa.n.dot(pb.n) > PARALLEL)
            .collect();
        let walls: Vec<_> = pairs
            .iter()
            .filter(|(p, _)| p.n.z.abs() < VERTICAL)
            .collect();
        let floors: Vec<_> = pairs
            .iter()
            .filter(|(p, _)| p.n.z.abs() > HORIZONTAL)
            .collect();
        // Heights from floors and ceilings (n·t = c_b − c_a), or none.
        let mut heights: Vec<f64> = floors
            .iter()
            .map(|(pa, pb)| (pb.c - pa.c) / pa.n.z)
            .collect();
        if heights.is_empty() {
            heights.push(0.0);
        }
        for (k, (a1, b1)) in walls.iter().enumerate() {
            for (a2, b2) in &walls[k + 1..] {
                let (n1, n2) = (a1.n, a2.n);
                let det = n1.x * n2.y - n1.y * n2.x;
                if det.abs() < 0.5 {
                    continue;
                }
                for &tz in &heights {
                    let e1 = b1.c - a1.c - n1.z * tz;
                    let e2 = b2.c - a2.c - n2.z * tz;
                    let tx = (e1 * n2.y - e2 * n1.y) / det;
                    let ty = (n1.x * e2 - n2.x * e1) / det;
                    let t = DVec3::new(tx, ty, tz);
                    let score = plane_score(&a, &turned, t);
                    hypotheses.push((score, Rigid { r, t }));
                }
            }
        }
    }
    hypotheses.sort_by(|x, y| y.0.total_cmp(&x.0));
    let mut kept: Vec<Rigid> = Vec::new();
    for (_, h) in hypotheses {
        if kept.len() >= KEEP {
            break;
        }
        if !kept.iter().any(|k| k.same_answer(&h)) {
            kept.push(h);
        }
    }
    let mut scored: Vec<(f64, Rigid)> = kept
        .into_iter()
        .map(|h| (point_score(ci, ti, cj, &h), h))
        .collect();
    scored.sort_by(|x, y| y.0.total_cmp(&x.0));
    scored.into_iter().take(limit).map(|(_, h)| h).collect()
}

/// A site plane turned about the vertical through the origin.
fn placed_again(p: &SitePlane, rz: DMat3) -> SitePlane {
    SitePlane { n: rz * p.n, ..*p }
}

/// The yaws that bring vertical planes of `b` onto those of `a`: the peaks of a histogram of
/// every pair's, weighted by the smaller support.
fn yaws(a: &[&SitePlane], b: &[&SitePlane]) -> Vec<f64> {
    const BINS: usize = 360;
    let mut hist = vec![0.0f64; BINS];
    let mut sums = vec![(0.0f64, 0.0f64); BINS];
    for pa in a {
        for pb in b {
            let yaw = pa.n.y.atan2(pa.n.x) - pb.n.y.atan2(pb.n.x);
            let w = pa.support.min(pb.support) as f64;
            let deg = yaw.to_degrees().rem_euclid(360.0);
            let bin = (deg as usize).min(BINS - 1);
            hist[bin] += w;
            sums[bin].0 += w * yaw.cos();
            sums[bin].1 += w * yaw.sin();
        }
    }
    let mut peaks: Vec<(f64, f64)> = (0..BINS)
        .filter(|&k| {
            let around = |d: i64| hist[(k as i64 + d).rem_euclid(BINS as i64) as usize];
            hist[k] > 0.0 && (-2..=2).all(|d| d == 0 || around(d) <= hist[k])
        })
        .map(|k| {
            // The peak's mean over its neighbours, for a yaw better than the bin.
            let (mut c, mut s, mut w) = (0.0, 0.0, 0.0);
            for d in -1i64..=1 {
                let j = (k as i64 + d).rem_euclid(BINS as i64) as usize;
                c += sums[j].0;
                s += sums[j].1;
                w += hist[j];
            }
            (w, s.atan2(c))
        })
        .collect();
    peaks.sort_by(|x, y| y.0.total_cmp(&x.0));
    peaks.into_iter().take(12).map(|(_, yaw)| yaw).collect()
}

/// The support of `b`'s planes, shifted by `t`, that land on one of `a`'s.
fn plane_score(a: &[SitePlane], b: &[SitePlane], t: DVec3) -> f64 {
    b.iter()
        .map(|pb| {
            let c = pb.c - pb.n.dot(t);
            a.iter()
                .filter(|pa| pa.n.dot(pb.n) > PARALLEL && (pa.c - c).abs() < OFFSET)
                .map(|pa| pa.support.min(pb.support) as f64)
                .fold(0.0, f64::max)
        })
        .sum()
}

/// Points of `j` placed by `tj` on a surface of `i`, less three for each that contradicts
/// what `i` saw (in space it saw empty, on the back of a surface).
fn point_score(ci: &Cloud, ti: &Rigid, cj: &Cloud, tj: &Rigid) -> f64 {
    let to_i = ti.inverse().then_after(tj);
    let stride = cj.fine.len().div_ceil(SCORE_POINTS).max(1);
    cj.fine
        .par_iter()
        .enumerate()
        .step_by(stride)
        .map(|(k, p)| {
            let y = to_i.apply(*p);
            if ci.contradicts(y, to_i.r * cj.side(k)) {
                return -3.0;
            }
            match ci.nearest(y, 0.25) {
                Some((patch, _)) if patch.normal.dot(y - patch.centre).abs() < 0.05 => 1.0,
                _ => 0.0,
            }
        })
        .sum()
}
