//! The WGSL sources of every stage, composed from `shaders/*.wgsl`. WGSL has no `#include`, so a
//! stage is its shared library file followed by its entry point file.

const TRANSFORM: &str = include_str!("../../shaders/transform.wgsl");
const TRANSFORM_MAIN: &str = include_str!("../../shaders/transform_main.wgsl");
const RENDER_MAIN: &str = include_str!("../../shaders/render_main.wgsl");

/// The shared functions of every stage (the transform of one sample, the dispatch index),
/// for a module that brings its own entry point.
pub fn library() -> &'static str {
    TRANSFORM
}

/// The transform stage: raw samples to points.
pub fn transform() -> String {
    format!("{TRANSFORM}\n{TRANSFORM_MAIN}")
}

/// The depth render: raw samples to the nearest depth per pixel.
pub fn depth() -> String {
    format!("{TRANSFORM}\n{RENDER_MAIN}")
}

/// Every shader module pantilt builds, by name, for validation.
pub fn all() -> Vec<(&'static str, String)> {
    vec![("transform", transform()), ("depth", depth())]
}
