//! Registration: the poses of several stations of one site, from their scans alone.
//!
//! Each station is read and transformed with its rig (its `[pose]` aside), then prepared
//! ([`cloud`]). Every pair is searched with no initial guess ([`coarse`]: the room's planes;
//! stations are nearly level, so by default four degrees of freedom, yaw and a shift), the
//! best few hypotheses refined by point-to-plane ICP ([`icp`]) and judged: a pair whose best
//! pose puts points where the other station saw empty space shares nothing, and one whose
//! runner-up fits as well is ambiguous. The accepted pairs are a graph; its maximum-overlap
//! spanning tree from station 0 gives every station a start, and one refinement of all poses
//! over every overlapping pair, both ways, gives the answer, so that no station's pose depends
//! on the order of the inputs.
//!
//! What registration cannot know (the design notes, section 8): only relative poses (the site
//! frame is station 0's world frame, its rig's `[pose]` where it has one), and a scene that
//! maps onto itself under a motion (a bare rectangular room under half a turn) leaves that
//! motion open: the answer is [`RegisterError::Ambiguous`], not a guess.

mod cloud;
mod coarse;
mod fpfh;
mod icp;
mod preview;
pub(crate) mod rigid;

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

use glam::{DMat3, DVec3};
use rayon::prelude::*;

use crate::cancel::Cancel;
use crate::convert::Station;
use crate::cpu::transform::{transform_swept, CpuKernel};
use crate::error::Result;
use crate::io::source::{InputOptions, Source};
use crate::kernel::KernelParams;
use crate::rig::{Pose, Rig};
use crate::sample::{Point, SweepTracker};
use crate::stream::{collect_swept, Chunks, DEFAULT_CHUNK};

use cloud::Cloud;
use rigid::Rigid;

/// The fewest valid points a station may have.
pub(crate) const MIN_POINTS: usize = 2000;
/// The most samples of a station: its scan is held whole while it is prepared (64 Mi samples,
/// 768 MiB, a scan of 18 hours at 1 kHz), and an endless stream must end in an error, not in
/// exhausted memory.
pub const MAX_SAMPLES: u64 = 1 << 26;
const TOO_MANY: &str = "registration holds a station's scan whole, and takes at most that many \
    (is the input an endless stream?)";
/// The least share of a station's points on another's surfaces for the two to be a pair.
const MIN_OVERLAP: f64 = 0.1;
/// The largest share of a station's points in space the other saw empty, for a pose to be
/// a pose of one scene. Right poses of the tests' sites show none (the margin is 15 cm); a
/// furnished room turned half a turn onto itself shows a few per cent where its furniture
/// lands; a person walking through a scan, a per cent or so.
const MAX_CONFLICT: f64 = 0.02;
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
/// The share of a station's residual RMS that its horizontal position may be off by beyond
/// what the covariance counts: the range noise of the scans (station 0's most: the site's
/// frame is its surfaces) biases the surfaces' local planes the same way in every cell, and
/// no spread of the residuals shows a shift they all share. Measured over 525 stations of
/// simulated hobby sites (seeds 201–206 and 301–470 of the register tests), the covariance's
/// horizontal sigmas were 1.30 times too small (the errors' RMS over them; vertical: 0.92),
/// one station 5.1 sigmas off; with 3 % of the RMS (0.2 mm at 1 cm noise) added in
/// quadrature, 1.01, none beyond 3.5; over 150 seeds it was not chosen on (471–620), see
/// docs/sites.md.
const SYSTEMATIC: f64 = 0.03;
/// Coarse hypotheses refined for each pair.
const TRIED: usize = 4;
/// Source points each pairwise refinement uses: it only has to land a hypothesis in the right
/// basin and judge its overlap (to a few per cent); the joint fit refines it. 1000 gave the
/// same final errors as 2000 to 0.01 mm on the register tests' seeds 201–206, in half the
/// pair search's queries.
const PAIR_POINTS: usize = 1000;
/// Sources a station gives the joint refinement before its last passes on all of them.
const JOINT_POINTS: usize = 5_000;

/// The degrees of freedom the search frees.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub enum Dof {
    /// Yaw and a shift: pitch and roll from the rigs (zero where they have none), for
    /// scanners that stand level.
    #[default]
    Four,
    /// Pitch and roll too, for a scanner that was not levelled.
    Six,
}

impl Dof {
    /// The names [`Dof::from_str`] takes.
    pub const NAMES: [&'static str; 2] = ["4", "6"];
}

impl FromStr for Dof {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Dof, String> {
        match s.trim() {
            "4" => Ok(Dof::Four),
            "6" => Ok(Dof::Six),
            other => Err(format!(
                "'{other}' is not a number of degrees of freedom (4, 6)"
            )),
        }
    }
}

/// Told how far a registration is: (steps done, steps), a step being a station read, a pair
/// searched, or the joint refinement.
pub type RegisterProgress = Arc<dyn Fn(usize, usize) + Send + Sync>;

/// How to register.
#[derive(Clone, Default)]
pub struct RegisterOptions {
    /// Which degrees of freedom are searched.
    pub dof: Dof,
    /// How to read the scans (each [`Station::input`] overrides it).
    pub input: InputOptions,
    /// Stops the run.
    pub cancel: Cancel,
    /// Told after each step.
    pub progress: Option<RegisterProgress>,
    /// The most samples a station's scan may have (`None`: [`MAX_SAMPLES`]); a scan with
    /// more is refused, naming it.
    pub max_samples: Option<u64>,
}

impl fmt::Debug for RegisterOptions {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("RegisterOptions")
            .field("dof", &self.dof)
            .finish_non_exhaustive()
    }
}

/// One-sigma uncertainties of a pose's terms (metres and degrees).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PoseSigma {
    /// Of the position, metres.
    pub position: [f64; 3],
    /// Degrees.
    pub yaw: f64,
    /// Degrees (zero where the rig's is kept).
    pub pitch: f64,
    /// Degrees (zero where the rig's is kept).
    pub roll: f64,
}

/// The direction a station's position is least sure along, and its sigma there: the
/// covariance's largest axis, which a corridor's length or a scene seen from one side shows.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Weakest {
    /// A unit vector in the site frame (its largest component positive).
    pub direction: [f64; 3],
    /// Metres.
    pub sigma: f64,
}

impl Weakest {
    /// The largest axis of the position covariance `c` (metres squared).
    fn of(c: &nalgebra::Matrix3<f64>) -> Weakest {
        let eig = nalgebra::SymmetricEigen::new(*c);
        let k = eig.eigenvalues.imax();
        let v = eig.eigenvectors.column(k);
        let sign = if v[v.iamax()] < 0.0 { -1.0 } else { 1.0 };
        Weakest {
            direction: [sign * v[0], sign * v[1], sign * v[2]],
            sigma: eig.eigenvalues[k].max(0.0).sqrt(),
        }
    }
}

/// A station as registration placed it.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PlacedStation {
    /// Its pose in the site frame (the rig file's `[pose]` keys).
    pub pose: Pose,
    /// Its terms' one-sigma uncertainties from the fit's covariance, the horizontal position's
    /// with a systematic term for a bias of the surfaces all residuals share, 3 % of its
    /// residual RMS in quadrature (docs/sites.md has how it was measured); zero for station 0.
    pub sigma: PoseSigma,
    /// Where its position is least sure, from the same covariance as `sigma` (zero for
    /// station 0).
    pub weakest: Weakest,
    /// The RMS point-to-plane distance of its matched points from the other stations'
    /// surfaces, metres.
    pub rms: f64,
    /// The share of its points within three noise sigmas of another station's surface.
    pub overlap: f64,
    /// Its valid points.
    pub points: usize,
    /// A spread of its points on vertical surfaces (walls, the sides of furniture), placed in
    /// the site frame: what a plan of the site shows ([`Registration::preview`]).
    #[serde(skip)]
    pub walls: Vec<[f32; 3]>,
}

/// The stations of a site, placed.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Registration {
    /// In input order.
    pub stations: Vec<PlacedStation>,
    /// The robust sigma of the point-to-plane residuals, metres: the scans' noise, as seen.
    pub noise: f64,
    /// The degrees of freedom searched.
    pub dof: Dof,
}

/// A pose registration found for a station, with how well it fits.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CandidatePose {
    /// The station's pose in the site frame.
    pub pose: Pose,
    /// The RMS point-to-plane residual of its matched points, metres.
    pub rms: f64,
    /// The share of its points on the other station's surfaces.
    pub overlap: f64,
}

/// Why stations cannot be registered.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RegisterError {
    /// Fewer than two stations.
    #[error("registration places stations against one another: give at least two scans")]
    OneStation,
    /// Nothing to add to a site.
    #[error("no new scan to add to the site")]
    NothingNew,
    /// A station read from standard input: a site names its scans.
    #[error("a site names its scans: standard input ('-') cannot be a station")]
    StandardInput,
    /// A station with too few valid points.
    #[error(
        "station {station} ('{scan}') has {points} valid points: registration needs at least {need}"
    )]
    TooFewPoints {
        /// Which station.
        station: usize,
        /// Its scan.
        scan: String,
        /// Its valid points.
        points: usize,
        /// The least.
        need: usize,
    },
    /// Stations that share nothing with the others.
    #[error("the stations are not all of one scene: they fall into {}", describe_groups(.groups, .scans))]
    Disconnected {
        /// The groups, by station index.
        groups: Vec<Vec<usize>>,
        /// The scans, by station.
        scans: Vec<String>,
    },
    /// Stations that, placed together, put points where another saw empty space: no set of
    /// poses fits them all.
    #[error(
        "station {station} ('{scan}'), placed, puts {:.1}% of its points where station {against} \
         saw empty space or on the back of a surface it saw: no poses fit all the stations together (a scene that changed between \
         scans, or one that looks alike from several spots); register fewer stations at a time, \
         or give poses in the rigs", conflict * 100.0)]
    Inconsistent {
        /// Which station.
        station: usize,
        /// Its scan.
        scan: String,
        /// The station whose empty space it fills.
        against: usize,
        /// The share of its points there.
        conflict: f64,
    },
    /// A station whose pose the scene does not fix: two or more poses fit as well.
    #[error(
        "station {station} ('{scan}') is ambiguous against station {against}: the scene looks \
         the same under {} poses ({}); a scene that maps onto itself (a bare rectangular room \
         turned half a turn) cannot fix a pose: add a station that sees something asymmetric, \
         or give the station's [pose] in its rig", .candidates.len(), describe_candidates(.candidates))]
    Ambiguous {
        /// Which station.
        station: usize,
        /// Its scan.
        scan: String,
        /// The station it was held against.
        against: usize,
        /// The poses that fit, best first.
        candidates: Vec<CandidatePose>,
    },
}

/// The groups in words, bounded: a site of 10 000 stations is not 10 000 names in a message.
fn describe_groups(groups: &[Vec<usize>], scans: &[String]) -> String {
    const GROUPS: usize = 6;
    const NAMES: usize = 4;
    let more = |n: usize, what: &str| {
        if n > 0 {
            format!(", and {n} more {what}{}", if n == 1 { "" } else { "s" })
        } else {
            String::new()
        }
    };
    let shown: Vec<String> = groups
        .iter()
        .take(GROUPS)
        .map(|g| {
            let names: Vec<String> = g
                .iter()
                .take(NAMES)
                .map(|&s| format!("{s} '{}'", scans[s]))
                .collect();
            format!(
                "[{}{}]",
                names.join(", "),
                more(g.len().saturating_sub(NAMES), "station")
            )
        })
        .collect();
    format!(
        "{} groups that share nothing: {}{}",
        groups.len(),
        shown.join(" and "),
        more(groups.len().saturating_sub(GROUPS), "group")
    )
}

fn describe_candidates(c: &[CandidatePose]) -> String {
    c.iter()
        .map(|c| {
            format!(
                "yaw {:.1}° at ({:.2}, {:.2}, {:.2}) m: rms {:.1} mm, overlap {:.0}%",
                c.pose.yaw,
                c.pose.position[0],
                c.pose.position[1],
                c.pose.position[2],
                c.rms * 1e3,
                c.overlap * 100.0
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// A station's points (finite, in its scanner's frame: its rig applied, its `[pose]` not)
/// and the pose its rig gives it (the site frame's for station 0; pitch and roll for the
/// others, which the four-degree search keeps).
#[derive(Clone, Debug)]
pub struct StationPoints {
    /// Its name in messages (the scan's path).
    pub name: String,
    /// The points.
    pub points: Vec<Point>,
    /// Its rig's pose.
    pub pose: Pose,
}

/// Registers the scans of `stations` (files; each read with its rig and options).
pub fn register(stations: &[Station], opts: &RegisterOptions) -> Result<Registration> {
    register_adding(&[], stations, opts)
}

/// Registers the scans of `new` stations into a site whose `known` stations are placed already
/// (their rigs' poses are their poses in the site frame: [`Site::stations`]): the known poses
/// are kept as they are, and each new station is placed against all the others. The result
/// holds the known stations first (with zero sigmas: they are not fitted again), then the new.
/// With no known station it is [`register`].
///
/// [`Site::stations`]: crate::Site::stations
pub fn register_adding(
    known: &[Station],
    new: &[Station],
    opts: &RegisterOptions,
) -> Result<Registration> {
    let stations: Vec<&Station> = known.iter().chain(new).collect();
    if stations.len() < 2 {
        return Err(RegisterError::OneStation.into());
    }
    if new.is_empty() {
        return Err(RegisterError::NothingNew.into());
    }
    if stations.iter().any(|s| s.path.as_os_str() == "-") {
        return Err(RegisterError::StandardInput.into());
    }
    let steps = steps(stations.len());
    // The stations are read and prepared side by side: each has stretches on one core (its
    // scan's parsing, its trees' building, the plane search's passes), and two at a time hold
    // two scans whole, a few tens of megabytes for a million samples.
    let read = std::sync::atomic::AtomicUsize::new(0);
    let clouds: Vec<Result<Cloud>> = stations
        .par_iter()
        .enumerate()
        .map(|(k, s)| {
            let points = read_points(s, opts)?;
            let cloud = prepare(k, &s.path.display().to_string(), &points)?;
            let done = read.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            if let Some(p) = &opts.progress {
                p(done, steps);
            }
            Ok(cloud)
        })
        .collect();
    // The first station's error in input order, whichever failed first.
    let clouds = clouds.into_iter().collect::<Result<Vec<Cloud>>>()?;
    let poses: Vec<Pose> = stations.iter().map(|s| s.rig.pose).collect();
    let names: Vec<String> = stations
        .iter()
        .map(|s| s.path.display().to_string())
        .collect();
    let fixed: Vec<bool> = (0..stations.len()).map(|k| k < known.len()).collect();
    solve(clouds, &poses, &fixed, &names, opts, stations.len())
}

/// Registers stations whose points are already in memory.
pub fn register_points(stations: &[StationPoints], opts: &RegisterOptions) -> Result<Registration> {
    if stations.len() < 2 {
        return Err(RegisterError::OneStation.into());
    }
    let clouds = stations
        .iter()
        .enumerate()
        .map(|(k, s)| prepare(k, &s.name, &s.points))
        .collect::<Result<Vec<_>>>()?;
    let poses: Vec<Pose> = stations.iter().map(|s| s.pose).collect();
    let names: Vec<String> = stations.iter().map(|s| s.name.clone()).collect();
    solve(clouds, &poses, &[], &names, opts, 0)
}

fn steps(stations: usize) -> usize {
    stations + stations * (stations - 1) / 2 + 1
}

/// The valid points of a station's scan, in its scanner's frame.
fn read_points(s: &Station, opts: &RegisterOptions) -> Result<Vec<Point>> {
    let input = s.input.clone().unwrap_or_else(|| opts.input.clone());
    let source = Source::open_for(&s.path, &input, &s.rig)?.with_sweeps();
    let mut chunks = Chunks::new(source, DEFAULT_CHUNK, &opts.cancel);
    let (rig, _) = chunks.rig_for(&s.rig)?;
    let most = opts.max_samples.unwrap_or(MAX_SAMPLES);
    let (samples, sweeps, _) = collect_swept(&mut chunks, None, Some((most, TOO_MANY)))?;
    let sweeps = sweeps.unwrap_or_else(|| SweepTracker::of(&samples));
    Ok(points_of(&rig, &samples, &sweeps))
}

/// The valid samples' points with `rig` in its scanner's frame.
fn points_of(rig: &Rig, samples: &[crate::Sample], sweeps: &[crate::Sweep]) -> Vec<Point> {
    let own = Rig {
        pose: Pose::default(),
        ..rig.clone()
    };
    let k = KernelParams::new(&own);
    let mut points = vec![Point::default(); samples.len()];
    transform_swept(CpuKernel::Fastest, &k, samples, Some(sweeps), &mut points);
    let mut kept = 0;
    for i in 0..samples.len() {
        let p = points[i];
        if k.limits.code(&samples[i]) == 0 && p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
        {
            points[kept] = p;
            kept += 1;
        }
    }
    points.truncate(kept);
    points
}

fn prepare(station: usize, name: &str, points: &[Point]) -> Result<Cloud> {
    if points.len() < MIN_POINTS {
        return Err(RegisterError::TooFewPoints {
            station,
            scan: name.to_owned(),
            points: points.len(),
            need: MIN_POINTS,
        }
        .into());
    }
    Ok(Cloud::new(points))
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

/// A pair searched: the relative pose `j → i` (`X_i = A·X_j`) and how well it fits.
struct PairFit {
    i: usize,
    j: usize,
    relative: Rigid,
    overlap: f64,
}

/// Places every station. `known[s]`: station `s`'s rig pose is its pose in the site and is
/// kept (none known: station 0's rig pose is the site frame, and the others are found).
fn solve(
    clouds: Vec<Cloud>,
    rig_poses: &[Pose],
    known: &[bool],
    names: &[String],
    opts: &RegisterOptions,
    done: usize,
) -> Result<Registration> {
    let n = clouds.len();
    let fixed: Vec<bool> = if known.iter().any(|k| *k) {
        known.to_vec()
    } else {
        (0..n).map(|s| s == 0).collect()
    };
    let steps = steps(n);
    let mut step = done;
    let tick = |step: &mut usize| {
        *step += 1;
        if let Some(p) = &opts.progress {
            p(*step, steps);
        }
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
    // Every pair at once (each is independent); pairs of two placed stations are not
    // searched, nor refined. First by the room's planes, where both stations show two walls
    // that turn; then by local features, the pairs the planes left without a fit. The features
    // are found before that search, for the stations it needs, all at once: found lazily within
    // it, a station's could be asked for by the very thread finding them (rayon's threads take
    // on other work while they wait).
    let todo: Vec<(usize, usize)> = (0..n)
        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
        .filter(|&(i, j)| !(fixed[i] && fixed[j]))
        .collect();
    step += n * (n - 1) / 2 - todo.len();
    let searched = std::sync::atomic::AtomicUsize::new(step);
    let searched_one = || {
        let done = searched.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        if let Some(p) = &opts.progress {
            p(done, steps);
        }
    };
    let by_planes: Vec<Option<Pair>> = todo
        .par_iter()
        .map(|&(i, j)| {
            opts.cancel.check()?;
            let pair = if clouds[i].walled() && clouds[j].walled() {
                Some(search_pair(&refs, i, j, &levels, opts, Search::Planes)?)
                    .filter(|p| !matches!(p, Pair::Nothing))
            } else {
                None
            };
            if pair.is_some() {
                searched_one();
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
        let voxel = fpfh::site_voxel(&clouds);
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
                    search_pair(&refs, i, j, &levels, opts, Search::Features(ki, kj))?
                }
                _ => Pair::Nothing,
            };
            searched_one();
            Ok((k, pair))
        })
        .collect::<Result<_>>()?;
    let mut found: Vec<Option<Pair>> = by_planes;
    for (k, pair) in by_features {
        found[k] = Some(pair);
    }
    let found = todo
        .iter()
        .zip(found)
        .map(|(&(i, j), p)| (i, j, p.unwrap_or(Pair::Nothing)));
    step += todo.len();
    let mut pairs = Vec::new();
    let mut ambiguous: Vec<(usize, usize, Vec<CandidatePose>)> = Vec::new();
    for (i, j, pair) in found {
        match pair {
            Pair::Fit(f) => pairs.push(f),
            Pair::Ambiguous(c) => ambiguous.push((i, j, c)),
            Pair::Nothing => {}
        }
    }
    // The spanning tree of most overlap from station 0 (Prim's).
    let mut world: Vec<Option<Rigid>> = (0..n)
        .map(|s| fixed[s].then(|| Rigid::of_pose(&rig_poses[s])))
        .collect();
    loop {
        let next = pairs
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
    if world.iter().any(Option::is_none) {
        // An ambiguous pair that would have joined the groups is the reason to give.
        let placed = |s: usize| world[s].is_some();
        if let Some((i, j, candidates)) = ambiguous
            .into_iter()
            .find(|(i, j, _)| placed(*i) != placed(*j))
        {
            let (station, against) = if placed(i) { (j, i) } else { (i, j) };
            return Err(RegisterError::Ambiguous {
                station,
                scan: names[station].clone(),
                against,
                candidates,
            }
            .into());
        }
        return Err(RegisterError::Disconnected {
            groups: groups(n, &pairs),
            scans: names.to_vec(),
        }
        .into());
    }
    let mut poses: Vec<Rigid> = world.into_iter().map(|p| p.expect("placed")).collect();
    // One refinement of every pose over every pair that overlaps, both ways.
    let edges: Vec<(usize, usize)> = pairs
        .iter()
        .flat_map(|p| [(p.i, p.j), (p.j, p.i)])
        .collect();
    // It settles on a subsample, then takes one step on every source: a pass at full
    // resolution costs a query per source and edge, and from a settled start one step moves
    // the poses by a fraction of their sigmas.
    let most = refs.iter().map(|c| c.fine.len()).max().unwrap_or(0);
    let settle = icp::Problem {
        clouds: &refs,
        edges: &edges,
        fixed: &fixed,
        dof: opts.dof,
        stride: most.div_ceil(JOINT_POINTS).max(1),
        reach: 0.1,
        max_iterations: 30,
        huber: 2,
        one_step: false,
        cancel: &opts.cancel,
    };
    let settled = settle.solve(&mut poses)?;
    let problem = icp::Problem {
        stride: 1,
        reach: settled.reach,
        huber: 0,
        one_step: true,
        ..settle
    };
    let refined = problem.solve(&mut poses)?;
    tick(&mut step);
    // Every pair of stations, placed, must be of one scene: no pose may put points where
    // another station saw empty space, or on the back of what it saw (a wrong pair the tree
    // took would).
    for a in 0..n {
        for b in 0..n {
            if a == b {
                continue;
            }
            let c = conflict(&clouds[a], &poses[a], &clouds[b], &poses[b]);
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
    let m = match opts.dof {
        Dof::Four => 4,
        Dof::Six => 6,
    };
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

/// The stations' groups that the pairs join.
fn groups(n: usize, pairs: &[PairFit]) -> Vec<Vec<usize>> {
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

enum Pair {
    Fit(PairFit),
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
    let mut fits: Vec<(Rigid, f64, f64, f64)> = Vec::new();
    for start in starts {
        let mut poses = [ti, start];
        let two = [ci, cj];
        let problem = icp::Problem {
            clouds: &two,
            edges: &[(1, 0)],
            fixed: &[true, false],
            dof: opts.dof,
            stride: cj.fine.len().div_ceil(PAIR_POINTS).max(1),
            reach: 0.3,
            max_iterations: 40,
            huber: 2,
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
        if !fits.iter().any(|f| coarse::same_pose(&f.0, &poses[1])) {
            let seen = seen(ci, &poses[0], cj, &poses[1]).min(seen(cj, &poses[1], ci, &poses[0]));
            fits.push((poses[1], overlap, refined.rms[1], seen));
        }
    }
    fits.sort_by(|a, b| b.1.total_cmp(&a.1));
    let Some(&(best, overlap, _, seen)) = fits.first() else {
        return Ok(Pair::Nothing);
    };
    if fits.len() > 1 && (fits[1].1 >= AMBIGUOUS * overlap || fits[1].3 >= SEEN_AMBIGUOUS * seen) {
        return Ok(Pair::Ambiguous(
            fits.iter()
                .map(|(p, o, rms, _)| CandidatePose {
                    pose: p.pose(),
                    rms: *rms,
                    overlap: *o,
                })
                .collect(),
        ));
    }
    Ok(Pair::Fit(PairFit {
        i,
        j,
        relative: ti.inverse().then_after(&best),
        overlap,
    }))
}

/// The share of `b`'s points (placed by `tb`) on surfaces `a` (placed by `ta`) saw.
fn seen(a: &Cloud, ta: &Rigid, b: &Cloud, tb: &Rigid) -> f64 {
    share(ta, b, tb, |x, _| a.sees(x, SEEN_MARGIN))
}

/// The share of `b`'s points (placed by `tb`) that contradict what `a` (placed by `ta`) saw:
/// in space it saw empty, or on the back of a surface it saw.
fn conflict(a: &Cloud, ta: &Rigid, b: &Cloud, tb: &Rigid) -> f64 {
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

    /// A corridor's covariance: 2 mm along it (30° from x), 1 mm across and up.
    #[test]
    fn the_weakest_direction_is_the_covariances_largest_axis() {
        let (s, c) = 30f64.to_radians().sin_cos();
        let r = nalgebra::Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        let cov = r
            * nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(4e-6, 1e-6, 1e-6))
            * r.transpose();
        let w = Weakest::of(&cov);
        assert!((w.sigma - 2e-3).abs() < 1e-12, "{w:?}");
        let d = w.direction;
        // Along the corridor, either way along it written with its largest component positive.
        assert!(
            (d[0] - c).abs() < 1e-9 && (d[1] - s).abs() < 1e-9 && d[2].abs() < 1e-9,
            "{w:?}"
        );
    }

    #[test]
    fn a_message_of_many_groups_stays_short() {
        let scans: Vec<String> = (0..10_000).map(|k| format!("scan{k}.csv")).collect();
        let each: Vec<Vec<usize>> = (0..10_000).map(|k| vec![k]).collect();
        let m = describe_groups(&each, &scans);
        assert!(m.len() < 300, "{} characters: {m}", m.len());
        assert!(
            m.starts_with("10000 groups that share nothing: [0 'scan0.csv'] and"),
            "{m}"
        );
        assert!(m.ends_with(", and 9994 more groups"), "{m}");
        let two = vec![(0..9_999).collect(), vec![9_999]];
        let m = describe_groups(&two, &scans);
        assert!(m.len() < 200, "{m}");
        assert!(
            m.contains(", and 9995 more stations] and [9999 'scan9999.csv']"),
            "{m}"
        );
    }
}
