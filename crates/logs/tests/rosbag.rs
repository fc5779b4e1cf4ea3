//! ROS 2 bags written by an independent writer (the `rosbags` Python package, see
//! `scripts/rosbag_fixtures.py`): a bag replays to the same cycles as the CSV of the same
//! samples, bit for bit; damage at any byte is an error naming the file; the CDR decoder never
//! panics on arbitrary bytes.

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use terrastride_logs::map::{QUADRUPED_MAP_TOML, RobotMap};
use terrastride_logs::replay::{ReplayCycle, ReplayError, replay_bag, replay_csv};
use terrastride_logs::rosbag::{
    BagError, BagTopics, decode_joint_state, decode_odometry, decode_wrench,
};
use terrastride_logs::synth::with_body_speed_toml;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

/// The built-in quadruped map, its time column in integer nanoseconds as the CSV fixture has.
fn map() -> RobotMap {
    let text = QUADRUPED_MAP_TOML
        .replacen("column = \"time_s\"", "column = \"time_ns\"", 1)
        .replacen("unit = \"s\"", "unit = \"ns\"", 1);
    RobotMap::from_toml_str(&text, "quadruped-ns.toml").unwrap()
}

fn bag_cycles(path: &Path, topic: Option<&str>) -> Result<Vec<ReplayCycle>, ReplayError> {
    let mut cycles = Vec::new();
    let topics = BagTopics {
        joint_states: topic,
        ..BagTopics::default()
    };
    replay_bag(path, &map(), topics, |c| cycles.push(c))?;
    Ok(cycles)
}

#[test]
fn a_bag_replays_to_the_same_cycles_as_the_csv_of_the_same_samples() {
    let map = map();
    let csv = std::fs::File::open(fixtures().join("trot_bag.csv")).unwrap();
    let mut from_csv = Vec::new();
    let (csv_summary, _) = replay_csv(csv, "trot_bag.csv", &map, |c| from_csv.push(c)).unwrap();
    let mut from_bag = Vec::new();
    // The directory (metadata.yaml + .mcap) and the .mcap file itself both open.
    let (bag_summary, _) = replay_bag(
        &fixtures().join("trot_bag"),
        &map,
        BagTopics::default(),
        |c| from_bag.push(c),
    )
    .unwrap();
    assert!(from_csv.len() >= 20, "{} cycles", from_csv.len());
    assert_eq!(from_bag, from_csv);
    assert_eq!(bag_summary.cycles, csv_summary.cycles);
    assert_eq!(bag_summary.run, csv_summary.run);
    assert_eq!(
        bag_summary.reader.rows, 1200,
        "one row per JointState message"
    );
    // The 0.5 s trot and its loads (hip 0.4 N·m in swing, 1.2 N·m in support).
    assert!((bag_summary.periods.median_s.unwrap() - 0.5).abs() < 0.01);
    let r = bag_summary.run.robot.resistance.unwrap();
    assert!((r.mean - 0.4).abs() < 0.05, "{r:?}");
    let file = bag_cycles(
        &fixtures().join("trot_bag/trot_bag.mcap"),
        Some("/joint_states"),
    )
    .unwrap();
    assert_eq!(file, from_csv);
    // The same samples in zstd-compressed chunks (rosbag2's default for MCAP), and split over
    // two files as a recording with a maximum duration is: the same cycles.
    for bag in ["trot_bag_zstd", "trot_bag_split"] {
        let cycles = bag_cycles(&fixtures().join(bag), None).unwrap();
        assert_eq!(cycles, from_csv, "{bag}");
    }
    // One file of the split bag alone holds about half of them.
    let half = bag_cycles(
        &fixtures().join("trot_bag_split/trot_bag_split_0.mcap"),
        None,
    )
    .unwrap();
    assert!(
        half.len() < from_csv.len() * 2 / 3,
        "{} of {}",
        half.len(),
        from_csv.len()
    );
}

/// [`map`] with the body's speed in a `body_speed` column (or from the bag's odometry) and
/// each foot's force in a `<leg>_contact` column (or from the bag's `/<leg>_foot/wrench`).
fn map_with_sensors() -> RobotMap {
    let mut text = with_body_speed_toml(QUADRUPED_MAP_TOML)
        .replacen("column = \"time_s\"", "column = \"time_ns\"", 1)
        .replacen("unit = \"s\"", "unit = \"ns\"", 1);
    for leg in ["FL", "FR", "RL", "RR"] {
        text += &format!(
            "\n[[joints]]\nname = \"{leg}_foot\"\nleg = \"{leg}\"\nrole = \"ignore\"\ncontact = {{ column = \"{leg}_contact\", unit = \"N\", topic = \"/{leg}_foot/wrench\" }}\n"
        );
    }
    RobotMap::from_toml_str(&text, "quadruped-sensors-ns.toml").unwrap()
}

/// [`map_with_sensors`] without the feet: the body's speed only.
fn map_with_speed() -> RobotMap {
    let text = with_body_speed_toml(QUADRUPED_MAP_TOML)
        .replacen("column = \"time_s\"", "column = \"time_ns\"", 1)
        .replacen("unit = \"s\"", "unit = \"ns\"", 1);
    RobotMap::from_toml_str(&text, "quadruped-speed-ns.toml").unwrap()
}

/// Every leg's stance found from its foot's contact signal, on the ground the second half of
/// its cycle as the fixtures' writer put it (lift-off 0°, touchdown 180°, within 10°).
fn assert_feet_on_the_ground_the_second_half(
    stance: &[Option<terrastride_logs::replay::StanceEstimate>],
) {
    for est in stance {
        let est = est.as_ref().expect("every leg's stance from its foot");
        assert_eq!(
            est.signal,
            terrastride_logs::map::Signal::Contact,
            "{est:?}"
        );
        let off = |a: f64, b: f64| ((a - b + 180.0).rem_euclid(360.0) - 180.0).abs();
        assert!(
            off(est.lift_off_deg, 0.0) < 10.0 && off(est.touchdown_deg, 180.0) < 10.0,
            "{est:?}"
        );
    }
}

#[test]
fn a_bag_with_odometry_and_foot_forces_gives_what_the_csv_of_the_same_samples_gives() {
    let sensors = map_with_sensors();
    let csv = std::fs::File::open(fixtures().join("trot_bag_sensors.csv")).unwrap();
    let mut from_csv = Vec::new();
    let (csv_summary, _) =
        replay_csv(csv, "trot_bag_sensors.csv", &sensors, |c| from_csv.push(c)).unwrap();
    let mut from_bag = Vec::new();
    let (bag_summary, _) = replay_bag(
        &fixtures().join("trot_bag_sensors"),
        &sensors,
        BagTopics::default(),
        |c| from_bag.push(c),
    )
    .unwrap();
    assert_eq!(from_bag, from_csv);
    assert_eq!(bag_summary.run, csv_summary.run);
    assert_eq!(bag_summary.stance, csv_summary.stance);
    // The log's span is over every topic read, each on its own clock, as the CSV's rows.
    assert_eq!(
        bag_summary.reader.first_time_s,
        csv_summary.reader.first_time_s
    );
    assert_eq!(
        bag_summary.reader.last_time_s,
        csv_summary.reader.last_time_s
    );
    // The writer's speed, 0.25 m/s surging twice a 0.5 s cycle: 0.125 m a cycle.
    let walked = from_bag.iter().filter(|c| c.distance_m.is_some()).count();
    assert!(walked >= 18, "{walked} cycles with a distance");
    for (c, d) in from_bag
        .iter()
        .filter_map(|c| Some((c.reference?, c.distance_m?)))
    {
        let truth = 0.25 * c.period_s();
        assert!(
            (d - truth).abs() < 0.01 * truth,
            "cycle {}: {d} m, {truth} m",
            c.index
        );
    }
    assert!(
        bag_summary
            .run
            .walked
            .as_ref()
            .unwrap()
            .per_metre
            .resistance
            .is_some()
    );
    // The feet, from the wrenches.
    assert_feet_on_the_ground_the_second_half(&bag_summary.stance);
    // With the body's speed alone the wrenches are skipped; without a speed in the map the
    // odometry is too, and the cycles are those of the joint states alone.
    let (speed_only, _) = replay_bag(
        &fixtures().join("trot_bag_sensors"),
        &map_with_speed(),
        BagTopics::default(),
        |_| {},
    )
    .unwrap();
    assert_eq!(speed_only.run, bag_summary.run);
    assert!(
        speed_only
            .stance
            .iter()
            .flatten()
            .all(|e| e.signal != terrastride_logs::map::Signal::Contact)
    );
    let (plain, _) = replay_bag(
        &fixtures().join("trot_bag_sensors"),
        &map(),
        BagTopics::default(),
        |_| {},
    )
    .unwrap();
    assert!(plain.run.walked.is_none());
    assert_eq!(plain.cycles, bag_summary.cycles);
}

#[test]
fn a_foot_force_in_the_joint_states_effort_is_the_feet_contact() {
    // `<leg>_foot` entries of the JointState carry each foot's force in `effort`; a foot
    // joint with a contact signal and no topic reads it there.
    let mut text = QUADRUPED_MAP_TOML
        .replacen("column = \"time_s\"", "column = \"time_ns\"", 1)
        .replacen("unit = \"s\"", "unit = \"ns\"", 1);
    for leg in ["FL", "FR", "RL", "RR"] {
        text += &format!(
            "\n[[joints]]\nname = \"{leg}_foot\"\nleg = \"{leg}\"\nrole = \"ignore\"\ncontact = {{ unit = \"N\" }}\n"
        );
    }
    let feet = RobotMap::from_toml_str(&text, "quadruped-feet-ns.toml").unwrap();
    let (summary, _) = replay_bag(
        &fixtures().join("trot_bag_feet"),
        &feet,
        BagTopics::default(),
        |_| {},
    )
    .unwrap();
    // The joints' cycles are those of the bag without the feet.
    let plain = bag_cycles(&fixtures().join("trot_bag"), None).unwrap();
    assert_eq!(
        summary.cycles.len(),
        plain.iter().filter(|c| c.reference.is_some()).count()
    );
    assert_feet_on_the_ground_the_second_half(&summary.stance);
}

#[test]
fn odometry_or_a_foot_topic_the_map_wants_but_the_bag_lacks_is_an_error() {
    // The speed in the map, no odometry in the bag.
    let e = replay_bag(
        &fixtures().join("trot_bag"),
        &map_with_speed(),
        BagTopics::default(),
        |_| {},
    )
    .unwrap_err();
    assert!(
        matches!(e, ReplayError::Bag(BagError::NoOdometry { .. })),
        "{e}"
    );
    assert!(
        e.to_string().contains("body") && e.to_string().contains("/joint_states"),
        "{e}"
    );
    // An odometry topic asked for that is not there.
    let topics = BagTopics {
        odometry: Some("/odom_nope"),
        ..BagTopics::default()
    };
    let e = replay_bag(
        &fixtures().join("trot_bag_sensors"),
        &map_with_speed(),
        topics,
        |_| {},
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("/odom_nope") && e.to_string().contains("/odom"),
        "{e}"
    );
    // An odometry topic asked for with no speed in the map.
    let topics = BagTopics {
        odometry: Some("/odom"),
        ..BagTopics::default()
    };
    let e = replay_bag(&fixtures().join("trot_bag_sensors"), &map(), topics, |_| {}).unwrap_err();
    assert!(
        matches!(e, ReplayError::Bag(BagError::OdometryWithoutSpeed)),
        "{e}"
    );
    // A contact topic the map names that the bag lacks: named, with the topics there are.
    let e = replay_bag(
        &fixtures().join("trot_bag"),
        &map_with_sensors(),
        BagTopics::default(),
        |_| {},
    )
    .unwrap_err();
    assert!(
        matches!(
            e,
            ReplayError::Bag(BagError::NoContactTopic { .. } | BagError::NoOdometry { .. })
        ),
        "{e}"
    );
}

#[test]
fn a_topic_that_is_not_a_joint_state_or_not_there_is_an_error_listing_the_topics() {
    for topic in ["/chatter", "/nope"] {
        let e = bag_cycles(&fixtures().join("trot_bag"), Some(topic)).unwrap_err();
        let msg = e.to_string();
        assert!(
            matches!(e, ReplayError::Bag(BagError::NoJointState { .. })),
            "{msg}"
        );
        assert!(
            msg.contains("/joint_states") && msg.contains("/chatter"),
            "{msg}"
        );
    }
    // A goal reference cannot come from a JointState.
    let text = QUADRUPED_MAP_TOML
        .replace("signal = \"position\"", "signal = \"goal\"")
        .replacen(
            "position = { unit = \"rad\" }",
            "position = { unit = \"rad\" }\ngoal = { unit = \"rad\" }",
            1,
        );
    let goal_map = RobotMap::from_toml_str(&text, "q.toml").unwrap();
    let e = replay_bag(
        &fixtures().join("trot_bag"),
        &goal_map,
        BagTopics::default(),
        |_| {},
    )
    .unwrap_err();
    assert!(
        e.to_string()
            .contains("set [reference] signal = \"position\""),
        "{e}"
    );
}

#[test]
fn a_damaged_or_cut_bag_at_any_byte_is_an_error_that_names_the_file() {
    let bytes = std::fs::read(fixtures().join("trot_bag/trot_bag.mcap")).unwrap();
    let dir = std::env::temp_dir().join(format!("terrastride-rosbag-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("cut.mcap");
    let mut checked = 0;
    // Cut at 40 places spread over the file, and flip one byte at 40 others (this writer
    // leaves chunk CRCs at 0, so a flip inside a message's float can leave a valid bag; the
    // compressed bag's test below catches flips in its chunks).
    for k in 1..=40 {
        let at = bytes.len() * k / 41;
        for damaged in [bytes[..at].to_vec(), {
            let mut b = bytes.clone();
            b[at] ^= 0x5a;
            b
        }] {
            std::fs::write(&path, &damaged).unwrap();
            match bag_cycles(&path, None) {
                Err(e) => {
                    let msg = format!("{e}");
                    assert!(msg.contains("cut.mcap"), "{msg}");
                    checked += 1;
                }
                // A flip inside a message's float leaves a valid bag with another value:
                // that is not damage the format can see. Everything else must be refused.
                Ok(c) => assert!(
                    damaged.len() == bytes.len(),
                    "a cut at {at} read as {} cycles",
                    c.len()
                ),
            }
        }
    }
    assert!(checked >= 40, "{checked} damaged files refused");
}

fn valid_message() -> Vec<u8> {
    // A JointState as ROS 2 serialises it (CDR little-endian): stamp 1.5 s, frame "f",
    // names ["a", "b"], position [1, 2], no velocity, effort [3, 4].
    let mut m = vec![0x00, 0x01, 0x00, 0x00];
    let mut p = |b: &[u8]| m.extend_from_slice(b);
    p(&1i32.to_le_bytes());
    p(&500_000_000u32.to_le_bytes());
    p(&2u32.to_le_bytes());
    p(b"f\0\0\0"); // "f" + NUL, then 2 bytes of padding to the names' length
    p(&2u32.to_le_bytes());
    p(&2u32.to_le_bytes());
    p(b"a\0\0\0");
    p(&2u32.to_le_bytes());
    p(b"b\0\0\0");
    // Offsets from the end of the encapsulation header: position's length at 36, its
    // doubles at 40 (8-aligned, no padding); velocity's length at 56; effort's at 60, its
    // doubles at 64.
    p(&2u32.to_le_bytes());
    p(&1.0f64.to_le_bytes());
    p(&2.0f64.to_le_bytes());
    p(&0u32.to_le_bytes());
    p(&2u32.to_le_bytes());
    p(&3.0f64.to_le_bytes());
    p(&4.0f64.to_le_bytes());
    m
}

#[test]
fn a_hand_serialised_joint_state_decodes_field_by_field() {
    let m = decode_joint_state(&valid_message()).unwrap();
    assert_eq!(m.stamp_ns, 1_500_000_000);
    assert_eq!(
        (m.frame_id.as_str(), m.name.clone()),
        ("f", vec!["a".to_string(), "b".to_string()])
    );
    assert_eq!(
        (m.position, m.velocity, m.effort),
        (vec![1.0, 2.0], vec![], vec![3.0, 4.0])
    );
}

proptest! {
    /// Any prefix, and any single-byte change, of a valid message decodes or is refused;
    /// nothing panics.
    #[test]
    fn the_cdr_decoder_never_panics(cut in 0usize..80, at in 0usize..80, byte in any::<u8>()) {
        let mut m = valid_message();
        let _ = decode_joint_state(&m[..cut.min(m.len())]);
        if at < m.len() {
            m[at] = byte;
        }
        let _ = decode_joint_state(&m);
    }

    /// Arbitrary bytes after a valid encapsulation header never panic either.
    #[test]
    fn arbitrary_bytes_never_panic(body in prop::collection::vec(any::<u8>(), 0..200)) {
        let mut m = vec![0x00, 0x01, 0x00, 0x00];
        m.extend(body);
        let _ = decode_joint_state(&m);
        let _ = decode_odometry(&m);
        let _ = decode_wrench(&m);
    }
}

/// The fixture bag rewritten by the MCAP crate's writer, which sets every chunk's CRC
/// (the `rosbags` writer leaves them at 0): same profile, schemas, channels and messages.
fn with_chunk_crcs(bag: &[u8]) -> Vec<u8> {
    use std::collections::HashMap;
    let mut out = std::io::Cursor::new(Vec::new());
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(None)
        .chunk_size(Some(64 << 10))
        .create(&mut out)
        .unwrap();
    let mut channels: HashMap<u16, u16> = HashMap::new();
    for m in mcap::MessageStream::new(bag).unwrap() {
        let m = m.unwrap();
        let id = *channels.entry(m.channel.id).or_insert_with(|| {
            let s = m.channel.schema.as_ref().unwrap();
            let schema = w.add_schema(&s.name, &s.encoding, &s.data).unwrap();
            w.add_channel(
                schema,
                &m.channel.topic,
                &m.channel.message_encoding,
                &m.channel.metadata,
            )
            .unwrap()
        });
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        w.write_to_known_channel(&header, &m.data).unwrap();
    }
    w.finish().unwrap();
    drop(w);
    out.into_inner()
}

#[test]
fn a_flipped_byte_inside_a_chunk_with_its_crc_is_refused() {
    let original = std::fs::read(fixtures().join("trot_bag/trot_bag.mcap")).unwrap();
    let bytes = with_chunk_crcs(&original);
    let dir = std::env::temp_dir().join(format!("terrastride-rosbag-crc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("flipped.mcap");
    // Unflipped, it is the same bag.
    std::fs::write(&path, &bytes).unwrap();
    let want = bag_cycles(&fixtures().join("trot_bag"), None).unwrap();
    assert_eq!(bag_cycles(&path, None).unwrap(), want);
    // The middle 80 % of the file is chunks and, between them, their message indexes (which
    // a streaming reader does not need and skips). A flip in a chunk is refused; one in an
    // index changes nothing read, so the bag still replays to the same cycles.
    let mut refused = 0;
    for k in 1..=40 {
        let at = bytes.len() / 10 + bytes.len() * 8 / 10 * k / 41;
        let mut b = bytes.clone();
        b[at] ^= 0x5a;
        std::fs::write(&path, &b).unwrap();
        match bag_cycles(&path, None) {
            Err(e) => {
                assert!(e.to_string().contains("flipped.mcap"), "{e}");
                refused += 1;
            }
            Ok(c) => assert_eq!(c, want, "a flip at byte {at} read as other cycles"),
        }
    }
    assert!(refused >= 36, "{refused} of 40 flips refused");
}

#[test]
fn a_hand_serialised_odometry_gives_its_planar_speed() {
    // Little-endian CDR, alignment counted after the 4-byte encapsulation header.
    let mut m = vec![0x00, 0x01, 0x00, 0x00];
    let align = |m: &mut Vec<u8>, n: usize| {
        while (m.len() - 4) % n != 0 {
            m.push(0);
        }
    };
    let string = |m: &mut Vec<u8>, s: &str| {
        while (m.len() - 4) % 4 != 0 {
            m.push(0);
        }
        m.extend((s.len() as u32 + 1).to_le_bytes());
        m.extend(s.as_bytes());
        m.push(0);
    };
    m.extend(12i32.to_le_bytes());
    m.extend(500_000_000u32.to_le_bytes());
    string(&mut m, "odom");
    string(&mut m, "base_link");
    align(&mut m, 8);
    let mut floats = vec![0.0; 3 + 4 + 36];
    floats.extend([0.3, -0.4, 0.05]);
    floats.extend(vec![0.0; 3 + 36]);
    for f in floats {
        m.extend(f64::to_le_bytes(f));
    }
    let o = decode_odometry(&m).unwrap();
    assert_eq!(o.stamp_ns, 12_500_000_000);
    assert_eq!(o.linear_mps, [0.3, -0.4, 0.05]);
    assert!((o.planar_speed_mps() - 0.5).abs() < 1e-15);
    // One byte short: refused, not read past the end.
    assert!(decode_odometry(&m[..m.len() - 1]).is_err());
}
