//! Central pattern generator for the alternating tripod gait.
//!
//! # Phase and sections
//! The CPG integrates one phase variable, the *reference phase* φ ∈ [0, 1) cycles, at the
//! step frequency f: φ̇ = f. The reference leg is leg 0 (front-left); leg i has the phase
//! ψᵢ = φ + ½·groupᵢ (mod 1), group 0 or 1 from the robot description. Each leg's cycle has
//! the sections of the paper (§3.1): lift ψ ∈ [0, ¼), lower [¼, ½), support [½, 1).
//! A cycle of the reference leg starts at the support→lift transition, where its coxa turns
//! from the backward to the forward sweep. [`TripodCpg::phase`] returns φ and the cycle count
//! exactly, so the characteristic binner need not recover them from the goal wave.
//!
//! # Foot trajectory (body frame)
//! Each foot moves in the vertical plane through its neutral point, along body x, by an
//! offset u (m) and a height h (m) above the neutral (support) height:
//!
//! * swing (lift + lower, s = ψ/½ ∈ [0, 1)): u = u₀ + (a − u₀)·(1 − cos πs)/2 and
//!   h = L_H·sin πs — the foot rises during lift, peaks at the lift/lower boundary and comes
//!   down during lower;
//! * support (s = (ψ − ½)/½): u = u₀ + (−a − u₀)·s, h = 0 — a constant backward sweep, so the
//!   body advances at constant speed.
//!
//! a = S_L/4 is the half-sweep: a tripod with duty factor ½ advances twice the foot sweep
//! (2a) per cycle, S_L = 4a. u₀ is the offset at which the section began.
//!
//! # Changing parameters without a jump
//! [`TripodCpg::set_params`] may be called at any time. The frequency acts at once (φ stays
//! continuous, only its rate changes). L_H and S_L are latched per leg at the start of each
//! of its *cycles* (the start of lift, ψ = 0) and hold for the whole cycle, and every section
//! starts from the offset where the previous one ended, so the foot targets — and hence the
//! joint goals — are continuous whatever the calls.
//!
//! Latching per leg cycle is what lets an adapter attribute a cycle's characteristics to one
//! set of parameters: parameters set before reference phase `k − ½` govern every leg's cycle
//! `k` (a leg at offset ½ starts its cycle `k` at φ = k − ½; see
//! [`TripodCpg::first_cycle_governed_by_new_params`]).

use serde::{Deserialize, Serialize};
use terrastride_core::dual_ekf::{ConfigError, DualEkfConfig, Objective};

use crate::error::{GaitError, IkError};
use crate::kinematics::{LegGeometry, wrap_pi};
use crate::robot::RobotDescription;

/// Gait parameters, SI: leg height L_H (m), stride length S_L (m), step frequency (Hz).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GaitParams {
    /// Leg height L_H: peak foot lift above the support height, m.
    pub leg_height_m: f64,
    /// Stride length S_L: body advance per cycle without slip, m.
    pub stride_m: f64,
    /// Step frequency: gait cycles per second, Hz.
    pub frequency_hz: f64,
}

/// Bounds of the gait parameters (inclusive), SI.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GaitBounds {
    /// L_H bounds, m.
    pub leg_height_m: [f64; 2],
    /// S_L bounds, m.
    pub stride_m: [f64; 2],
    /// Frequency bounds, Hz.
    pub frequency_hz: [f64; 2],
}

impl GaitBounds {
    /// The paper's bounds (§4.3): L_H 20–50 mm, S_L 20–500 mm, and frequency 0.1–2 Hz (the
    /// paper walks at a fixed frequency).
    pub const PAPER: GaitBounds = GaitBounds {
        leg_height_m: [0.020, 0.050],
        stride_m: [0.020, 0.500],
        frequency_hz: [0.1, 2.0],
    };

    /// The paper's bounds with S_L capped at the largest stride `robot`'s leg workspace
    /// allows at the highest leg height (195.5 mm for the PhantomX, where the paper's robot
    /// reached 500 mm).
    pub fn for_robot(robot: &RobotDescription) -> Self {
        let paper = GaitBounds::PAPER;
        let lower = paper.stride_m[0];
        let max = max_stride(robot, paper.leg_height_m[1]).max(lower);
        GaitBounds {
            stride_m: [lower, max.min(paper.stride_m[1])],
            ..paper
        }
    }

    /// The Dual EKF configuration that adapts L_H and S_L (mm) inside these bounds for
    /// `objective`: the core's defaults with the excitation of short trials
    /// ([`DualEkfConfig::with_fast_settling`]: a dither of 10 % of the range decaying by 0.93
    /// per cycle to 3 %, reflected at a bound), since a trial is judged on how soon its gait
    /// settles within at most 45 cycles. With the core's default schedule (20 % decaying by
    /// 0.97 per cycle to a 5 % floor, centred at the bounds) one `reproduce` trial of 20
    /// missed convergence within 45 cycles (grass, seed 1) and one took 43 s (concrete,
    /// seed 3), over the paper's slowest 42.9 s.
    pub fn dual_ekf_config(&self, objective: Objective) -> Result<DualEkfConfig, ConfigError> {
        Ok(DualEkfConfig::new(
            vec![self.leg_height_m[0] * 1e3, self.stride_m[0] * 1e3],
            vec![self.leg_height_m[1] * 1e3, self.stride_m[1] * 1e3],
            objective,
        )?
        .with_fast_settling())
    }

    /// `Ok` when every parameter is finite and inside its bounds.
    pub fn check(&self, p: &GaitParams) -> Result<(), GaitError> {
        let check = |name, v: f64, b: [f64; 2], unit| {
            if v.is_finite() && v >= b[0] && v <= b[1] {
                Ok(())
            } else {
                Err(GaitError::OutOfBounds {
                    name,
                    value: v,
                    lower: b[0],
                    upper: b[1],
                    unit,
                })
            }
        };
        check("leg_height", p.leg_height_m, self.leg_height_m, "m")?;
        check("stride", p.stride_m, self.stride_m, "m")?;
        check("frequency", p.frequency_hz, self.frequency_hz, "Hz")
    }
}

/// A section of a leg's gait phase (paper §3.1): the core's definition, so the CPG's
/// sections and the binner's can never disagree.
pub use terrastride_core::phase::Section;

/// The reference phase of the gait: cycle index and phase within it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhaseState {
    /// Completed reference cycles since the CPG started.
    pub cycle: u64,
    /// Phase in the current cycle, degrees in [0, 360).
    pub phase_deg: f64,
}

#[derive(Clone, Copy, Debug)]
struct LegState {
    offset_cycles: f64,
    swing: bool,
    u_start: f64,
    a_target: f64,
    height: f64,
    /// S_L latched at the start of the leg's current cycle, m.
    cycle_stride_m: f64,
    u: f64,
    h: f64,
}

/// The alternating tripod CPG.
#[derive(Clone, Debug)]
pub struct TripodCpg {
    neutral_in_body: Vec<[f64; 3]>,
    geometry: LegGeometry,
    robot: RobotDescription,
    bounds: GaitBounds,
    params: GaitParams,
    phase: f64,
    cycle: u64,
    time_s: f64,
    legs: Vec<LegState>,
}

impl TripodCpg {
    /// A CPG standing in the neutral stance at phase 0, ready to walk with `params`.
    pub fn new(
        robot: &RobotDescription,
        params: GaitParams,
        bounds: GaitBounds,
    ) -> Result<Self, GaitError> {
        bounds.check(&params)?;
        let neutral_in_body = (0..robot.num_legs())
            .map(|i| robot.neutral_foot_in_body(i))
            .collect();
        let legs = robot
            .legs
            .iter()
            .map(|m| {
                let offset_cycles = 0.5 * f64::from(m.tripod_group);
                let psi = offset_cycles.rem_euclid(1.0);
                let swing = psi < 0.5;
                LegState {
                    offset_cycles,
                    swing,
                    u_start: 0.0,
                    a_target: 0.25 * params.stride_m,
                    height: params.leg_height_m,
                    cycle_stride_m: params.stride_m,
                    u: 0.0,
                    h: 0.0,
                }
            })
            .collect();
        let mut cpg = TripodCpg {
            neutral_in_body,
            geometry: robot.leg_geometry(),
            robot: robot.clone(),
            bounds,
            params,
            phase: 0.0,
            cycle: 0,
            time_s: 0.0,
            legs,
        };
        cpg.update_offsets();
        Ok(cpg)
    }

    /// Set new parameters; see the module docs for when each takes effect.
    pub fn set_params(&mut self, params: GaitParams) -> Result<(), GaitError> {
        self.bounds.check(&params)?;
        self.params = params;
        Ok(())
    }

    /// The first reference cycle whose every leg cycle walks parameters set now.
    ///
    /// Leg cycle `k` of a leg at offset `o` cycles starts at reference phase `k − o`
    /// (binner convention, `terrastride_core::binner`), and latches L_H and S_L there; so
    /// parameters set at total reference phase `φ` govern all legs from the first `k` with
    /// `k − o_max ≥ φ`. (The frequency acts at once, independent of this.)
    pub fn first_cycle_governed_by_new_params(&self) -> u64 {
        let o_max = self
            .legs
            .iter()
            .map(|l| l.offset_cycles.rem_euclid(1.0))
            .fold(0.0_f64, f64::max);
        let turns = self.cycle as f64 + self.phase;
        // Smallest integer k with k ≥ turns + o_max; a leg exactly at its start has latched.
        let k = (turns + o_max).floor() as u64;
        if (k as f64) < turns + o_max { k + 1 } else { k }
    }

    /// The parameters last set.
    pub fn params(&self) -> GaitParams {
        self.params
    }

    /// The bounds the parameters are checked against.
    pub fn bounds(&self) -> GaitBounds {
        self.bounds
    }

    /// Time since start, s (the sum of all `advance` steps).
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The reference (leg 0) phase and cycle, exact.
    pub fn phase(&self) -> PhaseState {
        PhaseState {
            cycle: self.cycle,
            phase_deg: self.phase * 360.0,
        }
    }

    /// Number of legs the CPG drives.
    pub fn num_legs(&self) -> usize {
        self.legs.len()
    }

    /// Reference phase in cycles, [0, 1).
    pub fn phase_cycles(&self) -> f64 {
        self.phase
    }

    /// Reference turns (cycles since the start, fraction included) at time `time_s`, for a
    /// CPG last advanced to plant time `now_s`:
    ///
    /// ```text
    /// turns(t) = turns(now) − f · (now − t)
    /// ```
    ///
    /// with `f` the frequency walked now. Exact for any `t` since the frequency last changed
    /// (it changes only through [`TripodCpg::set_params`], which the controller calls at
    /// most once a cycle), so telemetry that arrives late is phased by its own timestamp. This
    /// is the one place the phase of a timestamp is computed: every consumer of telemetry
    /// (the controller, recorders, figures) calls it.
    pub fn turns_at(&self, now_s: f64, time_s: f64) -> f64 {
        let turns_now = self.cycle as f64 + self.phase;
        turns_now - self.params.frequency_hz * (now_s - time_s)
    }

    /// Phase of leg `leg` in degrees, [0, 360).
    pub fn leg_phase_deg(&self, leg: usize) -> f64 {
        self.leg_psi(leg) * 360.0
    }

    /// Section leg `leg` is in.
    pub fn leg_section(&self, leg: usize) -> Section {
        // ψ is in cycles; a non-finite ψ (never produced by the CPG) counts as support.
        Section::of(self.leg_psi(leg) * 360.0).unwrap_or(Section::Support)
    }

    /// Phase offset of leg `leg` relative to the reference, in cycles (0 or ½ for a tripod).
    pub fn leg_offset_cycles(&self, leg: usize) -> f64 {
        self.legs.get(leg).map_or(0.0, |l| l.offset_cycles)
    }

    fn leg_psi(&self, leg: usize) -> f64 {
        (self.phase + self.leg_offset_cycles(leg)).rem_euclid(1.0)
    }

    /// Advance the gait by `dt_s` seconds (negative or non-finite steps are ignored).
    pub fn advance(&mut self, dt_s: f64) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        self.time_s += dt_s;
        // Sub-step so that no leg skips a section boundary (< 0.1 cycle per sub-step).
        let total = dt_s * self.params.frequency_hz;
        let n = (total / 0.1).ceil().max(1.0) as usize;
        let d = total / n as f64;
        for _ in 0..n {
            let mut next = self.phase + d;
            if next >= 1.0 {
                next -= 1.0;
                self.cycle += 1;
            }
            self.phase = next;
            self.update_offsets();
        }
    }

    fn update_offsets(&mut self) {
        let p = self.params;
        for i in 0..self.legs.len() {
            let psi = self.leg_psi(i);
            let leg = &mut self.legs[i];
            let swing = psi < 0.5;
            if swing != leg.swing {
                // Section boundary: start from where the previous section ends (its value at
                // the boundary, so the continuous-time trajectory is continuous). A new leg
                // cycle (entering swing) latches the parameters for the whole cycle.
                leg.u_start = if leg.swing {
                    leg.a_target
                } else {
                    -leg.a_target
                };
                leg.swing = swing;
                if swing {
                    leg.cycle_stride_m = p.stride_m;
                    leg.height = p.leg_height_m;
                }
                leg.a_target = 0.25 * leg.cycle_stride_m;
            }
            if swing {
                let s = psi / 0.5;
                let blend = 0.5 * (1.0 - (core::f64::consts::PI * s).cos());
                leg.u = leg.u_start + (leg.a_target - leg.u_start) * blend;
                leg.h = leg.height * (core::f64::consts::PI * s).sin();
            } else {
                let s = (psi - 0.5) / 0.5;
                leg.u = leg.u_start + (-leg.a_target - leg.u_start) * s;
                leg.h = 0.0;
            }
        }
    }

    /// Target foot positions in the body frame, m, one per leg.
    pub fn foot_targets_in_body(&self) -> Vec<[f64; 3]> {
        self.legs
            .iter()
            .zip(&self.neutral_in_body)
            .map(|(l, n)| [n[0] + l.u, n[1], n[2] + l.h])
            .collect()
    }

    /// Joint goals (rad) per leg `[coxa, femur, tibia]`, from the foot targets by IK.
    pub fn joint_goals(&self) -> Result<Vec<[f64; 3]>, GaitError> {
        self.foot_targets_in_body()
            .into_iter()
            .enumerate()
            .map(|(leg, p)| {
                self.geometry
                    .inverse(self.robot.body_to_leg(leg, p))
                    .map_err(|source| GaitError::Ik { leg, source })
            })
            .collect()
    }
}

/// Largest stride length S_L (m) the leg workspace allows at leg height `leg_height_m`.
///
/// For every leg the foot must reach the whole fore–aft support line through its neutral
/// point and the swing arc above it (height up to `leg_height_m`), within the joint limits,
/// with the coxa no more than `stance.max_coxa_excursion` from its neutral angle (so that
/// neighbouring legs, which sweep in antiphase, never cross). The half-sweep is found by
/// bisection; S_L = 4 × half-sweep (duty factor ½).
pub fn max_stride(robot: &RobotDescription, leg_height_m: f64) -> f64 {
    let geometry = robot.leg_geometry();
    let ok = |a: f64| -> bool {
        for leg in 0..robot.num_legs() {
            let n = robot.neutral_foot_in_body(leg);
            let q_neutral = match geometry.inverse(robot.body_to_leg(leg, n)) {
                Ok(q) => q,
                Err(_) => return false,
            };
            const N: usize = 24;
            for k in 0..=N {
                let s = k as f64 / N as f64;
                let u = -a + 2.0 * a * s;
                let h = leg_height_m * (core::f64::consts::PI * s).sin();
                for p in [[n[0] + u, n[1], n[2]], [n[0] + u, n[1], n[2] + h]] {
                    let q: Result<[f64; 3], IkError> = geometry.inverse(robot.body_to_leg(leg, p));
                    match q {
                        Ok(q) => {
                            if wrap_pi(q[0] - q_neutral[0]).abs() > robot.stance.max_coxa_excursion
                            {
                                return false;
                            }
                        }
                        Err(_) => return false,
                    }
                }
            }
        }
        true
    };
    let (mut lo, mut hi) = (0.0_f64, 0.5_f64);
    if !ok(lo) {
        return 0.0;
    }
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if ok(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    4.0 * lo
}
