//! One Xbus frame: `FA BID MID LEN [EXT_LEN_HI EXT_LEN_LO] DATA… CS`.
//!
//! LEN 0–254 is the payload length; LEN 0xFF announces a big-endian u16 extended length.
//! The checksum makes every byte after the preamble (BID through CS) sum to 0 modulo 256.

use super::{Error, MessageId, wire};

/// The first byte of every frame.
pub const PREAMBLE: u8 = 0xFA;
/// Bus id of the master / the device itself (the only one MTi clients use).
pub const BID_MASTER: u8 = 0xFF;
/// Bus id 0x00: broadcast (Awinda station firmware 1.0.9 wrongly sends flushing indications with it).
pub const BID_BROADCAST: u8 = 0x00;
/// LEN byte value announcing a 2-byte extended length.
pub const EXTENDED_LENGTH: u8 = 0xFF;
/// Largest payload a standard (non-extended) frame can carry.
pub const MAX_STANDARD_PAYLOAD: usize = 254;
/// Default bound on the extended payload length. The spec recalls 2048 [INF]; the Awinda
/// traffic seen is at most 1320 B (eMTS), so this covers everything observed.
pub const MAX_PAYLOAD_LEN: usize = 2048;
/// Largest payload the wire format itself can express (u16 extended length).
pub const WIRE_MAX_PAYLOAD: usize = u16::MAX as usize;

/// The checksum byte for the bytes after the preamble up to the last data byte.
pub fn checksum(bid_through_data: &[u8]) -> u8 {
    bid_through_data
        .iter()
        .fold(0u8, |acc, b| acc.wrapping_add(*b))
        .wrapping_neg()
}

/// Length of the header (preamble through length bytes) for a payload of `len` bytes.
fn header_len(len: usize, extended: bool) -> usize {
    if extended || len > MAX_STANDARD_PAYLOAD {
        6
    } else {
        4
    }
}

/// Encodes a frame into `out` without allocating; returns the number of bytes written.
/// Payloads above 254 bytes use the extended length.
pub fn encode_frame(
    bus_id: u8,
    message_id: u8,
    payload: &[u8],
    out: &mut [u8],
) -> Result<usize, Error> {
    encode_frame_with(bus_id, message_id, payload, false, out)
}

fn encode_frame_with(
    bus_id: u8,
    message_id: u8,
    payload: &[u8],
    force_extended: bool,
    out: &mut [u8],
) -> Result<usize, Error> {
    let len = payload.len();
    if len > WIRE_MAX_PAYLOAD {
        return Err(Error::PayloadTooLong {
            len,
            max: WIRE_MAX_PAYLOAD,
        });
    }
    let hdr = header_len(len, force_extended);
    let total = hdr + len + 1;
    if out.len() < total {
        return Err(Error::BufferTooSmall {
            needed: total,
            have: out.len(),
        });
    }
    let mut w = wire::Writer::new(out);
    w.u8(PREAMBLE)?;
    w.u8(bus_id)?;
    w.u8(message_id)?;
    if hdr == 6 {
        w.u8(EXTENDED_LENGTH)?;
        w.u16(len as u16)?;
    } else {
        w.u8(len as u8)?;
    }
    w.put(payload)?;
    let sum = out
        .get(1..hdr + len)
        .map(checksum)
        .ok_or(Error::BufferTooSmall {
            needed: total,
            have: 0,
        })?;
    let mut w = wire::Writer::new(out);
    w.patch_u8(hdr + len, sum)?;
    Ok(total)
}

/// A frame borrowed from a buffer (zero-copy decode).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameRef<'a> {
    /// Bus id (0xFF master, 1..N an Awinda MTw's position in the Configuration list).
    pub bus_id: u8,
    /// Raw message id.
    pub message_id: u8,
    /// Payload bytes.
    pub payload: &'a [u8],
    /// Whether the frame used the 0xFF extended length form.
    pub extended_length: bool,
}

/// Result of looking at the start of a buffer for one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Scan {
    /// More bytes are needed; the argument is the total frame length if known.
    Incomplete,
    /// The declared payload length exceeds the limit.
    Oversized(usize),
    /// A complete frame of this total length whose checksum fails.
    BadChecksum(usize, u8),
    /// A complete, valid frame of this total length.
    Frame(usize),
}

/// Inspects `bytes` (which must start with the preamble) for one frame.
pub(crate) fn scan(bytes: &[u8], max_payload: usize) -> Scan {
    let (hdr, len) = match bytes.get(3) {
        None => return Scan::Incomplete,
        Some(&EXTENDED_LENGTH) => match (bytes.get(4), bytes.get(5)) {
            (Some(&hi), Some(&lo)) => (6, usize::from(u16::from_be_bytes([hi, lo]))),
            _ => return Scan::Incomplete,
        },
        Some(&l) => (4, usize::from(l)),
    };
    if len > max_payload {
        return Scan::Oversized(len);
    }
    let total = hdr + len + 1;
    match bytes.get(1..total) {
        None => Scan::Incomplete,
        Some(body) => {
            let sum = body.iter().fold(0u8, |a, b| a.wrapping_add(*b));
            if sum == 0 {
                Scan::Frame(total)
            } else {
                Scan::BadChecksum(total, sum)
            }
        }
    }
}

impl<'a> FrameRef<'a> {
    /// Decodes one frame at the start of `bytes`; returns it and the bytes it used.
    pub fn decode_prefix(bytes: &'a [u8]) -> Result<(Self, usize), Error> {
        let first = *bytes
            .first()
            .ok_or(Error::Truncated { needed: 5, have: 0 })?;
        if first != PREAMBLE {
            return Err(Error::BadPreamble { found: first });
        }
        match scan(bytes, WIRE_MAX_PAYLOAD) {
            Scan::Incomplete => {
                let needed = match (bytes.get(3), bytes.get(4), bytes.get(5)) {
                    (Some(&EXTENDED_LENGTH), Some(&hi), Some(&lo)) => {
                        7 + usize::from(u16::from_be_bytes([hi, lo]))
                    }
                    (Some(&EXTENDED_LENGTH), _, _) => 7,
                    (Some(&l), _, _) => 5 + usize::from(l),
                    _ => 5,
                };
                Err(Error::Truncated {
                    needed,
                    have: bytes.len(),
                })
            }
            Scan::Oversized(len) => Err(Error::PayloadTooLong {
                len,
                max: WIRE_MAX_PAYLOAD,
            }),
            Scan::BadChecksum(_, sum) => Err(Error::BadChecksum { sum }),
            Scan::Frame(total) => {
                let extended = bytes.get(3) == Some(&EXTENDED_LENGTH);
                let hdr = if extended { 6 } else { 4 };
                let payload = bytes.get(hdr..total - 1).ok_or(Error::Truncated {
                    needed: total,
                    have: bytes.len(),
                })?;
                let frame = FrameRef {
                    bus_id: bytes.get(1).copied().unwrap_or_default(),
                    message_id: bytes.get(2).copied().unwrap_or_default(),
                    payload,
                    extended_length: extended,
                };
                Ok((frame, total))
            }
        }
    }

    /// Decodes exactly one frame; trailing bytes are an error.
    pub fn decode(bytes: &'a [u8]) -> Result<Self, Error> {
        let (frame, used) = Self::decode_prefix(bytes)?;
        match bytes.len() - used {
            0 => Ok(frame),
            extra => Err(Error::TrailingBytes { extra }),
        }
    }

    /// Copies into an owned frame.
    pub fn to_owned(&self) -> Frame {
        Frame {
            bus_id: self.bus_id,
            message_id: MessageId::from(self.message_id),
            payload: self.payload.to_vec(),
            extended_length: self.extended_length,
        }
    }

    /// Encodes into `out`, keeping the length form; returns bytes written.
    pub fn encode(&self, out: &mut [u8]) -> Result<usize, Error> {
        encode_frame_with(
            self.bus_id,
            self.message_id,
            self.payload,
            self.extended_length,
            out,
        )
    }
}

/// An owned Xbus frame.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Frame {
    /// Bus id (0xFF master, 1..N an Awinda MTw's position in the Configuration list).
    pub bus_id: u8,
    /// Message id.
    pub message_id: MessageId,
    /// Payload bytes.
    pub payload: Vec<u8>,
    /// Whether to use (or the wire used) the 0xFF extended length form even for a payload of
    /// 254 bytes or fewer. Payloads of 255 bytes and more always use it.
    pub extended_length: bool,
}

impl Frame {
    /// A frame with the canonical length form for its payload.
    pub fn new(bus_id: u8, message_id: impl Into<MessageId>, payload: Vec<u8>) -> Self {
        let extended_length = payload.len() > MAX_STANDARD_PAYLOAD;
        Self {
            bus_id,
            message_id: message_id.into(),
            payload,
            extended_length,
        }
    }

    /// A frame to the master/device (BID 0xFF) with a payload.
    pub fn master(message_id: impl Into<MessageId>, payload: Vec<u8>) -> Self {
        Self::new(BID_MASTER, message_id, payload)
    }

    /// Total encoded length in bytes.
    pub fn encoded_len(&self) -> usize {
        header_len(self.payload.len(), self.extended_length) + self.payload.len() + 1
    }

    /// Encodes into `out`; returns bytes written.
    pub fn encode(&self, out: &mut [u8]) -> Result<usize, Error> {
        encode_frame_with(
            self.bus_id,
            self.message_id.raw(),
            &self.payload,
            self.extended_length,
            out,
        )
    }

    /// Encodes into a new vector.
    pub fn to_bytes(&self) -> Result<Vec<u8>, Error> {
        let mut out = vec![0u8; self.encoded_len()];
        let n = self.encode(&mut out)?;
        out.truncate(n);
        Ok(out)
    }

    /// Decodes exactly one frame.
    pub fn decode(bytes: &[u8]) -> Result<Self, Error> {
        FrameRef::decode(bytes).map(|f| f.to_owned())
    }

    /// Decodes one frame at the start of `bytes`; returns it and the bytes it used.
    pub fn decode_prefix(bytes: &[u8]) -> Result<(Self, usize), Error> {
        FrameRef::decode_prefix(bytes).map(|(f, n)| (f.to_owned(), n))
    }

    /// Borrowing view.
    pub fn as_ref(&self) -> FrameRef<'_> {
        FrameRef {
            bus_id: self.bus_id,
            message_id: self.message_id.raw(),
            payload: &self.payload,
            extended_length: self.extended_length,
        }
    }
}
