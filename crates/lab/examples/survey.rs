//! Survey: characteristics, slip, sinkage and current over terrains and gait parameters.
//! `cargo run --release -p terrastride-lab --example survey -- [duration_s] [seeds] [basic]`
use terrastride_gait::cpg::GaitParams;
use terrastride_lab::trial::NoObserver;
use terrastride_lab::walk::{WalkSpec, walk_on_sim};
use terrastride_sim::terrain::{BUILTIN_NAMES, Terrain};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let dur: f64 = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(6.0);
    let seeds: u64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(2);
    let full = args.get(3).map(String::as_str) != Some("basic");
    let combos: Vec<(f64, f64, f64)> = if full {
        vec![
            (30.0, 120.0, 1.0),
            (20.0, 120.0, 1.0),
            (35.0, 120.0, 1.0),
            (50.0, 120.0, 1.0),
            (30.0, 60.0, 1.0),
            (30.0, 180.0, 1.0),
            (30.0, 120.0, 0.5),
            (30.0, 120.0, 1.5),
        ]
    } else {
        vec![(30.0, 120.0, 1.0)]
    };
    println!(
        "terrain   L_H  S_L   f    resist  slipp   sink    slip_m/s sink_mm dist   I_A    rtf"
    );
    for t in BUILTIN_NAMES {
        for &(lh, sl, f) in &combos {
            let mut acc = [0.0f64; 8];
            for seed in 1..=seeds {
                let p = GaitParams {
                    leg_height_m: lh * 1e-3,
                    stride_m: sl * 1e-3,
                    frequency_hz: f,
                };
                let spec = WalkSpec::new(Terrain::builtin(t)?, p, dur, seed);
                let r = walk_on_sim(&spec, &mut NoObserver, |_| {})?;
                let v = [
                    r.means.resistance.unwrap_or(f64::NAN),
                    r.means.slippage.unwrap_or(f64::NAN),
                    r.means.sinkage.unwrap_or(f64::NAN),
                    r.feet.mean_slip_speed_mps,
                    r.feet.mean_sinkage_m * 1e3,
                    r.distance_m,
                    r.mean_bus_current_a.unwrap_or(f64::NAN),
                    r.real_time_factor,
                ];
                for k in 0..8 {
                    acc[k] += v[k] / seeds as f64;
                }
            }
            println!(
                "{t:>8} {lh:>4} {sl:>4} {f:.1}  {:.4}  {:.4}  {:.4}  {:.4}   {:.2}    {:.3}  {:.3}  {:.2}",
                acc[0], acc[1], acc[2], acc[3], acc[4], acc[5], acc[6], acc[7]
            );
        }
    }
    Ok(())
}
