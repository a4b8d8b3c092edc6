//! The oracle: each sample through the literal f64 product `M_pan(α) · M_tilt(β) · [d 0 0 1]ᵀ`
//! (seed eq. 5), built by [`Rig::m_scan`], then the station's pose ([`crate::Pose::matrix`]).
//! Slow and obviously right; tests compare every fast path with it.

use glam::{DVec3, DVec4};

use crate::rig::Rig;
use crate::sample::{Point, Sample};

/// The f64 point of one raw sample: `pose · M_pan(α) · M_tilt(β) · [d 0 0 1]ᵀ`.
pub fn transform_sample(rig: &Rig, s: &Sample) -> DVec3 {
    let (d, alpha, beta) = rig.physical(s);
    let x = rig.pose.matrix() * rig.m_scan(alpha, beta) * DVec4::new(d, 0.0, 0.0, 1.0);
    x.truncate()
}

/// The f64 points of many samples.
pub fn transform_f64(rig: &Rig, samples: &[Sample]) -> Vec<DVec3> {
    samples.iter().map(|s| transform_sample(rig, s)).collect()
}

/// The reference points rounded to f32, into `out` (same length as `samples`).
pub fn transform(rig: &Rig, samples: &[Sample], out: &mut [Point]) {
    assert_eq!(samples.len(), out.len(), "one output point per sample");
    for (s, o) in samples.iter().zip(out) {
        let p = transform_sample(rig, s);
        *o = Point::new(p.x as f32, p.y as f32, p.z as f32);
    }
}
