//! Sim-to-sim agreement: the same gait on the same terrain and seed on both physics engines,
//! side by side, and the gait `adapt` converges to on each.
//!
//! A finding that holds on one engine only may be an artefact of it. Both engines share the
//! robot description, the servo and electrical model and the foot–terrain law; only the
//! articulated dynamics differ ([`terrastride_sim::engine`]), so a difference here is one of
//! integrating the same mechanism.

use serde::{Deserialize, Serialize};
use terrastride_core::characteristics::{Characteristic, PerCharacteristic};
use terrastride_gait::cpg::{GaitBounds, GaitParams};
use terrastride_sim::engine::Engine;
use terrastride_sim::terrain::Terrain;

use crate::LabError;
use crate::adapt::{AdaptSpec, ObjectiveKind};
use crate::sim::{Simulator, adapt_on_terrain};
use crate::trial::NoObserver;
use crate::walk::{WalkReport, WalkSpec, walk_on_sim};

/// What to compare.
#[derive(Clone, Debug)]
pub struct AgreementSpec {
    /// Built-in terrains.
    pub terrains: Vec<String>,
    /// Seed of both engines' runs.
    pub seed: u64,
    /// The gait walked on both.
    pub params: GaitParams,
    /// Walking time, s.
    pub duration_s: f64,
    /// The adaptation trial run on both (`None`: not run).
    pub adapt: Option<AdaptSpec>,
}

impl Default for AgreementSpec {
    /// The four built-in terrains, seed 1, the tripod at L_H 30 mm, S_L 120 mm, 1 Hz for
    /// 20 s, and `adapt` with the measured cost of transport.
    fn default() -> Self {
        AgreementSpec {
            terrains: terrastride_sim::terrain::BUILTIN_NAMES
                .iter()
                .map(|s| s.to_string())
                .collect(),
            seed: 1,
            params: GaitParams {
                leg_height_m: 0.030,
                stride_m: 0.120,
                frequency_hz: 1.0,
            },
            duration_s: 20.0,
            adapt: Some(AdaptSpec::new(ObjectiveKind::Cot)),
        }
    }
}

/// One engine's figures on one terrain.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EngineFigures {
    /// The engine.
    pub engine: Engine,
    /// Forward displacement over the walk, m.
    pub distance_m: f64,
    /// Heading change, degrees.
    pub heading_drift_deg: f64,
    /// Mean bus current over the measured window, A.
    pub mean_current_a: Option<f64>,
    /// Cost of transport over the window.
    pub cost_of_transport: Option<f64>,
    /// Mean resistance over the cycles, N·m.
    pub resistance_nm: Option<f64>,
    /// Mean slippage, 1/(N·m).
    pub slippage_per_nm: Option<f64>,
    /// Mean sinkage, N·m.
    pub sinkage_nm: Option<f64>,
    /// Cycles with characteristics.
    pub cycles: usize,
    /// Simulated / wall-clock time of the walk.
    pub real_time_factor: f64,
    /// The adapted gait's leg height and stride, mm, and whether the filter converged.
    pub adapted: Option<AdaptedGait>,
    /// The robot's characteristics cycle by cycle (`None` where a cycle has no value).
    pub per_cycle: Vec<CycleValues>,
}

/// One cycle's robot characteristics, the estimates' values.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CycleValues {
    /// Reference cycle.
    pub cycle: i64,
    /// Slippage, 1/(N·m), sinkage and resistance, N·m.
    pub values: PerCharacteristic<Option<f64>>,
}

/// Where `adapt` ended.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdaptedGait {
    /// Leg height of the adapted window, mm.
    pub leg_height_mm: f64,
    /// Stride of the adapted window, mm.
    pub stride_mm: f64,
    /// Cost of transport of the adapted window.
    pub cost_of_transport: f64,
    /// %c_T: the adapted window's against the initial one's.
    pub percent_cot: f64,
    /// Whether the filter converged.
    pub converged: bool,
}

/// Both engines on one terrain.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TerrainAgreement {
    /// The terrain.
    pub terrain: String,
    /// rapier's figures.
    pub rapier: EngineFigures,
    /// MuJoCo's figures.
    pub mujoco: EngineFigures,
}

impl TerrainAgreement {
    /// The median over the cycles both engines measured of `|m − r| / |r|`, %, for
    /// characteristic `c` (`None` without such a cycle).
    pub fn per_cycle_median_pct(&self, c: Characteristic) -> Option<f64> {
        let mut d: Vec<f64> = self
            .rapier
            .per_cycle
            .iter()
            .filter_map(|r| {
                let m = self.mujoco.per_cycle.iter().find(|m| m.cycle == r.cycle)?;
                let (a, b) = ((*r.values.get(c))?, (*m.values.get(c))?);
                (a != 0.0).then(|| 100.0 * ((b - a) / a).abs())
            })
            .collect();
        if d.is_empty() {
            return None;
        }
        d.sort_by(f64::total_cmp);
        let n = d.len();
        Some(if n % 2 == 1 {
            d[n / 2]
        } else {
            0.5 * (d[n / 2 - 1] + d[n / 2])
        })
    }

    /// MuJoCo's `f` relative to rapier's, %: `100 (m − r) / |r|` (`None` when either is
    /// missing or rapier's is 0).
    pub fn relative_pct(&self, f: impl Fn(&EngineFigures) -> Option<f64>) -> Option<f64> {
        let (r, m) = (f(&self.rapier)?, f(&self.mujoco)?);
        (r != 0.0).then(|| 100.0 * (m - r) / r.abs())
    }
}

/// The comparison and what holds on both engines.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgreementReport {
    /// Seed.
    pub seed: u64,
    /// The gait walked, SI.
    pub params: GaitParams,
    /// Walking time, s.
    pub duration_s: f64,
    /// Per terrain.
    pub terrains: Vec<TerrainAgreement>,
    /// Terrains by mean resistance, least first, on rapier and on MuJoCo (a terrain without a
    /// resistance is left out).
    pub resistance_order: [Vec<String>; 2],
    /// The agreement criteria, each with its worst terrain.
    pub criteria: Vec<Criterion>,
    /// Findings of the report, each judged on both engines.
    pub findings: Vec<Finding>,
}

/// One cross-engine criterion: the largest difference over the terrains against its limit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Criterion {
    /// What is compared.
    pub quantity: String,
    /// The largest |difference| over the terrains, % (of rapier's value, or of the gait
    /// bounds' range for an adapted gait); `None` when no terrain has the figure.
    pub worst_pct: Option<f64>,
    /// The terrain of the largest difference.
    pub worst_terrain: Option<String>,
    /// The limit, %.
    pub limit_pct: f64,
    /// Terrains without the figure on either engine (a criterion with any is not met).
    pub missing: Vec<String>,
    /// `worst_pct ≤ limit_pct` on every terrain (false when a terrain has no figure).
    pub met: bool,
}

/// A finding of the report and whether it holds on each engine.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Finding {
    /// The claim.
    pub claim: String,
    /// It holds on rapier.
    pub rapier: bool,
    /// It holds on MuJoCo.
    pub mujoco: bool,
}

/// The limit of the distance and current criteria, % of rapier's value.
pub const WALK_LIMIT_PCT: f64 = 10.0;
/// The limit of the adapted gait's difference, % of the bounds' range.
pub const ADAPTED_LIMIT_PCT: f64 = 10.0;

impl AgreementReport {
    /// Whether both engines order the terrains by resistance alike.
    pub fn same_resistance_order(&self) -> bool {
        self.resistance_order[0] == self.resistance_order[1]
    }
}

fn figures(w: &WalkReport) -> EngineFigures {
    EngineFigures {
        engine: w.engine,
        distance_m: w.distance_m,
        heading_drift_deg: w.heading_drift_deg,
        mean_current_a: w.mean_bus_current_a,
        cost_of_transport: w.cost_of_transport,
        resistance_nm: w.means.resistance,
        slippage_per_nm: w.means.slippage,
        sinkage_nm: w.means.sinkage,
        cycles: w.cycles.len(),
        real_time_factor: w.real_time_factor,
        adapted: None,
        per_cycle: w
            .cycles
            .iter()
            .map(|c| CycleValues {
                cycle: c.characteristics.cycle,
                values: PerCharacteristic::from_fn(|k| {
                    c.characteristics.robot.get(k).as_ref().map(|e| e.value)
                }),
            })
            .collect(),
    }
}

fn criterion(
    rows: &[TerrainAgreement],
    quantity: &str,
    limit_pct: f64,
    diff_pct: impl Fn(&TerrainAgreement) -> Option<f64>,
) -> Criterion {
    let worst = rows
        .iter()
        .filter_map(|t| Some((diff_pct(t)?.abs(), &t.terrain)))
        .max_by(|a, b| a.0.total_cmp(&b.0));
    let missing: Vec<String> = rows
        .iter()
        .filter(|t| diff_pct(t).is_none())
        .map(|t| t.terrain.clone())
        .collect();
    Criterion {
        quantity: quantity.to_string(),
        worst_pct: worst.map(|w| w.0),
        worst_terrain: worst.map(|w| w.1.clone()),
        limit_pct,
        met: missing.is_empty() && worst.is_some_and(|w| w.0 <= limit_pct),
        missing,
    }
}

fn criteria(rows: &[TerrainAgreement], bounds: &GaitBounds) -> Vec<Criterion> {
    let mut v = vec![
        criterion(rows, "distance", WALK_LIMIT_PCT, |t| {
            t.relative_pct(|f| Some(f.distance_m))
        }),
        criterion(rows, "mean bus current", WALK_LIMIT_PCT, |t| {
            t.relative_pct(|f| f.mean_current_a)
        }),
    ];
    if rows.iter().any(|t| t.rapier.adapted.is_some()) {
        let range_mm = |b: [f64; 2]| (b[1] - b[0]) * 1e3;
        let (lh, sl) = (range_mm(bounds.leg_height_m), range_mm(bounds.stride_m));
        let adapted = |t: &TerrainAgreement, pick: fn(&AdaptedGait) -> f64, range: f64| {
            let (r, m) = (t.rapier.adapted?, t.mujoco.adapted?);
            Some(100.0 * (pick(&m) - pick(&r)) / range)
        };
        v.push(criterion(
            rows,
            "adapted leg height",
            ADAPTED_LIMIT_PCT,
            |t| adapted(t, |a| a.leg_height_mm, lh),
        ));
        v.push(criterion(rows, "adapted stride", ADAPTED_LIMIT_PCT, |t| {
            adapted(t, |a| a.stride_mm, sl)
        }));
    }
    v
}

/// Whether the report's findings hold on one engine: `pick` chooses its figures, `order` is
/// its ordering of the terrains by resistance.
fn holds_on(
    rows: &[TerrainAgreement],
    pick: fn(&TerrainAgreement) -> &EngineFigures,
    order: &[String],
) -> Vec<bool> {
    let rank = |name: &str| order.iter().position(|n| n == name);
    let sinkage = |name: &str| {
        rows.iter()
            .find(|t| t.terrain == name)
            .and_then(|t| pick(t).sinkage_nm)
    };
    vec![
        matches!(
            (rank("concrete"), rank("carpet"), rank("mulch")),
            (Some(a), Some(b), Some(c)) if a < b && b < c
        ),
        matches!((sinkage("mulch"), sinkage("concrete")), (Some(m), Some(c)) if m > c),
        !rows.is_empty()
            && rows
                .iter()
                .all(|t| pick(t).adapted.is_some_and(|a| a.percent_cot < 100.0)),
    ]
}

fn findings(rows: &[TerrainAgreement], order: &[Vec<String>; 2]) -> Vec<Finding> {
    let rapier = holds_on(rows, |t| &t.rapier, &order[0]);
    let mujoco = holds_on(rows, |t| &t.mujoco, &order[1]);
    let compared = |names: &[&str]| names.iter().all(|n| rows.iter().any(|t| t.terrain == *n));
    let adapted = !rows.is_empty() && rows.iter().all(|t| t.rapier.adapted.is_some());
    // Each claim applies when the run has what it speaks of.
    let claims = [
        (
            "resistance: concrete < carpet < mulch",
            compared(&["concrete", "carpet", "mulch"]),
        ),
        (
            "sinkage: mulch > concrete",
            compared(&["concrete", "mulch"]),
        ),
        (
            "adapt --objective cot lowers c_T on every terrain (%c_T < 100)",
            adapted,
        ),
    ];
    claims
        .into_iter()
        .enumerate()
        .filter(|(_, (_, applies))| *applies)
        .map(|(i, (claim, _))| Finding {
            claim: claim.to_string(),
            rapier: rapier[i],
            mujoco: mujoco[i],
        })
        .collect()
}

fn order_by_resistance(
    rows: &[TerrainAgreement],
    pick: fn(&TerrainAgreement) -> &EngineFigures,
) -> Vec<String> {
    // A terrain without a resistance has no place in the order.
    let mut v: Vec<(f64, String)> = rows
        .iter()
        .filter_map(|r| Some((pick(r).resistance_nm?, r.terrain.clone())))
        .collect();
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    v.into_iter().map(|(_, n)| n).collect()
}

/// Walk and adapt per `spec` on both engines; `progress(done, total)` after each run.
///
/// # Errors
/// An engine this build does not carry, an unknown terrain, or a run that fails (the
/// plant's refusals included) on either engine.
pub fn agreement(
    spec: &AgreementSpec,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<AgreementReport, LabError> {
    use rayon::prelude::*;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let runs: Vec<(usize, Engine)> = (0..spec.terrains.len())
        .flat_map(|t| [(t, Engine::Rapier), (t, Engine::Mujoco)])
        .collect();
    let per_run = if spec.adapt.is_some() { 2 } else { 1 };
    let total = runs.len() * per_run;
    let done = AtomicUsize::new(0);
    let tick = || progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
    let results: Vec<EngineFigures> = runs
        .par_iter()
        .map(|&(t, engine)| -> Result<EngineFigures, LabError> {
            let name = &spec.terrains[t];
            let mut walk = WalkSpec::new(
                Terrain::builtin(name)?,
                spec.params,
                spec.duration_s,
                spec.seed,
            );
            walk.sim.engine = engine;
            let w = walk_on_sim(&walk, &mut NoObserver, |_| {})?;
            tick();
            let mut f = figures(&w);
            if let Some(a) = &spec.adapt {
                let r = adapt_on_terrain(name, Simulator::new(engine, spec.seed), a, |_| {})?;
                tick();
                f.adapted = Some(AdaptedGait {
                    leg_height_mm: r.adapted.leg_height_mm,
                    stride_mm: r.adapted.stride_mm,
                    cost_of_transport: r.adapted.cost_of_transport,
                    percent_cot: r.percent_cot,
                    converged: r.converged,
                });
            }
            Ok(f)
        })
        .collect::<Result<_, _>>()?;
    let mut it = results.into_iter();
    let mut terrains = Vec::with_capacity(spec.terrains.len());
    for name in &spec.terrains {
        let (Some(rapier), Some(mujoco)) = (it.next(), it.next()) else {
            break;
        };
        terrains.push(TerrainAgreement {
            terrain: name.clone(),
            rapier,
            mujoco,
        });
    }
    let resistance_order = [
        order_by_resistance(&terrains, |r| &r.rapier),
        order_by_resistance(&terrains, |r| &r.mujoco),
    ];
    let robot = terrastride_gait::robot::RobotDescription::phantomx();
    Ok(AgreementReport {
        seed: spec.seed,
        params: spec.params,
        duration_s: spec.duration_s,
        criteria: criteria(&terrains, &GaitBounds::for_robot(&robot)),
        findings: findings(&terrains, &resistance_order),
        terrains,
        resistance_order,
    })
}
