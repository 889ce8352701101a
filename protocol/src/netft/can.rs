//! The Net F/T basic CAN protocol (Net F/T manual §15, pp. 89–90), sans-IO.
//!
//! A CAN frame is `(id, up to 8 data bytes)`. The host sends a one-byte request on the base
//! identifier (set by DIP switches); the device answers on base+1..base+6. Values are
//! little-endian two's complement — the opposite of RDT.
//!
//! Documented: short-data request 0x02 and bias 0x04 on `base`; short replies on base+5
//! (Fx, Tx, Fy, Ty as i16) and base+6 (Fz, Tz, status u16, sample number u16).
//! Everything about long data and the latch-clear opcode is inferred (marked below).

use super::NetftError;
use serde::{Deserialize, Serialize};

/// Largest CAN identifier (29-bit extended frame format).
pub const MAX_CAN_ID: u32 = 0x1FFF_FFFF;
/// Offset of the first short-data reply from the base identifier.
pub const SHORT_REPLY_1_OFFSET: u32 = 5;
/// Offset of the second short-data reply from the base identifier.
pub const SHORT_REPLY_2_OFFSET: u32 = 6;
/// Inferred: offset of the first long-data reply (long replies on base+1..=base+4).
pub const LONG_REPLY_FIRST_OFFSET: u32 = 1;

/// A classic CAN frame: identifier and 0..=8 data bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "RawCanFrame", into = "RawCanFrame")]
pub struct CanFrame {
    id: u32,
    len: u8,
    data: [u8; 8],
}

/// Serde form of [`CanFrame`]: `{ "id": .., "data": [..] }`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RawCanFrame {
    /// Identifier.
    pub id: u32,
    /// Data bytes (at most 8).
    pub data: Vec<u8>,
}

impl TryFrom<RawCanFrame> for CanFrame {
    type Error = NetftError;
    fn try_from(raw: RawCanFrame) -> Result<Self, NetftError> {
        CanFrame::new(raw.id, &raw.data)
    }
}

impl From<CanFrame> for RawCanFrame {
    fn from(frame: CanFrame) -> Self {
        RawCanFrame {
            id: frame.id,
            data: frame.data().to_vec(),
        }
    }
}

impl CanFrame {
    /// A frame; fails on more than 8 data bytes or an identifier above 29 bits.
    pub fn new(id: u32, data: &[u8]) -> Result<Self, NetftError> {
        if id > MAX_CAN_ID {
            return Err(NetftError::CanIdOutOfRange(id));
        }
        let mut buf = [0u8; 8];
        buf.get_mut(..data.len())
            .ok_or(NetftError::CanDataTooLong(data.len()))?
            .copy_from_slice(data);
        Ok(Self {
            id,
            len: data.len() as u8,
            data: buf,
        })
    }

    /// The identifier.
    pub fn id(&self) -> u32 {
        self.id
    }

    /// The data bytes (DLC = length).
    pub fn data(&self) -> &[u8] {
        self.data.get(..usize::from(self.len)).unwrap_or(&[])
    }
}

/// A one-byte request on the base identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum CanRequest {
    /// Inferred: 0x01, request long (32-bit) data in four replies.
    LongData,
    /// 0x02: request short (16-bit) data in two replies (Table 15.2).
    ShortData,
    /// 0x04: bias the sensor (Table 15.3).
    Bias,
    /// Inferred: 0x08, clear the threshold latch (Table 15.4's text was unreadable).
    ClearLatch,
}

impl CanRequest {
    /// The opcode byte.
    pub fn opcode(self) -> u8 {
        match self {
            Self::LongData => 0x01,
            Self::ShortData => 0x02,
            Self::Bias => 0x04,
            Self::ClearLatch => 0x08,
        }
    }

    /// Decodes an opcode byte.
    pub fn from_opcode(op: u8) -> Result<Self, NetftError> {
        match op {
            0x01 => Ok(Self::LongData),
            0x02 => Ok(Self::ShortData),
            0x04 => Ok(Self::Bias),
            0x08 => Ok(Self::ClearLatch),
            other => Err(NetftError::UnknownCanOpcode(other)),
        }
    }
}

/// First short-data reply (base+5): Fx, Tx, Fy, Ty as little-endian i16.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub struct ShortReply1 {
    /// Fx counts (bytes 0..2).
    pub fx: i16,
    /// Tx counts (bytes 2..4).
    pub tx: i16,
    /// Fy counts (bytes 4..6).
    pub fy: i16,
    /// Ty counts (bytes 6..8).
    pub ty: i16,
}

/// Second short-data reply (base+6): Fz, Tz, status, sample number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub struct ShortReply2 {
    /// Fz counts.
    pub fz: i16,
    /// Tz counts.
    pub tz: i16,
    /// 16-bit status. Inferred: the upper half of the 32-bit status word, as in TCP READFT.
    pub status: u16,
    /// 16-bit sample number.
    pub sample: u16,
}

/// Inferred: one long-data reply (base+1..=base+4), two little-endian i32 values.
///
/// Inferred pairing, by analogy with the short replies: base+1 (Fx, Tx), base+2 (Fy, Ty),
/// base+3 (Fz, Tz), base+4 (status, sample number).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub struct LongReply {
    /// Inferred: 0..=3, the reply's offset from base minus one.
    pub index: u8,
    /// Inferred: first value (force, or the status word for index 3).
    pub first: i32,
    /// Inferred: second value (torque, or the sample number for index 3).
    pub second: i32,
}

/// Any Net F/T CAN message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum CanMessage {
    /// Host request on base.
    Request(CanRequest),
    /// Reply on base+5.
    Short1(ShortReply1),
    /// Reply on base+6.
    Short2(ShortReply2),
    /// Inferred: reply on base+1..=base+4.
    Long(LongReply),
}

fn i16_le(d: &[u8], at: usize) -> i16 {
    let mut b = [0u8; 2];
    if let Some(s) = d.get(at..at + 2) {
        b.copy_from_slice(s);
    }
    i16::from_le_bytes(b)
}

fn i32_le(d: &[u8], at: usize) -> i32 {
    let mut b = [0u8; 4];
    if let Some(s) = d.get(at..at + 4) {
        b.copy_from_slice(s);
    }
    i32::from_le_bytes(b)
}

fn offset_id(base: u32, offset: u32) -> Result<u32, NetftError> {
    base.checked_add(offset)
        .filter(|id| *id <= MAX_CAN_ID)
        .ok_or(NetftError::CanIdOutOfRange(base))
}

fn need_len(frame: &CanFrame, expected: usize) -> Result<(), NetftError> {
    if frame.data().len() == expected {
        Ok(())
    } else {
        Err(NetftError::CanLength {
            id: frame.id(),
            expected,
            actual: frame.data().len(),
        })
    }
}

impl CanMessage {
    /// Decodes `frame` for a sensor with base identifier `base`.
    pub fn decode(base: u32, frame: &CanFrame) -> Result<Self, NetftError> {
        offset_id(base, SHORT_REPLY_2_OFFSET)?;
        let offset = frame
            .id()
            .checked_sub(base)
            .filter(|o| *o <= SHORT_REPLY_2_OFFSET)
            .ok_or(NetftError::UnexpectedCanId {
                id: frame.id(),
                base,
            })?;
        let d = frame.data();
        match offset {
            0 => {
                need_len(frame, 1)?;
                Ok(Self::Request(CanRequest::from_opcode(
                    d.first().copied().unwrap_or(0),
                )?))
            }
            1..=4 => {
                need_len(frame, 8)?;
                Ok(Self::Long(LongReply {
                    index: (offset - 1) as u8,
                    first: i32_le(d, 0),
                    second: i32_le(d, 4),
                }))
            }
            5 => {
                need_len(frame, 8)?;
                Ok(Self::Short1(ShortReply1 {
                    fx: i16_le(d, 0),
                    tx: i16_le(d, 2),
                    fy: i16_le(d, 4),
                    ty: i16_le(d, 6),
                }))
            }
            _ => {
                need_len(frame, 8)?;
                Ok(Self::Short2(ShortReply2 {
                    fz: i16_le(d, 0),
                    tz: i16_le(d, 2),
                    status: i16_le(d, 4) as u16,
                    sample: i16_le(d, 6) as u16,
                }))
            }
        }
    }

    /// Encodes the message as a frame for base identifier `base`.
    pub fn encode(&self, base: u32) -> Result<CanFrame, NetftError> {
        offset_id(base, SHORT_REPLY_2_OFFSET)?;
        match self {
            Self::Request(r) => CanFrame::new(base, &[r.opcode()]),
            Self::Long(l) => {
                if l.index > 3 {
                    return Err(NetftError::UnexpectedCanId {
                        id: base.saturating_add(u32::from(l.index) + 1),
                        base,
                    });
                }
                let mut d = [0u8; 8];
                d[..4].copy_from_slice(&l.first.to_le_bytes());
                d[4..].copy_from_slice(&l.second.to_le_bytes());
                CanFrame::new(base + LONG_REPLY_FIRST_OFFSET + u32::from(l.index), &d)
            }
            Self::Short1(s) => {
                let d = pack4([s.fx, s.tx, s.fy, s.ty]);
                CanFrame::new(base + SHORT_REPLY_1_OFFSET, &d)
            }
            Self::Short2(s) => {
                let d = pack4([s.fz, s.tz, s.status as i16, s.sample as i16]);
                CanFrame::new(base + SHORT_REPLY_2_OFFSET, &d)
            }
        }
    }
}

fn pack4(v: [i16; 4]) -> [u8; 8] {
    let mut d = [0u8; 8];
    for (chunk, x) in d.chunks_exact_mut(2).zip(v) {
        chunk.copy_from_slice(&x.to_le_bytes());
    }
    d
}

/// A complete short-data sample assembled from base+5 and base+6.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub struct ShortData {
    /// Fx, Fy, Fz, Tx, Ty, Tz (16-bit counts, reordered to the RDT order).
    pub counts: [i16; 6],
    /// 16-bit status.
    pub status: u16,
    /// 16-bit sample number.
    pub sample: u16,
}

impl ShortData {
    /// Splits the sample into its two reply messages.
    pub fn to_messages(&self) -> [CanMessage; 2] {
        let c = self.counts;
        [
            CanMessage::Short1(ShortReply1 {
                fx: c[0],
                tx: c[3],
                fy: c[1],
                ty: c[4],
            }),
            CanMessage::Short2(ShortReply2 {
                fz: c[2],
                tz: c[5],
                status: self.status,
                sample: self.sample,
            }),
        ]
    }
}

/// Inferred: a complete long-data sample assembled from base+1..=base+4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub struct LongData {
    /// Fx, Fy, Fz, Tx, Ty, Tz (32-bit counts).
    pub counts: [i32; 6],
    /// Inferred: 32-bit status word.
    pub status: u32,
    /// Inferred: 32-bit sample number.
    pub sample: u32,
}

/// A sample assembled by [`CanAssembler`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum CanSample {
    /// From the two short replies.
    Short(ShortData),
    /// Inferred: from the four long replies.
    Long(LongData),
}

/// Collects reply frames into samples. A request (seen on the bus, or sent by the host and
/// passed here) aborts any partial sample, as a new request aborts transmission on the device.
#[derive(Debug, Clone, Default)]
pub struct CanAssembler {
    short1: Option<ShortReply1>,
    long: [Option<LongReply>; 4],
}

impl CanAssembler {
    /// An empty assembler.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds one message; returns a sample when its last reply arrives in order.
    pub fn push(&mut self, message: &CanMessage) -> Option<CanSample> {
        match *message {
            CanMessage::Request(_) => {
                *self = Self::default();
                None
            }
            CanMessage::Short1(s) => {
                self.short1 = Some(s);
                None
            }
            CanMessage::Short2(s) => {
                let first = self.short1.take()?;
                Some(CanSample::Short(ShortData {
                    counts: [first.fx, first.fy, s.fz, first.tx, first.ty, s.tz],
                    status: s.status,
                    sample: s.sample,
                }))
            }
            CanMessage::Long(l) => {
                let slot = self.long.get_mut(usize::from(l.index))?;
                *slot = Some(l);
                if l.index != 3 {
                    return None;
                }
                let [Some(a), Some(b), Some(c), Some(d)] = std::mem::take(&mut self.long) else {
                    return None;
                };
                Some(CanSample::Long(LongData {
                    counts: [a.first, b.first, c.first, a.second, b.second, c.second],
                    status: d.first as u32,
                    sample: d.second as u32,
                }))
            }
        }
    }
}
