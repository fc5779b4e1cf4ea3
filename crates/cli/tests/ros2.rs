//! `terrastride ros2` over real DDS traffic against an independent implementation: Eclipse
//! Cyclone DDS (PyPI's `cyclonedds`, installed by `scripts/dds-peer.sh`) publishes
//! `sensor_msgs/msg/JointState` as a ROS 2 node does and receives the node's
//! `terrastride_msgs/msg/TerrainCharacteristics`; the figures must equal `terrastride replay`
//! of the same samples from a CSV file. Built with
//! `cargo test --workspace --features terrastride/ros2 --test ros2`.
#![cfg(feature = "ros2")]

use std::io::Read;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use terrastride_logs::map::QUADRUPED_MAP_TOML;
use terrastride_logs::synth::{SynthConfig, SynthLog};

mod common;
use common::temp_file;

/// Every wait below is a failure guard, not a timing assertion.
const GUARD: Duration = Duration::from_secs(120);

/// A child killed if the test fails before it exits.
struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The peer's Python: `TERRASTRIDE_DDS_PEER`, or the virtual environment of
/// `scripts/dds-peer.sh`.
fn peer_python() -> PathBuf {
    let p = std::env::var_os("TERRASTRIDE_DDS_PEER")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join("target/dds-peer/bin/python"));
    assert!(
        p.exists(),
        "{} is missing: run scripts/dds-peer.sh first (Cyclone DDS from PyPI into target/dds-peer)",
        p.display()
    );
    p
}

/// A domain of this test process's own, so that parallel runs on one host do not meet.
fn domain() -> String {
    (100 + std::process::id() % 100).to_string()
}

/// The synthetic quadruped's samples as a wide CSV with integer-nanosecond times (so that
/// the CSV's readings and the JointState stamps' are the same to the bit), and its map.
fn samples(seed: u64) -> (PathBuf, PathBuf) {
    let mut text = String::new();
    SynthLog::new(SynthConfig {
        duration_s: 14.0,
        rate_hz: 200.0,
        position_noise_rad: 0.002,
        load_noise_nm: 0.1,
        seed,
        ..SynthConfig::default()
    })
    .read_to_string(&mut text)
    .unwrap();
    let mut out = String::new();
    for (i, line) in text.lines().enumerate() {
        let (t, rest) = line.split_once(',').unwrap();
        if i == 0 {
            assert_eq!(t, "time_s");
            out += &format!("time_ns,{rest}\n");
        } else {
            let ns = (t.parse::<f64>().unwrap() * 1e9).round() as i64 + 1_000_000_000;
            out += &format!("{ns},{rest}\n");
        }
    }
    let csv = temp_file(&format!("ros2_samples_{seed}.csv"));
    std::fs::write(&csv, out).unwrap();
    let map_text = QUADRUPED_MAP_TOML.replacen(
        "column = \"time_s\"\nunit = \"s\"",
        "column = \"time_ns\"\nunit = \"ns\"",
        1,
    );
    assert_ne!(map_text, QUADRUPED_MAP_TOML, "the map's time table moved");
    let map = temp_file(&format!("ros2_map_{seed}.toml"));
    std::fs::write(&map, map_text).unwrap();
    (csv, map)
}

fn close(a: &Value, b: &Value, what: &str) {
    match (a.as_f64(), b.as_f64()) {
        (Some(x), Some(y)) => assert!(
            (x - y).abs() <= 1e-12 * x.abs().max(y.abs()),
            "{what}: node {x} vs replay {y}"
        ),
        _ => assert_eq!(a, b, "{what}"),
    }
}

#[test]
fn cyclone_dds_joint_states_give_the_characteristics_replay_gives() {
    let python = peer_python();
    let (csv, map) = samples(7);
    let map_arg = map.to_str().unwrap();
    // The same samples through `replay`.
    let replay =
        common::terrastride(&["replay", csv.to_str().unwrap(), "--map", map_arg, "--json"]);
    assert!(
        replay.status.success(),
        "{}",
        String::from_utf8_lossy(&replay.stderr)
    );
    let replayed: Value = serde_json::from_slice(&replay.stdout).unwrap();
    let cycles = replayed["cycles"].as_array().unwrap();
    assert!(cycles.len() >= 10, "the log gives {} cycles", cycles.len());
    // A live node closes a cycle when the next one starts; the replay's last one comes from
    // the end of the file.
    let expect = cycles.len() - 2;

    let node = Command::new(env!("CARGO_BIN_EXE_terrastride"))
        .args([
            "ros2", "--map", map_arg, "--qos", "reliable", "--odom", "none",
        ])
        .args([
            "--battery",
            "none",
            "--json",
            "--max-cycles",
            &expect.to_string(),
        ])
        .env("ROS_DOMAIN_ID", domain())
        .env_remove("ROS_AUTOMATIC_DISCOVERY_RANGE")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut node = Killed(node);
    let peer = Command::new(&python)
        .arg(workspace().join("tools/dds_peer.py"))
        .args([
            "--csv",
            csv.to_str().unwrap(),
            "--expect",
            &expect.to_string(),
        ])
        .args(["--timeout", &GUARD.as_secs().to_string()])
        .env("ROS_DOMAIN_ID", domain())
        .output()
        .unwrap();
    let peer_err = String::from_utf8_lossy(&peer.stderr);
    assert!(peer.status.success(), "the peer failed: {peer_err}");
    let start = Instant::now();
    while node.0.try_wait().unwrap().is_none() {
        assert!(
            start.elapsed() < GUARD,
            "the node did not stop after --max-cycles"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut node_err = String::new();
    node.0
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut node_err)
        .unwrap();
    assert!(
        node.0.wait().unwrap().success(),
        "the node failed: {node_err}"
    );

    let received: Vec<Value> = String::from_utf8_lossy(&peer.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(received.len(), expect, "{peer_err}");
    let legs = replayed["legs"].as_array().unwrap();
    for (got, want) in received.iter().zip(cycles) {
        let k = &want["characteristics"];
        assert_eq!(got["cycle"], k["cycle"]);
        close(
            &got["cycle_start_s"],
            &want["reference"]["start_s"],
            "start",
        );
        let scopes = std::iter::once((&got["robot"], &k["robot"])).chain(
            got["legs"]
                .as_array()
                .unwrap()
                .iter()
                .zip(k["legs"].as_array().unwrap()),
        );
        for (i, (g, w)) in scopes.enumerate() {
            if i > 0 {
                assert_eq!(g["leg"], legs[i - 1]);
            }
            for c in ["slippage", "sinkage", "resistance"] {
                let what = format!("cycle {} {} {c}", k["cycle"], g["leg"]);
                if w[c].is_null() {
                    assert_eq!(g[c]["valid"], false, "{what}");
                    continue;
                }
                assert_eq!(g[c]["valid"], true, "{what}");
                close(&g[c]["value"], &w[c]["value"], &what);
                close(&g[c]["ci95_low"], &w[c]["ci95_lo"], &what);
                close(&g[c]["ci95_high"], &w[c]["ci95_hi"], &what);
                assert_eq!(g[c]["samples"], w[c]["samples"], "{what}");
            }
        }
    }
}
