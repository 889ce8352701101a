//! The emulated Sawyer's robot side, sans-IO: Intera's semantics (modes, command timeout →
//! position hold, enable / stop / e-stop, publish rate) on a [`SawyerPhysics`], fed decoded
//! datagrams with the time they arrived and polled for the datagrams it publishes. No sockets,
//! no clock: the tokio [`super::emulator`] and the lock-step harness drive the same core.

use protocol::sawyer::{
    self, DEFAULT_COMMAND_TIMEOUT_S, DEFAULT_PUBLISH_RATE_HZ, DEFAULT_SPEED_RATIO, Datagram,
    JOINT_COUNT, JointCommand, JointState, MAX_COMMAND_TIMEOUT_S, MAX_PUBLISH_RATE_HZ, Mode,
    Timestamp, VELOCITY_LIMIT_RAD_S, datagram::Body,
};
use serde::{Deserialize, Serialize};

use super::physics::{JointMeasurement, JointTarget, Joints, SawyerPhysics};
use super::state::{RobotStateMachine, RobotStatus};
use super::wire_joints;

/// Settings of the robot side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SawyerCoreConfig {
    /// Initial JointState publish rate (Hz, 1..=800; Intera default 100).
    pub publish_rate_hz: u32,
    /// Initial command timeout (s, clamped to [0, 1]; Intera default 0.2).
    pub command_timeout_s: f64,
    /// Initial position-mode speed ratio (Intera default 0.3).
    pub speed_ratio: f64,
    /// Whether the robot starts enabled (the real robot boots disabled; Intera's sim enabled).
    pub start_enabled: bool,
    /// Rate of periodic RobotState datagrams (Hz); changes are also sent at once.
    pub robot_state_rate_hz: f64,
}

impl Default for SawyerCoreConfig {
    fn default() -> Self {
        Self {
            publish_rate_hz: DEFAULT_PUBLISH_RATE_HZ,
            command_timeout_s: DEFAULT_COMMAND_TIMEOUT_S,
            speed_ratio: DEFAULT_SPEED_RATIO,
            start_enabled: false,
            robot_state_rate_hz: 10.0,
        }
    }
}

/// What the robot side counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SawyerCoreStats {
    /// Incoming datagrams missing by sequence gaps.
    pub lost_incoming: u64,
    /// Incoming datagrams older than or equal to the last one (ignored).
    pub stale_incoming: u64,
    /// JointCommands applied.
    pub commands: u64,
    /// JointCommands ignored because the robot was disabled or stopped.
    pub commands_ignored: u64,
    /// Requests refused by the state machine (enable while stopped, ...).
    pub refused: u64,
    /// Command timeouts (fall-back to position hold).
    pub timeouts: u64,
    /// JointState datagrams generated.
    pub joint_states: u64,
    /// RobotState datagrams generated.
    pub robot_states: u64,
}

/// The mode the robot's controller is in.
#[derive(Debug, Clone, Copy, PartialEq)]
enum ActiveMode {
    /// Position hold (start-up, after a timeout, after disable).
    Hold(Joints),
    Velocity(Joints),
    Position(Joints),
    Trajectory(Joints, Joints),
    Torque(Joints),
}

/// The robot side of one emulated Sawyer.
pub struct SawyerCore {
    machine: RobotStateMachine,
    physics: Box<dyn SawyerPhysics>,
    mode: ActiveMode,
    last_command_ns: Option<u64>,
    last_timeout_ns: Option<u64>,
    last_step_ns: u64,
    timeout_s: f64,
    /// `timeout_s` in ns: the silence is compared in integers, so a silence of exactly the
    /// timeout never holds, whatever the timeout's decimal value.
    timeout_ns: u64,
    publish_rate_hz: u32,
    speed_ratio: f64,
    last_rx_sequence: Option<u64>,
    tx_sequence: u64,
    state_dirty: bool,
    paused_until_ns: Option<u64>,
    next_publish_ns: u64,
    next_state_ns: u64,
    state_period_ns: u64,
    stats: SawyerCoreStats,
}

impl std::fmt::Debug for SawyerCore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SawyerCore")
            .field("status", &self.machine.status())
            .field("mode", &self.mode)
            .finish_non_exhaustive()
    }
}

impl SawyerCore {
    /// A robot at rest in position hold at `now_ns`, its first publications due at once.
    pub fn new(config: &SawyerCoreConfig, physics: Box<dyn SawyerPhysics>, now_ns: u64) -> Self {
        let q0 = physics.measure().position;
        let timeout_s = config.command_timeout_s.clamp(0.0, MAX_COMMAND_TIMEOUT_S);
        Self {
            machine: RobotStateMachine::new(config.start_enabled),
            physics,
            mode: ActiveMode::Hold(q0),
            last_command_ns: None,
            last_timeout_ns: None,
            last_step_ns: now_ns,
            timeout_s,
            timeout_ns: seconds_to_ns(timeout_s),
            publish_rate_hz: config.publish_rate_hz.clamp(1, MAX_PUBLISH_RATE_HZ),
            speed_ratio: config.speed_ratio.clamp(0.0, 1.0),
            last_rx_sequence: None,
            tx_sequence: 0,
            state_dirty: false,
            paused_until_ns: None,
            next_publish_ns: now_ns,
            next_state_ns: now_ns,
            state_period_ns: (1e9 / config.robot_state_rate_hz.clamp(0.1, 1000.0)) as u64,
            stats: SawyerCoreStats::default(),
        }
    }

    /// The robot state.
    pub fn status(&self) -> RobotStatus {
        self.machine.status()
    }

    /// The joints' true state.
    pub fn measure(&self) -> JointMeasurement {
        self.physics.measure()
    }

    /// Current publish rate (Hz).
    pub fn publish_rate_hz(&self) -> u32 {
        self.publish_rate_hz
    }

    /// Current command timeout (s).
    pub fn command_timeout_s(&self) -> f64 {
        self.timeout_s
    }

    /// When the last JointCommand was applied (ns).
    pub fn last_command_ns(&self) -> Option<u64> {
        self.last_command_ns
    }

    /// When the last command timeout fell back to position hold (ns).
    pub fn last_timeout_ns(&self) -> Option<u64> {
        self.last_timeout_ns
    }

    /// Whether the controller is holding position (start-up, timeout, disable).
    pub fn holding(&self) -> bool {
        matches!(self.mode, ActiveMode::Hold(_))
    }

    /// The counters.
    pub fn stats(&self) -> SawyerCoreStats {
        self.stats
    }

    /// A new peer: its sequence numbers start over.
    pub fn new_peer(&mut self) {
        self.last_rx_sequence = None;
    }

    /// Stops publishing until `until_ns` (a stalled robot PC); physics keeps running.
    pub fn pause_publishing(&mut self, until_ns: u64) {
        self.paused_until_ns = Some(until_ns);
    }

    /// A change of the robot's state machine at `now_ns` (e-stop, joint fault, ...).
    pub fn change(&mut self, now_ns: u64, f: impl FnOnce(&mut RobotStateMachine)) {
        self.step(now_ns);
        f(&mut self.machine);
        let q = self.physics.measure().position;
        if !self.machine.status().can_move() {
            self.mode = ActiveMode::Hold(q);
        }
        self.state_dirty = true;
    }

    /// One decoded datagram that arrived at `now_ns`.
    pub fn handle(&mut self, now_ns: u64, d: Datagram) {
        if let Some(last) = self.last_rx_sequence {
            if d.sequence <= last {
                self.stats.stale_incoming += 1;
                return;
            }
            self.stats.lost_incoming += d.sequence - last - 1;
        }
        self.last_rx_sequence = Some(d.sequence);
        // Advance the physics to now under the old target, so a command takes effect from its
        // arrival, not from the start of the tick it arrived in.
        self.step(now_ns);
        let q = self.physics.measure().position;
        let before = self.machine.status();
        // Every request is answered by a RobotState, so a client sees refusals too.
        let is_request = !matches!(
            d.body,
            Some(Body::JointCommand(_)) | Some(Body::JointState(_)) | Some(Body::RobotState(_))
        );
        let refused = match d.body {
            Some(Body::JointCommand(cmd)) => {
                if self.machine.status().can_move() {
                    self.mode = mode_of(&cmd, &q, self.mode);
                    self.last_command_ns = Some(now_ns);
                    self.stats.commands += 1;
                } else {
                    self.stats.commands_ignored += 1;
                }
                false
            }
            Some(Body::Enable(_)) => self.machine.enable().is_err(),
            Some(Body::Disable(_)) => {
                self.machine.disable();
                false
            }
            Some(Body::Reset(_)) => self.machine.reset().is_err(),
            Some(Body::Stop(_)) => {
                self.machine.software_stop();
                false
            }
            Some(Body::SetCommandTimeout(t)) => {
                self.timeout_s = t.timeout_s.clamp(0.0, MAX_COMMAND_TIMEOUT_S);
                self.timeout_ns = seconds_to_ns(self.timeout_s);
                false
            }
            Some(Body::SetPublishRate(r)) => {
                self.publish_rate_hz = r.rate_hz.clamp(1, MAX_PUBLISH_RATE_HZ);
                false
            }
            Some(Body::SetSpeedRatio(r)) => {
                self.speed_ratio = r.ratio.clamp(0.0, 1.0);
                false
            }
            Some(Body::JointState(_)) | Some(Body::RobotState(_)) | None => false,
        };
        if refused {
            self.stats.refused += 1;
        }
        let after = self.machine.status();
        if after != before {
            self.state_dirty = true;
            if !after.can_move() || (after.enabled && !before.enabled) {
                self.mode = ActiveMode::Hold(q);
                self.last_command_ns = None;
            }
        }
        if is_request {
            self.state_dirty = true;
        }
    }

    /// Advances the physics to `now_ns` and appends the datagrams due by then (JointState at
    /// the publish rate, RobotState on change and periodically), stamped `sent`.
    pub fn poll(&mut self, now_ns: u64, sent: Timestamp, out: &mut Vec<Datagram>) {
        self.step(now_ns);
        let paused = self.paused_until_ns.is_some_and(|t| now_ns < t);
        if now_ns >= self.next_publish_ns {
            let p = 1_000_000_000 / u64::from(self.publish_rate_hz.max(1));
            self.next_publish_ns += p;
            if self.next_publish_ns + p * 5 < now_ns {
                self.next_publish_ns = now_ns + p;
            }
            if !paused {
                let m = self.physics.measure();
                let body = Body::JointState(JointState {
                    names: sawyer::arm_joint_names(),
                    position: wire_joints(&m.position),
                    velocity: wire_joints(&m.velocity),
                    effort: wire_joints(&m.effort),
                });
                out.push(self.next_datagram(sent, body));
                self.stats.joint_states += 1;
            }
        }
        if (self.state_dirty || now_ns >= self.next_state_ns) && !paused {
            self.state_dirty = false;
            self.next_state_ns = now_ns + self.state_period_ns;
            let s = self.machine.status().to_wire();
            out.push(self.next_datagram(sent, Body::RobotState(s)));
            self.stats.robot_states += 1;
        }
    }

    /// When the next publication is due (ns). While publishing is paused, the periodic
    /// RobotState is due at the end of the pause, not at a time already passed (a shell that
    /// sleeps until then would spin); the JointState grid runs on through the pause.
    pub fn poll_timeout(&self) -> u64 {
        let state = match self.paused_until_ns {
            Some(until) => self.next_state_ns.max(until),
            None => self.next_state_ns,
        };
        self.next_publish_ns.min(state)
    }

    fn next_datagram(&mut self, sent: Timestamp, body: Body) -> Datagram {
        self.tx_sequence += 1;
        Datagram {
            sequence: self.tx_sequence,
            sent: Some(sent),
            body: Some(body),
        }
    }

    /// One physics step up to `now_ns`: command timeout, then the target for the current mode
    /// and state.
    fn step(&mut self, now_ns: u64) {
        let dt = now_ns.saturating_sub(self.last_step_ns) as f64 * 1e-9;
        self.last_step_ns = self.last_step_ns.max(now_ns);
        let q = self.physics.measure().position;
        let timed_out = self
            .last_command_ns
            .is_some_and(|t| now_ns.saturating_sub(t) > self.timeout_ns);
        if timed_out
            && matches!(
                self.mode,
                ActiveMode::Velocity(_) | ActiveMode::Torque(_) | ActiveMode::Trajectory(..)
            )
        {
            // Intera: leave velocity/torque mode, hold the current angles in position mode.
            self.mode = ActiveMode::Hold(q);
            self.last_command_ns = None;
            self.last_timeout_ns = Some(now_ns);
            self.stats.timeouts += 1;
        }
        let target = if !self.machine.status().can_move() {
            JointTarget::Brake
        } else {
            match self.mode {
                ActiveMode::Hold(h) => JointTarget::Position {
                    position: h,
                    max_velocity: VELOCITY_LIMIT_RAD_S,
                },
                ActiveMode::Velocity(v) => {
                    let mut v = v;
                    for (x, l) in v.iter_mut().zip(VELOCITY_LIMIT_RAD_S) {
                        *x = x.clamp(-l, l);
                    }
                    JointTarget::Velocity(v)
                }
                ActiveMode::Position(p) => {
                    let mut max_velocity = VELOCITY_LIMIT_RAD_S;
                    for m in &mut max_velocity {
                        *m *= self.speed_ratio;
                    }
                    JointTarget::Position {
                        position: p,
                        max_velocity,
                    }
                }
                ActiveMode::Trajectory(p, v) => JointTarget::Trajectory {
                    position: p,
                    velocity: v,
                },
                ActiveMode::Torque(t) => JointTarget::Torque(t),
            }
        };
        self.physics.step(dt, &target);
    }
}

/// Seconds (finite, in [0, 1]) to whole nanoseconds, rounded.
fn seconds_to_ns(s: f64) -> u64 {
    (s * 1e9).round() as u64
}

/// The controller mode a command asks for; joints not named keep velocity 0 or their angle.
fn mode_of(cmd: &JointCommand, q: &Joints, current: ActiveMode) -> ActiveMode {
    let fill = |values: &[f64], default: &Joints| -> Joints {
        let mut out = *default;
        for (name, v) in cmd.names.iter().zip(values) {
            if let Some(i) = sawyer::JOINT_NAMES.iter().position(|n| n == name)
                && let Some(o) = out.get_mut(i)
            {
                *o = *v;
            }
        }
        out
    };
    let zero = [0.0; JOINT_COUNT];
    let held = match current {
        ActiveMode::Hold(h) | ActiveMode::Position(h) => h,
        _ => *q,
    };
    match Mode::try_from(cmd.mode) {
        Ok(Mode::Velocity) => ActiveMode::Velocity(fill(&cmd.velocity, &zero)),
        Ok(Mode::Position) => ActiveMode::Position(fill(&cmd.position, &held)),
        Ok(Mode::Trajectory) => {
            ActiveMode::Trajectory(fill(&cmd.position, &held), fill(&cmd.velocity, &zero))
        }
        Ok(Mode::Torque) => ActiveMode::Torque(fill(&cmd.effort, &zero)),
        Ok(Mode::Unspecified) | Err(_) => current,
    }
}
