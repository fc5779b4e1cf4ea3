//! terrastride on ROS 2: a node that characterises terrain from any robot's
//! `sensor_msgs/JointState` and recommends a gait, and the simulator's topics.
//!
//! * [`msgs`]: the messages, ROS 2's and `terrastride_msgs`', as serde types with the CDR
//!   layout of the ROS 2 DDS mapping.
//! * [`node`]: the terrain node, sans-IO (messages and times in, what to publish out): the
//!   same streaming pipeline as `terrastride replay`, and the Dual EKF on its cycles.
//! * [`sim`]: the simulated robot's telemetry as ROS 2 messages (`/joint_states`, `/odom`,
//!   `/battery_state`, `/tf`, `/clock`).
//! * `dds` (cargo feature `dds`): the DDS side on `ros2-client` over RustDDS, pure Rust: the
//!   node's loop, the simulator's publishers, and the network settings (`ROS_DOMAIN_ID`,
//!   `ROS_AUTOMATIC_DISCOVERY_RANGE`, localhost by default).
//!
//! ```
//! use terrastride_logs::map::RobotMap;
//! use terrastride_ros2::msgs::{Header, JointState, Time};
//! use terrastride_ros2::node::{NodeSettings, TerrainNode};
//!
//! let mut map = RobotMap::quadruped();
//! let mut node = TerrainNode::new(NodeSettings {
//!     map: map.clone(),
//!     adapt: None,
//!     silence_s: 1.0,
//!     frame_id: "base_link".into(),
//! })
//! .unwrap();
//! let mut out = Vec::new();
//! let msg = JointState {
//!     header: Header { stamp: Time::from_secs_f64(1.0), frame_id: String::new() },
//!     name: vec!["FL_hip".into()],
//!     position: vec![0.1],
//!     velocity: vec![],
//!     effort: vec![-1.2],
//! };
//! node.joint_state(&msg, 0.0, &mut out);
//! assert!(out.is_empty()); // no gait cycle has closed yet
//! assert_eq!(node.counters().joint_states, 1);
//! # let _ = &mut map;
//! ```

#[cfg(feature = "dds")]
pub mod dds;
pub mod msgs;
pub mod node;
pub mod sim;
