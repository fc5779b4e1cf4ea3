//! The `Plant` trait: what the controller talks to, whether simulator, servo bus or log replay.
//!
//! The controller sends joint goal positions stamped with its clock and receives telemetry:
//! the servo readings the bus delivers (sparse, lossy, [`ServoSample`]), the bus current if a
//! sensor is fitted, and ground truth where there is any (a simulator, a total station). The
//! control loop ([`drive`]) is written once against this trait.

use std::ops::ControlFlow;

use serde::{Deserialize, Serialize};
use terrastride_core::telemetry::ServoSample;

use crate::cpg::TripodCpg;
use crate::error::GaitError;

/// Joint goal positions for every leg, stamped with the controller time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointGoals {
    /// Controller time the goals were computed for, s.
    pub time_s: f64,
    /// Goal angles per leg, `[coxa, femur, tibia]`, rad.
    pub positions_rad: Vec<[f64; 3]>,
}

/// One bus-current reading.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurrentSample {
    /// Time, s.
    pub time_s: f64,
    /// Total current drawn by the servo bus, A.
    pub bus_current_a: f64,
}

/// Ground truth of one foot.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct FootTruth {
    /// Foot tip in the world frame, m.
    pub position_in_world_m: [f64; 3],
    /// Whether the foot touches the ground.
    pub in_contact: bool,
    /// Normal contact force, N.
    pub normal_force_n: f64,
    /// Tangential speed of the foot over the ground while in contact, m/s.
    pub slip_speed_mps: f64,
    /// Cumulative slip distance while in contact since the start, m.
    pub slip_distance_m: f64,
    /// Depth of the foot tip below the undisturbed surface, m (0 when above it).
    pub sinkage_m: f64,
}

/// Ground truth of the whole robot at one instant (a simulator's or a total station's).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthSample {
    /// Time, s.
    pub time_s: f64,
    /// Body origin in the world frame, m.
    pub body_position_in_world_m: [f64; 3],
    /// World-from-body rotation as a unit quaternion `[w, x, y, z]`.
    pub world_from_body_quat: [f64; 4],
    /// Body yaw (heading) about world z, rad.
    pub body_yaw_rad: f64,
    /// Body linear velocity in the world frame, m/s.
    pub body_velocity_in_world_mps: [f64; 3],
    /// Body angular velocity in the world frame, rad/s.
    pub body_angular_velocity_in_world_radps: [f64; 3],
    /// Per foot, in leg order.
    pub feet: Vec<FootTruth>,
    /// True bus current, A.
    pub bus_current_a: f64,
}

/// Everything a plant delivered over an interval.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    /// Servo readings, in arrival order.
    pub servo: Vec<ServoSample>,
    /// Bus current readings.
    pub bus_current: Vec<CurrentSample>,
    /// Ground truth, when the plant has any.
    pub ground_truth: Vec<GroundTruthSample>,
}

impl Telemetry {
    /// Remove all readings, keeping the allocations.
    pub fn clear(&mut self) {
        self.servo.clear();
        self.bus_current.clear();
        self.ground_truth.clear();
    }
}

/// A robot, real or simulated or replayed, that takes joint goals and returns telemetry.
pub trait Plant {
    /// The plant's error type.
    type Error: std::error::Error + Send + Sync + 'static;

    /// The plant's clock, s.
    fn time_s(&self) -> f64;

    /// Send goal positions. A plant may drop them (a real bus sometimes does).
    fn send_goals(&mut self, goals: &JointGoals) -> Result<(), Self::Error>;

    /// Run (or wait, or replay) until the plant clock reaches `until_s`, appending what
    /// arrived to `telemetry`.
    fn receive(&mut self, until_s: f64, telemetry: &mut Telemetry) -> Result<(), Self::Error>;
}

/// Why [`drive`] stopped.
#[derive(Debug, thiserror::Error)]
pub enum DriveError<E: std::error::Error + 'static> {
    /// The gait generator failed.
    #[error(transparent)]
    Gait(#[from] GaitError),
    /// The plant failed.
    #[error("plant: {0}")]
    Plant(#[source] E),
}

/// The control loop: every `control_period_s`, advance the CPG, send its goals, and receive
/// telemetry until the next tick; `on_tick` sees the CPG and what arrived (and may change the
/// gait parameters through the CPG). Runs for `duration_s` of plant time.
pub fn drive<P: Plant>(
    plant: &mut P,
    cpg: &mut TripodCpg,
    control_period_s: f64,
    duration_s: f64,
    mut on_tick: impl FnMut(&mut TripodCpg, &Telemetry),
) -> Result<(), DriveError<P::Error>> {
    drive_until(plant, cpg, control_period_s, duration_s, |cpg, _, t| {
        on_tick(cpg, t);
        ControlFlow::Continue(())
    })
    .map(|_| ())
}

/// [`drive`], stopped early when `on_tick(cpg, now_s, telemetry)` breaks; `now_s` is the
/// plant time at the end of the tick. Returns the ticks run.
pub fn drive_until<P: Plant>(
    plant: &mut P,
    cpg: &mut TripodCpg,
    control_period_s: f64,
    max_duration_s: f64,
    mut on_tick: impl FnMut(&mut TripodCpg, f64, &Telemetry) -> ControlFlow<()>,
) -> Result<u64, DriveError<P::Error>> {
    let mut telemetry = Telemetry::default();
    let start = plant.time_s();
    let period = if control_period_s.is_finite() && control_period_s > 0.0 {
        control_period_s
    } else {
        0.01
    };
    let ticks = (max_duration_s.max(0.0) / period).round() as u64;
    for k in 0..ticks {
        let now = start + k as f64 * period;
        let goals = JointGoals {
            time_s: now,
            positions_rad: cpg.joint_goals()?,
        };
        plant.send_goals(&goals).map_err(DriveError::Plant)?;
        telemetry.clear();
        let end = start + (k + 1) as f64 * period;
        plant
            .receive(end, &mut telemetry)
            .map_err(DriveError::Plant)?;
        cpg.advance(period);
        if on_tick(cpg, end, &telemetry).is_break() {
            return Ok(k + 1);
        }
    }
    Ok(ticks)
}
