//! # terrastride-core
//!
//! The sans-IO mathematics of terrastride: everything between a servo's load reading and the
//! next gait parameters, with time passed in as timestamps. The core never touches files,
//! clocks, threads or ports, so the same code runs live on a robot, in the simulator and over a
//! recorded log, and gives bit-identical results for identical inputs.
//!
//! The method is that of Williamson, Kottege and Moghadam, "Terrain Characterisation and Gait
//! Adaptation by a Hexapod Robot" (ACRA 2016), made precise where the paper leaves it open:
//!
//! | module | paper | what it does |
//! | --- | --- | --- |
//! | [`phase`] | §3.1 | time-invariant gait phase, from the CPG or recovered from a joint wave |
//! | [`binner`] | §3.1–3.2 | per leg / joint / section running statistics, characteristics per cycle |
//! | [`model`] | §3.3, Eq. 1 | power-law terrain models, values and complex-step Jacobians |
//! | [`exp`] | — | the models' exponential: table-driven, vectorised, platform-independent |
//! | [`trf`] | §3.3 | bounded nonlinear least squares, trust-region-reflective |
//! | [`ekf`] | §3.3 | Cholesky-based EKF measurement update |
//! | [`dual_ekf`] | §3.3, Fig. 4 | model-parameter EKFs ⇄ gait-parameter EKF |
//! | [`cot`] | §4.3, Eq. 2–3 | cost of transport and the paper's %c_T |
//!
//! Units are SI inside (metres, radians, newton-metres, amperes, seconds), except that gait
//! parameters enter the terrain models in millimetres, as in the paper.
//!
//! ```
//! use terrastride_core::model::{PowerLawModel, ModelForm};
//! // Resistance = 0.02·L_H^1.3 + 0.001·S_L^1.1 + 0.5, at L_H = 30 mm, S_L = 120 mm.
//! let model = PowerLawModel::new(ModelForm::Direct, 2);
//! let theta = [0.02, 1.3, 0.001, 1.1, 0.5];
//! let c = model.value(&theta, &[30.0, 120.0]);
//! assert!((c - (0.02 * 30f64.powf(1.3) + 0.001 * 120f64.powf(1.1) + 0.5)).abs() < 1e-12);
//! ```
#![cfg_attr(not(feature = "std"), no_std)]
#![warn(missing_docs)]
// Index loops mirror the formulas (Σ_j, rows/columns) in this numerical code.
#![allow(clippy::needless_range_loop)]

extern crate alloc;

pub mod binner;
pub mod characteristics;
pub mod complex_step;
pub mod cot;
pub mod dual_ekf;
pub mod ekf;
pub mod exp;
pub mod fit;
pub mod gait_opt;
pub mod math;
pub mod model;
pub mod phase;
pub mod telemetry;
pub mod trf;
