//! Power-law terrain models (paper Eq. 1).
//!
//! For `n` gait parameters `P = (P_1 … P_n)` in millimetres and parameters
//! `θ = (a_11, a_12, a_21, a_22, …, a_n1, a_n2, a_0)` (length `2n + 1`):
//!
//! ```text
//! S(P; θ) = Σ_i a_i1 · P_i^(a_i2) + a_0
//! C(P; θ) = S            (direct form: sinkage, resistance, cost of transport)
//! C(P; θ) = 1 / S        (inverse form: slippage, paper §3.3)
//! ```
//!
//! Each term is monotone in its `P_i` (for `a_i1 ≥ 0`), so a single model always has its
//! minimum on the bounds; an interior optimum arises only from a weighted sum of models that
//! pull in opposite directions (e.g. sinkage falling and resistance rising with leg height).
//!
//! Jacobians come two ways: analytic (used inside the least-squares solver, where speed
//! matters) and by complex step (used by the Kalman filters, as in the paper); the tests hold
//! each against the other and against central differences.
//!
//! `P_i` must be positive (gait parameters are lengths); for `P_i ≤ 0` the value is NaN, which
//! callers treat as "no prediction".
//!
//! Powers are `exp(a ln P)` with the core's own [`crate::exp`] (the batch methods through
//! [`crate::exp::exp_scaled`], a vectorised pass over the rows); the complex-step forms use
//! num-complex's `exp` and `ln`.

use crate::complex_step;
use crate::exp::{exp, exp_scaled};
#[allow(unused_imports)] // needed without `std`, where float methods come from libm
use crate::math::Float;
use alloc::vec::Vec;
use num_complex::Complex64;
use serde::{Deserialize, Serialize};

/// Whether the characteristic is modelled by Eq. 1 itself or by its inverse.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelForm {
    /// `C = S(P; θ)`.
    Direct,
    /// `C = 1 / S(P; θ)` (slippage).
    Inverse,
}

/// A power-law model over `n_gait` gait parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PowerLawModel {
    /// Direct or inverse.
    pub form: ModelForm,
    /// Number of gait parameters `n` (the model has `2n + 1` parameters).
    pub n_gait: usize,
}

/// Default bounds on θ: `a_i1 ∈ [0, 100]`, `a_i2 ∈ [−3, 3]`, `a_0 ∈ [−10, 10]`.
pub const COEFFICIENT_BOUNDS: (f64, f64) = (0.0, 100.0);
/// Bounds on each exponent `a_i2`.
pub const EXPONENT_BOUNDS: (f64, f64) = (-3.0, 3.0);
/// Bounds on the offset `a_0`.
pub const OFFSET_BOUNDS: (f64, f64) = (-10.0, 10.0);

impl PowerLawModel {
    /// A model of the given form over `n_gait` parameters.
    pub const fn new(form: ModelForm, n_gait: usize) -> Self {
        Self { form, n_gait }
    }

    /// Number of model parameters, `2n + 1`.
    pub const fn n_params(&self) -> usize {
        2 * self.n_gait + 1
    }

    /// Lower and upper bounds on θ ([`COEFFICIENT_BOUNDS`], [`EXPONENT_BOUNDS`] and
    /// [`OFFSET_BOUNDS`]).
    pub fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let mut lb = Vec::with_capacity(self.n_params());
        let mut ub = Vec::with_capacity(self.n_params());
        for _ in 0..self.n_gait {
            lb.extend_from_slice(&[COEFFICIENT_BOUNDS.0, EXPONENT_BOUNDS.0]);
            ub.extend_from_slice(&[COEFFICIENT_BOUNDS.1, EXPONENT_BOUNDS.1]);
        }
        lb.push(OFFSET_BOUNDS.0);
        ub.push(OFFSET_BOUNDS.1);
        (lb, ub)
    }

    /// The generic starting point of the paper's scheme, `[0.01, 1, …, 0.01, 1, 0]`.
    pub fn generic_start(&self) -> Vec<f64> {
        let mut x = Vec::with_capacity(self.n_params());
        for _ in 0..self.n_gait {
            x.extend_from_slice(&[0.01, 1.0]);
        }
        x.push(0.0);
        x
    }

    /// The inner sum `S(P; θ) = Σ a_i1 P_i^a_i2 + a_0`.
    #[inline]
    pub fn inner(&self, theta: &[f64], p: &[f64]) -> f64 {
        debug_assert_eq!(theta.len(), self.n_params());
        debug_assert_eq!(p.len(), self.n_gait);
        let mut s = theta[2 * self.n_gait];
        for i in 0..self.n_gait {
            s += theta[2 * i] * power(p[i], theta[2 * i + 1]);
        }
        s
    }

    /// The model's prediction `C(P; θ)`.
    #[inline]
    pub fn value(&self, theta: &[f64], p: &[f64]) -> f64 {
        let s = self.inner(theta, p);
        match self.form {
            ModelForm::Direct => s,
            ModelForm::Inverse => 1.0 / s,
        }
    }

    /// `C` evaluated in complex arithmetic, for complex-step differentiation.
    pub fn value_complex(&self, theta: &[Complex64], p: &[Complex64]) -> Complex64 {
        let mut s = theta[2 * self.n_gait];
        for i in 0..self.n_gait {
            s += theta[2 * i] * (theta[2 * i + 1] * p[i].ln()).exp();
        }
        match self.form {
            ModelForm::Direct => s,
            ModelForm::Inverse => s.inv(),
        }
    }

    /// `∂C/∂θ` at `(P, θ)` by complex step, into `out` (length `2n + 1`).
    pub fn jacobian_theta(&self, theta: &[f64], p: &[f64], out: &mut [f64]) {
        let pc: Vec<Complex64> = p.iter().map(|&v| Complex64::new(v, 0.0)).collect();
        complex_step::gradient(theta, |t| self.value_complex(t, &pc), out);
    }

    /// `∂C/∂P` at `(P, θ)` by complex step, into `out` (length `n`).
    pub fn jacobian_p(&self, theta: &[f64], p: &[f64], out: &mut [f64]) {
        let tc: Vec<Complex64> = theta.iter().map(|&v| Complex64::new(v, 0.0)).collect();
        complex_step::gradient(p, |pp| self.value_complex(&tc, pp), out);
    }

    /// `C` from precomputed `ln P_i` (the fitting inner loop evaluates many θ at fixed P).
    #[inline]
    pub fn value_from_ln(&self, theta: &[f64], ln_p: &[f64]) -> f64 {
        let n = self.n_gait;
        let mut s = theta[2 * n];
        for i in 0..n {
            s += theta[2 * i] * exp(theta[2 * i + 1] * ln_p[i]);
        }
        match self.form {
            ModelForm::Direct => s,
            ModelForm::Inverse => 1.0 / s,
        }
    }

    /// `∂C/∂θ` in closed form (for the least-squares solver's inner loop), into `out`.
    ///
    /// `∂S/∂a_i1 = P_i^a_i2`, `∂S/∂a_i2 = a_i1 P_i^a_i2 ln P_i`, `∂S/∂a_0 = 1`; the inverse
    /// form multiplies by `−1/S²`. Returns `C` as a by-product.
    #[inline]
    pub fn jacobian_theta_analytic(&self, theta: &[f64], p: &[f64], out: &mut [f64]) -> f64 {
        let mut ln_p = [0.0; 16];
        if p.len() > ln_p.len() {
            return f64::NAN;
        }
        for (l, v) in ln_p.iter_mut().zip(p) {
            *l = if *v > 0.0 { v.ln() } else { f64::NAN };
        }
        self.jacobian_theta_from_ln(theta, &ln_p[..p.len()], out)
    }

    /// [`PowerLawModel::jacobian_theta_analytic`] from precomputed `ln P_i`.
    #[inline]
    pub fn jacobian_theta_from_ln(&self, theta: &[f64], ln_p: &[f64], out: &mut [f64]) -> f64 {
        let n = self.n_gait;
        let mut s = theta[2 * n];
        for i in 0..n {
            let ln_p = ln_p[i];
            let pw = exp(theta[2 * i + 1] * ln_p);
            out[2 * i] = pw;
            out[2 * i + 1] = theta[2 * i] * pw * ln_p;
            s += theta[2 * i] * pw;
        }
        out[2 * n] = 1.0;
        match self.form {
            ModelForm::Direct => s,
            ModelForm::Inverse => {
                let scale = -1.0 / (s * s);
                out.iter_mut().for_each(|d| *d *= scale);
                1.0 / s
            }
        }
    }

    /// The layout the batch methods share: θ of this model, and ln P and the powers column by
    /// column, `n_gait × m` each (checked in debug builds only; these run per fit iteration).
    fn debug_check_batch(&self, name: &str, theta: &[f64], ln_p: &[f64], pw: &[f64], m: usize) {
        let n = self.n_gait;
        debug_assert!(
            theta.len() == self.n_params() && ln_p.len() == n * m && pw.len() == n * m,
            "{name}: θ {} (want {}), ln P {} and powers {} (want {n} × {m} rows)",
            theta.len(),
            self.n_params(),
            ln_p.len(),
            pw.len()
        );
    }

    /// `C` at θ for a whole batch of rows, column by column (the least-squares inner loop).
    ///
    /// `ln_p` holds `ln P_i` of row `j` at `[i·m + j]` (column-major, `m = inner.len()` rows).
    /// Writes the powers `P_i^a_i2 = exp(a_i2 ln P_i)` into `pw` (same layout), the inner sums
    /// `S_j` into `inner` and `C_j` into `value`. The value and the Jacobian need the same
    /// `n m` exponentials, the only expensive part of either, so keeping `pw` and `S` lets
    /// [`PowerLawModel::jacobian_theta_batch`] skip them. Each `S_j` is summed in the order of
    /// [`PowerLawModel::value_from_ln`] (`a_0` first, then `i = 1 … n`), so the numbers are
    /// bit-identical to it row by row.
    pub fn value_batch_from_ln(
        &self,
        theta: &[f64],
        ln_p: &[f64],
        pw: &mut [f64],
        inner: &mut [f64],
        value: &mut [f64],
    ) {
        let n = self.n_gait;
        let m = inner.len();
        self.debug_check_batch("value_batch_from_ln", theta, ln_p, pw, m);
        debug_assert_eq!(value.len(), m, "value_batch_from_ln: one value per row");
        inner.fill(theta[2 * n]);
        for i in 0..n {
            let (coef, expo) = (theta[2 * i], theta[2 * i + 1]);
            let lp = &ln_p[i * m..(i + 1) * m];
            let p = &mut pw[i * m..(i + 1) * m];
            exp_scaled(expo, lp, p);
            for (sj, &pj) in inner.iter_mut().zip(p.iter()) {
                *sj += coef * pj;
            }
        }
        match self.form {
            ModelForm::Direct => value.copy_from_slice(inner),
            ModelForm::Inverse => {
                for (v, &sj) in value.iter_mut().zip(inner.iter()) {
                    *v = 1.0 / sj;
                }
            }
        }
    }

    /// `∂C/∂θ` for a batch of rows from the powers and inner sums that
    /// [`PowerLawModel::value_batch_from_ln`] left at the same θ; no exponential is evaluated.
    ///
    /// Column `k` of the result (`k = 0 … 2n`) goes to `out[k·ld .. k·ld + m]` (column-major
    /// with leading dimension `ld ≥ m`, e.g. a Jacobian with more rows below). `scratch` has
    /// length `m`. `∂S/∂a_i1 = pw_i`, `∂S/∂a_i2 = a_i1 pw_i ln P_i`, `∂S/∂a_0 = 1`; the inverse
    /// form multiplies each row by `−1/S_j²`. Every entry is formed by the operations of
    /// [`PowerLawModel::jacobian_theta_from_ln`], so it is bit-identical to it.
    #[allow(clippy::too_many_arguments)]
    pub fn jacobian_theta_batch(
        &self,
        theta: &[f64],
        ln_p: &[f64],
        pw: &[f64],
        inner: &[f64],
        scratch: &mut [f64],
        out: &mut [f64],
        ld: usize,
    ) {
        let n = self.n_gait;
        let m = inner.len();
        self.debug_check_batch("jacobian_theta_batch", theta, ln_p, pw, m);
        debug_assert!(
            scratch.len() >= m && ld >= m && out.len() >= (self.n_params() - 1) * ld + m,
            "jacobian_theta_batch: scratch {} and ld {ld} need ≥ {m} rows, out {}",
            scratch.len(),
            out.len()
        );
        for i in 0..n {
            let coef = theta[2 * i];
            let lp = &ln_p[i * m..(i + 1) * m];
            let p = &pw[i * m..(i + 1) * m];
            out[2 * i * ld..2 * i * ld + m].copy_from_slice(p);
            let d_exp = &mut out[(2 * i + 1) * ld..(2 * i + 1) * ld + m];
            for ((d, &pj), &lj) in d_exp.iter_mut().zip(p).zip(lp) {
                *d = coef * pj * lj;
            }
        }
        out[2 * n * ld..2 * n * ld + m].fill(1.0);
        if self.form == ModelForm::Inverse {
            for (sc, &sj) in scratch.iter_mut().zip(inner) {
                *sc = -1.0 / (sj * sj);
            }
            for k in 0..=2 * n {
                for (d, &sc) in out[k * ld..k * ld + m].iter_mut().zip(scratch.iter()) {
                    *d *= sc;
                }
            }
        }
    }

    /// `∂C/∂P` in closed form, into `out`: `∂S/∂P_i = a_i1 a_i2 P_i^(a_i2 − 1)`.
    pub fn jacobian_p_analytic(&self, theta: &[f64], p: &[f64], out: &mut [f64]) {
        let n = self.n_gait;
        for i in 0..n {
            out[i] = theta[2 * i] * theta[2 * i + 1] * power(p[i], theta[2 * i + 1] - 1.0);
        }
        if self.form == ModelForm::Inverse {
            let s = self.inner(theta, p);
            let scale = -1.0 / (s * s);
            out.iter_mut().for_each(|d| *d *= scale);
        }
    }
}

/// `x^e` for `x > 0`, NaN otherwise (gait parameters are positive lengths).
#[inline]
fn power(x: f64, e: f64) -> f64 {
    if x > 0.0 { exp(e * x.ln()) } else { f64::NAN }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;

    /// The batch evaluation is the per-row one bit for bit (the fit's results do not depend on
    /// the layout), and its Jacobian agrees with the complex step.
    #[test]
    fn batch_value_and_jacobian_equal_the_per_row_ones() {
        let rows: [[f64; 2]; 4] = [[20.0, 30.0], [35.5, 120.0], [50.0, 240.0], [27.0, 61.0]];
        let m = rows.len();
        let mut ln_p = vec![0.0; 2 * m];
        for (j, r) in rows.iter().enumerate() {
            for i in 0..2 {
                ln_p[i * m + j] = r[i].ln();
            }
        }
        for form in [ModelForm::Direct, ModelForm::Inverse] {
            let model = PowerLawModel::new(form, 2);
            let theta = [0.02, 1.3, 0.001, -1.1, 0.5];
            let (mut pw, mut inner) = (vec![0.0; 2 * m], vec![0.0; m]);
            let (mut value, mut scratch) = (vec![0.0; m], vec![0.0; m]);
            model.value_batch_from_ln(&theta, &ln_p, &mut pw, &mut inner, &mut value);
            let ld = m + 3;
            let mut jac = vec![f64::NAN; ld * 5];
            model.jacobian_theta_batch(&theta, &ln_p, &pw, &inner, &mut scratch, &mut jac, ld);
            for (j, r) in rows.iter().enumerate() {
                let lr = [r[0].ln(), r[1].ln()];
                assert_eq!(
                    value[j].to_bits(),
                    model.value_from_ln(&theta, &lr).to_bits()
                );
                let (mut an, mut cs) = ([0.0; 5], [0.0; 5]);
                model.jacobian_theta_from_ln(&theta, &lr, &mut an);
                model.jacobian_theta(&theta, r, &mut cs);
                for k in 0..5 {
                    let d = jac[k * ld + j];
                    assert_eq!(d.to_bits(), an[k].to_bits(), "{form:?} row {j} dθ{k}");
                    assert!(
                        (d - cs[k]).abs() <= 1e-12 * cs[k].abs(),
                        "{form:?} row {j} dθ{k}"
                    );
                }
                for k in 0..5 {
                    assert!(jac[k * ld + m..(k + 1) * ld].iter().all(|v| v.is_nan()));
                }
            }
        }
    }
}
