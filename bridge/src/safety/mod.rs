//! What both safety supervisors share: the inputs with a staleness budget, the signals checked
//! for NaN/Inf and the reasons of a safe stop. The supervisors are pure, allocation-free and
//! run every cycle before a command leaves:
//! - [`sawyer::SawyerSupervisor`] for the velocity-commanded Sawyer (paper B's transport);
//! - [`franka::FrankaSupervisor`] for the torque-controlled Panda (paper A's handover).

pub mod franka;
pub mod sawyer;

use serde::{Deserialize, Serialize};

/// Number of joints of the supervised arm.
pub const JOINTS: usize = 7;

/// The inputs that have a staleness budget.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Input {
    /// The wrist force/torque sensor.
    ForceTorque,
    /// The robot's joint state.
    RobotState,
    /// The operator's hand orientation (MTw).
    HandOrientation,
}

/// The signals checked for NaN/Inf.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Signal {
    /// Measured joint positions.
    JointPosition,
    /// Measured joint velocities.
    JointVelocity,
    /// The force/torque reading.
    Wrench,
    /// The controller's velocity command.
    Command,
    /// The controller's torque command (Franka).
    Torque,
}

/// Why a safe stop was triggered.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum StopReason {
    /// The operator asked to stop (Ctrl-C, SIGTERM).
    OperatorStop,
    /// The planned end of the run (`--seconds`); not a fault.
    EndOfRun,
    /// The robot reports its e-stop (button or software).
    RobotEstop,
    /// The robot reports an error.
    RobotError,
    /// The robot's motors are not enabled.
    RobotDisabled,
    /// An input is older than its budget (or never arrived: `age_ns == u64::MAX`).
    StaleInput {
        /// Which input.
        input: Input,
        /// Its age (ns).
        age_ns: u64,
        /// Its budget (ns).
        budget_ns: u64,
    },
    /// The force/torque sensor reports an error in its status word (saturation, broken gauge,
    /// ...; the threshold-latch warning alone does not stop).
    SensorFault {
        /// The RDT status word.
        status: u32,
    },
    /// A NaN or infinity.
    NonFinite {
        /// Where.
        signal: Signal,
        /// Index in that signal.
        index: usize,
    },
    /// A joint closer to its position limit than the margin.
    JointPosition {
        /// Joint index (0 = right_j0).
        joint: usize,
        /// Its position (rad).
        value: f64,
    },
    /// A measured joint velocity beyond the allowed limit.
    JointVelocity {
        /// Joint index.
        joint: usize,
        /// Its velocity (rad/s).
        value: f64,
    },
    /// A commanded joint velocity beyond the allowed limit.
    CommandVelocity {
        /// Joint index.
        joint: usize,
        /// The command (rad/s).
        value: f64,
    },
    /// The Franka left the torque-control motion (reflex, user stop, error recovery): the
    /// robot has stopped by itself; `code` is its `robot_mode` wire value.
    RobotReflex {
        /// `robot_mode` code (4 = reflex, 5 = user stopped).
        code: u8,
    },
    /// A commanded joint torque beyond the allowed limit.
    CommandTorque {
        /// Joint index.
        joint: usize,
        /// The command (N·m).
        value: f64,
    },
}

impl StopReason {
    /// Machine-readable reason, as recorded in `SafetyEvent.reason`.
    pub fn code(&self) -> &'static str {
        match self {
            Self::OperatorStop => "operator_stop",
            Self::EndOfRun => "end_of_run",
            Self::RobotEstop => "robot_estop",
            Self::RobotError => "robot_error",
            Self::RobotDisabled => "robot_disabled",
            Self::StaleInput { .. } => "stale_input",
            Self::SensorFault { .. } => "sensor_fault",
            Self::NonFinite { .. } => "non_finite",
            Self::JointPosition { .. } => "joint_limit",
            Self::JointVelocity { .. } => "joint_velocity_limit",
            Self::CommandVelocity { .. } => "command_velocity_limit",
            Self::RobotReflex { .. } => "reflex",
            Self::CommandTorque { .. } => "command_torque_limit",
        }
    }

    /// Whether this stop is a fault (everything but the planned end of the run and the operator).
    pub fn is_fault(&self) -> bool {
        !matches!(self, Self::EndOfRun | Self::OperatorStop)
    }
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::OperatorStop => write!(f, "operator stop (signal)"),
            Self::EndOfRun => write!(f, "end of the run"),
            Self::RobotEstop => write!(f, "robot e-stop asserted"),
            Self::RobotError => write!(f, "robot reports an error"),
            Self::RobotDisabled => write!(f, "robot motors disabled"),
            Self::StaleInput {
                input,
                age_ns,
                budget_ns,
            } => {
                if *age_ns == u64::MAX {
                    write!(f, "{input:?} never arrived")
                } else {
                    write!(
                        f,
                        "{input:?} is {:.1} ms old (budget {:.1} ms)",
                        *age_ns as f64 / 1e6,
                        *budget_ns as f64 / 1e6
                    )
                }
            }
            Self::SensorFault { status } => {
                write!(f, "F/T sensor status 0x{status:08x} reports an error")
            }
            Self::NonFinite { signal, index } => write!(f, "{signal:?}[{index}] is not finite"),
            Self::JointPosition { joint, value } => {
                write!(
                    f,
                    "joint {joint} at {value:.4} rad is within the limit margin"
                )
            }
            Self::JointVelocity { joint, value } => {
                write!(
                    f,
                    "joint {joint} moves at {value:.4} rad/s, beyond the limit"
                )
            }
            Self::CommandVelocity { joint, value } => {
                write!(
                    f,
                    "command of joint {joint} is {value:.4} rad/s, beyond the limit"
                )
            }
            Self::RobotReflex { code } => {
                write!(
                    f,
                    "the robot left the motion (robot_mode {code}: reflex or user stop)"
                )
            }
            Self::CommandTorque { joint, value } => {
                write!(
                    f,
                    "torque of joint {joint} is {value:.3} N·m, beyond the limit"
                )
            }
        }
    }
}

/// The first non-finite value of `v`, as a stop reason.
fn non_finite(signal: Signal, v: &[f64]) -> Option<StopReason> {
    v.iter()
        .position(|x| !x.is_finite())
        .map(|index| StopReason::NonFinite { signal, index })
}
