//! The robot map: what each column (wide format) or each joint/kind pair (long format) of a
//! CSV log is, in which unit, and which joint's signal is the gait-phase reference.
//!
//! A map is a TOML file. Every field, with its unit and default:
//!
//! ```toml
//! name = "my quadruped"          # free text, shown in reports
//! format = "auto"                # "wide", "long" or "auto" (long if the header has the
//!                                # long columns, else wide)
//!
//! [time]
//! column = "time_s"              # the time column (both formats)
//! unit = "s"                     # "s", "ms", "us" or "ns"
//!
//! [long]                         # long format only (defaults shown)
//! joint_column = "joint"         # holds the joint names of [[joints]]
//! kind_column = "kind"           # holds one of the kind names below
//! value_column = "value"
//! load_kind = "load"
//! position_kind = "position"
//! goal_kind = "goal"
//! contact_kind = "contact"
//! speed_kind = "speed"
//!
//! [reference]                    # the gait-phase reference (paper §3.1)
//! joint = "FL_hip"               # a joint of [[joints]]
//! signal = "position"            # "goal" (noise-free) or "position" (measured)
//! forward = "increasing"         # does the forward (swing) sweep increase the angle?
//! forward_fraction = 0.5         # share of the period in the forward sweep
//! min_period_s = 0.2             # shortest and longest plausible gait period, s
//! max_period_s = 10.0
//!
//! [sections]                     # where every leg's foot lifts off and touches down,
//!                                # degrees of the leg's own phase (defaults: the paper's)
//! lift_off_deg = 0.0             # start of lift; any angle, −90 = 270
//! touchdown_deg = 180.0          # start of support; or instead give
//! # stance_share = 0.6           #   the share of the cycle on the ground
//!
//! [[legs]]                       # in leg order; the first is the reference leg
//! name = "FL"
//! offset_deg = 0.0               # the leg's phase offset in the gait, degrees [0, 360)
//! # lift_off_deg, touchdown_deg  # this leg's own sections, overriding [sections]
//!
//! [[joints]]
//! name = "FL_hip"                # unique; long format: the value in the joint column
//! leg = "FL"                     # a leg of [[legs]] (omitted on a joint that carries
//!                                # only the body's speed)
//! role = "coxa"                  # "coxa" (fore–aft swing: resistance, slippage),
//!                                # "femur" (lift: sinkage), "tibia", or "ignore"
//! load = { unit = "N·m" }        # the joint's signals; each optional, see below
//! position = { unit = "rad" }
//! goal = { unit = "rad" }
//! contact = { unit = "1" }       # the leg's foot contact: "1" (flag) or "N" (force);
//!                                # ROS 2 bags: `topic = "/FL_foot/wrench"` reads it from
//!                                # a geometry_msgs/msg/WrenchStamped (|force|, N)
//! # speed = { unit = "m/s" }     # the body's forward speed (on one joint of the map; a
//!                                # role = "ignore" joint named "body" reads best): "m/s",
//!                                # "mm/s" or "km/h"; adds the characteristics per metre
//!
//! [cleaning]
//! held_repeats = "keep"          # "keep" or "drop" a value equal to the signal's previous
//!                                # value (a sample-and-hold logger's repeats)
//! hold_s = 0.02                  # with "drop": a repeat at least this long after the
//!                                # signal's last delivered sample is a new reading (the
//!                                # servo's update period; default: every repeat is a copy)
//! max_backward_s = 1.0           # time going back by more than this is an error; less,
//!                                # the row is skipped and counted
//! gap_s = 0.5                    # intervals longer than this are counted as gaps
//!
//! [replay]
//! min_samples_per_section = 2    # a characteristic needs this many samples per section,
//! rate_aware = true              # or fewer where the log has few samples a cycle: at most
//!                                # half those the section's share of the cycle would get
//! ring_capacity = 262144         # load samples held until their cycle closes
//! plot = ["FL_hip", "FL_knee"]   # joints whose load is plotted against the gait phase
//!                                # (default: the reference leg's coxa and femur roles)
//! ```
//!
//! A signal table has `column` (wide format; default `"<joint>_<signal>"`, e.g.
//! `"FL_hip_load"`), `unit`, `scale` (default 1) and `zero` (default 0); the value in SI is
//! `factor(unit) · scale · (raw − zero)`. Load units: `"N·m"` (also `"N*m"`, `"Nm"`),
//! `"mN·m"` (also `"mNm"`), `"ax12"` (AX-12A Present Load register 0–2047, bit 10 =
//! clockwise, 1/1023 of 1.5 N·m). For a current-estimated torque in amperes give
//! `unit = "N·m"` and the torque constant as `scale` (N·m/A). Position units: `"rad"`,
//! `"mrad"`, `"deg"`, `"ax12"` (AX-12A position register 0–1023, `(u − 512) · 300°/1024`:
//! the unit the servo's manual and the rest of terrastride use). Only loads of joints with a role other than `ignore` are binned; only the reference
//! joint's reference signal is used for phase; positions and goals of other joints are
//! checked against the header and parsed, then not used.

use std::collections::{HashMap, HashSet};
use terrastride_units::ax12;

use serde::{Deserialize, Serialize};
use terrastride_core::phase::{LegSections, RecoveredPhaseConfig, SweepDirection};
use terrastride_core::telemetry::JointRole;

/// The built-in PhantomX AX Mark II map (TOML source): long format as written by
/// `terrastride walk --csv`, 6 legs × coxa/femur/tibia, reference the front-left coxa goal.
pub const PHANTOMX_MAP_TOML: &str = include_str!("../maps/phantomx.toml");

/// An example quadruped map (TOML source): wide format, 4 legs × abduction/hip/knee, loads
/// in N·m, the front-left hip's *measured* position as the reference.
pub const QUADRUPED_MAP_TOML: &str = include_str!("../maps/quadruped.toml");

/// The signals a joint can carry.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Signal {
    /// Joint load (torque), N·m.
    Load,
    /// Measured joint position, rad.
    Position,
    /// Goal (commanded) joint position, rad.
    Goal,
    /// The foot's ground contact of the joint's leg: a contact flag (1 on the ground, 0 in
    /// the air) or a foot force, N; the foot is on the ground where the value is above zero
    /// (set a force sensor's noise threshold as the signal's `zero`). Put it on any joint of the
    /// leg (a joint with `role = "ignore"` named after the foot reads best).
    Contact,
    /// The body's forward speed over the ground, m/s (odometry, a speed estimate): a signal
    /// of the robot, not of the joint, so at most one joint carries it (a joint with
    /// `role = "ignore"` named `body` reads best). With it, the characteristics are also
    /// given per metre walked.
    Speed,
}

impl Signal {
    /// All signals, in index order.
    pub const ALL: [Signal; 5] = [
        Signal::Load,
        Signal::Position,
        Signal::Goal,
        Signal::Contact,
        Signal::Speed,
    ];

    /// Number of signals.
    pub const COUNT: usize = Self::ALL.len();

    /// Index in [`Signal::ALL`].
    pub const fn index(self) -> usize {
        match self {
            Signal::Load => 0,
            Signal::Position => 1,
            Signal::Goal => 2,
            Signal::Contact => 3,
            Signal::Speed => 4,
        }
    }

    /// Lower-case name (also the default column suffix).
    pub const fn name(self) -> &'static str {
        match self {
            Signal::Load => "load",
            Signal::Position => "position",
            Signal::Goal => "goal",
            Signal::Contact => "contact",
            Signal::Speed => "speed",
        }
    }
}

/// Which CSV layout a log has.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// One row per instant: a time column and one column per signal (empty cell: no sample).
    Wide,
    /// One row per sample: time, joint name, kind, value.
    Long,
    /// Long if the header has the long columns, else wide.
    #[default]
    Auto,
}

impl Format {
    /// Lower-case name, as in the map file.
    pub fn name(self) -> &'static str {
        match self {
            Format::Wide => "wide",
            Format::Long => "long",
            Format::Auto => "auto",
        }
    }
}

/// What to do with a value equal to the same signal's previous one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HeldRepeats {
    /// Keep it (count it).
    #[default]
    Keep,
    /// Drop it as a sample-and-hold copy (count it).
    Drop,
}

/// How a raw cell becomes an SI value.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum Conversion {
    /// `factor · (raw − zero)`.
    Linear {
        /// Unit factor × scale.
        factor: f64,
        /// Raw zero.
        zero: f64,
    },
    /// AX-12A Present Load register (integer 0–2047) → N·m, then × scale.
    Ax12Load {
        /// Extra scale.
        scale: f64,
    },
    /// AX-12A position register (integer 0–1023) → rad from the centre, then × scale.
    Ax12Position {
        /// Extra scale.
        scale: f64,
    },
}

impl Conversion {
    /// The SI value of a raw cell, or `None` if the raw value is not valid for the unit
    /// (an AX-12A register that is not an integer in range).
    pub fn apply(&self, raw: f64) -> Option<f64> {
        match *self {
            Conversion::Linear { factor, zero } => Some(factor * (raw - zero)),
            Conversion::Ax12Load { scale } => {
                let r = ax12_integer(raw, ax12::SIGNED_RAW_MAX)?;
                Some(scale * ax12::load_nm(r)?)
            }
            Conversion::Ax12Position { scale } => {
                let r = ax12_integer(raw, ax12::RAW_MAX)?;
                Some(scale * ax12::position_rad_from_centre(r)?)
            }
        }
    }
}

fn ax12_integer(raw: f64, max: u16) -> Option<u16> {
    (raw.fract() == 0.0 && (0.0..=f64::from(max)).contains(&raw)).then_some(raw as u16)
}

/// One signal of one joint, resolved.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SignalMap {
    /// Wide format: the column name.
    pub column: String,
    /// ROS 2 bags, a contact signal only: the `geometry_msgs/msg/WrenchStamped` topic whose
    /// force magnitude is the foot's force (else the contact comes from the JointState's
    /// `effort` of the joint's name).
    pub topic: Option<String>,
    /// The unit as written in the map.
    pub unit: String,
    /// Raw → SI.
    pub conversion: Conversion,
}

/// One leg.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LegMap {
    /// Name.
    pub name: String,
    /// Phase offset in the gait, degrees in `[0, 360)`.
    pub offset_deg: f64,
    /// Where its foot lifts off and touches down in its own phase.
    pub sections: LegSections,
}

/// One joint, resolved.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct JointMap {
    /// Name (long format: the joint column's value).
    pub name: String,
    /// Leg index into [`RobotMap::legs`].
    pub leg: usize,
    /// The characteristic role, `None` for `ignore`.
    pub role: Option<JointRole>,
    /// Signals by [`Signal::index`].
    pub signals: [Option<SignalMap>; Signal::COUNT],
}

/// The gait-phase reference, resolved.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReferenceMap {
    /// Joint index into [`RobotMap::joints`].
    pub joint: usize,
    /// Goal or measured position.
    pub signal: Signal,
    /// The phase detector's tuning (history sized for logs up to 1 kHz).
    pub phase: RecoveredPhaseConfig,
}

/// Messy-log handling.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Cleaning {
    /// Keep or drop sample-and-hold repeats.
    pub held_repeats: HeldRepeats,
    /// With `drop`: a repeat that comes at least this long (s) after the signal's last
    /// delivered sample is a new reading of an unchanged value, not a copy (the servo's own
    /// update period; default: never, every repeat is a copy).
    pub hold_s: Option<f64>,
    /// Time going back by more than this (s) is an error; by less, the row is skipped.
    pub max_backward_s: f64,
    /// Intervals between rows longer than this (s) are counted as gaps.
    pub gap_s: f64,
}

impl Default for Cleaning {
    fn default() -> Self {
        Self {
            held_repeats: HeldRepeats::Keep,
            hold_s: None,
            max_backward_s: 1.0,
            gap_s: 0.5,
        }
    }
}

/// Long-format column and kind names.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LongColumns {
    /// The joint-name column.
    pub joint_column: String,
    /// The kind column.
    pub kind_column: String,
    /// The value column.
    pub value_column: String,
    /// Kind name of loads.
    pub load_kind: String,
    /// Kind name of measured positions.
    pub position_kind: String,
    /// Kind name of goal positions.
    pub goal_kind: String,
    /// Kind name of foot contacts.
    pub contact_kind: String,
    /// Kind name of the body's speed.
    pub speed_kind: String,
}

impl Default for LongColumns {
    fn default() -> Self {
        Self {
            joint_column: "joint".into(),
            kind_column: "kind".into(),
            value_column: "value".into(),
            load_kind: "load".into(),
            position_kind: "position".into(),
            goal_kind: "goal".into(),
            contact_kind: "contact".into(),
            speed_kind: "speed".into(),
        }
    }
}

impl LongColumns {
    /// The signal a kind name stands for.
    pub fn signal_of(&self, kind: &str) -> Option<Signal> {
        if kind == self.load_kind {
            Some(Signal::Load)
        } else if kind == self.position_kind {
            Some(Signal::Position)
        } else if kind == self.goal_kind {
            Some(Signal::Goal)
        } else if kind == self.contact_kind {
            Some(Signal::Contact)
        } else if kind == self.speed_kind {
            Some(Signal::Speed)
        } else {
            None
        }
    }

    /// The kind name of a signal.
    pub fn kind_of(&self, s: Signal) -> &str {
        match s {
            Signal::Load => &self.load_kind,
            Signal::Position => &self.position_kind,
            Signal::Goal => &self.goal_kind,
            Signal::Contact => &self.contact_kind,
            Signal::Speed => &self.speed_kind,
        }
    }
}

/// A validated robot map. See the [module documentation](self) for the file format.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RobotMap {
    /// Free text.
    pub name: String,
    /// Layout (possibly `Auto`).
    pub format: Format,
    /// Time column name.
    pub time_column: String,
    /// Seconds per time unit.
    pub time_factor_s: f64,
    /// The time unit as written.
    pub time_unit: String,
    /// Long-format names.
    pub long: LongColumns,
    /// Legs in order.
    pub legs: Vec<LegMap>,
    /// Joints in map order.
    pub joints: Vec<JointMap>,
    /// The gait-phase reference.
    pub reference: ReferenceMap,
    /// Messy-log handling.
    pub cleaning: Cleaning,
    /// Minimum samples per section for a characteristic.
    pub min_samples_per_section: u32,
    /// Whether that minimum follows the samples a cycle (the binner's `rate_aware`).
    pub rate_aware: bool,
    /// Binner ring capacity, samples.
    pub ring_capacity: usize,
    /// Joints plotted against the gait phase (indices into `joints`).
    pub plot: Vec<usize>,
}

/// A map that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    /// The file could not be read.
    #[error("{origin}: cannot read the map")]
    Io {
        /// Path.
        origin: String,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// Not valid TOML or not the map's schema.
    #[error("{origin}: not a valid robot map")]
    Parse {
        /// Path or name.
        origin: String,
        /// The parser's error (with line and column).
        #[source]
        source: Box<toml::de::Error>,
    },
    /// Valid TOML, inconsistent content.
    #[error("{origin}: {field}: {reason}")]
    Invalid {
        /// Path or name.
        origin: String,
        /// The offending field.
        field: String,
        /// Why.
        reason: String,
    },
}

// -- the file schema ---------------------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MapFile {
    name: String,
    #[serde(default)]
    format: Format,
    #[serde(default)]
    time: TimeFile,
    #[serde(default)]
    long: LongColumns,
    reference: ReferenceFile,
    legs: Vec<LegFile>,
    joints: Vec<JointFile>,
    #[serde(default)]
    cleaning: Cleaning,
    #[serde(default)]
    replay: ReplayFile,
    #[serde(default)]
    sections: SectionsFile,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct SectionsFile {
    lift_off_deg: Option<f64>,
    touchdown_deg: Option<f64>,
    stance_share: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct TimeFile {
    column: String,
    unit: String,
}

impl Default for TimeFile {
    fn default() -> Self {
        Self {
            column: "time_s".into(),
            unit: "s".into(),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ReferenceFile {
    joint: String,
    signal: Signal,
    forward: SweepDirection,
    #[serde(default = "half")]
    forward_fraction: f64,
    #[serde(default)]
    min_period_s: Option<f64>,
    #[serde(default)]
    max_period_s: Option<f64>,
}

fn half() -> f64 {
    0.5
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LegFile {
    name: String,
    offset_deg: f64,
    lift_off_deg: Option<f64>,
    touchdown_deg: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JointFile {
    name: String,
    leg: Option<String>,
    role: RoleFile,
    load: Option<SignalFile>,
    position: Option<SignalFile>,
    goal: Option<SignalFile>,
    contact: Option<SignalFile>,
    speed: Option<SignalFile>,
}

#[derive(Deserialize, Clone, Copy, PartialEq)]
#[serde(rename_all = "lowercase")]
enum RoleFile {
    Coxa,
    Femur,
    Tibia,
    Ignore,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SignalFile {
    column: Option<String>,
    topic: Option<String>,
    unit: Option<String>,
    #[serde(default = "one")]
    scale: f64,
    #[serde(default)]
    zero: f64,
}

fn one() -> f64 {
    1.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct ReplayFile {
    min_samples_per_section: u32,
    rate_aware: bool,
    ring_capacity: usize,
    plot: Option<Vec<String>>,
}

impl Default for ReplayFile {
    fn default() -> Self {
        Self {
            min_samples_per_section: 2,
            rate_aware: true,
            ring_capacity: 1 << 18,
            plot: None,
        }
    }
}

/// Samples of the reference wave kept for the turning-point fit: two periods of 10 s at
/// 1 kHz would need more, but two 3 s periods at 1 kHz fit (1 MiB).
const PHASE_HISTORY: usize = 1 << 16;

impl RobotMap {
    /// The built-in PhantomX map.
    pub fn phantomx() -> Self {
        match Self::from_toml_str(PHANTOMX_MAP_TOML, "builtin:phantomx") {
            Ok(m) => m,
            Err(e) => unreachable!("built-in PhantomX map is invalid: {e}"),
        }
    }

    /// The built-in quadruped example map.
    pub fn quadruped() -> Self {
        match Self::from_toml_str(QUADRUPED_MAP_TOML, "builtin:quadruped") {
            Ok(m) => m,
            Err(e) => unreachable!("built-in quadruped map is invalid: {e}"),
        }
    }

    /// A built-in map by name (`phantomx`, `quadruped`).
    pub fn builtin(name: &str) -> Option<Self> {
        match name {
            "phantomx" => Some(Self::phantomx()),
            "quadruped" => Some(Self::quadruped()),
            _ => None,
        }
    }

    /// Read and validate a map file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, MapError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| MapError::Io {
            origin: origin.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// Parse and validate a map; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, MapError> {
        let f: MapFile = toml::from_str(text).map_err(|source| MapError::Parse {
            origin: origin.to_string(),
            source: Box::new(source),
        })?;
        let bad = |field: &str, reason: String| MapError::Invalid {
            origin: origin.to_string(),
            field: field.to_string(),
            reason,
        };
        let time_factor_s = match f.time.unit.as_str() {
            "s" => 1.0,
            "ms" => 1e-3,
            "us" | "µs" => 1e-6,
            "ns" => 1e-9,
            u => {
                return Err(bad(
                    "time.unit",
                    format!("unknown unit {u:?} (s, ms, us, ns)"),
                ));
            }
        };
        if f.legs.is_empty() || f.legs.len() > 255 {
            return Err(bad("legs", format!("{} legs: need 1 to 255", f.legs.len())));
        }
        let sf = &f.sections;
        let default_sections = match (sf.lift_off_deg, sf.touchdown_deg, sf.stance_share) {
            (_, Some(_), Some(_)) => {
                return Err(bad(
                    "sections",
                    "give touchdown_deg or stance_share, not both".into(),
                ));
            }
            (l, None, Some(share)) => LegSections::from_stance(l.unwrap_or(0.0), share),
            (l, t, None) => LegSections::new(
                l.unwrap_or(LegSections::PAPER.lift_off_deg),
                t.unwrap_or(LegSections::PAPER.touchdown_deg),
            ),
        }
        .map_err(|e| bad("sections", e.to_string()))?;
        let mut legs = Vec::with_capacity(f.legs.len());
        let mut leg_index = HashMap::new();
        for (i, l) in f.legs.iter().enumerate() {
            if !(l.offset_deg.is_finite() && (0.0..360.0).contains(&l.offset_deg)) {
                return Err(bad(
                    &format!("legs[{i}].offset_deg"),
                    format!("{} is not in [0, 360)", l.offset_deg),
                ));
            }
            if leg_index.insert(l.name.clone(), i).is_some() {
                return Err(bad("legs", format!("leg {:?} given twice", l.name)));
            }
            let sections = LegSections::new(
                l.lift_off_deg.unwrap_or(default_sections.lift_off_deg),
                l.touchdown_deg.unwrap_or(default_sections.touchdown_deg),
            )
            .map_err(|e| bad(&format!("legs[{i}] ({})", l.name), e.to_string()))?;
            legs.push(LegMap {
                name: l.name.clone(),
                offset_deg: l.offset_deg,
                sections,
            });
        }
        let mut joints: Vec<JointMap> = Vec::with_capacity(f.joints.len());
        let mut joint_index = HashMap::new();
        let mut roles_taken = HashSet::new();
        let mut columns = HashSet::new();
        columns.insert(f.time.column.clone());
        for (i, j) in f.joints.iter().enumerate() {
            let field = |s: &str| format!("joints[{i}] ({}).{s}", j.name);
            // A joint of no leg carries the body's speed only; it is booked on the first leg.
            let leg = match &j.leg {
                Some(name) => *leg_index
                    .get(name)
                    .ok_or_else(|| bad(&field("leg"), format!("no leg named {name:?}")))?,
                None if j.role == RoleFile::Ignore
                    && j.speed.is_some()
                    && j.load.is_none()
                    && j.position.is_none()
                    && j.goal.is_none()
                    && j.contact.is_none() =>
                {
                    0
                }
                None => {
                    return Err(bad(
                        &field("leg"),
                        "missing: only a joint with role = \"ignore\" that carries the body's speed alone may have no leg".into(),
                    ));
                }
            };
            let role = match j.role {
                RoleFile::Coxa => Some(JointRole::Coxa),
                RoleFile::Femur => Some(JointRole::Femur),
                RoleFile::Tibia => Some(JointRole::Tibia),
                RoleFile::Ignore => None,
            };
            if let Some(r) = role {
                if !roles_taken.insert((leg, r)) {
                    return Err(bad(
                        &field("role"),
                        format!("leg {:?} has two {} joints", legs[leg].name, r.name()),
                    ));
                }
            }
            if joint_index.insert(j.name.clone(), i).is_some() {
                return Err(bad("joints", format!("joint {:?} given twice", j.name)));
            }
            let mut signals: [Option<SignalMap>; Signal::COUNT] = Default::default();
            for (sig, spec) in [
                (Signal::Load, &j.load),
                (Signal::Position, &j.position),
                (Signal::Goal, &j.goal),
                (Signal::Contact, &j.contact),
                (Signal::Speed, &j.speed),
            ] {
                let Some(spec) = spec else { continue };
                let fname = field(sig.name());
                let column = spec
                    .column
                    .clone()
                    .unwrap_or_else(|| format!("{}_{}", j.name, sig.name()));
                if !columns.insert(column.clone()) {
                    return Err(bad(&fname, format!("column {column:?} used twice")));
                }
                if !(spec.scale.is_finite() && spec.scale != 0.0 && spec.zero.is_finite()) {
                    return Err(bad(
                        &fname,
                        "scale must be finite and non-zero, zero finite".into(),
                    ));
                }
                let unit = spec.unit.clone().unwrap_or_else(|| match sig {
                    Signal::Load => "N·m".into(),
                    Signal::Contact => "1".into(),
                    Signal::Speed => "m/s".into(),
                    _ => "rad".into(),
                });
                let linear = |u: f64| Conversion::Linear {
                    factor: u * spec.scale,
                    zero: spec.zero,
                };
                let conversion = match (sig, unit.as_str()) {
                    (Signal::Load, "N·m" | "N*m" | "Nm" | "N m") => linear(1.0),
                    (Signal::Load, "mN·m" | "mN*m" | "mNm") => linear(1e-3),
                    (Signal::Load, "ax12") => Conversion::Ax12Load { scale: spec.scale },
                    (Signal::Position | Signal::Goal, "rad") => linear(1.0),
                    (Signal::Position | Signal::Goal, "mrad") => linear(1e-3),
                    (Signal::Position | Signal::Goal, "deg" | "°") => linear(1f64.to_radians()),
                    (Signal::Position | Signal::Goal, "ax12") => {
                        Conversion::Ax12Position { scale: spec.scale }
                    }
                    (Signal::Contact, "1" | "N") => linear(1.0),
                    (Signal::Speed, "m/s") => linear(1.0),
                    (Signal::Speed, "mm/s") => linear(1e-3),
                    (Signal::Speed, "km/h") => linear(1.0 / 3.6),
                    (_, u) => {
                        let known = match sig {
                            Signal::Load => "N·m, mN·m, ax12",
                            Signal::Contact => "1 (a contact flag), N (a foot force)",
                            Signal::Speed => "m/s, mm/s, km/h",
                            _ => "rad, mrad, deg, ax12",
                        };
                        return Err(bad(&fname, format!("unknown unit {u:?} ({known})")));
                    }
                };
                if spec.topic.is_some() && sig != Signal::Contact {
                    return Err(bad(
                        &fname,
                        "topic is for a contact signal (a ROS 2 bag's geometry_msgs/msg/WrenchStamped foot force)".into(),
                    ));
                }
                signals[sig.index()] = Some(SignalMap {
                    column,
                    topic: spec.topic.clone(),
                    unit,
                    conversion,
                });
            }
            if role.is_some() && signals[Signal::Load.index()].is_none() {
                return Err(bad(
                    &field("load"),
                    "a joint with a role needs a load signal (or role = \"ignore\")".into(),
                ));
            }
            joints.push(JointMap {
                name: j.name.clone(),
                leg,
                role,
                signals,
            });
        }
        let speed_joints: Vec<&str> = joints
            .iter()
            .filter(|j| j.signals[Signal::Speed.index()].is_some())
            .map(|j| j.name.as_str())
            .collect();
        if speed_joints.len() > 1 {
            return Err(bad(
                "joints",
                format!(
                    "the body's speed is on {} joints ({}): it is one signal of the robot, give it on one",
                    speed_joints.len(),
                    speed_joints.join(", ")
                ),
            ));
        }
        let r = &f.reference;
        let ref_joint = *joint_index
            .get(&r.joint)
            .ok_or_else(|| bad("reference.joint", format!("no joint named {:?}", r.joint)))?;
        if matches!(r.signal, Signal::Load | Signal::Contact | Signal::Speed) {
            return Err(bad(
                "reference.signal",
                "the reference is a position wave: \"goal\" or \"position\"".into(),
            ));
        }
        if joints[ref_joint].signals[r.signal.index()].is_none() {
            return Err(bad(
                "reference.signal",
                format!("joint {:?} has no {} signal", r.joint, r.signal.name()),
            ));
        }
        if !(r.forward_fraction > 0.0 && r.forward_fraction < 1.0) {
            return Err(bad(
                "reference.forward_fraction",
                format!("{} is not in (0, 1)", r.forward_fraction),
            ));
        }
        let mut phase = RecoveredPhaseConfig {
            forward: r.forward,
            forward_fraction: r.forward_fraction,
            history_capacity: PHASE_HISTORY,
            ..RecoveredPhaseConfig::default()
        };
        if let Some(v) = r.min_period_s {
            phase.min_period_s = v;
        }
        if let Some(v) = r.max_period_s {
            phase.max_period_s = v;
        }
        if !(phase.min_period_s > 0.0 && phase.max_period_s > phase.min_period_s) {
            return Err(bad(
                "reference",
                "need 0 < min_period_s < max_period_s".into(),
            ));
        }
        let c = &f.cleaning;
        if !(c.max_backward_s >= 0.0 && c.gap_s > 0.0 && c.hold_s.is_none_or(|h| h > 0.0)) {
            return Err(bad(
                "cleaning",
                "need max_backward_s >= 0, gap_s > 0 and hold_s > 0".into(),
            ));
        }
        let plot = match &f.replay.plot {
            Some(names) => names
                .iter()
                .map(|n| {
                    joint_index
                        .get(n)
                        .copied()
                        .ok_or_else(|| bad("replay.plot", format!("no joint named {n:?}")))
                })
                .collect::<Result<Vec<_>, _>>()?,
            None => {
                let leg = joints[ref_joint].leg;
                [JointRole::Coxa, JointRole::Femur]
                    .iter()
                    .filter_map(|&role| {
                        joints
                            .iter()
                            .position(|j| j.leg == leg && j.role == Some(role))
                    })
                    .collect()
            }
        };
        if f.replay.ring_capacity < 16 {
            return Err(bad("replay.ring_capacity", "at least 16".into()));
        }
        Ok(RobotMap {
            name: f.name,
            format: f.format,
            time_column: f.time.column,
            time_factor_s,
            time_unit: f.time.unit,
            long: f.long,
            legs,
            joints,
            reference: ReferenceMap {
                joint: ref_joint,
                signal: r.signal,
                phase,
            },
            cleaning: f.cleaning,
            min_samples_per_section: f.replay.min_samples_per_section.max(1),
            rate_aware: f.replay.rate_aware,
            ring_capacity: f.replay.ring_capacity,
            plot,
        })
    }

    /// Each leg's offset, degrees, in leg order (for the binner).
    pub fn leg_offsets_deg(&self) -> Vec<f64> {
        self.legs.iter().map(|l| l.offset_deg).collect()
    }

    /// Each leg's sections, in leg order (for the binner).
    pub fn leg_sections(&self) -> Vec<LegSections> {
        self.legs.iter().map(|l| l.sections).collect()
    }

    /// The joint that carries the body's speed, if any.
    pub fn speed_joint(&self) -> Option<usize> {
        self.joints
            .iter()
            .position(|j| j.signals[Signal::Speed.index()].is_some())
    }

    /// The joint with this name.
    pub fn joint_named(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }
}
