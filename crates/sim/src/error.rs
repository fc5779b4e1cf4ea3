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
    /// The engine asked for is not in this build.
    #[error(
        "the {engine} engine is not in this build: build with the cargo feature `{feature}` \
         (see the README, \"A second physics engine\")"
    )]
    EngineNotBuilt {
        /// The engine's name.
        engine: &'static str,
        /// The cargo feature that carries it.
        feature: &'static str,
    },
    /// MuJoCo refused the model built from the robot description (a defect of the model).
    #[cfg(feature = "mujoco")]
    #[error("MuJoCo refused the hexapod's model")]
    MujocoModel(#[source] mujoco_rs::error::MjModelError),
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
    /// A terrain whose contact the physics step cannot integrate stably.
    #[error(transparent)]
    UnstableTerrain(Box<UnstableContact>),
    /// The body tipped past the plant's limit: what follows is not walking.
    #[error(
        "the robot tipped over at t = {time_s:.3} s: its body is {tilt_deg:.0}° from upright \
         (limit {limit_deg:.0}°); no gait is measured from this walk"
    )]
    TippedOver {
        /// Time, s.
        time_s: f64,
        /// The body's tilt from upright, degrees.
        tilt_deg: f64,
        /// The limit, degrees.
        limit_deg: f64,
    },
    /// No foot touched the ground for longer than the plant's limit.
    #[error(
        "the robot's feet left the ground at t = {time_s:.3} s: none touched it for \
         {airborne_s:.3} s (limit {limit_s:.3} s); no gait is measured from this walk"
    )]
    Airborne {
        /// Time, s.
        time_s: f64,
        /// Time since a foot last touched the ground, s.
        airborne_s: f64,
        /// The limit, s.
        limit_s: f64,
    },
    /// The body's centre went below the ground: the body has no collision shape, so a robot
    /// that sags or collapses this far would pass through the floor.
    #[error(
        "the robot's body went through the ground at t = {time_s:.3} s (its centre {depth_m:.3} m \
         below the surface): it collapsed; no gait is measured from this walk"
    )]
    ThroughGround {
        /// Time, s.
        time_s: f64,
        /// Depth of the body's centre below the ground surface, m.
        depth_m: f64,
    },
}

/// A terrain field whose spring or damper the physics step cannot integrate stably (see
/// `hexapod::CONTACT_STABILITY_LIMIT`).
#[derive(Clone, Debug, PartialEq, Error)]
#[error(
    "{terrain}: {field} = {value} {unit} cannot be integrated stably with a {step_ms} ms \
     physics step: on a {leg_mass_kg:.3} kg leg it gives {criterion} = {ratio:.2}, above the \
     limit {limit}; {field} up to {max_value:.3e} {unit} would do (with the other parameters \
     as they are), or a smaller step"
)]
pub struct UnstableContact {
    /// The terrain's name.
    pub terrain: String,
    /// The field at fault, dotted (with `patches[i].` on a course).
    pub field: String,
    /// Its value.
    pub value: f64,
    /// Its unit.
    pub unit: &'static str,
    /// The physics step, ms.
    pub step_ms: f64,
    /// The mass the contact acts on: one leg, kg.
    pub leg_mass_kg: f64,
    /// The quantity bounded, as a formula.
    pub criterion: &'static str,
    /// Its value here.
    pub ratio: f64,
    /// Its bound.
    pub limit: f64,
    /// The largest value of the field within the bound.
    pub max_value: f64,
}
