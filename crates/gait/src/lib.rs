//! # terrastride-gait
//!
//! What the controller needs to know about the robot and how it walks it:
//!
//! | module | what |
//! | --- | --- |
//! | [`robot`] | robot description from TOML (legs, joints, limits, servo type); PhantomX built in |
//! | [`kinematics`] | analytic 3-DoF leg FK/IK |
//! | [`cpg`] | alternating-tripod CPG with L_H, S_L and frequency changeable every cycle, exact phase, workspace → S_L bound |
//! | [`controller`] | the closed loop of the paper's Fig. 4: phase, characteristics, Dual EKF, CPG, energy per cycle |
//! | [`plant`] | the `Plant` trait (send goals, receive telemetry) and the control loop written once |
//!
//! Units are SI throughout (m, rad, kg, N·m, A, s); millimetres appear only in user interfaces.
//!
//! ```
//! use terrastride_gait::cpg::{GaitBounds, GaitParams, TripodCpg};
//! use terrastride_gait::robot::RobotDescription;
//!
//! let robot = RobotDescription::phantomx();
//! let bounds = GaitBounds::for_robot(&robot);
//! // L_H 30 mm, S_L 120 mm, 1 Hz.
//! let params = GaitParams { leg_height_m: 0.030, stride_m: 0.120, frequency_hz: 1.0 };
//! let mut cpg = TripodCpg::new(&robot, params, bounds)?;
//! cpg.advance(0.25); // a quarter cycle: the reference leg is at the top of its swing
//! assert!((cpg.phase().phase_deg - 90.0).abs() < 1e-9);
//! let goals = cpg.joint_goals()?; // [coxa, femur, tibia] per leg, rad
//! let foot = robot.leg_geometry().forward(goals[0]);
//! let target = robot.body_to_leg(0, cpg.foot_targets_in_body()[0]);
//! assert!((foot[2] - target[2]).abs() < 1e-9);
//! # Ok::<(), terrastride_gait::error::GaitError>(())
//! ```
#![warn(missing_docs)]

pub mod controller;
pub mod cpg;
pub mod error;
pub mod kinematics;
pub mod plant;
pub mod robot;
