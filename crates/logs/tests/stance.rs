//! Sections per robot and gait: a trot whose foot lifts off a quarter cycle before the hip's
//! turning point, with a 60 % stance, is found from its contact flags within 10° and, with
//! the sections found, characterised to the generator's truth — where the paper's fixed
//! sections mix swing into support.

use terrastride_core::phase::LegSections;
use terrastride_logs::map::{QUADRUPED_MAP_TOML, RobotMap, Signal};
use terrastride_logs::replay::{ReplayCycle, ReplaySummary, replay_csv};
use terrastride_logs::synth::{SynthConfig, SynthLog, quadruped_map_with_contacts_toml};

/// The quadruped map with a foot-contact "joint" per leg.
fn map_with_contacts(extra: &str) -> RobotMap {
    let text = quadruped_map_with_contacts_toml().replacen(
        "[cleaning]",
        &format!("{extra}\n[cleaning]"),
        1,
    );
    RobotMap::from_toml_str(&text, "quadruped-with-contacts.toml").unwrap()
}

fn trot(seed: u64) -> SynthConfig {
    SynthConfig::fast_trot(seed)
}

fn replay(cfg: SynthConfig, map: &RobotMap) -> (ReplaySummary, Vec<ReplayCycle>) {
    let mut cycles = Vec::new();
    let (summary, _) = replay_csv(SynthLog::new(cfg), "trot.csv", map, |c| cycles.push(c)).unwrap();
    (summary, cycles)
}

fn angle_error_deg(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

#[test]
fn a_trots_lift_off_and_touchdown_are_found_from_contact_flags_within_ten_degrees() {
    let map = map_with_contacts("");
    for seed in 1..=3 {
        let (summary, _) = replay(trot(seed), &map);
        assert_eq!(summary.stance.len(), 4);
        for est in &summary.stance {
            let est = est.as_ref().expect("every leg has a contact signal");
            assert_eq!(est.signal, Signal::Contact);
            // Truth: lift-off at −90° = 270°, stance 60 % → touchdown at 270° + 144° = 54°.
            let lift = angle_error_deg(est.lift_off_deg, 270.0);
            let touch = angle_error_deg(est.touchdown_deg, 54.0);
            assert!(lift < 10.0 && touch < 10.0, "seed {seed}: {est:?}");
            assert!((est.stance_share - 0.6).abs() < 0.03, "{est:?}");
            assert!(est.explained > 0.9, "{est:?}");
        }
    }
}

#[test]
fn with_the_trots_own_sections_the_characteristics_recover_the_truth_and_with_the_papers_they_do_not()
 {
    let seed = 4;
    // The sections the contact flags give.
    let (found, _) = replay(trot(seed), &map_with_contacts(""));
    let s = found.stance[0].as_ref().unwrap();
    let sections = format!(
        "[sections]\nlift_off_deg = {:.1}\ntouchdown_deg = {:.1}\n",
        s.lift_off_deg, s.touchdown_deg
    );
    let own = map_with_contacts(&sections);
    assert!(own.legs.iter().all(|l| l.sections
        == LegSections::new(s.lift_off_deg, s.touchdown_deg).unwrap()
        || (l.sections.lift_off_deg - s.lift_off_deg).abs() < 0.06));
    let robot_means = |map: &RobotMap| {
        let (_, cycles) = replay(trot(seed), map);
        let mut r = (0.0, 0.0, 0usize);
        for c in &cycles {
            let k = &c.characteristics.robot;
            if let (Some(res), Some(slip)) = (k.resistance, k.slippage) {
                r.0 += res.value;
                r.1 += slip.value;
                r.2 += 1;
            }
        }
        assert!(r.2 > 80, "{} cycles with values", r.2);
        (r.0 / r.2 as f64, r.1 / r.2 as f64)
    };
    let (res, slip) = robot_means(&own);
    // Truth: resistance 0.4 N·m (mean |hip load| in swing), slippage 1/1.2 (N·m)⁻¹. Load noise
    // of 0.15 N·m biases a mean of |load| up by a little (folded normal).
    assert!((res - 0.4).abs() < 0.03, "resistance {res}");
    assert!((slip - 1.0 / 1.2).abs() < 0.03, "slippage {slip}");
    // The paper's sections put the last quarter of support into lift and lower, and the
    // start of the swing into support.
    let (res_paper, slip_paper) = robot_means(&map_with_contacts(""));
    assert!(
        res_paper > 0.6,
        "resistance with the paper's sections {res_paper}"
    );
    assert!(
        slip_paper > 1.0,
        "slippage with the paper's sections {slip_paper}"
    );
}

#[test]
fn sections_in_the_map_are_validated_with_the_field_named() {
    let bad = |extra: &str| {
        let text = QUADRUPED_MAP_TOML.replacen("[cleaning]", &format!("{extra}\n[cleaning]"), 1);
        RobotMap::from_toml_str(&text, "q.toml")
            .unwrap_err()
            .to_string()
    };
    let e = bad("[sections]\nlift_off_deg = 10.0\ntouchdown_deg = 11.0");
    assert!(
        e.contains("q.toml: sections") && e.contains("at least 2°"),
        "{e}"
    );
    let e = bad("[sections]\ntouchdown_deg = 100.0\nstance_share = 0.5");
    assert!(e.contains("not both"), "{e}");
    let e = bad("[sections]\nstance_share = 1.5");
    assert!(e.contains("stance share 1.5"), "{e}");
    let text = QUADRUPED_MAP_TOML.replacen(
        "name = \"FR\"\noffset_deg = 180.0",
        "name = \"FR\"\noffset_deg = 180.0\nlift_off_deg = 90.0\ntouchdown_deg = 90.0",
        1,
    );
    let e = RobotMap::from_toml_str(&text, "q.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("legs[1] (FR)"), "{e}");
    // A stance share with a lift-off: touchdown follows.
    let text = QUADRUPED_MAP_TOML.replacen(
        "[cleaning]",
        "[sections]\nlift_off_deg = -90.0\nstance_share = 0.6\n[cleaning]",
        1,
    );
    let m = RobotMap::from_toml_str(&text, "q.toml").unwrap();
    assert!((m.legs[2].sections.swing_deg() - 144.0).abs() < 1e-9);
}

/// The same trot logged at 20 Hz with 30 % of the rows dropped: about 4 samples a cycle.
fn sparse_trot(seed: u64) -> SynthConfig {
    SynthConfig {
        duration_s: 120.0,
        rate_hz: 20.0,
        servo_rate_hz: None,
        jitter_frac: 0.0,
        drop_prob: 0.3,
        ..trot(seed)
    }
}

#[test]
fn a_fast_gait_logged_slowly_still_gives_values_with_wider_intervals() {
    let sections = "[sections]\nlift_off_deg = -90.0\nstance_share = 0.6\n";
    let rate_aware = map_with_contacts(sections);
    assert!(
        rate_aware.rate_aware,
        "rate-aware binning is the logs' default"
    );
    let fixed = map_with_contacts(&format!("{sections}\n[replay]\nrate_aware = false\n"));
    let share_with_resistance = |map: &RobotMap| {
        let (summary, cycles) = replay(sparse_trot(5), map);
        let legs: Vec<_> = cycles
            .iter()
            .filter(|c| c.reference.is_some())
            .flat_map(|c| c.characteristics.legs.clone())
            .collect();
        let with: Vec<_> = legs.iter().filter_map(|l| l.resistance).collect();
        (with.len() as f64 / legs.len() as f64, with, summary)
    };
    let (share_fixed, _, fixed_summary) = share_with_resistance(&fixed);
    let (share, values, summary) = share_with_resistance(&rate_aware);
    // A fixed minimum of 2 per section leaves most leg cycles without resistance (the swing
    // gets ~1.6 samples a cycle); the rate-aware one gives most of them a value.
    assert!(share_fixed < 0.15, "fixed minimum: {share_fixed}");
    assert!(share > 0.5, "rate-aware: {share}");
    // And says how many it could not.
    assert!(
        fixed_summary.binner.too_few_samples.resistance > summary.binner.too_few_samples.resistance
    );
    // Few samples, wide intervals — and honest ones: the truth (0.4 N·m, the folded-normal
    // mean of |0.4 + noise| is within 0.01 of it) lies in most of them.
    let covered = values
        .iter()
        .filter(|e| e.ci95_lo <= 0.41 && e.ci95_hi >= 0.39)
        .count();
    assert!(
        covered as f64 > 0.8 * values.len() as f64,
        "{covered} of {}",
        values.len()
    );
    let mean = values.iter().map(|e| e.value).sum::<f64>() / values.len() as f64;
    assert!((mean - 0.4).abs() < 0.03, "mean resistance {mean}");
    let width = values.iter().map(|e| e.ci95_hi - e.ci95_lo).sum::<f64>() / values.len() as f64;
    let (_, dense) = replay(trot(5), &rate_aware);
    let dense_width = {
        let v: Vec<_> = dense
            .iter()
            .filter_map(|c| c.characteristics.legs[0].resistance)
            .collect();
        v.iter().map(|e| e.ci95_hi - e.ci95_lo).sum::<f64>() / v.len() as f64
    };
    eprintln!(
        "resistance in {:.0} % of leg cycles (fixed minimum: {:.0} %), {covered} of {} intervals \
         cover the truth, mean {mean:.3} N·m, mean interval width {width:.3} N·m (820 rows/s: {dense_width:.3})",
        100.0 * share,
        100.0 * share_fixed,
        values.len()
    );
    assert!(
        width > 1.5 * dense_width,
        "sparse {width} vs dense {dense_width}"
    );
}

#[test]
fn load_shapes_keep_the_sign_and_spread_the_characteristics_lose_for_every_loaded_joint() {
    let sections = "[sections]\nlift_off_deg = -90.0\nstance_share = 0.6\n";
    let map = map_with_contacts(sections);
    let (summary, _) = replay(trot(6), &map);
    let shape = |joint: &str| {
        summary
            .shapes
            .iter()
            .find(|s| s.joint == joint)
            .unwrap_or_else(|| panic!("no shape for {joint}"))
    };
    let close = |v: Option<f64>, want: f64, tol: f64| {
        let v = v.unwrap();
        assert!((v - want).abs() < tol, "{v} vs {want}");
    };
    // Hip (coxa role): +0.4 N·m in the swing, −1.2 N·m (pushing back) in support; noise
    // 0.15 N·m, so RMS = √(mean² + 0.15²). Section edges blur a few samples.
    let hip = shape("FL_hip");
    close(hip.sections[0].signed_mean_nm, 0.4, 0.05);
    close(hip.sections[2].signed_mean_nm, -1.2, 0.05);
    close(
        hip.sections[2].rms_nm,
        (1.2f64.powi(2) + 0.15f64.powi(2)).sqrt(),
        0.05,
    );
    assert!(
        hip.sections[2].peak_nm.unwrap() < -1.4,
        "a support peak pushes back"
    );
    // Knee (femur): 0.8 N·m in lift, 2.0 after.
    let knee = shape("FL_knee");
    close(knee.sections[0].signed_mean_nm, 0.8, 0.1);
    close(knee.sections[2].signed_mean_nm, 2.0, 0.05);
    // Abduction: no role, still described — 0.1 N·m throughout.
    let abd = shape("FL_abd");
    assert_eq!(abd.role, None);
    for s in &abd.sections {
        close(s.signed_mean_nm, 0.1, 0.03);
        assert!(s.samples > 100);
    }
    // Foot "joints" carry no load: no shape.
    assert!(summary.shapes.iter().all(|s| !s.joint.ends_with("_foot")));
    assert_eq!(summary.shapes.len(), 12);
}

#[test]
fn a_slow_gait_at_a_high_rate_keeps_every_held_sample() {
    // A 9 s gait logged at 1 kHz: about 160 000 held samples a cycle wait for it to close.
    let cfg = SynthConfig {
        duration_s: 60.0,
        rate_hz: 1000.0,
        period_s: 9.0,
        load_noise_nm: 0.1, // every sample new, none a held repeat
        contact_columns: true,
        ..SynthConfig::default()
    };
    let (summary, _) = replay(cfg, &map_with_contacts(""));
    assert_eq!(summary.held_evicted, 0);
    assert!(
        summary.stance.iter().all(Option::is_some),
        "{:?}",
        summary.stance
    );
    let hip = summary.shapes.iter().find(|s| s.joint == "FL_hip").unwrap();
    let binned: u64 = hip.sections.iter().map(|s| s.samples).sum();
    assert!(binned > 25_000, "{binned} FL_hip samples in its shape");
}
