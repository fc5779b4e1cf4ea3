//! The experiments never report a gait from a walk that was not one: a gait whose robot
//! tipped over is left out of the optimum and listed with why, and alone is an error that
//! names it.

use terrastride_gait::cpg::GaitParams;
use terrastride_lab::LabError;
use terrastride_lab::experiments::{measure_gait, optimum_on_terrain};
use terrastride_sim::terrain::Terrain;

/// Concrete riddled with holes 15 cm deep, 30 a square metre: some gaits step into one and
/// tip the robot over.
fn holes() -> Terrain {
    let text = format!(
        "{}\n[relief]\namplitude = 0.0\nhole_density = 30.0\nhole_radius = 0.04\nhole_depth = 0.15\n",
        include_str!("../../sim/src/terrains/concrete.toml")
    );
    Terrain::from_toml_str(&text, "holes.toml").unwrap()
}

#[test]
fn the_optimum_leaves_out_and_lists_the_gaits_whose_robot_tipped_over() {
    let r = optimum_on_terrain(&holes(), 0, 3, 1.0, &|_, _| {}).unwrap();
    assert!(
        !r.failed.is_empty(),
        "some gait steps into a hole and tips over"
    );
    for f in &r.failed {
        assert!(
            f.reason.contains("tipped over")
                || f.reason.contains("feet left the ground")
                || f.reason.contains("through the ground"),
            "{}",
            f.reason
        );
        // Not among the points, and not the best.
        assert!(
            !r.points
                .iter()
                .any(|p| p.leg_height_mm == f.leg_height_mm && p.stride_mm == f.stride_mm)
        );
        assert!(!(r.best.leg_height_mm == f.leg_height_mm && r.best.stride_mm == f.stride_mm));
    }
    assert!(r.best.cost_of_transport.is_finite());
    // In JSON, with the reason.
    let j = serde_json::to_value(&r).unwrap();
    assert_eq!(j["failed"].as_array().unwrap().len(), r.failed.len());
    // Walked alone, the same gait is an error that names it.
    let f = &r.failed[0];
    let p = GaitParams {
        leg_height_m: f.leg_height_mm * 1e-3,
        stride_m: f.stride_mm * 1e-3,
        frequency_hz: 1.0,
    };
    let e = measure_gait(&holes(), 0, p, 3).unwrap_err();
    assert!(
        matches!(&e, LabError::GaitWalk { leg_height_mm, stride_mm, .. }
            if *leg_height_mm == f.leg_height_mm && *stride_mm == f.stride_mm),
        "{e}"
    );
    assert_eq!(terrastride_gait::error::chain(&e), f.reason);
}
