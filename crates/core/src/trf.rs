//! Bounded nonlinear least squares by the trust-region-reflective (TRF) method.
//!
//! [`least_squares_trf`] solves
//!
//! ```text
//! minimise  F(x) = ½ ‖r(x)‖² = ½ Σ_i r_i(x)²     subject to  lb ≤ x ≤ ub
//! ```
//!
//! for `x ∈ ℝⁿ`, `r: ℝⁿ → ℝᵐ` with a user-supplied Jacobian `J = ∂r/∂x`. It is a line-by-line
//! port of SciPy's `scipy.optimize.least_squares(method="trf")` for the bounded case
//! (`trf_bounds` in `scipy/optimize/_lsq/trf.py` and its helpers in `_lsq/common.py`, SciPy
//! 1.17), with `tr_solver="exact"`, `x_scale=1` and `loss="linear"`; with the same data it takes
//! the same steps up to rounding, so its evaluation counts match SciPy's. The method is that of
//! Branch, Coleman & Li, "A Subspace, Interior, and Conjugate Gradient Method for Large-Scale
//! Bound-Constrained Minimization Problems", SIAM J. Sci. Comput. 21(1), 1–23 (1999), with the
//! trust-region subproblem solved as in Moré, "The Levenberg–Marquardt algorithm:
//! implementation and theory", Lecture Notes in Mathematics 630 (1977).
//!
//! It is written by hand because no well-kept `no_std` crate offers bounded TRF: this crate
//! must build with `alloc` only, and the maintained Rust least-squares crates either solve the
//! unconstrained problem only (Levenberg–Marquardt) or need `std`.
//!
//! # The algorithm
//!
//! **Scaling.** With the gradient `g = Jᵀ r`, the Coleman–Li scaling vector is
//!
//! ```text
//!        ⎧ ub_i − x_i   if g_i < 0 and ub_i < ∞        (dv_i = −1)
//! v_i =  ⎨ x_i − lb_i   if g_i > 0 and lb_i > −∞       (dv_i = +1)
//!        ⎩ 1            otherwise                      (dv_i =  0)
//! ```
//!
//! — the distance to the bound the anti-gradient points at. First-order optimality is
//! `v ⊙ g = 0`, and the solver stops (`gtol`) when `‖v ⊙ g‖_∞ < gtol`. Let `D = diag(v^½)` and
//! change variables `x = D x̂`. In the "hat" space the Jacobian is `Ĵ = J D`, the gradient
//! `ĝ = D g`, and the Newton step for `v ⊙ g = 0` solves `(ĴᵀĴ + C) p̂ = −ĝ` with the diagonal
//! `C = diag(g ⊙ dv) ≥ 0`.
//!
//! **Subproblem.** Each iteration minimises the model
//! `m(p̂) = ½ p̂ᵀ(ĴᵀĴ + C)p̂ + ĝᵀp̂` over `‖p̂‖ ≤ Δ`, which is a linear least-squares problem in
//! the augmented matrix `A = [Ĵ; C^½]` ((m+n) × n) with right-hand side `[r; 0]`. Once per
//! Jacobian `A = Q R` (Householder, in preallocated buffers); where a step needs it, the SVD
//! `R = U Σ Vᵀ` (one-sided Jacobi on the triangle of `Rᵀ = Q₂ R₂`, which needs about a third
//! fewer rotations than on `R` itself), and with `ŝf = Σ Uᵀ[r; 0]`:
//!
//! * if `A` has full rank (`m ≥ n` and `σ_min > ε · m · σ_max`) and the Gauss–Newton step
//!   `p̂ = −V Σ⁻¹ Uᵀ[r; 0]` lies in the region, it is taken. The SVD is skipped when the
//!   Frobenius condition number `‖R‖_F ‖R⁻¹‖_F`, an upper bound of `σ_max / σ_min`, already
//!   proves full rank: the step is then `−R⁻¹ (Qᵀ[r; 0])₁..ₙ` by back substitution, the same
//!   step up to rounding (SciPy forms it from its SVD of `Ĵ`; on the oracle fits about a third
//!   of the steps are such; with the preconditioned SVD a fit of trf_case0 takes 0.8–0.9× the
//!   time);
//! * otherwise `p̂(α) = −V (ŝf ⊘ (σ² + α))` and `α ≥ 0` is found by Moré's safeguarded
//!   Newton iteration on the secular equation `φ(α) = ‖p̂(α)‖ − Δ = 0`, with
//!   `φ'(α) = −Σ ŝf_k² / (σ_k² + α)³ / ‖p̂(α)‖`, bracket `[α_l, α_u]`, `α_u = ‖ŝf‖/Δ`,
//!   `α_l = −φ(0)/φ'(0)` (full rank) or `0`, restart point `max(10⁻³ α_u, (α_l α_u)^½)`,
//!   update `α ← α − (φ + Δ)/Δ · φ/φ'`, stopping at `|φ| < 0.01 Δ` or after 10 iterations;
//!   `p̂` is then rescaled to `‖p̂‖ = Δ`. The `α` found warm-starts the next solve, multiplied by
//!   `Δ_old/Δ_new` whenever the radius changes.
//!
//! **Step selection (reflection).** With `p = D p̂` and `θ = max(0.995, 1 − ‖v ⊙ g‖_∞)`:
//! if `x + p` is feasible it is the step. Otherwise three candidates compete on the model value
//! `m(·)`:
//!
//! 1. the trust-region step cut back to `θ ×` its distance `t_b` to the first bound hit;
//! 2. the *reflected* step: from `x + t_b p` continue along `p̂` with the hit components'
//!    signs flipped, the stride minimising the 1-D quadratic on
//!    `[(1 − θ) t_b / t_r, t_r']` where `t_r` is the smaller of the distances to the next bound
//!    and to the trust-region boundary, and `t_r' = θ t_r` if the bound comes first,
//!    else `t_r`;
//! 3. the scaled *gradient* (Cauchy) step along `−ĝ`, the stride minimising the 1-D quadratic
//!    on `[0, θ t_g]` if its distance `t_g` to the bounds is below `Δ/‖ĝ‖`, else on
//!    `[0, Δ/‖ĝ‖]`.
//!
//! The new point is nudged strictly inside the box (one ulp off any bound it touches).
//!
//! **Radius.** With `ρ = (F(x) − F(x + s)) / (−m(ŝ))` (`ρ = 1` if both are zero):
//! `Δ ← ¼ ‖ŝ‖` if `ρ < ¼`, `Δ ← 2Δ` if `ρ > ¾` and `‖ŝ‖ > 0.95 Δ`, else unchanged. A step is
//! accepted only if it lowers `F`; a step where `r` is not finite is rejected with
//! `Δ ← ¼ ‖ŝ‖`. The initial radius is `Δ₀ = ‖x₀ ⊘ v(x₀)^½‖` (or 1 if that is zero), after `x₀`
//! has been clipped into the box and moved `10⁻¹⁰ · max(1, |bound|)` inside it.
//!
//! **Stopping.** After each trial step (`dF = F(x) − F(x + s)`):
//! `ftol` if `dF < ftol · F(x)` and `ρ > ¼`; `xtol` if `‖s‖ < xtol · (xtol + ‖x‖)`; both give
//! [`TrfStatus::FtolXtol`]; `gtol` as above at every new point (it takes precedence); and
//! [`TrfStatus::MaxEvaluations`] when `max_nfev` residual evaluations (default `100 n`, the
//! first one included) are used up. The active set reported is SciPy's: a component is active
//! if within `xtol · max(1, |bound|)` of a finite bound (and nearer it than the other bound).
//!
//! With all bounds infinite the iteration reduces exactly to SciPy's unbounded `trf`
//! (`v = 1`, `C = 0`, no reflection).
//!
//! # Robustness
//!
//! Bad problem statements are [`TrfError`]s. Numerical trouble never panics: non-finite
//! residuals at a trial point shrink the radius, and a non-finite Jacobian, a failed SVD or a
//! non-finite step ends the solve at the best point so far with
//! [`TrfStatus::NumericalFailure`]. One call allocates its work buffers once; the iteration
//! itself does not allocate.
//!
//! # Example
//!
//! Fit `y = a · e^(−b t)` with `a ∈ [0, 1.5]` (the unconstrained optimum has `a ≈ 2`, so the
//! bound is active at the solution):
//!
//! ```
//! use nalgebra::DMatrix;
//! use terrastride_core::trf::{least_squares_trf, Residuals, TrfOptions};
//!
//! struct Decay { t: Vec<f64>, y: Vec<f64> }
//!
//! impl Residuals for Decay {
//!     fn len(&self) -> usize { self.t.len() }
//!     fn residuals(&mut self, x: &[f64], r: &mut [f64]) {
//!         for ((ri, &t), &y) in r.iter_mut().zip(&self.t).zip(&self.y) {
//!             *ri = x[0] * (-x[1] * t).exp() - y;
//!         }
//!     }
//!     fn jacobian(&mut self, x: &[f64], jac: &mut DMatrix<f64>) {
//!         for (i, &t) in self.t.iter().enumerate() {
//!             let e = (-x[1] * t).exp();
//!             jac[(i, 0)] = e;
//!             jac[(i, 1)] = -x[0] * t * e;
//!         }
//!     }
//! }
//!
//! let t: Vec<f64> = (0..10).map(|i| 0.3 * i as f64).collect();
//! let y: Vec<f64> = t.iter().map(|&t| 2.0 * (-0.7 * t).exp()).collect();
//! let mut problem = Decay { t, y };
//! let fit = least_squares_trf(
//!     &mut problem,
//!     &[1.0, 1.0],
//!     &[0.0, 0.0],
//!     &[1.5, 10.0],
//!     &TrfOptions::default(),
//! )
//! .unwrap();
//! assert!((fit.x[0] - 1.5).abs() < 1e-6);
//! assert_eq!(fit.active_mask, vec![1, 0]);
//! assert!(fit.x[1] > 0.0 && fit.x[1] < 0.7);
//! ```

use crate::math::Float;
use alloc::vec;
use alloc::vec::Vec;
use nalgebra::DMatrix;

/// A least-squares problem `min ½‖r(x)‖²` with `m` residuals.
pub trait Residuals {
    /// Number of residuals.
    fn len(&self) -> usize;
    /// Whether there are no residuals.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Evaluate the residuals at `x` into `r` (length [`Residuals::len`]).
    fn residuals(&mut self, x: &[f64], r: &mut [f64]);
    /// Evaluate the Jacobian `∂r_i/∂x_j` at `x` into `jac` (`len × x.len()`).
    ///
    /// It is called only at points where [`Residuals::residuals`] was evaluated last, so an
    /// implementation may reuse quantities cached there. `jac` is zeroed before each call.
    fn jacobian(&mut self, x: &[f64], jac: &mut DMatrix<f64>);
}

/// Stopping rules and limits (SciPy's names and defaults).
#[derive(Clone, Debug)]
pub struct TrfOptions {
    /// Relative reduction of the cost.
    pub ftol: f64,
    /// Relative change of `x`.
    pub xtol: f64,
    /// Scaled gradient norm.
    pub gtol: f64,
    /// Maximum residual evaluations (SciPy's default is `100 · n`).
    pub max_nfev: Option<usize>,
}

impl Default for TrfOptions {
    fn default() -> Self {
        Self {
            ftol: 1e-8,
            xtol: 1e-8,
            gtol: 1e-8,
            max_nfev: None,
        }
    }
}

/// Why the solver stopped (SciPy's `status`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrfStatus {
    /// `-1`/`0`: evaluation budget exhausted.
    MaxEvaluations,
    /// `1`: gradient small.
    Gtol,
    /// `2`: cost reduction small.
    Ftol,
    /// `3`: step small.
    Xtol,
    /// `4`: both `ftol` and `xtol`.
    FtolXtol,
    /// Not in SciPy: the Jacobian was not finite, the SVD failed or the step was not finite;
    /// the result is the best point found before that.
    NumericalFailure,
}

impl TrfStatus {
    /// SciPy's numeric status (`NumericalFailure` maps to `-3`, which SciPy does not use).
    pub const fn code(self) -> i32 {
        match self {
            Self::MaxEvaluations => 0,
            Self::Gtol => 1,
            Self::Ftol => 2,
            Self::Xtol => 3,
            Self::FtolXtol => 4,
            Self::NumericalFailure => -3,
        }
    }

    /// Whether a convergence test was met (SciPy's `success`).
    pub const fn converged(self) -> bool {
        matches!(self, Self::Gtol | Self::Ftol | Self::Xtol | Self::FtolXtol)
    }
}

/// The solution.
#[derive(Clone, Debug)]
pub struct TrfResult {
    /// Solution, inside the bounds.
    pub x: Vec<f64>,
    /// `½ Σ r_i²` at `x` (SciPy's convention).
    pub cost: f64,
    /// Residuals at `x`.
    pub fun: Vec<f64>,
    /// Gradient `Jᵀ r` at `x`.
    pub grad: Vec<f64>,
    /// First-order optimality `‖v ⊙ g‖_∞` at `x` (SciPy's `optimality`).
    pub optimality: f64,
    /// Residual evaluations.
    pub nfev: usize,
    /// Jacobian evaluations.
    pub njev: usize,
    /// Why it stopped.
    pub status: TrfStatus,
    /// `-1` at a lower bound, `1` at an upper bound, `0` free.
    pub active_mask: Vec<i8>,
}

/// Errors: bad problem statements, never numerical trouble inside the iteration.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TrfError {
    /// `x0`, `lb` and `ub` differ in length, or `n == 0`.
    #[error("dimension mismatch: x0 has {x0}, lb {lb}, ub {ub} entries")]
    DimensionMismatch {
        /// Length of `x0`.
        x0: usize,
        /// Length of `lb`.
        lb: usize,
        /// Length of `ub`.
        ub: usize,
    },
    /// `lb[index] >= ub[index]` or a bound is NaN.
    #[error("bounds of parameter {index} are infeasible: lb {lb} >= ub {ub}")]
    InfeasibleBounds {
        /// Parameter index.
        index: usize,
        /// Lower bound.
        lb: f64,
        /// Upper bound.
        ub: f64,
    },
    /// A component of the starting point is NaN or infinite.
    #[error("starting point component {index} is not finite")]
    NonFiniteX0 {
        /// Parameter index.
        index: usize,
    },
    /// The residuals at the starting point are not finite.
    #[error("residuals are not finite at the starting point")]
    NonFiniteStart,
    /// A tolerance is NaN or negative, all three are below machine epsilon, or
    /// `max_nfev == Some(0)` (SciPy rejects the same).
    #[error("invalid options: {0}")]
    InvalidOptions(&'static str),
    /// [`Residuals::jacobian`] left a matrix of the wrong shape.
    #[error("jacobian has shape {rows}×{cols}, expected {expected_rows}×{expected_cols}")]
    JacobianShape {
        /// Rows returned.
        rows: usize,
        /// Columns returned.
        cols: usize,
        /// Rows expected (`m`).
        expected_rows: usize,
        /// Columns expected (`n`).
        expected_cols: usize,
    },
}

const EPS: f64 = f64::EPSILON;

#[inline]
fn sqrt(x: f64) -> f64 {
    Float::sqrt(x)
}

#[inline]
fn abs(x: f64) -> f64 {
    Float::abs(x)
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[inline]
fn norm(a: &[f64]) -> f64 {
    sqrt(dot(a, a))
}

#[inline]
fn all_finite(a: &[f64]) -> bool {
    a.iter().all(|x| x.is_finite())
}

/// The next representable number after `x` in the direction of `toward` (C's `nextafter`).
fn next_after(x: f64, toward: f64) -> f64 {
    if x.is_nan() || toward.is_nan() {
        return x + toward;
    }
    if x == toward {
        return toward;
    }
    if x == 0.0 {
        let tiny = f64::from_bits(1);
        return if toward > 0.0 { tiny } else { -tiny };
    }
    let bits = x.to_bits();
    let away_from_zero = (toward > x) == (x > 0.0);
    f64::from_bits(if away_from_zero { bits + 1 } else { bits - 1 })
}

/// SciPy's `find_active_constraints` for one component.
fn active_constraint(x: f64, lb: f64, ub: f64, rtol: f64) -> i8 {
    if rtol == 0.0 {
        let mut a = 0;
        if x <= lb {
            a = -1;
        }
        if x >= ub {
            a = 1;
        }
        return a;
    }
    let lower_dist = x - lb;
    let upper_dist = ub - x;
    let lower_threshold = rtol * abs(lb).max(1.0);
    let upper_threshold = rtol * abs(ub).max(1.0);
    let mut a = 0;
    if lb.is_finite() && lower_dist <= upper_dist.min(lower_threshold) {
        a = -1;
    }
    if ub.is_finite() && upper_dist <= lower_dist.min(upper_threshold) {
        a = 1;
    }
    a
}

/// SciPy's `make_strictly_feasible`, in place (`rstep == 0` uses `nextafter`).
fn make_strictly_feasible(x: &mut [f64], lb: &[f64], ub: &[f64], rstep: f64) {
    for ((xi, &l), &u) in x.iter_mut().zip(lb).zip(ub) {
        match active_constraint(*xi, l, u, rstep) {
            -1 => {
                *xi = if rstep == 0.0 {
                    next_after(l, u)
                } else {
                    l + rstep * abs(l).max(1.0)
                }
            }
            1 => {
                *xi = if rstep == 0.0 {
                    next_after(u, l)
                } else {
                    u - rstep * abs(u).max(1.0)
                }
            }
            _ => {}
        }
        if *xi < l || *xi > u {
            *xi = 0.5 * (l + u);
        }
    }
}

/// SciPy's `step_size_to_bound`: the smallest `t ≥ 0` with `x + t s` on a bound, and (into
/// `hits`, if given) which components reach it (`-1` lower, `1` upper, `0` not).
fn step_size_to_bound(
    x: &[f64],
    s: &[f64],
    lb: &[f64],
    ub: &[f64],
    hits: Option<&mut [i8]>,
) -> f64 {
    let step = |i: usize| -> f64 {
        if s[i] != 0.0 {
            let a = (lb[i] - x[i]) / s[i];
            let b = (ub[i] - x[i]) / s[i];
            // np.maximum propagates NaN.
            if a.is_nan() || b.is_nan() {
                f64::NAN
            } else {
                a.max(b)
            }
        } else {
            f64::INFINITY
        }
    };
    let mut min_step = f64::INFINITY;
    for i in 0..x.len() {
        let t = step(i);
        if t < min_step || t.is_nan() {
            min_step = t;
        }
    }
    if let Some(hits) = hits {
        for (i, h) in hits.iter_mut().enumerate() {
            *h = if step(i) == min_step && s[i] != 0.0 {
                if s[i] > 0.0 { 1 } else { -1 }
            } else {
                0
            };
        }
    }
    min_step
}

/// SciPy's `intersect_trust_region`: roots `t` of `‖x + t s‖ = Δ` (negative, positive).
fn intersect_trust_region(x: &[f64], s: &[f64], delta: f64) -> (f64, f64) {
    let a = dot(s, s);
    if a == 0.0 {
        return (0.0, 0.0);
    }
    let b = dot(x, s);
    // SciPy raises if `x` is outside the region; rounding can put it there by an ulp.
    let c = (dot(x, x) - delta * delta).min(0.0);
    let d = sqrt((b * b - a * c).max(0.0));
    let q = -(b + if b.is_sign_negative() { -d } else { d });
    if q == 0.0 {
        return (0.0, 0.0);
    }
    let t1 = q / a;
    let t2 = c / q;
    if t1 < t2 { (t1, t2) } else { (t2, t1) }
}

/// SciPy's `minimize_quadratic_1d`: minimise `a t² + b t + c` on `[lb, ub]`.
fn minimize_quadratic_1d(a: f64, b: f64, lb: f64, ub: f64, c: f64) -> (f64, f64) {
    let value = |t: f64| t * (a * t + b) + c;
    let mut best = (lb, value(lb));
    let mut consider = |t: f64| {
        let y = value(t);
        if y < best.1 || (best.1.is_nan() && !y.is_nan()) {
            best = (t, y);
        }
    };
    consider(ub);
    if a != 0.0 {
        let extremum = -0.5 * b / a;
        if lb < extremum && extremum < ub {
            consider(extremum);
        }
    }
    best
}

/// SciPy's `update_tr_radius`: new radius and the reduction ratio.
fn update_tr_radius(
    delta: f64,
    actual: f64,
    predicted: f64,
    step_norm: f64,
    bound_hit: bool,
) -> (f64, f64) {
    let ratio = if predicted > 0.0 {
        actual / predicted
    } else if predicted == 0.0 && actual == 0.0 {
        1.0
    } else {
        0.0
    };
    let delta = if ratio < 0.25 {
        0.25 * step_norm
    } else if ratio > 0.75 && bound_hit {
        2.0 * delta
    } else {
        delta
    };
    (delta, ratio)
}

/// SciPy's `check_termination`.
fn check_termination(
    d_f: f64,
    f: f64,
    dx_norm: f64,
    x_norm: f64,
    ratio: f64,
    ftol: f64,
    xtol: f64,
) -> Option<TrfStatus> {
    let ftol_ok = d_f < ftol * f && ratio > 0.25;
    let xtol_ok = dx_norm < xtol * (xtol + x_norm);
    match (ftol_ok, xtol_ok) {
        (true, true) => Some(TrfStatus::FtolXtol),
        (true, false) => Some(TrfStatus::Ftol),
        (false, true) => Some(TrfStatus::Xtol),
        (false, false) => None,
    }
}

/// In place Householder QR of the column-major `rows × n` matrix `a`, applying the same
/// reflections to `qf` (length `rows`). On return the upper triangle of the first `n` rows of
/// `a` is `R` and `qf = Qᵀ qf`.
///
/// Reflection `k` is `H = I − 2 v vᵀ / (vᵀv)` with `v = a_k − α e_k` on rows `k..rows`,
/// `α = −sign(a_kk) ‖a_k‖`; it maps column `k` to `α e_k` and every later column `c` (and `qf`)
/// to `c − (2 vᵀc / vᵀv) v`. A column-at-a-time loop makes each product a chain of dependent
/// additions, one column after another. Here one pass over the rows forms `vᵀv` and all the
/// `vᵀc` together, each as two interleaved partial sums (even and odd rows), so the chains
/// are independent and half as long; a second pass applies all the updates and forms
/// `‖a_{k+1}‖²` of the updated next column on the way. The rounding differs from a plain
/// row-order sum (as LAPACK's, which SciPy uses, differs too); the QR is backward stable
/// either way.
fn householder_qr(a: &mut [f64], rows: usize, n: usize, qf: &mut [f64]) {
    // `‖a_k‖²` (rows `k..`), carried over from the update pass of reflection `k − 1`.
    let mut carried: Option<f64> = None;
    for k in 0..n.min(rows) {
        let (left, right) = a.split_at_mut((k + 1) * rows);
        let col = &left[k * rows + k..];
        let nrm = sqrt(carried.take().unwrap_or_else(|| dot(col, col)));
        if nrm == 0.0 {
            continue;
        }
        let alpha = if col[0] > 0.0 { -nrm } else { nrm };
        let v0 = col[0] - alpha;
        // Targets of the reflection: the later columns, then `qf`, each from row `k`.
        let mut targets = right
            .chunks_exact_mut(rows)
            .map(|c| &mut c[k..])
            .chain(core::iter::once(&mut qf[k..rows]));
        let mut remaining = n - k;
        let mut vtv = None;
        let mut applied = true;
        while remaining > 0 {
            let c = remaining.min(MAX_REFLECT_CHUNK);
            let t = &mut targets;
            let r = match c {
                1 => reflect_chunk::<1>(col, v0, vtv, t),
                2 => reflect_chunk::<2>(col, v0, vtv, t),
                3 => reflect_chunk::<3>(col, v0, vtv, t),
                4 => reflect_chunk::<4>(col, v0, vtv, t),
                5 => reflect_chunk::<5>(col, v0, vtv, t),
                6 => reflect_chunk::<6>(col, v0, vtv, t),
                7 => reflect_chunk::<7>(col, v0, vtv, t),
                _ => reflect_chunk::<MAX_REFLECT_CHUNK>(col, v0, vtv, t),
            };
            let Some((vv, next_norm2)) = r else {
                // `vᵀv` is 0 or not finite: this reflection is skipped (before any update).
                applied = false;
                break;
            };
            if vtv.is_none() && k + 1 < n {
                carried = Some(next_norm2);
            }
            vtv = Some(vv);
            remaining -= c;
        }
        if applied {
            left[k * rows + k] = alpha;
        }
    }
}

/// The most reflection targets [`reflect_chunk`] handles in one pass.
const MAX_REFLECT_CHUNK: usize = 8;

/// Apply the reflection of [`householder_qr`] with `v = col` (but `v_0 = v0`) to the next `C`
/// targets, each as long as `col`. `vtv` is `vᵀv` if an earlier chunk formed it.
///
/// Returns `None` (and changes nothing) if `vᵀv` is 0 or not finite, else `vᵀv` and the
/// squared norm of the first target below its first row after the update (the next column's
/// `‖a_{k+1}‖²` when the first target is column `k + 1`). Every sum is two partial sums:
/// one seeded with row 0 (which uses `v0`) that takes rows 1, 3, 5, …, the other rows 2, 4, …;
/// they are added, then the last row if the rows after row 0 are odd in number.
#[inline(always)]
fn reflect_chunk<'t, const C: usize>(
    col: &[f64],
    v0: f64,
    vtv: Option<f64>,
    targets: &mut impl Iterator<Item = &'t mut [f64]>,
) -> Option<(f64, f64)> {
    let t: [&mut [f64]; C] = core::array::from_fn(|_| {
        targets
            .next()
            .expect("householder_qr counts the targets it asks for")
    });
    let len = col.len();
    // Rows in pairs, each sum in two lanes (even and odd offset): the chains are half as long
    // and each pair of rows is one 2-wide vector operation.
    let add2 = |a: [f64; 2], b: [f64; 2]| [a[0] + b[0], a[1] + b[1]];
    let mul2 = |a: [f64; 2], b: [f64; 2]| [a[0] * b[0], a[1] * b[1]];
    let mut vv = [v0 * v0, 0.0];
    let mut acc: [[f64; 2]; C] = core::array::from_fn(|c| [v0 * t[c][0], 0.0]);
    let pairs = (len - 1) / 2;
    let (cv, tail) = col[1..].split_at(2 * pairs);
    for (p, vi) in cv.chunks_exact(2).enumerate() {
        let vi = [vi[0], vi[1]];
        vv = add2(vv, mul2(vi, vi));
        for c in 0..C {
            let tc = &t[c][1 + 2 * p..3 + 2 * p];
            acc[c] = add2(acc[c], mul2(vi, [tc[0], tc[1]]));
        }
    }
    let mut vvs = vv[0] + vv[1];
    let mut accs: [f64; C] = core::array::from_fn(|c| acc[c][0] + acc[c][1]);
    if let Some(&va) = tail.first() {
        vvs += va * va;
        for c in 0..C {
            accs[c] += va * t[c][len - 1];
        }
    }
    let vtv = vtv.unwrap_or(vvs);
    if vtv == 0.0 || !vtv.is_finite() {
        return None;
    }
    let scale = 2.0 / vtv;
    let tau: [f64; C] = core::array::from_fn(|c| scale * accs[c]);
    for c in 0..C {
        t[c][0] -= tau[c] * v0;
    }
    let mut nn = [0.0f64; 2];
    for (p, vi) in cv.chunks_exact(2).enumerate() {
        let vi = [vi[0], vi[1]];
        for c in 0..C {
            let tc = &mut t[c][1 + 2 * p..3 + 2 * p];
            let x = [tc[0] - tau[c] * vi[0], tc[1] - tau[c] * vi[1]];
            tc[0] = x[0];
            tc[1] = x[1];
            if c == 0 {
                nn = add2(nn, mul2(x, x));
            }
        }
    }
    let mut next_norm2 = nn[0] + nn[1];
    if let Some(&va) = tail.first() {
        for c in 0..C {
            t[c][len - 1] -= tau[c] * va;
        }
        next_norm2 += t[0][len - 1] * t[0][len - 1];
    }
    Some((vtv, next_norm2))
}

/// Householder QR of the column-major `n × n` matrix `x` in place: on return `x = R` (the
/// strict lower triangle zeroed) and `q = Q` with `Q R` the input. `v` is scratch of length
/// `n`. `false` if the result is not finite.
fn small_qr_with_q(x: &mut [f64], q: &mut [f64], v: &mut [f64], n: usize) -> bool {
    q.fill(0.0);
    for i in 0..n {
        q[i * n + i] = 1.0;
    }
    for k in 0..n.saturating_sub(1) {
        let col = &x[k * n + k..(k + 1) * n];
        let nrm = sqrt(dot(col, col));
        if nrm == 0.0 {
            continue;
        }
        let alpha = if col[0] > 0.0 { -nrm } else { nrm };
        v[k..n].copy_from_slice(col);
        v[k] -= alpha;
        let vtv = dot(&v[k..n], &v[k..n]);
        if vtv == 0.0 || !vtv.is_finite() {
            continue;
        }
        let tau = 2.0 / vtv;
        for j in k + 1..n {
            let c = &mut x[j * n + k..(j + 1) * n];
            let f = tau * dot(&v[k..n], c);
            for (ci, &vi) in c.iter_mut().zip(&v[k..n]) {
                *ci -= f * vi;
            }
        }
        x[k * n + k] = alpha;
        x[k * n + k + 1..(k + 1) * n].fill(0.0);
        // Q ← Q H, row by row.
        for i in 0..n {
            let mut acc = 0.0;
            for j in k..n {
                acc += q[j * n + i] * v[j];
            }
            let f = tau * acc;
            for j in k..n {
                q[j * n + i] -= f * v[j];
            }
        }
    }
    all_finite(x) && all_finite(q)
}

/// One-sided (Hestenes) Jacobi SVD of the column-major `n × n` matrix `w`, in place: on
/// return `w = U Σ` (column `k` is `σ_k u_k`) and `vm ← vm · W` with `W` the accumulated
/// rotations (`vm = V` if it came in as the identity). `norms2` is scratch of length `n`.
/// Returns `false` if it did not converge or met non-finite numbers.
///
/// Column pairs `(i, j)` are rotated until `|w_iᵀ w_j| ≤ n ε ‖w_i‖ ‖w_j‖` for all pairs; the
/// squared column norms are recomputed each sweep and updated in between by
/// `‖w_i‖² ← ‖w_i‖² − t γ`, `‖w_j‖² ← ‖w_j‖² + t γ` (Demmel & Veselić, SIAM J. Matrix Anal.
/// Appl. 13, 1992).
fn jacobi_svd(w: &mut [f64], vm: &mut [f64], norms2: &mut [f64], n: usize) -> bool {
    // Monomorphise the common small sizes so that the column loops have constant length.
    match n {
        1 => jacobi_svd_n::<1>(w, vm, norms2, n),
        2 => jacobi_svd_n::<2>(w, vm, norms2, n),
        3 => jacobi_svd_n::<3>(w, vm, norms2, n),
        4 => jacobi_svd_n::<4>(w, vm, norms2, n),
        5 => jacobi_svd_n::<5>(w, vm, norms2, n),
        6 => jacobi_svd_n::<6>(w, vm, norms2, n),
        7 => jacobi_svd_n::<7>(w, vm, norms2, n),
        8 => jacobi_svd_n::<8>(w, vm, norms2, n),
        _ => jacobi_svd_n::<0>(w, vm, norms2, n),
    }
}

/// [`jacobi_svd`] for `n == N` (or any `n` if `N == 0`).
fn jacobi_svd_n<const N: usize>(
    w: &mut [f64],
    vm: &mut [f64],
    norms2: &mut [f64],
    n: usize,
) -> bool {
    let n = if N > 0 { N } else { n };
    const MAX_SWEEPS: usize = 80;
    if !all_finite(w) {
        return false;
    }
    let tol = EPS * n as f64;
    let tol2 = tol * tol;
    for _ in 0..MAX_SWEEPS {
        for (k, nk) in norms2.iter_mut().enumerate() {
            let c = &w[k * n..(k + 1) * n];
            *nk = dot(c, c);
        }
        let mut rotated = false;
        for i in 0..n {
            for j in i + 1..n {
                let (alpha, beta) = (norms2[i], norms2[j]);
                let gamma = dot(&w[i * n..(i + 1) * n], &w[j * n..(j + 1) * n]);
                // `|γ| ≤ tol √α √β`, without the square roots where `tol² αβ` is a normal
                // number (`γ² ≤ αβ` by Cauchy–Schwarz, so `γ²` neither overflows then nor
                // underflows unnoticed).
                let ab = alpha * beta;
                let bound = tol2 * ab;
                let orthogonal = if bound.is_finite() && bound >= f64::MIN_POSITIVE {
                    gamma * gamma <= bound
                } else {
                    abs(gamma) <= tol * sqrt(alpha) * sqrt(beta)
                };
                if gamma == 0.0 || orthogonal {
                    continue;
                }
                // The rotation zeroing γ: the smaller root `t` of `t² + 2ζt − 1 = 0`,
                // `ζ = (β − α)/(2γ)`, and `c = 1/√(1 + t²)`. With `d = β − α` and
                // `r = √(d² + 4γ²)` that is `|t| = 2|γ|/(|d| + r)` and `c = √((|d| + r)/(2r))`:
                // one square root and division fewer on the chain each rotation waits for.
                let d = beta - alpha;
                let r2 = d * d + 4.0 * gamma * gamma;
                let (t, c) = if r2.is_normal() {
                    let r = sqrt(r2);
                    let ad = abs(d);
                    let negative = d != 0.0 && ((d < 0.0) != (gamma < 0.0));
                    let t = 2.0 * abs(gamma) / (ad + r);
                    (if negative { -t } else { t }, sqrt((ad + r) / (2.0 * r)))
                } else {
                    // Squares out of the normal range: the ζ form.
                    let zeta = d / (2.0 * gamma);
                    let az = abs(zeta);
                    let t = if az > 1e150 {
                        0.5 / az
                    } else {
                        1.0 / (az + sqrt(1.0 + az * az))
                    };
                    let t = if zeta < 0.0 { -t } else { t };
                    (t, 1.0 / sqrt(1.0 + t * t))
                };
                let s = c * t;
                if !(c.is_finite() && s.is_finite()) {
                    return false;
                }
                rotate_columns(w, n, i, j, c, s);
                rotate_columns(vm, n, i, j, c, s);
                norms2[i] = (alpha - t * gamma).max(0.0);
                norms2[j] = beta + t * gamma;
                rotated = true;
            }
        }
        if !rotated {
            return true;
        }
    }
    false
}

#[inline]
fn rotate_columns(m: &mut [f64], n: usize, i: usize, j: usize, c: f64, s: f64) {
    // i < j: split so both columns can be borrowed mutably.
    let (left, right) = m.split_at_mut(j * n);
    let ci = &mut left[i * n..(i + 1) * n];
    let cj = &mut right[..n];
    for (a, b) in ci.iter_mut().zip(cj.iter_mut()) {
        let (x, y) = (*a, *b);
        *a = c * x - s * y;
        *b = s * x + c * y;
    }
}

/// Work buffers for one solve, allocated once.
struct Work {
    m: usize,
    n: usize,
    /// Augmented matrix `[Ĵ; C^½]`, column-major `(m+n) × n`, then its QR.
    aug: Vec<f64>,
    /// `Qᵀ [r; 0]`.
    qf: Vec<f64>,
    /// `U Σ` of `R` (n × n), then column norms are the singular values.
    w: Vec<f64>,
    /// `V` (n × n).
    vm: Vec<f64>,
    /// Singular values.
    s: Vec<f64>,
    /// `Σ Uᵀ [r; 0]`.
    suf: Vec<f64>,
    /// `Uᵀ [r; 0]` (0 where `σ = 0`).
    uf: Vec<f64>,
    s_max: f64,
    s_min: f64,
    /// Whether `w`, `vm`, `s`, `suf`, `uf` hold the SVD of the current triangle.
    svd_ready: bool,
    g_h: Vec<f64>,
    diag_h: Vec<f64>,
    d: Vec<f64>,
    // Candidate steps of `select_step`.
    p: Vec<f64>,
    p_h: Vec<f64>,
    r: Vec<f64>,
    r_h: Vec<f64>,
    ag: Vec<f64>,
    ag_h: Vec<f64>,
    x_on_bound: Vec<f64>,
    hits: Vec<i8>,
    /// Scratch of length `n`: the diagonal's reciprocals in the Gauss–Newton back
    /// substitution, the Jacobi SVD's column norms, the coefficients of `p̂ = −V (…)`.
    tmp_n: Vec<f64>,
    /// Scratch of length `n` for the Householder vectors of the SVD's preconditioning.
    hv: Vec<f64>,
    /// Scratch of length `n` for `R s` and `R s₀` (the quadratic model).
    rs: Vec<f64>,
    rs0: Vec<f64>,
}

impl Work {
    fn new(m: usize, n: usize) -> Self {
        let rows = m + n;
        Self {
            m,
            n,
            aug: vec![0.0; rows * n],
            qf: vec![0.0; rows],
            w: vec![0.0; n * n],
            vm: vec![0.0; n * n],
            s: vec![0.0; n],
            suf: vec![0.0; n],
            uf: vec![0.0; n],
            s_max: 0.0,
            s_min: 0.0,
            svd_ready: false,
            g_h: vec![0.0; n],
            diag_h: vec![0.0; n],
            d: vec![0.0; n],
            p: vec![0.0; n],
            p_h: vec![0.0; n],
            r: vec![0.0; n],
            r_h: vec![0.0; n],
            ag: vec![0.0; n],
            ag_h: vec![0.0; n],
            x_on_bound: vec![0.0; n],
            hits: vec![0; n],
            tmp_n: vec![0.0; n],
            hv: vec![0.0; n],
            rs: vec![0.0; n],
            rs0: vec![0.0; n],
        }
    }

    /// `out = R s` for the triangle `R` of the last [`Work::factorize`].
    fn r_mul(aug: &[f64], rows: usize, n: usize, s: &[f64], out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate().take(n) {
            let mut acc = 0.0;
            for j in i..n {
                acc += aug[j * rows + i] * s[j];
            }
            *o = acc;
        }
    }

    /// SciPy's `evaluate_quadratic`: `½ sᵀ(ĴᵀĴ + diag_h)s + ĝᵀs`, as `½ ‖R s‖² + ĝᵀs`
    /// (`RᵀR = ĴᵀĴ + diag_h`, since `R` is the triangle of `[Ĵ; diag_h^½]`): an `n × n`
    /// triangular product instead of an `m × n` one.
    ///
    /// The identity needs the QR complete. [`householder_qr`] skips a reflection whose `vᵀv`
    /// is zero or not finite (a column with entries beyond about 1e154, whose squares
    /// overflow, or below about 1e−162, whose squares underflow); the part of that column left
    /// below the diagonal is then missing from `R`, here and in the step formed from the same
    /// `R` alike. SciPy's form would count it, if its own sums did not overflow too. Power-law
    /// Jacobians never come near either scale.
    fn evaluate_quadratic(&mut self, which: Step) -> f64 {
        let s = match which {
            Step::P => &self.p_h,
            Step::R => &self.r_h,
            Step::Ag => &self.ag_h,
        };
        Self::r_mul(&self.aug, self.m + self.n, self.n, s, &mut self.rs);
        0.5 * dot(&self.rs, &self.rs) + dot(s, &self.g_h)
    }

    fn step_h(&self, which: Step) -> &[f64] {
        match which {
            Step::P => &self.p_h,
            Step::R => &self.r_h,
            Step::Ag => &self.ag_h,
        }
    }

    /// SciPy's `build_quadratic_1d` for the line `s0 + t s` (`s0 = p_h` if `with_s0`):
    /// coefficients `(a, b, c)` of `a t² + b t + c`, with the products by `ĴᵀĴ + diag_h`
    /// formed through `R` as in [`Work::evaluate_quadratic`].
    fn build_quadratic_1d(&mut self, which: Step, with_s0: bool) -> (f64, f64, f64) {
        let (rows, n) = (self.m + self.n, self.n);
        let s = match which {
            Step::P => &self.p_h,
            Step::R => &self.r_h,
            Step::Ag => &self.ag_h,
        };
        Self::r_mul(&self.aug, rows, n, s, &mut self.rs);
        let a = 0.5 * dot(&self.rs, &self.rs);
        let mut b = dot(&self.g_h, s);
        let mut c = 0.0;
        if with_s0 {
            let s0 = &self.p_h;
            Self::r_mul(&self.aug, rows, n, s0, &mut self.rs0);
            b += dot(&self.rs0, &self.rs);
            c = 0.5 * dot(&self.rs0, &self.rs0) + dot(&self.g_h, s0);
        }
        (a, b, c)
    }

    /// The QR of `[Ĵ; C^½]` (`Ĵ = J D` written straight into `aug`; the quadratic model needs
    /// only the triangle, so `Ĵ` is not kept); the SVD of the triangle is formed only when a
    /// step needs it ([`Work::solve_lsq_trust_region`]).
    fn factorize(&mut self, jac: &DMatrix<f64>, f: &[f64]) {
        let (m, n) = (self.m, self.n);
        let rows = m + n;
        let js = jac.as_slice();
        for j in 0..n {
            let dj = self.d[j];
            let src = &js[j * m..(j + 1) * m];
            let col = &mut self.aug[j * rows..(j + 1) * rows];
            for (o, &a) in col[..m].iter_mut().zip(src) {
                *o = a * dj;
            }
            col[m..].fill(0.0);
            col[m + j] = sqrt(self.diag_h[j]);
        }
        self.qf[..m].copy_from_slice(f);
        self.qf[m..].fill(0.0);
        householder_qr(&mut self.aug, rows, n, &mut self.qf);
        self.svd_ready = false;
    }

    /// The Gauss–Newton step `p̂ = −R⁻¹ (Qᵀ[r; 0])₁..ₙ` into `p_h` by back substitution, if
    /// `A` certainly has full rank in SciPy's sense (`σ_min > ε · m · σ_max`): the Frobenius
    /// condition number `‖R‖_F ‖R⁻¹‖_F ≥ σ_max / σ_min` is below `1 / (ε m)`. `false`
    /// (and `p_h` unspecified) otherwise, or if `m < n`; then the SVD decides.
    fn gauss_newton_by_back_substitution(&mut self) -> bool {
        let (m, n) = (self.m, self.n);
        let rows = m + n;
        if m < n {
            return false;
        }
        let r = |i: usize, j: usize| self.aug[j * rows + i];
        // The reciprocals of the diagonal, once: products by them replace the dependent
        // divisions of `R⁻¹` and of the step. That perturbs each diagonal entry by about an
        // ulp, so the step changes by about κ ulps (a backward error of the same size as the
        // solve's own); the bound needs `R⁻¹` only roughly (on trf_case0's resistance fit
        // κ_F ≤ 3.7e4 against the threshold 1/(ε m) ≈ 1.3e14).
        for i in 0..n {
            self.tmp_n[i] = 1.0 / r(i, i);
        }
        // R⁻¹ column by column into `w` (upper triangle), and both Frobenius norms.
        let (mut r_f2, mut inv_f2) = (0.0, 0.0);
        for j in 0..n {
            self.w[j * n + j] = self.tmp_n[j];
            for i in (0..j).rev() {
                let mut acc = 0.0;
                for k in i + 1..=j {
                    acc += r(i, k) * self.w[j * n + k];
                }
                self.w[j * n + i] = -acc * self.tmp_n[i];
            }
            for i in 0..=j {
                r_f2 += r(i, j) * r(i, j);
                inv_f2 += self.w[j * n + i] * self.w[j * n + i];
            }
        }
        let kappa_f = sqrt(r_f2 * inv_f2);
        if !(kappa_f.is_finite() && kappa_f * EPS * (m as f64) < 1.0) {
            return false;
        }
        for i in (0..n).rev() {
            let mut acc = self.qf[i];
            for k in i + 1..n {
                acc += r(i, k) * self.p_h[k];
            }
            self.p_h[i] = -acc * self.tmp_n[i];
        }
        all_finite(&self.p_h)
    }

    /// The SVD `R = U Σ Vᵀ` of the triangle of the last [`Work::factorize`], with `ŝf` and
    /// `Uᵀ[r; 0]`. Returns `false` if it failed or met non-finite numbers.
    fn singular_value_decomposition(&mut self) -> bool {
        let n = self.n;
        let rows = self.m + n;
        // Precondition (Drmač & Veselić, SIAM J. Matrix Anal. Appl. 29, 2008): with
        // `Rᵀ = Q₂ R₂`, `R = R₂ᵀ Q₂ᵀ`, so the SVD `R₂ᵀ = U Σ Wᵀ` gives `R = U Σ (Q₂ W)ᵀ`.
        // One-sided Jacobi on the triangle `R₂ᵀ` needs about a third fewer rotations than on
        // `R` (on the oracle fits: 21 against 31 per SVD, 3.6 sweeps against 5).
        for j in 0..n {
            for i in 0..n {
                self.w[j * n + i] = if j <= i { self.aug[i * rows + j] } else { 0.0 };
            }
        }
        if !small_qr_with_q(&mut self.w, &mut self.vm, &mut self.hv, n) {
            return false;
        }
        for j in 0..n {
            for i in j + 1..n {
                self.w.swap(j * n + i, i * n + j);
            }
        }
        // `vm` starts at `Q₂`, so the rotations accumulate `V = Q₂ W` in it.
        if !jacobi_svd(&mut self.w, &mut self.vm, &mut self.tmp_n, n) {
            return false;
        }
        let (mut s_max, mut s_min) = (0.0f64, f64::INFINITY);
        for k in 0..n {
            let col = &self.w[k * n..(k + 1) * n];
            let sigma = norm(col);
            let suf = dot(col, &self.qf[..n]);
            self.s[k] = sigma;
            self.suf[k] = suf;
            self.uf[k] = if sigma > 0.0 { suf / sigma } else { 0.0 };
            s_max = s_max.max(sigma);
            s_min = s_min.min(sigma);
        }
        self.s_max = s_max;
        self.s_min = s_min;
        self.svd_ready = all_finite(&self.s) && all_finite(&self.suf);
        self.svd_ready
    }

    /// `‖suf ⊘ (s² + α)‖` and `φ'(α)`.
    fn phi_and_derivative(&self, alpha: f64, delta: f64) -> (f64, f64) {
        let mut p2 = 0.0;
        let mut d3 = 0.0;
        for (&sk, &sufk) in self.s.iter().zip(&self.suf) {
            let denom = sk * sk + alpha;
            let q = sufk / denom;
            p2 += q * q;
            d3 += sufk * sufk / (denom * denom * denom);
        }
        let p_norm = sqrt(p2);
        (p_norm - delta, -d3 / p_norm)
    }

    /// `p_h = −V (coef)` for `coef` in `tmp_n`.
    fn v_times_tmp_neg(&mut self) {
        let n = self.n;
        self.p_h.fill(0.0);
        for k in 0..n {
            let ck = self.tmp_n[k];
            for (o, &v) in self.p_h.iter_mut().zip(&self.vm[k * n..(k + 1) * n]) {
                *o -= v * ck;
            }
        }
    }

    /// SciPy's `solve_lsq_trust_region` (Moré's method on one SVD) into `p_h`; returns the new
    /// Levenberg–Marquardt parameter.
    fn solve_lsq_trust_region(&mut self, delta: f64, initial_alpha: f64) -> Option<f64> {
        const RTOL: f64 = 0.01;
        const MAX_ITER: usize = 10;
        let (m, n) = (self.m, self.n);
        // Whether the back substitution has just shown the Gauss–Newton step to lie outside
        // the region (the SVD would form the same step again, up to rounding).
        let mut gauss_newton_outside = false;
        if !self.svd_ready {
            // A Gauss–Newton step inside the region (about a third of the solves on the
            // oracle fits) needs only the triangle, not its SVD.
            if self.gauss_newton_by_back_substitution() {
                if norm(&self.p_h) <= delta {
                    return Some(0.0);
                }
                gauss_newton_outside = true;
            }
            if !self.singular_value_decomposition() {
                return None;
            }
        }
        let full_rank = m >= n && self.s_min > EPS * m as f64 * self.s_max;
        if full_rank && !gauss_newton_outside {
            for k in 0..n {
                self.tmp_n[k] = self.uf[k] / self.s[k];
            }
            self.v_times_tmp_neg();
            if norm(&self.p_h) <= delta {
                return Some(0.0);
            }
        }
        let mut alpha_upper = norm(&self.suf) / delta;
        let mut alpha_lower = if full_rank {
            let (phi, phi_prime) = self.phi_and_derivative(0.0, delta);
            -phi / phi_prime
        } else {
            0.0
        };
        let mut alpha = if !full_rank && initial_alpha == 0.0 {
            (0.001 * alpha_upper).max(sqrt(alpha_lower * alpha_upper))
        } else {
            initial_alpha
        };
        for _ in 0..MAX_ITER {
            if alpha < alpha_lower || alpha > alpha_upper {
                alpha = (0.001 * alpha_upper).max(sqrt(alpha_lower * alpha_upper));
            }
            let (phi, phi_prime) = self.phi_and_derivative(alpha, delta);
            if phi < 0.0 {
                alpha_upper = alpha;
            }
            let ratio = phi / phi_prime;
            alpha_lower = alpha_lower.max(alpha - ratio);
            alpha -= (phi + delta) * ratio / delta;
            if abs(phi) < RTOL * delta {
                break;
            }
        }
        for k in 0..n {
            self.tmp_n[k] = self.suf[k] / (self.s[k] * self.s[k] + alpha);
        }
        self.v_times_tmp_neg();
        let scale = delta / norm(&self.p_h);
        for p in self.p_h.iter_mut() {
            *p *= scale;
        }
        Some(alpha)
    }

    /// SciPy's `select_step`, with the trust-region solution in `p_h` (and `p = D p_h`).
    /// Returns which candidate won and the predicted reduction `−m(ŝ)`.
    fn select_step(
        &mut self,
        x: &[f64],
        lb: &[f64],
        ub: &[f64],
        delta: f64,
        theta: f64,
    ) -> (Step, f64) {
        let n = self.n;
        let inside = (0..n).all(|i| {
            let xi = x[i] + self.p[i];
            xi >= lb[i] && xi <= ub[i]
        });
        if inside {
            let value = self.evaluate_quadratic(Step::P);
            return (Step::P, -value);
        }

        let p_stride = step_size_to_bound(x, &self.p, lb, ub, Some(&mut self.hits));

        // Reflected direction.
        for i in 0..n {
            self.r_h[i] = if self.hits[i] != 0 {
                -self.p_h[i]
            } else {
                self.p_h[i]
            };
            self.r[i] = self.d[i] * self.r_h[i];
        }

        // Restrict the trust-region step so that it hits the bound.
        for (((p, p_h), xb), &xi) in self
            .p
            .iter_mut()
            .zip(&mut self.p_h)
            .zip(&mut self.x_on_bound)
            .zip(x)
        {
            *p *= p_stride;
            *p_h *= p_stride;
            *xb = xi + *p;
        }

        let (_, to_tr) = intersect_trust_region(&self.p_h, &self.r_h, delta);
        let to_bound = step_size_to_bound(&self.x_on_bound, &self.r, lb, ub, None);

        let r_stride = if to_tr < to_bound { to_tr } else { to_bound };
        let (r_stride_l, r_stride_u) = if r_stride > 0.0 {
            let l = (1.0 - theta) * p_stride / r_stride;
            let u = if r_stride == to_bound {
                theta * to_bound
            } else {
                to_tr
            };
            (l, u)
        } else {
            (0.0, -1.0)
        };

        let r_value = if r_stride_l <= r_stride_u {
            let (a, b, c) = self.build_quadratic_1d(Step::R, true);
            let (stride, value) = minimize_quadratic_1d(a, b, r_stride_l, r_stride_u, c);
            for i in 0..n {
                self.r_h[i] = self.r_h[i] * stride + self.p_h[i];
                self.r[i] = self.r_h[i] * self.d[i];
            }
            value
        } else {
            f64::INFINITY
        };

        // Make p strictly interior.
        for i in 0..n {
            self.p[i] *= theta;
            self.p_h[i] *= theta;
        }
        let p_value = self.evaluate_quadratic(Step::P);

        for i in 0..n {
            self.ag_h[i] = -self.g_h[i];
            self.ag[i] = self.d[i] * self.ag_h[i];
        }
        let ag_h_norm = norm(&self.ag_h);
        let ag_value = if ag_h_norm > 0.0 {
            let to_tr = delta / ag_h_norm;
            let to_bound = step_size_to_bound(x, &self.ag, lb, ub, None);
            let ag_stride = if to_bound < to_tr {
                theta * to_bound
            } else {
                to_tr
            };
            let (a, b, _) = self.build_quadratic_1d(Step::Ag, false);
            let (stride, value) = minimize_quadratic_1d(a, b, 0.0, ag_stride, 0.0);
            for i in 0..n {
                self.ag_h[i] *= stride;
                self.ag[i] *= stride;
            }
            value
        } else {
            // ĝ = 0: the gradient step is the null step (SciPy would produce NaN here).
            self.ag_h.fill(0.0);
            self.ag.fill(0.0);
            0.0
        };

        if p_value < r_value && p_value < ag_value {
            (Step::P, -p_value)
        } else if r_value < p_value && r_value < ag_value {
            (Step::R, -r_value)
        } else {
            (Step::Ag, -ag_value)
        }
    }

    fn step(&self, which: Step) -> &[f64] {
        match which {
            Step::P => &self.p,
            Step::R => &self.r,
            Step::Ag => &self.ag,
        }
    }
}

/// Which candidate of `select_step` was taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Step {
    P,
    R,
    Ag,
}

/// `v` and `dv` of Coleman–Li scaling; returns `‖v ⊙ g‖_∞`.
fn cl_scaling_vector(
    x: &[f64],
    g: &[f64],
    lb: &[f64],
    ub: &[f64],
    v: &mut [f64],
    dv: &mut [f64],
) -> f64 {
    let mut g_norm = 0.0f64;
    for i in 0..x.len() {
        v[i] = 1.0;
        dv[i] = 0.0;
        if g[i] < 0.0 && ub[i].is_finite() {
            v[i] = ub[i] - x[i];
            dv[i] = -1.0;
        }
        if g[i] > 0.0 && lb[i].is_finite() {
            v[i] = x[i] - lb[i];
            dv[i] = 1.0;
        }
        let gv = abs(g[i] * v[i]);
        // np.linalg.norm(ord=inf) propagates NaN.
        if gv > g_norm || gv.is_nan() {
            g_norm = gv;
        }
    }
    g_norm
}

/// `g = Jᵀ f` for a finite `f`; returns whether `J` and `g` are finite.
///
/// The `n` column products are formed in one pass over the rows, up to
/// [`MAX_REFLECT_CHUNK`] at a time, each as two interleaved partial sums (even and odd rows)
/// added at the end: independent chains that the processor overlaps.
fn compute_grad(jac: &DMatrix<f64>, f: &[f64], g: &mut [f64]) -> bool {
    let m = f.len();
    let js = jac.as_slice();
    if m == 0 {
        // No residuals: the gradient of ½‖f‖² is zero (and `chunks(0)` would panic).
        g.fill(0.0);
        return true;
    }
    for (cols, gs) in js
        .chunks(MAX_REFLECT_CHUNK * m)
        .zip(g.chunks_mut(MAX_REFLECT_CHUNK))
    {
        match gs.len() {
            1 => column_dots::<1>(cols, f, gs),
            2 => column_dots::<2>(cols, f, gs),
            3 => column_dots::<3>(cols, f, gs),
            4 => column_dots::<4>(cols, f, gs),
            5 => column_dots::<5>(cols, f, gs),
            6 => column_dots::<6>(cols, f, gs),
            7 => column_dots::<7>(cols, f, gs),
            _ => column_dots::<MAX_REFLECT_CHUNK>(cols, f, gs),
        }
    }
    // `f` is finite (the solver keeps only finite residuals), so a NaN or infinite entry of
    // `J` makes its column's product NaN or infinite (`±∞ · 0` is NaN, and no finite sum
    // cancels an infinity): checking `g` checks `J`.
    debug_assert!(all_finite(f));
    all_finite(g)
}

/// `out_c = colsᵀ_c f` for the `C` column-major columns of `cols`, each of length `f.len()`.
#[inline(always)]
fn column_dots<const C: usize>(cols: &[f64], f: &[f64], out: &mut [f64]) {
    let m = f.len();
    let cols: [&[f64]; C] = core::array::from_fn(|c| &cols[c * m..(c + 1) * m]);
    // Two lanes per sum (rows of even and of odd index), added at the end, then the last row
    // if `m` is odd.
    let mut acc = [[-0.0f64; 2]; C];
    let pairs = m / 2;
    for (p, fi) in f[..2 * pairs].chunks_exact(2).enumerate() {
        for c in 0..C {
            let cc = &cols[c][2 * p..2 * p + 2];
            acc[c][0] += cc[0] * fi[0];
            acc[c][1] += cc[1] * fi[1];
        }
    }
    for c in 0..C {
        out[c] = acc[c][0] + acc[c][1];
        if m % 2 == 1 {
            out[c] += cols[c][m - 1] * f[m - 1];
        }
    }
}

fn eval_jacobian<R: Residuals>(
    problem: &mut R,
    x: &[f64],
    jac: &mut DMatrix<f64>,
) -> Result<(), TrfError> {
    let (m, n) = (jac.nrows(), jac.ncols());
    // Through the slice: nalgebra's `fill` walks a strided element iterator (several
    // instructions per entry), the slice's is a `memset`.
    jac.as_mut_slice().fill(0.0);
    problem.jacobian(x, jac);
    if jac.nrows() != m || jac.ncols() != n {
        return Err(TrfError::JacobianShape {
            rows: jac.nrows(),
            cols: jac.ncols(),
            expected_rows: m,
            expected_cols: n,
        });
    }
    Ok(())
}

fn validate(x0: &[f64], lb: &[f64], ub: &[f64], options: &TrfOptions) -> Result<(), TrfError> {
    let n = x0.len();
    if n == 0 || lb.len() != n || ub.len() != n {
        return Err(TrfError::DimensionMismatch {
            x0: n,
            lb: lb.len(),
            ub: ub.len(),
        });
    }
    for (index, (&l, &u)) in lb.iter().zip(ub).enumerate() {
        // `!(l < u)` is also true for NaN.
        if l.is_nan() || u.is_nan() || l >= u {
            return Err(TrfError::InfeasibleBounds {
                index,
                lb: l,
                ub: u,
            });
        }
    }
    if let Some(index) = x0.iter().position(|x| !x.is_finite()) {
        return Err(TrfError::NonFiniteX0 { index });
    }
    let tols = [options.ftol, options.xtol, options.gtol];
    if tols.iter().any(|t| t.is_nan() || *t < 0.0) {
        return Err(TrfError::InvalidOptions(
            "tolerances must be non-negative numbers",
        ));
    }
    if tols.iter().all(|t| *t < EPS) {
        return Err(TrfError::InvalidOptions(
            "at least one of ftol, xtol, gtol must be above machine epsilon",
        ));
    }
    if options.max_nfev == Some(0) {
        return Err(TrfError::InvalidOptions("max_nfev must be positive"));
    }
    Ok(())
}

/// Solve `min ½‖r(x)‖²` subject to `lb ≤ x ≤ ub`.
///
/// `lb` and `ub` may hold `±∞`. `x0` is clipped into the box and moved strictly inside it
/// (SciPy itself rejects a start outside the box; clipping first then follows it exactly).
/// See the [module documentation](self) for the algorithm and stopping rules.
pub fn least_squares_trf<R: Residuals>(
    problem: &mut R,
    x0: &[f64],
    lb: &[f64],
    ub: &[f64],
    options: &TrfOptions,
) -> Result<TrfResult, TrfError> {
    validate(x0, lb, ub, options)?;
    let n = x0.len();
    let m = problem.len();
    let (ftol, xtol, gtol) = (options.ftol, options.xtol, options.gtol);
    let max_nfev = options.max_nfev.unwrap_or(100 * n);

    let mut x: Vec<f64> = x0
        .iter()
        .zip(lb.iter().zip(ub))
        .map(|(&xi, (&l, &u))| xi.max(l).min(u))
        .collect();
    make_strictly_feasible(&mut x, lb, ub, 1e-10);

    let mut f = vec![0.0; m];
    problem.residuals(&x, &mut f);
    let mut nfev = 1;
    if !all_finite(&f) {
        return Err(TrfError::NonFiniteStart);
    }
    let mut jac = DMatrix::<f64>::zeros(m, n);
    eval_jacobian(problem, &x, &mut jac)?;
    let mut njev = 1;
    let mut cost = 0.5 * dot(&f, &f);

    let mut g = vec![0.0; n];
    let mut v = vec![0.0; n];
    let mut dv = vec![0.0; n];
    let mut x_new = vec![0.0; n];
    let mut f_new = vec![0.0; m];
    let mut w = Work::new(m, n);

    let mut status: Option<TrfStatus> = None;
    let mut g_norm;

    if !compute_grad(&jac, &f, &mut g) {
        g_norm = cl_scaling_vector(&x, &g, lb, ub, &mut v, &mut dv);
        status = Some(TrfStatus::NumericalFailure);
    } else {
        cl_scaling_vector(&x, &g, lb, ub, &mut v, &mut dv);
        let mut delta = sqrt(x.iter().zip(&v).map(|(&xi, &vi)| xi * xi / vi).sum::<f64>());
        if delta == 0.0 || !delta.is_finite() {
            delta = 1.0;
        }
        let mut alpha = 0.0;

        loop {
            g_norm = cl_scaling_vector(&x, &g, lb, ub, &mut v, &mut dv);
            if g_norm < gtol {
                status = Some(TrfStatus::Gtol);
            }
            if status.is_some() || nfev >= max_nfev {
                break;
            }

            for i in 0..n {
                w.d[i] = sqrt(v[i]);
                w.diag_h[i] = g[i] * dv[i];
                w.g_h[i] = w.d[i] * g[i];
            }
            w.factorize(&jac, &f);

            let theta = (1.0 - g_norm).max(0.995);
            let mut actual_reduction = -1.0;
            let mut cost_new = cost;
            while actual_reduction <= 0.0 && nfev < max_nfev {
                let Some(a) = w.solve_lsq_trust_region(delta, alpha) else {
                    status = Some(TrfStatus::NumericalFailure);
                    break;
                };
                alpha = a;
                if !all_finite(&w.p_h) {
                    status = Some(TrfStatus::NumericalFailure);
                    break;
                }
                for i in 0..n {
                    w.p[i] = w.d[i] * w.p_h[i];
                }
                let (which, predicted_reduction) = w.select_step(&x, lb, ub, delta, theta);
                let step = w.step(which);
                if !all_finite(step) {
                    status = Some(TrfStatus::NumericalFailure);
                    break;
                }
                for i in 0..n {
                    x_new[i] = x[i] + step[i];
                }
                make_strictly_feasible(&mut x_new, lb, ub, 0.0);
                problem.residuals(&x_new, &mut f_new);
                nfev += 1;

                let step_h_norm = norm(w.step_h(which));
                if !all_finite(&f_new) {
                    delta = 0.25 * step_h_norm;
                    continue;
                }

                cost_new = 0.5 * dot(&f_new, &f_new);
                actual_reduction = cost - cost_new;
                let (delta_new, ratio) = update_tr_radius(
                    delta,
                    actual_reduction,
                    predicted_reduction,
                    step_h_norm,
                    step_h_norm > 0.95 * delta,
                );
                let step_norm = norm(w.step(which));
                status = check_termination(
                    actual_reduction,
                    cost,
                    step_norm,
                    norm(&x),
                    ratio,
                    ftol,
                    xtol,
                );
                if status.is_some() {
                    break;
                }
                alpha *= delta / delta_new;
                delta = delta_new;
            }
            if status == Some(TrfStatus::NumericalFailure) {
                break;
            }

            if actual_reduction > 0.0 {
                core::mem::swap(&mut x, &mut x_new);
                core::mem::swap(&mut f, &mut f_new);
                cost = cost_new;
                eval_jacobian(problem, &x, &mut jac)?;
                njev += 1;
                if !compute_grad(&jac, &f, &mut g) {
                    g_norm = cl_scaling_vector(&x, &g, lb, ub, &mut v, &mut dv);
                    status = Some(TrfStatus::NumericalFailure);
                    break;
                }
            }
        }
    }

    let status = status.unwrap_or(TrfStatus::MaxEvaluations);
    let active_mask = x
        .iter()
        .zip(lb.iter().zip(ub))
        .map(|(&xi, (&l, &u))| active_constraint(xi, l, u, xtol))
        .collect();
    Ok(TrfResult {
        x,
        cost,
        fun: f,
        grad: g,
        optimality: g_norm,
        nfev,
        njev,
        status,
        active_mask,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng, rngs::SmallRng};

    /// A `Work` whose QR triangle is the given column-major upper-triangular `r` (n × n) with
    /// `Qᵀ[r; 0]` starting `qf`.
    fn work_with_triangle(m: usize, n: usize, r: &[f64], qf: &[f64]) -> Work {
        let mut w = Work::new(m, n);
        let rows = m + n;
        for j in 0..n {
            for i in 0..=j {
                w.aug[j * rows + i] = r[j * n + i];
            }
        }
        w.qf[..n].copy_from_slice(qf);
        w
    }

    fn random_triangle(rng: &mut SmallRng, n: usize, scale: f64) -> Vec<f64> {
        let mut r = vec![0.0; n * n];
        for j in 0..n {
            for i in 0..=j {
                r[j * n + i] = scale * rng.random_range(-1.0..1.0);
            }
            // Column scales over six decades, as power-law Jacobians have.
            let s = 10f64.powf(rng.random_range(-3.0..3.0));
            for i in 0..=j {
                r[j * n + i] *= s;
            }
            r[j * n + j] += scale * s * rng.random_range(0.5..1.0).copysign(r[j * n + j]);
        }
        r
    }

    /// The quadratic model through the QR triangle (`½‖R s‖² + ĝᵀs`, and the 1-D coefficients)
    /// equals SciPy's formula on `Ĵ = J D` and `diag_h` (`½ sᵀ(ĴᵀĴ + diag_h)s + ĝᵀs`), to
    /// rounding, for random Jacobians with column scales over six decades, `m` below, at and
    /// above `n`, and some `diag_h` entries zero (variables away from their bounds).
    #[test]
    fn quadratic_model_through_the_triangle_equals_scipys_formula_on_j_hat() {
        let mut rng = SmallRng::seed_from_u64(11);
        for (m, n) in [(30, 5), (3, 5), (5, 5), (12, 3), (40, 8), (1, 1)] {
            for _ in 0..20 {
                let col_scale: Vec<f64> = (0..n)
                    .map(|_| 10f64.powf(rng.random_range(-3.0..3.0)))
                    .collect();
                let jac = DMatrix::from_fn(m, n, |_, j| col_scale[j] * rng.random_range(-1.0..1.0));
                let f: Vec<f64> = (0..m).map(|_| rng.random_range(-1.0..1.0)).collect();
                let mut w = Work::new(m, n);
                for j in 0..n {
                    w.d[j] = rng.random_range(0.1..2.0);
                    w.diag_h[j] = if rng.random_bool(0.3) {
                        0.0
                    } else {
                        rng.random_range(0.0..3.0)
                    };
                    w.g_h[j] = rng.random_range(-1.0..1.0);
                }
                w.factorize(&jac, &f);
                let s: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
                let s0: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
                // SciPy's forms, straight from Ĵ.
                let (d, diag_h, g_h) = (w.d.clone(), w.diag_h.clone(), w.g_h.clone());
                let jh_times = |v: &[f64]| -> Vec<f64> {
                    (0..m)
                        .map(|i| (0..n).map(|j| jac[(i, j)] * d[j] * v[j]).sum())
                        .collect()
                };
                let (js, js0) = (jh_times(&s), jh_times(&s0));
                let sds =
                    |a: &[f64], b: &[f64]| -> f64 { (0..n).map(|j| a[j] * diag_h[j] * b[j]).sum() };
                let q = 0.5 * (dot(&js, &js) + sds(&s, &s)) + dot(&s, &g_h);
                let a = 0.5 * (dot(&js, &js) + sds(&s, &s));
                let b = dot(&g_h, &s) + dot(&js0, &js) + sds(&s0, &s);
                let c = 0.5 * (dot(&js0, &js0) + sds(&s0, &s0)) + dot(&g_h, &s0);
                // Ours.
                w.r_h.copy_from_slice(&s);
                w.p_h.copy_from_slice(&s0);
                let q_ours = w.evaluate_quadratic(Step::R);
                let (a_ours, b_ours, c_ours) = w.build_quadratic_1d(Step::R, true);
                let (a1, b1, c1) = w.build_quadratic_1d(Step::R, false);
                // The scale of the terms, for a relative tolerance that survives cancellation.
                let size = dot(&js, &js) + dot(&js0, &js0) + sds(&s, &s) + sds(&s0, &s0) + 1.0;
                for (what, ours, want) in [
                    ("value", q_ours, q),
                    ("a", a_ours, a),
                    ("b", b_ours, b),
                    ("c", c_ours, c),
                    ("a without s0", a1, a),
                    ("b without s0", b1, dot(&g_h, &s)),
                    ("c without s0", c1, 0.0),
                ] {
                    assert!(
                        (ours - want).abs() <= 1e-12 * size,
                        "m {m} n {n} {what}: {ours:e} against {want:e}"
                    );
                }
            }
        }
    }

    /// `w = U Σ` has orthogonal columns to the Jacobi tolerance (a few ulps of slack).
    fn assert_columns_orthogonal(w: &[f64], n: usize, what: &str) {
        for i in 0..n {
            for j in i + 1..n {
                let (ci, cj) = (&w[i * n..(i + 1) * n], &w[j * n..(j + 1) * n]);
                let g = dot(ci, cj).abs();
                let bound = 4.0 * EPS * n as f64 * norm(ci) * norm(cj);
                assert!(
                    g <= bound,
                    "{what}: columns {i}, {j}: |γ| {g:e} > {bound:e}"
                );
            }
        }
    }

    /// The preconditioned SVD reconstructs the triangle (`R = U Σ Vᵀ`, `V` orthogonal) with
    /// orthogonal columns of `U Σ`, for sizes 1–13 (the monomorphised ones and the general
    /// one), at ordinary scales, at scales where `d² + 4γ²` overflows or underflows (the ζ
    /// form of the rotation and the square-root orthogonality test), and on strongly graded
    /// triangles whose small rotation tangents hide columns far from orthogonal.
    #[test]
    fn preconditioned_svd_reconstructs_the_triangle() {
        let mut rng = SmallRng::seed_from_u64(7);
        let graded = [6e-10, 0.0, 0.0, -1.47e-19, 1.3333, 0.0, 6.2e-27, 8e7, 6e7];
        let tiny: Vec<f64> = [1.0, 0.0, 0.0, 1.0, 1e-4, 0.0, 0.3, -1.0, 2.0]
            .iter()
            .map(|v| v * 1e-81)
            .collect();
        for fixed in [&graded[..], &tiny[..]] {
            let mut w = work_with_triangle(6, 3, fixed, &[1.0; 3]);
            assert!(w.singular_value_decomposition());
            assert_columns_orthogonal(&w.w, 3, "fixed case");
        }
        // The graded case's smallest singular value, 6e-10 (to 1e-6 relative).
        let mut w = work_with_triangle(6, 3, &graded, &[1.0; 3]);
        assert!(w.singular_value_decomposition());
        let s_min = w.s.iter().copied().fold(f64::INFINITY, f64::min);
        assert!((s_min / 6e-10 - 1.0).abs() < 1e-6, "σ_min {s_min:e}");
        for n in 1..=13 {
            for scale in [1.0, 1e-3, 1e140, 1e-150] {
                let r = random_triangle(&mut rng, n, scale);
                let mut w = work_with_triangle(2 * n, n, &r, &vec![1.0; n]);
                assert!(w.singular_value_decomposition(), "n {n} scale {scale}");
                assert_columns_orthogonal(&w.w, n, &format!("n {n} scale {scale}"));
                let norm_r = r.iter().map(|v| v * v).sum::<f64>().sqrt();
                for i in 0..n {
                    for j in 0..n {
                        let rec: f64 = (0..n).map(|k| w.w[k * n + i] * w.vm[k * n + j]).sum();
                        assert!(
                            (rec - r[j * n + i]).abs() <= 1e-13 * norm_r,
                            "n {n} scale {scale}: ({i}, {j}) {rec} vs {}",
                            r[j * n + i]
                        );
                        let vtv: f64 = (0..n).map(|k| w.vm[i * n + k] * w.vm[j * n + k]).sum();
                        let expected = if i == j { 1.0 } else { 0.0 };
                        assert!(
                            (vtv - expected).abs() < 1e-13,
                            "n {n}: VᵀV ({i}, {j}) {vtv}"
                        );
                    }
                }
            }
        }
    }

    /// Where the condition bound proves full rank, the Gauss–Newton step by back
    /// substitution is the SVD's `−V Σ⁻¹ Uᵀ qf`; a singular triangle is left to the SVD.
    #[test]
    fn back_substituted_gauss_newton_step_equals_the_svd_step() {
        let mut rng = SmallRng::seed_from_u64(11);
        let mut proven = 0;
        for n in 1..=8 {
            for _ in 0..20 {
                let r = random_triangle(&mut rng, n, 1.0);
                let qf: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
                let mut w = work_with_triangle(3 * n, n, &r, &qf);
                if !w.gauss_newton_by_back_substitution() {
                    continue;
                }
                proven += 1;
                let by_back_substitution = w.p_h.clone();
                assert!(w.singular_value_decomposition());
                for k in 0..n {
                    w.tmp_n[k] = w.uf[k] / w.s[k];
                }
                w.v_times_tmp_neg();
                let scale = norm(&w.p_h);
                for (a, b) in by_back_substitution.iter().zip(&w.p_h) {
                    assert!((a - b).abs() <= 1e-9 * scale, "n {n}: {a} vs {b}");
                }
            }
            // Singular, and nearly so (σ_min/σ_max ≈ 1e-20 < ε m: rank deficient for SciPy).
            for last in [0.0, 1e-20] {
                if n == 1 && last != 0.0 {
                    continue; // a 1 × 1 triangle is never ill-conditioned
                }
                let mut singular = random_triangle(&mut rng, n, 1.0);
                for i in 0..n {
                    singular[(n - 1) * n + i] *= 1e-3;
                }
                singular[(n - 1) * n + n - 1] = last;
                let mut w = work_with_triangle(3 * n, n, &singular, &vec![1.0; n]);
                assert!(!w.gauss_newton_by_back_substitution(), "n {n}, last {last}");
            }
        }
        // Column scales over six decades keep κ far below 1/(ε m): the bound proves nearly all.
        assert!(proven >= 144, "{proven} of 160 triangles proven full rank");
    }

    #[test]
    fn next_after_steps_one_ulp() {
        assert_eq!(next_after(1.0, 2.0), 1.0 + EPS);
        assert_eq!(next_after(1.0, 0.0), 1.0 - EPS / 2.0);
        assert_eq!(next_after(-1.0, 0.0), -1.0 + EPS / 2.0);
        assert_eq!(next_after(0.0, -1.0), -f64::from_bits(1));
        assert_eq!(next_after(f64::NEG_INFINITY, 0.0), -f64::MAX);
    }

    #[test]
    fn jacobi_svd_reconstructs() {
        let n = 3;
        let a = [2.0, -1.0, 0.5, 1.0, 3.0, 0.0, 0.25, 0.0, 1.0];
        let mut w = a;
        let mut vm = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let mut scratch = [0.0; 3];
        assert!(jacobi_svd(&mut w, &mut vm, &mut scratch, n));
        // a = (U Σ) Vᵀ
        for i in 0..n {
            for j in 0..n {
                let rec: f64 = (0..n).map(|k| w[k * n + i] * vm[k * n + j]).sum();
                assert!((rec - a[j * n + i]).abs() < 1e-14);
            }
        }
    }

    #[test]
    fn quadratic_1d_picks_interior_minimum() {
        let (t, y) = minimize_quadratic_1d(1.0, -2.0, 0.0, 5.0, 0.0);
        assert_eq!((t, y), (1.0, -1.0));
        let (t, _) = minimize_quadratic_1d(1.0, -2.0, 2.0, 5.0, 0.0);
        assert_eq!(t, 2.0);
    }
}
