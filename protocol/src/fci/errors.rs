//! The one error type of every FCI and gripper codec in this module.

use super::command_kind::CommandKind;

/// Everything that can go wrong while decoding or encoding an FCI or gripper message.
///
/// Every decoder returns one of these for bad wire data; none of them panics.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FciError {
    /// A fixed-size message had the wrong length.
    #[error("{what}: wrong size {actual} B, expected {expected} B")]
    WrongSize {
        /// Which message.
        what: &'static str,
        /// The size the protocol version requires.
        expected: usize,
        /// The size that was given.
        actual: usize,
    },
    /// The input ended before a field could be read.
    #[error("{what}: truncated, need at least {needed} B, got {actual} B")]
    Truncated {
        /// Which message or field.
        what: &'static str,
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        actual: usize,
    },
    /// The caller's output buffer is too small for the encoding.
    #[error("output buffer too small: need {needed} B, have {available} B")]
    BufferTooSmall {
        /// Bytes the encoding needs.
        needed: usize,
        /// Bytes the caller offered.
        available: usize,
    },
    /// A float field is NaN or infinite.
    #[error("field {field} is not finite")]
    NonFinite {
        /// The field's name.
        field: &'static str,
    },
    /// A finite f64 does not fit in the f32 of a v10 field.
    #[error("field {field} does not fit in f32")]
    NotRepresentable {
        /// The field's name.
        field: &'static str,
    },
    /// An enum field carries a value outside its range for this version.
    #[error("field {field}: invalid value {value}")]
    InvalidEnum {
        /// The field's name.
        field: &'static str,
        /// The raw value found.
        value: u32,
    },
    /// A bool byte is neither 0 nor 1.
    #[error("field {field}: bool byte {value} is neither 0 nor 1")]
    InvalidBool {
        /// The field's name.
        field: &'static str,
        /// The raw byte found.
        value: u8,
    },
    /// A research-interface version this codec does not implement.
    #[error("unsupported FCI version {0} (supported: 5 to 10)")]
    UnsupportedVersion(u16),
    /// A command id that does not exist in this version.
    #[error("unknown command id {command} in FCI version {version}")]
    UnknownCommand {
        /// Version used for decoding.
        version: u16,
        /// The raw command id.
        command: u32,
    },
    /// A command that exists in the protocol but not in this version.
    #[error("command {command:?} does not exist in FCI version {version}")]
    CommandNotInVersion {
        /// The command.
        command: CommandKind,
        /// The version asked for.
        version: u16,
    },
    /// A field that the target version cannot carry holds a non-default value.
    #[error("{field} cannot be encoded in FCI version {version}")]
    FieldNotInVersion {
        /// The field's name.
        field: &'static str,
        /// The version asked for.
        version: u16,
    },
    /// A status code outside the command's status enum for this version.
    #[error("{what}: unknown status {code}")]
    UnknownStatus {
        /// Which command's status.
        what: &'static str,
        /// The raw status code.
        code: u16,
    },
    /// A status value that exists in another version but not in this one.
    #[error("{what}: status {status} does not exist in this version")]
    StatusNotInVersion {
        /// Which command's status.
        what: &'static str,
        /// The status' name.
        status: &'static str,
    },
    /// The header's size field is smaller than the header itself.
    #[error("header size field {size} is smaller than the {header_len}-byte header")]
    SizeBelowHeader {
        /// The size field.
        size: u32,
        /// The header length of this wire.
        header_len: usize,
    },
    /// A message (or variable payload) is larger than the configured maximum.
    #[error("message of {size} B exceeds the maximum of {max} B")]
    MessageTooLarge {
        /// The announced or actual size.
        size: usize,
        /// The configured maximum.
        max: usize,
    },
    /// The header's size field disagrees with the bytes given.
    #[error("header says {header} B, message has {actual} B")]
    SizeMismatch {
        /// The header's size field.
        header: u32,
        /// The length of the given slice.
        actual: usize,
    },
    /// The URDF text of a GetRobotModel response is not UTF-8.
    #[error("GetRobotModel URDF is not valid UTF-8")]
    InvalidUtf8,
}
