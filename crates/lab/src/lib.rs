//! # terrastride-lab
//!
//! The paper's experiments (Williamson et al., ACRA 2016, §4–5), on any
//! [`Plant`](terrastride_gait::plant::Plant) and on the built-in simulator:
//!
//! | module | what |
//! | --- | --- |
//! | [`trial`] | the trial kernel: the one control loop every experiment walks a plant through, observers |
//! | [`adapt`] | the §4.3 adaptation trial: initial window, Dual EKF adaptation, adapted window, %c_T (Eq. 3) |
//! | [`fixed`] | a fixed-gait walk measured over a window of whole cycles |
//! | [`experiments`] | the §4.2 characterisation sweep with its trends, and the optimum fixed gait |
//! | [`course`] | terrain changes: walk a course of patches, detect each change, re-adapt |
//! | [`walk`] | a simulated fixed-gait walk with its ground truth: distance, current, c_T, feet |
//! | [`robot`] | a real robot's run: read the pose, ramp, walk (and adapt), safe stop |
//! | [`sim`] | the experiments on the simulated PhantomX, by terrain, engine and seed |
//! | [`engines`] | sim-to-sim agreement: the same walks and adaptation on rapier and on MuJoCo |
//! | [`csv_log`] | a trial's telemetry and goals as a long-format CSV log |
//! | [`record`] | MCAP logs and live Foxglove streams of any trial, and their bit-for-bit replay |
//! | [`reproduce`], [`report`], [`figures`] | the paper's experiments in one run, its report and figures |
//! | [`split`] | `characterise` and `optimum` split into parts across machines, and merged |
//! | `emulated` | (unix) the simulated robot behind the Dynamixel emulator's bus |
//!
//! ```no_run
//! use terrastride_lab::adapt::{AdaptSpec, ObjectiveKind};
//! use terrastride_lab::sim::adapt_on_terrain;
//!
//! let spec = AdaptSpec::new(ObjectiveKind::Cot);
//! let report = adapt_on_terrain("concrete", 1, &spec, |_| {})?;
//! assert!(report.percent_cot.is_finite());
//! # Ok::<(), terrastride_lab::LabError>(())
//! ```
#![warn(missing_docs)]

pub mod adapt;
pub mod course;
pub mod csv_log;
#[cfg(unix)]
pub mod emulated;
pub mod engines;
pub mod experiments;
pub mod figures;
pub mod finite;
pub mod fixed;
pub mod record;
pub mod report;
pub mod reproduce;
pub mod robot;
pub mod sim;
pub mod split;
pub mod trial;
pub mod walk;

/// Why an experiment could not run.
#[derive(Debug, thiserror::Error)]
pub enum LabError {
    /// A setting is out of range.
    #[error("{field}: {reason}")]
    Spec {
        /// Which setting.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// Gait parameters or IK.
    #[error(transparent)]
    Gait(#[from] terrastride_gait::error::GaitError),
    /// The controller.
    #[error(transparent)]
    Controller(#[from] terrastride_gait::controller::ControllerError),
    /// The Dual EKF configuration.
    #[error(transparent)]
    DualEkf(#[from] terrastride_core::dual_ekf::ConfigError),
    /// The plant failed (the simulator, the servo bus, a replayed log); the source says how.
    #[error("the plant failed")]
    Plant(#[source] Box<dyn std::error::Error + Send + Sync + 'static>),
    /// A servo reported no position while a robot run listened for its start pose.
    #[error(
        "servo {id} (leg {leg} {leg_name}, {joint}) reported no position in {listened_s:.1} s \
         of listening; nothing was moved"
    )]
    NoStartPose {
        /// Servo ID.
        id: u8,
        /// Leg index.
        leg: usize,
        /// Leg name.
        leg_name: String,
        /// Joint role.
        joint: &'static str,
        /// Listening time, s.
        listened_s: f64,
    },
    /// A terrain could not be loaded.
    #[error(transparent)]
    Terrain(#[from] terrastride_sim::error::TerrainError),
    /// The simulator refused its configuration.
    #[error(transparent)]
    Sim(#[from] terrastride_sim::error::SimError),
    /// The plant delivered no ground truth (speed) for a window.
    #[error("the plant delivered no ground-truth pose, so speed and cost of transport are unknown")]
    NoGroundTruth,
    /// The trial was asked to stop before its end ([`trial::TrialObserver::stop_requested`]).
    #[error("stopped before the planned end: {reason}")]
    Stopped {
        /// Why.
        reason: String,
    },
    /// A gait of a sweep or a search whose walk failed (the robot tipped over, lost its feet,
    /// the simulation diverged): no figure of the sweep is reported.
    #[error(
        "the walk at L_H {leg_height_mm:.1} mm, S_L {stride_mm:.1} mm, {frequency_hz} Hz failed"
    )]
    GaitWalk {
        /// Leg height, mm.
        leg_height_mm: f64,
        /// Stride, mm.
        stride_mm: f64,
        /// Step frequency, Hz.
        frequency_hz: f64,
        /// Why.
        #[source]
        source: Box<LabError>,
    },
    /// Eq. 3's ratio is undefined: a window's current or speed is not positive (the robot did
    /// not move forward, or the plant gave no current).
    #[error("%c_T (Eq. 3) is undefined for this trial")]
    PercentCostOfTransport(#[source] terrastride_core::cot::CotError),
    /// The trial ran out of time before its windows were complete.
    #[error("the trial did not complete its windows within {max_duration_s:.1} s of plant time")]
    Incomplete {
        /// The limit, s.
        max_duration_s: f64,
    },
}
