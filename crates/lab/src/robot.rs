//! A run of a real robot (or anything without ground truth): safe start, walk, adapt, safe
//! stop, through the trial kernel ([`crate::trial`]) the simulated trials run through.
//!
//! [`run_robot`] goes through five stages, every tick shown to the observer (so a log holds
//! every sample that arrived, from the first):
//!
//! 1. **read**: for [`RobotRunSpec::read_s`] the loop only listens, sending no goals (a
//!    Dynamixel plant keeps the torque off until the first goals), and takes each joint's
//!    last reported position as the start pose. A joint that reported nothing is an error:
//!    nothing moves.
//! 2. **ramp**: goals move from the start pose to the gait's start pose along a smoothstep,
//!    no joint faster than [`RobotRunSpec::ramp_speed_rad_s`] on average and in at least 1 s,
//!    then the robot stands for [`RobotRunSpec::settle_s`].
//! 3. **walk**: the kernel's control loop for [`RobotRunSpec::walk_s`]. With
//!    [`RobotRunSpec::adapt`], the first [`RobotRunSpec::initial_cycles`] cycles fix the
//!    `torque` objective's weights (the inverse of each characteristic's mean, as in the
//!    simulated trial, [`crate::adapt`]) and the Dual EKF adapts L_H and S_L from then on,
//!    for as long as the run lasts. Only `torque`: the `cot` objective needs the speed, which
//!    a robot's own servos do not measure.
//! 4. **stop**: when the walk time is up or `should_stop` gives a reason (Ctrl-C, a servo
//!    fault), the goals ramp over [`RobotRunSpec::stop_ramp_s`] to the neutral stance (every
//!    foot at its neutral point) and hold it for [`RobotRunSpec::hold_s`]. Switching the
//!    torque off afterwards is the caller's (a plant-specific act).
//!
//! All timing is the plant's clock; nothing here reads a clock of its own.

use std::ops::ControlFlow;

use serde::{Deserialize, Serialize};
use terrastride_core::characteristics::PerCharacteristic;
use terrastride_core::dual_ekf::Objective;
use terrastride_gait::controller::CycleRecord;
use terrastride_gait::cpg::{GaitBounds, GaitParams};
use terrastride_gait::plant::Plant;
use terrastride_gait::robot::RobotDescription;

use crate::LabError;
use crate::adapt::{apply_ekf_override, count_events, ekf_config, torque_weights_of};
use crate::trial::{
    DEFAULT_CONTROL_PERIOD_S, GaitControl, Stage, Stages, Tick, TrajectoryPoint, Trial,
    TrialObserver, check_control_period,
};

/// What a robot run does.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotRunSpec {
    /// The gait walked first (and throughout without adaptation).
    pub gait: GaitParams,
    /// Listening time before anything moves, s.
    pub read_s: f64,
    /// Mean joint speed of the ramp to the start pose, rad/s.
    pub ramp_speed_rad_s: f64,
    /// Standing time in the start pose, s.
    pub settle_s: f64,
    /// Walking time, s.
    pub walk_s: f64,
    /// Adapt the gait (objective `torque`).
    pub adapt: bool,
    /// Cycles walked before the filter starts (they fix the objective's weights).
    pub initial_cycles: u32,
    /// Ramp time from the last goals to the neutral stance at the stop, s.
    pub stop_ramp_s: f64,
    /// Time the stance is held after the stop ramp, s.
    pub hold_s: f64,
    /// Controller period, s.
    pub control_period_s: f64,
    /// Dual EKF settings overridden, `(field, value)` ([`apply_ekf_override`]).
    pub ekf_overrides: Vec<(String, f64)>,
}

impl RobotRunSpec {
    /// Defaults: the simulated trial's initial gait (L_H 35 mm, S_L 80 mm, 1 Hz), 0.5 s
    /// listening, ramp at 0.5 rad/s, 1 s standing, 60 s walking, 5 initial cycles, 1 s stop
    /// ramp, 2 s hold, 100 Hz control.
    pub fn new(adapt: bool) -> Self {
        RobotRunSpec {
            gait: GaitParams {
                leg_height_m: 0.035,
                stride_m: 0.080,
                frequency_hz: 1.0,
            },
            read_s: 0.5,
            ramp_speed_rad_s: 0.5,
            settle_s: 1.0,
            walk_s: 60.0,
            adapt,
            initial_cycles: 5,
            stop_ramp_s: 1.0,
            hold_s: 2.0,
            control_period_s: DEFAULT_CONTROL_PERIOD_S,
            ekf_overrides: Vec::new(),
        }
    }

    fn validate(&self, bounds: &GaitBounds) -> Result<(), LabError> {
        bounds.check(&self.gait)?;
        let bad = |field: &'static str, reason: &str| {
            Err(LabError::Spec {
                field,
                reason: reason.to_string(),
            })
        };
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        if !(self.read_s.is_finite() && self.read_s > 0.0) {
            return bad("read_s", "must be finite and > 0 s");
        }
        if !(self.ramp_speed_rad_s.is_finite() && self.ramp_speed_rad_s > 0.0) {
            return bad("ramp_speed_rad_s", "must be finite and > 0 rad/s");
        }
        for (field, v) in [
            ("settle_s", self.settle_s),
            ("walk_s", self.walk_s),
            ("stop_ramp_s", self.stop_ramp_s),
            ("hold_s", self.hold_s),
        ] {
            if !non_negative(v) {
                return bad(field, "must be finite and ≥ 0 s");
            }
        }
        if self.adapt && self.initial_cycles < 2 {
            return bad(
                "initial_cycles",
                "needs at least 2 cycles to weight the objective",
            );
        }
        check_control_period(self.control_period_s)
    }
}

/// Why the walk ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopCause {
    /// The walking time was up.
    Duration,
    /// `should_stop` asked, at this plant time, for this reason.
    Requested {
        /// Plant time, s.
        at_s: f64,
        /// The reason given.
        reason: String,
    },
}

/// The outcome of a robot run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotRunReport {
    /// The settings.
    pub spec: RobotRunSpec,
    /// Why the walk ended.
    pub stopped: StopCause,
    /// Why the stop stage was abandoned before its end, if it was (the caller switched the
    /// torque off at once).
    pub stop_abandoned: Option<String>,
    /// The pose read at the start, per leg `[coxa, femur, tibia]`, rad.
    pub start_pose_rad: Vec<[f64; 3]>,
    /// Plant time walked, s.
    pub walked_s: f64,
    /// Every closed cycle.
    pub cycles: Vec<TrajectoryPoint>,
    /// Filter updates made.
    pub adapt_cycles: u32,
    /// Plant time from the start of adaptation to the first update that reported
    /// convergence, s.
    pub convergence_time_s: Option<f64>,
    /// The filter's nominal gait after its last update, `[L_H, S_L]` mm.
    pub nominal_mm: Option<[f64; 2]>,
    /// The gait walked last.
    pub last_gait: GaitParams,
    /// Torque weights (inverse initial means), when adapting.
    pub torque_weights: Option<PerCharacteristic<f64>>,
    /// Filter events by kind.
    pub filter_events: Vec<(String, u32)>,
    /// Control ticks run, all stages.
    pub ticks: u64,
    /// Servo samples received, all stages.
    pub samples: u64,
}

/// The neutral stance's joint angles (every foot at its neutral point), per leg, rad.
pub fn neutral_stance(robot: &RobotDescription) -> Result<Vec<[f64; 3]>, LabError> {
    let geometry = robot.leg_geometry();
    let neutral = [robot.stance.foot_reach, 0.0, -robot.stance.foot_depth];
    (0..robot.num_legs())
        .map(|leg| {
            geometry
                .inverse(neutral)
                .map_err(|source| terrastride_gait::error::GaitError::Ik { leg, source }.into())
        })
        .collect()
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

fn blend(from: &[[f64; 3]], to: &[[f64; 3]], s: f64) -> Vec<[f64; 3]> {
    from.iter()
        .zip(to)
        .map(|(a, b)| std::array::from_fn(|j| a[j] + s * (b[j] - a[j])))
        .collect()
}

/// Which stage a run is in when it asks `should_stop` ([`run_robot`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunStage {
    /// Reading the pose, ramping to the start pose, standing.
    Starting,
    /// Walking.
    Walking,
    /// Ramping to the neutral stance and holding it: a reason given now abandons the stop
    /// stage (the caller then switches the torque off at once).
    Stopping,
}

/// Ramp from `from` to `to` over `duration_s` along a smoothstep, then hold `to` for
/// `hold_s`, one control tick at a time; `stop` is asked before every tick and ends the ramp
/// early with its reason.
fn ramp<P: Plant>(
    trial: &mut Trial<'_, P>,
    from: &[[f64; 3]],
    to: &[[f64; 3]],
    (duration_s, hold_s, period_s): (f64, f64, f64),
    stop: &mut dyn FnMut(f64) -> Option<String>,
) -> Result<Option<(f64, String)>, LabError> {
    let ramp_ticks = (duration_s / period_s).ceil().max(1.0) as u64;
    let hold_ticks = (hold_s / period_s).round() as u64;
    for k in 1..=ramp_ticks + hold_ticks {
        let now = trial.plant().time_s();
        if let Some(reason) = stop(now) {
            return Ok(Some((now, reason)));
        }
        let s = smoothstep(k as f64 / ramp_ticks as f64);
        trial.tick_with(Some(blend(from, to, s)))?;
    }
    Ok(None)
}

/// The stage logic of the walk: record every cycle, start adapting after the initial cycles,
/// ask `should_stop` after every tick.
struct RobotStages<'s, F: FnMut(f64)> {
    spec: &'s RobotRunSpec,
    bounds: GaitBounds,
    report: &'s mut RobotRunReport,
    should_stop: &'s mut dyn FnMut(f64, RunStage) -> Option<String>,
    progress: F,
    walk_start_s: f64,
    adapting_since: Option<f64>,
    stopped: Option<StopCause>,
}

impl<F: FnMut(f64)> Stages for RobotStages<'_, F> {
    fn tick(&mut self, tick: &Tick<'_>) -> ControlFlow<()> {
        let done = (tick.now_s - self.walk_start_s) / self.spec.walk_s.max(1e-9);
        (self.progress)(done.clamp(0.0, 1.0));
        ControlFlow::Continue(())
    }

    fn cycle(
        &mut self,
        gait: &mut GaitControl<'_>,
        r: &CycleRecord,
        stage: Stage,
    ) -> Result<ControlFlow<()>, LabError> {
        let now_s = gait.now_s();
        let report = &mut *self.report;
        report.cycles.push(TrajectoryPoint::of(r, stage));
        if let Some(u) = &r.update {
            report.adapt_cycles += 1;
            report.nominal_mm = Some([u.nominal_mm[0], u.nominal_mm[1]]);
            count_events(&mut report.filter_events, &u.events);
            if u.converged
                && report.convergence_time_s.is_none()
                && let Some(t0) = self.adapting_since
            {
                report.convergence_time_s = Some(now_s - t0);
            }
        }
        let spec = self.spec;
        if spec.adapt && self.adapting_since.is_none() && r.cycle >= i64::from(spec.initial_cycles)
        {
            let w = torque_weights_of(&report.cycles);
            report.torque_weights = Some(w);
            let mut cfg = ekf_config(&self.bounds, Objective::Torque { weights: w })?;
            for (k, v) in &spec.ekf_overrides {
                apply_ekf_override(&mut cfg, k, *v)?;
            }
            gait.start_adapting(cfg)?;
            self.adapting_since = Some(now_s);
        }
        Ok(ControlFlow::Continue(()))
    }

    fn end_of_tick(&mut self, now_s: f64) -> ControlFlow<()> {
        match (self.should_stop)(now_s, RunStage::Walking) {
            Some(reason) => {
                self.stopped = Some(StopCause::Requested {
                    at_s: now_s,
                    reason,
                });
                ControlFlow::Break(())
            }
            None => ControlFlow::Continue(()),
        }
    }
}

/// Run a robot: safe start, walk (and adapt), safe stop; see the module docs.
///
/// `should_stop(now_s, stage)` is asked before every tick that sends goals, and after every
/// walking tick. While starting or walking, a reason ends the walk and starts the stop stage
/// (from the goals last sent, so nothing jumps); while stopping, a reason abandons the stop
/// stage. A stop before the first goals (while the pose is read) moves nothing. An error
/// after the first goals (the plant, the gait, the controller) still goes through the stop
/// stage, best effort, before it is returned. `progress` gets the fraction of the walk done.
pub fn run_robot<P: Plant>(
    plant: &mut P,
    robot: &RobotDescription,
    spec: &RobotRunSpec,
    observer: &mut dyn TrialObserver,
    should_stop: &mut dyn FnMut(f64, RunStage) -> Option<String>,
    mut progress: impl FnMut(f64),
) -> Result<RobotRunReport, LabError> {
    let bounds = GaitBounds::for_robot(robot);
    spec.validate(&bounds)?;
    let stance = neutral_stance(robot)?;
    let period = spec.control_period_s;
    let mut trial = Trial::new(plant, robot, spec.gait, period, observer)?;
    let first = trial.cpg().joint_goals()?;
    let mut report = RobotRunReport {
        spec: spec.clone(),
        stopped: StopCause::Duration,
        stop_abandoned: None,
        start_pose_rad: Vec::new(),
        walked_s: 0.0,
        cycles: Vec::new(),
        adapt_cycles: 0,
        convergence_time_s: None,
        nominal_mm: None,
        last_gait: spec.gait,
        torque_weights: None,
        filter_events: Vec::new(),
        ticks: 0,
        samples: 0,
    };

    // 1. Read the pose, torque off; a stop now moves nothing.
    let mut pose: Vec<[Option<f64>; 3]> = vec![[None; 3]; robot.num_legs()];
    let read_ticks = (spec.read_s / period).ceil().max(1.0) as u64;
    for _ in 0..read_ticks {
        for s in &trial.tick_with(None)?.servo {
            if let Some(q) = pose.get_mut(usize::from(s.leg))
                && let Some(a) = q.get_mut(s.joint.index())
                && s.position_rad.is_finite()
            {
                *a = Some(s.position_rad);
            }
        }
        let now = trial.plant().time_s();
        if let Some(reason) = should_stop(now, RunStage::Starting) {
            report.stopped = StopCause::Requested { at_s: now, reason };
            report.ticks = trial.ticks();
            report.samples = trial.samples();
            return Ok(report);
        }
    }
    let map = robot.servo_map();
    for (leg, q) in pose.iter().enumerate() {
        let mut angles = [0.0; 3];
        for (j, a) in q.iter().enumerate() {
            angles[j] = a.ok_or_else(|| LabError::NoStartPose {
                id: map.of_joint(leg, j).map_or(0, |c| c.id),
                leg,
                leg_name: robot.legs[leg].name.clone(),
                joint: terrastride_core::telemetry::JointRole::ALL[j].name(),
                listened_s: spec.read_s,
            })?;
        }
        report.start_pose_rad.push(angles);
    }

    // From the first goals on, every way out goes through the stop stage.
    let mut failure: Option<LabError> = None;
    let mut stopped: Option<StopCause> = None;

    // 2. Ramp to the gait's start pose and stand.
    let largest_move = report
        .start_pose_rad
        .iter()
        .zip(&first)
        .flat_map(|(a, b)| (0..3).map(move |j| (a[j] - b[j]).abs()))
        .fold(0.0, f64::max);
    let ramp_s = (largest_move / spec.ramp_speed_rad_s).max(1.0);
    let start_pose = report.start_pose_rad.clone();
    let timing = (ramp_s, spec.settle_s, period);
    match ramp(&mut trial, &start_pose, &first, timing, &mut |t| {
        should_stop(t, RunStage::Starting)
    }) {
        Ok(Some((at_s, reason))) => stopped = Some(StopCause::Requested { at_s, reason }),
        Ok(None) => {}
        Err(e) => failure = Some(e),
    }

    // 3. Walk.
    let walk_start = trial.plant().time_s();
    if stopped.is_none() && failure.is_none() {
        let mut stages = RobotStages {
            spec,
            bounds,
            report: &mut report,
            should_stop: &mut *should_stop,
            progress: &mut progress,
            walk_start_s: walk_start,
            adapting_since: None,
            stopped: None,
        };
        if let Err(e) = trial.run(spec.walk_s, &mut stages) {
            failure = Some(e);
        }
        stopped = stages.stopped;
    }
    report.walked_s = trial.plant().time_s() - walk_start;
    report.last_gait = trial.cpg().params();

    // 4. Stop: from the goals last sent, ramp to the neutral stance and hold it.
    if let Some(from) = trial.last_sent().map(<[[f64; 3]]>::to_vec) {
        let timing = (spec.stop_ramp_s, spec.hold_s, period);
        match ramp(&mut trial, &from, &stance, timing, &mut |t| {
            should_stop(t, RunStage::Stopping)
        }) {
            Ok(Some((_, reason))) => report.stop_abandoned = Some(reason),
            Ok(None) => {}
            Err(e) => {
                failure.get_or_insert(e);
            }
        }
    }
    progress(1.0);
    if let Some(e) = failure {
        return Err(e);
    }
    report.stopped = stopped.unwrap_or(StopCause::Duration);
    report.ticks = trial.ticks();
    report.samples = trial.samples();
    Ok(report)
}
