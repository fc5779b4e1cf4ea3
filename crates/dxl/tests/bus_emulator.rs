//! The bus against the emulator: all 18 servos on a pseudo-terminal at 1 Mbit/s, and
//! each injected fault reported as what it is.

use std::thread::sleep;
use std::time::{Duration, Instant};

use terrastride_dxl::ax12::{self, Position};
use terrastride_dxl::bus::{Bus, BusConfig, BusError, SerialBus, memory_pair};
use terrastride_dxl::emulator::{Emulator, EmulatorConfig, KinematicBackend, ServoFaults};
use terrastride_dxl::{StatusError, SyncWrite};

/// One pseudo-terminal rig at a time: the tests measure deadlines against the wall clock, and
/// several emulators at once on a small machine wake each other late.
static ONE_RIG_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The guard that keeps other rigs off the machine (first, so it is dropped last), an
/// emulator on a pty, and a bus on it.
fn pty_rig(config: BusConfig) -> (std::sync::MutexGuard<'static, ()>, Emulator, SerialBus) {
    let guard = ONE_RIG_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let em = Emulator::spawn_pty(EmulatorConfig::default(), KinematicBackend::new())
        .expect("pseudo-terminal");
    let path = em.port_path().expect("pty path").to_owned();
    let bus = SerialBus::open(&path, config).expect("open the pty as a serial port");
    (guard, em, bus)
}

/// Generous deadlines for the fault tests, so that a busy machine (threads waking tens of
/// milliseconds late) does not turn a counted fault into another.
fn patient() -> BusConfig {
    BusConfig {
        timeout_margin: Duration::from_millis(100),
        ..BusConfig::default()
    }
}

fn goal_for(id: u8) -> u16 {
    312 + 20 * u16::from(id)
}

#[test]
fn bus_reads_and_writes_all_18_servos_on_a_pty() {
    let (_guard, em, mut bus) = pty_rig(BusConfig::default());

    let found = bus.scan(0..=30).unwrap();
    let ids: Vec<u8> = found.iter().map(|e| e.id).collect();
    assert_eq!(ids, (1..=18).collect::<Vec<_>>());
    for e in &found {
        assert_eq!(e.model_number, Some(ax12::MODEL_NUMBER));
        assert_eq!(e.model_name(), "AX-12A");
        assert_eq!(e.firmware, Some(24));
        assert!(e.error.is_empty());
    }

    // Torque on, one servo at a time (WRITE with a status reply each).
    for id in 1..=18 {
        let r = bus.write(id, ax12::TORQUE_ENABLE.address, &[1]).unwrap();
        assert!(
            r.expect("status return level 2 answers writes")
                .status
                .error
                .is_empty()
        );
    }
    // All goals and speeds in one SYNC WRITE.
    let mut sw = SyncWrite::new(ax12::GOAL_POSITION.address, 4).unwrap();
    for id in 1..=18u8 {
        let g = goal_for(id).to_le_bytes();
        let speed = 300u16.to_le_bytes(); // 33 rpm
        sw.push(id, &[g[0], g[1], speed[0], speed[1]]).unwrap();
    }
    bus.sync_write(&sw).unwrap();
    for id in 1..=18 {
        assert_eq!(
            bus.read_u16(id, ax12::GOAL_POSITION.address).unwrap(),
            goal_for(id)
        );
        assert_eq!(bus.read_u16(id, ax12::MOVING_SPEED.address).unwrap(), 300);
    }
    // Let them get there (at most 200 units ≈ 59° at 33 rpm: 0.3 s, plus the approach); a
    // loaded host may wake the emulator late, so wait for arrival rather than a fixed time.
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline
        && !(1..=18).all(|id| {
            bus.read_telemetry(id)
                .is_ok_and(|r| r.telemetry.position.raw().abs_diff(goal_for(id)) <= 2)
        })
    {
        sleep(Duration::from_millis(50));
    }
    for id in 1..=18 {
        let r = bus.read_telemetry(id).unwrap();
        let p = r.telemetry.position.raw();
        assert!(
            p.abs_diff(goal_for(id)) <= 2,
            "servo {id} at {p}, goal {}",
            goal_for(id)
        );
        assert!(r.telemetry.load.newton_metres().abs() < 0.05);
        assert_eq!(r.telemetry.voltage.volts(), 11.1);
        assert!(r.error.is_empty());
    }
    // A moving servo reports speed and a load toward its goal.
    bus.write_u16(5, ax12::GOAL_POSITION.address, 900).unwrap();
    sleep(Duration::from_millis(50));
    let r = bus.read_telemetry(5).unwrap();
    assert!(r.telemetry.speed.rad_s() > 1.0, "{:?}", r.telemetry.speed);
    assert!(
        r.telemetry.load.newton_metres() > 0.5,
        "{:?}",
        r.telemetry.load
    );
    assert!(r.telemetry.position > Position::from_raw(goal_for(5)).unwrap());

    let stats = bus.stats();
    assert_eq!(stats.checksum_failures, 0);
    assert!((1..=18).all(|id| stats.servo(id).unwrap().failures == 0));
    assert!(stats.servos().filter(|(_, s)| s.reads >= 3).count() == 18);
    assert_eq!(em.stats().corrupted, 0);
}

#[test]
fn bus_reports_silent_servo() {
    let (_guard, em, mut bus) = pty_rig(patient());
    em.set_faults(7, ServoFaults::silent());
    let err = bus.read_telemetry(7).unwrap_err();
    assert!(
        matches!(
            err,
            BusError::Timeout {
                id: 7,
                attempts: 3,
                ..
            }
        ),
        "{err}"
    );
    let s = bus.stats().servo(7).unwrap();
    assert_eq!((s.timeouts, s.retries, s.failures, s.reads), (3, 2, 1, 0));
    assert!(em.stats().silenced >= 3);
    // Its neighbours are unaffected.
    assert!(bus.read_telemetry(8).is_ok());
    // Silent for a while (longer than three attempts take), then back.
    em.set_faults(7, ServoFaults::silent_for(Duration::from_millis(1500)));
    assert!(bus.read_telemetry(7).is_err());
    sleep(Duration::from_millis(1600));
    assert!(bus.read_telemetry(7).is_ok());
}

#[test]
fn bus_reports_corrupted_checksum() {
    let (_guard, em, mut bus) = pty_rig(patient());
    em.set_faults(3, ServoFaults::corrupt(1.0));
    let err = bus.read_telemetry(3).unwrap_err();
    assert!(
        matches!(
            err,
            BusError::Corrupted {
                id: 3,
                attempts: 3,
                checksum_failures: 3,
                timeouts: 0
            }
        ),
        "{err}"
    );
    assert_eq!(bus.stats().checksum_failures, 3);
    assert_eq!(bus.stats().servo(3).unwrap().checksum_failures, 3);
    assert_eq!(em.stats().corrupted, 3);

    // Half the replies corrupted: retries get most reads through, and the failures are counted.
    em.set_faults(3, ServoFaults::corrupt(0.5));
    bus.reset_stats();
    let ok = (0..200).filter(|_| bus.read_telemetry(3).is_ok()).count();
    let s = *bus.stats().servo(3).unwrap();
    // Three attempts all corrupted: 1/8 of reads fail.
    assert!(ok >= 150, "{ok} of 200 reads succeeded");
    assert!(s.checksum_failures >= 50, "{s:?}");
    assert_eq!(s.reads as usize, ok);
    // No reply is lost, though a busy host may still wake past a deadline now and then.
    assert!(s.timeouts <= 5, "{s:?}");
}

#[test]
fn bus_reports_late_reply() {
    let (_guard, em, mut bus) = pty_rig(BusConfig {
        retries: 0,
        ..patient()
    });
    // Late within the margin: still on time.
    em.set_faults(4, ServoFaults::late(Duration::from_millis(2)));
    assert!(bus.read_telemetry(4).is_ok());
    // Later than the deadline: a timeout, and the stale reply does not pass for another's.
    em.set_faults(4, ServoFaults::late(Duration::from_millis(400)));
    let t = Instant::now();
    let err = bus.read_telemetry(4).unwrap_err();
    assert!(err.is_timeout(), "{err}");
    assert!(
        t.elapsed() < Duration::from_millis(350),
        "gave up at the deadline"
    );
    assert_eq!(bus.stats().servo(4).unwrap().timeouts, 1);
    // Servo 4 holds the (half-duplex) bus until its late reply is out; wait for it.
    sleep(Duration::from_millis(450));
    let r = bus.read_telemetry(5).unwrap();
    assert_eq!(r.id, 5);
    assert!(em.stats().late >= 2);
    // The late packet from 4 was flushed or counted as stray, never taken as 5's reply.
    let stats = bus.stats();
    assert_eq!(stats.servo(5).unwrap().reads, 1);
}

#[test]
fn bus_reports_overload_flag() {
    let (_guard, em, mut bus) = pty_rig(patient());
    bus.write(9, ax12::TORQUE_ENABLE.address, &[1]).unwrap();
    em.set_faults(9, ServoFaults::overload());
    let r = bus.read_telemetry(9).unwrap();
    assert!(r.error.contains(StatusError::OVERLOAD), "{}", r.error);
    let s = bus.stats().servo(9).unwrap();
    assert_eq!(s.flag_count(StatusError::OVERLOAD), 1);
    assert_eq!(bus.stats().status_errors, 1);
    // The factory Shutdown register (36) includes overload: torque limit drops to 0.
    assert_eq!(bus.read_u16(9, ax12::TORQUE_LIMIT.address).unwrap(), 0);
    assert_eq!(em.table(9).unwrap()[34], 0);
    em.set_faults(9, ServoFaults::none());
    assert!(bus.read_telemetry(9).unwrap().error.is_empty());
}

#[test]
fn servos_at_another_baud_stay_silent() {
    let em = Emulator::spawn_pty(EmulatorConfig::default(), KinematicBackend::new()).unwrap();
    let path = em.port_path().unwrap().to_owned();
    let mut bus = SerialBus::open(
        &path,
        BusConfig {
            baud: 57_600,
            ..BusConfig::default()
        },
    )
    .unwrap();
    assert!(bus.scan(1..=3).unwrap().is_empty());
    assert!(em.stats().baud_mismatches >= 3);
}

#[test]
fn emulator_protocol_semantics_over_memory() {
    let (host, servos) = memory_pair();
    let em = Emulator::spawn(
        servos,
        EmulatorConfig {
            realtime: false,
            ..EmulatorConfig::default()
        },
        KinematicBackend::new(),
    )
    .unwrap();
    let mut bus = Bus::new(host, BusConfig::default());
    // READ past the table: RANGE, no data.
    let err = bus.read(1, 45, 10).unwrap_err();
    assert!(
        matches!(err, BusError::UnexpectedLength { id: 1, expected: 10, got: 0, error } if error == StatusError::RANGE),
        "{err}"
    );
    // WRITE to a read-only register: RANGE.
    let r = bus
        .write(1, ax12::PRESENT_POSITION.address, &[0, 0])
        .unwrap()
        .unwrap();
    assert_eq!(r.status.error, StatusError::RANGE);
    // Goal outside the angle limits: ANGLE_LIMIT, goal unchanged.
    bus.write_u16(1, ax12::CCW_ANGLE_LIMIT.address, 800)
        .unwrap();
    let r = bus
        .write_u16(1, ax12::GOAL_POSITION.address, 900)
        .unwrap()
        .unwrap();
    assert_eq!(r.status.error, StatusError::ANGLE_LIMIT);
    assert_eq!(bus.read_u16(1, ax12::GOAL_POSITION.address).unwrap(), 512);
    // REG WRITE waits for ACTION; ACTION without one is an INSTRUCTION error.
    bus.reg_write(2, ax12::GOAL_POSITION.address, &600u16.to_le_bytes())
        .unwrap();
    assert_eq!(bus.read_u8(2, ax12::REGISTERED.address).unwrap(), 1);
    assert_eq!(bus.read_u16(2, ax12::GOAL_POSITION.address).unwrap(), 512);
    assert!(bus.action(terrastride_dxl::BROADCAST_ID).unwrap().is_none());
    assert_eq!(bus.read_u16(2, ax12::GOAL_POSITION.address).unwrap(), 600);
    assert_eq!(bus.read_u8(2, ax12::REGISTERED.address).unwrap(), 0);
    let r = bus.action(2).unwrap().unwrap();
    assert_eq!(r.status.error, StatusError::INSTRUCTION);
    // Status return level 1: writes get no reply, reads do.
    bus.write(6, ax12::STATUS_RETURN_LEVEL.address, &[1])
        .unwrap();
    let mut cfg = *bus.config();
    cfg.status_return_level = 1;
    bus.set_config(cfg);
    assert!(bus.write(6, ax12::LED.address, &[1]).unwrap().is_none());
    assert_eq!(bus.read_u8(6, ax12::LED.address).unwrap(), 1);
    // Changing an ID (servo 18 is still at level 2: the bus must expect its reply).
    cfg.status_return_level = 2;
    bus.set_config(cfg);
    bus.write(18, ax12::ID.address, &[40]).unwrap();
    assert!(bus.ping(18).is_err());
    assert_eq!(bus.ping(40).unwrap().status.id, 40);
    drop(em);
}

/// Telemetry rate, 18 servos polled round-robin at 1 Mbit/s with the factory 500 µs return
/// delay. The wire and the return delay allow at most 1 / (18 × 0.72 ms) = 77 Hz per servo:
/// the emulator must not beat that (it models the wire), and on an idle machine it gets close
/// (BENCHMARKS.md, "Dynamixel bus", quotes `examples/telemetry_rate.rs`). How close depends
/// on the host's load, so the test holds the bound and round-robin fairness, not a rate.
#[test]
fn round_robin_telemetry_rate_on_a_pty() {
    let (_guard, _em, mut bus) = pty_rig(BusConfig::default());
    let t = Instant::now();
    while t.elapsed() < Duration::from_millis(500) {
        for id in 1..=18 {
            let _ = bus.read_telemetry(id);
        }
    }
    let rates: Vec<f64> = (1..=18)
        .map(|id| bus.stats().servo(id).unwrap().read_rate_hz().unwrap())
        .collect();
    let min = rates.iter().copied().fold(f64::INFINITY, f64::min);
    let max = rates.iter().copied().fold(0.0, f64::max);
    println!("per-servo telemetry rate at 1 Mbit/s, return delay 500 us: {min:.1}-{max:.1} Hz");
    assert!(max < 77.5, "faster than the wire allows: {rates:?}");
    // Round robin: every servo polled once per pass (each poll a read or, on a loaded host
    // now and then, a failure), so poll counts differ by at most one.
    let reads: Vec<u64> = (1..=18)
        .map(|id| {
            let s = bus.stats().servo(id).unwrap();
            s.reads + s.failures
        })
        .collect();
    let (lo, hi) = (reads.iter().min().unwrap(), reads.iter().max().unwrap());
    assert!(*lo >= 1 && hi - lo <= 1, "{reads:?}");
}

#[test]
fn extreme_settings_do_not_panic() {
    let cfg = BusConfig {
        baud: 0,
        timeout_margin: Duration::MAX,
        return_delay: Duration::MAX,
        ..BusConfig::default()
    };
    assert!(cfg.reply_window(14) <= Duration::from_secs(3600));
    let f = ServoFaults::silent_for(Duration::MAX);
    assert!(f.silent);
}
