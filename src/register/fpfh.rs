//! The coarse stage for scenes without planes (a cave, a rock face, a garden): local shape
//! features matched between two stations, and RANSAC over the matches for poses to refine.
//!
//! The features are fast point feature histograms (Rusu et al., 2009) as PCL and Open3D
//! compute them, on a voxel grid of each station's points. Open3D's pipeline leaves the voxel
//! to its user, and a wrong one fails with no warning; here it follows from the scene: the
//! voxel that leaves about [`KEYPOINTS`] of each station, the same for every station of a site
//! (a feature describes the shape within a radius, and two stations' must be of one radius).
//! Normals point toward the scanner, as a scan sees its surfaces.

use glam::{DMat3, DVec3};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use std::collections::HashMap;
use std::num::NonZero;

use super::cloud::Cloud;
use super::rigid::Rigid;
use super::Dof;
use crate::geom::planes::scatter;
use crate::geom::random::SplitMix;

/// The keypoints a station's voxel grid leaves, about.
const KEYPOINTS: usize = 3000;
/// The normal's and the feature's neighbourhoods, in voxels, and their most neighbours
/// (Open3D's tutorial: 2 and 5 voxels, 30 and 100).
const NORMAL_RADIUS: f64 = 2.0;
const NORMAL_NEIGHBOURS: usize = 30;
const FEATURE_RADIUS: f64 = 5.0;
const FEATURE_NEIGHBOURS: usize = 100;
/// Bins of each of a histogram's three angles.
const BINS: usize = 11;
const LEN: usize = 3 * BINS;
/// RANSAC's draws; a match fits a pose within this many voxels.
const DRAWS: usize = 20_000;
const INLIER: f64 = 1.5;
/// The least ratio of the distance between two matched keypoints in one station to that in
/// the other, for a draw to be scored: a rigid motion keeps distances.
const EDGE: f64 = 0.9;
/// The fewest matches that fit a pose for it to be a hypothesis.
const MIN_INLIERS: usize = 8;

/// A histogram of the shape around a keypoint.
pub(crate) type Histogram = [f32; LEN];

/// A station's keypoints (its frame) and their features.
pub(crate) struct Keypoints {
    /// The voxel they were found on, metres.
    voxel: f64,
    points: Vec<DVec3>,
    features: Vec<Histogram>,
    tree: ImmutableKdTree<f32, LEN>,
}

/// The voxel of a site's features: the median of its stations' own (see [`voxel_for`]).
pub(crate) fn site_voxel(clouds: &[&Cloud]) -> f64 {
    let mut v: Vec<f64> = clouds.par_iter().map(|c| voxel_for(&c.fine)).collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The voxel that leaves about [`KEYPOINTS`] of `points`: a surface's voxels grow as the
/// inverse square of their size.
fn voxel_for(points: &[DVec3]) -> f64 {
    let mut v = 0.1;
    for _ in 0..4 {
        let n = voxel_grid(points, v).len().max(1);
        v *= (n as f64 / KEYPOINTS as f64).sqrt();
    }
    v
}

/// The keypoints of `points` (a station's, in its frame, the scanner at the origin) on a grid
/// of `voxel` metres.
pub(crate) fn keypoints(points: &[DVec3], voxel: f64) -> Keypoints {
    let grid = voxel_grid(points, voxel);
    let tree = tree3(&grid);
    let r2 = ((NORMAL_RADIUS * voxel).powi(2)) as f32;
    let k = NonZero::new(NORMAL_NEIGHBOURS).expect("non-zero");
    let normals: Vec<Option<DVec3>> = grid
        .par_iter()
        .map(|p| {
            let near = tree
                .query(&f32s(*p))
                .nearest_n::<SquaredEuclidean<f32>>(k)
                .within::<SquaredEuclidean<f32>>(r2)
                .execute();
            normal(near.iter().map(|n| grid[n.item as usize])).map(|n| {
                // Toward the scanner.
                if n.dot(*p) > 0.0 {
                    -n
                } else {
                    n
                }
            })
        })
        .collect();
    let (points, normals): (Vec<DVec3>, Vec<DVec3>) = grid
        .iter()
        .zip(&normals)
        .filter_map(|(p, n)| n.map(|n| (*p, n)))
        .unzip();
    let features = histograms(&points, &normals, FEATURE_RADIUS * voxel);
    let tree = ImmutableKdTree::<f32, LEN>::new_from_slice(&features).expect("finite features");
    Keypoints {
        voxel,
        points,
        features,
        tree,
    }
}

/// Up to `limit` distinct poses of station `j` (levelled by `level`) against station `i`
/// placed at `ti`, best first, from their matched features (found on one voxel).
pub(crate) fn candidates(
    ki: &Keypoints,
    ti: &Rigid,
    kj: &Keypoints,
    level: DMat3,
    dof: Dof,
    limit: usize,
) -> Vec<Rigid> {
    let voxel = ki.voxel;
    let matches = matches(ki, kj);
    if matches.len() < MIN_INLIERS {
        return Vec::new();
    }
    let a: Vec<DVec3> = matches.iter().map(|m| ti.apply(ki.points[m.0])).collect();
    let b: Vec<DVec3> = matches.iter().map(|m| level * kj.points[m.1]).collect();
    let fits = |r: DMat3, t: DVec3| -> Vec<usize> {
        let tol = (INLIER * voxel).powi(2);
        (0..a.len())
            .filter(|&k| (a[k] - (r * b[k] + t)).length_squared() < tol)
            .collect()
    };
    let drawn = match dof {
        Dof::Four => 2,
        Dof::Six => 3,
    };
    let mut rng = SplitMix::new(0x00c0_ffee);
    let mut found: Vec<(usize, DMat3, DVec3)> = Vec::new();
    let mut pick = [0usize; 3];
    for _ in 0..DRAWS {
        for p in pick.iter_mut().take(drawn) {
            *p = rng.below(a.len());
        }
        let pick = &pick[..drawn];
        if !rigid_draw(&a, &b, pick, voxel) {
            continue;
        }
        let (pa, pb): (Vec<DVec3>, Vec<DVec3>) = pick.iter().map(|&k| (a[k], b[k])).unzip();
        let Some((r, t)) = fit(&pa, &pb, dof) else {
            continue;
        };
        let inliers = fits(r, t);
        if inliers.len() >= MIN_INLIERS {
            found.push((inliers.len(), r, t));
        }
    }
    found.sort_by_key(|f| std::cmp::Reverse(f.0));
    let (mut kept, mut drawn): (Vec<Rigid>, Vec<Rigid>) = (Vec::new(), Vec::new());
    for (_, r, t) in found {
        if kept.len() >= limit {
            break;
        }
        // Most good draws are of the best pose: one of them is enough.
        let raw = Rigid { r, t };
        if drawn.iter().any(|d| d.same_answer(&raw)) {
            continue;
        }
        drawn.push(raw);
        // The pose from all the matches it fits (a draw's few are noisy).
        let inliers = fits(r, t);
        let (pa, pb): (Vec<DVec3>, Vec<DVec3>) = inliers.iter().map(|&k| (a[k], b[k])).unzip();
        let (r, t) = fit(&pa, &pb, dof).unwrap_or((r, t));
        let pose = Rigid { r: r * level, t };
        if !kept.iter().any(|k| k.same_answer(&pose)) {
            kept.push(pose);
        }
    }
    kept
}

/// Whether the drawn matches could be of one rigid motion: each two as far apart in one
/// station as in the other, and far enough apart to fix a turn.
fn rigid_draw(a: &[DVec3], b: &[DVec3], pick: &[usize], voxel: f64) -> bool {
    for (n, &x) in pick.iter().enumerate() {
        for &y in &pick[n + 1..] {
            let (da, db) = ((a[x] - a[y]).length(), (b[x] - b[y]).length());
            if da < 2.0 * voxel || da.min(db) < EDGE * da.max(db) {
                return false;
            }
        }
    }
    true
}

/// The motion `(r, t)` that takes `b` onto `a` in the least squares: a turn about the vertical
/// and a shift with four degrees of freedom, any turn with six (Kabsch's).
fn fit(a: &[DVec3], b: &[DVec3], dof: Dof) -> Option<(DMat3, DVec3)> {
    let n = a.len() as f64;
    let ca = a.iter().sum::<DVec3>() / n;
    let cb = b.iter().sum::<DVec3>() / n;
    let r = match dof {
        Dof::Four => {
            let (mut s, mut c) = (0.0, 0.0);
            for (p, q) in a.iter().zip(b) {
                let (p, q) = (*p - ca, *q - cb);
                s += q.x * p.y - q.y * p.x;
                c += q.x * p.x + q.y * p.y;
            }
            if s == 0.0 && c == 0.0 {
                return None;
            }
            DMat3::from_rotation_z(s.atan2(c))
        }
        Dof::Six => {
            let mut h = Matrix3::<f64>::zeros();
            for (p, q) in a.iter().zip(b) {
                let (p, q) = (*p - ca, *q - cb);
                h += Vector3::from(q) * Vector3::from(p).transpose();
            }
            let svd = h.svd(true, true);
            let (u, vt) = (svd.u?, svd.v_t?);
            let mut v = vt.transpose();
            if (v * u.transpose()).determinant() < 0.0 {
                v.column_mut(2).neg_mut();
            }
            let m = v * u.transpose();
            DMat3::from(m)
        }
    };
    Some((r, ca - r * cb))
}

/// Pairs `(i's keypoint, j's)` whose features are each other's nearest (all of `j`'s nearest
/// where too few are mutual).
fn matches(ki: &Keypoints, kj: &Keypoints) -> Vec<(usize, usize)> {
    let nearest = |tree: &ImmutableKdTree<f32, LEN>, f: &Histogram| {
        tree.query(f)
            .nearest_one::<SquaredEuclidean<f32>>()
            .execute()
            .item as usize
    };
    let to_i: Vec<usize> = kj
        .features
        .par_iter()
        .map(|f| nearest(&ki.tree, f))
        .collect();
    let to_j: Vec<usize> = ki
        .features
        .par_iter()
        .map(|f| nearest(&kj.tree, f))
        .collect();
    let mutual: Vec<(usize, usize)> = to_i
        .iter()
        .enumerate()
        .filter(|&(j, &i)| to_j[i] == j)
        .map(|(j, &i)| (i, j))
        .collect();
    if mutual.len() >= 30 {
        mutual
    } else {
        to_i.iter().enumerate().map(|(j, &i)| (i, j)).collect()
    }
}

/// The centroids of `points`' voxels of `size` metres, in the order the voxels are first met.
fn voxel_grid(points: &[DVec3], size: f64) -> Vec<DVec3> {
    let mut index: HashMap<[i64; 3], usize> = HashMap::new();
    let mut sums: Vec<(DVec3, f64)> = Vec::new();
    for p in points {
        let key = (*p / size).floor().as_i64vec3().to_array();
        let k = *index.entry(key).or_insert_with(|| {
            sums.push((DVec3::ZERO, 0.0));
            sums.len() - 1
        });
        sums[k].0 += *p;
        sums[k].1 += 1.0;
    }
    sums.into_iter().map(|(s, n)| s / n).collect()
}

fn f32s(p: DVec3) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

fn tree3(points: &[DVec3]) -> ImmutableKdTree<f32, 3> {
    let raw: Vec<[f32; 3]> = points.iter().map(|p| f32s(*p)).collect();
    ImmutableKdTree::<f32, 3>::new_from_slice(&raw).expect("finite points")
}

/// The unit normal of the plane nearest `near` (three points at least, not on a line).
fn normal(near: impl Iterator<Item = DVec3>) -> Option<DVec3> {
    let (n, _, eig) = scatter(near);
    if n < 3.0 {
        return None;
    }
    let mut order = [0, 1, 2];
    order.sort_by(|&x, &y| eig.eigenvalues[x].total_cmp(&eig.eigenvalues[y]));
    // Points on a line (or one point) have no plane; NaN (points on top of each other) none.
    if eig.eigenvalues[order[1]].is_nan() || eig.eigenvalues[order[1]] <= 1e-12 {
        return None;
    }
    let v = eig.eigenvectors.column(order[0]);
    Some(DVec3::from(v.into_owned()).normalize())
}

/// The fast point feature histogram of every point (with its unit normal) over its neighbours
/// within `radius`: its own simple histogram plus its neighbours', weighted by the inverse of
/// their squared distance, each third scaled to 100 (Open3D's `ComputeFPFHFeature`).
fn histograms(points: &[DVec3], normals: &[DVec3], radius: f64) -> Vec<Histogram> {
    let tree = tree3(points);
    let r2 = (radius * radius) as f32;
    let k = NonZero::new(FEATURE_NEIGHBOURS).expect("non-zero");
    let near: Vec<Vec<(usize, f64)>> = points
        .par_iter()
        .map(|p| {
            tree.query(&f32s(*p))
                .nearest_n::<SquaredEuclidean<f32>>(k)
                .within::<SquaredEuclidean<f32>>(r2)
                .execute()
                .iter()
                .map(|n| {
                    (
                        n.item as usize,
                        (points[n.item as usize] - *p).length_squared(),
                    )
                })
                .filter(|&(_, d)| d > 0.0)
                .collect()
        })
        .collect();
    let simple: Vec<[f64; LEN]> = (0..points.len())
        .into_par_iter()
        .map(|i| {
            let mut h = [0.0; LEN];
            let incr = 100.0 / near[i].len().max(1) as f64;
            for &(k, _) in &near[i] {
                let Some(f) = pair_features(points[i], normals[i], points[k], normals[k]) else {
                    continue;
                };
                let bin = |x: f64| {
                    ((BINS as f64 * x).floor() as isize).clamp(0, BINS as isize - 1) as usize
                };
                h[bin((f[0] + std::f64::consts::PI) / std::f64::consts::TAU)] += incr;
                h[BINS + bin((f[1] + 1.0) * 0.5)] += incr;
                h[2 * BINS + bin((f[2] + 1.0) * 0.5)] += incr;
            }
            h
        })
        .collect();
    (0..points.len())
        .into_par_iter()
        .map(|i| {
            let mut h = [0.0f64; LEN];
            let mut sums = [0.0f64; 3];
            for &(k, d2) in &near[i] {
                for (b, v) in simple[k].iter().enumerate() {
                    let v = v / d2;
                    sums[b / BINS] += v;
                    h[b] += v;
                }
            }
            let scale = sums.map(|s| if s != 0.0 { 100.0 / s } else { 0.0 });
            let mut out = [0.0f32; LEN];
            for b in 0..LEN {
                out[b] = (h[b] * scale[b / BINS] + simple[i][b]) as f32;
            }
            out
        })
        .collect()
}

/// The angles of the Darboux frame between two oriented points, `(α, φ, θ)` as Open3D's
/// `ComputePairFeatures` orders them (none where the frame is undefined).
fn pair_features(p1: DVec3, n1: DVec3, p2: DVec3, n2: DVec3) -> Option<[f64; 3]> {
    let mut d = p2 - p1;
    let len = d.length();
    if len == 0.0 {
        return None;
    }
    let (a1, a2) = (n1.dot(d) / len, n2.dot(d) / len);
    // The frame is built at the point whose normal is nearer the line between them.
    let (u, n2, f2) = if a1.abs().acos() > a2.abs().acos() {
        d = -d;
        (n2, n1, -a2)
    } else {
        (n1, n2, a1)
    };
    let v = d.cross(u);
    if v.length() == 0.0 {
        return None;
    }
    let v = v.normalize();
    let w = u.cross(v);
    Some([w.dot(n2).atan2(u.dot(n2)), v.dot(n2), f2])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Oriented points on a bumpy surface, its normals from its gradient.
    fn bumps(count: usize) -> (Vec<DVec3>, Vec<DVec3>) {
        let mut rng = SplitMix::new(3);
        let mut unit = || rng.below(1 << 20) as f64 / (1 << 20) as f64;
        let h = |x: f64, y: f64| 0.3 * (1.7 * x).sin() * (1.1 * y + 0.4).cos() + 0.1 * x * y;
        (0..count)
            .map(|_| {
                let (x, y) = (4.0 * unit() - 2.0, 4.0 * unit() - 2.0);
                let e = 1e-6;
                let (hx, hy) = (
                    (h(x + e, y) - h(x - e, y)) / (2.0 * e),
                    (h(x, y + e) - h(x, y - e)) / (2.0 * e),
                );
                (
                    DVec3::new(x, y, h(x, y)),
                    DVec3::new(-hx, -hy, 1.0).normalize(),
                )
            })
            .unzip()
    }

    /// A feature describes the shape, not where it stands: the same points turned and moved
    /// give the same histograms (to f32's rounding of a sum of a hundred terms of about 1).
    #[test]
    fn histograms_do_not_change_under_a_motion() {
        let (p, n) = bumps(3000);
        let r = DMat3::from_euler(glam::EulerRot::ZYX, 2.1, -0.4, 0.7);
        let t = DVec3::new(3.0, -1.0, 0.5);
        let moved: Vec<DVec3> = p.iter().map(|x| r * *x + t).collect();
        let turned: Vec<DVec3> = n.iter().map(|x| r * *x).collect();
        let (a, b) = (histograms(&p, &n, 0.5), histograms(&moved, &turned, 0.5));
        let worst = a
            .iter()
            .zip(&b)
            .flat_map(|(x, y)| x.iter().zip(y).map(|(u, v)| (u - v).abs()))
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-3, "a histogram moved by {worst}");
        // And they tell the shape's parts apart: not all alike.
        let spread = a
            .iter()
            .map(|x| x.iter().zip(&a[0]).map(|(u, v)| (u - v).abs()).sum::<f32>())
            .fold(0.0f32, f32::max);
        assert!(spread > 10.0, "every histogram alike ({spread})");
    }

    /// The least-squares motion of exact correspondences is the motion.
    #[test]
    fn fit_recovers_a_motion() {
        let (p, _) = bumps(50);
        for (dof, r) in [
            (Dof::Four, DMat3::from_rotation_z(2.5)),
            (
                Dof::Six,
                DMat3::from_euler(glam::EulerRot::ZYX, -1.2, 0.3, -0.2),
            ),
        ] {
            let t = DVec3::new(-2.0, 1.5, 0.3);
            let a: Vec<DVec3> = p.iter().map(|x| r * *x + t).collect();
            let (fr, ft) = fit(&a, &p, dof).expect("a fit");
            assert!((fr - r).abs().to_cols_array().iter().all(|e| *e < 1e-9));
            assert!((ft - t).length() < 1e-9, "{dof:?}: {ft} against {t}");
        }
    }
}
