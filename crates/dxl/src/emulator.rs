//! An emulated Dynamixel bus: AX-12A servos answering Protocol 1.0 on a pseudo-terminal (or any
//! [`Transport`]), with the real bus's timing and injectable faults.
//!
//! # What is emulated
//!
//! Each servo keeps a full 50-byte AX-12A control table ([`ax12::factory_table`]) and answers
//! PING, READ, WRITE, REG WRITE/ACTION, RESET and SYNC WRITE as the e-manual describes: status
//! return level (register 16), return delay time (register 5), angle-limit, range and
//! instruction errors, a checksum error for a corrupted instruction, ID changes, EEPROM lock, and
//! the Shutdown register (an error whose bit is set in register 18 — overload and overheating by
//! default — drops Torque Limit to 0, so the servo goes limp as a real one does). One liberty: a
//! RESET servo becomes ID 1 and, since the emulator keeps one servo per ID, replaces any other
//! ID 1 (a real bus would then have two servos answering as 1).
//!
//! Present position, speed, load, voltage and temperature come from a [`ServoBackend`]: the
//! emulator tells it each servo's goals when they are written, and asks it for the servo's state
//! when a READ touches the present registers. [`KinematicBackend`] is a first-order model good
//! enough to test a bus; `terrastride-sim`'s `bus_backend::SimServoBackend` implements the
//! trait with the simulated hexapod, so that loads come from a walking robot.
//!
//! # Timing
//!
//! A pseudo-terminal delivers bytes at once, so the emulator adds the wire: a reply is written
//! when its last byte would have arrived on a real bus,
//!
//! ```text
//! max(arrival, bus free) + instruction on the wire + return delay + reply on the wire
//! ```
//!
//! at the line's baud rate (read from the pty's termios, so it follows what the host set), and
//! the bus is busy until then. A servo whose Baud Rate register does not match the line within
//! 3 % hears only noise and stays silent, as on real hardware.
//!
//! # Faults
//!
//! [`ServoFaults`], per servo, at any time: silent (for good or for a while), a probability of a
//! corrupted checksum in each reply, a late reply, and a forced overload flag.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use thiserror::Error;

use crate::ax12::{
    self, BaudRate, ComplianceMargin, ComplianceSlope, Load, MovingSpeed, Position, PresentSpeed,
    Temperature, TorqueLimit, Voltage,
};
use crate::bus::Transport;
use crate::decoder::{DecodeError, Decoder};
use crate::protocol::{
    BROADCAST_ID, Frame, Instruction, InstructionPacket, MAX_PACKET_LEN, StatusError, StatusPacket,
    wire_time_us,
};

/// What the emulator tells a backend about one servo: its goals, as written to its control
/// table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoCommand {
    /// Torque Enable (24).
    pub torque_enabled: bool,
    /// Goal Position (30).
    pub goal: Position,
    /// Moving Speed (32).
    pub moving_speed: MovingSpeed,
    /// Torque Limit (34); 0 after a shutdown.
    pub torque_limit: TorqueLimit,
    /// CW Compliance Margin (26).
    pub cw_margin: ComplianceMargin,
    /// CCW Compliance Margin (27).
    pub ccw_margin: ComplianceMargin,
    /// CW Compliance Slope (28).
    pub cw_slope: ComplianceSlope,
    /// CCW Compliance Slope (29).
    pub ccw_slope: ComplianceSlope,
}

impl ServoCommand {
    fn from_table(t: &[u8; ax12::CONTROL_TABLE_LEN]) -> Self {
        let word = |a: usize| u16::from_le_bytes([t[a], t[a + 1]]);
        ServoCommand {
            torque_enabled: t[24] != 0,
            goal: Position::from_raw(word(30).min(ax12::RAW_MAX)).unwrap_or(Position::CENTER),
            moving_speed: MovingSpeed::from_raw(word(32).min(ax12::RAW_MAX))
                .unwrap_or(MovingSpeed::UNLIMITED),
            torque_limit: TorqueLimit::from_raw(word(34).min(ax12::RAW_MAX))
                .unwrap_or(TorqueLimit::MAX),
            cw_margin: ComplianceMargin(t[26]),
            ccw_margin: ComplianceMargin(t[27]),
            cw_slope: ComplianceSlope(t[28]),
            ccw_slope: ComplianceSlope(t[29]),
        }
    }
}

/// A servo's physical state, in SI units, counter-clockwise positive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoState {
    /// Angle from the clockwise end of the range, radians (0 to 5.236).
    pub position_rad: f64,
    /// Angular speed, rad/s.
    pub speed_rad_s: f64,
    /// Load on the output shaft, N·m (±1.5 at most is reported).
    pub load_nm: f64,
    /// Supply voltage, V.
    pub voltage_v: f64,
    /// Internal temperature, °C.
    pub temperature_c: f64,
    /// Whether the servo cannot hold its load (raises the overload flag).
    pub overloaded: bool,
}

/// The physics behind emulated servos.
///
/// Times are seconds since the emulator started and never decrease. `state` is called for a
/// servo only when a READ touches its present registers, so a backend should integrate over
/// the time since the last call (or keep its own clock, as the simulator's does).
pub trait ServoBackend: Send + 'static {
    /// Servo `id`'s goals were written (or its torque was switched) at `t_s`.
    fn command(&mut self, id: u8, command: &ServoCommand, t_s: f64);
    /// Servo `id`'s state at `t_s`.
    fn state(&mut self, id: u8, t_s: f64) -> ServoState;
}

#[derive(Clone, Copy, Debug)]
struct KinServo {
    position_rad: f64,
    speed_rad_s: f64,
    t_s: f64,
    command: Option<ServoCommand>,
}

/// A first-order servo model: each servo moves toward its goal with time constant
/// [`KinematicBackend::time_constant_s`], never faster than its Moving Speed (or the 59 rpm
/// no-load speed), and reports a load proportional to the tracking error
/// ([`KinematicBackend::stiffness_nm_per_rad`]), clipped to its torque limit. With torque off
/// it stays where it is and reports no load.
#[derive(Clone, Debug)]
pub struct KinematicBackend {
    servos: BTreeMap<u8, KinServo>,
    /// Time constant of the approach to the goal, s (default 0.05).
    pub time_constant_s: f64,
    /// Load per radian of tracking error, N·m/rad (default 8, the PhantomX reference's servo
    /// stiffness).
    pub stiffness_nm_per_rad: f64,
    /// Supply voltage reported, V (default 11.1).
    pub supply_v: f64,
    /// Temperature reported, °C (default 35).
    pub temperature_c: f64,
}

impl KinematicBackend {
    /// The default model; every servo starts at the centre (150°).
    pub fn new() -> Self {
        KinematicBackend {
            servos: BTreeMap::new(),
            time_constant_s: 0.05,
            stiffness_nm_per_rad: 8.0,
            supply_v: 11.1,
            temperature_c: 35.0,
        }
    }

    fn servo(&mut self, id: u8, t_s: f64) -> &mut KinServo {
        self.servos.entry(id).or_insert(KinServo {
            position_rad: Position::CENTER.radians(),
            speed_rad_s: 0.0,
            t_s,
            command: None,
        })
    }

    fn advance(s: &mut KinServo, tau: f64, t_s: f64) {
        let Some(cmd) = s.command else {
            s.t_s = t_s;
            return;
        };
        let mut remaining = (t_s - s.t_s).clamp(0.0, 10.0);
        s.t_s = t_s;
        if !cmd.torque_enabled || cmd.torque_limit.raw() == 0 {
            s.speed_rad_s = 0.0;
            return;
        }
        let goal = cmd.goal.radians();
        let vmax = cmd.moving_speed.effective_rad_s();
        let tau = tau.max(1e-4);
        let mut v = s.speed_rad_s;
        while remaining > 0.0 {
            let dt = remaining.min(1e-3);
            v = ((goal - s.position_rad) / tau).clamp(-vmax, vmax);
            s.position_rad += v * dt;
            remaining -= dt;
        }
        s.speed_rad_s = v;
    }
}

impl Default for KinematicBackend {
    fn default() -> Self {
        KinematicBackend::new()
    }
}

impl ServoBackend for KinematicBackend {
    fn command(&mut self, id: u8, command: &ServoCommand, t_s: f64) {
        let tau = self.time_constant_s;
        let s = self.servo(id, t_s);
        Self::advance(s, tau, t_s);
        s.command = Some(*command);
    }

    fn state(&mut self, id: u8, t_s: f64) -> ServoState {
        let (tau, k, v, c) = (
            self.time_constant_s,
            self.stiffness_nm_per_rad,
            self.supply_v,
            self.temperature_c,
        );
        let s = self.servo(id, t_s);
        Self::advance(s, tau, t_s);
        let load_nm = match s.command {
            Some(cmd) if cmd.torque_enabled => {
                let limit = cmd.torque_limit.newton_metres();
                (k * (cmd.goal.radians() - s.position_rad)).clamp(-limit, limit)
            }
            _ => 0.0,
        };
        ServoState {
            position_rad: s.position_rad,
            speed_rad_s: s.speed_rad_s,
            load_nm,
            voltage_v: v,
            temperature_c: c,
            overloaded: false,
        }
    }
}

/// Faults injected into one servo's replies.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ServoFaults {
    /// The servo hears nothing and says nothing (unplugged, dead, wrong ID).
    pub silent: bool,
    /// Silent until this instant, then well again.
    pub silent_until: Option<Instant>,
    /// Probability (0–1) that a reply goes out with a corrupted checksum.
    pub corrupt_probability: f64,
    /// Every reply goes out this much later than due.
    pub late_by: Option<Duration>,
    /// Report the overload flag in every reply (and apply the Shutdown register, which by
    /// default drops the torque limit to 0).
    pub overload: bool,
}

impl ServoFaults {
    /// No faults.
    pub fn none() -> Self {
        ServoFaults::default()
    }

    /// Silent for good.
    pub fn silent() -> Self {
        ServoFaults {
            silent: true,
            ..ServoFaults::default()
        }
    }

    /// Silent for `d` from now (for good if `d` reaches past what the clock can represent).
    pub fn silent_for(d: Duration) -> Self {
        match Instant::now().checked_add(d) {
            Some(until) => ServoFaults {
                silent_until: Some(until),
                ..ServoFaults::default()
            },
            None => ServoFaults::silent(),
        }
    }

    /// A fraction `p` of replies with a bad checksum.
    pub fn corrupt(p: f64) -> Self {
        ServoFaults {
            corrupt_probability: p,
            ..ServoFaults::default()
        }
    }

    /// Replies `d` late.
    pub fn late(d: Duration) -> Self {
        ServoFaults {
            late_by: Some(d),
            ..ServoFaults::default()
        }
    }

    /// The overload flag raised.
    pub fn overload() -> Self {
        ServoFaults {
            overload: true,
            ..ServoFaults::default()
        }
    }

    fn is_silent(&self, now: Instant) -> bool {
        self.silent || self.silent_until.is_some_and(|u| now < u)
    }
}

/// How the emulator starts.
#[derive(Clone, Debug, PartialEq)]
pub struct EmulatorConfig {
    /// Servo IDs (default 1–18, the PhantomX numbering).
    pub ids: Vec<u8>,
    /// Firmware Version reported (default 24).
    pub firmware: u8,
    /// The servos' Baud Rate register (default 1: 1 Mbit/s, the AX-12A factory setting).
    pub baud_register: u8,
    /// The servos' Return Delay Time register (default 250: 500 µs, factory).
    pub return_delay_register: u8,
    /// Line rate assumed on transports that cannot report one (in-memory), bit/s.
    pub line_baud: u32,
    /// Model the wire and the return delay (default true); false answers at once.
    pub realtime: bool,
    /// Seed of the fault generator.
    pub seed: u64,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        EmulatorConfig {
            ids: (1..=18).collect(),
            firmware: 24,
            baud_register: 1,
            return_delay_register: 250,
            line_baud: 1_000_000,
            realtime: true,
            seed: 0x5EED_D1A1,
        }
    }
}

/// Counters kept by the emulator.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EmulatorStats {
    /// Valid instruction packets received.
    pub instructions: u64,
    /// Instruction packets received with a bad checksum.
    pub bad_instructions: u64,
    /// Status packets sent.
    pub replies: u64,
    /// Replies withheld by a silent fault.
    pub silenced: u64,
    /// Replies sent with a corrupted checksum.
    pub corrupted: u64,
    /// Replies sent late.
    pub late: u64,
    /// Replies carrying the injected overload flag.
    pub overloads: u64,
    /// Instructions ignored because the servos' baud did not match the line.
    pub baud_mismatches: u64,
}

/// Errors starting the emulator.
#[derive(Debug, Error)]
pub enum EmulatorError {
    /// The pseudo-terminal could not be made.
    #[error("cannot open a pseudo-terminal pair")]
    Pty {
        /// The driver's error.
        #[source]
        source: serialport::Error,
    },
    /// The emulator thread could not be started.
    #[error("cannot start the emulator thread")]
    Thread {
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

struct Servo {
    table: [u8; ax12::CONTROL_TABLE_LEN],
    registered: Option<(u8, crate::Params)>,
    faults: ServoFaults,
}

struct State {
    servos: BTreeMap<u8, Servo>,
    stats: EmulatorStats,
    backend: Box<dyn ServoBackend>,
    rng: u64,
    t0: Instant,
    firmware: u8,
}

struct Shared {
    stop: AtomicBool,
    state: Mutex<State>,
}

/// A running emulator; stops when dropped.
pub struct Emulator {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    port_path: Option<String>,
}

type LineBaud = Box<dyn FnMut() -> Option<u32> + Send>;

impl Emulator {
    /// Starts servos answering on `transport` (the servo end of a [`crate::bus::memory_pair`],
    /// say). The line is taken to run at [`EmulatorConfig::line_baud`].
    ///
    /// # Errors
    /// [`EmulatorError::Thread`].
    pub fn spawn<T: Transport + 'static>(
        transport: T,
        config: EmulatorConfig,
        backend: impl ServoBackend,
    ) -> Result<Self, EmulatorError> {
        let line = config.line_baud;
        Self::start(
            transport,
            Box::new(move || Some(line)),
            config,
            Box::new(backend),
        )
    }

    /// Starts servos answering on a new pseudo-terminal; open [`Emulator::port_path`] as the
    /// serial port. The line's baud rate is whatever the host sets on it.
    ///
    /// # Errors
    /// [`EmulatorError::Pty`], [`EmulatorError::Thread`].
    pub fn spawn_pty(
        config: EmulatorConfig,
        backend: impl ServoBackend,
    ) -> Result<Self, EmulatorError> {
        let (master, slave) =
            serialport::TTYPort::pair().map_err(|source| EmulatorError::Pty { source })?;
        let path = serialport::SerialPort::name(&slave);
        let line: LineBaud = Box::new(move || serialport::SerialPort::baud_rate(&slave).ok());
        let transport = crate::bus::SerialTransport::new(Box::new(master));
        let mut em = Self::start(transport, line, config, Box::new(backend))?;
        em.port_path = path;
        Ok(em)
    }

    fn start<T: Transport + 'static>(
        mut transport: T,
        mut line_baud: LineBaud,
        config: EmulatorConfig,
        backend: Box<dyn ServoBackend>,
    ) -> Result<Self, EmulatorError> {
        let t0 = Instant::now();
        let mut servos = BTreeMap::new();
        for &id in &config.ids {
            let mut table = ax12::factory_table(id, config.firmware);
            table[usize::from(ax12::BAUD_RATE.address)] = config.baud_register;
            table[usize::from(ax12::RETURN_DELAY_TIME.address)] = config.return_delay_register;
            servos.insert(
                id,
                Servo {
                    table,
                    registered: None,
                    faults: ServoFaults::none(),
                },
            );
        }
        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            state: Mutex::new(State {
                servos,
                stats: EmulatorStats::default(),
                backend,
                rng: config.seed | 1,
                t0,
                firmware: config.firmware,
            }),
        });
        let worker = shared.clone();
        let realtime = config.realtime;
        let spawned = std::thread::Builder::new()
            .name("dxl-emulator".into())
            .spawn(move || {
                let mut decoder = Decoder::new();
                let mut buf = [0u8; 1024];
                let mut bus_free = Instant::now();
                let mut io_errors = 0u32;
                while !worker.stop.load(Ordering::Relaxed) {
                    let n = match transport.recv(&mut buf, Duration::from_millis(20)) {
                        Ok(n) => {
                            io_errors = 0;
                            n
                        }
                        Err(_) => {
                            io_errors += 1;
                            if io_errors > 1000 {
                                break;
                            }
                            std::thread::sleep(Duration::from_millis(5));
                            continue;
                        }
                    };
                    if n == 0 {
                        continue;
                    }
                    let arrival = Instant::now();
                    let baud = line_baud().unwrap_or(1_000_000).max(1);
                    let mut input = &buf[..n];
                    while let Some(event) = decoder.decode(&mut input) {
                        let (frame_len, outcome) = {
                            let mut st = lock(&worker.state);
                            match event {
                                Ok(frame) => (frame.wire_len(), st.on_frame(&frame, baud)),
                                Err(DecodeError::Checksum { id, length, .. }) => {
                                    (4 + usize::from(length), st.on_bad_checksum(id, baud))
                                }
                            }
                        };
                        let start = arrival.max(bus_free);
                        let rx_end = start + wire(frame_len, baud, realtime);
                        bus_free = rx_end;
                        if let Some(out) = outcome {
                            let due = rx_end
                                + if realtime { out.delay } else { Duration::ZERO }
                                + wire(out.len, baud, realtime)
                                + out.late_by;
                            wait_until(due);
                            let _ = transport.send(&out.bytes[..out.len]);
                            bus_free = bus_free.max(due);
                        }
                    }
                }
            });
        match spawned {
            Ok(handle) => Ok(Emulator {
                shared,
                thread: Some(handle),
                port_path: None,
            }),
            Err(source) => Err(EmulatorError::Thread { source }),
        }
    }

    /// The pseudo-terminal to open as the serial port (for [`Emulator::spawn_pty`]).
    pub fn port_path(&self) -> Option<&str> {
        self.port_path.as_deref()
    }

    /// Sets servo `id`'s faults (replacing earlier ones). Unknown IDs are ignored.
    pub fn set_faults(&self, id: u8, faults: ServoFaults) {
        if let Some(s) = lock(&self.shared.state).servos.get_mut(&id) {
            s.faults = faults;
        }
    }

    /// Sets the same faults on every servo.
    pub fn set_all_faults(&self, faults: ServoFaults) {
        for s in lock(&self.shared.state).servos.values_mut() {
            s.faults = faults;
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> EmulatorStats {
        lock(&self.shared.state).stats
    }

    /// A copy of servo `id`'s control table.
    pub fn table(&self, id: u8) -> Option<[u8; ax12::CONTROL_TABLE_LEN]> {
        lock(&self.shared.state).servos.get(&id).map(|s| s.table)
    }

    /// Writes `bytes` at `address` into servo `id`'s control table directly (bypassing the
    /// protocol, e.g. to set up a test). Returns false for unknown IDs or addresses past the
    /// table.
    pub fn poke(&self, id: u8, address: u8, bytes: &[u8]) -> bool {
        let mut st = lock(&self.shared.state);
        let Some(s) = st.servos.get_mut(&id) else {
            return false;
        };
        let a = usize::from(address);
        if a + bytes.len() > ax12::CONTROL_TABLE_LEN {
            return false;
        }
        s.table[a..a + bytes.len()].copy_from_slice(bytes);
        true
    }

    /// Stops the emulator and waits for its thread.
    pub fn shutdown(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.stop();
    }
}

fn lock(m: &Mutex<State>) -> MutexGuard<'_, State> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn wire(bytes: usize, baud: u32, realtime: bool) -> Duration {
    if realtime {
        Duration::from_secs_f64(wire_time_us(bytes, baud) * 1e-6)
    } else {
        Duration::ZERO
    }
}

/// Sleeps until `t`, spinning for the last 150 µs so that sub-millisecond delays are honoured.
fn wait_until(t: Instant) {
    loop {
        let now = Instant::now();
        if now >= t {
            return;
        }
        let left = t - now;
        if left > Duration::from_micros(150) {
            std::thread::sleep(left - Duration::from_micros(150));
        } else {
            std::hint::spin_loop();
        }
    }
}

struct Outgoing {
    bytes: [u8; MAX_PACKET_LEN],
    len: usize,
    delay: Duration,
    late_by: Duration,
}

impl State {
    fn now_s(&self) -> f64 {
        self.t0.elapsed().as_secs_f64()
    }

    fn next_random(&mut self) -> f64 {
        // xorshift64*
        let mut x = self.rng;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.rng = x;
        (x.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn hears(&mut self, id: u8, baud: u32) -> bool {
        let now = Instant::now();
        let Some(s) = self.servos.get(&id) else {
            return false;
        };
        if !BaudRate(s.table[usize::from(ax12::BAUD_RATE.address)]).matches(baud) {
            self.stats.baud_mismatches += 1;
            return false;
        }
        if s.faults.is_silent(now) {
            self.stats.silenced += 1;
            return false;
        }
        true
    }

    fn on_bad_checksum(&mut self, id: u8, baud: u32) -> Option<Outgoing> {
        self.stats.bad_instructions += 1;
        if id == BROADCAST_ID || !self.hears(id, baud) {
            return None;
        }
        self.reply(id, StatusError::CHECKSUM, &[])
    }

    fn on_frame(&mut self, frame: &Frame, baud: u32) -> Option<Outgoing> {
        self.stats.instructions += 1;
        let id = frame.id;
        let packet = match InstructionPacket::from_frame(frame) {
            Ok(p) => p,
            Err(_) => {
                if id == BROADCAST_ID || !self.hears(id, baud) {
                    return None;
                }
                return self.reply(id, StatusError::INSTRUCTION, &[]);
            }
        };
        if id == BROADCAST_ID {
            let ids: Vec<u8> = self.servos.keys().copied().collect();
            for sid in ids {
                if self.hears(sid, baud) {
                    let _ = self.execute(sid, &packet.instruction);
                }
            }
            return None;
        }
        if !self.hears(id, baud) {
            return None;
        }
        // The level in force when the packet arrived decides whether it is answered.
        let level = self.servos.get(&id).map_or(2, |s| {
            s.table[usize::from(ax12::STATUS_RETURN_LEVEL.address)]
        });
        let (error, data) = self.execute(id, &packet.instruction)?;
        if !packet.expects_reply(level) {
            return None;
        }
        // After a WRITE to the ID or a RESET the servo answers under the ID it was addressed
        // by (the e-manual's RESET example answers as ID 0 although the ID becomes 1).
        self.reply(id, error, data.as_slice())
    }

    /// Runs `instruction` on servo `id`; returns the error flags and the bytes read (READ).
    /// `None` if a SYNC WRITE did not include this servo (nothing to do, nothing to say).
    fn execute(
        &mut self,
        id: u8,
        instruction: &Instruction,
    ) -> Option<(StatusError, crate::Params)> {
        let t = self.now_s();
        let mut data = crate::Params::new();
        let error = match instruction {
            Instruction::Ping => StatusError::empty(),
            Instruction::Read { address, length } => {
                let (a, l) = (usize::from(*address), usize::from(*length));
                if l == 0 || a + l > ax12::CONTROL_TABLE_LEN {
                    StatusError::RANGE
                } else {
                    if a + l > 36 && a < 47 {
                        self.refresh_present(id, t);
                    }
                    let s = self.servos.get(&id)?;
                    let _ = data.extend_from_slice(&s.table[a..a + l]);
                    StatusError::empty()
                }
            }
            Instruction::Write {
                address,
                data: bytes,
            } => self.write(id, *address, bytes, t),
            Instruction::RegWrite {
                address,
                data: bytes,
            } => {
                let s = self.servos.get_mut(&id)?;
                s.registered = Some((*address, *bytes));
                s.table[usize::from(ax12::REGISTERED.address)] = 1;
                StatusError::empty()
            }
            Instruction::Action => {
                let s = self.servos.get_mut(&id)?;
                match s.registered.take() {
                    Some((address, bytes)) => {
                        s.table[usize::from(ax12::REGISTERED.address)] = 0;
                        self.write(id, address, &bytes, t)
                    }
                    None => StatusError::INSTRUCTION,
                }
            }
            Instruction::Reset => {
                let firmware = self.firmware;
                let s = self.servos.remove(&id)?;
                let mut fresh = Servo {
                    table: ax12::factory_table(1, firmware),
                    registered: None,
                    faults: s.faults,
                };
                // The line rate stays what it was so the test harness can still talk to it.
                fresh.table[usize::from(ax12::BAUD_RATE.address)] =
                    s.table[usize::from(ax12::BAUD_RATE.address)];
                self.servos.insert(1, fresh);
                self.notify(1, t);
                StatusError::empty()
            }
            Instruction::SyncWrite(body) => {
                let entry = body.entries().find(|(sid, _)| *sid == id)?;
                let bytes = crate::Params::from_slice(entry.1).ok()?;
                let _ = self.write(id, body.address(), &bytes, t);
                return None;
            }
        };
        let error = error | self.condition_flags(id);
        self.apply_shutdown(id, error, t);
        Some((error, data))
    }

    fn write(&mut self, id: u8, address: u8, bytes: &[u8], t: f64) -> StatusError {
        let a = usize::from(address);
        let end = a + bytes.len();
        let Some(s) = self.servos.get_mut(&id) else {
            return StatusError::empty();
        };
        if bytes.is_empty() || end > ax12::CONTROL_TABLE_LEN {
            return StatusError::RANGE;
        }
        let locked = s.table[usize::from(ax12::LOCK.address)] != 0;
        for addr in a..end {
            match ax12::register_at(addr as u8) {
                Some(r) if r.access == ax12::Access::ReadWrite => {
                    if locked && r.area == ax12::Area::Eeprom {
                        return StatusError::RANGE;
                    }
                }
                // Read-only or reserved bytes.
                _ => return StatusError::RANGE,
            }
        }
        let mut next = s.table;
        next[a..end].copy_from_slice(bytes);
        let word = |tab: &[u8; ax12::CONTROL_TABLE_LEN], at: usize| {
            u16::from_le_bytes([tab[at], tab[at + 1]])
        };
        // Range checks on the values written.
        let too_big = [30usize, 32, 34, 6, 8, 14]
            .iter()
            .any(|&at| at < end && at + 2 > a && word(&next, at) > ax12::RAW_MAX);
        if too_big || next[3] > crate::MAX_ID || next[5] == 255 || next[16] > 2 {
            return StatusError::RANGE;
        }
        let goal = word(&next, 30);
        let (cw, ccw) = (word(&next, 6), word(&next, 8));
        let wheel = cw == 0 && ccw == 0;
        if a < 32 && end > 30 && !wheel && (goal < cw || goal > ccw) {
            return StatusError::ANGLE_LIMIT;
        }
        s.table = next;
        let new_id = next[usize::from(ax12::ID.address)];
        if new_id != id {
            if let Some(s) = self.servos.remove(&id) {
                self.servos.insert(new_id, s);
            }
        }
        if end > 24 && a < 36 {
            self.notify(new_id, t);
        }
        StatusError::empty()
    }

    fn notify(&mut self, id: u8, t: f64) {
        if let Some(s) = self.servos.get(&id) {
            let cmd = ServoCommand::from_table(&s.table);
            self.backend.command(id, &cmd, t);
        }
    }

    fn refresh_present(&mut self, id: u8, t: f64) {
        let state = self.backend.state(id, t);
        let Some(s) = self.servos.get_mut(&id) else {
            return;
        };
        let pos = Position::saturating_from_radians(state.position_rad);
        let speed = PresentSpeed::saturating_from_rad_s(state.speed_rad_s);
        let load = Load::saturating_from_newton_metres(state.load_nm);
        let put = |t: &mut [u8; ax12::CONTROL_TABLE_LEN], at: usize, v: u16| {
            let b = v.to_le_bytes();
            t[at] = b[0];
            t[at + 1] = b[1];
        };
        put(&mut s.table, 36, pos.raw());
        put(&mut s.table, 38, speed.raw());
        put(&mut s.table, 40, load.raw());
        s.table[42] = Voltage::saturating_from_volts(state.voltage_v).0;
        s.table[43] = Temperature::saturating_from_celsius(state.temperature_c).0;
        let goal = u16::from_le_bytes([s.table[30], s.table[31]]);
        let margin = u16::from(s.table[26].max(s.table[27])).max(1);
        s.table[46] = u8::from(goal.abs_diff(pos.raw()) > margin);
        let mut flags = 0u8;
        if state.overloaded {
            flags |= StatusError::OVERLOAD.bits();
        }
        if flags != 0 {
            let e = StatusError::from_bits_retain(flags);
            self.apply_shutdown(id, e, t);
        }
    }

    /// Error flags that are conditions of the servo rather than of the instruction.
    fn condition_flags(&mut self, id: u8) -> StatusError {
        let Some(s) = self.servos.get(&id) else {
            return StatusError::empty();
        };
        let mut e = StatusError::empty();
        let v = s.table[42];
        if v != 0 && (v < s.table[12] || v > s.table[13]) {
            e |= StatusError::INPUT_VOLTAGE;
        }
        if s.table[43] > s.table[11] {
            e |= StatusError::OVERHEATING;
        }
        if s.faults.overload {
            e |= StatusError::OVERLOAD;
            self.stats.overloads += 1;
        }
        e
    }

    /// Torque off (Torque Limit 0) when an error named in the Shutdown register occurs.
    fn apply_shutdown(&mut self, id: u8, error: StatusError, t: f64) {
        let Some(s) = self.servos.get_mut(&id) else {
            return;
        };
        let shutdown = StatusError::from_bits_retain(s.table[usize::from(ax12::SHUTDOWN.address)]);
        let conditions =
            StatusError::OVERLOAD | StatusError::OVERHEATING | StatusError::INPUT_VOLTAGE;
        if error.intersects(shutdown & conditions) && (s.table[34] != 0 || s.table[35] != 0) {
            s.table[34] = 0;
            s.table[35] = 0;
            self.notify(id, t);
        }
    }

    fn reply(&mut self, id: u8, error: StatusError, data: &[u8]) -> Option<Outgoing> {
        let faults = self.servos.get(&id).map(|s| s.faults).unwrap_or_default();
        let delay_reg = self.servos.get(&id).map_or(250, |s| {
            s.table[usize::from(ax12::RETURN_DELAY_TIME.address)]
        });
        let status = StatusPacket::with_params(id, error, data).ok()?;
        let mut bytes = [0u8; MAX_PACKET_LEN];
        let len = status.encode(&mut bytes).ok()?;
        if faults.corrupt_probability > 0.0 && self.next_random() < faults.corrupt_probability {
            bytes[len - 1] ^= 0x5A;
            self.stats.corrupted += 1;
        }
        let late_by = faults
            .late_by
            .unwrap_or(Duration::ZERO)
            .min(Duration::from_secs(3600));
        if late_by > Duration::ZERO {
            self.stats.late += 1;
        }
        self.stats.replies += 1;
        Some(Outgoing {
            bytes,
            len,
            delay: Duration::from_micros(u64::from(delay_reg) * 2),
            late_by,
        })
    }
}
