//! The experiments on the built-in simulator: a fresh [`Hexapod`] per trial, seeded.

use terrastride_gait::robot::RobotDescription;
use terrastride_sim::hexapod::{Hexapod, SimConfig};
use terrastride_sim::terrain::Terrain;

use crate::LabError;
use crate::adapt::{AdaptReport, AdaptSpec, run_trial};
use crate::trial::{NoObserver, TrialObserver};

/// A simulated PhantomX on `terrain` with the default simulator and `seed`.
pub fn hexapod(terrain: Terrain, seed: u64) -> Result<Hexapod, LabError> {
    let robot = RobotDescription::phantomx();
    let config = SimConfig {
        seed,
        ..SimConfig::default()
    };
    Ok(Hexapod::new(&robot, terrain, config)?)
}

/// An adaptation trial on a built-in terrain.
pub fn adapt_on_terrain(
    terrain: &str,
    seed: u64,
    spec: &AdaptSpec,
    progress: impl FnMut(f64),
) -> Result<AdaptReport, LabError> {
    adapt_observed(
        Terrain::builtin(terrain)?,
        seed,
        spec,
        &mut NoObserver,
        progress,
    )
}

/// An adaptation trial on `terrain`, watched by `observer`.
pub fn adapt_observed(
    terrain: Terrain,
    seed: u64,
    spec: &AdaptSpec,
    observer: &mut dyn TrialObserver,
    progress: impl FnMut(f64),
) -> Result<AdaptReport, LabError> {
    let robot = RobotDescription::phantomx();
    let mut plant = hexapod(terrain, seed)?;
    run_trial(&mut plant, &robot, spec, observer, progress)
}
