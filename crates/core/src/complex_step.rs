//! Complex-step differentiation (Martins, Sturdza & Alonso, ACM TOMS 29(3), 2003), as the
//! paper uses for the EKF Jacobians (§3.3).
//!
//! For a real-analytic `f`, `f(x + i·h·e_j) = f(x) + i·h·∂f/∂x_j − h²/2·∂²f/∂x_j² − …`, so
//!
//! ```text
//! ∂f/∂x_j = Im f(x + i·h·e_j) / h + O(h²)
//! ```
//!
//! with no subtraction of nearly equal numbers: the step can be tiny (here `h = 1e-20`) and the
//! derivative is exact to rounding, unlike a finite difference whose error is `O(h) + O(ε/h)`.
//! The function must be written with complex arithmetic throughout (no `abs`, no comparisons on
//! the imaginary part), which the power-law terrain models are.
//!
//! ```
//! use num_complex::Complex64;
//! use terrastride_core::complex_step::gradient;
//! // f(x, y) = x³·y  →  ∇f = (3x²y, x³)
//! let mut g = [0.0; 2];
//! gradient(&[2.0, 5.0], |z: &[Complex64]| z[0] * z[0] * z[0] * z[1], &mut g);
//! assert!((g[0] - 60.0).abs() < 1e-12 && (g[1] - 8.0).abs() < 1e-12);
//! ```

use alloc::vec::Vec;
use num_complex::Complex64;

/// The imaginary step. Any value far below `√ε·|x|` works; 1e-20 leaves `O(h²)` at 1e-40.
pub const STEP: f64 = 1e-20;

/// Gradient of a scalar `f: ℝⁿ → ℝ` at `x` by complex step, into `out` (length `x.len()`).
///
/// `f` receives the point as complex numbers with exactly one perturbed component.
pub fn gradient(x: &[f64], mut f: impl FnMut(&[Complex64]) -> Complex64, out: &mut [f64]) {
    debug_assert_eq!(x.len(), out.len());
    let mut z: Vec<Complex64> = x.iter().map(|&v| Complex64::new(v, 0.0)).collect();
    for j in 0..x.len() {
        z[j].im = STEP;
        out[j] = f(&z).im / STEP;
        z[j].im = 0.0;
    }
}

/// Central finite-difference gradient with a relative step, for checking [`gradient`].
pub fn central_difference(x: &[f64], mut f: impl FnMut(&[f64]) -> f64, out: &mut [f64]) {
    debug_assert_eq!(x.len(), out.len());
    let mut p: Vec<f64> = x.to_vec();
    for j in 0..x.len() {
        let h = 1e-6 * x[j].abs().max(1e-3);
        p[j] = x[j] + h;
        let up = f(&p);
        p[j] = x[j] - h;
        let down = f(&p);
        p[j] = x[j];
        out[j] = (up - down) / (2.0 * h);
    }
}
