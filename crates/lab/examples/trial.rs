//! One adaptation trial: `cargo run --release -p terrastride-lab --example trial -- TERRAIN SEED OBJ`
use terrastride_lab::adapt::{AdaptSpec, ObjectiveKind};
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    let terrain = a.get(1).map_or("concrete", |s| s.as_str());
    let seed: u64 = a.get(2).map_or(Ok(1), |s| s.parse())?;
    let obj = if a.get(3).map(|s| s.as_str()) == Some("torque") {
        ObjectiveKind::Torque
    } else {
        ObjectiveKind::Cot
    };
    let mut spec = AdaptSpec::new(obj);
    if let Ok(o) = std::env::var("TS_EKF") {
        for kv in o.split(',').filter(|s| !s.is_empty()) {
            let (k, v) = kv.split_once('=').ok_or("TS_EKF: key=value")?;
            spec.ekf_overrides.push((k.to_string(), v.parse()?));
        }
    }
    let t = std::time::Instant::now();
    let r = terrastride_lab::sim::adapt_on_terrain(terrain, seed, &spec, |_| {})?;
    for p in &r.trajectory {
        println!(
            "{:>3} t={:.2} {:?} walked {:5.1} {:6.1} nominal {:?} {:?} res {:?} slip {:?} sink {:?} cot {:?} I {:?}",
            p.cycle,
            p.time_s,
            p.stage,
            p.leg_height_mm,
            p.stride_mm,
            p.nominal_leg_height_mm.map(|x| (x * 10.0).round() / 10.0),
            p.nominal_stride_mm.map(|x| (x * 10.0).round() / 10.0),
            p.characteristics
                .resistance
                .map(|x| (x * 1e4).round() / 1e4),
            p.characteristics
                .slippage
                .map(|x| (x * 100.0).round() / 100.0),
            p.characteristics.sinkage.map(|x| (x * 1e4).round() / 1e4),
            p.cost_of_transport.map(|x| (x * 100.0).round() / 100.0),
            p.current_a
        );
    }
    println!(
        "initial {:?}\nadapted {:?}\n%cT {:.1} converged {} in {:?} s after {} updates; events {:?}; wall {:.1} s",
        r.initial,
        r.adapted,
        r.percent_cot,
        r.converged,
        r.convergence_time_s,
        r.adapt_cycles,
        r.filter_events,
        t.elapsed().as_secs_f64()
    );
    Ok(())
}
