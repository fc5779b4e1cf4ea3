//! The body's speed: metres walked per cycle against the generator's truth, the
//! characteristics per metre walked, and the map's refusals.

use terrastride_logs::map::{MapError, QUADRUPED_MAP_TOML, RobotMap};
use terrastride_logs::replay::{ReplayCycle, replay_csv};
use terrastride_logs::synth::{
    SynthConfig, SynthLog, TRUE_RESISTANCE_NM, TRUE_SINKAGE_NM, with_body_speed_toml,
};

fn map_with_speed() -> RobotMap {
    RobotMap::from_toml_str(&with_body_speed_toml(QUADRUPED_MAP_TOML), "quadruped+speed").unwrap()
}

fn replay(
    cfg: SynthConfig,
    map: &RobotMap,
) -> (terrastride_logs::replay::ReplaySummary, Vec<ReplayCycle>) {
    let mut cycles = Vec::new();
    let (summary, _) = replay_csv(SynthLog::new(cfg), "walk.csv", map, |c| cycles.push(c)).unwrap();
    (summary, cycles)
}

#[test]
fn each_cycle_walks_speed_times_period() {
    // 0.5 m/s surging ±30 % twice a cycle: whatever the surge, a cycle walks v̄·T.
    let cfg = SynthConfig {
        duration_s: 40.0,
        rate_hz: 500.0,
        load_noise_nm: 0.05,
        speed_mps: Some(0.5),
        ..SynthConfig::default()
    };
    let (summary, cycles) = replay(cfg, &map_with_speed());
    let mut with = 0;
    for c in &cycles {
        let (Some(r), Some(d)) = (c.reference, c.distance_m) else {
            continue;
        };
        with += 1;
        let truth = 0.5 * r.period_s();
        assert!(
            (d - truth).abs() < 2e-3 * truth,
            "cycle {}: {d} m against {truth} m",
            r.index
        );
    }
    assert!(with >= 35, "{with} cycles with a distance");
    let w = summary
        .run
        .walked
        .as_ref()
        .expect("a speed signal gives a walked summary");
    assert_eq!(w.cycles, with);
    assert_eq!(w.standing_cycles, 0);
    assert!(
        (w.mean_stride_m - 0.5).abs() < 5e-3,
        "{} m a cycle",
        w.mean_stride_m
    );
    // Per metre walked: the generator's loads over 0.5 m a cycle.
    let r = w.per_metre.resistance.unwrap();
    let s = w.per_metre.sinkage.unwrap();
    let per_m = |x: f64| x / 0.5;
    assert!(
        r.ci95_lo - 0.02 < per_m(TRUE_RESISTANCE_NM)
            && per_m(TRUE_RESISTANCE_NM) < r.ci95_hi + 0.02,
        "resistance {r:?} per metre against {}",
        per_m(TRUE_RESISTANCE_NM)
    );
    assert!(
        (s.mean - per_m(TRUE_SINKAGE_NM)).abs() < 0.02 * per_m(TRUE_SINKAGE_NM),
        "{s:?}"
    );
}

#[test]
fn without_a_speed_signal_there_is_no_distance() {
    let cfg = SynthConfig {
        duration_s: 20.0,
        ..SynthConfig::default()
    };
    let (summary, cycles) = replay(cfg, &RobotMap::quadruped());
    assert!(cycles.iter().all(|c| c.distance_m.is_none()));
    assert!(summary.run.walked.is_none());
}

#[test]
fn a_gap_in_the_speed_leaves_its_cycles_without_a_distance() {
    // A 2 s gap every 10 s in every column: the cycles across it have no distance, the others
    // keep theirs, and the total is only over cycles with one.
    let cfg = SynthConfig {
        duration_s: 40.0,
        rate_hz: 200.0,
        speed_mps: Some(0.3),
        gap_every_s: 10.0,
        gap_s: 2.0,
        ..SynthConfig::default()
    };
    let (summary, cycles) = replay(cfg, &map_with_speed());
    let with: Vec<&ReplayCycle> = cycles.iter().filter(|c| c.distance_m.is_some()).collect();
    assert!(with.len() >= 20, "{} cycles with a distance", with.len());
    for c in &with {
        let r = c.reference.unwrap();
        // No cycle with a distance overlaps a gap (the last 2 s of every 10 s).
        let (a, b) = (r.start_s.rem_euclid(10.0), r.end_s.rem_euclid(10.0));
        assert!(
            a < 8.0 && (b <= 8.0 + 0.5 || b < a),
            "cycle {} [{}, {}] overlaps a gap",
            r.index,
            r.start_s,
            r.end_s
        );
    }
    let total: f64 = with.iter().filter_map(|c| c.distance_m).sum();
    let w = summary.run.walked.unwrap();
    assert!((w.distance_m - total).abs() < 1e-9);
}

#[test]
fn the_map_takes_one_speed_signal_on_a_joint_of_no_leg() {
    let map = map_with_speed();
    let body = map.speed_joint().expect("the body joint carries the speed");
    assert_eq!(map.joints[body].name, "body");
    // Two joints with the speed: refused, naming both.
    let two = format!(
        "{}\n[[joints]]\nname = \"odom\"\nrole = \"ignore\"\nspeed = {{ column = \"odom_speed\" }}\n",
        with_body_speed_toml(QUADRUPED_MAP_TOML)
    );
    let e = RobotMap::from_toml_str(&two, "two.toml").unwrap_err();
    assert!(
        matches!(&e, MapError::Invalid { reason, .. } if reason.contains("body") && reason.contains("odom")),
        "{e}"
    );
    // A joint of no leg with a load: refused at its leg field.
    let loaded = format!(
        "{QUADRUPED_MAP_TOML}\n[[joints]]\nname = \"tail\"\nrole = \"ignore\"\nload = {{ unit = \"N·m\" }}\n"
    );
    let e = RobotMap::from_toml_str(&loaded, "tail.toml").unwrap_err();
    assert!(
        matches!(&e, MapError::Invalid { field, .. } if field.contains("tail") && field.ends_with("leg")),
        "{e}"
    );
    // An unknown speed unit names the ones it knows.
    let mph = with_body_speed_toml(QUADRUPED_MAP_TOML).replace(
        "speed = { column = \"body_speed\" }",
        "speed = { column = \"body_speed\", unit = \"mph\" }",
    );
    let e = RobotMap::from_toml_str(&mph, "mph.toml").unwrap_err();
    assert!(
        e.to_string().contains("mph") || format!("{e:?}").contains("km/h"),
        "{e:?}"
    );
}

proptest::proptest! {
    /// On a speed linear in time, sampled at random instants, the distance is the exact
    /// integral over any window inside the samples: the interpolation is linear.
    #[test]
    fn the_distance_of_a_linear_speed_is_its_integral(
        a in 0.0f64..2.0,
        b in -0.5f64..0.5,
        steps in proptest::collection::vec(0.001f64..0.2, 3..200),
        from in 0.0f64..1.0,
        to in 0.0f64..1.0,
    ) {
        let mut t = 0.0;
        let samples: Vec<(f64, f64)> = steps
            .iter()
            .map(|dt| {
                t += dt;
                (t, a + b * t)
            })
            .collect();
        let (t0, t1) = (samples[0].0, samples[samples.len() - 1].0);
        let (lo, hi) = (from.min(to), from.max(to));
        let (s, e) = (t0 + lo * (t1 - t0), t0 + hi * (t1 - t0));
        let d = terrastride_logs::runs::distance_walked_m(samples.iter(), s, e, 0.25).unwrap();
        let exact = a * (e - s) + 0.5 * b * (e * e - s * s);
        proptest::prop_assert!((d - exact).abs() < 1e-9 * (1.0 + exact.abs()), "{d} against {exact}");
    }
}
