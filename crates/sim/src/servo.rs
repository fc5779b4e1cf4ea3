//! AX-12A servo model (ours, from the maker's figures) and its electrical draw.
//!
//! # Position control
//! The AX-12A is a P-type position controller with a *compliance margin* and *slope*: with the
//! position error E = goal − present in position units (1024 over 300°),
//!
//! * |E| ≤ margin: no drive (duty 0);
//! * otherwise the PWM duty ramps from the *punch* p (minimum drive) at |E| = margin to full
//!   drive at |E| = margin + slope: `d = sign(E)·min(1, p + (1 − p)(|E| − margin)/slope)`.
//!
//! With the default registers (margin 1, slope 32, punch 32/1023) the small-error stiffness is
//! τ_stall(1 − p)/(slope · 5.11 mrad) ≈ 8.9 N·m/rad (the MuJoCo reference uses kp = 8).
//!
//! # Motor and gears
//! A DC motor behind a 254:1 gear: the output torque is `τ = τ_stall · d − b·ω`, where
//! `b = τ_stall / ω₀` (ω₀ the no-load speed) is the back-EMF slope of the torque–speed curve;
//! so |τ| ≤ τ_stall = 1.5 N·m at stall and τ = 0 at ω₀ under full drive. The gear train adds
//! Coulomb friction at the output and the rotor's reflected inertia (armature, ≈ 0.003
//! kg·m² at the output). In the simulator the explicit part `τ_stall · d` is applied as a
//! joint torque; the back-EMF slope, the armature and the gear friction are handed to the
//! multibody solver, which treats all three implicitly (stable at millisecond steps on links
//! of a few 1e-5 kg·m²).
//!
//! # Present load
//! The AX-12A's Present Load register is a fraction of the maximum torque: 10 bits of
//! magnitude (0–1023 = 0–100 %) and bit 10 for the direction (set for clockwise, i.e.
//! negative in our convention). [`ServoModel::present_load_register`] encodes a signed
//! fraction that way; the simulator fills it with the output torque over the stall torque by
//! default (what the paper reads it as), or with the PWM drive `d`, which
//! the real register follows more closely (see `hexapod::LoadReading`).
//!
//! # Electrical model
//! Motor current `i_m = i_stall · (d − ω/ω₀)` (torque constant τ_stall / i_stall). An ideal
//! PWM H-bridge draws `d · i_m` from the supply while driving (power conservation,
//! V·I_supply = d·V·i_m) and nothing while the motor is back-driven (the bridge recirculates).
//! Each servo also draws its quiescent current (≈ 50 mA). The bus current is the sum.

use terrastride_gait::robot::ServoDescription;
use terrastride_units::ax12;

/// The AX-12A model parameters, SI, derived from a [`ServoDescription`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoModel {
    /// Stall torque, N·m.
    pub stall_torque: f64,
    /// Stall current, A.
    pub stall_current: f64,
    /// No-load speed, rad/s.
    pub no_load_speed: f64,
    /// Radians per position unit.
    pub rad_per_unit: f64,
    /// Number of position units.
    pub position_units: u32,
    /// Compliance margin, units.
    pub margin_units: f64,
    /// Compliance slope, units.
    pub slope_units: f64,
    /// Punch, fraction of full drive.
    pub punch: f64,
    /// Quiescent current, A.
    pub idle_current: f64,
    /// Reflected rotor inertia at the output, kg·m².
    pub armature: f64,
    /// Coulomb gear friction at the output, N·m.
    pub gear_friction: f64,
}

impl ServoModel {
    /// From a description and a gear-friction torque (N·m).
    pub fn new(s: &ServoDescription, gear_friction: f64) -> Self {
        ServoModel {
            stall_torque: s.stall_torque,
            stall_current: s.stall_current,
            no_load_speed: s.no_load_speed,
            rad_per_unit: s.rad_per_unit(),
            position_units: s.position_units,
            margin_units: f64::from(s.compliance_margin),
            slope_units: f64::from(s.compliance_slope.max(1)),
            punch: f64::from(s.punch) / f64::from(ax12::RAW_MAX),
            idle_current: s.idle_current,
            armature: s.rotor_inertia_at_output,
            gear_friction,
        }
    }

    /// Back-EMF slope of the torque–speed curve, N·m·s/rad.
    pub fn back_emf_damping(&self) -> f64 {
        self.stall_torque / self.no_load_speed
    }

    /// Goal angle (rad, 0 at the centre of the range) → goal register value (units).
    pub fn angle_to_units(&self, angle_rad: f64) -> u16 {
        let centre = f64::from(self.position_units) / 2.0;
        let u = (angle_rad / self.rad_per_unit + centre).round();
        let max = f64::from(self.position_units.saturating_sub(1));
        if u.is_nan() {
            centre as u16
        } else {
            u.clamp(0.0, max) as u16
        }
    }

    /// Position register value (units) → angle, rad.
    pub fn units_to_angle(&self, units: u16) -> f64 {
        (f64::from(units) - f64::from(self.position_units) / 2.0) * self.rad_per_unit
    }

    /// PWM duty in [−1, 1] for a goal register value and the true output angle (rad).
    pub fn duty(&self, goal_units: u16, angle_rad: f64) -> f64 {
        let centre = f64::from(self.position_units) / 2.0;
        let present_units = angle_rad / self.rad_per_unit + centre;
        let e = f64::from(goal_units) - present_units;
        let mag = e.abs();
        if mag.is_nan() || mag <= self.margin_units {
            return 0.0;
        }
        let d = (self.punch + (1.0 - self.punch) * (mag - self.margin_units) / self.slope_units)
            .min(1.0);
        d.copysign(e)
    }

    /// Output torque for duty `d` at output speed `omega` (rad/s), N·m (gear friction excluded).
    pub fn torque(&self, duty: f64, omega: f64) -> f64 {
        self.stall_torque * duty - self.back_emf_damping() * omega
    }

    /// Supply current of one servo, A.
    pub fn supply_current(&self, duty: f64, omega: f64) -> f64 {
        let i_motor = self.stall_current * (duty - omega / self.no_load_speed);
        self.idle_current + (duty * i_motor).max(0.0)
    }

    /// Present Load register value for a signed fraction of the maximum torque (or drive):
    /// 10-bit magnitude, bit 10 = clockwise.
    pub fn present_load_register(&self, fraction: f64) -> u16 {
        let full = f64::from(ax12::RAW_MAX);
        let mag = (fraction.abs() * full).round().clamp(0.0, full) as u16;
        if fraction < 0.0 && mag > 0 {
            mag | ax12::DIRECTION_BIT
        } else {
            mag
        }
    }

    /// Present Load register → signed load, N·m (bits 0–9 the magnitude, 1023 = the stall
    /// torque; bit 10 set for negative).
    pub fn load_register_to_nm(&self, reg: u16) -> f64 {
        let mag = f64::from(reg & ax12::RAW_MAX) / f64::from(ax12::RAW_MAX) * self.stall_torque;
        if reg & ax12::DIRECTION_BIT != 0 {
            -mag
        } else {
            mag
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use terrastride_gait::robot::RobotDescription;

    fn servo() -> ServoModel {
        ServoModel::new(&RobotDescription::phantomx().servo, 0.02)
    }

    #[test]
    fn compliance_margin_slope_and_saturation() {
        let s = servo();
        let g = s.angle_to_units(0.0);
        assert_eq!(g, 512);
        assert_eq!(s.duty(g, 0.0), 0.0);
        // Just inside the margin: nothing.
        assert_eq!(s.duty(g, -0.9 * s.rad_per_unit), 0.0);
        // Past margin + slope: full drive, sign of the error.
        assert_eq!(s.duty(g, -40.0 * s.rad_per_unit), 1.0);
        assert_eq!(s.duty(g, 40.0 * s.rad_per_unit), -1.0);
        let mid = s.duty(g, -17.0 * s.rad_per_unit);
        assert!(mid > 0.4 && mid < 0.6, "{mid}");
        // Torque–speed: zero at no-load speed under full drive.
        assert!(s.torque(1.0, s.no_load_speed).abs() < 1e-12);
        assert!((s.torque(1.0, 0.0) - 1.5).abs() < 1e-12);
    }

    #[test]
    fn present_load_register_round_trip() {
        let s = servo();
        for d in [-1.0, -0.5, -0.001, 0.0, 0.25, 1.0] {
            let r = s.present_load_register(d);
            assert!(r <= 0x7FF);
            let nm = s.load_register_to_nm(r);
            assert!((nm - 1.5 * d).abs() <= 1.5 / 1023.0, "{d} {r} {nm}");
        }
        assert_eq!(s.present_load_register(-1.0), 0x7FF);
    }

    #[test]
    fn current_idle_and_stall() {
        let s = servo();
        assert!((s.supply_current(0.0, 0.0) - 0.05).abs() < 1e-12);
        assert!((s.supply_current(1.0, 0.0) - 1.55).abs() < 1e-12);
        // Back-driven: no draw beyond idle.
        assert!((s.supply_current(0.1, 3.0) - 0.05).abs() < 1e-12);
    }
}
