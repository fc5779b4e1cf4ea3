//! The Cholesky-gain EKF against the closed-form Kalman filter on a linear model.

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng, rngs::SmallRng};
use terrastride_core::ekf::{Ekf, EkfError, kalman_update};

fn random_spd(rng: &mut SmallRng, n: usize, scale: f64) -> DMatrix<f64> {
    let a = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
    &a * a.transpose() * scale + DMatrix::identity(n, n) * (0.1 * scale)
}

/// Textbook Kalman filter with an explicit inverse, in the simple covariance form.
fn closed_form(
    x: &DVector<f64>,
    p: &DMatrix<f64>,
    z: &DVector<f64>,
    h: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> (DVector<f64>, DMatrix<f64>) {
    let s = h * p * h.transpose() + r;
    let k = p * h.transpose() * s.try_inverse().unwrap();
    let x_new = x + &k * (z - h * x);
    let p_new = (DMatrix::identity(x.len(), x.len()) - &k * h) * p;
    (x_new, p_new)
}

#[test]
fn cholesky_gain_matches_closed_form_kalman_filter() {
    let mut rng = SmallRng::seed_from_u64(7);
    for trial in 0..200 {
        let n = 1 + trial % 5;
        let m = 1 + trial % 3;
        let x = DVector::from_fn(n, |_, _| rng.random_range(-5.0..5.0));
        let p = random_spd(&mut rng, n, 2.0);
        let q = random_spd(&mut rng, n, 0.01);
        let h = DMatrix::from_fn(m, n, |_, _| rng.random_range(-2.0..2.0));
        let r = random_spd(&mut rng, m, 0.5);
        let z = DVector::from_fn(m, |_, _| rng.random_range(-5.0..5.0));
        // Run two cycles of predict + update on both.
        let mut f = Ekf::new(x.clone(), p.clone(), q.clone());
        let (mut xr, mut pr) = (x.clone(), p.clone());
        for _ in 0..2 {
            f.predict();
            pr += &q;
            let y = &z - &h * &f.x;
            f.update(&y, &h, &r).unwrap();
            let (x2, p2) = closed_form(&xr, &pr, &z, &h, &r);
            xr = x2;
            pr = p2;
        }
        let dx = (&f.x - &xr).amax() / xr.amax().max(1.0);
        let dp = (&f.p - &pr).amax() / pr.amax().max(1.0);
        assert!(
            dx < 1e-12 && dp < 1e-12,
            "trial {trial}: dx {dx:e}, dp {dp:e}"
        );
    }
}

#[test]
fn failed_factorisation_is_an_error_and_leaves_the_state() {
    let x = DVector::from_vec(vec![1.0, 2.0]);
    let p = DMatrix::zeros(2, 2);
    let h = DMatrix::identity(2, 2);
    let r = DMatrix::from_diagonal(&DVector::from_vec(vec![-1.0, 1.0])); // not PD
    let y = DVector::from_vec(vec![0.1, 0.1]);
    let mut f = Ekf::new(x.clone(), p.clone(), DMatrix::zeros(2, 2));
    assert_eq!(f.update(&y, &h, &r), Err(EkfError::NotPositiveDefinite));
    assert_eq!(f.x, x);
    assert_eq!(f.p, p);
}

#[test]
fn non_finite_inputs_are_refused() {
    let x = DVector::from_vec(vec![1.0]);
    let p = DMatrix::identity(1, 1);
    let h = DMatrix::identity(1, 1);
    let r = DMatrix::identity(1, 1);
    let y = DVector::from_vec(vec![f64::NAN]);
    assert!(matches!(
        kalman_update(&x, &p, &y, &h, &r),
        Err(EkfError::NonFinite { .. })
    ));
    let y = DVector::from_vec(vec![1.0]);
    let h = DMatrix::from_element(1, 1, f64::INFINITY);
    assert!(matches!(
        kalman_update(&x, &p, &y, &h, &r),
        Err(EkfError::NonFinite { .. })
    ));
}
