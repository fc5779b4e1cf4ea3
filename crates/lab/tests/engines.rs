//! Sim-to-sim agreement: the four built-in terrains walked and adapted on rapier and on
//! MuJoCo. Both engines share the robot, the servos, the electrical model and the
//! foot–terrain law, so what the report finds must hold on both: distance and current within
//! 10 %, the same ordering of terrains by resistance, and adapted gaits within 10 % of the
//! bounds' range.
#![cfg(feature = "mujoco")]

use terrastride_core::characteristics::Characteristic;
use terrastride_lab::engines::{ADAPTED_LIMIT_PCT, AgreementSpec, WALK_LIMIT_PCT, agreement};

#[test]
fn both_engines_agree_on_every_built_in_terrain_and_on_the_adapted_gait() {
    let spec = AgreementSpec {
        duration_s: 8.0,
        ..AgreementSpec::default()
    };
    let r = agreement(&spec, &|_, _| {}).unwrap();
    assert_eq!(r.terrains.len(), 4);
    let quantities: Vec<&str> = r.criteria.iter().map(|c| c.quantity.as_str()).collect();
    assert_eq!(
        quantities,
        [
            "distance",
            "mean bus current",
            "adapted leg height",
            "adapted stride"
        ]
    );
    for c in &r.criteria {
        let limit = if c.quantity.starts_with("adapted") {
            ADAPTED_LIMIT_PCT
        } else {
            WALK_LIMIT_PCT
        };
        assert_eq!(c.limit_pct, limit);
        assert!(c.met, "{c:?}");
    }
    // Each criterion against the per-terrain figures, by hand.
    for t in &r.terrains {
        let d = 100.0 * (t.mujoco.distance_m - t.rapier.distance_m) / t.rapier.distance_m;
        assert!(d.abs() <= r.criteria[0].worst_pct.unwrap() + 1e-12, "{d}");
        let (a, b) = (t.rapier.adapted.unwrap(), t.mujoco.adapted.unwrap());
        assert!(a.converged && b.converged, "{}", t.terrain);
        assert!(100.0 * (a.leg_height_mm - b.leg_height_mm).abs() / 30.0 <= 10.0);
        // Cycle by cycle, the resistance and the slippage of the same cycle agree too.
        for c in [Characteristic::Resistance, Characteristic::Slippage] {
            let d = t.per_cycle_median_pct(c).unwrap();
            assert!(d < 10.0, "{} {c:?}: {d} %", t.terrain);
        }
        assert_eq!(t.rapier.engine.name(), "rapier");
        assert_eq!(t.mujoco.engine.name(), "mujoco");
    }
    assert!(r.same_resistance_order(), "{:?}", r.resistance_order);
    assert_eq!(
        r.resistance_order[0],
        ["concrete", "carpet", "grass", "mulch"]
    );
    for f in &r.findings {
        assert!(f.rapier && f.mujoco, "{f:?}");
    }
    assert_eq!(r.findings.len(), 3);
    // The reproduce report's section says the same.
    let md = terrastride_lab::report::to_markdown(&terrastride_lab::report::engines_blocks(&r));
    assert!(md.contains("| carpet | mujoco |"), "{md}");
    assert_eq!(md.matches("— met.").count(), 4, "{md}");
    assert_eq!(md.matches("holds on both").count(), 3, "{md}");
    assert!(md.contains("(the same order)"), "{md}");
}
