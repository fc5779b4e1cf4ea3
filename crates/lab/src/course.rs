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
use terrastride_core::dual_ekf::Objective;
use terrastride_gait::controller::Controller;
use terrastride_gait::cpg::{GaitBounds, GaitParams, TripodCpg};
use terrastride_gait::plant::{JointGoals, Plant, Telemetry, drive_until};
use terrastride_gait::robot::RobotDescription;
use terrastride_sim::terrain::Terrain;

use crate::LabError;
use crate::adapt::{controller_config, ekf_config};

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
}

impl Default for CourseSpec {
    /// concrete → grass → mulch, 7 m patches, initial L_H 35 mm, S_L 80 mm; baseline 8
    /// cycles; threshold max(4σ, 0.2); at most 200 s.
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

/// The course as a terrain: patch `i` starts at `i · patch_m`.
pub fn course(spec: &CourseSpec) -> Result<Terrain, LabError> {
    let mut patches = Vec::new();
    for (i, n) in spec.patches.iter().enumerate() {
        let s = Terrain::builtin(n)?.patches[0].1;
        let start = if i == 0 {
            f64::NEG_INFINITY
        } else {
            spec.patch_m * i as f64
        };
        patches.push((start, s));
    }
    Ok(Terrain {
        name: spec.patches.join(" → "),
        patches,
    })
}

/// Walk the course on `plant` with the `cot` objective, detecting changes and re-adapting.
pub fn run_course<P: Plant>(
    plant: &mut P,
    robot: &RobotDescription,
    spec: &CourseSpec,
    seed: u64,
) -> Result<CourseReport, LabError> {
    if spec.patches.is_empty() || !(spec.patch_m.is_finite() && spec.patch_m > 0.5) {
        return Err(LabError::Spec {
            field: "course",
            reason: "needs at least one patch and patch_m > 0.5 m".into(),
        });
    }
    let bounds = GaitBounds::for_robot(robot);
    let mut cpg = TripodCpg::new(robot, spec.initial, bounds)?;
    let mut controller = Controller::new(controller_config(robot), &cpg, robot.num_legs())?;
    let cfg = ekf_config(&bounds, Objective::Cot)?;
    let mut t = Telemetry::default();
    let goals = JointGoals {
        time_s: 0.0,
        positions_rad: cpg.joint_goals()?,
    };
    let pe = |e: P::Error| LabError::Plant(e.to_string());
    plant.send_goals(&goals).map_err(pe)?;
    plant.receive(plant.time_s() + 0.5, &mut t).map_err(pe)?;
    controller.start_adapting(cfg.clone(), &cpg)?;
    let mut patches: Vec<PatchReport> = spec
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
        .collect();
    let mut detections = Vec::new();
    let mut trajectory = Vec::new();
    let mut x = 0.0;
    let mut baseline: Option<Baseline> = None;
    let mut failure = None;
    // The patch the current adaptation is for (the last detected change).
    let mut adapting_for = 0usize;
    drive_until(
        plant,
        &mut cpg,
        0.01,
        spec.max_duration_s,
        |cpg, now, tel| {
            if let Some(g) = tel.ground_truth.last() {
                x = g.body_position_in_world_m[0];
            }
            let patch = ((x / spec.patch_m).floor().max(0.0) as usize).min(spec.patches.len() - 1);
            if patches[patch].entered_s.is_none() {
                patches[patch].entered_s = Some(now);
            }
            let records = match controller.on_tick(cpg, now, tel) {
                Ok(r) => r,
                Err(e) => {
                    failure = Some(LabError::from(e));
                    return ControlFlow::Break(());
                }
            };
            for r in records {
                let res = r
                    .characteristics
                    .robot
                    .get(Characteristic::Resistance)
                    .map(|e| e.value);
                let sink = r
                    .characteristics
                    .robot
                    .get(Characteristic::Sinkage)
                    .map(|e| e.value);
                trajectory.push(CoursePoint {
                    time_s: now,
                    body_x_m: x,
                    leg_height_mm: r.walked.leg_height_m * 1e3,
                    stride_mm: r.walked.stride_m * 1e3,
                    resistance: res,
                    sinkage: sink,
                });
                if let Some(u) = &r.update
                    && u.converged
                    && patches[adapting_for].converged_s.is_none()
                {
                    patches[adapting_for].converged_s = Some(now);
                    patches[adapting_for].adapted_mm = Some([u.nominal_mm[0], u.nominal_mm[1]]);
                    baseline = Some(Baseline::default());
                }
                if let (Some(b), Some(res), Some(sink)) = (baseline.as_mut(), res, sink)
                    && res > 0.0
                    && sink > 0.0
                    && b.test(
                        [res.ln(), sink.ln()],
                        spec.baseline_cycles,
                        spec.threshold_sd,
                        spec.threshold_log,
                    )
                {
                    detections.push(Detection {
                        time_s: now,
                        body_x_m: x,
                        patch,
                    });
                    if patch > adapting_for && patches[patch].detected_s.is_none() {
                        patches[patch].detected_s = Some(now);
                        adapting_for = patch;
                    }
                    baseline = None;
                    if let Err(e) = controller.start_adapting(cfg.clone(), cpg) {
                        failure = Some(e.into());
                        return ControlFlow::Break(());
                    }
                }
            }
            let last = spec.patches.len() - 1;
            if patch == last && patches[last].converged_s.is_some() {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        },
    )
    .map_err(|e| LabError::Plant(e.to_string()))?;
    if let Some(e) = failure {
        return Err(e);
    }
    Ok(CourseReport {
        spec: spec.clone(),
        seed,
        patches,
        detections,
        trajectory,
    })
}

/// [`run_course`] on the simulator.
pub fn course_on_sim(spec: &CourseSpec, seed: u64) -> Result<CourseReport, LabError> {
    let robot = RobotDescription::phantomx();
    let mut plant = crate::sim::hexapod(course(spec)?, seed)?;
    run_course(&mut plant, &robot, spec, seed)
}
