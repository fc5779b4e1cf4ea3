//! A fixed-gait walk on the simulator, with what the paper measures and what only a
//! simulator knows: distance, heading, bus current, cost of transport, the terrain
//! characteristics of every gait cycle, and the feet's ground truth.
//!
//! The walk runs through the trial kernel ([`crate::trial`]) like every other experiment, so
//! its cycles are the [`Controller`](terrastride_gait::controller::Controller)'s: each
//! carries the same characteristics (with 95 % intervals and sample counts), current, speed
//! and c_T that `characterise`, `optimum` and `adapt` read for the same gait, seed and cycle.
//! The summary's current, speed and c_T are means over the window of whole cycles from
//! [`MEASURE_FIRST_CYCLE`] (cycle 0 starts from standing, cycle 1 carries its transient) to
//! the last complete cycle, the window `characterise` measures: a walk of 8 cycles and the
//! close margin (0.1 of a cycle more, so the last cycle's closing pose has arrived) reads the
//! c_T of a characterisation trial of 6 cycles at the same gait and seed, bit for bit.
//! Distance, heading and the feet are over the whole walk, from ground truth.

use std::ops::ControlFlow;

use serde::Serialize;
use terrastride_core::binner::CycleCharacteristics;
use terrastride_core::characteristics::Characteristic;
use terrastride_gait::controller::{CycleRecord, EnergySample};
use terrastride_gait::cpg::GaitParams;
use terrastride_gait::plant::Plant;
use terrastride_gait::robot::RobotDescription;
use terrastride_sim::hexapod::{Hexapod, SimConfig};
use terrastride_sim::terrain::Terrain;

use crate::LabError;
use crate::experiments::{MEASURE_FIRST_CYCLE, MEASURE_SETTLE_S};
use crate::trial::{
    DEFAULT_CONTROL_PERIOD_S, GaitControl, Stage, Stages, Tick, Trial, TrialObserver, WindowReport,
};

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
    /// A walk on `terrain` with the PhantomX, the default simulator, the measurement's
    /// settling ([`MEASURE_SETTLE_S`]) and 100 Hz control.
    pub fn new(terrain: Terrain, params: GaitParams, duration_s: f64, seed: u64) -> Self {
        WalkSpec {
            robot: RobotDescription::phantomx(),
            terrain,
            params,
            duration_s,
            settle_s: MEASURE_SETTLE_S,
            control_period_s: DEFAULT_CONTROL_PERIOD_S,
            sim: SimConfig {
                seed,
                ..SimConfig::default()
            },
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

/// One cycle of a walk: the gait every leg walked in it, its characteristics (robot and per
/// leg) and its energy.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WalkCycle {
    /// The gait walked (the walk's, or one received while following, `walk --follow-gait`).
    pub walked: GaitParams,
    /// The characteristics, with 95 % intervals and sample counts.
    #[serde(flatten)]
    pub characteristics: CycleCharacteristics,
    /// Current, speed and c_T over the cycle's first half (the controller's measure).
    pub energy: Option<EnergySample>,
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
    /// The physics engine that simulated the walk.
    pub engine: terrastride_sim::engine::Engine,
    /// Displacement along the initial heading over the whole walk, m.
    pub distance_m: f64,
    /// Sideways displacement, m.
    pub lateral_m: f64,
    /// Distance without slip: S_L × cycles walked, m.
    pub no_slip_distance_m: f64,
    /// Mean forward speed over the window, m/s (`None`: the walk had no whole cycle from
    /// [`MEASURE_FIRST_CYCLE`] on).
    pub speed_mps: Option<f64>,
    /// Heading change, degrees.
    pub heading_drift_deg: f64,
    /// Body never tipped past 60° and never touched down.
    pub upright: bool,
    /// Smallest z-component of the body's up axis.
    pub min_up_z: f64,
    /// Mean bus current over the window (the current sensor's), A.
    pub mean_bus_current_a: Option<f64>,
    /// Cost of transport V·I/(m·g·v) over the window, dimensionless (infinite when the robot
    /// did not move forward).
    pub cost_of_transport: Option<f64>,
    /// The window those three are over.
    pub window: Option<WindowReport>,
    /// Mean |output torque| of one joint, per role (coxa, femur, tibia), averaged over legs, N·m.
    pub mean_abs_torque_nm: [f64; 3],
    /// Per-cycle characteristics and energy, from cycle 1 (cycle 0 starts from standing).
    pub cycles: Vec<WalkCycle>,
    /// Means of the characteristics over those cycles.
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

/// The stage logic of a walk: ground truth of the feet every tick, every cycle kept.
struct WalkStages<F: FnMut(f64)> {
    progress: F,
    start_s: f64,
    duration_s: f64,
    ticks: u64,
    cycles: Vec<CycleRecord>,
    truth_n: u64,
    contact_n: u64,
    slip_sum: f64,
    sink_sum: f64,
}

impl<F: FnMut(f64)> Stages for WalkStages<F> {
    fn tick(&mut self, tick: &Tick<'_>) -> ControlFlow<()> {
        for g in &tick.telemetry.ground_truth {
            for foot in &g.feet {
                self.truth_n += 1;
                if foot.in_contact {
                    self.contact_n += 1;
                    self.slip_sum += foot.slip_speed_mps;
                    self.sink_sum += foot.sinkage_m;
                }
            }
        }
        self.ticks += 1;
        if self.ticks.is_multiple_of(50) {
            (self.progress)(((tick.now_s - self.start_s) / self.duration_s).clamp(0.0, 1.0));
        }
        ControlFlow::Continue(())
    }

    fn cycle(
        &mut self,
        _: &mut GaitControl<'_>,
        r: &CycleRecord,
        _: Stage,
    ) -> Result<ControlFlow<()>, LabError> {
        self.cycles.push(r.clone());
        Ok(ControlFlow::Continue(()))
    }
}

fn wrap_deg(rad: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    ((rad + PI).rem_euclid(TAU) - PI).to_degrees()
}

/// Walk `spec` on a fresh simulator, showing every tick and cycle to `observer`, calling
/// `progress(fraction)` now and then.
pub fn walk_on_sim(
    spec: &WalkSpec,
    observer: &mut dyn TrialObserver,
    progress: impl FnMut(f64),
) -> Result<WalkReport, LabError> {
    if !(spec.duration_s.is_finite() && spec.duration_s > 0.0) {
        return Err(LabError::Spec {
            field: "duration_s",
            reason: format!("must be finite and > 0 s, got {}", spec.duration_s),
        });
    }
    let wall0 = std::time::Instant::now();
    let robot = &spec.robot;
    let mut sim = Hexapod::new(robot, spec.terrain.clone(), spec.sim)?;
    let mut trial = Trial::new(
        &mut sim,
        robot,
        spec.params,
        spec.control_period_s,
        observer,
    )?;
    trial.settle(spec.settle_s)?;
    let (p0, yaw0, counters0, t0) = {
        let sim = trial.plant();
        let start = (
            sim.body_position_in_world(),
            sim.body_yaw(),
            sim.telemetry_counters(),
            sim.time_s(),
        );
        sim.reset_stats();
        start
    };
    let mut stages = WalkStages {
        progress,
        start_s: t0,
        duration_s: spec.duration_s,
        ticks: 0,
        cycles: Vec::new(),
        truth_n: 0,
        contact_n: 0,
        slip_sum: 0.0,
        sink_sum: 0.0,
    };
    trial.run(spec.duration_s, &mut stages)?;
    (stages.progress)(1.0);
    stages.cycles.extend(trial.close_ended(Stage::Initial));

    // The window: whole cycles from the measurement's first to the last with ground truth.
    let first = i64::from(MEASURE_FIRST_CYCLE);
    let last_closed = stages.cycles.last().map_or(-1, |r| r.cycle);
    let window = (first..=last_closed)
        .rev()
        .find_map(|last| trial.window(first, last + 1, &spec.params).ok());
    let sim: &Hexapod = trial.plant();
    let p1 = sim.body_position_in_world();
    let (c, s) = (yaw0.cos(), yaw0.sin());
    let d = [p1[0] - p0[0], p1[1] - p0[1]];
    let stats = sim.stats();
    let walked_s = sim.time_s() - t0;
    let cycles: Vec<WalkCycle> = stages
        .cycles
        .into_iter()
        .filter(|r| r.cycle >= 1)
        .map(|r| WalkCycle {
            walked: r.walked,
            characteristics: r.characteristics,
            energy: r.energy,
        })
        .collect();
    let mean_of = |c: Characteristic| {
        let v: Vec<f64> = cycles
            .iter()
            .filter_map(|k| k.characteristics.robot.get(c).map(|e| e.value))
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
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
    let legs = robot.num_legs();
    let contacts = stages.contact_n.max(1) as f64;
    let wall_s = wall0.elapsed().as_secs_f64();
    Ok(WalkReport {
        terrain: spec.terrain.name.clone(),
        leg_height_m: spec.params.leg_height_m,
        stride_m: spec.params.stride_m,
        frequency_hz: spec.params.frequency_hz,
        duration_s: walked_s,
        seed: spec.sim.seed,
        engine: spec.sim.engine,
        distance_m: c * d[0] + s * d[1],
        lateral_m: -s * d[0] + c * d[1],
        no_slip_distance_m: spec.params.stride_m * spec.params.frequency_hz * walked_s,
        speed_mps: window.map(|w| w.speed_mps),
        heading_drift_deg: wrap_deg(sim.body_yaw() - yaw0),
        upright: stats.min_up_z > 0.5 && stats.min_body_z > 0.02,
        min_up_z: stats.min_up_z,
        mean_bus_current_a: window.map(|w| w.current_a),
        cost_of_transport: window.map(|w| w.cost_of_transport),
        window,
        mean_abs_torque_nm: stats
            .abs_torque_integral
            .map(|x| x / (stats.duration_s.max(1e-9) * legs as f64)),
        cycles,
        means,
        feet: FootTruthSummary {
            mean_slip_speed_mps: stages.slip_sum / contacts,
            mean_sinkage_m: stages.sink_sum / contacts,
            contact_fraction: stages.contact_n as f64 / stages.truth_n.max(1) as f64,
        },
        telemetry_rate_hz: delivered as f64 / (robot.num_joints() as f64 * walked_s.max(1e-9)),
        drop_fraction: if polled > 0 {
            lost as f64 / polled as f64
        } else {
            0.0
        },
        steps: stats.steps,
        wall_s,
        real_time_factor: sim.time_s() / wall_s.max(1e-9),
    })
}
