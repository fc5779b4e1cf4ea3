//! Where the simulated PhantomX's feet really touch down and lift off — its ground truth's
//! contact flags, stance by stance — is what `replay --detect-stance` finds in a `walk --csv`
//! log of the same walk (the profile of each foot's normal force over the gait phase), within
//! 10°, on the four built-in terrains. Both are phased by the replay's recovered cycles, the
//! phase the sections are then used with.

use terrastride_gait::cpg::GaitParams;
use terrastride_gait::plant::{JointGoals, Telemetry};
use terrastride_lab::csv_log::CsvRecorder;
use terrastride_lab::trial::{Observers, TrialObserver};
use terrastride_lab::walk::{WalkSpec, walk_on_sim};
use terrastride_logs::map::{RobotMap, Signal};
use terrastride_logs::replay::replay_csv;
use terrastride_sim::terrain::Terrain;

/// Each foot's contact flag at every ground-truth sample.
#[derive(Default)]
struct Contacts(Vec<(f64, Vec<bool>)>);

impl TrialObserver for Contacts {
    fn tick(&mut self, _now_s: f64, _goals: &JointGoals, t: &Telemetry) {
        for g in &t.ground_truth {
            self.0
                .push((g.time_s, g.feet.iter().map(|f| f.in_contact).collect()));
        }
    }
}

/// Circular mean of angles, degrees in [0, 360).
fn circular_mean_deg(a: &[f64]) -> f64 {
    let (s, c) = a.iter().fold((0.0, 0.0), |(s, c), d| {
        let r = d.to_radians();
        (s + r.sin(), c + r.cos())
    });
    s.atan2(c).to_degrees().rem_euclid(360.0)
}

fn angle_error_deg(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

#[test]
fn stance_found_in_a_walk_log_matches_the_simulators_contact_flags() {
    let params = GaitParams {
        leg_height_m: 0.03,
        stride_m: 0.15,
        frequency_hz: 1.0,
    };
    let map = RobotMap::phantomx();
    for (k, terrain) in ["concrete", "carpet", "grass", "mulch"]
        .into_iter()
        .enumerate()
    {
        let spec = WalkSpec::new(
            Terrain::builtin(terrain).unwrap(),
            params,
            20.0,
            11 + k as u64,
        );
        let mut csv = CsvRecorder::new(Vec::new(), "walk.csv".as_ref(), &spec.robot).unwrap();
        let mut contacts = Contacts::default();
        walk_on_sim(&spec, &mut Observers(vec![&mut csv, &mut contacts]), |_| {}).unwrap();
        let csv = csv.finish().unwrap();
        let (summary, _) = replay_csv(csv.as_slice(), "walk.csv", &map, |_| {}).unwrap();
        for (leg, l) in spec.robot.legs.iter().enumerate() {
            // Truth: the CPG's exact leg phase where each stance begins and ends in the
            // ground truth's contact flags (after two cycles). A stance is a run of contact
            // longer than a quarter cycle; breaks shorter than 0.05 cycle (the foot bouncing
            // at touchdown) do not end it.
            let offset = map.legs[leg].offset_deg;
            let f = params.frequency_hz;
            // Phased by the replay's own recovered cycles, as the sections are applied: the
            // recovered phase's own error (its cycle start about 15 ms late at 1 Hz, see
            // logs_sim.rs) is not the stance estimate's.
            let phase = |t: f64| {
                summary
                    .cycles
                    .iter()
                    .find_map(|c| c.phase_of(t))
                    .and_then(|p| p.leg_phase(offset))
                    .map(|p| p.deg())
            };
            let mut runs: Vec<(f64, f64)> = Vec::new();
            let mut start: Option<f64> = None;
            for w in contacts.0.windows(2) {
                let (t, was, now) = (w[1].0, w[0].1[leg], w[1].1[leg]);
                match (was, now) {
                    (false, true) => start = Some(t),
                    (true, false) => {
                        if let Some(t0) = start.take() {
                            match runs.last_mut() {
                                Some(r) if (t0 - r.1) * f < 0.05 => r.1 = t,
                                _ => runs.push((t0, t)),
                            }
                        }
                    }
                    _ => {}
                }
            }
            let stances: Vec<&(f64, f64)> = runs
                .iter()
                .filter(|r| (r.1 - r.0) * f > 0.25 && r.0 > spec.settle_s + 2.0 / f)
                .collect();
            assert!(
                stances.len() >= 12,
                "{terrain} {}: {} stances",
                l.name,
                stances.len()
            );
            let touch = circular_mean_deg(
                &stances
                    .iter()
                    .filter_map(|r| phase(r.0))
                    .collect::<Vec<_>>(),
            );
            let lift = circular_mean_deg(
                &stances
                    .iter()
                    .filter_map(|r| phase(r.1))
                    .collect::<Vec<_>>(),
            );
            let est = summary.stance[leg]
                .as_ref()
                .expect("every leg has a foot force");
            assert_eq!(
                (est.signal, est.leg.as_str()),
                (Signal::Contact, l.name.as_str())
            );
            eprintln!(
                "{terrain} {}: contact flags lift-off {lift:.1}° touchdown {touch:.1}°; \
                 found lift-off {:.1}° touchdown {:.1}°",
                l.name, est.lift_off_deg, est.touchdown_deg
            );
            assert!(
                angle_error_deg(est.lift_off_deg, lift) < 10.0
                    && angle_error_deg(est.touchdown_deg, touch) < 10.0,
                "{terrain} {}: truth lift-off {lift:.1}°, touchdown {touch:.1}°; found {est:?}",
                l.name
            );
        }
    }
}
