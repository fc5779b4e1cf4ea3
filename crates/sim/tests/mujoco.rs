//! The MuJoCo engine (feature `mujoco`): the same robot, servos and terrain law as on rapier,
//! integrated by MuJoCo — deterministic, walking as rapier does, limp as rapier is.
#![cfg(feature = "mujoco")]

use terrastride_gait::cpg::{GaitBounds, GaitParams, TripodCpg};
use terrastride_gait::plant::{JointGoals, Plant, Telemetry, drive};
use terrastride_gait::robot::RobotDescription;
use terrastride_sim::engine::Engine;
use terrastride_sim::hexapod::{Hexapod, SimConfig};
use terrastride_sim::terrain::Terrain;

struct Walked {
    telemetry: Telemetry,
    distance_m: f64,
    current_a: f64,
    torque_nm: [f64; 3],
}

/// The tripod at L_H 30 mm, S_L 120 mm, 1 Hz for `walk_s` after 0.5 s standing.
fn walk(engine: Engine, terrain: &str, seed: u64, walk_s: f64) -> Walked {
    let robot = RobotDescription::phantomx();
    let config = SimConfig {
        engine,
        seed,
        ..SimConfig::default()
    };
    let mut sim = Hexapod::new(&robot, Terrain::builtin(terrain).unwrap(), config).unwrap();
    assert_eq!(sim.engine(), engine);
    let params = GaitParams {
        leg_height_m: 0.03,
        stride_m: 0.12,
        frequency_hz: 1.0,
    };
    let mut cpg = TripodCpg::new(&robot, params, GaitBounds::for_robot(&robot)).unwrap();
    let mut telemetry = Telemetry::default();
    sim.send_goals(&JointGoals {
        time_s: 0.0,
        positions_rad: cpg.joint_goals().unwrap(),
    })
    .unwrap();
    sim.receive(0.5, &mut telemetry).unwrap();
    let x0 = sim.body_position_in_world()[0];
    sim.reset_stats();
    drive(&mut sim, &mut cpg, 0.01, walk_s, |_, t| {
        telemetry.servo.extend_from_slice(&t.servo);
        telemetry.ground_truth.extend_from_slice(&t.ground_truth);
    })
    .unwrap();
    let st = sim.stats();
    Walked {
        telemetry,
        distance_m: sim.body_position_in_world()[0] - x0,
        current_a: st.charge_as / st.duration_s,
        torque_nm: st.abs_torque_integral.map(|x| x / st.duration_s),
    }
}

#[test]
fn the_same_seed_gives_a_bit_identical_mujoco_run() {
    let a = walk(Engine::Mujoco, "grass", 4, 2.0);
    let b = walk(Engine::Mujoco, "grass", 4, 2.0);
    assert!(!a.telemetry.servo.is_empty());
    assert_eq!(a.telemetry.servo, b.telemetry.servo);
    assert_eq!(a.telemetry.ground_truth, b.telemetry.ground_truth);
    assert_eq!(a.distance_m.to_bits(), b.distance_m.to_bits());
}

#[test]
fn mujoco_walks_as_rapier_does_on_every_built_in_terrain() {
    for terrain in terrastride_sim::terrain::BUILTIN_NAMES {
        let r = walk(Engine::Rapier, terrain, 1, 5.0);
        let m = walk(Engine::Mujoco, terrain, 1, 5.0);
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
        // The walk is a physical one: forward, at most the no-slip 0.6 m.
        assert!(
            m.distance_m > 0.3 && m.distance_m < 0.6,
            "{terrain}: {}",
            m.distance_m
        );
        assert!(
            rel(m.distance_m, r.distance_m) < 0.05,
            "{terrain}: distance {} against {}",
            m.distance_m,
            r.distance_m
        );
        assert!(
            rel(m.current_a, r.current_a) < 0.05,
            "{terrain}: current {} against {}",
            m.current_a,
            r.current_a
        );
        // The servos' total load agrees closely; how it splits between femur and tibia
        // less so on the soft grounds (carpet: femur +10 %, tibia −14 % over 5 s), where
        // the knee's posture under a sinking foot differs between the engines.
        let total = |t: [f64; 3]| t.iter().sum::<f64>();
        assert!(
            rel(total(m.torque_nm), total(r.torque_nm)) < 0.05,
            "{terrain}: total joint torque {:?} against {:?}",
            m.torque_nm,
            r.torque_nm
        );
        for role in 0..3 {
            assert!(
                rel(m.torque_nm[role], r.torque_nm[role]) < 0.20,
                "{terrain}: joint role {role} torque {:?} against {:?}",
                m.torque_nm,
                r.torque_nm
            );
        }
    }
}

#[test]
fn a_limp_robot_collapses_on_mujoco_as_on_rapier() {
    // Every joint limp: no drive and no back-EMF, only bearing damping and gear friction
    // hold the legs, and the body sinks as fast on both engines.
    let sink = |engine: Engine| {
        let robot = RobotDescription::phantomx();
        let config = SimConfig {
            engine,
            ..SimConfig::default()
        };
        let mut sim = Hexapod::new(&robot, Terrain::builtin("concrete").unwrap(), config).unwrap();
        sim.set_upset_limits(terrastride_sim::hexapod::UpsetLimits::OFF);
        let mut t = Telemetry::default();
        sim.receive(0.3, &mut t).unwrap();
        let z0 = sim.body_position_in_world()[2];
        for joint in 0..18 {
            sim.set_joint_drive(joint, false, 0.0).unwrap();
            assert!(sim.joint_state(joint).unwrap().limp);
        }
        sim.receive(0.5, &mut t).unwrap();
        z0 - sim.body_position_in_world()[2]
    };
    let (r, m) = (sink(Engine::Rapier), sink(Engine::Mujoco));
    assert!(r > 0.01, "the limp robot sinks on rapier: {r} m");
    assert!(
        (m - r).abs() < 0.2 * r,
        "MuJoCo sank {m} m, rapier {r} m in 0.2 s"
    );
}
