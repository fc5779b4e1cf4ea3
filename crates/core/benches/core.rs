//! Benchmarks of the core against the peer figures in BENCHMARKS.md.
//!
//! `cargo bench -p terrastride-core`

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{DMatrix, DVector};
use serde_json::Value;
use std::hint::black_box;
use terrastride_core::characteristics::PerCharacteristic;
use terrastride_core::dual_ekf::{
    CycleObservation, DualEkf, DualEkfConfig, Measurement, Objective,
};
use terrastride_core::ekf::kalman_update;
use terrastride_core::exp::exp_scaled;
use terrastride_core::fit::{FitData, fit_multistart, fit_trf};
use terrastride_core::gait_opt::{GaitSolveOptions, ObjectiveTerm, solve_gait, solve_gait_local};
use terrastride_core::model::{ModelForm, PowerLawModel};
use terrastride_core::trf::TrfOptions;

struct Case {
    p_mm: Vec<f64>,
    y: Vec<f64>,
    form: ModelForm,
    scipy_x: Vec<f64>,
}

fn load(name: &str) -> Case {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/fixtures/trf_case0.json"
    );
    let v: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let c = &v["characteristics"][name];
    let col = |k: &str| {
        c[k].as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect::<Vec<f64>>()
    };
    let (lh, sl, y) = (col("LH"), col("SL"), col("y"));
    let p_mm = lh.iter().zip(&sl).flat_map(|(a, b)| [*a, *b]).collect();
    let form = if c["inverse_model"].as_bool().unwrap() {
        ModelForm::Inverse
    } else {
        ModelForm::Direct
    };
    let scipy_x = c["scipy_trf_analytic"]["x"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    Case {
        p_mm,
        y,
        form,
        scipy_x,
    }
}

fn benches(c: &mut Criterion) {
    let res = load("resistance");
    let model = PowerLawModel::new(res.form, 2);
    let x0 = model.generic_start();
    c.bench_function("trf_fit_resistance_single_start", |b| {
        b.iter(|| {
            let data = FitData {
                n_gait: 2,
                p_mm: &res.p_mm,
                z: &res.y,
                sigma: None,
            };
            black_box(fit_trf(model, &data, None, &x0, &TrfOptions::default()).unwrap())
        })
    });
    c.bench_function("trf_fit_resistance_multistart", |b| {
        b.iter(|| {
            let data = FitData {
                n_gait: 2,
                p_mm: &res.p_mm,
                z: &res.y,
                sigma: None,
            };
            black_box(fit_multistart(model, &data, None, &x0, 25, &TrfOptions::default()).unwrap())
        })
    });

    let cases = [load("resistance"), load("sinkage"), load("slippage")];
    let weights = [1.0, 3.0, 2.0];
    let terms: Vec<ObjectiveTerm<'_>> = cases
        .iter()
        .zip(weights)
        .map(|(k, w)| ObjectiveTerm {
            model: PowerLawModel::new(k.form, 2),
            theta: &k.scipy_x,
            weight: w,
        })
        .collect();
    c.bench_function("gait_solve_canonical_local", |b| {
        b.iter(|| {
            black_box(
                solve_gait_local(
                    &terms,
                    &[35.0, 260.0],
                    &[20.0, 20.0],
                    &[50.0, 500.0],
                    &TrfOptions::default(),
                )
                .unwrap(),
            )
        })
    });
    c.bench_function("gait_solve_canonical_grid_and_refine", |b| {
        b.iter(|| {
            black_box(
                solve_gait(
                    &terms,
                    &[20.0, 20.0],
                    &[50.0, 500.0],
                    &GaitSolveOptions::default(),
                )
                .unwrap(),
            )
        })
    });

    // The powers of one residual evaluation of the resistance fit, 60 of them (`P^a` for the
    // 30 rows' L_H and S_L), by the platform's `exp` one call at a time and by the core's
    // vectorised `exp_scaled` (module `exp`).
    let ln_p: Vec<f64> = res.p_mm.iter().map(|v| v.ln()).collect();
    let mut powers = vec![0.0; ln_p.len()];
    c.bench_function("powers_60_platform_exp", |b| {
        b.iter(|| {
            for (o, &l) in powers.iter_mut().zip(black_box(&ln_p)) {
                *o = (1.3 * l).exp();
            }
            black_box(&powers);
        })
    });
    c.bench_function("powers_60_core_exp_scaled", |b| {
        b.iter(|| {
            exp_scaled(1.3, black_box(&ln_p), &mut powers);
            black_box(&powers);
        })
    });

    let x = DVector::from_vec(vec![0.02, 1.3, 0.001, 1.1, 0.5]);
    let p = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 0.5, 0.2, 0.3, 2.0]));
    let h = DMatrix::from_row_slice(1, 5, &[0.3, -0.2, 0.5, 0.1, 1.0]);
    let r = DMatrix::from_element(1, 1, 0.01);
    let y = DVector::from_vec(vec![0.05]);
    c.bench_function("ekf_update_5_state_scalar", |b| {
        b.iter(|| black_box(kalman_update(&x, &p, &y, &h, &r).unwrap()))
    });

    // A whole Dual EKF cycle in steady state: window full, three characteristics (and, for
    // the `cot` objective, the cost of transport with its stack and trend).
    for (window, with_cot) in [(30usize, false), (60, false), (60, true)] {
        let direct = PowerLawModel::new(ModelForm::Direct, 2);
        let inverse = PowerLawModel::new(ModelForm::Inverse, 2);
        let weights = PerCharacteristic {
            slippage: 2.0,
            sinkage: 3.0,
            resistance: 1.0,
        };
        let mut cfg = DualEkfConfig::new(
            vec![20.0, 20.0],
            vec![50.0, 240.0],
            if with_cot {
                Objective::Cot
            } else {
                Objective::Torque { weights }
            },
        )
        .unwrap();
        // The window the bench is named after (the default is 60; without this the `w30`
        // bench ran with a 60-row window that was still filling while it was measured).
        cfg.window = window;
        let mut filter = DualEkf::new(cfg, &[35.0, 130.0]).unwrap();
        let cot_for = |ch: &PerCharacteristic<Option<Measurement>>| {
            let v = |m: &Option<Measurement>| m.map_or(0.0, |m| m.value);
            with_cot.then(|| Measurement {
                value: 0.1
                    + 0.05 * (2.0 * v(&ch.slippage) + 3.0 * v(&ch.sinkage) + v(&ch.resistance)),
                sigma: None,
            })
        };
        let mut k = 0u64;
        let obs_for = |walked: &[f64], k: u64| {
            let wobble = 1.0 + 0.01 * ((k as f64) * 1.7).sin();
            let m = |v: f64| {
                Some(Measurement {
                    value: v * wobble,
                    sigma: None,
                })
            };
            PerCharacteristic {
                slippage: m(inverse.value(&[0.05, 0.8, 0.02, 0.9, 0.2], walked)),
                sinkage: m(direct.value(&[8.0, -0.6, 0.0005, 1.2, 0.3], walked)),
                resistance: m(direct.value(&[0.02, 1.3, 0.001, 1.1, 0.5], walked)),
            }
        };
        for _ in 0..window + 5 {
            let walked = filter.command_mm().to_vec();
            let ch = obs_for(&walked, k);
            filter.step(&CycleObservation {
                walked_mm: &walked,
                cot: cot_for(&ch),
                characteristics: ch,
            });
            k += 1;
        }
        let name = if with_cot { "cot" } else { "torque" };
        c.bench_function(&format!("dual_ekf_cycle_{name}_w{window}"), |b| {
            b.iter(|| {
                let walked = filter.command_mm().to_vec();
                let ch = obs_for(&walked, k);
                k += 1;
                black_box(filter.step(&CycleObservation {
                    walked_mm: &walked,
                    cot: cot_for(&ch),
                    characteristics: ch,
                }))
            })
        });
    }
}

criterion_group! {
    name = core;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(3));
    targets = benches
}
criterion_main!(core);
