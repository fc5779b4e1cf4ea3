//! Comparing runs: Welch's test against SciPy, the distance's symmetry, and the verdicts on
//! synthetic runs whose ground is known.

use terrastride_core::characteristics::PerCharacteristic;
use terrastride_logs::map::RobotMap;
use terrastride_logs::replay::replay_csv;
use terrastride_logs::runs::{RunAccumulator, RunSummary, compare};
use terrastride_logs::synth::{SynthConfig, SynthLoads, SynthLog};

fn summary_of(slippage: Vec<f64>) -> RunSummary {
    RunSummary {
        cycles: slippage.len() as u64,
        robot: PerCharacteristic::default(),
        robot_partial_cycles: PerCharacteristic::default(),
        legs: Vec::new(),
        walked: None,
        robot_values: PerCharacteristic {
            slippage,
            sinkage: Vec::new(),
            resistance: Vec::new(),
        },
    }
}

#[test]
fn welchs_test_matches_scipy() {
    // scipy.stats.ttest_ind(a, b, equal_var=False) (SciPy 1.16):
    // statistic -4.8238191061886555, pvalue 0.0008306424481309379, df 9.407379335623713.
    let a = vec![0.41, 0.39, 0.44, 0.40, 0.38, 0.43, 0.42, 0.37];
    let b = vec![0.47, 0.45, 0.50, 0.44, 0.49, 0.52];
    let cmp = compare(
        &[
            ("a".into(), summary_of(a.clone())),
            ("b".into(), summary_of(b.clone())),
        ],
        0.05,
    );
    let p = cmp.pair(0, 1).unwrap();
    assert_eq!(p.differences.len(), 1, "only slippage has values");
    let d = &p.differences[0];
    assert!((d.t - -4.823_819_106_188_655_5).abs() < 1e-12, "{}", d.t);
    assert!((d.dof - 9.407_379_335_623_713).abs() < 1e-9, "{}", d.dof);
    assert!(
        (d.p_value - 0.000_830_642_448_130_937_9).abs() < 1e-12,
        "{}",
        d.p_value
    );
    // Cohen's d by hand: the difference over √((s_a² + s_b²)/2).
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    let var = |x: &[f64]| {
        let m = mean(x);
        x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (x.len() - 1) as f64
    };
    let cohen = (mean(&a) - mean(&b)) / ((var(&a) + var(&b)) / 2.0).sqrt();
    assert!((d.standardised - cohen).abs() < 1e-12);
    assert!((p.distance - cohen.abs()).abs() < 1e-12);
    assert!(p.differ, "p = {} < 0.05", d.p_value);
    // With one comparison the Bonferroni threshold is α itself: at α = 0.0005 they are not
    // told apart.
    let strict = compare(
        &[("a".into(), summary_of(a)), ("b".into(), summary_of(b))],
        0.0005,
    );
    assert!(!strict.pair(0, 1).unwrap().differ);
}

#[test]
fn the_distance_matrix_is_symmetric_with_a_zero_diagonal_and_a_swap_flips_the_sign() {
    let runs = [
        ("x".to_string(), summary_of(vec![1.0, 1.2, 0.9, 1.1])),
        ("y".to_string(), summary_of(vec![2.0, 2.3, 1.8, 2.1, 2.2])),
        ("z".to_string(), summary_of(vec![1.5, 1.4, 1.7])),
    ];
    let cmp = compare(&runs, 0.05);
    for a in 0..3 {
        assert_eq!(cmp.distance[a][a], 0.0);
        for b in 0..3 {
            assert_eq!(cmp.distance[a][b], cmp.distance[b][a]);
        }
    }
    let swapped = compare(&[runs[1].clone(), runs[0].clone()], 0.05);
    let (d, e) = (
        &cmp.pair(0, 1).unwrap().differences[0],
        &swapped.pair(0, 1).unwrap().differences[0],
    );
    assert_eq!(d.t, -e.t);
    assert_eq!(d.p_value, e.p_value);
    // A run with one cycle has no spread: nothing to test, the distance is NaN.
    let lone = compare(
        &[runs[0].clone(), ("w".into(), summary_of(vec![3.0]))],
        0.05,
    );
    let p = lone.pair(0, 1).unwrap();
    assert!(p.differences.is_empty() && p.distance.is_nan() && !p.differ);
}

fn synthetic_run(loads: SynthLoads, seed: u64) -> RunSummary {
    let map = RobotMap::quadruped();
    let cfg = SynthConfig {
        duration_s: 40.0,
        load_noise_nm: 0.3,
        loads,
        seed,
        ..SynthConfig::default()
    };
    let mut acc = RunAccumulator::new(&map);
    replay_csv(SynthLog::new(cfg), "run.csv", &map, |c| {
        if c.reference.is_some() {
            acc.push(&c.characteristics);
        }
    })
    .unwrap();
    acc.finish()
}

#[test]
fn runs_on_the_same_ground_are_not_told_apart_and_a_softer_ground_is() {
    let same = SynthLoads::default();
    let softer = SynthLoads {
        sinkage_nm: same.sinkage_nm * 1.1,
        ..same
    };
    let runs = vec![
        ("a".to_string(), synthetic_run(same, 1)),
        ("b".to_string(), synthetic_run(same, 2)),
        ("c".to_string(), synthetic_run(softer, 3)),
    ];
    // The run summary: the robot's mean sinkage is the generator's, within its interval.
    let s = runs[0].1.robot.sinkage.unwrap();
    assert!(
        s.cycles > 30 && s.ci95_lo < 2.0 + 0.02 && s.ci95_hi > 2.0 - 0.02,
        "{s:?}"
    );
    assert_eq!(
        runs[0]
            .1
            .legs
            .iter()
            .map(|l| l.leg.as_str())
            .collect::<Vec<_>>(),
        ["FL", "FR", "RL", "RR"]
    );
    let cmp = compare(&runs, 0.05);
    let ab = cmp.pair(0, 1).unwrap();
    assert!(!ab.differ, "same ground told apart: {ab:?}");
    for p in [cmp.pair(0, 2).unwrap(), cmp.pair(1, 2).unwrap()] {
        assert!(p.differ, "a 10 % softer ground not told apart: {p:?}");
        assert!(
            p.distance > 3.0 * ab.distance,
            "{} vs {}",
            p.distance,
            ab.distance
        );
        // Only sinkage moved.
        let sink = p
            .differences
            .iter()
            .find(|d| d.characteristic.name() == "sinkage")
            .unwrap();
        assert!(sink.difference < 0.0 && sink.p_value < 1e-6, "{sink:?}");
    }
}

#[test]
fn a_robot_value_from_fewer_legs_is_flagged_in_the_text_and_left_out_of_the_run_summary() {
    use terrastride_core::binner::{CycleCharacteristics, Estimate};
    use terrastride_logs::replay::ReplayCycle;
    let map = RobotMap::quadruped();
    let est = |legs: u8| Estimate {
        value: 1.0,
        std_err: 0.1,
        ci95_lo: 0.8,
        ci95_hi: 1.2,
        dof: 10.0,
        samples: 11,
        legs,
    };
    let cycle = |robot_legs: u8| CycleCharacteristics {
        cycle: 3,
        robot: PerCharacteristic {
            slippage: Some(est(robot_legs)),
            sinkage: Some(est(4)),
            resistance: None,
        },
        legs: vec![PerCharacteristic::default(); 4],
        section_counts: vec![[[0; 3]; 3]; 4],
        samples: 44,
    };
    let mut text = Vec::new();
    let c = ReplayCycle {
        distance_m: None,
        reference: None,
        characteristics: cycle(2),
    };
    terrastride_logs::report::write_text(&mut text, &map, &c).unwrap();
    let text = String::from_utf8(text).unwrap();
    assert!(text.contains("slippage from 2 of 4 legs"), "{text}");
    assert!(!text.contains("sinkage from"), "{text}");
    // The run summary counts the full robot value and the partial one apart.
    let mut acc = RunAccumulator::new(&map);
    acc.push(&cycle(2));
    acc.push(&cycle(4));
    let s = acc.finish();
    assert_eq!(s.robot.slippage.unwrap().cycles, 1);
    assert_eq!(s.robot_partial_cycles.slippage, 1);
    assert_eq!(s.robot.sinkage.unwrap().cycles, 2);
}
