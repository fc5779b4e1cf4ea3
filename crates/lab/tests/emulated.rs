//! The simulator behind the emulated Dynamixel bus. The backend is driven directly
//! (synthetic times, no pty) except in the last test, which talks to it through a
//! pseudo-terminal as a host would.
#![cfg(unix)]

use std::time::Duration;

use terrastride_dxl::ax12::{
    self, ComplianceMargin, ComplianceSlope, MovingSpeed, Position, TorqueLimit,
};
use terrastride_dxl::bus::{BusConfig, SerialBus};
use terrastride_dxl::emulator::{Emulator, EmulatorConfig, ServoBackend, ServoCommand, ServoState};
use terrastride_gait::plant::{Plant, Telemetry};
use terrastride_gait::robot::RobotDescription;
use terrastride_lab::emulated::SimServoBackend;
use terrastride_sim::hexapod::{Hexapod, SimConfig};
use terrastride_sim::terrain::Terrain;

fn hexapod(robot: &RobotDescription) -> Hexapod {
    Hexapod::new(
        robot,
        Terrain::builtin("concrete").unwrap(),
        SimConfig::default(),
    )
    .unwrap()
}

/// A command as the emulator builds it from a factory control table with `goal` written.
fn command(goal: u16, torque_enabled: bool) -> ServoCommand {
    ServoCommand {
        torque_enabled,
        goal: Position::from_raw(goal).unwrap(),
        moving_speed: MovingSpeed::UNLIMITED,
        torque_limit: TorqueLimit::MAX,
        cw_margin: ComplianceMargin(1),
        ccw_margin: ComplianceMargin(1),
        cw_slope: ComplianceSlope(32),
        ccw_slope: ComplianceSlope(32),
    }
}

/// Present Position in register units.
fn units(s: &ServoState) -> f64 {
    s.position_rad / ax12::POSITION_UNIT_RAD
}

/// The LF coxa's ID and the goal register 0.2 rad counter-clockwise of centre.
fn lf_coxa_goal(robot: &RobotDescription) -> (u8, u16) {
    let map = robot.servo_map();
    let ch = *map.of_joint(0, 0).unwrap();
    (ch.id, map.angle_to_units(&ch, 0.2))
}

#[test]
fn sim_backend_coxa_reaches_its_goal_while_standing() {
    let robot = RobotDescription::phantomx();
    let (id, goal) = lf_coxa_goal(&robot);
    assert_eq!(id, 1, "Trossen numbering: LF coxa is ID 1");
    let mut backend = SimServoBackend::new(hexapod(&robot));
    // Before any command the joint holds the neutral stance (coxa at the centre).
    let s0 = backend.state(id, 0.2);
    assert!((units(&s0) - 512.0).abs() < 2.0, "{}", units(&s0));
    assert_eq!(s0.voltage_v, robot.servo.supply_voltage);
    assert_eq!(s0.temperature_c, 35.0);
    assert!(!s0.overloaded);

    backend.command(id, &command(goal, true), 0.2);
    let s = backend.state(id, 0.7);
    let got = units(&s);
    // The foot stands on concrete, so the coxa drags it and stops short by the error its P
    // controller needs for the torque it then holds (compliance margin 1 unit, slope 32,
    // punch 32/1023): 0.21 N·m, 4.6 units.
    let servo = &robot.servo;
    let punch = f64::from(servo.punch) / 1023.0;
    let needed = f64::from(servo.compliance_margin)
        + f64::from(servo.compliance_slope) * (s.load_nm.abs() / servo.stall_torque - punch)
            / (1.0 - punch);
    // Short of the goal, in the servo's own sense of rotation (its register may count
    // against the joint angle).
    let sense = f64::from(robot.servo_map().of_joint(0, 0).unwrap().direction);
    let short = sense * (f64::from(goal) - got);
    assert!(
        (0.0..=6.0).contains(&short) && (short - needed).abs() < 0.5,
        "coxa at {got:.1} units after 0.5 s, goal {goal}, load {:.3} N·m needs {needed:.1}",
        s.load_nm
    );
    assert!(
        s.speed_rad_s.abs() < 0.01 && sense * s.load_nm > 0.0,
        "{s:?}"
    );
    let snap = backend.handle().snapshot();
    assert!((snap.sim_time_s - 0.7).abs() < 1e-9, "{}", snap.sim_time_s);
    assert!(snap.min_up_z > 0.99 && snap.error.is_none(), "{snap:?}");
    assert_eq!((snap.commands, snap.state_reads), (1, 2));
}

#[test]
fn sim_backend_mirrored_servo_reports_mirrored_position_and_load() {
    let plus = RobotDescription::phantomx();
    let mut minus = plus.clone();
    for leg in &mut minus.legs {
        leg.servo_directions = leg.servo_directions.map(|d| -d);
    }
    let mut a = SimServoBackend::new(hexapod(&plus));
    let mut b = SimServoBackend::new(hexapod(&minus));
    // The same physical goal (0.2 rad on the LF coxa) in each servo's own register sense.
    let (id, goal_a) = lf_coxa_goal(&plus);
    let (_, goal_b) = lf_coxa_goal(&minus);
    assert_eq!(goal_a + goal_b, 1024);
    a.command(id, &command(goal_a, true), 0.1);
    b.command(id, &command(goal_b, true), 0.1);
    // Mid-move and afterwards, coxa, femur and tibia of the LF leg.
    let lf: Vec<u8> = (0..3)
        .map(|j| plus.servo_map().of_joint(0, j).unwrap().id)
        .collect();
    for t in [0.15, 0.4] {
        for &id in &lf {
            let (sa, sb) = (a.state(id, t), b.state(id, t));
            assert!(
                (units(&sa) + units(&sb) - 1024.0).abs() < 1e-9,
                "ID {id} at {t} s: {} and {}",
                units(&sa),
                units(&sb)
            );
            assert_eq!(sa.load_nm, -sb.load_nm, "ID {id} at {t} s");
            assert_eq!(sa.speed_rad_s, -sb.speed_rad_s, "ID {id} at {t} s");
        }
    }
    // The femur carries the body: the load compared is not a trivial zero.
    let femur = a.state(4, 0.4);
    assert!(femur.load_nm.abs() > 0.05, "{}", femur.load_nm);
}

#[test]
fn sim_backend_torque_off_on_femurs_and_tibiae_drops_the_body() {
    let robot = RobotDescription::phantomx();
    let map = robot.servo_map();
    let mut backend = SimServoBackend::new(hexapod(&robot));
    let handle = backend.handle();
    let _ = backend.state(2, 0.2);
    let z0 = handle.snapshot().body_position_in_world_m[2];
    for ch in map.channels().iter().filter(|c| c.joint != 0) {
        let centre = map.angle_to_units(ch, 0.0);
        backend.command(ch.id, &command(centre, false), 0.2);
    }
    let femur = backend.state(4, 1.2);
    let snap = handle.snapshot();
    let z = snap.body_position_in_world_m[2];
    assert!(z0 - z > 0.02, "body z {z0:.4} m → {z:.4} m");
    assert_eq!(femur.load_nm, 0.0, "a limp servo reports no load");
    assert!(snap.error.is_none(), "{snap:?}");
    // Limp servos draw their idle current only: the bus current is back near the idle
    // 1.2 A (0.3 A of electronics, 18 × 50 mA), the coxae holding what little they must.
    let idle = 0.3 + 18.0 * 0.05;
    let current = handle.with_hexapod(|h| h.bus_current_a());
    assert!(current < idle + 0.3, "{current} A");
}

#[test]
fn sim_backend_snapshot_matches_the_hexapod() {
    let robot = RobotDescription::phantomx();
    let (id, goal) = lf_coxa_goal(&robot);
    let mut backend = SimServoBackend::new(hexapod(&robot));
    let handle = backend.handle();
    let mut twin = hexapod(&robot);
    let mut scratch = Telemetry::default();
    let x0 = twin.body_position_in_world()[0];
    for k in 1..=10 {
        let t = 0.05 * f64::from(k);
        let _ = backend.state(6, t);
        twin.receive(t, &mut scratch).unwrap();
        if k == 5 {
            backend.command(id, &command(goal, true), t);
            // The same joint angle in the simulator's own units (no direction, no offset).
            let map = robot.servo_map();
            let angle = map.units_to_angle(map.of_joint(0, 0).unwrap(), f64::from(goal));
            let units = twin.servo_model().angle_to_units(angle);
            twin.set_joint_goal_units(0, units).unwrap();
        }
        let snap = handle.snapshot();
        // Bit for bit: the backend steps the same physics the Plant does.
        assert_eq!(snap.body_position_in_world_m, twin.body_position_in_world());
        assert_eq!(snap.body_yaw_rad, twin.body_yaw());
        assert_eq!(snap.sim_time_s, twin.time_s());
        assert_eq!(snap.steps, twin.stats().steps);
        assert_eq!(snap.distance_x_m, twin.body_position_in_world()[0] - x0);
        assert_eq!(
            snap.body_position_in_world_m,
            handle.with_hexapod(|h| h.body_position_in_world())
        );
    }
    let snap = handle.snapshot();
    assert!(snap.steps >= 499 && snap.stepping_wall_s > 0.0 && snap.real_time_factor > 0.0);
    let i = snap.mean_bus_current_a;
    assert!(i > 0.3 + 18.0 * 0.05 && i < 3.0, "{i}");
}

#[test]
fn sim_backend_answers_a_bus_on_a_pty() {
    let robot = RobotDescription::phantomx();
    let backend = SimServoBackend::new(hexapod(&robot)).paced().unwrap();
    let handle = backend.handle();
    let em = Emulator::spawn_pty(EmulatorConfig::default(), backend).expect("pseudo-terminal");
    let path = em.port_path().expect("pty path").to_owned();
    // Generous deadlines: a busy CI machine wakes threads milliseconds late, and a physics
    // slowed below real time by the tests beside this one has to catch up before answering.
    let config = BusConfig {
        timeout_margin: Duration::from_millis(50),
        ..BusConfig::default()
    };
    let mut bus = SerialBus::open(&path, config).expect("open the pty as a serial port");

    let found = bus.scan(0..=20).unwrap();
    let ids: Vec<u8> = found.iter().map(|e| e.id).collect();
    assert_eq!(ids, (1..=18).collect::<Vec<_>>());
    assert!(found.iter().all(|e| e.model_name() == "AX-12A"));

    let coxa = bus.read_telemetry(2).unwrap().telemetry;
    let p = coxa.position.raw();
    assert!(p.abs_diff(512) <= 3, "LF coxa at {p}");
    assert!((coxa.voltage.volts() - robot.servo.supply_voltage).abs() < 0.05);
    // Its femur holds the body up: a load from physics, which a kinematic model has not.
    let femur = bus.read_telemetry(4).unwrap().telemetry;
    assert!(
        femur.load.newton_metres().abs() > 0.05,
        "{}",
        femur.load.newton_metres()
    );
    let snap = handle.snapshot();
    assert!(snap.sim_time_s > 0.0 && snap.state_reads == 2, "{snap:?}");
    assert!(snap.min_up_z > 0.99 && snap.error.is_none(), "{snap:?}");

    // The host turns the coxa: goal first, then torque on, as on a robot.
    let (_, goal) = lf_coxa_goal(&robot);
    bus.write_u16(2, ax12::GOAL_POSITION.address, goal).unwrap();
    bus.write(2, ax12::TORQUE_ENABLE.address, &[1]).unwrap();
    std::thread::sleep(Duration::from_millis(600));
    let p = bus.read_telemetry(2).unwrap().telemetry.position.raw();
    assert!(p.abs_diff(goal) <= 6, "LF coxa at {p}, goal {goal}");
    assert_eq!(handle.snapshot().commands, 2);
    drop(bus);
    em.shutdown();
}
