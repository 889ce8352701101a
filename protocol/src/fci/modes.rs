//! Mode enums (spec §2.9) and the named error/reflex bitset of the RobotState (spec §2.6).
//!
//! The Move request's motion generator enum has no `Idle`, so its values are the state
//! enum's values minus one: see [`MoveMotionGeneratorMode::state_mode`].

use super::Version;
use super::errors::FciError;

/// Controller requested by a Move command (u32 on the wire, `Move::ControllerMode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum MoveControllerMode {
    /// 0: the robot's joint impedance controller.
    JointImpedance,
    /// 1: the robot's Cartesian impedance controller.
    CartesianImpedance,
    /// 2: torques come from the client (`tau_J_d` of every RobotCommand).
    ExternalController,
}

impl MoveControllerMode {
    /// Wire value.
    pub const fn code(self) -> u32 {
        match self {
            Self::JointImpedance => 0,
            Self::CartesianImpedance => 1,
            Self::ExternalController => 2,
        }
    }

    /// Parses a wire value.
    pub fn from_code(code: u32) -> Result<Self, FciError> {
        match code {
            0 => Ok(Self::JointImpedance),
            1 => Ok(Self::CartesianImpedance),
            2 => Ok(Self::ExternalController),
            value => Err(FciError::InvalidEnum {
                field: "Move.controller_mode",
                value,
            }),
        }
    }

    /// The RobotState controller mode that shows this controller running.
    pub const fn state_mode(self) -> ControllerMode {
        match self {
            Self::JointImpedance => ControllerMode::JointImpedance,
            Self::CartesianImpedance => ControllerMode::CartesianImpedance,
            Self::ExternalController => ControllerMode::ExternalController,
        }
    }
}

/// Motion generator requested by a Move command (u32 on the wire, `Move::MotionGeneratorMode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum MoveMotionGeneratorMode {
    /// 0: joint positions `q_c`.
    JointPosition,
    /// 1: joint velocities `dq_c` (v5 torque-only control uses this with `dq_c = 0`).
    JointVelocity,
    /// 2: Cartesian pose `O_T_EE_c`.
    CartesianPosition,
    /// 3: Cartesian velocity `O_dP_EE_c`.
    CartesianVelocity,
    /// 4 (v7+): no motion generator, torque-only control.
    None,
}

impl MoveMotionGeneratorMode {
    /// Wire value in `version`; `None` if the mode does not exist there.
    pub const fn code(self, version: Version) -> Option<u32> {
        match self {
            Self::JointPosition => Some(0),
            Self::JointVelocity => Some(1),
            Self::CartesianPosition => Some(2),
            Self::CartesianVelocity => Some(3),
            Self::None if version.has_motion_generator_none() => Some(4),
            Self::None => None,
        }
    }

    /// Parses a wire value of `version`.
    pub fn from_code(version: Version, code: u32) -> Result<Self, FciError> {
        match code {
            0 => Ok(Self::JointPosition),
            1 => Ok(Self::JointVelocity),
            2 => Ok(Self::CartesianPosition),
            3 => Ok(Self::CartesianVelocity),
            4 if version.has_motion_generator_none() => Ok(Self::None),
            value => Err(FciError::InvalidEnum {
                field: "Move.motion_generator_mode",
                value,
            }),
        }
    }

    /// The RobotState motion generator mode that shows this generator running
    /// (the state enum has `Idle = 0` in front, so its value is one higher).
    pub const fn state_mode(self) -> MotionGeneratorMode {
        match self {
            Self::JointPosition => MotionGeneratorMode::JointPosition,
            Self::JointVelocity => MotionGeneratorMode::JointVelocity,
            Self::CartesianPosition => MotionGeneratorMode::CartesianPosition,
            Self::CartesianVelocity => MotionGeneratorMode::CartesianVelocity,
            Self::None => MotionGeneratorMode::None,
        }
    }
}

/// Motion generator mode reported in the RobotState (u8).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
pub enum MotionGeneratorMode {
    /// 0: no motion running.
    #[default]
    Idle,
    /// 1: joint position generator.
    JointPosition,
    /// 2: joint velocity generator.
    JointVelocity,
    /// 3: Cartesian position generator.
    CartesianPosition,
    /// 4: Cartesian velocity generator.
    CartesianVelocity,
    /// 5 (v7+): torque-only motion without generator.
    None,
}

impl MotionGeneratorMode {
    /// Wire value in `version`; `None` if the mode does not exist there.
    pub const fn code(self, version: Version) -> Option<u8> {
        match self {
            Self::Idle => Some(0),
            Self::JointPosition => Some(1),
            Self::JointVelocity => Some(2),
            Self::CartesianPosition => Some(3),
            Self::CartesianVelocity => Some(4),
            Self::None if version.has_motion_generator_none() => Some(5),
            Self::None => None,
        }
    }

    /// Parses a wire value of `version`.
    pub fn from_code(version: Version, code: u8) -> Result<Self, FciError> {
        match code {
            0 => Ok(Self::Idle),
            1 => Ok(Self::JointPosition),
            2 => Ok(Self::JointVelocity),
            3 => Ok(Self::CartesianPosition),
            4 => Ok(Self::CartesianVelocity),
            5 if version.has_motion_generator_none() => Ok(Self::None),
            value => Err(FciError::InvalidEnum {
                field: "motion_generator_mode",
                value: u32::from(value),
            }),
        }
    }

    /// libfranka's "motion generator running": neither `Idle` nor `None`.
    pub const fn is_running(self) -> bool {
        !matches!(self, Self::Idle | Self::None)
    }
}

/// Controller mode reported in the RobotState (u8).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
pub enum ControllerMode {
    /// 0: joint impedance.
    #[default]
    JointImpedance,
    /// 1: Cartesian impedance.
    CartesianImpedance,
    /// 2: external (client torques); libfranka's only "controller running" value.
    ExternalController,
    /// 3: anything else.
    Other,
}

impl ControllerMode {
    /// Wire value.
    pub const fn code(self) -> u8 {
        match self {
            Self::JointImpedance => 0,
            Self::CartesianImpedance => 1,
            Self::ExternalController => 2,
            Self::Other => 3,
        }
    }

    /// Parses a wire value.
    pub fn from_code(code: u8) -> Result<Self, FciError> {
        match code {
            0 => Ok(Self::JointImpedance),
            1 => Ok(Self::CartesianImpedance),
            2 => Ok(Self::ExternalController),
            3 => Ok(Self::Other),
            value => Err(FciError::InvalidEnum {
                field: "controller_mode",
                value: u32::from(value),
            }),
        }
    }
}

/// Robot mode reported in the RobotState (u8).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
pub enum RobotMode {
    /// 0: other (e.g. brakes closed).
    #[default]
    Other,
    /// 1: idle, ready for a Move.
    Idle,
    /// 2: a Move is running.
    Move,
    /// 3: hand guiding.
    Guiding,
    /// 4: a reflex stopped the robot; see `reflex_reason`.
    Reflex,
    /// 5: the user stop is pressed.
    UserStopped,
    /// 6: automatic error recovery in progress.
    AutomaticErrorRecovery,
}

impl RobotMode {
    /// Wire value.
    pub const fn code(self) -> u8 {
        match self {
            Self::Other => 0,
            Self::Idle => 1,
            Self::Move => 2,
            Self::Guiding => 3,
            Self::Reflex => 4,
            Self::UserStopped => 5,
            Self::AutomaticErrorRecovery => 6,
        }
    }

    /// Parses a wire value.
    pub fn from_code(code: u8) -> Result<Self, FciError> {
        match code {
            0 => Ok(Self::Other),
            1 => Ok(Self::Idle),
            2 => Ok(Self::Move),
            3 => Ok(Self::Guiding),
            4 => Ok(Self::Reflex),
            5 => Ok(Self::UserStopped),
            6 => Ok(Self::AutomaticErrorRecovery),
            value => Err(FciError::InvalidEnum {
                field: "robot_mode",
                value: u32::from(value),
            }),
        }
    }
}

/// Number of error/reflex flags on the wire (41 in v5 to v10; v4 had 37).
pub const ERROR_COUNT: usize = 41;

/// Names of the error flags, in wire order (index = position in the 41-byte array).
///
/// The names are libfranka's `franka::Errors` member names; the order is the wire order of
/// `research_interface::robot::Error`, which differs from `franka::Errors`' declaration order.
pub const ERROR_NAMES: [&str; ERROR_COUNT] = [
    "joint_position_limits_violation",
    "cartesian_position_limits_violation",
    "self_collision_avoidance_violation",
    "joint_velocity_violation",
    "cartesian_velocity_violation",
    "force_control_safety_violation",
    "joint_reflex",
    "cartesian_reflex",
    "max_goal_pose_deviation_violation",
    "max_path_pose_deviation_violation",
    "cartesian_velocity_profile_safety_violation",
    "joint_position_motion_generator_start_pose_invalid",
    "joint_motion_generator_position_limits_violation",
    "joint_motion_generator_velocity_limits_violation",
    "joint_motion_generator_velocity_discontinuity",
    "joint_motion_generator_acceleration_discontinuity",
    "cartesian_position_motion_generator_start_pose_invalid",
    "cartesian_motion_generator_elbow_limit_violation",
    "cartesian_motion_generator_velocity_limits_violation",
    "cartesian_motion_generator_velocity_discontinuity",
    "cartesian_motion_generator_acceleration_discontinuity",
    "cartesian_motion_generator_elbow_sign_inconsistent",
    "cartesian_motion_generator_start_elbow_invalid",
    "force_controller_desired_force_tolerance_violation",
    "start_elbow_sign_inconsistent",
    "communication_constraints_violation",
    "power_limit_violation",
    "cartesian_motion_generator_joint_position_limits_violation",
    "cartesian_motion_generator_joint_velocity_limits_violation",
    "cartesian_motion_generator_joint_velocity_discontinuity",
    "cartesian_motion_generator_joint_acceleration_discontinuity",
    "cartesian_position_motion_generator_invalid_frame",
    "controller_torque_discontinuity",
    "joint_p2p_insufficient_torque_for_planning",
    "tau_j_range_violation",
    "instability_detected",
    "joint_move_in_wrong_direction",
    "cartesian_spline_motion_generator_violation",
    "joint_via_motion_generator_planning_joint_limit_violation",
    "base_acceleration_initialization_timeout",
    "base_acceleration_invalid_reading",
];

/// One named flag of the RobotState `errors` / `reflex_reason` arrays (value = wire index).
#[allow(missing_docs)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum ErrorFlag {
    JointPositionLimitsViolation = 0,
    CartesianPositionLimitsViolation = 1,
    SelfCollisionAvoidanceViolation = 2,
    JointVelocityViolation = 3,
    CartesianVelocityViolation = 4,
    ForceControlSafetyViolation = 5,
    JointReflex = 6,
    CartesianReflex = 7,
    MaxGoalPoseDeviationViolation = 8,
    MaxPathPoseDeviationViolation = 9,
    CartesianVelocityProfileSafetyViolation = 10,
    JointPositionMotionGeneratorStartPoseInvalid = 11,
    JointMotionGeneratorPositionLimitsViolation = 12,
    JointMotionGeneratorVelocityLimitsViolation = 13,
    JointMotionGeneratorVelocityDiscontinuity = 14,
    JointMotionGeneratorAccelerationDiscontinuity = 15,
    CartesianPositionMotionGeneratorStartPoseInvalid = 16,
    CartesianMotionGeneratorElbowLimitViolation = 17,
    CartesianMotionGeneratorVelocityLimitsViolation = 18,
    CartesianMotionGeneratorVelocityDiscontinuity = 19,
    CartesianMotionGeneratorAccelerationDiscontinuity = 20,
    CartesianMotionGeneratorElbowSignInconsistent = 21,
    CartesianMotionGeneratorStartElbowInvalid = 22,
    ForceControllerDesiredForceToleranceViolation = 23,
    StartElbowSignInconsistent = 24,
    CommunicationConstraintsViolation = 25,
    PowerLimitViolation = 26,
    CartesianMotionGeneratorJointPositionLimitsViolation = 27,
    CartesianMotionGeneratorJointVelocityLimitsViolation = 28,
    CartesianMotionGeneratorJointVelocityDiscontinuity = 29,
    CartesianMotionGeneratorJointAccelerationDiscontinuity = 30,
    CartesianPositionMotionGeneratorInvalidFrame = 31,
    ControllerTorqueDiscontinuity = 32,
    JointP2pInsufficientTorqueForPlanning = 33,
    TauJRangeViolation = 34,
    InstabilityDetected = 35,
    JointMoveInWrongDirection = 36,
    CartesianSplineMotionGeneratorViolation = 37,
    JointViaMotionGeneratorPlanningJointLimitViolation = 38,
    BaseAccelerationInitializationTimeout = 39,
    BaseAccelerationInvalidReading = 40,
}

impl ErrorFlag {
    /// Wire index in the 41-byte array.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// libfranka's name of the flag, e.g. `"communication_constraints_violation"`.
    pub fn name(self) -> &'static str {
        ERROR_NAMES.get(self.index()).copied().unwrap_or("unknown")
    }
}

/// The 41 error (or reflex-reason) flags of a RobotState as a bitset; bit i = wire index i.
///
/// Serialises as the list of names of the set flags, e.g.
/// `["communication_constraints_violation"]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Errors(u64);

impl Errors {
    /// Mask of the valid bits.
    pub const MASK: u64 = (1u64 << ERROR_COUNT) - 1;

    /// No flag set.
    pub const fn empty() -> Self {
        Self(0)
    }

    /// From raw bits (bits above 40 are dropped).
    pub const fn from_bits(bits: u64) -> Self {
        Self(bits & Self::MASK)
    }

    /// Raw bits.
    pub const fn bits(self) -> u64 {
        self.0
    }

    /// Number of flags the wire carries in `version` (41 for every supported version).
    pub const fn count(_version: Version) -> usize {
        ERROR_COUNT
    }

    /// True if no flag is set.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// True if `flag` is set.
    pub const fn contains(self, flag: ErrorFlag) -> bool {
        self.0 & (1u64 << flag as u8) != 0
    }

    /// True if wire index `index` is set (false for indices ≥ 41).
    pub const fn get(self, index: usize) -> bool {
        index < ERROR_COUNT && self.0 & (1u64 << index) != 0
    }

    /// Sets or clears `flag`.
    pub fn set(&mut self, flag: ErrorFlag, on: bool) {
        let bit = 1u64 << flag as u8;
        if on {
            self.0 |= bit;
        } else {
            self.0 &= !bit;
        }
    }

    /// Returns a copy with `flag` set.
    pub const fn with(self, flag: ErrorFlag) -> Self {
        Self(self.0 | (1u64 << flag as u8))
    }

    /// Names of the set flags, in wire order.
    pub fn names(self) -> impl Iterator<Item = &'static str> {
        ERROR_NAMES
            .iter()
            .enumerate()
            .filter(move |(i, _)| self.get(*i))
            .map(|(_, n)| *n)
    }

    /// Looks a flag name up; returns its wire index.
    pub fn index_of(name: &str) -> Option<usize> {
        ERROR_NAMES.iter().position(|n| *n == name)
    }

    /// From the 41 wire bools.
    pub fn from_array(flags: &[bool; ERROR_COUNT]) -> Self {
        let mut bits = 0u64;
        for (i, &f) in flags.iter().enumerate() {
            bits |= u64::from(f) << i;
        }
        Self(bits)
    }

    /// To the 41 wire bools.
    pub fn to_array(self) -> [bool; ERROR_COUNT] {
        let mut out = [false; ERROR_COUNT];
        for (i, f) in out.iter_mut().enumerate() {
            *f = self.get(i);
        }
        out
    }
}

impl core::fmt::Display for Errors {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("[")?;
        for (i, name) in self.names().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "\"{name}\"")?;
        }
        f.write_str("]")
    }
}

impl serde::Serialize for Errors {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.names())
    }
}

impl<'de> serde::Deserialize<'de> for Errors {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Errors;
            fn expecting(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str("a list of FCI error flag names")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<Errors, A::Error> {
                let mut bits = 0u64;
                while let Some(name) = seq.next_element::<std::borrow::Cow<'de, str>>()? {
                    let i = Errors::index_of(&name).ok_or_else(|| {
                        serde::de::Error::custom(format_args!("unknown FCI error flag {name:?}"))
                    })?;
                    bits |= 1u64 << i;
                }
                Ok(Errors(bits))
            }
        }
        d.deserialize_seq(V)
    }
}
