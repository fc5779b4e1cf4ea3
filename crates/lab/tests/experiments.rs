//! The closed loop, the trial, the log and its replay, the trend verdicts, the report.

use proptest::prelude::*;
use terrastride_gait::controller::CycleRecord;
use terrastride_gait::robot::RobotDescription;
use terrastride_lab::adapt::{AdaptSpec, ObjectiveKind};
use terrastride_lab::experiments::{Trend, classify_trend};
use terrastride_lab::record::{LogHeader, Recorder, ReplayError, Replayed, read_log, replay};
use terrastride_lab::trial::{Stage, TrialObserver};
use terrastride_sim::terrain::Terrain;

/// A short trial: 3 initial cycles, 4–6 adaptation cycles, 3 adapted cycles.
fn short_spec(objective: ObjectiveKind) -> AdaptSpec {
    let mut s = AdaptSpec::new(objective);
    s.initial_cycles = 3;
    s.min_adapt_cycles = 4;
    s.max_adapt_cycles = 6;
    s.adapted_cycles = 3;
    s
}

struct Collect(Vec<(Stage, CycleRecord)>);
impl TrialObserver for Collect {
    fn cycle(&mut self, record: &CycleRecord, stage: Stage) {
        self.0.push((stage, record.clone()));
    }
}

fn temp_path(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("terrastride-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    let _ = std::fs::remove_file(&p);
    p
}

fn record_trial(path: &std::path::Path, spec: &AdaptSpec) -> terrastride_lab::adapt::AdaptReport {
    let header = LogHeader {
        spec: Some(spec.clone()),
        ..LogHeader::new("adapt", "concrete", 3)
    };
    let mut rec = Recorder::create(path, &header, &RobotDescription::phantomx()).unwrap();
    let report = terrastride_lab::sim::adapt_observed(
        Terrain::builtin("concrete").unwrap(),
        3,
        spec,
        &mut rec,
        |_| {},
    )
    .unwrap();
    rec.finish().unwrap();
    report
}

#[test]
fn replay_of_recorded_adapt_is_bit_identical_and_damage_keeps_the_prefix() {
    let spec = short_spec(ObjectiveKind::Cot);
    let path = temp_path("adapt.mcap");
    let live = record_trial(&path, &spec);
    let Replayed::Adapt(r) = replay(&path).unwrap() else {
        panic!("an adapt log replays as one")
    };
    assert!(r.logged_cycles >= 10, "{} cycles logged", r.logged_cycles);
    assert_eq!(r.identical_cycles, r.logged_cycles);
    assert_eq!(r.first_difference, None);
    // The whole report (windows, %c_T, trajectory) comes out identical, not just the cycles.
    assert_eq!(r.report, live);

    // Truncated: a clear error naming the damage, and the intact prefix.
    let bytes = std::fs::read(&path).unwrap();
    let cut = temp_path("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let (log, err) = read_log(&cut);
    match err {
        Some(ReplayError::Damaged { ticks, cycles, .. }) => {
            assert_eq!(ticks, log.ticks.len());
            assert_eq!(cycles, log.cycles.len());
            assert!(ticks > 100, "only {ticks} ticks before the cut");
        }
        other => panic!("expected Damaged, got {other:?}"),
    }
    let (full, none) = read_log(&path);
    assert!(none.is_none());
    // Everything before the damage equals the start of the full log.
    assert_eq!(&full.ticks[..log.ticks.len()], &log.ticks[..]);
    assert_eq!(&full.cycles[..log.cycles.len()], &log.cycles[..]);
    assert!(replay(&cut).is_err());

    // One digit changed inside a message half way through: the message still parses, but its
    // chunk's CRC fails, and nothing of that chunk is handed out as intact.
    let mut flipped = bytes.clone();
    let key = b"\"position_rad\":";
    let value = (bytes.len() / 2..bytes.len())
        .find(|&i| flipped[i..].starts_with(key))
        .expect("a servo sample in the second half")
        + key.len();
    // The value's last digit.
    let at = (value..flipped.len())
        .find(|&i| matches!(flipped[i], b',' | b'}'))
        .unwrap()
        - 1;
    assert!(flipped[at].is_ascii_digit());
    flipped[at] = if flipped[at] == b'9' {
        b'8'
    } else {
        flipped[at] + 1
    };
    let damaged = temp_path("flipped.mcap");
    std::fs::write(&damaged, &flipped).unwrap();
    let (log, err) = read_log(&damaged);
    match err {
        Some(ReplayError::Damaged { source, .. }) => assert!(
            matches!(source, mcap::McapError::BadChunkCrc { .. }),
            "{source}"
        ),
        other => panic!("expected Damaged, got {other:?}"),
    }
    assert!(log.ticks.len() < full.ticks.len());
    assert!(
        full.ticks[..log.ticks.len()] == log.ticks[..],
        "a tick of the damaged chunk was handed out as intact"
    );
    assert!(full.cycles[..log.cycles.len()] == log.cycles[..]);

    // Not an MCAP file at all.
    let junk = temp_path("junk.mcap");
    std::fs::write(&junk, b"time,leg,joint\n1,2,3\n").unwrap();
    let e = replay(&junk).unwrap_err().to_string();
    assert!(e.contains("junk.mcap"), "{e}");
}

#[test]
fn same_seed_gives_a_bit_identical_trial_and_each_cycle_walks_one_commanded_gait() {
    let spec = short_spec(ObjectiveKind::Torque);
    let run = || {
        let mut seen = Collect(Vec::new());
        let r = terrastride_lab::sim::adapt_observed(
            Terrain::builtin("mulch").unwrap(),
            7,
            &spec,
            &mut seen,
            |_| {},
        )
        .unwrap();
        (r, seen.0)
    };
    let (a, cycles) = run();
    let (b, _) = run();
    assert_eq!(a, b);
    // The command computed from cycle k is walked, by every leg, in cycle k + 2.
    let mut checked = 0;
    for w in cycles.windows(3) {
        let (Some(u), Stage::Adapt) = (&w[0].1.update, w[0].0) else {
            continue;
        };
        if w[2].0 != Stage::Adapt {
            continue;
        }
        let walked = w[2].1.walked;
        assert!((walked.leg_height_m * 1e3 - u.command_mm[0]).abs() < 1e-9);
        assert!((walked.stride_m * 1e3 - u.command_mm[1]).abs() < 1e-9);
        checked += 1;
    }
    assert!(checked >= 2, "only {checked} cycles checked");
    // Every walked gait stays inside the bounds, and the torque weights are the inverse
    // initial means.
    let bounds = terrastride_gait::cpg::GaitBounds::for_robot(&RobotDescription::phantomx());
    for (_, c) in &cycles {
        bounds.check(&c.walked).unwrap();
    }
    let w = a.torque_weights.unwrap();
    assert!(w.resistance > 1.0 && w.slippage > 0.0 && w.slippage < 1.0);
    assert!(a.percent_cot.is_finite() && a.percent_cot > 0.0);
    // Convergence in cycles is the count of updates up to the converging one: one a cycle,
    // so at 1 Hz it is the convergence time in seconds, give or take the update's place in
    // its cycle.
    match (a.convergence_time_s, a.convergence_cycles) {
        (Some(t), Some(n)) => {
            assert!(n >= 1 && n <= a.adapt_cycles, "{n} of {}", a.adapt_cycles);
            let f = spec.initial.frequency_hz;
            assert!((t * f - f64::from(n)).abs() <= 1.0, "{t} s vs {n} cycles");
        }
        (None, None) => assert!(!a.converged),
        other => panic!("convergence time and cycles disagree: {other:?}"),
    }
}

#[test]
fn classify_trend_gives_each_shape_its_verdict() {
    assert_eq!(
        classify_trend(&[1.0, 1.2, 1.4, 1.6], 0.1),
        Some(Trend::Increase)
    );
    assert_eq!(
        classify_trend(&[1.6, 1.4, 1.2, 1.0], 0.1),
        Some(Trend::Decrease)
    );
    assert_eq!(
        classify_trend(&[1.0, 1.02, 0.99, 1.03], 0.1),
        Some(Trend::Negligible)
    );
    assert_eq!(
        classify_trend(&[1.5, 1.0, 1.2, 1.6], 0.1),
        Some(Trend::DecreaseThenIncrease)
    );
    assert_eq!(
        classify_trend(&[1.0, 1.6, 1.5, 1.1], 0.1),
        Some(Trend::IncreaseThenDecrease)
    );
    assert_eq!(classify_trend(&[1.0], 0.1), None);
    assert_eq!(classify_trend(&[1.0, f64::NAN], 0.1), None);
}

fn mirror(t: Trend) -> Trend {
    match t {
        Trend::Increase => Trend::Decrease,
        Trend::Decrease => Trend::Increase,
        other => other,
    }
}

proptest! {
    /// Verdicts do not depend on units (a positive scale) and reverse with the sweep.
    #[test]
    fn trend_is_scale_free_and_reverses(
        v in proptest::collection::vec(0.01f64..10.0, 2..8),
        scale in 0.001f64..1000.0,
    ) {
        let t = classify_trend(&v, 0.1).unwrap();
        let scaled: Vec<f64> = v.iter().map(|x| x * scale).collect();
        prop_assert_eq!(classify_trend(&scaled, 0.1), Some(t));
        let rev: Vec<f64> = v.iter().rev().copied().collect();
        prop_assert_eq!(classify_trend(&rev, 0.1).map(mirror), Some(t));
    }
}

#[test]
fn reproduce_writes_a_report_with_tables_and_figures() {
    use terrastride_lab::experiments::CharacteriseSpec;
    use terrastride_lab::reproduce::{ReproduceSpec, run};
    let mut spec = ReproduceSpec {
        terrains: vec!["carpet".into()],
        seeds: vec![1],
        characterise: CharacteriseSpec {
            leg_heights_mm: vec![20.0, 50.0],
            strides_mm: vec![60.0, 180.0],
            cycles: 2,
            ..CharacteriseSpec::default()
        },
        optimum_cycles: 2,
        course_patch_m: 0.15,
        change_course: None,
        ..ReproduceSpec::default()
    };
    spec.adapt = short_spec(ObjectiveKind::Cot);
    let results = run(&spec, &|_| {}).unwrap();
    assert_eq!(results.characterise.len(), 1);
    assert_eq!(results.characterise[0].trials.len(), 4);
    assert_eq!(results.adapt.len(), 2); // both objectives
    let opt = &results.optimum[0];
    assert!(opt.points.len() >= 16);
    // The optimum is the lowest c_T walked.
    assert!(
        opt.points
            .iter()
            .all(|p| p.cost_of_transport >= opt.best.cost_of_transport)
    );
    // Stride raises resistance on carpet (Table 2's "increase"), the physics of the plant.
    let t = &results.characterise[0].trends;
    let res_vs_stride = t
        .iter()
        .find(|(s, c, _)| {
            *s == terrastride_lab::experiments::Sweep::Stride
                && *c == terrastride_core::characteristics::Characteristic::Resistance
        })
        .unwrap();
    assert_eq!(res_vs_stride.2, Some(Trend::Increase));
    assert!(!results.course.samples.is_empty());

    let dir = temp_path("report");
    let files = terrastride_lab::report::write(&results, &dir).unwrap();
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    for needle in [
        "Table 2",
        "Table 3",
        "31.1",
        "42.92",
        "optimum",
        "fig3_coxa_torque.svg",
    ] {
        assert!(md.contains(needle), "report.md lacks {needle}");
    }
    // The report's words state what this run computed: each trial group's median %c_T as
    // Table 3 prints it, and the count of trends that agree with the paper's.
    for st in terrastride_lab::report::adapt_stats(&results) {
        let median = format!("{:.1} (", st.percent_cot.0);
        assert!(
            md.contains(&median),
            "report.md lacks the median %c_T {median}"
        );
    }
    let (mut agree, mut total) = (0, 0);
    for c in &results.characterise {
        for (sweep, k, ours) in &c.trends {
            if let (Some(paper), Some(ours)) = (
                terrastride_lab::report::paper_trend(c.class, *sweep, *k),
                ours,
            ) {
                total += 1;
                agree += usize::from(paper == *ours);
            }
        }
    }
    let sentence = format!("{agree} of {total} resistance and slippage trends agree");
    assert!(md.contains(&sentence), "report.md lacks “{sentence}”");
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(html.contains("<svg") && html.contains("<table>"));
    for name in [
        "fig3_coxa_torque",
        "fig5_resistance_distribution",
        "fig6_resistance_slip",
        "adaptation_cot",
        "adaptation_torque",
    ] {
        let png = std::fs::read(dir.join(format!("{name}.png"))).unwrap();
        assert_eq!(&png[1..4], b"PNG", "{name}.png is not a PNG");
        let svg = std::fs::read_to_string(dir.join(format!("{name}.svg"))).unwrap();
        // Axis labels carry units.
        assert!(
            svg.contains("(") && svg.contains("<text"),
            "{name}.svg has no labels"
        );
    }
    assert!(files.len() >= 13);
}

/// Beyond the paper: a terrain change is detected within a few cycles of the crossing and the
/// gait re-adapts; no false alarm on the first patch.
///
/// How soon the restarted filter *declares* re-convergence (the Dual EKF's convergence test:
/// the nominal gait still for 3 cycles) varies widely: over seeds 1–10 of this course except 9
/// it came 10–59 s after the crossing (seed 9's first adaptation converged only at 82.6 s, on
/// the mulch, so no change was detected), because on mulch's flat optimum at the L_H bound a
/// refit moves the nominal gait by more than 0.5 % of the range now and then. So the bound on
/// it is loose (75 s; this seed took 52 s), and what is asserted tightly is the gait: the
/// walked leg height (mulch's optimum is at the 50 mm bound, concrete's near 25 mm) reaches
/// 40 mm within 25 s of the detection (this seed: 10 s).
#[test]
fn terrain_change_is_detected_and_readapted() {
    let spec = terrastride_lab::course::CourseSpec {
        patches: vec!["concrete".into(), "mulch".into()],
        max_duration_s: 120.0,
        ..Default::default()
    };
    let r = terrastride_lab::course::course_on_sim(&spec, 2).unwrap();
    let (first, second) = (&r.patches[0], &r.patches[1]);
    assert!(first.converged_s.is_some(), "{first:?}");
    let entered = second.entered_s.expect("reached the mulch");
    let detected = second.detected_s.expect("detected the change");
    assert!(
        detected >= entered && detected - entered < 6.0,
        "{second:?}"
    );
    assert_eq!(r.detections.len(), 1, "{:?}", r.detections);
    let reconverged = second
        .converged_s
        .expect("re-converged before the run ended");
    assert!(reconverged - entered < 75.0, "{second:?}");
    let raised = r
        .trajectory
        .iter()
        .find(|p| p.time_s > detected && p.leg_height_mm >= 40.0)
        .map(|p| p.time_s - detected);
    assert!(
        raised.is_some_and(|dt| dt < 25.0),
        "walked L_H reached 40 mm {raised:?} s after the detection; {second:?}"
    );
    // On mulch the adapted leg height rises (its drag layer; optimum L_H 50 mm).
    assert!(second.adapted_mm.unwrap()[0] > first.adapted_mm.unwrap()[0]);
}

#[test]
fn live_characterise_records_trials_in_order_and_replays_bit_identical() {
    use terrastride_lab::experiments::{
        CharacteriseSpec, characterise_observed, characterise_on_terrain, sweep_trials,
    };
    let spec = CharacteriseSpec {
        leg_heights_mm: vec![25.0, 45.0],
        strides_mm: vec![80.0],
        cycles: 2,
        ..CharacteriseSpec::default()
    };
    let terrain = Terrain::builtin("concrete").unwrap();
    let path = temp_path("characterise.mcap");
    let header = LogHeader {
        sweep: Some(spec.clone()),
        ..LogHeader::new("characterise", "concrete", 2)
    };
    let mut rec = Recorder::create(&path, &header, &RobotDescription::phantomx()).unwrap();
    let observed = characterise_observed(&terrain, 2, &spec, &mut rec, &|| {}).unwrap();
    assert_eq!(rec.finish().unwrap().as_deref(), Some(path.as_path()));
    // Trials one after another give the parallel sweep's report.
    let parallel = characterise_on_terrain(&terrain, 2, &spec, &|| {}).unwrap();
    assert_eq!(observed, parallel);

    let (log, damage) = read_log(&path);
    assert!(damage.is_none(), "{damage:?}");
    assert_eq!(log.header.as_ref().unwrap().kind, "characterise");
    assert_eq!(log.header.as_ref().unwrap().sweep.as_ref(), Some(&spec));
    // Every trial announced, in sweep order, with its gait; its measurement logged at its end.
    let plan = sweep_trials(&spec);
    assert_eq!(log.trials.len(), plan.len());
    for (i, (t, (sweep, value, params))) in log.trials.iter().zip(&plan).enumerate() {
        assert_eq!(t.start.index as usize, i);
        assert_eq!(t.start.count as usize, plan.len());
        assert_eq!(
            (t.start.sweep, t.start.value_mm, t.start.params),
            (*sweep, *value, *params)
        );
        // The trial's cycle records walk its gait.
        let end = log
            .trials
            .get(i + 1)
            .map_or(log.cycles.len(), |n| n.first_cycle);
        assert!(
            end - t.first_cycle >= 4,
            "trial {i}: {} cycles",
            end - t.first_cycle
        );
        for (_, c) in &log.cycles[t.first_cycle..end] {
            assert_eq!(c.walked.leg_height_m, params.leg_height_m);
            assert_eq!(c.walked.stride_m, params.stride_m);
        }
        // Each trial is a fresh plant: its first tick ends after settling.
        assert!((log.ticks[t.first_tick].0 - t.start.settle_s).abs() < 1e-3);
    }
    assert_eq!(log.results, observed.trials);
    // Log times run on from trial to trial (Foxglove shows them one after another) while the
    // messages keep plant time.
    let bytes = std::fs::read(&path).unwrap();
    let times: Vec<u64> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == "/telemetry/servo")
        .map(|m| m.log_time)
        .collect();
    assert_eq!(times.len(), log.ticks.len());
    assert!(times.windows(2).all(|w| w[0] < w[1]), "log times go back");

    let Replayed::Characterise(r) = replay(&path).unwrap() else {
        panic!("a characterise log replays as one")
    };
    assert_eq!(
        (r.planned_trials, r.logged_trials),
        (plan.len(), plan.len())
    );
    assert_eq!(r.identical_trials, r.logged_trials);
    assert_eq!(r.identical_cycles, r.logged_cycles);
    assert_eq!(r.logged_cycles, log.cycles.len());
    assert_eq!(r.first_difference, None);
    assert_eq!(r.report, observed);
}
