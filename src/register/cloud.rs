//! A station's cloud as registration holds it: a subsample of its points (the targets), the
//! local plane at each fitted on the full-resolution points (fitting on all neighbours averages
//! the range noise out of the surface a point is held to), a k-d tree over those planes'
//! centres, every k-th target as a source of the fit, the room's planes (the coarse search's
//! features), and the nearest range it saw in each direction (what space it saw empty).
//!
//! The full cloud is held only while a station is prepared: what stays is a few megabytes a
//! station whatever the scan's size.

use glam::{DMat3, DVec3};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use std::num::NonZero;

use super::rigid::Rigid;
use crate::geom::planes::{find_planes, scatter};
use crate::sample::Point;

/// Sources a station contributes to the fit, at most: every k-th of its targets. With 30 k
/// the fit's statistical error (1 cm noise: under 0.1 mm and 0.002°) is far below what the
/// scene's sampling leaves, and the fit's time no longer grows with the scan's size; against
/// 60 k the tests' errors were the same (seeds 201–206) and the last step's queries halve.
pub(crate) const FINE: usize = 30_000;
/// Targets (local planes) a station offers, at most: denser than the sources, for a far wall's
/// targets 2° apart on a 1° scan leave its sources beyond the matching reach, and the overlap
/// that judges a pair's hypotheses (and tells a bare room's half turn from its true pose) falls
/// with them.
const TARGETS: usize = 60_000;
/// Neighbours of a target's local plane (its normal, and whether it is one).
const NEIGHBOURS: usize = 12;
/// Neighbours of the quadric fitted over it ([`Patch`]): six terms on 12 points followed the
/// range noise (a room's stations came 0.63 mm off, against 0.48 with the plane alone, over
/// 90 hobby stations of seeds 471–500); on 18, 24 and 36 they were 0.45, 0.45 and 0.46 mm,
/// and the cave's 0.36, 0.37 and 0.40 mm (1–20; 2.6 mm with the plane).
const QUADRIC_NEIGHBOURS: usize = 24;
/// The largest share of a local plane's variance along its normal: beyond it the patch is an
/// edge or a corner, whose normal means nothing.
const CURVED: f64 = 0.08;
/// How much nearer than the surface a station saw in a direction a point must lie to be in
/// space it saw empty, metres: beyond the range noise of a hobby rig and the cells' spread.
pub(crate) const FREE_MARGIN: f64 = 0.15;
/// How near (metres, to a patch's centre) and how far off its plane a point seen from the other
/// side may lie to be on the back of that patch: a wall's two faces are its thickness apart
/// (10 cm and more), two stations' views of one face a few noise widths.
const BACK_REACH: f64 = 0.1;
const BACK_GAP: f64 = 0.05;
/// The cosine below which two surfaces' normals, each toward its own station, face each
/// other's backs.
const FACING_AWAY: f64 = -0.5;
/// The least cosine between a patch's normal and its station's line of sight for the side it
/// was seen from to be known: nearer grazing (the station near the surface's plane, or a far
/// floor), range noise can turn the fitted normal over.
const SIDED: f64 = 0.2;
/// Degrees a cell of the range grid spans, both ways.
const GRID_DEG: f64 = 1.0;
const AZ_CELLS: usize = (360.0 / GRID_DEG) as usize;
const EL_CELLS: usize = (180.0 / GRID_DEG) as usize;

/// A local surface: a point on it and its unit normal there, in the station's frame, the normal
/// toward the station (the side a lidar saw it from: no lidar sees a wall from behind), and
/// its curvature. A plane through the neighbours' centroid would sit inside a curved wall by
/// about a quarter of the curvature times the patch's squared radius (a few millimetres on a
/// cave's rock at a hobby rig's spacing), and the fit would hold every station's points to
/// that shrunken surface: a bias no spread of the residuals shows. The quadric fitted to the
/// same neighbours passes through the surface itself.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Patch {
    pub centre: DVec3,
    pub normal: DVec3,
    /// The surface's height over the tangent plane at `centre`, `dᵀ K d` for an offset `d`
    /// from it: K's xx, yy, zz, xy, xz, yz (1/metres), zero where the neighbours do not fix it.
    curvature: [f32; 6],
    /// Whether the side it was seen from is known (it was not seen near grazing).
    pub sided: bool,
}

impl Patch {
    /// The distance of `y` (the station's frame) from the surface along its normal, positive
    /// on the station's side, and the surface's unit normal nearest `y` (the distance's
    /// gradient): what point-to-surface ICP holds a point to.
    pub(crate) fn distance(&self, y: DVec3) -> (f64, DVec3) {
        let d = y - self.centre;
        let [xx, yy, zz, xy, xz, yz] = self.curvature.map(f64::from);
        let kd = DVec3::new(
            xx * d.x + xy * d.y + xz * d.z,
            xy * d.x + yy * d.y + yz * d.z,
            xz * d.x + yz * d.y + zz * d.z,
        );
        let g = self.normal - 2.0 * kd;
        let len = g.length();
        ((self.normal.dot(d) - d.dot(kd)) / len, g / len)
    }
}

/// A room's plane is a wall below this |n_z| (of its unit normal; 14.5° from vertical), a floor
/// or a ceiling above the other (25.8° from level).
pub(crate) const VERTICAL: f64 = 0.25;
pub(crate) const HORIZONTAL: f64 = 0.9;

/// A plane of the room, in the station's frame: `normal · x + offset = 0`, the normal toward
/// the scanner (`offset > 0`), and the points on it in the plane search's subsample.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Feature {
    pub normal: DVec3,
    pub offset: f64,
    pub support: usize,
}

pub(crate) struct Cloud {
    /// Valid points the scan gave.
    pub count: usize,
    /// The sources: every point, or every k-th in scan order (an even spread), at most FINE.
    pub fine: Vec<DVec3>,
    /// The normal of each source's local plane, toward the station; zero where it lies on none (an edge, a
    /// corner, clutter): such a source is held to no surface, for the nearest patch of a
    /// wall beside an edge pulls it sideways by the sampling's pattern, the same way in every
    /// room, and no covariance sees it.
    pub normals: Vec<DVec3>,
    /// Whether each source's side is known ([`Patch::sided`]).
    pub sided: Vec<bool>,
    /// The targets: the local planes at every point (or every k-th, at most TARGETS) that
    /// lie on a surface.
    pub patches: Vec<Patch>,
    tree: ImmutableKdTree<f32, 3>,
    pub features: Vec<Feature>,
    /// The nearest range in each cell of azimuth and elevation, metres (infinite: none).
    ranges: Vec<f32>,
    /// The farthest range in each cell, metres (negative infinity: none).
    far: Vec<f32>,
}

impl Cloud {
    /// The cloud of `points` (finite, in the station's frame).
    pub(crate) fn new(points: &[Point]) -> Cloud {
        let raw: &[[f32; 3]] = bytemuck::cast_slice(points);
        let all = ImmutableKdTree::<f32, 3>::new_from_slice(raw).expect("finite points");
        let stride = points.len().div_ceil(TARGETS).max(1);
        let targets: Vec<DVec3> = points.iter().step_by(stride).map(to_d).collect();
        let k = NonZero::new(QUADRIC_NEIGHBOURS.min(points.len()).max(1)).expect("non-zero");
        let planes: Vec<Option<Patch>> = targets
            .par_iter()
            .map(|p| {
                let q = [p.x as f32, p.y as f32, p.z as f32];
                let near: Vec<DVec3> = all
                    .query(&q)
                    .nearest_n::<SquaredEuclidean<f32>>(k)
                    .execute()
                    .iter()
                    .map(|n| to_d(&points[n.item as usize]))
                    .collect();
                local_plane(&near)
            })
            .collect();
        // The sources: every k-th target (an even spread in scan order), with its normal.
        let every = targets.len().div_ceil(FINE).max(1);
        let fine: Vec<DVec3> = targets.iter().step_by(every).copied().collect();
        let normals = planes
            .iter()
            .step_by(every)
            .map(|p| p.map_or(DVec3::ZERO, |p| p.normal))
            .collect();
        let sided = planes
            .iter()
            .step_by(every)
            .map(|p| p.is_some_and(|p| p.sided))
            .collect();
        let patches: Vec<Patch> = planes.into_iter().flatten().collect();
        let centres: Vec<[f32; 3]> = patches
            .iter()
            .map(|p| [p.centre.x as f32, p.centre.y as f32, p.centre.z as f32])
            .collect();
        let tree = ImmutableKdTree::<f32, 3>::new_from_slice(&centres).expect("finite points");
        Cloud {
            count: points.len(),
            features: features(points),
            ranges: range_grid(points, f32::INFINITY, f32::min),
            far: range_grid(points, f32::NEG_INFINITY, f32::max),
            fine,
            normals,
            sided,
            patches,
            tree,
        }
    }

    /// Whether the room's planes include two walls that are not parallel: what the plane
    /// search needs (a cave's or a garden's scan shows none, and is searched by its local
    /// features instead).
    pub(crate) fn walled(&self) -> bool {
        let wall = |f: &&Feature| f.normal.z.abs() < VERTICAL;
        let walls: Vec<&Feature> = self.features.iter().filter(wall).collect();
        walls
            .iter()
            .any(|a| walls.iter().any(|b| a.normal.cross(b.normal).z.abs() > 0.5))
    }

    /// The sources on vertical surfaces (in the site frame `pose` makes): a plan's points.
    pub(crate) fn walls(&self, pose: &Rigid) -> Vec<[f32; 3]> {
        self.fine
            .iter()
            .zip(&self.normals)
            .filter(|(_, n)| **n != DVec3::ZERO && (pose.r * **n).z.abs() < 0.5)
            .map(|(p, _)| pose.apply(*p).as_vec3().to_array())
            .collect()
    }

    /// The turn that makes the station's largest floor or ceiling horizontal (none if it
    /// shows neither): its pitch and roll, from the scan alone.
    pub(crate) fn levelling(&self) -> DMat3 {
        let up = self
            .features
            .iter()
            .filter(|f| f.normal.z.abs() > HORIZONTAL)
            .max_by_key(|f| f.support)
            .map(|f| f.normal * f.normal.z.signum());
        match up {
            Some(n) => DMat3::from_quat(glam::DQuat::from_rotation_arc(n, DVec3::Z)),
            None => DMat3::IDENTITY,
        }
    }

    /// The patch nearest `x` (the station's frame) within `max` metres, and the distance
    /// to its centre.
    pub(crate) fn nearest(&self, x: DVec3, max: f64) -> Option<(&Patch, f64)> {
        if self.patches.is_empty() {
            return None;
        }
        let q = [x.x as f32, x.y as f32, x.z as f32];
        let n = self
            .tree
            .query(&q)
            .nearest_one::<SquaredEuclidean<f32>>()
            .execute();
        let d = (n.distance as f64).sqrt();
        (d <= max).then(|| (&self.patches[n.item as usize], d))
    }

    /// Whether this station saw through `x` (its frame): a surface farther than `x` in `x`'s
    /// direction, nearer ones in none of the neighbouring cells, by more than `margin` metres.
    /// A point another station places there is in space this one saw empty.
    pub(crate) fn saw_through(&self, x: DVec3, margin: f64) -> bool {
        self.around(x)
            .is_some_and(|(r, near, _)| near.is_finite() && r + margin < near)
    }

    /// Source `k`'s normal where the side it was seen from is known, else zero: what
    /// [`contradicts`](Self::contradicts) takes.
    pub(crate) fn side(&self, k: usize) -> DVec3 {
        if self.sided[k] {
            self.normals[k]
        } else {
            DVec3::ZERO
        }
    }

    /// Whether a point at `x` of a surface seen from the side `normal` faces (both in this
    /// station's frame; `normal` zero where the side is not known) contradicts what this
    /// station saw: it lies in space seen empty, or on the back of a surface seen, facing away
    /// from it (two scenes joined back to back, or the rooms on the two sides of one wall).
    pub(crate) fn contradicts(&self, x: DVec3, normal: DVec3) -> bool {
        self.saw_through(x, FREE_MARGIN) || (normal != DVec3::ZERO && self.backs(x, normal))
    }

    /// Whether `x`, on a surface facing `normal`, lies on the back of a patch this station saw
    /// from a known side.
    fn backs(&self, x: DVec3, normal: DVec3) -> bool {
        self.nearest(x, BACK_REACH).is_some_and(|(p, _)| {
            p.sided
                && p.normal.dot(normal) < FACING_AWAY
                && p.normal.dot(x - p.centre).abs() < BACK_GAP
        })
    }

    /// Whether this station saw a surface at `x` (its frame): in `x`'s direction and the
    /// neighbouring cells it saw surfaces between nearer and farther than `x`, within `margin`
    /// metres. Unlike matching `x` to a patch, it does not depend on how densely this station
    /// sampled that surface (a far floor, seen at grazing incidence, is sparse).
    pub(crate) fn sees(&self, x: DVec3, margin: f64) -> bool {
        self.around(x)
            .is_some_and(|(r, near, far)| near - margin <= r && r <= far + margin)
    }

    /// `x`'s range, and the nearest and farthest ranges this station saw in its direction's
    /// cell and the neighbouring ones (infinite, negative infinite: none); `None` at the
    /// station itself.
    fn around(&self, x: DVec3) -> Option<(f64, f64, f64)> {
        let r = x.length();
        if r < 1e-6 {
            return None;
        }
        let (az, el) = cell(x);
        let (mut near, mut far) = (f32::INFINITY, f32::NEG_INFINITY);
        for de in -1i64..=1 {
            let e = el as i64 + de;
            if !(0..EL_CELLS as i64).contains(&e) {
                continue;
            }
            for da in -1i64..=1 {
                let a = (az as i64 + da).rem_euclid(AZ_CELLS as i64) as usize;
                near = near.min(self.ranges[e as usize * AZ_CELLS + a]);
                far = far.max(self.far[e as usize * AZ_CELLS + a]);
            }
        }
        Some((r, near as f64, far as f64))
    }
}

fn to_d(p: &Point) -> DVec3 {
    DVec3::new(p.x as f64, p.y as f64, p.z as f64)
}

/// The surface of a point's neighbours (nearest first), if they lie on one: the plane of the
/// nearest `NEIGHBOURS` (the least eigenvector of their scatter), then the quadric over it that
/// passes through all of them ([`Patch`]).
fn local_plane(near: &[DVec3]) -> Option<Patch> {
    let (n, mean, eig) = scatter(near.iter().take(NEIGHBOURS).copied());
    if n < 5.0 {
        return None;
    }
    let k = eig.eigenvalues.imin();
    let total = eig.eigenvalues.sum();
    // NaN (points on top of each other) fails the first test too.
    if total.is_nan() || total <= 0.0 || eig.eigenvalues[k] / total > CURVED {
        return None;
    }
    let v = |c: usize| {
        let e = eig.eigenvectors.column(c);
        DVec3::from(e.into_owned()).normalize()
    };
    let mean = DVec3::from(mean);
    let (normal, e1) = (v(k), v((k + 1) % 3));
    let e2 = normal.cross(e1);
    let (centre, normal, curvature) = match quadric(near, mean, normal, e1, e2) {
        Some(q) => q,
        None => (mean, normal, [0.0; 6]),
    };
    // Toward the station, at the frame's origin: the side the surface was seen from. (Turning
    // the normal over turns the heights' sign with it.)
    let facing = normal.dot(centre);
    let flip = if facing > 0.0 { -1.0 } else { 1.0 };
    Some(Patch {
        centre,
        normal: flip * normal,
        curvature: curvature.map(|c| flip as f32 * c),
        sided: facing.abs() > SIDED * centre.length(),
    })
}

/// The quadric `w = f + a·u + b·v + c·u² + d·uv + e·v²` through `near`, in the frame of their
/// plane (`u`, `v` along `e1`, `e2` from `mean`, `w` along `normal`), as the surface point over
/// `mean`, the normal there and the curvature tensor in the station's frame; `None` where the
/// neighbours do not fix it (fewer than eight, or on one or two scan lines: a patch seen near
/// grazing), for which the plane serves.
fn quadric(
    near: &[DVec3],
    mean: DVec3,
    normal: DVec3,
    e1: DVec3,
    e2: DVec3,
) -> Option<(DVec3, DVec3, [f32; 6])> {
    use nalgebra::{Matrix6, Vector6};
    if near.len() < 8 {
        return None;
    }
    // Tangent offsets in units of the patch's radius, so that the conditioning test is
    // independent of the scale.
    let radius = (near
        .iter()
        .map(|p| (*p - mean).length_squared())
        .sum::<f64>()
        / near.len() as f64)
        .sqrt();
    if radius <= 0.0 {
        return None;
    }
    let (mut m, mut rhs) = (Matrix6::<f64>::zeros(), Vector6::<f64>::zeros());
    for p in near {
        let d = *p - mean;
        let (u, v, w) = (d.dot(e1) / radius, d.dot(e2) / radius, d.dot(normal));
        let row = Vector6::new(1.0, u, v, u * u, u * v, v * v);
        m += row * row.transpose();
        rhs += row * w;
    }
    let chol = m.cholesky()?;
    let l = chol.l_dirty().diagonal();
    // Points on two scan lines leave the curvature across them free: the smallest pivot of
    // the factor then vanishes against the largest.
    if l.min() < 1e-2 * l.max() {
        return None;
    }
    let q = chol.solve(&rhs);
    let (f, a, b) = (q[0], q[1] / radius, q[2] / radius);
    let r2 = radius * radius;
    let (c, d, e) = (q[3] / r2, q[4] / r2, q[5] / r2);
    let centre = mean + f * normal;
    let surface_normal = (normal - a * e1 - b * e2).normalize();
    // K = c·e1e1ᵀ + d/2·(e1e2ᵀ + e2e1ᵀ) + e·e2e2ᵀ.
    let k = |i: usize, j: usize| {
        let (p, q) = (e1[i], e2[i]);
        let (r, s) = (e1[j], e2[j]);
        (c * p * r + 0.5 * d * (p * s + q * r) + e * q * s) as f32
    };
    Some((
        centre,
        surface_normal,
        [k(0, 0), k(1, 1), k(2, 2), k(0, 1), k(0, 2), k(1, 2)],
    ))
}

/// The room's planes, normals toward the scanner, with their support.
fn features(points: &[Point]) -> Vec<Feature> {
    const TAU: f64 = 0.04;
    // A room's planes from an even 20 k of its points: the coarse search needs their normals
    // to a fraction of a degree and their offsets to centimetres, which so many give.
    const COUNT: usize = 20_000;
    let stride = points.len().div_ceil(COUNT).max(1);
    let picked: Vec<Point> = points.iter().step_by(stride).copied().collect();
    let sample: Vec<DVec3> = picked.iter().map(to_d).collect();
    let min_points = (picked.len() / 100).max(30);
    find_planes(&picked, TAU, min_points)
        .into_iter()
        .map(|(n, c)| {
            let (n, c) = if c < 0.0 { (-n, -c) } else { (n, c) };
            let normal = DVec3::from(n);
            let support = sample
                .iter()
                .filter(|p| (normal.dot(**p) + c).abs() < TAU)
                .count();
            Feature {
                normal,
                offset: c,
                support,
            }
        })
        .collect()
}

/// The cell of direction `x`: azimuth from −180°, elevation from −90°.
fn cell(x: DVec3) -> (usize, usize) {
    let az = x.y.atan2(x.x).to_degrees() + 180.0;
    let el = (x.z / x.length()).clamp(-1.0, 1.0).asin().to_degrees() + 90.0;
    let a = ((az / GRID_DEG) as usize).min(AZ_CELLS - 1);
    let e = ((el / GRID_DEG) as usize).min(EL_CELLS - 1);
    (a, e)
}

/// Per cell of azimuth and elevation, the ranges of `points` in it folded by `fold` from
/// `none`.
fn range_grid(points: &[Point], none: f32, fold: fn(f32, f32) -> f32) -> Vec<f32> {
    let mut grid = vec![none; AZ_CELLS * EL_CELLS];
    for p in points {
        let x = to_d(p);
        let r = x.length();
        if r > 1e-6 {
            let (a, e) = cell(x);
            let g = &mut grid[e * AZ_CELLS + a];
            *g = fold(*g, r as f32);
        }
    }
    grid
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The neighbours of a point on a sphere of radius `r` about the origin's side `-z`
    /// (seen from the centre, as a station inside a cave sees its rock): a grid of `step`
    /// metres over the tangent plane, projected onto the sphere, nearest first.
    fn bowl(r: f64, step: f64, count: usize) -> Vec<DVec3> {
        let mut near: Vec<DVec3> = (-4..=4)
            .flat_map(|i| (-4..=4).map(move |j| (i as f64 * step, j as f64 * step)))
            .map(|(u, v)| DVec3::new(u + 0.3 * step, v, -r).normalize() * r)
            .collect();
        let at = near[40];
        near.sort_by(|a, b| (*a - at).length().total_cmp(&(*b - at).length()));
        near.truncate(count);
        near
    }

    /// On a curved surface the quadric passes through it where the centroid's plane sits
    /// inside: of points on a 1 m sphere 3 cm apart, the plane through the 24 nearest is
    /// millimetres off the sphere, the quadric micrometres; its distance's sign is toward the
    /// station.
    #[test]
    fn the_quadric_patch_lies_on_a_curved_wall() {
        let r = 1.0;
        let near = bowl(r, 0.03, QUADRIC_NEIGHBOURS);
        let patch = local_plane(&near).expect("a surface");
        // The normal faces the station, at the sphere's centre.
        assert!(patch.normal.dot(-patch.centre) > 0.99, "{patch:?}");
        let on = |x: DVec3| x.normalize() * r;
        let mean = near.iter().sum::<DVec3>() / near.len() as f64;
        let plane_off = r - mean.length();
        assert!(plane_off > 1e-3, "the centroid is {plane_off} m inside");
        for probe in [near[0], near[3], (near[0] + near[5]) / 2.0] {
            let x = on(probe);
            let (d, g) = patch.distance(x);
            assert!(d.abs() < 2e-5, "{x:?}: {d} m off the sphere");
            // The gradient is the sphere's normal there, toward the centre.
            assert!(g.dot(-x.normalize()) > 1.0 - 1e-6, "{g:?} at {x:?}");
            // A point 5 mm nearer the station is 5 mm in front of the surface.
            let (d, _) = patch.distance(x * (1.0 - 0.005 / r));
            assert!((d - 0.005).abs() < 2e-5, "{d}");
        }
    }

    /// On a plane the quadric is the plane, and points on two scan lines (a patch seen at
    /// grazing) fall back to the plane alone.
    #[test]
    fn a_flat_or_thin_patch_has_no_curvature() {
        let flat: Vec<DVec3> = (0..24)
            .map(|k| DVec3::new((k % 6) as f64 * 0.02, (k / 6) as f64 * 0.03, 2.0))
            .collect();
        let p = local_plane(&flat).expect("a plane");
        assert!(p.curvature.iter().all(|c| c.abs() < 1e-6), "{p:?}");
        assert!((p.distance(DVec3::new(0.05, 0.05, 2.0)).0).abs() < 1e-12);
        let lines: Vec<DVec3> = (0..24)
            .map(|k| DVec3::new((k % 12) as f64 * 0.01, (k / 12) as f64 * 0.2, 2.0))
            .collect();
        let mean = lines.iter().sum::<DVec3>() / 24.0;
        assert!(quadric(&lines, mean, DVec3::Z, DVec3::X, DVec3::Y).is_none());
    }
}
