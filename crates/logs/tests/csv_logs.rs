//! CSV logs of foreign robots — synthetic quadruped logs with known truth, messy-log
//! handling and errors naming file, line and column, maps, plots.

use proptest::prelude::*;
use terrastride_gait::robot::RobotDescription;
use terrastride_logs::map::RobotMap;
use terrastride_logs::reader::{CsvLog, LogError, LogErrorKind};
use terrastride_logs::replay::{ReplayCycle, ReplayError, ReplaySummary, replay_csv};
use terrastride_logs::synth::{
    SynthConfig, SynthLog, TRUE_RESISTANCE_NM, TRUE_SINKAGE_NM, TRUE_SUPPORT_LOAD_NM,
};

fn replay_synth(cfg: &SynthConfig) -> (ReplaySummary, Vec<ReplayCycle>) {
    let mut cycles = Vec::new();
    let (s, _) = replay_csv(
        SynthLog::new(cfg.clone()),
        "synthetic.csv",
        &RobotMap::quadruped(),
        |c| cycles.push(c),
    )
    .unwrap();
    (s, cycles)
}

/// Worst relative period error of the detected cycles against the true cycle that starts
/// nearest to each; also checks each detected start is within 3 % of a period of a true one.
fn worst_period_error(cfg: &SynthConfig, s: &ReplaySummary) -> f64 {
    let truth = SynthLog::new(cfg.clone());
    let mut worst: f64 = 0.0;
    for c in &s.cycles {
        let k = truth.phase_turns(c.start_s).round();
        let t0 = truth.cycle_start_s(k);
        let t1 = truth.cycle_start_s(k + 1.0);
        let p = t1 - t0;
        assert!(
            (c.start_s - t0).abs() < 0.03 * p,
            "cycle start {} vs true {t0}",
            c.start_s
        );
        worst = worst.max((c.period_s() / p - 1.0).abs());
    }
    worst
}

fn mean_robot(cycles: &[ReplayCycle]) -> [f64; 3] {
    let mut acc = [(0.0, 0u32); 3];
    for c in cycles {
        let r = &c.characteristics.robot;
        for (i, e) in [r.slippage, r.sinkage, r.resistance].iter().enumerate() {
            if let Some(e) = e {
                acc[i].0 += e.value;
                acc[i].1 += 1;
            }
        }
    }
    acc.map(|(s, n)| s / f64::from(n.max(1)))
}

fn messy() -> SynthConfig {
    SynthConfig {
        duration_s: 150.0,
        rate_hz: 500.0,
        period_s: 0.9,
        period_drift: 0.25,
        position_noise_rad: 0.005,
        load_noise_nm: 0.05,
        jitter_frac: 0.4,
        servo_rate_hz: Some(50.0),
        drop_prob: 0.05,
        duplicate_prob: 0.02,
        nan_prob: 0.01,
        gap_every_s: 40.0,
        gap_s: 2.5,
        seed: 7,
        ..SynthConfig::default()
    }
}

#[test]
fn synthetic_quadruped_messy_log_phases_90_percent_periods_within_3_percent() {
    let cfg = messy();
    let (s, cycles) = replay_synth(&cfg);
    let r = &s.reader;
    // Every kind of mess was present and counted.
    assert!(r.duplicate_rows > 100, "{r:?}");
    assert!(r.nan_cells > 1000, "{r:?}");
    assert!(r.held_repeats_dropped > 10_000, "{r:?}");
    assert_eq!(r.gaps, 3, "{r:?}");
    assert!(r.longest_gap_s > 2.4, "{r:?}");
    assert!(s.phase.restarts >= 3, "{:?}", s.phase);
    // Phased share and period accuracy.
    assert!(s.phased_share >= 0.90, "phased {}", s.phased_share);
    assert!(s.cycles.len() > 130, "{} cycles", s.cycles.len());
    let worst = worst_period_error(&cfg, &s);
    assert!(worst < 0.03, "worst period error {worst}");
    // The characteristics are the generator's, within the blur of noise and phase error.
    let [slip, sink, res] = mean_robot(&cycles);
    assert!(
        (slip * TRUE_SUPPORT_LOAD_NM - 1.0).abs() < 0.05,
        "slippage {slip}"
    );
    assert!(
        (sink / TRUE_SINKAGE_NM - 1.0).abs() < 0.05,
        "sinkage {sink}"
    );
    assert!(
        (res / TRUE_RESISTANCE_NM - 1.0).abs() < 0.10,
        "resistance {res}"
    );
    println!(
        "messy log: phased {:.3}, {} cycles, worst period error {:.4}, slip {slip:.4} sink {sink:.4} res {res:.4}",
        s.phased_share,
        s.cycles.len(),
        worst
    );
}

#[test]
fn measured_reference_with_drifting_period_and_noise() {
    // The period drifts from 1.2 s to 0.84 s (−30 %) on a noisy measured wave at 100 Hz.
    let cfg = SynthConfig {
        duration_s: 120.0,
        rate_hz: 100.0,
        period_s: 1.2,
        period_drift: -0.3,
        position_noise_rad: 0.01,
        load_noise_nm: 0.05,
        jitter_frac: 0.3,
        seed: 3,
        ..SynthConfig::default()
    };
    let (s, _) = replay_synth(&cfg);
    assert!(s.phased_share >= 0.90, "phased {}", s.phased_share);
    let worst = worst_period_error(&cfg, &s);
    assert!(worst < 0.03, "worst period error {worst}");
    let (lo, hi) = (s.periods.min_s.unwrap(), s.periods.max_s.unwrap());
    assert!(
        lo < 0.9 && hi > 1.1,
        "periods {lo}–{hi} s must follow the drift"
    );
    println!(
        "drifting period: phased {:.3}, {} cycles, worst period error {worst:.4}",
        s.phased_share,
        s.cycles.len()
    );
}

#[test]
fn decimated_to_20hz_with_15_percent_drops_still_characterises() {
    let cfg = SynthConfig {
        duration_s: 120.0,
        rate_hz: 20.0,
        drop_prob: 0.15,
        position_noise_rad: 0.005,
        load_noise_nm: 0.05,
        jitter_frac: 0.3,
        seed: 11,
        ..SynthConfig::default()
    };
    let (s, cycles) = replay_synth(&cfg);
    assert!(s.cycles.len() >= 100, "{} cycles", s.cycles.len());
    let complete = cycles
        .iter()
        .filter(|c| {
            let r = &c.characteristics.robot;
            r.slippage.is_some() && r.sinkage.is_some() && r.resistance.is_some()
        })
        .count();
    assert!(
        complete >= 100,
        "{complete} cycles with all three characteristics"
    );
    let worst = worst_period_error(&cfg, &s);
    assert!(worst < 0.03, "worst period error {worst}");
    let [slip, sink, res] = mean_robot(&cycles);
    assert!(
        (slip * TRUE_SUPPORT_LOAD_NM - 1.0).abs() < 0.08,
        "slippage {slip}"
    );
    assert!(
        (sink / TRUE_SINKAGE_NM - 1.0).abs() < 0.08,
        "sinkage {sink}"
    );
    assert!(
        (res / TRUE_RESISTANCE_NM - 1.0).abs() < 0.15,
        "resistance {res}"
    );
    println!(
        "20 Hz: phased {:.3}, {} cycles, {complete} complete, worst period error {worst:.4}",
        s.phased_share,
        s.cycles.len()
    );
}

// -- errors name file, line and column -----------------------------------------------------

fn one_leg_map(format: &str, extra: &str) -> RobotMap {
    let text = format!(
        r#"
        name = "one leg"
        format = "{format}"
        [reference]
        joint = "hip"
        signal = "position"
        forward = "increasing"
        [[legs]]
        name = "L"
        offset_deg = 0.0
        [[joints]]
        name = "hip"
        leg = "L"
        role = "coxa"
        load = {{ unit = "ax12" }}
        position = {{ column = "hip_pos", unit = "deg" }}
        [[joints]]
        name = "knee"
        leg = "L"
        role = "femur"
        load = {{}}
        {extra}
        "#
    );
    RobotMap::from_toml_str(&text, "one-leg.toml").unwrap()
}

fn read_all<'a>(text: &'a str, map: &RobotMap) -> Result<CsvLog<&'a [u8]>, LogError> {
    let mut log = CsvLog::new(text.as_bytes(), "log.csv", map)?;
    let mut row = Vec::new();
    while log.next_row(&mut row)? {}
    Ok(log)
}

fn err(text: &str, map: &RobotMap) -> LogError {
    match read_all(text, map) {
        Ok(_) => panic!("expected an error"),
        Err(e) => e,
    }
}

#[test]
fn error_header_missing_a_mapped_column_names_file_line_and_column() {
    let map = one_leg_map("wide", "");
    let e = err("# logger v2\ntime_s,hip_load,knee_load\n0,1,2\n", &map);
    assert_eq!(e.at.file, "log.csv");
    assert_eq!(e.at.line, 2, "{e}");
    assert_eq!(e.kind, LogErrorKind::MissingColumns(vec!["hip_pos".into()]));
    let msg = e.to_string();
    assert!(
        msg.starts_with("log.csv:2: header does not match the map"),
        "{msg}"
    );
    assert!(msg.contains("\"hip_pos\""), "{msg}");
}

#[test]
fn error_cell_not_a_number_names_file_line_and_column() {
    let map = one_leg_map("wide", "");
    let text = "time_s,hip_load,hip_pos,knee_load\n0.00,10,1.5,0.2\n0.01,11,abc,0.2\n";
    let e = err(text, &map);
    assert_eq!(e.at.line, 3);
    assert_eq!(e.at.column, Some((3, "hip_pos".into())));
    assert_eq!(
        e.to_string(),
        "log.csv:3: column 3 (hip_pos): \"abc\" is not a number"
    );
}

#[test]
fn error_row_with_wrong_field_count_names_line_and_column() {
    let map = one_leg_map("wide", "");
    let e = err(
        "time_s,hip_load,hip_pos,knee_load\n0,1,2,3\n0.1,1,2\n",
        &map,
    );
    assert_eq!(e.at.line, 3);
    assert_eq!(e.at.column, Some((4, "knee_load".into())));
    assert!(matches!(
        e.kind,
        LogErrorKind::FieldCount {
            expected: 4,
            found: 3
        }
    ));
}

#[test]
fn error_time_jumping_back_names_line_and_time_column() {
    let map = one_leg_map("wide", "");
    let text = "time_s,hip_load,hip_pos,knee_load\n5.0,1,2,3\n5.5,1,2,3\n5.4,1,2,3\n1.0,1,2,3\n";
    let e = err(text, &map);
    assert_eq!(e.at.line, 5, "{e}");
    assert_eq!(e.at.column, Some((1, "time_s".into())));
    assert!(
        e.to_string().contains("time goes back from 5.5 s to 1 s"),
        "{e}"
    );
}

#[test]
fn error_ax12_register_out_of_range_names_line_and_column() {
    let map = one_leg_map("wide", "");
    let e = err("time_s,hip_load,hip_pos,knee_load\n0,2048,2,3\n", &map);
    assert_eq!(
        (e.at.line, e.at.column.clone()),
        (2, Some((2, "hip_load".into())))
    );
    assert!(e.to_string().contains("not a valid ax12 value"), "{e}");
}

#[test]
fn error_long_format_value_names_line_and_column() {
    let map = one_leg_map("long", "");
    let text = "time_s,joint,kind,value\n0.0,hip,load,5\n0.0,hip,position,x1\n";
    let e = err(text, &map);
    assert_eq!(
        e.to_string(),
        "log.csv:3: column 4 (value): \"x1\" is not a number"
    );
}

#[test]
fn error_duplicate_header_column() {
    let map = one_leg_map("wide", "");
    let e = err("time_s,hip_load,hip_pos,hip_load,knee_load\n", &map);
    assert_eq!(e.at.line, 1);
    assert_eq!(e.at.column, Some((4, "hip_load".into())));
    assert_eq!(e.kind, LogErrorKind::DuplicateColumn);
}

#[test]
fn messy_rows_are_handled_and_counted() {
    let map = one_leg_map("long", "");
    let text = "\
time_s,joint,kind,value,comment
# a comment line
0.00,hip,load,100,
0.00,hip,load,100,
0.01,hip,position,NaN,
0.02,hip,position,12.5,
0.015,hip,position,12.0,late by 5 ms
0.03,elbow,load,1,unknown joint
0.04,hip,torque,1,unknown kind
0.05,knee,position,1,not mapped
NaN,hip,load,1,no time
2.00,hip,load,1100,after a gap

";
    let log = read_all(text, &map).unwrap();
    let c = log.counters();
    assert_eq!(c.rows, 10);
    assert_eq!(c.duplicate_rows, 1);
    assert_eq!(c.nan_cells, 2, "{c:?}"); // the NaN value and the NaN time
    assert_eq!(c.bad_time_rows, 1);
    assert_eq!(c.time_backwards_rows, 1);
    assert_eq!(c.unknown_joint_rows, 1);
    assert_eq!(c.unknown_kind_rows, 1);
    assert_eq!(c.unmapped_signal_rows, 1);
    assert_eq!(c.gaps, 1);
    assert!((c.longest_gap_s - 1.95).abs() < 1e-9);
    assert!(c.unknown_names.contains("elbow") && c.unknown_names.contains("torque"));
    assert_eq!(c.ignored_columns, vec!["comment".to_string()]);
    // 100 (ax12 load), 12.5° position, 1100 (ax12 load, clockwise).
    assert_eq!(c.readings, 3);
}

#[test]
fn units_convert_to_si() {
    let map = one_leg_map("wide", "");
    let mut log = CsvLog::new(
        "time_s,hip_load,hip_pos,knee_load\n0.5,1123,90,0.25\n".as_bytes(),
        "u.csv",
        &map,
    )
    .unwrap();
    let mut row = Vec::new();
    assert!(log.next_row(&mut row).unwrap());
    // ax12 1123 = clockwise 99/1023 of 1.5 N·m; 90° = π/2 rad; knee in N·m.
    assert!((row[0].value + 99.0 * 1.5 / 1023.0).abs() < 1e-12);
    assert!((row[1].value - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    assert!((row[2].value - 0.25).abs() < 1e-12);
}

#[test]
fn time_units_and_held_repeats() {
    let map = one_leg_map(
        "wide",
        "[time]\ncolumn = \"t_ms\"\nunit = \"ms\"\n[cleaning]\nheld_repeats = \"drop\"\nhold_s = 0.02",
    );
    // A 1 kHz logger holding 2 ms... the knee repeats 0.2 for 30 ms: copies within 20 ms of
    // its last delivery are dropped, the one 20 ms on is a new reading.
    let mut text = String::from("t_ms,hip_load,hip_pos,knee_load\n");
    for i in 0..31 {
        text += &format!("{i},{},{},0.2\n", 500 + i, i);
    }
    let log = read_all(&text, &map).unwrap();
    let c = log.counters();
    assert_eq!(c.held_repeats, 30);
    assert_eq!(c.held_repeats_dropped, 29, "{c:?}");
    assert_eq!(c.readings, 31 + 31 + 2);
    assert!((c.last_time_s.unwrap() - 0.030).abs() < 1e-12);
}

#[test]
fn replay_error_is_a_log_error_with_location() {
    let map = RobotMap::quadruped();
    let r = replay_csv(
        "time_s,FL_hip_load\n0,1\n".as_bytes(),
        "q.csv",
        &map,
        |_| {},
    );
    match r {
        Err(ReplayError::Log(e)) => {
            assert_eq!(e.at.line, 1);
            assert!(
                e.to_string().starts_with("q.csv:1: header does not match"),
                "{e}"
            );
        }
        other => panic!("{:?}", other.map(|_| ())),
    }
}

// -- maps ----------------------------------------------------------------------------------

#[test]
fn builtin_phantomx_map_agrees_with_the_robot_description() {
    let map = RobotMap::phantomx();
    let robot = RobotDescription::phantomx();
    assert_eq!(map.legs.len(), robot.legs.len());
    for (m, r) in map.legs.iter().zip(&robot.legs) {
        assert_eq!(m.name, r.name);
        assert_eq!(m.offset_deg, 180.0 * f64::from(r.tripod_group));
    }
    // 18 servos with a role, and a foot per leg carrying its normal force as the contact.
    assert_eq!(map.joints.len(), 24);
    assert_eq!(map.joints.iter().filter(|j| j.role.is_some()).count(), 18);
    for (leg, l) in map.legs.iter().enumerate() {
        let foot = map.joint_named(&format!("{}_foot", l.name)).unwrap();
        assert_eq!(map.joints[foot].leg, leg);
        assert!(map.joints[foot].signals[terrastride_logs::map::Signal::Contact.index()].is_some());
    }
    assert_eq!(map.joints[map.reference.joint].name, "LF_coxa");
    let q = RobotMap::quadruped();
    assert_eq!((q.legs.len(), q.joints.len()), (4, 12));
    assert_eq!(q.plot.len(), 2);
}

#[test]
fn bad_maps_name_the_field() {
    let bad = [
        ("role = \"coxa\"", "role = \"wing\"", "unknown variant"),
        ("unit = \"ax12\"", "unit = \"furlong\"", "unknown unit"),
        ("joint = \"hip\"", "joint = \"elbow\"", "reference.joint"),
        (
            "offset_deg = 0.0",
            "offset_deg = 400.0",
            "legs[0].offset_deg",
        ),
        (
            "signal = \"position\"",
            "signal = \"load\"",
            "reference.signal",
        ),
    ];
    let good = one_leg_map("wide", "");
    assert_eq!(good.joints.len(), 2);
    for (from, to, expect) in bad {
        let text =             "name = \"x\"\n[reference]\njoint = \"hip\"\nsignal = \"position\"\nforward = \"increasing\"\n[[legs]]\nname = \"L\"\noffset_deg = 0.0\n[[joints]]\nname = \"hip\"\nleg = \"L\"\nrole = \"coxa\"\nload = { unit = \"ax12\" }\nposition = {}\n"
        .replace(from, to);
        let e = terrastride_gait::error::chain(
            &RobotMap::from_toml_str(&text, "bad.toml").unwrap_err(),
        );
        assert!(e.contains(expect), "{from} → {to}: {e}");
        assert!(e.starts_with("bad.toml"), "{e}");
    }
}

// -- plots ---------------------------------------------------------------------------------

#[test]
fn phase_plots_are_written_as_svg_and_png() {
    let cfg = SynthConfig {
        duration_s: 20.0,
        load_noise_nm: 0.05,
        ..SynthConfig::default()
    };
    let (_, plot) =
        replay_csv(SynthLog::new(cfg), "s.csv", &RobotMap::quadruped(), |_| {}).unwrap();
    assert_eq!(plot.joints.len(), 2);
    assert!(plot.joints[0].points.len() > 1000);
    let dir = std::env::temp_dir().join(format!("terrastride-logs-plot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (svg, png) = (dir.join("p.svg"), dir.join("p.png"));
    terrastride_logs::plot::write_phase_plots(&plot, &svg, &png).unwrap();
    let s = std::fs::read_to_string(&svg).unwrap();
    for label in ["gait phase", "load (N·m)", "time (s)", "FL_hip", "support"] {
        assert!(s.contains(label), "SVG lacks {label:?}");
    }
    let p = std::fs::read(&png).unwrap();
    assert_eq!(&p[..8], b"\x89PNG\r\n\x1a\n");
    assert!(p.len() > 10_000);
    std::fs::remove_dir_all(&dir).ok();
}

// -- the parser never panics ---------------------------------------------------------------

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn reader_never_panics_on_random_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        for map in [one_leg_map("wide", ""), one_leg_map("long", ""), one_leg_map("auto", "")] {
            let _ = replay_csv(bytes.as_slice(), "r.csv", &map, |_| {});
        }
    }

    #[test]
    fn reader_never_panics_on_random_csv_like_text(
        cells in proptest::collection::vec(
            prop_oneof![
                Just("0".to_string()), Just("NaN".to_string()), Just("".to_string()),
                Just("hip".to_string()), Just("load".to_string()), Just("position".to_string()),
                Just("-1e308".to_string()), Just("2047".to_string()), Just("\"q,\"".to_string()),
                "-?[0-9]{1,4}\\.[0-9]{0,3}",
            ],
            0..120),
        seps in proptest::collection::vec(prop_oneof![Just(","), Just("\n")], 120),
    ) {
        let mut wide = String::from("time_s,hip_load,hip_pos,knee_load\n");
        let mut long = String::from("time_s,joint,kind,value\n");
        for (c, s) in cells.iter().zip(&seps) {
            wide.push_str(c);
            wide.push_str(s);
            long.push_str(c);
            long.push_str(s);
        }
        let _ = replay_csv(wide.as_bytes(), "w.csv", &one_leg_map("wide", ""), |_| {});
        let _ = replay_csv(long.as_bytes(), "l.csv", &one_leg_map("long", ""), |_| {});
    }
}
