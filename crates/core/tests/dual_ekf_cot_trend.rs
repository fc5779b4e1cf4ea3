//! The `cot` objective finds an interior optimum that no non-negative stack of the
//! separable, monotone power-law models can place.
//!
//! The synthetic plant's characteristics are power laws (as in `dual_ekf_synthetic.rs`), all
//! rising with L_H, but its cost of transport has its own shape, like the simulated carpet's: convex in L_H with
//! the minimum inside the bounds (L_H = 32 mm), falling as 1/S_L (minimum on the S_L bound).
//! The filter sees only noisy measurements at the gaits it walked. Measured over these 12
//! seeds after 45 cycles with the filter's defaults: without the trend the median
//! gap to the optimum is 0.92 % and one seed ends on the L_H bound (9.8 %); with it the
//! median is below 0.01 %, the worst 0.05 %, and no seed stays on the bound. (With the
//! reflected dither, `DitherAtBound::Reflect`, it was 3.2 % and 4 seeds on the bound without
//! the trend, 0.24 % and one seed with it.) Which seeds the plain stack leaves on the bound
//! moves with the rounding of the fits, so the test asserts the medians and the trend's worst
//! case.

use rand::{SeedableRng, rngs::SmallRng};
use rand_distr::{Distribution, Normal};
use terrastride_core::characteristics::PerCharacteristic;
use terrastride_core::dual_ekf::{
    CycleObservation, DualEkf, DualEkfConfig, Measurement, Objective,
};
use terrastride_core::model::{ModelForm, PowerLawModel};

const LOWER: [f64; 2] = [20.0, 60.0];
const UPPER: [f64; 2] = [50.0, 195.0];
const START: [f64; 2] = [35.0, 80.0];
const RESISTANCE: [f64; 5] = [0.02, 1.3, 0.001, 1.1, 0.5];
// Every characteristic rises with L_H (slippage through its inverse model), so no
// non-negative combination of them, or of a power law of c_T, turns back up inside the bounds.
const SINKAGE: [f64; 5] = [8.0, 0.6, 0.0005, 1.2, 0.3];
const SLIPPAGE: [f64; 5] = [0.5, -0.8, 0.02, 0.9, 0.2];
const DIRECT: PowerLawModel = PowerLawModel::new(ModelForm::Direct, 2);
const INVERSE: PowerLawModel = PowerLawModel::new(ModelForm::Inverse, 2);
/// Where the true cost of transport is lowest, mm.
const OPTIMUM: [f64; 2] = [32.0, 195.0];

fn true_cot(p: &[f64]) -> f64 {
    // 1 + 10 % at L_H 20 mm (S_L = 195 mm), rising again toward 50 mm, like the carpet.
    let u = (p[0] - OPTIMUM[0]) / 12.0;
    3.0 + 0.6 * u * u + 600.0 / p[1]
}

/// Gap of the nominal gait after `cycles` to the true optimum, relative.
fn gap_after(with_trend: bool, seed: u64, cycles: usize) -> (f64, Vec<f64>) {
    let mut cfg = DualEkfConfig::new(LOWER.to_vec(), UPPER.to_vec(), Objective::Cot).unwrap();
    if !with_trend {
        cfg.trend_window = 0;
    }
    cfg.default_relative_sigma = 0.02;
    let mut filter = DualEkf::new(cfg, &START).unwrap();
    let mut rng = SmallRng::seed_from_u64(seed);
    let normal = Normal::new(0.0, 0.02).unwrap();
    let mut noisy = |v: f64| {
        Some(Measurement {
            value: v * (1.0 + normal.sample(&mut rng)),
            sigma: None,
        })
    };
    let mut walked = filter.command_mm().to_vec();
    for _ in 0..cycles {
        let obs = CycleObservation {
            walked_mm: &walked,
            characteristics: PerCharacteristic {
                slippage: noisy(INVERSE.value(&SLIPPAGE, &walked)),
                sinkage: noisy(DIRECT.value(&SINKAGE, &walked)),
                resistance: noisy(DIRECT.value(&RESISTANCE, &walked)),
            },
            cot: noisy(true_cot(&walked)),
        };
        let update = filter.step(&obs);
        for i in 0..2 {
            assert!((LOWER[i]..=UPPER[i]).contains(&update.nominal_mm[i]));
            assert!((LOWER[i]..=UPPER[i]).contains(&update.command_mm[i]));
        }
        walked = update.command_mm;
    }
    let nominal = filter.nominal_mm().to_vec();
    let best = true_cot(&OPTIMUM);
    ((true_cot(&nominal) - best) / best, nominal)
}

#[test]
fn cot_trend_finds_an_interior_leg_height_optimum() {
    let mut with = Vec::new();
    let mut without = Vec::new();
    let (mut trapped, mut trapped0) = (0, 0);
    for seed in 1..=12 {
        let (g, p) = gap_after(true, seed, 45);
        let (g0, p0) = gap_after(false, seed, 45);
        eprintln!(
            "seed {seed}: with trend {:.2} % at {p:.1?}, without {:.2} % at {p0:.1?}",
            100.0 * g,
            100.0 * g0
        );
        with.push(g);
        without.push(g0);
        trapped += usize::from(p[0] < LOWER[0] + 0.5);
        trapped0 += usize::from(p0[0] < LOWER[0] + 0.5);
    }
    with.sort_by(f64::total_cmp);
    without.sort_by(f64::total_cmp);
    let median = with[with.len() / 2];
    let median0 = without[without.len() / 2];
    assert!(
        median < 0.01 && median < 0.25 * median0,
        "median gap with the trend {:.2} %, without {:.2} %",
        100.0 * median,
        100.0 * median0
    );
    // With the trend every seed ends within 1 % of the optimum, none on the L_H bound. (How
    // many seeds the plain stack leaves there moves with the rounding of the fits, so it is
    // printed, not asserted.)
    let worst = with[with.len() - 1];
    assert!(
        worst < 0.01 && trapped == 0,
        "worst gap with the trend {:.2} %; seeds on the L_H bound: {trapped} with the trend, \
         {trapped0} without",
        100.0 * worst
    );
}
