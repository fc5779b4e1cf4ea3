//! The AX-12A (and AX-12, AX-12+) control table, and typed conversions between its raw values
//! and SI units.
//!
//! Facts from the ROBOTIS e-manual (AX-12/AX-12+/AX-12A page and Protocol 1.0 page):
//! 254 : 1 gear ratio, stall torque 1.5 N·m at 12 V and 1.5 A, no-load speed 59 rpm at 12 V,
//! 9–12 V supply (11.1 V recommended), 0–300° position range in 1024 steps ("0.29°" per step),
//! 7 843 bit/s to 1 Mbit/s, model number 12, factory baud register 1 (1 Mbit/s), return delay
//! register 250 (500 µs), status return level 2. Multi-byte registers are little-endian (low
//! byte at the lower address).
//!
//! # Directions and zero
//!
//! Position 0 is the clockwise end and 1023 the counter-clockwise end of the 300° range seen
//! from the horn side; 512 is the centre (150°). Speeds and loads carry their direction in bit
//! 10: values 0–1023 are counter-clockwise, 1024–2047 clockwise (1024 is a clockwise zero). This
//! module maps counter-clockwise to **positive** radians, rad/s and N·m throughout, so that a
//! positive speed increases the position.
//!
//! # Load
//!
//! Present Load is a 10-bit magnitude, "about 0.1 %" of the maximum torque per unit, plus the
//! direction bit. terrastride takes 1023 as 100 % of the 1.5 N·m stall torque, so one unit is
//! 1.466 mN·m; the e-manual's 0.1 % would make it 1.5 mN·m, 2.3 %
//! more. The e-manual warns that the value is inferred from the motor drive, not measured by a
//! torque sensor: good for direction and relative size, not for weighing.

use thiserror::Error;

/// Model number the AX-12, AX-12+ and AX-12A report at address 0.
pub const MODEL_NUMBER: u16 = 12;
/// The register units, defined once for every crate in `terrastride-units`.
pub use terrastride_units::ax12::{
    DIRECTION_BIT, POSITION_RANGE_DEG, POSITION_UNIT_RAD, RAW_MAX, STALL_TORQUE_NM, TORQUE_UNIT_NM,
};
/// Stall current at 12 V (A).
pub const STALL_CURRENT_A: f64 = 1.5;
/// No-load speed at 12 V (rpm).
pub const NO_LOAD_SPEED_RPM: f64 = 59.0;
/// No-load speed at 12 V (rad/s): 59 rpm = 6.18 rad/s.
pub const NO_LOAD_SPEED_RAD_S: f64 = NO_LOAD_SPEED_RPM * RPM_TO_RAD_S;
/// Gear ratio.
pub const GEAR_RATIO: f64 = 254.0;
/// Raw position of the centre of the range (150°).
pub const POSITION_CENTER: u16 = terrastride_units::ax12::POSITION_CENTRE;
/// One speed step (Moving Speed, Present Speed in joint mode) in rpm: "about 0.111 rpm".
pub const SPEED_UNIT_RPM: f64 = 0.111;
/// One speed step in rad/s: 0.111 rpm = 11.6 mrad/s.
pub const SPEED_UNIT_RAD_S: f64 = SPEED_UNIT_RPM * RPM_TO_RAD_S;
/// One Return Delay Time step: 2 µs.
pub const RETURN_DELAY_UNIT_US: u32 = 2;
/// Size of the control table in bytes (addresses 0–49).
pub const CONTROL_TABLE_LEN: usize = 50;
/// First address of the telemetry block read each poll: Present Position (36) to Present
/// Temperature (43), 8 bytes.
pub const TELEMETRY_ADDRESS: u8 = 36;
/// Length of the telemetry block (Present Position, Speed, Load, Voltage, Temperature).
pub const TELEMETRY_LEN: u8 = 8;

const RPM_TO_RAD_S: f64 = 2.0 * core::f64::consts::PI / 60.0;

/// Whether a register may be written.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Access {
    /// Read only.
    Read,
    /// Read and write.
    ReadWrite,
}

/// Where a register lives: EEPROM keeps its value across power cycles (and is locked by Lock,
/// address 47); RAM is reset at power-on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Area {
    /// Non-volatile, addresses 0–18.
    Eeprom,
    /// Volatile, addresses 24–49.
    Ram,
}

/// One entry of the control table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Register {
    /// Name as in the e-manual.
    pub name: &'static str,
    /// Address of its low byte.
    pub address: u8,
    /// Size in bytes (1 or 2, little-endian).
    pub size: u8,
    /// Read only, or read and write.
    pub access: Access,
    /// EEPROM or RAM.
    pub area: Area,
    /// Factory value, where the e-manual gives one.
    pub initial: Option<u16>,
    /// Unit of one raw step, as text, for reports.
    pub unit: &'static str,
}

impl Register {
    const fn new(
        name: &'static str,
        address: u8,
        size: u8,
        access: Access,
        area: Area,
        initial: Option<u16>,
        unit: &'static str,
    ) -> Self {
        Register {
            name,
            address,
            size,
            access,
            area,
            initial,
            unit,
        }
    }

    /// Whether `address` falls inside this register.
    pub const fn contains(&self, address: u8) -> bool {
        address >= self.address && address < self.address + self.size
    }
}

use Access::{Read as R, ReadWrite as RW};
use Area::{Eeprom, Ram};

/// Model Number (0, 2 bytes, R): 12 for the AX-12 family.
pub const MODEL_NUMBER_REG: Register =
    Register::new("Model Number", 0, 2, R, Eeprom, Some(12), "-");
/// Firmware Version (2, R).
pub const FIRMWARE_VERSION: Register =
    Register::new("Firmware Version", 2, 1, R, Eeprom, None, "-");
/// ID (3, RW): 0–253, factory 1.
pub const ID: Register = Register::new("ID", 3, 1, RW, Eeprom, Some(1), "-");
/// Baud Rate (4, RW): bit/s = 2 000 000 / (value + 1); factory 1 (1 Mbit/s).
pub const BAUD_RATE: Register =
    Register::new("Baud Rate", 4, 1, RW, Eeprom, Some(1), "see BaudRate");
/// Return Delay Time (5, RW): 2 µs per unit, 0–254; factory 250 (500 µs).
pub const RETURN_DELAY_TIME: Register =
    Register::new("Return Delay Time", 5, 1, RW, Eeprom, Some(250), "2 us");
/// CW Angle Limit (6, 2 bytes, RW): position units; factory 0.
pub const CW_ANGLE_LIMIT: Register =
    Register::new("CW Angle Limit", 6, 2, RW, Eeprom, Some(0), "0.293 deg");
/// CCW Angle Limit (8, 2 bytes, RW): position units; factory 1023. Both limits 0 = wheel mode.
pub const CCW_ANGLE_LIMIT: Register =
    Register::new("CCW Angle Limit", 8, 2, RW, Eeprom, Some(1023), "0.293 deg");
/// Temperature Limit (11, RW): °C; factory 70.
pub const TEMPERATURE_LIMIT: Register =
    Register::new("Temperature Limit", 11, 1, RW, Eeprom, Some(70), "1 degC");
/// Min Voltage Limit (12, RW): 0.1 V per unit; factory 60 (6.0 V).
pub const MIN_VOLTAGE_LIMIT: Register =
    Register::new("Min Voltage Limit", 12, 1, RW, Eeprom, Some(60), "0.1 V");
/// Max Voltage Limit (13, RW): 0.1 V per unit; factory 140 (14.0 V).
pub const MAX_VOLTAGE_LIMIT: Register =
    Register::new("Max Voltage Limit", 13, 1, RW, Eeprom, Some(140), "0.1 V");
/// Max Torque (14, 2 bytes, RW): 0–1023 of the stall torque; copied to Torque Limit at power-on.
pub const MAX_TORQUE: Register = Register::new(
    "Max Torque",
    14,
    2,
    RW,
    Eeprom,
    Some(1023),
    "1/1023 of 1.5 N.m",
);
/// Status Return Level (16, RW): 0 PING only, 1 PING and READ, 2 all; factory 2.
pub const STATUS_RETURN_LEVEL: Register =
    Register::new("Status Return Level", 16, 1, RW, Eeprom, Some(2), "-");
/// Alarm LED (17, RW): error bits that blink the LED; factory 36 (overheating, overload).
pub const ALARM_LED: Register =
    Register::new("Alarm LED", 17, 1, RW, Eeprom, Some(36), "error bits");
/// Shutdown (18, RW): error bits that turn torque off (Torque Limit becomes 0); factory 36.
pub const SHUTDOWN: Register = Register::new("Shutdown", 18, 1, RW, Eeprom, Some(36), "error bits");
/// Torque Enable (24, RW): 0 off, 1 on; factory 0.
pub const TORQUE_ENABLE: Register = Register::new("Torque Enable", 24, 1, RW, Ram, Some(0), "-");
/// LED (25, RW).
pub const LED: Register = Register::new("LED", 25, 1, RW, Ram, Some(0), "-");
/// CW Compliance Margin (26, RW): position units of dead band; factory 1.
pub const CW_COMPLIANCE_MARGIN: Register =
    Register::new("CW Compliance Margin", 26, 1, RW, Ram, Some(1), "0.293 deg");
/// CCW Compliance Margin (27, RW).
pub const CCW_COMPLIANCE_MARGIN: Register = Register::new(
    "CCW Compliance Margin",
    27,
    1,
    RW,
    Ram,
    Some(1),
    "0.293 deg",
);
/// CW Compliance Slope (28, RW): 7 steps, see [`ComplianceSlope`]; factory 32.
pub const CW_COMPLIANCE_SLOPE: Register =
    Register::new("CW Compliance Slope", 28, 1, RW, Ram, Some(32), "step");
/// CCW Compliance Slope (29, RW).
pub const CCW_COMPLIANCE_SLOPE: Register =
    Register::new("CCW Compliance Slope", 29, 1, RW, Ram, Some(32), "step");
/// Goal Position (30, 2 bytes, RW): 0–1023 over 300°.
pub const GOAL_POSITION: Register =
    Register::new("Goal Position", 30, 2, RW, Ram, None, "0.293 deg");
/// Moving Speed (32, 2 bytes, RW): 0–1023 at 0.111 rpm; 0 = as fast as the motor goes.
pub const MOVING_SPEED: Register = Register::new("Moving Speed", 32, 2, RW, Ram, None, "0.111 rpm");
/// Torque Limit (34, 2 bytes, RW): 0–1023 of the stall torque; set to Max Torque at power-on.
pub const TORQUE_LIMIT: Register = Register::new(
    "Torque Limit",
    34,
    2,
    RW,
    Ram,
    Some(1023),
    "1/1023 of 1.5 N.m",
);
/// Present Position (36, 2 bytes, R).
pub const PRESENT_POSITION: Register =
    Register::new("Present Position", 36, 2, R, Ram, None, "0.293 deg");
/// Present Speed (38, 2 bytes, R): magnitude 0.111 rpm, bit 10 = clockwise.
pub const PRESENT_SPEED: Register =
    Register::new("Present Speed", 38, 2, R, Ram, None, "0.111 rpm");
/// Present Load (40, 2 bytes, R): magnitude 1/1023 of stall torque, bit 10 = clockwise.
pub const PRESENT_LOAD: Register =
    Register::new("Present Load", 40, 2, R, Ram, None, "1/1023 of 1.5 N.m");
/// Present Voltage (42, R): 0.1 V per unit.
pub const PRESENT_VOLTAGE: Register =
    Register::new("Present Voltage", 42, 1, R, Ram, None, "0.1 V");
/// Present Temperature (43, R): °C.
pub const PRESENT_TEMPERATURE: Register =
    Register::new("Present Temperature", 43, 1, R, Ram, None, "1 degC");
/// Registered (44, R): 1 while a REG WRITE waits for ACTION.
pub const REGISTERED: Register = Register::new("Registered", 44, 1, R, Ram, Some(0), "-");
/// Moving (46, R): 1 while the goal has not been reached.
pub const MOVING: Register = Register::new("Moving", 46, 1, R, Ram, Some(0), "-");
/// Lock (47, RW): 1 locks the EEPROM area until power-off.
pub const LOCK: Register = Register::new("Lock", 47, 1, RW, Ram, Some(0), "-");
/// Punch (48, 2 bytes, RW): minimum drive current; 0x20–0x3FF, factory 32.
pub const PUNCH: Register = Register::new("Punch", 48, 2, RW, Ram, Some(32), "-");

/// The whole control table in address order (addresses 10, 19–23 and 45 are reserved).
pub const CONTROL_TABLE: [Register; 32] = [
    MODEL_NUMBER_REG,
    FIRMWARE_VERSION,
    ID,
    BAUD_RATE,
    RETURN_DELAY_TIME,
    CW_ANGLE_LIMIT,
    CCW_ANGLE_LIMIT,
    TEMPERATURE_LIMIT,
    MIN_VOLTAGE_LIMIT,
    MAX_VOLTAGE_LIMIT,
    MAX_TORQUE,
    STATUS_RETURN_LEVEL,
    ALARM_LED,
    SHUTDOWN,
    TORQUE_ENABLE,
    LED,
    CW_COMPLIANCE_MARGIN,
    CCW_COMPLIANCE_MARGIN,
    CW_COMPLIANCE_SLOPE,
    CCW_COMPLIANCE_SLOPE,
    GOAL_POSITION,
    MOVING_SPEED,
    TORQUE_LIMIT,
    PRESENT_POSITION,
    PRESENT_SPEED,
    PRESENT_LOAD,
    PRESENT_VOLTAGE,
    PRESENT_TEMPERATURE,
    REGISTERED,
    MOVING,
    LOCK,
    PUNCH,
];

/// The register that `address` belongs to, if any.
pub fn register_at(address: u8) -> Option<&'static Register> {
    CONTROL_TABLE.iter().find(|r| r.contains(address))
}

/// A raw value that does not convert.
#[derive(Clone, Copy, Debug, PartialEq, Error)]
pub enum ConversionError {
    /// A raw register value outside its range.
    #[error("raw value {raw} is outside 0..={max} for {register}")]
    RawOutOfRange {
        /// The register.
        register: &'static str,
        /// The raw value.
        raw: u16,
        /// Its largest legal value.
        max: u16,
    },
    /// A physical value outside what the register can express.
    #[error("{value} {unit} is outside {min}..={max} {unit} for {register}")]
    OutOfRange {
        /// The register.
        register: &'static str,
        /// The value asked for.
        value: f64,
        /// Smallest expressible value.
        min: f64,
        /// Largest expressible value.
        max: f64,
        /// Its unit.
        unit: &'static str,
    },
    /// NaN asked for.
    #[error("NaN is not a value for {register}")]
    NotANumber {
        /// The register.
        register: &'static str,
    },
}

fn check_finite(register: &'static str, x: f64) -> Result<(), ConversionError> {
    if x.is_nan() {
        Err(ConversionError::NotANumber { register })
    } else {
        Ok(())
    }
}

/// Round a non-negative value to the nearest integer in `0..=max` (no `f64::round` in `core`).
fn round_clamped(x: f64, max: u16) -> u16 {
    let r = (x + 0.5) as i64; // saturating cast; x >= 0 here
    r.clamp(0, i64::from(max)) as u16
}

fn signed_from_raw(raw: u16) -> i16 {
    terrastride_units::ax12::signed_steps(raw)
}

fn signed_to_raw(steps: f64) -> u16 {
    let mag = round_clamped(steps.abs(), RAW_MAX);
    if steps < 0.0 && mag > 0 {
        mag | DIRECTION_BIT
    } else {
        mag
    }
}

/// A position (Goal Position, Present Position, angle limits): 0–1023 over 0–300°.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Position(u16);

impl Position {
    /// The centre of the range, 512 (150°).
    pub const CENTER: Position = Position(POSITION_CENTER);

    /// From a raw register value.
    ///
    /// # Errors
    /// [`ConversionError::RawOutOfRange`] above 1023.
    pub const fn from_raw(raw: u16) -> Result<Self, ConversionError> {
        if raw > RAW_MAX {
            return Err(ConversionError::RawOutOfRange {
                register: "position",
                raw,
                max: RAW_MAX,
            });
        }
        Ok(Position(raw))
    }

    /// The raw value, 0–1023.
    pub const fn raw(self) -> u16 {
        self.0
    }

    /// Angle from the clockwise end, radians (0 to 5.236).
    pub fn radians(self) -> f64 {
        f64::from(self.0) * POSITION_UNIT_RAD
    }

    /// Angle from the centre (512), radians, counter-clockwise positive (−2.620 to +2.615).
    pub fn radians_from_center(self) -> f64 {
        (f64::from(self.0) - f64::from(POSITION_CENTER)) * POSITION_UNIT_RAD
    }

    /// The nearest position to `rad` radians from the clockwise end.
    ///
    /// # Errors
    /// [`ConversionError::OutOfRange`] outside 0–300° (beyond half a step), NaN.
    pub fn from_radians(rad: f64) -> Result<Self, ConversionError> {
        check_finite("position", rad)?;
        let steps = rad / POSITION_UNIT_RAD;
        if !(-0.5..=f64::from(RAW_MAX) + 0.5).contains(&steps) {
            return Err(ConversionError::OutOfRange {
                register: "position",
                value: rad,
                min: 0.0,
                max: f64::from(RAW_MAX) * POSITION_UNIT_RAD,
                unit: "rad",
            });
        }
        Ok(Position(round_clamped(steps.max(0.0), RAW_MAX)))
    }

    /// The nearest position to `rad` radians from the centre.
    ///
    /// # Errors
    /// As [`Position::from_radians`].
    pub fn from_radians_from_center(rad: f64) -> Result<Self, ConversionError> {
        Self::from_radians(rad + f64::from(POSITION_CENTER) * POSITION_UNIT_RAD)
    }

    /// The nearest position to `rad`, clamped into range (NaN gives the centre).
    pub fn saturating_from_radians(rad: f64) -> Self {
        if rad.is_nan() {
            return Position::CENTER;
        }
        Position(round_clamped((rad / POSITION_UNIT_RAD).max(0.0), RAW_MAX))
    }
}

/// Moving Speed in joint mode: 1–1023 at 0.111 rpm per unit; 0 means no speed control (as fast
/// as the motor goes, 59 rpm unloaded at 12 V). Values above 532 (59 rpm) ask for more than the
/// motor can do.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct MovingSpeed(u16);

impl MovingSpeed {
    /// No speed control.
    pub const UNLIMITED: MovingSpeed = MovingSpeed(0);

    /// From a raw register value.
    ///
    /// # Errors
    /// [`ConversionError::RawOutOfRange`] above 1023.
    pub const fn from_raw(raw: u16) -> Result<Self, ConversionError> {
        if raw > RAW_MAX {
            return Err(ConversionError::RawOutOfRange {
                register: "moving speed",
                raw,
                max: RAW_MAX,
            });
        }
        Ok(MovingSpeed(raw))
    }

    /// The raw value.
    pub const fn raw(self) -> u16 {
        self.0
    }

    /// The speed limit in rad/s, or `None` for 0 (no limit).
    pub fn limit_rad_s(self) -> Option<f64> {
        (self.0 != 0).then(|| f64::from(self.0) * SPEED_UNIT_RAD_S)
    }

    /// The speed the servo will move at, unloaded at 12 V: the limit, or the no-load speed when
    /// there is none or it is higher.
    pub fn effective_rad_s(self) -> f64 {
        match self.limit_rad_s() {
            Some(v) => v.min(NO_LOAD_SPEED_RAD_S),
            None => NO_LOAD_SPEED_RAD_S,
        }
    }

    /// The nearest raw speed to `rad_s` (> 0). Speeds that round to 0 become 1 (0 would mean
    /// "unlimited").
    ///
    /// # Errors
    /// [`ConversionError::OutOfRange`] for speeds ≤ 0 or above 1023 units (11.9 rad/s), NaN.
    pub fn from_rad_s(rad_s: f64) -> Result<Self, ConversionError> {
        check_finite("moving speed", rad_s)?;
        let steps = rad_s / SPEED_UNIT_RAD_S;
        if rad_s <= 0.0 || steps > f64::from(RAW_MAX) + 0.5 {
            return Err(ConversionError::OutOfRange {
                register: "moving speed",
                value: rad_s,
                min: SPEED_UNIT_RAD_S,
                max: f64::from(RAW_MAX) * SPEED_UNIT_RAD_S,
                unit: "rad/s",
            });
        }
        Ok(MovingSpeed(round_clamped(steps, RAW_MAX).max(1)))
    }
}

/// Present Speed in joint mode: magnitude 0–1023 at 0.111 rpm, bit 10 set = clockwise.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PresentSpeed(u16);

impl PresentSpeed {
    /// From a raw register value.
    ///
    /// # Errors
    /// [`ConversionError::RawOutOfRange`] above 2047 (bits 11–15 must be 0).
    pub const fn from_raw(raw: u16) -> Result<Self, ConversionError> {
        if raw > 2047 {
            return Err(ConversionError::RawOutOfRange {
                register: "present speed",
                raw,
                max: 2047,
            });
        }
        Ok(PresentSpeed(raw))
    }

    /// The raw value.
    pub const fn raw(self) -> u16 {
        self.0
    }

    /// Signed steps, counter-clockwise positive.
    pub fn steps(self) -> i16 {
        signed_from_raw(self.0)
    }

    /// Speed in rad/s, counter-clockwise positive.
    pub fn rad_s(self) -> f64 {
        f64::from(self.steps()) * SPEED_UNIT_RAD_S
    }

    /// The nearest raw value to `rad_s`, clamped to ±1023 units (NaN gives 0).
    pub fn saturating_from_rad_s(rad_s: f64) -> Self {
        if rad_s.is_nan() {
            return PresentSpeed(0);
        }
        PresentSpeed(signed_to_raw(rad_s / SPEED_UNIT_RAD_S))
    }
}

/// Present Load: magnitude 0–1023 of the 1.5 N·m stall torque, bit 10 set = clockwise.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Load(u16);

impl Load {
    /// From a raw register value.
    ///
    /// # Errors
    /// [`ConversionError::RawOutOfRange`] above 2047.
    pub const fn from_raw(raw: u16) -> Result<Self, ConversionError> {
        if raw > 2047 {
            return Err(ConversionError::RawOutOfRange {
                register: "present load",
                raw,
                max: 2047,
            });
        }
        Ok(Load(raw))
    }

    /// The raw value.
    pub const fn raw(self) -> u16 {
        self.0
    }

    /// Signed steps (−1023…1023), counter-clockwise positive.
    pub fn steps(self) -> i16 {
        signed_from_raw(self.0)
    }

    /// Signed fraction of the stall torque, −1…1.
    pub fn fraction(self) -> f64 {
        f64::from(self.steps()) / f64::from(RAW_MAX)
    }

    /// Signed load in N·m, counter-clockwise positive (−1.5…1.5).
    pub fn newton_metres(self) -> f64 {
        f64::from(self.steps()) * TORQUE_UNIT_NM
    }

    /// The nearest raw load to `nm`, clamped to ±1.5 N·m (NaN gives 0).
    pub fn saturating_from_newton_metres(nm: f64) -> Self {
        if nm.is_nan() {
            return Load(0);
        }
        Load(signed_to_raw(nm / TORQUE_UNIT_NM))
    }
}

/// Torque Limit or Max Torque: 0–1023 of the 1.5 N·m stall torque.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct TorqueLimit(u16);

impl TorqueLimit {
    /// Full torque (1023).
    pub const MAX: TorqueLimit = TorqueLimit(RAW_MAX);

    /// From a raw register value.
    ///
    /// # Errors
    /// [`ConversionError::RawOutOfRange`] above 1023.
    pub const fn from_raw(raw: u16) -> Result<Self, ConversionError> {
        if raw > RAW_MAX {
            return Err(ConversionError::RawOutOfRange {
                register: "torque limit",
                raw,
                max: RAW_MAX,
            });
        }
        Ok(TorqueLimit(raw))
    }

    /// The raw value.
    pub const fn raw(self) -> u16 {
        self.0
    }

    /// Fraction of the stall torque, 0…1.
    pub fn fraction(self) -> f64 {
        f64::from(self.0) / f64::from(RAW_MAX)
    }

    /// Limit in N·m (0…1.5).
    pub fn newton_metres(self) -> f64 {
        f64::from(self.0) * TORQUE_UNIT_NM
    }

    /// The nearest raw limit to `nm`.
    ///
    /// # Errors
    /// [`ConversionError::OutOfRange`] outside 0–1.5 N·m, NaN.
    pub fn from_newton_metres(nm: f64) -> Result<Self, ConversionError> {
        check_finite("torque limit", nm)?;
        let steps = nm / TORQUE_UNIT_NM;
        if !(-0.5..=f64::from(RAW_MAX) + 0.5).contains(&steps) {
            return Err(ConversionError::OutOfRange {
                register: "torque limit",
                value: nm,
                min: 0.0,
                max: STALL_TORQUE_NM,
                unit: "N.m",
            });
        }
        Ok(TorqueLimit(round_clamped(steps.max(0.0), RAW_MAX)))
    }
}

/// Compliance Margin (CW or CCW): a dead band around the goal, in position units (0–255), in
/// which the servo applies no torque.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ComplianceMargin(pub u8);

impl ComplianceMargin {
    /// The dead band in radians.
    pub fn radians(self) -> f64 {
        f64::from(self.0) * POSITION_UNIT_RAD
    }
}

/// Compliance Slope (CW or CCW): how gently the torque rises as the position error grows
/// toward the goal. The servo uses seven steps; any raw value stands for the representative
/// value of its step (e-manual):
///
/// | step | raw | used as |
/// | --- | --- | --- |
/// | 1 | 0–3 | 2 |
/// | 2 | 4–7 | 4 |
/// | 3 | 8–15 | 8 |
/// | 4 | 16–31 | 16 |
/// | 5 | 32–63 | 32 (factory) |
/// | 6 | 64–127 | 64 |
/// | 7 | 128–254 | 128 |
///
/// The torque ramps from the margin to full over about `representative` position units
/// (ROBOTIS's compliance figure), so a larger slope is a softer, more compliant joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ComplianceSlope(pub u8);

impl ComplianceSlope {
    /// The step, 1 (stiffest) to 7 (softest).
    pub fn step(self) -> u8 {
        match self.0 {
            0..=3 => 1,
            4..=7 => 2,
            8..=15 => 3,
            16..=31 => 4,
            32..=63 => 5,
            64..=127 => 6,
            _ => 7,
        }
    }

    /// The value the servo actually uses.
    pub fn representative(self) -> u8 {
        1 << self.step()
    }

    /// The position error (radians) over which the torque ramps up, taken as the
    /// representative value in position units.
    pub fn ramp_radians(self) -> f64 {
        f64::from(self.representative()) * POSITION_UNIT_RAD
    }
}

/// Present Voltage, or a voltage limit: 0.1 V per unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Voltage(pub u8);

impl Voltage {
    /// Volts.
    pub fn volts(self) -> f64 {
        f64::from(self.0) / 10.0
    }

    /// The nearest raw value to `v` volts, clamped to 0–25.5 V (NaN gives 0).
    pub fn saturating_from_volts(v: f64) -> Self {
        if v.is_nan() {
            return Voltage(0);
        }
        Voltage(round_clamped((v * 10.0).max(0.0), 255) as u8)
    }
}

/// Present Temperature, or the Temperature Limit: whole degrees Celsius.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Temperature(pub u8);

impl Temperature {
    /// Degrees Celsius.
    pub fn celsius(self) -> f64 {
        f64::from(self.0)
    }

    /// The nearest raw value to `c` °C, clamped to 0–255 (NaN gives 0).
    pub fn saturating_from_celsius(c: f64) -> Self {
        if c.is_nan() {
            return Temperature(0);
        }
        Temperature(round_clamped(c.max(0.0), 255) as u8)
    }
}

/// Return Delay Time: the servo waits 2 µs × value (0–254) after an instruction before it
/// answers. The factory 250 (500 µs) costs more bus time than the whole 14-byte telemetry reply
/// at 1 Mbit/s (140 µs); setting it to 0 is the first thing to do for a fast poll.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ReturnDelay(u8);

impl ReturnDelay {
    /// The factory setting, 250 (500 µs).
    pub const FACTORY: ReturnDelay = ReturnDelay(250);

    /// From a raw register value.
    ///
    /// # Errors
    /// [`ConversionError::RawOutOfRange`] for 255.
    pub const fn from_raw(raw: u8) -> Result<Self, ConversionError> {
        if raw > 254 {
            return Err(ConversionError::RawOutOfRange {
                register: "return delay time",
                raw: raw as u16,
                max: 254,
            });
        }
        Ok(ReturnDelay(raw))
    }

    /// The raw value.
    pub const fn raw(self) -> u8 {
        self.0
    }

    /// The delay in microseconds (0–508).
    pub const fn micros(self) -> u32 {
        self.0 as u32 * RETURN_DELAY_UNIT_US
    }

    /// The delay in seconds.
    pub fn seconds(self) -> f64 {
        f64::from(self.micros()) * 1e-6
    }

    /// The raw value for `us` microseconds, rounded down to the 2 µs grid.
    ///
    /// # Errors
    /// [`ConversionError::RawOutOfRange`] above 508 µs.
    pub fn from_micros(us: u32) -> Result<Self, ConversionError> {
        let raw = us / RETURN_DELAY_UNIT_US;
        if raw > 254 {
            return Err(ConversionError::RawOutOfRange {
                register: "return delay time",
                raw: raw.min(u32::from(u16::MAX)) as u16,
                max: 254,
            });
        }
        Ok(ReturnDelay(raw as u8))
    }
}

/// Baud Rate register: bit/s = 2 000 000 / (value + 1). Common values: 1 → 1 Mbit/s (factory
/// on the AX-12A), 3 → 500 000, 4 → 400 000, 7 → 250 000, 9 → 200 000, 16 → 117 647 (for
/// 115 200, −2.1 %), 34 → 57 143 (for 57 600, +0.8 %), 103 → 19 231, 207 → 9 615. The e-manual
/// allows up to 3 % mismatch between the two ends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct BaudRate(pub u8);

impl BaudRate {
    /// Largest mismatch between the nominal and the servo's rate the UART tolerates (3 %).
    pub const TOLERANCE: f64 = 0.03;

    /// The servo's exact rate in bit/s (2 000 000 / (value + 1)); value 0 gives 2 Mbit/s,
    /// which the AX-12A (1 Mbit/s at most) does not support.
    pub const fn bps(self) -> u32 {
        2_000_000 / (self.0 as u32 + 1)
    }

    /// The register value whose rate is nearest `bps`, if within [`BaudRate::TOLERANCE`].
    pub fn from_bps(bps: u32) -> Option<Self> {
        if bps == 0 {
            return None;
        }
        let raw = (2_000_000 + bps / 2) / bps; // value + 1, rounded
        let raw = raw.clamp(1, 256) - 1;
        let b = BaudRate(raw as u8);
        b.matches(bps).then_some(b)
    }

    /// Whether a controller at `bps` can talk to a servo set to this value (within 3 %).
    pub fn matches(self, bps: u32) -> bool {
        let own = f64::from(self.bps());
        let other = f64::from(bps);
        ((own - other) / other).abs() <= Self::TOLERANCE
    }
}

/// One poll of the telemetry block (addresses 36–43): position, speed, load, voltage,
/// temperature, converted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Telemetry {
    /// Present Position.
    pub position: Position,
    /// Present Speed.
    pub speed: PresentSpeed,
    /// Present Load.
    pub load: Load,
    /// Present Voltage.
    pub voltage: Voltage,
    /// Present Temperature.
    pub temperature: Temperature,
}

impl Telemetry {
    /// Parses the 8 bytes read from address 36.
    ///
    /// # Errors
    /// [`ConversionError::RawOutOfRange`] if a value has bits a real servo never sets.
    pub fn from_bytes(b: &[u8; 8]) -> Result<Self, ConversionError> {
        Ok(Telemetry {
            position: Position::from_raw(u16::from_le_bytes([b[0], b[1]]))?,
            speed: PresentSpeed::from_raw(u16::from_le_bytes([b[2], b[3]]))?,
            load: Load::from_raw(u16::from_le_bytes([b[4], b[5]]))?,
            voltage: Voltage(b[6]),
            temperature: Temperature(b[7]),
        })
    }

    /// The 8 bytes a servo sends for this telemetry.
    pub fn to_bytes(&self) -> [u8; 8] {
        let p = self.position.raw().to_le_bytes();
        let s = self.speed.raw().to_le_bytes();
        let l = self.load.raw().to_le_bytes();
        [
            p[0],
            p[1],
            s[0],
            s[1],
            l[0],
            l[1],
            self.voltage.0,
            self.temperature.0,
        ]
    }
}

/// The factory control table of an AX-12A with `id` and firmware `firmware`, as an emulator
/// starts it: EEPROM and RAM defaults, goal at the centre, nothing moving.
pub fn factory_table(id: u8, firmware: u8) -> [u8; CONTROL_TABLE_LEN] {
    let mut t = [0u8; CONTROL_TABLE_LEN];
    for r in CONTROL_TABLE.iter() {
        if let Some(v) = r.initial {
            let b = v.to_le_bytes();
            t[usize::from(r.address)] = b[0];
            if r.size == 2 {
                t[usize::from(r.address) + 1] = b[1];
            }
        }
    }
    t[usize::from(FIRMWARE_VERSION.address)] = firmware;
    t[usize::from(ID.address)] = id;
    let c = POSITION_CENTER.to_le_bytes();
    t[30] = c[0];
    t[31] = c[1];
    t[36] = c[0];
    t[37] = c[1];
    t
}
