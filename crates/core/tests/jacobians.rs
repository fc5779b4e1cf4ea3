//! Every complex-step Jacobian against central differences and the closed form, at zero,
//! tiny and random points (manif's discipline).

use proptest::prelude::*;
use terrastride_core::complex_step::central_difference;
use terrastride_core::model::{ModelForm, PowerLawModel};

fn close(a: f64, b: f64, rel: f64, abs: f64) -> bool {
    (a - b).abs() <= abs + rel * a.abs().max(b.abs())
}

/// Central differences carry a rounding error of about `ε·|C|/h`; allow a margin over it.
fn fd_abs_tolerance(c: f64, x: &[f64]) -> f64 {
    let h_min = x
        .iter()
        .map(|v| 1e-6 * v.abs().max(1e-3))
        .fold(f64::INFINITY, f64::min);
    100.0 * f64::EPSILON * c.abs() / h_min
}

fn check_point(form: ModelForm, theta: &[f64], p: &[f64], fd_rel: f64) {
    let model = PowerLawModel::new(form, p.len());
    let c = model.value(theta, p);
    let nt = model.n_params();
    let (mut cs, mut an, mut fd) = (vec![0.0; nt], vec![0.0; nt], vec![0.0; nt]);
    model.jacobian_theta(theta, p, &mut cs);
    model.jacobian_theta_analytic(theta, p, &mut an);
    central_difference(theta, |t| model.value(t, p), &mut fd);
    let scale = cs
        .iter()
        .chain(&an)
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(1e-300);
    for j in 0..nt {
        assert!(
            close(cs[j], an[j], 1e-12, 1e-14 * scale),
            "dθ{j}: cs {} vs analytic {} at θ={theta:?} P={p:?}",
            cs[j],
            an[j]
        );
        assert!(
            close(
                cs[j],
                fd[j],
                fd_rel,
                1e-7 * scale + fd_abs_tolerance(c, theta)
            ),
            "dθ{j}: cs {} vs fd {} at θ={theta:?} P={p:?}",
            cs[j],
            fd[j]
        );
    }
    let n = p.len();
    let (mut cs, mut an, mut fd) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    model.jacobian_p(theta, p, &mut cs);
    model.jacobian_p_analytic(theta, p, &mut an);
    central_difference(p, |pp| model.value(theta, pp), &mut fd);
    let scale = cs
        .iter()
        .chain(&an)
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(1e-300);
    for i in 0..n {
        assert!(
            close(cs[i], an[i], 1e-11, 1e-14 * scale),
            "dP{i}: cs {} vs analytic {}",
            cs[i],
            an[i]
        );
        assert!(
            close(cs[i], fd[i], fd_rel, 1e-7 * scale + fd_abs_tolerance(c, p)),
            "dP{i}: cs {} vs fd {}",
            cs[i],
            fd[i]
        );
    }
}

#[test]
fn jacobians_at_zero_parameters() {
    // θ = 0 except the offset (the inverse form needs S ≠ 0).
    check_point(
        ModelForm::Direct,
        &[0.0, 0.0, 0.0, 0.0, 0.0],
        &[30.0, 120.0],
        1e-6,
    );
    check_point(
        ModelForm::Inverse,
        &[0.0, 0.0, 0.0, 0.0, 1.0],
        &[30.0, 120.0],
        1e-6,
    );
}

#[test]
fn jacobians_at_tiny_parameters_and_gaits() {
    check_point(
        ModelForm::Direct,
        &[1e-9, 1e-9, 1e-9, -1e-9, 1e-9],
        &[1e-3, 2e-3],
        1e-5,
    );
    check_point(
        ModelForm::Inverse,
        &[1e-6, 1e-6, 1e-6, 1e-6, 1e-3],
        &[1e-2, 1e-3],
        1e-5,
    );
}

#[test]
fn jacobians_at_the_oracle_truths() {
    check_point(
        ModelForm::Direct,
        &[0.02, 1.3, 0.001, 1.1, 0.5],
        &[26.8, 430.3],
        1e-6,
    );
    check_point(
        ModelForm::Direct,
        &[8.0, -0.6, 0.0005, 1.2, 0.3],
        &[48.2, 22.4],
        1e-6,
    );
    check_point(
        ModelForm::Inverse,
        &[0.05, 0.8, 0.02, 0.9, 0.2],
        &[22.4, 151.4],
        1e-6,
    );
}

#[test]
fn complex_step_is_exact_where_finite_differences_are_not() {
    // A steep exponent: central differences lose digits, the complex step does not.
    let model = PowerLawModel::new(ModelForm::Direct, 1);
    let theta = [1.0, -3.0, 0.0];
    let p = [20.0];
    let mut cs = [0.0];
    model.jacobian_p(&theta, &p, &mut cs);
    let exact = -3.0 * 20f64.powf(-4.0);
    assert!(
        (cs[0] - exact).abs() <= 1e-15 * exact.abs(),
        "{} vs {}",
        cs[0],
        exact
    );
}

proptest! {
    #[test]
    fn jacobians_at_random_points(
        a1 in 0.0f64..10.0, e1 in -3.0f64..3.0, a2 in 0.0f64..10.0, e2 in -3.0f64..3.0,
        a3 in 0.0f64..10.0, e3 in -3.0f64..3.0, a0 in 0.1f64..10.0,
        p1 in 20.0f64..50.0, p2 in 20.0f64..500.0, p3 in 0.5f64..3.0,
        inverse in any::<bool>(),
    ) {
        let form = if inverse { ModelForm::Inverse } else { ModelForm::Direct };
        check_point(form, &[a1, e1, a2, e2, a3, e3, a0], &[p1, p2, p3], 2e-5);
    }
}
