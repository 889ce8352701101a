//! `bridge demo transport`: paper B's cooperative transport (§8.3, experiments 1 and 2) closed
//! loop over the real wires on localhost, in one process tree: the emulated world
//! (`hil_tests::plug::TransportWorld`: Sawyer, spring-coupled guiding hand, F/T signal chain),
//! the Sawyer and Net F/T emulators on ephemeral ports, and `bridge run` itself. It shows
//! progress and live figures, writes the capture, prints a summary table, and passes only if the
//! run met the scenario's outcomes (computed from the capture and the world's ground truth).
//!
//! [`start_transport_emulators`] is shared with `bridge emulate all`.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context as _, Result, bail};
use controllers::transport::TransportParams;
use drivers::netft::{NetFtEmulator, NetFtEmulatorConfig};
use drivers::sawyer::{SawyerEmulator, SawyerEmulatorConfig};
use hil_tests::plug::{
    SharedTransportWorld, TransportWorldConfig, TruthSample, netft_passthrough_model,
};
use prost::Message as _;
use serde::Serialize;

use crate::capture::pb;
use crate::config::{Config, LoadedConfig, RobotConfig};
use crate::experiment::runtime::{RunOptions, RunReport};
use crate::experiment::scenario::{Outcome, PlotHook, outcome_rows};
use crate::safety::{Input, StopReason};

/// The configuration of experiment 1 (`configs/transport-sawyer-emulated.toml`).
pub const EXPERIMENT1_CONFIG: &str =
    include_str!("../../../../configs/transport-sawyer-emulated.toml");
/// The configuration of experiment 2 (`configs/transport-sawyer-emulated-exp2.toml`).
pub const EXPERIMENT2_CONFIG: &str =
    include_str!("../../../../configs/transport-sawyer-emulated-exp2.toml");

/// A fault to inject during the demo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DemoFault {
    /// The Net F/T emulator goes silent this long (s) after the hand gripped.
    NetftStall(f64),
}

/// Options of `bridge demo transport`.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// Paper B experiment 1 or 2 (chooses the embedded configuration).
    pub experiment: u8,
    /// A configuration file instead of the embedded one (addresses are replaced by the demo's).
    pub config: Option<PathBuf>,
    /// Duration of the operator's path (s); default 120 (paper B Fig. 13's walk).
    pub seconds: Option<f64>,
    /// Directory for the capture and the figures.
    pub out: PathBuf,
    /// Print progress and live figures every few seconds.
    pub progress: bool,
    /// Install the Ctrl-C handler of `bridge run`.
    pub handle_signals: bool,
    /// Fault injection (none: the nominal scenario).
    pub fault: Option<DemoFault>,
    /// Seed of the operator's tremor and the sensor noise.
    pub seed: u64,
    /// The plotter (`bridge demo` passes `bridge plot`'s); none: no figures.
    pub plot: Option<PlotHook>,
    /// Input-age budgets instead of the configuration's (ms; F/T and robot state alike): for a
    /// shared machine whose host stalls threads beyond the shipped 50/60 ms (see the tests).
    pub stale_budget_ms: Option<f64>,
    /// Read the Net F/T over CAN on this SocketCAN interface (e.g. `vcan0`) instead of UDP:
    /// the emulator answers there from the world ([`use_netft_can`]).
    pub netft_can: Option<String>,
    /// How far past its band an angle may go (deg) instead of the paper's reported deviation
    /// (0.2° / 0.5°, [`boundary_layer_deg`]): for a loop that does not run on an RT PC's timing
    /// (the CAN scenario in the software-emulated VM; see its test).
    pub boundary_layer_deg: Option<f64>,
    /// Run in virtual time (the lock-step harness, [`crate::experiment::transport::lockstep`]) with these wires
    /// and host stalls instead of the real emulators and `bridge run` on the wall clock.
    pub virtual_time: Option<crate::experiment::transport::lockstep::VirtualTransportOptions>,
}

impl Default for DemoOptions {
    fn default() -> Self {
        Self {
            experiment: 1,
            config: None,
            seconds: None,
            out: PathBuf::from("target/demo"),
            progress: true,
            handle_signals: true,
            fault: None,
            seed: 7,
            plot: None,
            stale_budget_ms: None,
            netft_can: None,
            boundary_layer_deg: None,
            virtual_time: None,
        }
    }
}

/// The emulators of a transport configuration, running on the world.
#[derive(Debug)]
pub struct TransportEmulators {
    /// The shared scene (ground truth).
    pub world: SharedTransportWorld,
    /// The Sawyer emulator (physics: the world), on the configuration's transport.
    pub sawyer: SawyerSide,
    /// The Net F/T emulator on UDP/TCP/HTTP (force source: the world): with `transport =
    /// "udp"`, or with `"can"` when the calibration is to be read from `address`. `None` after
    /// a stall was injected.
    pub netft: Option<NetFtEmulator>,
    /// The Net F/T's CAN side (`transport = "can"`); `None` after a stall was injected.
    pub netft_can: Option<drivers::netft_can::RunningNetftCanEmulator>,
}

/// The emulated Sawyer: UDP (`transport = "udp"`), or a ROS 1 node on the configuration's
/// master (`"ros1"`); the same robot core ([`drivers::sawyer::core::SawyerCore`]) either way.
#[derive(Debug)]
pub enum SawyerSide {
    /// The UDP emulator.
    Udp(SawyerEmulator),
    /// The ROS 1 emulator.
    Ros1(drivers::sawyer::SawyerRos1Emulator),
}

impl SawyerSide {
    /// The UDP emulator's address (`None` over ROS 1).
    pub fn udp_addr(&self) -> Option<SocketAddr> {
        match self {
            Self::Udp(e) => Some(e.addr()),
            Self::Ros1(_) => None,
        }
    }

    /// Where the robot is reached, for the logs.
    pub fn describe(&self) -> String {
        match self {
            Self::Udp(e) => format!("udp {}", e.addr()),
            Self::Ros1(e) => format!("ROS 1 node {}", e.api_uri()),
        }
    }

    /// The emulator's counters.
    pub fn stats(&self) -> drivers::sawyer::SawyerEmulatorStats {
        match self {
            Self::Udp(e) => e.stats(),
            Self::Ros1(e) => e.stats(),
        }
    }

    /// Stops it (a ROS 1 node unregisters from its master).
    pub async fn shutdown(&mut self) {
        match self {
            Self::Udp(e) => e.shutdown(),
            Self::Ros1(e) => e.shutdown().await,
        }
    }
}

impl TransportEmulators {
    /// The F/T sensor goes silent on every transport it serves (a stall); false when it
    /// already was.
    pub fn silence_netft(&mut self) -> bool {
        let mut silenced = false;
        if let Some(mut n) = self.netft.take() {
            n.shutdown();
            silenced = true;
        }
        if let Some(c) = self.netft_can.take() {
            c.shutdown();
            silenced = true;
        }
        silenced
    }
}

/// The world's wrench as the device's 32-bit counts (its calibration), for the CAN emulator.
struct WorldCounts {
    world: SharedTransportWorld,
    calibration: protocol::netft::Calibration,
}

impl drivers::netft_can::CanWrenchSource for WorldCounts {
    fn counts(&mut self) -> [i32; 6] {
        use drivers::netft::ForceSource as _;
        let w = protocol::netft::Wrench::from_array(self.world.wrench(0.0));
        self.calibration.to_counts(&w)
    }
}

/// The calibration the emulators use when the configuration gives none: the UDP emulator's
/// defaults (N and N·m at 10⁶ counts per unit, 16-bit scale factors 4000: 1/250 N and
/// 1/250 N·m per short-data count, ±131 N full scale).
pub fn emulator_calibration() -> (protocol::netft::Calibration, [u16; 6]) {
    let e = NetFtEmulatorConfig::default();
    let cal = protocol::netft::Calibration::new(
        f64::from(e.sensor.counts_per_force),
        f64::from(e.sensor.counts_per_torque),
        e.force_unit,
        e.torque_unit,
    )
    .expect("the emulator's default calibration is positive");
    (cal, e.scale_factors)
}

/// Switches `cfg`'s Net F/T to CAN on `interface` (base id 0x020, 500 Hz polling, the
/// emulator's calibration in the file): `bridge demo transport --netft-can IFACE`.
pub fn use_netft_can(cfg: &mut Config, interface: &str) -> Result<()> {
    let Some(n) = &mut cfg.sensors.netft else {
        bail!("the configuration has no [sensors.netft]");
    };
    let (cal, scale_factors) = emulator_calibration();
    n.transport = crate::config::NetFtTransport::Can;
    n.address = None;
    n.can = Some(crate::config::NetFtCanConfig {
        interface: interface.to_owned(),
        base_id: 0x020,
        poll_hz: 500,
        reply_timeout_ms: 5.0,
        counts_per_force: Some(cal.counts_per_force as u32),
        counts_per_torque: Some(cal.counts_per_torque as u32),
        scale_factors: Some(scale_factors),
        force_unit: cal.force_unit,
        torque_unit: cal.torque_unit,
    });
    crate::config::validate(cfg).map_err(|(field, why)| anyhow::anyhow!("{field}: {why}"))
}

/// The world a transport configuration runs against
/// ([`TransportWorldConfig::for_controller`]), with the operator's whole script (moves and
/// pauses) lasting `path_seconds` (default 120 s, at least 10 s).
pub fn transport_world_config(
    params: &TransportParams,
    path_seconds: Option<f64>,
    seed: u64,
) -> Result<TransportWorldConfig> {
    if let Some(s) = path_seconds
        && !(s.is_finite() && s >= 10.0)
    {
        bail!("the operator's path needs at least 10 s, got {s}");
    }
    let mut w = TransportWorldConfig::for_controller(params)
        .context("no start configuration inside the allowed orientation region near q0")?;
    if let Some(s) = path_seconds {
        // The whole script scales, pauses included, so the hand's speed scales as 1/s.
        let k = s / w.operator.duration;
        for p in &mut w.operator.waypoints {
            p.pause *= k;
        }
        w.operator.duration = s;
    }
    w.seed = seed;
    Ok(w)
}

/// Starts the Sawyer and Net F/T emulators of `cfg` on the world `world_cfg`: on the
/// configuration's addresses, or on ephemeral loopback ports when `ephemeral`. The world's
/// `hil_tests::plug::SensorModel` applies the noise and the 73 Hz low-pass; the Net F/T
/// emulator passes the wrench through. Call inside a tokio runtime.
pub async fn start_transport_emulators(
    cfg: &Config,
    world_cfg: TransportWorldConfig,
    ephemeral: bool,
) -> Result<TransportEmulators> {
    let setup = cfg.transport_setup().map_err(anyhow::Error::msg)?;
    let (s, n) = (setup.sawyer, setup.netft);
    let world = SharedTransportWorld::new(world_cfg);
    let sawyer = match s.transport {
        crate::config::SawyerTransport::Ros1 => {
            // The node's servers always bind ephemeral ports; the master is the configuration's.
            let master = s
                .master_uri
                .clone()
                .context("the ROS 1 emulator needs robot.sawyer.master_uri")?;
            let ros_ip = s.ros_ip.clone().unwrap_or_else(|| "127.0.0.1".to_owned());
            let mut rcfg = drivers::sawyer::SawyerRos1EmulatorConfig::new(&master, &ros_ip);
            rcfg.robot.command_timeout_s = s.command_timeout_s;
            let emu =
                drivers::sawyer::SawyerRos1Emulator::start_with(rcfg, Box::new(world.clone()))
                    .await
                    .with_context(|| {
                        format!("starting the ROS 1 Sawyer emulator on the master {master}")
                    })?;
            SawyerSide::Ros1(emu)
        }
        crate::config::SawyerTransport::Udp => {
            let bind = if ephemeral {
                SocketAddr::from(([127, 0, 0, 1], 0))
            } else {
                s.address
                    .context("the UDP emulator needs robot.sawyer.address")?
            };
            let emu = SawyerEmulator::start_with(
                SawyerEmulatorConfig {
                    bind,
                    command_timeout_s: s.command_timeout_s,
                    ..SawyerEmulatorConfig::default()
                },
                Box::new(world.clone()),
            )
            .await
            .with_context(|| format!("starting the Sawyer emulator on {bind}"))?;
            SawyerSide::Udp(emu)
        }
    };
    let can_calibration = n.can.as_ref().and_then(|c| c.calibration());
    let netft_can = match (&n.transport, &n.can) {
        (crate::config::NetFtTransport::Can, Some(c)) => {
            let (calibration, scale_factors) = can_calibration.unwrap_or_else(emulator_calibration);
            let emulator = drivers::netft_can::NetftCanEmulator::open(&c.interface, c.base_id)
                .with_context(|| {
                    format!(
                        "opening {} for the Net F/T CAN emulator (vcan: `ip link add dev {} type vcan; ip link set {} up`)",
                        c.interface, c.interface, c.interface
                    )
                })?
                .with_scale_factors(scale_factors);
            Some(
                emulator.start(Arc::new(tokio::sync::Mutex::new(WorldCounts {
                    world: world.clone(),
                    calibration,
                }))),
            )
        }
        _ => None,
    };
    // The UDP side: the RDT transport, or the TCP READCALINFO a CAN set-up reads its
    // calibration from.
    let udp_address = match n.transport {
        crate::config::NetFtTransport::Udp => n.address,
        crate::config::NetFtTransport::Can if can_calibration.is_none() => n.address,
        crate::config::NetFtTransport::Can => None,
    };
    let Some(udp_address) = udp_address else {
        return Ok(TransportEmulators {
            world,
            sawyer,
            netft: None,
            netft_can,
        });
    };
    let port = |p: u16| if ephemeral { 0 } else { p };
    let netft = NetFtEmulator::start(
        NetFtEmulatorConfig {
            bind_ip: if ephemeral {
                std::net::Ipv4Addr::LOCALHOST.into()
            } else {
                udp_address
            },
            rdt_port: port(n.rdt_port),
            tcp_port: port(n.tcp_port),
            http_port: port(n.http_port),
            rdt_rate_hz: n.rate_hz.unwrap_or(1000),
            sensor: netft_passthrough_model(),
            ..NetFtEmulatorConfig::default()
        },
        Box::new(world.clone()),
    )
    .await
    .context("starting the Net F/T emulator")?;
    Ok(TransportEmulators {
        world,
        sawyer,
        netft: Some(netft),
        netft_can,
    })
}

/// The figures of one transport run.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct TransportFigures {
    /// Controller cycles in the capture.
    pub cycles: u64,
    /// Largest |roll − α_ref| over every controller cycle (deg).
    pub max_roll_dev_deg: f64,
    /// Largest |pitch − β_ref| (deg).
    pub max_pitch_dev_deg: f64,
    /// Largest |yaw − γ_ref| when yaw is constrained (deg).
    pub max_yaw_dev_deg: Option<f64>,
    /// Fraction of the held time with a Level 1 constraint active.
    pub level1_active: f64,
    /// Fraction of the held time with a Level 2 constraint active.
    pub level2_active: f64,
    /// How long the hand held the tool (s).
    pub held_s: f64,
    /// Delay that best aligns the tool's path with the hand's (s).
    pub lag_s: f64,
    /// Mean distance between the grip point and the hand while held (m).
    pub mean_offset_m: f64,
    /// Largest distance between the grip point and the hand while held (m).
    pub max_offset_m: f64,
    /// Distance between them when the hand let go (m).
    pub final_offset_m: f64,
    /// Path length of the tool while held, on 0.5 s samples (m).
    pub tool_distance_m: f64,
    /// Path length of the hand while held, on 0.5 s samples (m).
    pub hand_distance_m: f64,
    /// Extent of the tool's path in X, Y, Z (m).
    pub span_m: [f64; 3],
    /// Time after the hand let go from which the tool stays at rest (s), if it came to rest.
    pub rest_after_let_go_s: Option<f64>,
    /// Largest tool speed (0.2 s windows) from 1 s after the let-go on (m/s).
    pub speed_after_rest_m_s: f64,
    /// For a stall: time from the F/T going silent to the safe stop (ms).
    pub stall_detected_ms: Option<f64>,
    /// For a stall: time from the F/T going silent to the robot at rest (ms).
    pub stall_at_rest_ms: Option<f64>,
}

/// What `bridge demo transport` did.
#[derive(Debug, Clone, Serialize)]
pub struct DemoReport {
    /// Paper B experiment.
    pub experiment: u8,
    /// The figures.
    pub figures: TransportFigures,
    /// Every outcome.
    pub outcomes: Vec<Outcome>,
    /// Why the run ended.
    pub stop_reason: String,
    /// RT timing, as `bridge run` prints it.
    pub run_summary: String,
    /// RT timing figures of the run (missed periods: the loop was held off for whole periods).
    pub timing: crate::rt::LoopSummary,
    /// The capture.
    pub capture: PathBuf,
    /// Figures drawn from the capture.
    pub plots: Vec<PathBuf>,
    /// The Net F/T CAN session's counters (`--netft-can`).
    pub netft_can: Option<drivers::netft_can::session::CanSessionStats>,
}

/// The shipped input budget (ms; `safety.netft_max_age_ms`): inputs older than this in a run
/// mean the host paused the I/O threads.
pub const SHIPPED_INPUT_BUDGET_MS: f64 = 50.0;

/// Why a nominal run (no injected fault: the emulators never go quiet) was not nominal on this
/// host, if that is why it failed: it was stopped on a stale input, or it missed an outcome
/// after its RT loop missed periods or an input it used aged beyond
/// [`SHIPPED_INPUT_BUDGET_MS`] (the controller then acted on samples that old). `None` for a
/// passed run and for a run that missed an outcome on time.
pub fn host_pause(report: &DemoReport) -> Option<String> {
    let t = &report.timing;
    let late = format!(
        "the RT loop woke up to {:.1} ms late and missed {} periods, inputs up to {:.1} ms old",
        t.lateness.max_us / 1e3,
        t.missed_periods,
        t.input_age.max_us / 1e3
    );
    if report.stop_reason.contains("stale_input") {
        Some(format!(
            "stopped on a stale input ({}); {late}",
            report.stop_reason
        ))
    } else if report.passed() {
        None
    } else if t.missed_periods > 0 || t.input_age.max_us > SHIPPED_INPUT_BUDGET_MS * 1e3 {
        Some(format!("outcomes missed while {late}"))
    } else {
        None
    }
}

impl DemoReport {
    /// Every outcome met.
    pub fn passed(&self) -> bool {
        !self.outcomes.is_empty() && self.outcomes.iter().all(|o| o.pass)
    }

    /// [`host_pause`] of this run.
    pub fn host_pause(&self) -> Option<String> {
        host_pause(self)
    }

    /// The summary table.
    pub fn table(&self) -> String {
        let mut s = format!(
            "paper B transport, experiment {} — {}\n",
            self.experiment,
            if self.passed() { "PASS" } else { "FAIL" }
        );
        s.push_str(&outcome_rows(&self.outcomes, [24, 22, 10]));
        let f = &self.figures;
        s.push_str(&format!(
            "  tool path {:.2} m (hand {:.2} m), span X {:.2} Y {:.2} Z {:.2} m, held {:.1} s, {} cycles\n  stop: {}\n  capture: {}\n",
            f.tool_distance_m,
            f.hand_distance_m,
            f.span_m[0],
            f.span_m[1],
            f.span_m[2],
            f.held_s,
            f.cycles,
            self.stop_reason,
            self.capture.display()
        ));
        for p in &self.plots {
            s.push_str(&format!("  figure: {}\n", p.display()));
        }
        s
    }
}

/// One controller cycle as the evaluation needs it.
#[derive(Debug, Clone, Copy, Default)]
struct CycleView {
    mono_ns: u64,
    rpy: [f64; 3],
    active1: bool,
    active2: bool,
}

/// Reads the controller cycles (`/transport/signals`) of a capture.
fn read_cycles(path: &Path) -> Result<Vec<CycleView>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes).context("not an MCAP file")? {
        let m = m.context("reading the capture")?;
        if m.channel.topic == "/transport/signals" {
            let s = pb::Signals::decode(&m.data[..]).context("decoding Signals")?;
            // proto3 drops zero map values: a missing key is 0.
            let v = |k: &str| s.values.get(k).copied().unwrap_or(0.0);
            out.push(CycleView {
                mono_ns: s.monotonic_ns,
                rpy: [v("rpy[0]"), v("rpy[1]"), v("rpy[2]")],
                active1: (0..3).any(|i| v(&format!("active1[{i}]")) != 0.0),
                active2: (0..2).any(|i| v(&format!("active2[{i}]")) != 0.0),
            });
        }
    }
    Ok(out)
}

/// Writes the world's ground truth (one row per trace sample) as CSV.
fn write_truth_csv(path: &Path, trace: &[TruthSample]) -> Result<()> {
    use std::fmt::Write as _;
    let mut s = String::from(
        "time_s,since_grip_s,grip_x,grip_y,grip_z,hand_x,hand_y,hand_z,roll,pitch,yaw,dq_norm,force_n,holding\n",
    );
    for t in trace {
        let _ = writeln!(
            s,
            "{:.4},{:.4},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.4},{}",
            t.time,
            t.since_grip,
            t.grip[0],
            t.grip[1],
            t.grip[2],
            t.hand[0],
            t.hand[1],
            t.hand[2],
            t.rpy[0],
            t.rpy[1],
            t.rpy[2],
            t.dq_norm,
            t.force,
            u8::from(t.holding)
        );
    }
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Mean distance between the tool at `t` and the hand at `t − lag`, for lags on the trace's grid.
fn best_lag(held: &[TruthSample], period: f64) -> f64 {
    let max_shift = (3.0 / period) as usize;
    let mut best = (f64::INFINITY, 0usize);
    for k in 0..max_shift.min(held.len() / 2) {
        let n = held.len() - k;
        let e: f64 = (0..n)
            .map(|i| dist(&held[i + k].grip, &held[i].hand))
            .sum::<f64>()
            / n as f64;
        if e < best.0 {
            best = (e, k);
        }
    }
    best.1 as f64 * period
}

/// How far past its ±1° band (the constraint's `max_deviation`) an angle may go (deg), per
/// experiment: the one-side SMC (eq. 19) acts only once φ = σ + K₁σ̇ > 0, and with T_s = 20 ms
/// and the 30 Hz servo lag the angle overshoots the boundary by a boundary layer. Paper B
/// reports this overshoot as the "maximum deviation": ≈ 0.2° in experiment 1 (whose roll/pitch
/// constraints are active ≈ 10 % of the time, which they can only be at the boundary) and
/// ≈ 0.5° in experiment 2. See docs/experiments.md.
pub fn boundary_layer_deg(experiment: u8) -> f64 {
    if experiment == 2 { 0.5 } else { 0.2 }
}
/// The tool must be at rest within this long after the hand lets go (s).
const REST_WITHIN_S: f64 = 1.0;
/// "At rest": tool speed over 0.2 s windows below this (m/s). Level 3's conventional SMC term
/// (u₃⁺ = 1, eq. 42) chatters by about u₃⁺·T_s per cycle; averaged over 0.2 s it cancels.
const REST_SPEED_M_S: f64 = 0.005;
/// The tool follows the hand: the largest grip-to-hand distance while held (m). With the
/// world's 300 N/m spring this is 15 N, beyond the hand's 20 N patience only if the robot stops.
const FOLLOW_MAX_OFFSET_M: f64 = 0.05;

fn evaluate(
    params: &TransportParams,
    cycles: &[CycleView],
    trace: &[TruthSample],
    trace_period: f64,
    held_window_ns: Option<(u64, u64)>,
    let_go_time: Option<f64>,
) -> TransportFigures {
    let mut f = TransportFigures {
        cycles: cycles.len() as u64,
        ..TransportFigures::default()
    };
    for c in cycles {
        f.max_roll_dev_deg = f
            .max_roll_dev_deg
            .max(wrap(c.rpy[0] - params.roll.reference).abs().to_degrees());
        f.max_pitch_dev_deg = f
            .max_pitch_dev_deg
            .max(wrap(c.rpy[1] - params.pitch.reference).abs().to_degrees());
        if params.yaw.enabled {
            let d = wrap(c.rpy[2] - params.yaw.reference).abs().to_degrees();
            f.max_yaw_dev_deg = Some(f.max_yaw_dev_deg.unwrap_or(0.0).max(d));
        }
    }
    if let Some((from, to)) = held_window_ns {
        let held: Vec<_> = cycles
            .iter()
            .filter(|c| c.mono_ns >= from && c.mono_ns <= to)
            .collect();
        if !held.is_empty() {
            let n = held.len() as f64;
            f.level1_active = held.iter().filter(|c| c.active1).count() as f64 / n;
            f.level2_active = held.iter().filter(|c| c.active2).count() as f64 / n;
        }
    }
    let held: Vec<TruthSample> = trace.iter().filter(|s| s.holding).copied().collect();
    if let (Some(first), Some(last)) = (held.first(), held.last()) {
        f.held_s = last.time - first.time;
        f.final_offset_m = dist(&last.grip, &last.hand);
        let offsets: Vec<f64> = held.iter().map(|s| dist(&s.grip, &s.hand)).collect();
        f.mean_offset_m = offsets.iter().sum::<f64>() / offsets.len() as f64;
        f.max_offset_m = offsets.iter().copied().fold(0.0, f64::max);
        // Path lengths on 0.5 s samples: the hand's tremor (and the tool's chatter) would
        // otherwise add length that is not distance covered.
        let step = ((0.5 / trace_period).round() as usize).max(1);
        let coarse: Vec<&TruthSample> = held.iter().step_by(step).collect();
        f.tool_distance_m = coarse
            .windows(2)
            .map(|p| dist(&p[1].grip, &p[0].grip))
            .sum();
        f.hand_distance_m = coarse
            .windows(2)
            .map(|p| dist(&p[1].hand, &p[0].hand))
            .sum();
        for axis in 0..3 {
            let (lo, hi) = held
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |a, s| {
                    (a.0.min(s.grip[axis]), a.1.max(s.grip[axis]))
                });
            f.span_m[axis] = hi - lo;
        }
        f.lag_s = best_lag(&held, trace_period);
    }
    if let Some(t0) = let_go_time {
        let after: Vec<&TruthSample> = trace.iter().filter(|s| s.time >= t0).collect();
        // Speeds over 0.2 s windows of world time, each stamped with its window's end.
        let mut speeds: Vec<(f64, f64)> = Vec::new();
        let mut a = 0;
        for b in after.iter() {
            while a + 1 < after.len() && b.time - after[a + 1].time >= 0.2 {
                a += 1;
            }
            let span = b.time - after[a].time;
            if span >= 0.2 {
                speeds.push((b.time - t0, dist(&after[a].grip, &b.grip) / span));
            }
        }
        f.rest_after_let_go_s = speeds
            .iter()
            .rposition(|(_, v)| *v >= REST_SPEED_M_S)
            .map_or(speeds.first().map(|s| s.0), |i| {
                speeds.get(i + 1).map(|s| s.0)
            });
        f.speed_after_rest_m_s = speeds
            .iter()
            .filter(|(t, _)| *t >= REST_WITHIN_S)
            .map(|s| s.1)
            .fold(0.0, f64::max);
    }
    f
}

fn outcomes(
    params: &TransportParams,
    f: &TransportFigures,
    experiment: u8,
    run: &RunReport,
    stalled: bool,
    layer: f64,
) -> Vec<Outcome> {
    let mut o = Vec::new();
    let paper_dev = if experiment == 2 {
        "≈ 0.5°"
    } else {
        "≈ 0.2°"
    };
    let mut push = |name: &str, bound: String, paper: &str, measured: String, pass: bool| {
        o.push(Outcome {
            name: name.to_owned(),
            bound,
            paper: paper.to_owned(),
            measured,
            pass,
        });
    };
    let angles = [
        ("roll", &params.roll, f.max_roll_dev_deg),
        ("pitch", &params.pitch, f.max_pitch_dev_deg),
        ("yaw", &params.yaw, f.max_yaw_dev_deg.unwrap_or(0.0)),
    ];
    for (name, c, dev) in angles {
        if !c.enabled {
            continue;
        }
        let band = c.max_deviation.to_degrees();
        push(
            &format!("{name} in its ±{band:.0}° band"),
            format!("≤ {band:.1}° + {layer:.1}°"),
            paper_dev,
            format!("{dev:.3}° ({:+.3}°)", dev - band),
            dev <= band + layer,
        );
    }
    if stalled {
        let detected = f.stall_detected_ms.unwrap_or(f64::INFINITY);
        let budget_ms = match run.stop_reason {
            Some(StopReason::StaleInput {
                input: Input::ForceTorque,
                budget_ns,
                ..
            }) => budget_ns as f64 / 1e6,
            _ => f64::NAN,
        };
        // Budget + one loop period + scheduling slack on a loaded machine (as run_transport).
        let limit = budget_ms + 50.0;
        push(
            "F/T stall → safe stop",
            format!("≤ {limit:.0} ms (budget {budget_ms:.0})"),
            "—",
            format!("{detected:.1} ms"),
            detected <= limit,
        );
        let rest = f.stall_at_rest_ms.unwrap_or(f64::INFINITY);
        push(
            "robot at rest after stall",
            "≤ 1000 ms".into(),
            "—",
            format!("{rest:.0} ms"),
            rest <= 1000.0,
        );
        return o;
    }
    push(
        "tool follows the hand",
        format!("offset ≤ {:.0} mm", FOLLOW_MAX_OFFSET_M * 1e3),
        "guided",
        format!("max {:.1} mm, lag {:.2} s", f.max_offset_m * 1e3, f.lag_s),
        f.max_offset_m <= FOLLOW_MAX_OFFSET_M && f.held_s > 0.0,
    );
    push(
        "distance covered",
        "≥ 90 % of the hand's".into(),
        "≈ 1 m X, Y",
        format!("{:.2} m of {:.2} m", f.tool_distance_m, f.hand_distance_m),
        f.tool_distance_m >= 0.9 * f.hand_distance_m && f.hand_distance_m > 0.5,
    );
    let rest = f.rest_after_let_go_s.unwrap_or(f64::INFINITY);
    push(
        "at rest after let-go",
        format!("≤ {REST_WITHIN_S:.1} s"),
        "v → 0",
        format!("{rest:.2} s"),
        rest <= REST_WITHIN_S,
    );
    push(
        "level 1 active",
        "reported".into(),
        "≈ 10 %",
        format!("{:.1} %", 100.0 * f.level1_active),
        true,
    );
    push(
        "level 2 active",
        "reported".into(),
        if experiment == 2 { "—" } else { "≈ 65 %" },
        format!("{:.1} %", 100.0 * f.level2_active),
        true,
    );
    let planned = matches!(
        run.stop_reason,
        Some(StopReason::OperatorStop | StopReason::EndOfRun)
    );
    push(
        "run ends without a fault",
        "planned stop".into(),
        "—",
        run.stop_reason
            .map_or_else(|| "none".to_owned(), |r| r.code().to_owned()),
        planned,
    );
    o
}

fn load_config(opts: &DemoOptions) -> Result<LoadedConfig> {
    match &opts.config {
        Some(p) => Ok(crate::config::load(p)?),
        None => {
            let (name, text) = match opts.experiment {
                1 => ("configs/transport-sawyer-emulated.toml", EXPERIMENT1_CONFIG),
                2 => (
                    "configs/transport-sawyer-emulated-exp2.toml",
                    EXPERIMENT2_CONFIG,
                ),
                e => bail!("paper B has experiments 1 and 2, not {e}"),
            };
            Ok(LoadedConfig {
                path: name.to_owned(),
                text: text.to_owned(),
                config: crate::config::parse(name, text)?,
            })
        }
    }
}

/// Runs the transport demo; see the module docs. Errors only when it could not run; a run
/// that missed an outcome returns a report with [`DemoReport::passed`] false.
pub fn transport(opts: &DemoOptions) -> Result<DemoReport> {
    let mut loaded = load_config(opts)?;
    if let Some(iface) = &opts.netft_can {
        use_netft_can(&mut loaded.config, iface)?;
    }
    let params = *loaded
        .config
        .transport_setup()
        .map_err(anyhow::Error::msg)?
        .params;
    let world_cfg = transport_world_config(&params, opts.seconds, opts.seed)?;
    let trace_period = world_cfg.trace_period;
    let path_s = world_cfg.operator.duration;
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let capture = opts
        .out
        .join(format!("transport-exp{}.mcap", opts.experiment));

    let result = match &opts.virtual_time {
        Some(v) => {
            if opts.netft_can.is_some() {
                bail!(
                    "--clock virtual runs the Net F/T over RDT; --netft-can needs the wall clock"
                );
            }
            if let Some(b) = opts.stale_budget_ms {
                let period_ms = loaded.config.realtime.period_ms;
                loaded.config.safety.netft_max_age_ms = b;
                loaded.config.safety.robot_state_max_age_cycles = b / period_ms;
            }
            let mut v = v.clone();
            if let Some(DemoFault::NetftStall(after)) = opts.fault {
                v.fault =
                    Some(crate::experiment::transport::lockstep::VirtualFault::NetftStall(after));
            }
            v.max_seconds = 2.0 * path_s + 30.0;
            let command_line = format!(
                "bridge demo transport --experiment {} --clock virtual --seed {}",
                opts.experiment, v.seed
            );
            if opts.progress {
                eprintln!(
                    "demo: experiment {}, operator path {path_s:.0} s, virtual time (seed {})",
                    opts.experiment, v.seed
                );
            }
            crate::experiment::transport::lockstep::run(
                &loaded,
                world_cfg,
                &capture,
                &command_line,
                &v,
            )?
        }
        None => transport_wall_clock(opts, loaded, world_cfg, &capture, path_s)?,
    };
    transport_report(opts, &params, trace_period, result)
}

/// The transport demo on the wall clock: the emulators on tokio, `bridge run` in its own
/// thread, over loopback sockets.
fn transport_wall_clock(
    opts: &DemoOptions,
    mut loaded: LoadedConfig,
    world_cfg: TransportWorldConfig,
    capture: &Path,
    path_s: f64,
) -> Result<crate::experiment::transport::lockstep::TransportRunResult> {
    let started = Instant::now();
    let io = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("demo-emulators")
        .enable_all()
        .build()
        .context("starting the emulators' runtime")?;
    let mut emu = io.block_on(start_transport_emulators(&loaded.config, world_cfg, true))?;
    if let (RobotConfig::Sawyer(s), Some(addr)) = (&mut loaded.config.robot, emu.sawyer.udp_addr())
    {
        s.address = Some(addr);
    }
    if let Some(b) = opts.stale_budget_ms {
        let period_ms = loaded.config.realtime.period_ms;
        loaded.config.safety.netft_max_age_ms = b;
        loaded.config.safety.robot_state_max_age_cycles = b / period_ms;
    }
    if let (Some(n), Some(e)) = (&mut loaded.config.sensors.netft, &emu.netft) {
        n.address = Some(e.rdt_addr().ip());
        n.rdt_port = e.rdt_addr().port();
        n.tcp_port = e.tcp_addr().port();
        n.http_port = e.http_addr().port();
    }
    if opts.progress {
        eprintln!(
            "demo: experiment {}, operator path {path_s:.0} s; Sawyer emulator {}, Net F/T emulator {}",
            opts.experiment,
            emu.sawyer.describe(),
            match (&emu.netft, &emu.netft_can) {
                (_, Some(c)) => format!("CAN {} base {:#x}", c.interface(), c.base()),
                (Some(e), None) => format!("RDT udp {}", e.rdt_addr()),
                (None, None) => String::new(),
            },
        );
    }

    let stop = Arc::new(AtomicBool::new(false));
    let run_opts = RunOptions {
        seconds: None,
        stop: Arc::clone(&stop),
        handle_signals: opts.handle_signals,
        capture_path: Some(capture.to_owned()),
        command_line: format!(
            "bridge demo transport --experiment {}{}{}",
            opts.experiment,
            opts.config
                .as_ref()
                .map_or_else(String::new, |c| format!(" --config {}", c.display())),
            opts.netft_can
                .as_ref()
                .map_or_else(String::new, |i| format!(" --netft-can {i}"))
        ),
    };
    let runner = std::thread::Builder::new()
        .name("demo-run".into())
        .spawn(move || {
            let setup = loaded
                .config
                .transport_setup()
                .map_err(anyhow::Error::msg)?;
            super::run_transport(&loaded, setup, run_opts)
        })
        .context("spawning the run")?;

    let begin = Instant::now();
    let cap = Duration::from_secs_f64(2.0 * path_s + 30.0);
    let mut last_progress = Instant::now();
    let mut stall_at = None;
    let mut let_go_seen: Option<Instant> = None;
    // World time at which the demo asked the run to stop: the stop ramp is not the scenario.
    let mut stop_world_time: Option<f64> = None;
    while !runner.is_finished() {
        std::thread::sleep(Duration::from_millis(50));
        let (phase, sample, since_grip) = {
            let g = emu.world.lock();
            let s = g.world.trace().last().copied();
            (g.world.phase(), s, s.map(|s| s.since_grip))
        };
        if let (Some(DemoFault::NetftStall(after)), None) = (opts.fault, stall_at)
            && since_grip.is_some_and(|t| t >= after)
            && emu.silence_netft()
        {
            stall_at = Some(crate::rt::monotonic_ns());
            if opts.progress {
                eprintln!("demo: the Net F/T emulator goes silent now");
            }
        }
        if matches!(phase, hil_tests::plug::GripPhase::LetGo(_)) && let_go_seen.is_none() {
            let_go_seen = Some(Instant::now());
        }
        // Watch the tool come to rest for 3 s after the hand lets go, then stop the run.
        let done = let_go_seen.is_some_and(|t| t.elapsed() > Duration::from_secs(3));
        if (done || begin.elapsed() > cap) && stop_world_time.is_none() {
            stop.store(true, Ordering::SeqCst);
            stop_world_time = Some(emu.world.lock().world.sawyer().time());
        }
        if opts.progress
            && last_progress.elapsed() >= Duration::from_secs(5)
            && let Some(s) = sample
        {
            last_progress = Instant::now();
            eprintln!(
                "demo: t {:6.1} s  {:>9}  grip→hand {:5.1} mm  force {:4.1} N  roll {:7.2}°  pitch {:5.2}°  yaw {:7.2}°",
                s.time,
                match phase {
                    hil_tests::plug::GripPhase::Holding(_) => "holding",
                    hil_tests::plug::GripPhase::LetGo(_) => "let go",
                    _ => "waiting",
                },
                dist(&s.grip, &s.hand) * 1e3,
                s.force,
                s.rpy[0].to_degrees(),
                s.rpy[1].to_degrees(),
                s.rpy[2].to_degrees(),
            );
        }
    }
    let run = runner
        .join()
        .map_err(|_| anyhow::anyhow!("the run thread panicked"))??;
    // The robot keeps being simulated after the run: let it settle, then read the truth.
    let at_rest_ms = stall_at.map(|t0| {
        let deadline = Instant::now() + Duration::from_secs(2);
        loop {
            let still = emu.world.lock().world.sawyer().dq().norm() < 1e-3;
            if still || Instant::now() > deadline {
                break (crate::rt::monotonic_ns().saturating_sub(t0)) as f64 / 1e6;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    });
    let (trace, gripped, let_go, let_go_time) = {
        let g = emu.world.lock();
        let lt = match g.world.phase() {
            hil_tests::plug::GripPhase::LetGo(t) => Some(t),
            _ => None,
        };
        (
            g.world.trace().to_vec(),
            g.gripped_mono_ns,
            g.let_go_mono_ns,
            lt,
        )
    };
    io.block_on(emu.sawyer.shutdown());
    drop(emu);
    io.shutdown_timeout(Duration::from_millis(200));

    // The drivers, the world and the capture stamp with the one clock (drivers::clock).
    Ok(crate::experiment::transport::lockstep::TransportRunResult {
        run,
        trace,
        held_window_ns: gripped.map(|g| (g, let_go.unwrap_or(u64::MAX))),
        let_go_time,
        stop_world_time,
        stall_at_ns: stall_at,
        stall_at_rest_ms: at_rest_ms,
        links: Vec::new(),
        elapsed_s: started.elapsed().as_secs_f64(),
    })
}

/// Evaluates a transport run (either clock) against paper B's outcomes.
fn transport_report(
    opts: &DemoOptions,
    params: &TransportParams,
    trace_period: f64,
    r: crate::experiment::transport::lockstep::TransportRunResult,
) -> Result<DemoReport> {
    let crate::experiment::transport::lockstep::TransportRunResult {
        run,
        trace,
        held_window_ns: window,
        let_go_time,
        stop_world_time,
        stall_at_ns: stall_at,
        stall_at_rest_ms: at_rest_ms,
        links,
        elapsed_s,
    } = r;
    let mut run_summary = run.summary_text();
    if opts.virtual_time.is_some() {
        let simulated = trace.last().map_or(0.0, |s| s.time);
        run_summary.push_str(&format!(
            "\n  virtual time: {simulated:.1} s of world time in {elapsed_s:.2} s ({:.0}× real time)",
            simulated / elapsed_s.max(1e-9)
        ));
        for (name, l) in &links {
            run_summary.push_str(&format!(
                "\n  wire {name}: sent {}, delivered {}, lost {}, duplicated {}, reordered {}, stalled {}",
                l.sent, l.delivered, l.lost, l.duplicated, l.reordered, l.stalled
            ));
        }
    }
    let truth_csv = opts
        .out
        .join(format!("transport-exp{}-world.csv", opts.experiment));
    write_truth_csv(&truth_csv, &trace)?;
    let cycles = read_cycles(&run.capture_path)?;
    let until = stop_world_time.unwrap_or(f64::INFINITY);
    let scenario: Vec<TruthSample> = trace.iter().filter(|s| s.time <= until).copied().collect();
    let mut figures = evaluate(
        params,
        &cycles,
        &scenario,
        trace_period,
        window,
        let_go_time,
    );
    if let Some(t0) = stall_at {
        figures.stall_detected_ms = run.stop_mono_ns.map(|s| s.saturating_sub(t0) as f64 / 1e6);
        figures.stall_at_rest_ms = at_rest_ms;
    }
    let layer = opts
        .boundary_layer_deg
        .unwrap_or_else(|| boundary_layer_deg(opts.experiment));
    let outcomes = outcomes(
        params,
        &figures,
        opts.experiment,
        &run,
        stall_at.is_some(),
        layer,
    );
    let plots = match opts.plot {
        Some(plot) => plot(&run.capture_path, &opts.out)?,
        None => Vec::new(),
    };
    Ok(DemoReport {
        experiment: opts.experiment,
        figures,
        outcomes,
        stop_reason: run
            .stop_reason
            .map_or_else(|| "none".to_owned(), |r| format!("{r} ({})", r.code())),
        run_summary,
        timing: run.timing.clone(),
        netft_can: run.netft_can,
        capture: run.capture_path,
        plots,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outcome_rows_align_columns_and_mark_failures() {
        let o = |name: &str, pass| Outcome {
            name: name.into(),
            bound: "≤ 1°".into(),
            paper: "0.2°".into(),
            measured: "0.5°".into(),
            pass,
        };
        let rows = outcome_rows(&[o("roll", true), o("pitch in band", false)], [8, 6, 5]);
        let lines: Vec<&str> = rows.lines().collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(lines[0], "  outcome        measured  bound   paper  result");
        assert_eq!(lines[1], "  roll           0.5°      ≤ 1°    0.2°   ok");
        assert_eq!(lines[2], "  pitch in band  0.5°      ≤ 1°    0.2°   FAILED");
    }

    #[test]
    fn a_stale_input_stop_or_a_miss_after_a_pause_is_a_host_pause_a_miss_on_time_is_not() {
        let p = |max_us| crate::rt::Percentiles {
            p50_us: 50.0,
            p99_us: 200.0,
            p999_us: max_us,
            max_us,
        };
        let report = |stop: &str, pass: bool, missed_periods, late_us, age_us| DemoReport {
            experiment: 1,
            figures: TransportFigures::default(),
            outcomes: vec![Outcome {
                name: "pitch in its ±1° band".into(),
                measured: "1.3°".into(),
                bound: "≤ 1.2°".into(),
                paper: "≈ 0.2°".into(),
                pass,
            }],
            stop_reason: stop.into(),
            run_summary: String::new(),
            timing: crate::rt::LoopSummary {
                cycles: 5953,
                deadline_misses: 0,
                missed_periods,
                lateness: p(late_us),
                compute: p(90.0),
                input_age: p(age_us),
            },
            capture: PathBuf::new(),
            plots: vec![],
            netft_can: None,
        };
        let stale = "RobotState is 92.5 ms old (budget 60.0 ms) (stale_input)";
        let end = "end of run (end_of_run)";
        // As in a demo run on this VM: the loop woke 55.8 ms late and missed 2 periods.
        let why = report(stale, false, 2, 55_800.0, 92_500.0)
            .host_pause()
            .expect("a host pause");
        assert!(
            why.contains("55.8 ms") && why.contains("2 periods"),
            "{why}"
        );
        assert!(
            report(stale, false, 0, 300.0, 59_000.0)
                .host_pause()
                .is_some()
        );
        assert_eq!(report(end, true, 3, 60_000.0, 90_000.0).host_pause(), None);
        assert!(
            report(end, false, 1, 25_000.0, 30_000.0)
                .host_pause()
                .is_some()
        );
        assert!(
            report(end, false, 0, 900.0, 72_000.0)
                .host_pause()
                .is_some()
        );
        // Missed on time, inputs fresh: the controller's own miss.
        assert_eq!(report(end, false, 0, 900.0, 30_000.0).host_pause(), None);
    }
}
