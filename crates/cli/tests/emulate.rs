//! `terrastride emulate`: the simulated PhantomX's servos on a pseudo-terminal,
//! found by `terrastride scan` and read by the bus, as its `--help` teaches.
#![cfg(unix)]

use std::io::{BufRead, BufReader, Read};
use std::process::{Command, Stdio};
use std::time::Duration;

use terrastride_dxl::bus::{BusConfig, SerialBus};

#[test]
fn emulate_serves_the_simulated_robot_to_scan_and_the_bus() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_terrastride"))
        .args(["emulate", "--terrain", "concrete", "--duration", "2.5"])
        .args(["--silent", "7", "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run terrastride emulate");
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut port = String::new();
    stdout.read_line(&mut port).unwrap();
    let port = port.trim().to_owned();
    assert!(port.starts_with("/dev/"), "first line: {port:?}");

    let scan = Command::new(env!("CARGO_BIN_EXE_terrastride"))
        .args([
            "scan",
            "--port",
            &port,
            "--last-id",
            "20",
            "--timeout-ms",
            "25",
        ])
        .output()
        .expect("run terrastride scan");
    let listing = String::from_utf8_lossy(&scan.stdout);
    assert!(scan.status.success(), "{listing}");
    assert!(listing.contains("17 servo(s) found"), "{listing}");
    assert!(
        !listing.lines().any(|l| l.trim_start().starts_with("7 ")),
        "{listing}"
    );

    let config = BusConfig {
        timeout_margin: Duration::from_millis(50),
        ..BusConfig::default()
    };
    let mut bus = SerialBus::open(&port, config).unwrap();
    let femur = bus.read_telemetry(4).unwrap().telemetry;
    assert!(femur.load.newton_metres().abs() > 0.05, "{femur:?}");
    drop(bus);

    let mut rest = String::new();
    stdout.read_to_string(&mut rest).unwrap();
    let status = child.wait().unwrap();
    let mut stderr = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    assert!(status.success(), "{stderr}");
    let summary: serde_json::Value = serde_json::from_str(&rest).expect("JSON summary");
    assert_eq!(summary["port"], port.as_str());
    assert!(summary["sim_time_s"].as_f64().unwrap() > 2.0, "{summary}");
    assert_eq!(summary["upright"], true);
    assert!(summary["physics"]["state_reads"].as_u64().unwrap() >= 1);
    assert!(
        summary["bus"]["ignored"].as_u64().unwrap() >= 1,
        "{summary}"
    );
    assert!(
        summary["bus"]["replies"].as_u64().unwrap() >= 18,
        "{summary}"
    );
    assert!(
        summary["mean_bus_current_a"].as_f64().unwrap() > 1.2,
        "{summary}"
    );
}
