//! Rigid motions `x ↦ R·x + t`, and the pose angles of the rig file's `[pose]`.

use glam::{DMat3, DVec3};

use crate::rig::Pose;

/// `x ↦ r·x + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Rigid {
    pub r: DMat3,
    pub t: DVec3,
}

impl Rigid {
    pub(crate) fn of_pose(p: &Pose) -> Rigid {
        Rigid {
            r: p.rotation(),
            t: DVec3::from(p.position),
        }
    }

    pub(crate) fn apply(&self, x: DVec3) -> DVec3 {
        self.r * x + self.t
    }

    /// `self ∘ other`: `other` first.
    pub(crate) fn then_after(&self, other: &Rigid) -> Rigid {
        Rigid {
            r: self.r * other.r,
            t: self.r * other.t + self.t,
        }
    }

    pub(crate) fn inverse(&self) -> Rigid {
        let rt = self.r.transpose();
        Rigid {
            r: rt,
            t: -(rt * self.t),
        }
    }

    /// The left increment `exp(ω, v) ∘ self`: a turn by `ω` (radians, a rotation vector) about
    /// the frame's origin, then a shift by `v`.
    pub(crate) fn nudged(&self, w: DVec3, v: DVec3) -> Rigid {
        let angle = w.length();
        let dr = if angle > 0.0 {
            DMat3::from_axis_angle(w / angle, angle)
        } else {
            DMat3::IDENTITY
        };
        Rigid {
            r: orthonormal(dr * self.r),
            t: dr * self.t + v,
        }
    }

    /// Whether two poses are one answer of a search: yaws within 3° and positions within
    /// 15 cm (a hypothesis and its refinement, or two hypotheses of one pose, are nearer).
    pub(crate) fn same_answer(&self, other: &Rigid) -> bool {
        const YAW_DEG: f64 = 3.0;
        const PLACE: f64 = 0.15;
        let dyaw = (self.yaw() - other.yaw() + std::f64::consts::PI)
            .rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        dyaw.abs() < YAW_DEG.to_radians() && (self.t - other.t).length() < PLACE
    }

    /// The heading of the rotation's x axis about z, radians.
    pub(crate) fn yaw(&self) -> f64 {
        self.r.x_axis.y.atan2(self.r.x_axis.x)
    }

    /// The pose (`R = Rz(yaw)·Ry(pitch)·Rx(roll)`, degrees) this motion is.
    pub(crate) fn pose(&self) -> Pose {
        let m = self.r;
        // R's first column is (cy·cp, sy·cp, sp); its third row (sp, cp·sr, cp·cr).
        let pitch = m.x_axis.z.clamp(-1.0, 1.0).asin();
        let yaw = m.x_axis.y.atan2(m.x_axis.x);
        let roll = m.y_axis.z.atan2(m.z_axis.z);
        Pose {
            position: self.t.into(),
            yaw: yaw.to_degrees(),
            pitch: pitch.to_degrees(),
            roll: roll.to_degrees(),
        }
    }
}

/// The nearest rotation to `m` (re-orthonormalized columns), against drift over many nudges.
fn orthonormal(m: DMat3) -> DMat3 {
    let x = m.x_axis.normalize();
    let y = (m.y_axis - x * x.dot(m.y_axis)).normalize();
    DMat3::from_cols(x, y, x.cross(y))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_angles_round_trip() {
        let p = Pose {
            position: [1.0, -2.0, 0.5],
            yaw: 123.0,
            pitch: -2.5,
            roll: 1.75,
        };
        let q = Rigid::of_pose(&p).pose();
        for (a, b) in [(p.yaw, q.yaw), (p.pitch, q.pitch), (p.roll, q.roll)] {
            assert!((a - b).abs() < 1e-9, "{p:?} {q:?}");
        }
        let r = Rigid::of_pose(&p);
        let x = DVec3::new(0.3, 0.2, -0.1);
        let back = r.inverse().apply(r.apply(x));
        assert!((back - x).length() < 1e-12);
    }
}
