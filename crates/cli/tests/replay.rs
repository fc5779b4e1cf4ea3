//! `terrastride replay`: dispatch on the extension, text/JSON/--out outputs, errors.

use std::path::PathBuf;
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "terrastride-replay-cli-{}-{name}",
        std::process::id()
    ));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn terrastride(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_terrastride"))
        .args(args)
        .output()
        .expect("run terrastride")
}

/// A 20 s synthetic quadruped log in the quadruped map's wide format.
fn quadruped_csv(dir: &std::path::Path) -> PathBuf {
    let mut s = String::from("time_s");
    let legs = [("FL", 0.0), ("FR", 0.5), ("RL", 0.5), ("RR", 0.0)];
    for (l, _) in legs {
        s += &format!(",{l}_abd_load,{l}_hip_load,{l}_hip_position,{l}_knee_load");
    }
    s.push('\n');
    for i in 0..4000 {
        let t = i as f64 / 200.0;
        s += &format!("{t:.4}");
        for (k, (_, o)) in legs.iter().enumerate() {
            let psi = (t + o) % 1.0;
            let wiggle = 0.01 * ((i * 7 + k * 3) % 11) as f64;
            let hip = if psi < 0.5 { 0.4 } else { -1.2 } + wiggle;
            let knee = if psi < 0.25 { 0.8 } else { 2.0 } + wiggle;
            let pos = -0.3 * (std::f64::consts::TAU * psi).cos();
            s += &format!(",{:.3},{hip:.3},{pos:.5},{knee:.3}", 0.1 + wiggle);
        }
        s.push('\n');
    }
    let p = dir.join("quad.csv");
    std::fs::write(&p, s).unwrap();
    p
}

#[test]
fn cli_replay_csv_writes_text_json_csv_and_plots() {
    let dir = tmp("ok");
    let log = quadruped_csv(&dir);
    let out_dir = dir.join("out");
    let o = terrastride(&[
        "replay",
        log.to_str().unwrap(),
        "--map",
        "builtin:quadruped",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        text.contains("cycle periods   18 cycles: median 1.0000 s"),
        "{text}"
    );
    assert!(text.contains("phased "), "{text}");
    assert!(text.contains("  FL  "), "{text}");
    for f in [
        "cycles.csv",
        "replay.json",
        "summary.txt",
        "phase_plot.svg",
        "phase_plot.png",
    ] {
        assert!(out_dir.join(f).is_file(), "{f} missing");
    }
    let csv = std::fs::read_to_string(out_dir.join("cycles.csv")).unwrap();
    assert!(csv.starts_with("cycle,start_s,end_s,period_s,scope,slippage_per_nm"));
    assert_eq!(csv.lines().count(), 1 + 5 * 18, "{csv}");
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("replay.json")).unwrap()).unwrap();
    assert_eq!(json["summary"]["periods"]["count"], 18);

    let o = terrastride(&[
        "replay",
        log.to_str().unwrap(),
        "--map",
        "builtin:quadruped",
        "--json",
    ]);
    assert!(o.status.success());
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let res = json["cycles"][3]["characteristics"]["robot"]["resistance"]["value"]
        .as_f64()
        .unwrap();
    assert!((res - 0.45).abs() < 0.03, "resistance {res}");
    assert!(json["summary"]["phased_share"].as_f64().unwrap() > 0.85);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn cli_replay_errors_name_the_place_and_the_extension() {
    let dir = tmp("err");
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "time_s,FL_hip_load\n0,1\n").unwrap();
    let o = terrastride(&[
        "replay",
        bad.to_str().unwrap(),
        "--map",
        "builtin:quadruped",
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("bad.csv:1: header does not match the map"),
        "{e}"
    );

    // A missing MCAP log names the file (replay reads MCAP too).
    let o = terrastride(&["replay", "log.mcap"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("log.mcap"), "{e}");
    // A CSV log without a map says what is missing.
    let o = terrastride(&["replay", bad.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("needs --map"));
    let o = terrastride(&["replay", "log.bag", "--map", "builtin:phantomx"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown log type"));
    let o = terrastride(&["replay", bad.to_str().unwrap(), "--map", "builtin:hexapod9"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("no built-in map"));
    std::fs::remove_dir_all(&dir).ok();
}

/// A trot at 3.3 Hz whose feet lift off a quarter cycle before the hip's turning point, with
/// contact flags, and the quadruped map with a foot-contact joint per leg.
fn trot_with_contacts(dir: &std::path::Path) -> (PathBuf, PathBuf) {
    use terrastride_logs::synth::{SynthConfig, SynthLog};
    let cfg = SynthConfig {
        duration_s: 20.0,
        rate_hz: 400.0,
        period_s: 1.0 / 3.3,
        amplitude_rad: 0.25,
        load_noise_nm: 0.1,
        servo_rate_hz: Some(50.0),
        lift_off_turns: -0.25,
        stance_share: 0.6,
        contact_columns: true,
        ..SynthConfig::default()
    };
    let mut csv = String::new();
    std::io::Read::read_to_string(&mut SynthLog::new(cfg), &mut csv).unwrap();
    let log = dir.join("trot.csv");
    std::fs::write(&log, csv).unwrap();
    let map_path = dir.join("map.toml");
    std::fs::write(
        &map_path,
        terrastride_logs::synth::quadruped_map_with_contacts_toml(),
    )
    .unwrap();
    (log, map_path)
}

fn json_of(o: &std::process::Output) -> serde_json::Value {
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!(
            "stdout is not JSON ({e}): {}",
            String::from_utf8_lossy(&o.stdout)
        )
    })
}

#[test]
fn detect_stance_finds_the_sections_and_the_written_map_replays_to_the_same_cycles() {
    let dir = tmp("stance");
    let (log, map) = trot_with_contacts(&dir);
    let written = dir.join("found.toml");
    let _ = std::fs::remove_file(&written);
    let (log_s, map_s, written_s) = (
        log.to_str().unwrap(),
        map.to_str().unwrap(),
        written.to_str().unwrap(),
    );
    let o = terrastride(&[
        "replay",
        log_s,
        "--map",
        map_s,
        "--detect-stance",
        "--write-map",
        written_s,
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let found = json_of(&o);
    // Per-leg entries follow the document's named legs.
    assert_eq!(found["legs"], serde_json::json!(["FL", "FR", "RL", "RR"]));
    let err = |a: f64, b: f64| {
        let d = (a - b).rem_euclid(360.0);
        d.min(360.0 - d)
    };
    for s in found["summary"]["sections"].as_array().unwrap() {
        let (lift, touch) = (
            s["lift_off_deg"].as_f64().unwrap(),
            s["touchdown_deg"].as_f64().unwrap(),
        );
        // Truth: lift-off −90° = 270°, touchdown 270° + 40 % of 360° = 54°.
        assert!(err(lift, 270.0) < 10.0 && err(touch, 54.0) < 10.0, "{s}");
    }
    // The written map gives the same cycles without --detect-stance.
    let again = terrastride(&["replay", log_s, "--map", written_s, "--json"]);
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    assert_eq!(json_of(&again)["cycles"], found["cycles"]);
    // --write-map never overwrites.
    let o = terrastride(&["replay", log_s, "--map", map_s, "--write-map", written_s]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("the file exists"));
    // --sections on the command line is the same as the map's.
    let s0 = &found["summary"]["sections"][0];
    let arg = format!(
        "{}:{}",
        s0["lift_off_deg"].as_f64().unwrap(),
        s0["touchdown_deg"].as_f64().unwrap()
    );
    let by_arg = terrastride(&[
        "replay",
        log_s,
        "--map",
        map_s,
        "--json",
        &format!("--sections={arg}"),
    ]);
    assert!(
        by_arg.status.success(),
        "{}",
        String::from_utf8_lossy(&by_arg.stderr)
    );
    let c = &json_of(&by_arg)["cycles"];
    // FL's and RR's sections are the same as in the found map; the others differ by the
    // estimate's spread only, so compare FL.
    assert_eq!(
        c[10]["characteristics"]["legs"][0],
        found["cycles"][10]["characteristics"]["legs"][0]
    );
}

#[test]
fn overrides_that_leave_no_cycle_or_name_nothing_are_errors_and_json_stays_valid() {
    let dir = tmp("overrides");
    let (log, map) = trot_with_contacts(&dir);
    let (log_s, map_s) = (log.to_str().unwrap(), map.to_str().unwrap());
    // Period bounds that exclude the 0.30 s gait: an error naming the bounds and the wave's
    // own periods, exit 1, and stdout is one JSON document with an error object.
    let o = terrastride(&[
        "replay", log_s, "--map", map_s, "--period", "0.5:2", "--json",
    ]);
    assert_eq!(o.status.code(), Some(1));
    let doc = json_of(&o);
    let msg = doc["error"]["message"].as_str().unwrap();
    assert!(
        msg.contains("0.500–2.000 s") && msg.contains("0.30"),
        "{msg}"
    );
    assert!(doc.get("summary").is_none());
    // An unknown leg is named with the legs there are.
    let o = terrastride(&["replay", log_s, "--map", map_s, "--offset", "XX=10"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("no leg named \"XX\"") && e.contains("FL, FR, RL, RR"),
        "{e}"
    );
    // With --json, an error found before the replay starts is a JSON error object too.
    let o = terrastride(&[
        "replay", log_s, "--map", map_s, "--offset", "XX=10", "--json",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        json_of(&o)["error"]["message"]
            .as_str()
            .unwrap()
            .contains("no leg named")
    );
    let o = terrastride(&["replay", log_s, "--json"]);
    assert!(
        json_of(&o)["error"]["message"]
            .as_str()
            .unwrap()
            .contains("needs --map")
    );
    // The reference must be a position wave.
    let o = terrastride(&[
        "replay",
        log_s,
        "--map",
        map_s,
        "--reference",
        "FL_hip:load",
    ]);
    assert!(!o.status.success());
    // An offset changes the result (the override is applied, not just parsed).
    let base = json_of(&terrastride(&["replay", log_s, "--map", map_s, "--json"]));
    let moved = json_of(&terrastride(&[
        "replay", log_s, "--map", map_s, "--json", "--offset", "FR=90",
    ]));
    assert_ne!(
        base["cycles"][10]["characteristics"]["legs"][1],
        moved["cycles"][10]["characteristics"]["legs"][1]
    );
    assert_eq!(
        base["cycles"][10]["characteristics"]["legs"][0],
        moved["cycles"][10]["characteristics"]["legs"][0]
    );
    // MCAP logs carry their own robot: map changes are refused.
    let o = terrastride(&["replay", "x.mcap", "--offset", "FR=90"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("only CSV logs"));
}

#[test]
fn a_ros2_bag_replays_and_compares_like_the_csv_of_the_same_samples() {
    let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../logs/tests/fixtures");
    let bag = fixtures.join("trot_bag");
    let csv = fixtures.join("trot_bag.csv");
    let dir = tmp("bag");
    let map = dir.join("quadruped-ns.toml");
    let text = terrastride_logs::map::QUADRUPED_MAP_TOML
        .replacen("column = \"time_s\"", "column = \"time_ns\"", 1)
        .replacen("unit = \"s\"", "unit = \"ns\"", 1);
    std::fs::write(&map, text).unwrap();
    let (bag_s, csv_s, map_s) = (
        bag.to_str().unwrap(),
        csv.to_str().unwrap(),
        map.to_str().unwrap(),
    );
    let from_bag = terrastride(&["replay", bag_s, "--map", map_s, "--json"]);
    assert!(
        from_bag.status.success(),
        "{}",
        String::from_utf8_lossy(&from_bag.stderr)
    );
    let from_csv = terrastride(&["replay", csv_s, "--map", map_s, "--json"]);
    assert!(
        from_csv.status.success(),
        "{}",
        String::from_utf8_lossy(&from_csv.stderr)
    );
    let (b, c) = (json_of(&from_bag), json_of(&from_csv));
    assert!(b["cycles"].as_array().unwrap().len() >= 20);
    assert_eq!(b["cycles"], c["cycles"]);
    // compare: the bag and its CSV are the same run.
    let o = terrastride(&["compare", bag_s, csv_s, "--map", map_s, "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let doc = json_of(&o);
    assert_eq!(
        doc["comparison"]["pairs"][0]["distance"].as_f64(),
        Some(0.0)
    );
    assert_eq!(doc["comparison"]["pairs"][0]["differ"], false);
    // --topic: a topic that is not a JointState is named with the bag's topics; on a CSV
    // it is refused.
    let o = terrastride(&[
        "replay", bag_s, "--map", map_s, "--topic", "/chatter", "--json",
    ]);
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("/joint_states") && e.contains("/chatter"), "{e}");
    let o = terrastride(&["replay", csv_s, "--map", map_s, "--topic", "/joint_states"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("not a ROS 2 bag"));
}

#[test]
fn a_log_with_the_body_speed_reports_metres_walked_in_text_csv_and_json() {
    use terrastride_logs::map::QUADRUPED_MAP_TOML;
    use terrastride_logs::synth::{SynthConfig, SynthLog, with_body_speed_toml};
    let dir = tmp("walked");
    let cfg = SynthConfig {
        duration_s: 20.0,
        speed_mps: Some(0.4),
        ..SynthConfig::default()
    };
    let mut csv = String::new();
    std::io::Read::read_to_string(&mut SynthLog::new(cfg), &mut csv).unwrap();
    let log = dir.join("walk.csv");
    std::fs::write(&log, csv).unwrap();
    let map = dir.join("map.toml");
    std::fs::write(&map, with_body_speed_toml(QUADRUPED_MAP_TOML)).unwrap();
    let (log, map) = (log.to_str().unwrap(), map.to_str().unwrap());
    let out = dir.join("out");
    let o = terrastride(&["replay", log, "--map", map, "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    // 0.4 m/s over a 1 s cycle.
    assert!(text.contains(", walked 0.400 m"), "{text}");
    let line = text
        .lines()
        .find(|l| l.starts_with("walked "))
        .expect("a walked line");
    assert!(line.contains("(0.4000 m a cycle; 0 standing)"), "{line}");
    // cycles.csv ends each row with the metres walked.
    let rows = std::fs::read_to_string(out.join("cycles.csv")).unwrap();
    assert!(rows.lines().next().unwrap().ends_with(",distance_m"));
    let walked: Vec<f64> = rows
        .lines()
        .skip(1)
        .filter_map(|r| r.rsplit(',').next()?.parse().ok())
        .collect();
    assert!(
        walked.len() > 40 && walked.iter().all(|d| (d - 0.4).abs() < 2e-3),
        "{walked:?}"
    );
    let o = terrastride(&["replay", log, "--map", map, "--json"]);
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let w = &j["summary"]["run"]["walked"];
    assert!(
        (w["mean_stride_m"].as_f64().unwrap() - 0.4).abs() < 2e-3,
        "{w}"
    );
    assert!(j["cycles"][3]["distance_m"].as_f64().is_some());
    // --odom-topic is for ROS 2 bags.
    let o = terrastride(&["replay", log, "--map", map, "--odom-topic", "/odom"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("not a ROS 2 bag"));
    std::fs::remove_dir_all(&dir).ok();
}
