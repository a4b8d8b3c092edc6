//! The oracle: each sample through the literal f64 product `M_pan(α) · M_tilt(β) · [d 0 0 1]ᵀ`
//! (seed eq. 5), built by [`Rig::m_scan`], then the station's pose ([`crate::Pose::matrix`]).
//! Slow and obviously right; tests compare every fast path with it.
//!
//! With servo backlash the angles depend on the capture's order: `α = pan_scale · raw +
//! pan_offset − s · pan_backlash / 2`, `s` the sign of the last change of the commanded angle
//! `pan_scale · raw` (carried over samples where it does not change, 0 before the first change,
//! a non-finite angle leaving it as it was). The functions here follow that definition in the
//! commanded angles themselves, in f64 — not through the readers' sweeps — so that the tests
//! hold those to it too.

use glam::{DVec3, DVec4};

use crate::rig::Rig;
use crate::sample::{Point, Sample};

/// The f64 point of one raw sample, the servos not having moved yet:
/// `pose · M_pan(α) · M_tilt(β) · [d 0 0 1]ᵀ`.
pub fn transform_sample(rig: &Rig, s: &Sample) -> DVec3 {
    transform_at(rig, s, (0.0, 0.0))
}

/// The f64 point of a sample whose servos last moved the ways `s` (the signs of the last
/// changes of the commanded pan and tilt).
fn transform_at(rig: &Rig, sample: &Sample, (s_pan, s_tilt): (f64, f64)) -> DVec3 {
    let to_rad = rig.angle_unit().to_rad();
    let d = rig.distance_m(sample.distance as f64);
    let alpha = (rig.pan_scale * sample.pan as f64 + rig.pan_offset
        - s_pan * rig.pan_backlash / 2.0)
        * to_rad;
    let beta = (rig.tilt_scale * sample.tilt as f64 + rig.tilt_offset
        - s_tilt * rig.tilt_backlash / 2.0)
        * to_rad;
    let x = rig.pose.matrix() * rig.m_scan(alpha, beta) * DVec4::new(d, 0.0, 0.0, 1.0);
    x.truncate()
}

/// The f64 points of a capture's samples, in order (each sample's backlash from the ones
/// before it).
pub fn transform_f64(rig: &Rig, samples: &[Sample]) -> Vec<DVec3> {
    let mut signs = Signs::default();
    samples
        .iter()
        .map(|s| transform_at(rig, s, signs.next(rig, s)))
        .collect()
}

/// The signs of the last changes of a capture's commanded angles, sample by sample.
#[derive(Default)]
struct Signs {
    last: [Option<f64>; 2],
    sign: [f64; 2],
}

impl Signs {
    /// The signs after sample `s` (its own change counted).
    fn next(&mut self, rig: &Rig, s: &Sample) -> (f64, f64) {
        let commanded = [rig.pan_scale * s.pan as f64, rig.tilt_scale * s.tilt as f64];
        for ((c, last), sign) in commanded
            .into_iter()
            .zip(&mut self.last)
            .zip(&mut self.sign)
        {
            if !c.is_finite() {
                continue;
            }
            if let Some(l) = *last {
                if c != l {
                    *sign = (c - l).signum();
                }
            }
            *last = Some(c);
        }
        (self.sign[0], self.sign[1])
    }
}

/// The reference points of a capture rounded to f32, into `out` (same length as
/// `samples`).
pub fn transform(rig: &Rig, samples: &[Sample], out: &mut [Point]) {
    assert_eq!(samples.len(), out.len(), "one output point per sample");
    let mut signs = Signs::default();
    for (s, o) in samples.iter().zip(out) {
        let p = transform_at(rig, s, signs.next(rig, s));
        *o = Point::new(p.x as f32, p.y as f32, p.z as f32);
    }
}
