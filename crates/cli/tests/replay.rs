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
