//! The terrain node, sans-IO: its figures are `replay`'s for the same samples, bad and
//! out-of-order messages change nothing but their counters, its recommended gait stays in
//! its bounds, and it holds the gait when its input stops.

use std::io::Read;

use proptest::prelude::*;
use terrastride_gait::cpg::{GaitBounds, GaitParams};
use terrastride_logs::map::{QUADRUPED_MAP_TOML, RobotMap};
use terrastride_logs::replay::{ReplayCycle, replay_csv};
use terrastride_logs::synth::{SynthConfig, SynthLoads, SynthLog};
use terrastride_ros2::msgs::{GaitParameters, Header, JointState, Time};
use terrastride_ros2::node::{
    AdaptSettings, NodeOutput, NodeSettings, ObjectiveChoice, TerrainNode,
};

/// The quadruped map with its time column in integer nanoseconds (so that a CSV's times and
/// the messages' stamps are the same to the bit).
fn map() -> (RobotMap, String) {
    let text = QUADRUPED_MAP_TOML.replacen(
        "column = \"time_s\"\nunit = \"s\"",
        "column = \"time_ns\"\nunit = \"ns\"",
        1,
    );
    (RobotMap::from_toml_str(&text, "test").unwrap(), text)
}

/// A synthetic log as a wide CSV with `time_ns`, and the same rows as JointState messages.
fn log(cfg: SynthConfig) -> (String, Vec<JointState>) {
    let mut text = String::new();
    SynthLog::new(cfg).read_to_string(&mut text).unwrap();
    let mut lines = text.lines();
    let cols: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .skip(1)
        .map(String::from)
        .collect();
    let mut csv = format!("time_ns,{}\n", cols.join(","));
    let mut msgs = Vec::new();
    for line in lines {
        let (t, rest) = line.split_once(',').unwrap();
        let ns = (t.parse::<f64>().unwrap() * 1e9).round() as i64 + 1_000_000_000;
        csv += &format!("{ns},{rest}\n");
        let mut msg = JointState {
            header: Header {
                stamp: Time::from_nanos(ns),
                frame_id: String::new(),
            },
            ..JointState::default()
        };
        let cells: Vec<&str> = rest.split(',').collect();
        for (c, v) in cols.iter().zip(&cells) {
            let (joint, signal) = c.rsplit_once('_').unwrap();
            if v.is_empty() || !(signal == "load" || signal == "position") {
                continue;
            }
            let i = match msg.name.iter().position(|n| n == joint) {
                Some(i) => i,
                None => {
                    msg.name.push(joint.to_string());
                    msg.position.push(f64::NAN);
                    msg.effort.push(f64::NAN);
                    msg.name.len() - 1
                }
            };
            let value: f64 = v.parse().unwrap();
            if signal == "load" {
                msg.effort[i] = value;
            } else {
                msg.position[i] = value;
            }
        }
        msgs.push(msg);
    }
    (csv, msgs)
}

fn clean(seed: u64, loads: SynthLoads) -> SynthConfig {
    SynthConfig {
        duration_s: 16.0,
        rate_hz: 200.0,
        position_noise_rad: 0.002,
        load_noise_nm: 0.1,
        seed,
        loads,
        ..SynthConfig::default()
    }
}

fn node(adapt: Option<AdaptSettings>) -> TerrainNode {
    TerrainNode::new(NodeSettings {
        map: map().0,
        adapt,
        silence_s: 1.0,
        frame_id: "base_link".into(),
    })
    .unwrap()
}

fn run(node: &mut TerrainNode, msgs: &[JointState]) -> Vec<NodeOutput> {
    run_with_gaits(node, msgs).0
}

/// The cycles, and every recommendation published (with a cycle or held back).
fn run_with_gaits(
    node: &mut TerrainNode,
    msgs: &[JointState],
) -> (Vec<NodeOutput>, Vec<GaitParameters>) {
    let mut out = Vec::new();
    let mut gaits = Vec::new();
    for (i, m) in msgs.iter().enumerate() {
        let before = out.len();
        node.joint_state(m, i as f64 * 1e-3, &mut out);
        gaits.extend(out[before..].iter().filter_map(|o| o.gait.clone()));
        gaits.extend(node.take_due_gaits());
    }
    (out, gaits)
}

fn replayed(csv: &str) -> Vec<ReplayCycle> {
    let mut cycles = Vec::new();
    replay_csv(csv.as_bytes(), "log.csv", &map().0, |c| cycles.push(c)).unwrap();
    cycles
}

fn assert_same(out: &[NodeOutput], cycles: &[ReplayCycle]) {
    assert!(out.len() >= 10, "{} cycles", out.len());
    // The replay closes one more cycle at the end of its file.
    assert!(
        cycles.len() >= out.len(),
        "{} vs {}",
        cycles.len(),
        out.len()
    );
    for (o, c) in out.iter().zip(cycles) {
        let t = &o.characteristics;
        assert_eq!(t.cycle, c.characteristics.cycle);
        assert_eq!(t.cycle_start_s, c.reference.unwrap().start_s);
        let scopes = std::iter::once((&t.robot, &c.characteristics.robot))
            .chain(t.legs.iter().zip(&c.characteristics.legs));
        for (got, want) in scopes {
            for (g, w) in [
                (&got.slippage, &want.slippage),
                (&got.sinkage, &want.sinkage),
                (&got.resistance, &want.resistance),
            ] {
                match w {
                    Some(w) => {
                        assert!(g.valid);
                        assert_eq!(
                            (g.value, g.ci95_low, g.ci95_high),
                            (w.value, w.ci95_lo, w.ci95_hi)
                        );
                        assert_eq!(g.samples, w.samples);
                    }
                    None => assert!(!g.valid && g.value.is_nan()),
                }
            }
        }
    }
}

#[test]
fn node_figures_equal_a_replay_of_the_same_samples() {
    let (csv, msgs) = log(clean(3, SynthLoads::default()));
    let mut n = node(None);
    let out = run(&mut n, &msgs);
    assert_same(&out, &replayed(&csv));
    let c = n.counters();
    assert_eq!((c.malformed, c.out_of_order), (0, 0));
    assert_eq!(c.joint_states as usize, msgs.len());
    // The diagnostics carry the same robot figures.
    let d = &out[4].diagnostics.status[0];
    let sinkage = d
        .values
        .iter()
        .find(|kv| kv.key == "robot.sinkage_nm")
        .unwrap();
    assert!(
        sinkage.value.starts_with(&format!(
            "{:.6}",
            out[4].characteristics.robot.sinkage.value
        )),
        "{sinkage:?}"
    );
}

#[test]
fn malformed_and_out_of_order_messages_are_counted_and_change_no_figure() {
    let (csv, msgs) = log(clean(4, SynthLoads::default()));
    let mut messy = Vec::new();
    for (i, m) in msgs.iter().enumerate() {
        messy.push(m.clone());
        if i % 97 == 50 {
            // Lengths that do not match the names.
            let mut bad = m.clone();
            bad.effort.pop();
            messy.push(bad);
            // No stamp.
            let mut unstamped = m.clone();
            unstamped.header.stamp = Time::default();
            messy.push(unstamped);
        }
        if i % 131 == 70 && i > 400 {
            // A message from two seconds ago, delivered late.
            messy.push(msgs[i - 400].clone());
        }
    }
    let mut n = node(None);
    let out = run(&mut n, &messy);
    assert_same(&out, &replayed(&csv));
    let c = n.counters();
    let bad = (0..msgs.len()).filter(|i| i % 97 == 50).count() as u64;
    let late = (0..msgs.len())
        .filter(|i| i % 131 == 70 && *i > 400)
        .count() as u64;
    assert_eq!(c.malformed, 2 * bad);
    assert_eq!(c.out_of_order, late);
}

fn adapt(objective: ObjectiveChoice) -> AdaptSettings {
    AdaptSettings {
        objective,
        bounds: GaitBounds {
            leg_height_m: [0.02, 0.05],
            stride_m: [0.02, 0.1955],
            frequency_hz: [0.1, 2.0],
        },
        initial: GaitParams {
            leg_height_m: 0.035,
            stride_m: 0.08,
            frequency_hz: 1.0,
        },
        mass_kg: 2.5,
        initial_cycles: 3,
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    /// Whatever the ground feels like, every recommendation lies inside the bounds, and the
    /// filter starts after the initial cycles.
    #[test]
    fn the_recommended_gait_never_leaves_its_bounds(
        seed in 0u64..1000,
        resistance in 0.05f64..3.0,
        support in 0.05f64..3.0,
        sinkage in 0.05f64..5.0,
    ) {
        let loads = SynthLoads { resistance_nm: resistance, support_nm: support, lift_nm: 0.5, sinkage_nm: sinkage };
        let (_, msgs) = log(clean(seed, loads));
        let mut n = node(Some(adapt(ObjectiveChoice::Torque)));
        let (out, gaits) = run_with_gaits(&mut n, &msgs);
        prop_assert!(gaits.len() + 2 >= out.len(), "{} gaits for {} cycles", gaits.len(), out.len());
        prop_assert!(gaits.iter().any(|g| g.adapting), "never adapted");
        prop_assert_eq!(n.counters().mixed_cycles, 0);
        for g in &gaits {
            for (v, lo, hi) in [
                (g.leg_height_m, g.leg_height_min_m, g.leg_height_max_m),
                (g.nominal_leg_height_m, g.leg_height_min_m, g.leg_height_max_m),
                (g.stride_length_m, g.stride_length_min_m, g.stride_length_max_m),
                (g.nominal_stride_length_m, g.stride_length_min_m, g.stride_length_max_m),
            ] {
                prop_assert!(v.is_finite() && v >= lo && v <= hi, "{} outside [{}, {}]", v, lo, hi);
            }
        }
    }
}

#[test]
fn silence_is_reported_once_and_holds_the_nominal_gait() {
    let (_, msgs) = log(clean(5, SynthLoads::default()));
    let mut n = node(Some(adapt(ObjectiveChoice::Torque)));
    let (_, gaits) = run_with_gaits(&mut n, &msgs);
    let last = gaits.last().unwrap().clone();
    assert!(last.adapting);
    let end = msgs.len() as f64 * 1e-3;
    assert!(
        n.idle(end + 0.5).is_none(),
        "silent for less than the timeout"
    );
    let s = n.idle(end + 1.5).expect("silence after the timeout");
    let held = s.gait.unwrap();
    assert!(!held.adapting);
    assert_eq!(held.leg_height_m, last.nominal_leg_height_m);
    assert_eq!(held.stride_length_m, last.nominal_stride_length_m);
    assert_eq!(s.diagnostics.status[0].level, 3, "STALE");
    assert!(n.idle(end + 5.0).is_none(), "reported once");
    assert_eq!(n.recommended().unwrap().leg_height_m, held.leg_height_m);
    assert_eq!(n.counters().silences, 1);
}

#[test]
fn a_restarted_clock_starts_the_node_afresh_instead_of_deafening_it() {
    let (csv, msgs) = log(clean(6, SynthLoads::default()));
    let mut n = node(None);
    let first = run(&mut n, &msgs);
    // The same robot again, its clock from the start (a second simulation, a reboot).
    let mut again = Vec::new();
    for (i, m) in msgs.iter().enumerate() {
        n.joint_state(m, 100.0 + i as f64 * 1e-3, &mut again);
    }
    let c = n.counters();
    assert_eq!(c.clock_resets, 1);
    assert_eq!(c.out_of_order, 0);
    // After the restart the node gives what a fresh one gives.
    assert_eq!(again.len(), first.len());
    assert_same(&again, &replayed(&csv));
}

#[test]
fn a_silence_while_the_initial_gait_is_measured_does_not_stop_the_adaptation() {
    let (_, msgs) = log(clean(7, SynthLoads::default()));
    let mut n = node(Some(adapt(ObjectiveChoice::Torque)));
    let mut out = Vec::new();
    let mut gaits = Vec::new();
    // Two seconds: fewer cycles than the three the initial gait is measured over.
    let (head, tail) = msgs.split_at(msgs.len() / 8);
    for (i, m) in head.iter().enumerate() {
        n.joint_state(m, i as f64 * 1e-3, &mut out);
    }
    assert!(out.iter().all(|o| !o.gait.as_ref().unwrap().adapting));
    let end = head.len() as f64 * 1e-3;
    let s = n.idle(end + 2.0).expect("a silence");
    assert!(!s.gait.unwrap().adapting);
    for (i, m) in tail.iter().enumerate() {
        let before = out.len();
        n.joint_state(m, end + 3.0 + i as f64 * 1e-3, &mut out);
        gaits.extend(out[before..].iter().filter_map(|o| o.gait.clone()));
        gaits.extend(n.take_due_gaits());
    }
    assert!(
        gaits.iter().any(|g| g.adapting),
        "never adapted after the silence"
    );
}
