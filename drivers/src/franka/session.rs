//! The bridge's FCI client protocol without I/O: a state machine fed with the robot's bytes and
//! the time, `(bytes, now)`, that yields the bytes to send, events and its next timeout
//! (quinn-proto style: [`ClientSession::handle_tcp`], [`ClientSession::handle_udp`],
//! [`ClientSession::handle_timeout`], [`ClientSession::poll_transmit_tcp`],
//! [`ClientSession::poll_transmit_udp`], [`ClientSession::poll_event`],
//! [`ClientSession::poll_timeout`]).
//!
//! The session runs libfranka's sequence: Connect (→ IncompatibleLibraryVersion or Success),
//! the first state, GetRobotModel on v10, then per motion Move (MotionStarted), the wait until
//! the state shows the motion, one command per fresh state echoing its `message_id` (shaped
//! like libfranka's `Robot::control`), the finished flag repeated until the state shows idle,
//! and the second Move response; a state that leaves the motion (reflex, stop) reads the Move
//! response as [`ClientError::MotionAborted`].
//!
//! The blocking [`super::Client`] is a shell over the same session: it owns the sockets and the
//! blocking waits, the session owns every byte's meaning (request ids, framing, parked
//! responses, state acceptance and loss accounting, command shaping and encoding). The
//! per-cycle path ([`ClientSession::accept_state`], [`ClientSession::command`]) allocates
//! nothing.

use std::collections::{BTreeMap, VecDeque};

use protocol::fci::{
    COMMAND_MAX_SIZE, ConnectRequest, ConnectStatus, ControllerMode, Errors, FciError,
    GetRobotModelStatus, Header, MotionGeneratorMode, MoveRequest, MoveStatus, Request, Response,
    RobotCommand, RobotMode, RobotState, TcpFramer, Version,
};

use super::physics::Joints;
use super::rate_limit::{TorqueShaping, first_non_finite};

/// Errors of the FCI client.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// Socket error.
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
    /// Nothing arrived in time.
    #[error("timeout waiting for {0}")]
    Timeout(&'static str),
    /// Bytes from the robot that do not decode.
    #[error("protocol: {0}")]
    Protocol(#[from] FciError),
    /// The robot speaks another version.
    #[error("incompatible library version (server version: {server}, library version: {library})")]
    IncompatibleVersion {
        /// The robot's version.
        server: u16,
        /// Ours.
        library: u16,
    },
    /// The robot rejected a command.
    #[error("{command} rejected: {status}")]
    Rejected {
        /// Which command.
        command: &'static str,
        /// The status name.
        status: &'static str,
    },
    /// The motion was aborted (reflex, stop, communication loss).
    #[error("motion aborted ({status}): {}", .errors.join(", "))]
    MotionAborted {
        /// The Move response status name.
        status: &'static str,
        /// Names of the `reflex_reason` bits (libfranka `last_motion_errors`).
        errors: Vec<String>,
    },
    /// A commanded torque was NaN or infinite; nothing was sent.
    #[error("non-finite torque on joint {joint}")]
    NonFinite {
        /// Joint index 0..6.
        joint: usize,
    },
    /// The robot closed the connection.
    #[error("robot closed the connection")]
    Closed,
    /// An unexpected reply.
    #[error("unexpected response: {0}")]
    Unexpected(String),
}

/// Names of the bits set in `e`.
pub fn error_names(e: Errors) -> Vec<String> {
    e.names().map(str::to_owned).collect()
}

/// Bins of the latency histogram: 10 µs each up to 2 ms, then overflow.
pub const LATENCY_BINS: usize = 200;
/// Width of one histogram bin, µs.
pub const LATENCY_BIN_US: u64 = 10;

/// Counters of the real-time loop (fixed size: updating them allocates nothing).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LoopStats {
    /// State datagrams received during motions.
    pub states_received: u64,
    /// States never received: gaps in message_id.
    pub states_lost: u64,
    /// States received but superseded by a newer one before we answered.
    pub states_skipped: u64,
    /// Datagrams that arrived after a newer one (reordered; not counted as lost).
    pub states_out_of_order: u64,
    /// Datagrams received twice.
    pub states_duplicate: u64,
    /// Commands sent.
    pub commands_sent: u64,
    /// Commands sent later than `late_threshold` after their state arrived.
    pub commands_late: u64,
    /// First and last message_id seen in the motions.
    pub first_id: u64,
    /// Last message_id seen.
    pub last_id: u64,
    /// State-to-command latency histogram (10 µs bins, last bin = overflow).
    #[serde(skip, default = "empty_hist")]
    pub latency_hist: [u32; LATENCY_BINS + 1],
    /// Largest state-to-command latency, µs.
    pub latency_max_us: u64,
}

fn empty_hist() -> [u32; LATENCY_BINS + 1] {
    [0; LATENCY_BINS + 1]
}

impl Default for LoopStats {
    fn default() -> Self {
        Self {
            states_received: 0,
            states_lost: 0,
            states_skipped: 0,
            states_out_of_order: 0,
            states_duplicate: 0,
            commands_sent: 0,
            commands_late: 0,
            first_id: 0,
            last_id: 0,
            latency_hist: empty_hist(),
            latency_max_us: 0,
        }
    }
}

impl LoopStats {
    /// Latency percentile `p` in [0, 1], µs (bin upper edge; overflow reports the maximum).
    pub fn latency_percentile_us(&self, p: f64) -> u64 {
        let total: u64 = self.latency_hist.iter().map(|c| u64::from(*c)).sum();
        if total == 0 {
            return 0;
        }
        let target = ((total as f64) * p).ceil().max(1.0) as u64;
        let mut acc = 0;
        for (i, c) in self.latency_hist.iter().enumerate() {
            acc += u64::from(*c);
            if acc >= target {
                return if i == LATENCY_BINS {
                    self.latency_max_us
                } else {
                    (i as u64 + 1) * LATENCY_BIN_US
                };
            }
        }
        self.latency_max_us
    }

    /// Counts one state-to-command latency of `ns`.
    pub(crate) fn record_latency_ns(&mut self, ns: u64) {
        let us = ns / 1000;
        let bin = ((us / LATENCY_BIN_US) as usize).min(LATENCY_BINS);
        if let Some(b) = self.latency_hist.get_mut(bin) {
            *b = b.saturating_add(1);
        }
        self.latency_max_us = self.latency_max_us.max(us);
    }
}

/// Largest TCP message accepted from the robot (a URDF is ≈ 100 kB).
pub const MAX_TCP_MESSAGE: usize = 64 * 1024 * 1024;
/// Responses kept for later requests while waiting for another one.
const MAX_PARKED: usize = 64;
/// Most finished-flag commands sent before waiting for the Move response anyway.
const MAX_FINISH_COMMANDS: u32 = 200;

/// Timing and shaping of a session (times in ns).
#[derive(Debug, Clone, PartialEq)]
pub struct SessionConfig {
    /// Wait for a TCP response (ns).
    pub tcp_timeout_ns: u64,
    /// Wait for a state datagram (ns; libfranka: 1 s).
    pub udp_timeout_ns: u64,
    /// Wait for the second Move response after a motion ended (ns).
    pub move_response_timeout_ns: u64,
    /// Torque shaping (libfranka defaults: rate limit on, 100 Hz low-pass).
    pub shaping: TorqueShaping,
    /// A command sent later than this after its state counts as late (ns).
    pub late_threshold_ns: u64,
}

impl Default for SessionConfig {
    fn default() -> Self {
        Self::from(&super::ClientConfig::default())
    }
}

impl From<&super::ClientConfig> for SessionConfig {
    fn from(c: &super::ClientConfig) -> Self {
        let ns = |d: std::time::Duration| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        Self {
            tcp_timeout_ns: ns(c.tcp_timeout),
            udp_timeout_ns: ns(c.udp_timeout),
            move_response_timeout_ns: ns(c.move_response_timeout),
            shaping: c.shaping,
            late_threshold_ns: ns(c.late_threshold),
        }
    }
}

/// What the session reports.
#[derive(Debug)]
pub enum SessionEvent {
    /// Connected and idle: the first state arrived (and, on v10, the URDF).
    Connected,
    /// The motion started: the state shows it; answer every fresh state from now on.
    MotionStarted,
    /// The motion ended: `Ok` after a requested finish (Move Success), else why.
    MotionEnded(Result<(), ClientError>),
    /// The response to [`ClientSession::execute`].
    Response(Response),
    /// The session failed (no reply, undecodable bytes, a refused request).
    Failed(ClientError),
}

/// Where the session is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Created; [`ClientSession::connect`] not called yet.
    New,
    /// Connect sent (id), until the deadline.
    Connecting {
        /// Request id.
        id: u32,
        /// Deadline (ns).
        deadline_ns: u64,
    },
    /// Waiting for the first state.
    FirstState {
        /// Deadline (ns).
        deadline_ns: u64,
    },
    /// GetRobotModel sent (v10).
    FetchingModel {
        /// Request id.
        id: u32,
        /// Deadline (ns).
        deadline_ns: u64,
    },
    /// Connected, no motion.
    Idle,
    /// A request outside a motion (a setter, AutomaticErrorRecovery) is outstanding.
    Executing {
        /// Request id.
        id: u32,
        /// Deadline (ns).
        deadline_ns: u64,
    },
    /// Move sent, waiting for MotionStarted.
    MoveRequested {
        /// Move id.
        id: u32,
        /// Deadline (ns).
        deadline_ns: u64,
    },
    /// MotionStarted received, waiting until the state shows the motion.
    AwaitMotion {
        /// Move id.
        id: u32,
        /// Deadline (ns).
        deadline_ns: u64,
    },
    /// In the motion: every fresh state is answered.
    Motion {
        /// Move id.
        id: u32,
    },
    /// The finished flag was sent; repeated until the state shows idle.
    Finishing {
        /// Move id.
        id: u32,
        /// Finished commands sent.
        sent: u32,
    },
    /// Waiting for the second Move response.
    MoveResponse {
        /// Move id.
        id: u32,
        /// Deadline (ns).
        deadline_ns: u64,
        /// The motion was aborted by the robot (else finished on request).
        aborted: bool,
    },
    /// Failed; nothing more happens.
    Failed,
}

/// The FCI client protocol state; see the module docs.
#[derive(Debug)]
pub struct ClientSession {
    version: Version,
    config: SessionConfig,
    framer: TcpFramer,
    parked: BTreeMap<u32, (Header, Vec<u8>)>,
    next_id: u32,
    urdf: Option<String>,
    state: RobotState,
    /// Decode target of each datagram; swapped with `state` when newer.
    spare: RobotState,
    have_state: bool,
    tx: [u8; COMMAND_MAX_SIZE],
    stats: LoopStats,
    /// Bit i set: state `newest − i` was received (for loss accounting of late arrivals).
    recent: u64,
    phase: Phase,
    motion_generator_mode: MotionGeneratorMode,
    /// A state of the motion not answered yet.
    fresh: bool,
    /// When the newest state arrived (ns).
    state_time_ns: u64,
    /// When a state last arrived (ns), for the UDP timeout.
    last_state_ns: u64,
    transmit_tcp: VecDeque<Vec<u8>>,
    transmit_udp: VecDeque<Vec<u8>>,
    events: VecDeque<SessionEvent>,
}

/// Decodes a response the way libfranka accepts it: a fixed-size response may be longer than
/// its fields (libfranka only rejects a shorter one), and the trailing bytes are ignored.
/// franka-sim 1.1.7 pads every status-only reply to 4 bytes (`struct.pack("<B3x", ...)`).
pub fn decode_response(version: Version, message: &[u8]) -> Result<(Header, Response), FciError> {
    let strict = Response::decode(version, message);
    let Err(FciError::WrongSize { .. }) = strict else {
        return strict;
    };
    let header = Header::decode(message)?;
    let kind = protocol::fci::CommandKind::from_id(version, header.command)?;
    let fixed = kind.response_payload_len();
    match message.get(Header::LEN..Header::LEN + fixed) {
        Some(payload) if !kind.has_variable_response() => {
            Ok((header, Response::decode_payload(version, kind, payload, 0)?))
        }
        _ => strict,
    }
}

/// True when `s` shows the torque-control motion of generator mode `mg`.
fn shows_motion(s: &RobotState, mg: MotionGeneratorMode) -> bool {
    s.robot_mode == RobotMode::Move
        && s.motion_generator_mode == mg
        && s.controller_mode == ControllerMode::ExternalController
}

impl ClientSession {
    /// A session speaking `version`.
    pub fn new(version: Version, config: SessionConfig) -> Self {
        Self {
            version,
            config,
            framer: TcpFramer::new(MAX_TCP_MESSAGE),
            parked: BTreeMap::new(),
            next_id: 0,
            urdf: None,
            state: RobotState::default(),
            spare: RobotState::default(),
            have_state: false,
            tx: [0; COMMAND_MAX_SIZE],
            stats: LoopStats::default(),
            recent: 0,
            phase: Phase::New,
            motion_generator_mode: MotionGeneratorMode::Idle,
            fresh: false,
            state_time_ns: 0,
            last_state_ns: 0,
            transmit_tcp: VecDeque::new(),
            transmit_udp: VecDeque::new(),
            events: VecDeque::new(),
        }
    }

    /// The version spoken.
    pub fn version(&self) -> Version {
        self.version
    }

    /// The configuration.
    pub fn config(&self) -> &SessionConfig {
        &self.config
    }

    /// Where the session is.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The URDF the robot sent (v10), if any.
    pub fn urdf(&self) -> Option<&str> {
        self.urdf.as_deref()
    }

    /// The newest state accepted.
    pub fn state(&self) -> &RobotState {
        &self.state
    }

    /// Loop statistics so far.
    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }

    /// Resets the loop statistics.
    pub fn reset_stats(&mut self) {
        self.stats = LoopStats::default();
    }

    /// Mutable loop statistics (the shell's latency bookkeeping).
    pub fn stats_mut(&mut self) -> &mut LoopStats {
        &mut self.stats
    }

    // -------------------------------------------------------------------------------------
    // Building blocks (shared with the blocking client)

    /// Encodes `request` with the next command id. Returns the id and the message.
    pub fn encode_request(&mut self, request: &Request) -> Result<(u32, Vec<u8>), ClientError> {
        let id = self.next_id;
        self.next_id = self.next_id.wrapping_add(1);
        Ok((id, request.to_vec(self.version, id)?))
    }

    /// Appends TCP bytes from the robot; returns how many fit (the rest: call again after
    /// taking messages).
    pub fn push_tcp(&mut self, bytes: &[u8]) -> usize {
        self.framer.push(bytes)
    }

    /// The response to `command_id` if it arrived: framed messages for other ids are parked
    /// (at most 64). `on_message` sees every message framed (the shell's wire tap).
    pub fn take_response(
        &mut self,
        command_id: u32,
        mut on_message: impl FnMut(&[u8]),
    ) -> Result<Option<(Header, Vec<u8>)>, FciError> {
        if let Some(m) = self.parked.remove(&command_id) {
            return Ok(Some(m));
        }
        while let Some(m) = self.framer.next_message()? {
            on_message(m.bytes);
            let msg = (m.header, m.bytes.to_vec());
            if msg.0.command_id == command_id {
                return Ok(Some(msg));
            }
            if self.parked.len() < MAX_PARKED {
                self.parked.insert(msg.0.command_id, msg);
            }
        }
        Ok(None)
    }

    /// Decodes a state datagram; keeps it if newer than the current state. Returns true if
    /// kept. With `counting`, updates the loss accounting (gaps in `message_id`, late and
    /// duplicate arrivals). Allocation-free.
    pub fn accept_state(&mut self, bytes: &[u8], counting: bool) -> Result<bool, FciError> {
        // Decoded in place into the spare state (no copy of the ~2.5 kB struct); on an error
        // only the spare holds partial values.
        self.spare.decode_into(self.version, bytes)?;
        let id = self.spare.message_id;
        if self.have_state && id <= self.state.message_id {
            if counting {
                // Late arrival: if it fills a gap counted as lost, it was not lost after all.
                let age = self.state.message_id - id;
                if age < 64 && self.recent & (1u64 << age) == 0 {
                    self.recent |= 1u64 << age;
                    self.stats.states_lost = self.stats.states_lost.saturating_sub(1);
                    self.stats.states_out_of_order += 1;
                } else {
                    self.stats.states_duplicate += 1;
                }
            }
            return Ok(false);
        }
        if counting {
            self.stats.states_received += 1;
            if self.stats.first_id == 0 {
                self.stats.first_id = id;
                self.recent = 1;
            } else if self.have_state {
                let delta = id - self.state.message_id;
                self.stats.states_lost += delta - 1;
                self.recent = if delta >= 64 { 0 } else { self.recent << delta };
                self.recent |= 1;
            }
            self.stats.last_id = id;
        }
        std::mem::swap(&mut self.state, &mut self.spare);
        self.have_state = true;
        Ok(true)
    }

    /// Counts `n` states superseded before they were answered.
    pub fn count_skipped(&mut self, n: u64) {
        self.stats.states_skipped += n;
    }

    /// Marks the start of the motion's loss accounting (the first counted state).
    pub fn begin_motion_accounting(&mut self) {
        self.stats.first_id = 0;
    }

    /// The command answering the newest state: `tau` shaped (low-pass, rate limit against
    /// `tau_J_d`), with the finished flag when `finished`, encoded. Allocation-free.
    pub fn command(&mut self, tau: &Joints, finished: bool) -> Result<&[u8], ClientError> {
        if let Some(joint) = first_non_finite(tau) {
            return Err(ClientError::NonFinite { joint });
        }
        let shaped = self.config.shaping.apply(tau, &self.state.tau_j_d);
        if let Some(joint) = first_non_finite(&shaped) {
            return Err(ClientError::NonFinite { joint });
        }
        let mut cmd = RobotCommand::torques(self.state.message_id, shaped);
        if self.version.has_torque_command_finished() {
            cmd.control.torque_command_finished = finished;
        } else {
            cmd.motion.motion_generation_finished = finished;
        }
        let n = cmd.encode_into(self.version, &mut self.tx)?;
        Ok(self.tx.get(..n).unwrap_or(&[]))
    }

    /// Counts one command sent `latency_ns` after its state arrived.
    pub fn count_command(&mut self, latency_ns: u64) {
        let st = &mut self.stats;
        st.commands_sent += 1;
        if latency_ns > self.config.late_threshold_ns {
            st.commands_late += 1;
        }
        st.record_latency_ns(latency_ns);
    }

    /// The Move response `bytes` of an ended motion as its outcome (`aborted`: the robot
    /// left the motion by itself).
    pub fn move_outcome(&self, bytes: &[u8], aborted: bool) -> Result<(), ClientError> {
        let errors = || error_names(self.state.reflex_reason);
        match decode_response(self.version, bytes)?.1 {
            Response::Move(MoveStatus::Success) if !aborted => Ok(()),
            Response::Move(s) => Err(ClientError::MotionAborted {
                status: s.name(),
                errors: errors(),
            }),
            other => Err(ClientError::Unexpected(format!("{other:?}"))),
        }
    }

    // -------------------------------------------------------------------------------------
    // The event-driven session

    /// Starts the connection at `now_ns`: sends Connect announcing `udp_port`.
    pub fn connect(&mut self, now_ns: u64, udp_port: u16) {
        let request = Request::Connect(ConnectRequest {
            version: self.version.as_u16(),
            udp_port,
        });
        match self.encode_request(&request) {
            Ok((id, bytes)) => {
                self.transmit_tcp.push_back(bytes);
                self.phase = Phase::Connecting {
                    id,
                    deadline_ns: now_ns.saturating_add(self.config.tcp_timeout_ns),
                };
            }
            Err(e) => self.fail(e),
        }
    }

    /// Requests torque control at `now_ns` (Move with the external controller: v5 with the
    /// joint-velocity generator and dq_c = 0, v10 with motion generator None). Only when
    /// [`Phase::Idle`]; else an error.
    pub fn start_torque_control(&mut self, now_ns: u64) -> Result<(), ClientError> {
        if self.phase != Phase::Idle {
            return Err(ClientError::Unexpected(format!(
                "Move requested in phase {:?}",
                self.phase
            )));
        }
        let request = MoveRequest::torque_control(self.version);
        let (id, bytes) = self.encode_request(&Request::Move(request))?;
        self.motion_generator_mode = request.motion_generator_mode.state_mode();
        self.transmit_tcp.push_back(bytes);
        self.phase = Phase::MoveRequested {
            id,
            deadline_ns: now_ns.saturating_add(self.config.tcp_timeout_ns),
        };
        Ok(())
    }

    /// Sends `request` (not Connect, not Move) at `now_ns`; its response comes as
    /// [`SessionEvent::Response`]. Only when [`Phase::Idle`].
    pub fn execute(&mut self, now_ns: u64, request: &Request) -> Result<u32, ClientError> {
        if self.phase != Phase::Idle || matches!(request, Request::Connect(_) | Request::Move(_)) {
            return Err(ClientError::Unexpected(format!(
                "{request:?} requested in phase {:?}",
                self.phase
            )));
        }
        let (id, bytes) = self.encode_request(request)?;
        self.transmit_tcp.push_back(bytes);
        self.phase = Phase::Executing {
            id,
            deadline_ns: now_ns.saturating_add(self.config.tcp_timeout_ns),
        };
        Ok(id)
    }

    /// TCP bytes from the robot at `now_ns`.
    pub fn handle_tcp(&mut self, now_ns: u64, mut bytes: &[u8]) {
        while !bytes.is_empty() {
            let took = self.push_tcp(bytes);
            bytes = bytes.get(took..).unwrap_or(&[]);
            self.process_tcp(now_ns);
            if took == 0 {
                break;
            }
        }
        self.process_tcp(now_ns);
    }

    fn waiting_for(&self) -> Option<u32> {
        match self.phase {
            Phase::Connecting { id, .. }
            | Phase::FetchingModel { id, .. }
            | Phase::Executing { id, .. }
            | Phase::MoveRequested { id, .. }
            | Phase::AwaitMotion { id, .. }
            | Phase::Motion { id }
            | Phase::Finishing { id, .. }
            | Phase::MoveResponse { id, .. } => Some(id),
            _ => None,
        }
    }

    fn process_tcp(&mut self, now_ns: u64) {
        // During the motion the Move response is read once the state shows the motion's end
        // (as libfranka does), so its errors are the ones the robot reported with it.
        if matches!(
            self.phase,
            Phase::AwaitMotion { .. } | Phase::Motion { .. } | Phase::Finishing { .. }
        ) {
            return;
        }
        loop {
            let Some(id) = self.waiting_for() else {
                // Nothing awaited: park what arrives (bounded).
                if let Err(e) = self.take_response(u32::MAX, |_| {}) {
                    self.fail(e.into());
                }
                return;
            };
            let msg = match self.take_response(id, |_| {}) {
                Ok(Some((_, m))) => m,
                Ok(None) => return,
                Err(e) => return self.fail(e.into()),
            };
            self.on_response(now_ns, &msg);
        }
    }

    fn on_response(&mut self, now_ns: u64, msg: &[u8]) {
        let response = match decode_response(self.version, msg) {
            Ok((_, r)) => r,
            Err(e) => return self.fail(e.into()),
        };
        match self.phase {
            Phase::Connecting { .. } => match response {
                Response::Connect(c) => match c.status {
                    ConnectStatus::Success => {
                        self.phase = Phase::FirstState {
                            deadline_ns: now_ns.saturating_add(self.config.udp_timeout_ns),
                        };
                    }
                    ConnectStatus::IncompatibleLibraryVersion => {
                        self.fail(ClientError::IncompatibleVersion {
                            server: c.version,
                            library: self.version.as_u16(),
                        });
                    }
                },
                other => self.fail(ClientError::Unexpected(format!("{other:?}"))),
            },
            Phase::FetchingModel { .. } => match response {
                Response::GetRobotModel(m) if m.status == GetRobotModelStatus::Success => {
                    self.urdf = Some(m.urdf);
                    self.phase = Phase::Idle;
                    self.events.push_back(SessionEvent::Connected);
                }
                Response::GetRobotModel(m) => self.fail(ClientError::Rejected {
                    command: "GetRobotModel",
                    status: m.status.name(),
                }),
                other => self.fail(ClientError::Unexpected(format!("{other:?}"))),
            },
            Phase::MoveRequested { id, .. } => match response {
                Response::Move(MoveStatus::MotionStarted) => {
                    self.phase = Phase::AwaitMotion {
                        id,
                        deadline_ns: now_ns.saturating_add(self.config.udp_timeout_ns),
                    };
                    // The newest state may show the motion already.
                    self.check_motion_shown(now_ns);
                }
                Response::Move(s) => {
                    self.phase = Phase::Idle;
                    self.events
                        .push_back(SessionEvent::MotionEnded(Err(ClientError::Rejected {
                            command: "Move",
                            status: s.name(),
                        })));
                }
                other => self.fail(ClientError::Unexpected(format!("{other:?}"))),
            },
            Phase::MoveResponse { aborted, .. } => {
                self.end_motion(self.move_outcome(msg, aborted));
            }
            Phase::Executing { .. } => {
                self.phase = Phase::Idle;
                self.events.push_back(SessionEvent::Response(response));
            }
            Phase::AwaitMotion { .. }
            | Phase::Motion { .. }
            | Phase::Finishing { .. }
            | Phase::New
            | Phase::FirstState { .. }
            | Phase::Idle
            | Phase::Failed => {}
        }
    }

    fn end_motion(&mut self, outcome: Result<(), ClientError>) {
        self.phase = Phase::Idle;
        self.fresh = false;
        self.events.push_back(SessionEvent::MotionEnded(outcome));
    }

    fn fail(&mut self, e: ClientError) {
        self.phase = Phase::Failed;
        self.fresh = false;
        self.events.push_back(SessionEvent::Failed(e));
    }

    fn check_motion_shown(&mut self, now_ns: u64) {
        let Phase::AwaitMotion { id, .. } = self.phase else {
            return;
        };
        if shows_motion(&self.state, self.motion_generator_mode) {
            self.phase = Phase::Motion { id };
            self.begin_motion_accounting();
            self.fresh = true;
            self.state_time_ns = now_ns;
            self.events.push_back(SessionEvent::MotionStarted);
        } else if self.state.robot_mode == RobotMode::Reflex {
            self.wait_move_response(now_ns, id, true);
        }
    }

    fn wait_move_response(&mut self, now_ns: u64, id: u32, aborted: bool) {
        self.fresh = false;
        self.phase = Phase::MoveResponse {
            id,
            deadline_ns: now_ns.saturating_add(self.config.move_response_timeout_ns),
            aborted,
        };
        // It may be parked already.
        self.process_tcp(now_ns);
    }

    /// A UDP datagram from the robot at `now_ns`.
    pub fn handle_udp(&mut self, now_ns: u64, bytes: &[u8]) {
        let counting = matches!(self.phase, Phase::Motion { .. } | Phase::Finishing { .. });
        let kept = match self.accept_state(bytes, counting) {
            Ok(k) => k,
            Err(e) => return self.fail(e.into()),
        };
        if !kept {
            return;
        }
        self.last_state_ns = now_ns;
        match self.phase {
            Phase::FirstState { .. } => {
                if self.version == Version::V10 {
                    match self.encode_request(&Request::GetRobotModel) {
                        Ok((id, b)) => {
                            self.transmit_tcp.push_back(b);
                            self.phase = Phase::FetchingModel {
                                id,
                                deadline_ns: now_ns.saturating_add(self.config.tcp_timeout_ns),
                            };
                        }
                        Err(e) => self.fail(e),
                    }
                } else {
                    self.phase = Phase::Idle;
                    self.events.push_back(SessionEvent::Connected);
                }
            }
            Phase::AwaitMotion { .. } => self.check_motion_shown(now_ns),
            Phase::Motion { id } => {
                if self.fresh {
                    // Superseded before it was answered.
                    self.stats.states_skipped += 1;
                }
                self.fresh = true;
                self.state_time_ns = now_ns;
                if !shows_motion(&self.state, self.motion_generator_mode) {
                    self.wait_move_response(now_ns, id, true);
                }
            }
            Phase::Finishing { id, sent } => {
                self.state_time_ns = now_ns;
                if self.state.robot_mode != RobotMode::Move || sent >= MAX_FINISH_COMMANDS {
                    self.wait_move_response(now_ns, id, false);
                } else {
                    // Repeat the finished flag with the robot's last desired torque.
                    let tau = self.state.tau_j_d;
                    match self.command(&tau, true) {
                        Ok(d) => {
                            let d = d.to_vec();
                            self.transmit_udp.push_back(d);
                            self.count_command(0);
                            self.phase = Phase::Finishing { id, sent: sent + 1 };
                        }
                        Err(e) => self.fail(e),
                    }
                }
            }
            _ => {}
        }
    }

    /// The fresh state of the motion to answer, once (like `TorqueControl::recv_state`).
    pub fn take_fresh_state(&mut self) -> Option<&RobotState> {
        if !matches!(self.phase, Phase::Motion { .. }) || !self.fresh {
            return None;
        }
        self.fresh = false;
        Some(&self.state)
    }

    /// Answers the state taken last with `tau` at `now_ns` (queued for
    /// [`ClientSession::poll_transmit_udp`]); with `finish`, the motion's last command (the
    /// session then repeats the finished flag until the state shows idle).
    pub fn send_torques(
        &mut self,
        now_ns: u64,
        tau: &Joints,
        finish: bool,
    ) -> Result<(), ClientError> {
        let Phase::Motion { id } = self.phase else {
            return Err(ClientError::Unexpected(format!(
                "torques sent in phase {:?}",
                self.phase
            )));
        };
        let d = self.command(tau, finish)?.to_vec();
        self.transmit_udp.push_back(d);
        let latency = now_ns.saturating_sub(self.state_time_ns);
        self.count_command(latency);
        if finish {
            self.phase = Phase::Finishing { id, sent: 1 };
        }
        Ok(())
    }

    /// Time-outs due by `now_ns`.
    pub fn handle_timeout(&mut self, now_ns: u64) {
        let Some(t) = self.poll_timeout() else {
            return;
        };
        if now_ns < t {
            return;
        }
        match self.phase {
            Phase::Connecting { .. } => self.fail(ClientError::Timeout("Connect response")),
            Phase::FirstState { .. } => self.fail(ClientError::Timeout("robot state (UDP)")),
            Phase::FetchingModel { .. } => {
                self.fail(ClientError::Timeout("GetRobotModel response"));
            }
            Phase::MoveRequested { .. } => self.fail(ClientError::Timeout("Move response")),
            Phase::Executing { .. } => self.fail(ClientError::Timeout("response")),
            Phase::AwaitMotion { id, .. } => self.wait_move_response(now_ns, id, true),
            Phase::Motion { .. } | Phase::Finishing { .. } => {
                self.fresh = false;
                self.phase = Phase::Idle;
                self.events
                    .push_back(SessionEvent::MotionEnded(Err(ClientError::Timeout(
                        "robot state (UDP)",
                    ))));
            }
            Phase::MoveResponse { .. } => {
                let errors = error_names(self.state.reflex_reason);
                self.end_motion(Err(ClientError::MotionAborted {
                    status: "no Move response",
                    errors,
                }));
            }
            Phase::New | Phase::Idle | Phase::Failed => {}
        }
    }

    /// When [`ClientSession::handle_timeout`] must be called next, if anything is awaited.
    pub fn poll_timeout(&self) -> Option<u64> {
        match self.phase {
            Phase::Connecting { deadline_ns, .. }
            | Phase::FirstState { deadline_ns }
            | Phase::FetchingModel { deadline_ns, .. }
            | Phase::Executing { deadline_ns, .. }
            | Phase::MoveRequested { deadline_ns, .. }
            | Phase::AwaitMotion { deadline_ns, .. }
            | Phase::MoveResponse { deadline_ns, .. } => Some(deadline_ns),
            Phase::Motion { .. } | Phase::Finishing { .. } => Some(
                self.last_state_ns
                    .saturating_add(self.config.udp_timeout_ns),
            ),
            Phase::New | Phase::Idle | Phase::Failed => None,
        }
    }

    /// The next TCP message to send.
    pub fn poll_transmit_tcp(&mut self) -> Option<Vec<u8>> {
        self.transmit_tcp.pop_front()
    }

    /// The next UDP datagram to send.
    pub fn poll_transmit_udp(&mut self) -> Option<Vec<u8>> {
        self.transmit_udp.pop_front()
    }

    /// The next event.
    pub fn poll_event(&mut self) -> Option<SessionEvent> {
        self.events.pop_front()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::franka::physics::{Q_READY, SimpleJointPhysics};
    use crate::franka::robot_core::RobotCore;
    use protocol::fci::{ConnectResponse, STATE_MAX_SIZE};

    const MS: u64 = 1_000_000;

    /// The session against the emulator's robot core, lock-stepped in memory: connect, one
    /// motion of 100 cycles, finish.
    #[test]
    fn a_session_runs_a_motion_against_the_robot_core() {
        let version = Version::V5;
        let mut core = RobotCore::new(version, Box::new(SimpleJointPhysics::new(Q_READY)));
        let mut s = ClientSession::new(version, SessionConfig::default());
        let mut now = 0;
        s.connect(now, 4000);
        let mut framer = TcpFramer::new(4096);
        let mut to_robot = |s: &mut ClientSession, core: &mut RobotCore, now: u64| {
            while let Some(b) = s.poll_transmit_tcp() {
                framer.push(&b);
                while let Some(m) = framer.next_message().unwrap() {
                    let id = m.header.command_id;
                    let bytes = m.bytes.to_vec();
                    let (_, req) = Request::decode(version, &bytes).unwrap();
                    let resp = match req {
                        Request::Connect(_) => Some(Response::Connect(ConnectResponse {
                            status: ConnectStatus::Success,
                            version: 5,
                        })),
                        r => core.handle(id, &r),
                    };
                    if let Some(r) = resp {
                        s.handle_tcp(now, &r.to_vec(version, id).unwrap());
                    }
                }
            }
        };
        let mut tx = [0u8; STATE_MAX_SIZE];
        let mut events = Vec::new();
        let mut command: Option<RobotCommand> = None;
        let mut answered = 0;
        for _ in 0..400 {
            now += MS;
            to_robot(&mut s, &mut core, now);
            if let Some((id, r)) = core.tick(command.take().as_ref()) {
                s.handle_tcp(now, &r.to_vec(version, id).unwrap());
            }
            let n = core.state().encode(version, &mut tx).unwrap();
            s.handle_udp(now + 50_000, &tx[..n]);
            while let Some(e) = s.poll_event() {
                if matches!(e, SessionEvent::Connected) {
                    s.start_torque_control(now).unwrap();
                }
                events.push(format!("{e:?}"));
            }
            if s.take_fresh_state().is_some() {
                answered += 1;
                s.send_torques(now + 100_000, &[0.0; 7], answered == 100)
                    .unwrap();
            }
            while let Some(d) = s.poll_transmit_udp() {
                command = Some(RobotCommand::decode(version, &d).unwrap());
            }
        }
        assert_eq!(
            events,
            ["Connected", "MotionStarted", "MotionEnded(Ok(()))"],
            "{:?}",
            s.phase()
        );
        assert_eq!(s.phase(), Phase::Idle);
        assert_eq!(answered, 100);
        assert_eq!(s.stats().states_lost, 0);
        // The finished flag rides on the 100th command; the next state shows idle, so it is
        // not repeated.
        assert_eq!(s.stats().commands_sent, 100);
    }

    /// A stall of the state stream longer than the robot's 20 missed commands: the robot
    /// reflexes and the session reports the Move response as an abort with the reflex's name.
    #[test]
    fn a_state_stall_is_a_reflex_and_the_session_reports_the_abort() {
        let version = Version::V5;
        let mut core = RobotCore::new(version, Box::new(SimpleJointPhysics::new(Q_READY)));
        let mut s = ClientSession::new(version, SessionConfig::default());
        s.connect(0, 4000);
        let mut framer = TcpFramer::new(4096);
        let mut tx = [0u8; STATE_MAX_SIZE];
        let mut command: Option<RobotCommand> = None;
        let mut ended = None;
        for k in 1..400u64 {
            let now = k * MS;
            while let Some(b) = s.poll_transmit_tcp() {
                framer.push(&b);
                while let Some(m) = framer.next_message().unwrap() {
                    let id = m.header.command_id;
                    let (_, req) = Request::decode(version, m.bytes).unwrap();
                    let resp = match req {
                        Request::Connect(_) => Some(Response::Connect(ConnectResponse {
                            status: ConnectStatus::Success,
                            version: 5,
                        })),
                        r => core.handle(id, &r),
                    };
                    if let Some(r) = resp {
                        s.handle_tcp(now, &r.to_vec(version, id).unwrap());
                    }
                }
            }
            if let Some((id, r)) = core.tick(command.take().as_ref()) {
                s.handle_tcp(now, &r.to_vec(version, id).unwrap());
            }
            let n = core.state().encode(version, &mut tx).unwrap();
            // States 100..130 ms never arrive.
            if !(100..130).contains(&k) {
                s.handle_udp(now, &tx[..n]);
            }
            s.handle_timeout(now);
            while let Some(e) = s.poll_event() {
                match e {
                    SessionEvent::Connected => s.start_torque_control(now).unwrap(),
                    SessionEvent::MotionEnded(r) => ended = Some(r),
                    _ => {}
                }
            }
            if s.take_fresh_state().is_some() {
                s.send_torques(now, &[0.0; 7], false).unwrap();
            }
            while let Some(d) = s.poll_transmit_udp() {
                command = Some(RobotCommand::decode(version, &d).unwrap());
            }
        }
        match ended {
            Some(Err(ClientError::MotionAborted { status, errors })) => {
                assert_eq!(status, "ReflexAborted");
                assert_eq!(errors, ["communication_constraints_violation"]);
            }
            other => panic!("{other:?}"),
        }
    }

    proptest::proptest! {
        /// Hostile bytes on either wire, in any phase, never panic: they fail the session
        /// with a typed error or are ignored, and the TCP buffer stays bounded.
        #[test]
        fn hostile_bytes_fail_typed_and_never_panic(
            tcp in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..600),
            udp in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..3000),
            v10 in proptest::prelude::any::<bool>(),
            start in proptest::prelude::any::<bool>(),
        ) {
            let version = if v10 { Version::V10 } else { Version::V5 };
            let mut s = ClientSession::new(version, SessionConfig::default());
            s.connect(0, 4000);
            if start {
                // Pretend Connect succeeded and the first state came: Idle, then Move.
                let ok = Response::Connect(ConnectResponse {
                    status: ConnectStatus::Success,
                    version: version.as_u16(),
                })
                .to_vec(version, 0)
                .unwrap();
                s.handle_tcp(1, &ok);
            }
            s.handle_udp(2, &udp);
            s.handle_tcp(3, &tcp);
            s.handle_timeout(u64::MAX);
            while s.poll_event().is_some() {}
            proptest::prop_assert!(s.framer.buffered() <= MAX_TCP_MESSAGE);
            let _ = s.take_fresh_state();
        }
    }
}
