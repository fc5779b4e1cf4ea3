//! Whatever the input — NaN, ±∞, spikes, zeros, negative values, walked gaits out of
//! bounds — the Dual EKF never panics, never holds a non-finite state, and never leaves the
//! bounds.

use proptest::prelude::*;
use terrastride_core::characteristics::PerCharacteristic;
use terrastride_core::dual_ekf::{
    CycleObservation, DitherAtBound, DualEkf, DualEkfConfig, FilterEvent, Measurement, Objective,
};

/// One cycle of input: characteristics, cost of transport, sigma, walked gait (as fractions
/// of the range), and whether the walked gait is the filter's own command.
type WildCycle = (
    PerCharacteristic<Option<f64>>,
    Option<f64>,
    Option<f64>,
    [f64; 2],
    bool,
);

fn wild_value() -> impl Strategy<Value = Option<f64>> {
    prop_oneof![
        4 => (0.05f64..10.0).prop_map(Some),
        1 => Just(Some(f64::NAN)),
        1 => Just(Some(f64::INFINITY)),
        1 => Just(Some(f64::NEG_INFINITY)),
        1 => Just(Some(0.0)),
        1 => Just(Some(-1.0)),
        1 => Just(Some(1e300)),
        1 => Just(Some(1e-300)),
        1 => Just(None),
    ]
}

fn wild_gait() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => 0.0f64..1.0,
        1 => Just(f64::NAN),
        1 => Just(-5.0),
        1 => Just(7.0),
    ]
}

/// The default floor, the centred option's, and the largest allowed (`lo + 2d = hi`).
fn dither_floor() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.03), Just(0.06), Just(0.5)]
}

prop_compose! {
    fn cycle()(s in wild_value(), k in wild_value(), r in wild_value(), c in wild_value(),
               sig in prop_oneof![Just(None), Just(Some(f64::NAN)), Just(Some(0.0)), (1e-6f64..1.0).prop_map(Some)],
               g0 in wild_gait(), g1 in wild_gait(), follow in any::<bool>())
        -> WildCycle {
        (PerCharacteristic { slippage: s, sinkage: k, resistance: r }, c, sig, [g0, g1], follow)
    }
}

fn check(objective: Objective, centred: bool, dither_floor: f64, cycles: &[WildCycle]) {
    let lo = [20.0, 20.0];
    let hi = [50.0, 240.0];
    let mut cfg = DualEkfConfig::new(lo.to_vec(), hi.to_vec(), objective).unwrap();
    cfg.dither_at_bound = if centred {
        DitherAtBound::Centre
    } else {
        DitherAtBound::Reflect
    };
    cfg.dither_floor = dither_floor;
    let mut f = DualEkf::new(cfg, &[35.0, 130.0]).unwrap();
    for (ch, cot, sigma, g, follow) in cycles {
        // Mostly walk what the filter asked for; sometimes report something else entirely.
        let walked: Vec<f64> = if *follow {
            f.command_mm().to_vec()
        } else {
            (0..2).map(|i| lo[i] + g[i] * (hi[i] - lo[i])).collect()
        };
        let m = |v: &Option<f64>| {
            v.map(|value| Measurement {
                value,
                sigma: *sigma,
            })
        };
        let obs = CycleObservation {
            walked_mm: &walked,
            characteristics: ch.map(|_, v| m(v)),
            cot: m(cot),
        };
        let u = f.step(&obs);
        for i in 0..2 {
            for v in [u.nominal_mm[i], u.command_mm[i]] {
                assert!(
                    v.is_finite() && v >= lo[i] && v <= hi[i],
                    "gait {v} out of [{}, {}]",
                    lo[i],
                    hi[i]
                );
            }
        }
        if let Some(o) = &u.optimum_mm {
            assert!(
                o.iter()
                    .enumerate()
                    .all(|(i, v)| v.is_finite() && *v >= lo[i] && *v <= hi[i])
            );
        }
        if let Some(j) = u.predicted_objective {
            assert!(j.is_finite());
        }
        let bad_walk = walked
            .iter()
            .enumerate()
            .any(|(i, v)| !(v.is_finite() && *v >= lo[i] && *v <= hi[i]));
        assert_eq!(bad_walk, u.events.contains(&FilterEvent::WalkedRejected));
        if !bad_walk {
            for (c, v) in [ch.slippage, ch.sinkage, ch.resistance].iter().enumerate() {
                if let Some(x) = v {
                    let rejected = u.events.iter().any(|e| matches!(e, FilterEvent::MeasurementRejected { value, .. } if value.to_bits() == x.to_bits()));
                    if !(x.is_finite() && *x > 0.0) {
                        assert!(rejected, "characteristic {c}: bad value {x} not reported");
                    }
                }
            }
        }
        for c in terrastride_core::characteristics::Characteristic::ALL {
            if let Some(theta) = f.model_parameters(c) {
                assert!(theta.iter().all(|v| v.is_finite()));
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]
    #[test]
    fn dual_ekf_survives_any_input_torque(cycles in proptest::collection::vec(cycle(), 1..14),
                                                 centred in any::<bool>(), floor in dither_floor()) {
        check(Objective::Torque { weights: PerCharacteristic { slippage: 2.0, sinkage: 3.0, resistance: 1.0 } }, centred, floor, &cycles);
    }

    #[test]
    fn dual_ekf_survives_any_input_cot(cycles in proptest::collection::vec(cycle(), 1..14),
                                              centred in any::<bool>(), floor in dither_floor()) {
        check(Objective::Cot, centred, floor, &cycles);
    }
}

#[test]
fn config_errors_name_the_field() {
    let w = PerCharacteristic {
        slippage: 1.0,
        sinkage: 1.0,
        resistance: 1.0,
    };
    let e =
        DualEkfConfig::new(vec![20.0], vec![10.0], Objective::Torque { weights: w }).unwrap_err();
    assert!(e.to_string().contains("lower_mm/upper_mm"), "{e}");
    let z = PerCharacteristic {
        slippage: 0.0,
        sinkage: 0.0,
        resistance: 0.0,
    };
    let e =
        DualEkfConfig::new(vec![20.0], vec![50.0], Objective::Torque { weights: z }).unwrap_err();
    assert!(e.to_string().contains("objective.weights"), "{e}");
    let cfg = DualEkfConfig::new(vec![20.0, 20.0], vec![50.0, 240.0], Objective::Cot).unwrap();
    assert!(DualEkf::new(cfg, &[30.0]).is_err());
}
