//! Paper B's transport experiment in lock step: the `TransportWorld` (a Sawyer, the guiding
//! hand, the F/T signal chain), the Sawyer's robot side ([`SawyerCore`]) and the Net F/T's RDT
//! service ([`RdtCore`]) on one side of seeded wires; the bridge's [`SawyerSession`] and
//! [`RdtSession`], its latest-value slots and the transport cycle core
//! ([`TransportLoop::step_at`]) on the other; the capture written by the same recorder as
//! `bridge run`'s. One thread, one virtual clock, no sockets, no sleeps.
//!
//! The loop advances virtual time to the next event — a 1 ms world tick, a datagram's
//! delivery, a device's or a session's timeout, the RT loop's deadline — and handles
//! everything due then, in a fixed order: wires into the devices, device publications, wires
//! into the bridge, session timeouts, the RT cycle. A host stall holds every bridge-side event
//! until its end.

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use controllers::transport::TransportController;
use drivers::clock::{Clock, VirtualTime};
use drivers::link::{LinkModel, LinkStats, VirtualLink};
use drivers::netft::rdt_core::RdtCore;
use drivers::netft::rdt_session::RdtSession;
use drivers::netft::source::SensorState;
use drivers::sawyer::{Received, SawyerCore, SawyerCoreConfig, SawyerSession};
use drivers::tap::{TapDirection, TapTransport, WireTap};
use hil_tests::plug::{
    GripPhase, SharedTransportWorld, TransportWorldConfig, TruthSample, netft_passthrough_model,
};
use protocol::netft::rdt::{self, RdtCommand};
use protocol::netft::tcp::CalInfoReply;
use protocol::sawyer::{self, JointCommand, Mode, datagram::Body};
use serde::{Deserialize, Serialize};

use crate::capture::{Capture, CaptureOptions, pb, wall_time};
use crate::config::{Config, LoadedConfig, NetFtTransport};
use crate::experiment::lockstep::{HostStall, START_NS, WALL_AT_ZERO_NS, stalled_until, wake_at};
use crate::experiment::record::RecorderOptions;
use crate::experiment::runtime::RunReport;
use crate::experiment::transport::cycle::{CycleInputs, RobotSample, TransportLoop, WrenchSample};
use crate::experiment::transport::record::TransportRecorder;
use crate::rt::{Stamped, Wake};
use crate::safety::sawyer::{RobotFlags, SawyerLimits, SawyerSupervisor};

const MS: u64 = 1_000_000;
/// The world's physics tick (ns).
const TICK_NS: u64 = MS;
/// Where the bridge believes the devices are (the capture's peer addresses).
const SAWYER_ADDR: SocketAddr = SocketAddr::new(IpAddr::V4(Ipv4Addr::new(127, 0, 0, 1)), 55_001);
const NETFT_ADDR: SocketAddr = SocketAddr::new(IpAddr::V4(Ipv4Addr::new(127, 0, 0, 1)), 49_152);

/// The four wires of the transport set-up, one [`LinkModel`] per direction.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TransportLinks {
    /// Net F/T → bridge (RDT records).
    pub netft_to_bridge: LinkModel,
    /// Bridge → Net F/T (RDT requests).
    pub bridge_to_netft: LinkModel,
    /// Sawyer → bridge (joint and robot states).
    pub sawyer_to_bridge: LinkModel,
    /// Bridge → Sawyer (commands and requests).
    pub bridge_to_sawyer: LinkModel,
}

/// A fault injected in a virtual run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VirtualFault {
    /// The Net F/T goes silent (answers nothing, streams nothing) this long (s) after the
    /// hand gripped.
    NetftStall(f64),
}

/// How a virtual transport run is set up.
#[derive(Debug, Clone, PartialEq)]
pub struct VirtualTransportOptions {
    /// Seed of the wires (the world has its own, in its configuration).
    pub seed: u64,
    /// The wires.
    pub links: TransportLinks,
    /// Pauses of the whole bridge process.
    pub host_stalls: Vec<HostStall>,
    /// A fault.
    pub fault: Option<VirtualFault>,
    /// Stop the run (operator stop) this long after the hand let go (s).
    pub stop_after_let_go_s: f64,
    /// Longest virtual run (s) before it is stopped regardless.
    pub max_seconds: f64,
    /// How long the world keeps running after the loop ended (s), to see the robot at rest.
    pub settle_s: f64,
}

impl Default for VirtualTransportOptions {
    fn default() -> Self {
        Self {
            seed: 7,
            links: TransportLinks::default(),
            host_stalls: Vec::new(),
            fault: None,
            stop_after_let_go_s: 3.0,
            max_seconds: 300.0,
            settle_s: 2.0,
        }
    }
}

/// What a transport run left for the evaluation (either clock).
#[derive(Debug)]
pub struct TransportRunResult {
    /// `bridge run`'s report.
    pub run: RunReport,
    /// The world's ground truth.
    pub trace: Vec<TruthSample>,
    /// When the hand gripped and let go (monotonic ns; let-go `u64::MAX` if it never did).
    pub held_window_ns: Option<(u64, u64)>,
    /// World time of the let-go (s).
    pub let_go_time: Option<f64>,
    /// World time at which the run was asked to stop (s): the stop ramp is not the scenario.
    pub stop_world_time: Option<f64>,
    /// When an injected F/T stall began (monotonic ns).
    pub stall_at_ns: Option<u64>,
    /// From the stall to the robot at rest (ms).
    pub stall_at_rest_ms: Option<f64>,
    /// What each wire did (virtual runs).
    pub links: Vec<(String, LinkStats)>,
    /// Wall-clock seconds the run took (virtual runs).
    pub elapsed_s: f64,
}

/// The calibration the bridge reads with READCALINFO, through the TCP codec (the emulator's
/// reply bytes, decoded as the driver decodes them).
fn calibration_over_tcp() -> Result<protocol::netft::Calibration> {
    let e = drivers::netft::NetFtEmulatorConfig::default();
    let reply = CalInfoReply {
        force_unit: e.force_unit,
        torque_unit: e.torque_unit,
        counts_per_force: e.sensor.counts_per_force,
        counts_per_torque: e.sensor.counts_per_torque,
        scale_factors: e.scale_factors,
    }
    .to_bytes();
    let decoded = CalInfoReply::decode(&reply).context("decoding READCALINFO")?;
    Ok(protocol::netft::Calibration::from_calinfo(&decoded)?)
}

/// One bridge-side frame to the capture's wire tap, stamped with virtual time.
fn tap(t: &WireTap, clock: &Clock, dir: TapDirection, peer: SocketAddr, bytes: &[u8]) {
    t.record_at(
        clock.now_ns(),
        clock.wall_ns(),
        dir,
        TapTransport::Udp,
        Some(peer),
        bytes,
    );
}

/// The bridge's start-up: Net F/T first sample (and bias), then the Sawyer's state, its
/// enable, its first joint state — as `bridge run`'s `connect`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Startup {
    WaitNetft,
    WaitRobot,
    Enabling,
    WaitJoints,
    Running,
    Done,
}

/// Runs the transport experiment of `loaded` on the world `world_cfg` in virtual time,
/// writing the capture to `capture_path`.
pub fn run(
    loaded: &LoadedConfig,
    world_cfg: TransportWorldConfig,
    capture_path: &Path,
    command_line: &str,
    opts: &VirtualTransportOptions,
) -> Result<TransportRunResult> {
    let begin = std::time::Instant::now();
    let cfg: &Config = &loaded.config;
    let setup = cfg.transport_setup().map_err(anyhow::Error::msg)?;
    let (s, n) = (setup.sawyer, setup.netft);
    if n.transport != NetFtTransport::Udp {
        bail!("the virtual clock runs the Net F/T over RDT (UDP) only");
    }
    let period_ns = cfg.period_ns();
    let time = VirtualTime::new(START_NS, WALL_AT_ZERO_NS);
    let clock = Clock::virtual_clock(time.clone());
    let t0 = clock.now_ns();

    // The devices.
    let world = SharedTransportWorld::new(world_cfg);
    let mut robot = SawyerCore::new(
        &SawyerCoreConfig {
            command_timeout_s: s.command_timeout_s,
            ..SawyerCoreConfig::default()
        },
        Box::new(world.clone()),
        t0,
    );
    let e = drivers::netft::NetFtEmulatorConfig::default();
    // As `NetFtEmulator::start`: the passthrough model in the device's units.
    let mut model = netft_passthrough_model();
    model.newtons_per_force_unit = e.force_unit.to_newtons();
    model.newton_metres_per_torque_unit = e.torque_unit.to_newton_metres();
    let mut sensor = SensorState::new(model, Box::new(world.clone()));
    let mut netft = RdtCore::new(
        t0,
        n.rate_hz.unwrap_or(e.rdt_rate_hz),
        e.buffer_size,
        e.control_commands_stop_stream,
    );
    let mut netft_alive = true;

    // The wires.
    let seed = opts.seed;
    let mut to_bridge_netft = VirtualLink::new(opts.links.netft_to_bridge.clone(), seed ^ 1);
    let mut to_netft = VirtualLink::new(opts.links.bridge_to_netft.clone(), seed ^ 2);
    let mut to_bridge_sawyer = VirtualLink::new(opts.links.sawyer_to_bridge.clone(), seed ^ 3);
    let mut to_sawyer = VirtualLink::new(opts.links.bridge_to_sawyer.clone(), seed ^ 4);
    for st in &opts.host_stalls {
        // What arrives while the bridge is paused waits until it runs again.
        to_bridge_netft.add_stall(*st);
        to_bridge_sawyer.add_stall(*st);
    }

    // The bridge's side.
    let driver_defaults = drivers::netft::NetFtDriverConfig::new(NETFT_ADDR.ip());
    let start_cmd = if driver_defaults.buffered {
        RdtCommand::StartBuffered
    } else {
        RdtCommand::StartRealtime
    };
    let mut rdt_session = RdtSession::new(
        start_cmd,
        driver_defaults.restart_timeout.as_nanos() as u64,
        calibration_over_tcp()?,
        t0,
    );
    let client_defaults = drivers::sawyer::SawyerClientConfig::new(SAWYER_ADDR);
    let mut sawyer_session = SawyerSession::new(client_defaults.stale_after.as_nanos() as u64);
    let mut netft_slot: Stamped<WrenchSample> = Stamped::default();
    let mut robot_slot: Stamped<RobotSample> = Stamped::default();
    let limits = SawyerLimits::from_config(&cfg.safety, period_ns);
    let mut lp = TransportLoop::new(
        TransportController::new(*setup.params),
        SawyerSupervisor::new(limits),
        period_ns,
        None,
    );

    // The capture, as `bridge run` opens it.
    let run_info = pb::RunInfo {
        wall_time: Some(wall_time(clock.wall_ns())),
        software_version: env!("CARGO_PKG_VERSION").to_owned(),
        config_toml: loaded.text.clone(),
        config_path: loaded.path.clone(),
        realtime_granted: false,
        realtime_refusals: vec!["virtual clock: no real-time thread".to_owned()],
        command_line: command_line.to_owned(),
        clock: "virtual".to_owned(),
        seed,
    };
    let capture = Capture::create(
        capture_path,
        &CaptureOptions {
            compress: cfg.capture.compress,
            ..CaptureOptions::default()
        },
        &run_info,
    )?;
    let (netft_tap, netft_tap_r) =
        drivers::tap::wire_tap("netft", crate::experiment::runtime::TAP_BYTES);
    let (sawyer_tap, sawyer_tap_r) =
        drivers::tap::wire_tap("sawyer", crate::experiment::runtime::TAP_BYTES);
    let mut recorder = TransportRecorder::new(
        capture,
        RecorderOptions {
            channels: cfg.capture.channels.clone(),
            timing_every: std::time::Duration::from_secs_f64(cfg.capture.timing_every_s),
            wall_offset_ns: i128::from(WALL_AT_ZERO_NS),
            period_ns,
        },
        cfg.safety.ramp_down_s,
        vec![netft_tap_r, sawyer_tap_r],
    )?;

    let mut out = Vec::with_capacity(4);
    let mut rdt_buf = [0u8; rdt::MAX_DATAGRAM_LEN];
    let stamp = |clock: &Clock| protocol::sawyer::Timestamp {
        monotonic_ns: clock.now_ns(),
        wall_clock_ns: i64::try_from(clock.wall_ns()).unwrap_or(i64::MAX),
    };
    // The bridge's requests to the Sawyer.
    let send_to_sawyer =
        |session: &mut SawyerSession, link: &mut VirtualLink, clock: &Clock, body: Body| {
            let d = session.datagram(stamp(clock), body);
            if let Ok(bytes) = sawyer::encode_datagram_to_vec(&d) {
                tap(&sawyer_tap, clock, TapDirection::Tx, SAWYER_ADDR, &bytes);
                link.send(clock.now_ns(), &bytes);
            }
        };
    // Registers with the robot (`SawyerClient::connect`): the command timeout, the rate.
    send_to_sawyer(
        &mut sawyer_session,
        &mut to_sawyer,
        &clock,
        Body::SetCommandTimeout(sawyer::SetCommandTimeout {
            timeout_s: s.command_timeout_s,
        }),
    );
    send_to_sawyer(
        &mut sawyer_session,
        &mut to_sawyer,
        &clock,
        Body::SetPublishRate(sawyer::SetPublishRate {
            rate_hz: s.joint_state_rate_hz,
        }),
    );

    let mut startup = Startup::WaitNetft;
    let mut bias_pending_until: Option<u64> = None;
    let mut next_tick = t0 + TICK_NS;
    let mut next_deadline: Option<u64> = None;
    let mut operator_stop = false;
    let mut stop_world_time = None;
    let mut gripped_ns = None;
    let mut let_go_ns = None;
    let mut let_go_time = None;
    let mut stall_at_ns = None;
    let mut stall_at_rest_ms = None;
    let mut stop_mono_ns = None;
    let mut loop_end_ns: Option<u64> = None;
    let cap_ns = t0 + (opts.max_seconds * 1e9) as u64;
    let mut commands_sent = 0u64;

    loop {
        let now = clock.now_ns();
        // Device-side events and the world.
        let mut next = next_tick;
        for t in [
            to_sawyer.poll_timeout(),
            to_netft.poll_timeout(),
            netft_alive.then(|| netft.poll_timeout()).flatten(),
            Some(robot.poll_timeout()),
        ]
        .into_iter()
        .flatten()
        {
            next = next.min(t.max(now));
        }
        // Bridge-side events, held while the host stalls.
        if loop_end_ns.is_none() {
            let bridge_events = [
                to_bridge_netft.poll_timeout(),
                to_bridge_sawyer.poll_timeout(),
                Some(rdt_session.poll_timeout()),
                sawyer_session.poll_timeout(),
                next_deadline,
                bias_pending_until,
            ];
            for t in bridge_events.into_iter().flatten() {
                let t = t.max(now);
                next = next.min(stalled_until(&opts.host_stalls, t).unwrap_or(t));
            }
        }
        time.advance_to(next);
        let now = clock.now_ns();
        let bridge_runs = stalled_until(&opts.host_stalls, now).is_none();

        // 1. Wires into the devices.
        while let Some(b) = to_sawyer.poll_recv(now) {
            if let Ok(d) = sawyer::decode_datagram(&b) {
                robot.handle(now, d);
            }
        }
        while let Some(b) = to_netft.poll_recv(now) {
            if netft_alive {
                let _ = netft.handle_request(now, &b, &mut sensor);
            }
        }
        // 2. The world's tick and the devices' publications.
        if now >= next_tick {
            next_tick += TICK_NS;
        }
        out.clear();
        robot.poll(now, stamp(&clock), &mut out);
        for d in &out {
            if let Ok(bytes) = sawyer::encode_datagram_to_vec(d) {
                to_bridge_sawyer.send(now, &bytes);
            }
        }
        if netft_alive {
            while let Some((len, _)) = netft.poll_transmit(now, &mut sensor, &mut rdt_buf) {
                to_bridge_netft.send(now, rdt_buf.get(..len).unwrap_or_default());
            }
        }
        // The scenario: grip, let-go, the injected stall, the stop.
        let (phase, since_grip, world_time) = {
            let g = world.lock();
            let since = g.world.trace().last().map(|s| s.since_grip);
            (g.world.phase(), since, g.world.sawyer().time())
        };
        if matches!(phase, GripPhase::Holding(_)) && gripped_ns.is_none() {
            gripped_ns = Some(now);
        }
        if let GripPhase::LetGo(t) = phase
            && let_go_ns.is_none()
        {
            let_go_ns = Some(now);
            let_go_time = Some(t);
        }
        if let (Some(VirtualFault::NetftStall(after)), None) = (opts.fault, stall_at_ns)
            && since_grip.is_some_and(|t| t >= after)
        {
            netft_alive = false;
            netft.abandon_stream();
            stall_at_ns = Some(now);
        }
        let done = let_go_ns.is_some_and(|t| now >= t + (opts.stop_after_let_go_s * 1e9) as u64);
        if (done || now >= cap_ns) && !operator_stop && loop_end_ns.is_none() {
            operator_stop = true;
            stop_world_time = Some(world_time);
        }
        if let Some(end) = loop_end_ns {
            // The loop has ended: the world runs on until the robot rests (or settle_s).
            if let (Some(t0s), None) = (stall_at_ns, stall_at_rest_ms)
                && world.lock().world.sawyer().dq().norm() < 1e-3
            {
                stall_at_rest_ms = Some(now.saturating_sub(t0s) as f64 / 1e6);
            }
            if now >= end + (opts.settle_s * 1e9) as u64 {
                break;
            }
            continue;
        }
        if !bridge_runs {
            continue;
        }

        // 3. Wires into the bridge, and its sessions.
        while let Some(b) = to_bridge_sawyer.poll_recv(now) {
            tap(&sawyer_tap, &clock, TapDirection::Rx, SAWYER_ADDR, &b);
            if let Received::JointState(j) = sawyer_session.handle_datagram(now, &b) {
                let st = sawyer_session.status().unwrap_or_default();
                robot_slot = Stamped {
                    t_ns: j.mono_ns,
                    seq: robot_slot.seq + 1,
                    value: RobotSample {
                        q: j.position,
                        dq: j.velocity,
                        flags: RobotFlags {
                            enabled: st.enabled,
                            stopped: st.stopped,
                            error: st.error,
                        },
                    },
                };
            }
        }
        while let Some(b) = to_bridge_netft.poll_recv(now) {
            tap(&netft_tap, &clock, TapDirection::Rx, NETFT_ADDR, &b);
            if let Some(sample) = rdt_session.handle_datagram(now, &b)
                && startup != Startup::WaitNetft
                && bias_pending_until.is_none()
            {
                netft_slot = Stamped {
                    t_ns: sample.mono_ns,
                    seq: netft_slot.seq + 1,
                    value: crate::experiment::transport::wrench_sample(
                        &sample.wrench,
                        sample.status,
                    ),
                };
            }
        }
        rdt_session.handle_timeout(now);
        sawyer_session.handle_timeout(now);
        while sawyer_session.poll_event().is_some() {}

        // Start-up, as `bridge run` connects.
        match startup {
            Startup::WaitNetft if rdt_session.latest().is_some() => {
                if n.bias_on_start {
                    rdt_session.bias();
                    // `connect_netft_udp` waits up to 200 ms for the next sample after bias.
                    bias_pending_until = Some(now + 200 * MS);
                }
                startup = Startup::WaitRobot;
            }
            Startup::WaitRobot => {
                if bias_pending_until.is_some_and(|t| now >= t) {
                    bias_pending_until = None;
                }
                if bias_pending_until.is_none()
                    && let Some(st) = sawyer_session.status()
                {
                    if st.stopped {
                        bail!("the emulated robot's e-stop is asserted at start");
                    }
                    if st.enabled {
                        startup = Startup::WaitJoints;
                    } else {
                        if !s.enable_on_start {
                            bail!(
                                "the robot is disabled and robot.sawyer.enable_on_start is false"
                            );
                        }
                        send_to_sawyer(
                            &mut sawyer_session,
                            &mut to_sawyer,
                            &clock,
                            Body::Enable(sawyer::EnableRequest {}),
                        );
                        startup = Startup::Enabling;
                    }
                }
            }
            Startup::Enabling if sawyer_session.status().is_some_and(|s| s.enabled) => {
                startup = Startup::WaitJoints;
            }
            Startup::WaitJoints if robot_slot.seq > 0 => {
                startup = Startup::Running;
                // `Periodic::new`: the first deadline one period from now.
                next_deadline = Some(now + period_ns);
            }
            _ => {}
        }
        if startup == Startup::WaitNetft && now > t0 + 2_000 * MS {
            bail!("no F/T sample within 2 s");
        }
        if matches!(
            startup,
            Startup::WaitRobot | Startup::Enabling | Startup::WaitJoints
        ) && now > t0 + 6_000 * MS
        {
            bail!("the emulated Sawyer did not come up within 6 s (state {startup:?})");
        }
        // Requests the RDT session queued (start, restarts, stops).
        while let Some((_, (bytes, len))) = rdt_session.poll_transmit() {
            let b = bytes.get(..len).unwrap_or_default();
            tap(&netft_tap, &clock, TapDirection::Tx, NETFT_ADDR, b);
            to_netft.send(now, b);
        }

        // 4. The RT cycle.
        if let Some(deadline) = next_deadline
            && now >= deadline
        {
            let (wake, next): (Wake, u64) = wake_at(deadline, now, period_ns);
            next_deadline = Some(next);
            let step = lp.step_at(
                &CycleInputs {
                    now_ns: now,
                    wake,
                    netft: netft_slot,
                    robot: robot_slot,
                    operator_stop,
                },
                || clock.now_ns(),
            );
            if let Some(velocity) = step.command {
                send_to_sawyer(
                    &mut sawyer_session,
                    &mut to_sawyer,
                    &clock,
                    Body::JointCommand(JointCommand::for_arm(Mode::Velocity, velocity)),
                );
                commands_sent += 1;
            }
            if step.outcome.triggered.is_some() && stop_mono_ns.is_none() {
                stop_mono_ns = Some(now);
            }
            recorder.record(&step.record)?;
            recorder.drain_taps()?;
            recorder.timing(false, 0)?;
            if step.outcome.stopped {
                startup = Startup::Done;
                next_deadline = None;
                loop_end_ns = Some(now);
                if stall_at_ns.is_none() {
                    // Nothing to watch after a planned stop.
                    stall_at_rest_ms = None;
                }
                // The bridge stops the stream as `NetFtDriver::close` does.
                rdt_session.close();
                while let Some((_, (bytes, len))) = rdt_session.poll_transmit() {
                    let b = bytes.get(..len).unwrap_or_default();
                    tap(&netft_tap, &clock, TapDirection::Tx, NETFT_ADDR, b);
                    to_netft.send(now, b);
                }
            }
        }
    }
    recorder.drain_taps()?;
    let rec = recorder.finish(0)?;
    let (trace, _) = {
        let g = world.lock();
        (g.world.trace().to_vec(), ())
    };
    let timing = lp.stats().summary();
    let links = vec![
        ("netft→bridge".to_owned(), to_bridge_netft.stats()),
        ("bridge→netft".to_owned(), to_netft.stats()),
        ("sawyer→bridge".to_owned(), to_bridge_sawyer.stats()),
        ("bridge→sawyer".to_owned(), to_sawyer.stats()),
    ];
    Ok(TransportRunResult {
        run: RunReport {
            cycles: lp.cycles(),
            timing,
            stop_reason: lp.stop_reason(),
            stop_mono_ns,
            rt_refusals: run_info.realtime_refusals.clone(),
            capture_path: PathBuf::from(capture_path),
            captured_cycles: rec.cycles,
            safety_events: rec.safety_events,
            ring_drops: rec.ring_drops,
            commands_sent,
            taps: rec.taps,
            capture: rec.capture,
            serial_link: None,
            netft_can: None,
        },
        trace,
        held_window_ns: gripped_ns.map(|g| (g, let_go_ns.unwrap_or(u64::MAX))),
        let_go_time,
        stop_world_time,
        stall_at_ns,
        stall_at_rest_ms,
        links,
        elapsed_s: begin.elapsed().as_secs_f64(),
    })
}
