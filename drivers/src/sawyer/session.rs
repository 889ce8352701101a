//! The bridge's side of the Sawyer UDP interface, sans-IO: fed the datagrams that arrived from
//! the robot with their arrival time, it tracks sequence gaps, duplicates and restarts, keeps
//! the latest joint state and robot status, raises [`SawyerEvent`]s (state transitions, joint
//! states gone stale and back) and says when it next needs to be woken ([`SawyerSession::
//! poll_timeout`]). The tokio [`super::client`] and the lock-step harness drive the same
//! session.

use std::collections::VecDeque;

use protocol::sawyer::{self, Datagram, JOINT_COUNT, JointCommand, Timestamp, datagram::Body};

use serde::{Deserialize, Serialize};

use super::physics::Joints;
use super::state::{Button, RobotStatus, Source};

/// What one datagram from the robot was.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Received {
    /// A new, full arm joint state.
    JointState(JointSample),
    /// A robot status.
    RobotState(RobotStatus),
    /// Old, malformed, partial or unexpected: counted, not used.
    Ignored,
}

/// The bridge's side of one robot connection.
#[derive(Debug)]
pub struct SawyerSession {
    stale_after_ns: u64,
    gate: SequenceGate,
    stale: bool,
    have_state: bool,
    last_joint_ns: u64,
    status: Option<RobotStatus>,
    latest: Option<JointSample>,
    events: VecDeque<SawyerEvent>,
    stats: SawyerClientStats,
    tx_sequence: u64,
}

impl SawyerSession {
    /// A session that reports joint states older than `stale_after_ns` as stale.
    pub fn new(stale_after_ns: u64) -> Self {
        Self {
            stale_after_ns,
            gate: SequenceGate::default(),
            stale: false,
            have_state: false,
            last_joint_ns: 0,
            status: None,
            latest: None,
            events: VecDeque::new(),
            stats: SawyerClientStats::default(),
            tx_sequence: 0,
        }
    }

    /// The latest accepted joint state.
    pub fn latest(&self) -> Option<JointSample> {
        self.latest
    }

    /// The latest robot status.
    pub fn status(&self) -> Option<RobotStatus> {
        self.status
    }

    /// Receive-side counters (`commands_sent`/`requests_sent` count what [`Self::datagram`]
    /// built).
    pub fn stats(&self) -> SawyerClientStats {
        self.stats.clone()
    }

    /// The next event, oldest first.
    pub fn poll_event(&mut self) -> Option<SawyerEvent> {
        self.events.pop_front()
    }

    /// A datagram from an address that is not the robot's: counted, dropped.
    pub fn foreign(&mut self) {
        self.stats.foreign += 1;
    }

    /// The bytes of one datagram from the robot, arrived at `now_ns`.
    pub fn handle_datagram(&mut self, now_ns: u64, bytes: &[u8]) -> Received {
        match sawyer::decode_datagram(bytes) {
            Ok(d) => self.accept(now_ns, d),
            Err(_) => {
                self.stats.malformed += 1;
                Received::Ignored
            }
        }
    }

    /// When the joint state goes stale, if it has not yet.
    pub fn poll_timeout(&self) -> Option<u64> {
        (!self.stale && self.have_state).then(|| self.last_joint_ns + self.stale_after_ns)
    }

    /// Wakes the session at `now_ns`: raises the stale event when due.
    pub fn handle_timeout(&mut self, now_ns: u64) {
        if self.poll_timeout().is_some_and(|t| now_ns >= t) {
            self.stale = true;
            self.stats.stale += 1;
            let age_ms = now_ns.saturating_sub(self.last_joint_ns) / 1_000_000;
            self.events
                .push_back(SawyerEvent::JointStateStale { age_ms });
        }
    }

    /// The next datagram to the robot carrying `body`, stamped `sent`, and its sequence.
    pub fn datagram(&mut self, sent: Timestamp, body: Body) -> Datagram {
        self.tx_sequence += 1;
        if matches!(body, Body::JointCommand(_)) {
            self.stats.commands_sent += 1;
        } else {
            self.stats.requests_sent += 1;
        }
        Datagram {
            sequence: self.tx_sequence,
            sent: Some(sent),
            body: Some(body),
        }
    }

    fn accept(&mut self, now_ns: u64, d: Datagram) -> Received {
        match self.gate.observe(d.sequence) {
            Gate::Accept { lost } => self.stats.lost += lost,
            Gate::Restarted => self.stats.robot_restarts += 1,
            Gate::Old => {
                self.stats.duplicates_or_reordered += 1;
                return Received::Ignored;
            }
        }
        let sent_mono_ns = d.sent.map_or(0, |t| t.monotonic_ns);
        match d.body {
            Some(Body::JointState(js)) => {
                let order = |values: &[f64]| -> Joints {
                    JointCommand::ordered(&js.names, values).unwrap_or([0.0; JOINT_COUNT])
                };
                let (Some(position), velocity, effort) = (
                    JointCommand::ordered(&js.names, &js.position),
                    order(&js.velocity),
                    order(&js.effort),
                ) else {
                    // Validated but not a full arm state: not usable by the controller.
                    self.stats.unexpected += 1;
                    return Received::Ignored;
                };
                self.stats.joint_states += 1;
                let sample = JointSample {
                    mono_ns: now_ns,
                    sequence: d.sequence,
                    sent_mono_ns,
                    position,
                    velocity,
                    effort,
                };
                self.latest = Some(sample);
                self.have_state = true;
                self.last_joint_ns = now_ns;
                if self.stale {
                    self.stale = false;
                    self.events.push_back(SawyerEvent::JointStateResumed);
                }
                Received::JointState(sample)
            }
            Some(Body::RobotState(rs)) => {
                self.stats.robot_states += 1;
                let new = RobotStatus::from_wire(&rs);
                let old = self.status.replace(new);
                self.events.extend(transitions(old, new));
                Received::RobotState(new)
            }
            _ => {
                self.stats.unexpected += 1;
                Received::Ignored
            }
        }
    }
}

/// One received JointState, in `right_j0..right_j6` order.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointSample {
    /// Receive time, monotonic ns ([`crate::netft::mono_ns`]).
    pub mono_ns: u64,
    /// The robot's datagram sequence number.
    pub sequence: u64,
    /// The robot's monotonic send time (ns; comparable with `mono_ns` only on one host).
    pub sent_mono_ns: u64,
    /// Angles (rad).
    pub position: Joints,
    /// Velocities (rad/s).
    pub velocity: Joints,
    /// Torques (N·m; zero when the robot does not report them).
    pub effort: Joints,
}

/// Something that changed at the robot, as seen by the client.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum SawyerEvent {
    /// The first RobotState from the robot.
    Connected(RobotStatus),
    /// Motors enabled.
    Enabled,
    /// Motors disabled.
    Disabled,
    /// A stop was asserted (e-stop button, software stop or fault).
    Stopped {
        /// Button state.
        button: Button,
        /// Source.
        source: Source,
    },
    /// The stop was cleared by a reset.
    StopCleared,
    /// The e-stop button changed (pressed, released, ...).
    EstopButton(Button),
    /// `error` became true.
    ErrorRaised {
        /// Stop source at that moment (`None` for non-fatal errors).
        source: Source,
    },
    /// `error` became false.
    ErrorCleared,
    /// No JointState for longer than `stale_after`.
    JointStateStale {
        /// Age of the last JointState (ms).
        age_ms: u64,
    },
    /// JointStates arrive again.
    JointStateResumed,
    /// ROS 1: the master or a publisher connection was lost (reason logged).
    LinkLost,
    /// ROS 1: the master answers again / a restarted master has our registrations.
    LinkRestored,
}

/// Counters of the client.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SawyerClientStats {
    /// JointStates accepted.
    pub joint_states: u64,
    /// RobotStates accepted.
    pub robot_states: u64,
    /// Datagrams missing by sequence gaps.
    pub lost: u64,
    /// Datagrams with an old or repeated sequence (ignored).
    pub duplicates_or_reordered: u64,
    /// Datagrams from the robot that did not decode (skipped).
    pub malformed: u64,
    /// Datagrams from any other address (ignored).
    pub foreign: u64,
    /// Valid datagrams of a kind the robot does not send (ignored).
    pub unexpected: u64,
    /// JointCommands sent.
    pub commands_sent: u64,
    /// Other requests sent.
    pub requests_sent: u64,
    /// Times the JointState went stale.
    pub stale: u64,
    /// Times the robot's sequence started over (robot or relay restarted).
    pub robot_restarts: u64,
}

/// What [`SequenceGate::observe`] makes of a datagram's sequence number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Gate {
    /// Newer than the last: use it; `lost` datagrams are missing before it.
    Accept {
        /// Datagrams missing in between.
        lost: u64,
    },
    /// The sender started over (sequence 1, or old sequences persisting): use it, new baseline.
    Restarted,
    /// A repeat or an older datagram: drop it.
    Old,
}

/// Gap, duplicate and restart detection over the robot's per-datagram sequence numbers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SequenceGate {
    last: Option<u64>,
    backwards_in_a_row: u32,
}

impl SequenceGate {
    /// Old datagrams in a row after which the sender is taken to have restarted.
    pub const RESTART_AFTER: u32 = 3;

    /// Classifies the next sequence number.
    pub fn observe(&mut self, sequence: u64) -> Gate {
        let Some(last) = self.last else {
            self.last = Some(sequence);
            return Gate::Accept { lost: 0 };
        };
        if sequence > last {
            self.last = Some(sequence);
            self.backwards_in_a_row = 0;
            return Gate::Accept {
                lost: sequence - last - 1,
            };
        }
        self.backwards_in_a_row += 1;
        if sequence == 1 || self.backwards_in_a_row >= Self::RESTART_AFTER {
            self.last = Some(sequence);
            self.backwards_in_a_row = 0;
            return Gate::Restarted;
        }
        Gate::Old
    }
}

/// The events between two robot states.
pub fn transitions(old: Option<RobotStatus>, new: RobotStatus) -> Vec<SawyerEvent> {
    let Some(old) = old else {
        return vec![SawyerEvent::Connected(new)];
    };
    let mut out = Vec::new();
    if !old.stopped && new.stopped {
        out.push(SawyerEvent::Stopped {
            button: new.estop_button,
            source: new.estop_source,
        });
    }
    if old.estop_button != new.estop_button {
        out.push(SawyerEvent::EstopButton(new.estop_button));
    }
    if !old.error && new.error {
        out.push(SawyerEvent::ErrorRaised {
            source: new.estop_source,
        });
    }
    if old.enabled != new.enabled {
        out.push(if new.enabled {
            SawyerEvent::Enabled
        } else {
            SawyerEvent::Disabled
        });
    }
    if old.stopped && !new.stopped {
        out.push(SawyerEvent::StopCleared);
    }
    if old.error && !new.error {
        out.push(SawyerEvent::ErrorCleared);
    }
    out
}
