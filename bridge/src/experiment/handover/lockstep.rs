//! Paper A's handover in lock-step virtual time: one thread steps, on one
//! [`drivers::clock::VirtualTime`], the emulated world ([`hil_tests::plug::HandoverWorld`]) at
//! 1 kHz through the Franka emulator's [`RobotCore`], the Franka Hand's [`HandSim`] and the
//! Awinda [`StationDevice`]; seeded [`VirtualLink`]s between them and the bridge; and the
//! bridge's side as sans-IO sessions — the FCI [`ClientSession`], a Franka Hand client, the
//! [`StationSession`] with the orientation pipeline ([`HandTracker`]) — and the pure cycle
//! core [`HandoverLoop::step`]. Every message crosses as bytes through the `protocol` encoders
//! and decoders, and the FCI and serial frames go into the capture as on the wire
//! (`/raw/franka/*`, `/raw/mtw/*`, the same channels as a real run), stamped on the virtual
//! clock. The recorder is pumped synchronously after every cycle, so the same seed gives a
//! byte-identical capture.
//!
//! What stands for the wall clock: nothing. No thread sleeps, nothing reads CLOCK_MONOTONIC or
//! CLOCK_REALTIME on this path; compute takes no virtual time (`compute_ns` is 0).

use std::collections::BTreeMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use anyhow::{Context as _, Result, bail};
use controllers::handover::{
    GripperFeedback, GripperRequest, GripperResult, HandoverController, HandoverParams,
};
use drivers::clock::{Clock, VirtualTime};
use drivers::franka::gripper_sim::{Action, ActionOutcome, HandConfig, HandSim};
use drivers::franka::physics::{FrankaPhysics, Q_READY};
use drivers::franka::robot_core::RobotCore;
use drivers::franka::session::{ClientSession, SessionConfig, SessionEvent};
use drivers::franka::{ClientConfig, ClientError};
use drivers::link::{LinkModel, LinkStats as WireStats, Stall, VirtualLink};
use drivers::tap::{TapDirection, TapTransport, WireFrame};
use drivers::xsens::driver::{LinkStats, StationDriverConfig};
use drivers::xsens::station_emulator::{StationDevice, StationEmulatorConfig};
use drivers::xsens::station_session::StationSession;
use hil_tests::plug::{HandoverTruth, HandoverWorldConfig, ObjectEvent, SharedHandoverWorld};
use protocol::fci::gripper;
use protocol::fci::{
    ConnectRequest, ConnectResponse, ConnectStatus, GetRobotModelResponse, GetRobotModelStatus,
    Header, LoadModelLibraryResponse, LoadModelLibraryStatus, MoveStatus, Request, Response,
    RobotCommand, RobotMode, STATE_MAX_SIZE, TcpFramer, Version,
};
use serde::Serialize;

use crate::capture::{Capture, CaptureOptions, pb, wall_time};
use crate::config::LoadedConfig;
use crate::experiment::handover::cycle::{
    FRANKA_PERIOD_NS, HandSample, HandoverInputs, HandoverLoop, HandoverRecord,
};
use crate::experiment::handover::record::HandoverRecorder;
use crate::experiment::handover::{HandTracker, orientation_config};
use crate::experiment::record::RecorderOptions;
use crate::experiment::runtime::RunReport;
use crate::rt::{LoopSummary, RingWriter, Stamped, log_ring};
use crate::safety::franka::{FrankaLimits, FrankaSupervisor};
use crate::safety::{Input, StopReason};

use crate::experiment::lockstep::{START_NS, WALL_AT_ZERO_NS};

const MS: u64 = 1_000_000;
/// The robot's address in the virtual network (recorded as the peer of FCI frames).
const ROBOT_IP: IpAddr = IpAddr::V4(Ipv4Addr::new(172, 16, 0, 2));
/// The bridge's UDP port announced in Connect.
const BRIDGE_UDP_PORT: u16 = 40_000;
/// The robot's UDP port (source of its state datagrams).
const ROBOT_UDP_PORT: u16 = 50_000;
/// Largest request the emulated robot accepts on TCP (as the emulator).
const MAX_REQUEST: usize = 4096;

/// What one wire does, per direction.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
#[serde(default)]
pub struct HandoverLinks {
    /// FCI robot states, robot → bridge (UDP).
    pub fci_state: LinkModel,
    /// FCI commands, bridge → robot (UDP).
    pub fci_command: LinkModel,
    /// FCI TCP, both directions.
    pub fci_tcp: LinkModel,
    /// Franka Hand TCP, both directions.
    pub gripper_tcp: LinkModel,
    /// The station's serial line, both directions (921.6 kBd: a 60-byte frame takes 0.65 ms).
    pub serial: LinkModel,
}

impl Default for HandoverLinks {
    fn default() -> Self {
        let tcp = LinkModel {
            ordered: true,
            ..LinkModel::default()
        };
        Self {
            fci_state: LinkModel::default(),
            fci_command: LinkModel::default(),
            fci_tcp: tcp.clone(),
            gripper_tcp: tcp,
            serial: LinkModel {
                latency_ns: 700_000,
                jitter_ns: 100_000,
                ordered: true,
                ..LinkModel::default()
            },
        }
    }
}

/// A fault injected in virtual time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum VirtualFault {
    /// The robot's state datagrams are lost with this probability, independently (seeded).
    StateLoss(f64),
    /// The bridge's side of the FCI stalls `stall_ms`, `after_ms` into the motion: the states
    /// of the window arrive at its end, in one burst (a host that held the RT thread off).
    CommandStall {
        /// Into the motion (ms).
        after_ms: u64,
        /// Length (ms).
        stall_ms: u64,
    },
    /// `bytes` of line noise (never the preamble 0xFA) on the station's serial line `at_s` into
    /// the operator's script.
    SerialGarbage {
        /// Script time (s).
        at_s: f64,
        /// Number of bytes.
        bytes: usize,
    },
    /// The station's port disappears `at_s` into the script and comes back `for_s` later (a
    /// fresh station, in Config with the radio off).
    ImuUnplug {
        /// Script time (s).
        at_s: f64,
        /// Length (s).
        for_s: f64,
    },
}

/// Options of a virtual handover run.
#[derive(Debug, Clone)]
pub struct VirtualHandoverOptions {
    /// The configuration (`[robot.franka]`, `[sensors.mtw]`, `[controller.handover]`); its
    /// addresses and port are not used.
    pub loaded: LoadedConfig,
    /// The world.
    pub world: HandoverWorldConfig,
    /// Seed of the links' draws (the world's seed is in `world`).
    pub seed: u64,
    /// The capture file.
    pub capture_path: PathBuf,
    /// Longest run (s of script time).
    pub seconds: f64,
    /// The wires.
    pub links: HandoverLinks,
    /// A fault.
    pub fault: Option<VirtualFault>,
    /// After a robot reflex: try a new motion (refused), AutomaticErrorRecovery, then a new
    /// motion of this many seconds (its capture beside the first, `-recovered.mcap`).
    pub recover_for_s: Option<f64>,
    /// Print progress every 5 s of virtual time.
    pub progress: bool,
}

/// The outcome of a recovery after a reflex.
#[derive(Debug, Clone, Serialize)]
pub struct Recovery {
    /// How the robot answered the Move before the recovery.
    pub refused_move: String,
    /// AutomaticErrorRecovery's answer.
    pub recovery: String,
    /// The new motion's stop reason.
    pub stop_reason: Option<String>,
    /// Its cycles.
    pub cycles: u64,
    /// Whether it finished cleanly (Move Success).
    pub finished: bool,
    /// Its capture.
    pub capture: PathBuf,
}

/// What a virtual handover run did.
#[derive(Debug)]
pub struct VirtualHandoverRun {
    /// As `bridge run` reports it.
    pub report: RunReport,
    /// How the motion ended on the FCI.
    pub motion_end: String,
    /// Robot reflexes (ReflexAborted Move responses).
    pub reflexes: u64,
    /// The `reflex_reason` names of the last reflex.
    pub last_reflex: Vec<String>,
    /// The robot's counters of its last motion.
    pub robot_motion: drivers::franka::robot_core::MotionCounters,
    /// The FCI client's loop counters.
    pub client: drivers::franka::LoopStats,
    /// Garbage bytes written on the serial line.
    pub garbage_sent: u64,
    /// The station session's counters.
    pub serial: LinkStats,
    /// What each wire did.
    pub wires: BTreeMap<String, WireStats>,
    /// The world's ground truth.
    pub trace: Vec<HandoverTruth>,
    /// The world's object events.
    pub events: Vec<ObjectEvent>,
    /// The recovery, when asked for.
    pub recovery: Option<Recovery>,
    /// Virtual time simulated (s).
    pub virtual_s: f64,
    /// Wall time it took (s).
    pub wall_s: f64,
}

/// The emulated robot on the far side of the virtual FCI wires: the Franka emulator's
/// connection and 1 kHz loop around [`RobotCore`], without sockets.
struct VirtualRobot {
    version: Version,
    physics: Option<Box<dyn FrankaPhysics>>,
    core: Option<RobotCore>,
    framer: TcpFramer,
    chosen: Option<RobotCommand>,
    latched: Option<protocol::fci::Errors>,
    reflexes: u64,
    last_reflex: Vec<String>,
    tx: [u8; STATE_MAX_SIZE],
}

impl VirtualRobot {
    fn tcp_in(&mut self, bytes: &[u8], out: &mut Vec<Vec<u8>>) -> Result<()> {
        self.framer.push(bytes);
        while let Some(m) = self.framer.next_message().context("robot: framing")? {
            let (h, raw) = (m.header, m.bytes.to_vec());
            self.request(h, &raw, out)?;
        }
        Ok(())
    }

    fn request(&mut self, h: Header, raw: &[u8], out: &mut Vec<Vec<u8>>) -> Result<()> {
        let Some(core) = self.core.as_mut() else {
            let (_, c) = ConnectRequest::decode_message(raw).context("robot: first request")?;
            let version = match c.version {
                5 => Version::V5,
                10 => Version::V10,
                v => bail!("robot: unknown library version {v}"),
            };
            self.version = version;
            let mut physics = self.physics.take().context("robot: one connection only")?;
            physics.reset(Q_READY);
            let mut core = RobotCore::new(version, physics);
            if let Some(e) = self.latched {
                core.latch_errors(e);
            }
            self.core = Some(core);
            out.push(
                Response::Connect(ConnectResponse {
                    status: ConnectStatus::Success,
                    version: c.version,
                })
                .to_vec(version, h.command_id)?,
            );
            return Ok(());
        };
        let (_, request) = Request::decode(self.version, raw).context("robot: request")?;
        let response = match request {
            Request::GetRobotModel => Some(Response::GetRobotModel(GetRobotModelResponse {
                status: GetRobotModelStatus::Success,
                urdf: drivers::franka::urdf::panda_urdf(),
            })),
            Request::LoadModelLibrary(_) => {
                Some(Response::LoadModelLibrary(LoadModelLibraryResponse {
                    status: LoadModelLibraryStatus::Error,
                    library: Vec::new(),
                }))
            }
            Request::Connect(_) => bail!("robot: a second Connect"),
            other => core.handle(h.command_id, &other),
        };
        if let Some(r) = response {
            out.push(r.to_vec(self.version, h.command_id)?);
        }
        Ok(())
    }

    fn command_in(&mut self, bytes: &[u8]) {
        let Some(core) = self.core.as_ref() else {
            return;
        };
        if let Ok(c) = RobotCommand::decode(self.version, bytes)
            && c.message_id == core.state().message_id
            && core.in_motion()
        {
            self.chosen = Some(c);
        }
    }

    /// One 1 ms tick: the command chosen, the core's step; returns the state datagram and a
    /// deferred response.
    fn tick(&mut self, tcp_out: &mut Vec<Vec<u8>>) -> Option<Vec<u8>> {
        let core = self.core.as_mut()?;
        let chosen = self.chosen.take();
        let before = core.state().robot_mode;
        if let Some((id, resp)) = core.tick(chosen.as_ref()) {
            if resp == Response::Move(MoveStatus::ReflexAborted) {
                self.reflexes += 1;
                self.last_reflex = core
                    .state()
                    .reflex_reason
                    .names()
                    .map(str::to_owned)
                    .collect();
            }
            if let Ok(b) = resp.to_vec(self.version, id) {
                tcp_out.push(b);
            }
        }
        let after = core.state().robot_mode;
        if after != before {
            match after {
                RobotMode::Reflex => self.latched = Some(core.state().errors),
                RobotMode::Idle => self.latched = None,
                _ => {}
            }
        }
        let n = core.state().encode(self.version, &mut self.tx).ok()?;
        Some(self.tx.get(..n).unwrap_or(&[]).to_vec())
    }
}

/// The emulated Franka Hand's server (the gripper emulator's connection logic around
/// [`HandSim`]), without sockets.
struct VirtualHand {
    sim: Arc<Mutex<HandSim>>,
    framer: gripper::GripperFramer,
    connected: bool,
    kinds: BTreeMap<u32, gripper::CommandKind>,
}

fn hand_status(o: ActionOutcome) -> gripper::Status {
    match o {
        ActionOutcome::Success => gripper::Status::Success,
        ActionOutcome::Fail => gripper::Status::Fail,
        ActionOutcome::Unsuccessful => gripper::Status::Unsuccessful,
        ActionOutcome::Aborted => gripper::Status::Aborted,
    }
}

impl VirtualHand {
    fn sim(&self) -> std::sync::MutexGuard<'_, HandSim> {
        self.sim.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn reply(&mut self, id: u32, o: ActionOutcome, out: &mut Vec<Vec<u8>>) -> Result<()> {
        let s = hand_status(o);
        let r = match self.kinds.remove(&id) {
            Some(gripper::CommandKind::Homing) => gripper::Response::Homing(s),
            Some(gripper::CommandKind::Grasp) => gripper::Response::Grasp(s),
            Some(gripper::CommandKind::Move) => gripper::Response::Move(s),
            Some(gripper::CommandKind::Stop) => gripper::Response::Stop(s),
            Some(gripper::CommandKind::Connect) | None => return Ok(()),
        };
        out.push(r.to_vec(id)?);
        Ok(())
    }

    fn tcp_in(&mut self, bytes: &[u8], out: &mut Vec<Vec<u8>>) -> Result<()> {
        use gripper::{CommandKind as K, Request as R};
        self.framer.push(bytes);
        let mut requests = Vec::new();
        while let Some(m) = self.framer.next_message().context("hand: framing")? {
            requests.push(R::decode(m.bytes).context("hand: request")?);
        }
        for (h, req) in requests {
            let id = h.command_id;
            if !self.connected {
                let R::Connect { version, .. } = req else {
                    bail!("hand: first request is not Connect");
                };
                let status = if version == gripper::VERSION {
                    gripper::ConnectStatus::Success
                } else {
                    gripper::ConnectStatus::IncompatibleLibraryVersion
                };
                out.push(
                    gripper::Response::Connect {
                        status,
                        version: gripper::VERSION,
                    }
                    .to_vec(id)?,
                );
                self.connected = status == gripper::ConnectStatus::Success;
                continue;
            }
            let action = match req {
                R::Homing => Some((K::Homing, Action::Homing)),
                R::Move { width, speed } => Some((K::Move, Action::Move { width, speed })),
                R::Grasp(g) => Some((
                    K::Grasp,
                    Action::Grasp {
                        width: g.width,
                        epsilon_inner: g.epsilon_inner,
                        epsilon_outer: g.epsilon_outer,
                        speed: g.speed,
                        force: g.force,
                    },
                )),
                R::Stop => {
                    self.kinds.insert(id, K::Stop);
                    let aborted = self.sim().stop();
                    if let Some((a, o)) = aborted {
                        self.reply(a, o, out)?;
                    }
                    self.reply(id, ActionOutcome::Success, out)?;
                    None
                }
                R::Connect { .. } => bail!("hand: a second Connect"),
            };
            if let Some((kind, action)) = action {
                self.kinds.insert(id, kind);
                let done = self.sim().start(id, action);
                for (i, o) in done {
                    self.reply(i, o, out)?;
                }
            }
        }
        Ok(())
    }

    fn tick(&mut self, out: &mut Vec<Vec<u8>>) -> Result<()> {
        let done = self.sim().step(1e-3);
        if let Some((id, o)) = done {
            self.reply(id, o, out)?;
        }
        Ok(())
    }
}

/// The bridge's Franka Hand client without I/O: Connect, then one action at a time (the
/// newest command of the controller; one arriving while an action runs waits for it), each
/// result as the controller's [`GripperFeedback`].
struct HandClient {
    framer: gripper::GripperFramer,
    connected: bool,
    next_id: u32,
    /// The outstanding action: (request id, controller seq).
    busy: Option<(u32, u32)>,
    waiting: Option<(u32, GripperRequest)>,
    last_seq: u32,
    result: GripperFeedback,
}

impl HandClient {
    fn connect(&mut self) -> Result<Vec<u8>> {
        Ok(gripper::Request::Connect {
            version: gripper::VERSION,
            udp_port: BRIDGE_UDP_PORT + 1,
        }
        .to_vec(0)?)
    }

    fn command(&mut self, seq: u32, request: GripperRequest) -> Result<Option<Vec<u8>>> {
        if seq == self.last_seq {
            return Ok(None);
        }
        self.last_seq = seq;
        if self.busy.is_some() || !self.connected {
            self.waiting = Some((seq, request));
            return Ok(None);
        }
        self.send(seq, request)
    }

    fn send(&mut self, seq: u32, request: GripperRequest) -> Result<Option<Vec<u8>>> {
        let r = match request {
            GripperRequest::Grasp {
                width,
                speed,
                force,
                epsilon,
            } => gripper::Request::Grasp(gripper::GraspRequest {
                width,
                epsilon_inner: epsilon,
                epsilon_outer: epsilon,
                speed,
                force,
            }),
            GripperRequest::Open { width, speed } => gripper::Request::Move { width, speed },
            GripperRequest::None => return Ok(None),
        };
        let id = self.next_id;
        self.next_id += 1;
        self.busy = Some((id, seq));
        Ok(Some(r.to_vec(id)?))
    }

    /// Bytes from the hand; returns a next request to send, if one waited.
    fn tcp_in(&mut self, bytes: &[u8]) -> Result<Option<Vec<u8>>> {
        self.framer.push(bytes);
        let mut next = None;
        while let Some(m) = self.framer.next_message().context("hand client: framing")? {
            let (h, r) = gripper::Response::decode(m.bytes).context("hand client: response")?;
            match r {
                gripper::Response::Connect { status, .. } => {
                    if status != gripper::ConnectStatus::Success {
                        bail!("the Franka Hand refused the connection");
                    }
                    self.connected = true;
                }
                gripper::Response::Homing(s)
                | gripper::Response::Grasp(s)
                | gripper::Response::Move(s)
                | gripper::Response::Stop(s) => {
                    if let Some((id, seq)) = self.busy
                        && id == h.command_id
                    {
                        self.busy = None;
                        self.result = GripperFeedback {
                            seq,
                            result: if s == gripper::Status::Success {
                                GripperResult::Success
                            } else {
                                GripperResult::Failure
                            },
                        };
                    }
                }
            }
        }
        if self.busy.is_none()
            && self.connected
            && let Some((seq, r)) = self.waiting.take()
        {
            next = self.send(seq, r)?;
        }
        Ok(next)
    }
}

/// Every wire of the run.
struct Wires {
    state: VirtualLink,
    command: VirtualLink,
    tcp_up: VirtualLink,
    tcp_down: VirtualLink,
    hand_up: VirtualLink,
    hand_down: VirtualLink,
    serial_up: VirtualLink,
    serial_down: VirtualLink,
}

impl Wires {
    fn new(l: &HandoverLinks, seed: u64) -> Self {
        let s = |k: u64| seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(k);
        Self {
            state: VirtualLink::new(l.fci_state.clone(), s(1)),
            command: VirtualLink::new(l.fci_command.clone(), s(2)),
            tcp_up: VirtualLink::new(l.fci_tcp.clone(), s(3)),
            tcp_down: VirtualLink::new(l.fci_tcp.clone(), s(4)),
            hand_up: VirtualLink::new(l.gripper_tcp.clone(), s(5)),
            hand_down: VirtualLink::new(l.gripper_tcp.clone(), s(6)),
            serial_up: VirtualLink::new(l.serial.clone(), s(7)),
            serial_down: VirtualLink::new(l.serial.clone(), s(8)),
        }
    }

    fn next_due(&self) -> Option<u64> {
        [
            &self.state,
            &self.command,
            &self.tcp_up,
            &self.tcp_down,
            &self.hand_up,
            &self.hand_down,
            &self.serial_up,
            &self.serial_down,
        ]
        .iter()
        .filter_map(|l| l.poll_timeout())
        .min()
    }

    fn stats(&self) -> BTreeMap<String, WireStats> {
        [
            ("fci_state", &self.state),
            ("fci_command", &self.command),
            ("fci_tcp_to_robot", &self.tcp_up),
            ("fci_tcp_to_bridge", &self.tcp_down),
            ("hand_tcp_to_hand", &self.hand_up),
            ("hand_tcp_to_bridge", &self.hand_down),
            ("serial_to_station", &self.serial_up),
            ("serial_to_bridge", &self.serial_down),
        ]
        .into_iter()
        .map(|(n, l)| (n.to_owned(), l.stats()))
        .collect()
    }
}

/// Raw frames for the capture, in the order they crossed.
#[derive(Default)]
struct Frames(Vec<(&'static str, WireFrame)>);

impl Frames {
    fn push(
        &mut self,
        clock: &Clock,
        device: &'static str,
        direction: TapDirection,
        transport: TapTransport,
        peer: Option<SocketAddr>,
        bytes: &[u8],
    ) {
        let now = clock.now_ns();
        let kept = bytes.get(..drivers::tap::MAX_FRAME_BYTES).unwrap_or(bytes);
        self.0.push((
            device,
            WireFrame {
                mono_ns: now,
                wall_ns: clock.wall_of(now),
                direction,
                transport,
                peer,
                wire_len: u32::try_from(bytes.len()).unwrap_or(u32::MAX),
                bytes: kept.to_vec(),
            },
        ));
    }
}

/// The motion on the bridge side: the loop, its ring and the recorder.
struct Motion {
    lp: HandoverLoop,
    log: RingWriter<HandoverRecord>,
    recorder: HandoverRecorder,
    stop_at: Option<u64>,
    finishing: bool,
    capture_path: PathBuf,
}

fn open_capture(
    path: &Path,
    loaded: &LoadedConfig,
    clock: &Clock,
    command_line: &str,
    seed: u64,
) -> Result<Capture> {
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let run_info = pb::RunInfo {
        wall_time: Some(wall_time(clock.wall_ns())),
        software_version: env!("CARGO_PKG_VERSION").to_owned(),
        config_toml: loaded.text.clone(),
        config_path: loaded.path.clone(),
        realtime_granted: false,
        realtime_refusals: vec!["virtual clock: lock-step harness, no real-time thread".into()],
        command_line: command_line.to_owned(),
        clock: "virtual".to_owned(),
        seed,
    };
    Capture::create(
        path,
        &CaptureOptions {
            compress: loaded.config.capture.compress,
            ..CaptureOptions::default()
        },
        &run_info,
    )
}

fn start_motion(
    opts: &VirtualHandoverOptions,
    params: &HandoverParams,
    clock: &Clock,
    path: &Path,
) -> Result<Motion> {
    let cfg = &opts.loaded.config;
    let capture = open_capture(
        path,
        &opts.loaded,
        clock,
        "bridge demo handover --clock virtual",
        opts.seed,
    )?;
    let rec_opts = RecorderOptions {
        channels: cfg.capture.channels.clone(),
        timing_every: std::time::Duration::from_secs_f64(cfg.capture.timing_every_s),
        wall_offset_ns: i128::from(clock.wall_of(0)),
        period_ns: FRANKA_PERIOD_NS,
    };
    let (log, ring) = log_ring(crate::experiment::runtime::RING_CAPACITY);
    let recorder = HandoverRecorder::new(
        capture,
        ring,
        rec_opts,
        cfg.safety.imu_max_age_ms,
        Vec::new(),
        params.ee_frame,
        clock.clone(),
    )?;
    Ok(Motion {
        lp: HandoverLoop::new(
            HandoverController::new(params.clone()),
            FrankaSupervisor::new(FrankaLimits::from_config(&cfg.safety)),
            None,
        ),
        log,
        recorder,
        stop_at: None,
        finishing: false,
        capture_path: path.to_owned(),
    })
}

fn motion_report(
    m: Motion,
    client: &ClientSession,
    serial: LinkStats,
) -> Result<(RunReport, LoopSummary)> {
    let Motion {
        lp,
        log,
        recorder,
        stop_at,
        capture_path,
        ..
    } = m;
    drop(log);
    let rec = recorder.finish()?;
    let timing = lp.stats().summary();
    Ok((
        RunReport {
            cycles: lp.cycles(),
            timing: timing.clone(),
            stop_reason: lp.stop_reason(),
            stop_mono_ns: stop_at,
            rt_refusals: vec!["virtual clock: lock-step harness, no real-time thread".into()],
            capture_path,
            captured_cycles: rec.cycles,
            safety_events: rec.safety_events,
            ring_drops: rec.ring_drops,
            commands_sent: client.stats().commands_sent,
            taps: rec.taps,
            capture: rec.capture,
            serial_link: Some(serial),
            netft_can: None,
        },
        timing,
    ))
}

/// What the run loop is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Stage {
    /// Connecting and calibrating.
    Setup,
    /// Move sent.
    Starting,
    /// In the motion.
    Running,
    /// The motion ended at this time; draining the wires briefly.
    Ended(u64),
    /// Recovery: a Move that must be refused.
    RefusedMove,
    /// Recovery: AutomaticErrorRecovery sent.
    Recovering,
    /// Recovery: the new motion.
    SecondRun,
    /// Done.
    Done,
}

/// Runs the handover on virtual time; see the module docs.
pub fn run_virtual_handover(opts: &VirtualHandoverOptions) -> Result<VirtualHandoverRun> {
    let wall_start = std::time::Instant::now();
    let cfg = &opts.loaded.config;
    let setup = cfg.handover_setup().map_err(anyhow::Error::msg)?;
    let (f, params, m) = (setup.franka, setup.params, setup.mtw);
    let vt = VirtualTime::new(START_NS, WALL_AT_ZERO_NS);
    let clock = Clock::virtual_clock(Arc::clone(&vt));

    // The world and the device cores.
    let world = SharedHandoverWorld::new(opts.world.clone());
    let hand_sim = Arc::new(Mutex::new(HandSim::new(HandConfig::default())));
    world.lock().set_fingers(Box::new(Arc::clone(&hand_sim)));
    let mut robot = VirtualRobot {
        version: Version::V10,
        physics: Some(Box::new(world.clone())),
        core: None,
        framer: TcpFramer::new(MAX_REQUEST),
        chosen: None,
        latched: None,
        reflexes: 0,
        last_reflex: Vec::new(),
        tx: [0; STATE_MAX_SIZE],
    };
    let mut hand = VirtualHand {
        sim: Arc::clone(&hand_sim),
        framer: gripper::GripperFramer::new(gripper::MAX_MESSAGE),
        connected: false,
        kinds: BTreeMap::new(),
    };
    let new_station =
        || StationDevice::new(StationEmulatorConfig::with_mtws(1), vec![world.hand_mtw()]);
    let mut station: Option<StationDevice> = Some(new_station());
    let mut station_framer = protocol::xbus::Framer::new();
    let mut station_next_frame_ns = START_NS;
    let mut station_epoch_ns = START_NS;

    let mut links = opts.links.clone();
    if let Some(VirtualFault::StateLoss(p)) = opts.fault {
        links.fci_state.loss = p;
    }
    let mut wires = Wires::new(&links, opts.seed);

    // The bridge's sessions.
    let ccfg = ClientConfig {
        udp_timeout: std::time::Duration::from_secs_f64(f.udp_timeout_ms / 1000.0),
        shaping: drivers::franka::rate_limit::TorqueShaping {
            limit_rate: f.rate_limit,
            cutoff_frequency: f.cutoff_frequency_hz,
        },
        ..ClientConfig::default()
    };
    let version = match drivers::franka::VersionChoice::from(f.version) {
        drivers::franka::VersionChoice::V5 => Version::V5,
        _ => Version::V10,
    };
    let mut client = ClientSession::new(version, SessionConfig::from(&ccfg));
    client.connect(START_NS, BRIDGE_UDP_PORT);
    let mut hand_client = HandClient {
        framer: gripper::GripperFramer::new(gripper::MAX_MESSAGE),
        connected: false,
        next_id: 1,
        busy: None,
        waiting: None,
        last_seq: 0,
        result: GripperFeedback::default(),
    };
    if f.gripper {
        let b = hand_client.connect()?;
        wires.hand_up.send(START_NS, &b);
    }
    let mut dcfg = StationDriverConfig::new(m.port.clone());
    dcfg.baud = m.baud;
    dcfg.channel = m.channel;
    dcfg.mtws = m.mtws;
    dcfg.join_timeout = std::time::Duration::from_secs_f64(m.join_timeout_s);
    dcfg.update_rate = m.rate_hz;
    let mut serial = StationSession::new(dcfg, START_NS);
    let mut tracker = HandTracker::new(m, orientation_config(m, params));
    let mut hand_slot: Stamped<HandSample> = Stamped::default();
    let mut calibrated = false;

    let tcp_peer = Some(SocketAddr::new(ROBOT_IP, protocol::fci::TCP_PORT));
    let udp_peer = Some(SocketAddr::new(ROBOT_IP, ROBOT_UDP_PORT));
    let mut frames = Frames::default();
    let mut motion: Option<Motion> = None;
    let mut first: Option<(RunReport, String)> = None;
    let mut motion_end = String::new();
    let mut stage = Stage::Setup;
    let mut recovery: Option<Recovery> = None;
    let mut second_end_at: Option<u64> = None;

    let mut next_tick = START_NS + MS;
    let mut garbage_sent = 0u64;
    let mut garbage_done = false;
    let mut unplugged_at: Option<u64> = None;
    let mut done_at: Option<u64> = None;
    let mut last_progress = START_NS;
    let budget_end = START_NS + ((opts.seconds + 120.0) * 1e9) as u64;
    let n_objects = opts.world.operator.objects.len();

    while stage != Stage::Done {
        // The next event: the robot's tick, a delivery, a session's timeout, a station frame.
        let mut t = next_tick;
        for c in [
            wires.next_due(),
            client.poll_timeout(),
            serial.poll_timeout(),
            station
                .as_ref()
                .filter(|s| {
                    s.state() == drivers::xsens::station_emulator::StationState::Measurement
                })
                .map(|_| station_next_frame_ns),
        ]
        .into_iter()
        .flatten()
        {
            t = t.min(c);
        }
        let now = t.max(clock.now_ns());
        vt.advance_to(now);
        if now > budget_end {
            bail!(
                "the virtual run did not end within {:.0} s",
                opts.seconds + 120.0
            );
        }

        // Deliveries to the devices.
        let mut tcp_out = Vec::new();
        while let Some(b) = wires.tcp_up.poll_recv(now) {
            robot.tcp_in(&b, &mut tcp_out)?;
        }
        while let Some(b) = wires.command.poll_recv(now) {
            robot.command_in(&b);
        }
        let mut hand_out = Vec::new();
        while let Some(b) = wires.hand_up.poll_recv(now) {
            hand.tcp_in(&b, &mut hand_out)?;
        }
        while let Some(b) = wires.serial_up.poll_recv(now) {
            if let Some(st) = station.as_mut() {
                st.set_time((now - station_epoch_ns) as f64 * 1e-9);
                let mut replies = Vec::new();
                station_framer.push_all(&b, |fr| replies.extend(st.handle(&fr)));
                for r in replies {
                    if let Ok(bytes) = r.to_bytes() {
                        wires.serial_down.send(now, &bytes);
                    }
                }
            }
        }

        // The robot's and the Hand's 1 kHz tick (the world steps inside the robot's physics).
        if now >= next_tick {
            next_tick += MS;
            if let Some(datagram) = robot.tick(&mut tcp_out) {
                wires.state.send(now, &datagram);
            }
            hand.tick(&mut hand_out)?;
        }
        for b in tcp_out {
            wires.tcp_down.send(now, &b);
        }
        for b in hand_out {
            wires.hand_down.send(now, &b);
        }

        // The station's update period.
        if let Some(st) = station.as_mut()
            && st.state() == drivers::xsens::station_emulator::StationState::Measurement
            && now >= station_next_frame_ns
        {
            let period = 1_000_000_000 / u64::from(st.update_rate().max(1));
            station_next_frame_ns = now + period;
            st.set_time((now - station_epoch_ns) as f64 * 1e-9);
            for fr in st.next_frame() {
                if let Ok(bytes) = fr.to_bytes() {
                    wires.serial_down.send(now, &bytes);
                }
            }
        } else if station.as_ref().is_some_and(|s| {
            s.state() != drivers::xsens::station_emulator::StationState::Measurement
        }) {
            station_next_frame_ns = now;
        }

        // Faults on the serial line, by script time.
        let script = {
            let w = world.lock();
            w.script_start().map(|s| w.time() - s)
        };
        if let Some(VirtualFault::SerialGarbage { at_s, bytes }) = opts.fault
            && !garbage_done
            && script.is_some_and(|s| s >= at_s)
            && station.is_some()
        {
            let noise: Vec<u8> = (0..bytes)
                .map(|i| (i as u8).wrapping_mul(37).wrapping_add(opts.seed as u8) | 0x01)
                .collect();
            wires.serial_down.send(now, &noise);
            garbage_sent += noise.len() as u64;
            garbage_done = true;
        }
        if let Some(VirtualFault::ImuUnplug { at_s, for_s }) = opts.fault {
            if unplugged_at.is_none() && script.is_some_and(|s| s >= at_s) {
                // The port goes: the session sees end of file, bytes in flight are lost.
                unplugged_at = Some(now);
                station = None;
                while wires.serial_down.poll_recv(u64::MAX).is_some() {}
                while wires.serial_up.poll_recv(u64::MAX).is_some() {}
                serial.closed(now);
            }
            if let Some(u) = unplugged_at
                && station.is_none()
                && now >= u + (for_s * 1e9) as u64
            {
                station = Some(new_station());
                station_epoch_ns = now;
                station_framer = protocol::xbus::Framer::new();
            }
        }

        // The bridge: the station session and the hand orientation.
        if serial.wants_open(now) {
            if station.is_some() {
                // Opening drains the port's stale input.
                while wires.serial_down.poll_recv(u64::MAX).is_some() {}
                serial.opened(now);
            } else {
                serial.open_failed(now, "No such file or directory (os error 2)");
            }
        }
        while let Some(b) = wires.serial_down.poll_recv(now) {
            serial.handle_bytes(now, &b);
        }
        serial.handle_timeout(now);
        while let Some(b) = serial.poll_transmit() {
            if station.is_some() {
                wires.serial_up.send(now, &b);
            }
        }
        while let Some((dir, b)) = serial.poll_tap() {
            frames.push(&clock, "mtw", dir, TapTransport::Serial, None, &b);
        }
        while let Some(e) = serial.poll_event() {
            let u = tracker.on_event(&e, now);
            if let Some(s) = u.publish {
                hand_slot = Stamped {
                    t_ns: s.hand.t_ns,
                    seq: hand_slot.seq + 1,
                    value: s,
                };
                calibrated = true;
            }
        }

        // The bridge: the Hand client.
        while let Some(b) = wires.hand_down.poll_recv(now) {
            if let Some(next) = hand_client.tcp_in(&b)? {
                wires.hand_up.send(now, &next);
            }
        }

        // The bridge: the FCI session.
        while let Some(b) = wires.tcp_down.poll_recv(now) {
            frames.push(
                &clock,
                "franka",
                TapDirection::Rx,
                TapTransport::Tcp,
                tcp_peer,
                &b,
            );
            client.handle_tcp(now, &b);
        }
        while let Some(b) = wires.state.poll_recv(now) {
            frames.push(
                &clock,
                "franka",
                TapDirection::Rx,
                TapTransport::Udp,
                udp_peer,
                &b,
            );
            client.handle_udp(now, &b);
        }
        client.handle_timeout(now);
        while let Some(e) = client.poll_event() {
            match (stage, e) {
                (_, SessionEvent::Failed(ClientError::IncompatibleVersion { server: 5, .. }))
                    if client.version() == Version::V10 =>
                {
                    client = ClientSession::new(Version::V5, SessionConfig::from(&ccfg));
                    client.connect(now, BRIDGE_UDP_PORT);
                }
                (_, SessionEvent::Failed(e)) => bail!("FCI session failed: {e}"),
                (_, SessionEvent::Connected) => {
                    if client.state().robot_mode != RobotMode::Idle {
                        bail!(
                            "the robot is not idle (robot_mode {:?})",
                            client.state().robot_mode
                        );
                    }
                }
                (Stage::Starting | Stage::SecondRun, SessionEvent::MotionStarted) => {
                    stage = if stage == Stage::Starting {
                        Stage::Running
                    } else {
                        Stage::SecondRun
                    };
                    if stage == Stage::Running
                        && let Some(VirtualFault::CommandStall { after_ms, stall_ms }) = opts.fault
                    {
                        wires.state.add_stall(Stall {
                            start_ns: now + after_ms * MS,
                            duration_ns: stall_ms * MS,
                        });
                    }
                    if stage == Stage::SecondRun
                        && let Some(s) = opts.recover_for_s
                        && let Some(mo) = motion.as_mut()
                    {
                        mo.lp.set_end_of_run(now + (s * 1e9) as u64);
                    }
                }
                (_, SessionEvent::MotionEnded(r)) => {
                    let text = match &r {
                        Ok(()) => "finished (Move Success)".to_owned(),
                        Err(e) => e.to_string(),
                    };
                    match stage {
                        Stage::RefusedMove => {
                            let refused = recovery.get_or_insert_with(|| Recovery {
                                refused_move: String::new(),
                                recovery: String::new(),
                                stop_reason: None,
                                cycles: 0,
                                finished: false,
                                capture: PathBuf::new(),
                            });
                            refused.refused_move = text;
                            client.execute(now, &Request::AutomaticErrorRecovery)?;
                            stage = Stage::Recovering;
                        }
                        Stage::Starting | Stage::SecondRun if motion.is_none() => {
                            bail!("the motion ended before it started: {text}");
                        }
                        _ => {
                            if let Some(mo) = motion.as_mut() {
                                if let Err(e) = &r {
                                    let code = client.state().robot_mode.code();
                                    let reason = match e {
                                        ClientError::MotionAborted { .. } => {
                                            StopReason::RobotReflex { code }
                                        }
                                        _ => StopReason::StaleInput {
                                            input: Input::RobotState,
                                            age_ns: client.config().udp_timeout_ns,
                                            budget_ns: client.config().udp_timeout_ns,
                                        },
                                    };
                                    if let Some(rec) = mo.lp.robot_stopped(reason, now) {
                                        mo.log.push(rec);
                                    }
                                    mo.stop_at.get_or_insert(now);
                                }
                            }
                            if stage == Stage::SecondRun {
                                if let Some(rv) = recovery.as_mut() {
                                    rv.finished = r.is_ok();
                                }
                                second_end_at = Some(now);
                            } else {
                                motion_end = text;
                            }
                            stage = Stage::Ended(now);
                        }
                    }
                }
                (Stage::Recovering, SessionEvent::Response(resp)) => {
                    if let Some(rv) = recovery.as_mut() {
                        rv.recovery = format!("{resp:?}");
                    }
                    let path = recovered_path(&opts.capture_path);
                    motion = Some(start_motion(opts, params, &clock, &path)?);
                    client.reset_stats();
                    client.start_torque_control(now)?;
                    stage = Stage::SecondRun;
                }
                (_, _) => {}
            }
        }
        // Setup done: calibrated, connected, the Hand connected → the motion.
        if stage == Stage::Setup
            && calibrated
            && client.phase() == drivers::franka::session::Phase::Idle
            && (!f.gripper || hand_client.connected)
        {
            motion = Some(start_motion(opts, params, &clock, &opts.capture_path)?);
            client.start_torque_control(now)?;
            stage = Stage::Starting;
        }

        // The cycle.
        if let Some(mo) = motion.as_mut()
            && matches!(stage, Stage::Running | Stage::SecondRun)
            && let Some(state) = client.take_fresh_state()
        {
            // The operator's stop: half a second after the last object is back, or the cap.
            let (returned, phase) = {
                let w = world.lock();
                (w.operator().returned().len(), w.operator().phase())
            };
            if stage == Stage::Running
                && done_at.is_none()
                && (returned >= n_objects
                    || phase == hil_tests::world::operator::HandoverPhase::Done)
            {
                done_at = Some(now);
            }
            let operator_stop = stage == Stage::Running
                && (done_at.is_some_and(|d| now >= d + 500 * MS)
                    || script.is_some_and(|s| s > opts.seconds));
            let inputs = HandoverInputs {
                state,
                hand: hand_slot,
                gripper: hand_client.result,
                operator_stop,
            };
            let (step, mut record) = mo.lp.step(now, &inputs);
            mo.lp.account(&mut record, 0);
            mo.log.push(record);
            if step.triggered.is_some() {
                mo.stop_at.get_or_insert(now);
            }
            if let Some(c) = step.gripper
                && let Some(r) = c.request
                && let Some(b) = hand_client.command(c.seq, r)?
            {
                wires.hand_up.send(now, &b);
            }
            if !mo.finishing {
                client.send_torques(now, &step.tau, step.finish)?;
                mo.finishing = step.finish;
            }
        }
        // What the session sends.
        while let Some(b) = client.poll_transmit_tcp() {
            frames.push(
                &clock,
                "franka",
                TapDirection::Tx,
                TapTransport::Tcp,
                tcp_peer,
                &b,
            );
            wires.tcp_up.send(now, &b);
        }
        while let Some(b) = client.poll_transmit_udp() {
            frames.push(
                &clock,
                "franka",
                TapDirection::Tx,
                TapTransport::Udp,
                udp_peer,
                &b,
            );
            wires.command.send(now, &b);
        }
        // The recorder, synchronously.
        if let Some(mo) = motion.as_mut() {
            for (device, fr) in frames.0.drain(..) {
                mo.recorder.wire_frame(device, &fr)?;
            }
            mo.recorder.pump()?;
        } else {
            frames.0.clear();
        }

        // After the motion: 40 ms for the last frames, then the report; maybe a recovery.
        if let Stage::Ended(at) = stage
            && now >= at + 40 * MS
        {
            let mo = motion.take().context("no motion")?;
            let (report, _) = motion_report(mo, &client, serial.stats())?;
            if second_end_at.is_some() {
                if let Some(rv) = recovery.as_mut() {
                    rv.stop_reason = report.stop_reason.map(|r| r.code().to_owned());
                    rv.cycles = report.cycles;
                    rv.capture = report.capture_path.clone();
                }
                stage = Stage::Done;
            } else {
                let reflex = matches!(report.stop_reason, Some(StopReason::RobotReflex { .. }));
                first = Some((report, motion_end.clone()));
                if reflex && opts.recover_for_s.is_some() {
                    // A new motion before the recovery: the robot refuses it.
                    client.start_torque_control(now)?;
                    stage = Stage::RefusedMove;
                } else {
                    stage = Stage::Done;
                }
            }
        }

        if opts.progress && now >= last_progress + 5_000 * MS {
            last_progress = now;
            let w = world.lock();
            if let Some(tr) = w.trace().last() {
                eprintln!(
                    "virtual: t {:6.1} s  operator {:<15}  TCP→hand {:6.1} mm  returned {}/{}",
                    tr.time,
                    format!("{:?}", tr.phase),
                    tr.position_error * 1e3,
                    w.operator().returned().len(),
                    n_objects
                );
            }
        }
    }

    let (report, motion_end) = first.context("the run never started its motion")?;
    let (trace, events) = {
        let w = world.lock();
        (w.trace().to_vec(), w.events().to_vec())
    };
    let robot_motion = robot
        .core
        .as_ref()
        .map(RobotCore::motion_counters)
        .unwrap_or_default();
    Ok(VirtualHandoverRun {
        report,
        motion_end,
        reflexes: robot.reflexes,
        last_reflex: robot.last_reflex,
        robot_motion,
        client: client.stats().clone(),
        garbage_sent,
        serial: serial.stats(),
        wires: wires.stats(),
        trace,
        events,
        recovery,
        virtual_s: (clock.now_ns() - START_NS) as f64 * 1e-9,
        wall_s: wall_start.elapsed().as_secs_f64(),
    })
}

/// `<stem>-recovered.mcap` beside `path`.
pub fn recovered_path(path: &Path) -> PathBuf {
    let stem = path.file_stem().map_or_else(
        || "capture".to_owned(),
        |s| s.to_string_lossy().into_owned(),
    );
    path.with_file_name(format!("{stem}-recovered.mcap"))
}
