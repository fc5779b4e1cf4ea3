//! The binner on arbitrary sample sequences: NaN, ±∞, huge spikes, duplicates, out-of-order
//! timestamps, unknown legs, arbitrary phases and nonsense cycles never panic, never give a
//! non-finite statistic, and the counters always add up.

use proptest::prelude::*;
use terrastride_core::binner::{BinnerConfig, CycleCharacteristics, Estimate, PhaseBinner};
use terrastride_core::characteristics::Characteristic;
use terrastride_core::phase::{ClosedCycle, GaitPhase, LegSections};
use terrastride_core::telemetry::{JointRole, ServoSample};

fn time() -> impl Strategy<Value = f64> {
    prop_oneof![
        10 => 0.0f64..20.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => -1e15f64..1e15,
        1 => Just(5.0), // duplicates
    ]
}

fn load() -> impl Strategy<Value = f64> {
    prop_oneof![
        10 => -1.5f64..1.5,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => -1e300f64..1e300,
        1 => -99.9f64..99.9, // spikes just inside the accepted range
        1 => Just(0.0),
    ]
}

fn role() -> impl Strategy<Value = JointRole> {
    prop_oneof![
        Just(JointRole::Coxa),
        Just(JointRole::Femur),
        Just(JointRole::Tibia)
    ]
}

#[derive(Clone, Debug)]
enum Op {
    /// Push with the reference phase in turns (None: unphased).
    Push(ServoSample, Option<f64>),
    PushLeg(ServoSample, Option<f64>),
    Buffer(ServoSample),
    Close(i64),
    Cycle(ClosedCycle),
    Discard,
}

fn sample() -> impl Strategy<Value = ServoSample> {
    (time(), 0u8..8, role(), load()).prop_map(|(time_s, leg, joint, load_nm)| ServoSample {
        time_s,
        leg,
        joint,
        load_nm,
        position_rad: 0.0,
    })
}

fn turns() -> impl Strategy<Value = Option<f64>> {
    prop_oneof![
        8 => (0.0f64..25.0).prop_map(Some),
        1 => Just(None),
        1 => Just(Some(f64::NAN)),
        1 => (-1e12f64..1e12).prop_map(Some),
        1 => Just(Some(9.2e18)),
    ]
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        20 => (sample(), turns()).prop_map(|(s, p)| Op::Push(s, p)),
        5 => (sample(), turns()).prop_map(|(s, p)| Op::PushLeg(s, p)),
        20 => sample().prop_map(Op::Buffer),
        3 => prop_oneof![-5i64..30, Just(i64::MAX), Just(i64::MIN)].prop_map(Op::Close),
        3 => (prop_oneof![-3i64..30, Just(i64::MAX)], time(), -1.0f64..3.0)
            .prop_map(|(index, start_s, len)| Op::Cycle(ClosedCycle { index, start_s, end_s: start_s + len })),
        1 => Just(Op::Discard),
    ]
}

fn check_estimate(e: &Estimate) -> Result<(), TestCaseError> {
    for x in [e.value, e.std_err, e.ci95_lo, e.ci95_hi, e.dof] {
        prop_assert!(x.is_finite(), "{e:?}");
    }
    prop_assert!(e.std_err >= 0.0 && e.ci95_lo >= 0.0, "{e:?}");
    prop_assert!(e.ci95_lo <= e.value && e.value <= e.ci95_hi, "{e:?}");
    prop_assert!(e.samples >= 2 && e.legs >= 1, "{e:?}");
    Ok(())
}

fn check_report(r: &CycleCharacteristics, legs: usize) -> Result<(), TestCaseError> {
    prop_assert_eq!(r.legs.len(), legs);
    prop_assert_eq!(r.section_counts.len(), legs);
    let total: u64 = r
        .section_counts
        .iter()
        .flatten()
        .flatten()
        .map(|c| u64::from(*c))
        .sum();
    prop_assert_eq!(total, r.samples);
    for c in Characteristic::ALL {
        let mut with = 0;
        for l in &r.legs {
            if let Some(e) = l.get(c) {
                check_estimate(e)?;
                prop_assert_eq!(e.legs, 1);
                with += 1;
            }
        }
        match r.robot.get(c) {
            Some(e) => {
                check_estimate(e)?;
                prop_assert_eq!(e.legs as usize, with);
            }
            None => prop_assert_eq!(with, 0),
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 400,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn arbitrary_operations_keep_the_books(
        ops in prop::collection::vec(op(), 0..400),
        ring in prop_oneof![Just(0usize), Just(3), Just(64), Just(4096)],
        min_samples in 0u32..4,
    ) {
        let mut cfg = BinnerConfig::new(vec![0.0, 180.0, 0.0, 180.0, 0.0, 180.0]);
        cfg.ring_capacity = ring;
        cfg.min_samples_per_section = min_samples;
        let mut binner = PhaseBinner::new(cfg).unwrap();
        let mut pushed = 0u64;
        let mut last_cycle: Option<i64> = None;
        for op in ops {
            let reports = match op {
                Op::Push(s, p) => {
                    pushed += 1;
                    let _ = binner.push(&s, p.and_then(GaitPhase::from_turns));
                    Vec::new()
                }
                Op::PushLeg(s, p) => {
                    pushed += 1;
                    let _ = binner.push_leg_phase(&s, p.and_then(GaitPhase::from_turns));
                    Vec::new()
                }
                Op::Buffer(s) => {
                    pushed += 1;
                    let _ = binner.buffer(&s);
                    Vec::new()
                }
                Op::Close(k) => binner.close_through(k),
                Op::Cycle(c) => binner.cycle_closed(&c),
                Op::Discard => {
                    binner.discard_pending();
                    Vec::new()
                }
            };
            for r in &reports {
                check_report(r, 6)?;
                // Reports come out in strictly increasing cycle order.
                if let Some(last) = last_cycle {
                    prop_assert!(r.cycle > last, "{} after {}", r.cycle, last);
                }
                last_cycle = Some(r.cycle);
            }
            let n = binner.counters();
            prop_assert_eq!(n.pushed, pushed);
            prop_assert_eq!(n.pushed, n.binned + n.pending + n.rejected.total());
            prop_assert!(n.pending <= ring as u64);
        }
        // Closing everything leaves only the ring, and discarding it empties the books.
        for r in binner.close_through(i64::MAX) {
            check_report(&r, 6)?;
        }
        binner.discard_pending();
        let n = binner.counters();
        prop_assert_eq!(n.pending, 0);
        prop_assert_eq!(n.pushed, n.binned + n.rejected.total());
    }

    /// Valid samples with phases are binned exactly once and the statistics match a direct
    /// computation (mean of |load| per leg, joint, section).
    #[test]
    fn statistics_match_a_direct_computation(
        loads in prop::collection::vec((0u8..2, role(), -1.5f64..1.5, 0.0f64..1.0), 1..300),
    ) {
        let mut binner = PhaseBinner::new(BinnerConfig::new(vec![0.0, 180.0])).unwrap();
        let mut direct = vec![vec![Vec::new(); 3]; 2]; // [leg][role] -> (section, |load|)
        for (i, (leg, joint, load_nm, phase)) in loads.iter().enumerate() {
            let s = ServoSample { time_s: i as f64, leg: *leg, joint: *joint, load_nm: *load_nm, position_rad: 0.0 };
            // Reference phase within cycle 1; leg 1 is half a cycle ahead.
            let p = GaitPhase::from_turns(1.0 + phase).unwrap();
            binner.push(&s, Some(p)).unwrap();
            let lp = p.leg_phase([0.0, 180.0][*leg as usize]).unwrap();
            direct[*leg as usize][joint.index()].push((lp.cycle(), lp.section().index(), load_nm.abs()));
        }
        let reports = binner.close_through(2);
        for r in &reports {
            for (leg, per_role) in direct.iter().enumerate() {
                let in_cycle = |role: usize, sec: usize| -> Vec<f64> {
                    per_role[role]
                        .iter()
                        .filter(|(c, s, _)| *c == r.cycle && *s == sec)
                        .map(|(_, _, x)| *x)
                        .collect()
                };
                for role in 0..3 {
                    for sec in 0..3 {
                        prop_assert_eq!(r.section_counts[leg][role][sec] as usize, in_cycle(role, sec).len());
                    }
                }
                // Slippage = 1 / mean |coxa load| in support.
                let xs = in_cycle(0, 2);
                match r.legs[leg].slippage {
                    Some(e) => {
                        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
                        prop_assert!((e.value - 1.0 / mean.max(1e-3)).abs() <= 1e-9 * e.value.max(1.0));
                    }
                    None => prop_assert!(xs.len() < 2),
                }
                // Resistance = mean |coxa load| over lift and lower, pooled.
                let swing: Vec<f64> = in_cycle(0, 0).into_iter().chain(in_cycle(0, 1)).collect();
                if let Some(e) = r.legs[leg].resistance {
                    let mean = swing.iter().sum::<f64>() / swing.len() as f64;
                    prop_assert!((e.value - mean).abs() <= 1e-12);
                }
            }
        }
        let n = binner.counters();
        prop_assert_eq!(n.binned, loads.len() as u64);
    }

    /// With lift-off and touchdown anywhere in the cycle, every sample lands in the section
    /// its leg phase falls in, counted from the leg's lift-off, and in the cycle of the step
    /// (lift-off to lift-off) it belongs to: the counts match a direct computation in turns.
    #[test]
    fn samples_land_in_the_sections_their_lift_off_and_touchdown_imply(
        lift_off in prop::array::uniform2(-400.0f64..400.0),
        swing in prop::array::uniform2(5.0f64..355.0),
        loads in prop::collection::vec((0u8..2, role(), -1.5f64..1.5, 0.0f64..2.0), 1..300),
    ) {
        let offsets = [0.0, 180.0];
        let sections: Vec<LegSections> = (0..2)
            .map(|l| LegSections::new(lift_off[l], lift_off[l] + swing[l]).unwrap())
            .collect();
        let mut cfg = BinnerConfig::new(offsets.to_vec());
        cfg.leg_sections = sections.clone();
        let mut binner = PhaseBinner::new(cfg).unwrap();
        binner.close_through(0); // open the window at cycle 1, whatever comes first
        let mut direct = vec![[[0usize; 3]; 3]; 2 * 8]; // [cycle * 2 + leg][role][section]
        for (i, (leg, joint, load_nm, phase)) in loads.iter().enumerate() {
            let l = *leg as usize;
            let s = ServoSample { time_s: i as f64, leg: *leg, joint: *joint, load_nm: *load_nm, position_rad: 0.0 };
            let turns = 1.0 + phase; // cycles 1–2; their steps end by cycle 3
            binner.push(&s, GaitPhase::from_turns(turns)).unwrap();
            // Step turns: the reference plus (offset − lift-off) taken into [0, 1).
            let shift = ((offsets[l] - lift_off[l]) / 360.0).rem_euclid(1.0);
            let step_turns = turns + shift;
            let leg_deg = (turns * 360.0 + offsets[l]).rem_euclid(360.0);
            // Sample phases within 1e-9 of a boundary could round either way; skip them.
            let d = (leg_deg - lift_off[l]).rem_euclid(360.0);
            let near = |b: f64| (d - b).abs() < 1e-6 || (d - b).abs() > 360.0 - 1e-6;
            prop_assume!(!near(0.0) && !near(swing[l] / 2.0) && !near(swing[l]));
            let cycle = step_turns.floor() as usize;
            let sec = sections[l].section_of(leg_deg).unwrap().index();
            direct[cycle * 2 + l][joint.index()][sec] += 1;
        }
        let reports = binner.close_through(5);
        let mut seen = 0usize;
        for r in &reports {
            for leg in 0..2 {
                prop_assert_eq!(
                    r.section_counts[leg].map(|row| row.map(|n| n as usize)),
                    direct[r.cycle as usize * 2 + leg],
                    "cycle {} leg {}", r.cycle, leg
                );
                seen += r.section_counts[leg].iter().flatten().map(|&n| n as usize).sum::<usize>();
            }
        }
        prop_assert_eq!(seen, loads.len());
    }
}
