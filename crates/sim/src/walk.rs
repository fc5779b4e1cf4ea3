//! A fixed-gait walk on the simulator, with what the paper measures: distance, speed, bus
//! current, cost of transport, and the terrain characteristics of every gait cycle.
//!
//! # Characteristics per cycle (DESIGN.md §3.2)
//! Each servo sample gets its gait phase from its own timestamp, from the CPG's exact phase
//! (φ advances at the step frequency between control ticks): leg phase ψ = φ + offset. Per
//! leg and cycle of that leg (ψ from 0 to 1):
//!
//! * resistance = mean |coxa load| over lift + lower (ψ < ½);
//! * slippage = 1 / mean |coxa load| over support (ψ ≥ ½);
//! * sinkage = mean |femur load| over lower + support (ψ ≥ ¼).
//!
//! The binning, the values and their 95 % intervals are the core's
//! [`terrastride_core::binner::PhaseBinner`] (fed with the CPG's exact phase), so a walk
//! reports exactly what the controller would compute. The first cycle (starting from the
//! standing pose) and the last, incomplete one are not reported.

use serde::Serialize;
use terrastride_core::binner::{BinnerConfig, BinnerError, CycleCharacteristics, PhaseBinner};
use terrastride_core::characteristics::Characteristic;
use terrastride_core::phase::GaitPhase;
use terrastride_gait::cpg::{GaitBounds, GaitParams, TripodCpg};
use terrastride_gait::error::GaitError;
use terrastride_gait::plant::{DriveError, JointGoals, Plant, Telemetry, drive};
use terrastride_gait::robot::RobotDescription;

use crate::error::SimError;
use crate::hexapod::{Hexapod, SimConfig};
use crate::terrain::Terrain;

/// What to walk.
#[derive(Clone, Debug)]
pub struct WalkSpec {
    /// The robot.
    pub robot: RobotDescription,
    /// The ground.
    pub terrain: Terrain,
    /// Gait parameters (SI).
    pub params: GaitParams,
    /// Walking time after settling, s.
    pub duration_s: f64,
    /// Standing time before walking (not measured), s.
    pub settle_s: f64,
    /// Controller period: goals are sent this often, s.
    pub control_period_s: f64,
    /// Simulator settings (seed, step, telemetry...).
    pub sim: SimConfig,
}

impl WalkSpec {
    /// A walk on `terrain` with the PhantomX, default simulator, 0.5 s settling, 100 Hz control.
    pub fn new(terrain: Terrain, params: GaitParams, duration_s: f64, seed: u64) -> Self {
        WalkSpec {
            robot: RobotDescription::phantomx(),
            terrain,
            params,
            duration_s,
            settle_s: 0.5,
            control_period_s: 0.01,
            sim: SimConfig {
                seed,
                ..SimConfig::default()
            },
        }
    }
}

/// Why a walk failed.
#[derive(Debug, thiserror::Error)]
pub enum WalkError {
    /// Gait parameters or IK.
    #[error(transparent)]
    Gait(#[from] GaitError),
    /// The simulator.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// Duration not usable.
    #[error("walk duration {0} s must be finite and > 0")]
    Duration(f64),
    /// The binner refused its configuration.
    #[error(transparent)]
    Binner(#[from] BinnerError),
}

impl From<DriveError<SimError>> for WalkError {
    fn from(e: DriveError<SimError>) -> Self {
        match e {
            DriveError::Gait(g) => WalkError::Gait(g),
            DriveError::Plant(s) => WalkError::Sim(s),
        }
    }
}

/// Means over the reported cycles (those with a value).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct CharacteristicMeans {
    /// Mean slippage, 1/(N·m).
    pub slippage: Option<f64>,
    /// Mean sinkage, N·m.
    pub sinkage: Option<f64>,
    /// Mean resistance, N·m.
    pub resistance: Option<f64>,
}

/// Ground-truth summary of the feet.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FootTruthSummary {
    /// Mean tangential speed of feet in contact, m/s.
    pub mean_slip_speed_mps: f64,
    /// Mean sinkage below the undisturbed surface of feet in contact, m.
    pub mean_sinkage_m: f64,
    /// Fraction of foot-samples in contact.
    pub contact_fraction: f64,
}

/// Everything a walk measured.
#[derive(Clone, Debug, Serialize)]
pub struct WalkReport {
    /// Terrain name.
    pub terrain: String,
    /// Leg height, m.
    pub leg_height_m: f64,
    /// Stride length, m.
    pub stride_m: f64,
    /// Step frequency, Hz.
    pub frequency_hz: f64,
    /// Walking time, s.
    pub duration_s: f64,
    /// Seed.
    pub seed: u64,
    /// Displacement along the initial heading, m.
    pub distance_m: f64,
    /// Sideways displacement, m.
    pub lateral_m: f64,
    /// Distance without slip: S_L × cycles walked, m.
    pub no_slip_distance_m: f64,
    /// Mean forward speed, m/s.
    pub speed_mps: f64,
    /// Heading change, degrees.
    pub heading_drift_deg: f64,
    /// Body never tipped past 60° and never touched down.
    pub upright: bool,
    /// Smallest z-component of the body's up axis.
    pub min_up_z: f64,
    /// Mean bus current (true), A.
    pub mean_bus_current_a: f64,
    /// Cost of transport V·I/(m·g·v), dimensionless (infinite when not moving).
    pub cost_of_transport: f64,
    /// Mean |output torque| of one joint, per role (coxa, femur, tibia), averaged over legs, N·m.
    pub mean_abs_torque_nm: [f64; 3],
    /// Per-cycle characteristics (robot and per leg, with 95 % intervals and sample counts).
    pub cycles: Vec<CycleCharacteristics>,
    /// Their means.
    pub means: CharacteristicMeans,
    /// Feet, from ground truth.
    pub feet: FootTruthSummary,
    /// Delivered servo samples per servo per second, Hz.
    pub telemetry_rate_hz: f64,
    /// Fraction of polls that never arrived.
    pub drop_fraction: f64,
    /// Physics steps.
    pub steps: u64,
    /// Wall-clock time, s.
    pub wall_s: f64,
    /// Simulated / wall-clock time.
    pub real_time_factor: f64,
}

/// Walk `spec`, calling `progress(fraction)` now and then.
pub fn run(spec: &WalkSpec, progress: impl FnMut(f64)) -> Result<WalkReport, WalkError> {
    run_recorded(spec, progress, |_, _| {})
}

/// What one control tick of a walk sent and received, for recorders (CSV, MCAP).
#[derive(Clone, Copy, Debug)]
pub struct TickRecord<'a> {
    /// Plant time of the tick, s: the goals below are sent now, the telemetry arrived since
    /// the previous tick.
    pub time_s: f64,
    /// Goal angles sent at `time_s`, per leg `[coxa, femur, tibia]`, rad.
    pub goals_rad: &'a [[f64; 3]],
    /// The CPG that computed them (its phase and gait).
    pub cpg: &'a TripodCpg,
}

/// [`run`], also handing every control tick's goals and telemetry to `record` (the telemetry
/// first, then the goals sent at the end of the tick, so that timestamps never go back).
pub fn run_recorded(
    spec: &WalkSpec,
    mut progress: impl FnMut(f64),
    mut record: impl FnMut(&Telemetry, &TickRecord<'_>),
) -> Result<WalkReport, WalkError> {
    if !(spec.duration_s.is_finite() && spec.duration_s > 0.0) {
        return Err(WalkError::Duration(spec.duration_s));
    }
    let wall0 = std::time::Instant::now();
    let robot = &spec.robot;
    let mut sim = Hexapod::new(robot, spec.terrain.clone(), spec.sim)?;
    let bounds = GaitBounds::for_robot(robot);
    let mut cpg = TripodCpg::new(robot, spec.params, bounds)?;
    let legs = robot.num_legs();
    let offsets_deg: Vec<f64> = (0..legs)
        .map(|l| 360.0 * cpg.leg_offset_cycles(l))
        .collect();
    let mut binner = PhaseBinner::new(BinnerConfig::new(offsets_deg))?;
    let mut closed: Vec<CycleCharacteristics> = Vec::new();
    // A cycle is closed once the phase is this far past its end (covers the telemetry latency).
    let close_margin_turns = 0.1;

    // Stand still, feet at the start of the gait, to settle on the ground.
    let mut telemetry = Telemetry::default();
    sim.send_goals(&JointGoals {
        time_s: 0.0,
        positions_rad: cpg.joint_goals()?,
    })?;
    sim.receive(spec.settle_s.max(0.0), &mut telemetry)?;
    let p0 = sim.body_position_in_world();
    let yaw0 = sim.body_yaw();
    let counters0 = sim.telemetry_counters();
    sim.reset_stats();
    let t0 = sim.time_s();

    let mut truth_n = 0u64;
    let mut contact_n = 0u64;
    let (mut slip_sum, mut sink_sum) = (0.0, 0.0);
    let total_ticks = (spec.duration_s / spec.control_period_s).round().max(1.0);
    let mut ticks = 0.0;
    let f = spec.params.frequency_hz;
    let mut on_tick = |cpg: &mut TripodCpg, t: &Telemetry| {
        ticks += 1.0;
        let now = t0 + cpg.time_s();
        let turns_now = cpg.phase().cycle as f64 + cpg.phase_cycles();
        if let Ok(goals_rad) = cpg.joint_goals() {
            record(
                t,
                &TickRecord {
                    time_s: now,
                    goals_rad: &goals_rad,
                    cpg,
                },
            );
        }
        for s in &t.servo {
            // Rejections are counted by the binner; none of them stops the walk.
            let _ = binner.push(s, GaitPhase::from_turns(turns_now - f * (now - s.time_s)));
        }
        let done = (turns_now - close_margin_turns).floor() as i64 - 1;
        if done >= 0 {
            closed.extend(binner.close_through(done));
        }
        for g in &t.ground_truth {
            for foot in &g.feet {
                truth_n += 1;
                if foot.in_contact {
                    contact_n += 1;
                    slip_sum += foot.slip_speed_mps;
                    sink_sum += foot.sinkage_m;
                }
            }
        }
        if (ticks as u64) % 50 == 0 {
            progress(ticks / total_ticks);
        }
    };
    drive(
        &mut sim,
        &mut cpg,
        spec.control_period_s,
        spec.duration_s,
        &mut on_tick,
    )?;
    progress(1.0);

    let p1 = sim.body_position_in_world();
    let (c, s) = (yaw0.cos(), yaw0.sin());
    let d = [p1[0] - p0[0], p1[1] - p0[1]];
    let distance_m = c * d[0] + s * d[1];
    let lateral_m = -s * d[0] + c * d[1];
    let mut heading = sim.body_yaw() - yaw0;
    heading = (heading + core::f64::consts::PI).rem_euclid(core::f64::consts::TAU)
        - core::f64::consts::PI;
    let stats = sim.stats();
    let walked_s = (sim.time_s() - t0).max(1e-9);
    let speed = distance_m / walked_s;
    let mean_i = stats.charge_as / stats.duration_s.max(1e-9);
    let cot = if speed > 1e-6 {
        robot.servo.supply_voltage * mean_i / (robot.total_mass() * 9.81 * speed)
    } else {
        f64::INFINITY
    };
    let cycles_walked = f * walked_s;
    // Reference cycle k ends at turn k + 1: the last one complete is floor(turns) − 1.
    let last_full = cycles_walked.floor() as i64 - 1;
    if last_full >= 0 {
        closed.extend(binner.close_through(last_full));
    }
    let cycles: Vec<CycleCharacteristics> = closed
        .into_iter()
        .filter(|c| c.cycle >= 1 && c.cycle <= last_full)
        .collect();
    let mean_of = |c: Characteristic| {
        let v: Vec<f64> = cycles
            .iter()
            .filter_map(|k| k.robot.get(c).map(|e| e.value))
            .collect();
        if v.is_empty() {
            None
        } else {
            Some(v.iter().sum::<f64>() / v.len() as f64)
        }
    };
    let means = CharacteristicMeans {
        slippage: mean_of(Characteristic::Slippage),
        sinkage: mean_of(Characteristic::Sinkage),
        resistance: mean_of(Characteristic::Resistance),
    };
    let counters = sim.telemetry_counters();
    let polled = counters.polled - counters0.polled;
    let lost = (counters.dropped - counters0.dropped) + (counters.in_gap - counters0.in_gap);
    let delivered = polled.saturating_sub(lost);
    let wall_s = wall0.elapsed().as_secs_f64();
    let sim_total = sim.time_s();
    Ok(WalkReport {
        terrain: spec.terrain.name.clone(),
        leg_height_m: spec.params.leg_height_m,
        stride_m: spec.params.stride_m,
        frequency_hz: f,
        duration_s: walked_s,
        seed: spec.sim.seed,
        distance_m,
        lateral_m,
        no_slip_distance_m: spec.params.stride_m * cycles_walked,
        speed_mps: speed,
        heading_drift_deg: heading.to_degrees(),
        upright: stats.min_up_z > 0.5 && stats.min_body_z > 0.02,
        min_up_z: stats.min_up_z,
        mean_bus_current_a: mean_i,
        cost_of_transport: cot,
        mean_abs_torque_nm: stats
            .abs_torque_integral
            .map(|x| x / (stats.duration_s.max(1e-9) * legs as f64)),
        cycles,
        means,
        feet: FootTruthSummary {
            mean_slip_speed_mps: slip_sum / (contact_n.max(1) as f64),
            mean_sinkage_m: sink_sum / (contact_n.max(1) as f64),
            contact_fraction: contact_n as f64 / truth_n.max(1) as f64,
        },
        telemetry_rate_hz: delivered as f64 / (robot.num_joints() as f64 * walked_s),
        drop_fraction: if polled > 0 {
            lost as f64 / polled as f64
        } else {
            0.0
        },
        steps: stats.steps,
        wall_s,
        real_time_factor: sim_total / wall_s.max(1e-9),
    })
}
