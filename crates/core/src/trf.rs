//! Bounded nonlinear least squares by the trust-region-reflective method.
//!
//! (Being written: see the API below, which callers may rely on.)

use alloc::vec::Vec;
use nalgebra::DMatrix;

/// A least-squares problem `min ½‖r(x)‖²` with `m` residuals.
pub trait Residuals {
    /// Number of residuals.
    fn len(&self) -> usize;
    /// Evaluate the residuals at `x` into `r` (length [`Residuals::len`]).
    fn residuals(&mut self, x: &[f64], r: &mut [f64]);
    /// Evaluate the Jacobian `∂r_i/∂x_j` at `x` into `jac` (`len × x.len()`).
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
        Self { ftol: 1e-8, xtol: 1e-8, gtol: 1e-8, max_nfev: None }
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
    /// The residuals at the starting point are not finite.
    #[error("residuals are not finite at the starting point")]
    NonFiniteStart,
}

/// Solve `min ½‖r(x)‖²` subject to `lb ≤ x ≤ ub`.
pub fn least_squares_trf<R: Residuals>(
    problem: &mut R,
    x0: &[f64],
    lb: &[f64],
    ub: &[f64],
    options: &TrfOptions,
) -> Result<TrfResult, TrfError> {
    let _ = (problem, x0, lb, ub, options);
    unimplemented!("being written")
}
