//! The closed loop of the paper's Figure 4, written once for every plant: telemetry → gait
//! phase → per-cycle characteristics → Dual EKF → gait parameters → CPG → joint goals.
//!
//! [`Controller::on_tick`] is called by [`crate::plant::drive`] (or any loop) after every
//! control tick with what the plant delivered. It
//!
//! 1. phases every servo sample from the CPG's exact reference phase at the sample's own
//!    timestamp (`turns(t) = turns_now − f·(now − t)`, the step frequency being constant
//!    between ticks) and bins it ([`PhaseBinner`]);
//! 2. meters energy and progress per **half** reference cycle: mean bus current, and the first
//!    ground-truth body pose of each half cycle (speed over a half cycle is the displacement
//!    between the first poses of consecutive half cycles, along the heading at the first);
//! 3. closes reference cycle `k` once the phase is [`ControllerConfig::close_margin_turns`]
//!    past its end (late telemetry), giving a [`CycleRecord`];
//! 4. when adapting, feeds the cycle to the [`DualEkf`] and sets its command on the CPG.
//!
//! # Which parameters a cycle walked
//! The CPG latches L_H and S_L once per *leg* cycle (see [`crate::cpg`]), and the binner's
//! reference cycle `k` is made of each leg's cycle `k`, which for the second tripod starts
//! half a cycle before the reference's. Parameters set while the reference is in `[k, k+½)`
//! therefore govern every leg from cycle `k + 1`
//! ([`TripodCpg::first_cycle_governed_by_new_params`]); a cycle closes at `k + 1 + margin`,
//! so the command computed from cycle `k` is walked in cycle `k + 2`. The controller keeps the
//! schedule and reports, for every cycle, the one parameter set all its legs walked. That
//! one-cycle pipeline delay is the price of never mixing two gaits in one observation.
//!
//! # Cost of transport of a cycle
//! The per-cycle cost of transport fed to the `cot` objective is `c_T = V·Ī/(m·g·v)`
//! (paper Eq. 2) over the first half of reference cycle `k`, `[k, k+½)`, Ī the mean bus
//! current and v the body's ground-truth speed: it is the only interval in which every leg
//! walks cycle `k`'s parameters (the second tripod starts its cycle `k + 1` at `k + ½`). It
//! is a consistent, not an absolute, measure: the two halves of a tripod cycle need not draw
//! the same current (the tripods are not mirror images), so its c_T differs from the
//! whole-cycle one by a nearly constant factor, which moves no optimum. Measured against the
//! whole cycle `[k, k+1)` (a quarter of its leg-time walks the next gait while adapting), over
//! 5 seeds × 4 terrains: the whole cycle brought mulch's worst gap to optimum from 10.6 % to
//! 2.1 %, but left two trials (concrete, grass) unconverged after 45 s where the half cycle
//! converged all but one. A plant without ground truth gives no per-cycle c_T (hardware would
//! use leg odometry; not built).
//! Whole-window means for Eq. 3 come from [`Controller::window_means`].
//!
//! Nothing here reads a clock or a file: time is the plant's, passed in.

use std::collections::{BTreeMap, VecDeque};

use serde::{Deserialize, Serialize};
use terrastride_core::binner::{BinnerConfig, BinnerError, CycleCharacteristics, PhaseBinner};
use terrastride_core::characteristics::{Characteristic, PerCharacteristic};
use terrastride_core::cot::{WindowMeans, cost_of_transport};
use terrastride_core::dual_ekf::{
    ConfigError, CycleObservation, CycleUpdate, DualEkf, DualEkfConfig, Measurement,
};
use terrastride_core::phase::GaitPhase;

use crate::cpg::{GaitParams, TripodCpg};
use crate::plant::Telemetry;

/// Settings of the [`Controller`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControllerConfig {
    /// A reference cycle is closed this many cycles after its end (covers telemetry latency).
    pub close_margin_turns: f64,
    /// Supply voltage for the cost of transport, V.
    pub supply_voltage_v: f64,
    /// Robot mass for the cost of transport, kg.
    pub mass_kg: f64,
}

/// Energy and progress over an interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnergySample {
    /// Mean bus current, A.
    pub mean_current_a: f64,
    /// Body speed along the heading, m/s (ground truth).
    pub speed_mps: f64,
    /// Cost of transport `V·I/(m·g·v)` (Eq. 2); `None` when the speed is not positive.
    pub cost_of_transport: Option<f64>,
}

/// What one reference gait cycle gave.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CycleRecord {
    /// Reference cycle index.
    pub cycle: i64,
    /// Plant time when the cycle was closed, s.
    pub closed_at_s: f64,
    /// The parameters every leg walked in this cycle.
    pub walked: GaitParams,
    /// The characteristics of the cycle (robot and per leg).
    pub characteristics: CycleCharacteristics,
    /// Current, speed and c_T over the first, clean half of the cycle (see the module docs).
    pub energy: Option<EnergySample>,
    /// The Dual EKF's answer when the cycle was used for adaptation.
    pub update: Option<CycleUpdate>,
}

/// Why the controller could not be built or started.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    /// The binner refused its configuration.
    #[error(transparent)]
    Binner(#[from] BinnerError),
    /// The Dual EKF refused its configuration.
    #[error(transparent)]
    DualEkf(#[from] ConfigError),
    /// The gait parameters the EKF commanded were refused by the CPG (a bug: the EKF keeps
    /// them inside the same bounds).
    #[error(transparent)]
    Gait(#[from] crate::error::GaitError),
}

#[derive(Clone, Copy, Debug, Default)]
struct HalfCycle {
    current_sum_a: f64,
    current_n: u32,
    first_pose: Option<(f64, [f64; 3], f64)>,
}

/// Half cycles kept for window means (about two hours at 1 Hz).
const MAX_HALF_CYCLES: usize = 16_384;

/// The adaptive controller; see the module docs.
#[derive(Clone, Debug)]
pub struct Controller {
    config: ControllerConfig,
    binner: PhaseBinner,
    ekf: Option<DualEkf>,
    adapting: bool,
    /// `(first cycle, parameters)`, increasing in cycle.
    schedule: VecDeque<(i64, GaitParams)>,
    halves: BTreeMap<i64, HalfCycle>,
    closed_through: i64,
}

fn to_mm(p: &GaitParams) -> [f64; 2] {
    [p.leg_height_m * 1e3, p.stride_m * 1e3]
}

impl Controller {
    /// A controller for the gait `cpg` walks now (not adapting until
    /// [`Controller::start_adapting`]).
    pub fn new(
        config: ControllerConfig,
        cpg: &TripodCpg,
        legs: usize,
    ) -> Result<Self, ControllerError> {
        let offsets_deg = (0..legs)
            .map(|l| 360.0 * cpg.leg_offset_cycles(l))
            .collect();
        let binner = PhaseBinner::new(BinnerConfig::new(offsets_deg))?;
        let mut schedule = VecDeque::new();
        schedule.push_back((i64::MIN, cpg.params()));
        Ok(Controller {
            config,
            binner,
            ekf: None,
            adapting: false,
            schedule,
            halves: BTreeMap::new(),
            closed_through: -1,
        })
    }

    /// The binner (for its counters).
    pub fn binner(&self) -> &PhaseBinner {
        &self.binner
    }

    /// The Dual EKF, once adaptation has started.
    pub fn dual_ekf(&self) -> Option<&DualEkf> {
        self.ekf.as_ref()
    }

    /// Whether cycles are being fed to the Dual EKF.
    pub fn is_adapting(&self) -> bool {
        self.adapting
    }

    /// Start adapting from the gait the CPG walks now, with a fresh Dual EKF.
    pub fn start_adapting(
        &mut self,
        ekf_config: DualEkfConfig,
        cpg: &TripodCpg,
    ) -> Result<(), ControllerError> {
        self.ekf = Some(DualEkf::new(ekf_config, &to_mm(&cpg.params()))?);
        self.adapting = true;
        Ok(())
    }

    /// Stop adapting and walk `params` from now on (the adapted nominal gait, say). Returns
    /// the first cycle that walks them.
    pub fn walk_fixed(
        &mut self,
        params: GaitParams,
        cpg: &mut TripodCpg,
    ) -> Result<i64, ControllerError> {
        self.adapting = false;
        self.set_params(params, cpg)
    }

    fn set_params(
        &mut self,
        params: GaitParams,
        cpg: &mut TripodCpg,
    ) -> Result<i64, ControllerError> {
        cpg.set_params(params)?;
        let first = cpg.first_cycle_governed_by_new_params() as i64;
        while self.schedule.back().is_some_and(|&(c, _)| c >= first) {
            self.schedule.pop_back();
        }
        self.schedule.push_back((first, params));
        Ok(first)
    }

    /// The parameters every leg walked (or will walk) in reference cycle `cycle`, for the
    /// cycles not closed yet (the schedule of closed cycles is forgotten as they close).
    pub fn params_of_cycle(&self, cycle: i64) -> GaitParams {
        self.schedule
            .iter()
            .rev()
            .find(|&&(c, _)| c <= cycle)
            .map_or(self.schedule[0].1, |&(_, p)| p)
    }

    /// Mean current and speed over whole reference cycles `[from, to)`, from the half-cycle
    /// meters (paper Eq. 3's windows). `None` if the window is empty or has no ground truth.
    pub fn window_means(&self, from: i64, to: i64) -> Option<WindowMeans> {
        if to <= from {
            return None;
        }
        let (h0, h1) = (2 * from, 2 * to);
        let (mut sum, mut n) = (0.0, 0u64);
        for (_, h) in self.halves.range(h0..h1) {
            sum += h.current_sum_a;
            n += u64::from(h.current_n);
        }
        let speed = self.speed_between(h0, h1)?;
        (n > 0).then(|| WindowMeans {
            current_a: sum / n as f64,
            speed_m_per_s: speed,
        })
    }

    fn speed_between(&self, h0: i64, h1: i64) -> Option<f64> {
        let (t0, p0, yaw0) = self.halves.get(&h0)?.first_pose?;
        let (t1, p1, _) = self.halves.get(&h1)?.first_pose?;
        let dt = t1 - t0;
        (dt > 0.0).then(|| ((p1[0] - p0[0]) * yaw0.cos() + (p1[1] - p0[1]) * yaw0.sin()) / dt)
    }

    fn energy_of_cycle(&self, cycle: i64) -> Option<EnergySample> {
        let h = self.halves.get(&(2 * cycle))?;
        if h.current_n == 0 {
            return None;
        }
        let mean_current_a = h.current_sum_a / f64::from(h.current_n);

        let speed_mps = self.speed_between(2 * cycle, 2 * cycle + 1)?;
        Some(EnergySample {
            mean_current_a,
            speed_mps,
            cost_of_transport: cost_of_transport(
                self.config.supply_voltage_v,
                mean_current_a,
                self.config.mass_kg,
                speed_mps,
            )
            .ok(),
        })
    }

    /// Process what arrived during the tick that ended at plant time `now_s`, with the CPG
    /// already advanced to `now_s`. Returns the cycles closed by this tick, oldest first.
    pub fn on_tick(
        &mut self,
        cpg: &mut TripodCpg,
        now_s: f64,
        telemetry: &Telemetry,
    ) -> Result<Vec<CycleRecord>, ControllerError> {
        let turns_at = |t: f64| cpg.turns_at(now_s, t);
        let turns_now = turns_at(now_s);
        for s in &telemetry.servo {
            // Rejections are counted by the binner; none of them stops the loop.
            let _ = self
                .binner
                .push(s, GaitPhase::from_turns(turns_at(s.time_s)));
        }
        for c in &telemetry.bus_current {
            let turns = turns_at(c.time_s);
            if turns.is_finite() && c.bus_current_a.is_finite() {
                let h = self.halves.entry((2.0 * turns).floor() as i64).or_default();
                h.current_sum_a += c.bus_current_a;
                h.current_n += 1;
            }
        }
        for g in &telemetry.ground_truth {
            let turns = turns_at(g.time_s);
            if turns.is_finite() {
                let h = self.halves.entry((2.0 * turns).floor() as i64).or_default();
                h.first_pose
                    .get_or_insert((g.time_s, g.body_position_in_world_m, g.body_yaw_rad));
            }
        }
        while self.halves.len() > MAX_HALF_CYCLES {
            self.halves.pop_first();
        }
        let done = (turns_now - self.config.close_margin_turns).floor() as i64 - 1;
        let mut out = Vec::new();
        if done > self.closed_through {
            for characteristics in self.binner.close_through(done) {
                let cycle = characteristics.cycle;
                let walked = self.params_of_cycle(cycle);
                let energy = self.energy_of_cycle(cycle);
                let update = if self.adapting && cycle >= 1 {
                    self.adapt(cpg, walked, &characteristics, energy)?
                } else {
                    None
                };
                out.push(CycleRecord {
                    cycle,
                    closed_at_s: now_s,
                    walked,
                    characteristics,
                    energy,
                    update,
                });
            }
            self.closed_through = done;
            self.forget_closed_schedule();
        }
        Ok(out)
    }

    /// Drop the schedule entries no cycle still to close can need: all but the last one that
    /// starts at or before the next cycle to close (a long adaptive run would otherwise keep
    /// one entry per cycle).
    fn forget_closed_schedule(&mut self) {
        let next = self.closed_through.saturating_add(1);
        while self.schedule.len() > 1 && self.schedule[1].0 <= next {
            self.schedule.pop_front();
        }
    }

    /// Close every reference cycle that has ended by `now_s` (the CPG advanced to it) and is
    /// not closed yet, without waiting for the close margin: the end of a run or a log, when
    /// no more telemetry will come. The filter is not fed (the run is over). Returns the
    /// cycles closed, oldest first.
    pub fn close_ended(&mut self, cpg: &TripodCpg, now_s: f64) -> Vec<CycleRecord> {
        let done = cpg.turns_at(now_s, now_s).floor() as i64 - 1;
        let mut out = Vec::new();
        if done > self.closed_through {
            for characteristics in self.binner.close_through(done) {
                let cycle = characteristics.cycle;
                out.push(CycleRecord {
                    cycle,
                    closed_at_s: now_s,
                    walked: self.params_of_cycle(cycle),
                    energy: self.energy_of_cycle(cycle),
                    characteristics,
                    update: None,
                });
            }
            self.closed_through = done;
            self.forget_closed_schedule();
        }
        out
    }

    fn adapt(
        &mut self,
        cpg: &mut TripodCpg,
        walked: GaitParams,
        c: &CycleCharacteristics,
        energy: Option<EnergySample>,
    ) -> Result<Option<CycleUpdate>, ControllerError> {
        let Some(ekf) = self.ekf.as_mut() else {
            return Ok(None);
        };
        let walked_mm = to_mm(&walked);
        let characteristics = PerCharacteristic::from_fn(|k: Characteristic| {
            c.robot.get(k).map(|e| Measurement {
                value: e.value,
                sigma: None,
            })
        });
        let cot = energy
            .and_then(|e| e.cost_of_transport)
            .map(|value| Measurement { value, sigma: None });
        let update = ekf.step(&CycleObservation {
            walked_mm: &walked_mm,
            characteristics,
            cot,
        });
        // The EKF keeps the command inside the same bounds in mm; clamp away the rounding of
        // the unit change so the CPG never refuses it.
        let b = cpg.bounds();
        let p = GaitParams {
            leg_height_m: (update.command_mm[0] * 1e-3).clamp(b.leg_height_m[0], b.leg_height_m[1]),
            stride_m: (update.command_mm[1] * 1e-3).clamp(b.stride_m[0], b.stride_m[1]),
            frequency_hz: walked.frequency_hz,
        };
        self.set_params(p, cpg)?;
        Ok(Some(update))
    }
}
