//! ROS 1 as the Sawyer's Intera 5.3 speaks it, sans-IO:
//!
//! - [`wire`]: ROS 1 serialisation (little-endian primitives, `u32`-length strings and arrays);
//! - [`msg`]: the messages the bridge exchanges with Intera ([`msg::JointCommand`],
//!   [`msg::JointState`], [`msg::RobotAssemblyState`], ...) with their md5sums and definitions;
//! - [`tcpros`]: the TCPROS connection header and the length-prefixed frame decoder;
//! - [`xmlrpc`]: XML-RPC values, calls and responses of the master/slave APIs;
//! - [`http`]: the HTTP/1.x framing XML-RPC rides on.
//!
//! Every decoder bounds its input ([`MAX_FRAME_LEN`], [`tcpros::MAX_HEADER_LEN`],
//! [`http::MAX_BODY_LEN`]) and returns a typed [`Ros1Error`]; see `docs/protocols/ros1.md`.

pub mod http;
pub mod msg;
pub mod tcpros;
pub mod wire;
pub mod xmlrpc;

/// Largest TCPROS message frame accepted (bytes, without the 4-byte length): a Sawyer
/// JointState is ≈ 400 bytes; 1 MiB leaves room for any topic the bridge reads.
pub const MAX_FRAME_LEN: usize = 1 << 20;

/// Errors of every ROS 1 decoder.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Ros1Error {
    /// The input ended before the value did.
    #[error("ROS 1: truncated {what}: need {need} more bytes")]
    Truncated {
        /// What was being read.
        what: &'static str,
        /// Bytes missing.
        need: usize,
    },
    /// Bytes left over after a message.
    #[error("ROS 1: {0} trailing bytes after the message")]
    Trailing(usize),
    /// A length larger than the limit.
    #[error("ROS 1: {what} of {len} bytes exceeds the limit of {max}")]
    TooLong {
        /// What had the length.
        what: &'static str,
        /// The length announced.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// A string that is not UTF-8.
    #[error("ROS 1: {0} is not UTF-8")]
    NotUtf8(&'static str),
    /// A connection-header field without `=`.
    #[error("ROS 1: connection-header field without '=': {0:?}")]
    HeaderField(String),
    /// A required connection-header field is missing.
    #[error("ROS 1: connection header lacks {0:?}")]
    MissingField(&'static str),
    /// The peer's connection header is an error header (`error=...`).
    #[error("ROS 1: peer refused the connection: {0}")]
    PeerError(String),
    /// md5sums or types do not agree.
    #[error("ROS 1: {what} mismatch: ours {ours:?}, theirs {theirs:?}")]
    Mismatch {
        /// `md5sum`, `type` or `topic`.
        what: &'static str,
        /// Our value.
        ours: String,
        /// The peer's value.
        theirs: String,
    },
    /// A value that the message does not allow (e.g. a non-finite command).
    #[error("ROS 1: invalid {0}")]
    Invalid(String),
    /// XML that does not parse, or is not XML-RPC.
    #[error("XML-RPC: {0}")]
    Xml(String),
    /// HTTP framing that does not parse.
    #[error("HTTP: {0}")]
    Http(String),
}
