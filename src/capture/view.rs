//! What a live view shows of a capture so far ([`LiveView`]): every point (thinned on a voxel
//! grid beyond a bound, so that memory stays flat over an hour's capture; the outputs are
//! never thinned), the beam to the newest point, the range image on the pan/tilt grid as it
//! fills, and the counts. Fed with [`crate::Observed`] chunks; read by a viewer's server.

use std::collections::{HashMap, HashSet};

use super::scan_end::ScanEnd;
use crate::convert::{Frame, Observed};
use crate::depth_image::DepthImage;
use crate::range_image::{AngleGrid, Grid};
use crate::rig::Rig;
use crate::schedule::Axis;

/// Points a live view holds before it thins them: about what a viewer redraws smoothly four
/// times a second (8 MB a message at 16 bytes a point).
pub const MAX_LIVE_POINTS: usize = 500_000;

/// The voxel edge the thinning starts with, metres; doubled each time the bound is reached
/// again.
pub const LIVE_VOXEL: f32 = 0.01;

/// Distinct pan/tilt bins the range image keeps; beyond it (angles that are no grid) it stops
/// growing.
const MAX_BINS: usize = 4 << 20;

/// A point as a viewer is sent it: x, y, z in the viewer's frame (FLU: x forward, y left,
/// z up, the site frame the rig's pose sets), the range and the intensity (NaN without one).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LivePoint {
    /// Position, metres.
    pub xyz: [f32; 3],
    /// The sample's distance, metres.
    pub range: f32,
    /// The sample's intensity, or NaN.
    pub intensity: f32,
}

/// The newest sample, as the status and the beam show it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Newest {
    /// Pan and tilt as read (the rig's angle unit), and the distance as read.
    pub pan: f32,
    /// Tilt as read.
    pub tilt: f32,
    /// Distance as read.
    pub distance: f32,
    /// Its point, where it is valid (FLU).
    pub point: Option<[f32; 3]>,
}

/// A capture so far, as a live view shows it.
#[derive(Clone, Debug)]
pub struct LiveView {
    rig: Rig,
    /// The observed points are in the seed frame (y right): flip them for the viewer.
    flip: bool,
    points: Vec<LivePoint>,
    /// Voxels held, once thinning.
    voxels: Option<HashSet<[i32; 3]>>,
    voxel: f32,
    max_points: usize,
    angles: AngleGrid,
    /// The nearest range of each bin of the commanded angles (quantized).
    bins: HashMap<(i64, i64), f32>,
    samples: u64,
    newest: Option<Newest>,
    /// The scan's rows so far, where it is a raster.
    pattern: ScanEnd,
}

impl LiveView {
    /// A view of a capture with `rig`, whose observed points are in `frame`.
    pub fn new(rig: &Rig, frame: Frame) -> LiveView {
        LiveView::with_bound(rig, frame, MAX_LIVE_POINTS)
    }

    /// [`LiveView::new`], thinning beyond `max_points`.
    pub fn with_bound(rig: &Rig, frame: Frame, max_points: usize) -> LiveView {
        LiveView {
            rig: rig.clone(),
            flip: frame == Frame::Seed,
            points: Vec::new(),
            voxels: None,
            voxel: LIVE_VOXEL,
            max_points: max_points.max(1),
            angles: AngleGrid::new(),
            bins: HashMap::new(),
            samples: 0,
            newest: None,
            pattern: ScanEnd::default(),
        }
    }

    /// Takes a chunk as it was converted.
    pub fn add(&mut self, o: &Observed<'_>) {
        self.samples += o.samples.len() as u64;
        // The points are the valid samples' (or every sample's, NaN where invalid).
        let every = o.points.len() == o.samples.len();
        let mut points = o.points.iter();
        let mut newest_point = None;
        for (i, s) in o.samples.iter().enumerate() {
            self.pattern.push(s.pan, s.tilt);
            let valid = self.rig.classify(s).is_none();
            let p = if every || valid { points.next() } else { None };
            newest_point = None;
            let (Some(p), true) = (p, valid) else {
                continue;
            };
            let xyz = if self.flip {
                [p.x, -p.y, p.z]
            } else {
                [p.x, p.y, p.z]
            };
            newest_point = Some(xyz);
            let range = self.rig.distance_m(s.distance as f64) as f32;
            let intensity = o.intensity.map_or(f32::NAN, |v| v[i]);
            self.push(LivePoint {
                xyz,
                range,
                intensity,
            });
            let (pan, tilt) = (s.pan as f64, s.tilt as f64);
            self.angles.add(pan, tilt);
            let key = AngleGrid::key(pan, tilt);
            if let Some(r) = self.bins.get_mut(&key) {
                *r = r.min(range);
            } else if self.bins.len() < MAX_BINS {
                self.bins.insert(key, range);
            }
        }
        if let Some(s) = o.samples.last() {
            self.newest = Some(Newest {
                pan: s.pan,
                tilt: s.tilt,
                distance: s.distance,
                point: newest_point,
            });
        }
    }

    fn push(&mut self, p: LivePoint) {
        if let Some(voxels) = &mut self.voxels {
            if !voxels.insert(voxel_of(&p.xyz, self.voxel)) {
                return;
            }
        }
        self.points.push(p);
        if self.points.len() > self.max_points {
            self.thin();
        }
    }

    /// Keeps one point a voxel, the voxel doubled until the points fit the bound.
    fn thin(&mut self) {
        if self.voxels.is_some() {
            self.voxel *= 2.0;
        }
        loop {
            let mut voxels = HashSet::new();
            let edge = self.voxel;
            self.points
                .retain(|p| voxels.insert(voxel_of(&p.xyz, edge)));
            self.voxels = Some(voxels);
            if self.points.len() <= self.max_points {
                return;
            }
            self.voxel *= 2.0;
        }
    }

    /// The points so far (thinned beyond the bound).
    pub fn points(&self) -> &[LivePoint] {
        &self.points
    }

    /// The voxel edge the points are thinned on, metres; `None` while every point is held.
    pub fn voxel(&self) -> Option<f32> {
        self.voxels.as_ref().map(|_| self.voxel)
    }

    /// Rows of a raster scan so far (the slow axis's positions), once the scan shows one.
    pub fn rows(&self) -> Option<u64> {
        self.pattern.rows()
    }

    /// Rows a raster scan has, where the rig says (its `[schedule]`: the slow axis's count,
    /// each grid's with `repeat`); `None` where only the scan itself would show it.
    pub fn rows_expected(&self) -> Option<u64> {
        self.rig.schedule.as_ref().map(|s| match s.fast {
            Axis::Pan => s.tilt.count,
            Axis::Tilt => s.pan.count,
        })
    }

    /// Samples taken, valid or not.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// The newest sample.
    pub fn newest(&self) -> Option<Newest> {
        self.newest
    }

    /// The scanner's position in the viewer's frame (the rig's pose, FLU).
    pub fn origin(&self) -> [f64; 3] {
        let p = self.rig.pose.position;
        [p[0], -p[1], p[2]]
    }

    /// The range image so far: its grid (the steps the scan's angles show, as `range-image`
    /// finds them) and its turbo-coloured RGB pixels, black where no sample fell; `None`
    /// before there is one.
    pub fn range_image(&self) -> Option<(Grid, Vec<u8>)> {
        let grid = self.angles.grid(None, None).ok()?;
        let mut mm = vec![0u16; grid.width as usize * grid.height as usize];
        for (&key, &range) in &self.bins {
            let (pan, tilt) = AngleGrid::angles(key);
            let (col, row) = grid.bin(pan, tilt);
            let at = row as usize * grid.width as usize + col as usize;
            let v = (range as f64 * 1000.0).round().clamp(1.0, 65535.0) as u16;
            if mm[at] == 0 || v < mm[at] {
                mm[at] = v;
            }
        }
        let image = DepthImage::from_millimetres(grid.width, grid.height, &mm);
        Some((grid, image.preview_rgb()))
    }
}

fn voxel_of(xyz: &[f32; 3], edge: f32) -> [i32; 3] {
    xyz.map(|v| (v / edge).floor() as i32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Point, Progress, Sample};

    #[test]
    fn the_view_thins_beyond_its_bound_and_keeps_the_newest() {
        let rig = Rig::default();
        let mut view = LiveView::with_bound(&rig, Frame::Flu, 1000);
        // A plane 2 m ahead, 100 × 100 samples 1 mm apart: 10 000 points on 1 cm² → 100
        // voxels at 1 cm.
        let samples: Vec<Sample> = (0..10_000).map(|_| Sample::new(2.0, 0.0, 0.0)).collect();
        let points: Vec<Point> = (0..10_000)
            .map(|i| Point::new(2.0, (i % 100) as f32 * 1e-4, (i / 100) as f32 * 1e-4))
            .collect();
        view.add(&Observed {
            samples: &samples,
            points: &points,
            intensity: None,
            progress: Progress::default(),
            last_bad_line: None,
        });
        assert_eq!(view.samples(), 10_000);
        assert!(view.points().len() <= 1000);
        assert_eq!(view.voxel(), Some(LIVE_VOXEL));
        assert_eq!(view.points().len(), 1); // all in one voxel
        assert_eq!(view.newest().unwrap().point, Some([2.0, 99e-4, 99e-4]));
    }

    #[test]
    fn rows_expected_are_the_schedules_slow_axis() {
        assert_eq!(
            LiveView::new(&Rig::default(), Frame::Flu).rows_expected(),
            None
        );
        let rig = Rig::from_toml(
            "[schedule]\nfast = \"tilt\"\ntilt = { start = 90.0, step = -1.0, count = 178 }\n\
             pan = { start = 0.0, step = 1.0, count = 120 }\n",
            "rig.toml".as_ref(),
        )
        .unwrap();
        assert_eq!(LiveView::new(&rig, Frame::Flu).rows_expected(), Some(120));
    }
}
