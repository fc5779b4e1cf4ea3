//! Dynamixel Protocol 1.0 packets: framing, checksum, instructions, status packets, error bits.
//!
//! # Wire format (ROBOTIS e-manual, "Protocol 1.0")
//!
//! Every packet, in both directions, is
//!
//! ```text
//! 0xFF 0xFF  ID  LENGTH  CODE  PARAM_1 … PARAM_N  CHECKSUM
//! ```
//!
//! - `ID` is 0–253 (`0x00`–`0xFD`); 254 (`0xFE`) is the broadcast ID, which every servo executes
//!   and none answers (except that a broadcast PING would make them all answer and collide).
//!   `0xFF` is never a valid ID; the decoder uses that to tell `0xFF 0xFF 0xFF` (idle or garbage
//!   before a header) from a header.
//! - `LENGTH` = N + 2: it counts `CODE`, the parameters and `CHECKSUM`, so it is 2–255 and a
//!   packet carries at most 253 parameter bytes; a whole packet is 6–259 bytes.
//! - `CODE` is the instruction in an instruction packet (controller → servo) and the error
//!   byte in a status packet (servo → controller).
//! - `CHECKSUM` = `!(ID + LENGTH + CODE + PARAM_1 + … + PARAM_N)`, keeping the low byte of the
//!   sum (the bitwise NOT of the byte sum, wrapping).
//!
//! There is no byte stuffing: `0xFF 0xFF` may occur inside the parameters, which is why a
//! decoder that hits a bad checksum must rescan the bytes after the false header rather than
//! skip the whole false frame (see [`crate::Decoder`]).
//!
//! # Instructions used by the AX series
//!
//! | code | instruction | parameters | status packet |
//! | --- | --- | --- | --- |
//! | `0x01` | PING | none | always, even at status return level 0 |
//! | `0x02` | READ | start address, byte count | at level ≥ 1; parameters are the bytes read |
//! | `0x03` | WRITE | start address, bytes… | at level 2 |
//! | `0x04` | REG WRITE | start address, bytes… (held until ACTION) | at level 2 |
//! | `0x05` | ACTION | none | at level 2 (usually broadcast, so none) |
//! | `0x06` | RESET (factory reset, ID back to 1) | none | at level 2 |
//! | `0x83` | SYNC WRITE | start address, L, then per servo: ID, L bytes | never (broadcast) |
//!
//! The AX-12A has no SYNC READ and no BULK READ (`0x92`, MX series only): reading 18 servos
//! takes 18 READ round trips, each paying the servo's return delay. That, not the baud rate,
//! bounds the telemetry rate (see `BENCHMARKS.md`, "Dynamixel bus").

use core::fmt;
use core::ops::Deref;

use bitflags::bitflags;
use thiserror::Error;

/// The two header bytes that open every packet.
pub const HEADER: [u8; 2] = [0xFF, 0xFF];
/// The broadcast ID: every servo executes the instruction and none answers.
pub const BROADCAST_ID: u8 = 0xFE;
/// The highest unicast ID.
pub const MAX_ID: u8 = 0xFD;
/// The most parameter bytes one packet can carry (LENGTH is one byte and counts CODE and CHECKSUM).
pub const MAX_PARAMS: usize = 253;
/// The longest packet on the wire, in bytes: header, ID, LENGTH and LENGTH = 255 more bytes.
pub const MAX_PACKET_LEN: usize = 4 + 255;
/// The shortest packet on the wire, in bytes (no parameters).
pub const MIN_PACKET_LEN: usize = 6;

/// Protocol 1.0 checksum: the bitwise NOT of the low byte of `ID + LENGTH + CODE + Σ params`.
///
/// ```
/// use terrastride_dxl::checksum;
/// // The e-manual's example: ID 1, LENGTH 5, WRITE, params 0x0C 0x64 0xAA → 0xDC.
/// assert_eq!(checksum(0x01, 0x05, 0x03, &[0x0C, 0x64, 0xAA]), 0xDC);
/// ```
pub fn checksum(id: u8, length: u8, code: u8, params: &[u8]) -> u8 {
    let sum = params
        .iter()
        .fold(id.wrapping_add(length).wrapping_add(code), |acc, &b| {
            acc.wrapping_add(b)
        });
    !sum
}

/// Errors from building, encoding or interpreting a packet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Error)]
pub enum CodecError {
    /// The output buffer cannot hold the encoded packet.
    #[error("output buffer holds {available} bytes, the packet needs {needed}")]
    BufferTooSmall {
        /// Bytes the packet needs.
        needed: usize,
        /// Bytes the buffer has.
        available: usize,
    },
    /// More parameter bytes than one packet can carry.
    #[error("{count} parameter bytes exceed the packet maximum of {max}")]
    TooManyParams {
        /// Parameter bytes asked for.
        count: usize,
        /// The maximum ([`MAX_PARAMS`], or fewer where the instruction takes a prefix).
        max: usize,
    },
    /// `0xFF` is not an ID (instructions may use 0–253 and the broadcast 254; status packets 0–253).
    #[error("ID {id:#04x} is not valid here")]
    InvalidId {
        /// The offending ID.
        id: u8,
    },
    /// The instruction code is not one of Protocol 1.0's AX-series instructions.
    #[error("unknown instruction code {code:#04x}")]
    UnknownInstruction {
        /// The code found.
        code: u8,
    },
    /// The instruction carries the wrong number of parameters.
    #[error("{instruction:?} carries {count} parameter bytes, expected {expected}")]
    WrongParamCount {
        /// The instruction.
        instruction: InstructionCode,
        /// Parameter bytes found.
        count: usize,
        /// What the instruction takes.
        expected: &'static str,
    },
    /// A write (WRITE, REG WRITE, or one SYNC WRITE entry) with no data bytes.
    #[error("a write needs at least one data byte")]
    EmptyWrite,
    /// A SYNC WRITE entry whose data length differs from the packet's per-servo length L.
    #[error("SYNC WRITE entry for ID {id} has {got} bytes, the packet's L is {expected}")]
    SyncWriteEntryLength {
        /// The entry's ID.
        id: u8,
        /// The packet's per-servo data length.
        expected: u8,
        /// The entry's data length.
        got: usize,
    },
    /// A SYNC WRITE body that is not a whole number of (ID, L bytes) entries.
    #[error(
        "SYNC WRITE body of {body_len} bytes is not a whole number of {entry_len}-byte entries"
    )]
    SyncWriteLayout {
        /// Bytes after the address and L.
        body_len: usize,
        /// 1 + L.
        entry_len: usize,
    },
}

/// A fixed-capacity parameter buffer (at most [`MAX_PARAMS`] bytes), so packets need no allocator.
#[derive(Clone, Copy)]
pub struct Params {
    len: u8,
    bytes: [u8; MAX_PARAMS],
}

impl Params {
    /// An empty buffer.
    pub const fn new() -> Self {
        Params {
            len: 0,
            bytes: [0; MAX_PARAMS],
        }
    }

    /// A buffer holding `bytes`.
    ///
    /// # Errors
    /// [`CodecError::TooManyParams`] if `bytes` is longer than [`MAX_PARAMS`].
    pub fn from_slice(bytes: &[u8]) -> Result<Self, CodecError> {
        let mut p = Params::new();
        p.extend_from_slice(bytes)?;
        Ok(p)
    }

    /// Appends one byte.
    ///
    /// # Errors
    /// [`CodecError::TooManyParams`] when full.
    pub fn push(&mut self, byte: u8) -> Result<(), CodecError> {
        self.extend_from_slice(&[byte])
    }

    /// Appends bytes, all or none.
    ///
    /// # Errors
    /// [`CodecError::TooManyParams`] if the result would exceed [`MAX_PARAMS`].
    pub fn extend_from_slice(&mut self, bytes: &[u8]) -> Result<(), CodecError> {
        let start = usize::from(self.len);
        let end = start + bytes.len();
        if end > MAX_PARAMS {
            return Err(CodecError::TooManyParams {
                count: end,
                max: MAX_PARAMS,
            });
        }
        self.bytes[start..end].copy_from_slice(bytes);
        // `end <= MAX_PARAMS = 253`, so it fits a u8.
        self.len = end as u8;
        Ok(())
    }

    /// The bytes held.
    pub fn as_slice(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }
}

impl Default for Params {
    fn default() -> Self {
        Params::new()
    }
}

impl Deref for Params {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        self.as_slice()
    }
}

impl PartialEq for Params {
    fn eq(&self, other: &Self) -> bool {
        self.as_slice() == other.as_slice()
    }
}
impl Eq for Params {}

impl fmt::Debug for Params {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Params({:02X?})", self.as_slice())
    }
}

/// A checksum-verified packet as framed on the wire, before it is read as an instruction or a
/// status packet (the framing is the same both ways).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frame {
    /// The ID byte.
    pub id: u8,
    /// The instruction code (instruction packet) or error byte (status packet).
    pub code: u8,
    /// The parameter bytes.
    pub params: Params,
}

impl Frame {
    /// Bytes this frame takes on the wire: 6 + parameters.
    pub fn wire_len(&self) -> usize {
        MIN_PACKET_LEN + self.params.len()
    }

    /// Encodes the frame (header, ID, LENGTH, CODE, params, checksum) into `out`.
    ///
    /// # Errors
    /// [`CodecError::BufferTooSmall`] if `out` is shorter than [`Frame::wire_len`];
    /// [`CodecError::InvalidId`] for ID `0xFF`, which could not be framed unambiguously.
    pub fn encode(&self, out: &mut [u8]) -> Result<usize, CodecError> {
        if self.id == 0xFF {
            return Err(CodecError::InvalidId { id: self.id });
        }
        let n = self.wire_len();
        if out.len() < n {
            return Err(CodecError::BufferTooSmall {
                needed: n,
                available: out.len(),
            });
        }
        // params.len() <= 253, so LENGTH <= 255.
        let length = (self.params.len() + 2) as u8;
        out[0] = HEADER[0];
        out[1] = HEADER[1];
        out[2] = self.id;
        out[3] = length;
        out[4] = self.code;
        out[5..5 + self.params.len()].copy_from_slice(&self.params);
        out[n - 1] = checksum(self.id, length, self.code, &self.params);
        Ok(n)
    }

    /// Encodes into a new vector.
    ///
    /// # Errors
    /// As [`Frame::encode`].
    #[cfg(feature = "std")]
    pub fn to_vec(&self) -> Result<Vec<u8>, CodecError> {
        let mut v = vec![0; self.wire_len()];
        self.encode(&mut v)?;
        Ok(v)
    }
}

/// Protocol 1.0 instruction codes understood by the AX series.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum InstructionCode {
    /// Ask for a status packet (presence check).
    Ping = 0x01,
    /// Read bytes from the control table.
    Read = 0x02,
    /// Write bytes to the control table, now.
    Write = 0x03,
    /// Write bytes to the control table on the next ACTION.
    RegWrite = 0x04,
    /// Execute the registered REG WRITE.
    Action = 0x05,
    /// Factory reset of the control table (the ID becomes 1).
    Reset = 0x06,
    /// Write the same address range on several servos with one broadcast packet.
    SyncWrite = 0x83,
}

impl InstructionCode {
    /// The code for `byte`, if it is one of the above.
    pub const fn from_u8(byte: u8) -> Option<Self> {
        Some(match byte {
            0x01 => InstructionCode::Ping,
            0x02 => InstructionCode::Read,
            0x03 => InstructionCode::Write,
            0x04 => InstructionCode::RegWrite,
            0x05 => InstructionCode::Action,
            0x06 => InstructionCode::Reset,
            0x83 => InstructionCode::SyncWrite,
            _ => return None,
        })
    }
}

/// The body of a SYNC WRITE: one start address, one per-servo length L, and (ID, L bytes) entries.
///
/// The packet's LENGTH is (L + 1) · N + 4 for N servos; with 253 parameter bytes at most, 18
/// servos fit for L ≤ 12 (goal position and moving speed together are L = 4: 94 bytes on the
/// wire, 0.94 ms at 1 Mbps).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SyncWrite {
    address: u8,
    data_len: u8,
    body: Params,
}

impl SyncWrite {
    /// An empty SYNC WRITE of `data_len` bytes per servo starting at `address`.
    ///
    /// # Errors
    /// [`CodecError::EmptyWrite`] if `data_len` is 0; [`CodecError::TooManyParams`] if not even
    /// one entry would fit.
    pub fn new(address: u8, data_len: u8) -> Result<Self, CodecError> {
        if data_len == 0 {
            return Err(CodecError::EmptyWrite);
        }
        if 2 + 1 + usize::from(data_len) > MAX_PARAMS {
            return Err(CodecError::TooManyParams {
                count: 3 + usize::from(data_len),
                max: MAX_PARAMS,
            });
        }
        Ok(SyncWrite {
            address,
            data_len,
            body: Params::new(),
        })
    }

    /// Adds one servo's entry.
    ///
    /// # Errors
    /// [`CodecError::SyncWriteEntryLength`] if `data` is not L bytes, [`CodecError::InvalidId`]
    /// for an ID above 253, [`CodecError::TooManyParams`] when the packet is full.
    pub fn push(&mut self, id: u8, data: &[u8]) -> Result<(), CodecError> {
        if id > MAX_ID {
            return Err(CodecError::InvalidId { id });
        }
        if data.len() != usize::from(self.data_len) {
            return Err(CodecError::SyncWriteEntryLength {
                id,
                expected: self.data_len,
                got: data.len(),
            });
        }
        let need = 2 + self.body.len() + 1 + data.len();
        if need > MAX_PARAMS {
            return Err(CodecError::TooManyParams {
                count: need,
                max: MAX_PARAMS,
            });
        }
        self.body.push(id)?;
        self.body.extend_from_slice(data)
    }

    /// The start address written on every servo.
    pub fn address(&self) -> u8 {
        self.address
    }

    /// Bytes written per servo (L).
    pub fn data_len(&self) -> u8 {
        self.data_len
    }

    /// Number of servo entries.
    pub fn len(&self) -> usize {
        self.body.len() / (usize::from(self.data_len) + 1)
    }

    /// Whether there are no entries.
    pub fn is_empty(&self) -> bool {
        self.body.is_empty()
    }

    /// The (ID, data) entries in packet order.
    pub fn entries(&self) -> impl Iterator<Item = (u8, &[u8])> + '_ {
        self.body
            .chunks_exact(usize::from(self.data_len) + 1)
            .map(|c| (c[0], &c[1..]))
    }
}

/// An instruction, with its parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Instruction {
    /// PING: answers with an empty status packet.
    Ping,
    /// READ `length` bytes from `address`.
    Read {
        /// Start address in the control table.
        address: u8,
        /// Number of bytes (1–253 in framing terms; the AX-12A table is 50 bytes).
        length: u8,
    },
    /// WRITE `data` at `address`, executed on arrival.
    Write {
        /// Start address.
        address: u8,
        /// Bytes (1–252).
        data: Params,
    },
    /// REG WRITE: like WRITE, held until ACTION (sets the Registered register to 1).
    RegWrite {
        /// Start address.
        address: u8,
        /// Bytes (1–252).
        data: Params,
    },
    /// ACTION: executes the registered REG WRITE.
    Action,
    /// RESET: factory defaults.
    Reset,
    /// SYNC WRITE: several servos, one packet, no replies.
    SyncWrite(SyncWrite),
}

impl Instruction {
    /// The instruction's code.
    pub fn code(&self) -> InstructionCode {
        match self {
            Instruction::Ping => InstructionCode::Ping,
            Instruction::Read { .. } => InstructionCode::Read,
            Instruction::Write { .. } => InstructionCode::Write,
            Instruction::RegWrite { .. } => InstructionCode::RegWrite,
            Instruction::Action => InstructionCode::Action,
            Instruction::Reset => InstructionCode::Reset,
            Instruction::SyncWrite(_) => InstructionCode::SyncWrite,
        }
    }

    /// A WRITE of `data` at `address`.
    ///
    /// # Errors
    /// [`CodecError::EmptyWrite`], or [`CodecError::TooManyParams`] beyond 252 bytes.
    pub fn write(address: u8, data: &[u8]) -> Result<Self, CodecError> {
        Ok(Instruction::Write {
            address,
            data: write_data(data)?,
        })
    }

    /// A REG WRITE of `data` at `address`.
    ///
    /// # Errors
    /// As [`Instruction::write`].
    pub fn reg_write(address: u8, data: &[u8]) -> Result<Self, CodecError> {
        Ok(Instruction::RegWrite {
            address,
            data: write_data(data)?,
        })
    }
}

fn write_data(data: &[u8]) -> Result<Params, CodecError> {
    if data.is_empty() {
        return Err(CodecError::EmptyWrite);
    }
    if data.len() > MAX_PARAMS - 1 {
        return Err(CodecError::TooManyParams {
            count: data.len(),
            max: MAX_PARAMS - 1,
        });
    }
    Params::from_slice(data)
}

/// An instruction packet: controller → servo(s).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InstructionPacket {
    /// Target ID, 0–253, or [`BROADCAST_ID`].
    pub id: u8,
    /// What to do.
    pub instruction: Instruction,
}

impl InstructionPacket {
    /// A packet for `id`.
    pub const fn new(id: u8, instruction: Instruction) -> Self {
        InstructionPacket { id, instruction }
    }

    /// PING `id`.
    pub const fn ping(id: u8) -> Self {
        Self::new(id, Instruction::Ping)
    }

    /// READ `length` bytes at `address` from `id`.
    pub const fn read(id: u8, address: u8, length: u8) -> Self {
        Self::new(id, Instruction::Read { address, length })
    }

    /// A SYNC WRITE, addressed to the broadcast ID as the protocol requires.
    pub const fn sync_write(body: SyncWrite) -> Self {
        Self::new(BROADCAST_ID, Instruction::SyncWrite(body))
    }

    /// Whether a servo answers this packet, given its Status Return Level (register 16:
    /// 0 = PING only, 1 = PING and READ, 2 = all). Broadcasts are never answered.
    pub fn expects_reply(&self, status_return_level: u8) -> bool {
        if self.id == BROADCAST_ID {
            return false;
        }
        match self.instruction {
            Instruction::Ping => true,
            Instruction::Read { .. } => status_return_level >= 1,
            Instruction::SyncWrite(_) => false,
            _ => status_return_level >= 2,
        }
    }

    /// The frame this packet is sent as.
    ///
    /// # Errors
    /// [`CodecError::InvalidId`] for ID `0xFF`; [`CodecError::EmptyWrite`] /
    /// [`CodecError::TooManyParams`] for writes built by hand with bad data.
    pub fn to_frame(&self) -> Result<Frame, CodecError> {
        if self.id == 0xFF {
            return Err(CodecError::InvalidId { id: self.id });
        }
        let mut params = Params::new();
        match &self.instruction {
            Instruction::Ping | Instruction::Action | Instruction::Reset => {}
            Instruction::Read { address, length } => {
                params.extend_from_slice(&[*address, *length])?;
            }
            Instruction::Write { address, data } | Instruction::RegWrite { address, data } => {
                if data.is_empty() {
                    return Err(CodecError::EmptyWrite);
                }
                params.push(*address)?;
                params.extend_from_slice(data)?;
            }
            Instruction::SyncWrite(sw) => {
                params.extend_from_slice(&[sw.address, sw.data_len])?;
                params.extend_from_slice(&sw.body)?;
            }
        }
        Ok(Frame {
            id: self.id,
            code: self.instruction.code() as u8,
            params,
        })
    }

    /// Bytes on the wire.
    ///
    /// # Errors
    /// As [`InstructionPacket::to_frame`].
    pub fn wire_len(&self) -> Result<usize, CodecError> {
        Ok(self.to_frame()?.wire_len())
    }

    /// Encodes the packet into `out`, returning the bytes written.
    ///
    /// # Errors
    /// As [`InstructionPacket::to_frame`] and [`Frame::encode`].
    pub fn encode(&self, out: &mut [u8]) -> Result<usize, CodecError> {
        self.to_frame()?.encode(out)
    }

    /// Encodes into a new vector.
    ///
    /// # Errors
    /// As [`InstructionPacket::encode`].
    #[cfg(feature = "std")]
    pub fn to_vec(&self) -> Result<Vec<u8>, CodecError> {
        self.to_frame()?.to_vec()
    }

    /// Reads a frame as an instruction packet.
    ///
    /// # Errors
    /// [`CodecError::UnknownInstruction`], [`CodecError::WrongParamCount`],
    /// [`CodecError::SyncWriteLayout`] or [`CodecError::EmptyWrite`] when the frame is not a
    /// well-formed AX-series instruction.
    pub fn from_frame(frame: &Frame) -> Result<Self, CodecError> {
        let code = InstructionCode::from_u8(frame.code)
            .ok_or(CodecError::UnknownInstruction { code: frame.code })?;
        let p = frame.params.as_slice();
        let wrong = |expected| CodecError::WrongParamCount {
            instruction: code,
            count: p.len(),
            expected,
        };
        let instruction = match code {
            InstructionCode::Ping | InstructionCode::Action | InstructionCode::Reset => {
                if !p.is_empty() {
                    return Err(wrong("0"));
                }
                match code {
                    InstructionCode::Ping => Instruction::Ping,
                    InstructionCode::Action => Instruction::Action,
                    _ => Instruction::Reset,
                }
            }
            InstructionCode::Read => {
                if p.len() != 2 {
                    return Err(wrong("2"));
                }
                Instruction::Read {
                    address: p[0],
                    length: p[1],
                }
            }
            InstructionCode::Write | InstructionCode::RegWrite => {
                if p.len() < 2 {
                    return Err(wrong("at least 2 (address and data)"));
                }
                let data = Params::from_slice(&p[1..])?;
                if code == InstructionCode::Write {
                    Instruction::Write {
                        address: p[0],
                        data,
                    }
                } else {
                    Instruction::RegWrite {
                        address: p[0],
                        data,
                    }
                }
            }
            InstructionCode::SyncWrite => {
                if p.len() < 2 {
                    return Err(wrong("at least 2 (address and L)"));
                }
                let (address, data_len) = (p[0], p[1]);
                if data_len == 0 {
                    return Err(CodecError::EmptyWrite);
                }
                let body = &p[2..];
                let entry_len = usize::from(data_len) + 1;
                if body.is_empty() || body.len() % entry_len != 0 {
                    return Err(CodecError::SyncWriteLayout {
                        body_len: body.len(),
                        entry_len,
                    });
                }
                Instruction::SyncWrite(SyncWrite {
                    address,
                    data_len,
                    body: Params::from_slice(body)?,
                })
            }
        };
        Ok(InstructionPacket {
            id: frame.id,
            instruction,
        })
    }
}

bitflags! {
    /// The error byte of a status packet (Protocol 1.0, AX series). Bit 7 is always 0 on a
    /// real servo; a set bit 7 is kept (see [`StatusError::bits`]) but named by no flag.
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
    pub struct StatusError: u8 {
        /// Bit 0: input voltage outside the Min/Max Voltage Limit (registers 12, 13).
        const INPUT_VOLTAGE = 0x01;
        /// Bit 1: Goal Position written outside the CW/CCW Angle Limits (registers 6, 8).
        const ANGLE_LIMIT = 0x02;
        /// Bit 2: internal temperature above the Temperature Limit (register 11).
        const OVERHEATING = 0x04;
        /// Bit 3: an instruction parameter out of range (e.g. a READ past the table).
        const RANGE = 0x08;
        /// Bit 4: the servo received an instruction packet with a bad checksum.
        const CHECKSUM = 0x10;
        /// Bit 5: the load cannot be held with the set torque limit.
        const OVERLOAD = 0x20;
        /// Bit 6: undefined instruction, or ACTION without a registered REG WRITE.
        const INSTRUCTION = 0x40;
    }
}

impl StatusError {
    /// Every named flag with its e-manual name, in bit order (for reports).
    pub const NAMED: [(StatusError, &'static str); 7] = [
        (StatusError::INPUT_VOLTAGE, "input voltage"),
        (StatusError::ANGLE_LIMIT, "angle limit"),
        (StatusError::OVERHEATING, "overheating"),
        (StatusError::RANGE, "range"),
        (StatusError::CHECKSUM, "checksum"),
        (StatusError::OVERLOAD, "overload"),
        (StatusError::INSTRUCTION, "instruction"),
    ];
}

impl fmt::Display for StatusError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_empty() {
            return f.write_str("no error");
        }
        let mut first = true;
        for (flag, name) in StatusError::NAMED {
            if self.contains(flag) {
                if !first {
                    f.write_str(", ")?;
                }
                f.write_str(name)?;
                first = false;
            }
        }
        if self.bits() & 0x80 != 0 {
            if !first {
                f.write_str(", ")?;
            }
            f.write_str("bit 7")?;
        }
        Ok(())
    }
}

/// A status packet: servo → controller, the answer to one instruction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StatusPacket {
    /// The answering servo, 0–253.
    pub id: u8,
    /// The error flags the servo reports.
    pub error: StatusError,
    /// The bytes read (READ), or none.
    pub params: Params,
}

impl StatusPacket {
    /// A status packet with no parameters.
    pub fn new(id: u8, error: StatusError) -> Self {
        StatusPacket {
            id,
            error,
            params: Params::new(),
        }
    }

    /// A status packet carrying `params` (a READ's answer).
    ///
    /// # Errors
    /// [`CodecError::TooManyParams`] beyond 253 bytes.
    pub fn with_params(id: u8, error: StatusError, params: &[u8]) -> Result<Self, CodecError> {
        Ok(StatusPacket {
            id,
            error,
            params: Params::from_slice(params)?,
        })
    }

    /// The frame this packet is sent as.
    pub fn to_frame(&self) -> Frame {
        Frame {
            id: self.id,
            code: self.error.bits(),
            params: self.params,
        }
    }

    /// Encodes the packet into `out`, returning the bytes written.
    ///
    /// # Errors
    /// [`CodecError::InvalidId`] for IDs 254 and 255 (no servo answers as broadcast);
    /// [`CodecError::BufferTooSmall`].
    pub fn encode(&self, out: &mut [u8]) -> Result<usize, CodecError> {
        if self.id > MAX_ID {
            return Err(CodecError::InvalidId { id: self.id });
        }
        self.to_frame().encode(out)
    }

    /// Encodes into a new vector.
    ///
    /// # Errors
    /// As [`StatusPacket::encode`].
    #[cfg(feature = "std")]
    pub fn to_vec(&self) -> Result<Vec<u8>, CodecError> {
        let mut v = vec![0; self.to_frame().wire_len()];
        self.encode(&mut v)?;
        Ok(v)
    }

    /// Reads a frame as a status packet.
    ///
    /// # Errors
    /// [`CodecError::InvalidId`] for IDs above 253.
    pub fn from_frame(frame: &Frame) -> Result<Self, CodecError> {
        if frame.id > MAX_ID {
            return Err(CodecError::InvalidId { id: frame.id });
        }
        Ok(StatusPacket {
            id: frame.id,
            error: StatusError::from_bits_retain(frame.code),
            params: frame.params,
        })
    }

    /// The parameter byte at `offset`.
    pub fn u8_at(&self, offset: usize) -> Option<u8> {
        self.params.get(offset).copied()
    }

    /// Two parameters as a little-endian word (the control table's byte order: low byte first).
    pub fn u16_at(&self, offset: usize) -> Option<u16> {
        let lo = *self.params.get(offset)?;
        let hi = *self.params.get(offset + 1)?;
        Some(u16::from_le_bytes([lo, hi]))
    }
}

/// Bytes on the wire of a READ of `length` bytes (8) and of its status packet (6 + `length`).
pub const fn read_wire_lens(length: u8) -> (usize, usize) {
    (8, MIN_PACKET_LEN + length as usize)
}

/// Time on the wire for `bytes` bytes at `baud` bit/s, in microseconds: 8N1 framing spends 10
/// bit times per byte (start bit, 8 data bits, stop bit).
pub fn wire_time_us(bytes: usize, baud: u32) -> f64 {
    if baud == 0 {
        return f64::INFINITY;
    }
    bytes as f64 * 10.0 * 1e6 / f64::from(baud)
}
