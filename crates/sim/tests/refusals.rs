//! A plant that refuses to lie: terrains the step cannot integrate are refused with the field
//! and its limit, and a walk whose robot tips over, loses its feet or falls through the
//! ground stops with an error that says so.

use terrastride_gait::cpg::{GaitBounds, GaitParams, TripodCpg};
use terrastride_gait::plant::{JointGoals, Plant, Telemetry};
use terrastride_gait::robot::RobotDescription;
use terrastride_sim::engine::Engine;
use terrastride_sim::error::SimError;
use terrastride_sim::hexapod::{
    CONTACT_STABILITY_LIMIT, Hexapod, SimConfig, UpsetLimits, check_contact_stability,
};
use terrastride_sim::terrain::{BUILTIN_NAMES, Terrain};

const CONCRETE: &str = include_str!("../src/terrains/concrete.toml");
const STIFFNESS_LINE: &str = "stiffness = 3.0e4      # N/m, rubber tip on a hard surface";

fn leg_mass_kg() -> f64 {
    RobotDescription::phantomx().leg_mass()
}

fn concrete_with(from: &str, to: &str) -> Terrain {
    assert!(CONCRETE.contains(from), "{from}");
    Terrain::from_toml_str(&CONCRETE.replacen(from, to, 1), "stiff.toml").unwrap()
}

fn sim(terrain: Terrain, config: SimConfig) -> Result<Hexapod, SimError> {
    Hexapod::new(&RobotDescription::phantomx(), terrain, config)
}

#[test]
fn the_built_in_terrains_pass_the_stability_check() {
    for name in BUILTIN_NAMES {
        sim(Terrain::builtin(name).unwrap(), SimConfig::default()).unwrap();
    }
}

#[test]
fn a_ground_too_stiff_for_the_step_is_refused_with_the_field_and_its_limit() {
    let stiff = concrete_with(STIFFNESS_LINE, "stiffness = 1.0e6");
    let e = sim(stiff.clone(), SimConfig::default())
        .err()
        .expect("refused");
    let SimError::UnstableTerrain(u) = &e else {
        panic!("{e}");
    };
    assert_eq!(u.field, "ground.stiffness");
    assert_eq!(u.value, 1.0e6);
    assert!(u.ratio > CONTACT_STABILITY_LIMIT);
    let max_value = u.max_value;
    // The bound by hand: h²k/m + 2hc/m = 2 with h = 1 ms, c = 40 N·s/m.
    let (h, m, c) = (1e-3, leg_mass_kg(), 40.0);
    let by_hand = (CONTACT_STABILITY_LIMIT - 2.0 * h * c / m) * m / (h * h);
    assert!(
        (max_value - by_hand).abs() < 1e-6 * by_hand,
        "{max_value} {by_hand}"
    );
    let text = e.to_string();
    assert!(
        text.contains("ground.stiffness") && text.contains("1 ms"),
        "{text}"
    );
    // A step four times smaller integrates it.
    let fine = SimConfig {
        dt_s: 2.5e-4,
        ..SimConfig::default()
    };
    sim(stiff, fine).unwrap();
}

#[test]
fn a_ground_just_inside_the_bound_walks_upright() {
    // The bound keeps a factor of 2 from where the explicit step goes unstable: a stiffness
    // at 90 % of it still gives a walk, upright and forward.
    let (h, m, c) = (1e-3, leg_mass_kg(), 40.0);
    let k = 0.9 * (CONTACT_STABILITY_LIMIT - 2.0 * h * c / m) * m / (h * h);
    let robot = RobotDescription::phantomx();
    let mut plant = sim(
        concrete_with(STIFFNESS_LINE, &format!("stiffness = {k:.1}")),
        SimConfig::default(),
    )
    .unwrap();
    let params = GaitParams {
        leg_height_m: 0.03,
        stride_m: 0.12,
        frequency_hz: 1.0,
    };
    let mut cpg = TripodCpg::new(&robot, params, GaitBounds::for_robot(&robot)).unwrap();
    let x0 = plant.body_position_in_world()[0];
    terrastride_gait::plant::drive(&mut plant, &mut cpg, 0.02, 4.0, |_, _| {}).unwrap();
    assert!(plant.stats().min_up_z > 0.95, "{}", plant.stats().min_up_z);
    assert!(plant.body_position_in_world()[0] - x0 > 0.2);
}

#[test]
fn dampers_and_layers_past_the_bound_are_refused_by_name() {
    let damp = concrete_with(
        "damping = 40.0         # N·s/m (explicit",
        "damping = 1000.0 # (explicit",
    );
    let e = sim(damp, SimConfig::default()).err().unwrap();
    assert!(
        matches!(&e, SimError::UnstableTerrain(u) if u.field == "ground.damping"),
        "{e}"
    );
    let viscous = concrete_with(
        "slip_velocity = 0.01   # m/s",
        "slip_velocity = 0.01\n[layer]\nheight = 0.01\nviscous = 500.0\ndry = 0.1\ndry_velocity = 0.02",
    );
    let e = sim(viscous, SimConfig::default()).err().unwrap();
    assert!(
        matches!(&e, SimError::UnstableTerrain(u) if u.field == "layer.viscous"),
        "{e}"
    );
    // A course names the patch.
    let course = r#"
        name = "two patches"
        [[patches]]
        start_x = 0.0
        builtin = "concrete"
        [[patches]]
        start_x = 1.0
        [patches.ground]
        stiffness = 3.0e4
        damping = 40.0
        yield_force = 1.0e6
        hardening = 0.0
        max_sinkage = 0.0
        [patches.friction]
        static = 0.9
        kinetic = 0.8
        stiffness = 1.5e4
        damping = 900.0
        slip_velocity = 0.01
    "#;
    let t = Terrain::from_toml_str(course, "course.toml").unwrap();
    let e = check_contact_stability(&t, 1e-3, leg_mass_kg()).unwrap_err();
    assert!(
        matches!(&e, SimError::UnstableTerrain(u) if u.field == "patches[1].friction.damping"),
        "{e}"
    );
}

/// The engines of this build: the refusals are the plant's, whichever engine integrates.
fn engines() -> impl Iterator<Item = Engine> {
    Engine::ALL.into_iter().filter(|e| e.is_available())
}

/// Stand on concrete for 0.5 s, then hold every leg's femur and tibia at these angles.
fn hold_posture(
    engine: Engine,
    left: [f64; 2],
    right: [f64; 2],
    upset: UpsetLimits,
) -> (Result<(), SimError>, f64) {
    let robot = RobotDescription::phantomx();
    let config = SimConfig {
        upset,
        engine,
        ..SimConfig::default()
    };
    let mut plant = sim(Terrain::builtin("concrete").unwrap(), config).unwrap();
    let params = GaitParams {
        leg_height_m: 0.03,
        stride_m: 0.12,
        frequency_hz: 1.0,
    };
    let cpg = TripodCpg::new(&robot, params, GaitBounds::for_robot(&robot)).unwrap();
    let mut q = cpg.joint_goals().unwrap();
    let mut t = Telemetry::default();
    plant
        .send_goals(&JointGoals {
            time_s: 0.0,
            positions_rad: q.clone(),
        })
        .unwrap();
    plant.receive(0.5, &mut t).unwrap();
    for (leg, angles) in q.iter_mut().enumerate() {
        let [femur, tibia] = if leg < 3 { left } else { right };
        angles[1] = femur;
        angles[2] = tibia;
    }
    plant
        .send_goals(&JointGoals {
            time_s: 0.5,
            positions_rad: q,
        })
        .unwrap();
    let r = plant.receive(3.5, &mut t);
    (r, plant.stats().min_up_z.acos().to_degrees())
}

#[test]
fn a_robot_that_tips_over_stops_the_walk_with_the_tilt() {
    for engine in engines() {
        tips_over(engine);
    }
}

fn tips_over(engine: Engine) {
    // The left femurs pressed fully down, the right legs straight out: the body rolls over.
    // (All six pressed down is a balance that only round-off tips, so it is no test.)
    let (r, tilt) = hold_posture(engine, [-1.7, 0.0], [0.0, 0.0], UpsetLimits::default());
    match r {
        Err(SimError::TippedOver {
            tilt_deg,
            limit_deg,
            ..
        }) => {
            assert_eq!(limit_deg, 60.0);
            assert!(tilt_deg > 60.0 && tilt_deg < 62.0, "{tilt_deg}");
            assert!((tilt - tilt_deg).abs() < 1e-9);
        }
        other => panic!("{engine}: {other:?}"),
    }
    // One side up, the other down: the body leans by about 34°, inside the default limit, and
    // past a limit of 20°.
    let (r, tilt) = hold_posture(engine, [1.5, 0.0], [-1.5, 0.0], UpsetLimits::default());
    assert!(r.is_ok(), "{engine}: {r:?}");
    assert!(tilt > 25.0 && tilt < 45.0, "{engine}: {tilt}");
    let strict = UpsetLimits {
        max_tilt_deg: 20.0,
        ..UpsetLimits::default()
    };
    let (r, _) = hold_posture(engine, [1.5, 0.0], [-1.5, 0.0], strict);
    assert!(
        matches!(r, Err(SimError::TippedOver { tilt_deg, .. }) if tilt_deg > 20.0),
        "{r:?}"
    );
}

#[test]
fn a_robot_that_folds_its_legs_stops_the_walk() {
    for engine in engines() {
        folds(engine);
    }
}

fn folds(engine: Engine) {
    // Every foot pulled up: the feet leave the ground, then the body (which has no collision
    // shape) would sink through it.
    let (r, _) = hold_posture(engine, [1.7, 2.2], [1.7, 2.2], UpsetLimits::default());
    assert!(
        matches!(r, Err(SimError::ThroughGround { .. })),
        "{engine}: {r:?}"
    );
    let quick = UpsetLimits {
        max_airborne_s: 0.02,
        ..UpsetLimits::default()
    };
    let (r, _) = hold_posture(engine, [1.7, 2.2], [1.7, 2.2], quick);
    assert!(
        matches!(r, Err(SimError::Airborne { airborne_s, .. }) if airborne_s > 0.02),
        "{engine}: {r:?}"
    );
}

#[test]
fn an_engine_this_build_lacks_is_refused_by_name() {
    for engine in Engine::ALL.into_iter().filter(|e| !e.is_available()) {
        let config = SimConfig {
            engine,
            ..SimConfig::default()
        };
        let e = sim(Terrain::builtin("concrete").unwrap(), config)
            .err()
            .expect("refused");
        assert!(
            matches!(e, SimError::EngineNotBuilt { engine: name, feature } if name == engine.name() && feature == "mujoco"),
            "{e}"
        );
        assert!(
            e.to_string().contains("--features") || e.to_string().contains("cargo feature"),
            "{e}"
        );
    }
}
