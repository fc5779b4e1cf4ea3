//! [`replay`]: a log re-run through the trial code over a [`ReplayPlant`], every cycle record
//! (and every sweep trial's measurement) compared with the log's, bit for bit.

use std::path::Path;

use serde::Serialize;
use terrastride_gait::controller::CycleRecord;
use terrastride_gait::plant::{JointGoals, Plant, Telemetry};
use terrastride_gait::robot::RobotDescription;

use super::{LOG_VERSION, LogHeader, ReplayError, TrialLog, read_log};
use crate::adapt::{AdaptReport, AdaptSpec, run_trial};
use crate::experiments::{
    CharacteriseReport, CharacteriseSpec, SweepTrial, TerrainClass, characterise_report,
    sweep_trials,
};
use crate::fixed::walk_fixed;
use crate::trial::{Stage, TrialObserver};

/// A plant that replays recorded telemetry tick by tick (goals are ignored).
pub struct ReplayPlant {
    ticks: std::vec::IntoIter<(f64, Telemetry)>,
    time_s: f64,
    /// Ticks not yet replayed (shared, so a stop rule can watch it while the loop runs).
    remaining: std::sync::Arc<std::sync::atomic::AtomicUsize>,
}

/// The log ran out or went out of step with the loop.
#[derive(Debug, thiserror::Error)]
pub enum ReplayPlantError {
    /// No more ticks.
    #[error("the log ends at {0:.3} s, before the trial did")]
    Exhausted(f64),
    /// The loop asked for a time the log does not have next.
    #[error("the loop asked for {asked:.6} s but the next logged tick ends at {logged:.6} s")]
    OutOfStep {
        /// Requested.
        asked: f64,
        /// Logged.
        logged: f64,
    },
}

impl ReplayPlant {
    /// Replay `ticks`.
    pub fn new(ticks: Vec<(f64, Telemetry)>) -> Self {
        ReplayPlant {
            remaining: std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(ticks.len())),
            ticks: ticks.into_iter(),
            time_s: 0.0,
        }
    }
}

impl Plant for ReplayPlant {
    type Error = ReplayPlantError;

    fn time_s(&self) -> f64 {
        self.time_s
    }

    fn send_goals(&mut self, _goals: &JointGoals) -> Result<(), ReplayPlantError> {
        Ok(())
    }

    fn receive(&mut self, until_s: f64, telemetry: &mut Telemetry) -> Result<(), ReplayPlantError> {
        let Some((end, t)) = self.ticks.next() else {
            return Err(ReplayPlantError::Exhausted(self.time_s));
        };
        self.remaining
            .store(self.ticks.len(), std::sync::atomic::Ordering::Relaxed);
        // The simulator stops within half a step of the asked time.
        if (end - until_s).abs() > 1e-3 {
            return Err(ReplayPlantError::OutOfStep {
                asked: until_s,
                logged: end,
            });
        }
        self.time_s = end;
        telemetry.servo.extend(t.servo);
        telemetry.bus_current.extend(t.bus_current);
        telemetry.ground_truth.extend(t.ground_truth);
        Ok(())
    }
}

/// A replay of an `adapt` log and its comparison with the log.
#[derive(Clone, Debug, Serialize)]
pub struct ReplayReport {
    /// The header of the log.
    pub header: LogHeader,
    /// The trial as replayed.
    pub report: AdaptReport,
    /// Cycle records in the log.
    pub logged_cycles: usize,
    /// Of those, replayed bit-identically (every field, every float).
    pub identical_cycles: usize,
    /// The first cycle that differs, if any.
    pub first_difference: Option<i64>,
}

/// A replay of a `run` log (a robot on its bus) through [`crate::robot::run_robot`].
#[derive(Clone, Debug, Serialize)]
pub struct RunReplay {
    /// The header of the log.
    pub header: LogHeader,
    /// The run as replayed.
    pub report: crate::robot::RobotRunReport,
    /// Cycle records in the log.
    pub logged_cycles: usize,
    /// Of those, replayed bit-identically.
    pub identical_cycles: usize,
    /// The first cycle that differs, if any.
    pub first_difference: Option<i64>,
}

/// A replay of a `characterise` log: every trial walked again over its logged telemetry.
#[derive(Clone, Debug, Serialize)]
pub struct CharacteriseReplay {
    /// The header of the log.
    pub header: LogHeader,
    /// The sweep as replayed (its trends from the replayed trials).
    pub report: CharacteriseReport,
    /// Trials the header's sweep plans.
    pub planned_trials: usize,
    /// Trials in the log.
    pub logged_trials: usize,
    /// Of those, whose replayed measurement (window, cycles, summary) equals the logged one.
    pub identical_trials: usize,
    /// Cycle records in the log.
    pub logged_cycles: usize,
    /// Of those, replayed bit-identically.
    pub identical_cycles: usize,
    /// The first `(trial index, cycle)` that differs, if any.
    pub first_difference: Option<(u32, i64)>,
}

/// What [`replay`] replayed.
#[derive(Clone, Debug, Serialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Replayed {
    /// An `adapt` log.
    Adapt(ReplayReport),
    /// A `characterise` log.
    Characterise(CharacteriseReplay),
    /// A `run` log.
    Run(RunReplay),
}

impl Replayed {
    /// The header of the log.
    pub fn header(&self) -> &LogHeader {
        match self {
            Replayed::Adapt(r) => &r.header,
            Replayed::Characterise(r) => &r.header,
            Replayed::Run(r) => &r.header,
        }
    }

    /// `(identical, logged)` cycle records.
    pub fn cycles(&self) -> (usize, usize) {
        match self {
            Replayed::Adapt(r) => (r.identical_cycles, r.logged_cycles),
            Replayed::Characterise(r) => (r.identical_cycles, r.logged_cycles),
            Replayed::Run(r) => (r.identical_cycles, r.logged_cycles),
        }
    }

    /// Whether everything logged came out identical (and, for a sweep, every planned trial
    /// is in the log).
    pub fn identical(&self) -> bool {
        let (same, logged) = self.cycles();
        same == logged
            && match self {
                Replayed::Adapt(r) => r.first_difference.is_none(),
                Replayed::Run(r) => r.first_difference.is_none(),
                Replayed::Characterise(r) => {
                    r.first_difference.is_none()
                        && r.identical_trials == r.logged_trials
                        && r.logged_trials == r.planned_trials
                }
            }
    }
}

struct Collect(Vec<(Stage, CycleRecord)>);
impl TrialObserver for Collect {
    fn cycle(&mut self, record: &CycleRecord, stage: Stage) {
        self.0.push((stage, record.clone()));
    }
}

/// Identical records, and the cycle of the first difference (−1: the replay has fewer).
fn compare_cycles(
    logged: &[(Stage, CycleRecord)],
    seen: &[(Stage, CycleRecord)],
) -> (usize, Option<i64>) {
    let mut identical = 0;
    let mut first_difference = None;
    for (i, logged) in logged.iter().enumerate() {
        match seen.get(i) {
            Some(r) if r == logged => identical += 1,
            _ => {
                first_difference.get_or_insert(logged.1.cycle);
            }
        }
    }
    if seen.len() != logged.len() && first_difference.is_none() {
        first_difference = Some(seen.get(logged.len()).map_or(-1, |r| r.1.cycle));
    }
    (identical, first_difference)
}

/// Replay an `adapt`, `characterise` or `run` log through the trial code and compare every cycle
/// (and every sweep trial's measurement) with the log. A `walk` log is refused: it is for
/// viewing.
pub fn replay(path: &Path) -> Result<Replayed, ReplayError> {
    let (log, damage) = read_log(path);
    if let Some(e) = damage {
        return Err(e);
    }
    let header = log.header.clone().ok_or_else(|| ReplayError::NoHeader {
        path: path.to_path_buf(),
    })?;
    if header.format != "terrastride" || header.version != LOG_VERSION {
        return Err(ReplayError::UnknownFormat {
            path: path.to_path_buf(),
            format: header.format,
            version: header.version,
            kind: header.kind,
            supported: LOG_VERSION,
        });
    }
    match (
        header.kind.as_str(),
        header.spec.clone(),
        header.sweep.clone(),
    ) {
        ("adapt", Some(spec), _) => replay_adapt(path, header, &spec, log).map(Replayed::Adapt),
        ("characterise", _, Some(sweep)) => {
            replay_characterise(path, header, &sweep, log).map(Replayed::Characterise)
        }
        ("run", _, _) if header.run.is_some() => replay_run(path, header, log).map(Replayed::Run),
        _ => Err(ReplayError::NotReplayable {
            path: path.to_path_buf(),
            kind: header.kind,
        }),
    }
}

fn replay_adapt(
    path: &Path,
    header: LogHeader,
    spec: &AdaptSpec,
    log: TrialLog,
) -> Result<ReplayReport, ReplayError> {
    let robot = RobotDescription::phantomx();
    let mut plant = ReplayPlant::new(log.ticks);
    let mut seen = Collect(Vec::new());
    let report = run_trial(&mut plant, &robot, spec, &mut seen, |_| {}).map_err(|source| {
        ReplayError::Trial {
            path: path.to_path_buf(),
            source,
        }
    })?;
    let (identical_cycles, first_difference) = compare_cycles(&log.cycles, &seen.0);
    Ok(ReplayReport {
        header,
        report,
        logged_cycles: log.cycles.len(),
        identical_cycles,
        first_difference,
    })
}

/// The run's stop came from outside (Ctrl-C, a fault) at a tick the log does not say; but the
/// stop stage's length follows from the spec, so the replay ends its walk when only that many
/// ticks are left in the log. (A stop stage abandoned by a second Ctrl-C is shorter: such a
/// log replays identically up to its last few cycles.)
fn replay_run(path: &Path, header: LogHeader, log: TrialLog) -> Result<RunReplay, ReplayError> {
    let spec = header
        .run
        .clone()
        .unwrap_or_else(|| crate::robot::RobotRunSpec::new(false));
    let robot = header
        .robot
        .clone()
        .unwrap_or_else(RobotDescription::phantomx);
    let period = spec.control_period_s;
    let stop_ticks = (spec.stop_ramp_s / period).ceil().max(1.0) as usize
        + (spec.hold_s / period).round() as usize;
    let mut plant = ReplayPlant::new(log.ticks);
    let remaining = plant.remaining.clone();
    let mut seen = Collect(Vec::new());
    let mut stop = |_now_s: f64, stage: crate::robot::RunStage| {
        let left = remaining.load(std::sync::atomic::Ordering::Relaxed);
        (stage != crate::robot::RunStage::Stopping && left <= stop_ticks)
            .then(|| "the log's walk ends here".to_string())
    };
    let report = crate::robot::run_robot(&mut plant, &robot, &spec, &mut seen, &mut stop, |_| {})
        .map_err(|source| ReplayError::Trial {
        path: path.to_path_buf(),
        source,
    })?;
    let (identical_cycles, first_difference) = compare_cycles(&log.cycles, &seen.0);
    Ok(RunReplay {
        header,
        report,
        logged_cycles: log.cycles.len(),
        identical_cycles,
        first_difference,
    })
}

fn replay_characterise(
    path: &Path,
    header: LogHeader,
    sweep: &CharacteriseSpec,
    log: TrialLog,
) -> Result<CharacteriseReplay, ReplayError> {
    let robot = RobotDescription::phantomx();
    let mut trials = Vec::with_capacity(log.trials.len());
    let (mut identical_trials, mut identical_cycles) = (0, 0);
    let mut first_difference = None;
    for (i, t) in log.trials.iter().enumerate() {
        let next = log.trials.get(i + 1);
        let ticks = log
            .ticks
            .get(t.first_tick..next.map_or(log.ticks.len(), |n| n.first_tick));
        let cycles = log
            .cycles
            .get(t.first_cycle..next.map_or(log.cycles.len(), |n| n.first_cycle));
        let (Some(ticks), Some(cycles)) = (ticks, cycles) else {
            return Err(ReplayError::TrialOutOfLog {
                path: path.to_path_buf(),
                trial: t.start.index,
                first_tick: t.first_tick,
                first_cycle: t.first_cycle,
                ticks: log.ticks.len(),
                cycles: log.cycles.len(),
            });
        };
        let mut plant = ReplayPlant::new(ticks.to_vec());
        let mut seen = Collect(Vec::new());
        let s = &t.start;
        let report = walk_fixed(&mut plant, &robot, &s.walk(), &mut seen).map_err(|source| {
            ReplayError::Trial {
                path: path.to_path_buf(),
                source,
            }
        })?;
        let (same, first) = compare_cycles(cycles, &seen.0);
        identical_cycles += same;
        if let Some(c) = first {
            first_difference.get_or_insert((s.index, c));
        }
        let trial = SweepTrial {
            sweep: s.sweep,
            value_mm: s.value_mm,
            report,
        };
        if log.results.get(i) == Some(&trial) {
            identical_trials += 1;
        }
        trials.push(trial);
    }
    // The class the header gives; for a header without one, the built-in terrain's of that name.
    let class = header
        .terrain_class
        .or_else(|| {
            terrastride_sim::terrain::Terrain::builtin(&header.terrain)
                .ok()
                .map(|t| TerrainClass::of(&t))
        })
        .unwrap_or(TerrainClass::Even);
    Ok(CharacteriseReplay {
        report: characterise_report(&header.terrain, class, header.seed, sweep, trials),
        header,
        planned_trials: sweep_trials(sweep).len(),
        logged_trials: log.trials.len(),
        identical_trials,
        logged_cycles: log.cycles.len(),
        identical_cycles,
        first_difference,
    })
}
