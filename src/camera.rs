//! The pinhole camera of depth renders: where it is, where it looks, and how a point lands on
//! a pixel. Built in f64 and handed to the kernels as [`CameraParams`].

use glam::DVec3;

/// A pinhole camera: at `eye`, looking at `look_at`, `up` roughly up; `fov_deg` is the
/// horizontal field of view; pixels are square and the principal point is the image centre.
/// Positions are metres in the seed frame (x forward, y right, z up).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Where the camera is.
    pub eye: DVec3,
    /// A point it looks at.
    pub look_at: DVec3,
    /// Roughly up; must not be parallel to the view direction.
    pub up: DVec3,
    /// Horizontal field of view, degrees, in (0, 180).
    pub fov_deg: f64,
    /// Image width, pixels (1 to 16384).
    pub width: u32,
    /// Image height, pixels (1 to 16384).
    pub height: u32,
    /// Points nearer than this along the view axis are not drawn (metres).
    pub near: f64,
    /// Points farther than this along the view axis are not drawn (metres).
    pub far: f64,
    /// Each point covers a square of this many pixels a side (1: one pixel; at most 64).
    pub point_size: u32,
}

/// The camera's orthonormal basis in the seed frame: image right, image down, view axis.
#[derive(Clone, Copy, Debug)]
pub struct Basis {
    /// Image right.
    pub right: DVec3,
    /// Image down.
    pub down: DVec3,
    /// The view axis.
    pub forward: DVec3,
}

impl Camera {
    /// The default horizontal field of view, degrees.
    pub const FOV_DEG: f64 = 90.0;
    /// The default near plane, metres.
    pub const NEAR: f64 = 1e-3;
    /// The default far plane, metres: the farthest depth a 16-bit millimetre PNG holds.
    pub const FAR: f64 = 65.535;
    /// The default image size, pixels.
    pub const SIZE: (u32, u32) = (640, 480);

    /// A camera with the defaults: up +z, a [`Camera::FOV_DEG`] field of view, [`Camera::NEAR`]
    /// to [`Camera::FAR`], 1-pixel points.
    pub fn looking(eye: DVec3, look_at: DVec3, width: u32, height: u32) -> Camera {
        Camera {
            eye,
            look_at,
            up: DVec3::Z,
            fov_deg: Self::FOV_DEG,
            width,
            height,
            near: Self::NEAR,
            far: Self::FAR,
            point_size: 1,
        }
    }

    /// Checks the camera can render, and returns its basis. In the seed frame (x forward,
    /// y right, z up) image right is `up × forward`: a camera at the origin looking along +x
    /// sees +y on the right, as a person behind the scanner does.
    pub fn basis(&self) -> Result<Basis, CameraError> {
        if !(self.eye.is_finite() && self.look_at.is_finite() && self.up.is_finite()) {
            return Err(CameraError::NotFinite);
        }
        let view = self.look_at - self.eye;
        if view.length() < 1e-9 {
            return Err(CameraError::NoViewDirection { eye: fmt(self.eye) });
        }
        let forward = view.normalize();
        let side = self.up.cross(forward);
        if self.up.length() < 1e-12 {
            return Err(CameraError::NoUp { up: fmt(self.up) });
        }
        if side.length() < 1e-9 * self.up.length() {
            return Err(CameraError::UpParallel {
                up: fmt(self.up),
                forward: fmt(forward),
            });
        }
        if !(self.fov_deg > 0.0 && self.fov_deg < 180.0) {
            return Err(CameraError::FieldOfView { fov: self.fov_deg });
        }
        if self.width == 0 || self.height == 0 || self.width > 16384 || self.height > 16384 {
            return Err(CameraError::Size {
                width: self.width,
                height: self.height,
            });
        }
        if !(self.near > 0.0 && self.far > self.near) {
            return Err(CameraError::NearFar {
                near: self.near,
                far: self.far,
            });
        }
        if self.point_size == 0 || self.point_size > 64 {
            return Err(CameraError::PointSize {
                size: self.point_size,
            });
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

    /// The kernel form of the camera.
    pub(crate) fn params(&self) -> Result<CameraParams, CameraError> {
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
            width: self.width,
            height: self.height,
            point_size: self.point_size,
        })
    }
}

fn fmt(v: DVec3) -> String {
    format!("{},{},{}", v.x, v.y, v.z)
}

/// A camera that cannot render.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CameraError {
    /// A position or direction is not finite.
    #[error("the camera's eye, look-at point and up direction must be finite")]
    NotFinite,
    /// The eye is the point looked at.
    #[error("the eye {eye} equals the look-at point: the camera has no view direction")]
    NoViewDirection {
        /// The eye, `x,y,z`.
        eye: String,
    },
    /// Up has no length.
    #[error("the up direction {up} has no length: give one such as 0,0,1")]
    NoUp {
        /// Up, `x,y,z`.
        up: String,
    },
    /// Up is parallel to the view direction.
    #[error(
        "the up direction {up} is parallel to the view direction {forward}: choose another up"
    )]
    UpParallel {
        /// Up, `x,y,z`.
        up: String,
        /// The view direction, `x,y,z`.
        forward: String,
    },
    /// A field of view outside (0, 180) degrees.
    #[error("the field of view {fov} degrees must be more than 0 and less than 180")]
    FieldOfView {
        /// Degrees.
        fov: f64,
    },
    /// An image side outside 1..=16384 pixels.
    #[error("the image size {width}x{height}: each side must be 1 to 16384 pixels")]
    Size {
        /// Pixels.
        width: u32,
        /// Pixels.
        height: u32,
    },
    /// Near and far planes out of order.
    #[error("near {near} and far {far} must satisfy 0 < near < far")]
    NearFar {
        /// Metres.
        near: f64,
        /// Metres.
        far: f64,
    },
    /// A point size outside 1..=64 pixels.
    #[error("the point size {size} must be 1 to 64 pixels")]
    PointSize {
        /// Pixels.
        size: u32,
    },
    /// More pixels than the GPU's largest storage binding holds.
    #[error(
        "{width}x{height} pixels do not fit this GPU's largest storage binding ({limit} bytes)"
    )]
    TooLargeForGpu {
        /// Pixels.
        width: u32,
        /// Pixels.
        height: u32,
        /// Bytes.
        limit: u64,
    },
}

/// The camera as the render kernels see it.
///
/// Keep in sync with `Camera` in `shaders/camera.wgsl` (96 bytes, uniform layout;
/// `tests/shaders.rs` compares the two).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct CameraParams {
    /// The eye; `w` unused.
    pub eye: [f32; 4],
    /// Image right; `w` unused.
    pub right: [f32; 4],
    /// Image down; `w` unused.
    pub down: [f32; 4],
    /// The view axis; `w` unused.
    pub forward: [f32; 4],
    /// Focal length, pixels.
    pub focal: f32,
    /// Principal point, pixels from the left edge.
    pub cx: f32,
    /// Principal point, pixels from the top edge.
    pub cy: f32,
    /// Near plane, metres along the view axis.
    pub near: f32,
    /// Far plane, metres along the view axis.
    pub far: f32,
    /// Pixels.
    pub width: u32,
    /// Pixels.
    pub height: u32,
    /// Pixels a side.
    pub point_size: u32,
}

const _: () = assert!(std::mem::size_of::<CameraParams>() == 96);
