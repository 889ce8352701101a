//! Franka FCI research interface (arm, versions 5 to 10) and Franka Hand gripper protocol
//! (version 3): sans-IO codecs, byte-exact with libfranka. Wire facts: `docs/protocols/fci.md`
//! and `docs/protocols/gripper.md`.
//!
//! # API
//!
//! Everything is parametrised by [`Version`], chosen per connection from the Connect
//! request (`Version::from_u16(connect.version)`).
//!
//! **1 kHz UDP path (no allocation):**
//! - [`RobotState::decode`]`(version, &[u8]) -> Result<RobotState, FciError>`: one struct for
//!   every version (floats held as f64). Exact size required: [`RobotState::size`] is 2373
//!   (v5–v9) or 1377 (v10). [`RobotState::decode_into`] decodes in place into a reused
//!   struct (fastest; no 2.5 kB copy).
//! - [`RobotState::encode`]`(&self, version, &mut [u8]) -> Result<usize, FciError>` (the
//!   emulator side); v10 narrows to f32.
//! - [`RobotCommand::encode`]`(&self, version, &mut [u8])` or
//!   [`RobotCommand::encode_into`] with a `[u8; COMMAND_MAX_SIZE]`; 370 B (v5, v6) or 371 B
//!   (v7+). [`RobotCommand::decode`] for the robot side.
//!
//! **TCP (port 1337):**
//! - [`TcpFramer`] cuts a byte stream into messages ([`Framer::push`], then
//!   [`Framer::next_message`] until `Ok(None)`), with a bounded buffer.
//! - [`Request`] and [`Response`]: one enum each over every command ([`CommandKind`]); the
//!   command id comes from [`CommandKind::id`]`(version)`. `encode(version, command_id, buf)`
//!   writes header + payload; `decode(version, message)` reads a whole message.
//!   [`ConnectRequest::decode_message`] reads Connect before the version is known.
//! - Status enums ([`MoveStatus`], [`StopMoveStatus`], [`SetterStatus`], ...) are one enum
//!   per family with a per-version code map (`code(version)`, `from_code(version, u8)`).
//!
//! **Gripper (TCP 1338 + UDP):** [`gripper`] with its own 10-byte header, u16 status,
//! [`gripper::Request`], [`gripper::Response`], [`gripper::GripperState`] and
//! [`gripper::GripperFramer`].
//!
//! Every decoder returns [`FciError`] for truncated, oversized, wrong-size, unknown-id,
//! out-of-range enum, non-0/1 bool and non-finite float input; none panics.

mod codec;
mod command;
mod command_kind;
mod errors;
pub mod fuzz;
pub mod gripper;
mod header;
mod modes;
mod robot_command;
mod state;

pub use command::{
    Architecture, AutomaticErrorRecoveryStatus, ConnectRequest, ConnectResponse, ConnectStatus,
    Deviation, GetCartesianLimitRequest, GetCartesianLimitResponse, GetRobotModelResponse,
    GetRobotModelStatus, LoadModelLibraryRequest, LoadModelLibraryResponse, LoadModelLibraryStatus,
    MoveRequest, MoveStatus, Request, Response, SetCollisionBehaviorRequest, SetFiltersRequest,
    SetGuidingModeRequest, SetLoadRequest, SetterStatus, StopMoveStatus, System,
};
pub use command_kind::CommandKind;
pub use errors::FciError;
pub use header::{DEFAULT_MAX_MESSAGE, FrameHeader, Framer, Header, RawMessage, TcpFramer};
pub use modes::{
    ControllerMode, ERROR_COUNT, ERROR_NAMES, ErrorFlag, Errors, MotionGeneratorMode,
    MoveControllerMode, MoveMotionGeneratorMode, RobotMode,
};
pub use robot_command::{
    COMMAND_MAX_SIZE, COMMAND_SIZE_V5, COMMAND_SIZE_V7, ControllerCommand, MotionGeneratorCommand,
    RobotCommand,
};
pub use state::{RobotState, STATE_MAX_SIZE, STATE_SIZE_V5, STATE_SIZE_V10};

/// TCP port of the arm's command channel.
pub const TCP_PORT: u16 = 1337;

/// A supported research-interface version (`research_interface::robot::kVersion`).
///
/// v5 is the Panda with libfranka 0.9.x; v10 is the FR3 with libfranka ≥ 0.18. v6–v9 are
/// mapped from the spec's source-only facts and have no tested peer.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
pub enum Version {
    /// 5: Panda, libfranka 0.9.0–0.9.2.
    V5,
    /// 6: FR3, libfranka 0.10–0.13.2 (GetCartesianLimit and SetFilters removed).
    V6,
    /// 7: adds Move `None` generator and `torque_command_finished`.
    V7,
    /// 8: adds GetRobotModel (id 12).
    V8,
    /// 9: same wire as v8.
    V9,
    /// 10: FR3, libfranka ≥ 0.18: f32 state with accelerometers, no LoadModelLibrary,
    /// GetRobotModel id 11, async Move fields.
    V10,
}

impl Version {
    /// Every supported version, oldest first.
    pub const ALL: [Version; 6] = [Self::V5, Self::V6, Self::V7, Self::V8, Self::V9, Self::V10];

    /// The raw `u16` of the Connect message.
    pub const fn as_u16(self) -> u16 {
        match self {
            Self::V5 => 5,
            Self::V6 => 6,
            Self::V7 => 7,
            Self::V8 => 8,
            Self::V9 => 9,
            Self::V10 => 10,
        }
    }

    /// From the raw `u16`; other values are [`FciError::UnsupportedVersion`].
    pub const fn from_u16(raw: u16) -> Result<Self, FciError> {
        match raw {
            5 => Ok(Self::V5),
            6 => Ok(Self::V6),
            7 => Ok(Self::V7),
            8 => Ok(Self::V8),
            9 => Ok(Self::V9),
            10 => Ok(Self::V10),
            other => Err(FciError::UnsupportedVersion(other)),
        }
    }

    /// v10: RobotState floats are f32 and it carries accelerometers.
    pub const fn has_float_state(self) -> bool {
        matches!(self, Self::V10)
    }

    /// v7+: RobotCommand has `torque_command_finished` (371 B).
    pub const fn has_torque_command_finished(self) -> bool {
        self.as_u16() >= 7
    }

    /// v7+: motion generator `None` exists (Move 4, state 5).
    pub const fn has_motion_generator_none(self) -> bool {
        self.as_u16() >= 7
    }

    /// v6+: the status enums carry the safety-function values.
    pub const fn has_safety_statuses(self) -> bool {
        self.as_u16() >= 6
    }

    /// v10: Move carries `use_async_motion_generator` and `maximum_velocity` (113 B).
    pub const fn has_async_move(self) -> bool {
        matches!(self, Self::V10)
    }
}

impl TryFrom<u16> for Version {
    type Error = FciError;
    fn try_from(raw: u16) -> Result<Self, FciError> {
        Self::from_u16(raw)
    }
}

impl From<Version> for u16 {
    fn from(v: Version) -> u16 {
        v.as_u16()
    }
}
