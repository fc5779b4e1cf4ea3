//! The simulated robot's telemetry as the ROS 2 messages a robot driver publishes, sans-IO:
//! [`SimTopics::tick`] turns one control tick's [`Telemetry`] into `sensor_msgs/JointState`,
//! `nav_msgs/Odometry`, `sensor_msgs/BatteryState`, `tf2_msgs/TFMessage` and
//! `rosgraph_msgs/Clock` messages.
//!
//! * **Joint states**: one message per servo reading time (a bus polls its servos one after
//!   another, so readings of one tick carry different times; each keeps its own stamp), joint
//!   names `<leg>_<role>` as in the built-in PhantomX map (`LF_coxa`), `position` the
//!   measured angle (rad), `effort` the load (N·m), no velocity.
//! * **Odometry** (`odom` → `base_link`, REP 105) and **tf** from the ground truth, at most
//!   every [`ODOM_PERIOD_S`]: the pose in `odom`, the twist in `base_link` (the world velocity
//!   and angular velocities rotated into `base_link`).
//! * **Battery**: each bus-current reading as a discharging `BatteryState` (current negative,
//!   the servos' supply voltage).
//! * **Stamps**: simulation time plus `epoch_s` (0 with `/clock`, so stamps are sim time; the
//!   wall clock at the start otherwise, so stamps look like a live robot's).

use terrastride_gait::plant::Telemetry;
use terrastride_gait::robot::RobotDescription;

use crate::msgs::{
    BatteryState, Clock, Header, JointState, Odometry, Point, Pose, PoseWithCovariance, Quaternion,
    TfMessage, Time, Transform, TransformStamped, Twist, TwistWithCovariance, Vector3,
};

/// Odometry and tf are published at most this often, s (100 Hz).
pub const ODOM_PERIOD_S: f64 = 0.01;

/// What one tick gives.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SimMessages {
    /// `/joint_states`.
    pub joint_states: Vec<JointState>,
    /// `/odom`.
    pub odometry: Vec<Odometry>,
    /// `/battery_state`.
    pub battery: Vec<BatteryState>,
    /// `/tf`.
    pub tf: Vec<TfMessage>,
    /// `/clock`: the tick's end.
    pub clock: Clock,
}

impl SimMessages {
    /// Empty every list, keeping the allocations.
    pub fn clear(&mut self) {
        self.joint_states.clear();
        self.odometry.clear();
        self.battery.clear();
        self.tf.clear();
    }
}

/// The conversion. See the [module documentation](self).
#[derive(Clone, Debug)]
pub struct SimTopics {
    /// `[leg][role]` joint names.
    names: Vec<[String; 3]>,
    voltage_v: f64,
    epoch_s: f64,
    last_odom_s: f64,
}

impl SimTopics {
    /// For `robot`, stamping with simulation time plus `epoch_s`.
    pub fn new(robot: &RobotDescription, epoch_s: f64) -> Self {
        use terrastride_core::telemetry::JointRole;
        SimTopics {
            names: robot
                .legs
                .iter()
                .map(|l| JointRole::ALL.map(|r| format!("{}_{}", l.name, r.name())))
                .collect(),
            voltage_v: robot.servo.supply_voltage,
            epoch_s,
            last_odom_s: f64::NEG_INFINITY,
        }
    }

    fn stamp(&self, t: f64) -> Time {
        Time::from_secs_f64(self.epoch_s + t)
    }

    /// The messages of a tick that ended at simulation time `now_s`, appended to `out`.
    pub fn tick(&mut self, now_s: f64, t: &Telemetry, out: &mut SimMessages) {
        let mut i = 0;
        while i < t.servo.len() {
            let time_s = t.servo[i].time_s;
            let mut msg = JointState {
                header: Header {
                    stamp: self.stamp(time_s),
                    frame_id: "base_link".into(),
                },
                ..JointState::default()
            };
            while let Some(s) = t.servo.get(i).filter(|s| s.time_s == time_s) {
                if let Some(legs) = self.names.get(usize::from(s.leg)) {
                    msg.name.push(legs[s.joint.index()].clone());
                    msg.position.push(s.position_rad);
                    msg.effort.push(s.load_nm);
                }
                i += 1;
            }
            out.joint_states.push(msg);
        }
        for c in &t.bus_current {
            out.battery.push(BatteryState {
                header: Header {
                    stamp: self.stamp(c.time_s),
                    frame_id: "base_link".into(),
                },
                voltage: self.voltage_v as f32,
                temperature: f32::NAN,
                current: -(c.bus_current_a as f32),
                charge: f32::NAN,
                capacity: f32::NAN,
                design_capacity: f32::NAN,
                percentage: f32::NAN,
                power_supply_status: BatteryState::STATUS_DISCHARGING,
                present: true,
                ..BatteryState::default()
            });
        }
        for g in &t.ground_truth {
            if g.time_s < self.last_odom_s + ODOM_PERIOD_S {
                continue;
            }
            self.last_odom_s = g.time_s;
            let [w, x, y, z] = g.world_from_body_quat;
            let orientation = Quaternion { x, y, z, w };
            let [px, py, pz] = g.body_position_in_world_m;
            let linear = body_from_world(g.world_from_body_quat, g.body_velocity_in_world_mps);
            let angular = body_from_world(
                g.world_from_body_quat,
                g.body_angular_velocity_in_world_radps,
            );
            let header = Header {
                stamp: self.stamp(g.time_s),
                frame_id: "odom".into(),
            };
            out.odometry.push(Odometry {
                header: header.clone(),
                child_frame_id: "base_link".into(),
                pose: PoseWithCovariance {
                    pose: Pose {
                        position: Point {
                            x: px,
                            y: py,
                            z: pz,
                        },
                        orientation,
                    },
                    ..PoseWithCovariance::default()
                },
                twist: TwistWithCovariance {
                    // In the child frame, `base_link` (REP 105).
                    twist: Twist {
                        linear: vector(linear),
                        angular: vector(angular),
                    },
                    ..TwistWithCovariance::default()
                },
            });
            out.tf.push(TfMessage {
                transforms: vec![TransformStamped {
                    header,
                    child_frame_id: "base_link".into(),
                    transform: Transform {
                        translation: Vector3 {
                            x: px,
                            y: py,
                            z: pz,
                        },
                        rotation: orientation,
                    },
                }],
            });
        }
        out.clock = Clock {
            clock: self.stamp(now_s),
        };
    }
}

fn vector([x, y, z]: [f64; 3]) -> Vector3 {
    Vector3 { x, y, z }
}

/// `v`, given in the world frame, in the body frame of the unit quaternion `[w, x, y, z]`
/// (world from body): `q⁻¹ v q`, as `v + 2w(u × v) + 2u × (u × v)` with `u = −(x, y, z)`.
fn body_from_world([w, x, y, z]: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let u = [-x, -y, -z];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let t = cross(u, v);
    let tt = cross(u, t);
    [
        v[0] + 2.0 * (w * t[0] + tt[0]),
        v[1] + 2.0 * (w * t[1] + tt[1]),
        v[2] + 2.0 * (w * t[2] + tt[2]),
    ]
}

#[cfg(test)]
mod tests {
    use super::body_from_world;

    #[test]
    fn a_world_velocity_is_seen_in_the_body_frame() {
        // The body turned 90° about z: the world's x is the body's −y.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let q = [h, 0.0, 0.0, h];
        let v = body_from_world(q, [1.0, 0.0, 0.0]);
        assert!(
            (v[0]).abs() < 1e-12 && (v[1] + 1.0).abs() < 1e-12 && v[2].abs() < 1e-12,
            "{v:?}"
        );
        // The same against the rotation matrix of a general unit quaternion (its transpose).
        let (w, x, y, z) = (0.8_f64, 0.2, -0.3, 0.4);
        let n = (w * w + x * x + y * y + z * z).sqrt();
        let (w, x, y, z) = (w / n, x / n, y / n, z / n);
        let r = [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - w * z),
                2.0 * (x * z + w * y),
            ],
            [
                2.0 * (x * y + w * z),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - w * x),
            ],
            [
                2.0 * (x * z - w * y),
                2.0 * (y * z + w * x),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ];
        let v = [0.3, -1.2, 0.7];
        let got = body_from_world([w, x, y, z], v);
        for i in 0..3 {
            let want: f64 = (0..3).map(|j| r[j][i] * v[j]).sum();
            assert!((got[i] - want).abs() < 1e-12, "{i}: {got:?}");
        }
    }
}
