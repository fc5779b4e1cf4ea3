//! An incremental, resynchronising Protocol 1.0 frame decoder.
//!
//! Bytes arrive in whatever chunks the serial driver hands over: half a packet, three packets,
//! a packet with line noise in front. [`Decoder`] keeps at most one packet's worth of bytes
//! ([`MAX_PACKET_LEN`] = 259) and yields every checksum-valid frame it can find:
//!
//! 1. Bytes before a `0xFF 0xFF` header are discarded (counted in [`DecoderStats`]).
//! 2. `0xFF 0xFF 0xFF`: `0xFF` is no ID, so the first `0xFF` is dropped and the header looked
//!    for again (an idle line or garbage ending in `0xFF` in front of a real header).
//! 3. A LENGTH below 2, or above the configured maximum ([`Decoder::with_max_length`]), cannot
//!    open a packet: drop the first header byte and rescan.
//! 4. Once LENGTH more bytes are in, the checksum decides. A mismatch yields
//!    [`DecodeError::Checksum`] and drops *only the first header byte*: Protocol 1.0 has no
//!    byte stuffing, so the real packet may begin inside the false frame, and rescanning finds
//!    it.
//!
//! Because the buffer holds one packet at most and every step either completes a frame or
//! drops at least one byte, the decoder needs no allocator, never grows, and never panics on
//! any input (property- and fuzz-tested).
//!
//! A false header with a large LENGTH makes the decoder wait for bytes that may never come (the
//! servo has finished talking). A caller that knows no more bytes are coming — a read that
//! timed out — calls [`Decoder::abandon_partial`] and then [`Decoder::decode`] on no input to
//! recover any packet hidden behind the false header. A bus that knows the longest reply it
//! expects sets [`Decoder::with_max_length`] so that such false headers are rejected at once.

use thiserror::Error;

use crate::protocol::{Frame, MAX_PACKET_LEN, Params, checksum};

/// A frame that was framed correctly but failed its checksum.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// The checksum byte does not match the packet.
    #[error(
        "checksum mismatch on a packet from ID {id}: computed {expected:#04x}, received {found:#04x}"
    )]
    Checksum {
        /// The ID byte of the rejected frame (it may itself be corrupt).
        id: u8,
        /// The LENGTH byte of the rejected frame.
        length: u8,
        /// The checksum computed over the received bytes.
        expected: u8,
        /// The checksum byte received.
        found: u8,
    },
}

/// Counters kept by a [`Decoder`] since it was made.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DecoderStats {
    /// Checksum-valid frames yielded.
    pub frames: u64,
    /// Frames rejected for their checksum.
    pub checksum_errors: u64,
    /// Header candidates rejected for their LENGTH byte (below 2 or above the maximum).
    pub bad_lengths: u64,
    /// Bytes dropped while looking for a header (garbage, and the first byte of each rejected
    /// header).
    pub discarded_bytes: u64,
}

/// Incremental Protocol 1.0 frame decoder with a fixed 259-byte buffer.
///
/// ```
/// use terrastride_dxl::{Decoder, StatusPacket, StatusError};
///
/// let mut dec = Decoder::new();
/// // Garbage, then the e-manual's status packet split across two reads.
/// let mut frames = Vec::new();
/// for chunk in [&[0x13, 0x37, 0xFF, 0xFF, 0x01][..], &[0x02, 0x24, 0xD8][..]] {
///     for event in dec.feed(chunk) {
///         frames.push(event.unwrap());
///     }
/// }
/// let status = StatusPacket::from_frame(&frames[0]).unwrap();
/// assert_eq!(status.error, StatusError::OVERLOAD | StatusError::OVERHEATING);
/// ```
#[derive(Clone)]
pub struct Decoder {
    buf: [u8; MAX_PACKET_LEN],
    len: usize,
    max_length: u8,
    stats: DecoderStats,
}

// Short-lived and never stored: boxing the frame would need an allocator for nothing.
#[allow(clippy::large_enum_variant)]
enum Step {
    Frame(Frame),
    Error(DecodeError),
    NeedMore,
}

impl Decoder {
    /// A decoder accepting any LENGTH up to 255.
    pub const fn new() -> Self {
        Decoder {
            buf: [0; MAX_PACKET_LEN],
            len: 0,
            max_length: 255,
            stats: DecoderStats {
                frames: 0,
                checksum_errors: 0,
                bad_lengths: 0,
                discarded_bytes: 0,
            },
        }
    }

    /// A decoder that rejects LENGTH bytes above `max_length` (clamped to 2–255) at once, so a
    /// corrupted length cannot stall it. A bus reading at most N bytes per READ sets N + 2.
    pub const fn with_max_length(max_length: u8) -> Self {
        let mut d = Decoder::new();
        d.max_length = if max_length < 2 { 2 } else { max_length };
        d
    }

    /// Changes the LENGTH limit (clamped to 2–255); takes effect from the next header examined.
    pub fn set_max_length(&mut self, max_length: u8) {
        self.max_length = max_length.max(2);
    }

    /// The LENGTH limit in force.
    pub fn max_length(&self) -> u8 {
        self.max_length
    }

    /// Counters since construction.
    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    /// Bytes held, waiting for the rest of a packet.
    pub fn buffered(&self) -> usize {
        self.len
    }

    /// Forgets buffered bytes (not the counters).
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Declares that the partial packet in the buffer will never be completed (its first header
    /// byte is dropped), so the next [`Decoder::decode`] rescans the bytes after it. Call this
    /// when a read times out.
    pub fn abandon_partial(&mut self) {
        if self.len > 0 {
            self.discard(1);
        }
    }

    /// Decodes the next event from the buffered bytes and `input`, advancing `input` past the
    /// bytes it took. Returns `None` when `input` is used up and no complete frame is buffered;
    /// call again while it returns `Some`.
    pub fn decode(&mut self, input: &mut &[u8]) -> Option<Result<Frame, DecodeError>> {
        loop {
            match self.step() {
                Step::Frame(f) => return Some(Ok(f)),
                Step::Error(e) => return Some(Err(e)),
                Step::NeedMore => {
                    if input.is_empty() {
                        return None;
                    }
                    // NeedMore means fewer than a whole candidate packet is buffered, and a
                    // packet is at most the buffer's size, so there is room.
                    let room = MAX_PACKET_LEN - self.len;
                    let take = room.min(input.len());
                    if take == 0 {
                        // Unreachable by the argument above; drop a byte rather than spin.
                        self.discard(1);
                        continue;
                    }
                    self.buf[self.len..self.len + take].copy_from_slice(&input[..take]);
                    self.len += take;
                    *input = &input[take..];
                }
            }
        }
    }

    /// An iterator over the events in `input` (frames and checksum errors), in order.
    ///
    /// Drain it: input it has not reached when dropped is discarded.
    pub fn feed<'d, 'i>(&'d mut self, input: &'i [u8]) -> Feed<'d, 'i> {
        Feed {
            decoder: self,
            input,
        }
    }

    fn discard(&mut self, n: usize) {
        let n = n.min(self.len);
        self.buf.copy_within(n..self.len, 0);
        self.len -= n;
    }

    fn step(&mut self) -> Step {
        loop {
            let n = self.len;
            if n == 0 {
                return Step::NeedMore;
            }
            // Find a header: 0xFF followed by 0xFF (or by nothing yet).
            let start = (0..n)
                .find(|&i| self.buf[i] == 0xFF && (i + 1 == n || self.buf[i + 1] == 0xFF))
                .unwrap_or(n);
            if start > 0 {
                self.stats.discarded_bytes += start as u64;
                self.discard(start);
                continue;
            }
            if n < 3 {
                return Step::NeedMore;
            }
            let id = self.buf[2];
            if id == 0xFF {
                self.stats.discarded_bytes += 1;
                self.discard(1);
                continue;
            }
            if n < 4 {
                return Step::NeedMore;
            }
            let length = self.buf[3];
            if length < 2 || length > self.max_length {
                self.stats.bad_lengths += 1;
                self.stats.discarded_bytes += 1;
                self.discard(1);
                continue;
            }
            let total = 4 + usize::from(length);
            if n < total {
                return Step::NeedMore;
            }
            let code = self.buf[4];
            let params = &self.buf[5..total - 1];
            let found = self.buf[total - 1];
            let expected = checksum(id, length, code, params);
            if found != expected {
                self.stats.checksum_errors += 1;
                self.stats.discarded_bytes += 1;
                self.discard(1);
                return Step::Error(DecodeError::Checksum {
                    id,
                    length,
                    expected,
                    found,
                });
            }
            let Ok(params) = Params::from_slice(params) else {
                // Cannot happen: LENGTH <= 255 leaves at most 253 parameter bytes.
                self.discard(1);
                continue;
            };
            self.stats.frames += 1;
            self.discard(total);
            return Step::Frame(Frame { id, code, params });
        }
    }
}

impl Default for Decoder {
    fn default() -> Self {
        Decoder::new()
    }
}

impl core::fmt::Debug for Decoder {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Decoder")
            .field("buffered", &&self.buf[..self.len])
            .field("max_length", &self.max_length)
            .field("stats", &self.stats)
            .finish()
    }
}

/// Iterator returned by [`Decoder::feed`].
pub struct Feed<'d, 'i> {
    decoder: &'d mut Decoder,
    input: &'i [u8],
}

impl Feed<'_, '_> {
    /// Input bytes not yet taken into the decoder.
    pub fn remaining(&self) -> &[u8] {
        self.input
    }
}

impl Iterator for Feed<'_, '_> {
    type Item = Result<Frame, DecodeError>;
    fn next(&mut self) -> Option<Self::Item> {
        self.decoder.decode(&mut self.input)
    }
}
