//! ATI Net F/T: every wire the sensor speaks, sans-IO.
//!
//! - [`rdt`]: UDP RDT on port 49152 — 8/14-byte requests, 36-byte records, buffered datagrams,
//!   the status word as a named bitset.
//! - [`tcp`]: the 20-byte command service on TCP 49151 (READFT, READCALINFO, WRITETRANSFORM).
//! - [`xml`]: `netftapi2.xml` and `netftcalapi.xml` from the HTTP server, parse and write.
//! - [`can`]: the basic CAN protocol (short data on base+5/base+6, little-endian).
//! - [`scaling`]: counts to newtons and newton-metres, software bias.
//! - [`units`]: force and torque unit codes.
//!
//! Every multi-byte value on the Ethernet wires is big-endian; on CAN it is little-endian.
//! Facts and their provenance are in `docs/protocols/netft.md`.

pub mod can;
pub mod fuzz;
pub mod rdt;
pub mod scaling;
pub mod tcp;
pub mod units;
pub mod xml;

pub use can::{CanFrame, CanMessage, CanRequest};
pub use rdt::{RdtCommand, RdtRecord, RdtRequest, SampleCount, StatusWord};
pub use scaling::{Calibration, SoftwareBias, Wrench};
pub use tcp::{CalInfoReply, ReadFtReply, TcpRequest};
pub use units::{ForceUnit, TorqueUnit};
pub use xml::{NetFtCalibrationXml, NetFtSettings};

/// The 16-bit magic that starts every RDT request and every TCP reply.
pub const HEADER: u16 = 0x1234;
/// UDP port the device listens on for RDT requests.
pub const RDT_PORT: u16 = 49152;
/// TCP port of the 20-byte command service.
pub const TCP_PORT: u16 = 49151;
/// HTTP port serving the XML configuration pages.
pub const HTTP_PORT: u16 = 80;

/// Everything that can go wrong decoding or encoding a Net F/T message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NetftError {
    /// Fewer bytes than the message needs.
    #[error("truncated: need {expected} bytes, got {actual}")]
    Truncated {
        /// Bytes the message needs.
        expected: usize,
        /// Bytes received.
        actual: usize,
    },
    /// More bytes than the (fixed-size) message has.
    #[error("wrong length: expected {expected} bytes, got {actual}")]
    WrongLength {
        /// Bytes the message has.
        expected: usize,
        /// Bytes received.
        actual: usize,
    },
    /// Input larger than the decoder accepts.
    #[error("oversized: {actual} bytes, at most {max} accepted")]
    Oversized {
        /// Largest accepted input.
        max: usize,
        /// Bytes received.
        actual: usize,
    },
    /// An RDT datagram whose length is not a whole number of 36-byte records.
    #[error("RDT datagram of {0} bytes is not a whole number of 36-byte records")]
    NotWholeRecords(usize),
    /// The caller's output buffer is too small.
    #[error("output buffer too small: need {needed} bytes, have {available}")]
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
        /// Bytes available.
        available: usize,
    },
    /// The 0x1234 header is missing.
    #[error("bad header 0x{0:04x}, expected 0x1234")]
    BadHeader(u16),
    /// An RDT command code the Net F/T does not define.
    #[error("unknown RDT command 0x{0:04x}")]
    UnknownRdtCommand(u16),
    /// A TCP command byte the Net F/T does not define.
    #[error("unknown TCP command {0}")]
    UnknownTcpCommand(u8),
    /// A TCP command whose layout is not known (WRITETHRESHOLD = 3).
    #[error("TCP command {0} is defined but its layout is not known")]
    UnsupportedTcpCommand(u8),
    /// A force unit code outside 1..=6.
    #[error("unknown force unit code {0}")]
    UnknownForceUnit(u8),
    /// A torque unit code outside 1..=6.
    #[error("unknown torque unit code {0}")]
    UnknownTorqueUnit(u8),
    /// A unit name the XML parser does not know.
    #[error("unknown unit name {0:?}")]
    UnknownUnitName(String),
    /// The XML is not well-formed.
    #[error("XML: {0}")]
    Xml(String),
    /// A required XML element is missing.
    #[error("XML element <{0}> missing")]
    MissingElement(&'static str),
    /// An XML element that must appear once appears more often.
    #[error("XML element <{0}> appears more than once")]
    DuplicateElement(&'static str),
    /// An XML element's text is not a valid value.
    #[error("XML element <{element}> has invalid value {value:?}")]
    BadElementValue {
        /// Element name.
        element: &'static str,
        /// Offending text (at most 64 characters kept).
        value: String,
    },
    /// A CAN frame with more than 8 data bytes.
    #[error("CAN frame with {0} data bytes, at most 8")]
    CanDataTooLong(usize),
    /// A CAN identifier above 29 bits, or a base whose offsets overflow.
    #[error("CAN identifier 0x{0:x} out of range")]
    CanIdOutOfRange(u32),
    /// A CAN frame whose identifier is not one of the sensor's (base..=base+6).
    #[error("CAN identifier 0x{id:x} is not a Net F/T identifier for base 0x{base:x}")]
    UnexpectedCanId {
        /// Identifier received.
        id: u32,
        /// Configured base identifier.
        base: u32,
    },
    /// A CAN frame whose data length does not match its identifier.
    #[error("CAN frame 0x{id:x} has {actual} data bytes, expected {expected}")]
    CanLength {
        /// Identifier.
        id: u32,
        /// Data bytes the message has.
        expected: usize,
        /// Data bytes received.
        actual: usize,
    },
    /// A CAN request opcode the sensor does not define.
    #[error("unknown CAN request opcode 0x{0:02x}")]
    UnknownCanOpcode(u8),
    /// A calibration value that cannot scale counts (zero, negative or non-finite).
    #[error("invalid calibration: {0}")]
    BadCalibration(&'static str),
}

/// Keeps at most 64 characters of untrusted text for an error message.
pub(crate) fn clip(text: &str) -> String {
    text.chars().take(64).collect()
}

/// Reads a big-endian u16 at `at`; the caller has checked the length.
#[inline]
pub(crate) fn be_u16(bytes: &[u8], at: usize) -> u16 {
    let mut b = [0u8; 2];
    if let Some(s) = bytes.get(at..at + 2) {
        b.copy_from_slice(s);
    }
    u16::from_be_bytes(b)
}

/// Reads a big-endian u32 at `at`; the caller has checked the length.
#[inline]
pub(crate) fn be_u32(bytes: &[u8], at: usize) -> u32 {
    let mut b = [0u8; 4];
    if let Some(s) = bytes.get(at..at + 4) {
        b.copy_from_slice(s);
    }
    u32::from_be_bytes(b)
}

/// Checks that `buf` can hold `needed` bytes.
#[inline]
pub(crate) fn check_buf(buf: &[u8], needed: usize) -> Result<(), NetftError> {
    if buf.len() < needed {
        Err(NetftError::BufferTooSmall {
            needed,
            available: buf.len(),
        })
    } else {
        Ok(())
    }
}
