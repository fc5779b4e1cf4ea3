//! The Dual EKF on a synthetic plant. Characteristics are drawn from known power-law
//! models plus multiplicative Gaussian noise; the filter sees only the noisy measurements at
//! the gaits it walked. 20 seeds × 3 starts × 2 weightings, for each objective and noise level.
//!
//! Criteria: at 1 % noise, after 60 cycles the nominal gait is within 5 % of the
//! range of the true optimum in the median and 10 % in every run, and the objective gap at
//! cycle 40 is at most 2.5 %; at 3 % noise, the median is within 10 % at cycle 60 and the gap
//! at most 5 %. P error is the largest per-parameter error over the range.

use rand::{SeedableRng, rngs::SmallRng};
use rand_distr::{Distribution, Normal};
use terrastride_core::characteristics::PerCharacteristic;
use terrastride_core::dual_ekf::{
    CycleObservation, DualEkf, DualEkfConfig, Measurement, Objective,
};
use terrastride_core::model::{ModelForm, PowerLawModel};

const LOWER: [f64; 2] = [20.0, 20.0];
const UPPER: [f64; 2] = [50.0, 240.0];
const STARTS: [[f64; 2]; 3] = [[35.0, 130.0], [20.0, 20.0], [50.0, 240.0]];
const RESISTANCE: [f64; 5] = [0.02, 1.3, 0.001, 1.1, 0.5];
const SINKAGE: [f64; 5] = [8.0, -0.6, 0.0005, 1.2, 0.3];
const SLIPPAGE: [f64; 5] = [0.05, 0.8, 0.02, 0.9, 0.2];
/// (slippage, sinkage, resistance) weights: optimum inside the bounds, and on the L_H bound.
const WEIGHTINGS: [PerCharacteristic<f64>; 2] = [
    PerCharacteristic {
        slippage: 2.0,
        sinkage: 3.0,
        resistance: 1.0,
    },
    PerCharacteristic {
        slippage: 1.0,
        sinkage: 1.0,
        resistance: 3.0,
    },
];
const DIRECT: PowerLawModel = PowerLawModel::new(ModelForm::Direct, 2);
const INVERSE: PowerLawModel = PowerLawModel::new(ModelForm::Inverse, 2);

fn truth(p: &[f64]) -> PerCharacteristic<f64> {
    PerCharacteristic {
        slippage: INVERSE.value(&SLIPPAGE, p),
        sinkage: DIRECT.value(&SINKAGE, p),
        resistance: DIRECT.value(&RESISTANCE, p),
    }
}

fn weighted(w: &PerCharacteristic<f64>, p: &[f64]) -> f64 {
    let c = truth(p);
    w.slippage * c.slippage + w.sinkage * c.sinkage + w.resistance * c.resistance
}

/// The synthetic plant's true cost of transport: proportional to the weighted torques plus a
/// constant (current ∝ torque plus idle draw).
fn true_cot(w: &PerCharacteristic<f64>, p: &[f64]) -> f64 {
    0.05 * weighted(w, p) + 0.1
}

/// The true optimum by a fine grid (0.05 mm × 0.25 mm).
fn true_optimum(w: &PerCharacteristic<f64>) -> ([f64; 2], f64) {
    let mut best = ([0.0; 2], f64::INFINITY);
    for i in 0..=600 {
        for j in 0..=880 {
            let p = [LOWER[0] + 0.05 * i as f64, LOWER[1] + 0.25 * j as f64];
            let v = weighted(w, &p);
            if v < best.1 {
                best = (p, v);
            }
        }
    }
    best
}

struct Outcome {
    p_error_60: f64,
    gap_40: f64,
}

/// The filter's configuration: its defaults, or the short-trial excitation
/// ([`DualEkfConfig::with_fast_settling`]).
#[derive(Clone, Copy)]
enum Schedule {
    Default,
    FastSettling,
}

fn run(
    schedule: Schedule,
    objective_cot: bool,
    w: &PerCharacteristic<f64>,
    start: [f64; 2],
    noise: f64,
    seed: u64,
    opt: ([f64; 2], f64),
) -> Outcome {
    let objective = if objective_cot {
        Objective::Cot
    } else {
        Objective::Torque { weights: *w }
    };
    let mut cfg = DualEkfConfig::new(LOWER.to_vec(), UPPER.to_vec(), objective).unwrap();
    cfg.default_relative_sigma = noise;
    if let Schedule::FastSettling = schedule {
        cfg = cfg.with_fast_settling();
    }
    let mut filter = DualEkf::new(cfg, &start).unwrap();
    let mut rng = SmallRng::seed_from_u64(seed);
    let normal = Normal::new(0.0, noise).unwrap();
    let mut noisy = |v: f64| {
        Some(Measurement {
            value: v * (1.0 + normal.sample(&mut rng)),
            sigma: None,
        })
    };
    let mut walked = filter.command_mm().to_vec();
    let mut gap_40 = f64::NAN;
    for cycle in 1..=60 {
        let c = truth(&walked);
        let obs = CycleObservation {
            walked_mm: &walked,
            characteristics: PerCharacteristic {
                slippage: noisy(c.slippage),
                sinkage: noisy(c.sinkage),
                resistance: noisy(c.resistance),
            },
            cot: noisy(true_cot(w, &walked)),
        };
        let update = filter.step(&obs);
        for i in 0..2 {
            assert!(update.command_mm[i] >= LOWER[i] && update.command_mm[i] <= UPPER[i]);
            assert!(update.nominal_mm[i] >= LOWER[i] && update.nominal_mm[i] <= UPPER[i]);
        }
        if cycle == 40 {
            gap_40 = if objective_cot {
                let best = true_cot(w, &opt.0);
                (true_cot(w, &update.nominal_mm) - best) / best
            } else {
                (weighted(w, &update.nominal_mm) - opt.1) / opt.1
            };
        }
        walked = update.command_mm;
    }
    let nominal = filter.nominal_mm();
    let p_error_60 = (0..2)
        .map(|i| (nominal[i] - opt.0[i]).abs() / (UPPER[i] - LOWER[i]))
        .fold(0.0, f64::max);
    Outcome { p_error_60, gap_40 }
}

struct Campaign {
    median: f64,
    worst: f64,
    worst_gap: f64,
}

fn campaign(schedule: Schedule, objective_cot: bool, noise: f64) -> Campaign {
    let mut errors = Vec::new();
    let mut gaps = Vec::new();
    for (wi, w) in WEIGHTINGS.iter().enumerate() {
        let opt = true_optimum(w);
        let mut werr = Vec::new();
        for (si, start) in STARTS.iter().enumerate() {
            for seed in 0..20u64 {
                let o = run(
                    schedule,
                    objective_cot,
                    w,
                    *start,
                    noise,
                    1000 * wi as u64 + 100 * si as u64 + seed,
                    opt,
                );
                if o.p_error_60 > 0.10 || o.gap_40 > 0.025 {
                    eprintln!(
                        "  outlier: weighting {wi} start {start:?} seed {seed}: P error {:.2}%, gap at 40 {:.3}%",
                        100.0 * o.p_error_60,
                        100.0 * o.gap_40
                    );
                }
                werr.push(o.p_error_60);
                gaps.push(o.gap_40);
            }
        }
        werr.sort_by(f64::total_cmp);
        eprintln!(
            "objective {} noise {:.0}% weighting {wi} optimum ({:.2}, {:.2}) mm: P error at 60 median {:.2}% worst {:.2}%",
            if objective_cot { "cot" } else { "torque" },
            noise * 100.0,
            opt.0[0],
            opt.0[1],
            100.0 * werr[werr.len() / 2],
            100.0 * werr[werr.len() - 1]
        );
        errors.extend(werr);
    }
    errors.sort_by(f64::total_cmp);
    gaps.sort_by(f64::total_cmp);
    let c = Campaign {
        median: errors[errors.len() / 2],
        worst: errors[errors.len() - 1],
        worst_gap: gaps[gaps.len() - 1],
    };
    eprintln!(
        "objective {} noise {:.0}%: P error at 60 median {:.2}% worst {:.2}%; objective gap at 40 median {:.3}% worst {:.3}%",
        if objective_cot { "cot" } else { "torque" },
        noise * 100.0,
        100.0 * c.median,
        100.0 * c.worst,
        100.0 * gaps[gaps.len() / 2],
        100.0 * c.worst_gap
    );
    c
}

/// The criteria at 1 % noise: median P error at cycle 60 ≤ 5 % of the range, every
/// run ≤ 10 %, objective gap at cycle 40 ≤ 2.5 %.
fn assert_criteria_1pct(c: &Campaign) {
    assert!(
        c.median <= 0.05 && c.worst <= 0.10 && c.worst_gap <= 0.025,
        "median {} worst {} gap {}",
        c.median,
        c.worst,
        c.worst_gap
    );
}

/// The criteria at 3 % noise: median P error at cycle 60 ≤ 10 %, objective gap at
/// cycle 40 ≤ 5 % in every run.
fn assert_criteria_3pct(c: &Campaign) {
    assert!(
        c.median <= 0.10 && c.worst_gap <= 0.05,
        "median {} gap {}",
        c.median,
        c.worst_gap
    );
}

// The criteria, with the filter's defaults: a dither of 20 % of the range decaying by
// 0.97 per cycle to a 5 % floor, centred at the bounds, and a 40-cycle trend window (see the
// `dual_ekf` module docs, fix 3). Measured (median / worst P error at cycle 60,
// worst objective gap at cycle 40): torque 1 %: 1.2 / 5.8 / 0.09 %; torque 3 %: 3.5 / 17 /
// 1.7 %; cot 1 %: 2.2 / 9.2 / 0.86 %; cot 3 %: 7.6 / 27 / 1.5 %. The thin margin is the cot
// worst case at 1 % noise (9.2 % against 10 %). The campaigns are deterministic (fixed
// seeds, `SmallRng`): a change that moves them is a change of the filter's arithmetic, to be
// re-measured, not noise.

#[test]
fn torque_1pct_meets_the_criteria() {
    assert_criteria_1pct(&campaign(Schedule::Default, false, 0.01));
}

#[test]
fn torque_3pct_meets_the_criteria() {
    assert_criteria_3pct(&campaign(Schedule::Default, false, 0.03));
}

#[test]
fn cot_1pct_meets_the_criteria() {
    assert_criteria_1pct(&campaign(Schedule::Default, true, 0.01));
}

#[test]
fn cot_3pct_meets_the_criteria() {
    assert_criteria_3pct(&campaign(Schedule::Default, true, 0.03));
}

// The short-trial schedule explores less: it settles sooner on the simulated robot but its
// worst case misses the criteria (torque 1 %: worst 12.95 %, frozen in the (20, 20) mm
// corner by the reflected dither). What it does meet is guarded here.

#[test]
fn fast_settling_torque_1pct_meets_the_median_and_gap_criteria() {
    let c = campaign(Schedule::FastSettling, false, 0.01);
    assert!(c.median <= 0.05, "median P error {}", c.median);
    assert!(
        c.worst_gap <= 0.025,
        "worst objective gap at cycle 40: {}",
        c.worst_gap
    );
}
