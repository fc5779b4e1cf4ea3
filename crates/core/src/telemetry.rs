//! Servo telemetry as the core sees it: timestamped, per servo, possibly sparse and lossy.

use serde::{Deserialize, Serialize};

/// The role a joint plays in the characteristics (paper §3.2).
///
/// `Coxa` is the fore–aft swing joint (resistance, slippage), `Femur` the lifting joint
/// (sinkage), `Tibia` the knee. Foreign robots map their joints onto these roles.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointRole {
    /// Fore–aft swing joint (hip yaw on a hexapod).
    Coxa,
    /// Lifting joint (hip pitch).
    Femur,
    /// Knee.
    Tibia,
}

impl JointRole {
    /// All roles, in index order.
    pub const ALL: [JointRole; 3] = [JointRole::Coxa, JointRole::Femur, JointRole::Tibia];

    /// Index in [`JointRole::ALL`].
    pub const fn index(self) -> usize {
        match self {
            JointRole::Coxa => 0,
            JointRole::Femur => 1,
            JointRole::Tibia => 2,
        }
    }

    /// Lower-case name.
    pub const fn name(self) -> &'static str {
        match self {
            JointRole::Coxa => "coxa",
            JointRole::Femur => "femur",
            JointRole::Tibia => "tibia",
        }
    }
}

/// One servo reading: what a Dynamixel status packet (or a simulator, or a log row) delivers.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ServoSample {
    /// Arrival time of the reading, seconds on the controller's clock.
    pub time_s: f64,
    /// Leg index (0-based, in the robot description's order; 0 is front-left).
    pub leg: u8,
    /// Joint role within the leg.
    pub joint: JointRole,
    /// Signed joint load in N·m (AX-12A present load converted: 0–1023 = 0–100 % of the
    /// stall torque, bit 10 the direction).
    pub load_nm: f64,
    /// Measured joint position in radians, if the reading carried one.
    pub position_rad: f64,
}
