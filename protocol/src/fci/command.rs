//! TCP commands of the arm (spec §2.3–2.4): one command set, a per-version id map, request
//! and response payloads, and the per-version status enums.

use super::Version;
use super::codec::{Precision, Reader, Writer, ensure_room};
use super::command_kind::CommandKind;
use super::errors::FciError;
use super::header::{DEFAULT_MAX_MESSAGE, Header};
use super::modes::{MoveControllerMode, MoveMotionGeneratorMode};

impl CommandKind {
    /// The command with id `id` in `version`.
    pub fn from_id(version: Version, id: u32) -> Result<Self, FciError> {
        Self::ALL
            .iter()
            .copied()
            .find(|k| k.id(version) == Some(id))
            .ok_or(FciError::UnknownCommand {
                version: version.as_u16(),
                command: id,
            })
    }

    /// Id in `version`, or [`FciError::CommandNotInVersion`].
    pub fn id_in(self, version: Version) -> Result<u32, FciError> {
        self.id(version).ok_or(FciError::CommandNotInVersion {
            command: self,
            version: version.as_u16(),
        })
    }
}

macro_rules! status_enum {
    (
        $(#[$m:meta])* $name:ident, $what:literal {
            $( $(#[$vm:meta])* $variant:ident = $v5:expr, $v6:expr; )*
        }
    ) => {
        $(#[$m])*
        ///
        /// One enum for every version; [`Self::code`] maps each value to its v5 or v6+ code.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
        pub enum $name {
            $( $(#[$vm])* $variant, )*
        }

        impl $name {
            /// Every value, in declaration order.
            pub const ALL: &'static [Self] = &[$(Self::$variant),*];

            /// Wire code in `version`; `None` if the status does not exist there.
            pub const fn code(self, version: Version) -> Option<u8> {
                let (v5, v6): (Option<u8>, Option<u8>) = match self {
                    $( Self::$variant => ($v5, $v6), )*
                };
                if version.has_safety_statuses() { v6 } else { v5 }
            }

            /// Parses a wire code of `version`.
            pub fn from_code(version: Version, code: u8) -> Result<Self, FciError> {
                Self::ALL
                    .iter()
                    .copied()
                    .find(|s| s.code(version) == Some(code))
                    .ok_or(FciError::UnknownStatus { what: $what, code: u16::from(code) })
            }

            /// The value's name.
            pub const fn name(self) -> &'static str {
                match self { $( Self::$variant => stringify!($variant), )* }
            }

            fn encode_code(self, version: Version) -> Result<u8, FciError> {
                self.code(version)
                    .ok_or(FciError::StatusNotInVersion { what: $what, status: self.name() })
            }
        }
    };
}

status_enum! {
    /// Connect response status.
    ConnectStatus, "Connect status" {
        /// 0: accepted.
        Success = Some(0), Some(0);
        /// 1: the robot speaks another version (its own is in the reply).
        IncompatibleLibraryVersion = Some(1), Some(1);
    }
}

status_enum! {
    /// Move response status (v5: 0–9, v6+: 0–11).
    MoveStatus, "Move status" {
        /// Motion finished.
        Success = Some(0), Some(0);
        /// First reply: the motion is running.
        MotionStarted = Some(1), Some(1);
        /// Preempted by another command.
        Preempted = Some(2), Some(2);
        /// v6+: preempted by a safety function.
        PreemptedDueToActivatedSafetyFunctions = None, Some(3);
        /// v6+: rejected by a safety function.
        CommandRejectedDueToActivatedSafetyFunctions = None, Some(4);
        /// Not possible in the current robot mode.
        CommandNotPossibleRejected = Some(3), Some(5);
        /// Start pose is singular.
        StartAtSingularPoseRejected = Some(4), Some(6);
        /// Invalid argument.
        InvalidArgumentRejected = Some(5), Some(7);
        /// Aborted by a reflex (see `reflex_reason`).
        ReflexAborted = Some(6), Some(8);
        /// Aborted by the emergency stop.
        EmergencyAborted = Some(7), Some(9);
        /// Aborted by an input error.
        InputErrorAborted = Some(8), Some(10);
        /// Aborted otherwise.
        Aborted = Some(9), Some(11);
    }
}

status_enum! {
    /// StopMove response status.
    StopMoveStatus, "StopMove status" {
        /// Stopped.
        Success = Some(0), Some(0);
        /// Not possible now.
        CommandNotPossibleRejected = Some(1), Some(1);
        /// v6+: rejected by a safety function.
        RejectedDueToSafety = None, Some(2);
        /// Aborted by the emergency stop.
        EmergencyAborted = Some(2), Some(3);
        /// Aborted by a reflex.
        ReflexAborted = Some(3), Some(4);
        /// Aborted otherwise.
        Aborted = Some(4), Some(5);
    }
}

status_enum! {
    /// Status of the getter/setter family (Set*, GetCartesianLimit).
    SetterStatus, "setter status" {
        /// Applied.
        Success = Some(0), Some(0);
        /// Not possible now (e.g. during a motion).
        CommandNotPossibleRejected = Some(1), Some(1);
        /// Invalid argument.
        InvalidArgumentRejected = Some(2), Some(2);
        /// v6+: rejected by a safety function.
        RejectedDueToSafety = None, Some(3);
    }
}

status_enum! {
    /// AutomaticErrorRecovery response status.
    AutomaticErrorRecoveryStatus, "AutomaticErrorRecovery status" {
        /// Recovered.
        Success = Some(0), Some(0);
        /// Not possible now.
        CommandNotPossibleRejected = Some(1), Some(1);
        /// v6+: rejected by a safety function.
        RejectedDueToSafety = None, Some(2);
        /// Needs manual recovery.
        ManualErrorRecoveryRequiredRejected = Some(2), Some(3);
        /// Aborted by a reflex.
        ReflexAborted = Some(3), Some(4);
        /// Aborted by the emergency stop.
        EmergencyAborted = Some(4), Some(5);
        /// Aborted otherwise.
        Aborted = Some(5), Some(6);
    }
}

status_enum! {
    /// LoadModelLibrary response status (v5–v9).
    LoadModelLibraryStatus, "LoadModelLibrary status" {
        /// The library bytes follow.
        Success = Some(0), Some(0);
        /// No library.
        Error = Some(1), Some(1);
    }
}

status_enum! {
    /// GetRobotModel response status (v8+).
    GetRobotModelStatus, "GetRobotModel status" {
        /// The URDF text follows.
        Success = Some(0), Some(0);
        /// Not possible now.
        CommandNotPossibleRejected = Some(1), Some(1);
        /// Rejected by a safety function.
        RejectedDueToSafety = Some(2), Some(2);
    }
}

/// Connect request payload (4 B): the client's version and its UDP port.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ConnectRequest {
    /// The client's research-interface version (raw, may be unsupported).
    pub version: u16,
    /// UDP port the client receives RobotState datagrams on.
    pub udp_port: u16,
}

impl ConnectRequest {
    /// Decodes a whole Connect message (Connect has id 0 and the same shape in every
    /// version, so the server can read it before it knows the version).
    pub fn decode_message(message: &[u8]) -> Result<(Header, Self), FciError> {
        let header = Header::decode(message)?;
        Header::check_len(header.size, message)?;
        if header.command != 0 {
            return Err(FciError::InvalidEnum {
                field: "Connect.command",
                value: header.command,
            });
        }
        let payload = message.get(Header::LEN..).unwrap_or(&[]);
        check_size("Connect request", payload, 4)?;
        let mut r = Reader::new(payload, "Connect request");
        Ok((
            header,
            Self {
                version: r.u16()?,
                udp_port: r.u16()?,
            },
        ))
    }
}

/// Path or goal-pose deviation limits of a Move.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Deviation {
    /// Translation, m.
    pub translation: f64,
    /// Rotation, rad.
    pub rotation: f64,
    /// Elbow, rad.
    pub elbow: f64,
}

impl Default for Deviation {
    /// libfranka's default: (10.0, 3.12, 2π).
    fn default() -> Self {
        Self {
            translation: 10.0,
            rotation: 3.12,
            elbow: 2.0 * core::f64::consts::PI,
        }
    }
}

/// Move request payload (56 B in v5–v9, 113 B in v10).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MoveRequest {
    /// Controller to run.
    pub controller_mode: MoveControllerMode,
    /// Motion generator to run.
    pub motion_generator_mode: MoveMotionGeneratorMode,
    /// Maximum path deviation.
    pub maximum_path_deviation: Deviation,
    /// Maximum goal pose deviation.
    pub maximum_goal_pose_deviation: Deviation,
    /// v10 only; `false` in earlier versions.
    pub use_async_motion_generator: bool,
    /// v10 only (zeros unless async); zeros in earlier versions.
    pub maximum_velocity: [f64; 7],
}

impl MoveRequest {
    /// Torque-only control as libfranka requests it: external controller with joint velocity
    /// generator (v5, v6) or without generator (v7+).
    pub fn torque_control(version: Version) -> Self {
        Self {
            controller_mode: MoveControllerMode::ExternalController,
            motion_generator_mode: if version.has_motion_generator_none() {
                MoveMotionGeneratorMode::None
            } else {
                MoveMotionGeneratorMode::JointVelocity
            },
            maximum_path_deviation: Deviation::default(),
            maximum_goal_pose_deviation: Deviation::default(),
            use_async_motion_generator: false,
            maximum_velocity: [0.0; 7],
        }
    }
}

/// GetCartesianLimit request (v5 only).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct GetCartesianLimitRequest {
    /// Limit id.
    pub id: i32,
}

/// GetCartesianLimit response fields after the status (v5 only; 154 B in total).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GetCartesianLimitResponse {
    /// Status.
    pub status: SetterStatus,
    /// Size of the limit box, m.
    pub object_world_size: [f64; 3],
    /// Pose of the box, column-major 4×4.
    pub object_frame: [f64; 16],
    /// Whether the limit is active.
    pub object_activation: bool,
}

/// SetCollisionBehavior request (416 B): torque thresholds (Nm) then force thresholds (N, Nm).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SetCollisionBehaviorRequest {
    /// Lower torque thresholds during acceleration.
    pub lower_torque_thresholds_acceleration: [f64; 7],
    /// Upper torque thresholds during acceleration.
    pub upper_torque_thresholds_acceleration: [f64; 7],
    /// Lower torque thresholds for constant velocity.
    pub lower_torque_thresholds_nominal: [f64; 7],
    /// Upper torque thresholds for constant velocity.
    pub upper_torque_thresholds_nominal: [f64; 7],
    /// Lower Cartesian force thresholds during acceleration.
    pub lower_force_thresholds_acceleration: [f64; 6],
    /// Upper Cartesian force thresholds during acceleration.
    pub upper_force_thresholds_acceleration: [f64; 6],
    /// Lower Cartesian force thresholds for constant velocity.
    pub lower_force_thresholds_nominal: [f64; 6],
    /// Upper Cartesian force thresholds for constant velocity.
    pub upper_force_thresholds_nominal: [f64; 6],
}

/// SetGuidingMode request (7 B).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SetGuidingModeRequest {
    /// x, y, z, roll, pitch, yaw free in guiding.
    pub guiding_mode: [bool; 6],
    /// Null space free in guiding.
    pub nullspace: bool,
}

/// SetLoad request (104 B).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SetLoadRequest {
    /// Mass, kg.
    pub m_load: f64,
    /// Centre of mass in the flange frame, m.
    pub f_x_cload: [f64; 3],
    /// Inertia about the centre of mass, column-major 3×3, kg m².
    pub i_load: [f64; 9],
}

/// SetFilters request (v5 only, deprecated; 40 B), Hz.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SetFiltersRequest {
    /// Joint position filter.
    pub joint_position_filter_frequency: f64,
    /// Joint velocity filter.
    pub joint_velocity_filter_frequency: f64,
    /// Cartesian position filter.
    pub cartesian_position_filter_frequency: f64,
    /// Cartesian velocity filter.
    pub cartesian_velocity_filter_frequency: f64,
    /// Controller filter.
    pub controller_filter_frequency: f64,
}

/// CPU architecture of a LoadModelLibrary request (u8).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Architecture {
    /// 0.
    X64,
    /// 1.
    X86,
    /// 2.
    Arm,
    /// 3.
    Arm64,
}

/// Operating system of a LoadModelLibrary request (u8).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum System {
    /// 0.
    Linux,
    /// 1.
    Windows,
}

/// LoadModelLibrary request (2 B).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LoadModelLibraryRequest {
    /// Client CPU.
    pub architecture: Architecture,
    /// Client OS.
    pub system: System,
}

/// LoadModelLibrary response: status, then the raw library bytes.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LoadModelLibraryResponse {
    /// Status.
    pub status: LoadModelLibraryStatus,
    /// The `.so` bytes (empty on error).
    pub library: Vec<u8>,
}

/// GetRobotModel response: status, then the URDF text.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct GetRobotModelResponse {
    /// Status.
    pub status: GetRobotModelStatus,
    /// UTF-8 URDF (empty on error).
    pub urdf: String,
}

/// Connect response payload (3 B).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ConnectResponse {
    /// Status.
    pub status: ConnectStatus,
    /// The robot's version.
    pub version: u16,
}

/// A client-to-robot TCP request, any version.
///
/// Kept unboxed (no allocation) although SetCollisionBehavior makes it 416 B large.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Request {
    /// Connect.
    Connect(ConnectRequest),
    /// Move.
    Move(MoveRequest),
    /// StopMove (empty).
    StopMove,
    /// GetCartesianLimit (v5).
    GetCartesianLimit(GetCartesianLimitRequest),
    /// SetCollisionBehavior.
    SetCollisionBehavior(SetCollisionBehaviorRequest),
    /// SetJointImpedance: K_theta, Nm/rad.
    SetJointImpedance([f64; 7]),
    /// SetCartesianImpedance: K_x, N/m and Nm/rad.
    SetCartesianImpedance([f64; 6]),
    /// SetGuidingMode.
    SetGuidingMode(SetGuidingModeRequest),
    /// SetEEToK: EE_T_K, column-major 4×4.
    SetEeToK([f64; 16]),
    /// SetNEToEE: NE_T_EE, column-major 4×4.
    SetNeToEe([f64; 16]),
    /// SetLoad.
    SetLoad(SetLoadRequest),
    /// SetFilters (v5).
    SetFilters(SetFiltersRequest),
    /// AutomaticErrorRecovery (empty).
    AutomaticErrorRecovery,
    /// LoadModelLibrary (v5–v9).
    LoadModelLibrary(LoadModelLibraryRequest),
    /// GetRobotModel (v8+, empty).
    GetRobotModel,
}

/// A robot-to-client TCP response, any version.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Response {
    /// Connect.
    Connect(ConnectResponse),
    /// Move (sent twice per motion: MotionStarted, then the outcome).
    Move(MoveStatus),
    /// StopMove.
    StopMove(StopMoveStatus),
    /// GetCartesianLimit (v5).
    GetCartesianLimit(GetCartesianLimitResponse),
    /// SetCollisionBehavior.
    SetCollisionBehavior(SetterStatus),
    /// SetJointImpedance.
    SetJointImpedance(SetterStatus),
    /// SetCartesianImpedance.
    SetCartesianImpedance(SetterStatus),
    /// SetGuidingMode.
    SetGuidingMode(SetterStatus),
    /// SetEEToK.
    SetEeToK(SetterStatus),
    /// SetNEToEE.
    SetNeToEe(SetterStatus),
    /// SetLoad.
    SetLoad(SetterStatus),
    /// SetFilters (v5).
    SetFilters(SetterStatus),
    /// AutomaticErrorRecovery.
    AutomaticErrorRecovery(AutomaticErrorRecoveryStatus),
    /// LoadModelLibrary (v5–v9).
    LoadModelLibrary(LoadModelLibraryResponse),
    /// GetRobotModel (v8+).
    GetRobotModel(GetRobotModelResponse),
}

fn check_size(what: &'static str, payload: &[u8], expected: usize) -> Result<(), FciError> {
    if payload.len() != expected {
        return Err(FciError::WrongSize {
            what,
            expected,
            actual: payload.len(),
        });
    }
    Ok(())
}

fn split_message(message: &[u8]) -> Result<(Header, &[u8]), FciError> {
    let header = Header::decode(message)?;
    Header::check_len(header.size, message)?;
    Ok((header, message.get(Header::LEN..).unwrap_or(&[])))
}

fn check_version_field(ok: bool, field: &'static str, version: Version) -> Result<(), FciError> {
    if ok {
        Ok(())
    } else {
        Err(FciError::FieldNotInVersion {
            field,
            version: version.as_u16(),
        })
    }
}

const F64: Precision = Precision::F64;

impl Request {
    /// Which command this is.
    pub const fn kind(&self) -> CommandKind {
        match self {
            Self::Connect(_) => CommandKind::Connect,
            Self::Move(_) => CommandKind::Move,
            Self::StopMove => CommandKind::StopMove,
            Self::GetCartesianLimit(_) => CommandKind::GetCartesianLimit,
            Self::SetCollisionBehavior(_) => CommandKind::SetCollisionBehavior,
            Self::SetJointImpedance(_) => CommandKind::SetJointImpedance,
            Self::SetCartesianImpedance(_) => CommandKind::SetCartesianImpedance,
            Self::SetGuidingMode(_) => CommandKind::SetGuidingMode,
            Self::SetEeToK(_) => CommandKind::SetEeToK,
            Self::SetNeToEe(_) => CommandKind::SetNeToEe,
            Self::SetLoad(_) => CommandKind::SetLoad,
            Self::SetFilters(_) => CommandKind::SetFilters,
            Self::AutomaticErrorRecovery => CommandKind::AutomaticErrorRecovery,
            Self::LoadModelLibrary(_) => CommandKind::LoadModelLibrary,
            Self::GetRobotModel => CommandKind::GetRobotModel,
        }
    }

    /// Total encoded length in `version`, header included.
    pub const fn encoded_len(&self, version: Version) -> usize {
        Header::LEN + self.kind().request_payload_len(version)
    }

    /// Encodes header and payload into `buf`; returns the message length.
    pub fn encode(
        &self,
        version: Version,
        command_id: u32,
        buf: &mut [u8],
    ) -> Result<usize, FciError> {
        let kind = self.kind();
        let id = kind.id_in(version)?;
        let len = self.encoded_len(version);
        ensure_room(buf, len)?;
        let header = Header::for_payload(id, command_id, len - Header::LEN)?;
        header.encode(buf)?;
        let mut w = Writer::new(buf.get_mut(Header::LEN..len).unwrap_or(&mut []));
        self.encode_payload(version, &mut w)?;
        Ok(len)
    }

    /// Encodes into a new `Vec` (convenience for tests and tools).
    pub fn to_vec(&self, version: Version, command_id: u32) -> Result<Vec<u8>, FciError> {
        let mut out = vec![0u8; self.encoded_len(version)];
        self.encode(version, command_id, &mut out)?;
        Ok(out)
    }

    fn encode_payload(&self, version: Version, w: &mut Writer<'_>) -> Result<(), FciError> {
        match self {
            Self::Connect(c) => {
                w.u16(c.version)?;
                w.u16(c.udp_port)?;
            }
            Self::Move(m) => {
                w.u32(m.controller_mode.code())?;
                let mg =
                    m.motion_generator_mode
                        .code(version)
                        .ok_or(FciError::FieldNotInVersion {
                            field: "Move.motion_generator_mode = None",
                            version: version.as_u16(),
                        })?;
                w.u32(mg)?;
                for d in [&m.maximum_path_deviation, &m.maximum_goal_pose_deviation] {
                    w.f64(d.translation, "Move deviation translation")?;
                    w.f64(d.rotation, "Move deviation rotation")?;
                    w.f64(d.elbow, "Move deviation elbow")?;
                }
                if version.has_async_move() {
                    w.bool(m.use_async_motion_generator)?;
                    w.floats(&m.maximum_velocity, F64, "Move.maximum_velocity")?;
                } else {
                    check_version_field(
                        !m.use_async_motion_generator,
                        "Move.use_async_motion_generator",
                        version,
                    )?;
                    check_version_field(
                        m.maximum_velocity.iter().all(|v| *v == 0.0),
                        "Move.maximum_velocity",
                        version,
                    )?;
                }
            }
            Self::StopMove | Self::AutomaticErrorRecovery | Self::GetRobotModel => {}
            Self::GetCartesianLimit(g) => w.i32(g.id)?,
            Self::SetCollisionBehavior(c) => {
                const F: &str = "SetCollisionBehavior thresholds";
                w.floats(&c.lower_torque_thresholds_acceleration, F64, F)?;
                w.floats(&c.upper_torque_thresholds_acceleration, F64, F)?;
                w.floats(&c.lower_torque_thresholds_nominal, F64, F)?;
                w.floats(&c.upper_torque_thresholds_nominal, F64, F)?;
                w.floats(&c.lower_force_thresholds_acceleration, F64, F)?;
                w.floats(&c.upper_force_thresholds_acceleration, F64, F)?;
                w.floats(&c.lower_force_thresholds_nominal, F64, F)?;
                w.floats(&c.upper_force_thresholds_nominal, F64, F)?;
            }
            Self::SetJointImpedance(k) => w.floats(k, F64, "SetJointImpedance.K_theta")?,
            Self::SetCartesianImpedance(k) => w.floats(k, F64, "SetCartesianImpedance.K_x")?,
            Self::SetGuidingMode(g) => {
                w.bools(&g.guiding_mode)?;
                w.bool(g.nullspace)?;
            }
            Self::SetEeToK(t) => w.floats(t, F64, "SetEEToK.EE_T_K")?,
            Self::SetNeToEe(t) => w.floats(t, F64, "SetNEToEE.NE_T_EE")?,
            Self::SetLoad(l) => {
                w.f64(l.m_load, "SetLoad.m_load")?;
                w.floats(&l.f_x_cload, F64, "SetLoad.F_x_Cload")?;
                w.floats(&l.i_load, F64, "SetLoad.I_load")?;
            }
            Self::SetFilters(f) => {
                const F: &str = "SetFilters frequency";
                w.f64(f.joint_position_filter_frequency, F)?;
                w.f64(f.joint_velocity_filter_frequency, F)?;
                w.f64(f.cartesian_position_filter_frequency, F)?;
                w.f64(f.cartesian_velocity_filter_frequency, F)?;
                w.f64(f.controller_filter_frequency, F)?;
            }
            Self::LoadModelLibrary(l) => {
                w.u8(match l.architecture {
                    Architecture::X64 => 0,
                    Architecture::X86 => 1,
                    Architecture::Arm => 2,
                    Architecture::Arm64 => 3,
                })?;
                w.u8(match l.system {
                    System::Linux => 0,
                    System::Windows => 1,
                })?;
            }
        }
        Ok(())
    }

    /// Decodes a whole request message (header + payload) of `version`.
    pub fn decode(version: Version, message: &[u8]) -> Result<(Header, Self), FciError> {
        let (header, payload) = split_message(message)?;
        let kind = CommandKind::from_id(version, header.command)?;
        Ok((header, Self::decode_payload(version, kind, payload)?))
    }

    /// Decodes the payload of a `kind` request of `version`.
    pub fn decode_payload(
        version: Version,
        kind: CommandKind,
        payload: &[u8],
    ) -> Result<Self, FciError> {
        kind.id_in(version)?;
        check_size(
            "request payload",
            payload,
            kind.request_payload_len(version),
        )?;
        let mut r = Reader::new(payload, "request payload");
        Ok(match kind {
            CommandKind::Connect => Self::Connect(ConnectRequest {
                version: r.u16()?,
                udp_port: r.u16()?,
            }),
            CommandKind::Move => {
                let controller_mode = MoveControllerMode::from_code(r.u32()?)?;
                let motion_generator_mode = MoveMotionGeneratorMode::from_code(version, r.u32()?)?;
                let mut dev = [Deviation::default(); 2];
                for d in &mut dev {
                    d.translation = r.f64("Move deviation translation")?;
                    d.rotation = r.f64("Move deviation rotation")?;
                    d.elbow = r.f64("Move deviation elbow")?;
                }
                let (use_async_motion_generator, maximum_velocity) = if version.has_async_move() {
                    (
                        r.bool("Move.use_async_motion_generator")?,
                        r.floats(F64, "Move.maximum_velocity")?,
                    )
                } else {
                    (false, [0.0; 7])
                };
                let [maximum_path_deviation, maximum_goal_pose_deviation] = dev;
                Self::Move(MoveRequest {
                    controller_mode,
                    motion_generator_mode,
                    maximum_path_deviation,
                    maximum_goal_pose_deviation,
                    use_async_motion_generator,
                    maximum_velocity,
                })
            }
            CommandKind::StopMove => Self::StopMove,
            CommandKind::AutomaticErrorRecovery => Self::AutomaticErrorRecovery,
            CommandKind::GetRobotModel => Self::GetRobotModel,
            CommandKind::GetCartesianLimit => {
                Self::GetCartesianLimit(GetCartesianLimitRequest { id: r.i32()? })
            }
            CommandKind::SetCollisionBehavior => {
                const F: &str = "SetCollisionBehavior thresholds";
                Self::SetCollisionBehavior(SetCollisionBehaviorRequest {
                    lower_torque_thresholds_acceleration: r.floats(F64, F)?,
                    upper_torque_thresholds_acceleration: r.floats(F64, F)?,
                    lower_torque_thresholds_nominal: r.floats(F64, F)?,
                    upper_torque_thresholds_nominal: r.floats(F64, F)?,
                    lower_force_thresholds_acceleration: r.floats(F64, F)?,
                    upper_force_thresholds_acceleration: r.floats(F64, F)?,
                    lower_force_thresholds_nominal: r.floats(F64, F)?,
                    upper_force_thresholds_nominal: r.floats(F64, F)?,
                })
            }
            CommandKind::SetJointImpedance => {
                Self::SetJointImpedance(r.floats(F64, "SetJointImpedance.K_theta")?)
            }
            CommandKind::SetCartesianImpedance => {
                Self::SetCartesianImpedance(r.floats(F64, "SetCartesianImpedance.K_x")?)
            }
            CommandKind::SetGuidingMode => Self::SetGuidingMode(SetGuidingModeRequest {
                guiding_mode: r.bools("SetGuidingMode.guiding_mode")?,
                nullspace: r.bool("SetGuidingMode.nullspace")?,
            }),
            CommandKind::SetEeToK => Self::SetEeToK(r.floats(F64, "SetEEToK.EE_T_K")?),
            CommandKind::SetNeToEe => Self::SetNeToEe(r.floats(F64, "SetNEToEE.NE_T_EE")?),
            CommandKind::SetLoad => Self::SetLoad(SetLoadRequest {
                m_load: r.f64("SetLoad.m_load")?,
                f_x_cload: r.floats(F64, "SetLoad.F_x_Cload")?,
                i_load: r.floats(F64, "SetLoad.I_load")?,
            }),
            CommandKind::SetFilters => {
                const F: &str = "SetFilters frequency";
                Self::SetFilters(SetFiltersRequest {
                    joint_position_filter_frequency: r.f64(F)?,
                    joint_velocity_filter_frequency: r.f64(F)?,
                    cartesian_position_filter_frequency: r.f64(F)?,
                    cartesian_velocity_filter_frequency: r.f64(F)?,
                    controller_filter_frequency: r.f64(F)?,
                })
            }
            CommandKind::LoadModelLibrary => {
                let architecture = match r.u8()? {
                    0 => Architecture::X64,
                    1 => Architecture::X86,
                    2 => Architecture::Arm,
                    3 => Architecture::Arm64,
                    value => {
                        return Err(FciError::InvalidEnum {
                            field: "LoadModelLibrary.architecture",
                            value: u32::from(value),
                        });
                    }
                };
                let system = match r.u8()? {
                    0 => System::Linux,
                    1 => System::Windows,
                    value => {
                        return Err(FciError::InvalidEnum {
                            field: "LoadModelLibrary.system",
                            value: u32::from(value),
                        });
                    }
                };
                Self::LoadModelLibrary(LoadModelLibraryRequest {
                    architecture,
                    system,
                })
            }
        })
    }
}

impl Response {
    /// Which command this answers.
    pub const fn kind(&self) -> CommandKind {
        match self {
            Self::Connect(_) => CommandKind::Connect,
            Self::Move(_) => CommandKind::Move,
            Self::StopMove(_) => CommandKind::StopMove,
            Self::GetCartesianLimit(_) => CommandKind::GetCartesianLimit,
            Self::SetCollisionBehavior(_) => CommandKind::SetCollisionBehavior,
            Self::SetJointImpedance(_) => CommandKind::SetJointImpedance,
            Self::SetCartesianImpedance(_) => CommandKind::SetCartesianImpedance,
            Self::SetGuidingMode(_) => CommandKind::SetGuidingMode,
            Self::SetEeToK(_) => CommandKind::SetEeToK,
            Self::SetNeToEe(_) => CommandKind::SetNeToEe,
            Self::SetLoad(_) => CommandKind::SetLoad,
            Self::SetFilters(_) => CommandKind::SetFilters,
            Self::AutomaticErrorRecovery(_) => CommandKind::AutomaticErrorRecovery,
            Self::LoadModelLibrary(_) => CommandKind::LoadModelLibrary,
            Self::GetRobotModel(_) => CommandKind::GetRobotModel,
        }
    }

    /// Total encoded length, header included.
    pub fn encoded_len(&self) -> usize {
        Header::LEN
            + self.kind().response_payload_len()
            + match self {
                Self::LoadModelLibrary(l) => l.library.len(),
                Self::GetRobotModel(g) => g.urdf.len(),
                _ => 0,
            }
    }

    /// Encodes header and payload into `buf` for `version`, answering the request with
    /// `command_id`; returns the message length.
    pub fn encode(
        &self,
        version: Version,
        command_id: u32,
        buf: &mut [u8],
    ) -> Result<usize, FciError> {
        let kind = self.kind();
        let id = kind.id_in(version)?;
        let len = self.encoded_len();
        ensure_room(buf, len)?;
        let header = Header::for_payload(id, command_id, len - Header::LEN)?;
        header.encode(buf)?;
        let mut w = Writer::new(buf.get_mut(Header::LEN..len).unwrap_or(&mut []));
        match self {
            Self::Connect(c) => {
                w.u8(c.status.encode_code(version)?)?;
                w.u16(c.version)?;
            }
            Self::Move(s) => w.u8(s.encode_code(version)?)?,
            Self::StopMove(s) => w.u8(s.encode_code(version)?)?,
            Self::GetCartesianLimit(g) => {
                w.u8(g.status.encode_code(version)?)?;
                w.floats(
                    &g.object_world_size,
                    F64,
                    "GetCartesianLimit.object_world_size",
                )?;
                w.floats(&g.object_frame, F64, "GetCartesianLimit.object_frame")?;
                w.bool(g.object_activation)?;
            }
            Self::SetCollisionBehavior(s)
            | Self::SetJointImpedance(s)
            | Self::SetCartesianImpedance(s)
            | Self::SetGuidingMode(s)
            | Self::SetEeToK(s)
            | Self::SetNeToEe(s)
            | Self::SetLoad(s)
            | Self::SetFilters(s) => w.u8(s.encode_code(version)?)?,
            Self::AutomaticErrorRecovery(s) => w.u8(s.encode_code(version)?)?,
            Self::LoadModelLibrary(l) => {
                w.u8(l.status.encode_code(version)?)?;
                w.bytes(&l.library)?;
            }
            Self::GetRobotModel(g) => {
                w.u8(g.status.encode_code(version)?)?;
                w.bytes(g.urdf.as_bytes())?;
            }
        }
        Ok(len)
    }

    /// Encodes into a new `Vec` (convenience for tests and tools).
    pub fn to_vec(&self, version: Version, command_id: u32) -> Result<Vec<u8>, FciError> {
        let mut out = vec![0u8; self.encoded_len()];
        self.encode(version, command_id, &mut out)?;
        Ok(out)
    }

    /// Decodes a whole response message of `version`, with variable data up to
    /// [`DEFAULT_MAX_MESSAGE`] bytes.
    pub fn decode(version: Version, message: &[u8]) -> Result<(Header, Self), FciError> {
        Self::decode_with_limit(version, message, DEFAULT_MAX_MESSAGE)
    }

    /// Decodes a whole response message; variable data (library bytes, URDF) longer than
    /// `max_variable` bytes is [`FciError::MessageTooLarge`].
    pub fn decode_with_limit(
        version: Version,
        message: &[u8],
        max_variable: usize,
    ) -> Result<(Header, Self), FciError> {
        let (header, payload) = split_message(message)?;
        let kind = CommandKind::from_id(version, header.command)?;
        Ok((
            header,
            Self::decode_payload(version, kind, payload, max_variable)?,
        ))
    }

    /// Decodes the payload of a `kind` response of `version`.
    pub fn decode_payload(
        version: Version,
        kind: CommandKind,
        payload: &[u8],
        max_variable: usize,
    ) -> Result<Self, FciError> {
        kind.id_in(version)?;
        let fixed = kind.response_payload_len();
        if kind.has_variable_response() {
            if payload.len() < fixed {
                return Err(FciError::Truncated {
                    what: "response payload",
                    needed: fixed,
                    actual: payload.len(),
                });
            }
            let data_len = payload.len() - fixed;
            if data_len > max_variable {
                return Err(FciError::MessageTooLarge {
                    size: data_len,
                    max: max_variable,
                });
            }
        } else {
            check_size("response payload", payload, fixed)?;
        }
        let mut r = Reader::new(payload, "response payload");
        Ok(match kind {
            CommandKind::Connect => Self::Connect(ConnectResponse {
                status: ConnectStatus::from_code(version, r.u8()?)?,
                version: r.u16()?,
            }),
            CommandKind::Move => Self::Move(MoveStatus::from_code(version, r.u8()?)?),
            CommandKind::StopMove => Self::StopMove(StopMoveStatus::from_code(version, r.u8()?)?),
            CommandKind::GetCartesianLimit => Self::GetCartesianLimit(GetCartesianLimitResponse {
                status: SetterStatus::from_code(version, r.u8()?)?,
                object_world_size: r.floats(F64, "GetCartesianLimit.object_world_size")?,
                object_frame: r.floats(F64, "GetCartesianLimit.object_frame")?,
                object_activation: r.bool("GetCartesianLimit.object_activation")?,
            }),
            CommandKind::SetCollisionBehavior => {
                Self::SetCollisionBehavior(SetterStatus::from_code(version, r.u8()?)?)
            }
            CommandKind::SetJointImpedance => {
                Self::SetJointImpedance(SetterStatus::from_code(version, r.u8()?)?)
            }
            CommandKind::SetCartesianImpedance => {
                Self::SetCartesianImpedance(SetterStatus::from_code(version, r.u8()?)?)
            }
            CommandKind::SetGuidingMode => {
                Self::SetGuidingMode(SetterStatus::from_code(version, r.u8()?)?)
            }
            CommandKind::SetEeToK => Self::SetEeToK(SetterStatus::from_code(version, r.u8()?)?),
            CommandKind::SetNeToEe => Self::SetNeToEe(SetterStatus::from_code(version, r.u8()?)?),
            CommandKind::SetLoad => Self::SetLoad(SetterStatus::from_code(version, r.u8()?)?),
            CommandKind::SetFilters => Self::SetFilters(SetterStatus::from_code(version, r.u8()?)?),
            CommandKind::AutomaticErrorRecovery => Self::AutomaticErrorRecovery(
                AutomaticErrorRecoveryStatus::from_code(version, r.u8()?)?,
            ),
            CommandKind::LoadModelLibrary => Self::LoadModelLibrary(LoadModelLibraryResponse {
                status: LoadModelLibraryStatus::from_code(version, r.u8()?)?,
                library: r.remaining().to_vec(),
            }),
            CommandKind::GetRobotModel => {
                let status = GetRobotModelStatus::from_code(version, r.u8()?)?;
                let urdf = core::str::from_utf8(r.remaining())
                    .map_err(|_| FciError::InvalidUtf8)?
                    .to_owned();
                Self::GetRobotModel(GetRobotModelResponse { status, urdf })
            }
        })
    }
}
