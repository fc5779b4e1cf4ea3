//! The gait problem: `P* = argmin_P Σ_k w_k C_k(P; θ_k)` inside box bounds (the
//! gait-parameter EKF's target, paper §3.3).
//!
//! Every model of Eq. 1 is monotone in each gait parameter, so the objective is a sum of
//! monotone curves pulling in different directions, often very flat near its minimum (moving
//! `P` by 2 % of its range changes it by ~1e-4). A local solver from an arbitrary start can
//! stop in a shallow corner, so [`solve_gait`] first evaluates a coarse grid over the box
//! (default 16 × 23 for two parameters) and then refines the best grid point with the bounded
//! trust-region-reflective solver of [`crate::trf`], posing the objective as least squares with
//! residuals `r_k = √(2 w_k C_k(P))` (so `½ Σ r_k² = J`; a stationary point of the residual
//! problem is a stationary point of `J`).
//!
//! Where a model predicts `C ≤ 0` or a non-finite value (it is extrapolating outside what it
//! has seen; a torque mean is positive), the grid skips the point and the refinement sees `C`
//! clamped to [`C_FLOOR`].
//!
//! ```
//! use terrastride_core::gait_opt::{solve_gait, ObjectiveTerm, GaitSolveOptions};
//! use terrastride_core::model::{ModelForm, PowerLawModel};
//! let m = PowerLawModel::new(ModelForm::Direct, 2);
//! // Sinkage-like (falls with L_H) plus resistance-like (rises with L_H and S_L).
//! let sink = [8.0, -0.6, 0.0005, 1.2, 0.3];
//! let res = [0.02, 1.3, 0.001, 1.1, 0.5];
//! let terms = [
//!     ObjectiveTerm { model: m, theta: &sink, weight: 3.0 },
//!     ObjectiveTerm { model: m, theta: &res, weight: 1.0 },
//! ];
//! let opt = solve_gait(&terms, &[20.0, 20.0], &[50.0, 240.0], &GaitSolveOptions::default()).unwrap();
//! assert!(opt.p_mm[0] > 20.0 && opt.p_mm[0] < 50.0); // an interior leg height
//! ```

#[allow(unused_imports)] // needed without `std`, where float methods come from libm
use crate::math::Float;
use crate::model::PowerLawModel;
use crate::trf::{Residuals, TrfError, TrfOptions, least_squares_trf};
use alloc::vec;
use alloc::vec::Vec;
use nalgebra::DMatrix;

/// Where a model's prediction is not positive, the refinement sees this value instead.
pub const C_FLOOR: f64 = 1e-9;

/// One weighted model in the objective.
#[derive(Clone, Copy, Debug)]
pub struct ObjectiveTerm<'a> {
    /// The model's form and size.
    pub model: PowerLawModel,
    /// Its parameters θ.
    pub theta: &'a [f64],
    /// Weight `w_k ≥ 0`.
    pub weight: f64,
}

/// Options for [`solve_gait`].
#[derive(Clone, Debug)]
pub struct GaitSolveOptions {
    /// Grid points per gait parameter (the last value repeats for further parameters).
    pub grid: Vec<usize>,
    /// Options of the local refinement.
    pub trf: TrfOptions,
}

impl Default for GaitSolveOptions {
    fn default() -> Self {
        Self {
            grid: vec![16, 23],
            trf: TrfOptions::default(),
        }
    }
}

/// The most grid points [`solve_gait`] evaluates; a larger grid is refused
/// ([`GaitSolveError::GridTooLarge`]) rather than run for hours.
pub const MAX_GAIT_GRID_POINTS: usize = 100_000;

impl GaitSolveOptions {
    /// The default grid (16 × 23) for one or two gait parameters; for more, the same number
    /// of points per parameter, `⌊368^(1/n)⌋` but at least 3, so the grid stays near the
    /// two-parameter one's 368 points instead of growing as 23ⁿ.
    pub fn for_params(n: usize) -> Self {
        let mut o = Self::default();
        if n > 2 {
            let per = (368f64.powf(1.0 / n as f64).floor() as usize).max(3);
            o.grid = vec![per; n];
        }
        o
    }
}

/// A solution of the gait problem.
#[derive(Clone, Debug, PartialEq)]
pub struct GaitOptimum {
    /// The optimal gait parameters, mm, inside the bounds.
    pub p_mm: Vec<f64>,
    /// The objective there.
    pub objective: f64,
    /// Objective evaluations used (grid plus refinement).
    pub nfev: usize,
}

/// Why the gait problem could not be solved.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GaitSolveError {
    /// No terms, or terms of different sizes, or bounds of the wrong length.
    #[error("ill-posed gait problem: {reason}")]
    IllPosed {
        /// What is wrong.
        reason: &'static str,
    },
    /// No grid point gave a finite, positive prediction for every term.
    #[error("no gait in the bounds has a valid model prediction")]
    NoValidPoint,
    /// The grid asked for has more points than [`MAX_GAIT_GRID_POINTS`].
    #[error(
        "a grid of {sizes:?} points per gait parameter has more than the {limit} points the \
         search evaluates; use fewer points or fewer gait parameters"
    )]
    GridTooLarge {
        /// Points per parameter.
        sizes: Vec<usize>,
        /// The most points evaluated.
        limit: usize,
    },
    /// The refinement rejected the problem.
    #[error(transparent)]
    Trf(#[from] TrfError),
}

/// The objective `J(P) = Σ w_k C_k(P)`; NaN where any weighted term is invalid.
pub fn objective(terms: &[ObjectiveTerm<'_>], p_mm: &[f64]) -> f64 {
    let mut j = 0.0;
    for t in terms {
        if t.weight == 0.0 {
            continue;
        }
        let c = t.model.value(t.theta, p_mm);
        if !(c.is_finite() && c > 0.0) {
            return f64::NAN;
        }
        j += t.weight * c;
    }
    j
}

fn check(terms: &[ObjectiveTerm<'_>], lb: &[f64], ub: &[f64]) -> Result<usize, GaitSolveError> {
    let n = lb.len();
    if terms.is_empty() {
        return Err(GaitSolveError::IllPosed {
            reason: "no objective terms",
        });
    }
    if ub.len() != n || n == 0 {
        return Err(GaitSolveError::IllPosed {
            reason: "bounds have different lengths",
        });
    }
    if terms
        .iter()
        .any(|t| t.model.n_gait != n || t.theta.len() != t.model.n_params())
    {
        return Err(GaitSolveError::IllPosed {
            reason: "a term's size differs from the bounds'",
        });
    }
    if terms
        .iter()
        .any(|t| !(t.weight.is_finite() && t.weight >= 0.0))
    {
        return Err(GaitSolveError::IllPosed {
            reason: "weights must be finite and non-negative",
        });
    }
    Ok(n)
}

/// Grid search over the box, then bounded local refinement from the best grid point.
pub fn solve_gait(
    terms: &[ObjectiveTerm<'_>],
    lb: &[f64],
    ub: &[f64],
    options: &GaitSolveOptions,
) -> Result<GaitOptimum, GaitSolveError> {
    let n = check(terms, lb, ub)?;
    let sizes: Vec<usize> = (0..n)
        .map(|i| {
            options
                .grid
                .get(i)
                .or(options.grid.last())
                .copied()
                .unwrap_or(16)
                .max(2)
        })
        .collect();
    let total = sizes
        .iter()
        .try_fold(1usize, |t, &k| t.checked_mul(k))
        .filter(|&t| t <= MAX_GAIT_GRID_POINTS)
        .ok_or(GaitSolveError::GridTooLarge {
            sizes: sizes.clone(),
            limit: MAX_GAIT_GRID_POINTS,
        })?;
    let mut index = vec![0usize; n];
    let mut p = vec![0.0; n];
    let mut best: Option<(f64, Vec<f64>)> = None;
    for _ in 0..total {
        for i in 0..n {
            p[i] = lb[i] + (ub[i] - lb[i]) * index[i] as f64 / (sizes[i] - 1) as f64;
        }
        let j = objective(terms, &p);
        if j.is_finite() && best.as_ref().is_none_or(|(bj, _)| j < *bj) {
            best = Some((j, p.clone()));
        }
        // Mixed-radix increment.
        for i in 0..n {
            index[i] += 1;
            if index[i] < sizes[i] {
                break;
            }
            index[i] = 0;
        }
    }
    let (grid_j, grid_p) = best.ok_or(GaitSolveError::NoValidPoint)?;
    let mut refined = solve_gait_local(terms, &grid_p, lb, ub, &options.trf)?;
    refined.nfev += total;
    if refined.objective.is_finite() && refined.objective <= grid_j {
        Ok(refined)
    } else {
        Ok(GaitOptimum {
            p_mm: grid_p,
            objective: grid_j,
            nfev: refined.nfev,
        })
    }
}

/// Bounded local minimisation of `J` from `x0` by trust-region reflective least squares.
pub fn solve_gait_local(
    terms: &[ObjectiveTerm<'_>],
    x0: &[f64],
    lb: &[f64],
    ub: &[f64],
    options: &TrfOptions,
) -> Result<GaitOptimum, GaitSolveError> {
    check(terms, lb, ub)?;
    let mut problem = GaitResiduals {
        terms,
        grad: vec![0.0; lb.len()],
    };
    let sol = least_squares_trf(&mut problem, x0, lb, ub, options)?;
    let j = objective(terms, &sol.x);
    Ok(GaitOptimum {
        objective: j,
        p_mm: sol.x,
        nfev: sol.nfev,
    })
}

struct GaitResiduals<'a, 'b> {
    terms: &'a [ObjectiveTerm<'b>],
    grad: Vec<f64>,
}

impl GaitResiduals<'_, '_> {
    fn term_value(t: &ObjectiveTerm<'_>, p: &[f64]) -> f64 {
        let c = t.model.value(t.theta, p);
        if c.is_finite() && c > C_FLOOR {
            c
        } else {
            C_FLOOR
        }
    }
}

impl Residuals for GaitResiduals<'_, '_> {
    fn len(&self) -> usize {
        self.terms.len()
    }

    fn residuals(&mut self, x: &[f64], r: &mut [f64]) {
        for (k, t) in self.terms.iter().enumerate() {
            r[k] = (2.0 * t.weight * Self::term_value(t, x)).sqrt();
        }
    }

    fn jacobian(&mut self, x: &[f64], jac: &mut DMatrix<f64>) {
        for (k, t) in self.terms.iter().enumerate() {
            let c = t.model.value(t.theta, x);
            let r = (2.0 * t.weight * Self::term_value(t, x)).sqrt();
            if !(c.is_finite() && c > C_FLOOR) || r == 0.0 {
                for i in 0..x.len() {
                    jac[(k, i)] = 0.0;
                }
                continue;
            }
            t.model.jacobian_p_analytic(t.theta, x, &mut self.grad);
            // d√(2wC)/dP = w ∂C/∂P / r
            for i in 0..x.len() {
                let d = t.weight * self.grad[i] / r;
                jac[(k, i)] = if d.is_finite() { d } else { 0.0 };
            }
        }
    }
}
