//! `terrastride scan` against the AX-12A emulator on a pseudo-terminal.

use std::process::Command;

use terrastride_dxl::emulator::{Emulator, EmulatorConfig, KinematicBackend, ServoFaults};

fn scan(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_terrastride"))
        .arg("scan")
        .args(args)
        .output()
        .expect("run terrastride scan")
}

#[test]
fn scan_lists_the_emulated_servos() {
    let em = Emulator::spawn_pty(EmulatorConfig::default(), KinematicBackend::new()).unwrap();
    let port = em.port_path().unwrap().to_owned();
    em.set_faults(9, ServoFaults::overload());
    let out = scan(&["--port", &port, "--baud", "1000000", "--last-id", "25"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "stdout:\n{stdout}\nstderr:\n{stderr}");
    let rows: Vec<&str> = stdout
        .lines()
        .filter(|l| l.contains("AX-12A (12)"))
        .collect();
    assert_eq!(rows.len(), 18, "{stdout}");
    for (row, id) in rows.iter().zip(1..=18) {
        let cols: Vec<&str> = row.split_whitespace().collect();
        assert_eq!(cols[0], id.to_string(), "{row}");
        assert_eq!(cols[3], "24", "firmware in {row}");
    }
    assert!(rows[8].ends_with("overload"), "{}", rows[8]);
    assert!(stdout.contains("18 servo(s) found"), "{stdout}");
}

#[test]
fn scan_at_the_wrong_baud_finds_nothing_and_says_why() {
    let em = Emulator::spawn_pty(EmulatorConfig::default(), KinematicBackend::new()).unwrap();
    let port = em.port_path().unwrap().to_owned();
    let out = scan(&["--port", &port, "--baud", "57600", "--last-id", "3"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("no servo answered"), "{stderr}");
    assert!(stderr.contains("baud rate"), "{stderr}");
}

#[test]
fn scan_reports_a_missing_port() {
    let out = scan(&["--port", "/dev/terrastride-no-such-port"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("/dev/terrastride-no-such-port"), "{stderr}");
}
