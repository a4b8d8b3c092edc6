//! Geometry that calibration and registration share: planes from point scatters (RANSAC's
//! search, least-squares fits from moments, each point's plane), robust losses and scales, and
//! the deterministic random picks of their searches.

pub(crate) mod planes;
pub(crate) mod random;
pub(crate) mod robust;
