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
use terrastride_core::cot::{WindowMeans, percent_cost_of_transport};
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
    /// Cycles in each of a patch's two windows ([`PatchWindows`]).
    #[serde(default = "default_window_cycles")]
    pub window_cycles: usize,
    /// End the walk once the last patch's adaptation converged (else walk on to
    /// `max_duration_s`, as a check for false alarms does).
    #[serde(default = "default_stop_when_settled")]
    pub stop_when_settled: bool,
}

fn default_stop_when_settled() -> bool {
    true
}

fn default_window_cycles() -> usize {
    5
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
            window_cycles: default_window_cycles(),
            stop_when_settled: default_stop_when_settled(),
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
    /// %c_T on this patch: its first cycles after the change (or the start) against as many
    /// cycles after it converged, both on this patch alone (`None` where either window is
    /// not complete on it).
    #[serde(default)]
    pub windows: Option<PatchWindows>,
}

/// The two windows of a patch and Eq. 3 between them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PatchWindows {
    /// Cycles `[first, last]` (trajectory indices) of the window after the change.
    pub after_change: [usize; 2],
    /// Cycles `[first, last]` of the window after convergence.
    pub converged: [usize; 2],
    /// Whether a window's cycles walked on another patch too: then no %c_T is given, as it
    /// would compare two terrains.
    pub straddles: bool,
    /// Eq. 3 between them, percent (100 = no change); `None` where `straddles`.
    pub percent_cot: Option<f64>,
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
    /// The patch the body was on as the cycle closed.
    #[serde(default)]
    pub patch: usize,
    /// Mean bus current and ground-truth speed of the cycle (its clean first half), A and
    /// m/s.
    #[serde(default)]
    pub energy: Option<[f64; 2]>,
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
    let names: Vec<String> = names.iter().map(|n| n.as_ref().to_string()).collect();
    Ok(Terrain {
        name: names.join(" → "),
        patches,
        patch_names: names,
    })
}

/// The course of `spec` as a terrain.
pub fn course(spec: &CourseSpec) -> Result<Terrain, LabError> {
    course_terrain(&spec.patches, spec.patch_m)
}

/// The stage logic of a course walk: patches entered, convergence, detection, restarts.
struct CourseStages<'s> {
    spec: &'s CourseSpec,
    terrain: &'s Terrain,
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
        self.patch = self.terrain.patch_at(self.x);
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
            patch: self.patch,
            energy: r.energy.map(|e| [e.mean_current_a, e.speed_mps]),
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
        let last = self.terrain.patches.len() - 1;
        if self.spec.stop_when_settled
            && self.patch == last
            && self.patches[last].converged_s.is_some()
        {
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
    run_course_on(plant, robot, &course(spec)?, spec, seed, observer)
}

/// Walk `terrain`, a course of any patches (a terrain file's, say), on `plant` with the `cot`
/// objective, detecting changes and re-adapting with `spec`'s detector; `spec.patches` and
/// `spec.patch_m` are not used (the patches are `terrain`'s). The plant must stand on
/// `terrain`.
pub fn run_course_on<P: Plant>(
    plant: &mut P,
    robot: &RobotDescription,
    terrain: &Terrain,
    spec: &CourseSpec,
    seed: u64,
    observer: &mut dyn TrialObserver,
) -> Result<CourseReport, LabError> {
    if spec.window_cycles < 2 {
        return Err(LabError::Spec {
            field: "window_cycles",
            reason: format!("needs at least 2 cycles, got {}", spec.window_cycles),
        });
    }
    let bounds = GaitBounds::for_robot(robot);
    let ekf = ekf_config(&bounds, Objective::Cot)?;
    let mut trial = Trial::new(plant, robot, spec.initial, spec.control_period_s, observer)?;
    trial.settle(spec.settle_s)?;
    trial.start_adapting(ekf.clone())?;
    let mut stages = CourseStages {
        spec,
        terrain,
        ekf,
        patches: terrain
            .patch_names
            .iter()
            .enumerate()
            .map(|(i, n)| PatchReport {
                terrain: n.clone(),
                entered_s: (i == 0).then_some(0.0),
                detected_s: None,
                converged_s: None,
                adapted_mm: None,
                windows: None,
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
    let mut patches = stages.patches;
    for (i, p) in patches.iter_mut().enumerate() {
        p.windows = patch_windows(&stages.trajectory, i, p, spec.window_cycles);
    }
    Ok(CourseReport {
        spec: spec.clone(),
        seed,
        patches,
        detections: stages.detections,
        trajectory: stages.trajectory,
    })
}

/// Patch `i`'s windows: the `n` cycles from its change's detection (the start, for the first
/// patch), and `n` from its convergence; %c_T between them where both lie on the patch.
fn patch_windows(
    trajectory: &[CoursePoint],
    i: usize,
    p: &PatchReport,
    n: usize,
) -> Option<PatchWindows> {
    let from = if i == 0 { Some(0.0) } else { p.detected_s }?;
    let converged = p.converged_s?;
    // Cycle 0 starts from standing: the first patch's window starts at cycle 1.
    let first = trajectory
        .iter()
        .position(|c| c.time_s > from && (i > 0 || c.time_s > trajectory[0].time_s))?;
    let settled = trajectory.iter().position(|c| c.time_s > converged)?;
    let window = |start: usize| {
        let end = start + n;
        (end <= trajectory.len()).then(|| &trajectory[start..end])
    };
    let (a, b) = (window(first)?, window(settled)?);
    // A window on patch i alone: each of its cycles closed there, and so did the one before
    // (a cycle whose start was on the previous patch closes on this one).
    let on_patch = |start: usize, w: &[CoursePoint]| {
        w.iter().all(|c| c.patch == i) && (start == 0 || trajectory[start - 1].patch == i)
    };
    let straddles = !(on_patch(first, a) && on_patch(settled, b));
    let means = |w: &[CoursePoint]| {
        let e: Vec<[f64; 2]> = w.iter().filter_map(|c| c.energy).collect();
        (e.len() == w.len()).then(|| WindowMeans {
            current_a: e.iter().map(|x| x[0]).sum::<f64>() / e.len() as f64,
            speed_m_per_s: e.iter().map(|x| x[1]).sum::<f64>() / e.len() as f64,
        })
    };
    let percent_cot = if straddles {
        None
    } else {
        means(a)
            .zip(means(b))
            .and_then(|(a, b)| percent_cost_of_transport(a, b).ok())
    };
    Some(PatchWindows {
        after_change: [first, first + n - 1],
        converged: [settled, settled + n - 1],
        straddles,
        percent_cot,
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
