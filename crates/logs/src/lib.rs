//! # terrastride-logs
//!
//! Characterise terrain from any legged robot's own logs: CSV telemetry in a wide
//! or long layout, described by a robot map (TOML) that says which column is which joint of
//! which leg, in which unit, which joints play the coxa-like (fore–aft swing) and femur-like
//! (lift) roles, and which joint's goal or measured position is the gait-phase reference.
//! The log is streamed (bounded memory) through the core's recovered gait phase and phase
//! binner, exactly as a live controller would process it, into per-cycle slippage, sinkage
//! and resistance per leg and for the robot.
//!
//! | module | what |
//! | --- | --- |
//! | [`map`] | the robot map file: format, units, roles, reference; PhantomX and quadruped built in |
//! | [`overrides`] | command-line changes to a map (reference, period bounds, offsets, sections), and the changed map as TOML |
//! | [`reader`] | the streaming CSV reader: wide and long, messy-log handling, errors with file:line:column |
//! | [`replay`] | reader → `RecoveredPhase` → `PhaseBinner` → per-cycle characteristics, summary, plot data |
//! | [`rosbag`] | ROS 2 bags (rosbag2 MCAP): `sensor_msgs/msg/JointState` in CDR, streamed into the same readings through the map |
//! | [`runs`] | run summaries (mean of the cycle values with a 95 % interval, per leg and robot) and pairwise comparisons of runs (Welch's test, distance matrix) |
//! | [`report`] | text, CSV and streamed JSON output of a replay |
//! | [`plot`] | Figure-3-style plots (load vs time and vs gait phase), SVG and PNG |
//! | [`writer`] | long-format CSV writer (what `terrastride walk --csv` writes) |
//! | [`synth`] | a synthetic quadruped log with known truth (tests, benchmarks) |
//!
//! Units are SI inside: seconds, radians, newton-metres; the map converts from the log's.
//!
//! ```
//! use terrastride_logs::map::RobotMap;
//! use terrastride_logs::replay::replay_csv;
//!
//! // A tiny long-format log of a one-legged robot: 3 s of a 1 Hz coxa goal wave at 50 Hz
//! // (the forward sweep increases the angle, so cycles start at its minima) and a coxa load
//! // of 0.2 N·m in swing, 0.5 N·m in support; the femur pushes 0.3 N·m throughout.
//! let map = RobotMap::from_toml_str(r#"
//!     name = "one leg"
//!     format = "long"
//!     [reference]
//!     joint = "coxa"
//!     signal = "goal"
//!     forward = "increasing"
//!     [[legs]]
//!     name = "L0"
//!     offset_deg = 0.0
//!     [[joints]]
//!     name = "coxa"
//!     leg = "L0"
//!     role = "coxa"
//!     load = { unit = "mN·m" }
//!     goal = { unit = "deg" }
//!     [[joints]]
//!     name = "femur"
//!     leg = "L0"
//!     role = "femur"
//!     load = {}
//! "#, "one-leg.toml").unwrap();
//! let mut csv = String::from("time_s,joint,kind,value\n");
//! for i in 0..250 {
//!     let t = i as f64 / 50.0;
//!     let goal_deg = -20.0 * (std::f64::consts::TAU * t).cos();
//!     let swing = t.fract() < 0.5;
//!     let coxa_mnm = if swing { 200.0 } else { -500.0 };
//!     csv += &format!("{t:.3},coxa,goal,{goal_deg:.4}\n{t:.3},coxa,load,{coxa_mnm}\n");
//!     csv += &format!("{t:.3},femur,load,0.3\n");
//! }
//! let mut cycles = Vec::new();
//! let (summary, _plot) = replay_csv(csv.as_bytes(), "one-leg.csv", &map, |c| cycles.push(c))
//!     .unwrap();
//! let c = cycles.iter().find(|c| c.reference.is_some()).unwrap();
//! let period = c.reference.unwrap().period_s();
//! assert!((period - 1.0).abs() < 1e-3);
//! let leg = &c.characteristics.legs[0];
//! assert!((leg.resistance.unwrap().value - 0.2).abs() < 1e-9);
//! assert!((leg.slippage.unwrap().value - 2.0).abs() < 1e-9); // 1 / 0.5 N·m
//! assert!((leg.sinkage.unwrap().value - 0.3).abs() < 1e-9);
//! assert!(summary.phased_share > 0.5);
//! ```
#![warn(missing_docs)]

pub mod map;
pub mod messages;
pub mod overrides;
pub mod plot;
pub mod reader;
pub mod replay;
pub mod report;
pub mod rosbag;
pub mod runs;
pub mod synth;
pub mod writer;
