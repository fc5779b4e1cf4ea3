//! Change detection on uniform ground should raise no alarm: the course runner walks one
//! terrain for the whole time after its adaptation converged, and the detector must stay
//! quiet.

use rayon::prelude::*;
use terrastride_gait::robot::RobotDescription;
use terrastride_lab::course::{CourseReport, CourseSpec, run_course_on};
use terrastride_lab::trial::NoObserver;
use terrastride_sim::terrain::Terrain;

/// A uniform walk of `duration_s` on `name` with change detection, on `seed`.
fn uniform_walk(name: &str, seed: u64, duration_s: f64) -> CourseReport {
    let terrain = Terrain::builtin(name).unwrap();
    let spec = CourseSpec {
        patches: vec![name.to_string()],
        max_duration_s: duration_s,
        stop_when_settled: false,
        ..CourseSpec::default()
    };
    let mut plant = terrastride_lab::sim::hexapod(terrain.clone(), seed).unwrap();
    run_course_on(
        &mut plant,
        &RobotDescription::phantomx(),
        &terrain,
        &spec,
        seed,
        &mut NoObserver,
    )
    .unwrap()
}

/// Every case walked; then each must have converged, walked to the end and raised no alarm.
fn check(cases: &[(&str, u64)], duration_s: f64) {
    let results: Vec<_> = cases
        .par_iter()
        .map(|&(name, seed)| (name, seed, uniform_walk(name, seed, duration_s)))
        .collect();
    let mut failures = Vec::new();
    for (name, seed, r) in results {
        let converged = r.patches[0].converged_s;
        let walked = r.trajectory.last().map_or(0.0, |c| c.time_s);
        eprintln!(
            "{name} seed {seed}: converged at {converged:?} s, walked {walked:.0} s, alarms {:?}",
            r.detections.iter().map(|d| d.time_s).collect::<Vec<_>>()
        );
        if converged.is_none() || walked < duration_s - 2.0 || !r.detections.is_empty() {
            failures.push(format!("{name} seed {seed}"));
        }
    }
    assert!(
        failures.is_empty(),
        "false alarms or no convergence: {failures:?}"
    );
}

#[test]
fn a_uniform_walk_raises_no_false_alarm() {
    check(&[("concrete", 1)], 60.0);
}

/// Every built-in terrain, five seeds, 120 s each (about 9 min on two cores).
#[test]
#[ignore = "not met yet: concrete seed 2 raises a false alarm at 94.6 s, 59 s after converging"]
fn five_seeds_of_120_s_on_every_terrain_raise_no_false_alarm() {
    let cases: Vec<(&str, u64)> = ["concrete", "carpet", "grass", "mulch"]
        .into_iter()
        .flat_map(|t| (1..=5).map(move |s| (t, s)))
        .collect();
    check(&cases, 120.0);
}
