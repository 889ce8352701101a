//! `bridge run`: paper B's cooperative transport on a Sawyer, closed loop (this module), or
//! paper A's handover on a Franka ([`handover`], chosen by `[robot.franka]`).
//!
//! Threads (DESIGN.md "Threads and time"):
//! - a tokio runtime runs the Net F/T driver and the Sawyer client; each publishes its newest
//!   sample into a wait-free latest-value slot; a task sends the RT thread's commands;
//! - the RT thread (pinned, SCHED_FIFO, `mlockall` where the OS allows; refusals are logged and
//!   recorded in RunInfo) ticks on absolute deadlines, runs [`cycle::TransportLoop::step`] and
//!   pushes a record per cycle into the log ring;
//! - the capture thread drains the ring into MCAP ([`record::run_recorder`]).
//!
//! Ctrl-C / SIGTERM, the end of `--seconds` and every safety fault ramp the command to zero,
//! stop commanding (the robot holds) and end the run; the capture is then finalised.

pub mod cycle;
pub mod handover;
pub mod handover_cycle;
pub mod handover_record;
pub mod handover_replay;
pub mod record;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context as _, Result, bail};
use controllers::transport::TransportController;
use drivers::netft::{NetFtDriver, NetFtDriverConfig};
use drivers::sawyer::{SawyerClient, SawyerClientConfig};
use protocol::netft::rdt::StatusSeverity;

use crate::capture::{Capture, CaptureOptions, CaptureSummary, pb, wall_time};
use crate::config::{Config, LoadedConfig};
use crate::rt::{LoopSummary, Periodic, latest_value, log_ring, monotonic_ns};
use crate::safety::{RobotFlags, SafetyLimits, StopReason, Supervisor};
use cycle::{CycleIo, RobotSample, TransportLoop, VelocityCommand, WrenchSample};

/// Capacity of the log ring, in cycle records (≈ 160 s at 50 Hz).
pub const RING_CAPACITY: usize = 8192;

/// Exit code of a run ended by a safety fault.
pub const EXIT_SAFETY_STOP: u8 = 3;

/// Options of one run besides the configuration file.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Ramp down and end after this many seconds (default: until Ctrl-C).
    pub seconds: Option<f64>,
    /// Operator stop: set by Ctrl-C/SIGTERM, or by a test.
    pub stop: Arc<AtomicBool>,
    /// Install the Ctrl-C / SIGTERM handler.
    pub handle_signals: bool,
    /// Capture file or directory instead of `capture.path`.
    pub capture_path: Option<PathBuf>,
    /// The command line, for RunInfo.
    pub command_line: String,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            seconds: None,
            stop: Arc::new(AtomicBool::new(false)),
            handle_signals: true,
            capture_path: None,
            command_line: String::new(),
        }
    }
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// Cycles the RT loop ran.
    pub cycles: u64,
    /// RT timing.
    pub timing: LoopSummary,
    /// Why the run ended.
    pub stop_reason: Option<StopReason>,
    /// Monotonic time the stop was triggered (ns).
    pub stop_mono_ns: Option<u64>,
    /// Real-time requests the OS refused.
    pub rt_refusals: Vec<String>,
    /// The capture file.
    pub capture_path: PathBuf,
    /// Cycle records the capture thread wrote.
    pub captured_cycles: u64,
    /// Safety events recorded.
    pub safety_events: u64,
    /// Cycle records dropped because the ring was full.
    pub ring_drops: u64,
    /// Velocity commands the Sawyer task sent.
    pub commands_sent: u64,
    /// Raw frames recorded and dropped per device's wire tap.
    pub taps: Vec<record::TapReport>,
    /// The capture writer's summary.
    pub capture: CaptureSummary,
    /// The MTw station's serial-link counters (handover runs): frames, garbage bytes skipped
    /// while resynchronising, reconnects.
    pub serial_link: Option<drivers::xsens::driver::LinkStats>,
    /// The Net F/T CAN session's counters (runs with `transport = "can"`): timeouts, stale
    /// replies, expired requests, resyncs, the largest gap between samples.
    pub netft_can: Option<drivers::netft_can::session::CanSessionStats>,
}

impl RunReport {
    /// Process exit code: 0 after a planned or operator stop, [`EXIT_SAFETY_STOP`] after a fault.
    pub fn exit_code(&self) -> u8 {
        match self.stop_reason {
            Some(r) if r.is_fault() => EXIT_SAFETY_STOP,
            _ => 0,
        }
    }

    /// The short summary printed at the end.
    pub fn summary_text(&self) -> String {
        let t = &self.timing;
        let mut s = format!(
            "run finished: {}\n  cycles {} (captured {}, ring drops {}), deadline misses {}, missed periods {}\n  lateness p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs; compute p99 {:.1} µs\n  input age p50 {:.1} ms, max {:.1} ms\n  commands sent {}, safety events {}\n  capture {}",
            self.stop_reason.map_or_else(
                || "no stop recorded".to_owned(),
                |r| format!("{} ({})", r, r.code())
            ),
            self.cycles,
            self.captured_cycles,
            self.ring_drops,
            t.deadline_misses,
            t.missed_periods,
            t.lateness.p50_us,
            t.lateness.p99_us,
            t.lateness.p999_us,
            t.lateness.max_us,
            t.compute.p99_us,
            t.input_age.p50_us / 1000.0,
            t.input_age.max_us / 1000.0,
            self.commands_sent,
            self.safety_events,
            self.capture_path.display(),
        );
        for t in &self.taps {
            s.push_str(&format!(
                "\n  raw {}: rx {} tx {} frames, dropped {}{}",
                t.device,
                t.rx_frames,
                t.tx_frames,
                t.dropped,
                if t.truncated > 0 {
                    format!(", truncated {}", t.truncated)
                } else {
                    String::new()
                }
            ));
        }
        if let Some(c) = &self.netft_can {
            let g = &c.max_gap;
            s.push_str(&format!(
                "\n  netft can: samples {} ({} late), timeouts {}, expired {}, unsolicited {}, held {} ({:.1} ms in all), incomplete {}, slowest answer {:.1} ms\n  netft can: largest gap between samples {:.1} ms, request of one to arrival of the next (ended at {:.3} s: {} timeouts, {} late, {} expired, {} held for {:.1} ms)",
                c.samples,
                c.late_replies,
                c.timeouts,
                c.expired,
                c.unsolicited,
                c.held,
                c.held_ns as f64 / 1e6,
                c.incomplete,
                c.max_answer_ns as f64 / 1e6,
                g.ns as f64 / 1e6,
                g.end_ns as f64 / 1e9,
                g.timeouts,
                g.late_replies,
                g.expired,
                g.held,
                g.held_ns as f64 / 1e6,
            ));
        }
        if !self.rt_refusals.is_empty() {
            s.push_str("\n  REAL-TIME NOT GRANTED: ");
            s.push_str(&self.rt_refusals.join("; "));
        }
        s
    }
}

/// Keeps the calling (non-RT) thread off the RT core, so that drivers and capture never compete
/// with the loop. Best effort: does nothing when there is no other core or the OS refuses.
pub(crate) fn avoid_core(rt_cpu: Option<usize>) {
    let Some(rt_cpu) = rt_cpu else { return };
    let n = std::thread::available_parallelism().map_or(1, |n| n.get());
    if n < 2 || rt_cpu >= libc::CPU_SETSIZE as usize {
        return;
    }
    // SAFETY: cpu_set_t is plain data; CPU_SET/CPU_CLR stay below CPU_SETSIZE (checked above and
    // by the `min`); sched_setaffinity reads `set` only.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for cpu in 0..n.min(libc::CPU_SETSIZE as usize) {
            if cpu != rt_cpu {
                libc::CPU_SET(cpu, &mut set);
            }
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

/// Ctrl-C / SIGTERM set `stop` (the RT loop then stops the robot safely).
pub(crate) fn install_signal_handler(runtime: &tokio::runtime::Runtime, stop: Arc<AtomicBool>) {
    runtime.spawn(async move {
        let term = async {
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(mut s) => {
                    s.recv().await;
                }
                Err(_) => std::future::pending::<()>().await,
            }
        };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {},
            () = term => {},
        }
        eprintln!("stop requested: stopping the robot");
        stop.store(true, Ordering::SeqCst);
    });
}

pub(crate) fn wall_now_ns() -> u64 {
    drivers::clock::wall_ns()
}

pub(crate) fn capture_file(cfg: &Config, opts: &RunOptions) -> Result<PathBuf> {
    let p = opts.capture_path.as_ref().unwrap_or(&cfg.capture.path);
    let is_file = p.extension().is_some_and(|e| e == "mcap");
    let path = if is_file {
        p.clone()
    } else {
        p.join(format!("run-{}.mcap", wall_now_ns() / 1_000_000_000))
    };
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating capture directory {}", dir.display()))?;
    }
    Ok(path)
}

/// The runtime of the driver tasks, kept off the RT core.
pub(crate) fn io_runtime(rt_cpu: Option<usize>) -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("bridge-io")
        .on_thread_start(move || avoid_core(rt_cpu))
        .enable_all()
        .build()
        .context("starting the tokio runtime")
}

/// Warns about what the OS refused the RT thread, then opens the capture (RunInfo first) and
/// the recorder options for a loop of period `period_ns`. Returns the refusals too.
pub(crate) fn start_capture(
    loaded: &LoadedConfig,
    opts: &RunOptions,
    setup: &crate::rt::RtSetup,
    period_ns: u64,
) -> Result<(Vec<String>, PathBuf, Capture, record::RecorderOptions)> {
    let cfg = &loaded.config;
    let refusals = setup.refusals();
    for r in &refusals {
        tracing::warn!("REAL-TIME NOT GRANTED: {r}");
        eprintln!("WARNING: real-time not granted: {r}");
    }
    let capture_path = capture_file(cfg, opts)?;
    let run_info = pb::RunInfo {
        wall_time: Some(wall_time(wall_now_ns())),
        software_version: env!("CARGO_PKG_VERSION").to_owned(),
        config_toml: loaded.text.clone(),
        config_path: loaded.path.clone(),
        realtime_granted: setup.fully_granted(),
        realtime_refusals: refusals.clone(),
        command_line: opts.command_line.clone(),
        clock: "real".to_owned(),
        seed: 0,
    };
    let capture = Capture::create(
        &capture_path,
        &CaptureOptions {
            compress: cfg.capture.compress,
            ..CaptureOptions::default()
        },
        &run_info,
    )?;
    let rec_opts = record::RecorderOptions {
        channels: cfg.capture.channels.clone(),
        timing_every: Duration::from_secs_f64(cfg.capture.timing_every_s),
        wall_offset_ns: wall_now_ns() as i128 - monotonic_ns() as i128,
        period_ns,
    };
    Ok((refusals, capture_path, capture, rec_opts))
}

/// Size of each device's wire-tap ring (bytes; ≈ 30 s of RDT at 1 kHz).
pub const TAP_BYTES: usize = drivers::tap::DEFAULT_TAP_BYTES;

/// The drivers' ends of the wire taps recorded on `/raw/<device>/<rx|tx>`.
struct DeviceTaps {
    netft: drivers::tap::WireTap,
    sawyer: drivers::tap::WireTap,
}

/// Connected drivers and the tasks that feed the slots.
struct Devices {
    client: RobotLink,
    commands_sent: Arc<std::sync::atomic::AtomicU64>,
    /// The command sender thread: parked until the RT thread wakes it.
    sender: CommandSender,
    /// The Net F/T CAN driver's counters (`transport = "can"`).
    netft_can: Option<Arc<drivers::netft_can::CanStats>>,
}

/// The thread that sends the RT thread's velocity commands: it parks, and the RT thread's
/// [`crate::rt::Waker`] unparks it (no lock the RT thread could wait on); it then encodes and
/// sends the newest command through the client on the I/O runtime.
struct CommandSender {
    thread: std::thread::JoinHandle<()>,
    done: Arc<AtomicBool>,
}

impl CommandSender {
    fn waker(&self) -> crate::rt::Waker {
        crate::rt::Waker::new(self.thread.thread().clone())
    }

    fn stop(self) {
        self.done.store(true, Ordering::SeqCst);
        self.thread.thread().unpark();
        let _ = self.thread.join();
    }
}

async fn connect(
    cfg: &Config,
    netft_slot: crate::rt::SlotWriter<WrenchSample>,
    robot_slot: crate::rt::SlotWriter<RobotSample>,
    command_slot: crate::rt::SlotReader<VelocityCommand>,
    rt_cpu: Option<usize>,
    taps: DeviceTaps,
) -> Result<Devices> {
    // The drivers stamp with the system's one clock (drivers::clock), as the RT thread does.
    let Some(n) = &cfg.sensors.netft else {
        bail!("sensors.netft is required");
    };
    let netft_can = match n.transport {
        crate::config::NetFtTransport::Udp => {
            connect_netft_udp(n, netft_slot, taps.netft).await?;
            None
        }
        crate::config::NetFtTransport::Can => {
            Some(connect_netft_can(n, cfg.safety.netft_max_age_ms, netft_slot, taps.netft).await?)
        }
    };

    let Some(s) = cfg.sawyer() else {
        bail!("robot.sawyer is required");
    };
    let commands_sent = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let (client, sender) = match s.transport {
        crate::config::SawyerTransport::Udp => {
            let address = s
                .address
                .context("robot.sawyer.address is required with transport = \"udp\"")?;
            let mut scfg = SawyerClientConfig::new(address);
            scfg.local = s.local;
            scfg.command_timeout_s = Some(s.command_timeout_s);
            scfg.publish_rate_hz = Some(s.joint_state_rate_hz);
            let mut client = SawyerClient::connect_with_tap(scfg, Some(taps.sawyer))
                .await
                .with_context(|| format!("connecting to the Sawyer at {address}"))?;
            let status = client
                .wait_status(|_| true, Duration::from_secs(2))
                .await
                .with_context(|| {
                    format!("no robot state from the Sawyer at {address} within 2 s")
                })?;
            check_start_status(&status, s.enable_on_start)?;
            if !status.enabled {
                client.enable().await.context("enabling the robot")?;
                client
                    .wait_status(|s| s.enabled, Duration::from_secs(2))
                    .await
                    .context("the robot did not enable within 2 s")?;
            }
            let joints = client.joint_states();
            wait_first_joint_state(joints.clone()).await?;
            let client = Arc::new(client);
            let c = Arc::clone(&client);
            spawn_slot_task(joints, move || c.robot_status(), robot_slot);
            let c = Arc::clone(&client);
            let sender = spawn_command_sender(
                move |v| {
                    let c = Arc::clone(&c);
                    async move {
                        c.send_velocity(v)
                            .await
                            .map(drop)
                            .map_err(|e| e.to_string())
                    }
                },
                command_slot,
                rt_cpu,
                Arc::clone(&commands_sent),
            )?;
            (RobotLink::Udp(client), sender)
        }
        crate::config::SawyerTransport::Ros1 => {
            let master = s.master_uri.clone().unwrap_or_default();
            let mut rcfg = drivers::sawyer::SawyerRos1Config::new(
                &master,
                s.ros_ip.as_deref().unwrap_or_default(),
            );
            rcfg.bind = s.local.ip();
            rcfg.command_timeout_s = s.command_timeout_s;
            rcfg.publish_rate_hz = Some(u16::try_from(s.joint_state_rate_hz).unwrap_or(u16::MAX));
            rcfg.accepted_versions = s.accept_intera_versions.clone();
            let client =
                drivers::sawyer::SawyerRos1Client::connect_with_tap(rcfg, Some(taps.sawyer))
                    .await
                    .with_context(|| format!("connecting to the Sawyer's ROS master {master}"))?;
            let status = client.robot_status().unwrap_or_default();
            check_start_status(&status, s.enable_on_start)?;
            if !status.enabled {
                // Repeated until /robot/state confirms (5 s), as the SDK does.
                client.enable().await.context("enabling the robot")?;
            }
            let joints = client.joint_states();
            wait_first_joint_state(joints.clone()).await?;
            let client = Arc::new(client);
            let c = Arc::clone(&client);
            spawn_slot_task(joints, move || c.robot_status(), robot_slot);
            let c = Arc::clone(&client);
            let sender = spawn_command_sender(
                move |v| {
                    let c = Arc::clone(&c);
                    async move {
                        c.send_velocity(v)
                            .await
                            .map(drop)
                            .map_err(|e| e.to_string())
                    }
                },
                command_slot,
                rt_cpu,
                Arc::clone(&commands_sent),
            )?;
            (RobotLink::Ros1(client), sender)
        }
    };
    Ok(Devices {
        client,
        commands_sent,
        sender,
        netft_can,
    })
}

/// The robot client, kept alive for the run (either transport).
#[allow(dead_code)] // held for its Drop: the client's tasks end with it
enum RobotLink {
    Udp(Arc<SawyerClient>),
    Ros1(Arc<drivers::sawyer::SawyerRos1Client>),
}

fn check_start_status(status: &drivers::sawyer::RobotStatus, enable_on_start: bool) -> Result<()> {
    if status.stopped {
        bail!(
            "the robot's e-stop is asserted ({:?}, {:?}): release it and reset the robot, then run again",
            status.estop_button,
            status.estop_source
        );
    }
    if !status.enabled && !enable_on_start {
        bail!("the robot is disabled and robot.sawyer.enable_on_start is false");
    }
    Ok(())
}

async fn wait_first_joint_state(
    mut joints: tokio::sync::watch::Receiver<Option<drivers::sawyer::JointSample>>,
) -> Result<()> {
    tokio::time::timeout(Duration::from_secs(2), joints.wait_for(Option::is_some))
        .await
        .context("no joint state within 2 s")?
        .context("the Sawyer client ended")?;
    Ok(())
}

/// Publishes every joint state (with the robot's flags) into the RT thread's slot.
fn spawn_slot_task(
    mut joints: tokio::sync::watch::Receiver<Option<drivers::sawyer::JointSample>>,
    status: impl Fn() -> Option<drivers::sawyer::RobotStatus> + Send + 'static,
    mut robot_slot: crate::rt::SlotWriter<RobotSample>,
) {
    tokio::spawn(async move {
        loop {
            let Some(j) = *joints.borrow_and_update() else {
                if joints.changed().await.is_err() {
                    break;
                }
                continue;
            };
            let st = status().unwrap_or_default();
            robot_slot.publish(
                j.mono_ns,
                RobotSample {
                    q: j.position,
                    dq: j.velocity,
                    flags: RobotFlags {
                        enabled: st.enabled,
                        stopped: st.stopped,
                        error: st.error,
                    },
                },
            );
            if joints.changed().await.is_err() {
                break;
            }
        }
    });
}

/// The thread that sends each new command of the RT thread's slot: parked until the RT
/// thread's [`crate::rt::Waker`] unparks it, it serialises and awaits `send` on the I/O runtime
/// (off the RT core), so the RT side takes no lock and allocates nothing.
fn spawn_command_sender<F, Fut>(
    send: F,
    mut command_slot: crate::rt::SlotReader<VelocityCommand>,
    rt_cpu: Option<usize>,
    sent: Arc<std::sync::atomic::AtomicU64>,
) -> Result<CommandSender>
where
    F: Fn([f64; 7]) -> Fut + Send + 'static,
    Fut: std::future::Future<Output = Result<(), String>> + Send,
{
    let done = Arc::new(AtomicBool::new(false));
    let sender_done = Arc::clone(&done);
    let io = tokio::runtime::Handle::current();
    let thread = std::thread::Builder::new()
        .name("bridge-sawyer-tx".into())
        .spawn(move || {
            avoid_core(rt_cpu);
            let mut last_seq = 0;
            while !sender_done.load(Ordering::SeqCst) {
                std::thread::park();
                let c = *command_slot.latest();
                if c.seq != last_seq {
                    last_seq = c.seq;
                    match io.block_on(send(c.value.velocity)) {
                        Ok(()) => {
                            sent.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(e) => tracing::warn!("sending a velocity command: {e}"),
                    }
                }
            }
        })
        .context("spawning the Sawyer command sender")?;
    Ok(CommandSender { thread, done })
}

/// The Net F/T over RDT: connect, first sample, bias, then a task publishing every record.
async fn connect_netft_udp(
    n: &crate::config::NetFtConfig,
    mut netft_slot: crate::rt::SlotWriter<WrenchSample>,
    tap: drivers::tap::WireTap,
) -> Result<()> {
    let Some(address) = n.address else {
        bail!("sensors.netft.address is required with transport = \"udp\"");
    };
    let mut ncfg = NetFtDriverConfig::new(address);
    ncfg.rdt_port = n.rdt_port;
    ncfg.tcp_port = n.tcp_port;
    ncfg.http_port = n.http_port;
    ncfg.rdt_rate_hz = n.rate_hz;
    let mut netft = NetFtDriver::connect_with_tap(ncfg, Some(tap))
        .await
        .with_context(|| format!("connecting to the Net F/T at {address}"))?;
    tokio::time::timeout(Duration::from_secs(2), netft.next_sample())
        .await
        .context("no F/T sample within 2 s")?
        .context("reading the first F/T sample")?;
    if n.bias_on_start {
        netft.bias().context("biasing the F/T sensor")?;
        let _ = tokio::time::timeout(Duration::from_millis(200), netft.next_sample()).await;
    }
    tokio::spawn(async move {
        while let Ok(s) = netft.next_sample().await {
            netft_slot.publish(s.mono_ns, wrench_sample(&s.wrench, s.status));
        }
        tracing::warn!("Net F/T driver ended");
    });
    Ok(())
}

/// A wrench and its status word as the RT thread reads them (an error status stops the robot).
pub(crate) fn wrench_sample(
    w: &protocol::netft::Wrench,
    status: protocol::netft::StatusWord,
) -> WrenchSample {
    WrenchSample {
        wrench: w.to_array(),
        error_status: (status.severity() == StatusSeverity::Error).then_some(status.0),
    }
}

/// The Net F/T over CAN: open the interface, the calibration (from the file or READCALINFO),
/// first sample, the device's bias, then a task polling short data at `poll_hz`. Samples are
/// stamped with their request's send time, so the RT thread's F/T age budget (`budget_ms`)
/// sees how old a late reply's data may be, and turns a silent bus into a safe stop; the
/// session's horizon comes from that budget ([`crate::config::NetFtCanConfig::horizon_ms`]).
/// Returns the driver's counters.
async fn connect_netft_can(
    n: &crate::config::NetFtConfig,
    budget_ms: f64,
    mut netft_slot: crate::rt::SlotWriter<WrenchSample>,
    tap: drivers::tap::WireTap,
) -> Result<Arc<drivers::netft_can::CanStats>> {
    use drivers::netft_can::NetftCanDriver;
    use protocol::netft::can::CanSample;
    let Some(c) = &n.can else {
        bail!("transport = \"can\" needs [sensors.netft.can]");
    };
    let (cal, scale_factors) = match (c.calibration(), n.address) {
        (Some(cal), _) => cal,
        (None, Some(ip)) => {
            let addr = std::net::SocketAddr::new(ip, n.tcp_port);
            let info = drivers::netft::driver::read_calinfo_tcp(addr, Duration::from_secs(2))
                .await
                .with_context(|| format!("reading the calibration (READCALINFO) from {addr}"))?;
            let cal = protocol::netft::Calibration::from_calinfo(&info)
                .context("the sensor's calibration")?;
            (cal, info.scale_factors)
        }
        (None, None) => bail!("sensors.netft.can: no calibration and no address"),
    };
    let timeout = Duration::from_secs_f64(c.reply_timeout_ms / 1000.0);
    let horizon = Duration::from_secs_f64(c.horizon_ms(budget_ms).max(c.reply_timeout_ms) / 1000.0);
    let driver = NetftCanDriver::open_with_tap(&c.interface, c.base_id, timeout, Some(tap))
        .with_context(|| {
            format!(
                "opening {} for the Net F/T (is the interface up? `ip link set {} up type can bitrate …`)",
                c.interface, c.interface
            )
        })?
        .with_horizon(horizon);
    let first = async {
        loop {
            match driver.read_short().await {
                Ok(r) => break Ok(r),
                Err(drivers::netft_can::NetftCanError::Timeout { .. }) => continue,
                Err(e) => break Err(e),
            }
        }
    };
    tokio::time::timeout(Duration::from_secs(2), first)
        .await
        .with_context(|| {
            format!(
                "no F/T reply on {} (base id {:#x}) within 2 s",
                c.interface, c.base_id
            )
        })?
        .context("reading the first F/T sample over CAN")?;
    if n.bias_on_start {
        driver.bias().await.context("biasing the F/T sensor")?;
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let period = Duration::from_secs_f64(1.0 / f64::from(c.poll_hz));
    let stats = driver.stats();
    let counters = Arc::clone(&stats);
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(period);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut last_warning: Option<tokio::time::Instant> = None;
        loop {
            tick.tick().await;
            match driver.read_short().await {
                Ok(r) => {
                    if let CanSample::Short(short) = r.sample {
                        // The 16-bit status is the upper half of the status word (inferred).
                        netft_slot.publish(
                            r.requested_ns,
                            wrench_sample(
                                &cal.counts16_wrench(&short.counts, &scale_factors),
                                protocol::netft::StatusWord::from_upper_half(short.status),
                            ),
                        );
                    }
                }
                Err(e) => {
                    // Logged at most once a second; counted in the driver's stats.
                    if last_warning.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
                        last_warning = Some(tokio::time::Instant::now());
                        tracing::warn!(
                            timeouts = stats.timeouts.load(Ordering::Relaxed),
                            "Net F/T over CAN: {e}"
                        );
                    }
                    if matches!(e, drivers::netft_can::NetftCanError::Io { .. }) {
                        tokio::time::sleep(Duration::from_millis(100)).await;
                    }
                }
            }
        }
    });
    Ok(counters)
}

/// Runs the experiment described by `loaded` until a stop: paper B's transport on a Sawyer
/// (see the module docs) or paper A's handover on a Franka ([`handover::run_handover`]).
pub fn run(loaded: &LoadedConfig, opts: RunOptions) -> Result<RunReport> {
    let cfg = &loaded.config;
    if let Some(s) = opts.seconds
        && !(s.is_finite() && s > 0.0)
    {
        bail!("--seconds must be a positive number, got {s}");
    }
    if cfg.franka().is_some() {
        return handover::run_handover(loaded, opts);
    }
    let period_ns = cfg.period_ns();
    let rt_cpu = cfg.realtime.cpu;
    let runtime = io_runtime(rt_cpu)?;

    let (netft_w, netft_r) = latest_value::<WrenchSample>();
    let (robot_w, robot_r) = latest_value::<RobotSample>();
    let (command_w, command_r) = latest_value::<VelocityCommand>();
    let (netft_tap, netft_tap_r) = drivers::tap::wire_tap("netft", TAP_BYTES);
    let (sawyer_tap, sawyer_tap_r) = drivers::tap::wire_tap("sawyer", TAP_BYTES);
    let devices = runtime.block_on(connect(
        cfg,
        netft_w,
        robot_w,
        command_r,
        rt_cpu,
        DeviceTaps {
            netft: netft_tap,
            sawyer: sawyer_tap,
        },
    ))?;

    if opts.handle_signals {
        install_signal_handler(&runtime, Arc::clone(&opts.stop));
    }

    let (log_w, log_r) = log_ring(RING_CAPACITY);
    let mut io = CycleIo {
        netft: netft_r,
        robot: robot_r,
        command: command_w,
        command_ready: devices.sender.waker(),
        log: log_w,
        operator_stop: Arc::clone(&opts.stop),
    };
    let limits = SafetyLimits::from_config(&cfg.safety, period_ns);
    let controller = TransportController::new(*cfg.transport());
    let seconds = opts.seconds;
    let (setup_tx, setup_rx) = std::sync::mpsc::channel();
    let rt_thread = crate::rt::spawn("bridge-rt", cfg.rt_config(), move |setup| {
        let _ = setup_tx.send(setup);
        let mut timer = Periodic::new(Duration::from_nanos(period_ns));
        let end = seconds.map(|s| monotonic_ns() + (s.max(0.0) * 1e9) as u64);
        let mut lp = TransportLoop::new(controller, Supervisor::new(limits), period_ns, end);
        let mut stop_at = None;
        loop {
            let wake = timer.wait();
            let out = lp.step(&mut io, wake);
            if out.triggered.is_some() {
                stop_at = Some(monotonic_ns());
            }
            if out.stopped {
                break;
            }
        }
        (lp.cycles(), lp.stats().summary(), lp.stop_reason(), stop_at)
    })
    .context("spawning the RT thread")?;
    let setup = setup_rx
        .recv()
        .context("the RT thread ended before reporting its set-up")?;
    let (refusals, capture_path, capture, rec_opts) =
        start_capture(loaded, &opts, &setup, period_ns)?;
    let ramp_s = cfg.safety.ramp_down_s;
    let recorder = std::thread::Builder::new()
        .name("bridge-capture".into())
        .spawn(move || {
            avoid_core(rt_cpu);
            record::run_recorder(
                capture,
                log_r,
                rec_opts,
                ramp_s,
                vec![netft_tap_r, sawyer_tap_r],
            )
        })
        .context("spawning the capture thread")?;

    let rt_result = rt_thread.join();
    let rec_result = recorder.join();
    // Let the last command (the zero) leave before the tasks go.
    runtime.block_on(async { tokio::time::sleep(Duration::from_millis(20)).await });
    devices.sender.stop();
    let commands_sent = devices.commands_sent.load(Ordering::Relaxed);
    let netft_can = devices.netft_can.as_ref().map(|c| c.session());
    drop(devices.client);
    runtime.shutdown_timeout(Duration::from_millis(200));
    let (cycles, timing, stop_reason, stop_mono_ns) = rt_result.map_err(|_| {
        anyhow::anyhow!("the RT thread panicked: the robot holds after its command timeout")
    })?;
    let rec = rec_result
        .map_err(|_| anyhow::anyhow!("the capture thread panicked"))?
        .context("writing the capture")?;
    if let Some(r) = stop_reason
        && r.is_fault()
    {
        tracing::error!(reason = r.code(), "SAFE STOP: {r}");
        eprintln!("SAFE STOP: {r} — the robot holds; start a new `bridge run` to continue");
    }
    Ok(RunReport {
        cycles,
        timing,
        stop_reason,
        stop_mono_ns,
        rt_refusals: refusals,
        capture_path,
        captured_cycles: rec.cycles,
        safety_events: rec.safety_events,
        ring_drops: rec.ring_drops,
        commands_sent,
        taps: rec.taps,
        capture: rec.capture,
        serial_link: None,
        netft_can,
    })
}

/// Loads `path` and runs it (the `bridge run` command).
pub fn run_file(path: &Path, opts: RunOptions) -> Result<RunReport> {
    let loaded = crate::config::load(path)?;
    run(&loaded, opts)
}
