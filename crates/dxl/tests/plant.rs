//! The real robot's `Plant` against the emulator, over an in-memory bus.

use terrastride_dxl::ax12;
use terrastride_dxl::bus::{Bus, BusConfig, memory_pair};
use terrastride_dxl::emulator::{Emulator, EmulatorConfig, KinematicBackend, ServoFaults};
use terrastride_dxl::plant::{DxlPlant, DxlPlantConfig};
use terrastride_gait::plant::{JointGoals, Plant, Telemetry};
use terrastride_gait::robot::RobotDescription;

fn goal_register(em: &Emulator, id: u8) -> u16 {
    let t = em.table(id).unwrap();
    u16::from_le_bytes([t[30], t[31]])
}

#[test]
fn plant_writes_goals_in_each_servos_sense_and_stamps_samples_on_arrival() {
    let mut robot = RobotDescription::phantomx();
    // LF counts with our joint angles, RF against them, neither with an offset.
    robot.legs[0].servo_directions = [1, 1, 1];
    robot.legs[3].servo_directions = [-1, -1, -1];
    robot.legs[0].servo_offsets_deg = [0.0; 3];
    robot.legs[3].servo_offsets_deg = [0.0; 3];
    let map = robot.servo_map();
    let (lf_femur, rf_femur) = (
        map.of_joint(0, 1).unwrap().id,
        map.of_joint(3, 1).unwrap().id,
    );
    let (host, servos) = memory_pair();
    let em = Emulator::spawn(servos, EmulatorConfig::default(), KinematicBackend::new()).unwrap();
    let mut plant = DxlPlant::new(
        Bus::new(host, BusConfig::default()),
        map.clone(),
        DxlPlantConfig::default(),
    );
    // Nothing sent yet: torque stays off while the plant only listens.
    let mut t = Telemetry::default();
    plant.receive(0.05, &mut t).unwrap();
    assert_eq!(
        plant.time_s(),
        0.05,
        "the plant clock is the tick asked for"
    );
    assert!(!t.servo.is_empty());
    assert!((1..=18).all(|id| em.table(id).unwrap()[24] == 0));

    let pose: Vec<[f64; 3]> = (0..6).map(|l| [0.1 * l as f64 - 0.2, 0.3, -0.4]).collect();
    plant
        .send_goals(&JointGoals {
            time_s: 0.05,
            positions_rad: pose.clone(),
        })
        .unwrap();
    t.clear();
    plant.receive(0.6, &mut t).unwrap();
    for c in map.channels() {
        let want = map.angle_to_units(c, pose[c.leg][c.joint]);
        assert_eq!(goal_register(&em, c.id), want, "servo {}", c.id);
        assert_eq!(
            em.table(c.id).unwrap()[24],
            1,
            "torque on after the first goals"
        );
    }
    // RF femur at +0.3 rad counts down from the centre; LF femur counts up.
    assert!(goal_register(&em, rf_femur) < 512 && goal_register(&em, lf_femur) > 512);
    // Every sample is stamped inside the tick, in arrival order, and after half a second
    // reports the joint at its goal in the joint's own sense.
    assert!(t.servo.windows(2).all(|w| w[0].time_s <= w[1].time_s));
    assert!(t.servo.iter().all(|s| s.time_s > 0.05 && s.time_s <= 0.62));
    for c in map.channels() {
        let last = t
            .servo
            .iter()
            .rev()
            .find(|s| usize::from(s.leg) == c.leg && s.joint.index() == c.joint)
            .expect("a sample from every servo");
        let q = pose[c.leg][c.joint];
        assert!(
            (last.position_rad - q).abs() < 2.0 * ax12::POSITION_UNIT_RAD,
            "servo {}",
            c.id
        );
    }
    let h = plant.health();
    assert!(h.lock().unwrap().stop_reason.is_none());
    plant.torque_off().unwrap();
    plant.receive(0.65, &mut t).unwrap();
    assert!((1..=18).all(|id| em.table(id).unwrap()[24] == 0));
}

#[test]
fn plant_asks_for_a_stop_on_a_long_silence_but_not_on_a_short_one() {
    let map = RobotDescription::phantomx().servo_map();
    let (host, servos) = memory_pair();
    let em = Emulator::spawn(servos, EmulatorConfig::default(), KinematicBackend::new()).unwrap();
    let config = DxlPlantConfig {
        max_silence: std::time::Duration::from_millis(400),
        ..DxlPlantConfig::default()
    };
    let mut plant = DxlPlant::new(Bus::new(host, BusConfig::default()), map, config);
    let health = plant.health();
    let mut t = Telemetry::default();
    em.set_faults(
        7,
        ServoFaults::silent_for(std::time::Duration::from_millis(200)),
    );
    plant.receive(0.5, &mut t).unwrap();
    {
        let h = health.lock().unwrap();
        assert!(h.stop_reason.is_none(), "{:?}", h.stop_reason);
        let c = h.channels.iter().find(|c| c.id == 7).unwrap();
        assert!(c.timeouts >= 1 && c.longest_silence_s > 0.15, "{c:?}");
    }
    em.set_faults(7, ServoFaults::silent());
    plant.receive(1.2, &mut t).unwrap();
    let h = health.lock().unwrap();
    let (_, why) = h
        .stop_reason
        .as_ref()
        .expect("a stop after 0.4 s of silence");
    assert!(why.contains("servo 7") && why.contains("silent"), "{why}");
}

/// A silent servo is asked less and less often (a pause that doubles to 250 ms), because every
/// READ of it waits out a whole reply window, longer than the rest of a 10 ms tick: asked every
/// round it would cost the loop a late tick each time. The others keep their share of READs.
#[test]
fn plant_backs_off_a_silent_servo_and_keeps_reading_the_others() {
    let map = RobotDescription::phantomx().servo_map();
    let (host, servos) = memory_pair();
    let em = Emulator::spawn(servos, EmulatorConfig::default(), KinematicBackend::new()).unwrap();
    let config = DxlPlantConfig {
        max_silence: std::time::Duration::from_secs(60),
        ..DxlPlantConfig::default()
    };
    let mut plant = DxlPlant::new(Bus::new(host, BusConfig::default()), map, config);
    let health = plant.health();
    let mut t = Telemetry::default();
    plant.receive(0.2, &mut t).unwrap();
    // The back-off is for a walking robot: the first goals switch it on.
    plant
        .send_goals(&JointGoals {
            time_s: 0.2,
            positions_rad: vec![[0.0; 3]; 6],
        })
        .unwrap();
    em.set_faults(9, ServoFaults::silent());
    // Two seconds of 10 ms ticks.
    for k in 1..=200 {
        t.clear();
        plant.receive(0.2 + 0.01 * f64::from(k), &mut t).unwrap();
    }
    let h = health.lock().unwrap();
    let silent = h.channels.iter().find(|c| c.id == 9).unwrap();
    // Asked at 0, 20, 60, 140, 300 ms and then every 250 ms: about a dozen times in 2 s; every
    // round (well over a hundred times) without the pause.
    assert!(
        (1..=20).contains(&silent.timeouts),
        "{} timeouts in 2 s",
        silent.timeouts
    );
    for c in h.channels.iter().filter(|c| c.id != 9) {
        assert!(c.samples >= 20, "servo {} read {} times", c.id, c.samples);
    }
}

/// An adapter whose every reply comes 16 ms late (an FTDI latency timer left at its default,
/// with the reply window widened to match): each READ takes longer than a 10 ms tick, yet
/// every servo keeps being read (one READ a tick) and a servo that then falls silent is
/// still caught by the silence stop.
#[test]
fn plant_keeps_polling_when_every_read_outlasts_the_tick() {
    let map = RobotDescription::phantomx().servo_map();
    let (host, servos) = memory_pair();
    let em = Emulator::spawn(servos, EmulatorConfig::default(), KinematicBackend::new()).unwrap();
    em.set_all_faults(ServoFaults::late(std::time::Duration::from_millis(16)));
    let bus = BusConfig {
        timeout_margin: std::time::Duration::from_millis(30),
        ..BusConfig::default()
    };
    let config = DxlPlantConfig {
        max_silence: std::time::Duration::from_millis(1500),
        ..DxlPlantConfig::default()
    };
    let mut plant = DxlPlant::new(Bus::new(host, bus), map, config);
    let health = plant.health();
    let mut t = Telemetry::default();
    plant.receive(0.5, &mut t).unwrap();
    plant
        .send_goals(&JointGoals {
            time_s: 0.5,
            positions_rad: vec![[0.0; 3]; 6],
        })
        .unwrap();
    // A second of 10 ms ticks: at most one 16 ms READ each, about three per servo.
    for k in 1..=100 {
        t.clear();
        plant.receive(0.5 + 0.01 * f64::from(k), &mut t).unwrap();
    }
    {
        let h = health.lock().unwrap();
        assert!(h.stop_reason.is_none(), "{:?}", h.stop_reason);
        for c in &h.channels {
            assert!(c.samples >= 2, "servo {} read {} times", c.id, c.samples);
        }
    }
    em.set_faults(11, ServoFaults::silent());
    for k in 101..=400 {
        t.clear();
        plant.receive(0.5 + 0.01 * f64::from(k), &mut t).unwrap();
    }
    let h = health.lock().unwrap();
    let (_, why) = h
        .stop_reason
        .as_ref()
        .expect("a stop after 1.5 s of silence");
    assert!(why.contains("servo 11") && why.contains("silent"), "{why}");
}
