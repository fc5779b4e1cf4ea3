//! Arbitrary and mangled input to the log reader and the robot-map parser: never a panic,
//! always a result or an error that names the place. (The same inputs a coverage-guided
//! fuzzer would start from, run as property tests so the stable toolchain runs them on every
//! test run.)

use proptest::prelude::*;
use terrastride_logs::map::RobotMap;
use terrastride_logs::replay::replay_csv;

/// A small valid long-format log of the built-in PhantomX map: 4 s of a 1 Hz coxa wave.
fn valid_log() -> String {
    let mut s = String::from("# a comment\ntime_s,joint,kind,value\n");
    for i in 0..400 {
        let t = f64::from(i) * 0.01;
        let goal = -0.3 * (std::f64::consts::TAU * t).cos();
        s += &format!(
            "{t:.3},LF_coxa,goal,{goal:.5}\n{t:.3},LF_coxa,load,{:.4}\n",
            0.1 + goal
        );
        s += &format!("{t:.3},LF_femur,load,0.2\n");
    }
    s
}

fn replay_bytes(bytes: &[u8], map: &RobotMap) -> Result<(), String> {
    replay_csv(bytes, "fuzz.csv", map, |_| {})
        .map(|_| ())
        .map_err(|e| e.to_string())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn random_bytes_never_panic_the_csv_reader(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        let map = RobotMap::phantomx();
        if let Err(e) = replay_bytes(&bytes, &map) {
            prop_assert!(e.starts_with("fuzz.csv"), "{e}");
        }
    }

    #[test]
    fn a_mangled_valid_log_never_panics_the_csv_reader(
        cut in 0usize..20_000,
        flips in prop::collection::vec((0usize..20_000, any::<u8>()), 0..8),
    ) {
        let map = RobotMap::phantomx();
        let mut bytes = valid_log().into_bytes();
        for (at, b) in flips {
            if let Some(x) = bytes.get_mut(at) {
                *x = b;
            }
        }
        bytes.truncate(cut.min(bytes.len()));
        if let Err(e) = replay_bytes(&bytes, &map) {
            prop_assert!(e.starts_with("fuzz.csv"), "{e}");
        }
    }

    #[test]
    fn random_text_never_panics_the_map_parser(text in "[ -~\n]{0,400}") {
        if let Err(e) = RobotMap::from_toml_str(&text, "fuzz.toml") {
            prop_assert!(e.to_string().starts_with("fuzz.toml"), "{e}");
        }
    }

    #[test]
    fn a_mangled_built_in_map_never_panics_the_parser(
        cut in 0usize..8000,
        flips in prop::collection::vec((0usize..8000, 32u8..127), 0..6),
    ) {
        let mut text = include_str!("../maps/phantomx.toml").as_bytes().to_vec();
        for (at, b) in flips {
            if let Some(x) = text.get_mut(at) {
                *x = b;
            }
        }
        text.truncate(cut.min(text.len()));
        let text = String::from_utf8_lossy(&text);
        if let Err(e) = RobotMap::from_toml_str(&text, "fuzz.toml") {
            prop_assert!(e.to_string().starts_with("fuzz.toml"), "{e}");
        }
    }
}

#[test]
fn a_line_longer_than_the_cap_is_an_error_not_a_buffer() {
    let map = RobotMap::phantomx();
    let mut bytes = b"time_s,joint,kind,value\n0.0,LF_coxa,load,".to_vec();
    bytes.resize(
        bytes.len() + terrastride_logs::reader::MAX_LINE_BYTES + 10,
        b'7',
    );
    let e = replay_csv(bytes.as_slice(), "long.csv", &map, |_| {}).unwrap_err();
    let report = terrastride_gait::error::chain(&e);
    assert!(report.contains("longer than 1048576 bytes"), "{report}");
    assert!(report.starts_with("long.csv:2"), "{report}");

    // A file whose lines end in a lone CR is read line by line, not refused as one line.
    let mut cr = b"time_s,joint,kind,value\r".to_vec();
    for k in 0..60_000 {
        cr.extend_from_slice(format!("{}.0,LF_coxa,load,0.1\r", k).as_bytes());
    }
    assert!(cr.len() > terrastride_logs::reader::MAX_LINE_BYTES);
    if let Err(e) = replay_csv(cr.as_slice(), "cr.csv", &map, |_| {}) {
        panic!("{}", terrastride_gait::error::chain(&e));
    }
}
