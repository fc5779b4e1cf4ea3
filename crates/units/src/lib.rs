//! # terrastride-units
//!
//! The physical constants and hardware units that more than one layer of terrastride needs,
//! defined once: standard gravity (the cost of transport), and the AX-12A servo's register
//! units (the servo bus, the simulator's servo model, robot logs in register units, the
//! built-in PhantomX description). `no_std`, no allocator, no dependencies, so the lowest
//! layer and a microcontroller's codec can both use it.
//!
//! ```
//! use terrastride_units::ax12;
//!
//! // The centre of the position range is 150°, one unit 300°/1024.
//! assert_eq!(ax12::position_rad_from_centre(ax12::POSITION_CENTRE), Some(0.0));
//! let one = ax12::position_rad_from_centre(ax12::POSITION_CENTRE + 1).unwrap();
//! assert!((one - 300f64.to_radians() / 1024.0).abs() < 1e-15);
//! // Present Load 1023 + the direction bit: the full stall torque, clockwise (negative).
//! assert_eq!(ax12::load_nm(1023 | ax12::DIRECTION_BIT), Some(-ax12::STALL_TORQUE_NM));
//! assert_eq!(ax12::load_nm(2048), None);
//! ```
#![no_std]
#![warn(missing_docs)]

/// Standard gravity, m/s² (the cost of transport's g, paper Eq. 2).
pub const STANDARD_GRAVITY_M_PER_S2: f64 = 9.80665;

/// The AX-12A (and AX-12, AX-12+) register units, from the maker's e-manual.
///
/// Positions are 10-bit: 0 is the clockwise end and 1023 the counter-clockwise end of a 300°
/// range in 1024 steps, 512 the centre (150°), so one step is 300°/1024 = 0.293°. Loads,
/// torques and speeds are a 10-bit magnitude (0–1023 = 0–100 %) with the direction in bit 10
/// (set: clockwise). terrastride maps counter-clockwise to positive angles, speeds and
/// torques throughout.
pub mod ax12 {
    /// Angle covered by the position range, degrees.
    pub const POSITION_RANGE_DEG: f64 = 300.0;
    /// Position register steps over the range (values 0 … 1023).
    pub const POSITION_UNITS: u16 = 1024;
    /// Largest raw position, and the largest magnitude of a load, torque or speed value.
    pub const RAW_MAX: u16 = 1023;
    /// Raw position of the centre of the range (150°).
    pub const POSITION_CENTRE: u16 = 512;
    /// One position step, rad: 300°/1024 = 0.293° = 5.113 mrad.
    pub const POSITION_UNIT_RAD: f64 =
        POSITION_RANGE_DEG / POSITION_UNITS as f64 * core::f64::consts::PI / 180.0;
    /// Stall torque at 12 V and 1.5 A, N·m: 100 % (1023) of Present Load and Torque Limit.
    pub const STALL_TORQUE_NM: f64 = 1.5;
    /// One load or torque step, N·m: 1.5 N·m / 1023.
    pub const TORQUE_UNIT_NM: f64 = STALL_TORQUE_NM / RAW_MAX as f64;
    /// The direction bit of load and speed values: set for clockwise.
    pub const DIRECTION_BIT: u16 = 1 << 10;
    /// Largest raw load or speed value (magnitude 1023 with the direction bit).
    pub const SIGNED_RAW_MAX: u16 = DIRECTION_BIT | RAW_MAX;

    /// Signed steps of a load or speed value, counter-clockwise positive (−1023 … 1023);
    /// only the low 11 bits are read.
    pub const fn signed_steps(raw: u16) -> i16 {
        let magnitude = (raw & RAW_MAX) as i16;
        if raw & DIRECTION_BIT != 0 {
            -magnitude
        } else {
            magnitude
        }
    }

    /// Present Load `raw` in N·m, counter-clockwise positive; `None` above 2047.
    pub fn load_nm(raw: u16) -> Option<f64> {
        (raw <= SIGNED_RAW_MAX).then(|| f64::from(signed_steps(raw)) * TORQUE_UNIT_NM)
    }

    /// Position `raw` as the angle from the centre, rad, counter-clockwise positive; `None`
    /// above 1023.
    pub fn position_rad_from_centre(raw: u16) -> Option<f64> {
        (raw <= RAW_MAX).then(|| (f64::from(raw) - f64::from(POSITION_CENTRE)) * POSITION_UNIT_RAD)
    }
}
