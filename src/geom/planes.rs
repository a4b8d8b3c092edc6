//! The planes of a room: sequential RANSAC on a subsample, least-squares fits from moments,
//! and each point's plane.

use glam::DVec3;
use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rayon::prelude::*;

use super::random::SplitMix;
use crate::sample::Point;

/// The plane `n · x + c = 0` of the weighted points whose weight sum, weighted sum and
/// weighted outer products are given: the normal is the eigenvector of the least eigenvalue
/// of their covariance.
pub(crate) fn plane_from_moments(
    w: f64,
    sum: Vector3<f64>,
    outer: Matrix3<f64>,
) -> (Vector3<f64>, f64) {
    if w <= 0.0 {
        return (Vector3::z(), 0.0);
    }
    let (mean, eig) = covariance(w, sum, outer);
    let k = eig.eigenvalues.imin();
    let n: Vector3<f64> = eig.eigenvectors.column(k).into();
    (n, -n.dot(&mean))
}

/// The mean and the eigen-decomposed covariance of points of weight sum `w` (positive),
/// weighted sum `sum` and weighted outer products `outer`: the one fit of a plane to a scatter
/// (its normal is the least eigenvalue's vector), for calibration's planes and registration's
/// local surfaces alike.
fn covariance(
    w: f64,
    sum: Vector3<f64>,
    outer: Matrix3<f64>,
) -> (Vector3<f64>, SymmetricEigen<f64, nalgebra::U3>) {
    let mean = sum / w;
    let cov = outer / w - mean * mean.transpose();
    (mean, SymmetricEigen::new(cov))
}

/// The count, mean and eigen-decomposed covariance of `points` (an empty one's: zeros): the
/// plane through them is the mean and the least eigenvalue's vector.
pub(crate) fn scatter(
    points: impl Iterator<Item = DVec3>,
) -> (f64, Vector3<f64>, SymmetricEigen<f64, nalgebra::U3>) {
    let (mut n, mut sum, mut outer) = (0.0f64, Vector3::zeros(), Matrix3::zeros());
    for p in points {
        let x = Vector3::from(p);
        n += 1.0;
        sum += x;
        outer += x * x.transpose();
    }
    let (mean, eig) = covariance(n.max(1.0), sum, outer);
    (n, mean, eig)
}

/// Two unit vectors that complete `n` to an orthonormal basis.
pub(crate) fn tangent_basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let a = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = n.cross(&a).normalize();
    (u, n.cross(&u))
}

/// The least number of points a plane may have (in scans of fewer than 50 times as many
/// samples; larger ones ask a fiftieth of their samples). Not more: a sparse scan (a 3° by
/// 5° grid, 861 samples) sees a room's side walls with 25–40 points, and a fit that misses
/// them assigns their corners to the walls it found: with a floor of 30, 4 of 300 random
/// rooms were refused as not converging or fitted tx 8 sigmas off; with 20, 1 of 400.
pub(crate) const MIN_PLANE_POINTS: usize = 20;

/// Planes in the cloud, largest first: sequential RANSAC on a subsample, each hypothesis
/// from three points near one another (so that small surfaces are found as well as walls),
/// refined by a least-squares fit to its inliers.
pub(crate) fn find_planes(
    points: &[Point],
    tau: f64,
    min_points: usize,
) -> Vec<(Vector3<f64>, f64)> {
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
    let need = (min_points / stride).max(MIN_PLANE_POINTS);
    let mut active = vec![true; pts.len()];
    let mut rng = SplitMix::new(0x5eed_1234_abcd);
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
        // The picks are drawn in order, then counted in parallel; the first best wins, as
        // counted one by one.
        let mut picks: Vec<(DVec3, f64)> = Vec::with_capacity(400);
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
            picks.push((n, -n.dot(pts[i])));
        }
        // The active points' coordinates side by side, so that counting a pick's inliers is
        // a straight pass the compiler vectorises (the same sums as `n.dot(p) + c`).
        let (xs, ys, zs): (Vec<f64>, Vec<f64>, Vec<f64>) = idx
            .iter()
            .map(|&i| (pts[i].x, pts[i].y, pts[i].z))
            .collect();
        let best = picks
            .par_iter()
            .enumerate()
            .map(|(k, &(n, c))| {
                let count: usize = xs
                    .iter()
                    .zip(&ys)
                    .zip(&zs)
                    .map(|((x, y), z)| ((n.x * x + n.y * y + n.z * z + c).abs() < tau) as usize)
                    .sum();
                (count, std::cmp::Reverse(k), n, c)
            })
            .max_by_key(|b| (b.0, b.1))
            .map(|(count, _, n, c)| (count, n, c));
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
            let x = Vector3::from(pts[q]);
            w += 1.0;
            sum += x;
            outer += x * x.transpose();
        }
        let (n, c) = plane_from_moments(w, sum, outer);
        let n3 = DVec3::from(n);
        for &q in &idx {
            if (n3.dot(pts[q]) + c).abs() < tau {
                active[q] = false;
            }
        }
        // A wall the start rig bends is found twice, a little apart: one plane, whose points
        // the assignment gives it, or the fit could never straighten the wall.
        if !planes.iter().any(|p| same_surface(*p, (n, c), tau)) {
            planes.push((n, c));
        }
    }
    planes
}

/// Whether two planes are one surface: normals within 3° and offsets within `tau`.
fn same_surface(a: (Vector3<f64>, f64), b: (Vector3<f64>, f64), tau: f64) -> bool {
    let cos = a.0.dot(&b.0);
    cos.abs() > 3f64.to_radians().cos() && (a.1 - cos.signum() * b.1).abs() < tau
}

/// Each point's plane: the nearest within `tau`, unless another is also within it (points
/// at corners and edges are left out); `u32::MAX` for none.
pub(crate) fn assign(points: &[Point], planes: &[(Vector3<f64>, f64)], tau: f64) -> Vec<u32> {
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on the plane `n · x + c = 0`, spread over a square of `side` metres.
    fn on_plane(n: Vector3<f64>, c: f64, side: f64, count: usize) -> Vec<Point> {
        let (u, v) = tangent_basis(&n);
        let origin = -c * n;
        let mut s = SplitMix::new(7);
        (0..count)
            .map(|_| {
                let a = (s.below(10_000) as f64 / 10_000.0 - 0.5) * side;
                let b = (s.below(10_000) as f64 / 10_000.0 - 0.5) * side;
                let x = origin + a * u + b * v;
                Point::new(x.x as f32, x.y as f32, x.z as f32)
            })
            .collect()
    }

    fn same_plane(a: (Vector3<f64>, f64), b: (Vector3<f64>, f64), tol: f64) -> bool {
        let sign = a.0.dot(&b.0).signum();
        (a.0 - sign * b.0).norm() < tol && (a.1 - sign * b.1).abs() < tol
    }

    #[test]
    fn moments_of_points_on_a_plane_give_the_plane() {
        let n = Vector3::new(0.3, -0.5, 0.8).normalize();
        let points = on_plane(n, -1.7, 4.0, 500);
        let (mut w, mut sum, mut outer) = (0.0, Vector3::zeros(), Matrix3::zeros());
        for p in &points {
            let x = Vector3::new(p.x as f64, p.y as f64, p.z as f64);
            w += 1.0;
            sum += x;
            outer += x * x.transpose();
        }
        let fit = plane_from_moments(w, sum, outer);
        assert!(same_plane(fit, (n, -1.7), 1e-5), "{fit:?}");
    }

    #[test]
    fn ransac_finds_the_walls_floor_and_ceiling_of_a_room() {
        let walls = [
            (Vector3::x(), -2.0),
            (-Vector3::x(), -3.0),
            (Vector3::y(), -2.5),
            (Vector3::z(), 1.2),
            (-Vector3::z(), -1.4),
        ];
        // Patches of each that stay clear of the others, so each plane's inliers are its own.
        let mut points = Vec::new();
        for (n, c) in walls {
            points.extend(on_plane(n, c, 2.0, 3000));
        }
        let found = find_planes(&points, 0.02, 1000);
        assert_eq!(found.len(), walls.len(), "{found:?}");
        for w in walls {
            assert!(
                found.iter().any(|f| same_plane(*f, w, 1e-5)),
                "{w:?} not among {found:?}"
            );
        }
        // Each point is on exactly its wall.
        let labels = assign(&points, &found, 0.02);
        assert!(labels.iter().all(|&l| l != u32::MAX));
    }
}
