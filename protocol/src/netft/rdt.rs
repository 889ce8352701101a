//! UDP RDT (port 49152): requests, 36-byte records, buffered datagrams, the status word.
//!
//! Net F/T manual §10 (Table 10.1), Ethernet Axia manual §12. All values big-endian.

use super::{HEADER, NetftError, be_u16, be_u32, check_buf};
use serde::{Deserialize, Serialize};
use std::net::Ipv4Addr;

/// Length of a plain RDT request.
pub const REQUEST_LEN: usize = 8;
/// Length of an extended RDT request (destination address and port appended).
pub const EXTENDED_REQUEST_LEN: usize = 14;
/// Top bit of the command word: marks an extended request.
pub const EXTENDED_FLAG: u16 = 0x8000;
/// Length of one RDT record.
pub const RECORD_LEN: usize = 36;
/// Most records a buffered datagram carries ("RDT Buffer Size" 1–40 in the web UI).
pub const MAX_RECORDS_PER_DATAGRAM: usize = 40;
/// Largest RDT datagram accepted: 40 records.
pub const MAX_DATAGRAM_LEN: usize = RECORD_LEN * MAX_RECORDS_PER_DATAGRAM;

/// An RDT command (Net F/T manual Table 10.1). Any command supersedes the previous one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum RdtCommand {
    /// 0x0000: stop streaming. No response.
    Stop,
    /// 0x0002: start high-speed real-time streaming (one record per datagram).
    StartRealtime,
    /// 0x0003: start high-speed buffered streaming (1–40 records per datagram).
    StartBuffered,
    /// 0x0004: start multi-unit (synchronised) streaming.
    StartMultiUnit,
    /// 0x0041: reset the threshold latch. No response.
    ResetThresholdLatch,
    /// 0x0042: set the software bias. No response. Clients restart streaming afterwards.
    SetSoftwareBias,
}

impl RdtCommand {
    /// Every command, in code order.
    pub const ALL: [Self; 6] = [
        Self::Stop,
        Self::StartRealtime,
        Self::StartBuffered,
        Self::StartMultiUnit,
        Self::ResetThresholdLatch,
        Self::SetSoftwareBias,
    ];

    /// The 16-bit command code (without the extended flag).
    pub fn code(self) -> u16 {
        match self {
            Self::Stop => 0x0000,
            Self::StartRealtime => 0x0002,
            Self::StartBuffered => 0x0003,
            Self::StartMultiUnit => 0x0004,
            Self::ResetThresholdLatch => 0x0041,
            Self::SetSoftwareBias => 0x0042,
        }
    }

    /// Decodes a command code (without the extended flag).
    pub fn from_code(code: u16) -> Result<Self, NetftError> {
        Self::ALL
            .iter()
            .copied()
            .find(|c| c.code() == code)
            .ok_or(NetftError::UnknownRdtCommand(code))
    }

    /// Whether the device answers this command with records.
    pub fn starts_stream(self) -> bool {
        matches!(
            self,
            Self::StartRealtime | Self::StartBuffered | Self::StartMultiUnit
        )
    }
}

/// How many records a start command asks for. On the wire 0 means "until stopped".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum SampleCount {
    /// 0 on the wire: stream until a stop command (or any other command) arrives.
    Infinite,
    /// Send exactly this many records (never 0).
    Exactly(std::num::NonZeroU32),
}

impl SampleCount {
    /// Decodes the wire value.
    pub fn from_wire(value: u32) -> Self {
        match std::num::NonZeroU32::new(value) {
            Some(n) => Self::Exactly(n),
            None => Self::Infinite,
        }
    }

    /// The wire value.
    pub fn to_wire(self) -> u32 {
        match self {
            Self::Infinite => 0,
            Self::Exactly(n) => n.get(),
        }
    }
}

/// Where an extended request asks the device to send its records (e.g. a multicast group).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct RdtDestination {
    /// Destination IPv4 address (bytes 8..12).
    pub address: Ipv4Addr,
    /// Destination UDP port (bytes 12..14).
    pub port: u16,
}

/// An RDT request, plain (8 B) or extended (14 B, when `destination` is set).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct RdtRequest {
    /// The command.
    pub command: RdtCommand,
    /// Number of records wanted (meaningful for start commands; clients send 0 otherwise).
    pub sample_count: SampleCount,
    /// Set for an extended request: stream to this address instead of the sender.
    pub destination: Option<RdtDestination>,
}

impl RdtRequest {
    /// A plain request.
    pub fn new(command: RdtCommand, sample_count: SampleCount) -> Self {
        Self {
            command,
            sample_count,
            destination: None,
        }
    }

    /// Bytes this request occupies on the wire.
    pub fn encoded_len(&self) -> usize {
        if self.destination.is_some() {
            EXTENDED_REQUEST_LEN
        } else {
            REQUEST_LEN
        }
    }

    /// Writes the request into `buf`, returning the number of bytes written.
    pub fn encode(&self, buf: &mut [u8]) -> Result<usize, NetftError> {
        let len = self.encoded_len();
        check_buf(buf, len)?;
        let (head, rest) = buf.split_at_mut(REQUEST_LEN);
        let mut command = self.command.code();
        if self.destination.is_some() {
            command |= EXTENDED_FLAG;
        }
        head[0..2].copy_from_slice(&HEADER.to_be_bytes());
        head[2..4].copy_from_slice(&command.to_be_bytes());
        head[4..8].copy_from_slice(&self.sample_count.to_wire().to_be_bytes());
        if let Some(dest) = self.destination {
            rest[0..4].copy_from_slice(&dest.address.octets());
            rest[4..6].copy_from_slice(&dest.port.to_be_bytes());
        }
        Ok(len)
    }

    /// Encodes into a fresh array; returns it with the used length (8 or 14).
    pub fn to_bytes(&self) -> ([u8; EXTENDED_REQUEST_LEN], usize) {
        let mut buf = [0u8; EXTENDED_REQUEST_LEN];
        let len = self.encode(&mut buf).unwrap_or(0);
        (buf, len)
    }

    /// Decodes a request datagram (exactly 8 bytes, or 14 with the extended flag).
    pub fn decode(bytes: &[u8]) -> Result<Self, NetftError> {
        if bytes.len() < REQUEST_LEN {
            return Err(NetftError::Truncated {
                expected: REQUEST_LEN,
                actual: bytes.len(),
            });
        }
        if bytes.len() > EXTENDED_REQUEST_LEN {
            return Err(NetftError::Oversized {
                max: EXTENDED_REQUEST_LEN,
                actual: bytes.len(),
            });
        }
        let header = be_u16(bytes, 0);
        if header != HEADER {
            return Err(NetftError::BadHeader(header));
        }
        let raw = be_u16(bytes, 2);
        let extended = raw & EXTENDED_FLAG != 0;
        let command = RdtCommand::from_code(raw & !EXTENDED_FLAG)?;
        let sample_count = SampleCount::from_wire(be_u32(bytes, 4));
        let destination = if extended {
            if bytes.len() < EXTENDED_REQUEST_LEN {
                return Err(NetftError::Truncated {
                    expected: EXTENDED_REQUEST_LEN,
                    actual: bytes.len(),
                });
            }
            let ip = be_u32(bytes, 8);
            Some(RdtDestination {
                address: Ipv4Addr::from(ip),
                port: be_u16(bytes, 12),
            })
        } else {
            if bytes.len() != REQUEST_LEN {
                return Err(NetftError::WrongLength {
                    expected: REQUEST_LEN,
                    actual: bytes.len(),
                });
            }
            None
        };
        Ok(Self {
            command,
            sample_count,
            destination,
        })
    }
}

/// One bit of the 32-bit status word, named after netft-cpp's `status.cpp` table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum StatusFault {
    /// 0x80000000: error summary, set together with any other error bit.
    ErrorSummary,
    /// 0x40000000: CPU or RAM error.
    CpuOrRam,
    /// 0x20000000: digital board error.
    DigitalBoard,
    /// 0x10000000: analog board error.
    AnalogBoard,
    /// 0x08000000: serial link communication error.
    SerialLinkCommunication,
    /// 0x04000000: program memory verification error.
    ProgramMemoryVerification,
    /// 0x02000000: halted due to configuration errors.
    HaltedConfigurationErrors,
    /// 0x01000000: settings validation error.
    SettingsValidation,
    /// 0x00800000: configuration incompatible with calibration.
    ConfigurationIncompatibleWithCalibration,
    /// 0x00400000: network communication failure.
    NetworkCommunication,
    /// 0x00200000: CAN communication error.
    CanCommunication,
    /// 0x00100000: RDT communication error.
    RdtCommunication,
    /// 0x00080000: EtherNet/IP failure.
    EtherNetIp,
    /// 0x00040000: DeviceNet failure.
    DeviceNet,
    /// 0x00020000: transducer saturation or A/D error.
    SaturationOrAdc,
    /// 0x00010000: monitor condition (threshold) latched.
    ThresholdLatched,
    /// 0x00004000: watchdog.
    Watchdog,
    /// 0x00002000: stack check.
    StackCheck,
    /// 0x00001000: serial EEPROM (I2C).
    SerialEeprom,
    /// 0x00000800: serial flash (SPI).
    SerialFlash,
    /// 0x00000400: analog-board watchdog.
    AnalogBoardWatchdog,
    /// 0x00000200: strain-gauge excitation current too high.
    ExcitationCurrentHigh,
    /// 0x00000100: strain-gauge excitation current too low.
    ExcitationCurrentLow,
    /// 0x00000080: artificial analog ground out of range.
    ArtificialGroundOutOfRange,
    /// 0x00000040: analog supply too high.
    AnalogSupplyHigh,
    /// 0x00000020: analog supply too low.
    AnalogSupplyLow,
    /// 0x00000010: serial link data unavailable.
    SerialLinkDataUnavailable,
    /// 0x00000008: reference voltage or power monitoring.
    ReferenceVoltageOrPowerMonitoring,
    /// 0x00000004: internal temperature.
    InternalTemperature,
    /// 0x00000002: HTTP failure.
    HttpFailure,
}

impl StatusFault {
    /// Every named bit with its mask, highest bit first.
    pub const ALL: [(Self, u32); 30] = [
        (Self::ErrorSummary, 0x8000_0000),
        (Self::CpuOrRam, 0x4000_0000),
        (Self::DigitalBoard, 0x2000_0000),
        (Self::AnalogBoard, 0x1000_0000),
        (Self::SerialLinkCommunication, 0x0800_0000),
        (Self::ProgramMemoryVerification, 0x0400_0000),
        (Self::HaltedConfigurationErrors, 0x0200_0000),
        (Self::SettingsValidation, 0x0100_0000),
        (Self::ConfigurationIncompatibleWithCalibration, 0x0080_0000),
        (Self::NetworkCommunication, 0x0040_0000),
        (Self::CanCommunication, 0x0020_0000),
        (Self::RdtCommunication, 0x0010_0000),
        (Self::EtherNetIp, 0x0008_0000),
        (Self::DeviceNet, 0x0004_0000),
        (Self::SaturationOrAdc, 0x0002_0000),
        (Self::ThresholdLatched, 0x0001_0000),
        (Self::Watchdog, 0x0000_4000),
        (Self::StackCheck, 0x0000_2000),
        (Self::SerialEeprom, 0x0000_1000),
        (Self::SerialFlash, 0x0000_0800),
        (Self::AnalogBoardWatchdog, 0x0000_0400),
        (Self::ExcitationCurrentHigh, 0x0000_0200),
        (Self::ExcitationCurrentLow, 0x0000_0100),
        (Self::ArtificialGroundOutOfRange, 0x0000_0080),
        (Self::AnalogSupplyHigh, 0x0000_0040),
        (Self::AnalogSupplyLow, 0x0000_0020),
        (Self::SerialLinkDataUnavailable, 0x0000_0010),
        (Self::ReferenceVoltageOrPowerMonitoring, 0x0000_0008),
        (Self::InternalTemperature, 0x0000_0004),
        (Self::HttpFailure, 0x0000_0002),
    ];

    /// The bit mask of this fault in the 32-bit status word.
    pub fn mask(self) -> u32 {
        Self::ALL
            .iter()
            .find(|(f, _)| *f == self)
            .map_or(0, |(_, m)| *m)
    }
}

/// How a status word should be treated (netft-cpp's rule).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum StatusSeverity {
    /// Status 0.
    Healthy,
    /// Only the threshold latch and the summary bit (0x8001_0000).
    Warning,
    /// Anything else non-zero.
    Error,
}

/// The 32-bit RDT status word, as a bitset of [`StatusFault`]s.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct StatusWord(pub u32);

impl StatusWord {
    /// Mask of every named bit.
    pub const KNOWN_BITS: u32 = {
        let mut m = 0;
        let mut i = 0;
        while i < StatusFault::ALL.len() {
            m |= StatusFault::ALL[i].1;
            i += 1;
        }
        m
    };

    /// The status word from the 16-bit TCP READFT status (the upper half of the 32-bit word).
    pub fn from_upper_half(status: u16) -> Self {
        Self(u32::from(status) << 16)
    }

    /// Whether `fault` is set.
    pub fn contains(self, fault: StatusFault) -> bool {
        self.0 & fault.mask() != 0
    }

    /// The set faults, highest bit first.
    pub fn faults(self) -> impl Iterator<Item = StatusFault> {
        StatusFault::ALL
            .into_iter()
            .filter(move |(_, m)| self.0 & m != 0)
            .map(|(f, _)| f)
    }

    /// Set bits that have no name (0x8000 and 0x0001).
    pub fn unknown_bits(self) -> u32 {
        self.0 & !Self::KNOWN_BITS
    }

    /// Healthy, warning (latch only) or error.
    pub fn severity(self) -> StatusSeverity {
        match self.0 {
            0 => StatusSeverity::Healthy,
            0x8001_0000 => StatusSeverity::Warning,
            _ => StatusSeverity::Error,
        }
    }
}

/// One 36-byte RDT record.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub struct RdtRecord {
    /// Position within this output stream: 1 for the first record of each request, wraps to 0.
    pub rdt_sequence: u32,
    /// Internal sample counter since power-up; not reset by requests.
    pub ft_sequence: u32,
    /// System status word.
    pub status: StatusWord,
    /// Raw counts Fx, Fy, Fz, Tx, Ty, Tz.
    pub counts: [i32; 6],
}

impl RdtRecord {
    /// Decodes a record from exactly 36 bytes (infallible).
    #[inline]
    pub fn from_bytes(b: &[u8; RECORD_LEN]) -> Self {
        #[inline(always)]
        fn word(b: &[u8; RECORD_LEN], i: usize) -> [u8; 4] {
            let mut w = [0u8; 4];
            w.copy_from_slice(&b[i * 4..i * 4 + 4]);
            w
        }
        Self {
            rdt_sequence: u32::from_be_bytes(word(b, 0)),
            ft_sequence: u32::from_be_bytes(word(b, 1)),
            status: StatusWord(u32::from_be_bytes(word(b, 2))),
            counts: [
                i32::from_be_bytes(word(b, 3)),
                i32::from_be_bytes(word(b, 4)),
                i32::from_be_bytes(word(b, 5)),
                i32::from_be_bytes(word(b, 6)),
                i32::from_be_bytes(word(b, 7)),
                i32::from_be_bytes(word(b, 8)),
            ],
        }
    }

    /// Encodes the record into exactly 36 bytes (infallible).
    #[inline]
    pub fn to_bytes(&self) -> [u8; RECORD_LEN] {
        let mut b = [0u8; RECORD_LEN];
        b[0..4].copy_from_slice(&self.rdt_sequence.to_be_bytes());
        b[4..8].copy_from_slice(&self.ft_sequence.to_be_bytes());
        b[8..12].copy_from_slice(&self.status.0.to_be_bytes());
        for (i, c) in self.counts.iter().enumerate() {
            b[12 + 4 * i..16 + 4 * i].copy_from_slice(&c.to_be_bytes());
        }
        b
    }

    /// Decodes a single-record datagram (exactly 36 bytes).
    #[inline]
    pub fn decode(bytes: &[u8]) -> Result<Self, NetftError> {
        match <&[u8; RECORD_LEN]>::try_from(bytes) {
            Ok(arr) => Ok(Self::from_bytes(arr)),
            Err(_) => Err(record_len_error(bytes.len())),
        }
    }

    /// Writes the record into `buf`, returning 36.
    pub fn encode(&self, buf: &mut [u8]) -> Result<usize, NetftError> {
        check_buf(buf, RECORD_LEN)?;
        buf[..RECORD_LEN].copy_from_slice(&self.to_bytes());
        Ok(RECORD_LEN)
    }
}

#[cold]
fn record_len_error(actual: usize) -> NetftError {
    if actual < RECORD_LEN {
        NetftError::Truncated {
            expected: RECORD_LEN,
            actual,
        }
    } else {
        NetftError::WrongLength {
            expected: RECORD_LEN,
            actual,
        }
    }
}

/// The records of one validated RDT datagram, decoded lazily.
#[derive(Debug, Clone)]
pub struct Records<'a> {
    chunks: std::slice::ChunksExact<'a, u8>,
}

impl Iterator for Records<'_> {
    type Item = RdtRecord;

    fn next(&mut self) -> Option<RdtRecord> {
        let chunk = self.chunks.next()?;
        let arr: &[u8; RECORD_LEN] = chunk.try_into().ok()?;
        Some(RdtRecord::from_bytes(arr))
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        self.chunks.size_hint()
    }
}

impl ExactSizeIterator for Records<'_> {}

/// Validates an RDT datagram of n × 36 bytes (1 ≤ n ≤ 40) and iterates its records.
pub fn decode_datagram(bytes: &[u8]) -> Result<Records<'_>, NetftError> {
    if bytes.len() < RECORD_LEN {
        return Err(NetftError::Truncated {
            expected: RECORD_LEN,
            actual: bytes.len(),
        });
    }
    if bytes.len() > MAX_DATAGRAM_LEN {
        return Err(NetftError::Oversized {
            max: MAX_DATAGRAM_LEN,
            actual: bytes.len(),
        });
    }
    if bytes.len() % RECORD_LEN != 0 {
        return Err(NetftError::NotWholeRecords(bytes.len()));
    }
    Ok(Records {
        chunks: bytes.chunks_exact(RECORD_LEN),
    })
}

/// Writes 1..=40 records back to back into `buf`, returning the bytes written.
pub fn encode_datagram(records: &[RdtRecord], buf: &mut [u8]) -> Result<usize, NetftError> {
    if records.is_empty() {
        return Err(NetftError::Truncated {
            expected: RECORD_LEN,
            actual: 0,
        });
    }
    let len = records.len().saturating_mul(RECORD_LEN);
    if records.len() > MAX_RECORDS_PER_DATAGRAM {
        return Err(NetftError::Oversized {
            max: MAX_DATAGRAM_LEN,
            actual: len,
        });
    }
    check_buf(buf, len)?;
    for (record, chunk) in records.iter().zip(buf.chunks_exact_mut(RECORD_LEN)) {
        chunk.copy_from_slice(&record.to_bytes());
    }
    Ok(len)
}

/// How a record's `rdt_sequence` relates to the previous record's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum RdtOrder {
    /// The first record seen.
    First,
    /// Previous + 1 (with wrap-around).
    InOrder,
    /// `rdt_sequence` is 1 again: the device started a new stream (new request).
    NewStream,
    /// Records were skipped: this many datagrams' worth lost.
    Lost(u32),
    /// Same `rdt_sequence` as before.
    Duplicate,
    /// Older than the previous record (reordered on the network).
    OutOfOrder,
}

/// How a record's `ft_sequence` relates to the previous record's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum FtOrder {
    /// The first record seen.
    First,
    /// Advanced (by any amount: the internal rate exceeds the output rate).
    Advancing,
    /// Did not advance: the sensor's sampling stalled.
    Stalled,
    /// Went back to a small value: the sensor restarted (power cycle).
    Restarted,
    /// Went backwards otherwise.
    Backwards,
}

/// The result of [`SequenceTracker::observe`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct SequenceCheck {
    /// Datagram order.
    pub rdt: RdtOrder,
    /// Sensor sample order.
    pub ft: FtOrder,
}

/// Watches `rdt_sequence` (loss, duplication, reordering, new streams) and `ft_sequence`
/// (stalls, restarts, going backwards), as netft-cpp does. Sans-IO, no allocation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SequenceTracker {
    last: Option<(u32, u32)>,
}

impl SequenceTracker {
    /// `ft_sequence` values at or below this after a backwards jump count as a restart.
    pub const RESTART_THRESHOLD: u32 = 1 << 16;

    /// A tracker that has seen nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// Classifies `record` against the previous one and remembers it (unless it is out of
    /// order or a duplicate, so that later records are judged against the newest).
    pub fn observe(&mut self, record: &RdtRecord) -> SequenceCheck {
        let (rdt, ft) = (record.rdt_sequence, record.ft_sequence);
        let Some((last_rdt, last_ft)) = self.last else {
            self.last = Some((rdt, ft));
            return SequenceCheck {
                rdt: RdtOrder::First,
                ft: FtOrder::First,
            };
        };
        let delta = rdt.wrapping_sub(last_rdt);
        let rdt_order = if rdt == 1 && last_rdt != 0 {
            RdtOrder::NewStream
        } else if delta == 1 {
            RdtOrder::InOrder
        } else if delta == 0 {
            RdtOrder::Duplicate
        } else if delta < 1 << 31 {
            RdtOrder::Lost(delta - 1)
        } else {
            RdtOrder::OutOfOrder
        };
        let ft_delta = ft.wrapping_sub(last_ft);
        let ft_order = if ft_delta == 0 {
            FtOrder::Stalled
        } else if ft_delta < 1 << 31 {
            FtOrder::Advancing
        } else if ft <= Self::RESTART_THRESHOLD {
            FtOrder::Restarted
        } else {
            FtOrder::Backwards
        };
        if !matches!(rdt_order, RdtOrder::Duplicate | RdtOrder::OutOfOrder) {
            self.last = Some((rdt, ft));
        }
        SequenceCheck {
            rdt: rdt_order,
            ft: ft_order,
        }
    }
}
