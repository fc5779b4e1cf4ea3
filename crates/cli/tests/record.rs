//! `--record FILE.mcap` on `walk`, `adapt` and `characterise`, and `replay
//! FILE.mcap` from the CLI.

mod common;
use common::{temp_file, terrastride, walk};

#[test]
fn cli_walk_records_mcap_and_replay_explains_what_it_replays() {
    let log = temp_file("walk.mcap");
    let l = log.to_str().unwrap();
    let o = terrastride(&walk("2", &["--record", l]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (read, damage) = terrastride_lab::record::read_log(&log);
    assert!(damage.is_none(), "{damage:?}");
    assert_eq!(read.header.as_ref().unwrap().kind, "walk");
    assert!(read.ticks.len() >= 190, "{} ticks", read.ticks.len());
    assert!(read.ticks.iter().any(|(_, t)| !t.servo.is_empty()));
    // The CPG's phase every tick: the gait walked, phase advancing at 1 Hz (the walk's
    // default frequency), cycle by cycle.
    let bytes = std::fs::read(&log).unwrap();
    let mut phases = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/gait/phase" {
            phases.push(serde_json::from_slice::<serde_json::Value>(&m.data).unwrap());
        }
    }
    assert_eq!(phases.len(), read.ticks.len(), "one per tick");
    let unwrapped = |p: &serde_json::Value| {
        p["cycle"].as_f64().unwrap() + p["phase_deg"].as_f64().unwrap() / 360.0
    };
    for w in phases.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        assert_eq!(a["leg_height_mm"].as_f64().unwrap().round(), 30.0);
        assert_eq!(a["stride_mm"].as_f64().unwrap().round(), 120.0);
        assert_eq!(a["leg_phase_deg"].as_array().unwrap().len(), 6);
        let dt = b["now_s"].as_f64().unwrap() - a["now_s"].as_f64().unwrap();
        let dphase = unwrapped(b) - unwrapped(a);
        let hz = a["frequency_hz"].as_f64().unwrap();
        assert!((dphase - hz * dt).abs() < 1e-9, "{a} → {b}");
    }
    // Recording again onto the same file is refused, not overwritten.
    let o = terrastride(&walk("1", &["--record", l]));
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("exists"));
    // A walk log is for viewing; replay says so.
    let o = terrastride(&["replay", l]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("walk") && e.contains("adapt"), "{e}");
    std::fs::remove_file(&log).ok();
}

#[test]
fn cli_adapt_rejects_out_of_bounds_gaits_with_the_bounds() {
    let o = terrastride(&["adapt", "--terrain", "concrete", "--leg-height", "10"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("leg height 20–50 mm"), "{e}");
    let o = terrastride(&["adapt", "--terrain", "lava"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("concrete"));
}

#[test]
fn live_cli_characterise_records_every_trial_and_replay_reruns_them() {
    let log = temp_file("sweep.mcap");
    let l = log.to_str().unwrap();
    // The smallest sweep: one leg height, one stride, two measured cycles each.
    let o = terrastride(&[
        "characterise",
        "--terrain",
        "grass",
        "--leg-heights",
        "40",
        "--strides",
        "90",
        "--cycles",
        "2",
        "--json",
        "--record",
        l,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let printed: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(printed["trials"].as_array().unwrap().len(), 2);

    // A valid MCAP file (every chunk's CRC checked) with the streams and both trials.
    let bytes = std::fs::read(&log).unwrap();
    let mut topics = std::collections::BTreeMap::<String, usize>::new();
    let mut trials = Vec::new();
    let stream = mcap::MessageStream::new_with_options(
        &bytes,
        mcap::read::Options::ValidateChunkCrcs.into(),
    )
    .unwrap();
    for m in stream {
        let m = m.unwrap();
        *topics.entry(m.channel.topic.clone()).or_default() += 1;
        if m.channel.topic == "/terrastride/trial" {
            trials.push(serde_json::from_slice::<serde_json::Value>(&m.data).unwrap());
        }
        if m.channel.topic == "/terrastride/header" {
            let h: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            assert_eq!(h["kind"], "characterise");
            assert_eq!(h["sweep"]["cycles"], 2);
        }
    }
    for t in common::TOPICS {
        assert!(topics.get(t).is_some_and(|&n| n > 0), "no {t}: {topics:?}");
    }
    assert_eq!(topics["/terrastride/header"], 1);
    assert_eq!(topics["/terrastride/trial_result"], 2);
    let gaits: Vec<(u64, f64, f64)> = trials
        .iter()
        .map(|t| {
            let p = &t["trial"]["params"];
            (
                t["trial"]["index"].as_u64().unwrap(),
                (p["leg_height_m"].as_f64().unwrap() * 1e3).round(),
                (p["stride_m"].as_f64().unwrap() * 1e3).round(),
            )
        })
        .collect();
    // L_H 40 at the fixed S_L 120, then S_L 90 at the fixed L_H 30.
    assert_eq!(gaits, [(0, 40.0, 120.0), (1, 30.0, 90.0)]);

    // Replay walks both trials again over the logged telemetry, bit for bit.
    let o = terrastride(&["replay", l]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(out.contains("characterise on grass"), "{out}");
    assert!(out.contains("2 of 2 logged trials identical"), "{out}");
    let o = terrastride(&["replay", l, "--json"]);
    assert!(o.status.success());
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["kind"], "characterise");
    assert_eq!(r["identical_cycles"], r["logged_cycles"]);
    // The replayed sweep is the one the run printed.
    assert_eq!(r["report"]["trials"], printed["trials"]);
    std::fs::remove_file(&log).ok();
}

#[cfg(not(feature = "live"))]
#[test]
fn live_without_the_feature_says_how_to_build_it() {
    let o = terrastride(&walk("1", &["--live"]));
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("`live` feature") && e.contains("--features live"),
        "{e}"
    );
}

/// A stop signal to a recording run ends it cleanly: the walk stops, the MCAP file is closed
/// whole (it reads back without damage), and the exit status says the run stopped early.
#[test]
fn a_stop_signal_closes_the_recording_whole() {
    for (signal, named) in [("-TERM", "SIGTERM"), ("-INT", "Ctrl-C")] {
        let log = temp_file(&format!("signal{signal}.mcap"));
        let child = std::process::Command::new(env!("CARGO_BIN_EXE_terrastride"))
            .args(walk("60", &["--record", log.to_str().unwrap()]))
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_secs(3));
        let kill = std::process::Command::new("kill")
            .args([signal, &child.id().to_string()])
            .status()
            .unwrap();
        assert!(kill.success());
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(3), "{named}: {err}");
        assert!(
            err.contains("stopped before the planned end") && err.contains(named),
            "{err}"
        );
        let (read, damage) = terrastride_lab::record::read_log(&log);
        assert!(damage.is_none(), "{named}: {damage:?}");
        assert!(read.ticks.len() > 50, "{named}: {} ticks", read.ticks.len());
    }
}
