//! A synthetic scene with known geometry — a room with a box in it — and a scanner to scan
//! it. The demo converts its scan, the tests hold points and depth images to its exact
//! geometry, and the benches (the criterion ones and `pantilt bench`) measure its scans.

use glam::DVec3;
use rayon::prelude::*;

use crate::error::Result;
use crate::io::source::{Chunk, InputOptions, Source};
use crate::rig::{DistanceUnit, Rig};
use crate::sample::Sample;

/// An axis-aligned box, metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// The least corner.
    pub min: DVec3,
    /// The greatest corner.
    pub max: DVec3,
}

/// A plane `normal · x + offset = 0`, `normal` a unit vector.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    /// The unit normal.
    pub normal: DVec3,
    /// The offset: `−normal · x` for any point `x` on the plane.
    pub offset: f64,
}

impl Plane {
    /// The signed distance of `x` from the plane.
    pub fn distance(&self, x: DVec3) -> f64 {
        self.normal.dot(x) + self.offset
    }
}

impl Aabb {
    /// The face the ray `o + s·dir` meets, entering (`entering`) or leaving the box: its
    /// plane.
    fn face(&self, o: DVec3, dir: DVec3, entering: bool) -> Plane {
        let inv = dir.recip();
        let t0 = (self.min - o) * inv;
        let t1 = (self.max - o) * inv;
        let (near, far) = (t0.min(t1), t0.max(t1));
        let axis = if entering {
            near.max_position()
        } else {
            far.min_position()
        };
        // The face on the side the ray crosses: the min or the max along `axis`.
        let at_max = if entering {
            dir[axis] < 0.0
        } else {
            dir[axis] > 0.0
        };
        let mut normal = DVec3::ZERO;
        normal[axis] = 1.0;
        let value = if at_max {
            self.max[axis]
        } else {
            self.min[axis]
        };
        Plane {
            normal,
            offset: -value,
        }
    }

    /// The entry and exit distances of the ray `o + s·dir`, when it meets the box.
    pub fn slab(&self, o: DVec3, dir: DVec3) -> Option<(f64, f64)> {
        let inv = dir.recip();
        let t0 = (self.min - o) * inv;
        let t1 = (self.max - o) * inv;
        let near = t0.min(t1).max_element();
        let far = t0.max(t1).min_element();
        (near <= far && far >= 0.0).then_some((near, far))
    }

    /// Whether `p` is inside or on the box.
    pub fn contains(&self, p: DVec3) -> bool {
        p.cmpge(self.min).all() && p.cmple(self.max).all()
    }
}

/// A room (seen from inside) and a solid box standing on its floor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scene {
    /// The room's walls, floor and ceiling.
    pub room: Aabb,
    /// The box on the floor.
    pub obstacle: Aabb,
}

impl Default for Scene {
    /// A 7 × 6 × 2.5 m room around the scanner, the floor 1 m below it, and a 0.6 × 0.8 ×
    /// 1.2 m box 1.8 m in front of it.
    fn default() -> Self {
        Scene {
            room: Aabb {
                min: DVec3::new(-3.0, -3.0, -1.0),
                max: DVec3::new(4.0, 3.0, 1.5),
            },
            obstacle: Aabb {
                min: DVec3::new(1.8, -0.4, -1.0),
                max: DVec3::new(2.4, 0.4, 0.2),
            },
        }
    }
}

impl Scene {
    /// Distance along the unit ray `o + s·dir` (from inside the room) to the first surface.
    pub fn cast(&self, o: DVec3, dir: DVec3) -> f64 {
        let wall = self.room.slab(o, dir).map_or(f64::INFINITY, |(_, far)| far);
        match self.obstacle.slab(o, dir) {
            Some((near, _)) if near >= 0.0 => near.min(wall),
            _ => wall,
        }
    }

    /// The distance along the unit ray `o + s·dir` to the first surface, and that surface's
    /// plane (a wall, the floor, the ceiling, or a face of the box).
    pub fn surface(&self, o: DVec3, dir: DVec3) -> (f64, Plane) {
        let wall = self.room.slab(o, dir).map_or(f64::INFINITY, |(_, far)| far);
        match self.obstacle.slab(o, dir) {
            Some((near, _)) if near >= 0.0 && near < wall => {
                (near, self.obstacle.face(o, dir, true))
            }
            _ => (wall, self.room.face(o, dir, false)),
        }
    }

    /// Which surface the ray meets first: true for the box.
    pub fn hits_obstacle(&self, o: DVec3, dir: DVec3) -> bool {
        let wall = self.room.slab(o, dir).map_or(f64::INFINITY, |(_, far)| far);
        matches!(self.obstacle.slab(o, dir), Some((near, _)) if near >= 0.0 && near < wall)
    }
}

/// Anything a scan can cast its rays into: the first surface along a ray and its plane.
pub trait Surfaces: Sync {
    /// The distance along the unit ray `o + s·dir` to the first surface, and its plane.
    fn surface(&self, o: DVec3, dir: DVec3) -> (f64, Plane);
}

impl Surfaces for Scene {
    fn surface(&self, o: DVec3, dir: DVec3) -> (f64, Plane) {
        Scene::surface(self, o, dir)
    }
}

/// A room (seen from inside) furnished with solid boxes, for sites of several stations: the
/// boxes make it look different from every side.
#[derive(Clone, Debug, PartialEq)]
pub struct Furnished {
    /// The room's walls, floor and ceiling.
    pub room: Aabb,
    /// The furniture.
    pub boxes: Vec<Aabb>,
}

impl Furnished {
    /// A 9 × 7 × 2.6 m room (the floor at z = −1.2) with a cupboard, a table, a crate and a
    /// pillar placed so that no turn or mirror maps it onto itself.
    pub fn workshop() -> Furnished {
        let b = |min: [f64; 3], max: [f64; 3]| Aabb {
            min: DVec3::from(min),
            max: DVec3::from(max),
        };
        Furnished {
            room: b([-4.0, -3.0, -1.2], [5.0, 4.0, 1.4]),
            boxes: vec![
                b([3.9, 1.5, -1.2], [5.0, 3.6, 0.9]), // a cupboard against a wall
                b([-1.5, 2.0, -1.2], [0.3, 3.0, -0.45]), // a bench
                b([1.0, -2.2, -1.2], [1.7, -1.4, -0.5]), // a crate
                b([-2.8, -1.2, -1.2], [-2.4, -0.8, 1.4]), // a pillar
                b([-4.0, -3.0, -1.2], [-2.9, -2.2, 0.2]), // a shelf in a corner
            ],
        }
    }
}

impl Surfaces for Furnished {
    fn surface(&self, o: DVec3, dir: DVec3) -> (f64, Plane) {
        let wall = self.room.slab(o, dir).map_or(f64::INFINITY, |(_, far)| far);
        let mut best = (wall, None);
        for b in &self.boxes {
            if let Some((near, _)) = b.slab(o, dir) {
                if near >= 0.0 && near < best.0 {
                    best = (near, Some(b));
                }
            }
        }
        match best {
            (d, Some(b)) => (d, b.face(o, dir, true)),
            (d, None) => (d, self.room.face(o, dir, false)),
        }
    }
}

/// A raster scan: pan from `pan.0` to `pan.1` and tilt from `tilt.0` to `tilt.1` (degrees,
/// inclusive) in steps of `step` degrees, tilt varying fastest.
#[derive(Clone, Copy, Debug)]
pub struct RasterScan {
    /// First and last pan angle, degrees.
    pub pan: (f64, f64),
    /// First and last tilt angle, degrees.
    pub tilt: (f64, f64),
    /// Degrees between neighbouring samples, both axes.
    pub step: f64,
}

impl Default for RasterScan {
    /// The whole turn of pan, −50° to 70° of tilt, every quarter degree: 1440 × 481 samples.
    fn default() -> Self {
        RasterScan {
            pan: (-180.0, 179.75),
            tilt: (-50.0, 70.0),
            step: 0.25,
        }
    }
}

impl RasterScan {
    /// The (pan, tilt) angles of the scan in degrees, in scan order.
    pub fn angles(&self) -> Vec<(f64, f64)> {
        let n = |(a, b): (f64, f64)| ((b - a) / self.step).round() as usize + 1;
        let (np, nt) = (n(self.pan), n(self.tilt));
        let mut out = Vec::with_capacity(np * nt);
        for i in 0..np {
            for j in 0..nt {
                out.push((
                    self.pan.0 + i as f64 * self.step,
                    self.tilt.0 + j as f64 * self.step,
                ));
            }
        }
        out
    }

    /// The samples a perfect sensor on `rig` records scanning `scene`, in the rig's units
    /// (angles are written in degrees or radians as the rig says).
    pub fn scan(&self, rig: &Rig, scene: &(impl Surfaces + ?Sized)) -> Vec<Sample> {
        self.scan_with_noise(rig, scene, 0.0, 0).0
    }

    /// [`RasterScan::scan`] by a rangefinder whose distances have Gaussian noise of `sigma`
    /// metres (drawn from `seed`), and the plane of the surface each sample hit.
    pub fn scan_with_noise(
        &self,
        rig: &Rig,
        scene: &(impl Surfaces + ?Sized),
        sigma: f64,
        seed: u64,
    ) -> (Vec<Sample>, Vec<Plane>) {
        scan_angles(&self.angles(), rig, scene, sigma, seed)
    }
}

/// A scan in rows along pan, from the top tilt down, each row swept the other way from the one
/// before (serpentine, as the seed author's scanner does: pan −60 → 60 at tilt 60, then
/// 60 → −60 at tilt 55, ...) or every row the same way (one-way, flying back between rows).
#[derive(Clone, Copy, Debug)]
pub struct GridScan {
    /// First and last pan angle of the first row, degrees.
    pub pan: (f64, f64),
    /// Lowest and highest tilt angle, degrees: the rows go from the highest down.
    pub tilt: (f64, f64),
    /// Degrees between neighbouring samples along a row.
    pub pan_step: f64,
    /// Degrees between rows.
    pub tilt_step: f64,
    /// Whether each row goes the other way from the one before.
    pub serpentine: bool,
}

impl GridScan {
    /// The (pan, tilt) angles of the scan in degrees, in scan order.
    pub fn angles(&self) -> Vec<(f64, f64)> {
        let np = ((self.pan.1 - self.pan.0) / self.pan_step).round() as usize + 1;
        let nt = ((self.tilt.1 - self.tilt.0) / self.tilt_step).round() as usize + 1;
        let mut out = Vec::with_capacity(np * nt);
        for row in 0..nt {
            let tilt = self.tilt.1 - row as f64 * self.tilt_step;
            for i in 0..np {
                let i = if self.serpentine && row % 2 == 1 {
                    np - 1 - i
                } else {
                    i
                };
                out.push((self.pan.0 + i as f64 * self.pan_step, tilt));
            }
        }
        out
    }

    /// The samples a rangefinder with Gaussian noise of `sigma` metres (drawn from `seed`)
    /// records on `rig` scanning `scene`, and the plane of the surface each sample hit.
    pub fn scan_with_noise(
        &self,
        rig: &Rig,
        scene: &(impl Surfaces + ?Sized),
        sigma: f64,
        seed: u64,
    ) -> (Vec<Sample>, Vec<Plane>) {
        scan_angles(&self.angles(), rig, scene, sigma, seed)
    }
}

/// Casts the rays of a scan commanded to `angles` (degrees, in order) in `scene` from `rig`,
/// with range noise of `sigma` metres: each sample's raw values are the commanded angles
/// through the rig's calibration, and its ray goes where the servos stopped — short of the
/// command by half the rig's backlash, on the side each servo came from (the sign of the last
/// change of the commanded angle, followed here in degrees of the grid, independently of the
/// library's sweeps).
pub fn scan_angles(
    angles: &[(f64, f64)],
    rig: &Rig,
    scene: &(impl Surfaces + ?Sized),
    sigma: f64,
    seed: u64,
) -> (Vec<Sample>, Vec<Plane>) {
    let mut noise = Gaussian::new(seed);
    let to_unit = 1.0 / rig.angle_unit().to_rad();
    let r = rig.pose.rotation();
    let mut planes = Vec::with_capacity(angles.len());
    let (mut last, mut sign) = (None::<(f64, f64)>, (0.0f64, 0.0f64));
    let samples = angles
        .iter()
        .map(|&(pd, td)| {
            if let Some((lp, lt)) = last {
                if pd != lp {
                    sign.0 = (pd - lp).signum();
                }
                if td != lt {
                    sign.1 = (td - lt).signum();
                }
            }
            last = Some((pd, td));
            // Where the servos stopped, in the rig's angle unit's degrees.
            let to_deg = rig.angle_unit().to_rad().to_degrees();
            let a = (pd - sign.0 * rig.pan_backlash / 2.0 * to_deg).to_radians();
            let b = (td - sign.1 * rig.tilt_backlash / 2.0 * to_deg).to_radians();
            // The scene is in the world frame of the rig's pose.
            let (d, plane) = scene.surface(rig.world(rig.pivot(a)), r * Rig::beam_direction(a, b));
            planes.push(plane);
            let d = d + sigma * noise.next();
            // Raw values invert the rig's calibration: raw = (commanded − offset) / scale.
            let raw_a = (pd.to_radians() * to_unit - rig.pan_offset) / rig.pan_scale;
            let raw_b = (td.to_radians() * to_unit - rig.tilt_offset) / rig.tilt_scale;
            let raw_d = (d - rig.distance_offset) / rig.distance_unit().to_m();
            Sample::new(raw_d as f32, raw_a as f32, raw_b as f32)
        })
        .collect();
    (samples, planes)
}

/// Normal deviates from a seed (xorshift64* and the Box–Muller transform): enough for
/// synthetic sensor noise, reproducible, and no dependency.
struct Gaussian(u64);

impl Gaussian {
    fn new(seed: u64) -> Gaussian {
        Gaussian(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }

    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
        ((x >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    fn next(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// The demo's rig: brackets of a few centimetres on both joints, as a hobby rig has.
pub fn demo_rig() -> Rig {
    Rig {
        pan_translation: [0.0, 0.0, 0.08],
        tilt_translation: [0.03, 0.01, 0.04],
        ..Rig::default()
    }
}

/// Deterministic samples that look like a scan: 1–31 m, a full turn of pan, ±60° of tilt.
pub fn synthetic(n: usize) -> Vec<Sample> {
    (0..n)
        .into_par_iter()
        .map(|i| {
            let f = i as f32;
            Sample::new(
                1.0 + (f * 0.37) % 30.0,
                (f * 0.13) % 360.0 - 180.0,
                (f * 0.071) % 120.0 - 60.0,
            )
        })
        .collect()
}

/// `samples` as a hobby rig's packed records — u16 millimetres, i16 hundredths of a degree
/// for pan and tilt, 6 bytes — read back by the raw reader, and the rig that reads them: the
/// chunk holds both the records (for the GPU to decode) and the reader's samples.
pub fn packed(samples: &[Sample]) -> Result<(Rig, Chunk)> {
    let rig = Rig {
        distance_unit: Some(DistanceUnit::Mm),
        pan_scale: 0.01,
        tilt_scale: 0.01,
        ..Rig::default()
    };
    let mut bytes = Vec::with_capacity(samples.len() * 6);
    for s in samples {
        bytes.extend(((s.distance * 1000.0) as u16).to_le_bytes());
        bytes.extend(((s.pan * 100.0) as i16).to_le_bytes());
        bytes.extend(((s.tilt * 100.0) as i16).to_le_bytes());
    }
    let opts = InputOptions {
        layout: Some("distance:u16,pan:i16,tilt:i16".parse()?),
        ..InputOptions::default()
    };
    let mut source = Source::from_reader(std::io::Cursor::new(bytes), "bench.bin".as_ref(), &opts)?;
    let mut chunk = Chunk::default();
    source.read_chunk(&mut chunk, samples.len())?;
    Ok((rig, chunk))
}

/// A room scanned with LIDAR-Lite-class noise (1 cm) by a rig whose tilt bracket, tilt zero
/// and range bias are off, about `n` samples over pan ±90° and tilt −40..60°; and the start
/// rig a calibration begins from (those forgotten).
pub fn room_scan(n: usize) -> (Vec<Sample>, Rig) {
    let truth = Rig {
        tilt_translation: [-0.03, 0.012, 0.04],
        tilt_offset: 2.0,
        distance_offset: -0.02,
        ..Rig::default()
    };
    // (180 / step + 1) · (100 / step + 1) ≈ n.
    let step = (18_000.0 / n as f64).sqrt();
    let scan = RasterScan {
        pan: (-90.0, 90.0),
        tilt: (-40.0, 60.0),
        step,
    };
    let (samples, _) = scan.scan_with_noise(&truth, &Scene::default(), 0.01, 7);
    let start = Rig {
        tilt_translation: [0.0, 0.0, 0.04],
        ..Rig::default()
    };
    (samples, start)
}
