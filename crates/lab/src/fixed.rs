//! Fixed-gait walks measured the way the adaptation trial measures its windows: what the
//! §4.2 characterisation sweep and the optimum search ([`crate::experiments`]) are made of.
//!
//! Every fixed walk ([`FixedWalk`]) settles, walks up to its first measured cycle (cycle 0
//! starts from standing), then measures `cycles` whole reference cycles through the trial
//! kernel ([`crate::trial`]) the adapter uses: per-cycle characteristics, and over the window
//! the mean current, ground-truth speed and c_T (Eq. 2). So the optimum's c_T and the adapted
//! window's c_T are the same measurement.

use std::ops::ControlFlow;

use serde::{Deserialize, Serialize};
use terrastride_core::characteristics::{Characteristic, PerCharacteristic};
use terrastride_gait::controller::CycleRecord;
use terrastride_gait::cpg::GaitParams;
use terrastride_gait::plant::Plant;
use terrastride_gait::robot::RobotDescription;

use crate::LabError;
use crate::trial::{
    DEFAULT_CONTROL_PERIOD_S, GaitControl, Stage, Stages, TrajectoryPoint, Trial, TrialObserver,
    WindowReport,
};

/// A fixed-gait walk and the window it measures.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FixedWalk {
    /// The gait.
    pub params: GaitParams,
    /// Standing time first, s.
    pub settle_s: f64,
    /// First reference cycle of the window (at least 1: cycle 0 starts from standing).
    pub first_cycle: u32,
    /// Cycles in the window (at least 2).
    pub cycles: u32,
    /// Controller period, s.
    pub control_period_s: f64,
}

impl FixedWalk {
    /// `cycles` cycles of `params` from cycle `first_cycle`, after `settle_s` standing, at the
    /// default control period.
    pub fn new(params: GaitParams, settle_s: f64, first_cycle: u32, cycles: u32) -> Self {
        FixedWalk {
            params,
            settle_s,
            first_cycle,
            cycles,
            control_period_s: DEFAULT_CONTROL_PERIOD_S,
        }
    }

    /// The window's reference cycles `[from, to)`.
    pub fn window(&self) -> [i64; 2] {
        let from = i64::from(self.first_cycle.max(1));
        [from, from + i64::from(self.cycles)]
    }
}

/// A fixed-gait walk's measurement.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FixedReport {
    /// The window.
    pub window: WindowReport,
    /// The window's cycles.
    pub cycles: Vec<TrajectoryPoint>,
    /// Per characteristic over the window's cycles: mean, sample standard deviation across
    /// cycles, cycles with a value, servo samples behind them.
    pub summary: PerCharacteristic<Option<Summary>>,
}

/// Mean and spread of a characteristic over cycles.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Mean over cycles.
    pub mean: f64,
    /// Standard deviation across cycles.
    pub sd: f64,
    /// Cycles with a value.
    pub cycles: u32,
    /// Servo samples behind the values.
    pub samples: u64,
}

/// The stage logic of a fixed walk: collect the window's cycles, stop when it is complete.
struct FixedStages {
    window: [i64; 2],
    points: Vec<TrajectoryPoint>,
    samples: PerCharacteristic<u64>,
    done: bool,
}

impl Stages for FixedStages {
    fn cycle(
        &mut self,
        _: &mut GaitControl<'_>,
        r: &CycleRecord,
        stage: Stage,
    ) -> Result<ControlFlow<()>, LabError> {
        let [from, to] = self.window;
        if r.cycle >= from && r.cycle < to {
            for c in Characteristic::ALL {
                if let Some(e) = r.characteristics.robot.get(c) {
                    *self.samples.get_mut(c) += e.samples;
                }
            }
            self.points.push(TrajectoryPoint::of(r, stage));
        }
        if r.cycle >= to - 1 {
            self.done = true;
            return Ok(ControlFlow::Break(()));
        }
        Ok(ControlFlow::Continue(()))
    }
}

/// Walk `walk` on `plant` and measure its window, showing every tick and every cycle (stage
/// `initial`) to `observer` ([`crate::trial::NoObserver`] for none).
pub fn walk_fixed<P: Plant>(
    plant: &mut P,
    robot: &RobotDescription,
    walk: &FixedWalk,
    observer: &mut dyn TrialObserver,
) -> Result<FixedReport, LabError> {
    if walk.cycles < 2 {
        return Err(LabError::Spec {
            field: "cycles",
            reason: format!("a window needs at least 2 cycles, got {}", walk.cycles),
        });
    }
    let mut trial = Trial::new(plant, robot, walk.params, walk.control_period_s, observer)?;
    trial.settle(walk.settle_s)?;
    let [from, to] = walk.window();
    let mut stages = FixedStages {
        window: [from, to],
        points: Vec::new(),
        samples: PerCharacteristic::from_fn(|_| 0u64),
        done: false,
    };
    let max_s = f64::from(walk.first_cycle + walk.cycles + 3) / walk.params.frequency_hz;
    trial.run(max_s, &mut stages)?;
    if !stages.done {
        return Err(LabError::Incomplete {
            max_duration_s: max_s,
        });
    }
    let window = trial.window(from, to, &walk.params)?;
    let points = stages.points;
    let summary = PerCharacteristic::from_fn(|c| {
        let v: Vec<f64> = points
            .iter()
            .filter_map(|p| *p.characteristics.get(c))
            .collect();
        summarise(&v).map(|(mean, sd)| Summary {
            mean,
            sd,
            cycles: v.len() as u32,
            samples: *stages.samples.get(c),
        })
    });
    Ok(FixedReport {
        window,
        cycles: points,
        summary,
    })
}

/// Mean and sample standard deviation (0 for one value); `None` for none.
pub fn summarise(v: &[f64]) -> Option<(f64, f64)> {
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sd = if v.len() > 1 {
        (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    Some((mean, sd))
}
