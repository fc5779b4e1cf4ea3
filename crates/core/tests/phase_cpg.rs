//! Phase values, sections, leg offsets and the CPG's piecewise phase record (paper §3.1).

use proptest::prelude::*;
use rand::rngs::SmallRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use terrastride_core::phase::{CpgPhase, GaitPhase, PhaseError, Section, TRIPOD_SECOND_OFFSET_DEG};

#[test]
fn sections_follow_the_paper() {
    assert_eq!(Section::of(0.0), Some(Section::Lift));
    assert_eq!(Section::of(89.999), Some(Section::Lift));
    assert_eq!(Section::of(90.0), Some(Section::Lower));
    assert_eq!(Section::of(179.999), Some(Section::Lower));
    assert_eq!(Section::of(180.0), Some(Section::Support));
    assert_eq!(Section::of(359.999), Some(Section::Support));
    assert_eq!(Section::of(360.0), Some(Section::Lift));
    assert_eq!(Section::of(-10.0), Some(Section::Support));
    assert_eq!(Section::of(f64::NAN), None);
    assert_eq!(Section::of(f64::INFINITY), None);
    for s in Section::ALL {
        let (lo, hi) = s.range_deg();
        assert_eq!(Section::of(lo), Some(s));
        assert_eq!(Section::of(0.5 * (lo + hi)), Some(s));
        assert_eq!(Section::ALL[s.index()], s);
    }
}

#[test]
fn leg_phase_wraps_into_the_right_cycle() {
    let r = GaitPhase::new(7, 200.0).unwrap();
    let leg = r.leg_phase(TRIPOD_SECOND_OFFSET_DEG).unwrap();
    assert_eq!((leg.cycle(), leg.section()), (8, Section::Lift));
    assert!((leg.deg() - 20.0).abs() < 1e-12);
    let same = r.leg_phase(0.0).unwrap();
    assert_eq!(same, r);
    let r = GaitPhase::new(7, 100.0).unwrap();
    let leg = r.leg_phase(180.0).unwrap();
    assert_eq!((leg.cycle(), leg.section()), (7, Section::Support));
    // Negative and multi-turn angles normalise.
    let p = GaitPhase::new(3, -90.0).unwrap();
    assert_eq!((p.cycle(), p.deg()), (2, 270.0));
    let p = GaitPhase::new(3, 720.0 + 45.0).unwrap();
    assert_eq!((p.cycle(), p.deg()), (5, 45.0));
    assert!(GaitPhase::new(0, f64::NAN).is_none());
    let p = GaitPhase::from_turns(-0.25).unwrap();
    assert_eq!((p.cycle(), p.deg()), (-1, 270.0));
    assert!((GaitPhase::new(4, 90.0).unwrap().turns() - 4.25).abs() < 1e-15);
    assert!(GaitPhase::new(2, 10.0) < GaitPhase::new(2, 20.0));
    assert!(GaitPhase::new(2, 350.0) < GaitPhase::new(3, 0.0));
}

proptest! {
    #![proptest_config(ProptestConfig { failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn phase_is_always_normalised(cycle in -1_000_000i64..1_000_000, deg in -1e7f64..1e7, off in -720f64..720.0) {
        let p = GaitPhase::new(cycle, deg).unwrap();
        prop_assert!(p.deg() >= 0.0 && p.deg() < 360.0);
        // The continuous phase is preserved (to rounding).
        let want = cycle as f64 + deg / 360.0;
        prop_assert!((p.turns() - want).abs() < 1e-6, "{p:?} vs {want}");
        let q = p.leg_phase(off).unwrap();
        prop_assert!(q.deg() >= 0.0 && q.deg() < 360.0);
        prop_assert!((q.turns_since(p) - off / 360.0).abs() < 1e-6);
        prop_assert!(Section::of(q.deg()) == Some(q.section()));
    }

    #[test]
    fn extreme_inputs_never_panic(cycle in any::<i64>(), deg in any::<f64>(), off in any::<f64>()) {
        if let Some(p) = GaitPhase::new(cycle, deg) {
            prop_assert!(p.deg() >= 0.0 && p.deg() < 360.0);
            if let Some(q) = p.leg_phase(off) {
                prop_assert!(q.deg() >= 0.0 && q.deg() < 360.0);
            }
        } else {
            prop_assert!(!deg.is_finite());
        }
        let _ = Section::of(deg);
        let _ = GaitPhase::from_turns(deg);
    }
}

/// A CPG whose frequency changes every cycle; the truth is the integral of the frequency.
#[test]
fn cpg_phase_matches_the_integrated_frequency_out_of_order() {
    let mut rng = SmallRng::seed_from_u64(3);
    let mut cpg = CpgPhase::new(64);
    // Segment k starts at cycle k (0°) with its own frequency.
    let mut starts = vec![0.0f64];
    let mut freqs = Vec::new();
    for k in 0..40 {
        let f = rng.random_range(0.6..1.6);
        cpg.push_segment(starts[k], GaitPhase::new(k as i64, 0.0).unwrap(), f)
            .unwrap();
        freqs.push(f);
        starts.push(starts[k] + 1.0 / f);
    }
    // Samples at 20 Hz with jitter, looked up in shuffled order.
    let mut times: Vec<f64> = (0..(starts[39] * 20.0) as usize)
        .map(|i| i as f64 / 20.0 + rng.random_range(-0.005..0.005))
        .filter(|t| *t >= 0.0)
        .collect();
    times.shuffle(&mut rng);
    for t in times {
        let k = starts.partition_point(|s| *s <= t) - 1;
        let want = k as f64 + freqs[k] * (t - starts[k]);
        let got = cpg.phase_at(t).unwrap();
        assert!(
            (got.turns() - want).abs() < 1e-9,
            "t {t}: {got:?} vs {want}"
        );
        assert!(got.deg() >= 0.0 && got.deg() < 360.0);
    }
    for k in 0..40 {
        let t = cpg.cycle_start_s(k).unwrap();
        assert!((t - starts[k as usize]).abs() < 1e-9);
    }
    // Extrapolation past the last segment at its frequency.
    let last = *freqs.last().unwrap();
    let t = starts[39] + 2.5 / last;
    assert!((cpg.phase_at(t).unwrap().turns() - 41.5).abs() < 1e-9);
    assert!((cpg.cycle_start_s(41).unwrap() - (starts[39] + 2.0 / last)).abs() < 1e-9);
    assert!(cpg.phase_at(-0.1).is_none());
    assert!(cpg.phase_at(f64::NAN).is_none());
}

#[test]
fn cpg_mid_cycle_frequency_change_and_bounded_memory() {
    let mut cpg = CpgPhase::new(4);
    cpg.push_segment(10.0, GaitPhase::new(5, 0.0).unwrap(), 1.0)
        .unwrap();
    // At 10.5 s the phase has reached cycle 5, 180°; continue at 2 Hz from there.
    let reached = cpg.phase_at(10.5).unwrap();
    cpg.push_segment(10.5, reached, 2.0).unwrap();
    let p = cpg.phase_at(10.625).unwrap(); // a quarter of a 2 Hz cycle later: 270°
    assert_eq!(p.cycle(), 5);
    assert!((p.deg() - 270.0).abs() < 1e-9);
    assert!((cpg.cycle_start_s(6).unwrap() - 10.75).abs() < 1e-12);
    // Going backwards in time or phase is refused; the record is unchanged.
    assert!(matches!(
        cpg.push_segment(10.4, reached, 1.0),
        Err(PhaseError::TimeBackwards { .. })
    ));
    assert!(matches!(
        cpg.push_segment(11.0, GaitPhase::new(5, 0.0).unwrap(), 1.0),
        Err(PhaseError::PhaseBackwards { .. })
    ));
    assert!(matches!(
        cpg.push_segment(11.0, reached, -1.0),
        Err(PhaseError::NegativeFrequency { .. })
    ));
    assert!(matches!(
        cpg.push_segment(f64::NAN, reached, 1.0),
        Err(PhaseError::NonFinite { .. })
    ));
    // A segment at the same time replaces the last one.
    cpg.push_segment(10.5, reached, 4.0).unwrap();
    assert!((cpg.phase_at(10.5625).unwrap().deg() - 270.0).abs() < 1e-9);
    assert_eq!(cpg.segments().count(), 2);
    // Bounded: only the last 4 segments are kept; older times become unphased.
    for k in 0..10 {
        let t = 11.0 + k as f64;
        let p = cpg.phase_at(t).unwrap();
        cpg.push_segment(t, p, 1.0).unwrap();
    }
    assert_eq!(cpg.segments().count(), 4);
    assert!(cpg.phase_at(10.6).is_none());
    assert!(cpg.phase_at(20.5).is_some());
    // Frequency 0 holds the phase (robot standing).
    let p = cpg.phase_at(21.0).unwrap();
    cpg.push_segment(21.0, p, 0.0).unwrap();
    assert_eq!(cpg.phase_at(30.0).unwrap(), p);
}
