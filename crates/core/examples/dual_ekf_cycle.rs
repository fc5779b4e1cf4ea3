//! Runs the Dual EKF on a synthetic plant and prints the gait per cycle: a quick way to see
//! the adapter converge (and to profile it).
//!
//! `cargo run --release -p terrastride-core --example dual_ekf_cycle -- [cycles] [noise]`

use terrastride_core::characteristics::PerCharacteristic;
use terrastride_core::dual_ekf::{
    CycleObservation, DualEkf, DualEkfConfig, Measurement, Objective,
};
use terrastride_core::model::{ModelForm, PowerLawModel};

fn main() {
    let mut args = std::env::args().skip(1);
    let cycles: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(60);
    let noise: f64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(0.01);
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
        Objective::Torque { weights },
    )
    .unwrap();
    cfg.default_relative_sigma = noise.max(1e-3);
    let mut filter = DualEkf::new(cfg, &[35.0, 130.0]).unwrap();
    // A deterministic pseudo-noise, so the example needs no RNG crate.
    let mut state = 0x2545F4914F6CDD1Du64;
    let mut gauss = move || {
        let mut u = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        (-2.0 * u().max(1e-300).ln()).sqrt() * (2.0 * std::f64::consts::PI * u()).cos()
    };
    let mut walked = filter.command_mm().to_vec();
    let t0 = std::time::Instant::now();
    for _ in 0..cycles {
        let mut m = |v: f64| {
            Some(Measurement {
                value: v * (1.0 + noise * gauss()),
                sigma: None,
            })
        };
        let ch = PerCharacteristic {
            slippage: m(inverse.value(&[0.05, 0.8, 0.02, 0.9, 0.2], &walked)),
            sinkage: m(direct.value(&[8.0, -0.6, 0.0005, 1.2, 0.3], &walked)),
            resistance: m(direct.value(&[0.02, 1.3, 0.001, 1.1, 0.5], &walked)),
        };
        let u = filter.step(&CycleObservation {
            walked_mm: &walked,
            characteristics: ch,
            cot: None,
        });
        println!(
            "cycle {:3}  nominal L_H {:6.2} S_L {:7.2} mm  optimum {:?}  converged {}",
            u.cycle,
            u.nominal_mm[0],
            u.nominal_mm[1],
            u.optimum_mm
                .as_ref()
                .map(|p| format!("({:.2}, {:.2})", p[0], p[1])),
            u.converged
        );
        walked = u.command_mm;
    }
    eprintln!(
        "{:.3} ms per cycle",
        t0.elapsed().as_secs_f64() * 1e3 / cycles as f64
    );
}
