//! Phase recovered from the reference coxa wave (paper §3.1): cycle starts against a known
//! truth, clean and under 20 Hz telemetry with drops, periodic gaps, timestamp jitter,
//! out-of-order arrival, measurement noise, a frequency step and amplitude changes.
//!
//! Run with `--nocapture` to see the measured errors.

use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::f64::consts::PI;
use terrastride_core::phase::{ClosedCycle, RecoveredPhase, RecoveredPhaseConfig, SweepDirection};

/// Ground truth: phase in turns, piecewise-constant frequency (continuous phase).
#[derive(Clone)]
struct Truth {
    f1: f64,
    f2: f64,
    t_step: f64,
    amp1: f64,
    amp2: f64,
    t_amp: f64,
    /// Fraction of the period spent in the forward (rising) sweep; 0.5 gives −cos.
    swing_frac: f64,
}

impl Truth {
    fn steady(f: f64) -> Self {
        Self {
            f1: f,
            f2: f,
            t_step: f64::INFINITY,
            amp1: 0.3,
            amp2: 0.3,
            t_amp: f64::INFINITY,
            swing_frac: 0.5,
        }
    }

    fn turns(&self, t: f64) -> f64 {
        if t < self.t_step {
            self.f1 * t
        } else {
            self.f1 * self.t_step + self.f2 * (t - self.t_step)
        }
    }

    fn start_of(&self, k: i64) -> f64 {
        let k = k as f64;
        let at_step = self.f1 * self.t_step;
        if k <= at_step {
            k / self.f1
        } else {
            self.t_step + (k - at_step) / self.f2
        }
    }

    fn period_at_cycle(&self, k: i64) -> f64 {
        self.start_of(k + 1) - self.start_of(k)
    }

    /// Coxa angle: minimum at every integer phase (start of the forward sweep).
    fn wave(&self, t: f64) -> f64 {
        let amp = if t < self.t_amp { self.amp1 } else { self.amp2 };
        let x = self.turns(t).rem_euclid(1.0);
        let s = self.swing_frac;
        if x < s {
            -amp * (PI * x / s).cos()
        } else {
            amp * (PI * (x - s) / (1.0 - s)).cos()
        }
    }
}

#[derive(Clone)]
struct Telemetry {
    rate_hz: f64,
    drop_p: f64,
    /// (every, length) seconds.
    gap: Option<(f64, f64)>,
    jitter_s: f64,
    noise_frac: f64,
    /// Probability that a sample arrives after its successor.
    swap_p: f64,
    duration_s: f64,
}

impl Telemetry {
    fn clean_200() -> Self {
        Self {
            rate_hz: 200.0,
            drop_p: 0.0,
            gap: None,
            jitter_s: 0.0,
            noise_frac: 0.0,
            swap_p: 0.0,
            duration_s: 60.0,
        }
    }

    fn degraded_20(noise_frac: f64) -> Self {
        Self {
            rate_hz: 20.0,
            drop_p: 0.3,
            gap: Some((2.0, 0.3)),
            jitter_s: 0.005,
            noise_frac,
            swap_p: 0.05,
            duration_s: 60.0,
        }
    }
}

struct Sample {
    stamp: f64,
    value: f64,
    true_t: f64,
}

fn generate(truth: &Truth, tel: &Telemetry, rng: &mut SmallRng) -> Vec<Sample> {
    let noise = Normal::new(0.0, tel.noise_frac * truth.amp1.max(truth.amp2)).unwrap();
    let mut out = Vec::new();
    let n = (tel.duration_s * tel.rate_hz) as usize;
    for i in 0..n {
        let true_t = i as f64 / tel.rate_hz;
        if rng.random::<f64>() < tel.drop_p {
            continue;
        }
        if let Some((every, len)) = tel.gap {
            if true_t.rem_euclid(every) >= every - len {
                continue;
            }
        }
        let stamp = true_t + tel.jitter_s * (2.0 * rng.random::<f64>() - 1.0);
        let mut value = truth.wave(true_t);
        if tel.noise_frac > 0.0 {
            value += noise.sample(rng);
        }
        out.push(Sample {
            stamp,
            value,
            true_t,
        });
    }
    // Out-of-order arrival: swap neighbours.
    let mut i = 0;
    while i + 1 < out.len() {
        if rng.random::<f64>() < tel.swap_p {
            out.swap(i, i + 1);
            i += 2;
        } else {
            i += 1;
        }
    }
    out
}

struct Outcome {
    cycles: Vec<ClosedCycle>,
    /// |start error| / true period, per cycle.
    start_err: Vec<f64>,
    /// |phase error| in degrees for every phased sample.
    phase_err_deg: Vec<f64>,
    phased_frac: f64,
    rec: RecoveredPhase,
}

fn nearest_start(truth: &Truth, t: f64) -> i64 {
    // Invert turns(t) and round.
    truth.turns(t).round() as i64
}

fn run(truth: &Truth, tel: &Telemetry, cfg: RecoveredPhaseConfig, sign: f64, seed: u64) -> Outcome {
    let mut rng = SmallRng::seed_from_u64(seed);
    let samples = generate(truth, tel, &mut rng);
    let mut rec = RecoveredPhase::new(cfg);
    let mut cycles = Vec::new();
    for s in &samples {
        rec.push(s.stamp, sign * s.value);
        while let Some(c) = rec.pop_closed() {
            cycles.push(c);
        }
    }
    rec.flush();
    while let Some(c) = rec.pop_closed() {
        cycles.push(c);
    }
    let start_err = cycles
        .iter()
        .map(|c| {
            let k = nearest_start(truth, c.start_s);
            (c.start_s - truth.start_of(k)).abs() / truth.period_at_cycle(k)
        })
        .collect();
    let mut phase_err_deg = Vec::new();
    let mut phased = 0usize;
    for s in &samples {
        if let Some(c) = cycles.iter().find(|c| c.contains(s.stamp)) {
            phased += 1;
            let p = c.phase_of(s.stamp).unwrap();
            let truth_deg = truth.turns(s.true_t).rem_euclid(1.0) * 360.0;
            let mut d = (p.deg() - truth_deg).rem_euclid(360.0);
            if d > 180.0 {
                d = 360.0 - d;
            }
            phase_err_deg.push(d);
        }
    }
    Outcome {
        phased_frac: phased as f64 / samples.len() as f64,
        cycles,
        start_err,
        phase_err_deg,
        rec,
    }
}

fn max(v: &[f64]) -> f64 {
    v.iter().cloned().fold(0.0, f64::max)
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// Consecutive closed cycles have consecutive indices matching the truth's cycle numbers.
fn assert_indices_track_truth(truth: &Truth, o: &Outcome) {
    let first = o.cycles.first().expect("no cycle");
    let k0 = nearest_start(truth, first.start_s) - first.index;
    for c in &o.cycles {
        assert_eq!(
            nearest_start(truth, c.start_s) - c.index,
            k0,
            "index drift at {c:?}"
        );
        assert_eq!(
            nearest_start(truth, c.end_s),
            nearest_start(truth, c.start_s) + 1,
            "{c:?}"
        );
    }
}

#[test]
fn clean_200hz_goal_wave_is_exact() {
    let truth = Truth::steady(1.0);
    let o = run(
        &truth,
        &Telemetry::clean_200(),
        RecoveredPhaseConfig::default(),
        1.0,
        1,
    );
    eprintln!(
        "200 Hz clean: {} cycles, start err max {:.2e} rms {:.2e} periods, phase err max {:.3}°, phased {:.3}",
        o.cycles.len(),
        max(&o.start_err),
        rms(&o.start_err),
        max(&o.phase_err_deg),
        o.phased_frac
    );
    assert!(o.cycles.len() >= 58, "{} cycles", o.cycles.len());
    assert!(max(&o.start_err) < 1e-3);
    assert!(max(&o.phase_err_deg) < 0.5);
    assert!(o.phased_frac >= 0.95);
    assert_eq!(o.rec.counters().cycles_rejected, 0);
    assert_eq!(o.rec.counters().restarts, 0);
    assert_indices_track_truth(&truth, &o);
}

/// One scenario over many seeds; returns (max start err, rms start err, p95 phase err, min
/// phased fraction).
fn degraded_over_seeds(
    truth: &Truth,
    tel: &Telemetry,
    seeds: u64,
    label: &str,
) -> (f64, f64, f64, f64) {
    let (mut errs, mut phase, mut min_frac) = (Vec::new(), Vec::new(), 1.0f64);
    let (mut rejected, mut closed) = (0, 0);
    for seed in 0..seeds {
        let o = run(truth, tel, RecoveredPhaseConfig::default(), 1.0, 100 + seed);
        assert_indices_track_truth(truth, &o);
        assert_eq!(o.rec.counters().restarts, 0, "seed {seed}");
        errs.extend_from_slice(&o.start_err);
        phase.extend_from_slice(&o.phase_err_deg);
        min_frac = min_frac.min(o.phased_frac);
        rejected += o.rec.counters().cycles_rejected;
        closed += o.rec.counters().cycles_closed;
    }
    phase.sort_by(f64::total_cmp);
    let p95 = phase[(phase.len() as f64 * 0.95) as usize];
    eprintln!(
        "{label}: {closed} cycles ({rejected} rejected) over {seeds} seeds; start err max {:.4} rms {:.4} periods; \
         phase err rms {:.2}° p95 {:.2}° max {:.2}°; phased ≥ {:.3}",
        max(&errs),
        rms(&errs),
        rms(&phase),
        p95,
        max(&phase),
        min_frac
    );
    (max(&errs), rms(&errs), p95, min_frac)
}

#[test]
fn degraded_20hz_goal_wave() {
    let truth = Truth::steady(1.0);
    let (max_err, rms_err, p95, frac) = degraded_over_seeds(
        &truth,
        &Telemetry::degraded_20(0.0),
        20,
        "20 Hz goal, drops+gaps+jitter",
    );
    assert!(max_err < 0.03, "max start error {max_err} periods");
    assert!(rms_err < 0.01, "rms start error {rms_err} periods");
    assert!(p95 < 6.0, "p95 phase error {p95}°");
    assert!(frac >= 0.9, "phased fraction {frac}");
}

#[test]
fn degraded_20hz_measured_wave_with_noise() {
    let truth = Truth::steady(1.0);
    let (max_err, rms_err, p95, frac) = degraded_over_seeds(
        &truth,
        &Telemetry::degraded_20(0.03),
        20,
        "20 Hz measured (3 % noise), drops+gaps+jitter",
    );
    assert!(max_err < 0.05, "max start error {max_err} periods");
    assert!(rms_err < 0.015, "rms start error {rms_err} periods");
    assert!(p95 < 10.0, "p95 phase error {p95}°");
    assert!(frac >= 0.9, "phased fraction {frac}");
}

#[test]
fn frequency_step_is_tracked_within_two_cycles() {
    let truth = Truth {
        f1: 1.0,
        f2: 1.4,
        t_step: 30.0,
        ..Truth::steady(1.0)
    };
    let k_step = truth.turns(truth.t_step).ceil() as i64;
    for (label, tel) in [
        ("clean 200 Hz", Telemetry::clean_200()),
        ("20 Hz goal", Telemetry::degraded_20(0.0)),
        ("20 Hz measured", Telemetry::degraded_20(0.03)),
    ] {
        let (mut worst_period, mut worst_start, mut worst_transition) = (0.0f64, 0.0f64, 0.0f64);
        for seed in 0..10 {
            let o = run(
                &truth,
                &tel,
                RecoveredPhaseConfig::default(),
                1.0,
                200 + seed,
            );
            assert_indices_track_truth(&truth, &o);
            for (c, e) in o.cycles.iter().zip(&o.start_err) {
                let k = nearest_start(&truth, c.start_s);
                if k == k_step || k == k_step + 1 {
                    // The turning point at the step has the old period on one side and the
                    // new one on the other; the next is fitted with the old period first.
                    worst_transition = worst_transition.max(*e);
                } else {
                    worst_start = worst_start.max(*e);
                }
                if k >= k_step + 2 {
                    worst_period = worst_period.max((c.period_s() * 1.4 - 1.0).abs());
                }
            }
            // Cycles starting two or more true cycles after the step have the new period; at
            // most a few are lost to holes in the telemetry that hide a turning point.
            let after = o
                .cycles
                .iter()
                .filter(|c| nearest_start(&truth, c.start_s) >= k_step + 2)
                .count();
            let possible = (truth.turns(tel.duration_s) as i64 - 1) - (k_step + 2);
            assert!(
                after + 4 >= possible as usize,
                "{label} seed {seed}: {after} of {possible} cycles after the step"
            );
        }
        eprintln!(
            "frequency step 1.0→1.4 Hz, {label}: from 2 cycles after the step period error ≤ {:.4}; \
             start error ≤ {:.4} periods outside the step, ≤ {:.4} at the step",
            worst_period, worst_start, worst_transition
        );
        assert!(worst_period < 0.06, "{label}: period error {worst_period}");
        assert!(worst_start < 0.06, "{label}: start error {worst_start}");
        assert!(
            worst_transition < 0.15,
            "{label}: start error at the step {worst_transition}"
        );
    }
}

#[test]
fn decreasing_sign_convention_starts_at_maxima() {
    let truth = Truth::steady(0.8);
    let cfg = RecoveredPhaseConfig {
        forward: SweepDirection::Decreasing,
        ..RecoveredPhaseConfig::default()
    };
    let o = run(&truth, &Telemetry::degraded_20(0.03), cfg.clone(), -1.0, 7);
    assert!(o.cycles.len() >= 40);
    assert!(max(&o.start_err) < 0.05, "{}", max(&o.start_err));
    // With the wrong convention the starts are half a period off: the test can tell.
    let wrong = run(&truth, &Telemetry::degraded_20(0.03), cfg, 1.0, 7);
    assert!(
        wrong.start_err.iter().all(|e| *e > 0.4),
        "wrong sign not detected"
    );
}

#[test]
fn amplitude_change_and_asymmetric_wave() {
    // Stride length adapted down 4× at 25 s: detection continues within two cycles.
    let truth = Truth {
        amp2: 0.075,
        t_amp: 25.3,
        ..Truth::steady(1.0)
    };
    let o = run(
        &truth,
        &Telemetry::degraded_20(0.03),
        RecoveredPhaseConfig::default(),
        1.0,
        11,
    );
    let after: Vec<_> = o.cycles.iter().filter(|c| c.start_s > 27.5).collect();
    let errs: Vec<f64> = after
        .iter()
        .map(|c| (c.start_s - truth.start_of(nearest_start(&truth, c.start_s))).abs())
        .collect();
    eprintln!(
        "amplitude 0.3→0.075 rad: {} cycles after, start err max {:.4} periods",
        after.len(),
        max(&errs)
    );
    assert!(
        after.len() >= 30,
        "{} cycles after the amplitude change",
        after.len()
    );
    assert!(max(&errs) < 0.08);

    // Swing in a third of the period (duty factor 2/3, as a ripple gait): with the forward
    // fraction configured the two-sided fit keeps each side's curvature.
    let truth = Truth {
        swing_frac: 1.0 / 3.0,
        ..Truth::steady(1.0)
    };
    let cfg = RecoveredPhaseConfig {
        forward_fraction: 1.0 / 3.0,
        ..RecoveredPhaseConfig::default()
    };
    let clean = run(&truth, &Telemetry::clean_200(), cfg.clone(), 1.0, 12);
    assert!(max(&clean.start_err) < 1e-3, "{}", max(&clean.start_err));
    let mut errs = Vec::new();
    let mut errs_default = Vec::new();
    for seed in 0..10 {
        let o = run(
            &truth,
            &Telemetry::degraded_20(0.03),
            cfg.clone(),
            1.0,
            300 + seed,
        );
        assert!(o.cycles.len() >= 50);
        assert_indices_track_truth(&truth, &o);
        errs.extend(o.start_err);
        let d = run(
            &truth,
            &Telemetry::degraded_20(0.03),
            RecoveredPhaseConfig::default(),
            1.0,
            300 + seed,
        );
        errs_default.extend(d.start_err);
    }
    eprintln!(
        "asymmetric wave (swing 1/3), 20 Hz measured: start err max {:.4} rms {:.4} periods \
         (with the default forward fraction ½: max {:.4} rms {:.4})",
        max(&errs),
        rms(&errs),
        max(&errs_default),
        rms(&errs_default)
    );
    assert!(max(&errs) < 0.15);
    assert!(rms(&errs) < 0.015);
    assert!(
        rms(&errs_default) > 3.0 * rms(&errs),
        "the forward fraction should matter"
    );
}

#[test]
fn long_gap_restarts_without_a_cycle_across_it() {
    let truth = Truth::steady(1.0);
    let mut rec = RecoveredPhase::new(RecoveredPhaseConfig::default());
    let mut cycles = Vec::new();
    for i in 0..(40 * 50) {
        let t = i as f64 / 50.0;
        if (12.0..16.5).contains(&t) {
            continue; // the robot stopped talking for 4.5 s
        }
        rec.push(t, truth.wave(t));
        while let Some(c) = rec.pop_closed() {
            cycles.push(c);
        }
    }
    assert!(rec.counters().restarts >= 1);
    assert!(
        cycles.iter().all(|c| c.end_s <= 12.0 || c.start_s >= 16.5),
        "{cycles:?}"
    );
    let after = cycles.iter().filter(|c| c.start_s >= 16.5).count();
    assert!(after >= 20, "{after} cycles after the gap");
    // Indices keep increasing across the restart.
    assert!(cycles.windows(2).all(|w| w[1].index > w[0].index));
}

#[test]
fn open_cycle_estimate_and_bad_samples() {
    let truth = Truth::steady(1.0);
    let mut rec = RecoveredPhase::new(RecoveredPhaseConfig::default());
    for i in 0..(10 * 50) {
        let t = i as f64 / 50.0;
        rec.push(t, truth.wave(t));
        if i % 7 == 0 {
            rec.push(t, truth.wave(t)); // duplicate
            rec.push(f64::NAN, 0.0);
            rec.push(t, f64::INFINITY);
        }
    }
    rec.push(1.0, 0.0); // far too late
    let n = rec.counters();
    assert_eq!(n.non_finite, 2 * 72);
    assert_eq!(n.duplicate, 72);
    assert_eq!(n.late, 1);
    // Open cycle: the last start was at 9 s; 9.5 s is estimated at 180° by the last period.
    let p = rec.estimate_phase(9.5).expect("estimate");
    assert!((p.deg() - 180.0).abs() < 1.0, "{p:?}");
    assert!(rec.period_s().is_some_and(|p| (p - 1.0).abs() < 1e-3));
    // Closed cycles are exact.
    let q = rec.phase_of(5.25).expect("closed");
    assert!((q.deg() - 90.0).abs() < 0.1);
}

#[test]
fn period_bounds_that_exclude_the_gait_reject_every_cycle_and_report_the_waves_periods() {
    // A 0.3 s gait with bounds of 0.5–2 s: nothing is accepted, and the counters say why and
    // what the wave did.
    let cfg = RecoveredPhaseConfig {
        min_period_s: 0.5,
        max_period_s: 2.0,
        ..RecoveredPhaseConfig::default()
    };
    let mut rec = RecoveredPhase::new(cfg);
    for i in 0..2000 {
        let t = i as f64 / 200.0;
        rec.push(t, -0.3 * (std::f64::consts::TAU * t / 0.3).cos());
    }
    rec.flush();
    assert!(rec.pop_closed().is_none());
    let n = rec.counters();
    assert!(n.cycles_rejected > 20, "{n:?}");
    assert_eq!(n.rejected_period_bounds, n.cycles_rejected, "{n:?}");
    let (lo, hi) = n.rejected_period_range_s.unwrap();
    assert!(
        (lo - 0.3).abs() < 0.01 && (hi - 0.3).abs() < 0.01,
        "{lo} {hi}"
    );
}

#[test]
fn a_fast_gait_at_a_slow_rate_keeps_its_turning_points() {
    // A 3.3 Hz gait sampled at 20 Hz with 30 % of the samples dropped: about 4 samples a
    // cycle. No turning-point sample may be screened out as a spike, and the cycles are found.
    let mut rng = SmallRng::seed_from_u64(7);
    let f = 3.3;
    let mut rec = RecoveredPhase::new(RecoveredPhaseConfig {
        min_period_s: 0.1,
        ..RecoveredPhaseConfig::default()
    });
    let mut cycles = Vec::new();
    for i in 0..(60.0 * 20.0) as usize {
        if rng.random::<f64>() < 0.3 {
            continue;
        }
        let t = i as f64 / 20.0;
        rec.push(t, -0.3 * (2.0 * PI * f * t).cos());
        while let Some(c) = rec.pop_closed() {
            cycles.push(c);
        }
    }
    let n = rec.counters();
    // The screen stays on until a period is known (and after a restart), then steps aside:
    // a few turning points are screened at the start, against 204 samples with the screen on
    // throughout.
    assert!(n.spikes <= 20, "{n:?}");
    // At ~4 samples a cycle the sub-sample fit is coarse; most cycles must still be accepted
    // with the right period.
    assert!(cycles.len() > 150, "{} cycles of 198; {n:?}", cycles.len());
    let mut periods: Vec<f64> = cycles.iter().map(ClosedCycle::period_s).collect();
    periods.sort_by(f64::total_cmp);
    let median = periods[periods.len() / 2];
    assert!((median * f - 1.0).abs() < 0.03, "median period {median}");
}
