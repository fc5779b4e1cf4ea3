//! The paper's §4.3 adaptation trial, on any [`Plant`].
//!
//! A trial is four stages, all in one run of the control loop ([`drive_until`]):
//!
//! 1. **settle**: stand in the gait's start pose for [`AdaptSpec::settle_s`];
//! 2. **initial**: walk the initial gait; reference cycles `1..=initial_cycles` are the
//!    initial window (cycle 0 starts from standing and is not used);
//! 3. **adapt**: feed every cycle to the Dual EKF through the [`Controller`] until the filter
//!    reports convergence (its own test: the nominal gait moved less than 0.5 % of the range
//!    for 3 cycles, DESIGN.md §3.4) after at least [`AdaptSpec::min_adapt_cycles`] updates, or
//!    until [`AdaptSpec::max_adapt_cycles`];
//! 4. **adapted**: walk the filter's nominal gait (dither off); after one cycle of transition,
//!    `adapted_cycles` cycles are the adapted window.
//!
//! %c_T is Eq. 3 over the two windows (mean current, ground-truth speed); the absolute c_T of
//! each window is Eq. 2. Convergence time is plant time from the start of adaptation to the
//! cycle update that first reported convergence (it includes the loop's one-cycle pipeline
//! delay, [`terrastride_gait::controller`]).
//!
//! The `torque` objective needs weights the paper does not give; the three characteristics
//! have different units (N·m and 1/(N·m)), so each is weighted by the inverse of its mean in
//! the initial window: the filter minimises the sum of the characteristics relative to where
//! the trial started.

use std::ops::ControlFlow;

use serde::{Deserialize, Serialize};
use terrastride_core::characteristics::{Characteristic, PerCharacteristic};
use terrastride_core::cot::{WindowMeans, percent_cost_of_transport};
use terrastride_core::dual_ekf::{DitherAtBound, DualEkfConfig, FilterEvent, Objective};
use terrastride_gait::controller::{Controller, ControllerConfig, CycleRecord};
use terrastride_gait::cpg::{GaitBounds, GaitParams, TripodCpg};
use terrastride_gait::plant::{JointGoals, Plant, Telemetry, drive_until};
use terrastride_gait::robot::RobotDescription;

use crate::LabError;
use crate::experiments::{SweepTrial, TrialStart};

/// Which objective the gait adapter minimises.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObjectiveKind {
    /// The paper's: the (normalised) sum of the three characteristics.
    Torque,
    /// Ours: the measured cost of transport of every cycle.
    Cot,
}

impl ObjectiveKind {
    /// Both, in report order.
    pub const ALL: [ObjectiveKind; 2] = [ObjectiveKind::Torque, ObjectiveKind::Cot];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            ObjectiveKind::Torque => "torque",
            ObjectiveKind::Cot => "cot",
        }
    }
}

/// What an adaptation trial does.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdaptSpec {
    /// What to minimise.
    pub objective: ObjectiveKind,
    /// The gait walked first.
    pub initial: GaitParams,
    /// Standing time before walking, s.
    pub settle_s: f64,
    /// Cycles in the initial window.
    pub initial_cycles: u32,
    /// Fewest filter updates before convergence is accepted.
    pub min_adapt_cycles: u32,
    /// Most filter updates; the trial walks the nominal gait then, converged or not.
    pub max_adapt_cycles: u32,
    /// Cycles in the adapted window.
    pub adapted_cycles: u32,
    /// Controller period, s.
    pub control_period_s: f64,
    /// Overrides of the trial's Dual EKF configuration ([`ekf_config`]), applied after it:
    /// `(field, value)` pairs, see [`apply_ekf_override`].
    pub ekf_overrides: Vec<(String, f64)>,
}

impl AdaptSpec {
    /// Defaults: initial gait L_H 35 mm, S_L 80 mm at 1 Hz; 0.5 s settling; windows of
    /// 10 cycles; 8–45 adaptation cycles (the paper's slowest convergence was 42.92 s);
    /// 100 Hz control.
    pub fn new(objective: ObjectiveKind) -> Self {
        AdaptSpec {
            objective,
            initial: GaitParams {
                leg_height_m: 0.035,
                stride_m: 0.080,
                frequency_hz: 1.0,
            },
            settle_s: 0.5,
            initial_cycles: 10,
            min_adapt_cycles: 8,
            max_adapt_cycles: 45,
            adapted_cycles: 10,
            control_period_s: 0.01,
            ekf_overrides: Vec::new(),
        }
    }

    /// Longest plant time the trial can take, s.
    pub fn max_duration_s(&self) -> f64 {
        let cycles = 1 + self.initial_cycles + self.max_adapt_cycles + 4 + self.adapted_cycles;
        self.settle_s + f64::from(cycles) / self.initial.frequency_hz
    }

    fn validate(&self, bounds: &GaitBounds) -> Result<(), LabError> {
        bounds.check(&self.initial)?;
        let bad = |field: &'static str, reason: &str| {
            Err(LabError::Spec {
                field,
                reason: reason.to_string(),
            })
        };
        if self.initial_cycles < 2 {
            return bad("initial_cycles", "needs at least 2 cycles");
        }
        if self.adapted_cycles < 2 {
            return bad("adapted_cycles", "needs at least 2 cycles");
        }
        if self.max_adapt_cycles == 0 || self.min_adapt_cycles > self.max_adapt_cycles {
            return bad("max_adapt_cycles", "must be ≥ 1 and ≥ min_adapt_cycles");
        }
        if !(self.settle_s.is_finite() && self.settle_s >= 0.0) {
            return bad("settle_s", "must be finite and ≥ 0");
        }
        check_control_period(self.control_period_s)
    }
}

/// A controller period the loop can run: in (0, 0.1] s.
pub(crate) fn check_control_period(period_s: f64) -> Result<(), LabError> {
    if period_s.is_finite() && period_s > 0.0 && period_s <= 0.1 {
        Ok(())
    } else {
        Err(LabError::Spec {
            field: "control_period_s",
            reason: "must be in (0, 0.1] s".to_string(),
        })
    }
}

/// One cycle of a trial, for trajectories and figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryPoint {
    /// Reference cycle.
    pub cycle: i64,
    /// Plant time at which the cycle closed, s.
    pub time_s: f64,
    /// Stage: `initial`, `adapt` or `adapted`.
    pub stage: Stage,
    /// Walked L_H, mm.
    pub leg_height_mm: f64,
    /// Walked S_L, mm.
    pub stride_mm: f64,
    /// The filter's nominal L_H after this cycle, mm (adaptation cycles only).
    pub nominal_leg_height_mm: Option<f64>,
    /// The filter's nominal S_L after this cycle, mm.
    pub nominal_stride_mm: Option<f64>,
    /// Robot characteristics of the cycle.
    pub characteristics: PerCharacteristic<Option<f64>>,
    /// Cost of transport over the cycle's clean first half.
    pub cost_of_transport: Option<f64>,
    /// Mean bus current over the cycle's clean first half, A.
    pub current_a: Option<f64>,
}

impl TrajectoryPoint {
    /// The point of a closed cycle `r`, walked in `stage`.
    pub fn of(r: &CycleRecord, stage: Stage) -> Self {
        let u = r.update.as_ref();
        TrajectoryPoint {
            cycle: r.cycle,
            time_s: r.closed_at_s,
            stage,
            leg_height_mm: r.walked.leg_height_m * 1e3,
            stride_mm: r.walked.stride_m * 1e3,
            nominal_leg_height_mm: u.map(|u| u.nominal_mm[0]),
            nominal_stride_mm: u.map(|u| u.nominal_mm[1]),
            characteristics: r.characteristics.robot.map(|_, e| e.map(|e| e.value)),
            cost_of_transport: r.energy.and_then(|e| e.cost_of_transport),
            current_a: r.energy.map(|e| e.mean_current_a),
        }
    }
}

/// Stage of a trial.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// Walking the initial gait.
    Initial,
    /// Adapting.
    Adapt,
    /// Walking the adapted gait.
    Adapted,
}

/// Means over a window, with its cost of transport.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WindowReport {
    /// First and one-past-last reference cycle.
    pub cycles: [i64; 2],
    /// Gait walked.
    pub leg_height_mm: f64,
    /// Gait walked.
    pub stride_mm: f64,
    /// Mean bus current, A.
    pub current_a: f64,
    /// Mean ground-truth speed, m/s.
    pub speed_mps: f64,
    /// Eq. 2.
    pub cost_of_transport: f64,
}

/// The outcome of an adaptation trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdaptReport {
    /// Objective.
    pub objective: ObjectiveKind,
    /// The initial window.
    pub initial: WindowReport,
    /// The adapted window.
    pub adapted: WindowReport,
    /// Eq. 3, percent (100 = no change).
    pub percent_cot: f64,
    /// Whether the filter reported convergence.
    pub converged: bool,
    /// Plant time from the start of adaptation to convergence, s.
    pub convergence_time_s: Option<f64>,
    /// Filter updates made.
    pub adapt_cycles: u32,
    /// Plant time from the start of adaptation to the switch to the adapted gait, s.
    pub adaptation_time_s: f64,
    /// Filter events (fit failures, covariance resets...) by kind.
    pub filter_events: Vec<(String, u32)>,
    /// Every cycle.
    pub trajectory: Vec<TrajectoryPoint>,
    /// Torque weights used (inverse initial means), if the objective is torque.
    pub torque_weights: Option<PerCharacteristic<f64>>,
}

/// Something that watches a trial tick by tick (a recorder, a live view).
///
/// A sweep of trials (the characterisation, [`crate::experiments::characterise_observed`])
/// runs them one after another, each between [`TrialObserver::begin_trial`] and
/// [`TrialObserver::end_trial`], each on a fresh plant whose time starts again at 0.
pub trait TrialObserver {
    /// A control tick ended at plant time `now_s`: the goals sent during it and what arrived.
    fn tick(&mut self, now_s: f64, goals: &JointGoals, telemetry: &Telemetry) {
        let _ = (now_s, goals, telemetry);
    }
    /// The CPG after the same tick (its phase and the gait it walks, [`GaitPhase::of`]).
    /// Passed as is so that an observer that does not log it costs nothing per tick.
    fn gait_phase(&mut self, now_s: f64, cpg: &TripodCpg) {
        let _ = (now_s, cpg);
    }
    /// A cycle closed.
    fn cycle(&mut self, record: &CycleRecord, stage: Stage) {
        let _ = (record, stage);
    }
    /// A trial of a sweep starts (on a fresh plant).
    fn begin_trial(&mut self, trial: &TrialStart) {
        let _ = trial;
    }
    /// A trial of a sweep ended with this measurement.
    fn end_trial(&mut self, trial: &SweepTrial) {
        let _ = trial;
    }
}

/// Stand in the CPG's start pose for `settle_s` (a trial's first tick, shown to `observer`).
pub(crate) fn settle<P: Plant>(
    plant: &mut P,
    cpg: &TripodCpg,
    settle_s: f64,
    observer: &mut dyn TrialObserver,
) -> Result<(), LabError> {
    let plant_err = |e: P::Error| LabError::Plant(e.to_string());
    let mut telemetry = Telemetry::default();
    let goals = JointGoals {
        time_s: plant.time_s(),
        positions_rad: cpg.joint_goals()?,
    };
    plant.send_goals(&goals).map_err(plant_err)?;
    plant
        .receive(plant.time_s() + settle_s.max(0.0), &mut telemetry)
        .map_err(plant_err)?;
    observer.tick(plant.time_s(), &goals, &telemetry);
    Ok(())
}

/// The goals the loop sends at `now_s` (the CPG has advanced to it), for observers.
/// The CPG's phase and gait at a tick (`/gait/phase` in a log).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GaitPhase {
    /// Completed reference (leg 0) cycles.
    pub cycle: u64,
    /// Reference phase, degrees in [0, 360).
    pub phase_deg: f64,
    /// Each leg's phase, degrees in [0, 360).
    pub leg_phase_deg: Vec<f64>,
    /// L_H the CPG walks now, mm.
    pub leg_height_mm: f64,
    /// S_L the CPG walks now, mm.
    pub stride_mm: f64,
    /// Step frequency, Hz.
    pub frequency_hz: f64,
}

impl GaitPhase {
    /// The state of `cpg` now.
    pub fn of(cpg: &TripodCpg) -> Self {
        let phase = cpg.phase();
        let params = cpg.params();
        GaitPhase {
            cycle: phase.cycle,
            phase_deg: phase.phase_deg,
            leg_phase_deg: (0..cpg.num_legs()).map(|l| cpg.leg_phase_deg(l)).collect(),
            leg_height_mm: 1e3 * params.leg_height_m,
            stride_mm: 1e3 * params.stride_m,
            frequency_hz: params.frequency_hz,
        }
    }
}

pub(crate) fn tick_goals(cpg: &TripodCpg, now_s: f64) -> JointGoals {
    JointGoals {
        time_s: now_s,
        positions_rad: cpg.joint_goals().unwrap_or_default(),
    }
}

/// An observer that does nothing.
pub struct NoObserver;
impl TrialObserver for NoObserver {}

pub(crate) fn controller_config(robot: &RobotDescription) -> ControllerConfig {
    ControllerConfig {
        close_margin_turns: 0.1,
        supply_voltage_v: robot.servo.supply_voltage,
        mass_kg: robot.total_mass(),
    }
}

/// Set one numeric field of a Dual EKF configuration by name (for experiments and tuning).
pub fn apply_ekf_override(
    cfg: &mut DualEkfConfig,
    field: &str,
    value: f64,
) -> Result<(), LabError> {
    let count = |v: f64| -> Result<usize, LabError> {
        if v.is_finite() && v >= 0.0 && v.fract() == 0.0 {
            Ok(v as usize)
        } else {
            Err(LabError::Spec {
                field: "ekf_overrides",
                reason: format!("{field} must be a whole number, got {v}"),
            })
        }
    };
    match field {
        "window" => cfg.window = count(value)?,
        "min_observations" => cfg.min_observations = count(value)?,
        "prior_sd_fraction" => cfg.prior_sd_fraction = value,
        "model_process_fraction" => cfg.model_process_fraction = value,
        "default_relative_sigma" => cfg.default_relative_sigma = value,
        "gait_initial_fraction" => cfg.gait_initial_fraction = value,
        "gait_process_fraction" => cfg.gait_process_fraction = value,
        "gait_measurement_fraction" => cfg.gait_measurement_fraction = value,
        "dither_initial" => cfg.dither_initial = value,
        "dither_decay" => cfg.dither_decay = value,
        "dither_floor" => cfg.dither_floor = value,
        "dither_centre" => {
            cfg.dither_at_bound = match count(value)? {
                0 => DitherAtBound::Reflect,
                1 => DitherAtBound::Centre,
                _ => {
                    return Err(LabError::Spec {
                        field: "ekf_overrides",
                        reason: format!(
                            "dither_centre must be 0 (reflect) or 1 (centre), got {value}"
                        ),
                    });
                }
            }
        }
        "convergence_fraction" => cfg.convergence_fraction = value,
        "convergence_cycles" => cfg.convergence_cycles = count(value)? as u32,
        "trend_window" => cfg.trend_window = count(value)?,
        _ => {
            return Err(LabError::Spec {
                field: "ekf_overrides",
                reason: format!("unknown Dual EKF setting '{field}'"),
            });
        }
    }
    cfg.validate()?;
    Ok(())
}

/// The Dual EKF configuration for `bounds` and `objective`: the core's defaults with the
/// excitation of short trials ([`DualEkfConfig::with_fast_settling`]: DESIGN.md §3.4's
/// reflected dither decaying to 3 %), since a trial is judged on how soon its gait settles
/// within at most 45 cycles. With the core's default schedule (20 % decaying by 0.97 per
/// cycle to a 5 % floor, centred at the bounds) one `reproduce` trial of 20 missed
/// convergence within 45 cycles (grass, seed 1) and one took 43 s (concrete, seed 3),
/// over the paper's slowest 42.9 s (session 6).
pub fn ekf_config(bounds: &GaitBounds, objective: Objective) -> Result<DualEkfConfig, LabError> {
    Ok(DualEkfConfig::new(
        vec![bounds.leg_height_m[0] * 1e3, bounds.stride_m[0] * 1e3],
        vec![bounds.leg_height_m[1] * 1e3, bounds.stride_m[1] * 1e3],
        objective,
    )?
    .with_fast_settling())
}

/// The `torque` objective's weights from the cycles walked so far: per characteristic, the
/// inverse of its mean over cycles 1 onwards (cycle 0 starts from standing); 1 where there is
/// no positive finite mean.
pub(crate) fn torque_weights_of(cycles: &[TrajectoryPoint]) -> PerCharacteristic<f64> {
    let mean = |c: Characteristic| {
        let v: Vec<f64> = cycles
            .iter()
            .filter(|p| p.cycle >= 1)
            .filter_map(|p| *p.characteristics.get(c))
            .collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    PerCharacteristic::from_fn(|c| {
        let m = mean(c);
        if m.is_finite() && m > 0.0 {
            1.0 / m
        } else {
            1.0
        }
    })
}

/// Add `new` to the per-kind counts `events`.
pub(crate) fn count_events(events: &mut Vec<(String, u32)>, new: &[FilterEvent]) {
    for e in new {
        let name = event_name(e);
        match events.iter_mut().find(|(n, _)| n == name) {
            Some((_, k)) => *k += 1,
            None => events.push((name.to_string(), 1)),
        }
    }
}

fn event_name(e: &FilterEvent) -> &'static str {
    match e {
        FilterEvent::MeasurementRejected { .. } => "measurement_rejected",
        FilterEvent::WalkedRejected => "walked_rejected",
        FilterEvent::FitFailed { .. } => "fit_failed",
        FilterEvent::ModelCovarianceReset { .. } => "model_covariance_reset",
        FilterEvent::GaitSolveFailed => "gait_solve_failed",
        FilterEvent::GaitCovarianceReset => "gait_covariance_reset",
    }
}

enum State {
    Initial,
    Adapting { started_s: f64 },
    Adapted { from: i64 },
}

/// Run an adaptation trial on `plant` (fresh: the trial settles it first).
pub fn run_trial<P: Plant>(
    plant: &mut P,
    robot: &RobotDescription,
    spec: &AdaptSpec,
    observer: &mut dyn TrialObserver,
    mut progress: impl FnMut(f64),
) -> Result<AdaptReport, LabError> {
    let bounds = GaitBounds::for_robot(robot);
    spec.validate(&bounds)?;
    let mut cpg = TripodCpg::new(robot, spec.initial, bounds)?;
    let mut controller = Controller::new(controller_config(robot), &cpg, robot.num_legs())?;

    // Settle, standing in the gait's start pose.
    settle(plant, &cpg, spec.settle_s, observer)?;
    let t0 = plant.time_s();

    let n_init = i64::from(spec.initial_cycles);
    let n_after = i64::from(spec.adapted_cycles);
    let mut state = State::Initial;
    let mut trajectory = Vec::new();
    let mut failure: Option<LabError> = None;
    let mut initial_window: Option<WindowMeans> = None;
    let mut adapted_window: Option<(i64, WindowMeans)> = None;
    let mut torque_weights = None;
    let mut adapt_cycles = 0u32;
    let mut convergence_time_s = None;
    let mut adaptation_time_s = 0.0;
    let mut converged = false;
    let mut events: Vec<(String, u32)> = Vec::new();
    let mut adapted_params = spec.initial;
    let max_s = spec.max_duration_s();
    let period = spec.control_period_s;

    let mut on_tick = |cpg: &mut TripodCpg, now_s: f64, t: &Telemetry| -> ControlFlow<()> {
        // The CPG has advanced to `now_s`: these are the goals the loop sends at `now_s`, at
        // the start of the next tick.
        observer.tick(now_s, &tick_goals(cpg, now_s), t);
        observer.gait_phase(now_s, cpg);
        progress(((now_s - t0) / max_s).clamp(0.0, 1.0));
        let records = match controller.on_tick(cpg, now_s, t) {
            Ok(r) => r,
            Err(e) => {
                failure = Some(e.into());
                return ControlFlow::Break(());
            }
        };
        for r in records {
            let stage = match state {
                State::Initial => Stage::Initial,
                State::Adapting { .. } if r.update.is_some() => Stage::Adapt,
                State::Adapting { .. } => Stage::Initial,
                State::Adapted { .. } => Stage::Adapted,
            };
            observer.cycle(&r, stage);
            trajectory.push(TrajectoryPoint::of(&r, stage));
            match state {
                State::Initial if r.cycle >= n_init => {
                    let Some(w) = controller.window_means(1, n_init + 1) else {
                        failure = Some(LabError::NoGroundTruth);
                        return ControlFlow::Break(());
                    };
                    initial_window = Some(w);
                    let objective = match spec.objective {
                        ObjectiveKind::Cot => Objective::Cot,
                        ObjectiveKind::Torque => {
                            let w = torque_weights_of(&trajectory);
                            torque_weights = Some(w);
                            Objective::Torque { weights: w }
                        }
                    };
                    let cfg = ekf_config(&bounds, objective).and_then(|mut c| {
                        for (k, v) in &spec.ekf_overrides {
                            apply_ekf_override(&mut c, k, *v)?;
                        }
                        Ok(c)
                    });
                    let cfg = match cfg {
                        Ok(c) => c,
                        Err(e) => {
                            failure = Some(e);
                            return ControlFlow::Break(());
                        }
                    };
                    if let Err(e) = controller.start_adapting(cfg, cpg) {
                        failure = Some(e.into());
                        return ControlFlow::Break(());
                    }
                    state = State::Adapting { started_s: now_s };
                }
                State::Adapting { started_s } => {
                    let Some(u) = r.update else { continue };
                    adapt_cycles += 1;
                    count_events(&mut events, &u.events);
                    if u.converged && convergence_time_s.is_none() {
                        convergence_time_s = Some(now_s - started_s);
                    }
                    let done_converged =
                        u.converged_at_cycle.is_some() && adapt_cycles >= spec.min_adapt_cycles;
                    if done_converged || adapt_cycles >= spec.max_adapt_cycles {
                        converged = u.converged_at_cycle.is_some();
                        adaptation_time_s = now_s - started_s;
                        adapted_params = GaitParams {
                            leg_height_m: (u.nominal_mm[0] * 1e-3)
                                .clamp(bounds.leg_height_m[0], bounds.leg_height_m[1]),
                            stride_m: (u.nominal_mm[1] * 1e-3)
                                .clamp(bounds.stride_m[0], bounds.stride_m[1]),
                            frequency_hz: spec.initial.frequency_hz,
                        };
                        match controller.walk_fixed(adapted_params, cpg) {
                            // One cycle of transition before the window.
                            Ok(first) => state = State::Adapted { from: first + 1 },
                            Err(e) => {
                                failure = Some(e.into());
                                return ControlFlow::Break(());
                            }
                        }
                    }
                }
                State::Adapted { from } if r.cycle >= from + n_after - 1 => {
                    match controller.window_means(from, from + n_after) {
                        Some(w) => adapted_window = Some((from, w)),
                        None => failure = Some(LabError::NoGroundTruth),
                    }
                    return ControlFlow::Break(());
                }
                _ => {}
            }
        }
        ControlFlow::Continue(())
    };
    drive_until(plant, &mut cpg, period, max_s - spec.settle_s, &mut on_tick)
        .map_err(|e| LabError::Plant(e.to_string()))?;
    if let Some(e) = failure {
        return Err(e);
    }
    progress(1.0);
    let (Some(init), Some((from, after))) = (initial_window, adapted_window) else {
        return Err(LabError::Incomplete {
            max_duration_s: max_s,
        });
    };
    let mass = robot.total_mass();
    let volt = robot.servo.supply_voltage;
    let window = |cycles: [i64; 2], p: &GaitParams, w: &WindowMeans| WindowReport {
        cycles,
        leg_height_mm: p.leg_height_m * 1e3,
        stride_mm: p.stride_m * 1e3,
        current_a: w.current_a,
        speed_mps: w.speed_m_per_s,
        cost_of_transport: terrastride_core::cot::cost_of_transport(
            volt,
            w.current_a,
            mass,
            w.speed_m_per_s,
        )
        .unwrap_or(f64::INFINITY),
    };
    Ok(AdaptReport {
        objective: spec.objective,
        initial: window([1, n_init + 1], &spec.initial, &init),
        adapted: window([from, from + n_after], &adapted_params, &after),
        percent_cot: percent_cost_of_transport(init, after).unwrap_or(f64::INFINITY),
        converged,
        convergence_time_s,
        adapt_cycles,
        adaptation_time_s,
        filter_events: events,
        trajectory,
        torque_weights,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn issue2_dither_centre_override_selects_the_rule_and_rejects_other_values() {
        let bounds = GaitBounds {
            leg_height_m: [0.02, 0.05],
            stride_m: [0.02, 0.24],
            frequency_hz: [0.5, 1.5],
        };
        let mut cfg = ekf_config(&bounds, Objective::Cot).unwrap();
        assert_eq!(cfg.dither_at_bound, DitherAtBound::Reflect);
        apply_ekf_override(&mut cfg, "dither_centre", 1.0).unwrap();
        assert_eq!(cfg.dither_at_bound, DitherAtBound::Centre);
        apply_ekf_override(&mut cfg, "dither_centre", 0.0).unwrap();
        assert_eq!(cfg.dither_at_bound, DitherAtBound::Reflect);
        let err = apply_ekf_override(&mut cfg, "dither_centre", 2.0).unwrap_err();
        assert!(err.to_string().contains("dither_centre"), "{err}");
    }
}
