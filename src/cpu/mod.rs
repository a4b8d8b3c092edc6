//! The CPU paths: [`reference`](mod@reference), the literal f64 matrix product that every
//! test trusts; [`transform`](mod@transform), the f32 production path (the twin of
//! `shaders/transform.wgsl`); and [`render`](mod@render), the depth render (the twin of
//! `shaders/render_main.wgsl`).

pub mod reference;
pub mod render;
pub mod transform;
