//! The WGSL sources of every stage, composed from `shaders/*.wgsl`. WGSL has no `#include`, so a
//! stage is the generated prelude of shared constants ([`crate::kernel::wgsl_prelude`]), the
//! shared library files, then its entry point file.

const TRANSFORM: &str = include_str!("../../shaders/transform.wgsl");
const TRANSFORM_MAIN: &str = include_str!("../../shaders/transform_main.wgsl");
const TRANSFORM_PACKED_MAIN: &str = include_str!("../../shaders/transform_packed_main.wgsl");
const CAMERA: &str = include_str!("../../shaders/camera.wgsl");
const RENDER_MAIN: &str = include_str!("../../shaders/render_main.wgsl");

/// The shared code of every stage — the constants, the transform and validity test of one
/// sample, the dispatch index — for a module that brings its own entry point.
pub fn library() -> String {
    format!("{}\n{TRANSFORM}", crate::kernel::wgsl_prelude())
}

/// [`library`] with the camera, for a depth render that brings its own entry point.
pub fn render_library() -> String {
    format!("{}\n{CAMERA}", library())
}

/// The transform stage: raw samples to points.
pub fn transform() -> String {
    format!("{}\n{TRANSFORM_MAIN}", library())
}

/// The transform stage for packed raw records, decoded on the GPU.
pub fn transform_packed() -> String {
    format!("{}\n{TRANSFORM_PACKED_MAIN}", library())
}

/// The depth render: raw samples to the nearest depth per pixel.
pub fn depth() -> String {
    format!("{}\n{RENDER_MAIN}", render_library())
}

/// Every shader module pantilt builds, by name, for validation.
#[cfg(feature = "test-util")]
pub fn all() -> Vec<(&'static str, String)> {
    vec![
        ("transform", transform()),
        ("transform_packed", transform_packed()),
        ("depth", depth()),
    ]
}
