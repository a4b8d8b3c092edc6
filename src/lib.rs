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
//! Where things live: the geometry in [`Rig`] (`rig.rs`), the f64 oracle in
//! [`cpu::reference`], what the CPU and GPU kernels share in `kernel/`, the CPU twins in
//! `cpu/`, the GPU stages in `gpu/` (shaders in `shaders/`), readers and writers in `io/`.
//! The API is what is re-exported here; the rest is private.
#![warn(missing_docs)]
// Every `pub` item is part of the API or of the hidden test hooks: checked where the hooks
// are built (they are the only other way out of the crate).
#![cfg_attr(feature = "test-util", warn(unreachable_pub))]
// What only the hooks use is dead in a build without them; the lint runs in the build with them.
#![cfg_attr(not(feature = "bench"), allow(dead_code))]

mod backend;
mod calibrate;
mod camera;
mod cancel;
mod capture;
mod convert;
pub mod cpu;
mod depth_image;
mod error;
mod geom;
mod gpu;
mod info;
mod io;
mod kernel;
mod pattern;
mod piles;
mod range_image;
mod register;
mod render;
mod rig;
mod sample;
#[cfg(feature = "bench")]
mod scene;
mod schedule;
mod sensor;
mod site;
mod stream;
mod values;

pub use backend::{Backend, BackendKind};
pub use calibrate::{
    calibrate, calibrate_source, CalibrateOptions, Calibration, CalibrationError, FitProgress,
    FittedTerm, KeptTerm, PlaneFit, Term,
};
pub use camera::{Basis, Camera, CameraError};
pub use cancel::Cancel;
pub use capture::{
    capture, CaptureOptions, Captured, Ended, Framing, LivePoint, LiveReader, LiveView, Newest,
    Port, PortFn, Reopen, Tap, TapStatus, Until, LIVE_CHUNK, LIVE_VOXEL, MAX_LIVE_POINTS,
};
#[cfg(feature = "serial")]
pub use capture::{open_port, PortError};
pub use convert::{
    check_output, convert, convert_file, convert_file_on, convert_files, rigs_per_scan,
    ConvertOptions, Counts, Frame, ObserveFn, Observed, Policy, ScanError, Station,
};
pub use cpu::transform::CpuKernel;
pub use depth_image::{DepthFormat, DepthImage};
pub use error::{Error, Result};
pub use glam::{self, DVec3};
pub use gpu::{adapter_list, Gpu, GpuError, GpuOptions};
pub use info::{scan_info, ScanInfo, Span, MAX_RUNS};
pub use io::mcap::McapOptions;
pub use io::output::{remove_unfinished_outputs, Files, Outputs, Writes};
pub use io::raw::{Layout, LayoutError, RawError};
pub use io::ros2::Ros2Error;
pub use io::sink::{
    open_sink, Field, LasVersion, OutputFormat, OutputOption, OutputOptions, Sink, WriteError,
};
pub use io::small_file::{SmallFileError, SMALL_FILE_LIMIT};
pub use io::source::{
    input_size, open_source, BadLine, BadLines, Chunk, Filter, InputFormat, InputOptions,
    KeyColumn, ReadReport, Source, BAD_LINE_EXAMPLES,
};
pub use io::text::{
    ColumnName, ColumnRole, Columns, ColumnsError, NamedBy, Quantity, TextError, MAX_LINE,
};
pub use kernel::MAX_ANGLE_RAD;
pub use pattern::{row_period, AxisPattern, PatternKind, RowPeriod, ScanPattern};
pub use piles::{End, Pile, PILE_RATIO, PILE_SHARE};
pub use range_image::{
    range_image, Grid, RangeImage, RangeImageError, RangeImageOptions, RangeStats,
};
pub use register::{
    register, register_adding, register_points, CandidatePose, Dof, PlacedStation, PoseSigma,
    RegisterError, RegisterOptions, RegisterProgress, Registration, StationPoints, Weakest,
    MAX_SAMPLES,
};
pub use render::{render, render_stations, Renderer};
pub use rig::{
    AngleUnit, ColumnNames, DistanceUnit, HeaderUnits, Pose, Rig, RigError, UnitSource, UnitsUsed,
};
pub use sample::{Invalid, Place, Point, Sample, Sweep, SweepTracker};
pub use schedule::{Axis, Schedule, ScheduleError, Steps};
pub use sensor::{Sensor, Sentinel, MAX_SENTINELS};
pub use site::{Site, SiteError, SiteStation};
pub use stream::{read_samples, InputSummary, Progress, ProgressFn, DEFAULT_CHUNK};
pub use values::{parse_size, parse_text_char, parse_vec3};

/// What the binary's `bench` and `demo`, the criterion benches, the tests and the fuzz
/// targets reach inside the crate: not an API (hidden, behind the `bench` feature, which the
/// command line turns on, and `test-util`), free to change with any release.
#[cfg(feature = "bench")]
#[doc(hidden)]
pub mod hooks {
    pub use crate::camera::CameraParams;

    /// The CPU kernels, one by one.
    pub mod cpu {
        pub use crate::cpu::render::{CpuDepth, EMPTY};
        pub use crate::cpu::transform::{
            classify, transform, transform_classify, transform_classify_serial, transform_sample,
            transform_sample_fused, transform_scalar, transform_serial, transform_swept,
        };
    }
    pub use crate::gpu::{dispatch_grid, GpuDepth, GpuTransform};
    pub use crate::io::raw::Scalar;
    pub use crate::kernel::{
        host_layouts, wgsl_prelude, HostLayout, KernelParams, PackedRecords, RawLimits,
        RecordLayout, COS, SIN, SPLIT_BITS, WORKGROUP_SIZE,
    };
    /// The synthetic rooms and scans of the demo, the tests and the benches.
    pub mod scene {
        pub use crate::scene::*;
    }

    /// The kernel form of a camera.
    pub fn camera_params(camera: &crate::Camera) -> Result<CameraParams, crate::CameraError> {
        camera.params()
    }

    /// A chunk's packed records, when it has them (raw records the GPU decodes).
    pub fn packed_records(chunk: &crate::Chunk) -> Option<PackedRecords<'_>> {
        chunk.packed_records()
    }

    /// The whole input's samples, mapped, where the source allows it (a large raw file).
    pub fn mapped_samples(source: &mut crate::Source) -> crate::Result<Option<Vec<crate::Sample>>> {
        Ok(source.0.mapped()?.map(|m| m.samples().to_vec()))
    }

    /// The type of each field of a record layout, in order.
    pub fn layout_types(layout: &crate::Layout) -> Vec<Scalar> {
        layout.fields.iter().map(|(_, t)| *t).collect()
    }

    /// What a chunk carries per sample: each column's length, where it has one.
    pub fn chunk_columns(chunk: &crate::Chunk) -> [(&'static str, Option<usize>); 4] {
        [
            ("intensity", chunk.intensity.as_ref().map(Vec::len)),
            ("key", chunk.keys.as_ref().map(Vec::len)),
            ("line", chunk.lines.as_ref().map(Vec::len)),
            ("record", chunk.records.as_ref().map(Vec::len)),
        ]
    }

    /// A rig file read from any reader through the bounded reader every rig file goes
    /// through.
    pub fn rig_from_reader(
        reader: impl std::io::Read,
        name: &std::path::Path,
    ) -> crate::Result<crate::Rig> {
        let text = crate::io::small_file::read_small_from(
            reader,
            crate::SMALL_FILE_LIMIT,
            "rig file",
            &crate::Cancel::default(),
        );
        crate::Rig::from_read(text, name)
    }

    /// The WGSL of every stage.
    #[cfg(feature = "test-util")]
    pub mod shaders {
        pub use crate::gpu::shaders::*;
    }

    #[cfg(feature = "test-util")]
    pub use crate::io::output::{AtomicOutput, FailAfter, OutputFile};

    /// A sink writing into an output made beforehand (a failing disk).
    #[cfg(feature = "test-util")]
    pub fn sink_into(
        out: AtomicOutput,
        opts: &crate::OutputOptions,
        fields: &[crate::Field],
    ) -> crate::Result<crate::Sink> {
        let format = crate::io::sink::check(out.shown(), opts, fields)?;
        crate::io::sink::sink_into(out, format, opts, fields).map(crate::Sink)
    }
}
