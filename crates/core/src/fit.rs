//! Fitting the terrain models to data (the update of the Dual EKF's model-parameter EKFs).
//!
//! Three pieces:
//! - [`FitProblem`]: the weighted, optionally regularised least-squares problem
//!   `r_j = (z_j − C(P_j; θ)) / σ_j` for the data, stacked with `L⁻¹ (θ − θ_prior)` where
//!   `L Lᵀ = P_θ` (a MAP, i.e. iterated-EKF, update over a window of observations). Solved by
//!   [`crate::trf::least_squares_trf`] with the analytic Jacobian of [`crate::model`].
//! - [`variable_projection_start`]: for fixed exponents `(a_12, …, a_n2)` the model is linear in
//!   `(a_11, …, a_n1, a_0)` (the inverse form after regressing `1/z`), so a grid of exponents
//!   (default 25 per exponent over `[−3, 3]`) each solved by bounded weighted linear least
//!   squares gives a global view of the cost and a start in the right basin. This is what keeps
//!   the fit out of the trap in which a coefficient sits at its 0 bound where the exponent's
//!   gradient vanishes (fix 1 in the [`crate::dual_ekf`] module docs).
//! - [`fit_multistart`]: the TRF from the variable-projection start and from a caller's start,
//!   keeping the lower cost.
//!
//! ```
//! use terrastride_core::fit::{fit_multistart, FitData};
//! use terrastride_core::model::{ModelForm, PowerLawModel};
//! let model = PowerLawModel::new(ModelForm::Direct, 2);
//! let truth = [0.02, 1.3, 0.001, 1.1, 0.5];
//! let mut p = Vec::new();
//! let mut z = Vec::new();
//! for i in 0..6 {
//!     for j in 0..5 {
//!         let pt = [20.0 + 6.0 * i as f64, 20.0 + 50.0 * j as f64];
//!         z.push(model.value(&truth, &pt));
//!         p.extend_from_slice(&pt);
//!     }
//! }
//! let data = FitData { n_gait: 2, p_mm: &p, z: &z, sigma: None };
//! let fit = fit_multistart(model, &data, None, &model.generic_start(), 25, &Default::default()).unwrap();
//! assert!(fit.cost < 1e-12);
//! ```

#[allow(unused_imports)] // needed without `std`, where float methods come from libm
use crate::math::Float;
use crate::model::{COEFFICIENT_BOUNDS, EXPONENT_BOUNDS, ModelForm, OFFSET_BOUNDS, PowerLawModel};
use crate::trf::{Residuals, TrfError, TrfOptions, TrfResult, least_squares_trf};
use alloc::vec;
use alloc::vec::Vec;
use nalgebra::DMatrix;

/// The largest number of gait parameters the variable-projection start supports.
pub const MAX_GAIT_PARAMS: usize = 6;

/// Observations: `m` rows of gait parameters (row-major, `m × n_gait`, mm) and measurements.
#[derive(Clone, Copy, Debug)]
pub struct FitData<'a> {
    /// Number of gait parameters per row.
    pub n_gait: usize,
    /// Gait parameters, row-major.
    pub p_mm: &'a [f64],
    /// Measured characteristic per row.
    pub z: &'a [f64],
    /// Standard deviation per row (`None`: all 1, i.e. unweighted, as SciPy's default).
    pub sigma: Option<&'a [f64]>,
}

impl FitData<'_> {
    /// Number of observations.
    pub fn len(&self) -> usize {
        self.z.len()
    }

    /// Whether there are no observations.
    pub fn is_empty(&self) -> bool {
        self.z.is_empty()
    }

    fn row(&self, j: usize) -> &[f64] {
        &self.p_mm[j * self.n_gait..(j + 1) * self.n_gait]
    }

    fn sigma(&self, j: usize) -> f64 {
        self.sigma.map_or(1.0, |s| s[j])
    }
}

/// A Gaussian prior on θ: mean and the inverse of the Cholesky factor of its covariance.
#[derive(Clone, Copy, Debug)]
pub struct Prior<'a> {
    /// Prior mean (the predicted state).
    pub theta: &'a [f64],
    /// `L⁻¹` with `L Lᵀ = P_θ` (lower triangular).
    pub l_inv: &'a DMatrix<f64>,
}

/// The least-squares problem of a (regularised) model fit.
///
/// The data are kept column by column (`ln P_i` of all rows together), so that every pass over
/// the rows is a plain loop over contiguous numbers. The residuals and the Jacobian of a row
/// need the same powers `P_i^a_i2`, and the solver asks for the Jacobian only at the point
/// whose residuals it evaluated last ([`Residuals::jacobian`]); so [`Residuals::residuals`]
/// keeps the powers and the inner sums `S_j`, with the θ they belong to, and the Jacobian at
/// that θ costs no exponential (at any other θ it computes them afresh, by the same
/// arithmetic, so the result does not depend on the path).
pub struct FitProblem<'a> {
    model: PowerLawModel,
    data: FitData<'a>,
    prior: Option<Prior<'a>>,
    /// `ln P_i` of row `j` at `[i·m + j]` (NaN for a non-positive P), computed once.
    ln_p: Vec<f64>,
    /// `P_i^a_i2` of row `j` at `[i·m + j]`, at `cached_theta`.
    powers: Vec<f64>,
    /// The inner sums `S_j` at `cached_theta`.
    inner: Vec<f64>,
    /// The model values `C_j`, then scratch of length `m`.
    values: Vec<f64>,
    /// The θ of the last residual evaluation (empty before the first).
    cached_theta: Vec<f64>,
}

impl<'a> FitProblem<'a> {
    /// The problem for `model` over `data`, with an optional prior.
    pub fn new(model: PowerLawModel, data: FitData<'a>, prior: Option<Prior<'a>>) -> Self {
        let (m, ng) = (data.len(), data.n_gait);
        let mut ln_p = vec![f64::NAN; m * ng];
        for (j, row) in data.p_mm.chunks_exact(ng.max(1)).take(m).enumerate() {
            for (i, &v) in row.iter().enumerate() {
                ln_p[i * m + j] = if v > 0.0 { v.ln() } else { f64::NAN };
            }
        }
        Self {
            model,
            data,
            prior,
            powers: vec![0.0; m * ng],
            inner: vec![0.0; m],
            values: vec![0.0; m],
            cached_theta: Vec::with_capacity(model.n_params()),
            ln_p,
        }
    }

    /// Powers, inner sums and values at `x`, remembering `x`.
    fn evaluate_model(&mut self, x: &[f64]) {
        self.model.value_batch_from_ln(
            x,
            &self.ln_p,
            &mut self.powers,
            &mut self.inner,
            &mut self.values,
        );
        self.cached_theta.clear();
        self.cached_theta.extend_from_slice(x);
    }
}

impl Residuals for FitProblem<'_> {
    fn len(&self) -> usize {
        self.data.len()
            + if self.prior.is_some() {
                self.model.n_params()
            } else {
                0
            }
    }

    fn residuals(&mut self, x: &[f64], r: &mut [f64]) {
        let m = self.data.len();
        self.evaluate_model(x);
        // `(C_j − z_j) / σ_j`; with no σ given it is 1 and the division (exact) is skipped.
        let (rd, rp) = r.split_at_mut(m);
        for ((ri, &c), &z) in rd.iter_mut().zip(&self.values).zip(self.data.z) {
            *ri = c - z;
        }
        if let Some(sigma) = self.data.sigma {
            for (ri, &s) in rd.iter_mut().zip(sigma) {
                *ri /= s;
            }
        }
        if let Some(prior) = self.prior {
            let n = x.len();
            for (a, ra) in rp.iter_mut().enumerate().take(n) {
                let mut v = 0.0;
                for b in 0..=a {
                    v += prior.l_inv[(a, b)] * (x[b] - prior.theta[b]);
                }
                *ra = v;
            }
        }
    }

    fn jacobian(&mut self, x: &[f64], jac: &mut DMatrix<f64>) {
        let m = self.data.len();
        let n = x.len();
        // Bitwise comparison: the cache is valid only for exactly this θ.
        let cached = self.cached_theta.len() == n
            && self
                .cached_theta
                .iter()
                .zip(x)
                .all(|(a, b)| a.to_bits() == b.to_bits());
        if !cached {
            self.evaluate_model(x);
        }
        let ld = jac.nrows();
        let js = jac.as_mut_slice();
        self.model.jacobian_theta_batch(
            x,
            &self.ln_p,
            &self.powers,
            &self.inner,
            &mut self.values,
            js,
            ld,
        );
        // The scratch overwrote the values: the cache now holds powers and sums only.
        if let Some(sigma) = self.data.sigma {
            for col in js.chunks_exact_mut(ld) {
                for (d, &s) in col.iter_mut().zip(sigma) {
                    *d /= s;
                }
            }
        }
        if let Some(prior) = self.prior {
            for a in 0..n {
                for b in 0..n {
                    js[b * ld + m + a] = if b <= a { prior.l_inv[(a, b)] } else { 0.0 };
                }
            }
        }
    }
}

/// Why a fit could not be made.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Too few usable observations for the model.
    #[error("{have} usable observations; at least {need} are needed")]
    TooFewObservations {
        /// Usable rows.
        have: usize,
        /// Rows needed.
        need: usize,
    },
    /// Shapes disagree.
    #[error("data shape mismatch: {reason}")]
    Shape {
        /// What is wrong.
        reason: &'static str,
    },
    /// The solver rejected the problem.
    #[error(transparent)]
    Trf(#[from] TrfError),
}

fn check_data(model: PowerLawModel, data: &FitData<'_>) -> Result<(), FitError> {
    if data.n_gait != model.n_gait {
        return Err(FitError::Shape {
            reason: "data and model have different gait-parameter counts",
        });
    }
    if data.p_mm.len() != data.z.len() * data.n_gait {
        return Err(FitError::Shape {
            reason: "gait-parameter rows and measurements differ in count",
        });
    }
    if data.sigma.is_some_and(|s| s.len() != data.z.len()) {
        return Err(FitError::Shape {
            reason: "sigma and measurements differ in count",
        });
    }
    if data.len() < 2 {
        return Err(FitError::TooFewObservations {
            have: data.len(),
            need: 2,
        });
    }
    Ok(())
}

/// Fit `model` to `data` by TRF from `x0` within the default θ bounds.
pub fn fit_trf(
    model: PowerLawModel,
    data: &FitData<'_>,
    prior: Option<Prior<'_>>,
    x0: &[f64],
    options: &TrfOptions,
) -> Result<TrfResult, FitError> {
    check_data(model, data)?;
    let (lb, ub) = model.bounds();
    let mut problem = FitProblem::new(model, *data, prior);
    Ok(least_squares_trf(&mut problem, x0, &lb, &ub, options)?)
}

/// Fit from the variable-projection start and from `x0`; keep the lower cost.
///
/// `exponent_grid` is the number of grid points per exponent (the Dual EKF's default is 25); `0`
/// skips the grid and runs from `x0` alone.
pub fn fit_multistart(
    model: PowerLawModel,
    data: &FitData<'_>,
    prior: Option<Prior<'_>>,
    x0: &[f64],
    exponent_grid: usize,
    options: &TrfOptions,
) -> Result<TrfResult, FitError> {
    check_data(model, data)?;
    let from_x0 = fit_trf(model, data, prior, x0, options);
    let start = if exponent_grid >= 2 {
        variable_projection_start(model, data, exponent_grid)
    } else {
        None
    };
    let from_grid = match start {
        Some(s) => Some(fit_trf(model, data, prior, &s.theta, options)),
        None => None,
    };
    match (from_x0, from_grid) {
        (Ok(a), Some(Ok(b))) => Ok(if b.cost < a.cost { b } else { a }),
        (Ok(a), _) => Ok(a),
        (Err(_), Some(Ok(b))) => Ok(b),
        (Err(e), _) => Err(e),
    }
}

/// The best grid start of the variable projection.
#[derive(Clone, Debug, PartialEq)]
pub struct ProjectionStart {
    /// θ at the best grid point (coefficients from the linear solve).
    pub theta: Vec<f64>,
    /// Weighted sum of squares in the regression space (`1/z` for the inverse form).
    pub cost: f64,
}

/// Scan the exponents on a grid, solving the bounded linear problem in the coefficients.
///
/// Returns `None` when there are too few usable rows (non-finite rows, and for the inverse
/// form rows with `z ≤ 0`, are skipped) or more than [`MAX_GAIT_PARAMS`] gait parameters.
pub fn variable_projection_start(
    model: PowerLawModel,
    data: &FitData<'_>,
    grid: usize,
) -> Option<ProjectionStart> {
    let n = model.n_gait;
    if n == 0 || n > MAX_GAIT_PARAMS || grid < 2 {
        return None;
    }
    // Usable rows: target and weight in the space where the model is linear.
    let mut rows: Vec<usize> = Vec::with_capacity(data.len());
    let mut target = Vec::with_capacity(data.len());
    let mut weight = Vec::with_capacity(data.len());
    for j in 0..data.len() {
        let z = data.z[j];
        let s = data.sigma(j);
        let p_ok = data.row(j).iter().all(|&v| v.is_finite() && v > 0.0);
        if !(z.is_finite() && s.is_finite() && s > 0.0 && p_ok) {
            continue;
        }
        let (t, w) = match model.form {
            ModelForm::Direct => (z, 1.0 / (s * s)),
            ModelForm::Inverse => {
                if z <= 0.0 {
                    continue;
                }
                // σ(1/z) ≈ σ_z / z².
                (1.0 / z, z.powi(4) / (s * s))
            }
        };
        rows.push(j);
        target.push(t);
        weight.push(w);
    }
    let m = rows.len();
    if m < n + 1 {
        return None;
    }
    let exps: Vec<f64> = (0..grid)
        .map(|g| {
            EXPONENT_BOUNDS.0
                + (EXPONENT_BOUNDS.1 - EXPONENT_BOUNDS.0) * g as f64 / (grid - 1) as f64
        })
        .collect();
    // Feature (i, g) = P_i^e_g over the usable rows, as the matrix `x[r·ncol + (i·grid + g)]`
    // (row-major: one usable row after another), with `wx = w_r x` beside it. `ln P` is taken
    // once per row and parameter, not once per grid exponent.
    let ncol = n * grid;
    let mut x = vec![0.0; m * ncol];
    let mut wx = vec![0.0; m * ncol];
    for (r, &j) in rows.iter().enumerate() {
        let xr = &mut x[r * ncol..(r + 1) * ncol];
        let wxr = &mut wx[r * ncol..(r + 1) * ncol];
        for (i, &p) in data.row(j).iter().enumerate() {
            let ln_p = p.ln();
            for (g, &e) in exps.iter().enumerate() {
                let v = crate::exp::exp(e * ln_p);
                xr[i * grid + g] = v;
                wxr[i * grid + g] = weight[r] * v;
            }
        }
    }
    // Weighted sums needed by every combination: Gram entries `Σ_r (w_r x_ra) x_rb` (the
    // diagonal and every pair of exponents of different parameters; two exponents of the same
    // parameter never meet), column sums `Σ_r w_r x_ra` and column·target `Σ_r (w_r x_ra) t_r`.
    // Each sum runs over the rows in order from −0.0 (as `Iterator::sum` does); the loop over
    // rows is the outer one, so the inner loops run over independent sums and vectorise.
    let mut gram = vec![0.0; ncol * ncol];
    let mut diag = vec![-0.0; ncol];
    let mut colsum = vec![-0.0; ncol];
    let mut coltgt = vec![-0.0; ncol];
    for a in 0..ncol {
        let first_other = (a / grid + 1) * grid;
        gram[a * ncol + first_other..(a + 1) * ncol].fill(-0.0);
    }
    for r in 0..m {
        let xr = &x[r * ncol..(r + 1) * ncol];
        let wxr = &wx[r * ncol..(r + 1) * ncol];
        let t = target[r];
        for a in 0..ncol {
            diag[a] += wxr[a] * xr[a];
            colsum[a] += wxr[a];
            coltgt[a] += wxr[a] * t;
        }
        for gi in 0..n {
            let first_other = (gi + 1) * grid;
            for a in gi * grid..first_other {
                let w_a = wxr[a];
                let row = &mut gram[a * ncol + first_other..(a + 1) * ncol];
                for (g, &xb) in row.iter_mut().zip(&xr[first_other..]) {
                    *g += w_a * xb;
                }
            }
        }
    }
    for a in 0..ncol {
        gram[a * ncol + a] = diag[a];
        for b in (a / grid + 1) * grid..ncol {
            gram[b * ncol + a] = gram[a * ncol + b];
        }
    }
    let sw: f64 = weight.iter().sum();
    let swt: f64 = weight.iter().zip(&target).map(|(w, t)| w * t).sum();
    let swtt: f64 = weight.iter().zip(&target).map(|(w, t)| w * t * t).sum();

    // The memo of the subset solves shared by many combinations is sound only if every entry
    // that a solve or its cost reads is finite (see `SubsetMemo`).
    let all_finite = gram
        .iter()
        .chain(&colsum)
        .chain(&coltgt)
        .all(|v| v.is_finite())
        && sw.is_finite()
        && swt.is_finite()
        && swtt.is_finite();
    let mut memo = SubsetMemo::new(n, grid, all_finite);
    let mut best: Option<ProjectionStart> = None;
    let mut gidx = [0usize; MAX_GAIT_PARAMS];
    let total = grid.pow(n as u32);
    let mut beta = [0.0; MAX_GAIT_PARAMS + 1];
    for _ in 0..total {
        let k: [usize; MAX_GAIT_PARAMS] = core::array::from_fn(|i| i * grid + gidx[i]);
        let mut sys = NormalEquations {
            n,
            a: [[0.0; MAX_GAIT_PARAMS + 1]; MAX_GAIT_PARAMS + 1],
            c: [0.0; MAX_GAIT_PARAMS + 1],
            swtt,
        };
        for i in 0..n {
            for j in 0..n {
                sys.a[i][j] = gram[k[i] * ncol + k[j]];
            }
            sys.a[i][n] = colsum[k[i]];
            sys.a[n][i] = colsum[k[i]];
            sys.c[i] = coltgt[k[i]];
        }
        sys.a[n][n] = sw;
        sys.c[n] = swt;
        if let Some(cost) = sys.solve_bounded(&mut memo, &gidx, &mut beta) {
            if best.as_ref().is_none_or(|b| cost < b.cost) {
                let mut theta = vec![0.0; model.n_params()];
                for i in 0..n {
                    theta[2 * i] = beta[i];
                    theta[2 * i + 1] = exps[gidx[i]];
                }
                theta[2 * n] = beta[n];
                best = Some(ProjectionStart { theta, cost });
            }
        }
        for gi in gidx.iter_mut().take(n) {
            *gi += 1;
            if *gi < grid {
                break;
            }
            *gi = 0;
        }
    }
    best
}

/// One subset solve of [`NormalEquations::solve_bounded`]: whether the reduced system was
/// solved, its β (zero outside the subset) and the cost of that β.
#[derive(Clone, Copy)]
struct SubsetSolve {
    solved: bool,
    beta: [f64; MAX_GAIT_PARAMS + 1],
    cost: f64,
}

/// The subset solves that do not depend on the whole exponent combination.
///
/// A solve with coefficient set `mask` reads only the Gram entries, column sums and
/// column·target products of the parameters in `mask` (and the offset's sums); so with no
/// coefficient it is the same for all `grid^n` combinations, and with the one coefficient `i`
/// it depends on `i`'s exponent only, i.e. there are `1 + n·grid` distinct such solves for each
/// of the three offset choices instead of `grid^n`. Its cost `βᵀAβ − 2βᵀc + Σwt²` also reads
/// entries of the other parameters, but only multiplied by their zero β, which adds `±0` to a
/// sum: for finite entries (checked before use; otherwise nothing is memoised) the cost is the
/// same number, up to the sign of an exact zero, as the one computed afresh.
struct SubsetMemo {
    grid: usize,
    per_offset: usize,
    entries: Vec<Option<SubsetSolve>>,
}

impl SubsetMemo {
    fn new(n: usize, grid: usize, enabled: bool) -> Self {
        let per_offset = 1 + n * grid;
        Self {
            grid,
            per_offset,
            entries: if enabled {
                vec![None; 3 * per_offset]
            } else {
                Vec::new()
            },
        }
    }

    /// The memo slot of (`mask`, offset choice `o`) at grid indices `gidx`, if it has one.
    fn slot(&self, mask: u32, o: usize, gidx: &[usize]) -> Option<usize> {
        if self.entries.is_empty() || mask.count_ones() > 1 {
            return None;
        }
        let within = if mask == 0 {
            0
        } else {
            let i = mask.trailing_zeros() as usize;
            1 + i * self.grid + gidx[i]
        };
        Some(o * self.per_offset + within)
    }
}

/// The normal equations of one exponent combination: unknowns `(β_1 … β_n, β_0)`, with the
/// offset last. `a` is the weighted Gram matrix, `c` the weighted column–target products.
struct NormalEquations {
    n: usize,
    a: [[f64; MAX_GAIT_PARAMS + 1]; MAX_GAIT_PARAMS + 1],
    c: [f64; MAX_GAIT_PARAMS + 1],
    swtt: f64,
}

impl NormalEquations {
    /// Weighted sum of squares `βᵀAβ − 2βᵀc + Σwt²` for a full β.
    fn cost(&self, beta: &[f64]) -> f64 {
        let mut q = self.swtt;
        for i in 0..=self.n {
            let mut row = 0.0;
            for j in 0..=self.n {
                row += self.a[i][j] * beta[j];
            }
            q += beta[i] * (row - 2.0 * self.c[i]);
        }
        q
    }

    fn feasible(&self, beta: &[f64; MAX_GAIT_PARAMS + 1]) -> bool {
        let n = self.n;
        (0..n).all(|i| beta[i] >= COEFFICIENT_BOUNDS.0 && beta[i] <= COEFFICIENT_BOUNDS.1)
            && beta[n] >= OFFSET_BOUNDS.0
            && beta[n] <= OFFSET_BOUNDS.1
    }

    /// Minimise over the coefficient and offset bounds. The problem is a convex quadratic
    /// over a box: if the unconstrained minimum is feasible it is the answer (the common case);
    /// otherwise enumerate which coefficients sit at zero, with the offset free or, where it
    /// leaves its bounds, fixed at the bound it crossed. Returns the cost and writes β.
    ///
    /// `gidx` are the grid indices of this combination's exponents; solves that involve at
    /// most one coefficient are taken from (and stored in) `memo`.
    fn solve_bounded(
        &self,
        memo: &mut SubsetMemo,
        gidx: &[usize],
        out: &mut [f64; MAX_GAIT_PARAMS + 1],
    ) -> Option<f64> {
        let n = self.n;
        let full = (1u32 << n) - 1;
        let mut best: Option<f64> = None;
        // Full mask first: a feasible unconstrained minimum ends the search.
        for mask in core::iter::once(full).chain(0..full) {
            for (o, offset) in [None, Some(OFFSET_BOUNDS.0), Some(OFFSET_BOUNDS.1)]
                .into_iter()
                .enumerate()
            {
                let slot = memo.slot(mask, o, gidx);
                let solve = match slot.and_then(|k| memo.entries[k]) {
                    Some(solve) => solve,
                    None => {
                        let mut beta = [0.0; MAX_GAIT_PARAMS + 1];
                        let solved = self.solve_subset(mask, offset, &mut beta);
                        let cost = if solved {
                            self.cost(&beta[..=n])
                        } else {
                            f64::NAN
                        };
                        let solve = SubsetSolve { solved, beta, cost };
                        if let Some(k) = slot {
                            memo.entries[k] = Some(solve);
                        }
                        solve
                    }
                };
                if !solve.solved {
                    continue;
                }
                let beta = solve.beta;
                if offset.is_none() && (beta[n] < OFFSET_BOUNDS.0 || beta[n] > OFFSET_BOUNDS.1) {
                    continue; // try the offset at its bounds instead
                }
                if !self.feasible(&beta) {
                    if offset.is_none() {
                        break; // coefficients infeasible with a free offset: another mask
                    }
                    continue;
                }
                let cost = solve.cost;
                if cost.is_finite() && best.is_none_or(|b| cost < b) {
                    best = Some(cost);
                    out.copy_from_slice(&beta);
                }
                if offset.is_none() {
                    break; // a feasible free offset beats any clamped one
                }
            }
            if mask == full && best.is_some() {
                return best;
            }
        }
        best
    }

    /// Solve for the coefficients in `mask` (others zero) and the offset (free, or fixed).
    fn solve_subset(
        &self,
        mask: u32,
        offset: Option<f64>,
        beta: &mut [f64; MAX_GAIT_PARAMS + 1],
    ) -> bool {
        let n = self.n;
        let mut free = [0usize; MAX_GAIT_PARAMS + 1];
        let mut nf = 0;
        for i in 0..n {
            if mask & (1 << i) != 0 {
                free[nf] = i;
                nf += 1;
            }
        }
        *beta = [0.0; MAX_GAIT_PARAMS + 1];
        match offset {
            None => {
                free[nf] = n;
                nf += 1;
            }
            Some(v) => beta[n] = v,
        }
        if nf == 0 {
            return true;
        }
        // The reduced system `M x = rhs` over the free unknowns (`M` the rows and columns
        // `free` of `a`), solved at its exact size.
        let mut rhs = [0.0; MAX_GAIT_PARAMS + 1];
        for (r, &a) in free[..nf].iter().enumerate() {
            rhs[r] = self.c[a];
            if offset.is_some() {
                rhs[r] -= self.a[a][n] * beta[n];
            }
        }
        let mut x = [0.0; MAX_GAIT_PARAMS + 1];
        let solved = match nf {
            1 => gauss_solve::<1, 2>(&self.a, &free, &rhs, &mut x),
            2 => gauss_solve::<2, 3>(&self.a, &free, &rhs, &mut x),
            3 => gauss_solve::<3, 4>(&self.a, &free, &rhs, &mut x),
            4 => gauss_solve::<4, 5>(&self.a, &free, &rhs, &mut x),
            5 => gauss_solve::<5, 6>(&self.a, &free, &rhs, &mut x),
            6 => gauss_solve::<6, 7>(&self.a, &free, &rhs, &mut x),
            _ => gauss_solve::<7, 8>(&self.a, &free, &rhs, &mut x),
        };
        if !solved {
            return false;
        }
        for (&f, &xv) in free[..nf].iter().zip(&x) {
            beta[f] = xv;
        }
        true
    }
}

/// Solve the `NF × NF` system `M x = rhs`, `M_rc = a[free_r][free_c]` (`W = NF + 1` is the
/// width of `M` with the right-hand side beside it), by Gaussian elimination with partial
/// pivoting, into `x[..NF]`.
/// Returns `false` on a pivot that is NaN or below `1e-300` in magnitude, or a non-finite
/// solution.
///
/// The sizes are compile-time constants so that the loops unroll and the matrix lives in
/// registers; in particular the row exchange is written as a compare-and-swap against every
/// candidate row, which keeps every index constant (a swap with a run-time index would send the
/// rows through memory). The operations, and so the rounding, are those of the textbook loop.
#[inline(always)]
fn gauss_solve<const NF: usize, const W: usize>(
    a: &[[f64; MAX_GAIT_PARAMS + 1]; MAX_GAIT_PARAMS + 1],
    free: &[usize; MAX_GAIT_PARAMS + 1],
    rhs: &[f64; MAX_GAIT_PARAMS + 1],
    x: &mut [f64; MAX_GAIT_PARAMS + 1],
) -> bool {
    debug_assert_eq!(W, NF + 1);
    let mut m: [[f64; W]; NF] = core::array::from_fn(|r| {
        core::array::from_fn(|c| if c < NF { a[free[r]][free[c]] } else { rhs[r] })
    });
    for c in 0..NF {
        let mut piv = c;
        for r in (c + 1)..NF {
            if m[r][c].abs() > m[piv][c].abs() {
                piv = r;
            }
        }
        for r in (c + 1)..NF {
            if r == piv {
                let (top, rest) = m.split_at_mut(r);
                core::mem::swap(&mut top[c], &mut rest[0]);
            }
        }
        let pivot = m[c][c];
        if pivot.is_nan() || pivot.abs() <= 1e-300 {
            return false;
        }
        for r in (c + 1)..NF {
            let f = m[r][c] / m[c][c];
            for cc in c..W {
                m[r][cc] -= f * m[c][cc];
            }
        }
    }
    for c in (0..NF).rev() {
        let mut v = m[c][NF];
        for cc in (c + 1)..NF {
            v -= m[c][cc] * x[cc];
        }
        let xv = v / m[c][c];
        if !xv.is_finite() {
            return false;
        }
        x[c] = xv;
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Jacobian is the same number whether it reuses the powers of the last residual
    /// evaluation or computes them (another θ was evaluated last), and both are the per-row
    /// closed form divided by σ, with the prior's `L⁻¹` below.
    #[test]
    fn jacobian_with_and_without_cached_powers_is_the_closed_form() {
        let p = [20.0, 30.0, 35.5, 120.0, 50.0, 240.0, 27.0, 61.0];
        let z = [0.5, 0.7, 1.1, 0.6];
        let sigma = [0.1, 0.2, 0.05, 0.3];
        let l_inv = DMatrix::from_fn(5, 5, |a, b| {
            if b <= a {
                1.0 + (a + 2 * b) as f64
            } else {
                0.0
            }
        });
        let prior_theta = [0.01, 1.0, 0.01, 1.0, 0.0];
        let theta = [0.02, 1.3, 0.001, -1.1, 0.5];
        for form in [ModelForm::Direct, ModelForm::Inverse] {
            let model = PowerLawModel::new(form, 2);
            let data = FitData {
                n_gait: 2,
                p_mm: &p,
                z: &z,
                sigma: Some(&sigma),
            };
            let prior = Prior {
                theta: &prior_theta,
                l_inv: &l_inv,
            };
            let mut cached_problem = FitProblem::new(model, data, Some(prior));
            let rows = cached_problem.len();
            let mut r = vec![0.0; rows];
            let mut cached = DMatrix::zeros(rows, 5);
            cached_problem.residuals(&theta, &mut r);
            cached_problem.jacobian(&theta, &mut cached);
            let mut fresh_problem = FitProblem::new(model, data, Some(prior));
            let mut r_other = vec![0.0; rows];
            fresh_problem.residuals(&[0.03, 0.9, 0.002, 1.2, -0.1], &mut r_other);
            let mut fresh = DMatrix::zeros(rows, 5);
            fresh_problem.jacobian(&theta, &mut fresh);
            for j in 0..4 {
                let lr = [p[2 * j].ln(), p[2 * j + 1].ln()];
                let value = model.value_from_ln(&theta, &lr);
                assert_eq!(r[j].to_bits(), ((value - z[j]) / sigma[j]).to_bits());
                let mut g = [0.0; 5];
                model.jacobian_theta_from_ln(&theta, &lr, &mut g);
                for a in 0..5 {
                    assert_eq!(cached[(j, a)].to_bits(), (g[a] / sigma[j]).to_bits());
                    assert_eq!(fresh[(j, a)].to_bits(), cached[(j, a)].to_bits());
                }
            }
            for a in 0..5 {
                for b in 0..5 {
                    let want = if b <= a { l_inv[(a, b)] } else { 0.0 };
                    assert_eq!(cached[(4 + a, b)], want);
                    assert_eq!(fresh[(4 + a, b)], want);
                }
            }
        }
    }
}
