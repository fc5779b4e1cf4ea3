//! Run-level summaries of a replay, and comparisons between runs: "is this ground different?".
//!
//! **Run summary** ([`RunAccumulator`] → [`RunSummary`]): per characteristic, for the robot and
//! for each leg by name, the mean of the per-cycle values over the run with a 95 % interval
//! `mean ± t₀.₉₇₅(n−1) · s/√n`, s the standard deviation *between cycles*. So the interval is
//! about the run's terrain, not one cycle's samples. A robot value counts only in cycles where
//! it has every leg (near the ends of a log, or after a gap, it may come from fewer legs); the
//! others are counted as partial and left out.
//!
//! **Comparison** ([`compare`]): for every pair of runs and every characteristic, Welch's
//! t-test on the two runs' robot-level cycle values (unequal variances; two-sided p from
//! Student's t with Welch–Satterthwaite degrees of freedom) and the standardised difference
//! `d = (m_A − m_B) / √((s_A² + s_B²)/2)` (Cohen's d). The pair's **distance** is
//! `√(Σ d²)` over the characteristics both runs have; two runs **differ** when any
//! characteristic's p is below `α / k` (Bonferroni over the k characteristics compared,
//! α = 0.05 by default).
//!
//! Assumption, and its limit: the cycles of a run are taken as independent draws. Successive
//! cycles on one patch of ground are correlated, so the p-values are optimistic; the distance
//! does not depend on it, and is what to rank runs by.
//!
//! ```
//! use terrastride_logs::map::RobotMap;
//! use terrastride_logs::replay::replay_csv;
//! use terrastride_logs::runs::{RunAccumulator, compare};
//! use terrastride_logs::synth::{SynthConfig, SynthLoads, SynthLog};
//!
//! let map = RobotMap::quadruped();
//! let run = |support_nm: f64, seed: u64| {
//!     let cfg = SynthConfig {
//!         duration_s: 30.0,
//!         load_noise_nm: 0.2,
//!         loads: SynthLoads { support_nm, ..SynthLoads::default() },
//!         seed,
//!         ..SynthConfig::default()
//!     };
//!     let mut acc = RunAccumulator::new(&map);
//!     replay_csv(SynthLog::new(cfg), "run.csv", &map, |c| {
//!         if c.reference.is_some() {
//!             acc.push(&c.characteristics);
//!         }
//!     })
//!     .unwrap();
//!     acc.finish()
//! };
//! let (a, b, c) = (run(1.2, 1), run(1.2, 2), run(2.0, 3));
//! let cmp = compare(&[("a".into(), a), ("b".into(), b), ("c".into(), c)], 0.05);
//! // The same ground is closer than the other one, which is told apart.
//! assert!(cmp.distance[0][1] < cmp.distance[0][2]);
//! assert!(cmp.pair(0, 2).unwrap().differ);
//! ```

use serde::Serialize;
use statrs::distribution::{ContinuousCDF, StudentsT};
use terrastride_core::binner::{CycleCharacteristics, RunningStats, t975};
use terrastride_core::characteristics::{Characteristic, PerCharacteristic};

use crate::map::RobotMap;

/// A characteristic's mean over a run's cycles.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RunStat {
    /// Cycles with a value.
    pub cycles: u64,
    /// Mean of the cycle values (N·m, or 1/(N·m) for slippage).
    pub mean: f64,
    /// Standard deviation between cycles (`None` with one cycle).
    pub std_dev: Option<f64>,
    /// Lower end of the 95 % interval of the mean.
    pub ci95_lo: f64,
    /// Upper end.
    pub ci95_hi: f64,
}

impl RunStat {
    fn from_stats(s: &RunningStats) -> Option<Self> {
        if s.count() == 0 {
            return None;
        }
        let sd = s.variance().map(f64::sqrt);
        let h = sd.map_or(f64::INFINITY, |sd| {
            t975(s.count() as f64 - 1.0) * sd / (s.count() as f64).sqrt()
        });
        Some(Self {
            cycles: s.count(),
            mean: s.mean(),
            std_dev: sd,
            ci95_lo: s.mean() - h,
            ci95_hi: s.mean() + h,
        })
    }
}

/// One leg's run summary.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LegRun {
    /// Leg name.
    pub leg: String,
    /// Per characteristic.
    pub values: PerCharacteristic<Option<RunStat>>,
}

/// A run's summary. See the [module documentation](self).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunSummary {
    /// Cycles with a reference cycle.
    pub cycles: u64,
    /// The robot's, over cycles where the robot value has every leg.
    pub robot: PerCharacteristic<Option<RunStat>>,
    /// Cycles left out of `robot` because the robot value lacked a leg.
    pub robot_partial_cycles: PerCharacteristic<u64>,
    /// Per leg, in map order.
    pub legs: Vec<LegRun>,
    /// With the body's speed in the log: the distance walked, and the robot's characteristics
    /// per metre walked.
    pub walked: Option<Walked>,
    /// The robot's cycle values kept for [`compare`] (at most [`KEPT_VALUES`] per
    /// characteristic, 8 bytes each); not serialised.
    #[serde(skip)]
    pub robot_values: PerCharacteristic<Vec<f64>>,
}

/// What a run's speed signal adds: how far the robot walked, and the characteristics per
/// metre walked.
///
/// A cycle's distance is `d = ∫ |v| dt` over its reference cycle (the speed interpolated
/// linearly between samples, held for at most `cleaning.gap_s` at either end); its value per
/// metre walked is the cycle's robot value over `d`, in the characteristic's unit per metre
/// (N·m/m, or 1/(N·m)/m for slippage). A leg's cycle spans parts of two reference cycles;
/// the reference cycle of the report's index gives its distance. Cycles shorter than
/// [`MIN_WALKED_M`] count as standing and give no per-metre value.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Walked {
    /// Cycles with a distance (speed samples across the whole cycle).
    pub cycles: u64,
    /// Of those, cycles that walked less than [`MIN_WALKED_M`].
    pub standing_cycles: u64,
    /// Distance walked over those cycles, m.
    pub distance_m: f64,
    /// Mean distance a cycle, m.
    pub mean_stride_m: f64,
    /// The robot's characteristics per metre walked (every leg, as [`RunSummary::robot`]).
    pub per_metre: PerCharacteristic<Option<RunStat>>,
    /// Their cycle values, kept for [`compare`] as [`RunSummary::robot_values`] are.
    #[serde(skip)]
    pub per_metre_values: PerCharacteristic<Vec<f64>>,
}

/// `∫ v dt` over `[start_s, end_s]` of speed samples `(t, v)` in time order: linear between
/// samples, the first and last value held out to the ends. `None` without samples, or where
/// the cycle has an interval without one longer than `gap_s` (ends included).
///
/// ```
/// use terrastride_logs::runs::distance_walked_m;
/// // 0 to 1 m/s over 2 s, sampled at 0, 0.5 and 2 s: 1 m, exactly.
/// let v = [(0.0, 0.0), (0.5, 0.25), (2.0, 1.0)];
/// assert_eq!(distance_walked_m(v.iter(), 0.0, 2.0, 2.0), Some(1.0));
/// // A sample interval longer than the gap: no distance.
/// assert_eq!(distance_walked_m(v.iter(), 0.0, 2.0, 1.0), None);
/// ```
pub fn distance_walked_m<'a>(
    speed: impl Iterator<Item = &'a (f64, f64)> + Clone,
    start_s: f64,
    end_s: f64,
    gap_s: f64,
) -> Option<f64> {
    let &(t_first, v_first) = speed.clone().next()?;
    let &(t_last, v_last) = speed.clone().last()?;
    if t_first - start_s > gap_s || end_s - t_last > gap_s {
        return None;
    }
    let mut d = v_first * (t_first - start_s).max(0.0) + v_last * (end_s - t_last).max(0.0);
    for (&(t0, v0), &(t1, v1)) in speed.clone().zip(speed.skip(1)) {
        let (lo, hi) = (t0.max(start_s), t1.min(end_s));
        if hi <= lo {
            continue;
        }
        if t1 - t0 > gap_s {
            return None;
        }
        let at = |t: f64| v0 + (v1 - v0) * (t - t0) / (t1 - t0);
        d += 0.5 * (at(lo) + at(hi)) * (hi - lo);
    }
    Some(d)
}

/// A cycle that walked less than this is standing: no value per metre walked, m.
pub const MIN_WALKED_M: f64 = 1e-3;

impl RunSummary {
    /// The run on its characteristics per metre walked, to [`compare`] runs walked at
    /// different speeds: `robot` and `robot_values` per metre, the per-leg values left out;
    /// `None` without the body's speed.
    pub fn per_metre_walked(&self) -> Option<RunSummary> {
        let w = self.walked.as_ref()?;
        Some(RunSummary {
            cycles: w.cycles - w.standing_cycles,
            robot: w.per_metre,
            robot_partial_cycles: self.robot_partial_cycles,
            legs: Vec::new(),
            walked: None,
            robot_values: w.per_metre_values.clone(),
        })
    }
}

/// Robot-level cycle values kept per characteristic for comparisons (a day at 1 Hz).
pub const KEPT_VALUES: usize = 1 << 17;

/// Robot-level values of a run, per characteristic: their running statistics, and the first
/// [`KEPT_VALUES`] of them for [`compare`].
#[derive(Default)]
struct RobotSeries {
    stats: PerCharacteristic<RunningStats>,
    kept: PerCharacteristic<Vec<f64>>,
}

impl RobotSeries {
    fn push(&mut self, ch: Characteristic, value: f64) {
        self.stats.get_mut(ch).push(value);
        let kept = self.kept.get_mut(ch);
        if kept.len() < KEPT_VALUES {
            kept.push(value);
        }
    }

    fn run_stats(&self) -> PerCharacteristic<Option<RunStat>> {
        PerCharacteristic::from_fn(|ch| RunStat::from_stats(self.stats.get(ch)))
    }
}

/// Builds a [`RunSummary`] from a replay's cycles as they close.
pub struct RunAccumulator {
    legs: Vec<String>,
    cycles: u64,
    robot: RobotSeries,
    partial: PerCharacteristic<u64>,
    per_leg: Vec<PerCharacteristic<RunningStats>>,
    walked_cycles: u64,
    standing_cycles: u64,
    distance_m: f64,
    per_metre: RobotSeries,
}

impl RunAccumulator {
    /// An accumulator for logs described by `map`.
    pub fn new(map: &RobotMap) -> Self {
        Self::for_legs(map.legs.iter().map(|l| l.name.clone()).collect())
    }

    /// An accumulator for a robot with these legs, in order.
    pub fn for_legs(legs: Vec<String>) -> Self {
        let n = legs.len();
        Self {
            legs,
            cycles: 0,
            robot: RobotSeries::default(),
            partial: PerCharacteristic::default(),
            per_leg: vec![PerCharacteristic::default(); n],
            walked_cycles: 0,
            standing_cycles: 0,
            distance_m: 0.0,
            per_metre: RobotSeries::default(),
        }
    }

    /// Add one cycle's characteristics (of a replay cycle that has its reference cycle, or a
    /// recorded cycle record).
    pub fn push(&mut self, k: &CycleCharacteristics) {
        self.cycles += 1;
        for ch in Characteristic::ALL {
            if let Some(e) = k.robot.get(ch) {
                if usize::from(e.legs) == self.legs.len() {
                    self.robot.push(ch, e.value);
                } else {
                    *self.partial.get_mut(ch) += 1;
                }
            }
            for (leg, values) in k.legs.iter().enumerate().take(self.per_leg.len()) {
                if let Some(e) = values.get(ch) {
                    self.per_leg[leg].get_mut(ch).push(e.value);
                }
            }
        }
    }

    /// Add the distance walked in a cycle already [pushed](Self::push), m: the cycle's robot
    /// values per metre walked.
    pub fn push_walked(&mut self, k: &CycleCharacteristics, distance_m: f64) {
        if !distance_m.is_finite() {
            return;
        }
        self.walked_cycles += 1;
        self.distance_m += distance_m;
        if distance_m < MIN_WALKED_M {
            self.standing_cycles += 1;
            return;
        }
        for ch in Characteristic::ALL {
            if let Some(e) = k.robot.get(ch)
                && usize::from(e.legs) == self.legs.len()
            {
                self.per_metre.push(ch, e.value / distance_m);
            }
        }
    }

    /// The summary so far.
    pub fn finish(&self) -> RunSummary {
        RunSummary {
            cycles: self.cycles,
            robot: self.robot.run_stats(),
            robot_partial_cycles: self.partial,
            legs: self
                .legs
                .iter()
                .zip(&self.per_leg)
                .map(|(leg, s)| LegRun {
                    leg: leg.clone(),
                    values: PerCharacteristic::from_fn(|ch| RunStat::from_stats(s.get(ch))),
                })
                .collect(),
            walked: (self.walked_cycles > 0).then(|| Walked {
                cycles: self.walked_cycles,
                standing_cycles: self.standing_cycles,
                distance_m: self.distance_m,
                mean_stride_m: self.distance_m / self.walked_cycles as f64,
                per_metre: self.per_metre.run_stats(),
                per_metre_values: self.per_metre.kept.clone(),
            }),
            robot_values: self.robot.kept.clone(),
        }
    }
}

/// One characteristic of one pair of runs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Difference {
    /// Which.
    pub characteristic: Characteristic,
    /// `mean_A − mean_B`.
    pub difference: f64,
    /// Cohen's d: the difference over `√((s_A² + s_B²)/2)`.
    pub standardised: f64,
    /// Welch's t.
    pub t: f64,
    /// Welch–Satterthwaite degrees of freedom.
    pub dof: f64,
    /// Two-sided p-value.
    pub p_value: f64,
}

/// One pair of runs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairComparison {
    /// Index of run A.
    pub a: usize,
    /// Index of run B.
    pub b: usize,
    /// Per characteristic both runs have (two or more cycles each, some spread).
    pub differences: Vec<Difference>,
    /// `√(Σ d²)` over them.
    pub distance: f64,
    /// Whether some characteristic's p is below `α / differences.len()`.
    pub differ: bool,
}

/// All pairs of a set of runs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    /// Run names, in the order given.
    pub runs: Vec<String>,
    /// The significance level before the Bonferroni correction.
    pub alpha: f64,
    /// Every pair, `a < b`.
    pub pairs: Vec<PairComparison>,
    /// Distances, symmetric, 0 on the diagonal, NaN where two runs share no characteristic.
    pub distance: Vec<Vec<f64>>,
}

impl Comparison {
    /// The comparison of runs `a` and `b` (either order).
    pub fn pair(&self, a: usize, b: usize) -> Option<&PairComparison> {
        let (a, b) = (a.min(b), a.max(b));
        self.pairs.iter().find(|p| p.a == a && p.b == b)
    }
}

/// Welch's test of two samples: `(difference of means, Cohen's d, t, dof)`; `None` with
/// fewer than two values in either or no spread at all.
fn welch(a: &[f64], b: &[f64]) -> Option<(f64, f64, f64, f64)> {
    let stats = |x: &[f64]| {
        let mut s = RunningStats::EMPTY;
        x.iter().for_each(|&v| s.push(v));
        s
    };
    let (sa, sb) = (stats(a), stats(b));
    let (va, vb) = (sa.variance()?, sb.variance()?);
    let (na, nb) = (sa.count() as f64, sb.count() as f64);
    let (qa, qb) = (va / na, vb / nb);
    let se2 = qa + qb;
    if se2.is_nan() || se2 <= 0.0 {
        return None;
    }
    let diff = sa.mean() - sb.mean();
    let t = diff / se2.sqrt();
    let dof = se2 * se2 / (qa * qa / (na - 1.0) + qb * qb / (nb - 1.0));
    let d = diff / (0.5 * (va + vb)).sqrt();
    Some((diff, d, t, dof.max(1.0)))
}

/// Compare runs pairwise on their robot-level cycle values. See the [module
/// documentation](self).
pub fn compare(runs: &[(String, RunSummary)], alpha: f64) -> Comparison {
    let n = runs.len();
    let mut distance = vec![vec![0.0; n]; n];
    let mut pairs = Vec::new();
    for a in 0..n {
        for b in a + 1..n {
            let mut differences = Vec::new();
            for ch in Characteristic::ALL {
                let (xa, xb) = (
                    runs[a].1.robot_values.get(ch),
                    runs[b].1.robot_values.get(ch),
                );
                let Some((difference, standardised, t, dof)) = welch(xa, xb) else {
                    continue;
                };
                let p_value =
                    StudentsT::new(0.0, 1.0, dof).map_or(f64::NAN, |d| 2.0 * d.sf(t.abs()));
                differences.push(Difference {
                    characteristic: ch,
                    difference,
                    standardised,
                    t,
                    dof,
                    p_value,
                });
            }
            let k = differences.len();
            let d = if k == 0 {
                f64::NAN
            } else {
                differences
                    .iter()
                    .map(|d| d.standardised.powi(2))
                    .sum::<f64>()
                    .sqrt()
            };
            distance[a][b] = d;
            distance[b][a] = d;
            let differ = differences.iter().any(|d| d.p_value < alpha / k as f64);
            pairs.push(PairComparison {
                a,
                b,
                differences,
                distance: d,
                differ,
            });
        }
    }
    Comparison {
        runs: runs.iter().map(|r| r.0.clone()).collect(),
        alpha,
        pairs,
        distance,
    }
}
