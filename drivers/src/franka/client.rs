//! The bridge's FCI client: TCP commands on port 1337 and, for torque control, a blocking
//! per-cycle API on a std `UdpSocket` for the real-time thread (no tokio on that path).
//!
//! After [`Client::start_torque_control`] the cycle `recv_state()` → user computes →
//! `send_torques(tau)` allocates nothing (proved by `drivers/tests/franka_noalloc.rs`).
//! Torques are shaped like libfranka's `Robot::control` (low-pass then rate limit, both against
//! `state.tau_J_d`) unless configured otherwise.

use std::io::{Read, Write};
use std::net::{IpAddr, Ipv4Addr, SocketAddr, TcpStream, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

use protocol::fci::{
    AutomaticErrorRecoveryStatus, ConnectRequest, ConnectStatus, ControllerMode,
    GetRobotModelStatus, Header, MotionGeneratorMode, MoveRequest, MoveStatus, Request, Response,
    RobotMode, RobotState, STATE_MAX_SIZE, SetCollisionBehaviorRequest, SetLoadRequest,
    SetterStatus, StopMoveStatus, Version,
};

use super::physics::{JOINTS, Joints};
use super::rate_limit::TorqueShaping;
pub use super::session::{ClientError, LATENCY_BIN_US, LATENCY_BINS, LoopStats, error_names};
use super::session::{ClientSession, SessionConfig, decode_response};
use crate::tap::{TapDirection, TapTransport, WireTap, tap_frame};

/// Which research-interface version to speak.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum VersionChoice {
    /// v5 (Panda, robot system >= 4.2.1).
    V5,
    /// v10 (FR3, robot system >= 5.9.0).
    V10,
    /// Try v10; on IncompatibleLibraryVersion reconnect with the robot's version (5 or 10).
    Auto,
}

/// Client settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClientConfig {
    /// Version to speak.
    pub version: VersionChoice,
    /// TCP connect/read timeout for commands (libfranka 0.21: 1 s; 0.9: 60 s).
    pub tcp_timeout: Duration,
    /// UDP receive timeout (libfranka: 1 s).
    pub udp_timeout: Duration,
    /// How to wait for the second Move response after a motion ended.
    pub move_response_timeout: Duration,
    /// Torque shaping (libfranka defaults: rate limit on, 100 Hz low-pass).
    pub shaping: TorqueShaping,
    /// A command sent later than this after its state counts as late.
    pub late_threshold: Duration,
}

impl Default for ClientConfig {
    fn default() -> Self {
        Self {
            version: VersionChoice::Auto,
            tcp_timeout: Duration::from_secs(5),
            udp_timeout: Duration::from_secs(1),
            move_response_timeout: Duration::from_secs(2),
            shaping: TorqueShaping::default(),
            late_threshold: Duration::from_micros(900),
        }
    }
}

/// A connection to the robot: the sockets and blocking waits around a
/// [`ClientSession`], which owns the protocol (ids, framing, state acceptance and loss
/// accounting, command shaping and encoding).
#[derive(Debug)]
pub struct Client {
    config: ClientConfig,
    session: ClientSession,
    robot_ip: IpAddr,
    tcp: TcpStream,
    udp: UdpSocket,
    udp_connected: bool,
    rx: [u8; STATE_MAX_SIZE + 1],
    urdf: Option<String>,
    tap: Option<WireTap>,
    tcp_peer: SocketAddr,
    udp_peer: Option<SocketAddr>,
}

impl Client {
    /// Connects to `robot` (`"ip"`, `"ip:port"`, or a socket address; default port 1337),
    /// waits for the first state, and on v10 fetches the robot model (URDF).
    pub fn connect(robot: &str, config: ClientConfig) -> Result<Self, ClientError> {
        Self::connect_with_tap(robot, config, None)
    }

    /// [`Client::connect`], copying every TCP message and UDP datagram, both ways, to `tap`.
    /// The per-cycle cost of a tap is one slot copy per datagram into its preallocated ring
    /// (no allocation; see [`crate::tap`]).
    pub fn connect_with_tap(
        robot: &str,
        config: ClientConfig,
        tap: Option<WireTap>,
    ) -> Result<Self, ClientError> {
        let addr = resolve(robot)?;
        match config.version {
            VersionChoice::V5 => Self::connect_version(addr, Version::V5, config, tap),
            VersionChoice::V10 => Self::connect_version(addr, Version::V10, config, tap),
            VersionChoice::Auto => {
                match Self::connect_version(addr, Version::V10, config.clone(), tap.clone()) {
                    Err(ClientError::IncompatibleVersion { server: 5, .. }) => {
                        Self::connect_version(addr, Version::V5, config, tap)
                    }
                    other => other,
                }
            }
        }
    }

    fn connect_version(
        addr: SocketAddr,
        version: Version,
        config: ClientConfig,
        tap: Option<WireTap>,
    ) -> Result<Self, ClientError> {
        let tcp = TcpStream::connect_timeout(&addr, config.tcp_timeout)?;
        tcp.set_nodelay(true)?;
        tcp.set_read_timeout(Some(config.tcp_timeout))?;
        tcp.set_write_timeout(Some(config.tcp_timeout))?;
        let local_ip = match tcp.local_addr()?.ip() {
            IpAddr::V4(_) => IpAddr::V4(Ipv4Addr::UNSPECIFIED),
            v6 => v6,
        };
        let udp = UdpSocket::bind((local_ip, 0))?;
        udp.set_read_timeout(Some(config.udp_timeout))?;
        let udp_port = udp.local_addr()?.port();
        let session = ClientSession::new(version, SessionConfig::from(&config));
        let mut client = Self {
            config,
            session,
            robot_ip: addr.ip(),
            tcp,
            udp,
            udp_connected: false,
            rx: [0; STATE_MAX_SIZE + 1],
            urdf: None,
            tap,
            tcp_peer: addr,
            udp_peer: None,
        };
        let id = client.send_raw(&Request::Connect(ConnectRequest {
            version: version.as_u16(),
            udp_port,
        }))?;
        let (_, bytes) = client.wait_message(id, "Connect response")?;
        let response = match decode_response(version, &bytes)?.1 {
            Response::Connect(c) => c,
            other => return Err(ClientError::Unexpected(format!("{other:?}"))),
        };
        match response.status {
            ConnectStatus::Success => {}
            ConnectStatus::IncompatibleLibraryVersion => {
                return Err(ClientError::IncompatibleVersion {
                    server: response.version,
                    library: version.as_u16(),
                });
            }
        }
        // Like libfranka: the first state must arrive within the UDP timeout.
        client.receive_newest()?;
        if version == Version::V10 {
            match client.execute(&Request::GetRobotModel)? {
                Response::GetRobotModel(m) if m.status == GetRobotModelStatus::Success => {
                    client.urdf = Some(m.urdf);
                }
                Response::GetRobotModel(m) => {
                    return Err(ClientError::Rejected {
                        command: "GetRobotModel",
                        status: m.status.name(),
                    });
                }
                other => return Err(ClientError::Unexpected(format!("{other:?}"))),
            }
        }
        Ok(client)
    }

    /// The negotiated version.
    pub fn version(&self) -> Version {
        self.session.version()
    }

    /// The URDF the robot sent (v10), if any.
    pub fn urdf(&self) -> Option<&str> {
        self.urdf.as_deref()
    }

    /// Statistics of the real-time loops run so far.
    pub fn stats(&self) -> &LoopStats {
        self.session.stats()
    }

    /// Resets the loop statistics.
    pub fn reset_stats(&mut self) {
        self.session.reset_stats();
    }

    /// The local address of the UDP state socket.
    pub fn udp_local_addr(&self) -> std::io::Result<SocketAddr> {
        self.udp.local_addr()
    }

    /// The newest state received.
    pub fn state(&self) -> &RobotState {
        self.session.state()
    }

    fn send_raw(&mut self, request: &Request) -> Result<u32, ClientError> {
        let (id, bytes) = self.session.encode_request(request)?;
        self.tcp.write_all(&bytes)?;
        tap_frame(
            self.tap.as_ref(),
            TapDirection::Tx,
            TapTransport::Tcp,
            Some(self.tcp_peer),
            &bytes,
        );
        Ok(id)
    }

    /// Reads TCP messages until the one with `command_id` arrives (the session parks others).
    fn wait_message(
        &mut self,
        command_id: u32,
        what: &'static str,
    ) -> Result<(Header, Vec<u8>), ClientError> {
        let mut buf = [0u8; 16 * 1024];
        let mut pending: Vec<u8> = Vec::new();
        loop {
            if !pending.is_empty() {
                let took = self.session.push_tcp(&pending);
                pending.drain(..took);
            }
            let (tap, peer) = (self.tap.as_ref(), Some(self.tcp_peer));
            let found = self.session.take_response(command_id, |m| {
                tap_frame(tap, TapDirection::Rx, TapTransport::Tcp, peer, m);
            })?;
            if let Some(msg) = found {
                if !pending.is_empty() {
                    // Keep unread bytes in the framer for later calls.
                    let took = self.session.push_tcp(&pending);
                    pending.drain(..took);
                }
                return Ok(msg);
            }
            let n = match self.tcp.read(&mut buf) {
                Ok(0) => return Err(ClientError::Closed),
                Ok(n) => n,
                Err(e)
                    if e.kind() == std::io::ErrorKind::WouldBlock
                        || e.kind() == std::io::ErrorKind::TimedOut =>
                {
                    return Err(ClientError::Timeout(what));
                }
                // A signal interrupted the read (SO_RCVTIMEO sockets return EINTR even
                // under SA_RESTART): read again.
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e.into()),
            };
            pending.extend_from_slice(buf.get(..n).unwrap_or(&[]));
        }
    }

    /// Sends `request` and waits for its response.
    pub fn execute(&mut self, request: &Request) -> Result<Response, ClientError> {
        let id = self.send_raw(request)?;
        let (_, bytes) = self.wait_message(id, "response")?;
        let (_, r) = decode_response(self.session.version(), &bytes)?;
        Ok(r)
    }

    fn setter(&mut self, name: &'static str, request: Request) -> Result<(), ClientError> {
        let status = match self.execute(&request)? {
            Response::SetCollisionBehavior(s)
            | Response::SetJointImpedance(s)
            | Response::SetCartesianImpedance(s)
            | Response::SetGuidingMode(s)
            | Response::SetEeToK(s)
            | Response::SetNeToEe(s)
            | Response::SetLoad(s)
            | Response::SetFilters(s) => s,
            other => return Err(ClientError::Unexpected(format!("{other:?}"))),
        };
        if status == SetterStatus::Success {
            Ok(())
        } else {
            Err(ClientError::Rejected {
                command: name,
                status: status.name(),
            })
        }
    }

    /// libfranka `setCollisionBehavior`.
    pub fn set_collision_behavior(
        &mut self,
        request: SetCollisionBehaviorRequest,
    ) -> Result<(), ClientError> {
        self.setter(
            "SetCollisionBehavior",
            Request::SetCollisionBehavior(request),
        )
    }

    /// libfranka `setJointImpedance` (K_theta, Nm/rad).
    pub fn set_joint_impedance(&mut self, k_theta: Joints) -> Result<(), ClientError> {
        self.setter("SetJointImpedance", Request::SetJointImpedance(k_theta))
    }

    /// libfranka `setCartesianImpedance` (K_x: N/m ×3, Nm/rad ×3).
    pub fn set_cartesian_impedance(&mut self, k_x: [f64; 6]) -> Result<(), ClientError> {
        self.setter("SetCartesianImpedance", Request::SetCartesianImpedance(k_x))
    }

    /// libfranka `setEE`: NE_T_EE, column-major.
    pub fn set_ee(&mut self, ne_t_ee: [f64; 16]) -> Result<(), ClientError> {
        self.setter("SetNEToEE", Request::SetNeToEe(ne_t_ee))
    }

    /// libfranka `setK`: EE_T_K, column-major.
    pub fn set_k(&mut self, ee_t_k: [f64; 16]) -> Result<(), ClientError> {
        self.setter("SetEEToK", Request::SetEeToK(ee_t_k))
    }

    /// libfranka `setLoad`.
    pub fn set_load(
        &mut self,
        mass: f64,
        f_x_cload: [f64; 3],
        i_load: [f64; 9],
    ) -> Result<(), ClientError> {
        self.setter(
            "SetLoad",
            Request::SetLoad(SetLoadRequest {
                m_load: mass,
                f_x_cload,
                i_load,
            }),
        )
    }

    /// libfranka `stop`: StopMove.
    pub fn stop_move(&mut self) -> Result<(), ClientError> {
        match self.execute(&Request::StopMove)? {
            Response::StopMove(StopMoveStatus::Success) => Ok(()),
            Response::StopMove(s) => Err(ClientError::Rejected {
                command: "StopMove",
                status: s.name(),
            }),
            other => Err(ClientError::Unexpected(format!("{other:?}"))),
        }
    }

    /// libfranka `automaticErrorRecovery`.
    pub fn automatic_error_recovery(&mut self) -> Result<(), ClientError> {
        match self.execute(&Request::AutomaticErrorRecovery)? {
            Response::AutomaticErrorRecovery(AutomaticErrorRecoveryStatus::Success) => Ok(()),
            Response::AutomaticErrorRecovery(s) => Err(ClientError::Rejected {
                command: "AutomaticErrorRecovery",
                status: s.name(),
            }),
            other => Err(ClientError::Unexpected(format!("{other:?}"))),
        }
    }

    /// libfranka `readOnce`: drops queued states and waits for a fresh one.
    pub fn read_once(&mut self) -> Result<&RobotState, ClientError> {
        self.drain_into_state(false)?;
        self.receive_newest()?;
        Ok(self.session.state())
    }

    /// Receives one datagram (blocking with the UDP timeout) from the robot into `rx`.
    /// Returns its length. Datagrams from other hosts are ignored.
    fn recv_datagram(&mut self, blocking: bool) -> Result<Option<usize>, ClientError> {
        loop {
            let r = if self.udp_connected {
                self.udp.recv(&mut self.rx).map(|n| (n, None))
            } else {
                self.udp.recv_from(&mut self.rx).map(|(n, a)| (n, Some(a)))
            };
            match r {
                Ok((n, None)) => {
                    self.tap_state(n);
                    return Ok(Some(n));
                }
                Ok((n, Some(from))) => {
                    if from.ip() != self.robot_ip {
                        continue;
                    }
                    // Only the robot's datagrams from now on (and commands go there).
                    self.udp.connect(from)?;
                    self.udp_connected = true;
                    self.udp_peer = Some(from);
                    self.tap_state(n);
                    return Ok(Some(n));
                }
                Err(e)
                    if e.kind() == std::io::ErrorKind::WouldBlock
                        || e.kind() == std::io::ErrorKind::TimedOut =>
                {
                    return if blocking {
                        Err(ClientError::Timeout("robot state (UDP)"))
                    } else {
                        Ok(None)
                    };
                }
                // ICMP port unreachable from an earlier peer, or a signal (Ctrl-C, a
                // debugger) interrupting the wait (EINTR even under SA_RESTART, socket(7)).
                Err(e)
                    if e.kind() == std::io::ErrorKind::ConnectionRefused
                        || e.kind() == std::io::ErrorKind::Interrupted =>
                {
                    continue;
                }
                Err(e) => return Err(e.into()),
            }
        }
    }

    fn tap_state(&self, n: usize) {
        tap_frame(
            self.tap.as_ref(),
            TapDirection::Rx,
            TapTransport::Udp,
            self.udp_peer,
            self.rx.get(..n).unwrap_or(&[]),
        );
    }

    /// Decodes `rx[..n]` (the session keeps it if newer). Returns true if kept.
    fn accept_datagram(&mut self, n: usize, counting: bool) -> Result<bool, ClientError> {
        Ok(self
            .session
            .accept_state(self.rx.get(..n).unwrap_or(&[]), counting)?)
    }

    /// Non-blocking drain: keeps the newest queued state. Returns how many were taken.
    fn drain_into_state(&mut self, counting: bool) -> Result<u32, ClientError> {
        self.udp.set_nonblocking(true)?;
        let mut taken = 0;
        let r = loop {
            match self.recv_datagram(false) {
                Ok(Some(n)) => match self.accept_datagram(n, counting) {
                    Ok(true) => taken += 1,
                    Ok(false) => {}
                    Err(e) => break Err(e),
                },
                Ok(None) => break Ok(taken),
                Err(e) => break Err(e),
            }
        };
        self.udp.set_nonblocking(false)?;
        r
    }

    /// Blocks for at least one new state, then drains; counts only when `counting`.
    fn receive_fresh(&mut self, counting: bool) -> Result<(), ClientError> {
        loop {
            let Some(n) = self.recv_datagram(true)? else {
                continue;
            };
            if self.accept_datagram(n, counting)? {
                break;
            }
        }
        let extra = self.drain_into_state(counting)?;
        if counting {
            self.session.count_skipped(u64::from(extra));
        }
        Ok(())
    }

    fn receive_newest(&mut self) -> Result<(), ClientError> {
        self.receive_fresh(false)
    }

    /// Starts torque control (Move with the external controller: v5 with the joint-velocity
    /// generator and dq_c = 0, v10 with motion generator None) and waits until the state shows
    /// the motion. Returns the per-cycle handle.
    pub fn start_torque_control(&mut self) -> Result<TorqueControl<'_>, ClientError> {
        let request = MoveRequest::torque_control(self.session.version());
        let id = self.send_raw(&Request::Move(request))?;
        let (_, bytes) = self.wait_message(id, "Move response")?;
        match decode_response(self.session.version(), &bytes)?.1 {
            Response::Move(MoveStatus::MotionStarted) => {}
            Response::Move(s) => {
                return Err(ClientError::Rejected {
                    command: "Move",
                    status: s.name(),
                });
            }
            other => return Err(ClientError::Unexpected(format!("{other:?}"))),
        }
        let mg = request.motion_generator_mode.state_mode();
        // Wait (without commanding) until the state shows the motion (spec §2.5 step 2).
        let deadline = Instant::now() + self.config.udp_timeout;
        self.drain_into_state(false)?;
        loop {
            let s = self.session.state();
            if s.robot_mode == RobotMode::Move
                && s.motion_generator_mode == mg
                && s.controller_mode == ControllerMode::ExternalController
            {
                break;
            }
            if s.robot_mode == RobotMode::Reflex || Instant::now() > deadline {
                return Err(self.motion_ended(id));
            }
            self.receive_fresh(false)?;
        }
        self.session.begin_motion_accounting();
        let first = Instant::now();
        Ok(TorqueControl {
            client: self,
            move_id: id,
            motion_generator_mode: mg,
            state_time: first,
            fresh: true,
            finished: false,
        })
    }

    /// Reads the Move response after the robot left the motion, as an error.
    fn motion_ended(&mut self, move_id: u32) -> ClientError {
        let saved = self.tcp.read_timeout().ok().flatten();
        let _ = self
            .tcp
            .set_read_timeout(Some(self.config.move_response_timeout));
        let r = self.wait_message(move_id, "Move response after abort");
        let _ = self.tcp.set_read_timeout(saved);
        let errors = error_names(self.session.state().reflex_reason);
        match r {
            Ok((_, bytes)) => match decode_response(self.session.version(), &bytes) {
                Ok((_, Response::Move(s))) => ClientError::MotionAborted {
                    status: s.name(),
                    errors,
                },
                Ok((_, other)) => ClientError::Unexpected(format!("{other:?}")),
                Err(e) => e.into(),
            },
            Err(ClientError::Timeout(_)) => ClientError::MotionAborted {
                status: "no Move response",
                errors,
            },
            Err(e) => e,
        }
    }
}

fn resolve(robot: &str) -> Result<SocketAddr, ClientError> {
    if let Ok(ip) = robot.parse::<IpAddr>() {
        return Ok(SocketAddr::new(ip, protocol::fci::TCP_PORT));
    }
    let with_port = if robot.contains(':') {
        robot.to_owned()
    } else {
        format!("{robot}:{}", protocol::fci::TCP_PORT)
    };
    with_port
        .to_socket_addrs()?
        .next()
        .ok_or(ClientError::Unexpected(format!("cannot resolve {robot}")))
}

/// A running torque-control motion: the real-time per-cycle API.
#[derive(Debug)]
pub struct TorqueControl<'a> {
    client: &'a mut Client,
    move_id: u32,
    motion_generator_mode: MotionGeneratorMode,
    state_time: Instant,
    fresh: bool,
    finished: bool,
}

impl TorqueControl<'_> {
    /// Blocks for the next state (keeping the newest if several are queued). If the robot left
    /// the motion (reflex, stop), reads the Move response and returns
    /// [`ClientError::MotionAborted`] with the `reflex_reason` names.
    pub fn recv_state(&mut self) -> Result<&RobotState, ClientError> {
        if self.fresh {
            // The state that showed the motion has not been answered yet.
            self.fresh = false;
        } else {
            self.client.receive_fresh(true)?;
        }
        self.state_time = Instant::now();
        let s = self.client.session.state();
        if s.robot_mode != RobotMode::Move
            || s.motion_generator_mode != self.motion_generator_mode
            || s.controller_mode != ControllerMode::ExternalController
        {
            self.finished = true;
            return Err(self.client.motion_ended(self.move_id));
        }
        Ok(self.client.session.state())
    }

    /// The state last returned by [`TorqueControl::recv_state`].
    pub fn state(&self) -> &RobotState {
        self.client.session.state()
    }

    fn send(&mut self, tau: &Joints, finished: bool) -> Result<(), ClientError> {
        let client = &mut *self.client;
        let datagram = client.session.command(tau, finished)?;
        // A signal delivered to this thread (Ctrl-C, a debugger) interrupts the syscall: resend.
        while let Err(e) = client.udp.send(datagram) {
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(e.into());
            }
        }
        tap_frame(
            client.tap.as_ref(),
            TapDirection::Tx,
            TapTransport::Udp,
            client.udp_peer,
            datagram,
        );
        let latency = u64::try_from(self.state_time.elapsed().as_nanos()).unwrap_or(u64::MAX);
        client.session.count_command(latency);
        Ok(())
    }

    /// Sends `tau` (Nm, added to the robot's gravity and friction compensation) answering the
    /// state from the last `recv_state`, after the configured shaping.
    pub fn send_torques(&mut self, tau: &Joints) -> Result<(), ClientError> {
        self.send(tau, false)
    }

    /// Ends the motion: repeats the finished flag (with the last commanded torque) until the
    /// state shows idle, then waits for the second Move response (Success).
    pub fn finish(mut self) -> Result<(), ClientError> {
        self.finished = true;
        let mut tau = self.client.session.state().tau_j_d;
        for _ in 0..200 {
            self.send(&tau, true)?;
            self.client.receive_fresh(true)?;
            let s = self.client.session.state();
            if s.robot_mode != RobotMode::Move {
                break;
            }
            tau = s.tau_j_d;
        }
        let (_, bytes) = self
            .client
            .wait_message(self.move_id, "Move response (finish)")?;
        self.client.session.move_outcome(&bytes, false)
    }
}

/// Zero torques, for convenience.
pub const ZERO_TORQUES: Joints = [0.0; JOINTS];
