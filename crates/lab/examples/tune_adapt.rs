//! Adaptation trials in parallel with Dual EKF overrides from the environment, for tuning:
//! `TS_EKF="gait_process_fraction=0.05,convergence_fraction=0.005" cargo run --release -p
//! terrastride-lab --example tune_adapt -- cot 1,2 concrete,carpet,grass,mulch`; `TS_TRACE=1`
//! prints every cycle of every trial.
use rayon::prelude::*;
use terrastride_lab::adapt::{AdaptSpec, ObjectiveKind};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    let obj = if a.get(1).map(String::as_str) == Some("torque") {
        ObjectiveKind::Torque
    } else {
        ObjectiveKind::Cot
    };
    let seeds: Vec<u64> = a
        .get(2)
        .map_or("1".into(), |s| s.clone())
        .split(',')
        .map(|s| s.parse())
        .collect::<Result<_, _>>()?;
    let terrains: Vec<String> = a
        .get(3)
        .map_or("concrete,carpet,grass,mulch".into(), |s| s.clone())
        .split(',')
        .map(String::from)
        .collect();
    let mut spec = AdaptSpec::new(obj);
    if let Ok(o) = std::env::var("TS_EKF") {
        for kv in o.split(',').filter(|s| !s.is_empty()) {
            let (k, v) = kv.split_once('=').ok_or("TS_EKF: key=value")?;
            spec.ekf_overrides.push((k.to_string(), v.parse()?));
        }
    }
    if let Ok(v) = std::env::var("TS_MIN") {
        spec.min_adapt_cycles = v.parse()?;
    }
    let jobs: Vec<(String, u64)> = terrains
        .iter()
        .flat_map(|t| seeds.iter().map(move |&s| (t.clone(), s)))
        .collect();
    let out: Vec<_> = jobs
        .par_iter()
        .map(|(t, s)| {
            (
                t.clone(),
                *s,
                terrastride_lab::sim::adapt_on_terrain(t, *s, &spec, |_| {}),
            )
        })
        .collect();
    let trace = std::env::var("TS_TRACE").is_ok();
    for (t, s, r) in out {
        let r = r?;
        if trace {
            for p in &r.trajectory {
                println!(
                    "  {:>3} {:?} walked {:5.1}/{:6.1} nominal {:?}/{:?} cT {:?}",
                    p.cycle,
                    p.stage,
                    p.leg_height_mm,
                    p.stride_mm,
                    p.nominal_leg_height_mm.map(|v| v.round()),
                    p.nominal_stride_mm.map(|v| v.round()),
                    p.cost_of_transport.map(|v| (v * 100.0).round() / 100.0)
                );
            }
        }
        println!(
            "{t:<9} seed {s}: %cT {:6.1}  conv {:>6}  cT {:.3}  adapted {:.1}/{:.1}",
            r.percent_cot,
            r.convergence_time_s
                .map_or("none".into(), |x| format!("{x:.0}")),
            r.adapted.cost_of_transport,
            r.adapted.leg_height_mm,
            r.adapted.stride_mm
        );
    }
    Ok(())
}
