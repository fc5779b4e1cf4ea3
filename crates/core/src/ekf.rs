//! The extended Kalman filter's measurement update with a Cholesky-based gain (paper §3.3).
//!
//! Both of the paper's filters predict trivially (`x_k|k−1 = x_k−1`, random walk), so the
//! prediction is `P ← P + Q`. The update, for innovation `y = z − h(x)` with Jacobian
//! `H = ∂h/∂x` and measurement covariance `R`:
//!
//! ```text
//! S = H P Hᵀ + R                      (innovation covariance, m × m)
//! S = L Lᵀ                            (Cholesky; failure ⇒ EkfError, state untouched)
//! K = P Hᵀ S⁻¹                        (solved as S Kᵀ = H P, never forming S⁻¹)
//! x ← x + K y
//! P ← (I − K H) P (I − K H)ᵀ + K R Kᵀ (Joseph form: stays symmetric positive semi-definite)
//! ```
//!
//! The paper (§3.3) notes the gain could not be computed "analytically as some of the matrices
//! were not invertible" and used a Cholesky factorisation [Press 2007; Cao 2008]; this is that.
//!
//! ```
//! use nalgebra::{DMatrix, DVector};
//! use terrastride_core::ekf::Ekf;
//! // Estimate a constant from one noisy reading: prior 0 ± 1, reading 2 ± 1 → 1 ± √½.
//! let mut f = Ekf::new(DVector::from_vec(vec![0.0]), DMatrix::identity(1, 1), DMatrix::zeros(1, 1));
//! f.update(&DVector::from_vec(vec![2.0]), &DMatrix::identity(1, 1), &DMatrix::identity(1, 1)).unwrap();
//! assert!((f.x[0] - 1.0).abs() < 1e-12 && (f.p[(0, 0)] - 0.5).abs() < 1e-12);
//! ```

use nalgebra::{DMatrix, DVector};

/// Why an update was refused. The filter's state is unchanged when one of these is returned.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EkfError {
    /// Shapes of `y`, `H`, `R` and the state disagree.
    #[error(
        "dimension mismatch: state {state}, innovation {innovation}, H {h_rows}×{h_cols}, R {r_rows}×{r_cols}"
    )]
    DimensionMismatch {
        /// State length.
        state: usize,
        /// Innovation length.
        innovation: usize,
        /// Rows of H.
        h_rows: usize,
        /// Columns of H.
        h_cols: usize,
        /// Rows of R.
        r_rows: usize,
        /// Columns of R.
        r_cols: usize,
    },
    /// An input (innovation, Jacobian or noise) holds NaN or ±∞.
    #[error("non-finite {what} in the EKF update")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
    /// `H P Hᵀ + R` is not positive definite, so the Cholesky factorisation failed.
    #[error("innovation covariance is not positive definite (Cholesky factorisation failed)")]
    NotPositiveDefinite,
}

/// State and covariance of a random-walk EKF.
#[derive(Clone, Debug, PartialEq)]
pub struct Ekf {
    /// State estimate.
    pub x: DVector<f64>,
    /// State covariance.
    pub p: DMatrix<f64>,
    /// Process noise added per prediction.
    pub q: DMatrix<f64>,
}

impl Ekf {
    /// A filter at `x` with covariance `p` and per-step process noise `q`.
    pub fn new(x: DVector<f64>, p: DMatrix<f64>, q: DMatrix<f64>) -> Self {
        Self { x, p, q }
    }

    /// Random-walk prediction: `x` unchanged, `P ← P + Q`.
    pub fn predict(&mut self) {
        self.p += &self.q;
    }

    /// Measurement update with innovation `y`, Jacobian `h` and noise `r` (see module docs).
    pub fn update(
        &mut self,
        y: &DVector<f64>,
        h: &DMatrix<f64>,
        r: &DMatrix<f64>,
    ) -> Result<(), EkfError> {
        let (x_new, p_new) = kalman_update(&self.x, &self.p, y, h, r)?;
        self.x = x_new;
        self.p = p_new;
        Ok(())
    }
}

/// The update of [`Ekf::update`] as a pure function: returns the new `(x, P)`.
pub fn kalman_update(
    x: &DVector<f64>,
    p: &DMatrix<f64>,
    y: &DVector<f64>,
    h: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<(DVector<f64>, DMatrix<f64>), EkfError> {
    let n = x.len();
    let m = y.len();
    if p.nrows() != n
        || p.ncols() != n
        || h.nrows() != m
        || h.ncols() != n
        || r.nrows() != m
        || r.ncols() != m
    {
        return Err(EkfError::DimensionMismatch {
            state: n,
            innovation: m,
            h_rows: h.nrows(),
            h_cols: h.ncols(),
            r_rows: r.nrows(),
            r_cols: r.ncols(),
        });
    }
    for (what, ok) in [
        ("innovation", y.iter().all(|v| v.is_finite())),
        ("Jacobian", h.iter().all(|v| v.is_finite())),
        ("measurement noise", r.iter().all(|v| v.is_finite())),
        ("covariance", p.iter().all(|v| v.is_finite())),
    ] {
        if !ok {
            return Err(EkfError::NonFinite { what });
        }
    }
    let hp = h * p; // m × n
    let mut s = &hp * h.transpose() + r;
    // Symmetrise against rounding so the factorisation sees an exactly symmetric matrix.
    s = (&s + s.transpose()) * 0.5;
    let chol = s.cholesky().ok_or(EkfError::NotPositiveDefinite)?;
    let kt = chol.solve(&hp); // S Kᵀ = H P  ⇒  Kᵀ = S⁻¹ H P   (m × n)
    let k = kt.transpose(); // n × m
    let x_new = x + &k * y;
    let i_kh = DMatrix::<f64>::identity(n, n) - &k * h;
    let mut p_new = &i_kh * p * i_kh.transpose() + &k * r * k.transpose();
    p_new = (&p_new + p_new.transpose()) * 0.5;
    if !x_new.iter().chain(p_new.iter()).all(|v| v.is_finite()) {
        return Err(EkfError::NonFinite {
            what: "updated state",
        });
    }
    Ok((x_new, p_new))
}
