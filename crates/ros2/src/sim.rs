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
//!   rotated by the body's yaw).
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
            let [vx, vy, vz] = g.body_velocity_in_world_mps;
            let (s, c) = g.body_yaw_rad.sin_cos();
            let header = Header {
                stamp: self.stamp(g.time_s),
                frame_id: "odom".into(),
            };
            let [wx, wy, wz] = g.body_angular_velocity_in_world_radps;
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
                    twist: Twist {
                        // The world velocity in the body's heading frame.
                        linear: Vector3 {
                            x: c * vx + s * vy,
                            y: -s * vx + c * vy,
                            z: vz,
                        },
                        angular: Vector3 {
                            x: wx,
                            y: wy,
                            z: wz,
                        },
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
