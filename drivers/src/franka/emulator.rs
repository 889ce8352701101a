//! The robot side of FCI: a TCP server on port 1337 (one client at a time) and, per
//! connection, a dedicated 1 kHz thread that streams `RobotState` over UDP and receives
//! `RobotCommand`s on the same socket. The wire format (v5 or v10) is chosen per connection
//! from `Connect.version`. Optional seeded fault injection on the state stream.

use std::net::{IpAddr, Ipv4Addr, SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use protocol::fci::{
    CommandKind, ConnectRequest, ConnectResponse, ConnectStatus, DEFAULT_MAX_MESSAGE,
    GetRobotModelResponse, GetRobotModelStatus, Header, LoadModelLibraryResponse,
    LoadModelLibraryStatus, Request, Response, RobotCommand, RobotMode, RobotState, STATE_MAX_SIZE,
    Version,
};
use tokio::io::AsyncWriteExt;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc as tmpsc;

use super::faults::{FaultConfig, FaultInjector, Verdict};
use super::gripper_server::{GripperServer, GripperServerConfig};
use super::physics::{FrankaPhysics, Joints, Q_READY, SimpleJointPhysics};
use super::robot_core::{MotionCounters, RobotCore};
use super::tcp::{MessageReader, ReadError};
use super::urdf::panda_urdf;

/// Which research-interface versions the emulator accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum AcceptVersion {
    /// Only v5 (Panda, libfranka 0.9.x).
    V5,
    /// Only v10 (FR3, libfranka >= 0.18).
    V10,
    /// v5 or v10, whichever the client asks for.
    Any,
}

impl AcceptVersion {
    /// The version to put in a rejection: the robot's own.
    fn own(self) -> u16 {
        match self {
            Self::V5 => 5,
            Self::V10 | Self::Any => 10,
        }
    }

    fn accepts(self, v: u16) -> Option<Version> {
        match (self, v) {
            (Self::V5 | Self::Any, 5) => Some(Version::V5),
            (Self::V10 | Self::Any, 10) => Some(Version::V10),
            _ => None,
        }
    }
}

impl std::str::FromStr for AcceptVersion {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "5" => Ok(Self::V5),
            "10" => Ok(Self::V10),
            "any" => Ok(Self::Any),
            other => Err(format!("version must be 5, 10 or any, got {other:?}")),
        }
    }
}

/// Builds the physics of each new connection.
pub type PhysicsFactory = Arc<dyn Fn() -> Box<dyn FrankaPhysics> + Send + Sync>;

/// Emulator settings.
#[derive(Clone)]
pub struct EmulatorConfig {
    /// Address to bind TCP (and the UDP state socket) to.
    pub bind: IpAddr,
    /// TCP port (default 1337; 0 picks a free one).
    pub port: u16,
    /// Accepted versions.
    pub accept: AcceptVersion,
    /// Fault injection on the state stream.
    pub faults: FaultConfig,
    /// Start pose of the arm for each connection.
    pub initial_q: Joints,
    /// Builds the physics; default [`SimpleJointPhysics`].
    pub physics: PhysicsFactory,
    /// Also run the gripper server (TCP `gripper.port`, default 1338).
    pub gripper: Option<GripperServerConfig>,
    /// How long to wait for Connect after a TCP accept.
    pub connect_timeout: Duration,
    /// Keep the first N commands the robot accepted ([`EmulatorStats::received`]); 0 keeps none.
    /// The space is reserved when the emulator binds, so recording never allocates at 1 kHz.
    pub record_commands: usize,
    /// `SCHED_FIFO` priority of the 1 kHz robot thread (default
    /// [`crate::realtime::EMULATOR_TICK_PRIORITY`]; `None`: the normal scheduler). A refusal is
    /// logged and kept in [`EmulatorStats::tick_priority`].
    pub tick_priority: Option<i32>,
}

impl std::fmt::Debug for EmulatorConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EmulatorConfig")
            .field("bind", &self.bind)
            .field("port", &self.port)
            .field("accept", &self.accept)
            .field("faults", &self.faults)
            .field("gripper", &self.gripper)
            .field("record_commands", &self.record_commands)
            .finish_non_exhaustive()
    }
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            bind: IpAddr::V4(Ipv4Addr::LOCALHOST),
            port: protocol::fci::TCP_PORT,
            accept: AcceptVersion::Any,
            faults: FaultConfig::default(),
            initial_q: Q_READY,
            physics: Arc::new(|| Box::new(SimpleJointPhysics::new(Q_READY))),
            gripper: None,
            connect_timeout: Duration::from_secs(5),
            record_commands: 0,
            tick_priority: Some(crate::realtime::EMULATOR_TICK_PRIORITY),
        }
    }
}

/// Counters shared between the emulator's threads and its owner.
#[derive(Debug, Default)]
pub struct EmulatorStats {
    /// Connections accepted (Connect succeeded).
    pub connections: AtomicU64,
    /// Connections refused (wrong version, busy, bad Connect).
    pub rejected: AtomicU64,
    /// Connections closed because of protocol errors on TCP.
    pub protocol_errors: AtomicU64,
    /// State datagrams sent (duplicates counted once).
    pub states_sent: AtomicU64,
    /// State datagrams dropped by fault injection.
    pub states_dropped: AtomicU64,
    /// Commands that answered the previous state in time.
    pub commands_received: AtomicU64,
    /// Commands that were stale (answered an older state) or undecodable.
    pub commands_stale: AtomicU64,
    /// Cycles in motion without a usable command.
    pub commands_missed: AtomicU64,
    /// Motions started, finished with Success, and aborted by a reflex.
    pub motions_started: AtomicU64,
    /// Motions that finished with Success.
    pub motions_finished: AtomicU64,
    /// Motions aborted by a reflex.
    pub reflexes: AtomicU64,
    /// Ticks that woke more than half a period late (the schedule was re-anchored).
    pub ticks_late: AtomicU64,
    /// The latest any tick woke after its deadline, µs: a pause of the whole host (the robot's
    /// clock is wall time here) shows as a late tick of the emulator itself.
    pub tick_lateness_max_us: AtomicU64,
    /// Robot-side round trip (state sent → its command received), 10 µs bins.
    pub rtt_hist: RttHistogram,
    /// message_ids of dropped state datagrams (first 100 000).
    pub dropped_ids: Mutex<Vec<u64>>,
    /// Counters of the last motion.
    pub last_motion: Mutex<MotionCounters>,
    /// Names of the reflex_reason bits of the last abort.
    pub last_reflex: Mutex<Vec<String>>,
    /// The errors of a reflex not yet recovered: a new connection starts in Reflex with them
    /// (the robot keeps its error state across reconnects until AutomaticErrorRecovery).
    pub latched_errors: Mutex<Option<protocol::fci::Errors>>,
    /// The commands the robot accepted for their cycle, in order, across connections (the
    /// first [`EmulatorConfig::record_commands`]).
    pub received: Mutex<Vec<ReceivedCommand>>,
    /// How the 1 kHz robot thread is scheduled, set when a connection starts it:
    /// `SCHED_FIFO N`, `normal scheduler (not asked)` or why the OS refused.
    pub tick_priority: Mutex<Option<String>>,
}

/// One command that answered the state sent last, as the robot received it (before its own
/// checks: a command that then raised a reflex is recorded too).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReceivedCommand {
    /// The state's (and so the command's) message_id.
    pub message_id: u64,
    /// State datagram sent → this command received, ns. The arrival time is the kernel's
    /// receive timestamp of the datagram (`SIOCGSTAMPNS`), so the emulator's 100 µs poll does
    /// not quantise it; where the kernel has none, the time the poll saw it.
    pub latency_ns: u64,
    /// The commanded joint torques `tau_J_d`, Nm.
    pub tau_j_d: [f64; 7],
    /// `torque_command_finished` or `motion_generation_finished` was set.
    pub finished: bool,
}

/// CLOCK_REALTIME now, ns (the clock of the kernel's socket receive timestamps).
fn realtime_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec into the valid, exclusively borrowed `ts`.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut ts) };
    if rc != 0 {
        return 0;
    }
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}

/// The kernel's receive timestamp (CLOCK_REALTIME, ns) of the datagram `udp` returned last.
fn last_receive_timestamp_ns(udp: &UdpSocket) -> Option<u64> {
    use std::os::fd::AsRawFd;
    /// `SIOCGSTAMPNS` from linux/sockios.h (0x8907; 64-bit `time_t` on x86-64 and aarch64).
    const SIOCGSTAMPNS: libc::c_ulong = 0x8907;
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: the ioctl writes one timespec into the valid, exclusively borrowed `ts`; the fd
    // is the live socket borrowed from `udp`.
    let rc = unsafe { libc::ioctl(udp.as_raw_fd(), SIOCGSTAMPNS as _, &mut ts) };
    (rc == 0 && ts.tv_sec > 0).then(|| (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64)
}

/// Bins of the robot-side round-trip histogram (10 µs each up to 2 ms, then overflow).
pub const RTT_BINS: usize = 200;

/// Fixed-size histogram of atomics (10 µs bins).
#[derive(Debug)]
pub struct RttHistogram(Vec<AtomicU64>);

impl Default for RttHistogram {
    fn default() -> Self {
        Self((0..=RTT_BINS).map(|_| AtomicU64::new(0)).collect())
    }
}

impl std::ops::Deref for RttHistogram {
    type Target = [AtomicU64];
    fn deref(&self) -> &[AtomicU64] {
        &self.0
    }
}

impl EmulatorStats {
    /// Records one state-sent → command-received round trip.
    pub fn record_rtt(&self, d: Duration) {
        let bin = ((d.as_micros() / 10) as usize).min(RTT_BINS);
        if let Some(b) = self.rtt_hist.get(bin) {
            b.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Round-trip percentile `p` in [0, 1], µs (bin upper edge; 2010 means beyond 2 ms).
    pub fn rtt_percentile_us(&self, p: f64) -> u64 {
        let counts: Vec<u64> = self
            .rtt_hist
            .iter()
            .map(|c| c.load(Ordering::Relaxed))
            .collect();
        let total: u64 = counts.iter().sum();
        if total == 0 {
            return 0;
        }
        let target = ((total as f64) * p).ceil().max(1.0) as u64;
        let mut acc = 0;
        for (i, c) in counts.iter().enumerate() {
            acc += c;
            if acc >= target {
                return (i as u64 + 1) * 10;
            }
        }
        0
    }
}

impl EmulatorStats {
    /// A copy of the recorded commands ([`EmulatorConfig::record_commands`]).
    pub fn received_commands(&self) -> Vec<ReceivedCommand> {
        self.received.lock().map(|v| v.clone()).unwrap_or_default()
    }

    /// Number of dropped states with `first <= id <= last`.
    pub fn dropped_between(&self, first: u64, last: u64) -> u64 {
        self.dropped_ids
            .lock()
            .map(|v| v.iter().filter(|id| (first..=last).contains(*id)).count() as u64)
            .unwrap_or(0)
    }
}

/// A bound emulator, ready to [`Emulator::serve`].
#[derive(Debug)]
pub struct Emulator {
    listener: TcpListener,
    config: EmulatorConfig,
    stats: Arc<EmulatorStats>,
    gripper: Option<GripperServer>,
}

/// A running emulator on its own thread and runtime (for tests and tools).
#[derive(Debug)]
pub struct EmulatorHandle {
    /// The TCP address clients connect to.
    pub addr: SocketAddr,
    /// The gripper's TCP address, if it runs.
    pub gripper_addr: Option<SocketAddr>,
    /// Shared counters.
    pub stats: Arc<EmulatorStats>,
    /// The gripper server's control handle, if it runs.
    pub gripper: Option<super::gripper_server::GripperControl>,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl EmulatorHandle {
    /// Stops the emulator and waits for its thread.
    pub fn shutdown(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for EmulatorHandle {
    fn drop(&mut self) {
        self.stop();
    }
}

impl Emulator {
    /// Binds the TCP listener (and the gripper's, if configured).
    pub async fn bind(config: EmulatorConfig) -> std::io::Result<Self> {
        config
            .faults
            .validate()
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
        let listener = TcpListener::bind((config.bind, config.port)).await?;
        let gripper = match &config.gripper {
            Some(g) => Some(GripperServer::bind(config.bind, g.clone()).await?),
            None => None,
        };
        let stats = EmulatorStats::default();
        if let Ok(mut v) = stats.received.lock() {
            v.reserve_exact(config.record_commands);
        }
        Ok(Self {
            listener,
            config,
            stats: Arc::new(stats),
            gripper,
        })
    }

    /// The bound TCP address.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.listener.local_addr()
    }

    /// The shared counters.
    pub fn stats(&self) -> Arc<EmulatorStats> {
        self.stats.clone()
    }

    /// Starts the emulator on a new thread with its own tokio runtime.
    pub fn start(config: EmulatorConfig) -> std::io::Result<EmulatorHandle> {
        type Ready = std::io::Result<(
            SocketAddr,
            Option<SocketAddr>,
            Option<super::gripper_server::GripperControl>,
            Arc<EmulatorStats>,
        )>;
        let (ready_tx, ready_rx) = mpsc::channel::<Ready>();
        let (tx, rx) = tokio::sync::oneshot::channel();
        // Everything runtime-related happens on the new thread, so `start` also works when
        // called from inside another tokio runtime.
        let thread = std::thread::Builder::new()
            .name("franka-emulator".into())
            .spawn(move || {
                let rt = match tokio::runtime::Builder::new_multi_thread()
                    .worker_threads(1)
                    .enable_all()
                    .build()
                {
                    Ok(rt) => rt,
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                rt.block_on(async move {
                    let emu = match Self::bind(config).await {
                        Ok(e) => e,
                        Err(e) => {
                            let _ = ready_tx.send(Err(e));
                            return;
                        }
                    };
                    let info = (|| {
                        Ok((
                            emu.local_addr()?,
                            emu.gripper.as_ref().map(|g| g.local_addr()).transpose()?,
                            emu.gripper.as_ref().map(|g| g.control()),
                            emu.stats(),
                        ))
                    })();
                    let ok = info.is_ok();
                    let _ = ready_tx.send(info);
                    if ok {
                        tokio::select! {
                            _ = emu.serve() => {}
                            _ = rx => {}
                        }
                    }
                });
                rt.shutdown_timeout(Duration::from_millis(200));
            })?;
        let (addr, gripper_addr, gripper, stats) = ready_rx
            .recv()
            .map_err(|_| std::io::Error::other("emulator thread died"))??;
        Ok(EmulatorHandle {
            addr,
            gripper_addr,
            stats,
            gripper,
            shutdown: Some(tx),
            thread: Some(thread),
        })
    }

    /// Accepts clients forever, one at a time (a second concurrent client is closed at once).
    pub async fn serve(self) {
        let busy = Arc::new(AtomicBool::new(false));
        if let Some(g) = self.gripper {
            tokio::spawn(g.serve());
        }
        loop {
            let (stream, peer) = match self.listener.accept().await {
                Ok(x) => x,
                Err(e) => {
                    tracing::warn!("franka emulator: accept failed: {e}");
                    tokio::time::sleep(Duration::from_millis(10)).await;
                    continue;
                }
            };
            if busy.swap(true, Ordering::AcqRel) {
                tracing::warn!("franka emulator: refusing {peer}: a client is already connected");
                self.stats.rejected.fetch_add(1, Ordering::Relaxed);
                drop(stream);
                continue;
            }
            let config = self.config.clone();
            let stats = self.stats.clone();
            let mut slot = ClientSlot {
                busy: busy.clone(),
                held: true,
            };
            tokio::spawn(async move {
                if let Err(e) = serve_connection(stream, peer, &config, &stats, &mut slot).await {
                    tracing::info!("franka emulator: connection {peer} ended: {e}");
                }
            });
        }
    }
}

/// The one-client slot, held by a connection and freed once (early for a rejected Connect).
struct ClientSlot {
    busy: Arc<AtomicBool>,
    held: bool,
}

impl ClientSlot {
    fn release(&mut self) {
        if std::mem::take(&mut self.held) {
            self.busy.store(false, Ordering::Release);
        }
    }
}

impl Drop for ClientSlot {
    fn drop(&mut self) {
        self.release();
    }
}

/// Binds and serves `config` on a new tokio runtime until Ctrl-C (for the `bridge` CLI).
pub fn run_until_ctrl_c(config: EmulatorConfig) -> std::io::Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    rt.block_on(async {
        let emu = Emulator::bind(config).await?;
        tracing::info!("franka emulator listening on {}", emu.local_addr()?);
        tokio::select! {
            _ = emu.serve() => Ok(()),
            r = tokio::signal::ctrl_c() => r,
        }
    })?;
    rt.shutdown_timeout(Duration::from_millis(200));
    Ok(())
}

/// Why a connection ended.
#[derive(Debug, thiserror::Error)]
pub enum ConnectionEnd {
    /// Socket error or the client closed the connection.
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
    /// Undecodable bytes on TCP.
    #[error("protocol: {0}")]
    Protocol(#[from] protocol::fci::FciError),
    /// Unframeable bytes or a socket error while reading.
    #[error("{0}")]
    Read(#[from] ReadError),
    /// No Connect within the timeout.
    #[error("no Connect within {0:?}")]
    ConnectTimeout(Duration),
    /// The client asked for a version this emulator does not accept.
    #[error("rejected library version {0}")]
    Rejected(u16),
    /// Fault injection closed the connection.
    #[error("connection reset by fault injection")]
    Reset,
}

enum ToRt {
    Request(u32, Request),
}

enum FromRt {
    Response(u32, Response),
    Reset,
}

/// Largest request the emulator accepts on TCP (a v10 Move is 125 B; SetCollisionBehavior 428 B).
const MAX_REQUEST: usize = 4096;

async fn serve_connection(
    mut stream: TcpStream,
    peer: SocketAddr,
    config: &EmulatorConfig,
    stats: &Arc<EmulatorStats>,
    slot: &mut ClientSlot,
) -> Result<(), ConnectionEnd> {
    let _ = stream.set_nodelay(true);
    let mut reader = MessageReader::<Header>::new(MAX_REQUEST.min(DEFAULT_MAX_MESSAGE));
    let first = tokio::time::timeout(config.connect_timeout, reader.next(&mut stream))
        .await
        .map_err(|_| {
            stats.rejected.fetch_add(1, Ordering::Relaxed);
            ConnectionEnd::ConnectTimeout(config.connect_timeout)
        })?;
    let first = first.inspect_err(|_| {
        stats.rejected.fetch_add(1, Ordering::Relaxed);
    });
    let Some((_, bytes)) = first? else {
        return Ok(());
    };
    let (header, connect) = match ConnectRequest::decode_message(&bytes) {
        Ok(x) => x,
        Err(e) => {
            stats.rejected.fetch_add(1, Ordering::Relaxed);
            return Err(e.into());
        }
    };
    let Some(version) = config.accept.accepts(connect.version) else {
        stats.rejected.fetch_add(1, Ordering::Relaxed);
        // Free the slot before replying: a client that falls back to another version
        // (franka-rs) reconnects as soon as it reads the reply.
        slot.release();
        let reply = Response::Connect(ConnectResponse {
            status: ConnectStatus::IncompatibleLibraryVersion,
            version: config.accept.own(),
        })
        .to_vec(Version::V10, header.command_id)?;
        stream.write_all(&reply).await?;
        stream.flush().await?;
        return Err(ConnectionEnd::Rejected(connect.version));
    };
    let udp = UdpSocket::bind((config.bind, 0))?;
    udp.connect((peer.ip(), connect.udp_port))?;
    udp.set_nonblocking(true)?;
    let reply = Response::Connect(ConnectResponse {
        status: ConnectStatus::Success,
        version: connect.version,
    })
    .to_vec(version, header.command_id)?;
    stream.write_all(&reply).await?;
    stats.connections.fetch_add(1, Ordering::Relaxed);
    tracing::info!(
        "franka emulator: {peer} connected with v{}",
        connect.version
    );

    let (to_rt, rt_rx) = mpsc::channel::<ToRt>();
    let (rt_tx, mut from_rt) = tmpsc::unbounded_channel::<FromRt>();
    let mut core = RobotCore::new(version, {
        let mut p = (config.physics)();
        p.reset(config.initial_q);
        p
    });
    if let Some(errors) = stats.latched_errors.lock().ok().and_then(|l| *l) {
        core.latch_errors(errors);
    }
    let faults = FaultInjector::new(config.faults.clone());
    let rt_stats = stats.clone();
    let record_commands = config.record_commands;
    if record_commands > 0 {
        // Makes the kernel timestamp every datagram from now on (the first call may say ENOENT).
        let _ = last_receive_timestamp_ns(&udp);
    }
    let tick_priority = config.tick_priority;
    let rt = std::thread::Builder::new()
        .name("franka-emu-1khz".into())
        .spawn(move || {
            let how = match tick_priority {
                None => "normal scheduler (not asked)".to_owned(),
                Some(p) => match crate::realtime::try_fifo(p) {
                    Ok(()) => format!("SCHED_FIFO {p}"),
                    Err(why) => {
                        tracing::warn!(
                            "franka emulator: {why}: the emulated robot's clock shares the host's scheduler"
                        );
                        format!("normal scheduler ({why})")
                    }
                },
            };
            if let Ok(mut p) = rt_stats.tick_priority.lock() {
                *p = Some(how);
            }
            rt_loop(core, udp, faults, rt_rx, rt_tx, rt_stats, record_commands)
        })?;

    let result: Result<(), ConnectionEnd> = loop {
        tokio::select! {
            msg = reader.next(&mut stream) => {
                let (h, bytes) = match msg {
                    Ok(Some(x)) => x,
                    Ok(None) => break Ok(()),
                    Err(e) => {
                        stats.protocol_errors.fetch_add(1, Ordering::Relaxed);
                        break Err(ConnectionEnd::Read(e));
                    }
                };
                let request = match Request::decode(version, &bytes) {
                    Ok((_, r)) => r,
                    Err(e) => {
                        stats.protocol_errors.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!("franka emulator: bad request from {peer}: {e}");
                        break Err(e.into());
                    }
                };
                match request {
                    Request::GetRobotModel => {
                        let r = Response::GetRobotModel(GetRobotModelResponse {
                            status: GetRobotModelStatus::Success,
                            urdf: panda_urdf(),
                        });
                        stream.write_all(&r.to_vec(version, h.command_id)?).await?;
                    }
                    Request::LoadModelLibrary(_) => {
                        let r = Response::LoadModelLibrary(LoadModelLibraryResponse {
                            status: LoadModelLibraryStatus::Error,
                            library: Vec::new(),
                        });
                        stream.write_all(&r.to_vec(version, h.command_id)?).await?;
                    }
                    Request::Connect(_) => {
                        stats.protocol_errors.fetch_add(1, Ordering::Relaxed);
                        break Err(ConnectionEnd::Protocol(
                            protocol::fci::FciError::UnknownCommand {
                                version: version.as_u16(),
                                command: CommandKind::Connect.id(version).unwrap_or(0),
                            },
                        ));
                    }
                    other => {
                        if to_rt.send(ToRt::Request(h.command_id, other)).is_err() {
                            break Ok(());
                        }
                    }
                }
            }
            out = from_rt.recv() => match out {
                Some(FromRt::Response(id, r)) => {
                    stream.write_all(&r.to_vec(version, id)?).await?;
                }
                Some(FromRt::Reset) => break Err(ConnectionEnd::Reset),
                None => break Ok(()),
            }
        }
    };
    drop(to_rt);
    let _ = tokio::task::spawn_blocking(move || rt.join()).await;
    result
}

/// Appends `c` to the record while it has room (reserved at bind, so this never allocates).
fn record(stats: &EmulatorStats, capacity: usize, c: &RobotCommand, latency_ns: u64) {
    if let Ok(mut v) = stats.received.lock()
        && v.len() < capacity
    {
        v.push(ReceivedCommand {
            message_id: c.message_id,
            latency_ns,
            tau_j_d: c.control.tau_j_d,
            finished: c.control.torque_command_finished || c.motion.motion_generation_finished,
        });
    }
}

/// Holding area for delayed and reordered datagrams (bounded; overflow drops).
struct DelayLine {
    slots: Vec<(u64, usize, [u8; STATE_MAX_SIZE])>,
}

impl DelayLine {
    const CAPACITY: usize = 256;
}

/// How long the 1 kHz thread sleeps between polls where `ppoll` fails.
const POLL_INTERVAL: Duration = Duration::from_micros(100);

/// Blocks until `udp` has a datagram (or a pending error) or `timeout` has passed. `ppoll` has
/// hrtimer precision, so this wakes once per arriving command and once at the deadline instead
/// of every 100 µs (the emulator's CPU cost); where it fails, sleeps up to [`POLL_INTERVAL`].
fn wait_readable(udp: &UdpSocket, timeout: Duration) {
    use std::os::fd::AsRawFd;
    let mut pfd = libc::pollfd {
        fd: udp.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
    };
    // SAFETY: one valid, exclusively borrowed pollfd; a valid timespec; no signal mask.
    let rc = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
    if rc < 0 || (rc > 0 && pfd.revents & libc::POLLIN == 0) {
        std::thread::sleep(timeout.min(POLL_INTERVAL));
    }
}

fn rt_loop(
    mut core: RobotCore,
    udp: UdpSocket,
    mut faults: FaultInjector,
    requests: mpsc::Receiver<ToRt>,
    responses: tmpsc::UnboundedSender<FromRt>,
    stats: Arc<EmulatorStats>,
    record_commands: usize,
) {
    let version = core.version();
    let period = Duration::from_millis(1);
    let mut start = Instant::now();
    let mut k: u64 = 0;
    let mut rx = [0u8; 2048];
    let mut tx = [0u8; STATE_MAX_SIZE];
    let mut held: Option<(usize, [u8; STATE_MAX_SIZE])> = None;
    let mut delay = DelayLine {
        slots: Vec::with_capacity(DelayLine::CAPACITY),
    };
    let delay_ms = u64::from(faults.config().delay_ms);
    let reset_after = faults.config().reset_after_ms;
    let mut was_in_motion = false;
    let mut sent_at = Instant::now();
    let mut sent_at_realtime_ns = 0u64;
    let mut chosen: Option<RobotCommand> = None;
    loop {
        k += 1;
        let deadline = start + period * (k as u32).max(1);
        // Until the deadline, wait for commands (ppoll wakes on arrival, timestamping them),
        // keeping the one that answers the state sent last. (SO_RCVTIMEO rounds to jiffies,
        // so a blocking receive with a sub-millisecond timeout is not an option.)
        let expected = core.state().message_id;
        loop {
            // Stops on WouldBlock, or on ICMP port unreachable from a closed client socket.
            while let Ok(n) = udp.recv(&mut rx) {
                match RobotCommand::decode(version, rx.get(..n).unwrap_or(&[])) {
                    Ok(c) if c.message_id == expected && core.in_motion() => {
                        if chosen.is_none() {
                            stats.commands_received.fetch_add(1, Ordering::Relaxed);
                            stats.record_rtt(sent_at.elapsed());
                            if record_commands > 0 {
                                let arrived =
                                    last_receive_timestamp_ns(&udp).unwrap_or_else(realtime_ns);
                                record(
                                    &stats,
                                    record_commands,
                                    &c,
                                    arrived.saturating_sub(sent_at_realtime_ns),
                                );
                            }
                        }
                        chosen = Some(c);
                    }
                    Ok(_) | Err(_) => {
                        stats.commands_stale.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            let now = Instant::now();
            if deadline <= now {
                break;
            }
            wait_readable(&udp, deadline - now);
        }
        let now = Instant::now();
        stats.tick_lateness_max_us.fetch_max(
            now.saturating_duration_since(deadline).as_micros() as u64,
            Ordering::Relaxed,
        );
        if now - deadline > period / 2 {
            // Woken too late (host jitter): re-anchor the schedule instead of running ticks
            // back to back, which would leave the client no time to answer.
            stats.ticks_late.fetch_add(1, Ordering::Relaxed);
            if now - deadline > period * 5 {
                tracing::debug!("franka emulator: tick {k} woke {:?} late", now - deadline);
            }
            start = now - period * (k as u32);
        }
        if reset_after > 0 && k >= reset_after {
            let _ = responses.send(FromRt::Reset);
            return;
        }
        // TCP requests.
        loop {
            match requests.try_recv() {
                Ok(ToRt::Request(id, r)) => {
                    if let Some(resp) = core.handle(id, &r) {
                        if resp == Response::Move(protocol::fci::MoveStatus::MotionStarted) {
                            stats.motions_started.fetch_add(1, Ordering::Relaxed);
                        }
                        let _ = responses.send(FromRt::Response(id, resp));
                    }
                }
                Err(mpsc::TryRecvError::Empty) => break,
                Err(mpsc::TryRecvError::Disconnected) => return,
            }
        }
        let chosen = chosen.take();
        let in_motion_before = core.in_motion();
        if in_motion_before && chosen.is_none() {
            // Robot time is wall time: if the host woke us late and the client has not
            // answered the last state for several ms, each of those ms is a missed cycle.
            let unanswered_ms = (sent_at.elapsed().as_micros() / 1000) as u32;
            let extra = unanswered_ms.saturating_sub(1);
            if extra > 0 {
                core.add_missed_cycles(extra);
            }
            stats
                .commands_missed
                .fetch_add(1 + u64::from(extra), Ordering::Relaxed);
        }
        let mode_before = core.state().robot_mode;
        let tick_result = core.tick(chosen.as_ref());
        let mode_after = core.state().robot_mode;
        if mode_after != mode_before {
            // Latch a reflex for later connections; a recovery (back to Idle) clears it.
            let latched = match mode_after {
                RobotMode::Reflex => Some(Some(core.state().errors)),
                RobotMode::Idle => Some(None),
                _ => None,
            };
            if let (Some(v), Ok(mut l)) = (latched, stats.latched_errors.lock()) {
                *l = v;
            }
        }
        if let Some((id, resp)) = tick_result {
            if let Response::Move(status) = &resp {
                let c = core.motion_counters();
                tracing::info!(
                    "franka emulator: motion ended with {}: {} cycles, {} commands, {} missed (max {} in a row); late ticks so far {}",
                    status.name(),
                    c.cycles,
                    c.commands_received,
                    c.commands_missed,
                    c.max_consecutive_missed,
                    stats.ticks_late.load(Ordering::Relaxed)
                );
            }
            match &resp {
                Response::Move(protocol::fci::MoveStatus::Success) => {
                    stats.motions_finished.fetch_add(1, Ordering::Relaxed);
                }
                Response::Move(protocol::fci::MoveStatus::ReflexAborted) => {
                    stats.reflexes.fetch_add(1, Ordering::Relaxed);
                    if let Ok(mut v) = stats.last_reflex.lock() {
                        *v = core
                            .state()
                            .reflex_reason
                            .names()
                            .map(str::to_owned)
                            .collect();
                    }
                }
                _ => {}
            }
            let _ = responses.send(FromRt::Response(id, resp));
        }
        if was_in_motion || core.in_motion() {
            if let Ok(mut m) = stats.last_motion.lock() {
                *m = core.motion_counters();
            }
        }
        was_in_motion = core.in_motion();
        // Encode and send the state, through the fault injector.
        let state: &RobotState = core.state();
        let Ok(n) = state.encode(version, &mut tx) else {
            continue;
        };
        let motion_ms = core
            .motion_ms()
            .or(if in_motion_before { Some(0) } else { None });
        let verdict = faults.verdict(motion_ms);
        let now_tick = state.message_id;
        let mut send = |bytes: &[u8]| {
            if delay_ms == 0 {
                let _ = udp.send(bytes);
            } else if delay.slots.len() < DelayLine::CAPACITY {
                let mut b = [0u8; STATE_MAX_SIZE];
                b[..bytes.len()].copy_from_slice(bytes);
                delay.slots.push((now_tick + delay_ms, bytes.len(), b));
            }
        };
        sent_at = Instant::now();
        if record_commands > 0 {
            sent_at_realtime_ns = realtime_ns();
        }
        match verdict {
            Verdict::Send | Verdict::Duplicate => {
                send(&tx[..n]);
                if verdict == Verdict::Duplicate {
                    send(&tx[..n]);
                }
                if let Some((len, b)) = held.take() {
                    send(&b[..len]);
                }
                stats.states_sent.fetch_add(1, Ordering::Relaxed);
            }
            Verdict::Reorder => {
                if let Some((len, b)) = held.take() {
                    send(&b[..len]);
                }
                let mut b = [0u8; STATE_MAX_SIZE];
                b[..n].copy_from_slice(&tx[..n]);
                held = Some((n, b));
                stats.states_sent.fetch_add(1, Ordering::Relaxed);
            }
            Verdict::Drop => {
                stats.states_dropped.fetch_add(1, Ordering::Relaxed);
                if let Ok(mut v) = stats.dropped_ids.lock()
                    && v.len() < 100_000
                {
                    v.push(now_tick);
                }
            }
        }
        if delay_ms > 0 {
            let mut i = 0;
            while i < delay.slots.len() {
                if delay.slots[i].0 <= now_tick {
                    let (_, len, b) = delay.slots.remove(i);
                    let _ = udp.send(&b[..len]);
                } else {
                    i += 1;
                }
            }
        }
    }
}
