//! The pinhole camera of depth renders: where it is, where it looks, and how a point lands on
//! a pixel. Built in f64 and handed to the kernels as [`CameraParams`].

use glam::DVec3;

use crate::error::{Error, Result};
use crate::rig::{Rig, MAX_ANGLE_RAD};

/// A pinhole camera: at `eye`, looking at `look_at`, `up` roughly up; `fov_deg` is the
/// horizontal field of view; pixels are square and the principal point is the image centre.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub eye: DVec3,
    pub look_at: DVec3,
    pub up: DVec3,
    pub fov_deg: f64,
    pub width: u32,
    pub height: u32,
    /// Points nearer than this along the view axis are not drawn (metres).
    pub near: f64,
    /// Points farther than this along the view axis are not drawn (metres).
    pub far: f64,
    /// Each point covers a square of this many pixels a side (1: one pixel).
    pub point_size: u32,
}

/// The camera's orthonormal basis in the seed frame: image right, image down, view axis.
#[derive(Clone, Copy, Debug)]
pub struct Basis {
    pub right: DVec3,
    pub down: DVec3,
    pub forward: DVec3,
}

impl Camera {
    /// A camera with the defaults: up +z, 90° field of view, 1 mm to 65.535 m, 1-pixel points.
    pub fn looking(eye: DVec3, look_at: DVec3, width: u32, height: u32) -> Camera {
        Camera {
            eye,
            look_at,
            up: DVec3::Z,
            fov_deg: 90.0,
            width,
            height,
            near: 1e-3,
            far: 65.535,
            point_size: 1,
        }
    }

    /// Checks the camera can render, and returns its basis. In the seed frame (x forward,
    /// y right, z up) image right is `up × forward`: a camera at the origin looking along +x
    /// sees +y on the right, as a person behind the scanner does.
    pub fn basis(&self) -> Result<Basis> {
        let bad = |m: String| Err(Error::Camera(m));
        if !(self.eye.is_finite() && self.look_at.is_finite() && self.up.is_finite()) {
            return bad("--eye, --look-at and --up must be finite numbers".into());
        }
        let view = self.look_at - self.eye;
        if view.length() < 1e-9 {
            return bad(format!(
                "--eye {} equals --look-at: the camera has no view direction",
                fmt(self.eye)
            ));
        }
        let forward = view.normalize();
        let side = self.up.cross(forward);
        if self.up.length() < 1e-12 || side.length() < 1e-9 * self.up.length() {
            return bad(format!(
                "--up {} is parallel to the view direction {}: choose another up",
                fmt(self.up),
                fmt(forward)
            ));
        }
        if !(self.fov_deg > 0.0 && self.fov_deg < 180.0) {
            return bad(format!(
                "--fov {} must be between 0 and 180 degrees",
                self.fov_deg
            ));
        }
        if self.width == 0 || self.height == 0 || self.width > 16384 || self.height > 16384 {
            return bad(format!(
                "--size {}x{}: each side must be 1 to 16384 pixels",
                self.width, self.height
            ));
        }
        if !(self.near > 0.0 && self.far > self.near) {
            return bad(format!(
                "near {} and far {} must satisfy 0 < near < far",
                self.near, self.far
            ));
        }
        if self.point_size == 0 || self.point_size > 64 {
            return bad(format!(
                "--point-size {} must be 1 to 64 pixels",
                self.point_size
            ));
        }
        let right = side.normalize();
        Ok(Basis {
            right,
            down: -forward.cross(right),
            forward,
        })
    }

    /// Focal length in pixels.
    pub fn focal(&self) -> f64 {
        (self.width as f64 / 2.0) / (self.fov_deg.to_radians() / 2.0).tan()
    }

    /// The kernel form, with the rig's range limits (the render filters invalid samples
    /// itself, since points never leave the device).
    pub fn params(&self, rig: &Rig) -> Result<CameraParams> {
        let b = self.basis()?;
        let v4 = |v: DVec3| [v.x as f32, v.y as f32, v.z as f32, 0.0];
        Ok(CameraParams {
            eye: v4(self.eye),
            right: v4(b.right),
            down: v4(b.down),
            forward: v4(b.forward),
            focal: self.focal() as f32,
            cx: self.width as f32 / 2.0,
            cy: self.height as f32 / 2.0,
            near: self.near as f32,
            far: self.far as f32,
            min_range: rig.min_range as f32,
            max_range: rig.max_range.min(f32::MAX as f64) as f32,
            max_angle: MAX_ANGLE_RAD as f32,
            width: self.width,
            height: self.height,
            point_size: self.point_size,
            _pad: 0,
        })
    }
}

/// Parses `X,Y,Z`: three comma-separated finite numbers (`--eye`, `--look-at`, `--up`).
pub fn parse_vec3(s: &str) -> Result<DVec3, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("'{s}' is not three numbers X,Y,Z"))?;
    match v[..] {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok(DVec3::new(x, y, z)),
        _ => Err(format!("'{s}' is not three finite numbers X,Y,Z")),
    }
}

/// Parses `WIDTHxHEIGHT` (`--size`).
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let err = || format!("'{s}' is not WIDTHxHEIGHT (e.g. 640x480)");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(err)?;
    let (w, h) = (
        w.trim().parse::<u32>().map_err(|_| err())?,
        h.trim().parse::<u32>().map_err(|_| err())?,
    );
    if w == 0 || h == 0 {
        return Err(format!("'{s}': width and height must be at least 1"));
    }
    Ok((w, h))
}

fn fmt(v: DVec3) -> String {
    format!("{},{},{}", v.x, v.y, v.z)
}

/// The camera and the sample filter as the render kernels see them.
///
/// Keep in sync with `Camera` in `shaders/camera.wgsl` (112 bytes, uniform layout).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct CameraParams {
    pub eye: [f32; 4],
    pub right: [f32; 4],
    pub down: [f32; 4],
    pub forward: [f32; 4],
    pub focal: f32,
    pub cx: f32,
    pub cy: f32,
    pub near: f32,
    pub far: f32,
    pub min_range: f32,
    pub max_range: f32,
    pub max_angle: f32,
    pub width: u32,
    pub height: u32,
    pub point_size: u32,
    pub _pad: u32,
}

const _: () = assert!(std::mem::size_of::<CameraParams>() == 112);
