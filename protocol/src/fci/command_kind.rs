//! The kinds of FCI TCP command and their ids per research-interface version: plain data, so
//! the error type can name a command without depending on the codecs.

use super::Version;

/// Every TCP command of research-interface versions 5 to 10.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum CommandKind {
    /// Handshake; id 0 in every version.
    Connect,
    /// Start a motion / control loop.
    Move,
    /// Stop the running motion.
    StopMove,
    /// v5 only: read a Cartesian virtual wall.
    GetCartesianLimit,
    /// Collision and contact thresholds.
    SetCollisionBehavior,
    /// Joint stiffness of the internal joint impedance controller.
    SetJointImpedance,
    /// Cartesian stiffness of the internal Cartesian impedance controller.
    SetCartesianImpedance,
    /// Axes free in hand guiding.
    SetGuidingMode,
    /// End effector to stiffness frame (libfranka `setK`).
    SetEeToK,
    /// Nominal end effector to end effector (libfranka `setEE`).
    SetNeToEe,
    /// External load (mass, centre of mass, inertia).
    SetLoad,
    /// v5 only (deprecated): signal filter frequencies.
    SetFilters,
    /// Clear a reflex.
    AutomaticErrorRecovery,
    /// v5–v9: download the proprietary model library.
    LoadModelLibrary,
    /// v8+: download the robot's URDF.
    GetRobotModel,
}

impl CommandKind {
    /// Every command, in v5 id order, then GetRobotModel.
    pub const ALL: [CommandKind; 15] = [
        Self::Connect,
        Self::Move,
        Self::StopMove,
        Self::GetCartesianLimit,
        Self::SetCollisionBehavior,
        Self::SetJointImpedance,
        Self::SetCartesianImpedance,
        Self::SetGuidingMode,
        Self::SetEeToK,
        Self::SetNeToEe,
        Self::SetLoad,
        Self::SetFilters,
        Self::AutomaticErrorRecovery,
        Self::LoadModelLibrary,
        Self::GetRobotModel,
    ];

    /// Command id in `version` (spec §2.4 table); `None` if the command does not exist there.
    pub const fn id(self, version: Version) -> Option<u32> {
        use Version as V;
        match version {
            V::V5 => match self {
                Self::Connect => Some(0),
                Self::Move => Some(1),
                Self::StopMove => Some(2),
                Self::GetCartesianLimit => Some(3),
                Self::SetCollisionBehavior => Some(4),
                Self::SetJointImpedance => Some(5),
                Self::SetCartesianImpedance => Some(6),
                Self::SetGuidingMode => Some(7),
                Self::SetEeToK => Some(8),
                Self::SetNeToEe => Some(9),
                Self::SetLoad => Some(10),
                Self::SetFilters => Some(11),
                Self::AutomaticErrorRecovery => Some(12),
                Self::LoadModelLibrary => Some(13),
                Self::GetRobotModel => None,
            },
            V::V6 | V::V7 | V::V8 | V::V9 | V::V10 => match self {
                Self::Connect => Some(0),
                Self::Move => Some(1),
                Self::StopMove => Some(2),
                Self::GetCartesianLimit | Self::SetFilters => None,
                Self::SetCollisionBehavior => Some(3),
                Self::SetJointImpedance => Some(4),
                Self::SetCartesianImpedance => Some(5),
                Self::SetGuidingMode => Some(6),
                Self::SetEeToK => Some(7),
                Self::SetNeToEe => Some(8),
                Self::SetLoad => Some(9),
                Self::AutomaticErrorRecovery => Some(10),
                Self::LoadModelLibrary => match version {
                    V::V10 => None,
                    _ => Some(11),
                },
                Self::GetRobotModel => match version {
                    V::V8 | V::V9 => Some(12),
                    V::V10 => Some(11),
                    _ => None,
                },
            },
        }
    }

    /// Request payload length in `version` (every request has a fixed size).
    pub const fn request_payload_len(self, version: Version) -> usize {
        match self {
            Self::Connect => 4,
            Self::Move => {
                if version.has_async_move() {
                    113
                } else {
                    56
                }
            }
            Self::StopMove | Self::AutomaticErrorRecovery | Self::GetRobotModel => 0,
            Self::GetCartesianLimit => 4,
            Self::SetCollisionBehavior => 416,
            Self::SetJointImpedance => 56,
            Self::SetCartesianImpedance => 48,
            Self::SetGuidingMode => 7,
            Self::SetEeToK | Self::SetNeToEe => 128,
            Self::SetLoad => 104,
            Self::SetFilters => 40,
            Self::LoadModelLibrary => 2,
        }
    }

    /// Fixed response payload length; for LoadModelLibrary and GetRobotModel the minimum
    /// (the status byte), followed by variable data.
    pub const fn response_payload_len(self) -> usize {
        match self {
            Self::Connect => 3,
            Self::GetCartesianLimit => 154,
            _ => 1,
        }
    }

    /// True for the two responses with variable-length data after the status.
    pub const fn has_variable_response(self) -> bool {
        matches!(self, Self::LoadModelLibrary | Self::GetRobotModel)
    }
}
