//! The paper's §4.3 adaptation trial, on any [`Plant`].
//!
//! A trial is four stages, all in one run of the trial kernel ([`crate::trial`]):
//!
//! 1. **settle**: stand in the gait's start pose for [`AdaptSpec::settle_s`];
//! 2. **initial**: walk the initial gait; reference cycles `1..=initial_cycles` are the
//!    initial window (cycle 0 starts from standing and is not used);
//! 3. **adapt**: feed every cycle to the Dual EKF through the controller until the filter
//!    reports convergence (its own test: the nominal gait, dither excluded, moved less than
//!    0.5 % of the range for 3 cycles) after at least [`AdaptSpec::min_adapt_cycles`] updates, or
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
use terrastride_gait::controller::CycleRecord;
use terrastride_gait::cpg::{GaitBounds, GaitParams};
use terrastride_gait::plant::Plant;
use terrastride_gait::robot::RobotDescription;

use crate::LabError;
use crate::trial::{
    DEFAULT_CONTROL_PERIOD_S, GaitControl, Stage, Stages, Tick, TrajectoryPoint, Trial,
    TrialObserver, WindowReport, check_control_period,
};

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
            control_period_s: DEFAULT_CONTROL_PERIOD_S,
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
    /// Filter updates from the start of adaptation to convergence, the converging one
    /// included (gait cycles: one update a cycle).
    #[serde(default)]
    pub convergence_cycles: Option<u32>,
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
    /// Where the body was as each window's cycles closed: the smallest and largest world x
    /// of the initial and of the adapted window, m (`None` without ground truth). On a
    /// course, the patches these span say whether %c_T compares one terrain.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window_x_m: Option<[[f64; 2]; 2]>,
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

/// The Dual EKF configuration for `bounds` and `objective`
/// ([`GaitBounds::dual_ekf_config`]).
pub fn ekf_config(bounds: &GaitBounds, objective: Objective) -> Result<DualEkfConfig, LabError> {
    Ok(bounds.dual_ekf_config(objective)?)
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
    Adapting {
        started_s: f64,
    },
    Adapted {
        from: i64,
    },
    /// The adapted window is complete.
    Done,
}

/// The stage logic of an adaptation trial (see the module docs).
struct AdaptStages<'s, F: FnMut(f64)> {
    spec: &'s AdaptSpec,
    bounds: GaitBounds,
    progress: F,
    start_s: f64,
    max_s: f64,
    state: State,
    trajectory: Vec<TrajectoryPoint>,
    initial_window: Option<WindowMeans>,
    adapted_window: Option<(i64, WindowMeans)>,
    torque_weights: Option<PerCharacteristic<f64>>,
    adapt_cycles: u32,
    convergence_time_s: Option<f64>,
    convergence_cycles: Option<u32>,
    adaptation_time_s: f64,
    converged: bool,
    events: Vec<(String, u32)>,
    adapted_params: GaitParams,
    /// The body's world x at the latest ground truth, m.
    x_m: Option<f64>,
    /// Body x as each cycle closed: `(cycle, x m)`.
    x_at_close: Vec<(i64, f64)>,
}

impl<F: FnMut(f64)> AdaptStages<'_, F> {
    /// The Dual EKF configuration of the trial, with the spec's overrides.
    fn ekf_config(&self, objective: Objective) -> Result<DualEkfConfig, LabError> {
        let mut c = ekf_config(&self.bounds, objective)?;
        for (k, v) in &self.spec.ekf_overrides {
            apply_ekf_override(&mut c, k, *v)?;
        }
        Ok(c)
    }
}

impl<F: FnMut(f64)> Stages for AdaptStages<'_, F> {
    fn tick(&mut self, tick: &Tick<'_>) -> ControlFlow<()> {
        if let Some(g) = tick.telemetry.ground_truth.last() {
            self.x_m = Some(g.body_position_in_world_m[0]);
        }
        (self.progress)(((tick.now_s - self.start_s) / self.max_s).clamp(0.0, 1.0));
        ControlFlow::Continue(())
    }

    fn stage(&self, r: &CycleRecord) -> Stage {
        match self.state {
            State::Initial => Stage::Initial,
            State::Adapting { .. } if r.update.is_some() => Stage::Adapt,
            State::Adapting { .. } => Stage::Initial,
            State::Adapted { .. } | State::Done => Stage::Adapted,
        }
    }

    fn cycle(
        &mut self,
        gait: &mut GaitControl<'_>,
        r: &CycleRecord,
        stage: Stage,
    ) -> Result<ControlFlow<()>, LabError> {
        self.trajectory.push(TrajectoryPoint::of(r, stage));
        if let Some(x) = self.x_m {
            self.x_at_close.push((r.cycle, x));
        }
        let n_init = i64::from(self.spec.initial_cycles);
        let n_after = i64::from(self.spec.adapted_cycles);
        let now_s = gait.now_s();
        match self.state {
            State::Initial if r.cycle >= n_init => {
                let w = gait
                    .window_means(1, n_init + 1)
                    .ok_or(LabError::NoGroundTruth)?;
                self.initial_window = Some(w);
                let objective = match self.spec.objective {
                    ObjectiveKind::Cot => Objective::Cot,
                    ObjectiveKind::Torque => {
                        let w = torque_weights_of(&self.trajectory);
                        self.torque_weights = Some(w);
                        Objective::Torque { weights: w }
                    }
                };
                let cfg = self.ekf_config(objective)?;
                gait.start_adapting(cfg)?;
                self.state = State::Adapting { started_s: now_s };
            }
            State::Adapting { started_s } => {
                let Some(u) = &r.update else {
                    return Ok(ControlFlow::Continue(()));
                };
                self.adapt_cycles += 1;
                count_events(&mut self.events, &u.events);
                if u.converged && self.convergence_time_s.is_none() {
                    self.convergence_time_s = Some(now_s - started_s);
                    self.convergence_cycles = Some(self.adapt_cycles);
                }
                let done_converged = u.converged_at_cycle.is_some()
                    && self.adapt_cycles >= self.spec.min_adapt_cycles;
                if done_converged || self.adapt_cycles >= self.spec.max_adapt_cycles {
                    self.converged = u.converged_at_cycle.is_some();
                    self.adaptation_time_s = now_s - started_s;
                    let b = self.bounds;
                    self.adapted_params = GaitParams {
                        leg_height_m: (u.nominal_mm[0] * 1e-3)
                            .clamp(b.leg_height_m[0], b.leg_height_m[1]),
                        stride_m: (u.nominal_mm[1] * 1e-3).clamp(b.stride_m[0], b.stride_m[1]),
                        frequency_hz: self.spec.initial.frequency_hz,
                    };
                    let first = gait.walk_fixed(self.adapted_params)?;
                    // One cycle of transition before the window.
                    self.state = State::Adapted { from: first + 1 };
                }
            }
            State::Adapted { from } if r.cycle >= from + n_after - 1 => {
                let w = gait
                    .window_means(from, from + n_after)
                    .ok_or(LabError::NoGroundTruth)?;
                self.adapted_window = Some((from, w));
                self.state = State::Done;
                return Ok(ControlFlow::Break(()));
            }
            _ => {}
        }
        Ok(ControlFlow::Continue(()))
    }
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
    let mut trial = Trial::new(plant, robot, spec.initial, spec.control_period_s, observer)?;
    trial.settle(spec.settle_s)?;
    let max_s = spec.max_duration_s();
    let mut stages = AdaptStages {
        spec,
        bounds,
        progress: &mut progress,
        start_s: trial.plant().time_s(),
        max_s,
        state: State::Initial,
        trajectory: Vec::new(),
        initial_window: None,
        adapted_window: None,
        torque_weights: None,
        adapt_cycles: 0,
        convergence_time_s: None,
        convergence_cycles: None,
        adaptation_time_s: 0.0,
        converged: false,
        events: Vec::new(),
        adapted_params: spec.initial,
        x_m: None,
        x_at_close: Vec::new(),
    };
    trial.run(max_s - spec.settle_s, &mut stages)?;
    (stages.progress)(1.0);
    let (Some(init), Some((from, after))) = (stages.initial_window, stages.adapted_window) else {
        return Err(LabError::Incomplete {
            max_duration_s: max_s,
        });
    };
    let n_init = i64::from(spec.initial_cycles);
    let n_after = i64::from(spec.adapted_cycles);
    let x_range = |cycles: std::ops::Range<i64>| {
        stages
            .x_at_close
            .iter()
            .filter(|(c, _)| cycles.contains(c))
            .fold(None, |acc: Option<[f64; 2]>, &(_, x)| {
                Some(acc.map_or([x, x], |[lo, hi]| [lo.min(x), hi.max(x)]))
            })
    };
    let window_x_m = x_range(1..n_init + 1)
        .zip(x_range(from..from + n_after))
        .map(|(a, b)| [a, b]);
    Ok(AdaptReport {
        objective: spec.objective,
        initial: WindowReport::new(robot, [1, n_init + 1], &spec.initial, &init),
        adapted: WindowReport::new(
            robot,
            [from, from + n_after],
            &stages.adapted_params,
            &after,
        ),
        percent_cot: percent_cost_of_transport(init, after)
            .map_err(LabError::PercentCostOfTransport)?,
        converged: stages.converged,
        convergence_time_s: stages.convergence_time_s,
        convergence_cycles: stages.convergence_cycles,
        adapt_cycles: stages.adapt_cycles,
        adaptation_time_s: stages.adaptation_time_s,
        filter_events: stages.events,
        trajectory: stages.trajectory,
        torque_weights: stages.torque_weights,
        window_x_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dither_centre_override_selects_the_rule_and_rejects_other_values() {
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
