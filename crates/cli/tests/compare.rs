//! `terrastride compare`: text, JSON, --halves, --out (JSON, CSV, heat map), and errors that
//! leave stdout valid JSON.

use std::path::{Path, PathBuf};

use terrastride_logs::synth::{SynthConfig, SynthLoads, SynthLog};

mod common;
use common::terrastride;

/// A directory of this test process for `name`'s files.
fn tmp(name: &str) -> PathBuf {
    let d = common::temp_file(name);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A 30 s synthetic run on ground `loads`, written to `dir/name`; its path.
fn run_csv(dir: &Path, name: &str, loads: SynthLoads, seed: u64) -> String {
    write_log(
        dir,
        name,
        SynthConfig {
            loads,
            ..noisy(seed)
        },
    )
}

/// 30 s of the synthetic quadruped with 0.3 N·m of load noise.
fn noisy(seed: u64) -> SynthConfig {
    SynthConfig {
        duration_s: 30.0,
        load_noise_nm: 0.3,
        seed,
        ..SynthConfig::default()
    }
}

/// The log of `cfg`, written to `dir/name`; its path.
fn write_log(dir: &Path, name: &str, cfg: SynthConfig) -> String {
    let mut s = String::new();
    std::io::Read::read_to_string(&mut SynthLog::new(cfg), &mut s).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, s).unwrap();
    p.to_str().unwrap().to_string()
}

#[test]
fn compare_tells_a_different_ground_apart_in_text_json_and_files() {
    let dir = tmp("ok");
    let base = SynthLoads::default();
    let slippery = SynthLoads {
        support_nm: base.support_nm * 0.8,
        ..base
    };
    let a = run_csv(&dir, "a.csv", base, 1);
    let b = run_csv(&dir, "b.csv", base, 2);
    let c = run_csv(&dir, "c.csv", slippery, 3);
    let out = dir.join("out");
    let o = terrastride(&[
        "compare",
        &a,
        &b,
        &c,
        "--map",
        "builtin:quadruped",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("[0] vs [1]: not told apart"), "{text}");
    assert!(
        text.contains("[0] vs [2]: different") && text.contains("[1] vs [2]: different"),
        "{text}"
    );
    for f in [
        "comparison.json",
        "distance.csv",
        "distance.svg",
        "distance.png",
    ] {
        assert!(out.join(f).metadata().unwrap().len() > 100, "{f}");
    }
    let csv = std::fs::read_to_string(out.join("distance.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "{csv}");
    // JSON: the same verdicts, and the run summaries with named legs.
    let o = terrastride(&[
        "compare",
        &a,
        &b,
        &c,
        "--map",
        "builtin:quadruped",
        "--json",
    ]);
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let pairs = doc["comparison"]["pairs"].as_array().unwrap();
    let differ: Vec<bool> = pairs
        .iter()
        .map(|p| p["differ"].as_bool().unwrap())
        .collect();
    assert_eq!(differ, [false, true, true]);
    assert_eq!(doc["runs"][0]["summary"]["legs"][1]["leg"], "FR");
    // --halves: one run's halves are not told apart, and count as two runs.
    let o = terrastride(&[
        "compare",
        &a,
        "--map",
        "builtin:quadruped",
        "--halves",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(doc["comparison"]["runs"].as_array().unwrap().len(), 2);
    assert_eq!(doc["comparison"]["pairs"][0]["differ"], false);
}

#[test]
fn compare_errors_say_what_is_wrong_and_json_stays_valid() {
    let dir = tmp("err");
    let a = run_csv(&dir, "a.csv", SynthLoads::default(), 1);
    // One run and no --halves.
    let o = terrastride(&["compare", &a, "--map", "builtin:quadruped"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("two runs or more"));
    let o = terrastride(&["compare", &a, "--map", "builtin:quadruped", "--json"]);
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(
        doc["error"]["message"]
            .as_str()
            .unwrap()
            .contains("two runs or more")
    );
    // A CSV without a map, and an unknown extension.
    let o = terrastride(&["compare", &a, &a]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("needs --map"));
    let o = terrastride(&[
        "compare",
        &a,
        "x.txt",
        "--map",
        "builtin:quadruped",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(1));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(
        doc["error"]["message"]
            .as_str()
            .unwrap()
            .contains("unknown log type")
    );
    // A log with no cycle says so.
    let empty = dir.join("empty.csv");
    std::fs::write(&empty, "time_s,FL_hip_load\n0,1\n").unwrap();
    let o = terrastride(&[
        "compare",
        &a,
        empty.to_str().unwrap(),
        "--map",
        "builtin:quadruped",
    ]);
    assert!(!o.status.success());
}

#[test]
fn per_metre_compares_runs_walked_at_different_speeds_by_their_loads_per_metre() {
    use terrastride_logs::map::QUADRUPED_MAP_TOML;
    use terrastride_logs::synth::with_body_speed_toml;
    let dir = tmp("per-metre");
    let walk = |name: &str, seed: u64, speed_mps: f64| {
        let cfg = SynthConfig {
            speed_mps: Some(speed_mps),
            ..noisy(seed)
        };
        write_log(&dir, name, cfg)
    };
    // The same ground walked at 0.3 and at 0.6 m/s: the same loads a cycle, half a metre's
    // worth per metre at the faster speed.
    let (slow, fast) = (walk("slow.csv", 1, 0.3), walk("fast.csv", 2, 0.6));
    let map = dir.join("map.toml");
    std::fs::write(&map, with_body_speed_toml(QUADRUPED_MAP_TOML)).unwrap();
    let map = map.to_str().unwrap();
    let verdict = |extra: &[&str]| -> serde_json::Value {
        let mut args = vec!["compare", &slow, &fast, "--map", map, "--json"];
        args.extend_from_slice(extra);
        let o = terrastride(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let per_cycle = verdict(&[]);
    assert_eq!(per_cycle["basis"], "per_cycle");
    assert_eq!(
        per_cycle["comparison"]["pairs"][0]["differ"], false,
        "{per_cycle}"
    );
    let per_metre = verdict(&["--per-metre"]);
    assert_eq!(per_metre["basis"], "per_metre_walked");
    assert_eq!(
        per_metre["comparison"]["pairs"][0]["differ"], true,
        "{per_metre}"
    );
    // Resistance per metre: each run's resistance a cycle over its 0.3 m or 0.6 m a cycle.
    let res = |doc: &serde_json::Value, i: usize| {
        doc["runs"][i]["summary"]["robot"]["resistance"]["mean"]
            .as_f64()
            .unwrap()
    };
    for (i, metres) in [(0, 0.3), (1, 0.6)] {
        let expected = res(&per_cycle, i) / metres;
        assert!(
            (res(&per_metre, i) - expected).abs() < 0.02 * expected,
            "run {i}: {} per metre, {expected} from the per-cycle mean",
            res(&per_metre, i)
        );
    }
    // A log without the speed cannot be compared per metre.
    let plain = run_csv(&dir, "plain.csv", SynthLoads::default(), 3);
    let o = terrastride(&[
        "compare",
        &slow,
        &plain,
        "--map",
        "builtin:quadruped",
        "--per-metre",
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("--per-metre needs the body's speed"), "{e}");
}
