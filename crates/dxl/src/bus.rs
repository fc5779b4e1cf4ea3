//! A Protocol 1.0 bus master over a serial port: request, wait, retry, count.
//!
//! # Timing
//!
//! A transaction on a half-duplex Dynamixel bus at `baud` bit/s (8N1: 10 bit times per byte)
//! costs
//!
//! ```text
//! instruction on the wire   (8 bytes for a READ: 80 µs at 1 Mbit/s)
//! + servo return delay      (Return Delay Time × 2 µs: 500 µs factory, 0 at best)
//! + status on the wire      (6 + N bytes for a READ of N: 140 µs for the 8-byte telemetry block)
//! + host latency            (USB adapter, driver, scheduler: ~0.1 ms on a pty; 1 ms or more on
//!                            USB, 16 ms on an FTDI adapter left at its default latency timer)
//! ```
//!
//! The bus computes each reply's deadline from the first three (it knows the baud rate, the
//! packet sizes and the return delay the servos are set to, [`BusConfig::return_delay`]) plus
//! [`BusConfig::timeout_margin`] for the last, and keeps track of bytes still queued on the wire
//! by instructions that get no reply (a SYNC WRITE of 18 goals is 62 bytes: 0.62 ms), so a read
//! right after a sync write is not timed out early.
//!
//! # Faults
//!
//! Before each attempt the input is flushed (a late reply from an earlier timeout cannot be
//! taken for this one). A reply with a bad checksum, or none by the deadline, is retried up to
//! [`BusConfig::retries`] times. Replies from the wrong ID are ignored and counted. The decoder's
//! LENGTH limit is set to the reply expected, so a corrupted length byte cannot stall a read.
//! Status error flags (overload, overheating, …) do not fail a read — the data is still good —
//! they are returned with it and counted per servo and per flag in [`BusStats`].

use std::collections::BTreeMap;
use std::collections::VecDeque;
use std::io;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use thiserror::Error;

use crate::ax12::{self, ConversionError, Telemetry};
use crate::decoder::Decoder;
use crate::protocol::{
    CodecError, Instruction, InstructionPacket, MAX_PACKET_LEN, MIN_PACKET_LEN, StatusError,
    StatusPacket, SyncWrite, wire_time_us,
};

/// A byte pipe to the servos: a serial port, or an in-memory duplex in tests.
pub trait Transport: Send {
    /// Queues `bytes` for transmission, all of them.
    ///
    /// # Errors
    /// The port's I/O error.
    fn send(&mut self, bytes: &[u8]) -> io::Result<()>;

    /// Reads what has arrived into `buf`, waiting up to `timeout` for the first byte; returns 0
    /// when nothing arrived in time.
    ///
    /// # Errors
    /// The port's I/O error (a timeout is not an error).
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize>;

    /// Drops whatever has arrived and not been read.
    ///
    /// # Errors
    /// The port's I/O error.
    fn discard_input(&mut self) -> io::Result<()>;
}

/// A `serialport` port as a [`Transport`].
pub struct SerialTransport {
    port: Box<dyn serialport::SerialPort>,
}

impl SerialTransport {
    /// Wraps an open port.
    pub fn new(port: Box<dyn serialport::SerialPort>) -> Self {
        SerialTransport { port }
    }

    /// The port.
    pub fn port(&self) -> &dyn serialport::SerialPort {
        self.port.as_ref()
    }

    /// The port, mutably.
    pub fn port_mut(&mut self) -> &mut dyn serialport::SerialPort {
        self.port.as_mut()
    }

    /// Opens `path` at `baud`, 8N1, no flow control.
    ///
    /// # Errors
    /// [`BusError::Open`].
    pub fn open(path: &str, baud: u32) -> Result<Self, BusError> {
        let port = serialport::new(path, baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(Duration::from_millis(10))
            .open()
            .map_err(|source| BusError::Open {
                port: path.to_owned(),
                source,
            })?;
        Ok(SerialTransport { port })
    }
}

impl Transport for SerialTransport {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        io::Write::write_all(&mut self.port, bytes)
    }

    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        self.port.set_timeout(timeout).map_err(io::Error::from)?;
        match io::Read::read(&mut self.port, buf) {
            Ok(n) => Ok(n),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut
                        | io::ErrorKind::WouldBlock
                        | io::ErrorKind::Interrupted
                ) =>
            {
                Ok(0)
            }
            Err(e) => Err(e),
        }
    }

    fn discard_input(&mut self) -> io::Result<()> {
        self.port
            .clear(serialport::ClearBuffer::Input)
            .map_err(io::Error::from)
    }
}

#[derive(Default)]
struct Pipe {
    bytes: Mutex<VecDeque<u8>>,
    ready: Condvar,
}

/// One end of an in-memory full-duplex byte pipe (see [`memory_pair`]): what one end sends, the
/// other receives. No timing is modelled; the emulator adds its own.
#[derive(Clone)]
pub struct MemoryPort {
    rx: Arc<Pipe>,
    tx: Arc<Pipe>,
}

/// Two connected [`MemoryPort`]s.
pub fn memory_pair() -> (MemoryPort, MemoryPort) {
    let a = Arc::new(Pipe::default());
    let b = Arc::new(Pipe::default());
    (
        MemoryPort {
            rx: a.clone(),
            tx: b.clone(),
        },
        MemoryPort { rx: b, tx: a },
    )
}

impl Transport for MemoryPort {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        let mut q = self.tx.bytes.lock().unwrap_or_else(|e| e.into_inner());
        q.extend(bytes.iter().copied());
        self.tx.ready.notify_all();
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        let deadline = Instant::now() + timeout;
        let mut q = self.rx.bytes.lock().unwrap_or_else(|e| e.into_inner());
        loop {
            if !q.is_empty() || buf.is_empty() {
                let n = buf.len().min(q.len());
                for (slot, b) in buf.iter_mut().zip(q.drain(..n)) {
                    *slot = b;
                }
                return Ok(n);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(0);
            }
            q = self
                .rx
                .ready
                .wait_timeout(q, deadline - now)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }

    fn discard_input(&mut self) -> io::Result<()> {
        self.rx
            .bytes
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clear();
        Ok(())
    }
}

/// How the bus talks: rate, what the servos are set to, how long to wait and how often to try.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BusConfig {
    /// Bit rate, bit/s (the AX-12A's factory setting is 1 000 000).
    pub baud: u32,
    /// The servos' Return Delay Time (register 5 × 2 µs; factory 500 µs). Used for deadlines.
    pub return_delay: Duration,
    /// Added to every computed reply time for host and adapter latency (default 10 ms). A
    /// USB2AX or a U2D2 whose FTDI latency timer is set to 1 ms needs 2–3 ms; an FTDI adapter
    /// left at its default 16 ms latency timer needs 20 ms or more; a loaded host needs more
    /// still (a sleeping thread can wake several milliseconds late on a busy 2-core machine).
    /// It only costs time when a servo does not answer: each silent attempt waits this long.
    pub timeout_margin: Duration,
    /// Extra attempts after a timeout or a bad checksum (0 = try once).
    pub retries: u8,
    /// The servos' Status Return Level (register 16): 0 = PING only, 1 = also READ, 2 = all.
    pub status_return_level: u8,
}

impl Default for BusConfig {
    fn default() -> Self {
        BusConfig {
            baud: 1_000_000,
            return_delay: Duration::from_micros(500),
            timeout_margin: Duration::from_millis(10),
            retries: 2,
            status_return_level: 2,
        }
    }
}

impl BusConfig {
    /// Time for `bytes` bytes on the wire at this baud rate.
    pub fn wire_time(&self, bytes: usize) -> Duration {
        Duration::from_secs_f64(wire_time_us(bytes, self.baud.max(1)) * 1e-6)
    }

    /// When a reply of `reply_len` bytes is due after the instruction has left the wire: the
    /// return delay, the reply's own wire time, and the margin.
    pub fn reply_window(&self, reply_len: usize) -> Duration {
        // Capped at an hour so that no setting can overflow a deadline.
        self.return_delay
            .saturating_add(self.wire_time(reply_len))
            .saturating_add(self.timeout_margin)
            .min(Duration::from_secs(3600))
    }
}

/// Bus failures.
#[derive(Debug, Error)]
pub enum BusError {
    /// The serial port could not be opened.
    #[error("cannot open serial port {port}")]
    Open {
        /// The path asked for.
        port: String,
        /// The driver's error.
        #[source]
        source: serialport::Error,
    },
    /// Reading or writing the port failed.
    #[error("serial I/O failed while {during}")]
    Io {
        /// What the bus was doing.
        during: &'static str,
        /// The driver's error.
        #[source]
        source: io::Error,
    },
    /// No reply at all, on every attempt.
    #[error("no reply from servo {id} in {attempts} attempt(s) of {per_attempt:?} each")]
    Timeout {
        /// The servo.
        id: u8,
        /// Attempts made.
        attempts: u8,
        /// The deadline of each attempt, from sending.
        per_attempt: Duration,
    },
    /// Replies came but none was valid.
    #[error(
        "no valid reply from servo {id} in {attempts} attempt(s): {checksum_failures} bad checksum(s), {timeouts} timeout(s)"
    )]
    Corrupted {
        /// The servo.
        id: u8,
        /// Attempts made.
        attempts: u8,
        /// Replies rejected for their checksum.
        checksum_failures: u8,
        /// Attempts with no reply.
        timeouts: u8,
    },
    /// The instruction gets no reply (broadcast ID, or the status return level says so), so
    /// there is nothing to read.
    #[error("servo {id} does not answer this instruction at status return level {level}")]
    NoReplyExpected {
        /// The ID addressed.
        id: u8,
        /// The status return level configured.
        level: u8,
    },
    /// A valid reply of the wrong size (a READ answered with fewer bytes, usually with an
    /// error flag such as RANGE set).
    #[error("servo {id} answered {got} bytes where {expected} were read ({error})")]
    UnexpectedLength {
        /// The servo.
        id: u8,
        /// Bytes asked for.
        expected: usize,
        /// Bytes received.
        got: usize,
        /// The reply's error flags.
        error: StatusError,
    },
    /// A packet could not be built.
    #[error("bad packet: {0}")]
    Codec(#[from] CodecError),
    /// A value read does not convert.
    #[error("servo {id} sent an impossible value")]
    Conversion {
        /// The servo.
        id: u8,
        /// What was wrong.
        #[source]
        source: ConversionError,
    },
}

impl BusError {
    /// Whether this is a servo that did not answer at all.
    pub fn is_timeout(&self) -> bool {
        matches!(self, BusError::Timeout { .. })
    }
}

/// A valid status packet and when it arrived.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reply {
    /// The status packet.
    pub status: StatusPacket,
    /// When its last byte was read (host clock).
    pub received_at: Instant,
    /// Attempts it took (1 = first time).
    pub attempts: u8,
}

/// One telemetry poll of one servo.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TelemetryReading {
    /// The servo.
    pub id: u8,
    /// Arrival time of the reply (host clock).
    pub received_at: Instant,
    /// Position, speed, load, voltage, temperature.
    pub telemetry: Telemetry,
    /// The error flags the servo reported with it.
    pub error: StatusError,
}

/// What a scan found at one ID.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ScanEntry {
    /// The ID.
    pub id: u8,
    /// Model Number (12 for an AX-12A), if it could be read.
    pub model_number: Option<u16>,
    /// Firmware Version, if it could be read.
    pub firmware: Option<u8>,
    /// Error flags in the PING reply.
    pub error: StatusError,
}

impl ScanEntry {
    /// The model's name, where known.
    pub fn model_name(&self) -> &'static str {
        match self.model_number {
            Some(ax12::MODEL_NUMBER) => "AX-12A",
            Some(18) => "AX-18A",
            Some(300) => "AX-12W",
            Some(29) => "MX-28",
            Some(_) => "unknown model",
            None => "model unread",
        }
    }
}

/// Counters for one servo.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ServoStats {
    /// Transactions that wanted a reply.
    pub requests: u64,
    /// Valid replies.
    pub replies: u64,
    /// Valid replies to READ (telemetry samples).
    pub reads: u64,
    /// Attempts that timed out.
    pub timeouts: u64,
    /// Replies rejected for their checksum.
    pub checksum_failures: u64,
    /// Retries made.
    pub retries: u64,
    /// Transactions that failed after all retries.
    pub failures: u64,
    /// Replies with each error bit set, indexed by bit (0 = input voltage … 6 = instruction).
    pub error_flags: [u64; 8],
    first_read: Option<Instant>,
    last_read: Option<Instant>,
}

impl ServoStats {
    /// Replies that carried `flag` (any of its bits).
    pub fn flag_count(&self, flag: StatusError) -> u64 {
        (0..8)
            .filter(|b| flag.bits() & (1 << b) != 0)
            .map(|b| self.error_flags[b])
            .sum()
    }

    /// Telemetry rate achieved, Hz: valid READ replies over the time from the first to the
    /// last. `None` before two replies.
    pub fn read_rate_hz(&self) -> Option<f64> {
        let (first, last) = (self.first_read?, self.last_read?);
        let span = last.duration_since(first).as_secs_f64();
        (self.reads >= 2 && span > 0.0).then(|| (self.reads - 1) as f64 / span)
    }
}

/// Counters for the whole bus.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BusStats {
    /// Instruction packets sent (retries included).
    pub packets_sent: u64,
    /// Bytes sent.
    pub bytes_sent: u64,
    /// Bytes received.
    pub bytes_received: u64,
    /// Valid replies.
    pub replies: u64,
    /// Valid READ replies.
    pub reads: u64,
    /// Attempts that timed out.
    pub timeouts: u64,
    /// Replies rejected for their checksum.
    pub checksum_failures: u64,
    /// Retries made.
    pub retries: u64,
    /// Valid frames from an ID other than the one asked (late replies, echoes).
    pub stray_frames: u64,
    /// Replies with any error flag set.
    pub status_errors: u64,
    per_servo: BTreeMap<u8, ServoStats>,
}

impl BusStats {
    /// One servo's counters.
    pub fn servo(&self, id: u8) -> Option<&ServoStats> {
        self.per_servo.get(&id)
    }

    /// All servos' counters, by ID.
    pub fn servos(&self) -> impl Iterator<Item = (u8, &ServoStats)> {
        self.per_servo.iter().map(|(&id, s)| (id, s))
    }

    fn servo_mut(&mut self, id: u8) -> &mut ServoStats {
        self.per_servo.entry(id).or_default()
    }
}

// Returned at once and never stored.
#[allow(clippy::large_enum_variant)]
enum Awaited {
    Reply(StatusPacket, Instant),
    Timeout,
    Checksum,
}

/// A Protocol 1.0 bus master.
///
/// ```
/// use terrastride_dxl::bus::{Bus, BusConfig, memory_pair};
/// use terrastride_dxl::emulator::{Emulator, EmulatorConfig, KinematicBackend};
///
/// let (host, servos) = memory_pair();
/// let emulator = Emulator::spawn(servos, EmulatorConfig::default(), KinematicBackend::new())
///     .expect("emulator thread");
/// let mut bus = Bus::new(host, BusConfig::default());
/// let found = bus.scan(1..=20).unwrap();
/// assert_eq!(found.len(), 18);
/// let r = bus.read_telemetry(1).unwrap();
/// assert_eq!(r.telemetry.position.raw(), 512);
/// drop(emulator);
/// ```
pub struct Bus<T> {
    transport: T,
    config: BusConfig,
    decoder: Decoder,
    stats: BusStats,
    wire_free_at: Instant,
}

/// A bus on a real serial port.
pub type SerialBus = Bus<SerialTransport>;

impl SerialBus {
    /// Opens the serial port at `path` with `config.baud`.
    ///
    /// # Errors
    /// [`BusError::Open`].
    pub fn open(path: &str, config: BusConfig) -> Result<Self, BusError> {
        Ok(Bus::new(SerialTransport::open(path, config.baud)?, config))
    }
}

impl<T: Transport> Bus<T> {
    /// A bus over `transport`.
    pub fn new(transport: T, config: BusConfig) -> Self {
        Bus {
            transport,
            config,
            decoder: Decoder::new(),
            stats: BusStats::default(),
            wire_free_at: Instant::now(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &BusConfig {
        &self.config
    }

    /// Changes the configuration (e.g. after writing the servos' return delay).
    pub fn set_config(&mut self, config: BusConfig) {
        self.config = config;
    }

    /// Counters since construction (or [`Bus::reset_stats`]).
    pub fn stats(&self) -> &BusStats {
        &self.stats
    }

    /// Zeroes the counters.
    pub fn reset_stats(&mut self) {
        self.stats = BusStats::default();
    }

    /// The transport.
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }

    /// PING `id`.
    ///
    /// # Errors
    /// [`BusError::Timeout`] if nothing answers (the usual answer for an absent ID),
    /// [`BusError::NoReplyExpected`] for the broadcast ID, and the other transaction errors.
    pub fn ping(&mut self, id: u8) -> Result<Reply, BusError> {
        let level = self.config.status_return_level;
        self.transact(&InstructionPacket::ping(id), 0)?
            .ok_or(BusError::NoReplyExpected { id, level })
    }

    /// READ `length` bytes at `address` from `id`.
    ///
    /// # Errors
    /// Transaction errors; [`BusError::UnexpectedLength`] if the reply has another size.
    pub fn read(&mut self, id: u8, address: u8, length: u8) -> Result<Reply, BusError> {
        let packet = InstructionPacket::read(id, address, length);
        let level = self.config.status_return_level;
        let reply = self
            .transact(&packet, usize::from(length))?
            .ok_or(BusError::NoReplyExpected { id, level })?;
        if reply.status.params.len() != usize::from(length) {
            return Err(BusError::UnexpectedLength {
                id,
                expected: usize::from(length),
                got: reply.status.params.len(),
                error: reply.status.error,
            });
        }
        let s = self.stats.servo_mut(id);
        s.reads += 1;
        s.first_read.get_or_insert(reply.received_at);
        s.last_read = Some(reply.received_at);
        self.stats.reads += 1;
        Ok(reply)
    }

    /// READ one byte.
    ///
    /// # Errors
    /// As [`Bus::read`].
    pub fn read_u8(&mut self, id: u8, address: u8) -> Result<u8, BusError> {
        Ok(self.read(id, address, 1)?.status.params[0])
    }

    /// READ a little-endian word.
    ///
    /// # Errors
    /// As [`Bus::read`].
    pub fn read_u16(&mut self, id: u8, address: u8) -> Result<u16, BusError> {
        let r = self.read(id, address, 2)?;
        Ok(u16::from_le_bytes([r.status.params[0], r.status.params[1]]))
    }

    /// READ the telemetry block (Present Position to Present Temperature, 8 bytes at 36) and
    /// convert it, timestamped on arrival.
    ///
    /// # Errors
    /// As [`Bus::read`]; [`BusError::Conversion`] for values no servo sends.
    pub fn read_telemetry(&mut self, id: u8) -> Result<TelemetryReading, BusError> {
        let r = self.read(id, ax12::TELEMETRY_ADDRESS, ax12::TELEMETRY_LEN)?;
        let mut b = [0u8; 8];
        b.copy_from_slice(&r.status.params[..8]);
        let telemetry =
            Telemetry::from_bytes(&b).map_err(|source| BusError::Conversion { id, source })?;
        Ok(TelemetryReading {
            id,
            received_at: r.received_at,
            telemetry,
            error: r.status.error,
        })
    }

    /// WRITE `data` at `address` on `id`. Returns the servo's status when one is expected
    /// (unicast, status return level 2).
    ///
    /// # Errors
    /// Transaction errors; [`BusError::Codec`] for bad data.
    pub fn write(&mut self, id: u8, address: u8, data: &[u8]) -> Result<Option<Reply>, BusError> {
        let packet = InstructionPacket::new(id, Instruction::write(address, data)?);
        self.transact(&packet, 0)
    }

    /// WRITE a little-endian word.
    ///
    /// # Errors
    /// As [`Bus::write`].
    pub fn write_u16(
        &mut self,
        id: u8,
        address: u8,
        value: u16,
    ) -> Result<Option<Reply>, BusError> {
        self.write(id, address, &value.to_le_bytes())
    }

    /// REG WRITE `data` at `address` on `id` (executed on the next ACTION).
    ///
    /// # Errors
    /// As [`Bus::write`].
    pub fn reg_write(
        &mut self,
        id: u8,
        address: u8,
        data: &[u8],
    ) -> Result<Option<Reply>, BusError> {
        let packet = InstructionPacket::new(id, Instruction::reg_write(address, data)?);
        self.transact(&packet, 0)
    }

    /// ACTION on `id` (usually the broadcast ID).
    ///
    /// # Errors
    /// Transaction errors.
    pub fn action(&mut self, id: u8) -> Result<Option<Reply>, BusError> {
        self.transact(&InstructionPacket::new(id, Instruction::Action), 0)
    }

    /// SYNC WRITE: one broadcast packet, no replies.
    ///
    /// # Errors
    /// I/O and codec errors.
    pub fn sync_write(&mut self, body: &SyncWrite) -> Result<(), BusError> {
        self.transact(&InstructionPacket::sync_write(*body), 0)
            .map(|_| ())
    }

    /// PINGs every ID in `ids` (one retry at most) and reads the Model Number and Firmware
    /// Version of those that answer. Each absent ID costs two timeouts, about
    /// `2 × (timeout margin + return delay)`: 21 ms with the defaults, 5.4 s for all 254 IDs.
    ///
    /// # Errors
    /// I/O errors only; absent servos are simply not listed.
    pub fn scan(&mut self, ids: impl IntoIterator<Item = u8>) -> Result<Vec<ScanEntry>, BusError> {
        let saved = self.config.retries;
        let mut found = Vec::new();
        for id in ids {
            if id > crate::MAX_ID {
                continue;
            }
            self.config.retries = saved.min(1);
            let ping = self.ping(id);
            self.config.retries = saved;
            let reply = match ping {
                Ok(r) => r,
                Err(e @ (BusError::Open { .. } | BusError::Io { .. })) => return Err(e),
                Err(_) => continue,
            };
            let info = self.read(id, ax12::MODEL_NUMBER_REG.address, 3).ok();
            found.push(ScanEntry {
                id,
                model_number: info.and_then(|r| r.status.u16_at(0)),
                firmware: info.and_then(|r| r.status.u8_at(2)),
                error: reply.status.error,
            });
        }
        self.config.retries = saved;
        Ok(found)
    }

    /// Sends `packet` and, if the servo answers it, waits for its status packet carrying
    /// `reply_params` parameter bytes, retrying on timeouts and bad checksums.
    ///
    /// # Errors
    /// [`BusError::Timeout`], [`BusError::Corrupted`], [`BusError::Io`], [`BusError::Codec`].
    pub fn transact(
        &mut self,
        packet: &InstructionPacket,
        reply_params: usize,
    ) -> Result<Option<Reply>, BusError> {
        let mut wire = [0u8; MAX_PACKET_LEN];
        let n = packet.encode(&mut wire)?;
        let wire = &wire[..n];
        if !packet.expects_reply(self.config.status_return_level) {
            self.send(wire)?;
            return Ok(None);
        }
        let id = packet.id;
        let reply_len = MIN_PACKET_LEN + reply_params;
        // A reply longer than expected is not ours: reject such LENGTH bytes at once.
        self.decoder
            .set_max_length(u8::try_from(reply_params + 2).unwrap_or(u8::MAX));
        let attempts = self.config.retries.saturating_add(1);
        self.stats.servo_mut(id).requests += 1;
        let (mut timeouts, mut bad) = (0u8, 0u8);
        let mut per_attempt = Duration::ZERO;
        for attempt in 0..attempts {
            if attempt > 0 {
                self.stats.retries += 1;
                self.stats.servo_mut(id).retries += 1;
            }
            self.transport
                .discard_input()
                .map_err(|source| BusError::Io {
                    during: "flushing input",
                    source,
                })?;
            self.decoder.clear();
            let sent_at = Instant::now();
            let on_wire_until = self.send(wire)?;
            let deadline = on_wire_until + self.config.reply_window(reply_len);
            per_attempt = deadline.duration_since(sent_at);
            match self.await_reply(id, deadline)? {
                Awaited::Reply(status, at) => {
                    self.record_reply(id, &status);
                    self.wire_free_at = self.wire_free_at.max(at);
                    return Ok(Some(Reply {
                        status,
                        received_at: at,
                        attempts: attempt + 1,
                    }));
                }
                Awaited::Timeout => {
                    timeouts += 1;
                    self.stats.timeouts += 1;
                    self.stats.servo_mut(id).timeouts += 1;
                }
                Awaited::Checksum => {
                    bad += 1;
                    self.stats.checksum_failures += 1;
                    self.stats.servo_mut(id).checksum_failures += 1;
                }
            }
        }
        self.stats.servo_mut(id).failures += 1;
        if bad == 0 {
            Err(BusError::Timeout {
                id,
                attempts,
                per_attempt,
            })
        } else {
            Err(BusError::Corrupted {
                id,
                attempts,
                checksum_failures: bad,
                timeouts,
            })
        }
    }

    /// Sends bytes; returns when they will have left the wire.
    fn send(&mut self, bytes: &[u8]) -> Result<Instant, BusError> {
        self.transport.send(bytes).map_err(|source| BusError::Io {
            during: "sending",
            source,
        })?;
        self.stats.packets_sent += 1;
        self.stats.bytes_sent += bytes.len() as u64;
        let start = self.wire_free_at.max(Instant::now());
        self.wire_free_at = start + self.config.wire_time(bytes.len());
        Ok(self.wire_free_at)
    }

    fn record_reply(&mut self, id: u8, status: &StatusPacket) {
        self.stats.replies += 1;
        let error = status.error;
        if !error.is_empty() {
            self.stats.status_errors += 1;
        }
        let s = self.stats.servo_mut(id);
        s.replies += 1;
        for b in 0..8 {
            if error.bits() & (1 << b) != 0 {
                s.error_flags[b] += 1;
            }
        }
    }

    fn await_reply(&mut self, id: u8, deadline: Instant) -> Result<Awaited, BusError> {
        let mut buf = [0u8; MAX_PACKET_LEN];
        loop {
            let now = Instant::now();
            let n = if now >= deadline {
                0
            } else {
                self.transport
                    .recv(&mut buf, deadline - now)
                    .map_err(|source| BusError::Io {
                        during: "receiving",
                        source,
                    })?
            };
            self.stats.bytes_received += n as u64;
            let at = Instant::now();
            if n == 0 && at >= deadline {
                // Nothing more is coming: give up any partial frame and look behind it.
                while self.decoder.buffered() > 0 {
                    self.decoder.abandon_partial();
                    if let Some(found) = self.scan_events(id, &[], at) {
                        return Ok(found);
                    }
                }
                return Ok(Awaited::Timeout);
            }
            if let Some(found) = self.scan_events(id, &buf[..n], at) {
                return Ok(found);
            }
        }
    }

    fn scan_events(&mut self, id: u8, input: &[u8], at: Instant) -> Option<Awaited> {
        for event in self.decoder.feed(input) {
            match event {
                Ok(frame) if frame.id == id => match StatusPacket::from_frame(&frame) {
                    Ok(status) => return Some(Awaited::Reply(status, at)),
                    Err(_) => self.stats.stray_frames += 1,
                },
                Ok(_) => self.stats.stray_frames += 1,
                Err(_) => return Some(Awaited::Checksum),
            }
        }
        None
    }
}
