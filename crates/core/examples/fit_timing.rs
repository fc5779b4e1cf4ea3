//! Time the trf_case0 resistance fit (the `trf_fit_resistance_single_start` bench) by the
//! minimum over batches, an estimator that a busy or drifting host inflates far less than a
//! mean: `cargo run --release -p terrastride-core --example fit_timing` (see BENCHMARKS.md).
use serde_json::Value;
use std::hint::black_box;
use terrastride_core::fit::{FitData, fit_trf};
use terrastride_core::model::{ModelForm, PowerLawModel};
use terrastride_core::trf::TrfOptions;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/fixtures/trf_case0.json"
    );
    let v: Value = serde_json::from_str(&std::fs::read_to_string(path)?)?;
    let c = &v["characteristics"]["resistance"];
    let col = |k: &str| -> Vec<f64> {
        c[k].as_array()
            .map(|a| a.iter().filter_map(Value::as_f64).collect())
            .unwrap_or_default()
    };
    let (lh, sl, y) = (col("LH"), col("SL"), col("y"));
    let p_mm: Vec<f64> = lh.iter().zip(&sl).flat_map(|(a, b)| [*a, *b]).collect();
    let model = PowerLawModel::new(ModelForm::Direct, 2);
    let x0 = model.generic_start();
    let data = FitData {
        n_gait: 2,
        p_mm: &p_mm,
        z: &y,
        sigma: None,
    };
    let fit = fit_trf(model, &data, None, &x0, &TrfOptions::default())?;
    println!("cost {:.15e}, {} residual evaluations", fit.cost, fit.nfev);
    const BATCHES: usize = 300;
    const PER_BATCH: usize = 50;
    let mut per_fit_us = Vec::with_capacity(BATCHES);
    for _ in 0..BATCHES {
        let t = std::time::Instant::now();
        for _ in 0..PER_BATCH {
            black_box(fit_trf(model, &data, None, &x0, &TrfOptions::default())?);
        }
        per_fit_us.push(t.elapsed().as_secs_f64() * 1e6 / PER_BATCH as f64);
    }
    per_fit_us.sort_by(f64::total_cmp);
    println!(
        "per fit: min {:.1} µs, 10th percentile {:.1} µs, median {:.1} µs ({BATCHES} batches of {PER_BATCH})",
        per_fit_us[0],
        per_fit_us[BATCHES / 10],
        per_fit_us[BATCHES / 2]
    );
    Ok(())
}
