//! The trial kernel: the one loop every experiment that walks a plant runs through.
//!
//! An adaptation trial, a fixed-gait measurement, a terrain-change course, a simulated walk
//! and a real robot's run all do the same thing: build a [`TripodCpg`] and a [`Controller`]
//! for the robot, maybe stand for a while in the gait's start pose, then run the control loop
//! ([`drive_until`]) in which, every tick,
//!
//! 1. the [`TrialObserver`] sees the goals and the telemetry that arrived (recorders, live
//!    views, CSV writers), and the CPG's phase;
//! 2. the experiment's [`Stages`] see the tick (progress, ground truth, stop rules);
//! 3. the [`Controller`] phases and bins the telemetry, meters energy, and closes cycles;
//! 4. each closed [`CycleRecord`] goes to the observer with the stage the experiment gives
//!    it, and to the experiment's [`Stages::cycle`], which may start adapting, switch to a
//!    fixed gait, close a window or end the trial.
//!
//! Only step 2 and 4's decisions differ between experiments; the measurement is the same code
//! for all of them, so one gait on one seed reads the same characteristics, current, speed and
//! cost of transport whichever experiment walked it. Nothing here reads a clock: time is the
//! plant's.

use std::ops::ControlFlow;

use serde::{Deserialize, Serialize};
use terrastride_core::characteristics::PerCharacteristic;
use terrastride_core::cot::{WindowMeans, cost_of_transport};
use terrastride_core::dual_ekf::DualEkfConfig;
use terrastride_gait::controller::{Controller, ControllerConfig, CycleRecord};
use terrastride_gait::cpg::{GaitBounds, GaitParams, TripodCpg};
use terrastride_gait::plant::{DriveError, JointGoals, Plant, Telemetry, drive_until};
use terrastride_gait::robot::RobotDescription;

use crate::LabError;

/// The controller period every experiment uses unless its spec says otherwise, s (100 Hz).
pub const DEFAULT_CONTROL_PERIOD_S: f64 = 0.01;

/// A reference cycle is closed this many cycles after its end, to let late telemetry in.
pub const CLOSE_MARGIN_TURNS: f64 = 0.1;

/// Something that watches a trial tick by tick (a recorder, a live view, a CSV writer).
pub trait TrialObserver {
    /// A control tick ended at plant time `now_s`, with what arrived in it and the goals: in
    /// the walking loop those sent at the start of the next tick; for a tick run on its own
    /// ([`Trial::tick_for`]: reading the pose, a ramp, the settle) those sent at its start.
    fn tick(&mut self, now_s: f64, goals: &JointGoals, telemetry: &Telemetry) {
        let _ = (now_s, goals, telemetry);
    }
    /// The CPG after the same tick (its phase and the gait it walks, [`CpgSnapshot::of`]).
    /// Passed as is so that an observer that does not log it costs nothing per tick.
    fn gait_phase(&mut self, now_s: f64, cpg: &TripodCpg) {
        let _ = (now_s, cpg);
    }
    /// A cycle closed, in `stage`.
    fn cycle(&mut self, record: &CycleRecord, stage: Stage) {
        let _ = (record, stage);
    }
    /// Asked after every tick of the control loop: a reason ends the trial there with
    /// [`LabError::Stopped`] (a stop signal, say; the observer's outputs are then closed by
    /// their owner).
    fn stop_requested(&mut self) -> Option<String> {
        None
    }
    /// Asked after every tick of the control loop: a gait to walk from now on (a robot
    /// following a recommendation from outside, `walk --ros2 --follow-gait`). The CPG takes
    /// it up at each leg's next cycle start; a gait outside the CPG's bounds ends the trial
    /// with the gait's error, so an observer clamps what it receives.
    fn gait_requested(&mut self) -> Option<GaitParams> {
        None
    }
}

/// An observer that does nothing.
pub struct NoObserver;
impl TrialObserver for NoObserver {}

/// Several observers, each shown everything in turn (a recorder and a CSV writer, say).
pub struct Observers<'a>(pub Vec<&'a mut dyn TrialObserver>);

impl TrialObserver for Observers<'_> {
    fn tick(&mut self, now_s: f64, goals: &JointGoals, telemetry: &Telemetry) {
        for o in &mut self.0 {
            o.tick(now_s, goals, telemetry);
        }
    }
    fn gait_phase(&mut self, now_s: f64, cpg: &TripodCpg) {
        for o in &mut self.0 {
            o.gait_phase(now_s, cpg);
        }
    }
    fn cycle(&mut self, record: &CycleRecord, stage: Stage) {
        for o in &mut self.0 {
            o.cycle(record, stage);
        }
    }
    fn stop_requested(&mut self) -> Option<String> {
        self.0.iter_mut().find_map(|o| o.stop_requested())
    }
    fn gait_requested(&mut self) -> Option<GaitParams> {
        // Every observer is asked (each drains its own input); the last request wins.
        self.0.iter_mut().filter_map(|o| o.gait_requested()).last()
    }
}

/// Stage of a trial a cycle was walked in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// Walking the initial (or a fixed) gait.
    Initial,
    /// Adapting.
    Adapt,
    /// Walking the adapted gait.
    Adapted,
}

impl Stage {
    /// Lower-case name, as in logs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Initial => "initial",
            Stage::Adapt => "adapt",
            Stage::Adapted => "adapted",
        }
    }
}

/// The CPG's phase and gait at a tick (`/gait/phase` in a log).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CpgSnapshot {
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

impl CpgSnapshot {
    /// The state of `cpg` now.
    pub fn of(cpg: &TripodCpg) -> Self {
        let phase = cpg.phase();
        let params = cpg.params();
        CpgSnapshot {
            cycle: phase.cycle,
            phase_deg: phase.phase_deg,
            leg_phase_deg: (0..cpg.num_legs()).map(|l| cpg.leg_phase_deg(l)).collect(),
            leg_height_mm: 1e3 * params.leg_height_m,
            stride_mm: 1e3 * params.stride_m,
            frequency_hz: params.frequency_hz,
        }
    }
}

/// One cycle of a trial, for trajectories, tables and figures.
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

/// Means over a window of whole reference cycles, with its cost of transport (paper Eq. 2).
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
    /// Eq. 2 (infinite when the robot did not move forward).
    #[serde(with = "crate::finite")]
    pub cost_of_transport: f64,
}

impl WindowReport {
    /// The report of `means` over cycles `[from, to)` walking `params`, for `robot`.
    pub fn new(
        robot: &RobotDescription,
        cycles: [i64; 2],
        params: &GaitParams,
        means: &WindowMeans,
    ) -> Self {
        WindowReport {
            cycles,
            leg_height_mm: params.leg_height_m * 1e3,
            stride_mm: params.stride_m * 1e3,
            current_a: means.current_a,
            speed_mps: means.speed_m_per_s,
            cost_of_transport: cost_of_transport(
                robot.servo.supply_voltage,
                means.current_a,
                robot.total_mass(),
                means.speed_m_per_s,
            )
            .unwrap_or(f64::INFINITY),
        }
    }
}

/// The controller settings of a trial for `robot`: the close margin, and the robot's supply
/// voltage and mass for the cost of transport.
pub fn controller_config(robot: &RobotDescription) -> ControllerConfig {
    ControllerConfig {
        close_margin_turns: CLOSE_MARGIN_TURNS,
        supply_voltage_v: robot.servo.supply_voltage,
        mass_kg: robot.total_mass(),
    }
}

/// A controller period the loop can run: in (0, 0.1] s.
pub fn check_control_period(period_s: f64) -> Result<(), LabError> {
    if period_s.is_finite() && period_s > 0.0 && period_s <= 0.1 {
        Ok(())
    } else {
        Err(LabError::Spec {
            field: "control_period_s",
            reason: format!("must be in (0, 0.1] s, got {period_s}"),
        })
    }
}

/// What an experiment sees of one tick, before its cycles are closed.
pub struct Tick<'t> {
    /// Plant time at the end of the tick, s (the CPG has advanced to it).
    pub now_s: f64,
    /// What arrived during the tick.
    pub telemetry: &'t Telemetry,
    /// The CPG, for the phase of a timestamp ([`TripodCpg::turns_at`]).
    pub cpg: &'t TripodCpg,
}

/// What an experiment may do when a cycle closes: change the gait, start or stop adapting,
/// read window means.
pub struct GaitControl<'t> {
    cpg: &'t mut TripodCpg,
    controller: &'t mut Controller,
    now_s: f64,
}

impl GaitControl<'_> {
    /// Plant time of the tick, s.
    pub fn now_s(&self) -> f64 {
        self.now_s
    }

    /// The gait's bounds.
    pub fn bounds(&self) -> GaitBounds {
        self.cpg.bounds()
    }

    /// Start adapting from the gait walked now, with a fresh Dual EKF.
    pub fn start_adapting(&mut self, config: DualEkfConfig) -> Result<(), LabError> {
        Ok(self.controller.start_adapting(config, self.cpg)?)
    }

    /// Stop adapting and walk `params`; returns the first cycle that walks them.
    pub fn walk_fixed(&mut self, params: GaitParams) -> Result<i64, LabError> {
        Ok(self.controller.walk_fixed(params, self.cpg)?)
    }

    /// Mean current and speed over cycles `[from, to)` ([`Controller::window_means`]).
    pub fn window_means(&self, from: i64, to: i64) -> Option<WindowMeans> {
        self.controller.window_means(from, to)
    }
}

/// The decisions of one kind of experiment, driven by [`Trial::run`].
pub trait Stages {
    /// A tick ended; `Break` ends the trial before the tick's cycles are closed.
    fn tick(&mut self, tick: &Tick<'_>) -> ControlFlow<()> {
        let _ = tick;
        ControlFlow::Continue(())
    }
    /// The stage cycle `record` is reported in (decided before [`Stages::cycle`] sees it): by
    /// default `adapt` when the Dual EKF updated on it, `initial` otherwise.
    fn stage(&self, record: &CycleRecord) -> Stage {
        if record.update.is_some() {
            Stage::Adapt
        } else {
            Stage::Initial
        }
    }
    /// A cycle closed; `Break` ends the trial at once (later cycles of the tick are not
    /// handed on). By default nothing is done.
    fn cycle(
        &mut self,
        gait: &mut GaitControl<'_>,
        record: &CycleRecord,
        stage: Stage,
    ) -> Result<ControlFlow<()>, LabError> {
        let _ = (gait, record, stage);
        Ok(ControlFlow::Continue(()))
    }
    /// The tick's cycles are handled; `Break` ends the trial.
    fn end_of_tick(&mut self, now_s: f64) -> ControlFlow<()> {
        let _ = now_s;
        ControlFlow::Continue(())
    }
}

/// The plant's error, kept as the source of a [`LabError::Plant`].
pub(crate) fn plant_error<E: std::error::Error + Send + Sync + 'static>(e: E) -> LabError {
    LabError::Plant(Box::new(e))
}

fn drive_error<E: std::error::Error + Send + Sync + 'static>(e: DriveError<E>) -> LabError {
    match e {
        DriveError::Gait(g) => LabError::Gait(g),
        DriveError::Plant(p) => plant_error(p),
    }
}

/// A trial on a plant: the CPG, the controller, the observer, and the tick and sample counts.
pub struct Trial<'a, P: Plant> {
    plant: &'a mut P,
    observer: &'a mut dyn TrialObserver,
    robot: RobotDescription,
    cpg: TripodCpg,
    controller: Controller,
    period_s: f64,
    telemetry: Telemetry,
    ticks: u64,
    samples: u64,
    last_sent: Option<Vec<[f64; 3]>>,
}

impl<'a, P: Plant> Trial<'a, P> {
    /// A trial of `robot` on `plant` that starts with `gait`, ticking every
    /// `control_period_s`, shown to `observer`.
    pub fn new(
        plant: &'a mut P,
        robot: &RobotDescription,
        gait: GaitParams,
        control_period_s: f64,
        observer: &'a mut dyn TrialObserver,
    ) -> Result<Self, LabError> {
        check_control_period(control_period_s)?;
        let cpg = TripodCpg::new(robot, gait, GaitBounds::for_robot(robot))?;
        let controller = Controller::new(controller_config(robot), &cpg, robot.num_legs())?;
        Ok(Trial {
            plant,
            observer,
            robot: robot.clone(),
            cpg,
            controller,
            period_s: control_period_s,
            telemetry: Telemetry::default(),
            ticks: 0,
            samples: 0,
            last_sent: None,
        })
    }

    /// The plant.
    pub fn plant(&mut self) -> &mut P {
        self.plant
    }

    /// The CPG.
    pub fn cpg(&self) -> &TripodCpg {
        &self.cpg
    }

    /// The controller.
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// Start adapting from the gait walked now, with a fresh Dual EKF.
    pub fn start_adapting(&mut self, config: DualEkfConfig) -> Result<(), LabError> {
        Ok(self.controller.start_adapting(config, &self.cpg)?)
    }

    /// Control ticks run so far (every kind).
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Servo samples received so far.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// The goals last sent to the plant, if any were.
    pub fn last_sent(&self) -> Option<&[[f64; 3]]> {
        self.last_sent.as_deref()
    }

    /// One tick of `duration_s`: send `goals` (none: only listen), receive until the tick's
    /// end, show the observer. Returns what arrived.
    pub fn tick_for(
        &mut self,
        goals: Option<Vec<[f64; 3]>>,
        duration_s: f64,
    ) -> Result<&Telemetry, LabError> {
        let now = self.plant.time_s();
        let goals = JointGoals {
            time_s: now,
            positions_rad: goals.unwrap_or_default(),
        };
        if !goals.positions_rad.is_empty() {
            // Counted as sent before the attempt: a write that failed half way may have
            // moved some servos.
            self.last_sent = Some(goals.positions_rad.clone());
            self.plant.send_goals(&goals).map_err(plant_error)?;
        }
        self.telemetry.clear();
        self.plant
            .receive(now + duration_s.max(0.0), &mut self.telemetry)
            .map_err(plant_error)?;
        self.ticks += 1;
        self.samples += self.telemetry.servo.len() as u64;
        self.observer
            .tick(self.plant.time_s(), &goals, &self.telemetry);
        Ok(&self.telemetry)
    }

    /// One control tick with `goals` (none: only listen).
    pub fn tick_with(&mut self, goals: Option<Vec<[f64; 3]>>) -> Result<&Telemetry, LabError> {
        let period = self.period_s;
        self.tick_for(goals, period)
    }

    /// Stand in the CPG's start pose for `settle_s`: one tick of that length, shown to the
    /// observer with the CPG (at phase 0) like every loop tick.
    pub fn settle(&mut self, settle_s: f64) -> Result<(), LabError> {
        let goals = self.cpg.joint_goals()?;
        self.tick_for(Some(goals), settle_s)?;
        let now = self.plant.time_s();
        self.observer.gait_phase(now, &self.cpg);
        Ok(())
    }

    /// Walk with the controller for at most `max_s` of plant time, `stages` deciding; see the
    /// module docs. Returns the ticks run. An error of the plant, the controller or the
    /// stages ends the loop and is returned.
    pub fn run(&mut self, max_s: f64, stages: &mut dyn Stages) -> Result<u64, LabError> {
        let mut failure: Option<LabError> = None;
        let observer = &mut *self.observer;
        let controller = &mut self.controller;
        let samples = &mut self.samples;
        let last_sent = &mut self.last_sent;
        // The goals `drive_until` sends at the start of the next tick.
        let mut upcoming = self.cpg.joint_goals().ok();
        let result = drive_until(
            &mut *self.plant,
            &mut self.cpg,
            self.period_s,
            max_s,
            |cpg, now_s, telemetry| {
                *samples += telemetry.servo.len() as u64;
                if let Some(sent) = upcoming.take() {
                    *last_sent = Some(sent);
                }
                // The CPG has advanced to `now_s`: these are the goals the loop sends next.
                let goals = JointGoals {
                    time_s: now_s,
                    positions_rad: cpg.joint_goals().unwrap_or_default(),
                };
                observer.tick(now_s, &goals, telemetry);
                observer.gait_phase(now_s, cpg);
                upcoming = Some(goals.positions_rad);
                if let Some(reason) = observer.stop_requested() {
                    failure = Some(LabError::Stopped { reason });
                    return ControlFlow::Break(());
                }
                if let Some(params) = observer.gait_requested()
                    && let Err(e) = controller.walk_fixed(params, cpg)
                {
                    failure = Some(e.into());
                    return ControlFlow::Break(());
                }
                let tick = Tick {
                    now_s,
                    telemetry,
                    cpg,
                };
                if stages.tick(&tick).is_break() {
                    return ControlFlow::Break(());
                }
                let records = match controller.on_tick(cpg, now_s, telemetry) {
                    Ok(r) => r,
                    Err(e) => {
                        failure = Some(e.into());
                        return ControlFlow::Break(());
                    }
                };
                for r in &records {
                    let stage = stages.stage(r);
                    observer.cycle(r, stage);
                    let mut gait = GaitControl {
                        cpg: &mut *cpg,
                        controller: &mut *controller,
                        now_s,
                    };
                    match stages.cycle(&mut gait, r, stage) {
                        Ok(ControlFlow::Continue(())) => {}
                        Ok(ControlFlow::Break(())) => return ControlFlow::Break(()),
                        Err(e) => {
                            failure = Some(e);
                            return ControlFlow::Break(());
                        }
                    }
                }
                stages.end_of_tick(now_s)
            },
        );
        match result {
            Ok(ticks) => {
                self.ticks += ticks;
                match failure {
                    Some(e) => Err(e),
                    None => Ok(ticks),
                }
            }
            Err(e) => {
                // The plant failed sending or receiving: the goals of that tick were (perhaps
                // partly) written, so a stop ramps from them.
                if let Some(sent) = upcoming {
                    self.last_sent = Some(sent);
                }
                Err(failure.unwrap_or_else(|| drive_error(e)))
            }
        }
    }

    /// Close every cycle that has ended by now, without waiting for late telemetry (the end
    /// of a walk), showing each to the observer in `stage`.
    pub fn close_ended(&mut self, stage: Stage) -> Vec<CycleRecord> {
        let now = self.plant.time_s();
        let records = self.controller.close_ended(&self.cpg, now);
        for r in &records {
            self.observer.cycle(r, stage);
        }
        records
    }

    /// The window report of cycles `[from, to)` walked with `params`; an error when the
    /// plant gave no ground truth (speed) for it.
    pub fn window(
        &self,
        from: i64,
        to: i64,
        params: &GaitParams,
    ) -> Result<WindowReport, LabError> {
        let means = self
            .controller
            .window_means(from, to)
            .ok_or(LabError::NoGroundTruth)?;
        Ok(WindowReport::new(&self.robot, [from, to], params, &means))
    }
}
