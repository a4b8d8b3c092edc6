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
use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rayon::prelude::*;
use std::num::NonZero;

use super::rigid::Rigid;
use crate::calibrate::planes::find_planes;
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
/// Neighbours of a target's local plane.
const NEIGHBOURS: usize = 12;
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

/// A local plane: its centre and unit normal, in the station's frame, the normal toward the
/// station (the side a lidar saw it from: no lidar sees a wall from behind).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Patch {
    pub centre: DVec3,
    pub normal: DVec3,
    /// Whether the side it was seen from is known (it was not seen near grazing).
    pub sided: bool,
}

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
        let k = NonZero::new(NEIGHBOURS.min(points.len()).max(1)).expect("non-zero");
        let planes: Vec<Option<Patch>> = targets
            .par_iter()
            .map(|p| {
                let q = [p.x as f32, p.y as f32, p.z as f32];
                let near = all
                    .query(&q)
                    .nearest_n::<SquaredEuclidean<f32>>(k)
                    .execute();
                local_plane(near.iter().map(|n| to_d(&points[n.item as usize])))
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
        let wall = |f: &&Feature| f.normal.z.abs() < 0.25;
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
            .filter(|f| f.normal.z.abs() > 0.9)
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

/// The count, mean and eigen-decomposed covariance of `points`: the plane through them is
/// the mean and the least eigenvalue's vector.
pub(crate) fn scatter(
    points: impl Iterator<Item = DVec3>,
) -> (f64, Vector3<f64>, SymmetricEigen<f64, nalgebra::U3>) {
    let (mut n, mut sum, mut outer) = (0.0f64, Vector3::zeros(), Matrix3::zeros());
    for p in points {
        let x = Vector3::new(p.x, p.y, p.z);
        n += 1.0;
        sum += x;
        outer += x * x.transpose();
    }
    let mean = sum / n.max(1.0);
    let cov = outer / n.max(1.0) - mean * mean.transpose();
    (n, mean, SymmetricEigen::new(cov))
}

/// The plane of a point's neighbours, if they lie on one.
fn local_plane(near: impl Iterator<Item = DVec3>) -> Option<Patch> {
    let (n, mean, eig) = scatter(near);
    if n < 5.0 {
        return None;
    }
    let k = eig.eigenvalues.imin();
    let total = eig.eigenvalues.sum();
    // NaN (points on top of each other) fails the first test too.
    if total.is_nan() || total <= 0.0 || eig.eigenvalues[k] / total > CURVED {
        return None;
    }
    let normal = eig.eigenvectors.column(k);
    let centre = DVec3::new(mean.x, mean.y, mean.z);
    let normal = DVec3::new(normal.x, normal.y, normal.z).normalize();
    // Toward the station, at the frame's origin: the side the surface was seen from.
    let facing = normal.dot(centre);
    Some(Patch {
        centre,
        normal: if facing > 0.0 { -normal } else { normal },
        sided: facing.abs() > SIDED * centre.length(),
    })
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
            let normal = DVec3::new(n.x, n.y, n.z);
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
