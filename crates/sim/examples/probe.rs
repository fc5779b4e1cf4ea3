//! Exploration probe: walk a fixed tripod and print distance, heading, current, timing.
use std::time::Instant;
use terrastride_gait::cpg::{GaitBounds, GaitParams, TripodCpg};
use terrastride_gait::plant::{Plant, drive};
use terrastride_gait::robot::RobotDescription;
use terrastride_sim::hexapod::{Hexapod, SimConfig};
use terrastride_sim::terrain::Terrain;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let terrain = args.get(1).map(String::as_str).unwrap_or("concrete");
    let dt: f64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(1e-3);
    let dur: f64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(20.0);
    let iters: usize = args.get(4).map(|s| s.parse()).transpose()?.unwrap_or(1);
    let pgs: usize = args.get(5).map(|s| s.parse()).transpose()?.unwrap_or(1);
    let mut robot = RobotDescription::phantomx();
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok());
    if let Some(p) = env("PUNCH") {
        robot.servo.punch = p as u32;
    }
    let mut cfg = SimConfig {
        dt_s: dt,
        solver_iterations: iters,
        pgs_iterations: pgs,
        ..SimConfig::default()
    };
    if std::env::var("IMPULSE").is_ok() {
        cfg.joints = terrastride_sim::hexapod::JointModel::Impulse;
    }
    if std::env::var("LEGMB").is_ok() {
        cfg.joints = terrastride_sim::hexapod::JointModel::LegMultibodies;
    }
    if let Ok(name) = std::env::var("ENGINE") {
        cfg.engine =
            terrastride_sim::engine::Engine::from_name(&name).ok_or("ENGINE: rapier or mujoco")?;
    }
    if let Some(f) = env("GEAR_FRICTION") {
        cfg.gear_friction_nm = f;
    }
    let ground = if terrain.ends_with(".toml") {
        Terrain::from_file(std::path::Path::new(terrain))?
    } else {
        Terrain::builtin(terrain)?
    };
    let mut sim = Hexapod::new(&robot, ground, cfg)?;
    let params = GaitParams {
        leg_height_m: 0.03,
        stride_m: 0.12,
        frequency_hz: 1.0,
    };
    let mut cpg = TripodCpg::new(&robot, params, GaitBounds::for_robot(&robot))?;
    println!(
        "max stride {:.4}",
        GaitBounds::for_robot(&robot).stride_m[1]
    );
    // settle
    let mut t = terrastride_gait::plant::Telemetry::default();
    sim.send_goals(&terrastride_gait::plant::JointGoals {
        time_s: 0.0,
        positions_rad: cpg.joint_goals()?,
    })?;
    sim.receive(0.5, &mut t)?;
    let p0 = sim.body_position_in_world();
    let y0 = sim.body_yaw();
    println!("settled body z {:.4}", p0[2]);
    sim.reset_stats();
    let start = Instant::now();
    let mut k = 0;
    drive(&mut sim, &mut cpg, 0.01, dur, |_, _| {
        k += 1;
    })?;
    let wall = start.elapsed().as_secs_f64();
    let p1 = sim.body_position_in_world();
    let st = sim.stats();
    println!(
        "dist x {:.4} y {:.4} yaw drift {:.2} deg  min_up {:.3} min_z {:.4} mean I {:.3} A  |tau| {:?}",
        p1[0] - p0[0],
        p1[1] - p0[1],
        (sim.body_yaw() - y0).to_degrees(),
        st.min_up_z,
        st.min_body_z,
        st.charge_as / st.duration_s,
        st.abs_torque_integral.map(|x| x / st.duration_s)
    );
    let cpu = std::fs::read_to_string("/proc/self/schedstat")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .next()
                .and_then(|v| v.parse::<f64>().ok())
        })
        .unwrap_or(0.0)
        * 1e-9;
    println!(
        "cpu {:.3}s total, us/step(cpu) {:.1}",
        cpu,
        cpu / st.steps as f64 * 1e6
    );
    println!(
        "steps {} wall {:.3}s  us/step {:.2}  RTF {:.2}",
        st.steps,
        wall,
        wall / st.steps as f64 * 1e6,
        dur / wall
    );
    Ok(())
}
