//! `bridge run` of paper B's cooperative transport on a Sawyer, closed loop.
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
pub mod demo;
pub mod lockstep;
pub mod record;
pub mod replay;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context as _, Result, bail};
use controllers::transport::TransportController;
use drivers::netft::{NetFtDriver, NetFtDriverConfig};
use drivers::sawyer::{SawyerClient, SawyerClientConfig};
use protocol::netft::rdt::StatusSeverity;

use super::runtime::{
    RING_CAPACITY, RunOptions, RunReport, TAP_BYTES, avoid_core, install_signal_handler,
    io_runtime, start_capture,
};
use crate::config::{Config, LoadedConfig, TransportSetup};
use crate::rt::{Periodic, latest_value, log_ring, monotonic_ns};
use crate::safety::sawyer::{RobotFlags, SawyerLimits, SawyerSupervisor};
use cycle::{CycleIo, RobotSample, TransportLoop, VelocityCommand, WrenchSample};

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
            let client = Arc::new(client);
            let sender = start_robot_tasks(
                Arc::clone(&client),
                robot_slot,
                command_slot,
                rt_cpu,
                Arc::clone(&commands_sent),
            )
            .await?;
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
            let client = Arc::new(client);
            let sender = start_robot_tasks(
                Arc::clone(&client),
                robot_slot,
                command_slot,
                rt_cpu,
                Arc::clone(&commands_sent),
            )
            .await?;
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

/// What the transport needs of a Sawyer client, over UDP or over ROS 1.
trait SawyerLink: Send + Sync + 'static {
    fn joint_states(&self) -> tokio::sync::watch::Receiver<Option<drivers::sawyer::JointSample>>;
    fn robot_status(&self) -> Option<drivers::sawyer::RobotStatus>;
    fn send_command(
        &self,
        velocity: [f64; 7],
    ) -> impl std::future::Future<Output = Result<(), String>> + Send;
}

impl SawyerLink for SawyerClient {
    fn joint_states(&self) -> tokio::sync::watch::Receiver<Option<drivers::sawyer::JointSample>> {
        SawyerClient::joint_states(self)
    }
    fn robot_status(&self) -> Option<drivers::sawyer::RobotStatus> {
        SawyerClient::robot_status(self)
    }
    async fn send_command(&self, velocity: [f64; 7]) -> Result<(), String> {
        self.send_velocity(velocity)
            .await
            .map(drop)
            .map_err(|e| e.to_string())
    }
}

impl SawyerLink for drivers::sawyer::SawyerRos1Client {
    fn joint_states(&self) -> tokio::sync::watch::Receiver<Option<drivers::sawyer::JointSample>> {
        drivers::sawyer::SawyerRos1Client::joint_states(self)
    }
    fn robot_status(&self) -> Option<drivers::sawyer::RobotStatus> {
        drivers::sawyer::SawyerRos1Client::robot_status(self)
    }
    async fn send_command(&self, velocity: [f64; 7]) -> Result<(), String> {
        self.send_velocity(velocity)
            .await
            .map(drop)
            .map_err(|e| e.to_string())
    }
}

/// Waits for the first joint state of `client`, then feeds the robot slot from it and starts
/// the command sender on it.
async fn start_robot_tasks<C: SawyerLink>(
    client: Arc<C>,
    robot_slot: crate::rt::SlotWriter<RobotSample>,
    command_slot: crate::rt::SlotReader<VelocityCommand>,
    rt_cpu: Option<usize>,
    commands_sent: Arc<std::sync::atomic::AtomicU64>,
) -> Result<CommandSender> {
    let joints = client.joint_states();
    wait_first_joint_state(joints.clone()).await?;
    let c = Arc::clone(&client);
    spawn_slot_task(joints, move || c.robot_status(), robot_slot);
    spawn_command_sender(
        move |v| {
            let c = Arc::clone(&client);
            async move { c.send_command(v).await }
        },
        command_slot,
        rt_cpu,
        commands_sent,
    )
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

/// Runs paper B's transport (see the module docs) until a stop.
pub fn run_transport(
    loaded: &LoadedConfig,
    setup: TransportSetup<'_>,
    opts: RunOptions,
) -> Result<RunReport> {
    opts.check()?;
    let cfg = &loaded.config;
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
    let limits = SawyerLimits::from_config(&cfg.safety, period_ns);
    let controller = TransportController::new(*setup.params);
    let seconds = opts.seconds;
    let (setup_tx, setup_rx) = std::sync::mpsc::channel();
    let rt_thread = crate::rt::spawn("bridge-rt", cfg.rt_config(), move |setup| {
        let _ = setup_tx.send(setup);
        let mut timer = Periodic::new(Duration::from_nanos(period_ns));
        let end = seconds.map(|s| monotonic_ns() + (s.max(0.0) * 1e9) as u64);
        let mut lp = TransportLoop::new(controller, SawyerSupervisor::new(limits), period_ns, end);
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
