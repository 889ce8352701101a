//! `bridge demo handover`: paper A's ergonomic handover (§VI) closed loop over the real wires
//! on localhost, in one process: the emulated world (`hil_tests::plug::HandoverWorld`: Panda
//! with the Hand and four payloads unknown to the controller, the scripted operator, the hand
//! MTw), the Franka emulator (+ Hand) on ephemeral ports, the Awinda station emulator on a pty,
//! and `bridge run` itself with the embedded `configs/handover-panda-emulated.toml`. It shows
//! progress, writes the capture and the figures (the transport demo's plot hook), prints the
//! paper's outcomes next to the measured ones, and passes only if every outcome is met
//! (computed from the capture's `/handover/cycle` and the world's ground truth).
//!
//! With [`ClockChoice::Virtual`] (`--clock virtual`) the same scenario runs in lock-step
//! virtual time instead ([`crate::experiment::handover::lockstep`]): the device cores, seeded virtual wires and the
//! bridge's sessions and cycle core on one thread, as fast as the CPU allows, one seed giving one
//! byte-identical capture; the outcomes are computed the same way from that capture.
//!
//! With [`HandoverDemoOptions::hand_recording`] (`--hand-recording REC.mcap`) the operator's
//! hand turns as a recorded MTw did ([`crate::hand_recording`]), on either clock.
//!
//! [`start_handover_emulators`] is shared with `bridge emulate all`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context as _, Result, bail};
use controllers::handover::HandoverParams;
use drivers::franka::faults::FaultConfig;
use drivers::franka::gripper_server::GripperServerConfig;
use drivers::franka::gripper_sim::HandConfig;
use drivers::franka::{Emulator, EmulatorConfig, EmulatorHandle};
use drivers::xsens::station_emulator::{StationEmulator, StationEmulatorConfig};
use hil_tests::plug::{
    HandoverTruth, HandoverWorldConfig, ObjectEvent, ObjectEventKind, SharedHandoverWorld,
};
use prost::Message as _;
use serde::Serialize;

use crate::capture::pb;
use crate::config::{Config, LoadedConfig, RobotConfig};
use crate::experiment::runtime::{RunOptions, RunReport};
use crate::experiment::scenario::{Outcome, PlotHook, outcome_rows};
use crate::safety::StopReason;

/// The handover configuration (`configs/handover-panda-emulated.toml`).
pub const HANDOVER_CONFIG: &str = include_str!("../../../../configs/handover-panda-emulated.toml");

/// A fault to inject during the handover demo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HandoverFault {
    /// The Franka emulator drops this fraction of its state packets at random (seeded).
    PacketLoss(f64),
    /// The robot's state stream (and so the bridge's commands) stalls this long (ms), this
    /// long (ms) into the first motion: from 20 ms on the robot reflexes.
    CommandStall {
        /// Into the motion (ms).
        after_ms: u64,
        /// Length (ms).
        stall_ms: u64,
    },
    /// `bytes` of line noise (no preamble byte 0xFA) on the station's serial line `at_s` into
    /// the operator's script.
    SerialGarbage {
        /// Script time (s).
        at_s: f64,
        /// Number of bytes.
        bytes: usize,
    },
    /// The station's serial port disappears `at_s` into the operator's script (while the hand
    /// rests in the calibration pose) and comes back `for_s` later.
    ImuUnplug {
        /// Script time of the unplug (s).
        at_s: f64,
        /// How long the port is gone (s).
        for_s: f64,
    },
}

pub use crate::experiment::lockstep::ClockChoice;

/// Options of `bridge demo handover`.
#[derive(Debug, Clone)]
pub struct HandoverDemoOptions {
    /// A configuration file instead of the embedded one (addresses are replaced).
    pub config: Option<PathBuf>,
    /// Longest run (s); the run ends earlier once the operator got every object back.
    pub seconds: f64,
    /// Directory for the capture and the figures.
    pub out: PathBuf,
    /// Print progress every few seconds.
    pub progress: bool,
    /// Install the Ctrl-C handler of `bridge run`.
    pub handle_signals: bool,
    /// Fault injection (none: the nominal scenario).
    pub fault: Option<HandoverFault>,
    /// Objects the operator hands over (the first n of the four presets; default all four).
    pub objects: usize,
    /// Seed of the operator's tremor and offer jitter.
    pub seed: u64,
    /// `safety.robot_state_max_age_cycles` instead of the configuration's (see the tests).
    pub state_budget_cycles: Option<f64>,
    /// `sensors.mtw.calibration_samples` instead of the configuration's.
    pub calibration_samples: Option<u32>,
    /// `safety.imu_stop_age_ms` instead of the configuration's.
    pub imu_stop_age_ms: Option<f64>,
    /// The plotter; none: no figures.
    pub plot: Option<PlotHook>,
    /// The clock (wall clock by default).
    pub clock: ClockChoice,
    /// The virtual wires (virtual clock only; default: loopback-like, see
    /// [`crate::experiment::handover::lockstep::HandoverLinks`]).
    pub links: Option<crate::experiment::handover::lockstep::HandoverLinks>,
    /// A recorded hand orientation the operator replays (`--hand-recording`; see
    /// [`crate::hand_recording`]); none: the scripted turns.
    pub hand_recording: Option<Arc<crate::hand_recording::HandRecording>>,
}

impl Default for HandoverDemoOptions {
    fn default() -> Self {
        Self {
            config: None,
            seconds: 150.0,
            out: PathBuf::from("target/demo"),
            progress: true,
            handle_signals: true,
            fault: None,
            objects: 4,
            seed: 11,
            state_budget_cycles: None,
            calibration_samples: None,
            imu_stop_age_ms: None,
            plot: None,
            clock: ClockChoice::Wall,
            links: None,
            hand_recording: None,
        }
    }
}

/// The emulators of a handover configuration, running on the world.
pub struct HandoverEmulators {
    /// The shared scene (ground truth).
    pub world: SharedHandoverWorld,
    /// The Franka emulator (physics: the world) with the Hand (coupled to the world).
    pub franka: EmulatorHandle,
    /// The Awinda station emulator; its only MTw is the operator's hand.
    pub station: StationEmulator,
}

impl std::fmt::Debug for HandoverEmulators {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HandoverEmulators")
            .field("franka", &self.franka.addr)
            .field("hand", &self.franka.gripper_addr)
            .field("station", &self.station.slave_path())
            .finish_non_exhaustive()
    }
}

/// Starts the Franka emulator (+ Hand) and the station emulator of `cfg` on the world
/// `world_cfg`: ephemeral loopback ports and an unlinked pty when `ephemeral`, else the
/// configuration's address (FCI 1337, Hand 1338) and a pty linked at `sensors.mtw.port`.
/// Call with a tokio runtime entered (the station emulator is a task on it).
pub fn start_handover_emulators(
    cfg: &Config,
    world_cfg: HandoverWorldConfig,
    faults: FaultConfig,
    ephemeral: bool,
) -> Result<HandoverEmulators> {
    let setup = cfg.handover_setup().map_err(anyhow::Error::msg)?;
    let (f, m) = (setup.franka, setup.mtw);
    let world = SharedHandoverWorld::new(world_cfg);
    let (bind, port, hand_port) = if ephemeral {
        (std::net::Ipv4Addr::LOCALHOST.into(), 0, 0)
    } else {
        let arm = socket_address(&f.address, protocol::fci::TCP_PORT)
            .with_context(|| format!("robot.franka.address {:?}", f.address))?;
        let hand = match &f.gripper_address {
            Some(a) => socket_address(a, protocol::fci::gripper::TCP_PORT)
                .with_context(|| format!("robot.franka.gripper_address {a:?}"))?
                .port(),
            None => protocol::fci::gripper::TCP_PORT,
        };
        (arm.ip(), arm.port(), hand)
    };
    let franka = Emulator::start(EmulatorConfig {
        bind,
        port,
        faults,
        physics: world.physics_factory(),
        gripper: f.gripper.then(|| GripperServerConfig {
            port: hand_port,
            hand: HandConfig::default(),
            ..GripperServerConfig::default()
        }),
        ..EmulatorConfig::default()
    })
    .context("starting the Franka emulator")?;
    if let Some(g) = &franka.gripper {
        world.lock().set_fingers(Box::new(g.clone()));
    }
    let link = (!ephemeral).then(|| PathBuf::from(&m.port));
    let station = StationEmulator::spawn(
        StationEmulatorConfig::with_mtws(1),
        vec![world.hand_mtw()],
        link.as_deref(),
    )
    .context("starting the Awinda station emulator")?;
    Ok(HandoverEmulators {
        world,
        franka,
        station,
    })
}

/// `ip:port` or a bare `ip` (with `default_port`).
fn socket_address(text: &str, default_port: u16) -> Result<std::net::SocketAddr> {
    if let Ok(a) = text.parse::<std::net::SocketAddr>() {
        return Ok(a);
    }
    let ip: std::net::IpAddr = text
        .parse()
        .with_context(|| format!("{text:?} is neither ip:port nor an IP address"))?;
    Ok(std::net::SocketAddr::new(ip, default_port))
}

/// The world a handover controller with `params` runs against, with the first `objects`
/// objects and `seed`.
pub fn handover_world_config(
    params: &HandoverParams,
    objects: usize,
    seed: u64,
) -> Result<HandoverWorldConfig> {
    let mut w = HandoverWorldConfig::for_controller(params);
    if objects == 0 || objects > w.operator.objects.len() {
        bail!(
            "the operator hands over 1 to {} objects, not {objects}",
            w.operator.objects.len()
        );
    }
    w.operator.objects.truncate(objects);
    w.seed = seed;
    Ok(w)
}

/// What happened to one object.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ObjectFigures {
    /// Its name.
    pub name: String,
    /// Mass (kg).
    pub mass_kg: f64,
    /// Controller's ‖p_ee − p_h‖ at the grasp command (m, capture).
    pub position_error_m: Option<f64>,
    /// Controller's ‖e_or‖ at the grasp command (deg, capture).
    pub orientation_error_deg: Option<f64>,
    /// True TCP-to-hand distance when the Hand held it (m, world).
    pub true_position_error_m: Option<f64>,
    /// True TCP-to-hand angle when the Hand held it (deg, world).
    pub true_orientation_error_deg: Option<f64>,
    /// The Hand held it.
    pub grasped: bool,
    /// ‖q − q_place‖ when the opening was commanded (rad, capture).
    pub place_joint_error_rad: Option<f64>,
    /// The Hand let go of it.
    pub released: bool,
    /// The operator took it back (at the take-back place).
    pub returned: bool,
}

/// The figures of one handover run.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct HandoverFigures {
    /// Cycles in the capture.
    pub cycles: u64,
    /// Per object.
    pub objects: Vec<ObjectFigures>,
    /// Grasp commands that did not hold anything.
    pub failed_grasps: u64,
    /// Largest ‖σ‖ outside the grasp and release windows.
    pub max_sigma_outside: f64,
    /// When it occurred (s since the first controller cycle).
    pub max_sigma_outside_at_s: f64,
    /// Largest ρ̂ outside the windows.
    pub max_rho_hat_outside: f64,
    /// Largest ‖σ‖ anywhere.
    pub max_sigma: f64,
    /// Fraction of the controller cycles outside the windows with ‖σ‖ ≤ ε_σ.
    pub sigma_inside_fraction: f64,
    /// Largest ρ̂.
    pub max_rho_hat: f64,
    /// Largest ‖vec(V̂ⱼ)‖ over the three layers.
    pub max_weight_norm: f64,
    /// Robot reflexes the emulator counted.
    pub reflexes: u64,
    /// Cycles whose robot state carried an error flag.
    pub error_cycles: u64,
    /// Cycles the bridge held the reference on a stale hand orientation.
    pub imu_hold_cycles: u64,
    /// State packets the loop did not see (sum of state gaps − 1).
    pub lost_states: u64,
    /// Garbage bytes the station emulator wrote on the serial line.
    pub serial_garbage_sent: u64,
    /// Bytes the station driver skipped while resynchronising (its link counters).
    pub serial_skipped_bytes: u64,
    /// Serial sessions that ended and were retried.
    pub serial_reconnects: u64,
}

/// What `bridge demo handover` did.
#[derive(Debug, Clone, Serialize)]
pub struct HandoverDemoReport {
    /// The figures.
    pub figures: HandoverFigures,
    /// Every outcome.
    pub outcomes: Vec<Outcome>,
    /// Why the run ended.
    pub stop_reason: String,
    /// The process exit code `bridge run` would return.
    pub exit_code: u8,
    /// RT timing, as `bridge run` prints it.
    pub run_summary: String,
    /// The capture.
    pub capture: PathBuf,
    /// The world's ground truth (CSV).
    pub truth_csv: PathBuf,
    /// Figures drawn from the capture.
    pub plots: Vec<PathBuf>,
    /// The world's object events.
    pub events: Vec<ObjectEvent>,
    /// Wall time of the demo (s).
    pub wall_s: f64,
    /// The clock it ran on: "wall" or "virtual".
    pub clock: &'static str,
    /// Virtual time simulated (s; virtual clock only, else 0).
    pub virtual_s: f64,
    /// Wall time of the lock-step run alone, without loading the capture and plotting (s;
    /// virtual clock only, else 0).
    pub harness_wall_s: f64,
    /// Virtual seconds per wall second of the lock-step run (virtual clock only, else 0).
    pub speed: f64,
    /// The wires' counters (virtual clock only).
    pub wires: std::collections::BTreeMap<String, drivers::link::LinkStats>,
    /// The recording that turned the operator's hand, if one did.
    pub hand_recording: Option<crate::hand_recording::HandRecordingReport>,
    /// How the emulated robot's 1 kHz thread was scheduled (wall clock: `SCHED_FIFO N` or why
    /// the OS refused; virtual clock: "virtual clock").
    pub robot_tick: String,
}

impl HandoverDemoReport {
    /// Every outcome met.
    pub fn passed(&self) -> bool {
        !self.outcomes.is_empty() && self.outcomes.iter().all(|o| o.pass)
    }

    /// The summary table.
    pub fn table(&self) -> String {
        let mut s = format!(
            "paper A handover — {}\n",
            if self.passed() { "PASS" } else { "FAIL" }
        );
        s.push_str(&outcome_rows(&self.outcomes, [30, 24, 16]));
        if self.clock == "virtual" {
            s.push_str(&format!(
                "  virtual clock: {:.1} s simulated in {:.2} s wall ({:.1}× real time)\n",
                self.virtual_s, self.harness_wall_s, self.speed
            ));
        }
        let f = &self.figures;
        s.push_str(&format!(
            "  {} cycles, {} failed grasp(s), max ‖σ‖ {:.3} (anywhere), {} hold cycles, {} lost states, {:.0} s wall\n  stop: {}\n  capture: {}\n  world: {}\n",
            f.cycles,
            f.failed_grasps,
            f.max_sigma,
            f.imu_hold_cycles,
            f.lost_states,
            self.wall_s,
            self.stop_reason,
            self.capture.display(),
            self.truth_csv.display()
        ));
        if let Some(h) = &self.hand_recording {
            s.push_str(&h.line());
        }
        if self.clock != "virtual" {
            s.push_str(&format!(
                "  emulated robot's 1 kHz thread: {}\n",
                self.robot_tick
            ));
        }
        for p in &self.plots {
            s.push_str(&format!("  figure: {}\n", p.display()));
        }
        s
    }
}

/// One controller cycle as the evaluation needs it.
#[derive(Debug, Clone, Default)]
struct CycleView {
    mono_ns: u64,
    state_gap: u64,
    ran: bool,
    running: bool,
    phase: String,
    position_error: f64,
    orientation_error: f64,
    joint_error: f64,
    sigma: f64,
    rho_hat: f64,
    weight_max: f64,
    request: String,
    seq: u32,
    feedback_seq: u32,
    result: String,
    robot_errors: u64,
    imu_hold: bool,
}

/// Reads `/handover/cycle` of a capture.
fn read_cycles(path: &Path) -> Result<Vec<CycleView>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes).context("not an MCAP file")? {
        let m = m.context("reading the capture")?;
        if m.channel.topic == "/handover/cycle" {
            let c = pb::HandoverCycle::decode(&m.data[..]).context("decoding HandoverCycle")?;
            out.push(CycleView {
                mono_ns: c.monotonic_ns,
                state_gap: c.state_gap,
                ran: c.controller_ran,
                running: c.supervisor == "running",
                phase: c.phase,
                position_error: c.position_error_norm,
                orientation_error: c.orientation_error_norm,
                joint_error: c.joint_error_norm,
                sigma: c.sigma_norm,
                rho_hat: c.rho_hat,
                weight_max: c.weight_norms.iter().copied().fold(0.0, f64::max),
                request: c.gripper_request,
                seq: c.gripper_seq,
                feedback_seq: c.gripper_feedback_seq,
                result: c.gripper_result,
                robot_errors: c.robot_errors,
                imu_hold: c.imu_hold,
            });
        }
    }
    Ok(out)
}

/// Writes the world's ground truth as CSV.
fn write_truth_csv(path: &Path, trace: &[HandoverTruth]) -> Result<()> {
    use std::fmt::Write as _;
    let mut s = String::from(
        "time_s,script_s,phase,tcp_x,tcp_y,tcp_z,hand_x,hand_y,hand_z,alpha,beta,gamma,position_error_m,orientation_error_rad,held,dq_norm\n",
    );
    for t in trace {
        let _ = writeln!(
            s,
            "{:.3},{:.3},{:?},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{},{:.5}",
            t.time,
            t.script_time,
            t.phase,
            t.tcp[0],
            t.tcp[1],
            t.tcp[2],
            t.hand[0],
            t.hand[1],
            t.hand[2],
            t.euler[0],
            t.euler[1],
            t.euler[2],
            t.position_error,
            t.orientation_error,
            t.held.map_or(-1, |i| i as i64),
            t.dq_norm
        );
    }
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
}

/// ‖σ‖ is exempt from ε_σ from each grasp command until this long after the result of the
/// opening that follows it: paper A §VI, "apart from the phases in which the robot picks or
/// places an object, changing τ_h" — the payload's τ_h appears at the grasp, changes with the
/// configuration while it is carried to q_place, and vanishes at the release; the phase
/// changes also restart σ and move q*. The 2 s let σ settle after the release.
pub const SIGMA_WINDOW_AFTER_S: f64 = 2.0;
/// The first seconds after the start, while σ and ρ̂ settle from the initial conditions (s).
pub const SIGMA_START_S: f64 = 2.0;
/// Position bound at the hand (m): paper A's Fig. 4 boundary layer, the controller's
/// `position_tolerance`.
pub const REACH_POSITION_M: f64 = 0.01;
/// Orientation bound at the hand (deg), on the controller's error (from the MTw's angles, as
/// in paper A Fig. 4; the controller's `orientation_tolerance`).
pub const REACH_ORIENTATION_DEG: f64 = 2.0;
/// Allowance of the true angle over [`REACH_ORIENTATION_DEG`] (deg): the true angle adds the
/// MTw estimate's own error, which the paper cannot see — the calibration pose is taken under
/// the hand's 0.3° RMS tremor, VQF's heading comes from a 9 s magnetometer filter, and the
/// hand keeps trembling while the fingers close (0.2–1 s after the command). Measured gaps
/// between the true and the controller's error: up to 1.5° in the first runs, 2.2° and 4.6°
/// (the latter after a 96 ms host pause) in cold CI runs on a shared 2-core VM: 2.5°.
pub const TRUE_ORIENTATION_ALLOWANCE_DEG: f64 = 2.5;
/// Allowance of ‖σ‖ over ε_σ outside the windows (fraction of ε_σ): ρ̂ rises only once
/// ‖σ‖ > ε_σ (eq. 25), so in the practical sliding mode ‖σ‖ rides the boundary of Ω_σ and
/// crosses it by what one 1 ms sample can add before ρ̂ pulls it back.
pub const SIGMA_ALLOWANCE: f64 = 0.05;

/// The exempt windows (mono ns): each grasp command until [`SIGMA_WINDOW_AFTER_S`] after the
/// result of the next opening (a failed grasp's opening included).
fn gripper_windows(cycles: &[CycleView]) -> Vec<(u64, u64)> {
    let after = (SIGMA_WINDOW_AFTER_S * 1e9) as u64;
    let result_at = |i: usize| {
        let seq = cycles[i].seq;
        cycles[i..]
            .iter()
            .find(|d| d.feedback_seq == seq && d.result != "pending" && !d.result.is_empty())
            .map(|d| d.mono_ns)
    };
    let mut out = Vec::new();
    for (i, c) in cycles.iter().enumerate() {
        if c.request != "grasp" {
            continue;
        }
        let end = (i..cycles.len())
            .find(|&j| cycles[j].request == "open")
            .and_then(result_at)
            .map_or(u64::MAX, |t| t.saturating_add(after));
        out.push((c.mono_ns, end));
    }
    out
}

fn evaluate(
    cycles: &[CycleView],
    events: &[ObjectEvent],
    world_cfg: &HandoverWorldConfig,
    reflexes: u64,
) -> HandoverFigures {
    let mut f = HandoverFigures {
        cycles: cycles.len() as u64,
        reflexes,
        ..HandoverFigures::default()
    };
    f.error_cycles = cycles.iter().filter(|c| c.robot_errors != 0).count() as u64;
    f.imu_hold_cycles = cycles.iter().filter(|c| c.imu_hold).count() as u64;
    f.lost_states = cycles
        .iter()
        .skip(1)
        .map(|c| c.state_gap.saturating_sub(1))
        .sum();
    let ran: Vec<&CycleView> = cycles.iter().filter(|c| c.ran && c.running).collect();
    let windows = gripper_windows(cycles);
    let t0 = ran.first().map_or(0, |c| c.mono_ns);
    let start = t0 + (SIGMA_START_S * 1e9) as u64;
    let (mut outside, mut inside) = (0u64, 0u64);
    for c in &ran {
        f.max_sigma = f.max_sigma.max(c.sigma);
        f.max_rho_hat = f.max_rho_hat.max(c.rho_hat);
        f.max_weight_norm = f.max_weight_norm.max(c.weight_max);
        let exempt = c.mono_ns < start
            || windows
                .iter()
                .any(|(a, b)| c.mono_ns >= *a && c.mono_ns <= *b);
        if !exempt {
            outside += 1;
            if c.sigma > f.max_sigma_outside {
                f.max_sigma_outside = c.sigma;
                f.max_sigma_outside_at_s = (c.mono_ns - t0) as f64 / 1e9;
            }
            f.max_rho_hat_outside = f.max_rho_hat_outside.max(c.rho_hat);
            if c.sigma <= 0.3 {
                inside += 1;
            }
        }
    }
    f.sigma_inside_fraction = if outside > 0 {
        inside as f64 / outside as f64
    } else {
        0.0
    };
    // Grasp commands in order; the successful ones are the objects in order.
    let result_of = |i: usize| {
        let c = &cycles[i];
        cycles[i..]
            .iter()
            .find(|d| d.feedback_seq == c.seq && d.result != "pending" && !d.result.is_empty())
            .map(|d| d.result.clone())
    };
    let grasps: Vec<usize> = (0..cycles.len())
        .filter(|&i| cycles[i].request == "grasp")
        .collect();
    let held: Vec<usize> = grasps
        .iter()
        .copied()
        .filter(|&i| result_of(i).as_deref() == Some("success"))
        .collect();
    f.failed_grasps = (grasps.len() - held.len()) as u64;
    // The opening commanded after each held grasp (from the place phase).
    let opens: Vec<usize> = held
        .iter()
        .filter_map(|&g| {
            (g..cycles.len()).find(|&i| cycles[i].request == "open" && cycles[i].phase == "release")
        })
        .collect();
    let ev = |i: usize, k: ObjectEventKind| events.iter().find(|e| e.object == i && e.kind == k);
    for (i, obj) in world_cfg.operator.objects.iter().enumerate() {
        let grasp = held.get(i).map(|&g| &cycles[g]);
        let open = opens.get(i).map(|&o| &cycles[o]);
        let g_ev = ev(i, ObjectEventKind::Grasped);
        f.objects.push(ObjectFigures {
            name: obj.name.clone(),
            mass_kg: obj.body.mass,
            position_error_m: grasp.map(|c| c.position_error),
            orientation_error_deg: grasp.map(|c| c.orientation_error.to_degrees()),
            true_position_error_m: g_ev.map(|e| e.position_error),
            true_orientation_error_deg: g_ev.map(|e| e.orientation_error.to_degrees()),
            grasped: g_ev.is_some(),
            place_joint_error_rad: open.map(|c| c.joint_error),
            released: ev(i, ObjectEventKind::Released).is_some(),
            returned: ev(i, ObjectEventKind::Returned).is_some(),
        });
    }
    f
}

fn outcomes(
    params: &HandoverParams,
    f: &HandoverFigures,
    run: &RunReport,
    fault: Option<HandoverFault>,
) -> Vec<Outcome> {
    let mut o = Vec::new();
    let mut push = |name: String, bound: String, paper: &str, measured: String, pass: bool| {
        o.push(Outcome {
            name,
            bound,
            paper: paper.to_owned(),
            measured,
            pass,
        });
    };
    if let Some(HandoverFault::CommandStall { .. }) = fault {
        let reflex = matches!(run.stop_reason, Some(StopReason::RobotReflex { .. }));
        push(
            "command stall → robot reflex".into(),
            "reflex reported, exit 3".into(),
            "—",
            format!(
                "{} (exit {}), {} reflex(es)",
                run.stop_reason.map_or("none", |r| r.code()),
                run.exit_code(),
                f.reflexes
            ),
            reflex && run.exit_code() == 3 && f.reflexes >= 1,
        );
        return o;
    }
    if let Some(HandoverFault::SerialGarbage { .. }) = fault {
        push(
            "serial garbage → resynchronised, counted".into(),
            "skipped = injected > 0".into(),
            "—",
            format!(
                "{} injected, {} skipped",
                f.serial_garbage_sent, f.serial_skipped_bytes
            ),
            f.serial_garbage_sent > 0 && f.serial_skipped_bytes == f.serial_garbage_sent,
        );
    }
    if let Some(HandoverFault::ImuUnplug { .. }) = fault {
        push(
            "IMU port lost → hold, then resume".into(),
            "held reference, then the handover below".into(),
            "—",
            format!("{} hold cycles", f.imu_hold_cycles),
            f.imu_hold_cycles > 0,
        );
    }
    let opt = |v: Option<f64>, k: f64, unit: &str, digits: usize| {
        v.map_or_else(
            || "—".to_owned(),
            |x| format!("{:.*} {unit}", digits, x * k),
        )
    };
    for (i, obj) in f.objects.iter().enumerate() {
        let n = format!("#{} {} ({} kg)", i + 1, obj.name, obj.mass_kg);
        let p_ok = obj.position_error_m.is_some_and(|e| e <= REACH_POSITION_M)
            && obj
                .true_position_error_m
                .is_some_and(|e| e <= REACH_POSITION_M);
        let r_ok = obj
            .orientation_error_deg
            .is_some_and(|e| e <= REACH_ORIENTATION_DEG)
            && obj
                .true_orientation_error_deg
                .is_some_and(|e| e <= REACH_ORIENTATION_DEG + TRUE_ORIENTATION_ALLOWANCE_DEG);
        push(
            format!("{n}: reach (position)"),
            format!("≤ {:.0} mm (ctrl, true)", REACH_POSITION_M * 1e3),
            "boundary layer",
            format!(
                "{}, {}",
                opt(obj.position_error_m, 1e3, "mm", 2),
                opt(obj.true_position_error_m, 1e3, "mm", 2)
            ),
            p_ok,
        );
        push(
            format!("{n}: reach (orientation)"),
            format!(
                "≤ {REACH_ORIENTATION_DEG:.0}° ctrl, {:.1}° true",
                REACH_ORIENTATION_DEG + TRUE_ORIENTATION_ALLOWANCE_DEG
            ),
            "boundary layer",
            format!(
                "{}, {}",
                opt(obj.orientation_error_deg, 1.0, "°", 2),
                opt(obj.true_orientation_error_deg, 1.0, "°", 2)
            ),
            r_ok,
        );
        let steps = [obj.grasped, obj.released, obj.returned];
        push(
            format!("{n}: grasp, place, release, return"),
            format!("all; ‖q − q_place‖ ≤ {:.2} rad", params.joint_tolerance),
            "done",
            format!(
                "{}{}{} ‖Δq‖ {}",
                if obj.grasped {
                    "grasped "
                } else {
                    "NOT grasped "
                },
                if obj.released {
                    "released "
                } else {
                    "NOT released "
                },
                if obj.returned {
                    "returned"
                } else {
                    "NOT returned"
                },
                opt(obj.place_joint_error_rad, 1.0, "rad", 4)
            ),
            steps.iter().all(|s| *s)
                && obj
                    .place_joint_error_rad
                    .is_some_and(|e| e <= params.joint_tolerance + 1e-9),
        );
    }
    let eps = params.aism.eps_sigma;
    push(
        "‖σ‖ outside pick/place windows".into(),
        format!("≤ ε_σ = {eps} (+{:.0} %)", SIGMA_ALLOWANCE * 100.0),
        "inside Ω_σ",
        format!(
            "max {:.3} at {:.1} s ({:.1} % inside)",
            f.max_sigma_outside,
            f.max_sigma_outside_at_s,
            100.0 * f.sigma_inside_fraction
        ),
        f.max_sigma_outside <= eps * (1.0 + SIGMA_ALLOWANCE),
    );
    push(
        "ρ̂ bounded".into(),
        format!("finite, ≤ ρ_max = {}", params.aism.rho_max),
        "reasonably small",
        format!(
            "max {:.3} ({:.3} outside windows)",
            f.max_rho_hat, f.max_rho_hat_outside
        ),
        f.max_rho_hat.is_finite() && f.max_rho_hat <= params.aism.rho_max,
    );
    push(
        "DNN weights in the projection ball".into(),
        format!("‖vec(V̂ⱼ)‖ ≤ {}", params.aism.dnn.weight_bound),
        "eq. 23",
        format!("max {:.4}", f.max_weight_norm),
        f.max_weight_norm <= params.aism.dnn.weight_bound + 1e-9,
    );
    push(
        "no reflex".into(),
        "0 reflexes, no error flags".into(),
        "—",
        format!("{} reflexes, {} error cycles", f.reflexes, f.error_cycles),
        f.reflexes == 0 && f.error_cycles == 0,
    );
    let planned = matches!(
        run.stop_reason,
        Some(StopReason::OperatorStop | StopReason::EndOfRun)
    );
    push(
        "run ends without a fault".into(),
        "planned stop".into(),
        "—",
        run.stop_reason
            .map_or_else(|| "none".to_owned(), |r| r.code().to_owned()),
        planned,
    );
    o
}

fn load_config(opts: &HandoverDemoOptions) -> Result<LoadedConfig> {
    match &opts.config {
        Some(p) => Ok(crate::config::load(p)?),
        None => {
            let name = "configs/handover-panda-emulated.toml";
            Ok(LoadedConfig {
                path: name.to_owned(),
                text: HANDOVER_CONFIG.to_owned(),
                config: crate::config::parse(name, HANDOVER_CONFIG)?,
            })
        }
    }
}

/// The emulator's faults for `fault`.
fn fault_config(fault: Option<HandoverFault>, seed: u64) -> FaultConfig {
    match fault {
        Some(HandoverFault::PacketLoss(p)) => FaultConfig {
            seed,
            drop_rate: p,
            ..FaultConfig::default()
        },
        Some(HandoverFault::CommandStall { after_ms, stall_ms }) => FaultConfig {
            stall_after_ms: after_ms,
            stall_ms,
            only_in_motion: true,
            ..FaultConfig::default()
        },
        Some(HandoverFault::ImuUnplug { .. } | HandoverFault::SerialGarbage { .. }) | None => {
            FaultConfig::default()
        }
    }
}

/// Runs the handover demo; see the module docs. Errors only when it could not run; a run
/// that missed an outcome returns a report with [`HandoverDemoReport::passed`] false.
pub fn handover(opts: &HandoverDemoOptions) -> Result<HandoverDemoReport> {
    let wall = Instant::now();
    if !(opts.seconds.is_finite() && opts.seconds >= 5.0) {
        bail!("--seconds must be at least 5, got {}", opts.seconds);
    }
    let mut loaded = load_config(opts)?;
    let params = loaded
        .config
        .handover_setup()
        .map_err(anyhow::Error::msg)?
        .params
        .clone();
    let mut world_cfg = handover_world_config(&params, opts.objects, opts.seed)?;
    if let Some(r) = &opts.hand_recording {
        world_cfg = r.drive(world_cfg);
    }
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    if opts.clock == ClockChoice::Virtual {
        if let Some(m) = &mut loaded.config.sensors.mtw {
            m.hand_device_id = None;
            if let Some(n) = opts.calibration_samples {
                m.calibration_samples = n;
            }
        }
        if let Some(b) = opts.state_budget_cycles {
            loaded.config.safety.robot_state_max_age_cycles = b;
        }
        if let Some(a) = opts.imu_stop_age_ms {
            loaded.config.safety.imu_stop_age_ms = a;
        }
        return handover_virtual(opts, loaded, &params, world_cfg);
    }
    let capture = opts.out.join("handover.mcap");

    let io = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("demo-emulators")
        .enable_all()
        .build()
        .context("starting the emulators' runtime")?;
    let mut emu = {
        let _guard = io.enter();
        start_handover_emulators(
            &loaded.config,
            world_cfg.clone(),
            fault_config(opts.fault, opts.seed),
            true,
        )?
    };
    // A port that can disappear and come back under the same name: a pty behind a link.
    let station_link = opts.out.join("mtw-station");
    let spawn_station = |link: Option<&Path>| {
        let _guard = io.enter();
        StationEmulator::spawn(
            StationEmulatorConfig::with_mtws(1),
            vec![emu.world.hand_mtw()],
            link,
        )
        .context("starting the Awinda station emulator")
    };
    let unplug = match opts.fault {
        Some(HandoverFault::ImuUnplug { at_s, for_s }) => {
            let _ = std::fs::remove_file(&station_link);
            let linked = spawn_station(Some(&station_link))?;
            emu.station = linked;
            Some((at_s, for_s))
        }
        _ => None,
    };
    if let RobotConfig::Franka(f) = &mut loaded.config.robot {
        f.address = emu.franka.addr.to_string();
        f.gripper_address = emu.franka.gripper_addr.map(|a| a.to_string());
    }
    if let Some(m) = &mut loaded.config.sensors.mtw {
        m.port = if unplug.is_some() {
            station_link.display().to_string()
        } else {
            emu.station.slave_path().display().to_string()
        };
        m.hand_device_id = None;
        if let Some(n) = opts.calibration_samples {
            m.calibration_samples = n;
        }
    }
    if let Some(b) = opts.state_budget_cycles {
        loaded.config.safety.robot_state_max_age_cycles = b;
    }
    if let Some(a) = opts.imu_stop_age_ms {
        loaded.config.safety.imu_stop_age_ms = a;
    }
    if opts.progress {
        eprintln!(
            "demo: handover of {} object(s), at most {:.0} s; Franka emulator {} (Hand {}), station {}",
            world_cfg.operator.objects.len(),
            opts.seconds,
            emu.franka.addr,
            emu.franka
                .gripper_addr
                .map_or_else(String::new, |a| a.to_string()),
            emu.station.slave_path().display()
        );
    }

    let stop = Arc::new(AtomicBool::new(false));
    let run_opts = RunOptions {
        seconds: None,
        stop: Arc::clone(&stop),
        handle_signals: opts.handle_signals,
        capture_path: Some(capture.clone()),
        command_line: "bridge demo handover".into(),
    };
    let runner = std::thread::Builder::new()
        .name("demo-run".into())
        .spawn(move || {
            let setup = loaded.config.handover_setup().map_err(anyhow::Error::msg)?;
            super::run_handover(&loaded, setup, run_opts)
        })
        .context("spawning the run")?;

    let begin = Instant::now();
    let cap = Duration::from_secs_f64(opts.seconds + 30.0);
    let mut last_progress = Instant::now();
    let mut done_at: Option<Instant> = None;
    let mut unplugged_at: Option<Instant> = None;
    let mut garbage_done = false;
    let mut replugged = false;
    while !runner.is_finished() {
        std::thread::sleep(Duration::from_millis(50));
        let (phase, truth, returned, started) = {
            let g = emu.world.lock();
            (
                g.operator().phase(),
                g.trace().last().copied(),
                g.operator().returned().len(),
                g.script_start().map(|s| g.time() - s),
            )
        };
        if let Some(HandoverFault::SerialGarbage { at_s, bytes }) = opts.fault
            && !garbage_done
            && started.is_some_and(|s| s >= at_s)
        {
            // Odd bytes: never the preamble 0xFA.
            let noise: Vec<u8> = (0..bytes)
                .map(|i| (i as u8).wrapping_mul(37).wrapping_add(opts.seed as u8) | 0x01)
                .collect();
            emu.station.inject_garbage(&noise);
            garbage_done = true;
            if opts.progress {
                eprintln!("demo: {bytes} bytes of garbage on the serial line now");
            }
        }
        if let Some((at_s, for_s)) = unplug {
            if unplugged_at.is_none() && started.is_some_and(|s| s >= at_s) {
                // The linked pty closes (its link goes with it); an unlinked one takes its place.
                emu.station = spawn_station(None)?;
                unplugged_at = Some(Instant::now());
                if opts.progress {
                    eprintln!("demo: the MTw station's serial port disappears now");
                }
            }
            if !replugged
                && unplugged_at.is_some_and(|t| t.elapsed() >= Duration::from_secs_f64(for_s))
            {
                emu.station = spawn_station(Some(&station_link))?;
                replugged = true;
                if opts.progress {
                    eprintln!("demo: the MTw station's serial port is back");
                }
            }
        }
        let all_back = returned >= world_cfg.operator.objects.len()
            || phase == hil_tests::world::operator::HandoverPhase::Done;
        if all_back && done_at.is_none() {
            done_at = Some(Instant::now());
        }
        // Half a second after the last object is back with the operator, the planned stop.
        let finished = done_at.is_some_and(|t| t.elapsed() > Duration::from_millis(500));
        let too_long = started.is_some_and(|s| s > opts.seconds) || begin.elapsed() > cap;
        if finished || too_long {
            stop.store(true, Ordering::SeqCst);
        }
        if opts.progress
            && last_progress.elapsed() >= Duration::from_secs(5)
            && let Some(t) = truth
        {
            last_progress = Instant::now();
            eprintln!(
                "demo: t {:6.1} s  operator {:<15}  held {:<12}  TCP→hand {:6.1} mm {:5.1}°  returned {returned}/{}",
                t.time,
                format!("{:?}", t.phase),
                t.held
                    .and_then(|i| world_cfg.operator.objects.get(i))
                    .map_or("—", |o| o.name.as_str()),
                t.position_error * 1e3,
                t.orientation_error.to_degrees(),
                world_cfg.operator.objects.len(),
            );
        }
    }
    let run = runner
        .join()
        .map_err(|_| anyhow::anyhow!("the run thread panicked"))??;
    let reflexes = emu.franka.stats.reflexes.load(Ordering::Relaxed);
    let robot_tick = emu
        .franka
        .stats
        .tick_priority
        .lock()
        .ok()
        .and_then(|p| p.clone())
        .unwrap_or_else(|| "not started (no connection)".into());
    let garbage_sent = emu.station.garbage_sent();
    let (trace, events) = {
        let g = emu.world.lock();
        (g.trace().to_vec(), g.events().to_vec())
    };
    drop(emu);
    io.shutdown_timeout(Duration::from_millis(200));

    let truth_csv = opts.out.join("handover-world.csv");
    write_truth_csv(&truth_csv, &trace)?;
    let cycles = read_cycles(&run.capture_path)?;
    let mut figures = evaluate(&cycles, &events, &world_cfg, reflexes);
    figures.serial_garbage_sent = garbage_sent;
    if let Some(l) = run.serial_link {
        figures.serial_skipped_bytes = l.garbage_bytes;
        figures.serial_reconnects = l.reconnects;
    }
    let outcomes = outcomes(&params, &figures, &run, opts.fault);
    let plots = match opts.plot {
        Some(plot) => plot(&run.capture_path, &opts.out)?,
        None => Vec::new(),
    };
    Ok(HandoverDemoReport {
        figures,
        outcomes,
        stop_reason: run
            .stop_reason
            .map_or_else(|| "none".to_owned(), |r| format!("{r} ({})", r.code())),
        exit_code: run.exit_code(),
        run_summary: run.summary_text(),
        capture: run.capture_path,
        truth_csv,
        plots,
        events,
        wall_s: wall.elapsed().as_secs_f64(),
        clock: "wall",
        virtual_s: 0.0,
        harness_wall_s: 0.0,
        speed: 0.0,
        wires: std::collections::BTreeMap::new(),
        hand_recording: opts.hand_recording.as_ref().map(|r| r.report(&trace)),
        robot_tick,
    })
}

/// The demo's fault in virtual time.
fn virtual_fault(f: HandoverFault) -> crate::experiment::handover::lockstep::VirtualFault {
    use crate::experiment::handover::lockstep::VirtualFault as V;
    match f {
        HandoverFault::PacketLoss(p) => V::StateLoss(p),
        HandoverFault::CommandStall { after_ms, stall_ms } => {
            V::CommandStall { after_ms, stall_ms }
        }
        HandoverFault::SerialGarbage { at_s, bytes } => V::SerialGarbage { at_s, bytes },
        HandoverFault::ImuUnplug { at_s, for_s } => V::ImuUnplug { at_s, for_s },
    }
}

/// The demo in lock-step virtual time; see the module docs.
fn handover_virtual(
    opts: &HandoverDemoOptions,
    loaded: LoadedConfig,
    params: &HandoverParams,
    world_cfg: HandoverWorldConfig,
) -> Result<HandoverDemoReport> {
    // Wall time of the whole demo, for the speed figure only (not on the virtual path).
    let wall = Instant::now();
    let capture = opts.out.join("handover.mcap");
    let run = crate::experiment::handover::lockstep::run_virtual_handover(
        &crate::experiment::handover::lockstep::VirtualHandoverOptions {
            loaded,
            world: world_cfg.clone(),
            seed: opts.seed,
            capture_path: capture,
            seconds: opts.seconds,
            links: opts.links.clone().unwrap_or_default(),
            fault: opts.fault.map(virtual_fault),
            recover_for_s: None,
            progress: opts.progress,
        },
    )?;
    let truth_csv = opts.out.join("handover-world.csv");
    write_truth_csv(&truth_csv, &run.trace)?;
    let cycles = read_cycles(&run.report.capture_path)?;
    let mut figures = evaluate(&cycles, &run.events, &world_cfg, run.reflexes);
    figures.serial_garbage_sent = run.garbage_sent;
    figures.serial_skipped_bytes = run.serial.garbage_bytes;
    figures.serial_reconnects = run.serial.reconnects;
    let outcomes = outcomes(params, &figures, &run.report, opts.fault);
    let plots = match opts.plot {
        Some(plot) => plot(&run.report.capture_path, &opts.out)?,
        None => Vec::new(),
    };
    let wall_s = wall.elapsed().as_secs_f64();
    Ok(HandoverDemoReport {
        figures,
        outcomes,
        stop_reason: run
            .report
            .stop_reason
            .map_or_else(|| "none".to_owned(), |r| format!("{r} ({})", r.code())),
        exit_code: run.report.exit_code(),
        run_summary: run.report.summary_text(),
        capture: run.report.capture_path.clone(),
        truth_csv,
        plots,
        events: run.events,
        wall_s,
        clock: "virtual",
        virtual_s: run.virtual_s,
        harness_wall_s: run.wall_s,
        speed: run.virtual_s / run.wall_s.max(1e-9),
        wires: run.wires,
        hand_recording: opts.hand_recording.as_ref().map(|r| r.report(&run.trace)),
        robot_tick: "virtual clock".into(),
    })
}
