//! `terrastride run` on an emulated Dynamixel bus (a pseudo-terminal), with faults.

mod common;

use std::time::Duration;

use common::{temp_file, terrastride};
use terrastride_dxl::ax12;
use terrastride_dxl::emulator::{Emulator, EmulatorConfig, KinematicBackend, ServoFaults};

fn json(o: &std::process::Output) -> serde_json::Value {
    json_with_status(o, 0)
}

/// The report of a run that exited with `code` (0: the full duration; 3: a safe stop before it).
fn json_with_status(o: &std::process::Output, code: i32) -> serde_json::Value {
    assert_eq!(
        o.status.code(),
        Some(code),
        "terrastride exited with {:?}:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("--json prints JSON")
}

/// `terrastride run --port PORT ARGS… --json` (ARGS split at spaces), in the background.
fn spawn_run(port: &str, args: &str, record: Option<&std::path::Path>) -> std::process::Child {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_terrastride"));
    c.args(["run", "--port", port])
        .args(args.split_whitespace())
        .arg("--json");
    if let Some(p) = record {
        c.arg("--record").arg(p);
    }
    c.stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start terrastride run")
}

/// `terrastride replay LOG` succeeds and says every cycle came out the same; its stdout.
fn replays_identically(log: &std::path::Path) -> String {
    let o = terrastride(&["replay", log.to_str().unwrap()]);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{out}\n{err}");
    assert!(out.contains("identical bit for bit"), "{out}");
    out
}

fn torque_enabled(em: &Emulator, id: u8) -> bool {
    em.table(id).expect("servo table")[usize::from(ax12::TORQUE_ENABLE.address)] != 0
}

#[test]
fn run_refuses_to_move_when_a_servo_is_missing() {
    let _one_at_a_time = common::realtime_lock();
    let config = EmulatorConfig {
        ids: (1..=17).collect(),
        ..EmulatorConfig::default()
    };
    let em = Emulator::spawn_pty(config, KinematicBackend::new()).unwrap();
    let port = em.port_path().unwrap().to_string();
    let o = terrastride(&["run", "--port", &port, "--duration", "2"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("18 (RM tibia)") && e.contains("nothing was moved"),
        "{e}"
    );
    assert!((1..=17).all(|id| !torque_enabled(&em, id)));
    // Arguments are checked before the port is opened.
    let o = terrastride(&["run", "--port", &port, "--leg-height", "90"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("leg height"));
}

#[test]
fn run_stops_safely_on_an_overloaded_servo() {
    let _one_at_a_time = common::realtime_lock();
    let em = Emulator::spawn_pty(EmulatorConfig::default(), KinematicBackend::new()).unwrap();
    let port = em.port_path().unwrap().to_string();
    let child = spawn_run(&port, "--duration 30 --hold 0.5", None);
    // Walking by then: 0.5 s listening, the ramp from the emulator's factory centre
    // positions (about 1 rad on the tibiae at 0.5 rad/s: 2 s), 1 s standing.
    std::thread::sleep(Duration::from_secs(6));
    assert!(
        (1..=18).all(|id| torque_enabled(&em, id)),
        "torque on while walking"
    );
    em.set_faults(9, ServoFaults::overload());
    let o = child.wait_with_output().unwrap();
    // A stop before the planned end is not a success, though the robot stopped safely.
    let v = json_with_status(&o, 3);
    let stopped = &v["run"]["stopped"]["requested"];
    let reason = stopped["reason"].as_str().unwrap();
    assert!(
        reason.contains("servo 9") && reason.contains("overload"),
        "{reason}"
    );
    let walked = v["run"]["walked_s"].as_f64().unwrap();
    assert!(
        walked > 0.5 && walked < 10.0,
        "stopped soon after the fault: {walked} s"
    );
    // Held the stance, then switched every servo off.
    assert!(
        (1..=18).all(|id| !torque_enabled(&em, id)),
        "torque off after the stop"
    );
    let goals = em.table(2).unwrap();
    let goal = u16::from_le_bytes([goals[30], goals[31]]);
    assert!(
        (i32::from(goal) - 512).abs() < 5,
        "RF coxa (ID 2) at its neutral angle: {goal}"
    );
}

/// The end-to-end test: the simulated PhantomX behind an emulated bus on a
/// pseudo-terminal, 10 % of replies corrupted on every servo and one servo silent for 2 s
/// mid-walk. `terrastride run --adapt --record` must keep walking for the whole duration,
/// report the faults, adapt, record every sample that arrived, and replay bit for bit.
#[test]
fn run_walks_adapts_and_logs_through_corrupted_and_silent_servos() {
    let _one_at_a_time = common::realtime_lock();
    let terrain = terrastride_sim::terrain::Terrain::builtin("concrete").unwrap();
    let hexapod = terrastride_lab::sim::hexapod(terrain, 3).unwrap();
    let backend = terrastride_lab::emulated::SimServoBackend::new(hexapod)
        .paced()
        .unwrap();
    let robot = backend.handle();
    let config = EmulatorConfig {
        seed: 6,
        ..EmulatorConfig::default()
    };
    let em = Emulator::spawn_pty(config, backend).unwrap();
    em.set_all_faults(ServoFaults::corrupt(0.10));
    let port = em.port_path().unwrap().to_string();
    let log = temp_file("run.mcap");
    let args = "--duration 16 --adapt --initial-cycles 3 --hold 0.5";
    let child = spawn_run(&port, args, Some(&log));
    // Mid-walk, the LF tibia (ID 5) goes silent for 2 s (and stays 10 % corrupt after).
    std::thread::sleep(Duration::from_secs(8));
    let x_before = robot.snapshot().distance_x_m;
    em.set_faults(
        5,
        ServoFaults {
            corrupt_probability: 0.10,
            ..ServoFaults::silent_for(Duration::from_secs(2))
        },
    );
    let o = child.wait_with_output().unwrap();
    let v = json(&o);
    let run = &v["run"];
    let truth = robot.snapshot();

    // Kept walking: the whole duration, upright, forward, and on through the silence.
    assert_eq!(run["stopped"], "duration", "{}", run["stopped"]);
    assert!((run["walked_s"].as_f64().unwrap() - 16.0).abs() < 0.05);
    assert!(truth.min_up_z > 0.9, "upright: {}", truth.min_up_z);
    assert!(
        truth.heading_change_rad.abs() < 0.35,
        "heading {}",
        truth.heading_change_rad
    );
    assert!(truth.distance_x_m > 0.5, "walked {} m", truth.distance_x_m);
    assert!(
        truth.distance_x_m - x_before > 0.2,
        "walked on after the silence"
    );

    // Reported the faults: ~10 % bad checksums, the silent servo's 2 s gap and timeouts.
    let reads = v["bus_reads"].as_f64().unwrap();
    let bad = v["bus_checksum_failures"].as_f64().unwrap();
    let share = bad / (reads + bad);
    assert!((0.06..0.14).contains(&share), "corrupted share {share}");
    let servos = v["servos"].as_array().unwrap();
    let s5 = servos.iter().find(|s| s["id"] == 5).unwrap();
    let silence = s5["longest_silence_s"].as_f64().unwrap();
    assert!((1.9..3.0).contains(&silence), "ID 5 silent for {silence} s");
    assert!(s5["timeouts"].as_u64().unwrap() >= 1);
    // Every other servo kept reporting, polled fairly: how often depends on the host's load
    // (BENCHMARKS.md has the rates), so the test holds each servo's share, not its rate.
    let mut counts: Vec<f64> = servos
        .iter()
        .filter(|s| s["id"] != 5)
        .map(|s| s["samples"].as_f64().unwrap())
        .collect();
    counts.sort_by(f64::total_cmp);
    let median = counts[counts.len() / 2];
    for s in servos.iter().filter(|s| s["id"] != 5) {
        assert!(s["longest_silence_s"].as_f64().unwrap() < 1.0, "{s}");
        assert!(s["samples"].as_f64().unwrap() > 0.8 * median, "{s}");
    }

    // Adapted: the filter updated every cycle after the initial ones, and the gait it
    // commanded reached the robot (the walked stride left the initial 80 mm: the dither alone
    // moves it by at least 3 % of the range, 5 mm), inside the bounds.
    let updates = run["adapt_cycles"].as_u64().unwrap();
    assert!(updates >= 8, "{updates} filter updates");
    let strides: Vec<f64> = run["cycles"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["stage"] == "adapt")
        .map(|c| c["stride_mm"].as_f64().unwrap())
        .collect();
    assert!(
        strides.iter().any(|s| (s - 80.0).abs() > 4.0),
        "the walked stride never left the initial gait: {strides:?}"
    );
    let [lh, sl] = [0, 1].map(|i| run["nominal_mm"][i].as_f64().unwrap());
    assert!(
        (20.0..=50.0).contains(&lh) && (20.0..=240.0).contains(&sl),
        "{lh} {sl}"
    );

    // Lost no sample that arrived: bus replies = plant deliveries = loop = log.
    let received = v["samples_received"].as_u64().unwrap();
    assert_eq!(v["samples_delivered"].as_u64().unwrap(), received);
    assert_eq!(reads as u64, received);
    let (logged, damage) = terrastride_lab::record::read_log(&log);
    assert!(damage.is_none(), "{damage:?}");
    let in_log: u64 = logged.ticks.iter().map(|(_, t)| t.servo.len() as u64).sum();
    assert_eq!(in_log, received);
    assert_eq!(logged.header.as_ref().unwrap().kind, "run");

    // Torque off at the end, and the log replays through the same loop bit for bit.
    assert!((1..=18).all(|id| !torque_enabled(&em, id)));
    replays_identically(&log);
}

#[test]
fn run_ctrl_c_stops_safely_and_the_log_replays_bit_for_bit() {
    let _one_at_a_time = common::realtime_lock();
    let em = Emulator::spawn_pty(EmulatorConfig::default(), KinematicBackend::new()).unwrap();
    let port = em.port_path().unwrap().to_string();
    let log = temp_file("interrupted.mcap");
    let args = "--duration 60 --adapt --initial-cycles 2 --hold 0.3";
    let child = spawn_run(&port, args, Some(&log));
    std::thread::sleep(Duration::from_secs(9));
    let pid = child.id().to_string();
    let kill = std::process::Command::new("kill")
        .args(["-INT", &pid])
        .status()
        .unwrap();
    assert!(kill.success());
    let o = child.wait_with_output().unwrap();
    let v = json_with_status(&o, 3);
    let stopped = &v["run"]["stopped"]["requested"];
    assert_eq!(stopped["reason"], "interrupted (Ctrl-C)", "{stopped}");
    assert!(v["run"]["walked_s"].as_f64().unwrap() < 10.0);
    assert!(v["run"]["stop_abandoned"].is_null());
    assert!((1..=18).all(|id| !torque_enabled(&em, id)));
    let out = replays_identically(&log);
    let cycles = v["run"]["cycles"].as_array().unwrap().len();
    assert!(
        cycles >= 3 && out.contains(&format!("{cycles} of {cycles}")),
        "{out}"
    );
}

/// Ctrl-C pressed twice in a hurry is one request: the stop goes on. Pressed again more than
/// half a second into the stop, it abandons the ramp and hold and cuts the torque at once.
#[test]
fn run_a_second_ctrl_c_after_the_debounce_cuts_the_torque_at_once() {
    let _one_at_a_time = common::realtime_lock();
    let em = Emulator::spawn_pty(EmulatorConfig::default(), KinematicBackend::new()).unwrap();
    let port = em.port_path().unwrap().to_string();
    let mut child = spawn_run(&port, "--duration 60 --hold 20", None);
    std::thread::sleep(Duration::from_secs(6));
    let interrupt = |child: &std::process::Child| {
        let kill = std::process::Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(kill.success());
    };
    interrupt(&child);
    std::thread::sleep(Duration::from_millis(30));
    interrupt(&child);
    std::thread::sleep(Duration::from_millis(1500));
    assert!(
        child.try_wait().unwrap().is_none(),
        "a double press within the debounce abandoned the 20 s hold"
    );
    assert!(
        (1..=18).all(|id| torque_enabled(&em, id)),
        "holding the stance"
    );
    interrupt(&child);
    let o = child.wait_with_output().unwrap();
    let v = json_with_status(&o, 3);
    assert_eq!(
        v["run"]["stop_abandoned"],
        "a second Ctrl-C during the stop"
    );
    assert_eq!(
        v["run"]["stopped"]["requested"]["reason"],
        "interrupted (Ctrl-C)"
    );
    assert!((1..=18).all(|id| !torque_enabled(&em, id)));
}

/// What a `kill`, `systemctl stop`, `timeout` or a closed terminal sends: each stops the walk
/// through the same safe stop as Ctrl-C, every servo's torque ends off, and the exit status
/// says the run did not reach its planned end.
#[test]
fn run_stops_safely_on_sigterm_and_sighup() {
    let _one_at_a_time = common::realtime_lock();
    // The last: SIGTERM then SIGHUP 5 ms apart, as `systemctl stop` sends them with
    // SendSIGHUP=yes; one request, so the stop still runs to its end.
    let cases: [(&[&str], &[&str]); 3] = [
        (&["-TERM"], &["SIGTERM"]),
        (&["-HUP"], &["SIGHUP"]),
        (&["-TERM", "-HUP"], &["SIGTERM", "SIGHUP"]),
    ];
    for (signals, names) in cases {
        let named = names.join(" then ");
        let em = Emulator::spawn_pty(EmulatorConfig::default(), KinematicBackend::new()).unwrap();
        let port = em.port_path().unwrap().to_string();
        let child = spawn_run(&port, "--duration 60 --hold 0.3", None);
        // Walking by then: 0.5 s listening, about 2 s of ramp, 1 s standing.
        std::thread::sleep(Duration::from_secs(6));
        assert!(
            (1..=18).all(|id| torque_enabled(&em, id)),
            "{named}: torque on while walking"
        );
        for signal in signals {
            let kill = std::process::Command::new("kill")
                .args([*signal, &child.id().to_string()])
                .status()
                .unwrap();
            assert!(kill.success());
            std::thread::sleep(Duration::from_millis(5));
        }
        let o = child.wait_with_output().unwrap();
        let v = json_with_status(&o, 3);
        let reason = v["run"]["stopped"]["requested"]["reason"].as_str().unwrap();
        assert!(
            names.iter().any(|n| reason.contains(n)),
            "{named}: {reason}"
        );
        assert!(v["run"]["walked_s"].as_f64().unwrap() < 10.0, "{named}");
        assert!(
            v["run"]["stop_abandoned"].is_null(),
            "{named}: the stop ran to its end"
        );
        assert!(
            (1..=18).all(|id| !torque_enabled(&em, id)),
            "{named}: torque off on every servo"
        );
        let goals = em.table(2).unwrap();
        let goal = u16::from_le_bytes([goals[30], goals[31]]);
        assert!(
            (i32::from(goal) - 512).abs() < 5,
            "{named}: RF coxa (ID 2) at its neutral angle: {goal}"
        );
    }
}
