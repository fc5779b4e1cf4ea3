//! Terrains, the simulated plant's mechanics, telemetry and determinism.

use terrastride_gait::cpg::{GaitBounds, GaitParams, TripodCpg};
use terrastride_gait::error::InvalidField;
use terrastride_gait::plant::{JointGoals, Plant, Telemetry, drive};
use terrastride_gait::robot::RobotDescription;
use terrastride_sim::error::TerrainError;
use terrastride_sim::hexapod::{Hexapod, SimConfig, TelemetryConfig};
use terrastride_sim::terrain::{BUILTIN_NAMES, Terrain};

fn params() -> GaitParams {
    GaitParams {
        leg_height_m: 0.03,
        stride_m: 0.12,
        frequency_hz: 1.0,
    }
}

#[test]
fn builtin_terrains_load() {
    for name in BUILTIN_NAMES {
        let t = Terrain::builtin(name).unwrap();
        assert_eq!(t.name, name);
        assert_eq!(t.patches.len(), 1);
    }
    assert!(matches!(
        Terrain::builtin("lava"),
        Err(TerrainError::UnknownBuiltin { .. })
    ));
}

#[test]
fn terrain_errors_name_file_and_field() {
    let text = include_str!("../src/terrains/mulch.toml");
    let bad = text.replace("kinetic = 0.6", "kinetic = 1.6");
    match Terrain::from_toml_str(&bad, "my.toml") {
        Err(TerrainError::Invalid(InvalidField { origin, field, .. })) => {
            assert_eq!(origin, "my.toml");
            assert_eq!(field, "friction.kinetic");
        }
        other => panic!("{other:?}"),
    }
    let unknown = text.replace("[layer]", "[layer]\ncolour = 3");
    let e =
        terrastride_gait::error::chain(&Terrain::from_toml_str(&unknown, "u.toml").unwrap_err());
    assert!(e.contains("u.toml") && e.contains("colour"), "{e}");
    let missing = "name = \"x\"\n[friction]\nstatic = 1\nkinetic = 1\nstiffness = 1\ndamping = 1\nslip_velocity = 1\n";
    match Terrain::from_toml_str(missing, "m.toml") {
        Err(TerrainError::Missing { field, .. }) => assert_eq!(field, "ground"),
        other => panic!("{other:?}"),
    }
    let e = Terrain::from_file(std::path::Path::new("/nonexistent/t.toml")).unwrap_err();
    assert!(matches!(e, TerrainError::Io { .. }));
}

#[test]
fn course_is_a_terrain() {
    let course = r#"
        name = "course"
        [[patches]]
        start_x = 0.0
        builtin = "concrete"
        [[patches]]
        start_x = 1.0
        builtin = "mulch"
    "#;
    let t = Terrain::from_toml_str(course, "course.toml").unwrap();
    assert_eq!(t.patches.len(), 2);
    assert!(t.surface_at(-5.0).layer.is_none());
    assert!(t.surface_at(1.5).layer.is_some());
}

#[test]
fn initial_stance_matches_kinematics() {
    let robot = RobotDescription::phantomx();
    let sim = Hexapod::new(
        &robot,
        Terrain::builtin("concrete").unwrap(),
        SimConfig::default(),
    )
    .unwrap();
    let body = sim.body_position_in_world();
    let feet = sim.foot_positions_in_world();
    // The kinematic foot tip is the end of the tibia; the simulated tip is the lowest point of
    // the foot sphere, which differs by r·sin(tibia tilt) ≈ 0.1 mm sideways at this stance.
    for (leg, foot) in feet.iter().enumerate() {
        let expect = robot.neutral_foot_in_body(leg);
        for k in 0..3 {
            let e = expect[k] + body[k];
            assert!(
                (foot[k] - e).abs() < 2e-4,
                "leg {leg} axis {k}: {foot:?} vs {expect:?}"
            );
        }
    }
    // Joint angles read back from the bodies equal the IK of the stance.
    let g = robot.leg_geometry();
    for (leg, q) in sim.joint_angles().iter().enumerate() {
        let qi = g
            .inverse(robot.body_to_leg(leg, robot.neutral_foot_in_body(leg)))
            .unwrap();
        for k in 0..3 {
            assert!((q[k] - qi[k]).abs() < 1e-9);
        }
    }
}

#[test]
fn stands_and_holds_height() {
    let robot = RobotDescription::phantomx();
    let mut sim = Hexapod::new(
        &robot,
        Terrain::builtin("concrete").unwrap(),
        SimConfig::default(),
    )
    .unwrap();
    let cpg = TripodCpg::new(&robot, params(), GaitBounds::for_robot(&robot)).unwrap();
    sim.send_goals(&JointGoals {
        time_s: 0.0,
        positions_rad: cpg.joint_goals().unwrap(),
    })
    .unwrap();
    let z0 = sim.body_position_in_world()[2];
    let mut t = Telemetry::default();
    sim.receive(1.0, &mut t).unwrap();
    let z = sim.body_position_in_world()[2];
    // Sags by the servo compliance under its weight (a few mm), no more.
    assert!(z < z0 && z0 - z < 0.006, "z0 {z0} z {z}");
    assert!(sim.stats().min_up_z > 0.999);
    // Standing draw: idle currents (0.3 A of electronics, 18 × 50 mA) plus the holding
    // torque of the femurs and tibiae, and less than the same robot draws walking on the same
    // ground (its swing legs accelerate, its support legs push).
    let standing = sim.bus_current_a();
    let mut walking_sim = Hexapod::new(
        &robot,
        Terrain::builtin("concrete").unwrap(),
        SimConfig::default(),
    )
    .unwrap();
    let mut cpg = TripodCpg::new(&robot, params(), GaitBounds::for_robot(&robot)).unwrap();
    let (mut sum, mut n) = (0.0, 0u32);
    drive(&mut walking_sim, &mut cpg, 0.01, 3.0, |cpg, t| {
        if cpg.time_s() > 1.0 {
            for c in &t.bus_current {
                sum += c.bus_current_a;
                n += 1;
            }
        }
    })
    .unwrap();
    let walking = sum / f64::from(n);
    eprintln!("standing {standing:.3} A, walking {walking:.3} A");
    assert!(standing > 0.3 + 18.0 * 0.05, "{standing} A");
    assert!(
        standing < walking,
        "standing {standing} A, walking {walking} A"
    );
}

fn short_walk(seed: u64, telemetry: TelemetryConfig) -> (Telemetry, [f64; 3], Vec<[f64; 3]>) {
    let robot = RobotDescription::phantomx();
    let cfg = SimConfig {
        seed,
        telemetry,
        ..SimConfig::default()
    };
    let mut sim = Hexapod::new(&robot, Terrain::builtin("grass").unwrap(), cfg).unwrap();
    let mut cpg = TripodCpg::new(&robot, params(), GaitBounds::for_robot(&robot)).unwrap();
    let mut all = Telemetry::default();
    drive(&mut sim, &mut cpg, 0.01, 1.0, |_, t| {
        all.servo.extend_from_slice(&t.servo);
        all.bus_current.extend_from_slice(&t.bus_current);
        all.ground_truth.extend_from_slice(&t.ground_truth);
    })
    .unwrap();
    (all, sim.body_position_in_world(), sim.joint_angles())
}

#[test]
fn same_seed_bit_identical_run() {
    let (a, pa, qa) = short_walk(7, TelemetryConfig::paper());
    let (b, pb, qb) = short_walk(7, TelemetryConfig::paper());
    assert_eq!(a, b, "telemetry must be bit-identical");
    assert_eq!(pa.map(f64::to_bits), pb.map(f64::to_bits));
    assert_eq!(qa, qb);
    let (c, _, _) = short_walk(8, TelemetryConfig::paper());
    assert_ne!(a.servo, c.servo, "another seed gives other drops / relief");
}

#[test]
fn telemetry_rate_drops_gaps_quantisation() {
    let cfg = TelemetryConfig {
        rate_hz: 25.0,
        drop_probability: 0.3,
        gap_period_s: 0.5,
        gap_duration_s: 0.1,
        jitter_s: 0.002,
        latency_s: 0.0015,
    };
    let (t, _, _) = short_walk(3, cfg);
    // 18 servos × 25 Hz × 1 s, minus 20 % in gaps, minus 30 % of the rest.
    let expected = 18.0 * 25.0 * 0.8 * 0.7;
    let n = t.servo.len() as f64;
    assert!((n - expected).abs() < 0.15 * expected, "{n} vs {expected}");
    // No sample in a gap; arrival times increase; loads on the 10-bit grid; positions on
    // the 1024-unit grid.
    let lsb = 1.5 / 1023.0;
    let unit = RobotDescription::phantomx().servo.rad_per_unit();
    for w in t.servo.windows(2) {
        assert!(w[1].time_s >= w[0].time_s);
    }
    for s in &t.servo {
        let poll = s.time_s - cfg.latency_s;
        assert!(
            poll.rem_euclid(0.5) >= 0.1 - 1e-9,
            "sample in a gap at {poll}"
        );
        let k = s.load_nm / lsb;
        assert!((k - k.round()).abs() < 1e-6 && s.load_nm.abs() <= 1.5 + 1e-12);
        let u = s.position_rad / unit;
        assert!((u - u.round()).abs() < 1e-6);
    }
    // Lossless telemetry delivers exactly rate × servos (± one poll per servo at the edges).
    let (t, _, _) = short_walk(3, TelemetryConfig::lossless(200.0));
    let n = t.servo.len() as i64;
    assert!((n - 18 * 200).abs() <= 18, "{n}");
    // Ground truth and the current sensor at 100 Hz.
    assert!((t.ground_truth.len() as i64 - 100).abs() <= 1);
    assert!((t.bus_current.len() as i64 - 100).abs() <= 1);
}

#[test]
fn impulse_joint_model_agrees_with_multibody_at_small_step() {
    use terrastride_sim::hexapod::JointModel;
    let robot = RobotDescription::phantomx();
    let run = |joints: JointModel, dt_s: f64| {
        let cfg = SimConfig {
            dt_s,
            joints,
            ..SimConfig::default()
        };
        let mut sim = Hexapod::new(&robot, Terrain::builtin("concrete").unwrap(), cfg).unwrap();
        let mut cpg = TripodCpg::new(&robot, params(), GaitBounds::for_robot(&robot)).unwrap();
        drive(&mut sim, &mut cpg, 0.01, 1.5, |_, _| {}).unwrap();
        (sim.body_position_in_world(), sim.stats())
    };
    let (pm, sm) = run(JointModel::Multibody, 1e-3);
    let (pi, si) = run(JointModel::Impulse, 2.5e-4);
    assert!(si.min_up_z > 0.99 && sm.min_up_z > 0.99);
    // Same robot, same gait: within a few millimetres after 1.5 s.
    let d = ((pm[0] - pi[0]).powi(2) + (pm[1] - pi[1]).powi(2)).sqrt();
    assert!(d < 0.01, "multibody {pm:?} vs impulse {pi:?}");
    let im = sm.charge_as / sm.duration_s;
    let ii = si.charge_as / si.duration_s;
    assert!((im - ii).abs() < 0.05 * im, "{im} A vs {ii} A");
}

#[test]
fn per_leg_multibodies_agree_with_the_full_multibody() {
    use terrastride_sim::hexapod::JointModel;
    let robot = RobotDescription::phantomx();
    let run = |joints: JointModel, pgs_iterations: usize| {
        let cfg = SimConfig {
            joints,
            pgs_iterations,
            ..SimConfig::default()
        };
        let mut sim = Hexapod::new(&robot, Terrain::builtin("concrete").unwrap(), cfg).unwrap();
        // A limp coxa and a capped femur exercise both places damping lives (the coxa's
        // explicit torque, the femur's multibody DoF).
        sim.set_joint_drive(0, false, 0.0).unwrap();
        sim.set_joint_drive(4, true, 0.8).unwrap();
        let mut cpg = TripodCpg::new(&robot, params(), GaitBounds::for_robot(&robot)).unwrap();
        drive(&mut sim, &mut cpg, 0.01, 1.5, |_, _| {}).unwrap();
        (sim.body_position_in_world(), sim.stats())
    };
    let (pm, sm) = run(JointModel::Multibody, 1);
    let (pl, sl) = run(JointModel::LegMultibodies, 4);
    assert!(sl.min_up_z > 0.99 && sm.min_up_z > 0.99);
    let d = ((pm[0] - pl[0]).powi(2) + (pm[1] - pl[1]).powi(2)).sqrt();
    assert!(d < 0.01, "multibody {pm:?} vs per-leg multibodies {pl:?}");
    let im = sm.charge_as / sm.duration_s;
    let il = sl.charge_as / sl.duration_s;
    assert!((im - il).abs() < 0.05 * im, "{im} A vs {il} A");
    for role in 0..3 {
        let (a, b) = (sm.abs_torque_integral[role], sl.abs_torque_integral[role]);
        assert!((a - b).abs() < 0.1 * a, "role {role}: {a} vs {b}");
    }
}

/// The bus-current readings are means over their sample period (an averaging sensor), so
/// their average equals the integrated charge; point samples of the chattering servo current
/// would alias it by up to 80 %.
#[test]
fn current_readings_average_the_charge_and_the_clock_does_not_drift() {
    let robot = RobotDescription::phantomx();
    let mut sim = Hexapod::new(
        &robot,
        Terrain::builtin("grass").unwrap(),
        SimConfig::default(),
    )
    .unwrap();
    let p = GaitParams {
        leg_height_m: 0.05,
        stride_m: 0.19,
        frequency_hz: 1.0,
    };
    let mut cpg = TripodCpg::new(&robot, p, GaitBounds::for_robot(&robot)).unwrap();
    let (mut sum, mut n) = (0.0, 0u32);
    drive(&mut sim, &mut cpg, 0.01, 6.0, |_, t| {
        for c in &t.bus_current {
            sum += c.bus_current_a;
            n += 1;
        }
    })
    .unwrap();
    let stats = sim.stats();
    let integrated = stats.charge_as / stats.duration_s;
    let readings = sum / f64::from(n);
    assert!(
        (readings / integrated - 1.0).abs() < 0.005,
        "readings {readings} A vs integrated {integrated} A"
    );
    // One reading at the first step, then one every 10 ms to 6 s.
    assert_eq!(n, 601);
    // The clock is the step count times dt: after 6000 steps it is exactly 6 s.
    assert_eq!(sim.time_s(), 6000.0 * 1e-3);
}
