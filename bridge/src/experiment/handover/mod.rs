//! `bridge run` with `[robot.franka]`: paper A's handover closed loop on a Franka Panda over
//! FCI, with the operator's hand orientation from an Xsens MTw Awinda station.
//!
//! Threads:
//! - a tokio runtime runs the Awinda station driver with the orientation pipeline (VQF per MTw,
//!   paper A eq. 18 calibration) and publishes the hand's newest orientation into a wait-free
//!   latest-value slot; a second task drives the Franka Hand when the controller asks for a
//!   grasp or an opening (requests and results through wait-free slots as well);
//! - the RT thread (pinned, SCHED_FIFO, `mlockall` where allowed) owns the FCI torque-control
//!   motion: each robot state (1 kHz) → [`HandoverLoop::step`] → torques echoing its
//!   `message_id`; the robot's state stream is the clock;
//! - the capture thread drains the log ring into MCAP ([`run_handover_recorder`]).
//!
//! Calibration (eq. 18): before the motion starts, the first `sensors.mtw.calibration_samples`
//! live samples of the hand MTw are taken while the operator holds the calibration pose (the
//! hand frame then is `controller.handover.r_calib` in the base frame); the orientation at the
//! last of them becomes the reference the angles (α, β, γ) are measured from.
//!
//! Stops: Ctrl-C, the end of `--seconds` and every fault switch to joint damping
//! (`τ = −K_d q̇`, held to the torque-rate limit) until the joints rest or a timeout, then the
//! motion is finished (the robot idles). A stale hand orientation first HOLDS the handover.

use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context as _, Result, bail};
use controllers::handover::{
    GripperFeedback, GripperRequest, GripperResult, HandoverController, HandoverParams,
};
use drivers::franka::gripper_client::Gripper;
use drivers::franka::rate_limit::TorqueShaping;
use drivers::franka::{Client, ClientConfig, ClientError};
use drivers::xsens::driver::{StationDriver, StationDriverConfig, StationEvent};
use drivers::xsens::orientation::{AwindaPipeline, OrientationConfig};
use protocol::fci::RobotMode;

pub mod cycle;
pub mod demo;
pub mod lockstep;
pub mod record;
pub mod replay;

use super::runtime::{
    RING_CAPACITY, RunOptions, RunReport, avoid_core, install_signal_handler, io_runtime,
    start_capture,
};
use crate::config::{Config, FrankaConfig, HandoverSetup, LoadedConfig, MtwConfig};
use crate::rt::{SlotReader, SlotWriter, latest_value, log_ring, monotonic_ns};
use crate::safety::StopReason;
use crate::safety::franka::{FrankaLimits, FrankaSupervisor};
use cycle::{GripperCommand, HandSample, HandoverIo, HandoverLoop, MAX_MTWS, MtwOrientation};
use record::run_handover_recorder;

/// The orientation pipeline's settings for the run.
pub(crate) fn orientation_config(m: &MtwConfig, params: &HandoverParams) -> OrientationConfig {
    OrientationConfig {
        use_magnetometer: m.use_magnetometer,
        hand_in_base_at_calibration: params.r_calib,
        ..OrientationConfig::default()
    }
}

/// Size of the Franka wire-tap ring (bytes; ≈ 3 s of v5 states and commands at 1 kHz, so a
/// capture thread held off the CPU for seconds loses no frame).
const FRANKA_TAP_BYTES: usize = 4 * drivers::tap::DEFAULT_TAP_BYTES;

/// The hand-orientation pipeline of the station's events, free of I/O: AwindaPipeline (VQF per
/// MTw) → eq. 18 calibration on the first `calibration_samples` hand samples after each
/// `Measuring` → the [`HandSample`] to publish. Used by the station task and by the virtual-time
/// harness alike.
#[derive(Debug)]
pub struct HandTracker {
    calibration_samples: u32,
    orientation: OrientationConfig,
    pipe: Option<AwindaPipeline>,
    hand_id: Option<u32>,
    taken: u32,
    calibrated: bool,
    sample: HandSample,
}

/// What one station event did to the hand orientation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HandUpdate {
    /// A calibrated hand sample to publish (stamped `hand.t_ns`).
    pub publish: Option<HandSample>,
    /// The hand MTw finished its calibration with this event.
    pub calibrated: Option<u32>,
}

impl HandTracker {
    /// A tracker for the MTw settings `m` (hand id, calibration samples).
    pub fn new(m: &MtwConfig, orientation: OrientationConfig) -> Self {
        Self {
            calibration_samples: m.calibration_samples,
            orientation,
            pipe: None,
            hand_id: m.hand_device_id,
            taken: 0,
            calibrated: false,
            sample: HandSample::default(),
        }
    }

    /// Whether the hand MTw is calibrated in the current measurement session.
    pub fn is_calibrated(&self) -> bool {
        self.calibrated
    }

    /// Handles one station event received at `now_ns`.
    pub fn on_event(&mut self, event: &StationEvent, now_ns: u64) -> HandUpdate {
        let mut out = HandUpdate::default();
        match event {
            StationEvent::Measuring { update_rate } => {
                tracing::info!("MTw station measuring at {update_rate} Hz");
                if self.calibrated || self.pipe.is_some() {
                    eprintln!(
                        "MTw station reconnected: calibrating again, hold the calibration pose"
                    );
                } else {
                    eprintln!(
                        "calibration (paper A eq. 18): hold the hand still in the calibration pose ({} samples)",
                        self.calibration_samples
                    );
                }
                self.pipe = Some(AwindaPipeline::new(*update_rate, self.orientation));
                self.taken = 0;
                self.calibrated = false;
            }
            StationEvent::Data(data) => {
                let Some(p) = self.pipe.as_mut() else {
                    return out;
                };
                for est in p.push(data) {
                    let id = *self.hand_id.get_or_insert(est.device_id);
                    let entry = MtwOrientation {
                        device_id: est.device_id,
                        frame: est.frame,
                        t_ns: now_ns,
                        quaternion: est.quaternion,
                        euler_rad: est.euler_deg.map_or([0.0; 3], |e| e.map(f64::to_radians)),
                    };
                    let sample = &mut self.sample;
                    let n = sample.count.min(MAX_MTWS);
                    match sample
                        .mtws
                        .iter()
                        .take(n)
                        .position(|x| x.device_id == est.device_id)
                    {
                        Some(i) => sample.mtws[i] = entry,
                        None if n < MAX_MTWS => {
                            sample.mtws[n] = entry;
                            sample.count = n + 1;
                        }
                        None => {}
                    }
                    if est.device_id != id {
                        continue;
                    }
                    if !self.calibrated {
                        self.taken += 1;
                        if self.taken >= self.calibration_samples {
                            p.calibrate();
                            self.calibrated = true;
                            eprintln!("calibration done: following MTw 0x{id:08X}");
                        }
                        continue;
                    }
                    if est.euler_deg.is_none() {
                        continue;
                    }
                    sample.hand = entry;
                    out.publish = Some(*sample);
                    out.calibrated.get_or_insert(id);
                }
            }
            StationEvent::Disconnected { reason } => {
                tracing::warn!("MTw station disconnected: {reason}");
                self.pipe = None;
            }
            other => tracing::info!("MTw station: {other:?}"),
        }
        out
    }
}

/// The station task: StationDriver → [`HandTracker`] → hand slot. `calibrated` fires once the
/// first calibrated hand sample is published, or with the driver's reason when it gave up at
/// `sensors.mtw.start_timeout_s`.
async fn mtw_task(
    m: MtwConfig,
    orientation: OrientationConfig,
    mut hand_slot: SlotWriter<HandSample>,
    calibrated: tokio::sync::oneshot::Sender<Result<u32, String>>,
    tap: drivers::tap::WireTap,
    link_stats: Arc<std::sync::Mutex<drivers::xsens::driver::LinkStats>>,
) {
    let mut dcfg = StationDriverConfig::new(m.port.clone());
    dcfg.baud = m.baud;
    dcfg.channel = m.channel;
    dcfg.mtws = m.mtws;
    dcfg.join_timeout = Duration::from_secs_f64(m.join_timeout_s);
    dcfg.update_rate = m.rate_hz;
    dcfg.timing.start_timeout =
        (m.start_timeout_s > 0.0).then(|| Duration::from_secs_f64(m.start_timeout_s.min(1e6)));
    let mut driver = StationDriver::spawn_with_tap(dcfg, Some(tap));
    let mut tracker = HandTracker::new(&m, orientation);
    let mut calibrated = Some(calibrated);
    let mut measured = false;
    while let Some(event) = driver.next().await {
        if let Ok(mut l) = link_stats.lock() {
            *l = driver.stats();
        }
        if matches!(event, StationEvent::Stopped) {
            break;
        }
        measured |= matches!(event, StationEvent::Measuring { .. });
        if let StationEvent::Disconnected { reason } = &event {
            if reason.starts_with(drivers::xsens::driver::START_TIMEOUT_REASON) {
                if let Some(tx) = calibrated.take() {
                    let _ = tx.send(Err(reason.clone()));
                }
                break;
            }
            // Before the first session the driver has said once what is wrong with the port.
            if !measured {
                continue;
            }
        }
        let u = tracker.on_event(&event, monotonic_ns());
        if let Some(s) = u.publish {
            hand_slot.publish(s.hand.t_ns, s);
            if let Some(tx) = calibrated.take() {
                let _ = tx.send(Ok(s.hand.device_id));
            }
        }
    }
}

/// How often the gripper task looks for a new command in its slot (the RT thread only writes
/// the wait-free slot: no wake-up, no lock). A grasp takes ≥ 0.2 s, so 5 ms adds nothing (and
/// keeps a 1 kHz timer off the I/O runtime).
const GRIPPER_POLL: Duration = Duration::from_millis(5);

/// The gripper task: executes each new command of the controller, reports its result.
async fn gripper_task(
    gripper: Gripper,
    mut commands: SlotReader<GripperCommand>,
    mut results: SlotWriter<GripperFeedback>,
) {
    let mut last_slot_seq = 0;
    let mut poll = tokio::time::interval(GRIPPER_POLL);
    poll.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        poll.tick().await;
        let c = *commands.latest();
        if c.seq == last_slot_seq {
            continue;
        }
        last_slot_seq = c.seq;
        let Some(request) = c.value.request else {
            continue;
        };
        let r = match request {
            GripperRequest::Grasp {
                width,
                speed,
                force,
                epsilon,
            } => gripper.grasp(width, speed, force, epsilon, epsilon).await,
            GripperRequest::Open { width, speed } => gripper.move_to(width, speed).await,
            GripperRequest::None => continue,
        };
        let result = match r {
            Ok(true) => GripperResult::Success,
            Ok(false) => GripperResult::Failure,
            Err(e) => {
                tracing::warn!("gripper command {}: {e}", c.value.seq);
                GripperResult::Failure
            }
        };
        results.publish(
            monotonic_ns(),
            GripperFeedback {
                seq: c.value.seq,
                result,
            },
        );
    }
}

/// `host:1338` of the robot's address, or the configured gripper address.
fn gripper_address(f: &FrankaConfig) -> String {
    if let Some(a) = &f.gripper_address {
        return a.clone();
    }
    let host = match f.address.parse::<std::net::SocketAddr>() {
        Ok(sa) => sa.ip().to_string(),
        Err(_) => f
            .address
            .rsplit_once(':')
            .map_or(f.address.as_str(), |(h, _)| h)
            .to_owned(),
    };
    format!("{host}:1338")
}

/// What the RT thread reports at its end.
struct RtEnd {
    cycles: u64,
    timing: crate::rt::LoopSummary,
    stop_reason: Option<StopReason>,
    stop_mono_ns: Option<u64>,
    commands_sent: u64,
    finish: Result<(), String>,
}

/// Runs the handover described by `loaded` until a stop; see the module docs.
pub fn run_handover(
    loaded: &LoadedConfig,
    setup: HandoverSetup<'_>,
    opts: RunOptions,
) -> Result<RunReport> {
    opts.check()?;
    let cfg: &Config = &loaded.config;
    let (f, params, m) = (setup.franka, setup.params, setup.mtw);
    let rt_cpu = cfg.realtime.cpu;
    let runtime = io_runtime(rt_cpu)?;

    // The hand orientation, calibrated before anything moves.
    let (hand_w, hand_r) = latest_value::<HandSample>();
    let (cal_tx, cal_rx) = tokio::sync::oneshot::channel();
    let (mtw_tap, mtw_tap_r) = drivers::tap::wire_tap("mtw", super::runtime::TAP_BYTES);
    let (franka_tap, franka_tap_r) = drivers::tap::wire_tap("franka", FRANKA_TAP_BYTES);
    let link_stats = Arc::new(std::sync::Mutex::new(
        drivers::xsens::driver::LinkStats::default(),
    ));
    runtime.spawn(mtw_task(
        m.clone(),
        orientation_config(m, params),
        hand_w,
        cal_tx,
        mtw_tap,
        Arc::clone(&link_stats),
    ));
    // The driver gives up at the start timeout; this bounds a station that measures but never
    // calibrates (0: keep waiting).
    let wait = (m.start_timeout_s > 0.0)
        .then(|| Duration::from_secs_f64(m.start_timeout_s.min(1e6) + m.join_timeout_s + 10.0));
    let hand_id = runtime
        .block_on(async {
            match wait {
                Some(w) => tokio::time::timeout(w, cal_rx).await,
                None => Ok(cal_rx.await),
            }
        })
        .map_err(|_| {
            let wait = wait.unwrap_or_default();
            // A missing port is the usual cause: say so, with what to check.
            let why = if std::path::Path::new(&m.port).exists() {
                String::new()
            } else {
                format!(
                    ": {}",
                    drivers::xsens::driver::port_help(&m.port, "missing")
                )
            };
            anyhow::anyhow!(
                "no calibrated hand orientation from the MTw station on {} within {:.0} s{why}",
                m.port,
                wait.as_secs_f64()
            )
        })?
        .context("the MTw task ended")?
        .map_err(|reason| anyhow::anyhow!("MTw station on {}: {reason}", m.port))?;
    tracing::info!("hand MTw 0x{hand_id:08X} calibrated");

    // The Franka Hand.
    let (gcmd_w, gcmd_r) = latest_value::<GripperCommand>();
    let (gres_w, gres_r) = latest_value::<GripperFeedback>();
    if f.gripper {
        let addr = gripper_address(f);
        let gripper = runtime
            .block_on(Gripper::connect(&addr))
            .with_context(|| format!("connecting to the Franka Hand at {addr}"))?;
        runtime.spawn(gripper_task(gripper, gcmd_r, gres_w));
    }

    // The arm.
    let ccfg = ClientConfig {
        version: f.version.into(),
        udp_timeout: Duration::from_secs_f64(f.udp_timeout_ms / 1000.0),
        shaping: TorqueShaping {
            limit_rate: f.rate_limit,
            cutoff_frequency: f.cutoff_frequency_hz,
        },
        ..ClientConfig::default()
    };
    let mut client = Client::connect_with_tap(&f.address, ccfg, Some(franka_tap))
        .with_context(|| format!("connecting to the Franka at {}", f.address))?;
    let mode = client.state().robot_mode;
    if mode != RobotMode::Idle {
        bail!(
            "the robot is not idle (robot_mode {mode:?}): release the user stop, recover errors in Desk, then run again"
        );
    }

    if opts.handle_signals {
        install_signal_handler(&runtime, Arc::clone(&opts.stop));
    }
    let (log_w, log_r) = log_ring(RING_CAPACITY);
    let mut io = HandoverIo {
        hand: hand_r,
        gripper_command: gcmd_w,
        gripper_result: gres_r,
        log: log_w,
        operator_stop: Arc::clone(&opts.stop),
    };
    let limits = FrankaLimits::from_config(&cfg.safety);
    let controller = HandoverController::new(params.clone());
    let seconds = opts.seconds;
    let udp_timeout_ns = (f.udp_timeout_ms * 1e6) as u64;
    let (setup_tx, setup_rx) = std::sync::mpsc::channel();
    let rt_thread = crate::rt::spawn("bridge-rt", cfg.rt_config(), move |setup| {
        let _ = setup_tx.send(setup);
        let mut lp = HandoverLoop::new(controller, FrankaSupervisor::new(limits), None);
        let mut stop_at = None;
        let finish = run_motion(
            &mut client,
            &mut lp,
            &mut io,
            seconds,
            udp_timeout_ns,
            &mut stop_at,
        );
        RtEnd {
            cycles: lp.cycles(),
            timing: lp.stats().summary(),
            stop_reason: lp.stop_reason(),
            stop_mono_ns: stop_at,
            commands_sent: client.stats().commands_sent,
            finish,
        }
    })
    .context("spawning the RT thread")?;
    let setup = setup_rx
        .recv()
        .context("the RT thread ended before reporting its set-up")?;
    let (refusals, capture_path, capture, rec_opts) =
        start_capture(loaded, &opts, &setup, cycle::FRANKA_PERIOD_NS)?;
    let hold_ms = cfg.safety.imu_max_age_ms;
    let ee_frame = params.ee_frame;
    let recorder = std::thread::Builder::new()
        .name("bridge-capture".into())
        .spawn(move || {
            avoid_core(rt_cpu);
            run_handover_recorder(
                capture,
                log_r,
                rec_opts,
                hold_ms,
                vec![franka_tap_r, mtw_tap_r],
                ee_frame,
            )
        })
        .context("spawning the capture thread")?;

    let rt_result = rt_thread.join();
    let rec_result = recorder.join();
    runtime.shutdown_timeout(Duration::from_millis(200));
    let end = rt_result.map_err(|_| {
        anyhow::anyhow!("the RT thread panicked: the robot stops by its own reflex")
    })?;
    let rec = rec_result
        .map_err(|_| anyhow::anyhow!("the capture thread panicked"))?
        .context("writing the capture")?;
    if let Err(e) = &end.finish {
        tracing::error!("finishing the motion: {e}");
        eprintln!("WARNING: the motion did not finish cleanly: {e}");
    }
    if let Some(r) = end.stop_reason
        && r.is_fault()
    {
        tracing::error!(reason = r.code(), "SAFE STOP: {r}");
        eprintln!(
            "SAFE STOP: {r} — joints damped to rest, motion finished, the robot idles; start a new `bridge run` to continue"
        );
    }
    Ok(RunReport {
        cycles: end.cycles,
        timing: end.timing,
        stop_reason: end.stop_reason,
        stop_mono_ns: end.stop_mono_ns,
        rt_refusals: refusals,
        capture_path,
        captured_cycles: rec.cycles,
        safety_events: rec.safety_events,
        ring_drops: rec.ring_drops,
        commands_sent: end.commands_sent,
        taps: rec.taps,
        capture: rec.capture,
        serial_link: Some(*link_stats.lock().unwrap_or_else(|p| p.into_inner())),
        netft_can: None,
    })
}

/// The torque-control motion on the RT thread: states in, torques out, until the supervisor
/// finishes the motion (then `TorqueControl::finish`) or the robot ends it.
fn run_motion(
    client: &mut Client,
    lp: &mut HandoverLoop,
    io: &mut HandoverIo,
    seconds: Option<f64>,
    udp_timeout_ns: u64,
    stop_at: &mut Option<u64>,
) -> Result<(), String> {
    let mut tc = match client.start_torque_control() {
        Ok(tc) => tc,
        Err(e) => {
            // The robot refused or aborted the motion before the first cycle: a fault (exit 3).
            let reason = match &e {
                ClientError::MotionAborted { .. } => StopReason::RobotReflex {
                    code: client.state().robot_mode.code(),
                },
                _ => StopReason::RobotError,
            };
            io.robot_stopped(lp, reason, monotonic_ns());
            stop_at.get_or_insert(monotonic_ns());
            return Err(format!("starting torque control: {e}"));
        }
    };
    if let Some(s) = seconds {
        lp.set_end_of_run(monotonic_ns() + (s * 1e9) as u64);
    }
    loop {
        let state = match tc.recv_state() {
            Ok(s) => s,
            Err(e) => {
                let code = tc.state().robot_mode.code();
                let reason = match &e {
                    ClientError::MotionAborted { .. } => StopReason::RobotReflex { code },
                    // No state within the UDP timeout (or the socket failed).
                    _ => StopReason::StaleInput {
                        input: crate::safety::Input::RobotState,
                        age_ns: udp_timeout_ns,
                        budget_ns: udp_timeout_ns,
                    },
                };
                io.robot_stopped(lp, reason, monotonic_ns());
                stop_at.get_or_insert(monotonic_ns());
                return Err(format!("the robot ended the motion: {e}"));
            }
        };
        let now = monotonic_ns();
        let step = io.cycle(lp, state, now);
        if step.triggered.is_some() {
            stop_at.get_or_insert(now);
        }
        if step.finish {
            return tc.finish().map_err(|e| format!("finishing: {e}"));
        }
        if let Err(e) = tc.send_torques(&step.tau) {
            return Err(format!("sending torques: {e}"));
        }
    }
}
