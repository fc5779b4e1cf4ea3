//! `terrastride ros2` over real DDS traffic against an independent implementation: Eclipse
//! Cyclone DDS (PyPI's `cyclonedds`, installed by `scripts/dds-peer.sh`) publishes
//! `sensor_msgs/msg/JointState` as a ROS 2 node does and receives the node's
//! `terrastride_msgs/msg/TerrainCharacteristics`; the figures must equal `terrastride replay`
//! of the same samples from a CSV file, and undecodable messages under JointState's name are
//! counted and skipped; it also decodes the node's `GaitParameters` with its own definition. Built with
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

/// A domain of this test process's own (100–149), so that parallel runs on one host do not
/// meet; the loop test's are 150–229.
fn domain() -> String {
    (100 + std::process::id() % 50).to_string()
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
        // A recommendation each cycle too, for the peer to decode.
        .args(["--adapt", "torque", "--initial-cycles", "3"])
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
        // Undecodable messages under JointState's name, before the samples.
        .args(["--malformed", "5"])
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
    // The undecodable messages were counted and skipped, and changed no figure below.
    let mut node_out = String::new();
    node.0
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut node_out)
        .unwrap();
    let summary: Value = serde_json::from_str(node_out.lines().last().unwrap()).unwrap();
    let counters = &summary["summary"]["counters"];
    assert_eq!(counters["malformed"], 5, "{summary}");
    assert_eq!(counters["out_of_order"], 0, "{summary}");

    let lines: Vec<Value> = String::from_utf8_lossy(&peer.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let (gaits, received): (Vec<Value>, Vec<Value>) =
        lines.into_iter().partition(|v| v.get("gait").is_some());
    // Cyclone decoded the node's GaitParameters with its own definition: the same values
    // the node printed, field for field.
    let printed: Vec<Value> = node_out
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter_map(|v| v.get("gait").filter(|g| !g.is_null()).cloned())
        .collect();
    assert!(
        !gaits.is_empty() && gaits.len() <= printed.len(),
        "{} of {}",
        gaits.len(),
        printed.len()
    );
    for (got, sent) in gaits.iter().zip(&printed) {
        let got = &got["gait"];
        for (k, v) in got.as_object().unwrap() {
            close(v, &sent[k], &format!("GaitParameters.{k}"));
        }
        assert_eq!(got["objective"], "torque");
        let lh = got["leg_height_m"].as_f64().unwrap();
        assert!(lh >= got["leg_height_min_m"].as_f64().unwrap());
        assert!(lh <= got["leg_height_max_m"].as_f64().unwrap());
    }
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

/// A walk's %c_T (Eq. 3) between its first ten cycles and its last ten, from each cycle's
/// mean current and speed.
fn percent_cot(walk: &Value) -> f64 {
    let cycles = walk["cycles"].as_array().unwrap();
    let window = |cs: &[Value]| {
        let n = cs.len() as f64;
        let sum = |k: &str| {
            cs.iter()
                .map(|c| c["energy"][k].as_f64().unwrap())
                .sum::<f64>()
        };
        (sum("mean_current_a") / n, sum("speed_mps") / n)
    };
    let (i0, v0) = window(&cycles[..10]);
    let (i1, v1) = window(&cycles[cycles.len() - 10..]);
    // Eq. 3: 100 % is no change.
    100.0 * i1 * v0 / (i0 * v1)
}

/// The loop simulator → ROS 2 → `terrastride ros2 --adapt cot` → simulator closes over real
/// DDS traffic: on each built-in terrain the node's gait converges, and the walk's %c_T is
/// within 5 percentage points of `adapt` on the same terrain and seed.
#[test]
fn the_closed_ros2_loop_adapts_as_adapt_does() {
    for (i, terrain) in ["concrete", "carpet", "grass", "mulch"]
        .into_iter()
        .enumerate()
    {
        let domain = (150 + (std::process::id() % 20) * 4 + i as u32).to_string();
        let node = Command::new(env!("CARGO_BIN_EXE_terrastride"))
            .args(["ros2", "--adapt", "cot", "--json"])
            .env("ROS_DOMAIN_ID", &domain)
            .env_remove("ROS_AUTOMATIC_DISCOVERY_RANGE")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut node = Killed(node);
        // Drained as the node writes, so that a full pipe never blocks it.
        let drain = |r: Option<Box<dyn Read + Send>>| {
            let mut r = r.unwrap();
            std::thread::spawn(move || {
                let mut s = String::new();
                r.read_to_string(&mut s).unwrap();
                s
            })
        };
        let stdout = drain(node.0.stdout.take().map(|s| Box::new(s) as _));
        let stderr = drain(node.0.stderr.take().map(|s| Box::new(s) as _));
        let walk = Command::new(env!("CARGO_BIN_EXE_terrastride"))
            .args([
                "walk",
                "--terrain",
                terrain,
                "--leg-height",
                "35",
                "--stride",
                "80",
            ])
            .args(["--duration", "75", "--seed", "1", "--json"])
            .args(["--ros2", "--follow-gait", "--clock"])
            .env("ROS_DOMAIN_ID", &domain)
            .env_remove("ROS_AUTOMATIC_DISCOVERY_RANGE")
            .output()
            .unwrap();
        assert!(
            walk.status.success(),
            "{}",
            String::from_utf8_lossy(&walk.stderr)
        );
        // The node's last cycle has closed once its input has been silent a moment.
        std::thread::sleep(Duration::from_secs(3));
        let pid = node.0.id().to_string();
        assert!(
            Command::new("kill")
                .args(["-TERM", &pid])
                .status()
                .unwrap()
                .success()
        );
        let start = Instant::now();
        while node.0.try_wait().unwrap().is_none() {
            assert!(start.elapsed() < GUARD, "the node did not stop on SIGTERM");
            std::thread::sleep(Duration::from_millis(50));
        }
        let (stdout, stderr) = (stdout.join().unwrap(), stderr.join().unwrap());
        assert!(
            node.0.wait().unwrap().success(),
            "{terrain}: the node failed: {stderr}"
        );
        // Few cycles mixed two gaits (without holding recommendations back from the leg
        // starts, 31 of 73 did), and the robot's clock ran on.
        let summary: Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
        let counters = &summary["summary"]["counters"];
        assert!(
            counters["mixed_cycles"].as_u64().unwrap() * 10 <= counters["cycles"].as_u64().unwrap(),
            "{terrain}: {counters}"
        );
        assert_eq!(counters["clock_resets"], 0, "{terrain}: {counters}");
        let gaits: Vec<Value> = stdout
            .lines()
            .map(|l| serde_json::from_str::<Value>(l).unwrap())
            .filter_map(|v| v.get("gait").filter(|g| !g.is_null()).cloned())
            .collect();
        let last = gaits
            .last()
            .unwrap_or_else(|| panic!("{terrain}: no gait: {stderr}"));
        assert!(
            last["converged_at_cycle"].as_i64().unwrap() >= 0,
            "{terrain}: the node's gait did not converge: {last}"
        );

        let walked: Value = serde_json::from_slice(&walk.stdout).unwrap();
        let cycles = walked["cycles"].as_array().unwrap();
        // The first ten cycles walk the initial gait: the node is measuring it.
        for c in &cycles[..10] {
            assert_eq!(
                c["walked"]["leg_height_m"].as_f64(),
                Some(0.035),
                "{terrain}"
            );
            assert_eq!(c["walked"]["stride_m"].as_f64(), Some(0.080), "{terrain}");
        }
        let looped = percent_cot(&walked);
        let adapt = common::terrastride(&[
            "adapt",
            "--terrain",
            terrain,
            "--objective",
            "cot",
            "--seed",
            "1",
            "--json",
        ]);
        assert!(
            adapt.status.success(),
            "{}",
            String::from_utf8_lossy(&adapt.stderr)
        );
        let adapted: Value = serde_json::from_slice(&adapt.stdout).unwrap();
        let alone = adapted["percent_cot"].as_f64().unwrap();
        eprintln!(
            "{terrain}: %c_T over ROS 2 {looped:.1} %, adapt {alone:.1} %; converged at cycle {}, L_H {:.1} mm, S_L {:.1} mm; {} of {} cycles mixed",
            last["converged_at_cycle"],
            last["nominal_leg_height_m"].as_f64().unwrap() * 1e3,
            last["nominal_stride_length_m"].as_f64().unwrap() * 1e3,
            counters["mixed_cycles"],
            counters["cycles"]
        );
        assert!(
            (looped - alone).abs() <= 5.0,
            "{terrain}: %c_T over ROS 2 {looped:.1} % vs adapt {alone:.1} %"
        );
    }
}
