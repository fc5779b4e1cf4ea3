//! `characterise` and `optimum` split across machines.
//!
//! Every fixed-gait walk of a characterisation sweep or of an optimum search's grid is a fresh
//! simulator seeded alike, so no walk depends on another: part K of N ([`Shard`]) walks every
//! N-th gait from the K-th ([`run_part`]), and [`merge`] assembles the parts into the report
//! one run gives, bit for bit. An optimum search's refinement (at most four gaits around the
//! grid's best) needs the whole grid, so `merge` walks it, on the same seeded simulator.
//!
//! ```no_run
//! use terrastride_lab::experiments::CharacteriseSpec;
//! use terrastride_lab::reproduce::Shard;
//! use terrastride_lab::sim::Engine;
//! use terrastride_lab::split::{merge, run_part, SplitCommand, SplitRun, TerrainSource};
//!
//! let run = SplitRun {
//!     command: SplitCommand::Characterise { spec: CharacteriseSpec::default() },
//!     terrain: TerrainSource::builtin("mulch")?,
//!     engine: Engine::Rapier,
//!     seed: 1,
//! };
//! let parts = (1..=3)
//!     .map(|k| run_part(&run, Shard { index: k, count: 3 }, &|_, _| {}))
//!     .collect::<Result<Vec<_>, _>>()?;
//! let report = merge(parts, &|_, _| {})?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use serde::{Deserialize, Serialize};
use terrastride_gait::cpg::{GaitBounds, GaitParams};
use terrastride_gait::robot::RobotDescription;
use terrastride_sim::engine::Engine;
use terrastride_sim::terrain::{Terrain, builtin_toml};

use crate::LabError;
use crate::experiments::{
    CharacteriseReport, CharacteriseSpec, FailedGait, OptimumReport, SweepTrial, failed_gait,
    measure_gait, optimum_after_grid, optimum_grid, optimum_point, report_on, sweep_trials,
};
use crate::fixed::FixedReport;
use crate::reproduce::{MergeError, Shard, check_parts};
use crate::sim::Simulator;

/// A split run's terrain as TOML text, so that every part and the merge walk the same ground
/// without needing the file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TerrainSource {
    /// Where the text came from (`builtin:NAME` or the file's path), for errors.
    pub origin: String,
    /// The terrain's TOML.
    pub toml: String,
}

impl TerrainSource {
    /// A built-in terrain.
    pub fn builtin(name: &str) -> Result<Self, LabError> {
        Ok(TerrainSource {
            origin: format!("builtin:{name}"),
            toml: builtin_toml(name)?.to_string(),
        })
    }

    /// A terrain (or course) TOML file.
    pub fn file(path: &std::path::Path) -> Result<Self, LabError> {
        let toml = std::fs::read_to_string(path).map_err(|source| {
            terrastride_sim::error::TerrainError::Io {
                path: path.display().to_string(),
                source,
            }
        })?;
        Ok(TerrainSource {
            origin: path.display().to_string(),
            toml,
        })
    }

    /// The terrain, parsed and validated.
    pub fn load(&self) -> Result<Terrain, LabError> {
        Ok(Terrain::from_toml_str(&self.toml, &self.origin)?)
    }
}

/// Which command is split, with its settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "name", rename_all = "lowercase")]
pub enum SplitCommand {
    /// The characterisation sweep: its trials are the walks.
    Characterise {
        /// What the sweep walks.
        spec: CharacteriseSpec,
    },
    /// The optimum search: its grid is the walks; the merge walks the refinement.
    Optimum {
        /// Measured cycles per gait.
        cycles: u32,
        /// Step frequency, Hz.
        frequency_hz: f64,
    },
}

/// A run to split: the command, its terrain, engine and seed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SplitRun {
    /// The command and its settings.
    pub command: SplitCommand,
    /// The ground.
    pub terrain: TerrainSource,
    /// The engine of every walk.
    pub engine: Engine,
    /// The seed of every walk.
    pub seed: u64,
}

impl SplitRun {
    /// The run's independent walks, in order: the sweep's trials, or the optimum's grid.
    pub fn gaits(&self) -> Vec<GaitParams> {
        match &self.command {
            SplitCommand::Characterise { spec } => {
                sweep_trials(spec).into_iter().map(|(_, _, p)| p).collect()
            }
            SplitCommand::Optimum { frequency_hz, .. } => optimum_grid(
                &GaitBounds::for_robot(&RobotDescription::phantomx()),
                *frequency_hz,
            ),
        }
    }

    fn cycles(&self) -> u32 {
        match &self.command {
            SplitCommand::Characterise { spec } => spec.cycles,
            SplitCommand::Optimum { cycles, .. } => *cycles,
        }
    }

    fn simulator(&self) -> Simulator {
        Simulator::new(self.engine, self.seed)
    }
}

/// What one walk of a part gave.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WalkOutcome {
    /// The measurement.
    Walked(Box<FixedReport>),
    /// The walk failed (an optimum's gait only: a failed trial ends a sweep).
    Failed(FailedGait),
}

/// One part of a split run: the walks of its place in the split.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SplitPart {
    /// The whole run (every part of one run has the same).
    pub run: SplitRun,
    /// Which part.
    pub shard: Shard,
    /// `(index in the run's walks, outcome)`, in order.
    pub walks: Vec<(usize, WalkOutcome)>,
    /// Its wall-clock time, s.
    pub wall_s: f64,
}

/// The merged report.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum SplitReport {
    /// A characterisation sweep's.
    Characterise(CharacteriseReport),
    /// An optimum search's.
    Optimum(OptimumReport),
}

/// Walk part `shard` of `run` (in parallel, rayon); `progress(done, total)` as walks finish.
///
/// # Errors
/// The terrain does not load, or a walk fails in a way that ends the run: any failed trial
/// of a sweep, or an error of an optimum's that is not its gait's.
pub fn run_part(
    run: &SplitRun,
    shard: Shard,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<SplitPart, LabError> {
    use rayon::prelude::*;
    use std::sync::atomic::{AtomicUsize, Ordering};
    if !shard.is_valid() {
        return Err(LabError::Spec {
            field: "shard",
            reason: format!(
                "{}/{} is not K/N with 1 <= K <= N",
                shard.index, shard.count
            ),
        });
    }
    let wall0 = std::time::Instant::now();
    let terrain = run.terrain.load()?;
    let mine: Vec<(usize, GaitParams)> = run
        .gaits()
        .into_iter()
        .enumerate()
        .filter(|&(i, _)| shard.takes(i))
        .collect();
    let done = AtomicUsize::new(0);
    let optimum = matches!(run.command, SplitCommand::Optimum { .. });
    let walks = mine
        .par_iter()
        .map(|&(i, p)| {
            let outcome = match measure_gait(&terrain, run.simulator(), p, run.cycles()) {
                Ok(r) => WalkOutcome::Walked(Box::new(r)),
                Err(e) if optimum => WalkOutcome::Failed(failed_gait(e)?),
                Err(e) => return Err(e),
            };
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, mine.len());
            Ok((i, outcome))
        })
        .collect::<Result<_, LabError>>()?;
    Ok(SplitPart {
        run: run.clone(),
        shard,
        walks,
        wall_s: wall0.elapsed().as_secs_f64(),
    })
}

/// Join the parts of one split run into its report: the same, field for field, as the
/// command run whole. An optimum's refinement is walked here; `progress(done, total)` as
/// its gaits finish.
pub fn merge(
    parts: Vec<SplitPart>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<SplitReport, MergeError> {
    let first = parts.first().ok_or(MergeError::Empty)?;
    let run = first.run.clone();
    let n = run.gaits().len();
    check_parts(
        &parts,
        |p| p.shard,
        |a, b| a.run == b.run,
        |p| {
            let sweep = matches!(p.run.command, SplitCommand::Characterise { .. });
            p.walks.iter().map(|w| w.0).collect::<Vec<_>>()
                == (0..n).filter(|&i| p.shard.takes(i)).collect::<Vec<_>>()
                && !(sweep
                    && p.walks
                        .iter()
                        .any(|w| matches!(w.1, WalkOutcome::Failed(_))))
        },
    )?;
    let mut walks: Vec<(usize, WalkOutcome)> = parts.into_iter().flat_map(|p| p.walks).collect();
    walks.sort_by_key(|w| w.0);
    let terrain = run.terrain.load()?;
    let sim = run.simulator();
    match &run.command {
        SplitCommand::Characterise { spec } => {
            let mut trials = Vec::with_capacity(n);
            for ((sweep, value_mm, _), (i, outcome)) in sweep_trials(spec).into_iter().zip(walks) {
                let WalkOutcome::Walked(report) = outcome else {
                    // Refused by `check_parts` above: a sweep's part holds no failed trial.
                    return Err(MergeError::WrongJobs(format!("holding walk {i}")));
                };
                trials.push(SweepTrial {
                    sweep,
                    value_mm,
                    report: *report,
                });
            }
            Ok(SplitReport::Characterise(report_on(
                &terrain, sim.seed, spec, trials,
            )))
        }
        SplitCommand::Optimum {
            cycles,
            frequency_hz,
        } => {
            let (mut points, mut failed) = (Vec::new(), Vec::new());
            for (_, outcome) in walks {
                match outcome {
                    WalkOutcome::Walked(r) => points.push(optimum_point(&r)),
                    WalkOutcome::Failed(f) => failed.push(f),
                }
            }
            use std::sync::atomic::{AtomicUsize, Ordering};
            let (done, total) = (AtomicUsize::new(0), AtomicUsize::new(4));
            let walk = |p: &GaitParams| {
                let r = measure_gait(&terrain, sim, *p, *cycles)?;
                progress(
                    done.fetch_add(1, Ordering::Relaxed) + 1,
                    total.load(Ordering::Relaxed),
                );
                Ok(optimum_point(&r))
            };
            let report =
                optimum_after_grid(&terrain, sim, *frequency_hz, points, failed, &walk, &|k| {
                    total.store(k, Ordering::Relaxed)
                })?;
            Ok(SplitReport::Optimum(report))
        }
    }
}
