//! `run_robot`'s safe start and stop on a scripted plant (no bus, no physics).

use terrastride_core::telemetry::{JointRole, ServoSample};
use terrastride_gait::plant::{JointGoals, Plant, Telemetry};
use terrastride_gait::robot::RobotDescription;
use terrastride_lab::robot::{RobotRunSpec, RunStage, StopCause, neutral_stance, run_robot};
use terrastride_lab::trial::NoObserver;

/// Reports every joint at a fixed pose (or at the last goal), records the goals it gets, and
/// fails one `send_goals` when told to.
struct ScriptedPlant {
    time_s: f64,
    pose: Vec<[f64; 3]>,
    sent: Vec<Vec<[f64; 3]>>,
    fail_send_at: Option<usize>,
}

#[derive(Debug, thiserror::Error)]
#[error("scripted bus failure")]
struct ScriptedError;

impl Plant for ScriptedPlant {
    type Error = ScriptedError;
    fn time_s(&self) -> f64 {
        self.time_s
    }
    fn send_goals(&mut self, goals: &JointGoals) -> Result<(), ScriptedError> {
        if self.fail_send_at == Some(self.sent.len()) {
            self.fail_send_at = None;
            return Err(ScriptedError);
        }
        self.sent.push(goals.positions_rad.clone());
        Ok(())
    }
    fn receive(&mut self, until_s: f64, t: &mut Telemetry) -> Result<(), ScriptedError> {
        let q = self.sent.last().unwrap_or(&self.pose);
        for (leg, angles) in q.iter().enumerate() {
            for (j, a) in angles.iter().enumerate() {
                t.servo.push(ServoSample {
                    time_s: until_s,
                    leg: leg as u8,
                    joint: JointRole::ALL[j],
                    load_nm: 0.1,
                    position_rad: *a,
                });
            }
        }
        self.time_s = until_s;
        Ok(())
    }
}

fn plant(fail_send_at: Option<usize>) -> ScriptedPlant {
    ScriptedPlant {
        time_s: 0.0,
        // Lying far from any stance: every joint 1 rad off the neutral angles.
        pose: vec![[0.9, 1.2, -1.0]; 6],
        sent: Vec::new(),
        fail_send_at,
    }
}

fn largest_step(sent: &[Vec<[f64; 3]>]) -> f64 {
    sent.windows(2)
        .flat_map(|w| {
            w[0].iter()
                .zip(&w[1])
                .flat_map(|(a, b)| (0..3).map(move |j| (a[j] - b[j]).abs()))
        })
        .fold(0.0, f64::max)
}

fn ends_at_stance(robot: &RobotDescription, sent: &[Vec<[f64; 3]>]) {
    let stance = neutral_stance(robot).unwrap();
    let last = sent.last().expect("goals were sent");
    for (a, b) in last.iter().zip(&stance) {
        for j in 0..3 {
            assert!((a[j] - b[j]).abs() < 1e-12, "{last:?} vs {stance:?}");
        }
    }
}

#[test]
fn run_robot_stopped_during_the_start_ramp_ramps_back_without_a_jump() {
    let robot = RobotDescription::phantomx();
    let spec = RobotRunSpec::new(false);
    let mut p = plant(None);
    let mut stop = |t: f64, stage: RunStage| {
        (stage == RunStage::Starting && t >= 1.2).then(|| "test stop".to_string())
    };
    let report = run_robot(&mut p, &robot, &spec, &mut NoObserver, &mut stop, |_| {}).unwrap();
    assert!(matches!(report.stopped, StopCause::Requested { .. }));
    assert!(report.cycles.is_empty() && report.walked_s == 0.0);
    // The first goals are a hair from the pose read; no tick moves a joint by more than 0.03 rad (the
    // stop ramp starts where the start ramp was, not at the gait's start pose).
    for (a, b) in p.sent[0].iter().zip(&p.pose) {
        assert!((0..3).all(|j| (a[j] - b[j]).abs() < 1e-3), "{a:?} vs {b:?}");
    }
    let step = largest_step(&p.sent);
    assert!(step < 0.03, "largest step {step} rad");
    ends_at_stance(&robot, &p.sent);
}

#[test]
fn run_robot_plant_error_mid_walk_still_goes_through_the_stop_stage() {
    let robot = RobotDescription::phantomx();
    let spec = RobotRunSpec {
        walk_s: 5.0,
        ..RobotRunSpec::new(false)
    };
    // Listening 0.5 s, ramp ≥ 1 s, standing 1 s: goal 500 is well into the walk.
    let mut p = plant(Some(500));
    let e = run_robot(
        &mut p,
        &robot,
        &spec,
        &mut NoObserver,
        &mut |_, _| None,
        |_| {},
    )
    .unwrap_err();
    let report = terrastride_gait::error::chain(&e);
    assert!(report.contains("scripted bus failure"), "{report}");
    let step = largest_step(&p.sent);
    assert!(step < 0.05, "largest step {step} rad");
    ends_at_stance(&robot, &p.sent);
    assert!(
        p.sent.len() > 500 + 100,
        "the stop ramp and hold followed the error"
    );
}

#[test]
fn run_robot_stopped_while_listening_moves_nothing() {
    let robot = RobotDescription::phantomx();
    let mut p = plant(None);
    let mut stop = |_: f64, _: RunStage| Some("at once".to_string());
    let r = run_robot(
        &mut p,
        &robot,
        &RobotRunSpec::new(true),
        &mut NoObserver,
        &mut stop,
        |_| {},
    )
    .unwrap();
    assert!(p.sent.is_empty());
    assert_eq!(r.ticks, 1);
}
