//! The safety supervisor of a velocity-commanded robot (Sawyer): pure, allocation-free, run
//! every cycle before a command leaves.
//!
//! Checks, in order: operator stop, robot e-stop / error / disabled, each input's age against
//! its budget, NaN/Inf in any input or output, joint positions within the limits minus a margin,
//! measured and commanded joint velocities within a fraction of the limits.
//!
//! Safe stop (Sawyer): the commanded velocity ramps linearly from the last command sent to zero
//! within `ramp_down_s` (≤ 0.2 s), then commanding stops, so the robot's command timeout makes it
//! hold position. The supervisor latches: only a new `bridge run` (an operator action) restarts.
//!
//! [`FrankaSupervisor`] does the same for the torque-controlled Panda (paper A's handover): the
//! robot's own state stream clocks it; its safe stop is joint damping `τ = −K_d q̇` (held to
//! the torque-rate limit) until the joints rest or a timeout, then the motion is finished so the
//! robot idles. A stale hand orientation first only HOLDS the handover (see the run path).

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

/// Limits of the supervisor, in SI units and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SafetyLimits {
    /// Budget of the F/T sample's age (ns).
    pub netft_max_age_ns: u64,
    /// Budget of the joint state's age (ns).
    pub robot_max_age_ns: u64,
    /// Lowest allowed joint positions (limits plus margin), rad.
    pub position_min: [f64; JOINTS],
    /// Highest allowed joint positions (limits minus margin), rad.
    pub position_max: [f64; JOINTS],
    /// Largest allowed |velocity| measured or commanded, rad/s.
    pub velocity_max: [f64; JOINTS],
    /// Ramp-down time of a safe stop (ns).
    pub ramp_down_ns: u64,
}

impl SafetyLimits {
    /// From the `[safety]` configuration and the loop period.
    pub fn from_config(c: &crate::config::SafetyConfig, period_ns: u64) -> Self {
        let m = c.position_margin_rad;
        Self {
            netft_max_age_ns: (c.netft_max_age_ms * 1e6) as u64,
            robot_max_age_ns: (c.robot_state_max_age_cycles * period_ns as f64) as u64,
            position_min: core::array::from_fn(|j| c.position_lower_rad[j] + m),
            position_max: core::array::from_fn(|j| c.position_upper_rad[j] - m),
            velocity_max: core::array::from_fn(|j| {
                c.velocity_limit_rad_s[j] * c.velocity_limit_scale
            }),
            ramp_down_ns: (c.ramp_down_s * 1e9) as u64,
        }
    }
}

/// The robot's flags relevant to safety.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RobotFlags {
    /// Motors enabled.
    pub enabled: bool,
    /// An e-stop is asserted.
    pub stopped: bool,
    /// An error is present.
    pub error: bool,
}

/// What the supervisor looks at before the controller runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inputs {
    /// Now (monotonic ns).
    pub now_ns: u64,
    /// Age of the F/T sample (`None`: never arrived).
    pub netft_age_ns: Option<u64>,
    /// Age of the joint state (`None`: never arrived).
    pub robot_age_ns: Option<u64>,
    /// Joint positions (rad).
    pub q: [f64; JOINTS],
    /// Joint velocities (rad/s).
    pub dq: [f64; JOINTS],
    /// Force/torque (N, N·m).
    pub wrench: [f64; 6],
    /// The F/T status word when it reports an error (`None`: healthy or warning only).
    pub netft_error: Option<u32>,
    /// Robot flags.
    pub robot: RobotFlags,
    /// The operator asked to stop.
    pub operator_stop: bool,
    /// The run's planned end was reached.
    pub end_of_run: bool,
}

/// The supervisor's state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Mode {
    /// Controller commands pass through.
    Running,
    /// Ramping the velocity command from `from` to zero since `since_ns`.
    Ramping {
        /// The command at the moment of the stop.
        from: [f64; JOINTS],
        /// When the stop was triggered.
        since_ns: u64,
        /// Why.
        reason: StopReason,
    },
    /// Not commanding any more: the robot holds. Latched.
    Stopped {
        /// Why.
        reason: StopReason,
    },
}

/// What to send this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// Velocity command to send, or `None` to send nothing (the robot holds after its timeout).
    pub command: Option<[f64; JOINTS]>,
    /// A stop triggered in this very cycle.
    pub triggered: Option<StopReason>,
}

/// The supervisor: a small state machine, no allocation, no I/O.
#[derive(Debug, Clone)]
pub struct Supervisor {
    limits: SafetyLimits,
    mode: Mode,
    last_sent: [f64; JOINTS],
}

impl Supervisor {
    /// A supervisor in [`Mode::Running`].
    pub fn new(limits: SafetyLimits) -> Self {
        Self {
            limits,
            mode: Mode::Running,
            last_sent: [0.0; JOINTS],
        }
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// True while controller commands pass through.
    pub fn is_running(&self) -> bool {
        matches!(self.mode, Mode::Running)
    }

    /// True once the ramp is over and nothing is commanded any more.
    pub fn is_stopped(&self) -> bool {
        matches!(self.mode, Mode::Stopped { .. })
    }

    /// The limits.
    pub fn limits(&self) -> &SafetyLimits {
        &self.limits
    }

    /// Checks the inputs; the first violated condition, if any.
    pub fn check_inputs(&self, i: &Inputs) -> Option<StopReason> {
        if i.operator_stop {
            return Some(StopReason::OperatorStop);
        }
        if i.end_of_run {
            return Some(StopReason::EndOfRun);
        }
        if i.robot.stopped {
            return Some(StopReason::RobotEstop);
        }
        if i.robot.error {
            return Some(StopReason::RobotError);
        }
        if !i.robot.enabled {
            return Some(StopReason::RobotDisabled);
        }
        for (input, age, budget) in [
            (
                Input::ForceTorque,
                i.netft_age_ns,
                self.limits.netft_max_age_ns,
            ),
            (
                Input::RobotState,
                i.robot_age_ns,
                self.limits.robot_max_age_ns,
            ),
        ] {
            let age_ns = age.unwrap_or(u64::MAX);
            if age_ns > budget {
                return Some(StopReason::StaleInput {
                    input,
                    age_ns,
                    budget_ns: budget,
                });
            }
        }
        if let Some(status) = i.netft_error {
            return Some(StopReason::SensorFault { status });
        }
        if let Some(r) = non_finite(Signal::JointPosition, &i.q)
            .or_else(|| non_finite(Signal::JointVelocity, &i.dq))
            .or_else(|| non_finite(Signal::Wrench, &i.wrench))
        {
            return Some(r);
        }
        for j in 0..JOINTS {
            let q = i.q[j];
            if q < self.limits.position_min[j] || q > self.limits.position_max[j] {
                return Some(StopReason::JointPosition { joint: j, value: q });
            }
            if i.dq[j].abs() > self.limits.velocity_max[j] {
                return Some(StopReason::JointVelocity {
                    joint: j,
                    value: i.dq[j],
                });
            }
        }
        None
    }

    /// Checks a controller command.
    pub fn check_command(&self, command: &[f64; JOINTS]) -> Option<StopReason> {
        if let Some(r) = non_finite(Signal::Command, command) {
            return Some(r);
        }
        (0..JOINTS).find_map(|j| {
            (command[j].abs() > self.limits.velocity_max[j]).then_some(
                StopReason::CommandVelocity {
                    joint: j,
                    value: command[j],
                },
            )
        })
    }

    /// One cycle: `input_fault` from [`Self::check_inputs`], `command` from the controller (if it
    /// ran). Returns what to send; call before anything leaves.
    pub fn decide(
        &mut self,
        now_ns: u64,
        input_fault: Option<StopReason>,
        command: Option<&[f64; JOINTS]>,
    ) -> Decision {
        let mut triggered = None;
        if self.is_running() {
            let fault = input_fault.or_else(|| match command {
                Some(c) => self.check_command(c),
                None => Some(StopReason::NonFinite {
                    signal: Signal::Command,
                    index: 0,
                }),
            });
            match (fault, command) {
                (None, Some(c)) => {
                    self.last_sent = *c;
                    return Decision {
                        command: Some(*c),
                        triggered: None,
                    };
                }
                _ => {
                    let reason = reason_or_command(fault);
                    triggered = Some(reason);
                    self.mode = Mode::Ramping {
                        from: self.last_sent,
                        since_ns: now_ns,
                        reason,
                    };
                }
            }
        }
        let command = match self.mode {
            Mode::Running | Mode::Stopped { .. } => None,
            Mode::Ramping {
                from,
                since_ns,
                reason,
            } => {
                let elapsed = now_ns.saturating_sub(since_ns);
                if elapsed >= self.limits.ramp_down_ns {
                    self.mode = Mode::Stopped { reason };
                    // One exact zero, then silence: the robot holds after its command timeout.
                    let zero = [0.0; JOINTS];
                    if self.last_sent != zero {
                        self.last_sent = zero;
                        Some(zero)
                    } else {
                        None
                    }
                } else {
                    let s = 1.0 - elapsed as f64 / self.limits.ramp_down_ns as f64;
                    let c: [f64; JOINTS] = core::array::from_fn(|j| from[j] * s);
                    self.last_sent = c;
                    Some(c)
                }
            }
        };
        Decision { command, triggered }
    }
}

/// Limits of the Franka supervisor, in SI units and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrankaLimits {
    /// Largest accepted `message_id` step between consecutive robot states (1 = none lost).
    pub robot_max_gap: u64,
    /// Hand-orientation age beyond which the handover holds its reference (ns).
    pub imu_hold_ns: u64,
    /// Hand-orientation age beyond which the run safe-stops (ns).
    pub imu_stop_ns: u64,
    /// Lowest allowed joint positions (limits plus margin), rad.
    pub position_min: [f64; JOINTS],
    /// Highest allowed joint positions (limits minus margin), rad.
    pub position_max: [f64; JOINTS],
    /// Largest allowed measured |q̇|, rad/s.
    pub velocity_max: [f64; JOINTS],
    /// Largest allowed commanded |τ|, N·m.
    pub torque_max: [f64; JOINTS],
    /// Rate limit of the sent torque, N·m per 1 ms robot cycle.
    pub torque_step_max: f64,
    /// Damping gains of the safe stop, N·m·s/rad.
    pub damping: [f64; JOINTS],
    /// The damping ends below this |q̇| on every joint, rad/s...
    pub stop_velocity: f64,
    /// ... or after this long (ns).
    pub stop_timeout_ns: u64,
}

impl FrankaLimits {
    /// From the `[safety]` configuration (the Franka runs at 1 kHz).
    pub fn from_config(c: &crate::config::SafetyConfig) -> Self {
        let f = &c.franka;
        let m = c.position_margin_rad;
        Self {
            robot_max_gap: c.robot_state_max_age_cycles.max(1.0) as u64,
            imu_hold_ns: (c.imu_max_age_ms * 1e6) as u64,
            imu_stop_ns: (c.imu_stop_age_ms * 1e6) as u64,
            position_min: core::array::from_fn(|j| f.position_lower_rad[j] + m),
            position_max: core::array::from_fn(|j| f.position_upper_rad[j] - m),
            velocity_max: core::array::from_fn(|j| {
                f.velocity_limit_rad_s[j] * c.velocity_limit_scale
            }),
            torque_max: f.torque_limit_nm,
            torque_step_max: f.torque_rate_limit_nm_s * 1e-3,
            damping: f.damping_nm_s_rad,
            stop_velocity: f.stop_velocity_rad_s,
            stop_timeout_ns: (f.stop_timeout_s * 1e9) as u64,
        }
    }
}

/// What the Franka supervisor looks at before the controller runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrankaInputs {
    /// The operator asked to stop.
    pub operator_stop: bool,
    /// The run's planned end was reached.
    pub end_of_run: bool,
    /// The robot reports errors (`errors` not empty).
    pub robot_error: bool,
    /// `message_id` step since the previous state (1: none lost).
    pub state_gap: u64,
    /// Age of the hand orientation (`None`: never arrived).
    pub imu_age_ns: Option<u64>,
    /// Joint positions (rad).
    pub q: [f64; JOINTS],
    /// Joint velocities (rad/s).
    pub dq: [f64; JOINTS],
}

/// The Franka supervisor's state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum FrankaMode {
    /// Controller torques pass through (rate-limited).
    Running,
    /// Safe stop: joint damping `τ = −K_d q̇` since `since_ns`.
    Damping {
        /// When the stop was triggered.
        since_ns: u64,
        /// Why.
        reason: StopReason,
    },
    /// The motion is finished (the robot idles). Latched.
    Finished {
        /// Why.
        reason: StopReason,
    },
}

/// What to send this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrankaDecision {
    /// Torque to send (N·m, gravity excluded).
    pub tau: [f64; JOINTS],
    /// Send it with the motion-finished flag: the motion ends and the robot idles.
    pub finish: bool,
    /// A stop triggered in this very cycle.
    pub triggered: Option<StopReason>,
}

/// The Franka supervisor: checks every robot state, passes the controller's torques (held to
/// the torque-rate limit) or, after any stop, damps the joints to rest and finishes the motion.
/// No allocation, no I/O; latched like [`Supervisor`].
#[derive(Debug, Clone)]
pub struct FrankaSupervisor {
    limits: FrankaLimits,
    mode: FrankaMode,
    last_sent: [f64; JOINTS],
}

impl FrankaSupervisor {
    /// A supervisor in [`FrankaMode::Running`].
    pub fn new(limits: FrankaLimits) -> Self {
        Self {
            limits,
            mode: FrankaMode::Running,
            last_sent: [0.0; JOINTS],
        }
    }

    /// The current mode.
    pub fn mode(&self) -> FrankaMode {
        self.mode
    }

    /// True while controller torques pass through.
    pub fn is_running(&self) -> bool {
        matches!(self.mode, FrankaMode::Running)
    }

    /// True once the finish flag was sent.
    pub fn is_finished(&self) -> bool {
        matches!(self.mode, FrankaMode::Finished { .. })
    }

    /// The limits.
    pub fn limits(&self) -> &FrankaLimits {
        &self.limits
    }

    /// Whether a hand orientation of this age must be held rather than followed (issue 7).
    pub fn imu_hold(&self, imu_age_ns: Option<u64>) -> bool {
        imu_age_ns.is_none_or(|a| a > self.limits.imu_hold_ns)
    }

    /// Checks the inputs; the first violated condition, if any.
    pub fn check_inputs(&self, i: &FrankaInputs) -> Option<StopReason> {
        if i.operator_stop {
            return Some(StopReason::OperatorStop);
        }
        if i.end_of_run {
            return Some(StopReason::EndOfRun);
        }
        if i.robot_error {
            return Some(StopReason::RobotError);
        }
        if i.state_gap > self.limits.robot_max_gap {
            return Some(StopReason::StaleInput {
                input: Input::RobotState,
                age_ns: i.state_gap.saturating_mul(1_000_000),
                budget_ns: self.limits.robot_max_gap.saturating_mul(1_000_000),
            });
        }
        let imu_age = i.imu_age_ns.unwrap_or(u64::MAX);
        if imu_age > self.limits.imu_stop_ns {
            return Some(StopReason::StaleInput {
                input: Input::HandOrientation,
                age_ns: imu_age,
                budget_ns: self.limits.imu_stop_ns,
            });
        }
        if let Some(r) = non_finite(Signal::JointPosition, &i.q)
            .or_else(|| non_finite(Signal::JointVelocity, &i.dq))
        {
            return Some(r);
        }
        (0..JOINTS).find_map(|j| {
            let q = i.q[j];
            if q < self.limits.position_min[j] || q > self.limits.position_max[j] {
                Some(StopReason::JointPosition { joint: j, value: q })
            } else if i.dq[j].abs() > self.limits.velocity_max[j] {
                Some(StopReason::JointVelocity {
                    joint: j,
                    value: i.dq[j],
                })
            } else {
                None
            }
        })
    }

    /// Checks a controller torque command.
    pub fn check_command(&self, tau: &[f64; JOINTS]) -> Option<StopReason> {
        if let Some(r) = non_finite(Signal::Torque, tau) {
            return Some(r);
        }
        (0..JOINTS).find_map(|j| {
            (tau[j].abs() > self.limits.torque_max[j]).then_some(StopReason::CommandTorque {
                joint: j,
                value: tau[j],
            })
        })
    }

    fn rate_limited(&self, target: &[f64; JOINTS]) -> [f64; JOINTS] {
        let step = self.limits.torque_step_max;
        core::array::from_fn(|j| {
            let last = self.last_sent[j];
            last + (target[j] - last).clamp(-step, step)
        })
    }

    /// One cycle: `input_fault` from [`Self::check_inputs`], `command` from the controller (if
    /// it ran), `dq` the measured joint velocities (for the damping).
    pub fn decide(
        &mut self,
        now_ns: u64,
        input_fault: Option<StopReason>,
        command: Option<&[f64; JOINTS]>,
        dq: &[f64; JOINTS],
    ) -> FrankaDecision {
        let mut triggered = None;
        if self.is_running() {
            let fault = input_fault.or_else(|| match command {
                Some(c) => self.check_command(c),
                None => Some(StopReason::NonFinite {
                    signal: Signal::Torque,
                    index: 0,
                }),
            });
            match (fault, command) {
                (None, Some(c)) => {
                    let tau = self.rate_limited(c);
                    self.last_sent = tau;
                    return FrankaDecision {
                        tau,
                        finish: false,
                        triggered: None,
                    };
                }
                _ => {
                    let reason = fault.unwrap_or(StopReason::NonFinite {
                        signal: Signal::Torque,
                        index: 0,
                    });
                    triggered = Some(reason);
                    self.mode = FrankaMode::Damping {
                        since_ns: now_ns,
                        reason,
                    };
                }
            }
        }
        match self.mode {
            FrankaMode::Running | FrankaMode::Finished { .. } => FrankaDecision {
                tau: self.last_sent,
                finish: true,
                triggered,
            },
            FrankaMode::Damping { since_ns, reason } => {
                let target: [f64; JOINTS] = core::array::from_fn(|j| {
                    let v = -self.limits.damping[j] * dq[j];
                    if v.is_finite() { v } else { 0.0 }
                });
                let tau = self.rate_limited(&target);
                self.last_sent = tau;
                let at_rest = dq
                    .iter()
                    .all(|v| v.is_finite() && v.abs() < self.limits.stop_velocity);
                let timed_out = now_ns.saturating_sub(since_ns) >= self.limits.stop_timeout_ns;
                let finish = at_rest || timed_out;
                if finish {
                    self.mode = FrankaMode::Finished { reason };
                }
                FrankaDecision {
                    tau,
                    finish,
                    triggered,
                }
            }
        }
    }
}

fn reason_or_command(fault: Option<StopReason>) -> StopReason {
    fault.unwrap_or(StopReason::NonFinite {
        signal: Signal::Command,
        index: 0,
    })
}

fn non_finite(signal: Signal, v: &[f64]) -> Option<StopReason> {
    v.iter()
        .position(|x| !x.is_finite())
        .map(|index| StopReason::NonFinite { signal, index })
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn limits() -> SafetyLimits {
        SafetyLimits::from_config(&crate::config::SafetyConfig::default(), 20 * MS)
    }

    fn good() -> Inputs {
        Inputs {
            now_ns: 1_000 * MS,
            netft_age_ns: Some(2 * MS),
            robot_age_ns: Some(10 * MS),
            q: [0.0, -1.18, 0.0, 2.18, 0.0, 0.57, 3.3161],
            dq: [0.0; 7],
            wrench: [0.0; 6],
            netft_error: None,
            robot: RobotFlags {
                enabled: true,
                stopped: false,
                error: false,
            },
            operator_stop: false,
            end_of_run: false,
        }
    }

    fn trigger(mutate: impl Fn(&mut Inputs)) -> Option<StopReason> {
        let mut i = good();
        mutate(&mut i);
        Supervisor::new(limits()).check_inputs(&i)
    }

    #[test]
    fn good_inputs_pass_and_commands_go_through() {
        let mut s = Supervisor::new(limits());
        assert_eq!(s.check_inputs(&good()), None);
        let c = [0.1; 7];
        let d = s.decide(0, None, Some(&c));
        assert_eq!(d.command, Some(c));
        assert_eq!(d.triggered, None);
    }

    #[test]
    fn stale_force_torque_triggers() {
        assert!(matches!(
            trigger(|i| i.netft_age_ns = Some(51 * MS)),
            Some(StopReason::StaleInput { input: Input::ForceTorque, age_ns, budget_ns })
                if age_ns == 51 * MS && budget_ns == 50 * MS
        ));
        assert_eq!(trigger(|i| i.netft_age_ns = Some(50 * MS)), None);
        assert!(matches!(
            trigger(|i| i.netft_age_ns = None),
            Some(StopReason::StaleInput {
                input: Input::ForceTorque,
                age_ns: u64::MAX,
                ..
            })
        ));
    }

    #[test]
    fn stale_robot_state_budget_is_three_cycles() {
        assert_eq!(trigger(|i| i.robot_age_ns = Some(60 * MS)), None);
        assert!(matches!(
            trigger(|i| i.robot_age_ns = Some(61 * MS)),
            Some(StopReason::StaleInput {
                input: Input::RobotState,
                ..
            })
        ));
    }

    #[test]
    fn non_finite_anywhere_triggers() {
        assert_eq!(
            trigger(|i| i.q[3] = f64::NAN),
            Some(StopReason::NonFinite {
                signal: Signal::JointPosition,
                index: 3
            })
        );
        assert_eq!(
            trigger(|i| i.dq[6] = f64::INFINITY),
            Some(StopReason::NonFinite {
                signal: Signal::JointVelocity,
                index: 6
            })
        );
        assert_eq!(
            trigger(|i| i.wrench[2] = f64::NEG_INFINITY),
            Some(StopReason::NonFinite {
                signal: Signal::Wrench,
                index: 2
            })
        );
        let s = Supervisor::new(limits());
        let mut c = [0.0; 7];
        c[1] = f64::NAN;
        assert_eq!(
            s.check_command(&c),
            Some(StopReason::NonFinite {
                signal: Signal::Command,
                index: 1
            })
        );
    }

    #[test]
    fn joint_limits_with_margin_trigger() {
        let upper0 = protocol::sawyer::POSITION_UPPER_RAD[0];
        assert_eq!(trigger(|i| i.q[0] = upper0 - 0.06), None);
        assert!(matches!(
            trigger(|i| i.q[0] = upper0 - 0.04),
            Some(StopReason::JointPosition { joint: 0, .. })
        ));
        let v4 = protocol::sawyer::VELOCITY_LIMIT_RAD_S[4];
        assert_eq!(trigger(|i| i.dq[4] = -0.89 * v4), None);
        assert!(matches!(
            trigger(|i| i.dq[4] = -0.91 * v4),
            Some(StopReason::JointVelocity { joint: 4, .. })
        ));
        let s = Supervisor::new(limits());
        let mut c = [0.0; 7];
        c[2] = 0.95 * protocol::sawyer::VELOCITY_LIMIT_RAD_S[2];
        assert!(matches!(
            s.check_command(&c),
            Some(StopReason::CommandVelocity { joint: 2, .. })
        ));
    }

    #[test]
    fn sensor_status_error_triggers() {
        assert_eq!(
            trigger(|i| i.netft_error = Some(0x8000_0001)),
            Some(StopReason::SensorFault {
                status: 0x8000_0001
            })
        );
    }

    #[test]
    fn robot_flags_and_operator_trigger() {
        assert_eq!(
            trigger(|i| i.robot.stopped = true),
            Some(StopReason::RobotEstop)
        );
        assert_eq!(
            trigger(|i| i.robot.error = true),
            Some(StopReason::RobotError)
        );
        assert_eq!(
            trigger(|i| i.robot.enabled = false),
            Some(StopReason::RobotDisabled)
        );
        assert_eq!(
            trigger(|i| i.operator_stop = true),
            Some(StopReason::OperatorStop)
        );
        assert_eq!(trigger(|i| i.end_of_run = true), Some(StopReason::EndOfRun));
        assert!(!StopReason::EndOfRun.is_fault());
        assert!(StopReason::RobotEstop.is_fault());
    }

    #[test]
    fn safe_stop_ramps_to_zero_within_budget_then_stops_commanding_and_latches() {
        let mut s = Supervisor::new(limits());
        let c = [0.5, -0.4, 0.3, 0.2, 0.1, 0.0, -1.0];
        s.decide(0, None, Some(&c));
        let reason = StopReason::RobotError;
        let d = s.decide(20 * MS, Some(reason), Some(&c));
        assert_eq!(d.triggered, Some(reason));
        assert_eq!(
            d.command,
            Some(c),
            "the ramp starts from the last command sent"
        );
        let mut t = 20 * MS;
        let mut prev = c[0];
        let mut zero_at = None;
        for _ in 0..20 {
            t += 20 * MS;
            // Good inputs and a large command no longer matter: latched.
            let d = s.decide(t, None, Some(&[1.0; 7]));
            assert_eq!(d.triggered, None);
            match d.command {
                Some(cmd) => {
                    assert!(cmd[0] <= prev && cmd[0] >= 0.0, "monotone ramp");
                    prev = cmd[0];
                    if cmd == [0.0; 7] {
                        zero_at.get_or_insert(t);
                    }
                }
                None => assert!(zero_at.is_some(), "silence only after the zero"),
            }
        }
        let zero_at = zero_at.expect("ramp reached zero");
        assert!(zero_at - 20 * MS <= 200 * MS, "zero within 0.2 s");
        assert!(s.is_stopped());
        assert_eq!(s.mode(), Mode::Stopped { reason });
    }

    fn franka() -> FrankaSupervisor {
        FrankaSupervisor::new(FrankaLimits::from_config(
            &crate::config::SafetyConfig::default(),
        ))
    }

    fn franka_good() -> FrankaInputs {
        FrankaInputs {
            operator_stop: false,
            end_of_run: false,
            robot_error: false,
            state_gap: 1,
            imu_age_ns: Some(10 * MS),
            q: drivers::franka::physics::Q_READY,
            dq: [0.0; 7],
        }
    }

    fn franka_trigger(mutate: impl Fn(&mut FrankaInputs)) -> Option<StopReason> {
        let mut i = franka_good();
        mutate(&mut i);
        franka().check_inputs(&i)
    }

    #[test]
    fn franka_checks_state_gap_imu_ages_limits_and_errors() {
        assert_eq!(franka_trigger(|_| {}), None);
        // Robot state: 3 cycles (default budget) pass, 4 do not.
        assert_eq!(franka_trigger(|i| i.state_gap = 3), None);
        assert!(matches!(
            franka_trigger(|i| i.state_gap = 4),
            Some(StopReason::StaleInput { input: Input::RobotState, age_ns, budget_ns })
                if age_ns == 4 * MS && budget_ns == 3 * MS
        ));
        // Hand orientation: held (not stopped) between 100 ms and 1 s, stopped beyond.
        let s = franka();
        assert!(!s.imu_hold(Some(100 * MS)));
        assert!(s.imu_hold(Some(101 * MS)));
        assert!(s.imu_hold(None));
        assert_eq!(franka_trigger(|i| i.imu_age_ns = Some(1_000 * MS)), None);
        assert!(matches!(
            franka_trigger(|i| i.imu_age_ns = Some(1_001 * MS)),
            Some(StopReason::StaleInput {
                input: Input::HandOrientation,
                budget_ns,
                ..
            }) if budget_ns == 1_000 * MS
        ));
        assert!(matches!(
            franka_trigger(|i| i.imu_age_ns = None),
            Some(StopReason::StaleInput {
                input: Input::HandOrientation,
                age_ns: u64::MAX,
                ..
            })
        ));
        assert_eq!(
            franka_trigger(|i| i.robot_error = true),
            Some(StopReason::RobotError)
        );
        assert!(matches!(
            franka_trigger(|i| i.q[3] = -0.1),
            Some(StopReason::JointPosition { joint: 3, .. })
        ));
        assert!(matches!(
            franka_trigger(|i| i.dq[4] = 2.5),
            Some(StopReason::JointVelocity { joint: 4, .. })
        ));
        assert!(matches!(
            franka_trigger(|i| i.dq[0] = f64::NAN),
            Some(StopReason::NonFinite {
                signal: Signal::JointVelocity,
                index: 0
            })
        ));
        assert_eq!(
            franka_trigger(|i| i.operator_stop = true),
            Some(StopReason::OperatorStop)
        );
        // Commands: torque limits and NaN.
        let mut c = [0.0; 7];
        c[5] = 12.5;
        assert!(matches!(
            s.check_command(&c),
            Some(StopReason::CommandTorque { joint: 5, .. })
        ));
        c[5] = f64::INFINITY;
        assert!(matches!(
            s.check_command(&c),
            Some(StopReason::NonFinite {
                signal: Signal::Torque,
                index: 5
            })
        ));
    }

    #[test]
    fn franka_torques_are_rate_limited_and_a_stop_damps_then_finishes() {
        let mut s = franka();
        // A 5 N·m step is spread over 5 cycles of at most 1 N·m (1000 N·m/s at 1 kHz).
        let target = [5.0, -5.0, 0.5, 0.0, 0.0, 0.0, 0.0];
        let d = s.decide(0, None, Some(&target), &[0.0; 7]);
        assert_eq!(d.tau[0], 1.0);
        assert_eq!(d.tau[1], -1.0);
        assert_eq!(d.tau[2], 0.5);
        assert!(!d.finish);
        for k in 1..5 {
            s.decide(k * MS, None, Some(&target), &[0.0; 7]);
        }
        let d = s.decide(5 * MS, None, Some(&target), &[0.0; 7]);
        assert_eq!(d.tau, target);
        // A fault: damping τ = −K_d q̇, approached within the rate limit from the last torque.
        let dq = [0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let d = s.decide(6 * MS, Some(StopReason::OperatorStop), Some(&target), &dq);
        assert_eq!(d.triggered, Some(StopReason::OperatorStop));
        assert!(!d.finish);
        assert_eq!(d.tau[0], 4.0, "rate-limited from 5 toward −3");
        assert_eq!(d.tau[1], -4.0);
        let mut last = d.tau;
        for k in 7..20 {
            // The controller's command is ignored once stopping.
            let d = s.decide(k * MS, None, Some(&target), &dq);
            assert!(d.triggered.is_none());
            for (now, before) in d.tau.iter().zip(&last) {
                assert!((now - before).abs() <= 1.0 + 1e-12);
            }
            last = d.tau;
        }
        assert_eq!(last[0], -3.0, "reached −K_d q̇ = −10 × 0.3");
        assert_eq!(last[1], 0.0);
        assert!(matches!(s.mode(), FrankaMode::Damping { .. }));
        // At rest: finish; latched.
        let d = s.decide(20 * MS, None, None, &[0.01; 7]);
        assert!(d.finish);
        assert!(s.is_finished());
        assert!(s.decide(21 * MS, None, Some(&target), &[0.0; 7]).finish);
        // Still moving: the stop times out after 2 s.
        let mut s = franka();
        s.decide(0, Some(StopReason::EndOfRun), None, &[0.5; 7]);
        assert!(!s.decide(1_999 * MS, None, None, &[0.5; 7]).finish);
        assert!(s.decide(2_000 * MS, None, None, &[0.5; 7]).finish);
    }
}
