//! Physics steps per second of the full hexapod walking on each built-in terrain.
//!
//! One iteration is one 10 ms control tick of the 1 Hz, L_H 30 mm, S_L 120 mm tripod
//! (10 physics steps at the default 1 ms), so the throughput reads as steps/s and the
//! real-time factor is (steps/s) × dt.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use terrastride_gait::cpg::{GaitBounds, GaitParams, TripodCpg};
use terrastride_gait::plant::{JointGoals, Plant, Telemetry};
use terrastride_gait::robot::RobotDescription;
use terrastride_sim::hexapod::{Hexapod, SimConfig};
use terrastride_sim::terrain::{BUILTIN_NAMES, Terrain};

fn walking(c: &mut Criterion) {
    let robot = RobotDescription::phantomx();
    let params = GaitParams {
        leg_height_m: 0.03,
        stride_m: 0.12,
        frequency_hz: 1.0,
    };
    let mut group = c.benchmark_group("hexapod_walk_tick");
    group.sample_size(20);
    for name in BUILTIN_NAMES {
        let cfg = SimConfig::default();
        let steps_per_tick = (0.01 / cfg.dt_s).round() as u64;
        let terrain = match Terrain::builtin(name) {
            Ok(t) => t,
            Err(e) => panic!("{e}"),
        };
        let mut sim = match Hexapod::new(&robot, terrain, cfg) {
            Ok(s) => s,
            Err(e) => panic!("{e}"),
        };
        let mut cpg = match TripodCpg::new(&robot, params, GaitBounds::for_robot(&robot)) {
            Ok(c) => c,
            Err(e) => panic!("{e}"),
        };
        let mut telemetry = Telemetry::default();
        group.throughput(Throughput::Elements(steps_per_tick));
        group.bench_function(name, |b| {
            b.iter(|| {
                let goals = JointGoals {
                    time_s: sim.time_s(),
                    positions_rad: cpg.joint_goals().unwrap_or_default(),
                };
                let _ = sim.send_goals(&goals);
                telemetry.clear();
                let until = sim.time_s() + 0.01;
                let _ = sim.receive(until, &mut telemetry);
                cpg.advance(0.01);
            })
        });
    }
    group.finish();
}

criterion_group!(benches, walking);
criterion_main!(benches);
