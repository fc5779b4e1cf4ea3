//! One gait on one seed reads one measurement everywhere: `walk`, a characterisation trial
//! (`characterise`, `optimum`) and an adaptation trial's initial window run through the same
//! trial kernel and controller, so their cycles' characteristics, current, speed and cost of
//! transport are the same bits.

use terrastride_gait::cpg::GaitParams;
use terrastride_lab::adapt::{AdaptSpec, ObjectiveKind};
use terrastride_lab::experiments::measure_gait;
use terrastride_lab::sim::adapt_on_terrain;
use terrastride_lab::trial::NoObserver;
use terrastride_lab::trial::TrajectoryPoint;
use terrastride_lab::walk::WalkReport;
use terrastride_lab::walk::{WalkSpec, walk_on_sim};
use terrastride_sim::terrain::Terrain;

/// Every point's cycle is in the walk, with the same characteristics and energy; returns how
/// many were compared.
fn same_cycles<'a>(points: impl Iterator<Item = &'a TrajectoryPoint>, walk: &WalkReport) -> usize {
    let mut compared = 0;
    for point in points {
        let c = walk
            .cycles
            .iter()
            .find(|c| c.characteristics.cycle == point.cycle)
            .unwrap_or_else(|| panic!("the walk has no cycle {}", point.cycle));
        let e = c.energy.unwrap();
        assert_eq!(
            e.cost_of_transport, point.cost_of_transport,
            "cycle {}",
            point.cycle
        );
        assert_eq!(
            Some(e.mean_current_a),
            point.current_a,
            "cycle {}",
            point.cycle
        );
        assert_eq!(
            c.characteristics.robot.map(|_, e| e.map(|e| e.value)),
            point.characteristics,
            "cycle {}",
            point.cycle
        );
        compared += 1;
    }
    compared
}

fn gait(lh_mm: f64, sl_mm: f64) -> GaitParams {
    GaitParams {
        leg_height_m: lh_mm * 1e-3,
        stride_m: sl_mm * 1e-3,
        frequency_hz: 1.0,
    }
}

#[test]
fn walk_and_a_characterisation_trial_read_the_same_cost_of_transport() {
    let terrain = Terrain::builtin("concrete").unwrap();
    let p = gait(30.0, 120.0);
    // A characterisation trial measures cycles 2–7; a walk of 8.2 s has closed them all.
    let trial = measure_gait(&terrain, 7, p, 6).unwrap();
    let spec = WalkSpec::new(terrain, p, 8.2, 7);
    let walk = walk_on_sim(&spec, &mut NoObserver, |_| {}).unwrap();
    let window = walk.window.expect("a window from cycle 2");
    assert_eq!(window.cycles, trial.window.cycles);
    assert_eq!(
        window.cost_of_transport.to_bits(),
        trial.window.cost_of_transport.to_bits(),
        "walk {} vs characterise {}",
        window.cost_of_transport,
        trial.window.cost_of_transport
    );
    assert_eq!(window.current_a.to_bits(), trial.window.current_a.to_bits());
    assert_eq!(window.speed_mps.to_bits(), trial.window.speed_mps.to_bits());
    assert_eq!(walk.cost_of_transport, Some(window.cost_of_transport));
    // Cycle by cycle: the same characteristics and energy.
    assert_eq!(same_cycles(trial.cycles.iter(), &walk), 6);
}

#[test]
fn an_adaptation_trial_walks_its_initial_window_as_a_walk_does() {
    let mut spec = AdaptSpec::new(ObjectiveKind::Cot);
    spec.initial_cycles = 3;
    spec.adapted_cycles = 2;
    spec.min_adapt_cycles = 1;
    spec.max_adapt_cycles = 2;
    let trial = adapt_on_terrain("grass", 4, &spec, |_| {}).unwrap();
    let walk_spec = WalkSpec::new(Terrain::builtin("grass").unwrap(), spec.initial, 4.2, 4);
    let walk = walk_on_sim(&walk_spec, &mut NoObserver, |_| {}).unwrap();
    let initial = trial
        .trajectory
        .iter()
        .filter(|p| (1..=3).contains(&p.cycle));
    assert_eq!(same_cycles(initial, &walk), 3);
}
