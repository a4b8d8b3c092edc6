//! The CPU paths: [`reference`](mod@reference), the literal f64 matrix product that every
//! test trusts, public on purpose (test a GPU or any other path against it); the f32
//! production transform (the twin of `shaders/transform.wgsl`) and the depth render (the
//! twin of `shaders/render_main.wgsl`), private.

pub mod reference;
pub(crate) mod render;
pub(crate) mod transform;
