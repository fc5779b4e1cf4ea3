//! A simulator walk written as CSV and replayed through the logs pipeline gives the live
//! walk's characteristics.
//!
//! Two comparisons, because two things differ between the live walk and a replay:
//! 1. **The CSV itself** (µs times, 10⁻⁶ N·m loads): binning the CSV's samples with the CPG's
//!    exact phase reproduces the live cycles to 10⁻⁵ relative — the CSV loses nothing that
//!    matters.
//! 2. **The phase source**: the live walk uses the CPG's exact phase; a replay recovers it
//!    from the LF coxa goal wave. That wave has sharp turning points (the foot's support
//!    sweep is linear), and the two-sided cosine template places the cycle start about 15 ms
//!    (≈ 5° at 1 Hz) late, so samples near section boundaries move between sections. Measured
//!    on this walk (carpet, 14 s, seed 5, the paper's 25 Hz telemetry with drops and gaps):
//!    worst per-cycle robot value 5.3 % off (slippage), 5.5 % (sinkage), 8.6 % (resistance);
//!    means over the walk within 0.7 %. The test allows 12 % per cycle and 2 % for the means.

use terrastride_core::binner::{BinnerConfig, CycleCharacteristics, PhaseBinner};
use terrastride_core::characteristics::Characteristic;
use terrastride_core::phase::GaitPhase;
use terrastride_gait::cpg::GaitParams;
use terrastride_lab::csv_log::CsvRecorder;
use terrastride_lab::walk::{WalkReport, WalkSpec, walk_on_sim};
use terrastride_logs::map::RobotMap;
use terrastride_logs::reader::CsvLog;
use terrastride_logs::replay::{ReplayCycle, replay_csv};
use terrastride_sim::terrain::Terrain;

fn walk_to_csv() -> (WalkSpec, WalkReport, Vec<u8>) {
    let params = GaitParams {
        leg_height_m: 0.03,
        stride_m: 0.10,
        frequency_hz: 1.0,
    };
    let spec = WalkSpec::new(Terrain::builtin("carpet").unwrap(), params, 14.0, 5);
    let mut csv = CsvRecorder::new(Vec::new(), "walk.csv".as_ref(), &spec.robot).unwrap();
    let report = walk_on_sim(&spec, &mut csv, |_| {}).unwrap();
    (spec, report, csv.finish().unwrap())
}

fn rel(a: f64, b: f64) -> f64 {
    (a / b - 1.0).abs()
}

#[test]
fn simulator_csv_replays_to_the_live_characteristics() {
    let (spec, live, csv) = walk_to_csv();
    let t0 = spec.settle_s;
    let f = spec.params.frequency_hz;
    assert!(live.cycles.len() >= 11, "{} live cycles", live.cycles.len());

    // 1. The CSV's samples with the CPG's exact phase: the live cycles, to CSV precision.
    let map = RobotMap::phantomx();
    let mut log = CsvLog::new(csv.as_slice(), "walk.csv", &map).unwrap();
    let mut binner = PhaseBinner::new(BinnerConfig::new(map.leg_offsets_deg())).unwrap();
    let mut exact: Vec<CycleCharacteristics> = Vec::new();
    let mut row = Vec::new();
    while log.next_row(&mut row).unwrap() {
        for r in &row {
            let j = &map.joints[r.joint];
            if r.signal != terrastride_logs::map::Signal::Load {
                continue;
            }
            let s = terrastride_core::telemetry::ServoSample {
                time_s: r.time_s,
                leg: j.leg as u8,
                joint: j.role.unwrap(),
                load_nm: r.value,
                position_rad: f64::NAN,
            };
            let turns = (r.time_s - t0) * f;
            let _ = binner.push(&s, GaitPhase::from_turns(turns));
            let done = (turns - 0.1).floor() as i64 - 1;
            if done >= 0 {
                exact.extend(binner.close_through(done));
            }
        }
    }
    if let Some(last) = live.cycles.last() {
        exact.extend(binner.close_through(last.characteristics.cycle));
    }
    let mut compared = 0;
    for l in live.cycles.iter().map(|l| &l.characteristics) {
        let e = exact.iter().find(|e| e.cycle == l.cycle).unwrap();
        for c in Characteristic::ALL {
            match (l.robot.get(c), e.robot.get(c)) {
                (Some(a), Some(b)) => {
                    assert!(rel(b.value, a.value) < 1e-5, "cycle {} {c:?}", l.cycle);
                    assert_eq!(a.samples, b.samples);
                    compared += 1;
                }
                (None, None) => {}
                other => panic!("cycle {} {c:?}: {other:?}", l.cycle),
            }
        }
    }
    assert!(compared >= 30);

    // 2. The replay, phase recovered from the LF coxa goal wave.
    let mut cycles: Vec<ReplayCycle> = Vec::new();
    let (summary, _) = replay_csv(csv.as_slice(), "walk.csv", &map, |c| cycles.push(c)).unwrap();
    // The log starts with the half second of standing before the walk (about 4 % of the
    // samples), which no cycle covers.
    assert!(
        summary.phased_share > 0.80,
        "phased {}",
        summary.phased_share
    );
    let mut worst = [0.0f64; 3];
    let mut sums = [[0.0f64; 2]; 3];
    let mut matched = 0;
    let mut lag_s: f64 = 0.0;
    for c in &cycles {
        let Some(r) = c.reference else { continue };
        assert!(
            rel(r.period_s(), 1.0 / f) < 0.005,
            "period {}",
            r.period_s()
        );
        let k = ((r.start_s - t0) * f).round() as i64;
        lag_s = lag_s.max((r.start_s - (t0 + k as f64 / f)).abs());
        let Some(l) = live
            .cycles
            .iter()
            .map(|l| &l.characteristics)
            .find(|l| l.cycle == k)
        else {
            continue;
        };
        matched += 1;
        for ch in Characteristic::ALL {
            if let (Some(a), Some(b)) = (l.robot.get(ch), c.characteristics.robot.get(ch)) {
                let i = ch.index();
                worst[i] = worst[i].max(rel(b.value, a.value));
                sums[i][0] += a.value;
                sums[i][1] += b.value;
            }
        }
    }
    assert!(matched >= 10, "{matched} cycles matched");
    assert!(lag_s < 0.03 / f, "cycle starts {lag_s} s from the CPG's");
    for ch in Characteristic::ALL {
        let i = ch.index();
        let mean_err = rel(sums[i][1], sums[i][0]);
        println!(
            "sim CSV replay {:?}: worst per-cycle {:.4}, means {:.4}, start lag ≤ {lag_s:.4} s",
            ch, worst[i], mean_err
        );
        assert!(worst[i] < 0.12, "{ch:?}: per-cycle {}", worst[i]);
        assert!(mean_err < 0.02, "{ch:?}: means {mean_err}");
    }
}
