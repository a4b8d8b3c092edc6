//! pantilt turns the raw samples of a pan/tilt lidar — a distance `d`, a pan angle `α`, a tilt
//! angle `β` — into point clouds and depth images, on the GPU (wgpu/WGSL compute shaders) or on
//! the CPU, with an f64 reference that validates both.
//!
//! Each sample's point is `X' = M_pan(α) · M_tilt(β) · [d 0 0 1]ᵀ` with the bracket
//! translations of both joints (see [`Rig`]). The frame is the design document's: x forward,
//! y right, z up.
//!
//! ```
//! use pantilt::{Backend, BackendKind, Rig, Sample};
//!
//! let rig = Rig { tilt_translation: [0.02, 0.0, 0.03], ..Rig::default() }; // degrees, metres
//! let samples = [Sample::new(2.0, 0.0, 0.0), Sample::new(2.0, 90.0, 0.0)];
//! let mut backend = Backend::new(BackendKind::Cpu)?;
//! let points = backend.transform(&rig, &samples)?;
//! assert!((points[0].x - 2.02).abs() < 1e-6 && (points[0].z - 0.03).abs() < 1e-6);
//! assert!((points[1].y - 2.02).abs() < 1e-6); // positive pan turns right, toward +y
//! # Ok::<(), pantilt::Error>(())
//! ```

pub mod backend;
pub mod bench;
pub mod camera;
pub mod cpu;
pub mod depth;
pub mod error;
pub mod gpu;
pub mod io;
pub mod pipeline;
pub mod range_image;
pub mod rig;
pub mod scene;
pub mod types;

pub use backend::{Backend, BackendKind};
pub use error::{Error, Result};
pub use rig::{AngleUnit, DistanceUnit, Invalid, Rig};
pub use types::{Point, Sample, TransformParams};
