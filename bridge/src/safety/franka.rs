//! The safety supervisor of the torque-controlled Panda (paper A's handover), checked like the
//! Sawyer's ([`super::sawyer`]) every cycle before torques leave: the
//! robot's own state stream clocks it; its safe stop is joint damping `τ = −K_d q̇` (held to
//! the torque-rate limit) until the joints rest or a timeout, then the motion is finished so the
//! robot idles. A stale hand orientation first only HOLDS the handover (see the run path).

use serde::{Deserialize, Serialize};

use super::{Input, JOINTS, Signal, StopReason, non_finite};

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
/// No allocation, no I/O; latched like [`super::sawyer::SawyerSupervisor`].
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

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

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
