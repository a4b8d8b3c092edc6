//! Placing the stations: the spanning tree of the pairs' best fits gives every station a start,
//! one refinement of all poses over every overlapping pair (both ways) the answer, so that no
//! station's pose depends on the order of the inputs; then the placed site's consistency is
//! checked and each station's sigmas worked out.

use glam::DMat3;

use super::cloud::Cloud;
use super::pairs::{self, Pair, PairFit, MAX_CONFLICT};
use super::rigid::Rigid;
use super::{
    icp, CandidatePose, Dof, PlacedStation, PoseSigma, Progress, RegisterError, RegisterOptions,
    Registration, Weakest,
};
use crate::error::Result;
use crate::rig::Pose;

/// The share of a station's residual RMS that its horizontal position may be off by beyond
/// what the covariance counts: the range noise of the scans (station 0's most: the site's
/// frame is its surfaces) biases the surfaces' local fits the same way in every cell, and no
/// spread of the residuals shows a shift they all share. With local planes it was 3 % (over
/// 525 hobby stations the covariance's horizontal sigmas were 1.30 times too small); with the
/// quadrics ([`Patch`](super::cloud::Patch)), over 450 hobby stations (seeds 471–620 of the
/// register tests) the covariance alone gave the errors' RMS over the sigmas 1.07 and 1.07
/// (x, y), one station 4.8 sigmas off; with 2 % (0.14 mm at 1 cm noise) in quadrature, 0.93
/// and 0.94, none beyond 3.8 (3 %: 0.83, 0.84). docs/sites.md has the check on other seeds.
const SYSTEMATIC: f64 = 0.02;
/// Sources a station gives the joint refinement before its last passes on all of them.
const JOINT_POINTS: usize = 5_000;

/// The joint refinement's first correspondence distance, metres (the pairs' fits are within
/// millimetres of one another), and its iterations.
const JOINT_REACH: f64 = 0.1;
const JOINT_ITERATIONS: usize = 30;

/// Places every station. `known[s]`: station `s`'s rig pose is its pose in the site and is
/// kept (none known: station 0's rig pose is the site frame, and the others are found).
pub(super) fn solve(
    clouds: Vec<Cloud>,
    rig_poses: &[Pose],
    known: &[bool],
    names: &[String],
    opts: &RegisterOptions,
    progress: &Progress,
) -> Result<Registration> {
    let n = clouds.len();
    let fixed: Vec<bool> = if known.iter().any(|k| *k) {
        known.to_vec()
    } else {
        (0..n).map(|s| s == 0).collect()
    };
    let refs: Vec<&Cloud> = clouds.iter().collect();
    // What levels each station for the search: its rig's pitch and roll, which the four-degree
    // search keeps; with six, its floor's (or ceiling's) normal, which the fit then refines.
    let levels: Vec<DMat3> = (0..n)
        .map(|s| match opts.dof {
            Dof::Four => level(&rig_poses[s]),
            Dof::Six => clouds[s].levelling(),
        })
        .collect();
    let mut fits = Vec::new();
    let mut ambiguous: Vec<(usize, usize, Vec<CandidatePose>)> = Vec::new();
    for (i, j, pair) in pairs::search_all(&refs, &fixed, &levels, opts, progress)? {
        match pair {
            Pair::Fit(f) => fits.push(f),
            Pair::Ambiguous(c) => ambiguous.push((i, j, c)),
            Pair::Nothing => {}
        }
    }
    let start: Vec<Rigid> = match span(&fits, &fixed, rig_poses) {
        Ok(start) => start,
        Err(placed) => return Err(unplaced(&placed, ambiguous, &fits, names).into()),
    };
    let (poses, refined) = refine(&refs, &fits, &fixed, start, opts)?;
    progress.advance(1);
    consistent(&clouds, &poses, names)?;
    let m = opts.dof.count();
    let stations = (0..n)
        .map(|s| {
            let pose = keep_rig_angles(poses[s].pose(), &rig_poses[s], opts.dof, fixed[s]);
            let (sigma, weakest) = if fixed[s] {
                Default::default()
            } else {
                // The free stations' parameters, in order.
                let before = fixed[..s].iter().filter(|f| !**f).count();
                sigma_of(
                    refined.cov.as_ref().expect("one step's covariance"),
                    before * m,
                    &poses[s],
                    opts.dof,
                    refined.rms[s],
                )
            };
            PlacedStation {
                pose,
                sigma,
                weakest,
                rms: refined.rms[s],
                overlap: refined.overlap[s],
                points: clouds[s].count,
                walls: clouds[s].walls(&poses[s]),
            }
        })
        .collect();
    Ok(Registration {
        stations,
        noise: refined.scale,
        dof: opts.dof,
    })
}

/// Every station's start: the fixed ones' rig poses, then the spanning tree of most overlap
/// from them (Prim's). `Err`: which stations it placed, where it could not reach them all.
fn span(
    fits: &[PairFit],
    fixed: &[bool],
    rig_poses: &[Pose],
) -> std::result::Result<Vec<Rigid>, Vec<bool>> {
    let mut world: Vec<Option<Rigid>> = fixed
        .iter()
        .zip(rig_poses)
        .map(|(f, p)| f.then(|| Rigid::of_pose(p)))
        .collect();
    loop {
        let next = fits
            .iter()
            .filter_map(|p| match (world[p.i], world[p.j]) {
                (Some(wi), None) => Some((p.overlap, p.j, wi.then_after(&p.relative))),
                (None, Some(wj)) => Some((p.overlap, p.i, wj.then_after(&p.relative.inverse()))),
                _ => None,
            })
            .max_by(|a, b| a.0.total_cmp(&b.0));
        match next {
            Some((_, s, pose)) => world[s] = Some(pose),
            None => break,
        }
    }
    if world.iter().all(Option::is_some) {
        Ok(world.into_iter().flatten().collect())
    } else {
        Err(world.iter().map(Option::is_some).collect())
    }
}

/// Why the tree left stations out: an ambiguous (or degenerate) pair that would have joined
/// a placed station to an unplaced one, else the groups the pairs make.
fn unplaced(
    placed: &[bool],
    ambiguous: Vec<(usize, usize, Vec<CandidatePose>)>,
    fits: &[PairFit],
    names: &[String],
) -> RegisterError {
    let Some((i, j, candidates)) = ambiguous
        .into_iter()
        .find(|(i, j, _)| placed[*i] != placed[*j])
    else {
        return RegisterError::Disconnected {
            groups: pairs::groups(placed.len(), fits),
            scans: names.to_vec(),
        };
    };
    let (station, against) = if placed[i] { (j, i) } else { (i, j) };
    let scan = names[station].clone();
    match pairs::slide(&candidates) {
        Some(direction) => RegisterError::Degenerate {
            station,
            scan,
            against,
            direction,
            candidates,
        },
        None => RegisterError::Ambiguous {
            station,
            scan,
            against,
            candidates,
        },
    }
}

/// One refinement of every pose from `start` over every pair that fits, both ways: it settles
/// on a subsample, then takes one step on every source (a pass at full resolution costs a
/// query per source and edge, and from a settled start one step moves the poses by a fraction
/// of their sigmas), whose matches give the covariance, RMS and overlap.
fn refine(
    clouds: &[&Cloud],
    fits: &[PairFit],
    fixed: &[bool],
    start: Vec<Rigid>,
    opts: &RegisterOptions,
) -> Result<(Vec<Rigid>, icp::Refined)> {
    let mut poses = start;
    let edges: Vec<(usize, usize)> = fits.iter().flat_map(|p| [(p.i, p.j), (p.j, p.i)]).collect();
    let most = clouds.iter().map(|c| c.fine.len()).max().unwrap_or(0);
    let settle = icp::Problem {
        clouds,
        edges: &edges,
        fixed,
        dof: opts.dof,
        stride: most.div_ceil(JOINT_POINTS).max(1),
        reach: JOINT_REACH,
        max_iterations: JOINT_ITERATIONS,
        huber: icp::HUBER_FIRST,
        one_step: false,
        cancel: &opts.cancel,
    };
    let settled = settle.solve(&mut poses)?;
    let last = icp::Problem {
        stride: 1,
        reach: settled.reach,
        huber: 0,
        one_step: true,
        ..settle
    };
    let refined = last.solve(&mut poses)?;
    Ok((poses, refined))
}

/// Every pair of stations, placed, must be of one scene: no pose may put points where another
/// station saw empty space, or on the back of what it saw (a wrong pair the tree took would).
fn consistent(clouds: &[Cloud], poses: &[Rigid], names: &[String]) -> Result<()> {
    let n = clouds.len();
    for a in 0..n {
        for b in (0..n).filter(|&b| b != a) {
            let c = pairs::conflict(&clouds[a], &poses[a], &clouds[b], &poses[b]);
            if c > MAX_CONFLICT {
                return Err(RegisterError::Inconsistent {
                    station: b,
                    scan: names[b].clone(),
                    against: a,
                    conflict: c,
                }
                .into());
            }
        }
    }
    Ok(())
}

/// The levelling of a rig's pose: its pitch and roll.
fn level(p: &Pose) -> DMat3 {
    Pose {
        position: [0.0; 3],
        yaw: 0.0,
        ..*p
    }
    .rotation()
}

/// The pose with the rig's own pitch and roll where the search kept them (the angles read
/// back from the matrix would differ by rounding), and a fixed station's as its rig says.
fn keep_rig_angles(mut pose: Pose, rig: &Pose, dof: Dof, first: bool) -> Pose {
    if first {
        return *rig;
    }
    if dof == Dof::Four {
        pose.pitch = rig.pitch;
        pose.roll = rig.roll;
    }
    pose
}

/// A station's sigmas from the covariance of its increments `(ω, v)` (at `offset`), with
/// `SYSTEMATIC` of its residuals' RMS `rms` added to each horizontal position axis, and the
/// direction its position is least sure along.
fn sigma_of(
    cov: &nalgebra::DMatrix<f64>,
    offset: usize,
    pose: &Rigid,
    dof: Dof,
    rms: f64,
) -> (PoseSigma, Weakest) {
    // The position moves by ω×p + v: its covariance is G·C·Gᵀ with G = [−[p]× | I].
    let p = pose.t;
    let cross = nalgebra::Matrix3::new(0.0, -p.z, p.y, p.z, 0.0, -p.x, -p.y, p.x, 0.0);
    let mut c6 = nalgebra::Matrix6::<f64>::zeros();
    let idx: Vec<usize> = match dof {
        Dof::Four => vec![2, 3, 4, 5],
        Dof::Six => (0..6).collect(),
    };
    for (a, &ia) in idx.iter().enumerate() {
        for (b, &ib) in idx.iter().enumerate() {
            c6[(ia, ib)] = cov[(offset + a, offset + b)];
        }
    }
    let mut g = nalgebra::Matrix3x6::<f64>::zeros();
    g.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-cross));
    g.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&nalgebra::Matrix3::identity());
    let mut cp = g * c6 * g.transpose();
    let systematic = (SYSTEMATIC * rms).powi(2);
    cp[(0, 0)] += systematic;
    cp[(1, 1)] += systematic;
    // Pitch and roll about the station's own turned axes.
    let yaw = pose.yaw();
    let (s, c) = yaw.sin_cos();
    let w = c6.fixed_view::<3, 3>(0, 0);
    let turn = nalgebra::Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0);
    let local = turn * w * turn.transpose();
    let sigma = PoseSigma {
        position: [cp[(0, 0)].sqrt(), cp[(1, 1)].sqrt(), cp[(2, 2)].sqrt()],
        yaw: local[(2, 2)].sqrt().to_degrees(),
        pitch: local[(1, 1)].sqrt().to_degrees(),
        roll: local[(0, 0)].sqrt().to_degrees(),
    };
    (sigma, Weakest::of(&cp))
}
