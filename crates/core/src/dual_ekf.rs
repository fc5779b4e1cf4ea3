//! The Dual Extended Kalman Filter of the paper (§3.3, Fig. 4), made to work (see "What makes it
//! converge" below).
//!
//! Two coupled filters run once per gait cycle `k`:
//!
//! 1. **Model-parameter EKFs**, one per characteristic (and one for the measured cost of
//!    transport when the objective needs it). State θ (Eq. 1 parameters), random-walk
//!    prediction `P_θ ← P_θ + Q_θ` with `Q_θ = (q · prior sd)²`. The measurement `z_k` is the
//!    characteristic measured at the gait parameters `P_k` actually walked. A single scalar
//!    cannot identify five parameters, so the state update is the MAP (iterated-EKF) solution
//!    over a sliding window of the last `W` observations:
//!
//!    ```text
//!    θ_k = argmin_θ  Σ_j ((z_j − C(P_j; θ)) / σ_j)²  +  ‖L⁻¹ (θ − θ_k|k−1)‖²,   L Lᵀ = P_θ
//!    ```
//!
//!    solved by the bounded trust-region-reflective solver from two starts, a
//!    variable-projection grid start and the predicted θ ([`crate::fit::fit_multistart`]). The
//!    covariance is then updated with the newest observation's Jacobian `H = ∂C/∂θ` (complex
//!    step, at the new θ) and a Cholesky-based gain ([`crate::ekf`]).
//! 2. **The gait-parameter EKF.** With the current models, `P* = argmin Σ_k w_k C_k(P)` inside
//!    the bounds ([`crate::gait_opt::solve_gait`]). In the paper's form
//!    ([`GaitCorrection::ModelPrediction`]) the corrective term is `y = C(P*) − C(P)` with
//!    `C(P)` the models' prediction at the nominal `P`, `H = ∂C/∂P` (complex step), and the
//!    update `P ← P + K y` is a damped Gauss–Newton step toward `P*`. In the direct form
//!    ([`GaitCorrection::Direct`]) `y = P* − P`, `H = I`. Either way `P` is then projected
//!    onto the bounds and sent to the CPG.
//!
//! What makes it converge (the paper's scheme taken literally locks into a wrong basin within a
//! few cycles):
//! - the multi-start by variable projection (fix 1),
//! - process noise `Q_θ = (0.1 · prior sd)²` so the model can move (fix 2),
//! - a dither on the walked gait that never dies out (fix 3), with signs cycling
//!   `(+,+), (+,−), (−,−), (−,+)` (a Gray code in general). In its plain form,
//!   `d = max(0.1 · 0.93^k, 0.03) · range` reflected where `P + d` would leave the bounds, it
//!   misses the criteria of every one of the four campaigns on the synthetic plant of
//!   `tests/dual_ekf_synthetic.rs` in its worst case, for two reasons:
//!   - *On a bound the reflected dither walks the same point `d` inside it every cycle*, so
//!     the slope there goes unmeasured, and in a corner every cycle walks the same gait: the
//!     window fills with one point and the models never learn the slope that would lead out
//!     (at 1 % noise, 5 of the 60 runs whose optimum is on the L_H bound froze in the
//!     (20, 20) mm corner, 12.5–13 % of the range from the optimum).
//!     [`DitherAtBound::Centre`] walks the pair `d` inside the bound instead.
//!   - *The objective is flat* (10 % of the range off the optimum costs 0.2 % of c_T), so
//!     the final optimum is only as good as the spread of the gaits in the window: a dither
//!     that reaches 3 % of the range by cycle 17 leaves the models extrapolating from a
//!     cluster.
//!
//!   The default therefore starts wider and decays slower, `max(0.2 · 0.97^k, 0.05)`,
//!   centred at the bounds, with a 40-cycle trend window (with 25, the cot worst case at 1 %
//!   noise was 16.6 %: the trend's AIC gate, passed by noise now and then, threw `P*` about
//!   in the flat S_L direction late in a run). All four campaigns then meet their criteria
//!   (`tests/dual_ekf_synthetic.rs`: worst P error at cycle 60, 1 % noise: torque 5.8 %, cot
//!   9.2 %). Short trials judged on how soon the gait settles use the plain schedule,
//!   [`DualEkfConfig::with_fast_settling`]: on the simulated robot, whose models misfit,
//!   the wider dither injects variance that the flat L_H direction turns into wander, and
//!   of the 20 `cot` trials of `reproduce` one missed convergence within 45 cycles and one
//!   took 43 s, over the paper's slowest 42.9 s,
//! - `P*` by a coarse grid and a bounded local refinement (fix 4),
//! - convergence judged on the nominal `P`, dither excluded: `|ΔP_i| < 0.5 % · range_i` for 3
//!   cycles (fix 5).
//!
//! Objectives: [`Objective::Torque`] is the paper's weighted sum of the three characteristics.
//! [`Objective::Cot`] is ours: the measured cost of transport of each cycle is modelled too.
//! A single power law is monotone in each gait parameter, so on its own it can only place the
//! optimum in a corner of the bounds; the cost-of-transport model is therefore, in two stages:
//! 1. the non-negative combination `β_0 + Σ_k β_k Ĉ_k(P)` of the three characteristic models
//!    and a power-law model of the cost of transport itself, β fitted over the whole window
//!    (non-negative least squares, every active set tried);
//! 2. plus a convex quadratic trend `Σ_i γ_i u_i² + λ_i u_i` (`u_i` the gait parameter scaled
//!    to `[0, 1]` over its bounds, `γ_i ≥ 0`) fitted to the stack's residuals over the most
//!    recent [`DualEkfConfig::trend_window`] cycles, kept only if it lowers the Akaike
//!    information criterion, with a ridge prior on its coefficients and the noise scale taken
//!    from the residuals (see `CotStack`). It gives the objective the curvature the separable
//!    power laws cannot have, locally, where the gait is.
//!
//! Robustness: a non-finite or non-positive measurement is rejected and reported; a failed
//! fit or factorisation resets the affected covariance to its prior and is reported as a
//! [`FilterEvent`]; the gait parameters are finite and inside their bounds after every call,
//! whatever the input.
//!
//! ```
//! use terrastride_core::characteristics::PerCharacteristic;
//! use terrastride_core::dual_ekf::{CycleObservation, DualEkf, DualEkfConfig, Measurement, Objective};
//! use terrastride_core::model::{ModelForm, PowerLawModel};
//! let cfg = DualEkfConfig::new(
//!     vec![20.0, 20.0], vec![50.0, 240.0],
//!     Objective::Torque { weights: PerCharacteristic { slippage: 2.0, sinkage: 3.0, resistance: 1.0 } },
//! ).unwrap();
//! let mut filter = DualEkf::new(cfg, &[35.0, 130.0]).unwrap();
//! let direct = PowerLawModel::new(ModelForm::Direct, 2);
//! let inverse = PowerLawModel::new(ModelForm::Inverse, 2);
//! let mut walked = filter.command_mm().to_vec();
//! for _ in 0..20 {
//!     let m = |v: f64| Some(Measurement { value: v, sigma: None });
//!     let obs = CycleObservation {
//!         walked_mm: &walked,
//!         characteristics: PerCharacteristic {
//!             slippage: m(inverse.value(&[0.05, 0.8, 0.02, 0.9, 0.2], &walked)),
//!             sinkage: m(direct.value(&[8.0, -0.6, 0.0005, 1.2, 0.3], &walked)),
//!             resistance: m(direct.value(&[0.02, 1.3, 0.001, 1.1, 0.5], &walked)),
//!         },
//!         cot: None,
//!     };
//!     let update = filter.step(&obs);
//!     walked = update.command_mm.clone();
//!     assert!(walked[0] >= 20.0 && walked[0] <= 50.0 && walked[1] >= 20.0 && walked[1] <= 240.0);
//! }
//! ```

use crate::characteristics::{Characteristic, PerCharacteristic};
use crate::ekf::{EkfError, kalman_update};
use crate::fit::{FitData, Prior, fit_multistart};
use crate::gait_opt::{GaitSolveOptions, ObjectiveTerm, solve_gait};
#[allow(unused_imports)] // needed without `std`, where float methods come from libm
use crate::math::Float;
use crate::math::clamp_finite;
use crate::model::{ModelForm, PowerLawModel};
use crate::trf::TrfOptions;
use alloc::vec;
use alloc::vec::Vec;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// What the gait adapter minimises.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Objective {
    /// The paper's objective: `Σ_k w_k C_k(P)` over the three characteristics.
    Torque {
        /// Weight of each characteristic (non-negative, not all zero).
        weights: PerCharacteristic<f64>,
    },
    /// The measured cost of transport, modelled per cycle (see the module docs).
    Cot,
}

/// How the gait EKF forms its corrective term.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GaitCorrection {
    /// The paper's: `y = C(P*) − C(P)` with model predictions, `H = ∂C/∂P`.
    ModelPrediction,
    /// `y = P* − P`, `H = I`.
    Direct,
}

/// What the excitation dither does near a bound (fix 3 of the module docs, a dither that never
/// dies out; see there for what each costs). [`DualEkfConfig::new`] takes
/// [`DitherAtBound::Centre`]; the `Default` (and serde default) is [`DitherAtBound::Reflect`],
/// what a configuration saved before the field existed walked.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DitherAtBound {
    /// The plain rule of fix 3: where `P + d` would leave the bounds, walk `P − d`. On a bound
    /// both signs then walk the same point, `d` inside it, so that parameter stops varying and,
    /// once the window holds only such cycles, the models learn nothing more about it.
    #[default]
    Reflect,
    /// Where `P − d` or `P + d` would leave the bounds, walk the pair centred `d` inside the
    /// bound (`lo` and `lo + 2d`, or `hi − 2d` and `hi`): with `P` on the bound, the same mean
    /// offset as the reflection, but the parameter keeps varying by `2d`, so the slope at the
    /// bound stays measured.
    Centre,
}

/// Configuration of the Dual EKF; [`DualEkfConfig::new`] fills the defaults (the fixes of the
/// module docs, with the wider, centred dither of fix 3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DualEkfConfig {
    /// Lower bounds of the gait parameters, mm.
    pub lower_mm: Vec<f64>,
    /// Upper bounds of the gait parameters, mm.
    pub upper_mm: Vec<f64>,
    /// What to minimise.
    pub objective: Objective,
    /// Corrective-term form of the gait EKF.
    pub correction: GaitCorrection,
    /// Sliding window of observations per model (W). On the synthetic plant of
    /// `tests/dual_ekf_synthetic.rs`, 60 rather than 30 halved the worst-case gait error
    /// (8.7 % → 6 % of the range at 1 % noise, objective gap at cycle 40 from 4.5 % to 0.2 %),
    /// so 60 is the default.
    pub window: usize,
    /// Observations needed before a model is fitted and used.
    pub min_observations: usize,
    /// Grid points per exponent of the variable-projection start (0 disables it).
    pub exponent_grid: usize,
    /// Relative tolerance (`ftol`, `xtol`) of the per-cycle fits. Looser than SciPy's 1e-8:
    /// the fit is warm-started every cycle, so it keeps refining across cycles.
    pub fit_tolerance: f64,
    /// Residual evaluations allowed per start of a per-cycle fit.
    pub fit_max_evaluations: usize,
    /// Grid of the gait problem.
    pub gait_grid: Vec<usize>,
    /// Prior standard deviation of θ as a fraction of each parameter's bound range.
    pub prior_sd_fraction: f64,
    /// Model process noise: `Q_θ = (q · prior sd)²` per cycle.
    pub model_process_fraction: f64,
    /// Relative measurement standard deviation assumed when a measurement comes without one.
    pub default_relative_sigma: f64,
    /// Initial gait covariance: `(f · range)²`.
    pub gait_initial_fraction: f64,
    /// Gait process noise per cycle: `(f · range)²`. With the default measurement noise the
    /// steady-state gain is about 0.3: the nominal gait follows `P*` smoothed over a few cycles.
    pub gait_process_fraction: f64,
    /// Gait measurement noise: relative (model-prediction form) or fraction of range (direct).
    pub gait_measurement_fraction: f64,
    /// Dither: initial amplitude, fraction of range.
    pub dither_initial: f64,
    /// Dither: decay per cycle.
    pub dither_decay: f64,
    /// Dither: floor, fraction of range.
    pub dither_floor: f64,
    /// What the dither does where `P ± d` would leave the bounds (absent in a serialised
    /// configuration from before it existed: the reflection).
    #[serde(default)]
    pub dither_at_bound: DitherAtBound,
    /// Convergence: nominal change below this fraction of range…
    pub convergence_fraction: f64,
    /// …for this many consecutive cycles.
    pub convergence_cycles: u32,
    /// Most recent observations the quadratic trend of [`Objective::Cot`] is fitted to
    /// (0 turns the trend off, leaving the plain non-negative stack of the power-law models).
    pub trend_window: usize,
}

/// A configuration that cannot work.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// Something about the configuration is wrong; the message says what.
    #[error("invalid Dual EKF configuration: {field}: {reason}")]
    Invalid {
        /// Field name.
        field: &'static str,
        /// What is wrong.
        reason: &'static str,
    },
}

impl DualEkfConfig {
    /// The defaults for the given bounds and objective, validated: the fixes of the module
    /// docs, with the wider dither (`max(0.2 · 0.97^k, 0.05)` of the range, centred at the
    /// bounds), a trend window of 40 and a window of 60; see the module docs, and
    /// [`DualEkfConfig::with_fast_settling`] for the plain dither of fix 3.
    pub fn new(
        lower_mm: Vec<f64>,
        upper_mm: Vec<f64>,
        objective: Objective,
    ) -> Result<Self, ConfigError> {
        let cfg = Self {
            lower_mm,
            upper_mm,
            objective,
            correction: GaitCorrection::Direct,
            window: 60,
            min_observations: 6,
            exponent_grid: 25,
            fit_tolerance: 1e-6,
            fit_max_evaluations: 60,
            gait_grid: vec![16, 23],
            prior_sd_fraction: 0.25,
            model_process_fraction: 0.1,
            default_relative_sigma: 0.03,
            gait_initial_fraction: 0.3,
            gait_process_fraction: 0.02,
            gait_measurement_fraction: 0.05,
            dither_initial: 0.2,
            dither_decay: 0.97,
            dither_floor: 0.05,
            dither_at_bound: DitherAtBound::Centre,
            convergence_fraction: 0.005,
            convergence_cycles: 3,
            trend_window: 40,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// The excitation schedule for short trials judged on how soon the gait settles (the
    /// paper's adaptation trials, `terrastride-lab`): fix 3 in its plain form,
    /// `d = max(0.1 · 0.93^k, 0.03) · range` reflected at the bounds, and a 25-cycle trend
    /// window. It explores less than [`DualEkfConfig::new`]'s schedule, so the nominal gait
    /// settles sooner (on the simulated robot every `cot` trial of `reproduce` converged
    /// within the paper's 42.9 s), but on a flat objective it settles less accurately (the
    /// synthetic campaigns of `tests/dual_ekf_synthetic.rs` at 1 % noise, worst P error in %
    /// of the range: torque 13
    /// against the default's 5.8, cot 74 against 9.2; see the module docs, fix 3).
    pub fn with_fast_settling(mut self) -> Self {
        self.dither_initial = 0.1;
        self.dither_decay = 0.93;
        self.dither_floor = 0.03;
        self.dither_at_bound = DitherAtBound::Reflect;
        self.trend_window = 25;
        self
    }

    /// Number of gait parameters.
    pub fn n_gait(&self) -> usize {
        self.lower_mm.len()
    }

    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field, reason| Err(ConfigError::Invalid { field, reason });
        let n = self.lower_mm.len();
        if n == 0 || n > crate::fit::MAX_GAIT_PARAMS {
            return bad("lower_mm", "between 1 and 6 gait parameters are supported");
        }
        if self.upper_mm.len() != n {
            return bad("upper_mm", "must have as many entries as lower_mm");
        }
        for i in 0..n {
            let (lo, hi) = (self.lower_mm[i], self.upper_mm[i]);
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo) {
                return bad(
                    "lower_mm/upper_mm",
                    "bounds must be finite, positive and lower < upper",
                );
            }
        }
        if let Objective::Torque { weights } = &self.objective {
            let w = [weights.slippage, weights.sinkage, weights.resistance];
            if w.iter().any(|v| !(v.is_finite() && *v >= 0.0)) || w.iter().all(|v| *v == 0.0) {
                return bad(
                    "objective.weights",
                    "must be finite, non-negative and not all zero",
                );
            }
        }
        if self.window < 3 {
            return bad("window", "must be at least 3");
        }
        if self.min_observations < 2 || self.min_observations > self.window {
            return bad("min_observations", "must be between 2 and the window");
        }
        for (field, v) in [
            ("prior_sd_fraction", self.prior_sd_fraction),
            ("default_relative_sigma", self.default_relative_sigma),
            ("gait_initial_fraction", self.gait_initial_fraction),
            ("gait_process_fraction", self.gait_process_fraction),
            ("gait_measurement_fraction", self.gait_measurement_fraction),
            ("convergence_fraction", self.convergence_fraction),
            ("fit_tolerance", self.fit_tolerance),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, "must be finite and positive");
            }
        }
        for (field, v) in [
            ("model_process_fraction", self.model_process_fraction),
            ("dither_initial", self.dither_initial),
            ("dither_floor", self.dither_floor),
        ] {
            if !(v.is_finite() && (0.0..=0.5).contains(&v)) {
                return bad(field, "must be in [0, 0.5]");
            }
        }
        if !(self.dither_decay.is_finite() && (0.0..=1.0).contains(&self.dither_decay)) {
            return bad("dither_decay", "must be in [0, 1]");
        }
        if self.fit_max_evaluations < 5 {
            return bad("fit_max_evaluations", "must be at least 5");
        }
        if self.convergence_cycles == 0 {
            return bad("convergence_cycles", "must be at least 1");
        }
        Ok(())
    }

    fn range(&self, i: usize) -> f64 {
        self.upper_mm[i] - self.lower_mm[i]
    }
}

/// A measured value with an optional standard deviation (same units as the value).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// The value.
    pub value: f64,
    /// Its standard deviation; `None` uses the configured relative default.
    pub sigma: Option<f64>,
}

/// What one gait cycle yielded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleObservation<'a> {
    /// Gait parameters actually walked in the cycle, mm (the previous command).
    pub walked_mm: &'a [f64],
    /// Measured characteristics (robot means); `None` where the cycle gave no value.
    pub characteristics: PerCharacteristic<Option<Measurement>>,
    /// Measured cost of transport of the cycle, if available.
    pub cot: Option<Measurement>,
}

/// Which model a report is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelSource {
    /// One of the terrain characteristics.
    Characteristic(Characteristic),
    /// The cost-of-transport model.
    CostOfTransport,
}

/// Something the filter did that the caller should know about; the filter has recovered.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "event")]
pub enum FilterEvent {
    /// A measurement was non-finite or non-positive and was not used.
    MeasurementRejected {
        /// Which model.
        source: ModelSource,
        /// The value received.
        value: f64,
    },
    /// The walked gait parameters were non-finite or out of bounds; the cycle's data was not
    /// used.
    WalkedRejected,
    /// A model fit failed; θ was kept.
    FitFailed {
        /// Which model.
        source: ModelSource,
    },
    /// A model covariance lost positive definiteness and was reset to the prior.
    ModelCovarianceReset {
        /// Which model.
        source: ModelSource,
    },
    /// The gait problem could not be solved this cycle; the nominal gait was kept.
    GaitSolveFailed,
    /// The gait covariance update failed and was reset to its initial value.
    GaitCovarianceReset,
}

/// The filter's answer for a cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CycleUpdate {
    /// Cycles processed so far (this one included).
    pub cycle: u64,
    /// Nominal gait parameters (the adapted gait, dither excluded), mm, inside bounds.
    pub nominal_mm: Vec<f64>,
    /// What to walk next cycle (nominal plus dither), mm, inside bounds.
    pub command_mm: Vec<f64>,
    /// The models' optimum this cycle, if the models were ready.
    pub optimum_mm: Option<Vec<f64>>,
    /// The models' objective at the optimum.
    pub predicted_objective: Option<f64>,
    /// Whether the convergence test holds this cycle.
    pub converged: bool,
    /// The first cycle at which the convergence test held, if ever.
    pub converged_at_cycle: Option<u64>,
    /// What happened that the caller should know.
    pub events: Vec<FilterEvent>,
}

/// A ring of observations (slot order is irrelevant to least squares).
#[derive(Clone, Debug)]
struct Window {
    n_gait: usize,
    capacity: usize,
    next: usize,
    len: usize,
    p_mm: Vec<f64>,
    z: Vec<f64>,
    sigma: Vec<f64>,
}

impl Window {
    fn new(n_gait: usize, capacity: usize) -> Self {
        Self {
            n_gait,
            capacity,
            next: 0,
            len: 0,
            p_mm: vec![0.0; n_gait * capacity],
            z: vec![0.0; capacity],
            sigma: vec![0.0; capacity],
        }
    }

    fn push(&mut self, p: &[f64], z: f64, sigma: f64) {
        let s = self.next;
        self.p_mm[s * self.n_gait..(s + 1) * self.n_gait].copy_from_slice(p);
        self.z[s] = z;
        self.sigma[s] = sigma;
        self.next = (self.next + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// Slots of the `k` most recent observations (fewer if the window holds fewer).
    fn recent(&self, k: usize) -> Vec<usize> {
        (1..=k.min(self.len))
            .map(|back| (self.next + self.capacity - back) % self.capacity)
            .collect()
    }

    fn data(&self) -> FitData<'_> {
        FitData {
            n_gait: self.n_gait,
            p_mm: &self.p_mm[..self.len * self.n_gait],
            z: &self.z[..self.len],
            sigma: Some(&self.sigma[..self.len]),
        }
    }
}

#[derive(Clone, Debug)]
struct ModelFilter {
    source: ModelSource,
    model: PowerLawModel,
    theta: DVector<f64>,
    cov: DMatrix<f64>,
    initial_cov: DMatrix<f64>,
    process: DMatrix<f64>,
    window: Window,
    ready: bool,
}

impl ModelFilter {
    fn new(source: ModelSource, form: ModelForm, cfg: &DualEkfConfig) -> Self {
        let model = PowerLawModel::new(form, cfg.n_gait());
        let (lb, ub) = model.bounds();
        let sd: Vec<f64> = lb
            .iter()
            .zip(&ub)
            .map(|(l, u)| cfg.prior_sd_fraction * (u - l))
            .collect();
        let initial_cov =
            DMatrix::from_diagonal(&DVector::from_iterator(sd.len(), sd.iter().map(|s| s * s)));
        let process = &initial_cov * (cfg.model_process_fraction * cfg.model_process_fraction);
        Self {
            source,
            model,
            theta: DVector::from_vec(model.generic_start()),
            cov: initial_cov.clone(),
            initial_cov,
            process,
            window: Window::new(cfg.n_gait(), cfg.window),
            ready: false,
        }
    }

    /// Predict, add the observation, refit, update the covariance.
    fn observe(
        &mut self,
        p: &[f64],
        z: f64,
        sigma: f64,
        cfg: &DualEkfConfig,
        events: &mut Vec<FilterEvent>,
    ) {
        self.cov += &self.process;
        self.window.push(p, z, sigma);
        if self.window.len < cfg.min_observations {
            return;
        }
        let l_inv = match self.cov.clone().cholesky() {
            Some(ch) => {
                let l = ch.l();
                let n = l.nrows();
                l.solve_lower_triangular(&DMatrix::identity(n, n))
            }
            None => None,
        };
        let l_inv = match l_inv {
            Some(m) if m.iter().all(|v| v.is_finite()) => m,
            _ => {
                events.push(FilterEvent::ModelCovarianceReset {
                    source: self.source,
                });
                self.cov = self.initial_cov.clone();
                let ch = self
                    .initial_cov
                    .clone()
                    .cholesky()
                    .expect("diagonal positive prior");
                let n = self.cov.nrows();
                ch.l()
                    .solve_lower_triangular(&DMatrix::identity(n, n))
                    .expect("diagonal prior")
            }
        };
        let prior_theta: Vec<f64> = self.theta.iter().copied().collect();
        let prior = Prior {
            theta: &prior_theta,
            l_inv: &l_inv,
        };
        let data = self.window.data();
        let options = TrfOptions {
            ftol: cfg.fit_tolerance,
            xtol: cfg.fit_tolerance,
            max_nfev: Some(cfg.fit_max_evaluations),
            ..TrfOptions::default()
        };
        let fit = match fit_multistart(
            self.model,
            &data,
            Some(prior),
            &prior_theta,
            cfg.exponent_grid,
            &options,
        ) {
            Ok(f) if f.x.iter().all(|v| v.is_finite()) => f,
            _ => {
                events.push(FilterEvent::FitFailed {
                    source: self.source,
                });
                return;
            }
        };
        let theta_new = DVector::from_vec(fit.x);
        // Covariance update with the newest observation's Jacobian at the new θ.
        let mut h = vec![0.0; self.model.n_params()];
        self.model.jacobian_theta(theta_new.as_slice(), p, &mut h);
        let h = DMatrix::from_row_slice(1, h.len(), &h);
        let r = DMatrix::from_element(1, 1, sigma * sigma);
        let y = DVector::zeros(1);
        match kalman_update(&theta_new, &self.cov, &y, &h, &r) {
            Ok((_, cov)) => self.cov = cov,
            Err(
                EkfError::NotPositiveDefinite
                | EkfError::NonFinite { .. }
                | EkfError::DimensionMismatch { .. },
            ) => {
                events.push(FilterEvent::ModelCovarianceReset {
                    source: self.source,
                });
                self.cov = self.initial_cov.clone();
            }
        }
        self.theta = theta_new;
        self.ready = true;
    }
}

/// The Dual EKF gait adapter. See the module docs.
#[derive(Clone, Debug)]
pub struct DualEkf {
    config: DualEkfConfig,
    models: Vec<ModelFilter>,
    nominal: DVector<f64>,
    gait_cov: DMatrix<f64>,
    gait_initial_cov: DMatrix<f64>,
    gait_process: DMatrix<f64>,
    command: Vec<f64>,
    cycle: u64,
    streak: u32,
    converged_at: Option<u64>,
    /// The fitted cost-of-transport objective.
    cot_stack: Option<CotStack>,
}

/// Observations beyond the number of unknowns needed before the quadratic trend is fitted.
const TREND_SPARE_OBSERVATIONS: usize = 3;
/// Prior standard deviation of each trend coefficient (`γ_i`, `λ_i`, per unit of the
/// normalised gait parameter), as a fraction of the recent mean cost of transport.
const TREND_PRIOR_SD_FRACTION: f64 = 1.0;
/// Ridge of [`best_constrained_fit`], relative to the largest diagonal of the normal matrix.
const FIT_RIDGE: f64 = 1e-9;

/// The cost-of-transport objective of [`Objective::Cot`]:
///
/// ```text
/// ĉ_T(P) = β_0 + Σ_k β_k Ĉ_k(P) + Σ_i (γ_i u_i² + λ_i u_i),   u_i = (P_i − lo_i) / range_i
/// ```
///
/// with `β_k ≥ 0` over the ready models `Ĉ_k` (the three characteristics and the power law of
/// the cost of transport itself) and the convex quadratic trend `γ_i ≥ 0`, `λ_i` free. Every
/// `Ĉ_k` is separable and monotone in each `P_i` (see [`crate::model`]), so without the trend
/// an interior optimum exists only where two models happen to pull against each other; the
/// trend gives the objective its own curvature from the measured cost of transport (on the
/// simulated carpet, c_T at S_L = 195 mm falls 10 % from L_H = 20 to 30 mm and rises again by
/// 50 mm, which no non-negative stack of the characteristic models captured).
///
/// For the gait solver, which needs positive terms, the trend is written as two power laws
/// in `P` (exponents 2 and 1) with offsets that keep each positive on the bounds; the offsets
/// are taken back out of `constant`.
#[derive(Clone, Debug)]
struct CotStack {
    /// Everything constant in `P`, so that the terms plus it equal `ĉ_T`.
    constant: f64,
    /// `β_k` per model (zero for models left out).
    betas: Vec<f64>,
    /// θ of the quadratic and linear power-law terms of the trend.
    trend: Option<[Vec<f64>; 2]>,
}

impl CotStack {
    fn with_trend(
        constant: f64,
        betas: Vec<f64>,
        gamma: &[f64],
        lambda: &[f64],
        cfg: &DualEkfConfig,
    ) -> Self {
        // γ u² + λ u with u = (P − lo)/r is a P² + b P + c with
        // a = γ/r², b = λ/r − 2 γ lo/r², c = γ lo²/r² − λ lo/r.
        let n = cfg.n_gait();
        let mut quadratic = Vec::with_capacity(2 * n + 1);
        let mut linear = Vec::with_capacity(2 * n + 1);
        let mut constant = constant;
        let mut linear_min = 0.0;
        for i in 0..n {
            let (lo, hi, r) = (cfg.lower_mm[i], cfg.upper_mm[i], cfg.range(i));
            let a = gamma[i] / (r * r);
            let b = lambda[i] / r - 2.0 * gamma[i] * lo / (r * r);
            constant += gamma[i] * lo * lo / (r * r) - lambda[i] * lo / r;
            quadratic.extend_from_slice(&[a, 2.0]);
            linear.extend_from_slice(&[b, 1.0]);
            linear_min += (b * lo).min(b * hi);
        }
        // Offsets that keep both terms ≥ 1 on the bounds.
        let linear_offset = 1.0 - linear_min;
        quadratic.push(1.0);
        linear.push(linear_offset);
        constant -= 1.0 + linear_offset;
        CotStack {
            constant,
            betas,
            trend: Some([quadratic, linear]),
        }
    }
}

/// Weighted least-squares data of [`best_constrained_fit`].
#[derive(Clone, Copy)]
struct Design<'a> {
    /// Feature columns, column-major, one row per entry of `z`.
    feats: &'a [f64],
    /// The rows fitted.
    rows: &'a [usize],
    /// Weight `1/σ²` per row.
    w: &'a [f64],
    /// Target per row.
    z: &'a [f64],
}

/// How many columns of a [`Design`] are constrained, and how.
#[derive(Clone, Copy)]
struct ColumnKinds {
    /// The first columns, with coefficients ≥ 0.
    nonneg: usize,
    /// The next columns, any sign, always in.
    free: usize,
    /// Whether at least one non-negative column must be active.
    need_one: bool,
    /// What each coefficient costs in the score: 2 for the AIC, 0 for plain least squares.
    penalty: f64,
}

/// One weighted least-squares fit of [`best_constrained_fit`].
struct ConstrainedFit {
    /// `χ²/s² + penalty · k`: the Akaike information criterion for penalty 2.
    score: f64,
    /// Feature columns used, in solution order.
    columns: Vec<usize>,
    /// Coefficient per column, then the constant.
    solution: Vec<f64>,
}

impl ConstrainedFit {
    fn constant(&self) -> f64 {
        self.solution[self.solution.len() - 1]
    }

    fn predict(&self, feats: &[f64], m: usize, j: usize) -> f64 {
        self.columns
            .iter()
            .zip(&self.solution)
            .map(|(&f, b)| b * feats[f * m + j])
            .sum::<f64>()
            + self.constant()
    }
}

/// The weighted least-squares fit `z ≈ Σ b_f x_f + b_0` over the design's rows with the
/// lowest score (χ², or the Akaike information criterion; see [`ColumnKinds`]), over every
/// active set of the non-negative
/// columns (see [`ColumnKinds`]) with the free columns always in; normal equations by
/// Cholesky.
/// `prior_precision` is a zero-mean Gaussian prior `1/τ²` on every coefficient but the
/// constant (a ridge); with it, a direction the data do not inform (a gait parameter that
/// has not moved, or `u` and `u²` over a narrow spread) keeps its coefficient near zero
/// instead of taking any value. A whisper of relative ridge keeps the factorisation well
/// posed in any case. `noise_scale` is `s²`, the factor by which the measurement variances
/// are believed too small (1 if they are right). `None` if no active set gives a feasible
/// solution.
fn best_constrained_fit(
    design: &Design<'_>,
    columns: ColumnKinds,
    prior_precision: f64,
    noise_scale: f64,
) -> Option<ConstrainedFit> {
    let Design { feats, rows, w, z } = *design;
    let m = z.len();
    let ColumnKinds {
        nonneg: n_nonneg,
        free: n_free,
        need_one,
        penalty,
    } = columns;
    let mut best: Option<ConstrainedFit> = None;
    for mask in u32::from(need_one)..(1u32 << n_nonneg) {
        let columns: Vec<usize> = (0..n_nonneg)
            .filter(|f| mask & (1 << f) != 0)
            .chain(n_nonneg..n_nonneg + n_free)
            .collect();
        let k = columns.len() + 1;
        let mut a = DMatrix::<f64>::zeros(k, k);
        let mut rhs = DVector::<f64>::zeros(k);
        let mut row = vec![0.0; k];
        for &j in rows {
            for (r, &f) in columns.iter().enumerate() {
                row[r] = feats[f * m + j];
            }
            row[k - 1] = 1.0;
            for r in 0..k {
                rhs[r] += w[j] * row[r] * z[j];
                for c in 0..k {
                    a[(r, c)] += w[j] * row[r] * row[c];
                }
            }
        }
        let scale = (0..k).map(|r| a[(r, r)]).fold(0.0, f64::max);
        for r in 0..k {
            a[(r, r)] += FIT_RIDGE * scale + if r + 1 < k { prior_precision } else { 0.0 };
        }
        let Some(solution) = a.cholesky().map(|c| c.solve(&rhs)) else {
            continue;
        };
        let feasible = solution.iter().all(|b| b.is_finite())
            && columns
                .iter()
                .zip(solution.iter())
                .all(|(&f, b)| f >= n_nonneg || *b >= 0.0);
        if !feasible {
            continue;
        }
        let fit = ConstrainedFit {
            score: 0.0,
            columns,
            solution: solution.iter().copied().collect(),
        };
        let chi2: f64 = rows
            .iter()
            .map(|&j| w[j] * (z[j] - fit.predict(feats, m, j)).powi(2))
            .sum();
        let score = chi2 / noise_scale + penalty * k as f64;
        if best.as_ref().is_none_or(|b| score < b.score) {
            best = Some(ConstrainedFit { score, ..fit });
        }
    }
    best
}

/// Index of the cost-of-transport model in `DualEkf::models`.
const COT_MODEL: usize = 3;

impl DualEkf {
    /// A filter starting from the gait `initial_mm` (clamped into the bounds).
    pub fn new(config: DualEkfConfig, initial_mm: &[f64]) -> Result<Self, ConfigError> {
        config.validate()?;
        let n = config.n_gait();
        if initial_mm.len() != n {
            return Err(ConfigError::Invalid {
                field: "initial_mm",
                reason: "must have one entry per gait parameter",
            });
        }
        let mut models: Vec<ModelFilter> = Characteristic::ALL
            .iter()
            .map(|&c| {
                let form = if c.inverse_model() {
                    ModelForm::Inverse
                } else {
                    ModelForm::Direct
                };
                ModelFilter::new(ModelSource::Characteristic(c), form, &config)
            })
            .collect();
        models.push(ModelFilter::new(
            ModelSource::CostOfTransport,
            ModelForm::Direct,
            &config,
        ));
        let diag = |f: f64| {
            DMatrix::from_diagonal(&DVector::from_iterator(
                n,
                (0..n).map(|i| (f * config.range(i)).powi(2)),
            ))
        };
        let nominal = DVector::from_iterator(
            n,
            (0..n).map(|i| clamp_finite(initial_mm[i], config.lower_mm[i], config.upper_mm[i])),
        );
        let mut s = Self {
            gait_cov: diag(config.gait_initial_fraction),
            gait_initial_cov: diag(config.gait_initial_fraction),
            gait_process: diag(config.gait_process_fraction),
            command: nominal.iter().copied().collect(),
            nominal,
            models,
            cycle: 0,
            streak: 0,
            converged_at: None,
            cot_stack: None,
            config,
        };
        s.command = s.dithered(0);
        Ok(s)
    }

    /// The configuration.
    pub fn config(&self) -> &DualEkfConfig {
        &self.config
    }

    /// What to walk now (nominal plus dither), mm.
    pub fn command_mm(&self) -> &[f64] {
        &self.command
    }

    /// The nominal (adapted) gait, mm.
    pub fn nominal_mm(&self) -> &[f64] {
        self.nominal.as_slice()
    }

    /// Current θ of a characteristic's model, if fitted.
    pub fn model_parameters(&self, c: Characteristic) -> Option<&[f64]> {
        let m = &self.models[c.index()];
        m.ready.then(|| m.theta.as_slice())
    }

    /// Current θ of the cost-of-transport power-law model, if fitted.
    pub fn cot_model_parameters(&self) -> Option<&[f64]> {
        let m = &self.models[COT_MODEL];
        m.ready.then(|| m.theta.as_slice())
    }

    /// Forget the models and the convergence state (e.g. after a terrain change), keeping the
    /// nominal gait.
    pub fn reset_models(&mut self) {
        let cfg = self.config.clone();
        for m in &mut self.models {
            *m = ModelFilter::new(m.source, m.model.form, &cfg);
        }
        self.gait_cov = self.gait_initial_cov.clone();
        self.streak = 0;
        self.converged_at = None;
        self.cot_stack = None;
    }

    /// The models' prediction of the objective at `p_mm` (None until the models are ready).
    pub fn predicted_objective(&self, p_mm: &[f64]) -> Option<f64> {
        let (terms, constant) = self.objective_terms()?;
        let j = crate::gait_opt::objective(&terms, p_mm);
        j.is_finite().then_some(j + constant)
    }

    /// Process one gait cycle's observation and return the next gait.
    pub fn step(&mut self, obs: &CycleObservation<'_>) -> CycleUpdate {
        let mut events = Vec::new();
        self.cycle += 1;
        let n = self.config.n_gait();
        let walked_ok = obs.walked_mm.len() == n
            && (0..n).all(|i| {
                let v = obs.walked_mm[i];
                v.is_finite()
                    && v >= self.config.lower_mm[i] - 1e-9
                    && v <= self.config.upper_mm[i] + 1e-9
            });
        if walked_ok {
            let needs_cot = matches!(self.config.objective, Objective::Cot);
            for c in Characteristic::ALL {
                if let Some(m) = obs.characteristics.get(c) {
                    self.observe_model(c.index(), obs.walked_mm, *m, &mut events);
                }
            }
            if let Some(m) = obs.cot {
                if needs_cot {
                    self.observe_model(COT_MODEL, obs.walked_mm, m, &mut events);
                }
            }
            if needs_cot {
                self.cot_stack = self.fit_cot_stack();
            }
        } else {
            events.push(FilterEvent::WalkedRejected);
        }

        let previous = self.nominal.clone();
        let mut optimum = None;
        let mut predicted = None;
        if let Some((terms, constant)) = self.objective_terms() {
            let opts = GaitSolveOptions {
                grid: self.config.gait_grid.clone(),
                ..Default::default()
            };
            match solve_gait(&terms, &self.config.lower_mm, &self.config.upper_mm, &opts) {
                Ok(opt) if opt.p_mm.iter().all(|v| v.is_finite()) => {
                    let correction = self.correction(&terms, &opt.p_mm);
                    predicted = Some(opt.objective + constant);
                    optimum = Some((opt.p_mm, correction));
                }
                _ => events.push(FilterEvent::GaitSolveFailed),
            }
        }
        let optimum = optimum.map(|(p_star, (y, h, r))| {
            self.apply_gait_update(&y, &h, &r, &mut events);
            p_star
        });
        // Project onto the bounds (and repair anything non-finite).
        for i in 0..n {
            let v = self.nominal[i];
            self.nominal[i] = if v.is_finite() {
                clamp_finite(v, self.config.lower_mm[i], self.config.upper_mm[i])
            } else {
                previous[i]
            };
        }
        let moved = (0..n).any(|i| {
            (self.nominal[i] - previous[i]).abs()
                >= self.config.convergence_fraction * self.config.range(i)
        });
        let models_ready = optimum.is_some();
        if models_ready && !moved {
            self.streak += 1;
        } else {
            self.streak = 0;
        }
        let converged = self.streak >= self.config.convergence_cycles;
        if converged && self.converged_at.is_none() {
            self.converged_at = Some(self.cycle);
        }
        self.command = self.dithered(self.cycle);
        CycleUpdate {
            cycle: self.cycle,
            nominal_mm: self.nominal.iter().copied().collect(),
            command_mm: self.command.clone(),
            optimum_mm: optimum,
            predicted_objective: predicted,
            converged,
            converged_at_cycle: self.converged_at,
            events,
        }
    }

    fn observe_model(
        &mut self,
        index: usize,
        p: &[f64],
        m: Measurement,
        events: &mut Vec<FilterEvent>,
    ) {
        let source = self.models[index].source;
        if !(m.value.is_finite() && m.value > 0.0) {
            events.push(FilterEvent::MeasurementRejected {
                source,
                value: m.value,
            });
            return;
        }
        let floor = 1e-9 * m.value.abs().max(1e-12);
        let sigma = match m.sigma {
            Some(s) if s.is_finite() && s > 0.0 => s.max(floor),
            _ => (self.config.default_relative_sigma * m.value).max(floor),
        };
        let cfg = &self.config;
        self.models[index].observe(p, m.value, sigma, cfg, events);
    }

    /// The objective as weighted model terms plus a constant, if the needed models are ready.
    fn objective_terms(&self) -> Option<(Vec<ObjectiveTerm<'_>>, f64)> {
        match &self.config.objective {
            Objective::Torque { weights } => {
                let mut terms = Vec::with_capacity(3);
                for c in Characteristic::ALL {
                    let w = *weights.get(c);
                    if w == 0.0 {
                        continue;
                    }
                    let m = &self.models[c.index()];
                    if !m.ready {
                        return None;
                    }
                    terms.push(ObjectiveTerm {
                        model: m.model,
                        theta: m.theta.as_slice(),
                        weight: w,
                    });
                }
                Some((terms, 0.0))
            }
            Objective::Cot => {
                let stack = self.cot_stack.as_ref()?;
                let mut terms: Vec<ObjectiveTerm<'_>> = stack
                    .betas
                    .iter()
                    .zip(&self.models)
                    .filter(|(b, m)| **b > 0.0 && m.ready)
                    .map(|(b, m)| ObjectiveTerm {
                        model: m.model,
                        theta: m.theta.as_slice(),
                        weight: *b,
                    })
                    .collect();
                if terms.is_empty() {
                    return None;
                }
                if let Some(trend) = &stack.trend {
                    let model = PowerLawModel::new(ModelForm::Direct, self.config.n_gait());
                    terms.extend(trend.iter().map(|theta| ObjectiveTerm {
                        model,
                        theta: theta.as_slice(),
                        weight: 1.0,
                    }));
                }
                Some((terms, stack.constant))
            }
        }
    }

    /// The cost-of-transport objective, in two stages (see [`CotStack`]): the non-negative
    /// stack of the ready models over the whole window, then the quadratic trend fitted to
    /// its residuals over the most recent observations.
    fn fit_cot_stack(&self) -> Option<CotStack> {
        let cot = &self.models[COT_MODEL];
        if !cot.ready {
            return None;
        }
        let data = cot.window.data();
        let m = data.len();
        let n = self.config.n_gait();
        let ready: Vec<usize> = (0..self.models.len())
            .filter(|&k| self.models[k].ready)
            .collect();
        let plain = || {
            let mut betas = vec![0.0; self.models.len()];
            betas[COT_MODEL] = 1.0;
            CotStack {
                constant: 0.0,
                betas,
                trend: None,
            }
        };
        let gait = |j: usize| &data.p_mm[j * data.n_gait..(j + 1) * data.n_gait];
        let w: Vec<f64> = (0..m)
            .map(|j| 1.0 / (data.sigma.map_or(1.0, |s| s[j])).powi(2))
            .collect();

        // Stage 1: the models' predictions at the window's gaits, β ≥ 0.
        let mut feats = vec![0.0; m * ready.len()];
        for j in 0..m {
            for (f, &k) in ready.iter().enumerate() {
                let mdl = &self.models[k];
                feats[f * m + j] = mdl.model.value(mdl.theta.as_slice(), gait(j));
            }
        }
        if feats.iter().any(|v| !v.is_finite()) {
            return Some(plain());
        }
        let rows: Vec<usize> = (0..m).collect();
        let models_design = Design {
            feats: &feats,
            rows: &rows,
            w: &w,
            z: data.z,
        };
        // The stack is scored by χ² alone: a model column that fits the cost of transport
        // better is kept however little it adds (AIC here left the flat S_L optimum of the
        // synthetic plant of `tests/dual_ekf_synthetic.rs` on a bound: median P error 8 %
        // against 5 %).
        let models_only = ColumnKinds {
            nonneg: ready.len(),
            free: 0,
            need_one: true,
            penalty: 0.0,
        };
        let Some(stack) = best_constrained_fit(&models_design, models_only, 0.0, 1.0) else {
            return Some(plain());
        };
        let mut betas = vec![0.0; self.models.len()];
        for (r, &f) in stack.columns.iter().enumerate() {
            betas[ready[f]] = stack.solution[r];
        }
        let constant = stack.constant();

        // Stage 2: the trend on the residuals of the most recent observations, if it earns
        // its parameters.
        let recent = cot.window.recent(self.config.trend_window);
        if recent.len() < 2 * n + 1 + TREND_SPARE_OBSERVATIONS {
            return Some(CotStack {
                constant,
                betas,
                trend: None,
            });
        }
        let residual: Vec<f64> = (0..m)
            .map(|j| data.z[j] - stack.predict(&feats, m, j))
            .collect();
        let mut trend_feats = vec![0.0; m * 2 * n];
        for &j in &recent {
            for i in 0..n {
                let u = (gait(j)[i] - self.config.lower_mm[i]) / self.config.range(i);
                trend_feats[i * m + j] = u * u;
                trend_feats[(n + i) * m + j] = u;
            }
        }
        // The measurement σ is a default (3 %) unless the plant knows better; on rough ground
        // the cost of transport scatters more, and a criterion with too small a σ chases
        // noise. So the reduced χ² of the most flexible trend (every column, any sign) sets
        // the scale, never below the assumed σ: like the F-test, noise is judged from the
        // larger model, so that the stack's own misfit is not mistaken for noise.
        let typical_cot = recent.iter().map(|&j| data.z[j]).sum::<f64>() / recent.len() as f64;
        let prior_precision = (TREND_PRIOR_SD_FRACTION * typical_cot).powi(-2);
        let trend_design = Design {
            feats: &trend_feats,
            rows: &recent,
            w: &w,
            z: &residual,
        };
        let dof = recent.len().saturating_sub(2 * n + 1);
        let everything_free = ColumnKinds {
            nonneg: 0,
            free: 2 * n,
            need_one: false,
            penalty: 0.0,
        };
        let noise_scale =
            best_constrained_fit(&trend_design, everything_free, prior_precision, 1.0)
                .filter(|_| dof > 0)
                .map_or(1.0, |full| {
                    let chi2 = full.score - 2.0 * (2 * n + 1) as f64;
                    (chi2 / dof as f64).max(1.0)
                });
        let no_trend_score: f64 = recent
            .iter()
            .map(|&j| w[j] * residual[j].powi(2))
            .sum::<f64>()
            / noise_scale;
        let convex = ColumnKinds {
            nonneg: n,
            free: n,
            need_one: false,
            penalty: 2.0,
        };
        let trend = best_constrained_fit(&trend_design, convex, prior_precision, noise_scale)
            .filter(|t| t.score < no_trend_score);
        Some(match trend {
            None => CotStack {
                constant,
                betas,
                trend: None,
            },
            Some(t) => {
                let mut gamma = vec![0.0; n];
                let mut lambda = vec![0.0; n];
                for (r, &f) in t.columns.iter().enumerate() {
                    if f < n {
                        gamma[f] = t.solution[r];
                    } else {
                        lambda[f - n] = t.solution[r];
                    }
                }
                CotStack::with_trend(
                    constant + t.constant(),
                    betas,
                    &gamma,
                    &lambda,
                    &self.config,
                )
            }
        })
    }

    /// The gait EKF's corrective term `y`, Jacobian `H` and noise `R` toward `p_star`.
    fn correction(
        &self,
        terms: &[ObjectiveTerm<'_>],
        p_star: &[f64],
    ) -> (DVector<f64>, DMatrix<f64>, DMatrix<f64>) {
        let n = self.config.n_gait();
        let p_now: Vec<f64> = self.nominal.iter().copied().collect();
        match self.config.correction {
            GaitCorrection::Direct => {
                let y = DVector::from_iterator(n, (0..n).map(|i| p_star[i] - p_now[i]));
                let r = DMatrix::from_diagonal(&DVector::from_iterator(
                    n,
                    (0..n).map(|i| {
                        (self.config.gait_measurement_fraction * self.config.range(i)).powi(2)
                    }),
                ));
                (y, DMatrix::identity(n, n), r)
            }
            GaitCorrection::ModelPrediction => {
                let m = terms.len();
                let mut y = DVector::zeros(m);
                let mut h = DMatrix::zeros(m, n);
                let mut r = DMatrix::zeros(m, m);
                let mut grad = vec![0.0; n];
                for (k, t) in terms.iter().enumerate() {
                    let sw = t.weight.sqrt();
                    let c_now = t.model.value(t.theta, &p_now);
                    let c_star = t.model.value(t.theta, p_star);
                    t.model.jacobian_p(t.theta, &p_now, &mut grad);
                    y[k] = sw * (c_star - c_now);
                    for i in 0..n {
                        h[(k, i)] = sw * grad[i];
                    }
                    r[(k, k)] =
                        (self.config.gait_measurement_fraction * sw * c_now).powi(2) + 1e-18;
                }
                (y, h, r)
            }
        }
    }

    fn apply_gait_update(
        &mut self,
        y: &DVector<f64>,
        h: &DMatrix<f64>,
        r: &DMatrix<f64>,
        events: &mut Vec<FilterEvent>,
    ) {
        self.gait_cov += &self.gait_process;
        match kalman_update(&self.nominal, &self.gait_cov, y, h, r) {
            Ok((x, p)) => {
                self.nominal = x;
                self.gait_cov = p;
            }
            Err(_) => {
                events.push(FilterEvent::GaitCovarianceReset);
                self.gait_cov = self.gait_initial_cov.clone();
            }
        }
    }

    /// Nominal plus the excitation dither of cycle `k`, reflected or centred at the bounds
    /// ([`DualEkfConfig::dither_at_bound`]).
    fn dithered(&self, k: u64) -> Vec<f64> {
        let n = self.config.n_gait();
        let amp = (self.config.dither_initial * self.config.dither_decay.powf(k as f64))
            .max(self.config.dither_floor);
        let g = k % (1u64 << n);
        let gray = g ^ (g >> 1);
        (0..n)
            .map(|i| {
                let (lo, hi) = (self.config.lower_mm[i], self.config.upper_mm[i]);
                let d = amp * self.config.range(i);
                let negative = (gray >> (n - 1 - i)) & 1 == 1;
                let signed = if negative { -d } else { d };
                let p = self.nominal[i];
                let v = match self.config.dither_at_bound {
                    DitherAtBound::Reflect if (lo..=hi).contains(&(p + signed)) => p + signed,
                    DitherAtBound::Reflect => p - signed,
                    DitherAtBound::Centre if p - d < lo => lo + d + signed,
                    DitherAtBound::Centre if p + d > hi => hi - d + signed,
                    DitherAtBound::Centre => p + signed,
                };
                clamp_finite(v, lo, hi)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng, rngs::SmallRng};

    /// With the nominal gait in the (lo, hi) corner, the reflected dither walks one gait
    /// every cycle; the centred one walks `lo`/`lo + 2d` and `hi − 2d`/`hi`, each sign
    /// half the time, and never leaves the bounds (floor 3 % and the largest, 50 %).
    #[test]
    fn centred_dither_keeps_a_corner_excited() {
        for floor in [0.03, 0.5] {
            let mut cfg =
                DualEkfConfig::new(vec![20.0, 20.0], vec![50.0, 240.0], Objective::Cot).unwrap();
            cfg.dither_initial = floor;
            cfg.dither_floor = floor;
            cfg.dither_at_bound = DitherAtBound::Reflect;
            let reflected = DualEkf::new(cfg.clone(), &[20.0, 240.0]).unwrap();
            cfg.dither_at_bound = DitherAtBound::Centre;
            let centred = DualEkf::new(cfg, &[20.0, 240.0]).unwrap();
            let (d0, d1) = (floor * 30.0, floor * 220.0);
            let mut seen = Vec::new();
            for k in 0..8 {
                let r = reflected.dithered(k);
                assert!((r[0] - (20.0 + d0)).abs() < 1e-9 && (r[1] - (240.0 - d1)).abs() < 1e-9);
                let c = centred.dithered(k);
                let l_h = [20.0, 20.0 + 2.0 * d0];
                let s_l = [240.0 - 2.0 * d1, 240.0];
                assert!(
                    l_h.iter().any(|v| (c[0] - v).abs() < 1e-9)
                        && s_l.iter().any(|v| (c[1] - v).abs() < 1e-9),
                    "floor {floor}, cycle {k}: {c:?}"
                );
                assert!((20.0..=50.0).contains(&c[0]) && (20.0..=240.0).contains(&c[1]));
                seen.push([(c[0] > 20.0 + d0) as u8, (c[1] > 240.0 - d1) as u8]);
            }
            // All four corners of the dither square, each twice in eight cycles.
            for corner in [[0, 0], [0, 1], [1, 0], [1, 1]] {
                assert_eq!(seen.iter().filter(|s| **s == corner).count(), 2, "{seen:?}");
            }
        }
    }

    /// A configuration serialised before `dither_at_bound` existed still loads, reflected.
    #[test]
    fn config_without_dither_at_bound_deserialises_as_reflect() {
        let cfg = DualEkfConfig::new(vec![20.0], vec![50.0], Objective::Cot)
            .unwrap()
            .with_fast_settling();
        let mut json = serde_json::to_value(&cfg).unwrap();
        json.as_object_mut().unwrap().remove("dither_at_bound");
        let back: DualEkfConfig = serde_json::from_value(json).unwrap();
        assert_eq!(back, cfg);
    }

    /// The trend written as two power laws plus a constant is `γ u² + λ u` exactly, and each
    /// power-law term stays ≥ 1 on the bounds (the gait solver needs positive terms).
    #[test]
    fn trend_power_laws_equal_the_quadratic_and_stay_positive() {
        let mut rng = SmallRng::seed_from_u64(4);
        let model = PowerLawModel::new(ModelForm::Direct, 2);
        for _ in 0..200 {
            let lower = vec![rng.random_range(1.0..40.0), rng.random_range(1.0..100.0)];
            let upper = vec![
                lower[0] + rng.random_range(1.0..60.0),
                lower[1] + rng.random_range(1.0..200.0),
            ];
            let cfg = DualEkfConfig::new(lower.clone(), upper.clone(), Objective::Cot).unwrap();
            let gamma = [rng.random_range(0.0..5.0), rng.random_range(0.0..5.0)];
            let lambda = [rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)];
            let base = rng.random_range(-3.0..3.0);
            let stack = CotStack::with_trend(base, vec![0.0; 4], &gamma, &lambda, &cfg);
            let trend = stack.trend.as_ref().unwrap();
            let corners = [
                [lower[0], lower[1]],
                [lower[0], upper[1]],
                [upper[0], lower[1]],
                [upper[0], upper[1]],
            ];
            let inside = [
                rng.random_range(lower[0]..upper[0]),
                rng.random_range(lower[1]..upper[1]),
            ];
            for p in corners.iter().chain(core::iter::once(&inside)) {
                let terms: Vec<f64> = trend.iter().map(|t| model.value(t, p)).collect();
                assert!(terms.iter().all(|&v| v >= 1.0 - 1e-9), "{terms:?} at {p:?}");
                let expected = base
                    + (0..2)
                        .map(|i| {
                            let u = (p[i] - lower[i]) / (upper[i] - lower[i]);
                            gamma[i] * u * u + lambda[i] * u
                        })
                        .sum::<f64>();
                let got = terms.iter().sum::<f64>() + stack.constant;
                assert!(
                    (got - expected).abs() <= 1e-9 * (1.0 + expected.abs()),
                    "{got} vs {expected} at {p:?}"
                );
            }
        }
    }
}
