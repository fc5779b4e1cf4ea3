//! Errors of the gait crate.

use thiserror::Error;

/// Why a foot position cannot be reached by a leg.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum IkError {
    /// The point is farther from (or closer to) the femur axis than the femur–tibia chain spans.
    #[error(
        "foot point at {distance_m:.4} m from the femur axis is outside the reachable annulus [{min_m:.4}, {max_m:.4}] m"
    )]
    OutOfReach {
        /// Distance femur axis → target, m.
        distance_m: f64,
        /// Smallest reachable distance, m.
        min_m: f64,
        /// Largest reachable distance, m.
        max_m: f64,
    },
    /// The point is on the coxa axis, where the coxa angle is undefined.
    #[error("foot point on the coxa axis (horizontal distance {horizontal_m:.2e} m)")]
    Singular {
        /// Horizontal distance from the coxa axis, m.
        horizontal_m: f64,
    },
    /// The solution needs a joint beyond its limits.
    #[error(
        "joint {joint} would need {angle_rad:.4} rad, outside [{lower_rad:.4}, {upper_rad:.4}]"
    )]
    JointLimit {
        /// Joint name ("coxa", "femur", "tibia").
        joint: &'static str,
        /// Required angle, rad.
        angle_rad: f64,
        /// Lower limit, rad.
        lower_rad: f64,
        /// Upper limit, rad.
        upper_rad: f64,
    },
    /// A coordinate was NaN or infinite.
    #[error("foot point is not finite")]
    NotFinite,
}

/// A robot description that cannot be used.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum RobotError {
    /// The TOML did not parse or a field is missing / of the wrong type.
    #[error("{origin}: not a valid robot description")]
    Parse {
        /// File (or built-in name) the text came from.
        origin: String,
        /// The parser's error, with line and column.
        #[source]
        source: Box<toml::de::Error>,
    },
    /// A field has a physically impossible value.
    #[error(transparent)]
    Invalid(#[from] InvalidField),
    /// The neutral stance cannot be reached.
    #[error("{origin}: `{field}` is not reachable")]
    Unreachable {
        /// File the text came from.
        origin: String,
        /// Field.
        field: String,
        /// Why the inverse kinematics failed.
        #[source]
        source: IkError,
    },
}

/// Gait parameters outside what the robot can walk.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum GaitError {
    /// A parameter is outside its bounds or not finite.
    #[error("gait parameter `{name}` = {value} outside [{lower}, {upper}] ({unit})")]
    OutOfBounds {
        /// Parameter name.
        name: &'static str,
        /// Value given.
        value: f64,
        /// Lower bound.
        lower: f64,
        /// Upper bound.
        upper: f64,
        /// Unit of the three numbers.
        unit: &'static str,
    },
    /// The IK failed for a goal the CPG produced (should be prevented by the bounds).
    #[error("leg {leg}")]
    Ik {
        /// Leg index.
        leg: usize,
        /// The IK error.
        #[source]
        source: IkError,
    },
}

/// A field of a description file (a robot, a terrain) with a value it cannot have.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{origin}: field `{field}` = {value}: {reason}")]
pub struct InvalidField {
    /// File (or built-in name) the text came from.
    pub origin: String,
    /// Dotted field path.
    pub field: String,
    /// Offending value (NaN when the field is not a number).
    pub value: f64,
    /// What is required, with the unit.
    pub reason: String,
}

impl InvalidField {
    /// `field` of `origin` is `value`, but `reason`.
    pub fn new(
        origin: &str,
        field: impl Into<String>,
        value: f64,
        reason: impl Into<String>,
    ) -> Self {
        InvalidField {
            origin: origin.to_string(),
            field: field.into(),
            value,
            reason: reason.into(),
        }
    }
}

/// An error and its sources, joined as the command line prints them (`a: b: c`): for
/// messages and tests that want the whole cause, not only the outermost context.
pub fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut next = e.source();
    while let Some(c) = next {
        s.push_str(": ");
        s.push_str(&c.to_string());
        next = c.source();
    }
    s
}
