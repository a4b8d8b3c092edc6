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
mod pairs;
mod place;
mod preview;
pub(crate) mod rigid;

use std::fmt;
use std::str::FromStr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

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

/// The fewest valid points a station may have.
pub(crate) const MIN_POINTS: usize = 2000;
/// The most samples of a station: its scan is held whole while it is prepared (64 Mi samples,
/// 768 MiB, a scan of 18 hours at 1 kHz), and an endless stream must end in an error, not in
/// exhausted memory.
pub const MAX_SAMPLES: u64 = 1 << 26;
const TOO_MANY: &str = "registration holds a station's scan whole, and takes at most that many \
    (is the input an endless stream?)";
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

    /// How many degrees of freedom: 4 or 6.
    pub fn count(self) -> usize {
        match self {
            Dof::Four => 4,
            Dof::Six => 6,
        }
    }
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
        Weakest {
            direction: signed_axis([v[0], v[1], v[2]]),
            sigma: eig.eigenvalues[k].max(0.0).sqrt(),
        }
    }
}

/// A direction written as a report gives it: `v` or `−v`, whichever has its largest component
/// positive (an axis has no sign of its own).
fn signed_axis(v: [f64; 3]) -> [f64; 3] {
    let big = (0..3)
        .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
        .expect("three components");
    let sign = if v[big] < 0.0 { -1.0 } else { 1.0 };
    v.map(|c| sign * c)
}

/// A station as registration placed it.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PlacedStation {
    /// Its pose in the site frame (the rig file's `[pose]` keys).
    pub pose: Pose,
    /// Its terms' one-sigma uncertainties from the fit's covariance, the horizontal position's
    /// with a systematic term for a bias of the surfaces all residuals share, 2 % of its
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
    /// A station whose pose the scene fixes but for a shift: two poses of one yaw, apart along
    /// a direction nothing the stations see marks (a bare corridor, a tunnel, a long wall).
    #[error(
        "station {station} ('{scan}') slides against station {against}: the scene fixes no \
         shift along ({:.2}, {:.2}, {:.2}) (station {against}'s frame, levelled), where {} poses fit \
         as well ({}); a corridor or a tunnel whose walls show nothing along it cannot fix a \
         station's place there: add a station that sees its end or something along it, or give \
         the station's [pose] in its rig", .direction[0], .direction[1], .direction[2],
         .candidates.len(), describe_candidates(.candidates))]
    Degenerate {
        /// Which station.
        station: usize,
        /// Its scan.
        scan: String,
        /// The station it was held against.
        against: usize,
        /// The direction of the shift the scene does not fix: a unit vector in the levelled
        /// frame of station `against`, its largest component positive.
        direction: [f64; 3],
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
    let progress = Progress::new(opts, stations.len());
    // The stations are read and prepared side by side: each has stretches on one core (its
    // scan's parsing, its trees' building, the plane search's passes), and two at a time hold
    // two scans whole, a few tens of megabytes for a million samples.
    let clouds: Vec<Result<Cloud>> = stations
        .par_iter()
        .enumerate()
        .map(|(k, s)| {
            let points = read_points(s, opts)?;
            let cloud = prepare(k, &s.path.display().to_string(), &points)?;
            progress.advance(1);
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
    place::solve(clouds, &poses, &fixed, &names, opts, &progress)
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
    // Their points are in memory: the reading steps are done.
    let progress = Progress::new(opts, stations.len());
    progress.advance(stations.len());
    place::solve(clouds, &poses, &[], &names, opts, &progress)
}

/// A registration's steps, counted once for every thread: each station read, each pair
/// searched, and the joint refinement ([`RegisterProgress`]).
struct Progress<'a> {
    done: AtomicUsize,
    steps: usize,
    tell: Option<&'a RegisterProgress>,
}

impl Progress<'_> {
    fn new(opts: &RegisterOptions, stations: usize) -> Progress<'_> {
        Progress {
            done: AtomicUsize::new(0),
            steps: stations + stations * (stations - 1) / 2 + 1,
            tell: opts.progress.as_ref(),
        }
    }

    /// `k` more steps done (told where `k` is not zero).
    fn advance(&self, k: usize) {
        if k == 0 {
            return;
        }
        let done = self.done.fetch_add(k, Ordering::Relaxed) + k;
        if let Some(tell) = self.tell {
            tell(done, self.steps);
        }
    }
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
