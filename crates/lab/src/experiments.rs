//! The §4.2 characterisation sweep, its Table 2-style verdicts, and the optimum fixed gait.

use serde::{Deserialize, Serialize};
use terrastride_core::characteristics::Characteristic;
use terrastride_gait::cpg::{GaitBounds, GaitParams};
use terrastride_gait::robot::RobotDescription;
use terrastride_sim::terrain::Terrain;

use crate::LabError;
use crate::fixed::{FixedReport, FixedWalk, walk_fixed};
use crate::sim::{Simulator, hexapod};
use crate::trial::{DEFAULT_CONTROL_PERIOD_S, NoObserver, TrialObserver};

/// The paper's two classes of terrain (§4.2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TerrainClass {
    /// Flat ground (the paper's concrete and carpet).
    Even,
    /// Ground with relief: a height field or holes (the paper's grass and mulch).
    Uneven,
}

impl TerrainClass {
    /// The class of `terrain`: uneven when any patch has relief (a height field of non-zero
    /// amplitude, or holes), even otherwise. Loose or vegetated layers do not count: they
    /// drag on the feet, but the ground under them is flat.
    pub fn of(terrain: &Terrain) -> Self {
        let uneven = terrain.patches.iter().any(|(_, s)| {
            s.relief
                .is_some_and(|r| r.amplitude > 0.0 || (r.hole_density > 0.0 && r.hole_depth > 0.0))
        });
        if uneven {
            TerrainClass::Uneven
        } else {
            TerrainClass::Even
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            TerrainClass::Even => "even",
            TerrainClass::Uneven => "uneven",
        }
    }
}

/// Hooks of a sweep of trials (the characterisation): each trial runs on a fresh plant whose
/// time starts again at 0, between [`SweepObserver::begin_trial`] and
/// [`SweepObserver::end_trial`], and every tick and cycle of it is shown as to a
/// [`TrialObserver`].
pub trait SweepObserver: TrialObserver {
    /// A trial of the sweep starts (on a fresh plant).
    fn begin_trial(&mut self, trial: &TrialStart) {
        let _ = trial;
    }
    /// A trial of the sweep ended with this measurement.
    fn end_trial(&mut self, trial: &SweepTrial) {
        let _ = trial;
    }
}

impl SweepObserver for NoObserver {}

/// What the characterisation sweep walks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CharacteriseSpec {
    /// Leg heights of the constant-stride sweep, mm.
    pub leg_heights_mm: Vec<f64>,
    /// The constant stride of that sweep, mm.
    pub fixed_stride_mm: f64,
    /// Strides of the constant-leg-height sweep, mm.
    pub strides_mm: Vec<f64>,
    /// The constant leg height of that sweep, mm.
    pub fixed_leg_height_mm: f64,
    /// Step frequency, Hz.
    pub frequency_hz: f64,
    /// Measured cycles per trial.
    pub cycles: u32,
}

impl Default for CharacteriseSpec {
    /// The paper's four-and-four design, scaled to PhantomX legs (S_L ≤ 195 mm here, where
    /// the paper's robot reached 500 mm): L_H 20/30/40/50 mm at S_L 120 mm, S_L
    /// 60/100/140/180 mm at L_H 30 mm, 1 Hz, 6 cycles each.
    fn default() -> Self {
        CharacteriseSpec {
            leg_heights_mm: vec![20.0, 30.0, 40.0, 50.0],
            fixed_stride_mm: 120.0,
            strides_mm: vec![60.0, 100.0, 140.0, 180.0],
            fixed_leg_height_mm: 30.0,
            frequency_hz: 1.0,
            cycles: 6,
        }
    }
}

/// Which parameter a sweep varies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sweep {
    /// L_H varies at constant S_L.
    LegHeight,
    /// S_L varies at constant L_H.
    Stride,
}

/// One trial of a sweep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepTrial {
    /// Which sweep.
    pub sweep: Sweep,
    /// The varied parameter's value, mm.
    pub value_mm: f64,
    /// The measurement.
    pub report: FixedReport,
}

/// The shape of a characteristic along a sweep.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Trend {
    /// Changes by less than the threshold end to end and at every point.
    Negligible,
    /// Rises (end over start beyond the threshold), without an interior dip.
    Increase,
    /// Falls.
    Decrease,
    /// Falls first, then rises (an interior minimum beyond the threshold on both sides).
    DecreaseThenIncrease,
    /// Rises first, then falls.
    IncreaseThenDecrease,
}

impl Trend {
    /// Words for a report.
    pub fn describe(self) -> &'static str {
        match self {
            Trend::Negligible => "negligible change",
            Trend::Increase => "increase",
            Trend::Decrease => "decrease",
            Trend::DecreaseThenIncrease => "initial decrease, then increase",
            Trend::IncreaseThenDecrease => "initial increase, then decrease",
        }
    }
}

/// Classify `values` (in sweep order) with relative threshold `threshold` (e.g. 0.1 = 10 %
/// of the mean). An interior extreme counts when it is beyond the threshold from both ends.
pub fn classify_trend(values: &[f64], threshold: f64) -> Option<Trend> {
    if values.len() < 2 || values.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    let tol = threshold * mean.abs().max(f64::MIN_POSITIVE);
    let (first, last) = (values[0], values[values.len() - 1]);
    let (imin, &vmin) = values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let (imax, &vmax) = values
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))?;
    let interior = |i: usize| i > 0 && i + 1 < values.len();
    if interior(imin) && first - vmin > tol && last - vmin > tol {
        return Some(Trend::DecreaseThenIncrease);
    }
    if interior(imax) && vmax - first > tol && vmax - last > tol {
        return Some(Trend::IncreaseThenDecrease);
    }
    Some(if last - first > tol {
        Trend::Increase
    } else if first - last > tol {
        Trend::Decrease
    } else {
        Trend::Negligible
    })
}

/// The sweep on one terrain.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CharacteriseReport {
    /// Terrain.
    pub terrain: String,
    /// Class (even / uneven), from the terrain's relief.
    pub class: TerrainClass,
    /// Seed.
    pub seed: u64,
    /// What was walked.
    pub spec: CharacteriseSpec,
    /// Every trial.
    pub trials: Vec<SweepTrial>,
    /// Trend of (sweep, characteristic) on this terrain, 10 % threshold.
    pub trends: Vec<(Sweep, Characteristic, Option<Trend>)>,
}

/// Relative threshold of the trend verdicts.
pub const TREND_THRESHOLD: f64 = 0.10;

/// Trends of every characteristic along both sweeps.
pub fn trends_of(trials: &[SweepTrial]) -> Vec<(Sweep, Characteristic, Option<Trend>)> {
    let mut out = Vec::new();
    for sweep in [Sweep::LegHeight, Sweep::Stride] {
        for c in Characteristic::ALL {
            let v: Vec<f64> = trials
                .iter()
                .filter(|t| t.sweep == sweep)
                .filter_map(|t| t.report.summary.get(c).map(|s| s.mean))
                .collect();
            out.push((sweep, c, classify_trend(&v, TREND_THRESHOLD)));
        }
    }
    out
}

/// The trials of the sweep, in order (for running them in parallel).
pub fn sweep_trials(spec: &CharacteriseSpec) -> Vec<(Sweep, f64, GaitParams)> {
    let f = spec.frequency_hz;
    let mut v = Vec::new();
    for &lh in &spec.leg_heights_mm {
        v.push((
            Sweep::LegHeight,
            lh,
            GaitParams {
                leg_height_m: lh * 1e-3,
                stride_m: spec.fixed_stride_mm * 1e-3,
                frequency_hz: f,
            },
        ));
    }
    for &sl in &spec.strides_mm {
        v.push((
            Sweep::Stride,
            sl,
            GaitParams {
                leg_height_m: spec.fixed_leg_height_mm * 1e-3,
                stride_m: sl * 1e-3,
                frequency_hz: f,
            },
        ));
    }
    v
}

/// Standing time before a measured fixed gait, s.
pub const MEASURE_SETTLE_S: f64 = 0.5;
/// The window of a measured fixed gait starts at this reference cycle (cycle 0 starts from
/// standing and cycle 1 still carries its transient; both are skipped).
pub const MEASURE_FIRST_CYCLE: u32 = 2;

/// The fixed walk of one measured gait: [`MEASURE_SETTLE_S`] settling, `cycles` cycles from
/// cycle [`MEASURE_FIRST_CYCLE`], the default control period.
pub fn measured_walk(params: GaitParams, cycles: u32) -> FixedWalk {
    FixedWalk::new(params, MEASURE_SETTLE_S, MEASURE_FIRST_CYCLE, cycles)
}

/// One fixed-gait measurement on the simulator ([`measured_walk`]); a failed walk's error
/// names the gait.
pub fn measure_gait(
    terrain: &Terrain,
    sim: impl Into<Simulator>,
    params: GaitParams,
    cycles: u32,
) -> Result<FixedReport, LabError> {
    measure_gait_observed(
        terrain,
        sim,
        &measured_walk(params, cycles),
        &mut NoObserver,
    )
}

/// One fixed walk on a fresh simulator, watched by `observer`.
pub fn measure_gait_observed(
    terrain: &Terrain,
    sim: impl Into<Simulator>,
    walk: &FixedWalk,
    observer: &mut dyn TrialObserver,
) -> Result<FixedReport, LabError> {
    let robot = RobotDescription::phantomx();
    let mut plant = hexapod(terrain.clone(), sim)?;
    walk_fixed(&mut plant, &robot, walk, observer).map_err(|e| match e {
        // The plant stopped the walk (tipped over, lost its feet, diverged): this gait's
        // failure. Any other error is not the gait's, and stays as it is.
        e @ LabError::Plant(_) => LabError::GaitWalk {
            leg_height_mm: walk.params.leg_height_m * 1e3,
            stride_mm: walk.params.stride_m * 1e3,
            frequency_hz: walk.params.frequency_hz,
            source: Box::new(e),
        },
        e => e,
    })
}

/// A trial of a sweep as it starts: which one, and how it is walked and measured (what a
/// replay needs to walk it again).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialStart {
    /// Index in [`sweep_trials`] order, from 0.
    pub index: u32,
    /// Trials in the sweep.
    pub count: u32,
    /// Which sweep.
    pub sweep: Sweep,
    /// The varied parameter's value, mm.
    pub value_mm: f64,
    /// The gait walked.
    pub params: GaitParams,
    /// Standing time first, s.
    pub settle_s: f64,
    /// First reference cycle of the window.
    pub first_cycle: u32,
    /// Cycles in the window.
    pub cycles: u32,
    /// Controller period, s.
    #[serde(default = "default_control_period_s")]
    pub control_period_s: f64,
}

fn default_control_period_s() -> f64 {
    DEFAULT_CONTROL_PERIOD_S
}

impl TrialStart {
    /// The fixed walk this trial is.
    pub fn walk(&self) -> FixedWalk {
        FixedWalk {
            params: self.params,
            settle_s: self.settle_s,
            first_cycle: self.first_cycle,
            cycles: self.cycles,
            control_period_s: self.control_period_s,
        }
    }
}

/// Assemble a report from trials run in `sweep_trials` order.
pub fn characterise_report(
    terrain: &str,
    class: TerrainClass,
    seed: u64,
    spec: &CharacteriseSpec,
    trials: Vec<SweepTrial>,
) -> CharacteriseReport {
    CharacteriseReport {
        terrain: terrain.to_string(),
        class,
        seed,
        spec: spec.clone(),
        trends: trends_of(&trials),
        trials,
    }
}

/// [`characterise_report`] for trials walked on `terrain`.
pub(crate) fn report_on(
    terrain: &Terrain,
    seed: u64,
    spec: &CharacteriseSpec,
    trials: Vec<SweepTrial>,
) -> CharacteriseReport {
    characterise_report(&terrain.name, TerrainClass::of(terrain), seed, spec, trials)
}

/// One point of the optimum search.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OptimumPoint {
    /// L_H, mm.
    pub leg_height_mm: f64,
    /// S_L, mm.
    pub stride_mm: f64,
    /// Measured c_T (Eq. 2).
    #[serde(with = "crate::finite")]
    pub cost_of_transport: f64,
    /// Mean current, A.
    pub current_a: f64,
    /// Speed, m/s.
    pub speed_mps: f64,
}

/// The best fixed gait on a terrain.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OptimumReport {
    /// Terrain.
    pub terrain: String,
    /// Seed.
    pub seed: u64,
    /// Every gait walked, grid then refinement.
    pub points: Vec<OptimumPoint>,
    /// The lowest c_T found.
    pub best: OptimumPoint,
    /// Gaits whose walk failed (the robot tipped over, lost its feet, went through the
    /// ground): left out of the search, each with why.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub failed: Vec<FailedGait>,
}

/// A gait of the optimum search whose walk failed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FailedGait {
    /// Leg height, mm.
    pub leg_height_mm: f64,
    /// Stride, mm.
    pub stride_mm: f64,
    /// The error, with its causes.
    pub reason: String,
}

/// The coarse grid of the optimum search: L_H 20/30/40/50 mm × S_L at 40, 60, 80 and 100 %
/// of the S_L range's top (the c_T falls steeply at short strides, which are never optimal).
pub fn optimum_grid(bounds: &GaitBounds, frequency_hz: f64) -> Vec<GaitParams> {
    let lhs: [f64; 4] = [0.020, 0.030, 0.040, 0.050];
    let top = bounds.stride_m[1];
    let sls = [0.4 * top, 0.6 * top, 0.8 * top, top];
    let mut v = Vec::new();
    for &lh in &lhs {
        for &sl in &sls {
            v.push(GaitParams {
                leg_height_m: lh.clamp(bounds.leg_height_m[0], bounds.leg_height_m[1]),
                stride_m: sl.clamp(bounds.stride_m[0], bounds.stride_m[1]),
                frequency_hz,
            });
        }
    }
    v
}

/// The refinement around the best grid point: ±5 mm L_H and −10 % of the top S_L (and
/// +10 % where that stays inside), clamped to the bounds, without repeats.
pub fn optimum_refinement(bounds: &GaitBounds, best: &GaitParams) -> Vec<GaitParams> {
    let top = bounds.stride_m[1];
    let mut v: Vec<GaitParams> = Vec::new();
    for (dl, ds) in [
        (-0.005, 0.0),
        (0.005, 0.0),
        (0.0, -0.1 * top),
        (0.0, 0.1 * top),
    ] {
        let p = GaitParams {
            leg_height_m: (best.leg_height_m + dl)
                .clamp(bounds.leg_height_m[0], bounds.leg_height_m[1]),
            stride_m: (best.stride_m + ds).clamp(bounds.stride_m[0], bounds.stride_m[1]),
            frequency_hz: best.frequency_hz,
        };
        let same = |a: &GaitParams| {
            (a.leg_height_m - p.leg_height_m).abs() < 1e-9 && (a.stride_m - p.stride_m).abs() < 1e-9
        };
        if !same(best) && !v.iter().any(same) {
            v.push(p);
        }
    }
    v
}

/// The point of a measurement.
pub fn optimum_point(r: &FixedReport) -> OptimumPoint {
    OptimumPoint {
        leg_height_mm: r.window.leg_height_mm,
        stride_mm: r.window.stride_mm,
        cost_of_transport: r.window.cost_of_transport,
        current_a: r.window.current_a,
        speed_mps: r.window.speed_mps,
    }
}

/// The lowest-c_T point (`None` for none).
pub fn best_point(points: &[OptimumPoint]) -> Option<OptimumPoint> {
    points
        .iter()
        .filter(|p| p.cost_of_transport.is_finite())
        .min_by(|a, b| a.cost_of_transport.total_cmp(&b.cost_of_transport))
        .cloned()
}

/// The characterisation sweep of `spec` on `terrain`, trials in parallel (rayon);
/// `progress()` is called from worker threads as each trial finishes.
pub fn characterise_on_terrain(
    terrain: &Terrain,
    sim: impl Into<Simulator>,
    spec: &CharacteriseSpec,
    progress: &(dyn Fn() + Sync),
) -> Result<CharacteriseReport, LabError> {
    use rayon::prelude::*;
    let sim = sim.into();
    let seed = sim.seed;
    let trials: Vec<SweepTrial> = sweep_trials(spec)
        .par_iter()
        .map(|&(sweep, value_mm, p)| {
            let report = measure_gait(terrain, sim, p, spec.cycles)?;
            progress();
            Ok(SweepTrial {
                sweep,
                value_mm,
                report,
            })
        })
        .collect::<Result<_, LabError>>()?;
    Ok(report_on(terrain, seed, spec, trials))
}

/// The characterisation sweep of `spec` on `terrain` with every trial watched by `observer`:
/// the trials run one after another in [`sweep_trials`] order (so a recording holds them in
/// that order, whatever the thread count), each between [`SweepObserver::begin_trial`] and
/// [`SweepObserver::end_trial`]. Each trial is a fresh seeded simulator, so the report equals
/// [`characterise_on_terrain`]'s.
pub fn characterise_observed(
    terrain: &Terrain,
    sim: impl Into<Simulator>,
    spec: &CharacteriseSpec,
    observer: &mut dyn SweepObserver,
    progress: &dyn Fn(),
) -> Result<CharacteriseReport, LabError> {
    let sim = sim.into();
    let seed = sim.seed;
    let plan = sweep_trials(spec);
    let mut trials = Vec::with_capacity(plan.len());
    for (index, &(sweep, value_mm, params)) in plan.iter().enumerate() {
        let walk = measured_walk(params, spec.cycles);
        let start = TrialStart {
            index: index as u32,
            count: plan.len() as u32,
            sweep,
            value_mm,
            params,
            settle_s: walk.settle_s,
            first_cycle: walk.first_cycle,
            cycles: walk.cycles,
            control_period_s: walk.control_period_s,
        };
        observer.begin_trial(&start);
        let report = measure_gait_observed(terrain, sim, &walk, observer)?;
        let trial = SweepTrial {
            sweep,
            value_mm,
            report,
        };
        observer.end_trial(&trial);
        progress();
        trials.push(trial);
    }
    Ok(report_on(terrain, seed, spec, trials))
}

/// The optimum search on `terrain`: [`optimum_grid`], then [`optimum_refinement`] around its
/// best, each gait measured for `cycles` cycles, in parallel (rayon). `progress(done, total)`
/// is called as gaits finish (the total grows once the refinement is known).
pub fn optimum_on_terrain(
    terrain: &Terrain,
    sim: impl Into<Simulator>,
    cycles: u32,
    frequency_hz: f64,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<OptimumReport, LabError> {
    use rayon::prelude::*;
    let sim = sim.into();
    use std::sync::atomic::{AtomicUsize, Ordering};
    let bounds = GaitBounds::for_robot(&RobotDescription::phantomx());
    let grid = optimum_grid(&bounds, frequency_hz);
    let total = AtomicUsize::new(grid.len() + 4);
    let done = AtomicUsize::new(0);
    let walk = |p: &GaitParams| -> Result<OptimumPoint, LabError> {
        let r = measure_gait(terrain, sim, *p, cycles)?;
        let d = done.fetch_add(1, Ordering::Relaxed) + 1;
        progress(d, total.load(Ordering::Relaxed));
        Ok(optimum_point(&r))
    };
    let mut failed = Vec::new();
    let points = keep_walked(grid.par_iter().map(walk).collect(), &mut failed)?;
    optimum_after_grid(terrain, sim, frequency_hz, points, failed, &walk, &|n| {
        total.store(grid.len() + n, Ordering::Relaxed)
    })
}

/// The optimum search once its grid is walked (`points` walked, `failed` not, both in grid
/// order): the refinement around the grid's best, each gait through `walk` (in parallel),
/// and the report. `refinements(n)` learns how many gaits the refinement walks.
pub(crate) fn optimum_after_grid(
    terrain: &Terrain,
    sim: Simulator,
    frequency_hz: f64,
    mut points: Vec<OptimumPoint>,
    mut failed: Vec<FailedGait>,
    walk: &(dyn Fn(&GaitParams) -> Result<OptimumPoint, LabError> + Sync),
    refinements: &dyn Fn(usize),
) -> Result<OptimumReport, LabError> {
    use rayon::prelude::*;
    let bounds = GaitBounds::for_robot(&RobotDescription::phantomx());
    let no_progress = |failed: &[FailedGait]| LabError::Spec {
        field: "optimum",
        reason: match failed.first() {
            Some(f) => format!(
                "no gait of the search moved the robot forward; {} walks failed, the first: {}",
                failed.len(),
                f.reason
            ),
            None => "no gait of the search moved the robot forward".into(),
        },
    };
    let best = best_point(&points).ok_or_else(|| no_progress(&failed))?;
    let refine = optimum_refinement(
        &bounds,
        &GaitParams {
            leg_height_m: best.leg_height_mm * 1e-3,
            stride_m: best.stride_mm * 1e-3,
            frequency_hz,
        },
    );
    refinements(refine.len());
    let more = keep_walked(refine.par_iter().map(walk).collect(), &mut failed)?;
    points.extend(more);
    let best = best_point(&points).ok_or_else(|| no_progress(&failed))?;
    Ok(OptimumReport {
        terrain: terrain.name.clone(),
        seed: sim.seed,
        points,
        best,
        failed,
    })
}

/// A gait of the optimum search whose walk failed, or `e` itself when the failure is not the
/// gait's.
pub(crate) fn failed_gait(e: LabError) -> Result<FailedGait, LabError> {
    match &e {
        LabError::GaitWalk {
            leg_height_mm,
            stride_mm,
            ..
        } => Ok(FailedGait {
            leg_height_mm: *leg_height_mm,
            stride_mm: *stride_mm,
            reason: terrastride_gait::error::chain(&e),
        }),
        _ => Err(e),
    }
}

/// The points of the gaits that walked; a gait whose walk failed goes to `failed` with its
/// reason, and any other error ends the search.
fn keep_walked(
    results: Vec<Result<OptimumPoint, LabError>>,
    failed: &mut Vec<FailedGait>,
) -> Result<Vec<OptimumPoint>, LabError> {
    let mut points = Vec::new();
    for r in results {
        match r {
            Ok(p) => points.push(p),
            Err(e) => failed.push(failed_gait(e)?),
        }
    }
    Ok(points)
}
