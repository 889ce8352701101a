//! The bridge's side of a real Sawyer (Intera 5.3) over ROS 1, with the API and events of the
//! UDP [`super::SawyerClient`]: a ROS node of its own ([`super::ros1_node`]) that registers
//! with the robot's master, checks the joint names and the Intera version on the parameter
//! server, advertises the command topics and subscribes `/robot/joint_states` and
//! `/robot/state`.
//!
//! Semantics as intera_interface 5.3 (spec `intera_ros1.md` §3): enable, disable, reset and
//! stop are republished at 100 Hz until `/robot/state` confirms them (5 s limit; enable
//! resets first when stopped, reset only when stopped and the button is not pressed);
//! commands are refused while stopped or in error; the command timeout is latched; the
//! joint-state rate is republished every second. The first message of every topic is logged
//! verbatim (INFO, hex), for the first run on hardware (`docs/sawyer.md`).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use protocol::ros1::msg::{
    Bool, Empty, Float64, Header, JointCommand, JointState, RobotAssemblyState, RosMessage, UInt16,
};
use protocol::ros1::wire::Time;
use protocol::ros1::xmlrpc::Value;
use protocol::sawyer::{self as wire, JOINT_COUNT, JOINT_NAMES};
use serde::{Deserialize, Serialize};
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;

use super::physics::Joints;
use super::ros1_node::{Incoming, NodeConfig, NodeError, NodeEvent, Publisher, Ros1Node};
use super::session::{Gate, JointSample, SawyerEvent, SequenceGate, transitions};
use super::state::{Button, RobotStatus, Source};
use crate::netft::sim::mono_ns;
use crate::tap::WireTap;

/// Topics (intera_interface 5.3, right arm).
pub mod topics {
    /// JointCommand, PC → robot.
    pub const JOINT_COMMAND: &str = "/robot/limb/right/joint_command";
    /// Float64 (s), latched.
    pub const COMMAND_TIMEOUT: &str = "/robot/limb/right/joint_command_timeout";
    /// Float64 0–1, latched.
    pub const SPEED_RATIO: &str = "/robot/limb/right/set_speed_ratio";
    /// UInt16 (Hz).
    pub const PUBLISH_RATE: &str = "/robot/joint_state_publish_rate";
    /// JointState, robot → PC.
    pub const JOINT_STATES: &str = "/robot/joint_states";
    /// RobotAssemblyState, robot → PC.
    pub const ROBOT_STATE: &str = "/robot/state";
    /// Bool.
    pub const SUPER_ENABLE: &str = "/robot/set_super_enable";
    /// Empty.
    pub const SUPER_RESET: &str = "/robot/set_super_reset";
    /// Empty.
    pub const SUPER_STOP: &str = "/robot/set_super_stop";
    /// JointLimits, robot → PC.
    pub const JOINT_LIMITS: &str = "/robot/joint_limits";
    /// Parameter: the right arm's joint names.
    pub const PARAM_JOINT_NAMES: &str = "/robot_config/right_config/joint_names";
    /// Parameter: the Intera version (the SDK's check).
    pub const PARAM_VERSION: &str = "/manifest/robot_software/version/HLR_VERSION_STRING";
}

/// Intera versions this driver was built for (prefix match on `HLR_VERSION_STRING`).
pub const SUPPORTED_VERSIONS: &[&str] = &["5.3"];

/// Configuration of the ROS 1 Sawyer client.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SawyerRos1Config {
    /// `ROS_MASTER_URI` of the robot, `http://host:11311/`.
    pub master_uri: String,
    /// Host name or address the robot uses to reach this PC (`ROS_IP`).
    pub ros_ip: String,
    /// Local address to bind the node's servers (`0.0.0.0` = all).
    pub bind: std::net::IpAddr,
    /// Node name.
    pub node_name: String,
    /// Command timeout published (latched) at connect (s).
    pub command_timeout_s: f64,
    /// JointState rate asked for (Hz), republished every second; `None` leaves the robot's.
    pub publish_rate_hz: Option<u16>,
    /// A JointState older than this makes the state stale (event once).
    pub stale_after: Duration,
    /// Accepted `HLR_VERSION_STRING` prefixes (default [`SUPPORTED_VERSIONS`]).
    pub accepted_versions: Vec<String>,
    /// How long to wait for the first `/robot/state` (the SDK waits 10 s).
    pub first_state_timeout: Duration,
}

impl SawyerRos1Config {
    /// A client of the master at `master_uri`, reachable at `ros_ip`.
    pub fn new(master_uri: &str, ros_ip: &str) -> Self {
        Self {
            master_uri: master_uri.to_owned(),
            ros_ip: ros_ip.to_owned(),
            bind: std::net::IpAddr::V4(std::net::Ipv4Addr::UNSPECIFIED),
            node_name: "/hrc_bridge".to_owned(),
            command_timeout_s: wire::DEFAULT_COMMAND_TIMEOUT_S,
            publish_rate_hz: None,
            stale_after: Duration::from_millis(50),
            accepted_versions: SUPPORTED_VERSIONS.iter().map(|s| (*s).to_owned()).collect(),
            first_state_timeout: Duration::from_secs(10),
        }
    }
}

/// Errors of the ROS 1 client.
#[derive(Debug, thiserror::Error)]
pub enum SawyerRos1Error {
    /// The node or the master failed.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// The robot is not one this driver was built for.
    #[error(
        "the robot runs Intera {found:?}; this driver was built for {supported:?} ({param}); set robot.sawyer.accept_intera_versions to override after checking the topics"
    )]
    Version {
        /// `HLR_VERSION_STRING`.
        found: String,
        /// Accepted prefixes.
        supported: Vec<String>,
        /// The parameter read.
        param: &'static str,
    },
    /// The right arm's joint names are not `right_j0..right_j6`.
    #[error("{param} is {found:?}, expected right_j0..right_j6")]
    JointNames {
        /// What the parameter server holds.
        found: String,
        /// The parameter read.
        param: &'static str,
    },
    /// A command while stopped or in error.
    #[error("command refused: the robot is {0}")]
    Refused(&'static str),
    /// `/robot/state` did not confirm in time.
    #[error("{what}: /robot/state did not confirm within {limit:?}")]
    NotConfirmed {
        /// The request.
        what: &'static str,
        /// The limit.
        limit: Duration,
    },
    /// A value that cannot be sent (non-finite).
    #[error("invalid command: {0}")]
    Invalid(String),
}

/// Counters of the ROS 1 client.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SawyerRos1Stats {
    /// JointStates accepted.
    pub joint_states: u64,
    /// RobotAssemblyStates accepted.
    pub robot_states: u64,
    /// JointStates missing by `header.seq` gaps.
    pub lost: u64,
    /// JointStates dropped because the reader was behind (queue 1, as the SDK subscribes).
    pub skipped: u64,
    /// Messages that did not decode, or JointStates lacking an arm joint.
    pub malformed: u64,
    /// JointCommands published.
    pub commands_sent: u64,
    /// Commands refused (stopped or error).
    pub commands_refused: u64,
    /// Other requests published.
    pub requests_sent: u64,
    /// Times the JointState went stale.
    pub stale: u64,
    /// Publisher/master connection losses.
    pub link_losses: u64,
}

#[derive(Debug, Default)]
struct Counters {
    joint_states: AtomicU64,
    robot_states: AtomicU64,
    lost: AtomicU64,
    malformed: AtomicU64,
    commands_sent: AtomicU64,
    commands_refused: AtomicU64,
    requests_sent: AtomicU64,
    stale: AtomicU64,
    link_losses: AtomicU64,
}

fn bump(c: &AtomicU64) {
    c.fetch_add(1, Ordering::Relaxed);
}

struct Pubs {
    command: Publisher<JointCommand>,
    timeout: Publisher<Float64>,
    speed: Publisher<Float64>,
    rate: Publisher<UInt16>,
    enable: Publisher<Bool>,
    reset: Publisher<Empty>,
    stop: Publisher<Empty>,
}

/// A Sawyer over ROS 1. Dropping it ends the node; the robot then times out and holds.
pub struct SawyerRos1Client {
    node: Ros1Node,
    pubs: Arc<Pubs>,
    joint: watch::Receiver<Option<JointSample>>,
    status: watch::Receiver<Option<RobotStatus>>,
    events: mpsc::UnboundedReceiver<SawyerEvent>,
    counters: Arc<Counters>,
    stale_after: Duration,
    command_seq: AtomicU64,
    rate_hz: Arc<AtomicU64>,
    tasks: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for SawyerRos1Client {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SawyerRos1Client")
            .field("node", &self.node)
            .finish_non_exhaustive()
    }
}

/// Wall-clock now as a ROS time.
pub fn ros_now() -> Time {
    let ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        .unwrap_or(0);
    Time::from_nanos(ns)
}

/// A ROS wall-clock stamp on the [`mono_ns`] clock (meaningful on one host).
fn stamp_to_mono(t: Time) -> u64 {
    let wall_now = ros_now().as_nanos() as i128;
    let mono_now = mono_ns() as i128;
    (t.as_nanos() as i128 - wall_now + mono_now).max(0) as u64
}

fn status_from(m: &RobotAssemblyState) -> RobotStatus {
    let button = match m.estop_button {
        RobotAssemblyState::ESTOP_BUTTON_UNPRESSED => Button::Unpressed,
        RobotAssemblyState::ESTOP_BUTTON_PRESSED => Button::Pressed,
        RobotAssemblyState::ESTOP_BUTTON_RELEASED => Button::Released,
        _ => Button::Unknown,
    };
    let source = match m.estop_source {
        RobotAssemblyState::ESTOP_SOURCE_NONE => Source::None,
        RobotAssemblyState::ESTOP_SOURCE_USER => Source::User,
        RobotAssemblyState::ESTOP_SOURCE_FAULT => Source::Fault,
        RobotAssemblyState::ESTOP_SOURCE_ENGINE => Source::Engine,
        _ => Source::Unknown,
    };
    RobotStatus {
        homed: m.homed,
        ready: m.ready,
        enabled: m.enabled,
        stopped: m.stopped,
        error: m.error,
        low_voltage: m.low_voltage,
        estop_button: button,
        estop_source: source,
    }
}

/// The RobotAssemblyState of a status (the emulator's side).
pub fn assembly_state(s: &RobotStatus) -> RobotAssemblyState {
    RobotAssemblyState {
        homed: s.homed,
        ready: s.ready,
        enabled: s.enabled,
        stopped: s.stopped,
        error: s.error,
        low_voltage: s.low_voltage,
        estop_button: match s.estop_button {
            Button::Unpressed => RobotAssemblyState::ESTOP_BUTTON_UNPRESSED,
            Button::Pressed => RobotAssemblyState::ESTOP_BUTTON_PRESSED,
            Button::Unknown => RobotAssemblyState::ESTOP_BUTTON_UNKNOWN,
            Button::Released => RobotAssemblyState::ESTOP_BUTTON_RELEASED,
        },
        estop_source: match s.estop_source {
            Source::None => RobotAssemblyState::ESTOP_SOURCE_NONE,
            Source::User => RobotAssemblyState::ESTOP_SOURCE_USER,
            Source::Unknown => RobotAssemblyState::ESTOP_SOURCE_UNKNOWN,
            Source::Fault => RobotAssemblyState::ESTOP_SOURCE_FAULT,
            Source::Engine => RobotAssemblyState::ESTOP_SOURCE_ENGINE,
        },
    }
}

/// The arm's seven values from a message's `names`/`values` (other joints ignored); `None`
/// if an arm joint is missing or a value is absent.
pub fn select_arm(names: &[String], values: &[f64]) -> Option<Joints> {
    let mut out = [0.0; JOINT_COUNT];
    let mut seen = [false; JOINT_COUNT];
    for (n, v) in names.iter().zip(values) {
        if let Some(i) = JOINT_NAMES.iter().position(|j| j == n)
            && let (Some(o), Some(s)) = (out.get_mut(i), seen.get_mut(i))
        {
            *o = *v;
            *s = true;
        }
    }
    seen.iter().all(|s| *s).then_some(out)
}

/// The SDK's request rate and limits.
const REQUEST_PERIOD: Duration = Duration::from_millis(10);
const REQUEST_LIMIT: Duration = Duration::from_secs(5);

impl SawyerRos1Client {
    /// Connects: node, version and joint-name checks, publications, subscriptions, the
    /// latched command timeout and the rate; waits for the first `/robot/state`.
    pub async fn connect(config: SawyerRos1Config) -> Result<Self, SawyerRos1Error> {
        Self::connect_with_tap(config, None).await
    }

    /// [`SawyerRos1Client::connect`], copying every TCPROS frame and XML-RPC body to `tap`.
    pub async fn connect_with_tap(
        config: SawyerRos1Config,
        tap: Option<WireTap>,
    ) -> Result<Self, SawyerRos1Error> {
        let node = Ros1Node::start(NodeConfig {
            name: config.node_name.clone(),
            master_uri: config.master_uri.clone(),
            advertise_host: config.ros_ip.clone(),
            bind: config.bind,
            tap,
        })
        .await?;
        check_robot(&node, &config.accepted_versions).await?;
        let pubs = Arc::new(Pubs {
            command: node.advertise(topics::JOINT_COMMAND, false).await?,
            timeout: node.advertise(topics::COMMAND_TIMEOUT, true).await?,
            speed: node.advertise(topics::SPEED_RATIO, true).await?,
            rate: node.advertise(topics::PUBLISH_RATE, false).await?,
            enable: node.advertise(topics::SUPER_ENABLE, false).await?,
            reset: node.advertise(topics::SUPER_RESET, false).await?,
            stop: node.advertise(topics::SUPER_STOP, false).await?,
        });
        // Queue 1 as the SDK; a reader behind drops (counted as skipped).
        let joint_rx = node
            .subscribe::<JointState>(topics::JOINT_STATES, 1)
            .await?;
        let state_rx = node
            .subscribe::<RobotAssemblyState>(topics::ROBOT_STATE, 4)
            .await?;
        let node_events = node.take_events();
        let (joint_tx, joint) = watch::channel(None);
        let (status_tx, status) = watch::channel(None);
        let (events_tx, events) = mpsc::unbounded_channel();
        let counters = Arc::new(Counters::default());
        let receiver = Receiver {
            counters: Arc::clone(&counters),
            joint_tx,
            status_tx,
            events_tx,
            gate: SequenceGate::default(),
            stale_after: config.stale_after,
            stale: false,
            last_joint_ns: None,
            first_joint: true,
            first_state: true,
        };
        let rate_hz = Arc::new(AtomicU64::new(config.publish_rate_hz.map_or(0, u64::from)));
        let tasks = vec![
            tokio::spawn(receiver.run(joint_rx, state_rx, node_events)),
            tokio::spawn(republish_rate(
                Arc::clone(&pubs),
                Arc::clone(&rate_hz),
                Arc::clone(&counters),
            )),
        ];
        let mut client = Self {
            node,
            pubs,
            joint,
            status,
            events,
            counters,
            stale_after: config.stale_after,
            command_seq: AtomicU64::new(0),
            rate_hz,
            tasks,
        };
        client.set_command_timeout(config.command_timeout_s).await?;
        if client
            .wait_status(|_| true, config.first_state_timeout)
            .await
            .is_none()
        {
            return Err(SawyerRos1Error::NotConfirmed {
                what: "the first robot state",
                limit: config.first_state_timeout,
            });
        }
        Ok(client)
    }

    /// The node's slave API URI.
    pub fn api_uri(&self) -> String {
        self.node.api_uri()
    }

    /// Repeats `publish` every 10 ms until the status satisfies `done` (5 s limit).
    async fn until(
        &self,
        what: &'static str,
        publish: impl Fn(&Pubs),
        done: impl Fn(&RobotStatus) -> bool,
    ) -> Result<(), SawyerRos1Error> {
        let mut status = self.status.clone();
        let work = async {
            let mut tick = tokio::time::interval(REQUEST_PERIOD);
            loop {
                if status.borrow_and_update().as_ref().is_some_and(&done) {
                    return;
                }
                publish(&self.pubs);
                bump(&self.counters.requests_sent);
                tokio::select! {
                    _ = tick.tick() => {}
                    _ = status.changed() => {}
                }
            }
        };
        tokio::time::timeout(REQUEST_LIMIT, work)
            .await
            .map_err(|_| SawyerRos1Error::NotConfirmed {
                what,
                limit: REQUEST_LIMIT,
            })
    }

    /// Enable the motors (resets first when stopped, as the SDK does).
    pub async fn enable(&self) -> Result<(), SawyerRos1Error> {
        if self.robot_status().is_some_and(|s| s.stopped) {
            self.reset().await?;
        }
        self.until(
            "enable",
            |p| {
                p.enable.publish(&Bool { data: true });
            },
            |s| s.enabled,
        )
        .await
    }

    /// Disable the motors.
    pub async fn disable(&self) -> Result<(), SawyerRos1Error> {
        self.until(
            "disable",
            |p| {
                p.enable.publish(&Bool { data: false });
            },
            |s| !s.enabled,
        )
        .await
    }

    /// Clear a stop: only when stopped and the e-stop button is not pressed.
    pub async fn reset(&self) -> Result<(), SawyerRos1Error> {
        let s = self.robot_status().unwrap_or_default();
        if !s.stopped {
            return Ok(());
        }
        if s.estop_button == Button::Pressed {
            return Err(SawyerRos1Error::Refused("stopped with the e-stop pressed"));
        }
        self.until(
            "reset",
            |p| {
                p.reset.publish(&Empty);
            },
            |s| {
                !s.stopped
                    && !s.error
                    && s.estop_button == Button::Unpressed
                    && s.estop_source == Source::None
            },
        )
        .await
    }

    /// Software stop (needs a reset).
    pub async fn stop(&self) -> Result<(), SawyerRos1Error> {
        self.until(
            "stop",
            |p| {
                p.stop.publish(&Empty);
            },
            |s| s.stopped,
        )
        .await
    }

    /// Command timeout (s), latched.
    pub async fn set_command_timeout(&self, timeout_s: f64) -> Result<(), SawyerRos1Error> {
        if !timeout_s.is_finite() || timeout_s < 0.0 {
            return Err(SawyerRos1Error::Invalid(format!("timeout {timeout_s}")));
        }
        self.pubs.timeout.publish(&Float64 { data: timeout_s });
        bump(&self.counters.requests_sent);
        Ok(())
    }

    /// JointState publish rate (Hz), republished every second.
    pub async fn set_publish_rate(&self, rate_hz: u16) -> Result<(), SawyerRos1Error> {
        self.rate_hz.store(u64::from(rate_hz), Ordering::Relaxed);
        self.pubs.rate.publish(&UInt16 { data: rate_hz });
        bump(&self.counters.requests_sent);
        Ok(())
    }

    /// Position-mode speed ratio in [0, 1], latched.
    pub async fn set_speed_ratio(&self, ratio: f64) -> Result<(), SawyerRos1Error> {
        if !(0.0..=1.0).contains(&ratio) {
            return Err(SawyerRos1Error::Invalid(format!("speed ratio {ratio}")));
        }
        self.pubs.speed.publish(&Float64 { data: ratio });
        bump(&self.counters.requests_sent);
        Ok(())
    }

    fn command(&self, mode: i32, values: Joints) -> Result<u64, SawyerRos1Error> {
        let s = self.robot_status().unwrap_or_default();
        let refused = if s.stopped {
            Some("stopped")
        } else if s.error {
            Some("in error")
        } else {
            None
        };
        if let Some(why) = refused {
            bump(&self.counters.commands_refused);
            return Err(SawyerRos1Error::Refused(why));
        }
        if values.iter().any(|v| !v.is_finite()) {
            return Err(SawyerRos1Error::Invalid("non-finite joint value".into()));
        }
        let mut cmd = JointCommand {
            header: Header {
                stamp: ros_now(),
                ..Header::default()
            },
            mode,
            names: wire::arm_joint_names(),
            ..JointCommand::default()
        };
        if mode == JointCommand::POSITION_MODE {
            cmd.position = values.to_vec();
        } else {
            cmd.velocity = values.to_vec();
        }
        self.pubs.command.publish(&cmd);
        bump(&self.counters.commands_sent);
        Ok(self.command_seq.fetch_add(1, Ordering::Relaxed) + 1)
    }

    /// Velocity-mode command for all seven joints (rad/s); returns its count.
    pub async fn send_velocity(&self, velocity: Joints) -> Result<u64, SawyerRos1Error> {
        self.command(JointCommand::VELOCITY_MODE, velocity)
    }

    /// Position-mode command for all seven joints (rad); returns its count.
    pub async fn send_position(&self, position: Joints) -> Result<u64, SawyerRos1Error> {
        self.command(JointCommand::POSITION_MODE, position)
    }

    /// Subscribers connected to the command topic (the robot: 1).
    pub fn command_subscribers(&self) -> usize {
        self.pubs.command.subscribers()
    }

    /// The latest JointState.
    pub fn latest(&self) -> Option<JointSample> {
        *self.joint.borrow()
    }

    /// Whether the latest JointState is older than `stale_after` (or none came yet).
    pub fn is_stale(&self) -> bool {
        self.latest().is_none_or(|s| {
            mono_ns().saturating_sub(s.mono_ns) > self.stale_after.as_nanos() as u64
        })
    }

    /// A receiver of the latest JointState.
    pub fn joint_states(&self) -> watch::Receiver<Option<JointSample>> {
        self.joint.clone()
    }

    /// The latest robot state.
    pub fn robot_status(&self) -> Option<RobotStatus> {
        *self.status.borrow()
    }

    /// Waits until the robot state satisfies `pred`, up to `timeout`.
    pub async fn wait_status(
        &mut self,
        pred: impl Fn(&RobotStatus) -> bool,
        timeout: Duration,
    ) -> Option<RobotStatus> {
        let mut status = self.status.clone();
        let work = async {
            loop {
                if let Some(s) = *status.borrow_and_update()
                    && pred(&s)
                {
                    return Some(s);
                }
                if status.changed().await.is_err() {
                    return None;
                }
            }
        };
        tokio::time::timeout(timeout, work).await.ok().flatten()
    }

    /// The next event, waiting up to `timeout`.
    pub async fn next_event(&mut self, timeout: Duration) -> Option<SawyerEvent> {
        tokio::time::timeout(timeout, self.events.recv())
            .await
            .ok()
            .flatten()
    }

    /// Events already received, without waiting.
    pub fn drain_events(&mut self) -> Vec<SawyerEvent> {
        let mut out = Vec::new();
        while let Ok(e) = self.events.try_recv() {
            out.push(e);
        }
        out
    }

    /// Counters so far.
    pub fn stats(&self) -> SawyerRos1Stats {
        let c = &self.counters;
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        SawyerRos1Stats {
            joint_states: g(&c.joint_states),
            robot_states: g(&c.robot_states),
            lost: g(&c.lost),
            skipped: g(&self.node.counters().frames_skipped),
            malformed: g(&c.malformed),
            commands_sent: g(&c.commands_sent),
            commands_refused: g(&c.commands_refused),
            requests_sent: g(&c.requests_sent),
            stale: g(&c.stale),
            link_losses: g(&c.link_losses),
        }
    }

    /// Unregisters from the master and ends the tasks (the robot holds after its timeout).
    pub async fn shutdown(&mut self) {
        for t in self.tasks.drain(..) {
            t.abort();
        }
        self.node.shutdown().await;
    }
}

impl Drop for SawyerRos1Client {
    fn drop(&mut self) {
        for t in self.tasks.drain(..) {
            t.abort();
        }
    }
}

/// The SDK's checks: joint names, then the Intera version.
async fn check_robot(node: &Ros1Node, accepted: &[String]) -> Result<(), SawyerRos1Error> {
    let names = node.get_param(topics::PARAM_JOINT_NAMES).await?;
    let expected: Vec<String> = JOINT_NAMES.iter().map(|s| (*s).to_owned()).collect();
    if names.as_strings().as_deref() != Some(&expected[..]) {
        return Err(SawyerRos1Error::JointNames {
            found: format!("{names:?}"),
            param: topics::PARAM_JOINT_NAMES,
        });
    }
    let version = node.get_param(topics::PARAM_VERSION).await?;
    let found = match &version {
        Value::String(s) => s.clone(),
        other => format!("{other:?}"),
    };
    let ok = accepted
        .iter()
        .any(|v| found == *v || found.starts_with(&format!("{v}.")));
    if !ok {
        return Err(SawyerRos1Error::Version {
            found,
            supported: accepted.to_vec(),
            param: topics::PARAM_VERSION,
        });
    }
    tracing::info!(version = %found, "Sawyer: Intera version accepted");
    Ok(())
}

async fn republish_rate(pubs: Arc<Pubs>, rate: Arc<AtomicU64>, counters: Arc<Counters>) {
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    loop {
        tick.tick().await;
        let r = rate.load(Ordering::Relaxed);
        if r > 0 {
            pubs.rate.publish(&UInt16 {
                data: u16::try_from(r).unwrap_or(u16::MAX),
            });
            bump(&counters.requests_sent);
        }
    }
}

struct Receiver {
    counters: Arc<Counters>,
    joint_tx: watch::Sender<Option<JointSample>>,
    status_tx: watch::Sender<Option<RobotStatus>>,
    events_tx: mpsc::UnboundedSender<SawyerEvent>,
    gate: SequenceGate,
    stale_after: Duration,
    stale: bool,
    last_joint_ns: Option<u64>,
    first_joint: bool,
    first_state: bool,
}

static LOGGED_FIRST_COMMAND: AtomicBool = AtomicBool::new(false);

impl Receiver {
    async fn run(
        mut self,
        mut joints: mpsc::Receiver<Incoming>,
        mut states: mpsc::Receiver<Incoming>,
        node_events: Option<mpsc::UnboundedReceiver<NodeEvent>>,
    ) {
        let mut node_events = node_events;
        let mut tick = tokio::time::interval((self.stale_after / 2).max(Duration::from_millis(1)));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                m = joints.recv() => match m {
                    Some(m) => self.joint_state(&m),
                    None => return,
                },
                m = states.recv() => match m {
                    Some(m) => self.robot_state(&m),
                    None => return,
                },
                e = async {
                    match node_events.as_mut() {
                        Some(r) => r.recv().await,
                        None => std::future::pending().await,
                    }
                } => match e {
                    Some(e) => self.node_event(e),
                    None => node_events = None,
                },
                _ = tick.tick() => self.check_stale(),
            }
        }
    }

    fn check_stale(&mut self) {
        let Some(t) = self.last_joint_ns else { return };
        let age = mono_ns().saturating_sub(t);
        if !self.stale && age > self.stale_after.as_nanos() as u64 {
            self.stale = true;
            bump(&self.counters.stale);
            tracing::warn!(
                age_ms = age / 1_000_000,
                "Sawyer (ROS 1): joint states stale"
            );
            let _ = self.events_tx.send(SawyerEvent::JointStateStale {
                age_ms: age / 1_000_000,
            });
        }
    }

    fn node_event(&mut self, e: NodeEvent) {
        match e {
            NodeEvent::MasterLost(reason) => {
                bump(&self.counters.link_losses);
                tracing::warn!("Sawyer (ROS 1): master lost: {reason}");
                let _ = self.events_tx.send(SawyerEvent::LinkLost);
            }
            NodeEvent::PublisherLost {
                topic,
                publisher,
                reason,
            } => {
                bump(&self.counters.link_losses);
                tracing::warn!("Sawyer (ROS 1): {topic} from {publisher} lost: {reason}");
                let _ = self.events_tx.send(SawyerEvent::LinkLost);
            }
            NodeEvent::MasterBack | NodeEvent::MasterRestarted => {
                let _ = self.events_tx.send(SawyerEvent::LinkRestored);
            }
            NodeEvent::Refused { topic, reason } => {
                tracing::warn!("Sawyer (ROS 1): refused a peer on {topic}: {reason}");
            }
            NodeEvent::PublisherConnected { topic, publisher } => {
                tracing::info!("Sawyer (ROS 1): {topic} connected to {publisher}");
            }
            NodeEvent::SubscriberConnected { topic, callerid } => {
                if topic == topics::JOINT_COMMAND
                    && !LOGGED_FIRST_COMMAND.swap(true, Ordering::Relaxed)
                {
                    tracing::info!("Sawyer (ROS 1): {callerid} subscribed to {topic}");
                }
            }
        }
    }

    fn joint_state(&mut self, m: &Incoming) {
        let js = match JointState::decode(&m.body) {
            Ok(js) => js,
            Err(e) => {
                bump(&self.counters.malformed);
                tracing::warn!("Sawyer (ROS 1): bad {}: {e}", topics::JOINT_STATES);
                return;
            }
        };
        if self.first_joint {
            self.first_joint = false;
            tracing::info!(
                "Sawyer (ROS 1): first {} (verbatim) {js:?} bytes {}",
                topics::JOINT_STATES,
                hex_bytes(&m.body)
            );
        }
        let (Some(position), Some(velocity)) = (
            select_arm(&js.name, &js.position),
            select_arm(&js.name, &js.velocity),
        ) else {
            bump(&self.counters.malformed);
            return;
        };
        if position.iter().chain(&velocity).any(|v| !v.is_finite()) {
            bump(&self.counters.malformed);
            return;
        }
        let effort = select_arm(&js.name, &js.effort).unwrap_or([0.0; JOINT_COUNT]);
        match self.gate.observe(u64::from(js.header.seq)) {
            Gate::Accept { lost } => {
                self.counters.lost.fetch_add(lost, Ordering::Relaxed);
            }
            Gate::Restarted => {}
            Gate::Old => return,
        }
        bump(&self.counters.joint_states);
        self.joint_tx.send_replace(Some(JointSample {
            mono_ns: m.mono_ns,
            sequence: u64::from(js.header.seq),
            sent_mono_ns: stamp_to_mono(js.header.stamp),
            position,
            velocity,
            effort,
        }));
        self.last_joint_ns = Some(m.mono_ns);
        if self.stale {
            self.stale = false;
            let _ = self.events_tx.send(SawyerEvent::JointStateResumed);
        }
    }

    fn robot_state(&mut self, m: &Incoming) {
        let rs = match RobotAssemblyState::decode(&m.body) {
            Ok(rs) => rs,
            Err(e) => {
                bump(&self.counters.malformed);
                tracing::warn!("Sawyer (ROS 1): bad {}: {e}", topics::ROBOT_STATE);
                return;
            }
        };
        if self.first_state {
            self.first_state = false;
            tracing::info!(
                "Sawyer (ROS 1): first {} (verbatim) {rs:?} bytes {}",
                topics::ROBOT_STATE,
                hex_bytes(&m.body)
            );
        }
        bump(&self.counters.robot_states);
        let new = status_from(&rs);
        let old = self.status_tx.send_replace(Some(new));
        if old != Some(new) {
            for e in transitions(old, new) {
                let _ = self.events_tx.send(e);
            }
        }
    }
}

fn hex_bytes(b: &[u8]) -> String {
    use std::fmt::Write as _;
    let mut s = String::with_capacity(b.len() * 2);
    for x in b.iter().take(1024) {
        let _ = write!(s, "{x:02x}");
    }
    s
}

/// Name and md5sum pairs of the topics, for docs and tests.
pub fn topic_types() -> [(&'static str, &'static str, &'static str); 9] {
    [
        (
            topics::JOINT_COMMAND,
            JointCommand::TYPE,
            JointCommand::MD5SUM,
        ),
        (topics::COMMAND_TIMEOUT, Float64::TYPE, Float64::MD5SUM),
        (topics::SPEED_RATIO, Float64::TYPE, Float64::MD5SUM),
        (topics::PUBLISH_RATE, UInt16::TYPE, UInt16::MD5SUM),
        (topics::JOINT_STATES, JointState::TYPE, JointState::MD5SUM),
        (
            topics::ROBOT_STATE,
            RobotAssemblyState::TYPE,
            RobotAssemblyState::MD5SUM,
        ),
        (topics::SUPER_ENABLE, Bool::TYPE, Bool::MD5SUM),
        (topics::SUPER_RESET, Empty::TYPE, Empty::MD5SUM),
        (topics::SUPER_STOP, Empty::TYPE, Empty::MD5SUM),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arm_joints_are_selected_by_name() {
        let names: Vec<String> = ["head_pan", "right_j6", "right_j0", "right_j1", "right_j2"]
            .iter()
            .chain(&["right_j3", "right_j4", "right_j5"])
            .map(|s| (*s).to_owned())
            .collect();
        let values = [9.0, 6.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(
            select_arm(&names, &values),
            Some([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
        );
        assert_eq!(select_arm(&names[..5], &values[..5]), None);
        assert_eq!(select_arm(&names, &values[..3]), None);
    }

    #[test]
    fn assembly_state_round_trips() {
        let s = RobotStatus {
            homed: true,
            stopped: true,
            error: true,
            estop_button: Button::Released,
            estop_source: Source::Fault,
            ..RobotStatus::default()
        };
        assert_eq!(status_from(&assembly_state(&s)), s);
    }
}
