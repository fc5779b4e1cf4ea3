//! Dynamixel Protocol 1.0 for terrastride: drive a PhantomX AX hexapod's 18 AX-12A servos.
//!
//! The paper's robot is 18 AX-12A servos on one half-duplex TTL bus at up to
//! 1 Mbit/s, behind a USB2AX, a U2D2 or an ArbotiX-style controller. This crate is everything
//! terrastride needs to talk to them, in layers:
//!
//! - **Codec, sans-IO, `no_std`, no allocator** ([`protocol`], [`decoder`]): instruction packets
//!   (PING, READ, WRITE, REG WRITE, ACTION, RESET, SYNC WRITE), status packets with their error
//!   bits as a typed flag set ([`StatusError`]), the checksum, and an incremental decoder
//!   ([`Decoder`]) that takes bytes in any chunks, keeps at most one packet (259 bytes),
//!   resynchronises after garbage and never panics on any input.
//! - **AX-12A control table** ([`ax12`]): every register's address, size, access, area and
//!   factory value, and typed conversions of positions, speeds, loads, torque limits,
//!   compliance, voltage, temperature, return delay and baud rate to and from SI units.
//! - **Serial bus** (`bus`, feature `std`): a [`bus::Bus`] over any [`bus::Transport`]
//!   (a `serialport` port with default features off, so no libudev; or an in-memory duplex for
//!   tests), aware of the baud rate and the servos' return delay, with per-read timeouts,
//!   retries and statistics (reads, timeouts, checksum failures, per-servo rate achieved).
//! - **The robot as a `Plant`** (`plant`, feature `std`): [`plant::DxlPlant`] sync-writes
//!   the goals each control tick and polls present position and load round robin, so the
//!   same control loop that walks the simulator walks the real robot.
//! - **Emulator** (`emulator`, feature `std`, Unix): 18 AX-12A servos answering on a
//!   pseudo-terminal with the timing of the real bus, backed by a pluggable
//!   [`emulator::ServoBackend`], with injectable faults (silent servo, corrupted checksum, late
//!   reply, overload flag).
//!
//! # Why our own
//!
//! The Dynamixel crates on the Rust package registry did not fit (checked 2026-12): `dynamixel2` (0.9) speaks
//! only Protocol 2.0, which the AX-12A does not understand; `rustypot` (1.13) speaks 1.0 but
//! pulls in `clap`, `env_logger`, `signal-hook`, `paste`, `num_enum` and `proc-macro2` as
//! unconditional dependencies and offers a blocking `std` bus rather than a sans-IO codec; and
//! `dynamixel` (0.1.1) is an early, long-unreleased crate built on `serialport` 2 that supports
//! the MX-28 and M42 but not the AX series. The protocol is small (one page of the e-manual),
//! and owning it lets the codec be `no_std`, fuzzed, and shared with the emulator that tests
//! the bus.
//!
//! # Example
//!
//! Build a READ of the telemetry block, answer it as a servo would, and decode the answer in
//! two chunks with line noise in front:
//!
//! ```
//! use terrastride_dxl::ax12::{self, Load, Position, PresentSpeed, Telemetry, Temperature, Voltage};
//! use terrastride_dxl::{Decoder, InstructionPacket, StatusError, StatusPacket};
//!
//! let mut wire = [0u8; 64];
//! let read = InstructionPacket::read(3, ax12::TELEMETRY_ADDRESS, ax12::TELEMETRY_LEN);
//! let n = read.encode(&mut wire).unwrap();
//! assert_eq!(&wire[..n], &[0xFF, 0xFF, 0x03, 0x04, 0x02, 36, 8, 0xCA]);
//!
//! // The servo's answer: 512 (150°), turning clockwise at 10 units, 30 % load counter-clockwise.
//! let telemetry = Telemetry {
//!     position: Position::CENTER,
//!     speed: PresentSpeed::from_raw(1024 + 10).unwrap(),
//!     load: Load::saturating_from_newton_metres(0.45),
//!     voltage: Voltage(111),
//!     temperature: Temperature(38),
//! };
//! let status = StatusPacket::with_params(3, StatusError::empty(), &telemetry.to_bytes()).unwrap();
//! let mut reply = [0u8; 64];
//! reply[0] = 0x55; // noise
//! let m = 1 + status.encode(&mut reply[1..]).unwrap();
//!
//! let mut decoder = Decoder::new();
//! let mut got = Vec::new();
//! for chunk in [&reply[..5], &reply[5..m]] {
//!     for event in decoder.feed(chunk) {
//!         got.push(StatusPacket::from_frame(&event.unwrap()).unwrap());
//!     }
//! }
//! let t = Telemetry::from_bytes(got[0].params[..8].try_into().unwrap()).unwrap();
//! assert!((t.load.newton_metres() - 0.45).abs() < ax12::TORQUE_UNIT_NM);
//! assert!(t.speed.rad_s() < 0.0);
//! assert_eq!(t.voltage.volts(), 11.1);
//! ```
#![cfg_attr(not(feature = "std"), no_std)]
#![warn(missing_docs)]

pub mod ax12;
pub mod decoder;
pub mod protocol;

#[cfg(feature = "std")]
pub mod bus;
#[cfg(all(feature = "std", unix))]
pub mod emulator;
#[cfg(feature = "std")]
pub mod plant;

pub use decoder::{DecodeError, Decoder, DecoderStats};
pub use protocol::{
    BROADCAST_ID, CodecError, Frame, HEADER, Instruction, InstructionCode, InstructionPacket,
    MAX_ID, MAX_PACKET_LEN, MAX_PARAMS, MIN_PACKET_LEN, Params, StatusError, StatusPacket,
    SyncWrite, checksum, wire_time_us,
};
