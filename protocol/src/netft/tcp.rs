//! The TCP command service on port 49151 (Net F/T manual §11, Axia manual §10).
//!
//! Every request is 20 bytes; every reply starts with 0x1234. Big-endian throughout.

use super::units::{ForceUnit, TorqueUnit};
use super::{HEADER, NetftError, be_u16, be_u32, check_buf};
use serde::{Deserialize, Serialize};

/// Length of every TCP request.
pub const REQUEST_LEN: usize = 20;
/// Length of the READFT reply.
pub const READFT_REPLY_LEN: usize = 16;
/// Length of the READCALINFO reply.
pub const CALINFO_REPLY_LEN: usize = 24;

/// Command byte of READFT.
pub const CMD_READFT: u8 = 0;
/// Command byte of READCALINFO.
pub const CMD_READCALINFO: u8 = 1;
/// Command byte of WRITETRANSFORM.
pub const CMD_WRITETRANSFORM: u8 = 2;
/// Command byte of WRITETHRESHOLD (layout unknown, not decoded).
pub const CMD_WRITETHRESHOLD: u8 = 3;

/// READFT `sysCommands` bits: bit 0 biases, bit 1 clears the monitor-condition latch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct SysCommands(pub u16);

impl SysCommands {
    /// Bit 0: bias the sensor.
    pub const BIAS: u16 = 0x0001;
    /// Bit 1: clear the monitor-condition latch.
    pub const CLEAR_LATCH: u16 = 0x0002;

    /// Whether the bias bit is set.
    pub fn bias(self) -> bool {
        self.0 & Self::BIAS != 0
    }

    /// Whether the clear-latch bit is set.
    pub fn clear_latch(self) -> bool {
        self.0 & Self::CLEAR_LATCH != 0
    }
}

/// WRITETRANSFORM payload.
///
/// Inferred: the layout (u8 distance units, u8 angle units, 6 × i16 values × 100, 5 reserved
/// bytes) comes from a NETrs-based design document, not from the Net F/T manual.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub struct ToolTransform {
    /// Inferred: distance unit code (byte 1).
    pub distance_units: u8,
    /// Inferred: angle unit code (byte 2).
    pub angle_units: u8,
    /// Inferred: dx, dy, dz, rx, ry, rz, each × 100 (bytes 3..15).
    pub values: [i16; 6],
}

/// A 20-byte request to the TCP service. Reserved bytes are written as zero and ignored on
/// decode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum TcpRequest {
    /// READFT (0): one 16-bit sample.
    ReadFt {
        /// Bitmap of monitor conditions to enable (bytes 16..18).
        monitor_enable: u16,
        /// Bias / clear-latch bits (bytes 18..20).
        sys_commands: SysCommands,
    },
    /// READCALINFO (1): units and counts per unit.
    ReadCalInfo,
    /// WRITETRANSFORM (2): tool transform. Inferred layout.
    WriteTransform(ToolTransform),
}

impl TcpRequest {
    /// Writes the 20-byte request into `buf`.
    pub fn encode(&self, buf: &mut [u8]) -> Result<usize, NetftError> {
        check_buf(buf, REQUEST_LEN)?;
        buf[..REQUEST_LEN].copy_from_slice(&self.to_bytes());
        Ok(REQUEST_LEN)
    }

    /// The 20-byte request.
    pub fn to_bytes(&self) -> [u8; REQUEST_LEN] {
        let mut b = [0u8; REQUEST_LEN];
        match self {
            Self::ReadFt {
                monitor_enable,
                sys_commands,
            } => {
                b[0] = CMD_READFT;
                b[16..18].copy_from_slice(&monitor_enable.to_be_bytes());
                b[18..20].copy_from_slice(&sys_commands.0.to_be_bytes());
            }
            Self::ReadCalInfo => b[0] = CMD_READCALINFO,
            Self::WriteTransform(t) => {
                b[0] = CMD_WRITETRANSFORM;
                b[1] = t.distance_units;
                b[2] = t.angle_units;
                for (i, v) in t.values.iter().enumerate() {
                    b[3 + 2 * i..5 + 2 * i].copy_from_slice(&v.to_be_bytes());
                }
            }
        }
        b
    }

    /// Decodes exactly one 20-byte request.
    pub fn decode(bytes: &[u8]) -> Result<Self, NetftError> {
        exact_len(bytes, REQUEST_LEN)?;
        let command = bytes.first().copied().unwrap_or(u8::MAX);
        match command {
            CMD_READFT => Ok(Self::ReadFt {
                monitor_enable: be_u16(bytes, 16),
                sys_commands: SysCommands(be_u16(bytes, 18)),
            }),
            CMD_READCALINFO => Ok(Self::ReadCalInfo),
            CMD_WRITETRANSFORM => {
                let mut values = [0i16; 6];
                for (i, v) in values.iter_mut().enumerate() {
                    *v = be_u16(bytes, 3 + 2 * i) as i16;
                }
                Ok(Self::WriteTransform(ToolTransform {
                    distance_units: bytes.get(1).copied().unwrap_or(0),
                    angle_units: bytes.get(2).copied().unwrap_or(0),
                    values,
                }))
            }
            CMD_WRITETHRESHOLD => Err(NetftError::UnsupportedTcpCommand(command)),
            other => Err(NetftError::UnknownTcpCommand(other)),
        }
    }
}

/// READFT reply (16 bytes): upper status half and six 16-bit counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub struct ReadFtReply {
    /// Upper 16 bits of the 32-bit status word.
    pub status: u16,
    /// Fx..Tz as 16-bit counts (value × counts-per-unit / scale factor), treated as signed.
    pub counts: [i16; 6],
}

impl ReadFtReply {
    /// The 16-byte reply.
    pub fn to_bytes(&self) -> [u8; READFT_REPLY_LEN] {
        let mut b = [0u8; READFT_REPLY_LEN];
        b[0..2].copy_from_slice(&HEADER.to_be_bytes());
        b[2..4].copy_from_slice(&self.status.to_be_bytes());
        for (i, c) in self.counts.iter().enumerate() {
            b[4 + 2 * i..6 + 2 * i].copy_from_slice(&c.to_be_bytes());
        }
        b
    }

    /// Writes the reply into `buf`.
    pub fn encode(&self, buf: &mut [u8]) -> Result<usize, NetftError> {
        check_buf(buf, READFT_REPLY_LEN)?;
        buf[..READFT_REPLY_LEN].copy_from_slice(&self.to_bytes());
        Ok(READFT_REPLY_LEN)
    }

    /// Decodes exactly 16 bytes.
    pub fn decode(bytes: &[u8]) -> Result<Self, NetftError> {
        exact_len(bytes, READFT_REPLY_LEN)?;
        check_header(bytes)?;
        let mut counts = [0i16; 6];
        for (i, c) in counts.iter_mut().enumerate() {
            *c = be_u16(bytes, 4 + 2 * i) as i16;
        }
        Ok(Self {
            status: be_u16(bytes, 2),
            counts,
        })
    }
}

/// READCALINFO reply (24 bytes, struct `>HBBII6H`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct CalInfoReply {
    /// Force unit code (byte 2).
    pub force_unit: ForceUnit,
    /// Torque unit code (byte 3).
    pub torque_unit: TorqueUnit,
    /// Counts per force unit (bytes 4..8).
    pub counts_per_force: u32,
    /// Counts per torque unit (bytes 8..12).
    pub counts_per_torque: u32,
    /// Scale factors for READFT's 16-bit counts (bytes 12..24).
    pub scale_factors: [u16; 6],
}

impl CalInfoReply {
    /// The 24-byte reply.
    pub fn to_bytes(&self) -> [u8; CALINFO_REPLY_LEN] {
        let mut b = [0u8; CALINFO_REPLY_LEN];
        b[0..2].copy_from_slice(&HEADER.to_be_bytes());
        b[2] = self.force_unit.code();
        b[3] = self.torque_unit.code();
        b[4..8].copy_from_slice(&self.counts_per_force.to_be_bytes());
        b[8..12].copy_from_slice(&self.counts_per_torque.to_be_bytes());
        for (i, s) in self.scale_factors.iter().enumerate() {
            b[12 + 2 * i..14 + 2 * i].copy_from_slice(&s.to_be_bytes());
        }
        b
    }

    /// Writes the reply into `buf`.
    pub fn encode(&self, buf: &mut [u8]) -> Result<usize, NetftError> {
        check_buf(buf, CALINFO_REPLY_LEN)?;
        buf[..CALINFO_REPLY_LEN].copy_from_slice(&self.to_bytes());
        Ok(CALINFO_REPLY_LEN)
    }

    /// Decodes exactly 24 bytes.
    pub fn decode(bytes: &[u8]) -> Result<Self, NetftError> {
        exact_len(bytes, CALINFO_REPLY_LEN)?;
        check_header(bytes)?;
        let mut scale_factors = [0u16; 6];
        for (i, s) in scale_factors.iter_mut().enumerate() {
            *s = be_u16(bytes, 12 + 2 * i);
        }
        Ok(Self {
            force_unit: ForceUnit::from_code(bytes.get(2).copied().unwrap_or(0))?,
            torque_unit: TorqueUnit::from_code(bytes.get(3).copied().unwrap_or(0))?,
            counts_per_force: be_u32(bytes, 4),
            counts_per_torque: be_u32(bytes, 8),
            scale_factors,
        })
    }
}

fn exact_len(bytes: &[u8], expected: usize) -> Result<(), NetftError> {
    match bytes.len() {
        n if n < expected => Err(NetftError::Truncated {
            expected,
            actual: n,
        }),
        n if n > expected => Err(NetftError::WrongLength {
            expected,
            actual: n,
        }),
        _ => Ok(()),
    }
}

fn check_header(bytes: &[u8]) -> Result<(), NetftError> {
    let header = be_u16(bytes, 0);
    if header == HEADER {
        Ok(())
    } else {
        Err(NetftError::BadHeader(header))
    }
}

/// Incremental framer for the client side of the TCP stream: the reply length depends on the
/// request, so the caller says which reply it expects. Bytes before a 0x1234 header are
/// discarded (resynchronisation after garbage). Holds at most one reply; never allocates.
#[derive(Debug, Clone, Default)]
pub struct ReplyFramer {
    buf: [u8; CALINFO_REPLY_LEN],
    len: usize,
    discarded: u64,
}

/// A reply recovered by [`ReplyFramer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum TcpReply {
    /// READFT reply.
    ReadFt(ReadFtReply),
    /// READCALINFO reply.
    CalInfo(CalInfoReply),
}

/// Which reply the framer should expect next.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ExpectedReply {
    /// A 16-byte READFT reply.
    ReadFt,
    /// A 24-byte READCALINFO reply.
    CalInfo,
}

impl ReplyFramer {
    /// An empty framer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Bytes skipped so far while looking for a header.
    pub fn discarded(&self) -> u64 {
        self.discarded
    }

    /// Consumes bytes from `input` until one reply of kind `expect` is complete. Returns the
    /// number of bytes consumed and the reply (or its decode error) when complete.
    pub fn push(
        &mut self,
        input: &[u8],
        expect: ExpectedReply,
    ) -> (usize, Option<Result<TcpReply, NetftError>>) {
        let want = match expect {
            ExpectedReply::ReadFt => READFT_REPLY_LEN,
            ExpectedReply::CalInfo => CALINFO_REPLY_LEN,
        };
        let header = HEADER.to_be_bytes();
        let mut used = 0;
        for &byte in input {
            used += 1;
            // Header hunt: byte 0 must be 0x12, byte 1 must be 0x34.
            if self.len < 2 && Some(&byte) != header.get(self.len) {
                self.discarded += self.len as u64 + 1;
                self.len = 0;
                if byte == header[0] {
                    self.discarded -= 1;
                    self.buf[0] = byte;
                    self.len = 1;
                }
                continue;
            }
            if let Some(slot) = self.buf.get_mut(self.len) {
                *slot = byte;
                self.len += 1;
            }
            if self.len >= want {
                let frame = self.buf.get(..want).unwrap_or(&[]);
                let reply = match expect {
                    ExpectedReply::ReadFt => ReadFtReply::decode(frame).map(TcpReply::ReadFt),
                    ExpectedReply::CalInfo => CalInfoReply::decode(frame).map(TcpReply::CalInfo),
                };
                self.len = 0;
                return (used, Some(reply));
            }
        }
        (used, None)
    }
}

/// Incremental framer for the device side of the TCP stream: requests are fixed 20-byte
/// blocks without a header, so it only reassembles (there is nothing to resynchronise on).
/// Never allocates.
#[derive(Debug, Clone, Default)]
pub struct RequestFramer {
    buf: [u8; REQUEST_LEN],
    len: usize,
}

impl RequestFramer {
    /// An empty framer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Consumes bytes until one 20-byte request is complete; returns the bytes consumed and
    /// the request (or its decode error) when complete.
    pub fn push(&mut self, input: &[u8]) -> (usize, Option<Result<TcpRequest, NetftError>>) {
        let take = (REQUEST_LEN - self.len).min(input.len());
        if let (Some(dst), Some(src)) = (
            self.buf.get_mut(self.len..self.len + take),
            input.get(..take),
        ) {
            dst.copy_from_slice(src);
        }
        self.len += take;
        if self.len == REQUEST_LEN {
            self.len = 0;
            (take, Some(TcpRequest::decode(&self.buf)))
        } else {
            (take, None)
        }
    }
}
