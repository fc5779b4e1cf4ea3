//! Analytic kinematics of a 3-DoF coxa–femur–tibia leg.
//!
//! In the leg frame (origin at the coxa joint, x out along the leg at zero coxa angle, z up):
//!
//! * the coxa turns about z by `q[0]` (positive counter-clockwise from above);
//! * the femur axis sits `coxa_length` out along the turned x axis; the femur pitches about
//!   the horizontal axis by `q[1]` (positive raises the foot), so at `q[1] = 0` it is horizontal;
//! * the tibia axis sits `femur_length` along the femur; at `q[2] = 0` the tibia is at a right
//!   angle to the femur, pointing down; positive `q[2]` swings the foot outward.
//!
//! Forward kinematics, with `r` the horizontal distance from the coxa axis:
//!
//! ```text
//! r = Lc + Lf·cos q1 + Lt·sin(q1 + q2)
//! z =      Lf·sin q1 − Lt·cos(q1 + q2)
//! x = r·cos q0,  y = r·sin q0
//! ```
//!
//! The inverse is closed-form (law of cosines in the femur–tibia plane), with the knee
//! "up" (the tibia's relative angle to the femur in (−π, 0)), the only branch the joint limits
//! of a hexapod leg admit in normal walking.

use crate::error::IkError;

/// Link lengths (m) and joint limits (rad) of one leg.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LegGeometry {
    /// Coxa axis → femur axis, m.
    pub coxa_length: f64,
    /// Femur axis → tibia axis, m.
    pub femur_length: f64,
    /// Tibia axis → foot tip, m.
    pub tibia_length: f64,
    /// `[lower, upper]` limits of coxa, femur, tibia, rad.
    pub limits: [[f64; 2]; 3],
}

/// Names of the joints in index order.
pub const JOINT_NAMES: [&str; 3] = ["coxa", "femur", "tibia"];

impl LegGeometry {
    /// Foot tip position in the leg frame (m) for joint angles `q` (rad). Limits are not checked.
    pub fn forward(&self, q: [f64; 3]) -> [f64; 3] {
        let r = self.coxa_length
            + self.femur_length * q[1].cos()
            + self.tibia_length * (q[1] + q[2]).sin();
        let z = self.femur_length * q[1].sin() - self.tibia_length * (q[1] + q[2]).cos();
        [r * q[0].cos(), r * q[0].sin(), z]
    }

    /// Joint angles (rad) that put the foot tip at `foot_in_leg` (m), within the joint limits.
    pub fn inverse(&self, foot_in_leg: [f64; 3]) -> Result<[f64; 3], IkError> {
        let q = self.inverse_unchecked(foot_in_leg)?;
        for (j, (angle, lim)) in q.iter().zip(self.limits.iter()).enumerate() {
            if *angle < lim[0] || *angle > lim[1] {
                return Err(IkError::JointLimit {
                    joint: JOINT_NAMES[j],
                    angle_rad: *angle,
                    lower_rad: lim[0],
                    upper_rad: lim[1],
                });
            }
        }
        Ok(q)
    }

    /// As [`LegGeometry::inverse`] but without the joint-limit check.
    pub fn inverse_unchecked(&self, foot_in_leg: [f64; 3]) -> Result<[f64; 3], IkError> {
        let [x, y, z] = foot_in_leg;
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            return Err(IkError::NotFinite);
        }
        let horizontal = x.hypot(y);
        if horizontal < 1e-9 {
            return Err(IkError::Singular {
                horizontal_m: horizontal,
            });
        }
        let q0 = y.atan2(x);
        let rp = horizontal - self.coxa_length;
        let d2 = rp * rp + z * z;
        let d = d2.sqrt();
        let (lf, lt) = (self.femur_length, self.tibia_length);
        let max = lf + lt;
        let min = (lf - lt).abs();
        if d > max || d < min {
            return Err(IkError::OutOfReach {
                distance_m: d,
                min_m: min,
                max_m: max,
            });
        }
        // Relative tibia direction angle b = q2 − π/2, in [−π, 0] (knee up).
        let cos_b = ((d2 - lf * lf - lt * lt) / (2.0 * lf * lt)).clamp(-1.0, 1.0);
        let b = -cos_b.acos();
        let q1 = z.atan2(rp) - (lt * b.sin()).atan2(lf + lt * b.cos());
        let q2 = b + core::f64::consts::FRAC_PI_2;
        Ok([q0, wrap_pi(q1), q2])
    }
}

/// `a` wrapped into (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let two_pi = core::f64::consts::TAU;
    let mut w = a % two_pi;
    if w > core::f64::consts::PI {
        w -= two_pi;
    } else if w <= -core::f64::consts::PI {
        w += two_pi;
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    fn phantomx() -> LegGeometry {
        LegGeometry {
            coxa_length: 0.052,
            femur_length: 0.066,
            tibia_length: 0.133,
            limits: [[-1.5, 1.5], [-1.7, 1.7], [-2.2, 2.2]],
        }
    }

    #[test]
    fn zero_pose_is_femur_horizontal_tibia_down() {
        let p = phantomx().forward([0.0; 3]);
        assert!((p[0] - 0.118).abs() < 1e-12 && p[1].abs() < 1e-12 && (p[2] + 0.133).abs() < 1e-12);
        let q = phantomx().inverse(p).unwrap();
        for a in q {
            assert!(a.abs() < 1e-9, "{q:?}");
        }
    }
}
