//! Terrain changes, beyond the paper (which assumes the terrain stays the same): walk a course
//! of patches while adapting, detect each change from the characteristics, re-adapt, and
//! measure how long detection and re-convergence took.
//!
//! # Detection
//! Once the Dual EKF has converged, the gait is steady up to the dither floor (±3 % of the
//! range), so the characteristics are stationary on one terrain. For resistance and sinkage
//! (the two that separate the built-in terrains most) the detector takes the mean and
//! standard deviation of `ln z` over the first [`CourseSpec::baseline_cycles`] cycles after
//! convergence, then freezes them (a crossing, leg by leg, must not inflate them); a change is declared when *both* of two consecutive
//! cycles put either characteristic more than `max(k·σ, floor)` away from its mean in log
//! space (k = [`CourseSpec::threshold_sd`], floor = [`CourseSpec::threshold_log`]). Then a fresh
//! Dual EKF starts from the current nominal gait (models forgotten, dither back at 10 %).
//! While adapting, the gait itself moves the characteristics, so detection is off.

use std::ops::ControlFlow;

use serde::{Deserialize, Serialize};
use terrastride_core::characteristics::Characteristic;
use terrastride_core::dual_ekf::{DualEkfConfig, Objective};
use terrastride_gait::controller::CycleRecord;
use terrastride_gait::cpg::{GaitBounds, GaitParams};
use terrastride_gait::plant::Plant;
use terrastride_gait::robot::RobotDescription;
use terrastride_sim::terrain::Terrain;

use crate::LabError;
use crate::adapt::ekf_config;
use crate::trial::{
    DEFAULT_CONTROL_PERIOD_S, GaitControl, NoObserver, Stage, Stages, Tick, Trial, TrialObserver,
};

/// A course walk with adaptation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CourseSpec {
    /// Built-in terrains in course order.
    pub patches: Vec<String>,
    /// Length of each patch but the last, m.
    pub patch_m: f64,
    /// The gait walked first.
    pub initial: GaitParams,
    /// Cycles of steady walking that form a detector baseline.
    pub baseline_cycles: usize,
    /// Detection threshold in baseline standard deviations of `ln z`.
    pub threshold_sd: f64,
    /// Smallest detection threshold in `ln z` (0.2 ≈ a 22 % change).
    pub threshold_log: f64,
    /// Plant time limit, s.
    pub max_duration_s: f64,
    /// Standing time before walking, s.
    #[serde(default = "default_settle_s")]
    pub settle_s: f64,
    /// Controller period, s.
    #[serde(default = "default_control_period_s")]
    pub control_period_s: f64,
}

fn default_settle_s() -> f64 {
    0.5
}

fn default_control_period_s() -> f64 {
    DEFAULT_CONTROL_PERIOD_S
}

impl Default for CourseSpec {
    /// concrete → grass → mulch, 7 m patches, initial L_H 35 mm, S_L 80 mm; baseline 8
    /// cycles; threshold max(4σ, 0.2); at most 200 s; 0.5 s standing first; 100 Hz control.
    fn default() -> Self {
        CourseSpec {
            patches: vec!["concrete".into(), "grass".into(), "mulch".into()],
            patch_m: 7.0,
            initial: GaitParams {
                leg_height_m: 0.035,
                stride_m: 0.080,
                frequency_hz: 1.0,
            },
            baseline_cycles: 8,
            threshold_sd: 4.0,
            threshold_log: 0.2,
            max_duration_s: 200.0,
            settle_s: default_settle_s(),
            control_period_s: DEFAULT_CONTROL_PERIOD_S,
        }
    }
}

/// One patch of the course as the robot met it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PatchReport {
    /// Terrain.
    pub terrain: String,
    /// Plant time the body crossed onto the patch, s (0 for the first).
    pub entered_s: Option<f64>,
    /// Plant time the change was detected, s (the first patch needs none).
    pub detected_s: Option<f64>,
    /// Plant time the (re-)adaptation converged, s.
    pub converged_s: Option<f64>,
    /// Nominal gait at convergence, mm.
    pub adapted_mm: Option<[f64; 2]>,
}

/// A false alarm or a detection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Plant time, s.
    pub time_s: f64,
    /// Body x at the time, m.
    pub body_x_m: f64,
    /// The patch the body was on.
    pub patch: usize,
}

/// The outcome of a course walk.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CourseReport {
    /// What was walked.
    pub spec: CourseSpec,
    /// Seed.
    pub seed: u64,
    /// Per patch.
    pub patches: Vec<PatchReport>,
    /// Every detection, in time order (one per patch after the first when all goes well).
    pub detections: Vec<Detection>,
    /// Per cycle.
    pub trajectory: Vec<CoursePoint>,
}

/// One cycle of a course walk.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CoursePoint {
    /// Plant time the cycle closed, s.
    pub time_s: f64,
    /// Body x, m.
    pub body_x_m: f64,
    /// Walked L_H, mm.
    pub leg_height_mm: f64,
    /// Walked S_L, mm.
    pub stride_mm: f64,
    /// Robot resistance, N·m.
    pub resistance: Option<f64>,
    /// Robot sinkage, N·m.
    pub sinkage: Option<f64>,
}

#[derive(Default)]
struct Baseline {
    values: Vec<[f64; 2]>,
    strikes: u32,
}

impl Baseline {
    fn test(&mut self, z: [f64; 2], n_min: usize, k: f64, floor: f64) -> bool {
        if self.values.len() < n_min {
            self.values.push(z);
            return false;
        }
        let n = self.values.len() as f64;
        let mut out = false;
        for i in 0..2 {
            let mean = self.values.iter().map(|v| v[i]).sum::<f64>() / n;
            let sd = (self
                .values
                .iter()
                .map(|v| (v[i] - mean).powi(2))
                .sum::<f64>()
                / (n - 1.0).max(1.0))
            .sqrt();
            if (z[i] - mean).abs() > (k * sd).max(floor) {
                out = true;
            }
        }
        // The baseline is frozen once full: the cycles of a boundary crossing (legs cross one
        // by one) must not inflate it.
        if out {
            self.strikes += 1;
        } else {
            self.strikes = 0;
        }
        self.strikes >= 2
    }
}

/// A course of built-in terrains `names`, `patch_m` each along world x: patch `i` starts at
/// `i · patch_m` (the first extends behind the start), named `a → b → c`.
pub fn course_terrain<S: AsRef<str>>(names: &[S], patch_m: f64) -> Result<Terrain, LabError> {
    let mut patches = Vec::new();
    for (i, n) in names.iter().enumerate() {
        let s = Terrain::builtin(n.as_ref())?.patches[0].1;
        let start = if i == 0 {
            f64::NEG_INFINITY
        } else {
            patch_m * i as f64
        };
        patches.push((start, s));
    }
    let names: Vec<&str> = names.iter().map(AsRef::as_ref).collect();
    Ok(Terrain {
        name: names.join(" → "),
        patches,
    })
}

/// The course of `spec` as a terrain.
pub fn course(spec: &CourseSpec) -> Result<Terrain, LabError> {
    course_terrain(&spec.patches, spec.patch_m)
}

/// The stage logic of a course walk: patches entered, convergence, detection, restarts.
struct CourseStages<'s> {
    spec: &'s CourseSpec,
    ekf: DualEkfConfig,
    patches: Vec<PatchReport>,
    detections: Vec<Detection>,
    trajectory: Vec<CoursePoint>,
    /// Body x at the last ground truth, m.
    x: f64,
    /// The patch the body is on.
    patch: usize,
    baseline: Option<Baseline>,
    /// The patch the current adaptation is for (the last detected change).
    adapting_for: usize,
}

impl Stages for CourseStages<'_> {
    fn tick(&mut self, tick: &Tick<'_>) -> ControlFlow<()> {
        if let Some(g) = tick.telemetry.ground_truth.last() {
            self.x = g.body_position_in_world_m[0];
        }
        let last = self.spec.patches.len() - 1;
        self.patch = ((self.x / self.spec.patch_m).floor().max(0.0) as usize).min(last);
        if self.patches[self.patch].entered_s.is_none() {
            self.patches[self.patch].entered_s = Some(tick.now_s);
        }
        ControlFlow::Continue(())
    }

    fn cycle(
        &mut self,
        gait: &mut GaitControl<'_>,
        r: &CycleRecord,
        _: Stage,
    ) -> Result<ControlFlow<()>, LabError> {
        let now = gait.now_s();
        let value = |c| r.characteristics.robot.get(c).map(|e| e.value);
        let (res, sink) = (
            value(Characteristic::Resistance),
            value(Characteristic::Sinkage),
        );
        self.trajectory.push(CoursePoint {
            time_s: now,
            body_x_m: self.x,
            leg_height_mm: r.walked.leg_height_m * 1e3,
            stride_mm: r.walked.stride_m * 1e3,
            resistance: res,
            sinkage: sink,
        });
        let current = &mut self.patches[self.adapting_for];
        if let Some(u) = &r.update
            && u.converged
            && current.converged_s.is_none()
        {
            current.converged_s = Some(now);
            current.adapted_mm = Some([u.nominal_mm[0], u.nominal_mm[1]]);
            self.baseline = Some(Baseline::default());
        }
        if let (Some(b), Some(res), Some(sink)) = (self.baseline.as_mut(), res, sink)
            && res > 0.0
            && sink > 0.0
            && b.test(
                [res.ln(), sink.ln()],
                self.spec.baseline_cycles,
                self.spec.threshold_sd,
                self.spec.threshold_log,
            )
        {
            self.detections.push(Detection {
                time_s: now,
                body_x_m: self.x,
                patch: self.patch,
            });
            if self.patch > self.adapting_for && self.patches[self.patch].detected_s.is_none() {
                self.patches[self.patch].detected_s = Some(now);
                self.adapting_for = self.patch;
            }
            self.baseline = None;
            gait.start_adapting(self.ekf.clone())?;
        }
        Ok(ControlFlow::Continue(()))
    }

    fn end_of_tick(&mut self, _: f64) -> ControlFlow<()> {
        let last = self.spec.patches.len() - 1;
        if self.patch == last && self.patches[last].converged_s.is_some() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }
}

/// Walk the course on `plant` with the `cot` objective, detecting changes and re-adapting.
pub fn run_course<P: Plant>(
    plant: &mut P,
    robot: &RobotDescription,
    spec: &CourseSpec,
    seed: u64,
) -> Result<CourseReport, LabError> {
    run_course_observed(plant, robot, spec, seed, &mut NoObserver)
}

/// [`run_course`], every tick and cycle shown to `observer` (a recorder, say).
pub fn run_course_observed<P: Plant>(
    plant: &mut P,
    robot: &RobotDescription,
    spec: &CourseSpec,
    seed: u64,
    observer: &mut dyn TrialObserver,
) -> Result<CourseReport, LabError> {
    if spec.patches.is_empty() || !(spec.patch_m.is_finite() && spec.patch_m > 0.5) {
        return Err(LabError::Spec {
            field: "course",
            reason: "needs at least one patch and patch_m > 0.5 m".into(),
        });
    }
    let bounds = GaitBounds::for_robot(robot);
    let ekf = ekf_config(&bounds, Objective::Cot)?;
    let mut trial = Trial::new(plant, robot, spec.initial, spec.control_period_s, observer)?;
    trial.settle(spec.settle_s)?;
    trial.start_adapting(ekf.clone())?;
    let mut stages = CourseStages {
        spec,
        ekf,
        patches: spec
            .patches
            .iter()
            .enumerate()
            .map(|(i, n)| PatchReport {
                terrain: n.clone(),
                entered_s: (i == 0).then_some(0.0),
                detected_s: None,
                converged_s: None,
                adapted_mm: None,
            })
            .collect(),
        detections: Vec::new(),
        trajectory: Vec::new(),
        x: 0.0,
        patch: 0,
        baseline: None,
        adapting_for: 0,
    };
    trial.run(spec.max_duration_s, &mut stages)?;
    Ok(CourseReport {
        spec: spec.clone(),
        seed,
        patches: stages.patches,
        detections: stages.detections,
        trajectory: stages.trajectory,
    })
}

/// [`run_course`] on the simulator.
pub fn course_on_sim(
    spec: &CourseSpec,
    sim: impl Into<crate::sim::Simulator>,
) -> Result<CourseReport, LabError> {
    let sim = sim.into();
    let robot = RobotDescription::phantomx();
    let mut plant = crate::sim::hexapod(course(spec)?, sim)?;
    run_course(&mut plant, &robot, spec, sim.seed)
}
