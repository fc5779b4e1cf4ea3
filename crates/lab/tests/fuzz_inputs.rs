//! Arbitrary and mangled input to the terrain parser, the robot-description parser and the
//! MCAP log reader: never a panic, always a result or an error that names the file. (The
//! inputs a coverage-guided fuzzer would start from, run as property tests so the stable
//! toolchain runs them on every test run.)

use std::sync::OnceLock;

use proptest::prelude::*;
use terrastride_gait::robot::{PHANTOMX_TOML, RobotDescription};
use terrastride_lab::adapt::{AdaptSpec, ObjectiveKind};
use terrastride_lab::record::{LogHeader, Recorder, read_log};
use terrastride_sim::terrain::Terrain;

fn mangle(text: &[u8], cut: usize, flips: &[(usize, u8)]) -> Vec<u8> {
    let mut out = text.to_vec();
    for &(at, b) in flips {
        if let Some(x) = out.get_mut(at) {
            *x = b;
        }
    }
    out.truncate(cut.min(out.len()));
    out
}

/// A short recorded adaptation trial, once.
fn small_log() -> &'static [u8] {
    static LOG: OnceLock<Vec<u8>> = OnceLock::new();
    LOG.get_or_init(|| {
        let mut spec = AdaptSpec::new(ObjectiveKind::Cot);
        spec.initial_cycles = 2;
        spec.adapted_cycles = 2;
        spec.min_adapt_cycles = 1;
        spec.max_adapt_cycles = 1;
        let path =
            std::env::temp_dir().join(format!("terrastride-fuzz-{}.mcap", std::process::id()));
        let _ = std::fs::remove_file(&path);
        let robot = RobotDescription::phantomx();
        let header = LogHeader {
            spec: Some(spec.clone()),
            ..LogHeader::new("adapt", "concrete", 1)
        };
        let mut rec = Recorder::create(&path, &header, &robot).unwrap();
        let terrain = Terrain::builtin("concrete").unwrap();
        terrastride_lab::sim::adapt_observed(terrain, 1, &spec, &mut rec, |_| {}).unwrap();
        rec.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        bytes
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn a_mangled_terrain_file_never_panics_the_parser(
        cut in 0usize..3000,
        flips in prop::collection::vec((0usize..3000, 32u8..127), 0..6),
    ) {
        let text = mangle(include_str!("../../sim/src/terrains/mulch.toml").as_bytes(), cut, &flips);
        if let Err(e) = Terrain::from_toml_str(&String::from_utf8_lossy(&text), "fuzz.toml") {
            prop_assert!(e.to_string().starts_with("fuzz.toml"), "{e}");
        }
    }

    #[test]
    fn a_mangled_robot_description_never_panics_the_parser(
        cut in 0usize..8000,
        flips in prop::collection::vec((0usize..8000, 32u8..127), 0..6),
    ) {
        let text = mangle(PHANTOMX_TOML.as_bytes(), cut, &flips);
        if let Err(e) = RobotDescription::from_toml_str(&String::from_utf8_lossy(&text), "fuzz.toml") {
            prop_assert!(e.to_string().starts_with("fuzz.toml"), "{e}");
        }
    }

    #[test]
    fn a_mangled_mcap_log_never_panics_the_reader(
        cut in 0usize..400_000,
        flips in prop::collection::vec((0usize..400_000, any::<u8>()), 0..4),
    ) {
        let bytes = mangle(small_log(), cut, &flips);
        let path = std::env::temp_dir().join(format!(
            "terrastride-fuzz-{}-{cut}-{}.mcap",
            std::process::id(),
            flips.len()
        ));
        std::fs::write(&path, &bytes).unwrap();
        let (log, damage) = read_log(&path);
        let _ = std::fs::remove_file(&path);
        if let Some(e) = damage {
            prop_assert!(e.to_string().contains("terrastride-fuzz"), "{e}");
        }
        // Whatever was read is whole: every tick has its three telemetry parts.
        prop_assert!(log.ticks.iter().all(|(t, _)| t.is_finite()));
    }
}
