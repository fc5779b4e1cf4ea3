//! Parameter study of the Dual EKF on the synthetic plant of
//! `tests/dual_ekf_synthetic.rs` (developer tool).
//! `TS_<FIELD>=value cargo run --release -p terrastride-core --example tune -- noise seeds`
use terrastride_core::characteristics::PerCharacteristic;
use terrastride_core::dual_ekf::{
    CycleObservation, DualEkf, DualEkfConfig, GaitCorrection, Measurement, Objective,
};
use terrastride_core::model::{ModelForm, PowerLawModel};

fn env(name: &str, default: f64) -> f64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() {
    let mut args = std::env::args().skip(1);
    let noise: f64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(0.01);
    let seeds: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(8);
    let d = PowerLawModel::new(ModelForm::Direct, 2);
    let inv = PowerLawModel::new(ModelForm::Inverse, 2);
    let truth = |p: &[f64]| {
        (
            inv.value(&[0.05, 0.8, 0.02, 0.9, 0.2], p),
            d.value(&[8.0, -0.6, 0.0005, 1.2, 0.3], p),
            d.value(&[0.02, 1.3, 0.001, 1.1, 0.5], p),
        )
    };
    let ws = [
        (2.0, 3.0, 1.0, [30.15, 77.75]),
        (1.0, 1.0, 3.0, [20.0, 48.5]),
    ];
    let mut errs = vec![];
    let mut gaps = vec![];
    for (wi, &(ws_, wk, wr, opt)) in ws.iter().enumerate() {
        let j = |p: &[f64]| {
            let (s, k, r) = truth(p);
            ws_ * s + wk * k + wr * r
        };
        for start in [[35.0, 130.0], [20.0, 20.0], [50.0, 240.0]] {
            for seed in 0..seeds {
                let weights = PerCharacteristic {
                    slippage: ws_,
                    sinkage: wk,
                    resistance: wr,
                };
                let mut cfg = DualEkfConfig::new(
                    vec![20.0, 20.0],
                    vec![50.0, 240.0],
                    Objective::Torque { weights },
                )
                .unwrap();
                cfg.default_relative_sigma = noise;
                cfg.window = env("TS_WINDOW", cfg.window as f64) as usize;
                cfg.gait_process_fraction = env("TS_GAIT_Q", cfg.gait_process_fraction);
                cfg.gait_measurement_fraction = env("TS_GAIT_R", cfg.gait_measurement_fraction);
                cfg.dither_floor = env("TS_DITHER_FLOOR", cfg.dither_floor);
                cfg.prior_sd_fraction = env("TS_PRIOR_SD", cfg.prior_sd_fraction);
                cfg.model_process_fraction = env("TS_MODEL_Q", cfg.model_process_fraction);
                if env("TS_MODEL_PRED", 0.0) > 0.0 {
                    cfg.correction = GaitCorrection::ModelPrediction;
                }
                let mut f = DualEkf::new(cfg, &start).unwrap();
                let mut state =
                    0x9E3779B97F4A7C15u64 ^ (seed * 7919 + wi as u64 * 31 + start[0] as u64);
                let mut gauss = move || {
                    let mut u = || {
                        state ^= state << 13;
                        state ^= state >> 7;
                        state ^= state << 17;
                        (state >> 11) as f64 / (1u64 << 53) as f64
                    };
                    (-2.0 * u().max(1e-300).ln()).sqrt() * (2.0 * std::f64::consts::PI * u()).cos()
                };
                let mut walked = f.command_mm().to_vec();
                let mut gap = 0.0;
                for cycle in 1..=60 {
                    let (s, k, r) = truth(&walked);
                    let mut m = |v: f64| {
                        Some(Measurement {
                            value: v * (1.0 + noise * gauss()),
                            sigma: None,
                        })
                    };
                    let ch = PerCharacteristic {
                        slippage: m(s),
                        sinkage: m(k),
                        resistance: m(r),
                    };
                    let u = f.step(&CycleObservation {
                        walked_mm: &walked,
                        characteristics: ch,
                        cot: None,
                    });
                    if cycle == 40 {
                        gap = (j(&u.nominal_mm) - j(&opt)) / j(&opt);
                    }
                    walked = u.command_mm;
                }
                let n = f.nominal_mm();
                let e = ((n[0] - opt[0]).abs() / 30.0).max((n[1] - opt[1]).abs() / 220.0);
                errs.push(e);
                gaps.push(gap);
                if e > 0.1 {
                    eprintln!(
                        "  w{wi} start {start:?} seed {seed}: err {:.1}% nominal ({:.1}, {:.1})",
                        e * 100.0,
                        n[0],
                        n[1]
                    );
                }
            }
        }
    }
    errs.sort_by(f64::total_cmp);
    gaps.sort_by(f64::total_cmp);
    println!(
        "median {:.2}%  p90 {:.2}%  worst {:.2}%  gap40 worst {:.3}%",
        errs[errs.len() / 2] * 100.0,
        errs[errs.len() * 9 / 10] * 100.0,
        errs[errs.len() - 1] * 100.0,
        gaps[gaps.len() - 1] * 100.0
    );
}
