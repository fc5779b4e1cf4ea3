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
    CharacteriseReport, CharacteriseSpec, OptimumReport, SweepTrial, TerrainClass,
    characterise_report, measure_gait, optimum_grid, optimum_on_terrain, sweep_trials,
};
use crate::sim::{Engine, Simulator, adapt_on_terrain};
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
    /// The physics engine of every trial.
    #[serde(default)]
    pub engine: Engine,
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
            engine: Engine::default(),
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
    /// Both engines side by side ([`crate::engines::agreement`]), in a build that has MuJoCo
    /// (attached by the caller after the run; a merged run has none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub engines: Option<crate::engines::AgreementReport>,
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

/// One independent job of a run: a fresh, seeded simulator (or, for an optimum, a search of
/// fresh simulators), so that jobs can run in any order, on any thread or machine.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobId {
    /// The terrain-change course.
    ChangeCourse,
    /// An adaptation trial: terrain index, objective, seed.
    Adapt {
        /// Index into the spec's terrains.
        terrain: usize,
        /// The objective.
        objective: ObjectiveKind,
        /// The trial's seed.
        seed: u64,
    },
    /// The Figure 3 course.
    Course,
    /// A trial of the characterisation sweep: terrain index, index in [`sweep_trials`].
    Sweep {
        /// Index into the spec's terrains.
        terrain: usize,
        /// Index in [`sweep_trials`] order.
        trial: usize,
    },
    /// The optimum search on a terrain (its grid, then the refinement around the grid's best).
    Optimum {
        /// Index into the spec's terrains.
        terrain: usize,
    },
}

/// What a job measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobOutput {
    /// [`JobId::ChangeCourse`].
    ChangeCourse(Box<crate::course::CourseReport>),
    /// [`JobId::Adapt`].
    Adapt {
        /// Index into the spec's terrains.
        terrain: usize,
        /// The objective.
        objective: ObjectiveKind,
        /// The trial's seed.
        seed: u64,
        /// The trial.
        report: Box<AdaptReport>,
    },
    /// [`JobId::Course`].
    Course(CourseTrace),
    /// [`JobId::Sweep`].
    Sweep {
        /// Index into the spec's terrains.
        terrain: usize,
        /// Index in [`sweep_trials`] order.
        trial: usize,
        /// The trial.
        result: SweepTrial,
    },
    /// [`JobId::Optimum`].
    Optimum {
        /// Index into the spec's terrains.
        terrain: usize,
        /// The search.
        report: OptimumReport,
    },
}

impl JobOutput {
    /// The job this is the output of.
    pub fn id(&self) -> JobId {
        match self {
            JobOutput::ChangeCourse(_) => JobId::ChangeCourse,
            JobOutput::Adapt {
                terrain,
                objective,
                seed,
                ..
            } => JobId::Adapt {
                terrain: *terrain,
                objective: *objective,
                seed: *seed,
            },
            JobOutput::Course(_) => JobId::Course,
            JobOutput::Sweep { terrain, trial, .. } => JobId::Sweep {
                terrain: *terrain,
                trial: *trial,
            },
            JobOutput::Optimum { terrain, .. } => JobId::Optimum { terrain: *terrain },
        }
    }
}

/// Part `index` (1-based) of `count` of a run's jobs: every `count`-th job of [`plan`],
/// starting at the `index`-th, so that each part gets long and short jobs alike.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// Which part, 1..=count.
    pub index: usize,
    /// How many parts.
    pub count: usize,
}

impl Shard {
    /// The whole run.
    pub const ALL: Shard = Shard { index: 1, count: 1 };

    /// `K/N`, as the command line gives it.
    pub fn parse(text: &str) -> Result<Self, LabError> {
        let bad = || LabError::Spec {
            field: "shard",
            reason: format!("{text:?} is not K/N with 1 <= K <= N (e.g. 2/8)"),
        };
        let (k, n) = text.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// This part's jobs of `plan`, in plan order.
    pub fn jobs(self, plan: &[JobId]) -> Vec<JobId> {
        plan.iter()
            .enumerate()
            .filter(|&(i, _)| self.takes(i))
            .map(|(_, j)| *j)
            .collect()
    }

    /// Whether job `i` of a plan (from 0) is this part's: every `count`-th from `index − 1`
    /// (none, for a shard that is not `K/N` with `1 ≤ K ≤ N`).
    pub fn takes(self, i: usize) -> bool {
        self.is_valid() && i % self.count == self.index - 1
    }

    /// Whether this is `K/N` with `1 ≤ K ≤ N`.
    pub fn is_valid(self) -> bool {
        self.index >= 1 && self.index <= self.count
    }
}

/// A part of a run, as `reproduce --shard K/N` writes it for `merge`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardResults {
    /// The run's specification (every part of one run has the same).
    pub spec: ReproduceSpec,
    /// Which part.
    pub shard: Shard,
    /// What its jobs measured, in plan order.
    pub outputs: Vec<JobOutput>,
    /// Its wall-clock time, s.
    pub wall_s: f64,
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
pub fn walk_course(
    patch_m: f64,
    sim: impl Into<crate::sim::Simulator>,
) -> Result<CourseTrace, LabError> {
    let robot = RobotDescription::phantomx();
    let (terrain, names) = course_terrain(patch_m)?;
    let mut plant = crate::sim::hexapod(terrain, sim)?;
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

/// The run's jobs in the order they are started (longest first, so the pool's tail is short).
pub fn plan(spec: &ReproduceSpec) -> Vec<JobId> {
    let n = spec.terrains.len();
    let sweep = sweep_trials(&spec.characterise).len();
    let mut jobs = Vec::new();
    if spec.change_course.is_some() {
        jobs.push(JobId::ChangeCourse);
    }
    for terrain in 0..n {
        for objective in ObjectiveKind::ALL {
            for &seed in &spec.seeds {
                jobs.push(JobId::Adapt {
                    terrain,
                    objective,
                    seed,
                });
            }
        }
    }
    jobs.push(JobId::Course);
    for terrain in 0..n {
        jobs.push(JobId::Optimum { terrain });
        for trial in 0..sweep {
            jobs.push(JobId::Sweep { terrain, trial });
        }
    }
    jobs
}

/// Run everything; `progress` is called from worker threads as jobs finish.
pub fn run(
    spec: &ReproduceSpec,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<ReproduceResults, LabError> {
    let wall0 = std::time::Instant::now();
    let outputs = run_jobs(spec, &plan(spec), progress)?;
    assemble(spec, outputs, wall0.elapsed().as_secs_f64())
}

/// Run one part of a run ([`Shard`]): its jobs' outputs, for [`merge`].
pub fn run_shard(
    spec: &ReproduceSpec,
    shard: Shard,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<ShardResults, LabError> {
    let wall0 = std::time::Instant::now();
    let outputs = run_jobs(spec, &shard.jobs(&plan(spec)), progress)?;
    Ok(ShardResults {
        spec: spec.clone(),
        shard,
        outputs,
        wall_s: wall0.elapsed().as_secs_f64(),
    })
}

/// A set of parts that do not make one run.
#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    /// No part given.
    #[error("no shard results given")]
    Empty,
    /// Parts of different runs.
    #[error("shard {a} and shard {b} are parts of different runs (their specifications differ)")]
    OtherRun {
        /// One part, `K/N`.
        a: String,
        /// The other.
        b: String,
    },
    /// A run split a different number of ways.
    #[error("shard {a} and shard {b} split the run a different number of ways")]
    OtherSplit {
        /// One part.
        a: String,
        /// The other.
        b: String,
    },
    /// A part given twice.
    #[error("shard {0} is given twice")]
    Twice(String),
    /// Parts missing.
    #[error("shards missing: {}", .0.join(", "))]
    Missing(Vec<String>),
    /// A part whose outputs are not the jobs its place in the split gives.
    #[error("shard {0} does not hold the jobs of its part of the run")]
    WrongJobs(String),
    /// The parts measured, but the run could not be assembled.
    #[error(transparent)]
    Lab(#[from] LabError),
}

/// Join the parts of one run into its results: the same, field for field, as [`run`] of the
/// whole; its wall time is the longest part's (as when the parts run side by side).
pub fn merge(parts: Vec<ShardResults>) -> Result<ReproduceResults, MergeError> {
    let first = parts.first().ok_or(MergeError::Empty)?;
    let spec = first.spec.clone();
    let plan = plan(&spec);
    check_parts(
        &parts,
        |p| p.shard,
        |a, b| a.spec == b.spec,
        |p| p.outputs.iter().map(JobOutput::id).collect::<Vec<_>>() == p.shard.jobs(&plan),
    )?;
    let wall_s = parts.iter().map(|p| p.wall_s).fold(0.0, f64::max);
    let outputs = parts.into_iter().flat_map(|p| p.outputs).collect();
    Ok(assemble(&spec, outputs, wall_s)?)
}

/// The most parts a run may be split into.
pub const MAX_SHARDS: usize = 100_000;

/// Check that `parts` are the parts of one run, each once, all of them: `same_run` compares
/// two parts' specifications, `right_jobs` whether a part holds the jobs of its place in the
/// split.
pub(crate) fn check_parts<P>(
    parts: &[P],
    shard: impl Fn(&P) -> Shard,
    same_run: impl Fn(&P, &P) -> bool,
    right_jobs: impl Fn(&P) -> bool,
) -> Result<(), MergeError> {
    let name = |s: &Shard| format!("{}/{}", s.index, s.count);
    let first = parts.first().ok_or(MergeError::Empty)?;
    let count = shard(first).count;
    // A part's count is read from its file: refuse one no run could have.
    if !shard(first).is_valid() || count > MAX_SHARDS {
        return Err(MergeError::WrongJobs(name(&shard(first))));
    }
    let mut seen = vec![false; count];
    for p in parts {
        let s = shard(p);
        if !same_run(first, p) {
            return Err(MergeError::OtherRun {
                a: name(&shard(first)),
                b: name(&s),
            });
        }
        if s.count != count {
            return Err(MergeError::OtherSplit {
                a: name(&shard(first)),
                b: name(&s),
            });
        }
        if s.index == 0 || s.index > count || !right_jobs(p) {
            return Err(MergeError::WrongJobs(name(&s)));
        }
        if std::mem::replace(&mut seen[s.index - 1], true) {
            return Err(MergeError::Twice(name(&s)));
        }
    }
    let missing: Vec<String> = (1..=count)
        .filter(|k| !seen[k - 1])
        .map(|k| format!("{k}/{count}"))
        .collect();
    if missing.is_empty() {
        Ok(())
    } else {
        Err(MergeError::Missing(missing))
    }
}

/// Run `jobs` of `spec` on rayon's pool; their outputs in the order of `jobs`.
pub fn run_jobs(
    spec: &ReproduceSpec,
    jobs: &[JobId],
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Vec<JobOutput>, LabError> {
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
    // An optimum search counts each of its gaits (the grid and at most 4 refinements).
    let optimum_walks = grid.len() + 4;
    let total: usize = jobs
        .iter()
        .map(|j| match j {
            JobId::Optimum { .. } => optimum_walks,
            _ => 1,
        })
        .sum();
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
    let sim = |seed| Simulator::new(spec.engine, seed);
    jobs.par_iter()
        .map(|job| -> Result<JobOutput, LabError> {
            Ok(match *job {
                JobId::Sweep { terrain, trial } => {
                    let (sw, value, p) = sweep[trial];
                    let report =
                        measure_gait(&terrains[terrain], sim(seed), p, spec.characterise.cycles)?;
                    finish(format!(
                        "characterise {} {:?} {value} mm",
                        spec.terrains[terrain], sw
                    ));
                    JobOutput::Sweep {
                        terrain,
                        trial,
                        result: SweepTrial {
                            sweep: sw,
                            value_mm: value,
                            report,
                        },
                    }
                }
                JobId::Optimum { terrain } => {
                    let walked = AtomicUsize::new(0);
                    let report = optimum_on_terrain(
                        &terrains[terrain],
                        sim(seed),
                        spec.optimum_cycles,
                        f,
                        &|_, _| {
                            walked.fetch_add(1, Ordering::Relaxed);
                            finish(format!("optimum {}", spec.terrains[terrain]));
                        },
                    )?;
                    // Account for refinements that were not needed, so the bar ends full.
                    for _ in walked.load(Ordering::Relaxed)..optimum_walks {
                        finish(format!(
                            "optimum {} (refinement not needed)",
                            spec.terrains[terrain]
                        ));
                    }
                    let report = OptimumReport {
                        terrain: spec.terrains[terrain].clone(),
                        ..report
                    };
                    JobOutput::Optimum { terrain, report }
                }
                JobId::Adapt {
                    terrain,
                    objective,
                    seed,
                } => {
                    let mut a = spec.adapt.clone();
                    a.objective = objective;
                    let r = adapt_on_terrain(&spec.terrains[terrain], sim(seed), &a, |_| {})?;
                    finish(format!(
                        "adapt {} {} seed {seed}",
                        spec.terrains[terrain],
                        objective.name()
                    ));
                    JobOutput::Adapt {
                        terrain,
                        objective,
                        seed,
                        report: Box::new(r),
                    }
                }
                JobId::Course => {
                    let c = walk_course(spec.course_patch_m, sim(seed))?;
                    finish("course grass → mulch → concrete".to_string());
                    JobOutput::Course(c)
                }
                JobId::ChangeCourse => {
                    let c = spec.change_course.as_ref().ok_or(LabError::Spec {
                        field: "change_course",
                        reason: "no course given".into(),
                    })?;
                    let r = crate::course::course_on_sim(c, sim(seed))?;
                    finish(format!("terrain-change course {}", c.patches.join(" → ")));
                    JobOutput::ChangeCourse(Box::new(r))
                }
            })
        })
        .collect()
}

/// The results of a run from every job's output (in any order); `wall_s` is recorded as the
/// run's wall time.
pub fn assemble(
    spec: &ReproduceSpec,
    outputs: Vec<JobOutput>,
    wall_s: f64,
) -> Result<ReproduceResults, LabError> {
    let f = spec.adapt.initial.frequency_hz;
    let sweep = sweep_trials(&spec.characterise);
    let terrains: Vec<Terrain> = spec
        .terrains
        .iter()
        .map(|n| Terrain::builtin(n))
        .collect::<Result<_, _>>()?;
    let missing = |what: String| LabError::Spec {
        field: "reproduce",
        reason: format!("no result for {what}"),
    };
    let n = terrains.len();
    let mut sweeps: Vec<Vec<Option<SweepTrial>>> = vec![vec![None; sweep.len()]; n];
    let mut optima: Vec<Option<OptimumReport>> = vec![None; n];
    let mut adapt = Vec::new();
    let mut course = None;
    let mut change_course = None;
    for o in outputs {
        match o {
            JobOutput::Sweep {
                terrain,
                trial,
                result,
            } => sweeps[terrain][trial] = Some(result),
            JobOutput::Optimum { terrain, report } => optima[terrain] = Some(report),
            JobOutput::Adapt {
                terrain,
                objective,
                seed,
                report,
            } => adapt.push((terrain, objective, seed, report)),
            JobOutput::Course(c) => course = Some(c),
            JobOutput::ChangeCourse(c) => change_course = Some(*c),
        }
    }
    adapt.sort_by_key(|(t, o, s, _)| (*t, *o as u8, *s));

    let mut characterise = Vec::new();
    let mut optimum = Vec::new();
    for ti in 0..n {
        let trials: Vec<SweepTrial> = std::mem::take(&mut sweeps[ti])
            .into_iter()
            .enumerate()
            .map(|(i, t)| {
                t.ok_or_else(|| missing(format!("{} sweep trial {i}", spec.terrains[ti])))
            })
            .collect::<Result<_, _>>()?;
        characterise.push(characterise_report(
            &spec.terrains[ti],
            TerrainClass::of(&terrains[ti]),
            spec.seed,
            &spec.characterise,
            trials,
        ));
        optimum.push(
            optima[ti]
                .take()
                .ok_or_else(|| missing(format!("the optimum on {}", spec.terrains[ti])))?,
        );
    }
    let course = course.ok_or_else(|| missing("the course walk".to_string()))?;
    if spec.change_course.is_some() && change_course.is_none() {
        return Err(missing("the terrain-change course".to_string()));
    }
    let expected_adapt = n * ObjectiveKind::ALL.len() * spec.seeds.len();
    if adapt.len() != expected_adapt {
        return Err(missing(format!(
            "{} of {expected_adapt} adaptation trials",
            expected_adapt - adapt.len().min(expected_adapt)
        )));
    }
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
        wall_s,
        simulated_s,
        engines: None,
    })
}
