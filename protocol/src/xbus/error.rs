//! The one error type of the Xbus codec.

/// Everything that can be wrong with Xbus bytes (decoding) or values (encoding).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// The input ends before the structure does.
    #[error("truncated: need {needed} bytes, have {have}")]
    Truncated {
        /// Bytes the structure needs.
        needed: usize,
        /// Bytes available.
        have: usize,
    },
    /// The first byte of a frame is not 0xFA.
    #[error("expected preamble 0xFA, found {found:#04x}")]
    BadPreamble {
        /// The byte found instead.
        found: u8,
    },
    /// The bytes after the preamble do not sum to 0 modulo 256.
    #[error("bad checksum: bytes after the preamble sum to {sum:#04x} (must be 0x00)")]
    BadChecksum {
        /// The sum modulo 256 (0 would be valid).
        sum: u8,
    },
    /// A payload is longer than the wire or the configured limit allows.
    #[error("payload of {len} bytes exceeds the limit of {max}")]
    PayloadTooLong {
        /// Declared or given payload length.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// Bytes follow a complete structure that should have ended the input.
    #[error("{extra} trailing bytes after the end")]
    TrailingBytes {
        /// Number of extra bytes.
        extra: usize,
    },
    /// The caller's output buffer is too small.
    #[error("output buffer too small: need {needed} bytes, have {have}")]
    BufferTooSmall {
        /// Bytes the encoding needs.
        needed: usize,
        /// Bytes the buffer has.
        have: usize,
    },
    /// An MTData2 item header (XDI u16 + size u8) is cut off.
    #[error("MTData2 item header truncated: {available} bytes left, 3 needed")]
    ItemHeaderTruncated {
        /// Bytes left in the payload.
        available: usize,
    },
    /// An MTData2 item declares more data than the payload holds.
    #[error("MTData2 item {xdi:#06x} declares {declared} bytes but only {available} remain")]
    ItemTruncated {
        /// The item's data identifier.
        xdi: u16,
        /// Declared size.
        declared: usize,
        /// Bytes remaining.
        available: usize,
    },
    /// A known MTData2 item has the wrong size for its type and precision.
    #[error("MTData2 item {xdi:#06x} has {got} bytes, expected {expected}")]
    ItemLength {
        /// The item's data identifier.
        xdi: u16,
        /// Size the type requires.
        expected: usize,
        /// Size on the wire.
        got: usize,
    },
    /// A floating-point value on the wire is NaN or infinite.
    #[error("non-finite value in MTData2 item {xdi:#06x}")]
    NonFinite {
        /// The item's data identifier.
        xdi: u16,
    },
    /// A value cannot be represented in the requested precision (encoding).
    #[error("value {value} out of range for the precision of item {xdi:#06x}")]
    OutOfRange {
        /// The item's data identifier.
        xdi: u16,
        /// The offending value.
        value: f64,
    },
    /// A message payload has a length its type does not allow.
    #[error("{what}: payload length {got} is not valid")]
    PayloadLength {
        /// What was being decoded.
        what: &'static str,
        /// The length found.
        got: usize,
    },
    /// A field holds a value outside its enumeration or range.
    #[error("{what}: invalid value {value:#x}")]
    InvalidValue {
        /// The field.
        what: &'static str,
        /// The raw value.
        value: u64,
    },
    /// The device count in a Configuration (0x0D) does not match the records that follow.
    #[error("configuration declares {declared} devices but carries {records} records")]
    DeviceCount {
        /// Count field at offset 96.
        declared: usize,
        /// Records present.
        records: usize,
    },
    /// The three sent quaternion components have a squared norm above 1, so the omitted one
    /// cannot be reconstructed.
    #[error("smallest-three quaternion components have squared norm {sum_squares} > 1")]
    QuaternionNorm {
        /// Sum of squares of the three sent components.
        sum_squares: f64,
    },
    /// A quaternion given to an encoder is zero or not finite.
    #[error("quaternion is zero or not finite")]
    InvalidQuaternion,
}
