//! Random bounded linear least squares: the TRF answer against brute-force active-set
//! enumeration (the problem is strictly convex, so the minimiser lies in the relative interior
//! of exactly one face, where the free variables solve an unconstrained least-squares problem).

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use terrastride_core::trf::{Residuals, TrfOptions, least_squares_trf};

#[derive(Debug)]
struct Linear {
    a: DMatrix<f64>,
    b: DVector<f64>,
}

impl Residuals for Linear {
    fn len(&self) -> usize {
        self.b.len()
    }
    fn residuals(&mut self, x: &[f64], r: &mut [f64]) {
        let ax = &self.a * DVector::from_column_slice(x);
        for (i, ri) in r.iter_mut().enumerate() {
            *ri = ax[i] - self.b[i];
        }
    }
    fn jacobian(&mut self, _x: &[f64], jac: &mut DMatrix<f64>) {
        jac.copy_from(&self.a);
    }
}

impl Linear {
    fn cost(&self, x: &[f64]) -> f64 {
        let r = &self.a * DVector::from_column_slice(x) - &self.b;
        0.5 * r.norm_squared()
    }

    /// Minimum of the cost over the box by enumerating which bound (if any) each variable is at.
    fn brute_force(&self, lb: &[f64], ub: &[f64]) -> f64 {
        let n = lb.len();
        let mut best = f64::INFINITY;
        for code in 0..3usize.pow(n as u32) {
            let mut state = Vec::with_capacity(n); // 0 free, 1 lower, 2 upper
            let mut c = code;
            for _ in 0..n {
                state.push(c % 3);
                c /= 3;
            }
            if (0..n).any(|i| {
                (state[i] == 1 && !lb[i].is_finite()) || (state[i] == 2 && !ub[i].is_finite())
            }) {
                continue;
            }
            let free: Vec<usize> = (0..n).filter(|&i| state[i] == 0).collect();
            let mut x = vec![0.0; n];
            for i in 0..n {
                x[i] = match state[i] {
                    1 => lb[i],
                    2 => ub[i],
                    _ => 0.0,
                };
            }
            if !free.is_empty() {
                let rhs = &self.b - &self.a * DVector::from_column_slice(&x);
                let af = self.a.select_columns(free.iter());
                let sol = af.svd(true, true).solve(&rhs, 1e-14).unwrap();
                for (k, &i) in free.iter().enumerate() {
                    x[i] = sol[k];
                }
                if free.iter().any(|&i| x[i] < lb[i] || x[i] > ub[i]) {
                    continue;
                }
            }
            best = best.min(self.cost(&x));
        }
        best
    }
}

/// A random problem: `m × n` matrix, right-hand side from a point `x_true` plus noise, bounds
/// placed around a shifted centre (so they contain or exclude the unconstrained solution),
/// sometimes infinite, and a start inside them.
fn problem() -> impl Strategy<Value = (Linear, Vec<f64>, Vec<f64>, Vec<f64>)> {
    (1usize..=4, 1usize..=4).prop_flat_map(|(n, extra)| {
        let m = n + extra;
        (
            prop::collection::vec(-1.0f64..1.0, m * n),
            prop::collection::vec(-2.0f64..2.0, n),
            prop::collection::vec(-0.3f64..0.3, m),
            prop::collection::vec(
                (
                    -1.5f64..1.5,
                    0.05f64..2.0,
                    0.05f64..2.0,
                    0u8..8,
                    0.0f64..1.0,
                ),
                n,
            ),
        )
            .prop_map(move |(a, x_true, noise, bnds)| {
                let a = DMatrix::from_column_slice(m, n, &a);
                let b =
                    &a * DVector::from_column_slice(&x_true) + DVector::from_column_slice(&noise);
                let mut lb = Vec::new();
                let mut ub = Vec::new();
                let mut x0 = Vec::new();
                for (i, &(shift, wl, wu, inf, u)) in bnds.iter().enumerate() {
                    let centre = x_true[i] + shift;
                    let l = if inf == 0 {
                        f64::NEG_INFINITY
                    } else {
                        centre - wl
                    };
                    let h = if inf == 1 { f64::INFINITY } else { centre + wu };
                    let lo = if l.is_finite() { l } else { centre - 3.0 };
                    let hi = if h.is_finite() { h } else { centre + 3.0 };
                    lb.push(l);
                    ub.push(h);
                    x0.push(lo + u * (hi - lo));
                }
                (Linear { a, b }, x0, lb, ub)
            })
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn linear_problems_reach_the_bounded_minimum((mut p, x0, lb, ub) in problem()) {
        // Well-conditioned problems only, so that the minimiser is unique.
        let sv = p.a.singular_values();
        prop_assume!(sv.min() > 0.05);
        let n = x0.len();
        let start = p.cost(&x0);
        // SciPy's default tolerances stop (by `gtol` on the Coleman–Li-scaled gradient) up to
        // ~1e-7 short of an active bound, as SciPy itself does: there, only check feasibility
        // and descent; the comparison with the exact minimum uses tight tolerances.
        let tight = TrfOptions { ftol: 1e-14, xtol: 1e-14, gtol: 1e-14, max_nfev: Some(2000) };
        for options in [TrfOptions::default(), tight.clone()] {
            let res = least_squares_trf(&mut p, &x0, &lb, &ub, &options).unwrap();
            for i in 0..n {
                prop_assert!(res.x[i] >= lb[i] && res.x[i] <= ub[i], "x {:?} outside [{:?}, {:?}]", res.x, lb, ub);
            }
            prop_assert!(res.cost <= start * (1.0 + 1e-12) + 1e-300, "cost {} > start {}", res.cost, start);
            prop_assert!(res.status.converged(), "{:?}", res.status);
        }
        let res = least_squares_trf(&mut p, &x0, &lb, &ub, &tight).unwrap();
        let best = p.brute_force(&lb, &ub);
        let scale = 0.5 * p.b.norm_squared();
        prop_assert!(
            (res.cost - best).abs() <= 1e-8 * best + 1e-12 * scale,
            "cost {} vs brute force {} (status {:?}, nfev {}, x {:?})", res.cost, best, res.status, res.nfev, res.x
        );
    }
}

/// A case proptest once found: with SciPy's default tolerances the `gtol` test (on the
/// Coleman–Li-scaled gradient) stops 2e-7 short of the active upper bound. SciPy 1.17 does
/// exactly the same: x = -0.20776993450483972, cost 0.005013791524809668, nfev 7, status 1.
#[test]
fn gtol_stops_short_of_an_active_bound_as_scipy_does() {
    let mut p = Linear {
        a: DMatrix::from_column_slice(2, 1, &[0.4463521845196038, -0.19300488443996242]),
        b: DVector::from_column_slice(&[0.0, 0.07787814216317414]),
    };
    let (lb, ub) = ([-0.8249384997327264], [-0.20776972440503727]);
    let res = least_squares_trf(&mut p, &lb, &lb, &ub, &TrfOptions::default()).unwrap();
    assert_eq!(res.status.code(), 1);
    assert_eq!(res.nfev, 7);
    assert!(
        (res.cost - 0.005013791524809668).abs() < 1e-15,
        "{}",
        res.cost
    );
    assert!(
        (res.x[0] - -0.20776993450483972).abs() < 1e-12,
        "{:?}",
        res.x
    );
    // Tight tolerances reach the bound (SciPy: cost 0.005013784359820638).
    let tight = TrfOptions {
        ftol: 1e-14,
        xtol: 1e-14,
        gtol: 1e-14,
        max_nfev: None,
    };
    let res = least_squares_trf(&mut p, &lb, &lb, &ub, &tight).unwrap();
    assert!(
        (res.cost - 0.005013784359820638).abs() < 1e-15,
        "{}",
        res.cost
    );
    assert_eq!(res.active_mask, vec![1]);
}
