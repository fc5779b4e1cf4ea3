//! Phase binner and per-cycle characteristics (paper §3.2) against synthetic loads whose
//! per-section means are known per leg and joint.
//!
//! Run with `--nocapture` to see coverage, availability and interval widths.

use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::f64::consts::PI;
use terrastride_core::binner::{
    BinnerConfig, CycleCharacteristics, Estimate, PhaseBinner, Rejection,
};
use terrastride_core::characteristics::Characteristic;
use terrastride_core::phase::{CpgPhase, GaitPhase, RecoveredPhase, RecoveredPhaseConfig, Section};
use terrastride_core::telemetry::{JointRole, ServoSample};

const LEGS: usize = 6;
const OFFSETS: [f64; LEGS] = [0.0, 180.0, 0.0, 180.0, 0.0, 180.0];

/// Known |load| means per leg, role, section (N·m), and the sign of the load.
struct Truth {
    mu: [[[f64; 3]; 3]; LEGS],
    sign: [[[f64; 3]; 3]; LEGS],
    sigma: f64,
}

impl Truth {
    fn new(sigma: f64) -> Self {
        let mut mu = [[[0.0; 3]; 3]; LEGS];
        let mut sign = [[[1.0; 3]; 3]; LEGS];
        for (leg, m) in mu.iter_mut().enumerate() {
            let l = leg as f64;
            // coxa: swing resists a little, support pushes back hard (negative load)
            m[0] = [0.20 + 0.02 * l, 0.26 + 0.01 * l, 0.45 + 0.03 * l];
            // femur: carries the body in support
            m[1] = [0.30, 0.50 + 0.02 * l, 0.62 + 0.01 * l];
            // tibia
            m[2] = [0.15, 0.18, 0.40];
            sign[leg][0][2] = -1.0;
            sign[leg][2][1] = -1.0;
        }
        Self { mu, sign, sigma }
    }

    fn leg_value(&self, leg: usize, c: Characteristic) -> f64 {
        let m = &self.mu[leg];
        match c {
            // Pooled over sections of equal (lift, lower) or 1:2 (lower, support) width.
            Characteristic::Resistance => 0.5 * (m[0][0] + m[0][1]),
            Characteristic::Sinkage => (m[1][1] + 2.0 * m[1][2]) / 3.0,
            Characteristic::Slippage => 1.0 / m[0][2],
        }
    }

    fn load(&self, leg: usize, role: JointRole, leg_deg: f64, noise: f64) -> f64 {
        let s = Section::of(leg_deg).unwrap().index();
        let r = role.index();
        self.sign[leg][r][s] * (self.mu[leg][r][s] + noise)
    }
}

/// Reference gait: per-cycle frequencies, cycle k starting at `starts[k]`.
struct Gait {
    starts: Vec<f64>,
    freqs: Vec<f64>,
}

impl Gait {
    fn new(cycles: usize, rng: &mut SmallRng, f_lo: f64, f_hi: f64) -> Self {
        let mut starts = vec![0.0];
        let mut freqs = Vec::new();
        for k in 0..cycles {
            let f = rng.random_range(f_lo..f_hi);
            freqs.push(f);
            starts.push(starts[k] + 1.0 / f);
        }
        Self { starts, freqs }
    }

    fn end(&self) -> f64 {
        *self.starts.last().unwrap()
    }

    fn turns(&self, t: f64) -> f64 {
        let k = self
            .starts
            .partition_point(|s| *s <= t)
            .clamp(1, self.freqs.len())
            - 1;
        k as f64 + self.freqs[k] * (t - self.starts[k])
    }

    fn cpg(&self) -> CpgPhase {
        let mut cpg = CpgPhase::new(self.freqs.len() + 1);
        for (k, f) in self.freqs.iter().enumerate() {
            cpg.push_segment(self.starts[k], GaitPhase::new(k as i64, 0.0).unwrap(), *f)
                .unwrap();
        }
        cpg
    }
}

struct Telemetry {
    rate_hz: f64,
    drop_p: f64,
    gap: Option<(f64, f64)>,
    jitter_s: f64,
    max_latency_s: f64,
}

/// One telemetry event: the sample as stamped, its arrival time, and its true time.
struct Event {
    sample: ServoSample,
    arrival: f64,
}

fn telemetry(gait: &Gait, truth: &Truth, tel: &Telemetry, rng: &mut SmallRng) -> Vec<Event> {
    let noise = Normal::new(0.0, truth.sigma).unwrap();
    let mut events = Vec::new();
    for (leg, offset) in OFFSETS.iter().enumerate() {
        for role in JointRole::ALL {
            // Each servo is polled at its own slot in the bus cycle.
            let slot = rng.random::<f64>();
            let mut last_arrival = f64::NEG_INFINITY;
            let n = (gait.end() * tel.rate_hz) as usize;
            for i in 0..n {
                let t = (i as f64 + slot) / tel.rate_hz;
                if rng.random::<f64>() < tel.drop_p {
                    continue;
                }
                if let Some((every, len)) = tel.gap {
                    if t.rem_euclid(every) >= every - len {
                        continue;
                    }
                }
                let leg_deg = (gait.turns(t) * 360.0 + offset).rem_euclid(360.0);
                let load_nm = truth.load(leg, role, leg_deg, noise.sample(rng));
                let stamp = t + tel.jitter_s * (2.0 * rng.random::<f64>() - 1.0);
                let position_rad = if leg == 0 && role == JointRole::Coxa {
                    -0.3 * (2.0 * PI * gait.turns(t)).cos()
                        + Normal::new(0.0, 0.009).unwrap().sample(rng)
                } else {
                    0.0
                };
                let arrival = (t + rng.random_range(0.0..tel.max_latency_s)).max(last_arrival);
                last_arrival = arrival;
                events.push(Event {
                    sample: ServoSample {
                        time_s: stamp,
                        leg: leg as u8,
                        joint: role,
                        load_nm,
                        position_rad,
                    },
                    arrival,
                });
            }
        }
    }
    events.sort_by(|a, b| a.arrival.total_cmp(&b.arrival));
    events
}

/// Feed the binner with the CPG's phase at each sample's own timestamp; close each cycle once
/// the phase has passed its end by 50 ms.
fn run_cpg(
    gait: &Gait,
    events: &[Event],
    cfg: BinnerConfig,
) -> (Vec<CycleCharacteristics>, PhaseBinner) {
    let cpg = gait.cpg();
    let mut binner = PhaseBinner::new(cfg).unwrap();
    let mut reports = Vec::new();
    for e in events {
        let _ = binner.push(&e.sample, cpg.phase_at(e.sample.time_s));
        if let Some(p) = cpg.phase_at(e.arrival - 0.05) {
            reports.extend(binner.close_through(p.cycle() - 1));
        }
    }
    (reports, binner)
}

#[derive(Default)]
struct Tally {
    with_value: usize,
    possible: usize,
    covered: usize,
    half_width_rel: Vec<f64>,
    abs_err_rel: f64,
    err_rel: f64,
}

impl Tally {
    fn add(&mut self, e: Option<Estimate>, truth: f64) {
        self.possible += 1;
        if let Some(e) = e {
            assert!(
                e.value.is_finite()
                    && e.std_err.is_finite()
                    && e.ci95_lo <= e.value
                    && e.value <= e.ci95_hi
            );
            self.with_value += 1;
            self.covered += e.covers(truth) as usize;
            self.half_width_rel
                .push(0.5 * (e.ci95_hi - e.ci95_lo) / truth);
            self.abs_err_rel += (e.value - truth).abs() / truth;
            self.err_rel += (e.value - truth) / truth;
        }
    }
    fn coverage(&self) -> f64 {
        self.covered as f64 / self.with_value.max(1) as f64
    }
    fn availability(&self) -> f64 {
        self.with_value as f64 / self.possible.max(1) as f64
    }
    fn bias(&self) -> f64 {
        self.err_rel / self.with_value.max(1) as f64
    }
    fn median_half_width(&self) -> f64 {
        let mut v = self.half_width_rel.clone();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    }
}

/// Tally per characteristic: per-leg values, and the robot's (truth: the mean over the legs
/// that have a value in that cycle). Skips the first and last `skip` reports.
fn tally(reports: &[CycleCharacteristics], truth: &Truth, skip: usize) -> [(Tally, Tally); 3] {
    let mut out: [(Tally, Tally); 3] = Default::default();
    for r in &reports[skip..reports.len() - skip] {
        for c in Characteristic::ALL {
            let (legs, robot) = &mut out[c.index()];
            let mut sum = 0.0;
            let mut n = 0;
            for (leg, l) in r.legs.iter().enumerate() {
                let want = truth.leg_value(leg, c);
                legs.add(*l.get(c), want);
                if l.get(c).is_some() {
                    sum += want;
                    n += 1;
                }
            }
            if n > 0 {
                robot.add(*r.robot.get(c), sum / n as f64);
                assert_eq!(r.robot.get(c).unwrap().legs as usize, n);
            } else {
                assert!(r.robot.get(c).is_none());
            }
        }
    }
    out
}

fn print_tallies(label: &str, t: &[(Tally, Tally); 3]) {
    for c in Characteristic::ALL {
        let (legs, robot) = &t[c.index()];
        eprintln!(
            "{label} {:>10}: per leg coverage {:.3} availability {:.3} mean |err| {:.2} % bias {:+.2} % median 95 % half-width {:.2} % | robot coverage {:.3} ±{:.2} %",
            c.name(),
            legs.coverage(),
            legs.availability(),
            100.0 * legs.abs_err_rel / legs.with_value.max(1) as f64,
            100.0 * legs.bias(),
            100.0 * legs.median_half_width(),
            robot.coverage(),
            100.0 * robot.median_half_width(),
        );
    }
}

#[test]
fn dense_clean_telemetry_recovers_the_known_means() {
    let mut rng = SmallRng::seed_from_u64(1);
    let gait = Gait::new(30, &mut rng, 0.8, 1.2);
    let truth = Truth::new(0.01);
    let tel = Telemetry {
        rate_hz: 200.0,
        drop_p: 0.0,
        gap: None,
        jitter_s: 0.0,
        max_latency_s: 0.004,
    };
    let events = telemetry(&gait, &truth, &tel, &mut rng);
    let (reports, binner) = run_cpg(&gait, &events, BinnerConfig::new(OFFSETS.to_vec()));
    let n = binner.counters();
    assert_eq!(n.rejected.total(), 0, "{n:?}");
    assert_eq!(n.pushed, events.len() as u64);
    assert!(reports.len() >= 28, "{} reports", reports.len());
    // Consecutive cycle indices, one report each.
    assert!(reports.windows(2).all(|w| w[1].cycle == w[0].cycle + 1));
    let t = tally(&reports, &truth, 1);
    print_tallies("200 Hz clean", &t);
    for c in Characteristic::ALL {
        let (legs, robot) = &t[c.index()];
        assert_eq!(legs.availability(), 1.0, "{}", c.name());
        // Each cycle's value within 1 % of the truth (σ = 0.01 N·m, ~50–200 samples).
        assert!(
            legs.abs_err_rel / (legs.with_value as f64) < 0.01,
            "{}",
            c.name()
        );
        assert!(
            legs.coverage() >= 0.85 && robot.coverage() >= 0.85,
            "{}",
            c.name()
        );
    }
    for r in &reports[1..reports.len() - 1] {
        for (leg, l) in r.legs.iter().enumerate() {
            for c in Characteristic::ALL {
                let e = l.get(c).unwrap();
                assert!(
                    (e.value - truth.leg_value(leg, c)).abs() < 6.0 * e.std_err + 1e-9,
                    "cycle {} leg {leg} {}",
                    r.cycle,
                    c.name()
                );
            }
            // The sample counts add up.
            let counts = r.section_counts[leg];
            assert_eq!(
                l.resistance.unwrap().samples,
                u64::from(counts[0][0] + counts[0][1])
            );
            assert_eq!(
                l.sinkage.unwrap().samples,
                u64::from(counts[1][1] + counts[1][2])
            );
            assert_eq!(l.slippage.unwrap().samples, u64::from(counts[0][2]));
        }
        let all: u64 = r
            .section_counts
            .iter()
            .flatten()
            .flatten()
            .map(|c| u64::from(*c))
            .sum();
        assert_eq!(all, r.samples);
    }
}

#[test]
fn sparse_lossy_telemetry_intervals_cover_the_truth() {
    let mut rng = SmallRng::seed_from_u64(2);
    let gait = Gait::new(300, &mut rng, 0.85, 1.15);
    let truth = Truth::new(0.05);
    let tel = Telemetry {
        rate_hz: 20.0,
        drop_p: 0.3,
        gap: None,
        jitter_s: 0.0,
        max_latency_s: 0.03,
    };
    let events = telemetry(&gait, &truth, &tel, &mut rng);
    let (reports, binner) = run_cpg(&gait, &events, BinnerConfig::new(OFFSETS.to_vec()));
    let n = binner.counters();
    assert_eq!(n.rejected.late, 0, "{n:?}");
    assert_eq!(n.pushed, n.binned + n.pending + n.rejected.total());
    let t = tally(&reports, &truth, 1);
    print_tallies("20 Hz, 30 % drops", &t);
    for c in Characteristic::ALL {
        let (legs, robot) = &t[c.index()];
        assert!(legs.with_value > 1000, "{}", c.name());
        assert!(
            legs.availability() >= 0.9,
            "{}: availability {}",
            c.name(),
            legs.availability()
        );
        assert!(
            legs.bias().abs() < 0.01,
            "{}: bias {}",
            c.name(),
            legs.bias()
        );
        for (what, tl) in [("per leg", legs), ("robot", robot)] {
            let cov = tl.coverage();
            assert!(cov >= 0.85, "{} {what}: coverage {cov}", c.name());
            assert!(
                cov <= 0.995,
                "{} {what}: coverage {cov} — intervals too wide",
                c.name()
            );
        }
    }
}

#[test]
fn too_few_samples_give_no_value_never_zero() {
    let mut rng = SmallRng::seed_from_u64(3);
    let gait = Gait::new(60, &mut rng, 0.9, 1.1);
    let truth = Truth::new(0.05);
    let tel = Telemetry {
        rate_hz: 20.0,
        drop_p: 0.3,
        gap: Some((2.0, 0.3)),
        jitter_s: 0.0,
        max_latency_s: 0.03,
    };
    let mut events = telemetry(&gait, &truth, &tel, &mut rng);
    // Leg 2's coxa says nothing during its lift in cycle 5.
    events.retain(|e| {
        let s = &e.sample;
        let p = gait.turns(s.time_s);
        !(s.leg == 2 && s.joint == JointRole::Coxa && (5.0..5.25).contains(&p))
    });
    let mut cfg = BinnerConfig::new(OFFSETS.to_vec());
    cfg.min_samples_per_section = 4;
    let (reports, _) = run_cpg(&gait, &events, cfg);
    let r5 = reports.iter().find(|r| r.cycle == 5).unwrap();
    assert!(r5.legs[2].resistance.is_none());
    assert_eq!(
        r5.section_counts[2][JointRole::Coxa.index()][Section::Lift.index()],
        0
    );
    if let Some(r) = r5.robot.resistance {
        assert!(r.legs <= 5);
    }
    let (mut none, mut some) = (0, 0);
    for r in &reports {
        for (leg, l) in r.legs.iter().enumerate() {
            let counts = r.section_counts[leg];
            for (c, role, secs) in [
                (Characteristic::Resistance, 0, [0usize, 1]),
                (Characteristic::Sinkage, 1, [1, 2]),
                (Characteristic::Slippage, 0, [2, 2]),
            ] {
                let enough = secs.iter().all(|s| counts[role][*s] >= 4);
                match l.get(c) {
                    Some(e) => {
                        some += 1;
                        assert!(
                            enough,
                            "cycle {} leg {leg} {} has a value from {counts:?}",
                            r.cycle,
                            c.name()
                        );
                        assert!(e.value > 0.0);
                    }
                    None => {
                        none += 1;
                        assert!(
                            !enough,
                            "cycle {} leg {leg} {} lost a value",
                            r.cycle,
                            c.name()
                        );
                    }
                }
            }
        }
    }
    eprintln!(
        "min 4 samples per section at 20 Hz with drops and gaps: {some} values, {none} without"
    );
    assert!(none > 0 && some > 0);
}

#[test]
fn zero_load_gives_a_large_finite_slippage() {
    let mut binner = PhaseBinner::new(BinnerConfig::new(vec![0.0])).unwrap();
    for i in 0..40 {
        let t = i as f64 / 40.0;
        let p = GaitPhase::from_turns(t);
        for (joint, load_nm) in [(JointRole::Coxa, 0.0), (JointRole::Femur, 0.4)] {
            let s = ServoSample {
                time_s: t,
                leg: 0,
                joint,
                load_nm,
                position_rad: 0.0,
            };
            binner.push(&s, p).unwrap();
        }
    }
    let r = binner.close_through(0);
    let slip = r[0].legs[0].slippage.unwrap();
    assert_eq!(slip.value, 1000.0);
    assert!(slip.ci95_lo.is_finite() && slip.ci95_hi.is_finite());
    assert_eq!(r[0].legs[0].resistance.unwrap().value, 0.0);
}

#[test]
fn rejections_are_counted_by_reason() {
    let mut binner = PhaseBinner::new(BinnerConfig::new(vec![0.0, 180.0])).unwrap();
    let s = |t: f64, leg: u8, load: f64| ServoSample {
        time_s: t,
        leg,
        joint: JointRole::Coxa,
        load_nm: load,
        position_rad: 0.0,
    };
    let p = |turns: f64| GaitPhase::from_turns(turns);
    assert_eq!(binner.push(&s(0.1, 0, 0.2), p(0.1)), Ok(()));
    assert_eq!(
        binner.push(&s(0.1, 0, 0.2), p(0.1)),
        Err(Rejection::Duplicate)
    );
    assert_eq!(
        binner.push(&s(0.05, 0, 0.2), p(0.05)),
        Err(Rejection::OutOfOrder)
    );
    assert_eq!(binner.push(&s(0.05, 1, 0.2), p(0.05)), Ok(())); // another servo: fine
    assert_eq!(
        binner.push(&s(f64::NAN, 0, 0.2), p(0.2)),
        Err(Rejection::NonFiniteTime)
    );
    assert_eq!(
        binner.push(&s(0.2, 0, f64::INFINITY), p(0.2)),
        Err(Rejection::NonFiniteLoad)
    );
    assert_eq!(
        binner.push(&s(0.2, 0, -1e9), p(0.2)),
        Err(Rejection::LoadOutOfRange)
    );
    assert_eq!(
        binner.push(&s(0.2, 7, 0.2), p(0.2)),
        Err(Rejection::UnknownLeg)
    );
    assert_eq!(binner.push(&s(0.3, 0, 0.2), None), Err(Rejection::Unphased));
    assert_eq!(
        binner.push(&s(9.0, 0, 0.2), p(9.0)),
        Err(Rejection::AheadOfWindow)
    );
    assert_eq!(binner.close_through(0).len(), 1);
    // Cycle 0 is closed: a late femur sample from it is rejected (the coxa's stream has
    // moved on to 9 s, so a coxa sample from 0.9 s would be out of order).
    let femur = ServoSample {
        joint: JointRole::Femur,
        ..s(0.9, 0, 0.2)
    };
    assert_eq!(binner.push(&femur, p(0.9)), Err(Rejection::Late));
    let n = binner.counters();
    let r = n.rejected;
    assert_eq!(
        (
            r.duplicate,
            r.out_of_order,
            r.non_finite_time,
            r.non_finite_load,
            r.load_out_of_range
        ),
        (1, 1, 1, 1, 1)
    );
    assert_eq!(
        (r.unknown_leg, r.unphased, r.ahead_of_window, r.late),
        (1, 1, 1, 1)
    );
    assert_eq!(n.binned, 2);
    assert_eq!(n.pushed, n.binned + n.pending + r.total());
    // Once nothing is open, a far-ahead sample moves the window instead of being rejected.
    assert_eq!(binner.push(&s(50.0, 0, 0.2), p(50.0)), Ok(()));
    assert_eq!(binner.oldest_open_cycle(), Some(50));
}

#[test]
fn ring_overflow_evicts_the_oldest_and_counts_it() {
    let mut cfg = BinnerConfig::new(vec![0.0]);
    cfg.ring_capacity = 100;
    let mut binner = PhaseBinner::new(cfg).unwrap();
    for i in 0..500 {
        let s = ServoSample {
            time_s: i as f64 / 100.0,
            leg: 0,
            joint: JointRole::Femur,
            load_nm: 0.5,
            position_rad: 0.0,
        };
        binner.buffer(&s).unwrap();
    }
    let n = binner.counters();
    assert_eq!((n.pending, n.rejected.overflow), (100, 400));
    assert_eq!(n.pushed, n.binned + n.pending + n.rejected.total());
    // The ring holds the newest 100 samples, t in [4.0, 5.0): a cycle [3.5, 4.5) bins half of
    // them and counts nothing before it (the evicted ones are already counted).
    let reports = binner.cycle_closed(&terrastride_core::phase::ClosedCycle {
        index: 3,
        start_s: 3.5,
        end_s: 4.5,
    });
    assert_eq!(reports.len(), 1);
    let n = binner.counters();
    assert_eq!((n.binned, n.pending, n.rejected.unphased), (50, 50, 0));
    // Phases 180°–360°: all in support.
    assert_eq!(
        reports[0].section_counts[0][JointRole::Femur.index()],
        [0, 0, 50]
    );
    binner.discard_pending();
    let n = binner.counters();
    assert_eq!((n.pending, n.rejected.unphased), (0, 50));
    assert_eq!(n.pushed, n.binned + n.pending + n.rejected.total());
    // Nonsense cycles are counted and ignored.
    assert!(
        binner
            .cycle_closed(&terrastride_core::phase::ClosedCycle {
                index: 9,
                start_s: 2.0,
                end_s: f64::NAN
            })
            .is_empty()
    );
    assert_eq!(binner.counters().invalid_cycles, 1);
}

/// The whole recovered-phase path: the leg-0 coxa's *measured* position (noisy, 20 Hz, drops,
/// gaps, jitter) gives the phase; all samples wait in the ring until their cycle closes.
#[test]
fn recovered_phase_path_end_to_end() {
    let mut rng = SmallRng::seed_from_u64(4);
    let gait = Gait::new(120, &mut rng, 0.9, 1.1);
    let truth = Truth::new(0.05);
    let tel = Telemetry {
        rate_hz: 20.0,
        drop_p: 0.3,
        gap: Some((2.0, 0.3)),
        jitter_s: 0.005,
        max_latency_s: 0.03,
    };
    let events = telemetry(&gait, &truth, &tel, &mut rng);
    let mut rec = RecoveredPhase::new(RecoveredPhaseConfig::default());
    let mut binner = PhaseBinner::new(BinnerConfig::new(OFFSETS.to_vec())).unwrap();
    let mut reports = Vec::new();
    for e in &events {
        let s = &e.sample;
        if s.leg == 0 && s.joint == JointRole::Coxa {
            rec.push(s.time_s, s.position_rad);
        }
        let _ = binner.buffer(s);
        while let Some(c) = rec.pop_closed() {
            reports.extend(binner.cycle_closed(&c));
        }
    }
    let n = binner.counters();
    assert_eq!(n.pushed, n.binned + n.pending + n.rejected.total());
    assert_eq!(n.rejected.overflow, 0);
    let binned_frac = n.binned as f64 / n.pushed as f64;
    let t = tally(&reports, &truth, 2);
    print_tallies("recovered phase, 20 Hz measured", &t);
    eprintln!(
        "recovered phase: {} reports, {:.3} of the samples binned, counters {n:?}",
        reports.len(),
        binned_frac
    );
    assert!(binned_frac >= 0.9, "binned {binned_frac}");
    assert!(reports.len() >= 110);
    for c in Characteristic::ALL {
        let (legs, robot) = &t[c.index()];
        // 0.3 s gaps every 2 s often swallow a whole 0.25 s lift or lower section.
        assert!(
            legs.availability() >= 0.6,
            "{}: availability {}",
            c.name(),
            legs.availability()
        );
        // Phase errors of a few degrees move a few samples across section boundaries.
        assert!(
            legs.coverage() >= 0.8,
            "{}: coverage {}",
            c.name(),
            legs.coverage()
        );
        assert!(
            robot.coverage() >= 0.8,
            "{}: robot coverage {}",
            c.name(),
            robot.coverage()
        );
        assert!(
            legs.bias().abs() < 0.02,
            "{}: bias {}",
            c.name(),
            legs.bias()
        );
    }
}
