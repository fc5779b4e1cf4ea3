//! The experiments on the built-in simulator: a fresh [`Hexapod`] per trial, seeded, on
//! the engine a [`Simulator`] names.

use terrastride_gait::robot::RobotDescription;
pub use terrastride_sim::engine::Engine;
use terrastride_sim::hexapod::{Hexapod, SimConfig};
use terrastride_sim::terrain::Terrain;

use crate::LabError;
use crate::adapt::{AdaptReport, AdaptSpec, run_trial};
use crate::trial::{NoObserver, TrialObserver};

/// Which simulator a trial runs on: the physics engine and the seed of every random element.
/// A bare seed is the default engine, rapier: `adapt_on_terrain("grass", 3, …)` and
/// `adapt_on_terrain("grass", Simulator::new(Engine::Mujoco, 3), …)` run the same trial on
/// the two engines.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Simulator {
    /// The articulated-dynamics engine.
    pub engine: Engine,
    /// The seed (terrain relief, telemetry drops and jitter).
    pub seed: u64,
}

impl Simulator {
    /// `engine` with `seed`.
    pub fn new(engine: Engine, seed: u64) -> Self {
        Simulator { engine, seed }
    }
}

impl From<u64> for Simulator {
    /// The default engine with `seed`.
    fn from(seed: u64) -> Self {
        Simulator {
            engine: Engine::default(),
            seed,
        }
    }
}

/// A simulated PhantomX on `terrain` with the default simulator settings on `sim`'s engine
/// and seed.
pub fn hexapod(terrain: Terrain, sim: impl Into<Simulator>) -> Result<Hexapod, LabError> {
    let sim = sim.into();
    let robot = RobotDescription::phantomx();
    let config = SimConfig {
        seed: sim.seed,
        engine: sim.engine,
        ..SimConfig::default()
    };
    Ok(Hexapod::new(&robot, terrain, config)?)
}

/// An adaptation trial on a built-in terrain.
pub fn adapt_on_terrain(
    terrain: &str,
    sim: impl Into<Simulator>,
    spec: &AdaptSpec,
    progress: impl FnMut(f64),
) -> Result<AdaptReport, LabError> {
    adapt_observed(
        Terrain::builtin(terrain)?,
        sim,
        spec,
        &mut NoObserver,
        progress,
    )
}

/// An adaptation trial on `terrain`, watched by `observer`.
pub fn adapt_observed(
    terrain: Terrain,
    sim: impl Into<Simulator>,
    spec: &AdaptSpec,
    observer: &mut dyn TrialObserver,
    progress: impl FnMut(f64),
) -> Result<AdaptReport, LabError> {
    let robot = RobotDescription::phantomx();
    let mut plant = hexapod(terrain, sim)?;
    run_trial(&mut plant, &robot, spec, observer, progress)
}
