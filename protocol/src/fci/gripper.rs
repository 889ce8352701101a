//! Franka Hand gripper protocol, version 3 (TCP 1338 + UDP state), spec `franka_gripper.md`.
//!
//! Its header is **10 bytes** (u16 command, u32 command_id, u32 size) and every response
//! starts with a **u16** status, unlike the arm's 12-byte header and u8 status.

use super::codec::{Precision, Reader, Writer, ensure_room};
use super::errors::FciError;
use super::header::{FrameHeader, Framer};

/// The gripper protocol version this codec speaks (libfranka 0.6 to 0.21).
pub const VERSION: u16 = 3;
/// TCP port of the gripper server.
pub const TCP_PORT: u16 = 1338;
/// Size of the UDP [`GripperState`] datagram.
pub const STATE_SIZE: usize = 23;

const F64: Precision = Precision::F64;

/// Gripper TCP header: little-endian, packed, 10 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct Header {
    /// Command id (0 Connect, 1 Homing, 2 Grasp, 3 Move, 4 Stop).
    pub command: u16,
    /// Per-connection request counter; a response repeats its request's value.
    pub command_id: u32,
    /// Total message length, header included.
    pub size: u32,
}

impl Header {
    /// Encoded header length.
    pub const LEN: usize = 10;

    /// Decodes the first 10 bytes; a size field below 10 is [`FciError::SizeBelowHeader`].
    pub fn decode(bytes: &[u8]) -> Result<Self, FciError> {
        let mut r = Reader::new(bytes, "gripper header");
        let h = Self {
            command: r.u16()?,
            command_id: r.u32()?,
            size: r.u32()?,
        };
        if (h.size as usize) < Self::LEN {
            return Err(FciError::SizeBelowHeader {
                size: h.size,
                header_len: Self::LEN,
            });
        }
        Ok(h)
    }

    /// Writes the header into `buf`; returns 10.
    pub fn encode(&self, buf: &mut [u8]) -> Result<usize, FciError> {
        ensure_room(buf, Self::LEN)?;
        let mut w = Writer::new(buf);
        w.u16(self.command)?;
        w.u32(self.command_id)?;
        w.u32(self.size)?;
        Ok(Self::LEN)
    }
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

/// Framer for the gripper's TCP stream.
pub type GripperFramer = Framer<Header>;

/// Largest gripper message (a Grasp request, 50 B); a sensible framer maximum.
pub const MAX_MESSAGE: usize = 50;

/// Gripper commands (u16 ids).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum CommandKind {
    /// 0.
    Connect,
    /// 1.
    Homing,
    /// 2.
    Grasp,
    /// 3.
    Move,
    /// 4.
    Stop,
}

impl CommandKind {
    /// Wire id.
    pub const fn id(self) -> u16 {
        match self {
            Self::Connect => 0,
            Self::Homing => 1,
            Self::Grasp => 2,
            Self::Move => 3,
            Self::Stop => 4,
        }
    }

    /// Parses a wire id.
    pub fn from_id(id: u16) -> Result<Self, FciError> {
        match id {
            0 => Ok(Self::Connect),
            1 => Ok(Self::Homing),
            2 => Ok(Self::Grasp),
            3 => Ok(Self::Move),
            4 => Ok(Self::Stop),
            _ => Err(FciError::UnknownCommand {
                version: VERSION,
                command: u32::from(id),
            }),
        }
    }

    /// Request payload length.
    pub const fn request_payload_len(self) -> usize {
        match self {
            Self::Connect => 4,
            Self::Homing | Self::Stop => 0,
            Self::Grasp => 40,
            Self::Move => 16,
        }
    }

    /// Response payload length.
    pub const fn response_payload_len(self) -> usize {
        match self {
            Self::Connect => 4,
            _ => 2,
        }
    }
}

/// Status of Homing, Grasp, Move and Stop responses (u16).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Status {
    /// 0: done (client returns `true`).
    Success,
    /// 1: failed (client throws "Command failed!").
    Fail,
    /// 2: ran but did not achieve it, e.g. nothing grasped (client returns `false`).
    Unsuccessful,
    /// 3: aborted, e.g. by Stop (client throws "Command aborted!").
    Aborted,
}

impl Status {
    /// Wire value.
    pub const fn code(self) -> u16 {
        match self {
            Self::Success => 0,
            Self::Fail => 1,
            Self::Unsuccessful => 2,
            Self::Aborted => 3,
        }
    }

    /// Parses a wire value.
    pub fn from_code(code: u16) -> Result<Self, FciError> {
        match code {
            0 => Ok(Self::Success),
            1 => Ok(Self::Fail),
            2 => Ok(Self::Unsuccessful),
            3 => Ok(Self::Aborted),
            _ => Err(FciError::UnknownStatus {
                what: "gripper status",
                code,
            }),
        }
    }
}

/// Connect response status (u16).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum ConnectStatus {
    /// 0: accepted.
    Success,
    /// 1: the server speaks another version.
    IncompatibleLibraryVersion,
}

impl ConnectStatus {
    /// Wire value.
    pub const fn code(self) -> u16 {
        match self {
            Self::Success => 0,
            Self::IncompatibleLibraryVersion => 1,
        }
    }

    /// Parses a wire value.
    pub fn from_code(code: u16) -> Result<Self, FciError> {
        match code {
            0 => Ok(Self::Success),
            1 => Ok(Self::IncompatibleLibraryVersion),
            _ => Err(FciError::UnknownStatus {
                what: "gripper Connect status",
                code,
            }),
        }
    }
}

/// Grasp parameters. The **wire order** is width, epsilon_inner, epsilon_outer, speed,
/// force, which differs from libfranka's `grasp(width, speed, force, eps_inner, eps_outer)`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GraspRequest {
    /// Target width, m.
    pub width: f64,
    /// Allowed width below `width`, m (libfranka default 0.005).
    pub epsilon_inner: f64,
    /// Allowed width above `width`, m (libfranka default 0.005).
    pub epsilon_outer: f64,
    /// Closing speed, m/s.
    pub speed: f64,
    /// Grasp force, N.
    pub force: f64,
}

/// A client-to-gripper request.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Request {
    /// Connect (version, UDP port for states).
    Connect {
        /// The client's gripper protocol version (3).
        version: u16,
        /// UDP port the client receives GripperState on.
        udp_port: u16,
    },
    /// Homing (estimates max width).
    Homing,
    /// Grasp.
    Grasp(GraspRequest),
    /// Move to a width.
    Move {
        /// Target width, m.
        width: f64,
        /// Speed, m/s.
        speed: f64,
    },
    /// Stop the current action (releases grasp force).
    Stop,
}

/// A gripper-to-client response.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Response {
    /// Connect.
    Connect {
        /// Status.
        status: ConnectStatus,
        /// The server's version.
        version: u16,
    },
    /// Homing finished.
    Homing(Status),
    /// Grasp finished.
    Grasp(Status),
    /// Move finished.
    Move(Status),
    /// Stop done.
    Stop(Status),
}

fn split(message: &[u8]) -> Result<(Header, CommandKind, &[u8]), FciError> {
    let header = Header::decode(message)?;
    if header.size as usize != message.len() {
        return Err(FciError::SizeMismatch {
            header: header.size,
            actual: message.len(),
        });
    }
    let kind = CommandKind::from_id(header.command)?;
    Ok((header, kind, message.get(Header::LEN..).unwrap_or(&[])))
}

fn check_size(what: &'static str, payload: &[u8], expected: usize) -> Result<(), FciError> {
    if payload.len() == expected {
        Ok(())
    } else {
        Err(FciError::WrongSize {
            what,
            expected,
            actual: payload.len(),
        })
    }
}

fn write_header(
    kind: CommandKind,
    command_id: u32,
    payload_len: usize,
    buf: &mut [u8],
) -> Result<usize, FciError> {
    let len = Header::LEN + payload_len;
    ensure_room(buf, len)?;
    Header {
        command: kind.id(),
        command_id,
        size: len as u32,
    }
    .encode(buf)?;
    Ok(len)
}

impl Request {
    /// Which command this is.
    pub const fn kind(&self) -> CommandKind {
        match self {
            Self::Connect { .. } => CommandKind::Connect,
            Self::Homing => CommandKind::Homing,
            Self::Grasp(_) => CommandKind::Grasp,
            Self::Move { .. } => CommandKind::Move,
            Self::Stop => CommandKind::Stop,
        }
    }

    /// Total encoded length (14, 10, 50, 26, 10).
    pub const fn encoded_len(&self) -> usize {
        Header::LEN + self.kind().request_payload_len()
    }

    /// Encodes header and payload; returns the message length.
    pub fn encode(&self, command_id: u32, buf: &mut [u8]) -> Result<usize, FciError> {
        let len = write_header(
            self.kind(),
            command_id,
            self.kind().request_payload_len(),
            buf,
        )?;
        let mut w = Writer::new(buf.get_mut(Header::LEN..len).unwrap_or(&mut []));
        match self {
            Self::Connect { version, udp_port } => {
                w.u16(*version)?;
                w.u16(*udp_port)?;
            }
            Self::Homing | Self::Stop => {}
            Self::Grasp(g) => {
                w.f64(g.width, "Grasp.width")?;
                w.f64(g.epsilon_inner, "Grasp.epsilon_inner")?;
                w.f64(g.epsilon_outer, "Grasp.epsilon_outer")?;
                w.f64(g.speed, "Grasp.speed")?;
                w.f64(g.force, "Grasp.force")?;
            }
            Self::Move { width, speed } => {
                w.f64(*width, "Move.width")?;
                w.f64(*speed, "Move.speed")?;
            }
        }
        Ok(len)
    }

    /// Encodes into a new `Vec`.
    pub fn to_vec(&self, command_id: u32) -> Result<Vec<u8>, FciError> {
        let mut out = vec![0u8; self.encoded_len()];
        self.encode(command_id, &mut out)?;
        Ok(out)
    }

    /// Decodes a whole request message.
    pub fn decode(message: &[u8]) -> Result<(Header, Self), FciError> {
        let (header, kind, payload) = split(message)?;
        check_size(
            "gripper request payload",
            payload,
            kind.request_payload_len(),
        )?;
        let mut r = Reader::new(payload, "gripper request payload");
        let req = match kind {
            CommandKind::Connect => Self::Connect {
                version: r.u16()?,
                udp_port: r.u16()?,
            },
            CommandKind::Homing => Self::Homing,
            CommandKind::Stop => Self::Stop,
            CommandKind::Grasp => Self::Grasp(GraspRequest {
                width: r.f64("Grasp.width")?,
                epsilon_inner: r.f64("Grasp.epsilon_inner")?,
                epsilon_outer: r.f64("Grasp.epsilon_outer")?,
                speed: r.f64("Grasp.speed")?,
                force: r.f64("Grasp.force")?,
            }),
            CommandKind::Move => {
                let [width, speed] = r.floats(F64, "gripper Move")?;
                Self::Move { width, speed }
            }
        };
        Ok((header, req))
    }
}

impl Response {
    /// Which command this answers.
    pub const fn kind(&self) -> CommandKind {
        match self {
            Self::Connect { .. } => CommandKind::Connect,
            Self::Homing(_) => CommandKind::Homing,
            Self::Grasp(_) => CommandKind::Grasp,
            Self::Move(_) => CommandKind::Move,
            Self::Stop(_) => CommandKind::Stop,
        }
    }

    /// Total encoded length (14 for Connect, 12 otherwise).
    pub const fn encoded_len(&self) -> usize {
        Header::LEN + self.kind().response_payload_len()
    }

    /// Encodes header and payload; returns the message length.
    pub fn encode(&self, command_id: u32, buf: &mut [u8]) -> Result<usize, FciError> {
        let len = write_header(
            self.kind(),
            command_id,
            self.kind().response_payload_len(),
            buf,
        )?;
        let mut w = Writer::new(buf.get_mut(Header::LEN..len).unwrap_or(&mut []));
        match self {
            Self::Connect { status, version } => {
                w.u16(status.code())?;
                w.u16(*version)?;
            }
            Self::Homing(s) | Self::Grasp(s) | Self::Move(s) | Self::Stop(s) => w.u16(s.code())?,
        }
        Ok(len)
    }

    /// Encodes into a new `Vec`.
    pub fn to_vec(&self, command_id: u32) -> Result<Vec<u8>, FciError> {
        let mut out = vec![0u8; self.encoded_len()];
        self.encode(command_id, &mut out)?;
        Ok(out)
    }

    /// Decodes a whole response message.
    pub fn decode(message: &[u8]) -> Result<(Header, Self), FciError> {
        let (header, kind, payload) = split(message)?;
        check_size(
            "gripper response payload",
            payload,
            kind.response_payload_len(),
        )?;
        let mut r = Reader::new(payload, "gripper response payload");
        let resp = match kind {
            CommandKind::Connect => Self::Connect {
                status: ConnectStatus::from_code(r.u16()?)?,
                version: r.u16()?,
            },
            CommandKind::Homing => Self::Homing(Status::from_code(r.u16()?)?),
            CommandKind::Grasp => Self::Grasp(Status::from_code(r.u16()?)?),
            CommandKind::Move => Self::Move(Status::from_code(r.u16()?)?),
            CommandKind::Stop => Self::Stop(Status::from_code(r.u16()?)?),
        };
        Ok((header, resp))
    }
}

/// The 23-byte UDP state the gripper streams to the client.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct GripperState {
    /// Timestamp in ms since server start (libfranka `GripperState.time`).
    pub message_id: u32,
    /// Current opening, m.
    pub width: f64,
    /// Maximum opening estimated by homing, m (0 before homing).
    pub max_width: f64,
    /// An object is currently held.
    pub is_grasped: bool,
    /// Temperature, °C.
    pub temperature: u16,
}

impl GripperState {
    /// Decodes a datagram of exactly 23 bytes.
    pub fn decode(bytes: &[u8]) -> Result<Self, FciError> {
        if bytes.len() != STATE_SIZE {
            return Err(FciError::WrongSize {
                what: "GripperState",
                expected: STATE_SIZE,
                actual: bytes.len(),
            });
        }
        let mut r = Reader::new(bytes, "GripperState");
        Ok(Self {
            message_id: r.u32()?,
            width: r.f64("width")?,
            max_width: r.f64("max_width")?,
            is_grasped: r.bool("is_grasped")?,
            temperature: r.u16()?,
        })
    }

    /// Encodes into `buf`; returns 23.
    pub fn encode(&self, buf: &mut [u8]) -> Result<usize, FciError> {
        ensure_room(buf, STATE_SIZE)?;
        let mut w = Writer::new(buf);
        w.u32(self.message_id)?;
        w.f64(self.width, "width")?;
        w.f64(self.max_width, "max_width")?;
        w.bool(self.is_grasped)?;
        w.u16(self.temperature)?;
        Ok(STATE_SIZE)
    }

    /// The datagram as an array.
    pub fn to_bytes(&self) -> Result<[u8; STATE_SIZE], FciError> {
        let mut out = [0u8; STATE_SIZE];
        self.encode(&mut out)?;
        Ok(out)
    }
}
