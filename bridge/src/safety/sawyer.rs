//! The safety supervisor of the velocity-commanded Sawyer (paper B's transport): pure, allocation-free, run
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

use serde::{Deserialize, Serialize};

use super::{Input, JOINTS, Signal, StopReason, non_finite};

/// Limits of the supervisor, in SI units and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SawyerLimits {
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

impl SawyerLimits {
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
pub struct SawyerInputs {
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
pub enum SawyerMode {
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
pub struct SawyerDecision {
    /// Velocity command to send, or `None` to send nothing (the robot holds after its timeout).
    pub command: Option<[f64; JOINTS]>,
    /// A stop triggered in this very cycle.
    pub triggered: Option<StopReason>,
}

/// The supervisor: a small state machine, no allocation, no I/O.
#[derive(Debug, Clone)]
pub struct SawyerSupervisor {
    limits: SawyerLimits,
    mode: SawyerMode,
    last_sent: [f64; JOINTS],
}

impl SawyerSupervisor {
    /// A supervisor in [`SawyerMode::Running`].
    pub fn new(limits: SawyerLimits) -> Self {
        Self {
            limits,
            mode: SawyerMode::Running,
            last_sent: [0.0; JOINTS],
        }
    }

    /// The current mode.
    pub fn mode(&self) -> SawyerMode {
        self.mode
    }

    /// True while controller commands pass through.
    pub fn is_running(&self) -> bool {
        matches!(self.mode, SawyerMode::Running)
    }

    /// True once the ramp is over and nothing is commanded any more.
    pub fn is_stopped(&self) -> bool {
        matches!(self.mode, SawyerMode::Stopped { .. })
    }

    /// The limits.
    pub fn limits(&self) -> &SawyerLimits {
        &self.limits
    }

    /// Checks the inputs; the first violated condition, if any.
    pub fn check_inputs(&self, i: &SawyerInputs) -> Option<StopReason> {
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
    ) -> SawyerDecision {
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
                    return SawyerDecision {
                        command: Some(*c),
                        triggered: None,
                    };
                }
                _ => {
                    let reason = reason_or_command(fault);
                    triggered = Some(reason);
                    self.mode = SawyerMode::Ramping {
                        from: self.last_sent,
                        since_ns: now_ns,
                        reason,
                    };
                }
            }
        }
        let command = match self.mode {
            SawyerMode::Running | SawyerMode::Stopped { .. } => None,
            SawyerMode::Ramping {
                from,
                since_ns,
                reason,
            } => {
                let elapsed = now_ns.saturating_sub(since_ns);
                if elapsed >= self.limits.ramp_down_ns {
                    self.mode = SawyerMode::Stopped { reason };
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
        SawyerDecision { command, triggered }
    }
}

/// The fault that made a command unusable, or a non-finite command.
fn reason_or_command(fault: Option<StopReason>) -> StopReason {
    fault.unwrap_or(StopReason::NonFinite {
        signal: Signal::Command,
        index: 0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn limits() -> SawyerLimits {
        SawyerLimits::from_config(&crate::config::SafetyConfig::default(), 20 * MS)
    }

    fn good() -> SawyerInputs {
        SawyerInputs {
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

    fn trigger(mutate: impl Fn(&mut SawyerInputs)) -> Option<StopReason> {
        let mut i = good();
        mutate(&mut i);
        SawyerSupervisor::new(limits()).check_inputs(&i)
    }

    #[test]
    fn good_inputs_pass_and_commands_go_through() {
        let mut s = SawyerSupervisor::new(limits());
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
        let s = SawyerSupervisor::new(limits());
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
        let s = SawyerSupervisor::new(limits());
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
        let mut s = SawyerSupervisor::new(limits());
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
        assert_eq!(s.mode(), SawyerMode::Stopped { reason });
    }
}
