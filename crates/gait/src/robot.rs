//! Robot description: body, legs, joints, limits and servo type, loaded from TOML.
//!
//! The description is data, so a foreign hexapod (or a worn PhantomX with different link
//! lengths) is a new file, not new code. The PhantomX AX Mark II of the paper is built in
//! ([`RobotDescription::phantomx`]); its file, `phantomx.toml` in this crate, documents every
//! field with its unit. All quantities are SI (metres, kilograms, radians, N·m, A, s).
//!
//! Frames: the *body* frame has x forward, y left, z up, origin at the body centre in the
//! plane of the coxa axes. Each leg's *leg* frame has its origin at the coxa joint and is
//! rotated by the leg's `mount_yaw` about body z, so that with all joints at 0 the leg points
//! along leg-x, femur horizontal and tibia hanging straight down.

use serde::{Deserialize, Serialize};

use crate::error::{InvalidField, RobotError};
use crate::kinematics::LegGeometry;

/// The built-in PhantomX AX Mark II description (TOML source).
pub const PHANTOMX_TOML: &str = include_str!("phantomx.toml");

/// The chassis.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodyDescription {
    /// Chassis mass in kg (electronics and battery included, legs excluded).
    pub mass: f64,
    /// Half extents in m of the box whose uniform inertia stands for the chassis.
    pub half_extents: [f64; 3],
}

/// The servo type all joints use, with the maker's figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoDescription {
    /// Model name (e.g. "AX-12A").
    pub model: String,
    /// Stall torque in N·m at the supply voltage.
    pub stall_torque: f64,
    /// Stall current in A at the supply voltage.
    pub stall_current: f64,
    /// No-load output speed in rad/s at the supply voltage.
    pub no_load_speed: f64,
    /// Gear ratio (motor turns per output turn).
    pub gear_ratio: f64,
    /// Servo mass in kg (informative; link masses already include it).
    pub mass: f64,
    /// Quiescent current per servo in A.
    pub idle_current: f64,
    /// Output angle in rad covered by the position register.
    pub position_range: f64,
    /// Number of position units over `position_range` (1024 for the AX-12A).
    pub position_units: u32,
    /// Supply voltage in V.
    pub supply_voltage: f64,
    /// Rotor inertia reflected to the output (armature) in kg·m².
    pub rotor_inertia_at_output: f64,
    /// Compliance margin in position units (error band with no torque).
    pub compliance_margin: u32,
    /// Compliance slope register value (position units over which torque ramps to maximum).
    pub compliance_slope: u32,
    /// Punch: minimum torque outside the margin, in 1/1023 of the maximum torque.
    pub punch: u32,
    /// Return delay of a status packet in s.
    pub return_delay: f64,
}

impl ServoDescription {
    /// Radians per position unit.
    pub fn rad_per_unit(&self) -> f64 {
        self.position_range / f64::from(self.position_units.max(1))
    }
}

/// Dimensions, masses and limits shared by every leg (the `[leg_template]` table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegTemplate {
    /// Coxa length in m (coxa axis to femur axis, horizontal).
    pub coxa_length: f64,
    /// Femur length in m (femur axis to tibia axis).
    pub femur_length: f64,
    /// Tibia length in m (tibia axis to the foot tip).
    pub tibia_length: f64,
    /// Foot (rubber tip) radius in m.
    pub foot_radius: f64,
    /// Coxa link mass in kg (servo included).
    pub coxa_mass: f64,
    /// Femur link mass in kg.
    pub femur_mass: f64,
    /// Tibia link mass in kg (without the foot).
    pub tibia_mass: f64,
    /// Foot mass in kg.
    pub foot_mass: f64,
    /// Coxa joint limits in rad.
    pub coxa_limits: [f64; 2],
    /// Femur joint limits in rad.
    pub femur_limits: [f64; 2],
    /// Tibia joint limits in rad.
    pub tibia_limits: [f64; 2],
    /// Viscous joint damping at the output beyond the motor back-EMF, N·m·s/rad.
    pub joint_damping: f64,
}

/// One leg: where it is mounted and which tripod it belongs to.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegMount {
    /// Short name ("LF", "LM", ...).
    pub name: String,
    /// Coxa joint position in the body frame, m.
    pub mount_in_body: [f64; 3],
    /// Leg frame yaw about body z, rad.
    pub mount_yaw: f64,
    /// Tripod group (0 swings with the reference leg, 1 half a cycle later).
    pub tripod_group: u8,
    /// Dynamixel IDs of the leg's `[coxa, femur, tibia]` servos on a real bus. When no leg
    /// gives them, leg `l`'s servos are numbered `3l + 1, 3l + 2, 3l + 3`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub servo_ids: Option<[u8; 3]>,
    /// Per joint, +1 if the servo's position register grows with our joint angle (the sign
    /// conventions of [`crate::kinematics`]), −1 if it is mounted the other way round.
    #[serde(default = "same_directions")]
    pub servo_directions: [i8; 3],
    /// Per joint, the joint angle at the servo's register centre, degrees, in the conventions
    /// of [`crate::kinematics`] (the horn's mounting offset; default 0).
    #[serde(default)]
    pub servo_offsets_deg: [f64; 3],
}

fn same_directions() -> [i8; 3] {
    [1, 1, 1]
}

/// One servo on the bus: which joint it drives and how its register maps to the joint angle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoChannel {
    /// Dynamixel ID.
    pub id: u8,
    /// Leg index.
    pub leg: usize,
    /// Joint within the leg (0 coxa, 1 femur, 2 tibia).
    pub joint: usize,
    /// +1 or −1, see [`LegMount::servo_directions`].
    pub direction: i8,
    /// The joint angle at the register centre, rad ([`LegMount::servo_offsets_deg`]).
    pub offset_rad: f64,
}

/// Every joint's servo, in joint order (`3 · leg + joint`), with the register ↔ angle
/// conversion of the robot's servo type.
///
/// A position register value `u` (0 … `position_units` − 1, centre `position_units / 2`)
/// means the joint angle `q = offset + direction · (u − centre) · rad_per_unit`; a goal angle
/// is rounded to the nearest register value and clamped to the range.
#[derive(Clone, Debug, PartialEq)]
pub struct ServoMap {
    channels: Vec<ServoChannel>,
    rad_per_unit: f64,
    position_units: u32,
}

impl ServoMap {
    /// All channels, in joint order.
    pub fn channels(&self) -> &[ServoChannel] {
        &self.channels
    }

    /// The channel of servo `id`.
    pub fn by_id(&self, id: u8) -> Option<&ServoChannel> {
        self.channels.iter().find(|c| c.id == id)
    }

    /// The channel of a joint.
    pub fn of_joint(&self, leg: usize, joint: usize) -> Option<&ServoChannel> {
        self.channels.get(3 * leg + joint).filter(|_| joint < 3)
    }

    /// Radians per register unit.
    pub fn rad_per_unit(&self) -> f64 {
        self.rad_per_unit
    }

    fn centre(&self) -> f64 {
        f64::from(self.position_units) / 2.0
    }

    /// Joint angle (rad) → position register value, rounded and clamped to the range
    /// (the centre for a NaN).
    pub fn angle_to_units(&self, channel: &ServoChannel, angle_rad: f64) -> u16 {
        let u = self.angle_to_fractional_units(channel, angle_rad).round();
        let max = f64::from(self.position_units.saturating_sub(1));
        if u.is_nan() {
            self.centre() as u16
        } else {
            u.clamp(0.0, max) as u16
        }
    }

    /// Position register value → joint angle, rad.
    pub fn units_to_angle(&self, channel: &ServoChannel, units: f64) -> f64 {
        channel.offset_rad
            + f64::from(channel.direction) * (units - self.centre()) * self.rad_per_unit
    }

    /// Joint angle → register units, unrounded (a simulator reporting a true angle).
    pub fn angle_to_fractional_units(&self, channel: &ServoChannel, angle_rad: f64) -> f64 {
        f64::from(channel.direction) * (angle_rad - channel.offset_rad) / self.rad_per_unit
            + self.centre()
    }

    /// A load (or speed) the servo reports in its own rotation sense → the joint's sense.
    pub fn to_joint_sense(&self, channel: &ServoChannel, value: f64) -> f64 {
        f64::from(channel.direction) * value
    }
}

/// The neutral stance the gait sweeps the feet through.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StanceDescription {
    /// Horizontal distance coxa joint → foot tip, m.
    pub foot_reach: f64,
    /// Foot tip depth below the coxa joint, m (positive down).
    pub foot_depth: f64,
    /// Largest coxa excursion from its neutral angle, rad (keeps neighbouring legs apart).
    pub max_coxa_excursion: f64,
}

/// A whole robot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotDescription {
    /// Human-readable name.
    pub name: String,
    /// The chassis.
    pub body: BodyDescription,
    /// The servo type of every joint.
    pub servo: ServoDescription,
    /// Dimensions shared by all legs.
    pub leg_template: LegTemplate,
    /// The legs, in workspace order (leg 0 is the reference leg, front-left).
    pub legs: Vec<LegMount>,
    /// Neutral stance.
    pub stance: StanceDescription,
}

impl RobotDescription {
    /// The built-in PhantomX AX Mark II.
    pub fn phantomx() -> Self {
        // The built-in file is part of the crate and covered by a test; fall back to a
        // programmatic copy would duplicate it, so a parse failure here is a build defect.
        match Self::from_toml_str(PHANTOMX_TOML, "phantomx.toml") {
            Ok(r) => r,
            Err(e) => unreachable!("built-in robot description is invalid: {e}"),
        }
    }

    /// Parse and validate a description. `origin` names the source in errors (a path).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, RobotError> {
        let robot: RobotDescription = toml::from_str(text).map_err(|source| RobotError::Parse {
            origin: origin.to_string(),
            source: Box::new(source),
        })?;
        robot.validate(origin)?;
        Ok(robot)
    }

    /// Check every physical quantity for sign and consistency.
    pub fn validate(&self, origin: &str) -> Result<(), RobotError> {
        let bad = |field: &str, value: f64, why: &str| {
            RobotError::Invalid(InvalidField::new(origin, field, value, why))
        };
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(field, v, "must be finite and > 0"))
            }
        };
        let non_negative = |field: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(bad(field, v, "must be finite and >= 0"))
            }
        };
        positive("body.mass", self.body.mass)?;
        for (i, h) in self.body.half_extents.iter().enumerate() {
            positive(&format!("body.half_extents[{i}]"), *h)?;
        }
        let s = &self.servo;
        positive("servo.stall_torque", s.stall_torque)?;
        positive("servo.stall_current", s.stall_current)?;
        positive("servo.no_load_speed", s.no_load_speed)?;
        positive("servo.gear_ratio", s.gear_ratio)?;
        non_negative("servo.mass", s.mass)?;
        non_negative("servo.idle_current", s.idle_current)?;
        positive("servo.position_range", s.position_range)?;
        positive("servo.position_units", f64::from(s.position_units))?;
        positive("servo.supply_voltage", s.supply_voltage)?;
        positive("servo.rotor_inertia_at_output", s.rotor_inertia_at_output)?;
        positive("servo.compliance_slope", f64::from(s.compliance_slope))?;
        non_negative("servo.return_delay", s.return_delay)?;
        let t = &self.leg_template;
        positive("leg_template.coxa_length", t.coxa_length)?;
        positive("leg_template.femur_length", t.femur_length)?;
        positive("leg_template.tibia_length", t.tibia_length)?;
        positive("leg_template.foot_radius", t.foot_radius)?;
        positive("leg_template.coxa_mass", t.coxa_mass)?;
        positive("leg_template.femur_mass", t.femur_mass)?;
        positive("leg_template.tibia_mass", t.tibia_mass)?;
        positive("leg_template.foot_mass", t.foot_mass)?;
        non_negative("leg_template.joint_damping", t.joint_damping)?;
        if t.foot_radius >= t.tibia_length {
            return Err(bad(
                "leg_template.foot_radius",
                t.foot_radius,
                "must be smaller than tibia_length",
            ));
        }
        for (name, l) in [
            ("leg_template.coxa_limits", t.coxa_limits),
            ("leg_template.femur_limits", t.femur_limits),
            ("leg_template.tibia_limits", t.tibia_limits),
        ] {
            if !(l[0].is_finite() && l[1].is_finite() && l[0] < l[1]) {
                return Err(bad(name, l[0], "must be finite with lower < upper"));
            }
        }
        if self.legs.is_empty() {
            return Err(bad("legs", 0.0, "at least one leg is required"));
        }
        for (i, leg) in self.legs.iter().enumerate() {
            for (k, c) in leg.mount_in_body.iter().enumerate() {
                if !c.is_finite() {
                    return Err(bad(
                        &format!("legs[{i}].mount_in_body[{k}]"),
                        *c,
                        "must be finite",
                    ));
                }
            }
            if !leg.mount_yaw.is_finite() {
                return Err(bad(
                    &format!("legs[{i}].mount_yaw"),
                    leg.mount_yaw,
                    "must be finite",
                ));
            }
            for (k, d) in leg.servo_directions.iter().enumerate() {
                if d.abs() != 1 {
                    return Err(bad(
                        &format!("legs[{i}].servo_directions[{k}]"),
                        f64::from(*d),
                        "must be 1 or -1",
                    ));
                }
            }
            for (k, o) in leg.servo_offsets_deg.iter().enumerate() {
                if !(o.is_finite() && o.abs() <= 150.0) {
                    return Err(bad(
                        &format!("legs[{i}].servo_offsets_deg[{k}]"),
                        *o,
                        "must be within ±150° (half the register's range)",
                    ));
                }
            }
            if leg.tripod_group > 1 {
                return Err(bad(
                    &format!("legs[{i}].tripod_group"),
                    f64::from(leg.tripod_group),
                    "must be 0 or 1",
                ));
            }
        }
        let given = self.legs.iter().filter(|l| l.servo_ids.is_some()).count();
        if given != 0 && given != self.legs.len() {
            let missing = self
                .legs
                .iter()
                .position(|l| l.servo_ids.is_none())
                .unwrap_or(0);
            return Err(bad(
                &format!("legs[{missing}].servo_ids"),
                0.0,
                "give servo_ids for every leg or for none",
            ));
        }
        let map = self.servo_map();
        for (k, c) in map.channels.iter().enumerate() {
            let field = format!("legs[{}].servo_ids[{}]", c.leg, c.joint);
            if c.id > 253 {
                return Err(bad(&field, f64::from(c.id), "Dynamixel IDs are 0–253"));
            }
            if map.channels[..k].iter().any(|o| o.id == c.id) {
                return Err(bad(&field, f64::from(c.id), "ID used by another joint"));
            }
        }
        positive("stance.foot_reach", self.stance.foot_reach)?;
        positive("stance.foot_depth", self.stance.foot_depth)?;
        positive("stance.max_coxa_excursion", self.stance.max_coxa_excursion)?;
        // The neutral stance must be reachable by every leg.
        let geometry = self.leg_geometry();
        let neutral = [self.stance.foot_reach, 0.0, -self.stance.foot_depth];
        if let Err(source) = geometry.inverse(neutral) {
            return Err(RobotError::Unreachable {
                origin: origin.to_string(),
                field: "stance".to_string(),
                source,
            });
        }
        Ok(())
    }

    /// Number of legs.
    pub fn num_legs(&self) -> usize {
        self.legs.len()
    }

    /// The servo of every joint on a Dynamixel bus (IDs, mounting directions, register ↔
    /// angle conversion).
    pub fn servo_map(&self) -> ServoMap {
        let channels = self
            .legs
            .iter()
            .enumerate()
            .flat_map(|(leg, m)| {
                (0..3).map(move |joint| ServoChannel {
                    id: m
                        .servo_ids
                        .map_or((3 * leg + joint + 1).min(255) as u8, |ids| ids[joint]),
                    leg,
                    joint,
                    direction: m.servo_directions[joint],
                    offset_rad: m.servo_offsets_deg[joint].to_radians(),
                })
            })
            .collect();
        ServoMap {
            channels,
            rad_per_unit: self.servo.rad_per_unit(),
            position_units: self.servo.position_units,
        }
    }

    /// Number of joints (three per leg).
    pub fn num_joints(&self) -> usize {
        3 * self.legs.len()
    }

    /// Leg kinematics (shared by all legs).
    pub fn leg_geometry(&self) -> LegGeometry {
        let t = &self.leg_template;
        LegGeometry {
            coxa_length: t.coxa_length,
            femur_length: t.femur_length,
            tibia_length: t.tibia_length,
            limits: [t.coxa_limits, t.femur_limits, t.tibia_limits],
        }
    }

    /// Mass of one leg in kg: its coxa, femur and tibia links and its foot.
    pub fn leg_mass(&self) -> f64 {
        let t = &self.leg_template;
        t.coxa_mass + t.femur_mass + t.tibia_mass + t.foot_mass
    }

    /// Total mass in kg (body plus all leg links and feet).
    pub fn total_mass(&self) -> f64 {
        self.body.mass + self.legs.len() as f64 * self.leg_mass()
    }

    /// Neutral foot position of leg `leg` in the body frame, m.
    pub fn neutral_foot_in_body(&self, leg: usize) -> [f64; 3] {
        let m = &self.legs[leg];
        let (s, c) = m.mount_yaw.sin_cos();
        let r = self.stance.foot_reach;
        [
            m.mount_in_body[0] + c * r,
            m.mount_in_body[1] + s * r,
            m.mount_in_body[2] - self.stance.foot_depth,
        ]
    }

    /// A point given in the body frame, expressed in leg `leg`'s frame.
    pub fn body_to_leg(&self, leg: usize, p_in_body: [f64; 3]) -> [f64; 3] {
        let m = &self.legs[leg];
        let (s, c) = m.mount_yaw.sin_cos();
        let d = [
            p_in_body[0] - m.mount_in_body[0],
            p_in_body[1] - m.mount_in_body[1],
            p_in_body[2] - m.mount_in_body[2],
        ];
        [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]]
    }

    /// A point given in leg `leg`'s frame, expressed in the body frame.
    pub fn leg_to_body(&self, leg: usize, p_in_leg: [f64; 3]) -> [f64; 3] {
        let m = &self.legs[leg];
        let (s, c) = m.mount_yaw.sin_cos();
        [
            m.mount_in_body[0] + c * p_in_leg[0] - s * p_in_leg[1],
            m.mount_in_body[1] + s * p_in_leg[0] + c * p_in_leg[1],
            m.mount_in_body[2] + p_in_leg[2],
        ]
    }
}
