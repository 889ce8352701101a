//! The 12-byte FCI TCP header and an incremental, bounded framer for TCP byte streams.
//!
//! The framer is generic over the header so the gripper's 10-byte header
//! ([`super::gripper::Header`]) reuses it.

use super::codec::{Reader, Writer, ensure_room};
use super::errors::FciError;

/// Header of every FCI TCP message (spec §2.2): little-endian, packed, 12 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct Header {
    /// Command id (see [`super::CommandKind::id`]; depends on the version).
    pub command: u32,
    /// Per-connection request counter; a response repeats its request's value.
    pub command_id: u32,
    /// Total message length in bytes, header included.
    pub size: u32,
}

impl Header {
    /// Encoded length of the header.
    pub const LEN: usize = 12;

    /// Builds a header for a message whose payload is `payload_len` bytes.
    pub fn for_payload(
        command: u32,
        command_id: u32,
        payload_len: usize,
    ) -> Result<Self, FciError> {
        let size =
            u32::try_from(Self::LEN + payload_len).map_err(|_| FciError::MessageTooLarge {
                size: Self::LEN + payload_len,
                max: u32::MAX as usize,
            })?;
        Ok(Self {
            command,
            command_id,
            size,
        })
    }

    /// Decodes the first 12 bytes of `bytes` (more bytes are ignored).
    ///
    /// A size field below 12 is [`FciError::SizeBelowHeader`].
    pub fn decode(bytes: &[u8]) -> Result<Self, FciError> {
        let mut r = Reader::new(bytes, "FCI header");
        let header = Self {
            command: r.u32()?,
            command_id: r.u32()?,
            size: r.u32()?,
        };
        if (header.size as usize) < Self::LEN {
            return Err(FciError::SizeBelowHeader {
                size: header.size,
                header_len: Self::LEN,
            });
        }
        Ok(header)
    }

    /// Writes the header into the first 12 bytes of `buf`; returns 12.
    pub fn encode(&self, buf: &mut [u8]) -> Result<usize, FciError> {
        ensure_room(buf, Self::LEN)?;
        let mut w = Writer::new(buf);
        w.u32(self.command)?;
        w.u32(self.command_id)?;
        w.u32(self.size)?;
        Ok(Self::LEN)
    }

    /// The header as 12 bytes.
    pub fn to_bytes(&self) -> [u8; Self::LEN] {
        let mut out = [0u8; Self::LEN];
        out[0..4].copy_from_slice(&self.command.to_le_bytes());
        out[4..8].copy_from_slice(&self.command_id.to_le_bytes());
        out[8..12].copy_from_slice(&self.size.to_le_bytes());
        out
    }

    /// Payload length announced by the size field.
    pub fn payload_len(&self) -> usize {
        (self.size as usize).saturating_sub(Self::LEN)
    }

    /// Checks that `message` (header included) is exactly `size` bytes long.
    pub(crate) fn check_len(size: u32, message: &[u8]) -> Result<(), FciError> {
        if size as usize != message.len() {
            return Err(FciError::SizeMismatch {
                header: size,
                actual: message.len(),
            });
        }
        Ok(())
    }
}

/// A length-prefixed TCP header the [`Framer`] can split a stream on.
pub trait FrameHeader: Sized + Copy {
    /// Encoded header length.
    const LEN: usize;
    /// Decodes the header (validating the size field against `LEN`).
    fn decode_header(bytes: &[u8]) -> Result<Self, FciError>;
    /// Total message length, header included.
    fn total_size(&self) -> usize;
}

impl FrameHeader for Header {
    const LEN: usize = Header::LEN;
    fn decode_header(bytes: &[u8]) -> Result<Self, FciError> {
        Header::decode(bytes)
    }
    fn total_size(&self) -> usize {
        self.size as usize
    }
}

/// One complete message cut from the stream by a [`Framer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawMessage<'a, H> {
    /// The decoded header.
    pub header: H,
    /// The whole message, header included (`bytes.len() == header size`).
    pub bytes: &'a [u8],
}

impl<H: FrameHeader> RawMessage<'_, H> {
    /// The payload after the header.
    pub fn payload(&self) -> &[u8] {
        self.bytes.get(H::LEN..).unwrap_or(&[])
    }
}

/// Default largest message a framer accepts: 64 MiB (room for a LoadModelLibrary `.so`).
pub const DEFAULT_MAX_MESSAGE: usize = 64 * 1024 * 1024;

/// Incremental framer for a TCP byte stream of length-prefixed messages.
///
/// Feed received bytes with [`Framer::push`] and take complete messages with
/// [`Framer::next_message`]. The buffer never holds more than `max_message` bytes:
/// `push` accepts only what fits and returns how many bytes it took, so the caller
/// keeps the rest and pushes it after draining messages. A size field below the header
/// length or above `max_message` is an error and poisons the framer (TCP has no way to
/// resynchronise); [`Framer::reset`] clears it for a new connection.
#[derive(Debug, Clone)]
pub struct Framer<H> {
    buf: Vec<u8>,
    consumed: usize,
    max_message: usize,
    failed: Option<FciError>,
    _header: core::marker::PhantomData<H>,
}

/// Framer for the arm's TCP port 1337.
pub type TcpFramer = Framer<Header>;

impl<H: FrameHeader> Framer<H> {
    /// A framer that accepts messages up to `max_message` bytes (at least one header).
    pub fn new(max_message: usize) -> Self {
        Self {
            buf: Vec::new(),
            consumed: 0,
            max_message: max_message.max(H::LEN),
            failed: None,
            _header: core::marker::PhantomData,
        }
    }

    /// The configured maximum message size.
    pub fn max_message(&self) -> usize {
        self.max_message
    }

    /// Bytes buffered and not yet returned as a message.
    pub fn buffered(&self) -> usize {
        self.buf.len() - self.consumed
    }

    /// Drops buffered bytes and any error (for a new connection).
    pub fn reset(&mut self) {
        self.buf.clear();
        self.consumed = 0;
        self.failed = None;
    }

    fn compact(&mut self) {
        if self.consumed > 0 {
            self.buf.drain(..self.consumed);
            self.consumed = 0;
        }
    }

    /// Appends as many bytes of `data` as fit in the bounded buffer; returns that count.
    pub fn push(&mut self, data: &[u8]) -> usize {
        self.compact();
        let room = self.max_message - self.buf.len();
        let n = room.min(data.len());
        self.buf.extend_from_slice(data.get(..n).unwrap_or(&[]));
        n
    }

    /// The next complete message, `Ok(None)` if more bytes are needed.
    pub fn next_message(&mut self) -> Result<Option<RawMessage<'_, H>>, FciError> {
        if let Some(e) = &self.failed {
            return Err(e.clone());
        }
        self.compact();
        if self.buf.len() < H::LEN {
            return Ok(None);
        }
        let header = match H::decode_header(&self.buf) {
            Ok(h) => h,
            Err(e) => {
                self.failed = Some(e.clone());
                return Err(e);
            }
        };
        let size = header.total_size();
        if size > self.max_message {
            let e = FciError::MessageTooLarge {
                size,
                max: self.max_message,
            };
            self.failed = Some(e.clone());
            return Err(e);
        }
        if self.buf.len() < size {
            return Ok(None);
        }
        self.consumed = size;
        Ok(self
            .buf
            .get(..size)
            .map(|bytes| RawMessage { header, bytes }))
    }
}

impl<H: FrameHeader> Default for Framer<H> {
    fn default() -> Self {
        Self::new(DEFAULT_MAX_MESSAGE)
    }
}
