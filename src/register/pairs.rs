//! The pair search: each pair of stations searched with no initial guess, by the room's planes
//! ([`coarse`](super::coarse)) where both show two walls that turn, by local features
//! ([`fpfh`](super::fpfh)) where not; the best hypotheses refined by ICP on a subsample and
//! judged: a pose that puts points where the other station saw empty space or on the back of
//! what it saw is no pose of one scene, and a runner-up that fits as well makes the pair
//! ambiguous (or degenerate: [`slide`]).

use glam::{DMat3, DVec3};
use rayon::prelude::*;

use super::cloud::Cloud;
use super::rigid::Rigid;
use super::{coarse, fpfh, icp, signed_axis, CandidatePose, Progress, RegisterOptions};
use crate::error::Result;

/// The least share of a station's points on another's surfaces for the two to be a pair.
const MIN_OVERLAP: f64 = 0.1;
/// The largest share of a station's points in space the other saw empty, for a pose to be
/// a pose of one scene. Right poses of the tests' sites show none (the margin is 15 cm); a
/// furnished room turned half a turn onto itself shows a few per cent where its furniture
/// lands; a person walking through a scan, a per cent or so.
pub(super) const MAX_CONFLICT: f64 = 0.02;
/// How far beyond the ranges a station saw in a direction a point may be and still be on
/// what it saw, metres.
const SEEN_MARGIN: f64 = 0.05;
/// A runner-up with no conflicts and at least this share of the best's matched points is as
/// good an answer: the share itself differs between two right answers of a symmetric room
/// (what each station's blind spots under and over it hide differs), 0.78 in one test.
const AMBIGUOUS: f64 = 0.5;
/// A runner-up with no conflicts whose points lie on what the other station saw about as
/// often as the best's (the share of each station's points, the smaller of the two) is as
/// good an answer too. The matched share alone also counts how densely the other station
/// sampled a surface: a bare room's half turn puts one station's near floor on the other's
/// far floor, sparse at grazing incidence, and its matched share fell to 0.46 of the true
/// pose's (seed 1332 of the bare-room test, 17 of 451 seeds below 0.5) while its points lay
/// on what the other saw as often (0.998 against 0.969). In the furnished rooms' tests the
/// runners-up that pass the conflict test are also within the matched share's bound.
const SEEN_AMBIGUOUS: f64 = 0.9;
/// Coarse hypotheses refined for each pair.
const TRIED: usize = 4;
/// Source points each pairwise refinement uses: it only has to land a hypothesis in the right
/// basin and judge its overlap (to a few per cent); the joint fit refines it. 1000 gave the
/// same final errors as 2000 to 0.01 mm on the register tests' seeds 201–206, in half the
/// pair search's queries.
const PAIR_POINTS: usize = 1000;
/// The first correspondence distance of a pair's refinement, metres: how far off a coarse
/// hypothesis may be (its planes' offsets are found to centimetres), and its iterations.
const PAIR_REACH: f64 = 0.3;
const PAIR_ITERATIONS: usize = 40;

/// A pair searched: the relative pose `j → i` (`X_i = A·X_j`) and how well it fits.
pub(super) struct PairFit {
    pub i: usize,
    pub j: usize,
    pub relative: Rigid,
    pub overlap: f64,
}

/// What a pair's search found.
pub(super) enum Pair {
    Fit(PairFit),
    /// Several poses that fit as well, best first.
    Ambiguous(Vec<CandidatePose>),
    Nothing,
}

/// Where a pair's hypotheses come from.
enum Search<'a> {
    /// The room's planes.
    Planes,
    /// The two stations' local features.
    Features(&'a fpfh::Keypoints, &'a fpfh::Keypoints),
}

/// Searches every pair `(i, j)`, `i < j`, of which one station at least is free (each pair is
/// independent: all at once), first by the room's planes where both stations show two walls
/// that turn, then by local features the pairs the planes left without a fit; one step of
/// `progress` a pair. The features are found before that search, for the stations it needs,
/// all at once: found lazily within it, a station's could be asked for by the very thread
/// finding them (rayon's threads take on other work while they wait).
pub(super) fn search_all(
    clouds: &[&Cloud],
    fixed: &[bool],
    levels: &[DMat3],
    opts: &RegisterOptions,
    progress: &Progress,
) -> Result<Vec<(usize, usize, Pair)>> {
    let n = clouds.len();
    let todo: Vec<(usize, usize)> = (0..n)
        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
        .filter(|&(i, j)| !(fixed[i] && fixed[j]))
        .collect();
    progress.advance(n * (n - 1) / 2 - todo.len());
    let by_planes: Vec<Option<Pair>> = todo
        .par_iter()
        .map(|&(i, j)| {
            opts.cancel.check()?;
            let pair = if clouds[i].walled() && clouds[j].walled() {
                Some(search_pair(clouds, i, j, levels, opts, Search::Planes)?)
                    .filter(|p| !matches!(p, Pair::Nothing))
            } else {
                None
            };
            if pair.is_some() {
                progress.advance(1);
            }
            Ok(pair)
        })
        .collect::<Result<_>>()?;
    let left: Vec<usize> = (0..todo.len())
        .filter(|&k| by_planes[k].is_none())
        .collect();
    let mut needed = vec![false; n];
    for &k in &left {
        needed[todo[k].0] = true;
        needed[todo[k].1] = true;
    }
    let keys: Vec<Option<fpfh::Keypoints>> = if left.is_empty() {
        (0..n).map(|_| None).collect()
    } else {
        let voxel = fpfh::site_voxel(clouds);
        clouds
            .par_iter()
            .zip(&needed)
            .map(|(c, need)| need.then(|| fpfh::keypoints(&c.fine, voxel)))
            .collect()
    };
    let by_features: Vec<(usize, Pair)> = left
        .par_iter()
        .map(|&k| {
            opts.cancel.check()?;
            let (i, j) = todo[k];
            // Every station a pair left is in has its features.
            let pair = match (&keys[i], &keys[j]) {
                (Some(ki), Some(kj)) => {
                    search_pair(clouds, i, j, levels, opts, Search::Features(ki, kj))?
                }
                _ => Pair::Nothing,
            };
            progress.advance(1);
            Ok((k, pair))
        })
        .collect::<Result<_>>()?;
    let mut found: Vec<Option<Pair>> = by_planes;
    for (k, pair) in by_features {
        found[k] = Some(pair);
    }
    Ok(todo
        .iter()
        .zip(found)
        .map(|(&(i, j), p)| (i, j, p.unwrap_or(Pair::Nothing)))
        .collect())
}

/// Searches the pose of `j` against `i` (`i` at its rig's levelling, yaw zero), refines the
/// best hypotheses and judges them.
fn search_pair(
    clouds: &[&Cloud],
    i: usize,
    j: usize,
    levels: &[DMat3],
    opts: &RegisterOptions,
    by: Search,
) -> Result<Pair> {
    let ti = Rigid {
        r: levels[i],
        t: DVec3::ZERO,
    };
    let (ci, cj) = (clouds[i], clouds[j]);
    let starts = match by {
        Search::Planes => coarse::candidates(ci, &ti, cj, levels[j], TRIED),
        Search::Features(ki, kj) => fpfh::candidates(ki, &ti, kj, levels[j], opts.dof, TRIED),
    };
    judge(ci, cj, ti, starts, i, j, opts)
}

/// A hypothesis refined that passed the conflict and overlap tests.
struct Hypothesis {
    pose: Rigid,
    /// The share of `j`'s points on `i`'s surfaces.
    overlap: f64,
    /// The RMS residual of its matched points, metres.
    rms: f64,
    /// The smaller share of either station's points on what the other saw.
    seen: f64,
}

/// Refines the hypotheses `starts` of station `j`'s pose against `i` (at `ti`) and judges
/// them: none that fits, one, or several that fit as well.
fn judge(
    ci: &Cloud,
    cj: &Cloud,
    ti: Rigid,
    starts: Vec<Rigid>,
    i: usize,
    j: usize,
    opts: &RegisterOptions,
) -> Result<Pair> {
    let mut fits: Vec<Hypothesis> = Vec::new();
    for start in starts {
        let mut poses = [ti, start];
        let two = [ci, cj];
        let problem = icp::Problem {
            clouds: &two,
            edges: &[(1, 0)],
            fixed: &[true, false],
            dof: opts.dof,
            stride: cj.fine.len().div_ceil(PAIR_POINTS).max(1),
            reach: PAIR_REACH,
            max_iterations: PAIR_ITERATIONS,
            huber: icp::HUBER_FIRST,
            one_step: false,
            cancel: &opts.cancel,
        };
        let refined = problem.solve(&mut poses)?;
        if conflict(ci, &poses[0], cj, &poses[1]) > MAX_CONFLICT
            || conflict(cj, &poses[1], ci, &poses[0]) > MAX_CONFLICT
        {
            continue;
        }
        let overlap = refined.overlap[1];
        if overlap < MIN_OVERLAP {
            continue;
        }
        if !fits.iter().any(|f| f.pose.same_answer(&poses[1])) {
            fits.push(Hypothesis {
                pose: poses[1],
                overlap,
                rms: refined.rms[1],
                seen: seen(ci, &poses[0], cj, &poses[1]).min(seen(cj, &poses[1], ci, &poses[0])),
            });
        }
    }
    fits.sort_by(|a, b| b.overlap.total_cmp(&a.overlap));
    let Some(best) = fits.first() else {
        return Ok(Pair::Nothing);
    };
    if let Some(next) = fits.get(1) {
        if next.overlap >= AMBIGUOUS * best.overlap || next.seen >= SEEN_AMBIGUOUS * best.seen {
            return Ok(Pair::Ambiguous(
                fits.iter()
                    .map(|f| CandidatePose {
                        pose: f.pose.pose(),
                        rms: f.rms,
                        overlap: f.overlap,
                    })
                    .collect(),
            ));
        }
    }
    Ok(Pair::Fit(PairFit {
        i,
        j,
        relative: ti.inverse().then_after(&best.pose),
        overlap: best.overlap,
    }))
}

/// The direction two equally good poses of one yaw lie apart along (the first two such),
/// its largest component positive: a shift the scene does not fix. `None` where the poses
/// differ by a turn (a room that maps onto itself).
pub(super) fn slide(candidates: &[CandidatePose]) -> Option<[f64; 3]> {
    /// Degrees within which two candidates are of one yaw, and metres beyond which they are
    /// two places (the pair search's hypotheses of one pose settle millimetres apart).
    const SAME_YAW: f64 = 2.0;
    const APART: f64 = 0.05;
    candidates.iter().enumerate().find_map(|(k, a)| {
        candidates[k + 1..].iter().find_map(|b| {
            let turn = (a.pose.yaw - b.pose.yaw + 540.0).rem_euclid(360.0) - 180.0;
            let d = DVec3::from(b.pose.position) - DVec3::from(a.pose.position);
            (turn.abs() < SAME_YAW && d.length() > APART)
                .then(|| signed_axis(d.normalize().to_array()))
        })
    })
}

/// The stations' groups that the pairs join.
pub(super) fn groups(n: usize, pairs: &[PairFit]) -> Vec<Vec<usize>> {
    let mut group: Vec<usize> = (0..n).collect();
    fn root(g: &mut [usize], mut s: usize) -> usize {
        while g[s] != s {
            g[s] = g[g[s]];
            s = g[s];
        }
        s
    }
    for p in pairs {
        let (a, b) = (root(&mut group, p.i), root(&mut group, p.j));
        group[a.max(b)] = a.min(b);
    }
    let mut out: Vec<Vec<usize>> = Vec::new();
    let mut index = std::collections::HashMap::new();
    for s in 0..n {
        let r = root(&mut group, s);
        let k = *index.entry(r).or_insert_with(|| {
            out.push(Vec::new());
            out.len() - 1
        });
        out[k].push(s);
    }
    out
}

/// The share of `b`'s points (placed by `tb`) on surfaces `a` (placed by `ta`) saw.
fn seen(a: &Cloud, ta: &Rigid, b: &Cloud, tb: &Rigid) -> f64 {
    share(ta, b, tb, |x, _| a.sees(x, SEEN_MARGIN))
}

/// The share of `b`'s points (placed by `tb`) that contradict what `a` (placed by `ta`) saw:
/// in space it saw empty, or on the back of a surface it saw.
pub(super) fn conflict(a: &Cloud, ta: &Rigid, b: &Cloud, tb: &Rigid) -> f64 {
    share(ta, b, tb, |x, n| a.contradicts(x, n))
}

/// The share of (up to 4 000 of) `b`'s sources, placed by `tb` and taken into the frame of
/// a station placed by `ta`, for which `test` holds of the point and the side it was seen
/// from (its normal; zero where not known).
fn share(ta: &Rigid, b: &Cloud, tb: &Rigid, test: impl Fn(DVec3, DVec3) -> bool) -> f64 {
    const POINTS: usize = 4000;
    let to_a = ta.inverse().then_after(tb);
    let stride = b.fine.len().div_ceil(POINTS).max(1);
    let (mut all, mut hits) = (0usize, 0usize);
    for (k, p) in b.fine.iter().enumerate().step_by(stride) {
        all += 1;
        if test(to_a.apply(*p), to_a.r * b.side(k)) {
            hits += 1;
        }
    }
    hits as f64 / all.max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::Pose;

    fn fit(i: usize, j: usize) -> PairFit {
        PairFit {
            i,
            j,
            relative: Rigid {
                r: DMat3::IDENTITY,
                t: DVec3::ZERO,
            },
            overlap: 0.5,
        }
    }

    fn candidate(position: [f64; 3], yaw: f64) -> CandidatePose {
        CandidatePose {
            pose: Pose {
                position,
                yaw,
                ..Pose::default()
            },
            rms: 0.005,
            overlap: 0.4,
        }
    }

    #[test]
    fn the_pairs_join_stations_into_groups_in_order() {
        assert_eq!(
            groups(5, &[fit(3, 4), fit(0, 1)]),
            [vec![0, 1], vec![2], vec![3, 4]]
        );
        // A chain through a later station joins its ends.
        assert_eq!(
            groups(4, &[fit(0, 3), fit(1, 3), fit(2, 1)]),
            [vec![0, 1, 2, 3]]
        );
        assert_eq!(groups(2, &[]), [vec![0], vec![1]]);
    }

    #[test]
    fn two_fits_of_one_yaw_apart_slide_along_the_line_between_them() {
        // Along a corridor: the direction, its largest component positive either way round.
        let along = slide(&[
            candidate([1.0, 2.0, 0.0], 10.0),
            candidate([-2.0, 2.0, 0.0], 11.5),
        ]);
        assert_eq!(along, Some([1.0, 0.0, 0.0]));
        let back = slide(&[
            candidate([-2.0, 2.0, 0.0], 11.5),
            candidate([1.0, 2.0, 0.0], 10.0),
        ]);
        assert_eq!(back, along);
        // Yaws across the ±180° seam are one yaw.
        let seam = slide(&[
            candidate([0.0, 0.0, 0.0], 179.5),
            candidate([0.0, -1.0, 0.0], -179.5),
        ]);
        assert_eq!(seam, Some([0.0, 1.0, 0.0]));
        // A half turn is a symmetric room, not a slide; nor are two settlings of one pose.
        assert_eq!(
            slide(&[candidate([0.0; 3], 0.0), candidate([3.0, 0.0, 0.0], 180.0)]),
            None
        );
        assert_eq!(
            slide(&[candidate([0.0; 3], 0.0), candidate([0.01, 0.0, 0.0], 0.5)]),
            None
        );
        // The first such pair, wherever it is in the list.
        let later = slide(&[
            candidate([0.0; 3], 0.0),
            candidate([0.0; 3], 90.0),
            candidate([0.0, 0.0, 2.0], 90.0),
        ]);
        assert_eq!(later, Some([0.0, 0.0, 1.0]));
    }
}
