//! pantilt turns the raw samples of a pan/tilt lidar — a distance `d`, a pan angle `α`, a tilt
//! angle `β` — into point clouds and depth images, on the GPU (wgpu/WGSL compute shaders) or on
//! the CPU, with an f64 reference that validates both.
//!
//! Each sample's point is `X' = M_pan(α) · M_tilt(β) · [d 0 0 1]ᵀ` with the bracket
//! translations of both joints (see [`Rig`]). The frame is the design document's: x forward,
//! y right, z up ([`Frame::Flu`] writes y left, as ROS and most viewers expect).
//!
//! Transform a slice of samples:
//!
//! ```
//! use pantilt::{Backend, Rig, Sample};
//!
//! let rig = Rig { tilt_translation: [0.02, 0.0, 0.03], ..Rig::default() }; // degrees, metres
//! let samples = [Sample::new(2.0, 0.0, 0.0), Sample::new(2.0, 90.0, 0.0)];
//! let points = Backend::cpu().transform(&rig, &samples)?;
//! assert!((points[0].x - 2.02).abs() < 1e-6 && (points[0].z - 0.03).abs() < 1e-6);
//! assert!((points[1].y - 2.02).abs() < 1e-6); // positive pan turns right, toward +y
//! # Ok::<(), pantilt::Error>(())
//! ```
//!
//! Convert a file (the extension picks the format; the output appears only if the run
//! succeeds):
//!
//! ```
//! use pantilt::{convert_file, ConvertOptions, DistanceUnit, Frame, Rig};
//! # let dir = tempfile::tempdir()?;
//! # let (scan, cloud) = (dir.path().join("scan.csv"), dir.path().join("scan.ply"));
//! std::fs::write(&scan, "pan,tilt,distance\n0,0,250\n90,10,120\n0,0,0\n")?;
//! let opts = ConvertOptions {
//!     rig: Rig { distance_unit: Some(DistanceUnit::Cm), ..Rig::default() },
//!     frame: Frame::Flu,
//!     ..ConvertOptions::default()
//! };
//! let counts = convert_file(&scan, &cloud, &opts)?;
//! assert_eq!((counts.read, counts.written, counts.dropped()), (3, 2, 1)); // 0: no return
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Render a depth image:
//!
//! ```
//! use pantilt::{Backend, Camera, DVec3, Renderer, Rig, Sample};
//!
//! // A wall 3 m ahead, scanned along its middle: 3 m deep wherever a point falls.
//! let wall = |pan: f32| Sample::new(3.0 / pan.to_radians().cos(), pan, 0.0);
//! let samples: Vec<Sample> = (-20..=20).map(|p| wall(p as f32)).collect();
//! let camera = Camera::looking(DVec3::new(0.0, 0.0, 0.0), DVec3::new(1.0, 0.0, 0.0), 64, 48);
//! let mut renderer = Renderer::new(&Backend::cpu(), &camera, &Rig::default())?;
//! renderer.draw(&samples)?;
//! let depth = renderer.finish()?; // metres along the view axis, 0 where no point fell
//! assert!((depth.at(32, 24) - 3.0).abs() < 1e-4);
//! # Ok::<(), pantilt::Error>(())
//! ```
//!
//! Where things live: the geometry in [`Rig`] (`rig.rs`), what the CPU and GPU kernels share —
//! constants, uniform, validity test — in [`kernel`], the CPU twins in [`cpu`], the GPU stages
//! in [`gpu`] (shaders in `shaders/`), readers and writers in [`io`].
#![warn(missing_docs)]

mod backend;
mod calibrate;
mod camera;
mod cancel;
mod convert;
pub mod cpu;
mod depth_image;
mod error;
pub mod gpu;
mod info;
pub mod io;
pub mod kernel;
mod range_image;
mod render;
mod rig;
mod sample;
pub mod scene;
mod stream;

#[doc(hidden)]
pub mod bench;

pub use backend::{Backend, BackendKind, Samples};
pub use calibrate::{
    calibrate, calibrate_source, CalibrateOptions, Calibration, CalibrationError, FittedTerm,
    PlaneFit, Term,
};
pub use camera::{Basis, Camera, CameraParams};
pub use cancel::Cancel;
pub use convert::{
    convert, convert_file, convert_file_on, convert_files, ConvertOptions, Counts, Frame, Policy,
    Station,
};
pub use cpu::transform::CpuKernel;
pub use depth_image::{DepthFormat, DepthImage};
pub use error::{
    CameraError, ColumnsError, Error, Place, RangeImageError, Result, RigError, TextError,
};
pub use glam::{self, DVec3};
pub use gpu::{Gpu, GpuOptions};
pub use info::{scan_info, ScanInfo, Span, MAX_RUNS};
pub use io::{
    open_sink, open_source, Columns, Field, InputFormat, InputOptions, Layout, McapOptions,
    OutputFormat, OutputOptions, PointSink, SampleSource,
};
pub use kernel::{Invalid, KernelParams};
pub use range_image::{range_image, Grid, RangeImage, RangeImageOptions, RangeStats};
pub use render::{render, Renderer};
pub use rig::{AngleUnit, DistanceUnit, HeaderUnits, Pose, Rig};
pub use sample::{Point, Sample};
pub use stream::{Progress, ProgressFn, SourceInfo, DEFAULT_CHUNK};
