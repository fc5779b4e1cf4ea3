//! The bounded TRF solver against SciPy's `least_squares(method="trf")` on the project's
//! oracle fixture (three terrain characteristics, `tests/fixtures/trf_case0.json`).

use nalgebra::DMatrix;
use serde_json::Value;
use terrastride_core::trf::{Residuals, TrfOptions, least_squares_trf};

/// `C(P; θ) = θ0·LH^θ1 + θ2·SL^θ3 + θ4`, residuals `C − y` (or `1/C − y`), unweighted.
struct PowerLawFit {
    ln_lh: Vec<f64>,
    ln_sl: Vec<f64>,
    y: Vec<f64>,
    inverse: bool,
    // Cached at the last residual evaluation, reused by the Jacobian.
    x_cached: [f64; 5],
    lh_pow: Vec<f64>,
    sl_pow: Vec<f64>,
    c: Vec<f64>,
}

impl PowerLawFit {
    fn new(lh: &[f64], sl: &[f64], y: &[f64], inverse: bool) -> Self {
        let m = y.len();
        Self {
            ln_lh: lh.iter().map(|v| v.ln()).collect(),
            ln_sl: sl.iter().map(|v| v.ln()).collect(),
            y: y.to_vec(),
            inverse,
            x_cached: [f64::NAN; 5],
            lh_pow: vec![0.0; m],
            sl_pow: vec![0.0; m],
            c: vec![0.0; m],
        }
    }

    fn update(&mut self, x: &[f64]) {
        if x == self.x_cached {
            return;
        }
        self.x_cached.copy_from_slice(x);
        for i in 0..self.y.len() {
            self.lh_pow[i] = (x[1] * self.ln_lh[i]).exp();
            self.sl_pow[i] = (x[3] * self.ln_sl[i]).exp();
            self.c[i] = x[0] * self.lh_pow[i] + x[2] * self.sl_pow[i] + x[4];
        }
    }
}

impl Residuals for PowerLawFit {
    fn len(&self) -> usize {
        self.y.len()
    }

    fn residuals(&mut self, x: &[f64], r: &mut [f64]) {
        self.update(x);
        for ((ri, &c), &y) in r.iter_mut().zip(&self.c).zip(&self.y) {
            *ri = if self.inverse { 1.0 / c } else { c } - y;
        }
    }

    fn jacobian(&mut self, x: &[f64], jac: &mut DMatrix<f64>) {
        self.update(x);
        for i in 0..self.y.len() {
            let (a, b) = (self.lh_pow[i], self.sl_pow[i]);
            let row = [
                a,
                x[0] * a * self.ln_lh[i],
                b,
                x[2] * b * self.ln_sl[i],
                1.0,
            ];
            let k = if self.inverse {
                -1.0 / (self.c[i] * self.c[i])
            } else {
                1.0
            };
            for (j, v) in row.iter().enumerate() {
                jac[(i, j)] = k * v;
            }
        }
    }
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

/// A faithful port takes SciPy's steps up to rounding: evaluation counts within 10 % (or 2).
/// (The generous bound below is the contract; this one is the port's fingerprint.)
fn assert_same_path(name: &str, nfev: usize, sp_nfev: usize, status: i32, sp: &Value) {
    assert!(
        nfev <= 2 * sp_nfev + 10,
        "{name}: nfev {nfev} vs scipy {sp_nfev}"
    );
    assert!(
        nfev.abs_diff(sp_nfev) <= (sp_nfev / 10).max(2),
        "{name}: nfev {nfev} vs scipy {sp_nfev}"
    );
    assert_eq!(
        i64::from(status),
        sp["status"].as_i64().unwrap(),
        "{name}: status"
    );
}

fn fixture() -> Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/fixtures/trf_case0.json"
    );
    serde_json::from_str(&std::fs::read_to_string(path).expect("fixture")).expect("json")
}

fn model_cost(fit: &mut PowerLawFit, x: &[f64]) -> f64 {
    let mut r = vec![0.0; fit.len()];
    fit.residuals(x, &mut r);
    0.5 * r.iter().map(|v| v * v).sum::<f64>()
}

#[test]
fn residual_convention_reproduces_scipy_cost() {
    let fx = fixture();
    for (name, ch) in fx["characteristics"].as_object().unwrap() {
        let mut fit = PowerLawFit::new(
            &floats(&ch["LH"]),
            &floats(&ch["SL"]),
            &floats(&ch["y"]),
            ch["inverse_model"].as_bool().unwrap(),
        );
        let sp = &ch["scipy_trf_analytic"];
        let cost = model_cost(&mut fit, &floats(&sp["x"]));
        let want = sp["cost"].as_f64().unwrap();
        assert!(
            (cost - want).abs() <= 1e-12 * want,
            "{name}: {cost} vs {want}"
        );
    }
}

#[test]
fn matches_scipy_on_the_three_characteristics() {
    let fx = fixture();
    let (x0, lb, ub) = (floats(&fx["x0"]), floats(&fx["lb"]), floats(&fx["ub"]));
    let mut report = String::new();
    for (name, ch) in fx["characteristics"].as_object().unwrap() {
        let mut fit = PowerLawFit::new(
            &floats(&ch["LH"]),
            &floats(&ch["SL"]),
            &floats(&ch["y"]),
            ch["inverse_model"].as_bool().unwrap(),
        );
        let sp = &ch["scipy_trf_analytic"];
        let sp_cost = sp["cost"].as_f64().unwrap();
        let sp_nfev = sp["nfev"].as_u64().unwrap() as usize;
        let sp_x = floats(&sp["x"]);

        let res = least_squares_trf(&mut fit, &x0, &lb, &ub, &TrfOptions::default()).unwrap();
        report += &format!(
            "{name}: cost {:.12e} (scipy {:.12e}), nfev {} (scipy {}), njev {} (scipy {}), status {:?} (scipy {})\n",
            res.cost, sp_cost, res.nfev, sp_nfev, res.njev, sp["njev"], res.status, sp["status"]
        );
        assert!(res.status.converged(), "{name}: {:?}", res.status);
        assert!(
            res.cost <= sp_cost * (1.0 + 1e-6),
            "{name}: cost {} > scipy {}",
            res.cost,
            sp_cost
        );
        assert_same_path(name, res.nfev, sp_nfev, res.status.code(), sp);
        for i in 0..x0.len() {
            assert!(res.x[i] >= lb[i] && res.x[i] <= ub[i]);
        }
        // The reported cost is the cost at the reported x.
        assert_eq!(res.cost, model_cost(&mut fit, &res.x));
        // Same minimum: parameters agree with SciPy's to the fit's conditioning.
        for (a, b) in res.x.iter().zip(&sp_x) {
            assert!(
                (a - b).abs() <= 1e-3 * b.abs().max(1e-2),
                "{name}: x {:?} vs scipy {:?}",
                res.x,
                sp_x
            );
        }
    }
    println!("{report}");
}

// ---------------------------------------------------------------------------------------------
// More oracles: tests/fixtures/trf_more.json (generated by tests/fixtures/trf_more_gen.py; the
// script's text is also in the fixture's "generator" field).

/// The problems of `trf_more_gen.py`, residuals and analytic Jacobians as there.
struct Kind {
    kind: String,
    data: Value,
}

impl Kind {
    fn col(&self, key: &str) -> Vec<f64> {
        floats(&self.data[key])
    }
}

impl Residuals for Kind {
    fn len(&self) -> usize {
        match self.kind.as_str() {
            "rosenbrock" => 2,
            "exp_decay" => self.data["t"].as_array().unwrap().len(),
            "circle" => self.data["px"].as_array().unwrap().len(),
            "underdetermined" => 1,
            k => panic!("unknown kind {k}"),
        }
    }

    fn residuals(&mut self, x: &[f64], r: &mut [f64]) {
        match self.kind.as_str() {
            "rosenbrock" => {
                r[0] = 10.0 * (x[1] - x[0] * x[0]);
                r[1] = 1.0 - x[0];
            }
            "exp_decay" => {
                for ((ri, t), y) in r.iter_mut().zip(self.col("t")).zip(self.col("y")) {
                    *ri = x[0] * (-x[1] * t).exp() + x[2] - y;
                }
            }
            "circle" => {
                for ((ri, px), py) in r.iter_mut().zip(self.col("px")).zip(self.col("py")) {
                    *ri = (px - x[0]).hypot(py - x[1]) - x[2];
                }
            }
            "underdetermined" => r[0] = x[0] + 2.0 * x[1] - 1.5 + 0.3 * x[0] * x[1],
            k => panic!("unknown kind {k}"),
        }
    }

    fn jacobian(&mut self, x: &[f64], jac: &mut DMatrix<f64>) {
        match self.kind.as_str() {
            "rosenbrock" => {
                jac[(0, 0)] = -20.0 * x[0];
                jac[(0, 1)] = 10.0;
                jac[(1, 0)] = -1.0;
                jac[(1, 1)] = 0.0;
            }
            "exp_decay" => {
                for (i, t) in self.col("t").into_iter().enumerate() {
                    let e = (-x[1] * t).exp();
                    jac[(i, 0)] = e;
                    jac[(i, 1)] = -x[0] * t * e;
                    jac[(i, 2)] = 1.0;
                }
            }
            "circle" => {
                for (i, (px, py)) in self.col("px").into_iter().zip(self.col("py")).enumerate() {
                    let h = (px - x[0]).hypot(py - x[1]);
                    jac[(i, 0)] = -(px - x[0]) / h;
                    jac[(i, 1)] = -(py - x[1]) / h;
                    jac[(i, 2)] = -1.0;
                }
            }
            "underdetermined" => {
                jac[(0, 0)] = 1.0 + 0.3 * x[1];
                jac[(0, 1)] = 2.0 + 0.3 * x[0];
            }
            k => panic!("unknown kind {k}"),
        }
    }
}

/// Bounds with `null` meaning infinite.
fn bounds(v: &Value, infinity: f64) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap_or(infinity))
        .collect()
}

#[test]
fn matches_scipy_on_more_problems() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/fixtures/trf_more.json"
    );
    let fx: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    assert!(fx["generator"].as_str().unwrap().contains("least_squares"));
    let problems = fx["problems"].as_array().unwrap();
    assert!(problems.len() >= 5);
    let mut report = String::new();
    for p in problems {
        let name = p["name"].as_str().unwrap();
        let mut problem = Kind {
            kind: p["kind"].as_str().unwrap().to_string(),
            data: p["data"].clone(),
        };
        let x0 = floats(&p["x0"]);
        let lb = bounds(&p["lb"], f64::NEG_INFINITY);
        let ub = bounds(&p["ub"], f64::INFINITY);
        let sp = &p["scipy"];
        let sp_cost = sp["cost"].as_f64().unwrap();
        let sp_nfev = sp["nfev"].as_u64().unwrap() as usize;
        let sp_mask: Vec<i8> = sp["active_mask"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_i64().unwrap() as i8)
            .collect();

        let res = least_squares_trf(&mut problem, &x0, &lb, &ub, &TrfOptions::default()).unwrap();
        report += &format!(
            "{name}: cost {:.12e} (scipy {:.12e}), nfev {} (scipy {}), status {} (scipy {}), mask {:?}\n",
            res.cost,
            sp_cost,
            res.nfev,
            sp_nfev,
            res.status.code(),
            sp["status"],
            res.active_mask
        );
        assert!(res.status.converged(), "{name}: {:?}", res.status);
        assert!(
            (res.cost - sp_cost).abs() <= 1e-6 * sp_cost + 1e-14,
            "{name}: cost {} vs scipy {}",
            res.cost,
            sp_cost
        );
        assert_eq!(res.active_mask, sp_mask, "{name}");
        assert_same_path(name, res.nfev, sp_nfev, res.status.code(), sp);
        for i in 0..x0.len() {
            assert!(
                res.x[i] >= lb[i] && res.x[i] <= ub[i],
                "{name}: x {:?}",
                res.x
            );
        }
    }
    println!("{report}");
}
