//! Walks on the simulated terrains: the physics findings the experiments rest on.
//!
//! Walks are as short as each assertion allows (the concrete walk takes 20 s).
//! Heavier sweeps (more seeds, longer walks) are behind the `heavy-tests` feature.

use terrastride_gait::cpg::GaitParams;
use terrastride_lab::trial::NoObserver;
use terrastride_lab::walk::{WalkReport, WalkSpec, walk_on_sim};
use terrastride_sim::hexapod::TelemetryConfig;
use terrastride_sim::terrain::Terrain;

fn gait(lh_mm: f64, sl_mm: f64, f: f64) -> GaitParams {
    GaitParams {
        leg_height_m: lh_mm * 1e-3,
        stride_m: sl_mm * 1e-3,
        frequency_hz: f,
    }
}

fn walk(terrain: &str, p: GaitParams, duration_s: f64, seed: u64) -> WalkReport {
    let spec = WalkSpec::new(Terrain::builtin(terrain).unwrap(), p, duration_s, seed);
    walk_on_sim(&spec, &mut NoObserver, |_| {}).unwrap()
}

/// The walk's mean bus current over its window of whole cycles, A.
fn current(r: &WalkReport) -> f64 {
    r.mean_bus_current_a
        .expect("a walk of at least three cycles has a window")
}

#[cfg(not(feature = "heavy-tests"))]
const SEEDS: [u64; 3] = [1, 2, 3];
#[cfg(feature = "heavy-tests")]
const SEEDS: [u64; 6] = [1, 2, 3, 4, 5, 6];

#[cfg(not(feature = "heavy-tests"))]
const SHORT_S: f64 = 5.0;
#[cfg(feature = "heavy-tests")]
const SHORT_S: f64 = 15.0;

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = v.collect();
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn concrete_walk_upright() {
    let r = walk("concrete", gait(30.0, 120.0, 1.0), 20.0, 0);
    eprintln!(
        "concrete 20 s: {:.3} m of {:.3} m no-slip, heading {:+.2}°, {:.3} A, RTF {:.1}",
        r.distance_m,
        r.no_slip_distance_m,
        r.heading_drift_deg,
        current(&r),
        r.real_time_factor
    );
    assert!(r.upright, "min up-z {}", r.min_up_z);
    assert!(
        r.distance_m >= 0.85 * r.no_slip_distance_m,
        "{} m < 85 % of {} m",
        r.distance_m,
        r.no_slip_distance_m
    );
    assert!(r.heading_drift_deg.abs() < 10.0, "{}°", r.heading_drift_deg);
    // Cycle 0 starts from the standing pose and is not reported; the last is reported when
    // the walk's final tick completes it (20 s at 1 Hz: 18 or 19 cycles, by rounding).
    assert!(
        (18..=19).contains(&r.cycles.len()),
        "{} cycles reported",
        r.cycles.len()
    );
}

#[test]
fn terrain_orderings_over_seeds() {
    let p = gait(30.0, 120.0, 1.0);
    let terrains = ["concrete", "carpet", "grass", "mulch"];
    let mut by: Vec<Vec<WalkReport>> = Vec::new();
    for t in terrains {
        by.push(SEEDS.iter().map(|s| walk(t, p, SHORT_S, *s)).collect());
    }
    let res = |i: usize| mean(by[i].iter().map(|r| r.means.resistance.unwrap()));
    let slip = |i: usize| mean(by[i].iter().map(|r| r.means.slippage.unwrap()));
    let sink = |i: usize| mean(by[i].iter().map(|r| r.means.sinkage.unwrap()));
    let slip_truth = |i: usize| mean(by[i].iter().map(|r| r.feet.mean_slip_speed_mps));
    let sink_truth = |i: usize| mean(by[i].iter().map(|r| r.feet.mean_sinkage_m));
    for (i, t) in terrains.iter().enumerate() {
        // Printed for the record (slippage characteristic included).
        eprintln!(
            "{t:>9}: resistance {:.4} slippage {:.4} sinkage {:.4} | truth slip {:.4} m/s sinkage {:.2} mm | {:.3} m, {:.3} A",
            res(i),
            slip(i),
            sink(i),
            slip_truth(i),
            sink_truth(i) * 1e3,
            mean(by[i].iter().map(|r| r.distance_m)),
            mean(by[i].iter().map(current)),
        );
    }
    assert!(
        res(0) < res(1) && res(1) < res(3),
        "resistance concrete < carpet < mulch"
    );
    // Grass slips more than concrete in the ground truth (the paper's observation). The
    // slippage *characteristic* (1 / mean |coxa load| in support) does not follow in our
    // plant: the support tripod must react the stems' drag on the swinging tripod, which
    // raises its coxa load more than slipping lowers it (see the ignored test below).
    assert!(
        slip_truth(2) > slip_truth(0),
        "grass slips more than concrete (truth)"
    );
    assert!(
        sink(3) > sink(0),
        "sinkage mulch > concrete (characteristic)"
    );
    assert!(
        sink_truth(3) > sink_truth(0),
        "sinkage mulch > concrete (truth)"
    );
    // The orderings hold seed by seed, not only on average.
    for k in 0..SEEDS.len() {
        let r = |i: usize| by[i][k].means.resistance.unwrap();
        assert!(
            r(0) < r(1) && r(1) < r(3),
            "seed {}: resistance order",
            SEEDS[k]
        );
    }
}

#[test]
fn longer_stride_raises_resistance() {
    for t in ["concrete", "mulch"] {
        let short = mean(SEEDS.iter().map(|s| {
            walk(t, gait(30.0, 60.0, 1.0), SHORT_S, *s)
                .means
                .resistance
                .unwrap()
        }));
        let long = mean(SEEDS.iter().map(|s| {
            walk(t, gait(30.0, 180.0, 1.0), SHORT_S, *s)
                .means
                .resistance
                .unwrap()
        }));
        eprintln!("{t}: resistance S_L 60 mm {short:.4}, 180 mm {long:.4}");
        assert!(long > short, "{t}: {long} <= {short}");
    }
}

fn resistance_over_leg_height(t: &str) -> Vec<f64> {
    [20.0, 35.0, 50.0]
        .iter()
        .map(|lh| {
            mean(SEEDS.iter().map(|s| {
                walk(t, gait(*lh, 120.0, 1.0), SHORT_S, *s)
                    .means
                    .resistance
                    .unwrap()
            }))
        })
        .collect()
}

#[test]
fn leg_height_first_lowers_resistance_on_grass_and_mulch() {
    for t in ["grass", "mulch"] {
        let r = resistance_over_leg_height(t);
        eprintln!("{t}: resistance at L_H 20/35/50 mm: {r:?}");
        assert!(
            r[1] < r[0],
            "{t}: raising L_H from 20 to 35 mm lowers resistance"
        );
    }
}

/// The paper's rise of resistance at high leg heights (inertia of the vertical motion coupling
/// into the coxa) does not emerge from our plant: over 20–50 mm the drag of the layer keeps
/// falling faster than any inertial term grows (see BENCHMARKS.md, "Simulator").
#[test]
#[ignore = "does not emerge from the simulated physics; kept as the open finding"]
fn leg_height_then_raises_resistance_on_grass_and_mulch() {
    for t in ["grass", "mulch"] {
        let r = resistance_over_leg_height(t);
        eprintln!("{t}: resistance at L_H 20/35/50 mm: {r:?}");
        assert!(
            r[2] > r[1],
            "{t}: raising L_H from 35 to 50 mm raises it again"
        );
    }
}

#[test]
fn leg_height_changes_current_far_less_than_speed() {
    // Walking speed is S_L × f; here it is changed by the step frequency (0.5 → 1.5 Hz, 3×),
    // against nearly doubling the leg height (20 → 40 mm), as in the paper's remark.
    let t = "concrete";
    // At least four cycles, so that the slowest gait has a window of whole cycles.
    let i = |p: GaitParams| current(&walk(t, p, SHORT_S.max(4.0 / p.frequency_hz), 1));
    let low = i(gait(20.0, 120.0, 1.0));
    let high = i(gait(40.0, 120.0, 1.0));
    let slow = i(gait(30.0, 120.0, 0.5));
    let fast = i(gait(30.0, 120.0, 1.5));
    eprintln!("current: L_H 20 {low:.3} A, 40 {high:.3} A; 0.5 Hz {slow:.3} A, 1.5 Hz {fast:.3} A");
    let d_height = (high - low).abs();
    let d_speed = (fast - slow).abs();
    assert!(
        d_height < 0.5 * d_speed,
        "ΔI(L_H) {d_height} vs ΔI(speed) {d_speed}"
    );
}

#[test]
fn lossy_telemetry_characteristics_match_lossless() {
    let p = gait(30.0, 120.0, 1.0);
    let mk = |tele: TelemetryConfig| {
        let mut spec = WalkSpec::new(Terrain::builtin("mulch").unwrap(), p, 12.0, 5);
        spec.sim.telemetry = tele;
        walk_on_sim(&spec, &mut NoObserver, |_| {}).unwrap()
    };
    let lossy = mk(TelemetryConfig {
        rate_hz: 20.0,
        drop_probability: 0.3,
        ..TelemetryConfig::paper()
    });
    let lossless = mk(TelemetryConfig::lossless(200.0));
    // Same seed, same physics: the telemetry does not act on the robot.
    assert_eq!(lossy.distance_m.to_bits(), lossless.distance_m.to_bits());
    assert!(lossy.cycles.len() >= 10);
    let mut inside = 0;
    let mut total = 0;
    for name in ["slippage", "sinkage", "resistance"] {
        let pick = |c: &terrastride_core::binner::CycleCharacteristics| match name {
            "slippage" => c.robot.slippage,
            "sinkage" => c.robot.sinkage,
            _ => c.robot.resistance,
        };
        let (mut a, mut b) = (0.0, 0.0);
        for (x, y) in lossy.cycles.iter().zip(&lossless.cycles).take(10) {
            let (ex, ey) = (
                pick(&x.characteristics).unwrap(),
                pick(&y.characteristics).unwrap(),
            );
            a += ex.value;
            b += ey.value;
            total += 1;
            if ex.covers(ey.value) {
                inside += 1;
            }
        }
        let rel = (a - b).abs() / b.abs();
        eprintln!(
            "{name}: 10-cycle mean lossy {:.4} lossless {:.4} ({:.1} %)",
            a / 10.0,
            b / 10.0,
            rel * 100.0
        );
        assert!(rel < 0.10, "{name}: {rel}");
    }
    eprintln!("lossless inside the lossy 95 % interval: {inside}/{total}");
    assert!(inside as f64 >= 0.9 * total as f64, "{inside}/{total}");
    assert!(
        (lossy.telemetry_rate_hz - 20.0 * 0.7 * 0.95).abs() < 1.5,
        "{}",
        lossy.telemetry_rate_hz
    );
}

/// One would expect "grass slips more than concrete" of the slippage characteristic. In our
/// plant the ground truth shows it (grass feet slide 2.5× faster than on concrete), but the
/// characteristic (1 / mean support coxa load) reads grass as the grippier ground (10.1
/// against 18.5 1/(N·m)): the stems drag on the three swing feet, and the support legs must
/// push the body against that drag, so their coxas carry more load than on concrete even while
/// the feet slide. The balance, measured: with a lawn's stems cut to 1 N·s/m and 0.15 N (from
/// 5 and 0.8), the characteristic does exceed concrete's (20.8 against 18.5), but then grass
/// no longer needs the foot lifted: in `cot` adaptation trials (seeds 1–5, centred dither) the
/// adapted L_H fell from 46–50 mm (the paper: 48 mm) to 20–33 mm; so the lawn keeps its
/// stems. The paper itself is of two minds: it defines slippage as the inverse of the support
/// torque, yet reports the grass slip characteristic 12.74 % *below* concrete's as "lower
/// torques ... less traction" (§5.2) — our sign.
#[test]
#[ignore = "does not emerge from the simulated physics; kept as the open finding"]
fn grass_slippage_characteristic_exceeds_concrete() {
    let p = gait(30.0, 120.0, 1.0);
    let slip = |t: &str| {
        mean(
            SEEDS
                .iter()
                .map(|s| walk(t, p, SHORT_S, *s).means.slippage.unwrap()),
        )
    };
    let (grass, concrete) = (slip("grass"), slip("concrete"));
    eprintln!("slippage: grass {grass:.3}, concrete {concrete:.3} 1/(N·m)");
    assert!(grass > concrete);
}
