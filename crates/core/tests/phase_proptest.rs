//! The recovered-phase detector on arbitrary input: NaN, ±∞, spikes, duplicates, out-of-order
//! and wildly spaced timestamps never panic and never produce a bad cycle.

use proptest::prelude::*;
use terrastride_core::phase::{RecoveredPhase, RecoveredPhaseConfig};

fn time() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => 0.0f64..30.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => -1e12f64..1e12,
    ]
}

fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -0.5f64..0.5,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => prop::num::f64::ANY,
        1 => -1e300f64..1e300,
    ]
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 300,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn arbitrary_streams_are_safe(
        samples in prop::collection::vec((time(), value(), 0u8..4), 0..600),
        sorted in any::<bool>(),
    ) {
        let mut samples = samples;
        if sorted {
            samples.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        let mut rec = RecoveredPhase::new(RecoveredPhaseConfig::default());
        let mut cycles = Vec::new();
        let mut pushed = 0u64;
        for (t, v, dup) in &samples {
            // Repeat some samples (duplicates) and a sinusoid-ish part so cycles do close.
            for _ in 0..=(*dup == 0) as usize {
                rec.push(*t, *v);
                pushed += 1;
            }
            while let Some(c) = rec.pop_closed() {
                cycles.push(c);
            }
        }
        rec.flush();
        while let Some(c) = rec.pop_closed() {
            cycles.push(c);
        }
        let n = rec.counters();
        prop_assert_eq!(n.pushed, pushed);
        // Every rejected cycle has its reason counted.
        prop_assert_eq!(
            n.cycles_rejected,
            n.rejected_period_bounds + n.rejected_no_sweep + n.rejected_asymmetric + n.rejected_period_jump
        );
        let cfg = RecoveredPhaseConfig::default();
        for w in cycles.windows(2) {
            prop_assert!(w[1].index > w[0].index);
            prop_assert!(w[1].start_s >= w[0].end_s - 1e-9 || w[1].index > w[0].index + 1);
        }
        for c in &cycles {
            prop_assert!(c.start_s.is_finite() && c.end_s.is_finite());
            prop_assert!(c.period_s() >= cfg.min_period_s && c.period_s() <= cfg.max_period_s);
            let p = c.phase_of(c.start_s + 0.5 * c.period_s()).unwrap();
            prop_assert!(p.deg() >= 0.0 && p.deg() < 360.0);
        }
        if let Some(p) = rec.estimate_phase(15.0) {
            prop_assert!(p.deg() >= 0.0 && p.deg() < 360.0);
        }
    }

    /// A clean wave with noise spikes and NaNs mixed in still yields cycles with the right
    /// period.
    #[test]
    fn a_wave_with_garbage_mixed_in_still_closes_cycles(
        garbage in prop::collection::vec((0usize..2000, value()), 0..60),
        freq in 0.5f64..2.0,
    ) {
        let mut rec = RecoveredPhase::new(RecoveredPhaseConfig::default());
        let mut cycles = Vec::new();
        for i in 0..2000 {
            let t = i as f64 / 50.0;
            let v = -0.3 * (2.0 * std::f64::consts::PI * freq * t).cos();
            rec.push(t, v);
            for (at, g) in &garbage {
                // Decoding garbage: NaN, ±∞ and values beyond the range of a joint angle.
                if *at == i && (g.is_nan() || g.abs() > 10.0) {
                    rec.push(t + 0.001, *g);
                }
            }
            while let Some(c) = rec.pop_closed() {
                cycles.push(c);
            }
        }
        prop_assert!(cycles.len() as f64 >= 40.0 * freq - 3.0, "{} cycles at {} Hz", cycles.len(), freq);
        for c in &cycles {
            prop_assert!((c.period_s() * freq - 1.0).abs() < 0.01);
        }
    }
}

/// In-range spikes (a position read as 3 rad among ±0.3 rad) disturb at most the cycles
/// around them; the hysteresis (median of the last swings) does not stay inflated.
#[test]
fn in_range_spikes_are_recovered_from() {
    let mut rec = RecoveredPhase::new(RecoveredPhaseConfig::default());
    let mut cycles = Vec::new();
    for i in 0..(60 * 20) {
        let t = i as f64 / 20.0;
        let mut v = -0.3 * (2.0 * std::f64::consts::PI * t).cos();
        if i % 200 == 57 {
            v = if i % 400 == 57 { 3.0 } else { -3.0 };
        }
        rec.push(t, v);
        while let Some(c) = rec.pop_closed() {
            cycles.push(c);
        }
    }
    let good = cycles
        .iter()
        .filter(|c| {
            (c.period_s() - 1.0).abs() < 0.01 && (c.start_s - c.start_s.round()).abs() < 0.01
        })
        .count();
    eprintln!(
        "in-range spikes: {good} good cycles of {}, {} spikes screened",
        cycles.len(),
        rec.counters().spikes
    );
    assert_eq!(rec.counters().spikes, 6);
    // The spikes are screened out: no cycle is lost.
    assert!(good >= 57, "{good} good cycles of {}", cycles.len());
    assert!(
        cycles
            .iter()
            .all(|c| (c.start_s - c.start_s.round()).abs() < 0.05),
        "a spike moved a cycle start: {cycles:?}"
    );
    assert!(cycles.iter().filter(|c| c.start_s > 50.0).count() >= 8);
}
