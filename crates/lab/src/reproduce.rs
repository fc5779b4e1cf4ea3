//! `reproduce`: the paper's §4–5 on the simulator, all terrains, in parallel.
//!
//! Runs the characterisation sweep (Table 2, Figures 5 and 6), the optimum fixed gait per
//! terrain, adaptation trials for both objectives over several seeds (Table 3, trajectories),
//! and a grass → mulch → concrete course walked at a fixed gait (Figure 3). Jobs run on
//! rayon's pool; every job is a fresh, seeded simulator, so results do not depend on the
//! number of threads or the order jobs finish in.

use std::ops::ControlFlow;
use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use terrastride_core::phase::GaitPhase;
use terrastride_core::telemetry::JointRole;
use terrastride_gait::cpg::{GaitBounds, GaitParams};
use terrastride_gait::plant::Plant;
use terrastride_gait::robot::RobotDescription;
use terrastride_sim::terrain::{BUILTIN_NAMES, Terrain};

use crate::LabError;
use crate::adapt::{AdaptReport, AdaptSpec, ObjectiveKind};
use crate::experiments::{
    CharacteriseReport, CharacteriseSpec, OptimumReport, SweepTrial, TerrainClass, best_point,
    characterise_report, measure_gait, optimum_grid, optimum_point, optimum_refinement,
    sweep_trials,
};
use crate::sim::adapt_on_terrain;
use crate::trial::{DEFAULT_CONTROL_PERIOD_S, NoObserver, Stages, Tick, Trial};

/// What `reproduce` runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReproduceSpec {
    /// Terrains (built-in names).
    pub terrains: Vec<String>,
    /// Seeds of the adaptation trials.
    pub seeds: Vec<u64>,
    /// Seed of the characterisation sweep, the optimum search and the course.
    pub seed: u64,
    /// The characterisation sweep.
    pub characterise: CharacteriseSpec,
    /// The adaptation trial (its objective is replaced by each of both).
    pub adapt: AdaptSpec,
    /// Measured cycles per gait of the optimum search.
    pub optimum_cycles: u32,
    /// Length of each patch of the Figure 3 course, m.
    pub course_patch_m: f64,
    /// The terrain-change course walked while adapting (`None`: not walked).
    pub change_course: Option<crate::course::CourseSpec>,
}

impl Default for ReproduceSpec {
    /// All four terrains, seeds 1–5, the default sweep and trial, 6 cycles per optimum gait,
    /// 0.9 m course patches.
    fn default() -> Self {
        ReproduceSpec {
            terrains: BUILTIN_NAMES.iter().map(|s| s.to_string()).collect(),
            seeds: (1..=5).collect(),
            seed: 1,
            characterise: CharacteriseSpec::default(),
            adapt: AdaptSpec::new(ObjectiveKind::Cot),
            optimum_cycles: 6,
            course_patch_m: 0.9,
            change_course: Some(crate::course::CourseSpec::default()),
        }
    }
}

/// One sample of the Figure 3 course.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CourseSample {
    /// Time since walking started, s.
    pub time_s: f64,
    /// Front-left coxa load, N·m.
    pub coxa_load_nm: f64,
    /// Front-left leg's gait phase, degrees.
    pub phase_deg: f64,
    /// Index of the course patch the body was over.
    pub patch: usize,
}

/// The Figure 3 course.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CourseTrace {
    /// Patch names in course order.
    pub patches: Vec<String>,
    /// The gait walked.
    pub params: GaitParams,
    /// Samples of the front-left coxa.
    pub samples: Vec<CourseSample>,
}

/// Everything `reproduce` measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReproduceResults {
    /// What was run.
    pub spec: ReproduceSpec,
    /// Characterisation per terrain.
    pub characterise: Vec<CharacteriseReport>,
    /// Optimum per terrain.
    pub optimum: Vec<OptimumReport>,
    /// Adaptation trials: (terrain, seed, report).
    pub adapt: Vec<(String, u64, AdaptReport)>,
    /// The Figure 3 course.
    pub course: CourseTrace,
    /// The terrain-change course, if walked.
    pub change_course: Option<crate::course::CourseReport>,
    /// Wall-clock time of the whole run, s (not part of any comparison).
    pub wall_s: f64,
    /// Simulated time, s.
    pub simulated_s: f64,
}

/// Progress of a run.
#[derive(Clone, Debug)]
pub struct Progress {
    /// Jobs finished.
    pub done: usize,
    /// Jobs in all.
    pub total: usize,
    /// What just finished.
    pub label: String,
}

enum Job {
    Sweep(usize, usize),
    Grid(usize, usize),
    Adapt(usize, ObjectiveKind, u64),
    Course,
    ChangeCourse,
}

enum Output {
    Sweep(usize, usize, SweepTrial),
    Grid(usize, usize, crate::experiments::OptimumPoint),
    Adapt(usize, ObjectiveKind, u64, Box<AdaptReport>),
    Course(CourseTrace),
    ChangeCourse(Box<crate::course::CourseReport>),
}

/// The patches of the Figure 3 course, in course order (the robot starts on grass).
pub const FIGURE3_PATCHES: [&str; 3] = ["grass", "mulch", "concrete"];

/// The Figure 3 course: grass, mulch, concrete, `patch_m` each.
pub fn course_terrain(patch_m: f64) -> Result<(Terrain, Vec<String>), LabError> {
    Ok((
        crate::course::course_terrain(&FIGURE3_PATCHES, patch_m)?,
        FIGURE3_PATCHES.iter().map(|s| s.to_string()).collect(),
    ))
}

/// The stage logic of the Figure 3 walk: phase every front-left coxa sample, stop half a
/// patch onto the last patch.
struct Figure3Stages {
    patch_m: f64,
    patches: usize,
    /// Plant time walking started, s.
    t0: f64,
    /// The front-left leg's phase offset, degrees.
    offset_deg: f64,
    x: f64,
    samples: Vec<CourseSample>,
}

impl Stages for Figure3Stages {
    fn tick(&mut self, tick: &Tick<'_>) -> ControlFlow<()> {
        if let Some(g) = tick.telemetry.ground_truth.last() {
            self.x = g.body_position_in_world_m[0];
        }
        let patch = ((self.x / self.patch_m).floor().max(0.0) as usize).min(self.patches - 1);
        for s in tick
            .telemetry
            .servo
            .iter()
            .filter(|s| s.leg == 0 && s.joint == JointRole::Coxa)
        {
            let phase = GaitPhase::from_turns(tick.cpg.turns_at(tick.now_s, s.time_s))
                .and_then(|p| p.leg_phase(self.offset_deg));
            if let Some(p) = phase {
                self.samples.push(CourseSample {
                    time_s: s.time_s - self.t0,
                    coxa_load_nm: s.load_nm,
                    phase_deg: p.deg(),
                    patch,
                });
            }
        }
        if self.x > self.patch_m * (self.patches as f64 - 0.5) {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }
}

/// Walk the Figure 3 course at L_H 30 mm, S_L 120 mm, 1 Hz until the body is half a patch
/// onto the last patch (at most 60 s).
pub fn walk_course(patch_m: f64, seed: u64) -> Result<CourseTrace, LabError> {
    let robot = RobotDescription::phantomx();
    let (terrain, names) = course_terrain(patch_m)?;
    let mut plant = crate::sim::hexapod(terrain, seed)?;
    let params = GaitParams {
        leg_height_m: 0.030,
        stride_m: 0.120,
        frequency_hz: 1.0,
    };
    let mut observer = NoObserver;
    let mut trial = Trial::new(
        &mut plant,
        &robot,
        params,
        DEFAULT_CONTROL_PERIOD_S,
        &mut observer,
    )?;
    trial.settle(0.5)?;
    let mut stages = Figure3Stages {
        patch_m,
        patches: names.len(),
        t0: trial.plant().time_s(),
        offset_deg: 360.0 * trial.cpg().leg_offset_cycles(0),
        x: 0.0,
        samples: Vec::new(),
    };
    trial.run(60.0, &mut stages)?;
    Ok(CourseTrace {
        patches: names,
        params,
        samples: stages.samples,
    })
}

/// Run everything; `progress` is called from worker threads as jobs finish.
pub fn run(
    spec: &ReproduceSpec,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<ReproduceResults, LabError> {
    let wall0 = std::time::Instant::now();
    let robot = RobotDescription::phantomx();
    let bounds = GaitBounds::for_robot(&robot);
    let f = spec.adapt.initial.frequency_hz;
    let terrains: Vec<Terrain> = spec
        .terrains
        .iter()
        .map(|n| Terrain::builtin(n))
        .collect::<Result<_, _>>()?;
    let sweep = sweep_trials(&spec.characterise);
    let grid = optimum_grid(&bounds, f);

    // Longest first, so the pool's tail is short.
    let mut jobs = Vec::new();
    if spec.change_course.is_some() {
        jobs.push(Job::ChangeCourse);
    }
    for ti in 0..terrains.len() {
        for o in ObjectiveKind::ALL {
            for &s in &spec.seeds {
                jobs.push(Job::Adapt(ti, o, s));
            }
        }
    }
    jobs.push(Job::Course);
    for ti in 0..terrains.len() {
        for i in 0..sweep.len() {
            jobs.push(Job::Sweep(ti, i));
        }
        for i in 0..grid.len() {
            jobs.push(Job::Grid(ti, i));
        }
    }
    let refinements_max = 4 * terrains.len();
    let total = jobs.len() + refinements_max;
    let done = AtomicUsize::new(0);
    let finish = |label: String| {
        let d = done.fetch_add(1, Ordering::Relaxed) + 1;
        progress(Progress {
            done: d,
            total,
            label,
        });
    };
    let seed = spec.seed;
    let outputs: Vec<Output> = jobs
        .par_iter()
        .map(|job| -> Result<Output, LabError> {
            let out = match *job {
                Job::Sweep(ti, i) => {
                    let (sw, value, p) = sweep[i];
                    let report = measure_gait(&terrains[ti], seed, p, spec.characterise.cycles)?;
                    finish(format!(
                        "characterise {} {:?} {value} mm",
                        spec.terrains[ti], sw
                    ));
                    Output::Sweep(
                        ti,
                        i,
                        SweepTrial {
                            sweep: sw,
                            value_mm: value,
                            report,
                        },
                    )
                }
                Job::Grid(ti, i) => {
                    let r = measure_gait(&terrains[ti], seed, grid[i], spec.optimum_cycles)?;
                    finish(format!("optimum {} grid {}", spec.terrains[ti], i + 1));
                    Output::Grid(ti, i, optimum_point(&r))
                }
                Job::Adapt(ti, o, s) => {
                    let mut a = spec.adapt.clone();
                    a.objective = o;
                    let r = adapt_on_terrain(&spec.terrains[ti], s, &a, |_| {})?;
                    finish(format!("adapt {} {} seed {s}", spec.terrains[ti], o.name()));
                    Output::Adapt(ti, o, s, Box::new(r))
                }
                Job::Course => {
                    let c = walk_course(spec.course_patch_m, seed)?;
                    finish("course grass → mulch → concrete".to_string());
                    Output::Course(c)
                }
                Job::ChangeCourse => {
                    let c = spec.change_course.as_ref().ok_or(LabError::Spec {
                        field: "change_course",
                        reason: "no course given".into(),
                    })?;
                    let r = crate::course::course_on_sim(c, seed)?;
                    finish(format!("terrain-change course {}", c.patches.join(" → ")));
                    Output::ChangeCourse(Box::new(r))
                }
            };
            Ok(out)
        })
        .collect::<Result<_, _>>()?;

    let n = terrains.len();
    let mut sweeps: Vec<Vec<Option<SweepTrial>>> = vec![vec![None; sweep.len()]; n];
    let mut grids: Vec<Vec<Option<crate::experiments::OptimumPoint>>> =
        vec![vec![None; grid.len()]; n];
    let mut adapt = Vec::new();
    let mut course = None;
    let mut change_course = None;
    for o in outputs {
        match o {
            Output::Sweep(t, i, s) => sweeps[t][i] = Some(s),
            Output::Grid(t, i, p) => grids[t][i] = Some(p),
            Output::Adapt(t, o, s, r) => adapt.push((t, o, s, r)),
            Output::Course(c) => course = Some(c),
            Output::ChangeCourse(c) => change_course = Some(*c),
        }
    }
    adapt.sort_by_key(|(t, o, s, _)| (*t, *o as u8, *s));

    // Refine the optimum around each terrain's best grid point.
    let mut refine_jobs = Vec::new();
    let mut grid_points: Vec<Vec<crate::experiments::OptimumPoint>> = Vec::new();
    for (ti, g) in grids.into_iter().enumerate() {
        let pts: Vec<_> = g.into_iter().flatten().collect();
        if let Some(b) = best_point(&pts) {
            let best = GaitParams {
                leg_height_m: b.leg_height_mm * 1e-3,
                stride_m: b.stride_mm * 1e-3,
                frequency_hz: f,
            };
            for p in optimum_refinement(&bounds, &best) {
                refine_jobs.push((ti, p));
            }
        }
        grid_points.push(pts);
    }
    let refined: Vec<(usize, crate::experiments::OptimumPoint)> = refine_jobs
        .par_iter()
        .map(|&(ti, p)| -> Result<_, LabError> {
            let r = measure_gait(&terrains[ti], seed, p, spec.optimum_cycles)?;
            finish(format!("optimum {} refine", spec.terrains[ti]));
            Ok((ti, optimum_point(&r)))
        })
        .collect::<Result<_, _>>()?;
    // Account for refinements that were not needed, so the bar ends full.
    for _ in refine_jobs.len()..refinements_max {
        finish("optimum refine (not needed)".to_string());
    }
    for (ti, p) in refined {
        grid_points[ti].push(p);
    }

    let mut characterise = Vec::new();
    let mut optimum = Vec::new();
    for ti in 0..n {
        let trials: Vec<SweepTrial> = sweeps[ti].iter().flatten().cloned().collect();
        characterise.push(characterise_report(
            &spec.terrains[ti],
            TerrainClass::of(&terrains[ti]),
            seed,
            &spec.characterise,
            trials,
        ));
        let points = std::mem::take(&mut grid_points[ti]);
        if let Some(best) = best_point(&points) {
            optimum.push(OptimumReport {
                terrain: spec.terrains[ti].clone(),
                seed,
                points,
                best,
            });
        }
    }
    let course = course.ok_or(LabError::Spec {
        field: "course",
        reason: "the course walk did not run".to_string(),
    })?;
    let adapt: Vec<(String, u64, AdaptReport)> = adapt
        .into_iter()
        .map(|(t, _, s, r)| (spec.terrains[t].clone(), s, *r))
        .collect();
    let per_gait = 0.5 + f64::from(spec.optimum_cycles + 3) / f;
    let simulated_s = adapt
        .iter()
        .map(|(_, _, r)| r.trajectory.last().map_or(0.0, |p| p.time_s))
        .sum::<f64>()
        + characterise
            .iter()
            .map(|c| c.trials.len() as f64 * (0.5 + f64::from(spec.characterise.cycles + 3) / f))
            .sum::<f64>()
        + optimum
            .iter()
            .map(|o| o.points.len() as f64 * per_gait)
            .sum::<f64>()
        + course.samples.last().map_or(0.0, |s| s.time_s)
        + change_course
            .as_ref()
            .and_then(|c| c.trajectory.last())
            .map_or(0.0, |p| p.time_s);
    Ok(ReproduceResults {
        spec: spec.clone(),
        characterise,
        optimum,
        adapt,
        course,
        change_course,
        wall_s: wall0.elapsed().as_secs_f64(),
        simulated_s,
    })
}
