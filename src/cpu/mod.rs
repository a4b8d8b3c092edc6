//! The CPU paths: [`reference`](mod@reference), the literal f64 matrix product that every test trusts, and
//! [`fast`], the f32 production path (the twin of `shaders/transform.wgsl`).

pub mod fast;
pub mod reference;
pub mod render;
