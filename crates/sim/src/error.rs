//! Errors of the simulator.

use thiserror::Error;

/// A terrain that cannot be used.
#[derive(Debug, Error)]
pub enum TerrainError {
    /// The file could not be read.
    #[error("cannot read the terrain file {path}")]
    Io {
        /// Path.
        path: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// Not valid TOML or a field of the wrong type / unknown field.
    #[error("{origin}: not a valid terrain description")]
    Parse {
        /// File (or built-in name).
        origin: String,
        /// The parser's error, with line and column.
        #[source]
        source: Box<toml::de::Error>,
    },
    /// A required table is missing.
    #[error("{origin}: missing table `{field}`")]
    Missing {
        /// File.
        origin: String,
        /// Dotted path of the table.
        field: String,
    },
    /// A value is out of its physical range.
    #[error(transparent)]
    Invalid(#[from] terrastride_gait::error::InvalidField),
    /// No built-in terrain of that name.
    #[error("unknown built-in terrain `{name}` (built in: {known})")]
    UnknownBuiltin {
        /// Name asked for.
        name: String,
        /// The names that exist.
        known: String,
    },
}

/// A simulation that cannot be set up or continued.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum SimError {
    /// A configuration value is out of range.
    #[error("simulation config `{field}` = {value}: {reason}")]
    Config {
        /// Field.
        field: &'static str,
        /// Value.
        value: f64,
        /// Requirement.
        reason: &'static str,
    },
    /// The goals do not fit the robot.
    #[error("goals for {got} legs, robot has {expected}")]
    GoalShape {
        /// Legs in the goals.
        got: usize,
        /// Legs of the robot.
        expected: usize,
    },
    /// The neutral stance of a leg is not reachable (bad robot description).
    #[error("initial stance: leg {leg}'s neutral foot position is out of reach")]
    Stance {
        /// The leg.
        leg: usize,
        /// Why the inverse kinematics failed.
        #[source]
        source: terrastride_gait::error::IkError,
    },
    /// The physics engine refused the robot's multibody (a defect of the model built from the
    /// description): what was missing.
    #[error("the multibody could not be built: {what}")]
    Multibody {
        /// What the engine refused or did not return.
        what: &'static str,
    },
    /// A joint index past the robot's joints.
    #[error("no joint {joint}: the robot has {joints} (3 per leg)")]
    NoJoint {
        /// Index asked for.
        joint: usize,
        /// Joints of the robot.
        joints: usize,
    },
    /// The state became non-finite (the integration diverged).
    #[error("simulation diverged at t = {time_s} s")]
    Diverged {
        /// Time, s.
        time_s: f64,
    },
}
