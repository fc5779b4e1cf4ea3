//! The ROS 2 messages terrastride reads and writes, as Rust types whose fields follow the
//! `.msg` definitions field for field, in order: serde gives them the CDR layout of the
//! ROS 2 DDS mapping (a struct is its fields in order, a `sequence` or `string` a length
//! then its elements, a fixed array its elements alone).
//!
//! * ROS 2's own: `builtin_interfaces/Time`, `std_msgs/Header`, `sensor_msgs/JointState` and
//!   `BatteryState`, `nav_msgs/Odometry`, `geometry_msgs` (poses, twists, transforms),
//!   `tf2_msgs/TFMessage`, `rosgraph_msgs/Clock`, `diagnostic_msgs/DiagnosticArray`.
//! * terrastride's ([`TerrainCharacteristics`], [`GaitParameters`] and their parts), defined
//!   in the repository's `ros2/terrastride_msgs` package; the test `msg_files_match_the_types`
//!   holds the two to the same fields.
//!
//! Units are SI (REP 103): m, rad, s, N·m, A, V; the characteristics are in the binner's units
//! (sinkage and resistance N·m, slippage 1/(N·m)).

use serde::de::{SeqAccess, Visitor};
use serde::ser::SerializeTuple;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A ROS 2 message type: its package and name, as `ros2 topic info` shows them
/// (`package/msg/Name`).
pub trait RosMessage {
    /// The package, e.g. `sensor_msgs`.
    const PACKAGE: &'static str;
    /// The type's name, e.g. `JointState`.
    const NAME: &'static str;
}

macro_rules! ros_message {
    ($t:ty, $package:literal, $name:literal) => {
        impl RosMessage for $t {
            const PACKAGE: &'static str = $package;
            const NAME: &'static str = $name;
        }
    };
}

/// `builtin_interfaces/Time`: seconds and nanoseconds since the clock's epoch.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds, 0 to 999 999 999.
    pub nanosec: u32,
}

impl Time {
    /// The time `ns` nanoseconds after the epoch (saturating at `i32` seconds).
    pub fn from_nanos(ns: i64) -> Self {
        let sec = ns.div_euclid(1_000_000_000);
        Time {
            sec: sec.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32,
            nanosec: ns.rem_euclid(1_000_000_000) as u32,
        }
    }

    /// The time `s` seconds after the epoch, to the nanosecond.
    pub fn from_secs_f64(s: f64) -> Self {
        Self::from_nanos((s * 1e9).round() as i64)
    }

    /// Nanoseconds since the epoch.
    pub fn nanos(self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }

    /// Seconds since the epoch.
    pub fn secs_f64(self) -> f64 {
        self.nanos() as f64 * 1e-9
    }
}

/// `std_msgs/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// When the data was measured.
    pub stamp: Time,
    /// The frame the data is in.
    pub frame_id: String,
}

/// `sensor_msgs/JointState`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// Stamp and frame.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions, rad (empty or one per name).
    pub position: Vec<f64>,
    /// Velocities, rad/s (empty or one per name).
    pub velocity: Vec<f64>,
    /// Efforts, N·m (empty or one per name).
    pub effort: Vec<f64>,
}
ros_message!(JointState, "sensor_msgs", "JointState");

/// `geometry_msgs/Vector3`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/Point`.
pub type Point = Vector3;

/// `geometry_msgs/Quaternion` (x, y, z, w).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

impl Quaternion {
    /// The rotation by `yaw` rad about z.
    pub fn from_yaw(yaw: f64) -> Self {
        let (s, c) = (0.5 * yaw).sin_cos();
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }
}

/// `geometry_msgs/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position, m.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// A row-major 6×6 covariance (`float64[36]`: a fixed array, no length on the wire).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Covariance6(pub [f64; 36]);

impl Default for Covariance6 {
    fn default() -> Self {
        Covariance6([0.0; 36])
    }
}

impl Serialize for Covariance6 {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Covariance6 {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Covariance6;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 float64")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Covariance6, A::Error> {
                let mut out = [0.0; 36];
                for (i, slot) in out.iter_mut().enumerate() {
                    *slot = seq
                        .next_element()?
                        .ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                Ok(Covariance6(out))
            }
        }
        d.deserialize_tuple(36, V)
    }
}

/// `geometry_msgs/PoseWithCovariance`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Its covariance (x, y, z, rotations about x, y, z).
    pub covariance: Covariance6,
}

/// `geometry_msgs/Twist`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// Linear velocity, m/s.
    pub linear: Vector3,
    /// Angular velocity, rad/s.
    pub angular: Vector3,
}

/// `geometry_msgs/TwistWithCovariance`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// The twist.
    pub twist: Twist,
    /// Its covariance.
    pub covariance: Covariance6,
}

/// `nav_msgs/Odometry`: the pose in `header.frame_id`, the twist in `child_frame_id` (REP 105).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    /// Stamp and the pose's frame (`odom`).
    pub header: Header,
    /// The twist's frame (`base_link`).
    pub child_frame_id: String,
    /// Pose.
    pub pose: PoseWithCovariance,
    /// Twist.
    pub twist: TwistWithCovariance,
}
ros_message!(Odometry, "nav_msgs", "Odometry");

/// `sensor_msgs/BatteryState` (NaN where a value is unknown).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BatteryState {
    /// Stamp and frame.
    pub header: Header,
    /// Voltage, V.
    pub voltage: f32,
    /// Temperature, °C.
    pub temperature: f32,
    /// Current, A (negative while discharging, as the message defines it).
    pub current: f32,
    /// Charge, Ah.
    pub charge: f32,
    /// Capacity, Ah.
    pub capacity: f32,
    /// Design capacity, Ah.
    pub design_capacity: f32,
    /// Charge share, 0–1.
    pub percentage: f32,
    /// `POWER_SUPPLY_STATUS_*`.
    pub power_supply_status: u8,
    /// `POWER_SUPPLY_HEALTH_*`.
    pub power_supply_health: u8,
    /// `POWER_SUPPLY_TECHNOLOGY_*`.
    pub power_supply_technology: u8,
    /// Whether a battery is present.
    pub present: bool,
    /// Cell voltages, V.
    pub cell_voltage: Vec<f32>,
    /// Cell temperatures, °C.
    pub cell_temperature: Vec<f32>,
    /// Where the battery is.
    pub location: String,
    /// Its serial number.
    pub serial_number: String,
}
ros_message!(BatteryState, "sensor_msgs", "BatteryState");

impl BatteryState {
    /// `POWER_SUPPLY_STATUS_DISCHARGING`.
    pub const STATUS_DISCHARGING: u8 = 2;
}

/// `geometry_msgs/Transform`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Translation, m.
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

/// `geometry_msgs/TransformStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp and parent frame.
    pub header: Header,
    /// Child frame.
    pub child_frame_id: String,
    /// The child's pose in the parent.
    pub transform: Transform,
}

/// `tf2_msgs/TFMessage`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}
ros_message!(TfMessage, "tf2_msgs", "TFMessage");

/// `rosgraph_msgs/Clock`: simulated time for nodes with `use_sim_time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Clock {
    /// The simulated time.
    pub clock: Time,
}
ros_message!(Clock, "rosgraph_msgs", "Clock");

/// `diagnostic_msgs/KeyValue`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}

/// `diagnostic_msgs/DiagnosticStatus`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// `OK` 0, `WARN` 1, `ERROR` 2, `STALE` 3.
    pub level: u8,
    /// What the status is of.
    pub name: String,
    /// A one-line summary.
    pub message: String,
    /// The hardware it is of.
    pub hardware_id: String,
    /// The figures.
    pub values: Vec<KeyValue>,
}

impl DiagnosticStatus {
    /// `OK`.
    pub const OK: u8 = 0;
    /// `WARN`.
    pub const WARN: u8 = 1;
    /// `ERROR`.
    pub const ERROR: u8 = 2;
    /// `STALE`: no recent input.
    pub const STALE: u8 = 3;
}

/// `diagnostic_msgs/DiagnosticArray`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    /// Stamp.
    pub header: Header,
    /// The statuses.
    pub status: Vec<DiagnosticStatus>,
}
ros_message!(DiagnosticArray, "diagnostic_msgs", "DiagnosticArray");

/// `terrastride_msgs/Characteristic`: one characteristic's estimate over a gait cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Characteristic {
    /// Whether the cycle gave a value (enough samples in every section it needs); where
    /// false, the figures are NaN and `samples` says how many there were.
    pub valid: bool,
    /// The mean: N·m for sinkage and resistance, 1/(N·m) for slippage.
    pub value: f64,
    /// Lower end of its 95 % interval, same unit.
    pub ci95_low: f64,
    /// Upper end of its 95 % interval, same unit.
    pub ci95_high: f64,
    /// Load samples behind it.
    pub samples: u64,
}

/// `terrastride_msgs/LegCharacteristics`: a leg's (or the robot's) three characteristics.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LegCharacteristics {
    /// The leg's name in the robot map, or `robot`.
    pub leg: String,
    /// Slippage (coxa, support section), 1/(N·m).
    pub slippage: Characteristic,
    /// Sinkage (femur, lower and support sections), N·m.
    pub sinkage: Characteristic,
    /// Resistance (coxa, lift and lower sections), N·m.
    pub resistance: Characteristic,
}

/// `terrastride_msgs/TerrainCharacteristics`: the terrain as one closed gait cycle felt it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TerrainCharacteristics {
    /// `stamp`: the cycle's end on the robot's clock (the JointState stamps').
    pub header: Header,
    /// The reference cycle's index (counted from the first cycle found).
    pub cycle: i64,
    /// Whether the reference cycle was detected; where false the values come from legs
    /// whose sections fell in a neighbouring accepted cycle, and the times are NaN.
    pub reference_detected: bool,
    /// The cycle's start on the robot's clock, s.
    pub cycle_start_s: f64,
    /// Its period, s.
    pub period_s: f64,
    /// Distance walked over the cycle, m (NaN without odometry).
    pub distance_m: f64,
    /// The robot's: per characteristic, the mean over the legs with a value.
    pub robot: LegCharacteristics,
    /// Per leg, in the robot map's order.
    pub legs: Vec<LegCharacteristics>,
}
ros_message!(
    TerrainCharacteristics,
    "terrastride_msgs",
    "TerrainCharacteristics"
);

/// `terrastride_msgs/GaitParameters`: the gait the node recommends, for the robot's
/// locomotion controller to walk.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GaitParameters {
    /// `stamp`: when it was computed, on the robot's clock.
    pub header: Header,
    /// The cycle it was computed from.
    pub cycle: i64,
    /// What the adaptation minimises: `torque` or `cot`.
    pub objective: String,
    /// Leg height L_H to walk next, m.
    pub leg_height_m: f64,
    /// Stride length S_L to walk next, m.
    pub stride_length_m: f64,
    /// Step frequency, Hz (not adapted: the robot's, as measured from its cycle periods).
    pub step_frequency_hz: f64,
    /// L_H's bounds, m.
    pub leg_height_min_m: f64,
    /// L_H's upper bound, m.
    pub leg_height_max_m: f64,
    /// S_L's lower bound, m.
    pub stride_length_min_m: f64,
    /// S_L's upper bound, m.
    pub stride_length_max_m: f64,
    /// The adapted gait without the excitation dither, L_H, m.
    pub nominal_leg_height_m: f64,
    /// The adapted gait without the excitation dither, S_L, m.
    pub nominal_stride_length_m: f64,
    /// Whether the filter's convergence test holds.
    pub converged: bool,
    /// The cycle (as in [`TerrainCharacteristics::cycle`]) whose update first passed the
    /// convergence test, -1 before.
    pub converged_at_cycle: i64,
    /// False when the node holds the gait: its input stopped, or it is still measuring the
    /// initial gait.
    pub adapting: bool,
}
ros_message!(GaitParameters, "terrastride_msgs", "GaitParameters");
