//! Bad problem statements are errors; bad numbers inside the iteration are not.

use nalgebra::DMatrix;
use terrastride_core::trf::{Residuals, TrfError, TrfOptions, TrfStatus, least_squares_trf};

/// `r = [x0 − 1, x1 + 2]`, optionally NaN where `x0 < 0`.
struct Shifted {
    nan_below_zero: bool,
}

impl Residuals for Shifted {
    fn len(&self) -> usize {
        2
    }
    fn residuals(&mut self, x: &[f64], r: &mut [f64]) {
        r[0] = x[0] - 1.0;
        r[1] = x[1] + 2.0;
        if self.nan_below_zero && x[0] < 0.0 {
            r[0] = f64::NAN;
        }
    }
    fn jacobian(&mut self, _x: &[f64], jac: &mut DMatrix<f64>) {
        jac[(0, 0)] = 1.0;
        jac[(1, 1)] = 1.0;
    }
}

fn solve(x0: &[f64], lb: &[f64], ub: &[f64]) -> Result<terrastride_core::trf::TrfResult, TrfError> {
    least_squares_trf(
        &mut Shifted {
            nan_below_zero: false,
        },
        x0,
        lb,
        ub,
        &TrfOptions::default(),
    )
}

#[test]
fn mismatched_dimensions() {
    assert_eq!(
        solve(&[0.0, 0.0], &[-1.0, -1.0, -1.0], &[1.0, 1.0]).unwrap_err(),
        TrfError::DimensionMismatch {
            x0: 2,
            lb: 3,
            ub: 2
        }
    );
    assert_eq!(
        solve(&[0.0, 0.0], &[-1.0, -1.0], &[1.0]).unwrap_err(),
        TrfError::DimensionMismatch {
            x0: 2,
            lb: 2,
            ub: 1
        }
    );
    assert_eq!(
        solve(&[], &[], &[]).unwrap_err(),
        TrfError::DimensionMismatch {
            x0: 0,
            lb: 0,
            ub: 0
        }
    );
}

#[test]
fn infeasible_and_nan_bounds() {
    assert_eq!(
        solve(&[0.0, 1.0], &[-1.0, 1.0], &[1.0, 1.0]).unwrap_err(),
        TrfError::InfeasibleBounds {
            index: 1,
            lb: 1.0,
            ub: 1.0
        }
    );
    assert_eq!(
        solve(&[0.0, 0.0], &[2.0, -1.0], &[1.0, 1.0]).unwrap_err(),
        TrfError::InfeasibleBounds {
            index: 0,
            lb: 2.0,
            ub: 1.0
        }
    );
    assert!(matches!(
        solve(&[0.0, 0.0], &[-1.0, f64::NAN], &[1.0, 1.0]).unwrap_err(),
        TrfError::InfeasibleBounds { index: 1, .. }
    ));
    assert!(matches!(
        solve(&[0.0, 0.0], &[-1.0, -1.0], &[f64::NAN, 1.0]).unwrap_err(),
        TrfError::InfeasibleBounds { index: 0, .. }
    ));
    assert!(matches!(
        solve(&[0.0, 0.0], &[f64::INFINITY, -1.0], &[f64::INFINITY, 1.0]).unwrap_err(),
        TrfError::InfeasibleBounds { index: 0, .. }
    ));
}

#[test]
fn non_finite_start() {
    assert_eq!(
        solve(&[0.0, f64::NAN], &[-1.0, -1.0], &[1.0, 1.0]).unwrap_err(),
        TrfError::NonFiniteX0 { index: 1 }
    );
    assert_eq!(
        solve(&[f64::INFINITY, 0.0], &[-1.0, -1.0], &[f64::INFINITY, 1.0]).unwrap_err(),
        TrfError::NonFiniteX0 { index: 0 }
    );
    // Residuals NaN at the (feasible) start.
    let mut p = Shifted {
        nan_below_zero: true,
    };
    assert_eq!(
        least_squares_trf(
            &mut p,
            &[-0.5, 0.0],
            &[-1.0, -1.0],
            &[1.0, 1.0],
            &TrfOptions::default()
        )
        .unwrap_err(),
        TrfError::NonFiniteStart
    );
}

#[test]
fn invalid_options() {
    let mut p = Shifted {
        nan_below_zero: false,
    };
    let (x0, lb, ub) = ([0.0, 0.0], [-1.0, -1.0], [1.0, 1.0]);
    for o in [
        TrfOptions {
            ftol: f64::NAN,
            ..Default::default()
        },
        TrfOptions {
            xtol: -1.0,
            ..Default::default()
        },
        TrfOptions {
            ftol: 0.0,
            xtol: 0.0,
            gtol: 0.0,
            max_nfev: None,
        },
        TrfOptions {
            max_nfev: Some(0),
            ..Default::default()
        },
    ] {
        assert!(
            matches!(
                least_squares_trf(&mut p, &x0, &lb, &ub, &o),
                Err(TrfError::InvalidOptions(_))
            ),
            "{o:?}"
        );
    }
}

#[test]
fn start_outside_bounds_is_clipped() {
    // Optimum (1, −2) is outside the box in x1: x1 = −1 active at the lower bound.
    let res = solve(&[5.0, -7.0], &[-1.0, -1.0], &[2.0, 1.0]).unwrap();
    assert!(res.status.converged(), "{:?}", res.status);
    assert!((res.x[0] - 1.0).abs() < 1e-6, "{:?}", res.x);
    assert!(res.x[1] >= -1.0 && res.x[1] < -1.0 + 1e-6, "{:?}", res.x);
    assert_eq!(res.active_mask, vec![0, -1]);
}

#[test]
fn jacobian_of_wrong_shape_is_an_error() {
    struct Bad;
    impl Residuals for Bad {
        fn len(&self) -> usize {
            1
        }
        fn residuals(&mut self, x: &[f64], r: &mut [f64]) {
            r[0] = x[0];
        }
        fn jacobian(&mut self, _x: &[f64], jac: &mut DMatrix<f64>) {
            *jac = DMatrix::zeros(3, 3);
        }
    }
    assert_eq!(
        least_squares_trf(&mut Bad, &[0.5], &[0.0], &[1.0], &TrfOptions::default()).unwrap_err(),
        TrfError::JacobianShape {
            rows: 3,
            cols: 3,
            expected_rows: 1,
            expected_cols: 1
        }
    );
}

/// `r = [ln(x0) − ln(0.01), x1 − 1]`: NaN for `x0 < 0`, and the Gauss–Newton step from
/// `x0 = 4` lands deep in the NaN region.
struct LogFit {
    nan_evaluations: usize,
}

impl Residuals for LogFit {
    fn len(&self) -> usize {
        2
    }
    fn residuals(&mut self, x: &[f64], r: &mut [f64]) {
        r[0] = x[0].ln() - 0.01f64.ln();
        r[1] = x[1] - 1.0;
        if !r[0].is_finite() {
            self.nan_evaluations += 1;
        }
    }
    fn jacobian(&mut self, x: &[f64], jac: &mut DMatrix<f64>) {
        jac[(0, 0)] = 1.0 / x[0];
        jac[(1, 1)] = 1.0;
    }
}

#[test]
fn nan_residuals_in_part_of_the_domain_shrink_the_step() {
    let mut p = LogFit { nan_evaluations: 0 };
    let (lb, ub) = ([-5.0, -5.0], [5.0, 5.0]);
    let res = least_squares_trf(&mut p, &[4.0, 3.0], &lb, &ub, &TrfOptions::default()).unwrap();
    assert!(p.nan_evaluations > 0, "the test must visit the NaN region");
    assert!(res.x.iter().all(|v| v.is_finite()) && res.cost.is_finite());
    assert!(res.fun.iter().all(|v| v.is_finite()));
    for i in 0..2 {
        assert!(res.x[i] >= lb[i] && res.x[i] <= ub[i]);
    }
    assert!(res.status.converged(), "{:?}", res.status);
    assert!(
        (res.x[0] - 0.01).abs() < 1e-6 && (res.x[1] - 1.0).abs() < 1e-6,
        "{:?}",
        res.x
    );
}

#[test]
fn nan_jacobian_ends_at_the_best_point() {
    /// Rosenbrock whose Jacobian turns NaN on the third evaluation.
    struct Flaky {
        calls: usize,
    }
    impl Residuals for Flaky {
        fn len(&self) -> usize {
            2
        }
        fn residuals(&mut self, x: &[f64], r: &mut [f64]) {
            r[0] = 10.0 * (x[1] - x[0] * x[0]);
            r[1] = 1.0 - x[0];
        }
        fn jacobian(&mut self, x: &[f64], jac: &mut DMatrix<f64>) {
            self.calls += 1;
            jac[(0, 0)] = if self.calls >= 3 {
                f64::NAN
            } else {
                -20.0 * x[0]
            };
            jac[(0, 1)] = 10.0;
            jac[(1, 0)] = -1.0;
        }
    }
    let start_cost = 0.5 * (10.0f64 * (1.0 - 1.44)).powi(2) + 0.5 * 2.2f64.powi(2);
    let mut p = Flaky { calls: 0 };
    let res = least_squares_trf(
        &mut p,
        &[-1.2, 1.0],
        &[-2.0, -2.0],
        &[2.0, 2.0],
        &TrfOptions::default(),
    )
    .unwrap();
    assert_eq!(res.status, TrfStatus::NumericalFailure);
    assert_eq!(res.njev, 3);
    assert!(res.x.iter().all(|v| v.is_finite()));
    assert!(res.cost < start_cost, "{} vs {start_cost}", res.cost);
    let r = [10.0 * (res.x[1] - res.x[0] * res.x[0]), 1.0 - res.x[0]];
    assert_eq!(res.cost, 0.5 * (r[0] * r[0] + r[1] * r[1]));
}

#[test]
fn budget_exhaustion_is_reported() {
    let mut p = LogFit { nan_evaluations: 0 };
    let o = TrfOptions {
        max_nfev: Some(3),
        ..Default::default()
    };
    let res = least_squares_trf(&mut p, &[4.0, 3.0], &[-5.0, -5.0], &[5.0, 5.0], &o).unwrap();
    assert_eq!(res.status, TrfStatus::MaxEvaluations);
    assert_eq!(res.nfev, 3);
}

/// A problem with no residuals at all.
struct Empty;

impl Residuals for Empty {
    fn len(&self) -> usize {
        0
    }
    fn residuals(&mut self, _x: &[f64], _r: &mut [f64]) {}
    fn jacobian(&mut self, _x: &[f64], _jac: &mut DMatrix<f64>) {}
}

/// The column-chunked gradient splits the Jacobian into chunks of `8 · m` entries, and
/// `chunks(0)` panics. No residuals is a zero cost at the start.
#[test]
fn no_residuals_is_a_zero_cost_not_a_panic() {
    let r = least_squares_trf(
        &mut Empty,
        &[0.5, -0.25],
        &[-1.0, -1.0],
        &[1.0, 1.0],
        &TrfOptions::default(),
    )
    .unwrap();
    assert_eq!(r.cost, 0.0);
    assert!(r.x.iter().all(|v| v.is_finite()));
    assert!(
        (r.x[0] - 0.5).abs() < 1e-9 && (r.x[1] + 0.25).abs() < 1e-9,
        "{:?}",
        r.x
    );
}
