//! Robot description, leg IK/FK, tripod CPG.

use proptest::prelude::*;
use terrastride_gait::cpg::{GaitBounds, GaitParams, Section, TripodCpg, max_stride};
use terrastride_gait::error::{IkError, InvalidField, RobotError};
use terrastride_gait::robot::{PHANTOMX_TOML, RobotDescription};

fn params(lh_mm: f64, sl_mm: f64, f: f64) -> GaitParams {
    GaitParams {
        leg_height_m: lh_mm * 1e-3,
        stride_m: sl_mm * 1e-3,
        frequency_hz: f,
    }
}

#[test]
fn phantomx_description_geometry_mass_and_tripods() {
    let r = RobotDescription::phantomx();
    assert_eq!(r.num_legs(), 6);
    assert_eq!(r.legs[0].name, "LF");
    assert!((r.leg_template.coxa_length - 0.052).abs() < 1e-12);
    assert!((r.leg_template.femur_length - 0.066).abs() < 1e-12);
    assert!((r.leg_template.tibia_length - 0.133).abs() < 1e-12);
    assert!((r.total_mass() - 2.01).abs() < 0.02, "{}", r.total_mass());
    assert_eq!(r.servo.model, "AX-12A");
    // Tripods: LF, LR, RM together; LM, RF, RR together.
    let groups: Vec<u8> = r.legs.iter().map(|l| l.tripod_group).collect();
    assert_eq!(groups, vec![0, 1, 0, 1, 0, 1]);
}

#[test]
fn robot_toml_errors_name_the_field() {
    let bad = PHANTOMX_TOML.replace("femur_length = 0.066", "femur_length = -0.066");
    match RobotDescription::from_toml_str(&bad, "x.toml") {
        Err(RobotError::Invalid(InvalidField { field, origin, .. })) => {
            assert_eq!(field, "leg_template.femur_length");
            assert_eq!(origin, "x.toml");
        }
        other => panic!("{other:?}"),
    }
    let missing = PHANTOMX_TOML.replace("femur_length = 0.066", "");
    let e = terrastride_gait::error::chain(
        &RobotDescription::from_toml_str(&missing, "y.toml").unwrap_err(),
    );
    assert!(e.contains("y.toml") && e.contains("femur_length"), "{e}");
}

proptest! {
    #[test]
    fn fk_of_ik_is_identity(q0 in -1.4f64..1.4, q1 in -1.2f64..1.2, q2 in -1.4f64..1.4) {
        let g = RobotDescription::phantomx().leg_geometry();
        // A reachable point: the FK of random angles (knee-up branch: q2 - π/2 in (-π, 0)).
        let p = g.forward([q0, q1, q2]);
        let r = g.coxa_length + g.femur_length * q1.cos() + g.tibia_length * (q1 + q2).sin();
        prop_assume!(r > 1e-3);
        let q = g.inverse(p).unwrap();
        let p2 = g.forward(q);
        for k in 0..3 {
            prop_assert!((p[k] - p2[k]).abs() < 1e-9, "{:?} {:?}", p, p2);
        }
        // Same branch as the one we sampled, so the angles agree too.
        prop_assert!((q[1] - q1).abs() < 1e-7 && (q[2] - q2).abs() < 1e-7, "{:?}", q);
    }

    #[test]
    fn ik_rejects_unreachable(r in 0.0f64..1.0, phi in -3.1f64..3.1, z in -0.5f64..0.5) {
        let g = RobotDescription::phantomx().leg_geometry();
        let p = [r * phi.cos(), r * phi.sin(), z];
        let rp = r - g.coxa_length;
        let d = rp.hypot(z);
        match g.inverse_unchecked(p) {
            Ok(_) => prop_assert!(d <= g.femur_length + g.tibia_length + 1e-12
                && d >= (g.tibia_length - g.femur_length) - 1e-12),
            Err(IkError::OutOfReach { .. }) | Err(IkError::Singular { .. }) => prop_assert!(
                d > g.femur_length + g.tibia_length - 1e-12
                    || d < g.tibia_length - g.femur_length + 1e-12
                    || r < 1e-6
            ),
            Err(e) => prop_assert!(false, "{e}"),
        }
    }
}

#[test]
fn ik_errors_on_far_point_and_joint_limit() {
    let g = RobotDescription::phantomx().leg_geometry();
    assert!(matches!(
        g.inverse([0.5, 0.0, 0.0]),
        Err(IkError::OutOfReach { .. })
    ));
    assert!(matches!(
        g.inverse([f64::NAN, 0.0, 0.0]),
        Err(IkError::NotFinite)
    ));
    // Behind the robot: coxa angle ~ π, beyond its ±1.5 rad limits.
    assert!(matches!(
        g.inverse([-0.12, 0.001, -0.1]),
        Err(IkError::JointLimit { joint: "coxa", .. })
    ));
}

#[test]
fn max_stride_from_workspace() {
    let r = RobotDescription::phantomx();
    let s = max_stride(&r, 0.05);
    // The coxa excursion bounds the half-sweep a: a foot at reach R swept along body x turns
    // its coxa by atan(a / R) on a middle leg, and a front or rear leg at 45° reaches the
    // same limit at the same a (its sweep runs at 45° to the leg: tan e = a·sin45° /
    // (R − a·cos45°) gives a = R·tan e / (sin45° + cos45°·tan e) = R·tan e for e = 22.5°, as
    // sin45° + cos45°·tan 22.5° = 1). So S_L = 4·R·tan e.
    let oracle = 4.0 * r.stance.foot_reach * r.stance.max_coxa_excursion.tan();
    assert!(
        (s - oracle).abs() < 2e-4,
        "max stride {s}, 4·R·tan e = {oracle}"
    );
    let b = GaitBounds::for_robot(&r);
    assert_eq!(b.leg_height_m, [0.020, 0.050]);
    assert_eq!(b.stride_m[0], 0.020);
    assert!((b.stride_m[1] - s).abs() < 1e-12);
    // Every stride inside the bound walks (IK succeeds along the whole cycle).
    let mut cpg = TripodCpg::new(&r, params(50.0, s * 1e3 - 0.01, 1.0), b).unwrap();
    for _ in 0..300 {
        cpg.advance(0.01);
        cpg.joint_goals().unwrap();
    }
    // Out of bounds is an error, not a clamp.
    assert!(cpg.set_params(params(50.0, s * 1e3 + 1.0, 1.0)).is_err());
    assert!(cpg.set_params(params(10.0, 100.0, 1.0)).is_err());
}

#[test]
fn cpg_phase_sections_and_foot_path_follow_the_cycle() {
    let r = RobotDescription::phantomx();
    let b = GaitBounds::for_robot(&r);
    let mut cpg = TripodCpg::new(&r, params(30.0, 120.0, 1.0), b).unwrap();
    // Walk one cycle to reach the steady pattern.
    for _ in 0..100 {
        cpg.advance(0.01);
    }
    assert_eq!(cpg.phase().cycle, 1);
    let neutral = r.neutral_foot_in_body(0);
    let mut heights = Vec::new();
    for k in 0..100 {
        let ph = cpg.phase();
        let deg = ph.phase_deg;
        assert!((deg - 3.6 * k as f64).abs() < 1e-6, "{deg} {k}");
        let sec = cpg.leg_section(0);
        let expect = if deg < 90.0 - 1e-9 {
            Section::Lift
        } else if deg < 180.0 - 1e-9 {
            Section::Lower
        } else {
            Section::Support
        };
        if (deg - 90.0).abs() > 1e-6 && (deg - 180.0).abs() > 1e-6 {
            assert_eq!(sec, expect, "{deg}");
        }
        let p = cpg.foot_targets_in_body()[0];
        heights.push((deg, p[2] - neutral[2], p[0] - neutral[0]));
        // Antiphase leg (LM) is in the opposite half.
        assert!((cpg.leg_phase_deg(1) - (deg + 180.0).rem_euclid(360.0)).abs() < 1e-6);
        cpg.advance(0.01);
    }
    for (deg, h, u) in &heights {
        if *deg < 90.0 {
            // Lift: rising.
            assert!(*h >= -1e-12);
        }
        if *deg >= 180.0 {
            assert!(h.abs() < 1e-12, "support must be on the ground: {deg} {h}");
        }
        if (*deg - 90.0).abs() < 1e-6 {
            assert!((h - 0.030).abs() < 1e-9, "peak at 90°: {h}");
        }
        if deg.abs() < 1e-9 {
            assert!((u + 0.030).abs() < 1e-9, "cycle starts at the rear: {u}");
        }
        if (*deg - 180.0).abs() < 1e-6 {
            assert!((u - 0.030).abs() < 1e-9, "touchdown at the front: {u}");
        }
    }
}

#[test]
fn cpg_params_change_every_cycle_without_goal_jump() {
    let r = RobotDescription::phantomx();
    let b = GaitBounds::for_robot(&r);
    let mut cpg = TripodCpg::new(&r, params(30.0, 120.0, 1.0), b).unwrap();
    let dt = 0.001;
    let mut prev = cpg.joint_goals().unwrap();
    let mut max_step: f64 = 0.0;
    // Change all three parameters at odd times, many times per cycle, across the range.
    let mut k = 0u64;
    for i in 0..20_000u64 {
        if i % 137 == 0 {
            k += 1;
            let lh = 20.0 + (k * 7 % 31) as f64;
            let sl = 20.0 + (k * 53 % 150) as f64;
            let f = 0.5 + (k * 3 % 10) as f64 * 0.1;
            cpg.set_params(params(lh, sl, f)).unwrap();
        }
        cpg.advance(dt);
        let g = cpg.joint_goals().unwrap();
        for (a, b) in g.iter().zip(&prev) {
            for j in 0..3 {
                max_step = max_step.max((a[j] - b[j]).abs());
            }
        }
        prev = g;
    }
    // At most f·dt = 1.4e-3 cycle per step: a continuous trajectory moves the joints by
    // a few milliradians, a jump would be tenths of a radian.
    assert!(max_step < 0.02, "largest goal step {max_step} rad in 1 ms");
}

/// L_H and S_L are latched once per leg cycle, so parameters set in the first half of
/// reference cycle k govern every leg from cycle k + 1.
#[test]
fn params_latch_per_leg_cycle() {
    let r = RobotDescription::phantomx();
    let b = GaitBounds::for_robot(&r);
    let mut cpg = TripodCpg::new(&r, params(30.0, 120.0, 1.0), b).unwrap();
    cpg.advance(2.1);
    assert_eq!(cpg.first_cycle_governed_by_new_params(), 3);
    cpg.advance(0.5); // reference at 2.6: the second tripod has started its cycle 3
    assert_eq!(cpg.first_cycle_governed_by_new_params(), 4);
    // A leg in support keeps its cycle's stride after a change: find one and watch it.
    let support_leg = (0..r.num_legs())
        .find(|&l| cpg.leg_phase_deg(l) >= 200.0)
        .unwrap();
    cpg.set_params(params(30.0, 60.0, 1.0)).unwrap();
    // Advance to just before the end of its support: the foot is near −S_old/4 = −30 mm.
    let to_end = (360.0 - cpg.leg_phase_deg(support_leg)) / 360.0 - 0.001;
    cpg.advance(to_end);
    let n = r.neutral_foot_in_body(support_leg);
    let u = cpg.foot_targets_in_body()[support_leg][0] - n[0];
    assert!(
        (u + 0.030).abs() < 1e-3,
        "support ends at {u} m, not −30 mm"
    );
}

#[test]
fn phantomx_servo_ids_are_trossens_and_unique() {
    let robot = RobotDescription::phantomx();
    let map = robot.servo_map();
    let mut ids: Vec<u8> = map.channels().iter().map(|c| c.id).collect();
    // Leg 0 (LF) is 1/3/5, leg 3 (RF) is 2/4/6 on the Trossen robot: odd IDs on the left.
    assert_eq!(&ids[..3], &[1, 3, 5]);
    assert_eq!(&ids[9..12], &[2, 4, 6]);
    ids.sort_unstable();
    assert_eq!(ids, (1..=18).collect::<Vec<u8>>());
    let c = map.by_id(13).expect("ID 13");
    assert_eq!((c.leg, c.joint), (1, 0), "LM coxa");
    assert_eq!(map.of_joint(1, 0), Some(c));
    assert!(map.of_joint(0, 3).is_none());
}

proptest! {
    #[test]
    fn servo_register_round_trips_within_half_a_unit(q in -2.5f64..2.5, flip in any::<bool>()) {
        let mut robot = RobotDescription::phantomx();
        robot.legs[2].servo_directions = if flip { [-1, -1, -1] } else { [1, 1, 1] };
        robot.legs[2].servo_offsets_deg = [0.0; 3];
        let map = robot.servo_map();
        let c = *map.of_joint(2, 1).unwrap();
        let u = map.angle_to_units(&c, q);
        let back = map.units_to_angle(&c, f64::from(u));
        prop_assert!((back - q).abs() <= 0.5 * map.rad_per_unit() + 1e-12);
        // A mirrored servo counts the other way.
        let sense = if flip { -1.0 } else { 1.0 };
        if q.abs() > map.rad_per_unit() && q.abs() < 2.6 {
            prop_assert!((f64::from(u) - 512.0) * sense * q > 0.0);
        }
        // The unrounded form is exact.
        let fu = map.angle_to_fractional_units(&c, q);
        prop_assert!((map.units_to_angle(&c, fu) - q).abs() < 1e-12);
    }
}

#[test]
fn servo_ids_errors_name_the_field() {
    let dup = PHANTOMX_TOML.replacen("servo_ids = [13, 15, 17]", "servo_ids = [13, 15, 1]", 1);
    let e = RobotDescription::from_toml_str(&dup, "dup.toml").unwrap_err();
    assert!(e.to_string().contains("legs[1].servo_ids[2]"), "{e}");
    assert!(e.to_string().contains("another joint"), "{e}");
    let partial = PHANTOMX_TOML.replacen("servo_ids = [7, 9, 11]\n", "", 1);
    let e = RobotDescription::from_toml_str(&partial, "partial.toml").unwrap_err();
    assert!(e.to_string().contains("legs[2].servo_ids"), "{e}");
    let dir = PHANTOMX_TOML.replacen(
        "servo_ids = [7, 9, 11]\nservo_directions = [-1, -1, -1]\n",
        "servo_ids = [7, 9, 11]\nservo_directions = [1, 0, 1]\n",
        1,
    );
    let e = RobotDescription::from_toml_str(&dir, "dir.toml").unwrap_err();
    assert!(e.to_string().contains("legs[2].servo_directions[1]"), "{e}");
}

/// The built-in PhantomX's servo directions and horn offsets against the public hexapod_ros
/// configuration of the same robot: there every register is `512 + sign · (θ − offset) ·
/// 1024/300°`, sign −1 on the right side and +1 on the left, offset 0° (coxa), +14° (femur),
/// −48° (tibia), with its own joint conventions (femur θ = 90° minus the femur's angle from
/// the downward vertical, so positive is down; tibia θ = 90° minus the knee's interior angle;
/// both from the law of cosines in the leg plane; coxa θ = `atan2(x forward, y outward)`).
/// The neutral stance, a coxa swung forward and a femur raised must come out as the same
/// registers through our description and through that one.
#[test]
fn phantomx_neutral_stance_registers_match_the_public_configuration() {
    let robot = RobotDescription::phantomx();
    let map = robot.servo_map();
    let g = robot.leg_geometry();
    let (reach, depth) = (robot.stance.foot_reach, robot.stance.foot_depth);
    let q = g.inverse([reach, 0.0, -depth]).unwrap();
    // Their IK in the leg plane (coxa axis → foot: `reach` out, `depth` down).
    let (a, b) = (g.femur_length, g.tibia_length);
    let along = reach - g.coxa_length;
    let c = along.hypot(depth);
    let angle_b = ((a * a - b * b + c * c) / (2.0 * a * c)).acos();
    let angle_c = ((a * a + b * b - c * c) / (2.0 * a * b)).acos();
    let theta = along.atan2(depth);
    let theirs = [
        0.0,
        std::f64::consts::FRAC_PI_2 - (theta + angle_b),
        std::f64::consts::FRAC_PI_2 - angle_c,
    ];
    let offsets = [0.0f64, 14.0, -48.0].map(f64::to_radians);
    let per_unit = 300f64.to_radians() / 1024.0;
    for ch in map.channels() {
        let leg = &robot.legs[ch.leg];
        let sign = if leg.name.starts_with('R') { -1.0 } else { 1.0 };
        let j = ch.joint;
        let want = 512.0 + sign * (theirs[j] - offsets[j]) / per_unit;
        let ours = map.angle_to_units(ch, q[j]);
        assert!(
            (f64::from(ours) - want).abs() <= 1.0,
            "{} {}: ours {ours}, the public configuration's {want:.1}",
            leg.name,
            ["coxa", "femur", "tibia"][j]
        );
    }
    // The coxa sits at 512 in the neutral stance whatever its sign, so its sign is held by a
    // swing: their coxa angle is `atan2(x forward, y outward)` with y mirrored on the right,
    // so a foot swung forward is positive on both sides; ours is counter-clockwise from
    // above, so forward is negative on the left and positive on the right.
    for leg in 0..robot.legs.len() {
        let ch = map.of_joint(leg, 0).unwrap();
        let right = robot.legs[leg].name.starts_with('R');
        let forward_ours = if right { 0.1 } else { -0.1 };
        let sign = if right { -1.0 } else { 1.0 };
        let ours = f64::from(map.angle_to_units(ch, q[0] + forward_ours));
        let want = 512.0 + sign * (theirs[0] + 0.1 - offsets[0]) / per_unit;
        assert!(
            (ours - want).abs() <= 1.0,
            "{} coxa swung forward: ours {ours}, the public configuration's {want:.1}",
            robot.legs[leg].name
        );
    }
    // A femur raised in our convention (up positive) is raised in theirs (down positive),
    // on both sides.
    for leg in [0, 3] {
        let ch = map.of_joint(leg, 1).unwrap();
        let up = f64::from(map.angle_to_units(ch, q[1] + 0.1));
        let sign = if robot.legs[leg].name.starts_with('R') {
            -1.0
        } else {
            1.0
        };
        let want = 512.0 + sign * (theirs[1] - 0.1 - offsets[1]) / per_unit;
        assert!((up - want).abs() <= 1.0, "leg {leg}: {up} vs {want:.1}");
    }
}
