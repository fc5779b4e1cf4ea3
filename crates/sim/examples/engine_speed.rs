//! The MuJoCo plant's speed and accuracy, against MuJoCo's own stepping of the bare reference
//! model and against the rapier plant, all in one run (the host's speed drifts, so only the
//! ratios of this run decide anything).
//!
//! ```text
//! scripts/mujoco.sh && . target/mujoco/env.sh
//! cargo run --release -p terrastride-sim --features mujoco --example engine_speed -- [ROUNDS] [WALK_S]
//! ```
//!
//! Each round times, one after another on one core: `mj_step` on the reference model
//! (`crates/sim/mujoco/phantomx-like.mjcf.xml`: the hexapod with MuJoCo's own contacts, no
//! controller) for the walk's number of steps; the MuJoCo plant walking the tripod (L_H 30 mm,
//! S_L 120 mm, 1 Hz) on concrete with servos, terrain law and telemetry; the rapier plant on
//! the same walk. It prints steps/s per round, the medians with their range, and the per-round
//! ratios' median and range. Then the accuracy: the MuJoCo plant at 1 ms against itself at
//! 0.125 ms (distance, heading, mean |torque| per joint role, bus current).

use std::time::Instant;

use mujoco_rs::prelude::*;
use terrastride_gait::cpg::{GaitBounds, GaitParams, TripodCpg};
use terrastride_gait::plant::{JointGoals, Plant, Telemetry, drive};
use terrastride_gait::robot::RobotDescription;
use terrastride_sim::engine::Engine;
use terrastride_sim::hexapod::{Hexapod, SimConfig};
use terrastride_sim::terrain::Terrain;

const REFERENCE_MODEL: &str = include_str!("../mujoco/phantomx-like.mjcf.xml");

/// What a walk measured.
struct Walk {
    steps_per_s: f64,
    distance_m: f64,
    heading_deg: f64,
    current_a: f64,
    torque_nm: [f64; 3],
}

fn walk(engine: Engine, dt_s: f64, walk_s: f64) -> Result<Walk, Box<dyn std::error::Error>> {
    let robot = RobotDescription::phantomx();
    let config = SimConfig {
        engine,
        dt_s,
        ..SimConfig::default()
    };
    let mut sim = Hexapod::new(&robot, Terrain::builtin("concrete")?, config)?;
    let params = GaitParams {
        leg_height_m: 0.03,
        stride_m: 0.12,
        frequency_hz: 1.0,
    };
    let mut cpg = TripodCpg::new(&robot, params, GaitBounds::for_robot(&robot))?;
    let mut t = Telemetry::default();
    sim.send_goals(&JointGoals {
        time_s: 0.0,
        positions_rad: cpg.joint_goals()?,
    })?;
    sim.receive(0.5, &mut t)?;
    let (p0, y0) = (sim.body_position_in_world(), sim.body_yaw());
    sim.reset_stats();
    let start = Instant::now();
    drive(&mut sim, &mut cpg, 0.01, walk_s, |_, _| {})?;
    let wall = start.elapsed().as_secs_f64();
    let st = sim.stats();
    Ok(Walk {
        steps_per_s: st.steps as f64 / wall,
        distance_m: sim.body_position_in_world()[0] - p0[0],
        heading_deg: (sim.body_yaw() - y0).to_degrees(),
        current_a: st.charge_as / st.duration_s,
        torque_nm: st.abs_torque_integral.map(|x| x / st.duration_s / 6.0),
    })
}

/// MuJoCo's own stepping of the reference model: `steps` calls of `mj_step`, steps/s.
fn bare(steps: usize) -> Result<f64, Box<dyn std::error::Error>> {
    let model = MjModel::from_xml_string(REFERENCE_MODEL)?;
    let mut data = MjData::new(&model);
    let start = Instant::now();
    for _ in 0..steps {
        data.step();
    }
    Ok(steps as f64 / start.elapsed().as_secs_f64())
}

fn median_range(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let med = if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    };
    (med, v[0], v[n - 1])
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let rounds: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(5);
    let walk_s: f64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(10.0);
    let steps = (walk_s / 1e-3).round() as usize;
    println!("{rounds} rounds, {walk_s} s walks ({steps} steps at 1 ms), one core");
    println!(
        "{:>5} {:>14} {:>14} {:>14} {:>10} {:>10}",
        "round", "bare MuJoCo", "MuJoCo plant", "rapier plant", "plant/bare", "mj/rapier"
    );
    let (mut b, mut m, mut r, mut mb, mut mr) = (vec![], vec![], vec![], vec![], vec![]);
    for round in 1..=rounds {
        let bs = bare(steps)?;
        let ms = walk(Engine::Mujoco, 1e-3, walk_s)?.steps_per_s;
        let rs = walk(Engine::Rapier, 1e-3, walk_s)?.steps_per_s;
        println!(
            "{round:>5} {bs:>10.0} st/s {ms:>10.0} st/s {rs:>10.0} st/s {:>10.2} {:>10.2}",
            ms / bs,
            ms / rs
        );
        b.push(bs);
        m.push(ms);
        r.push(rs);
        mb.push(ms / bs);
        mr.push(ms / rs);
    }
    let show = |name: &str, v: Vec<f64>, unit: &str| {
        let (med, lo, hi) = median_range(v);
        println!("{name:<28} median {med:>9.2}{unit}  (range {lo:.2}–{hi:.2})");
    };
    show("bare MuJoCo, steps/s", b, "");
    show("MuJoCo plant, steps/s", m, "");
    show("rapier plant, steps/s", r, "");
    show("MuJoCo plant / bare MuJoCo", mb, "×");
    show("MuJoCo plant / rapier plant", mr, "×");

    println!("\naccuracy: the MuJoCo plant at 1 ms against 0.125 ms, {walk_s} s on concrete");
    let reference = walk(Engine::Mujoco, 1.25e-4, walk_s)?;
    let w = walk(Engine::Mujoco, 1e-3, walk_s)?;
    let pct = |a: f64, r: f64| 100.0 * (a - r) / r;
    println!(
        "{:<10} {:>10} {:>9} {:>10} {:>26}",
        "dt", "distance", "heading", "current", "|torque| coxa/femur/tibia"
    );
    for (name, x) in [("0.125 ms", &reference), ("1 ms", &w)] {
        println!(
            "{name:<10} {:>8.4} m {:>8.2}° {:>8.3} A {:>8.4} {:>8.4} {:>8.4} N·m",
            x.distance_m,
            x.heading_deg,
            x.current_a,
            x.torque_nm[0],
            x.torque_nm[1],
            x.torque_nm[2]
        );
    }
    let errors = [
        pct(w.distance_m, reference.distance_m),
        pct(w.current_a, reference.current_a),
        pct(w.torque_nm[0], reference.torque_nm[0]),
        pct(w.torque_nm[1], reference.torque_nm[1]),
        pct(w.torque_nm[2], reference.torque_nm[2]),
    ];
    println!(
        "1 ms: distance {:+.2} %, current {:+.2} %, torques {:+.2} / {:+.2} / {:+.2} %, heading {:+.2}° vs {:+.2}°",
        errors[0], errors[1], errors[2], errors[3], errors[4], w.heading_deg, reference.heading_deg
    );
    let within = errors.iter().all(|e| e.abs() <= 5.0);
    println!(
        "within 5 % on every quantity: {}",
        if within { "yes" } else { "no" }
    );
    Ok(())
}
