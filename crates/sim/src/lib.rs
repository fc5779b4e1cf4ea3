//! # terrastride-sim
//!
//! The physics plant of terrastride: a hexapod driven by our AX-12A servo model, standing on
//! our foot–terrain contact law, reporting telemetry the way a Dynamixel bus does, plus ground
//! truth. Its articulated body is integrated by rapier3d (f64, reduced-coordinate multibody,
//! no colliders; the default) or, with the cargo feature `mujoco`, by MuJoCo
//! ([`engine`]); everything else is the same code on both.
//!
//! | module | what |
//! | --- | --- |
//! | [`servo`] | AX-12A P-control with compliance margin/slope, torque–speed curve, present-load register, current |
//! | [`contact`] | elastic-plastic ground with footprints, stick–slip friction, drag layer, relief and holes |
//! | [`terrain`] | terrains as validated TOML; concrete, carpet, grass, mulch built in; courses |
//! | [`hexapod`] | the robot: servos, electrical model, telemetry scheduler, ground truth, upset guards; implements `Plant` |
//! | [`engine`] | the articulated dynamics: rapier3d (default) or MuJoCo (feature `mujoco`) |
//!
//! Everything is deterministic: the same seed gives a bit-identical run.
//!
//! ```
//! use terrastride_gait::cpg::{GaitBounds, GaitParams, TripodCpg};
//! use terrastride_gait::plant::{drive, Plant};
//! use terrastride_gait::robot::RobotDescription;
//! use terrastride_sim::hexapod::{Hexapod, SimConfig};
//! use terrastride_sim::terrain::Terrain;
//!
//! let robot = RobotDescription::phantomx();
//! let mut sim = Hexapod::new(&robot, Terrain::builtin("concrete")?, SimConfig::default())?;
//! let params = GaitParams { leg_height_m: 0.03, stride_m: 0.12, frequency_hz: 1.0 };
//! let mut cpg = TripodCpg::new(&robot, params, GaitBounds::for_robot(&robot))?;
//! let mut samples = 0;
//! drive(&mut sim, &mut cpg, 0.01, 0.5, |_, t| samples += t.servo.len())?;
//! assert!(samples > 0 && sim.time_s() > 0.49);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

pub mod contact;
pub mod engine;
pub mod error;
pub mod hexapod;
pub mod rng;
pub mod servo;
pub mod terrain;
