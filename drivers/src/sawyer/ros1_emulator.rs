//! The emulated Sawyer as a ROS 1 node: registers with a master, sets the parameters the SDK
//! reads (joint names, Intera version), publishes `/robot/joint_states` (the arm plus
//! `head_pan`, as the real robot), `/robot/state` and `/robot/joint_limits` and obeys the
//! command topics. The robot is the UDP emulator's sans-IO [`SawyerCore`] (same state machine,
//! physics and Intera semantics: timeout → position hold, enable / stop / reset, e-stop): each
//! message is handed to it as the request the UDP wire carries, and what it publishes is sent
//! on the ROS topics.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use protocol::ros1::msg::{
    Bool, Empty, Float64, Header, JointCommand, JointLimits, JointState, RobotAssemblyState,
    RosMessage, UInt16,
};
use protocol::ros1::xmlrpc::Value;
use protocol::sawyer::{
    self as wire, Datagram, EFFORT_LIMIT_NM, JOINT_NAMES, POSITION_LOWER_RAD, POSITION_UPPER_RAD,
    VELOCITY_LIMIT_RAD_S, datagram::Body,
};
use tokio::sync::mpsc;
use tokio::task::JoinHandle;

use super::core::SawyerCore;
use super::emulator::{SawyerEmulatorConfig, SawyerEmulatorStats};
use super::now_timestamp;
use super::physics::{JointMeasurement, LagArm, LagArmParams, SawyerPhysics};
use super::ros1_client::{assembly_state, ros_now, topics};
use super::ros1_node::{Incoming, NodeConfig, NodeError, Publisher, Ros1Node};
use super::state::{RobotStateMachine, RobotStatus};
use crate::clock::monotonic_ns;

/// Configuration of the ROS 1 emulator.
#[derive(Debug, Clone)]
pub struct SawyerRos1EmulatorConfig {
    /// The master to register with.
    pub master_uri: String,
    /// Host name or address peers use to reach the emulator.
    pub ros_ip: String,
    /// Local address the node's servers bind.
    pub bind: std::net::IpAddr,
    /// Node name (Intera's is `/robot`-ish; any unique name works).
    pub node_name: String,
    /// `HLR_VERSION_STRING` set on the parameter server.
    pub intera_version: String,
    /// Rates, timeouts and start state, as the UDP emulator's (`bind` and `faults` unused).
    pub robot: SawyerEmulatorConfig,
}

impl SawyerRos1EmulatorConfig {
    /// An emulator on the master at `master_uri`, reachable at `ros_ip`.
    pub fn new(master_uri: &str, ros_ip: &str) -> Self {
        Self {
            master_uri: master_uri.to_owned(),
            ros_ip: ros_ip.to_owned(),
            bind: ros_ip
                .parse()
                .unwrap_or(std::net::IpAddr::V4(std::net::Ipv4Addr::UNSPECIFIED)),
            node_name: "/sawyer_emulator".to_owned(),
            intera_version: "5.3.0".to_owned(),
            robot: SawyerEmulatorConfig::default(),
        }
    }
}

struct Pubs {
    joints: Publisher<JointState>,
    state: Publisher<RobotAssemblyState>,
}

/// Counters of the ROS shell (the core counts the rest).
#[derive(Debug, Default)]
struct Counters {
    received: AtomicU64,
    bad_messages: AtomicU64,
}

fn bump(c: &AtomicU64) {
    c.fetch_add(1, Ordering::Relaxed);
}

/// The robot and the sequence numbers the shell gives the messages it hands the core (TCPROS
/// is ordered, so they only count up).
struct Inner {
    core: SawyerCore,
    rx_sequence: u64,
}

struct Shared {
    config: SawyerEmulatorConfig,
    inner: Mutex<Inner>,
    counters: Counters,
}

impl Shared {
    fn with<R>(&self, f: impl FnOnce(&mut Inner) -> R) -> R {
        match self.inner.lock() {
            Ok(mut g) => f(&mut g),
            Err(p) => f(&mut p.into_inner()),
        }
    }
}

/// A running ROS 1 Sawyer emulator. Dropping it ends its tasks.
pub struct SawyerRos1Emulator {
    node: Ros1Node,
    shared: Arc<Shared>,
    tasks: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for SawyerRos1Emulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SawyerRos1Emulator")
            .field("node", &self.node)
            .finish_non_exhaustive()
    }
}

/// Largest queue of incoming commands (the SDK publishes with queue 1).
const COMMAND_QUEUE: usize = 16;

impl SawyerRos1Emulator {
    /// Starts with the default [`LagArm`] physics.
    pub async fn start(config: SawyerRos1EmulatorConfig) -> Result<Self, NodeError> {
        Self::start_with(config, Box::new(LagArm::new(LagArmParams::default()))).await
    }

    /// Starts with the given physics.
    pub async fn start_with(
        config: SawyerRos1EmulatorConfig,
        physics: Box<dyn SawyerPhysics>,
    ) -> Result<Self, NodeError> {
        let node = Ros1Node::start(NodeConfig {
            name: config.node_name.clone(),
            master_uri: config.master_uri.clone(),
            advertise_host: config.ros_ip.clone(),
            bind: config.bind,
            tap: None,
        })
        .await?;
        let names = Value::Array(JOINT_NAMES.iter().map(|n| Value::from(*n)).collect());
        node.set_param(topics::PARAM_JOINT_NAMES, names).await?;
        node.set_param(topics::PARAM_VERSION, config.intera_version.as_str().into())
            .await?;
        node.set_param(
            "/robot_config/assembly_names",
            Value::Array(vec!["right".into()]),
        )
        .await?;
        let shared = Arc::new(Shared {
            inner: Mutex::new(Inner {
                core: SawyerCore::new(&config.robot.core(), physics, monotonic_ns()),
                rx_sequence: 0,
            }),
            counters: Counters::default(),
            config: config.robot.clone(),
        });
        let pubs = Pubs {
            joints: node.advertise(topics::JOINT_STATES, false).await?,
            state: node.advertise(topics::ROBOT_STATE, true).await?,
        };
        let limits: Publisher<JointLimits> = node.advertise(topics::JOINT_LIMITS, true).await?;
        limits.publish(&JointLimits {
            joint_names: wire::arm_joint_names(),
            position_lower: POSITION_LOWER_RAD.to_vec(),
            position_upper: POSITION_UPPER_RAD.to_vec(),
            velocity: VELOCITY_LIMIT_RAD_S.to_vec(),
            accel: vec![10.0; 7],
            effort: EFFORT_LIMIT_NM.to_vec(),
        });
        let inputs = Inputs {
            command: node
                .subscribe::<JointCommand>(topics::JOINT_COMMAND, COMMAND_QUEUE)
                .await?,
            timeout: node
                .subscribe::<Float64>(topics::COMMAND_TIMEOUT, 4)
                .await?,
            speed: node.subscribe::<Float64>(topics::SPEED_RATIO, 4).await?,
            rate: node.subscribe::<UInt16>(topics::PUBLISH_RATE, 4).await?,
            enable: node.subscribe::<Bool>(topics::SUPER_ENABLE, 4).await?,
            reset: node.subscribe::<Empty>(topics::SUPER_RESET, 4).await?,
            stop: node.subscribe::<Empty>(topics::SUPER_STOP, 4).await?,
        };
        let tasks = vec![
            tokio::spawn(input_loop(inputs, Arc::clone(&shared))),
            tokio::spawn(tick_loop(pubs, Arc::clone(&shared), limits)),
        ];
        Ok(Self {
            node,
            shared,
            tasks,
        })
    }

    /// The node's slave API URI.
    pub fn api_uri(&self) -> String {
        self.node.api_uri()
    }

    /// The robot state.
    pub fn status(&self) -> RobotStatus {
        self.shared.with(|i| i.core.status())
    }

    /// The joints' true state.
    pub fn measure(&self) -> JointMeasurement {
        self.shared.with(|i| i.core.measure())
    }

    /// Current publish rate (Hz).
    pub fn publish_rate_hz(&self) -> u32 {
        self.shared.with(|i| i.core.publish_rate_hz())
    }

    /// Current command timeout (s).
    pub fn command_timeout_s(&self) -> f64 {
        self.shared.with(|i| i.core.command_timeout_s())
    }

    /// When the last JointCommand was applied (monotonic ns, [`crate::clock::monotonic_ns`]).
    pub fn last_command_mono_ns(&self) -> Option<u64> {
        self.shared.with(|i| i.core.last_command_ns())
    }

    /// When the last command timeout fell back to position hold (monotonic ns).
    pub fn last_timeout_mono_ns(&self) -> Option<u64> {
        self.shared.with(|i| i.core.last_timeout_ns())
    }

    /// Whether the controller is holding position (start-up, timeout, disable).
    pub fn holding(&self) -> bool {
        self.shared.with(|i| i.core.holding())
    }

    fn change(&self, f: impl FnOnce(&mut RobotStateMachine)) {
        self.shared.with(|i| i.core.change(monotonic_ns(), f));
    }

    /// The red button is pressed.
    pub fn press_estop(&self) {
        self.change(RobotStateMachine::press_estop);
    }

    /// The red button is released (still stopped until reset).
    pub fn release_estop(&self) {
        self.change(RobotStateMachine::release_estop);
    }

    /// A joint fault: stop with error.
    pub fn joint_fault(&self) {
        self.change(RobotStateMachine::joint_fault);
    }

    /// Sets or clears a non-fatal error.
    pub fn set_nonfatal_error(&self, error: bool) {
        self.change(|m| m.set_nonfatal_error(error));
    }

    /// Stops publishing for `duration` (a stalled robot PC); physics keeps running.
    pub fn pause_publishing(&self, duration: Duration) {
        let until = monotonic_ns() + duration.as_nanos() as u64;
        self.shared.with(|i| i.core.pause_publishing(until));
    }

    /// A snapshot of the counters (`received` counts messages on every input topic,
    /// `bad_datagrams` those that did not decode or validate; no fault injection over ROS).
    pub fn stats(&self) -> SawyerEmulatorStats {
        let c = &self.shared.counters;
        let k = self.shared.with(|i| i.core.stats());
        SawyerEmulatorStats {
            received: c.received.load(Ordering::Relaxed),
            bad_datagrams: c.bad_messages.load(Ordering::Relaxed),
            lost_incoming: k.lost_incoming,
            stale_incoming: k.stale_incoming,
            commands: k.commands,
            commands_ignored: k.commands_ignored,
            refused: k.refused,
            timeouts: k.timeouts,
            joint_states: k.joint_states,
            robot_states: k.robot_states,
            ..SawyerEmulatorStats::default()
        }
    }

    /// Unregisters and stops the tasks.
    pub async fn shutdown(&mut self) {
        for t in self.tasks.drain(..) {
            t.abort();
        }
        self.node.shutdown().await;
    }
}

impl Drop for SawyerRos1Emulator {
    fn drop(&mut self) {
        for t in self.tasks.drain(..) {
            t.abort();
        }
    }
}

struct Inputs {
    command: mpsc::Receiver<Incoming>,
    timeout: mpsc::Receiver<Incoming>,
    speed: mpsc::Receiver<Incoming>,
    rate: mpsc::Receiver<Incoming>,
    enable: mpsc::Receiver<Incoming>,
    reset: mpsc::Receiver<Incoming>,
    stop: mpsc::Receiver<Incoming>,
}

fn decode<M: RosMessage>(shared: &Shared, m: Option<Incoming>) -> Option<M> {
    let m = m?;
    match M::decode(&m.body) {
        Ok(v) => Some(v),
        Err(e) => {
            bump(&shared.counters.bad_messages);
            tracing::debug!("sawyer ROS 1 emulator: bad {}: {e}", M::TYPE);
            None
        }
    }
}

/// An Intera JointCommand as the core's request; `None` when it does not validate.
fn command_body(cmd: JointCommand) -> Option<Body> {
    cmd.validate().ok()?;
    Some(Body::JointCommand(wire::JointCommand {
        mode: cmd.mode,
        names: cmd.names,
        position: cmd.position,
        velocity: cmd.velocity,
        acceleration: cmd.acceleration,
        effort: cmd.effort,
    }))
}

/// A finite value, else `None` (Intera ignores NaN settings; the core would clamp them to NaN).
fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

async fn input_loop(mut inp: Inputs, shared: Arc<Shared>) {
    loop {
        // Each message becomes the request the UDP wire carries for it; `Some(None)` is a
        // message that decoded but did not validate.
        let body: Option<Option<Body>> = tokio::select! {
            m = inp.command.recv() => decode::<JointCommand>(&shared, m).map(command_body),
            m = inp.timeout.recv() => decode::<Float64>(&shared, m).map(|v| {
                finite(v.data).map(|t| Body::SetCommandTimeout(wire::SetCommandTimeout { timeout_s: t }))
            }),
            m = inp.speed.recv() => decode::<Float64>(&shared, m).map(|v| {
                finite(v.data).map(|r| Body::SetSpeedRatio(wire::SetSpeedRatio { ratio: r }))
            }),
            m = inp.rate.recv() => decode::<UInt16>(&shared, m).map(|v| {
                Some(Body::SetPublishRate(wire::SetPublishRate { rate_hz: u32::from(v.data) }))
            }),
            m = inp.enable.recv() => decode::<Bool>(&shared, m).map(|v| {
                Some(if v.data {
                    Body::Enable(wire::EnableRequest {})
                } else {
                    Body::Disable(wire::DisableRequest {})
                })
            }),
            m = inp.reset.recv() => decode::<Empty>(&shared, m).map(|_| Some(Body::Reset(wire::ResetRequest {}))),
            m = inp.stop.recv() => decode::<Empty>(&shared, m).map(|_| Some(Body::Stop(wire::StopRequest {}))),
        };
        let Some(body) = body else { continue };
        let Some(body) = body else {
            bump(&shared.counters.bad_messages);
            continue;
        };
        bump(&shared.counters.received);
        shared.with(|inner| {
            inner.rx_sequence += 1;
            let d = Datagram {
                sequence: inner.rx_sequence,
                sent: Some(now_timestamp()),
                body: Some(body),
            };
            inner.core.handle(monotonic_ns(), d);
        });
    }
}

/// The arm's values plus `head_pan` (at 0), as the real robot's `/robot/joint_states`.
fn with_head(v: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(v.len() + 1);
    out.extend_from_slice(v);
    out.push(0.0);
    out
}

async fn tick_loop(pubs: Pubs, shared: Arc<Shared>, _limits: Publisher<JointLimits>) {
    let period = Duration::from_secs_f64(1.0 / shared.config.physics_rate_hz.clamp(1.0, 10_000.0));
    let mut next_tick = tokio::time::Instant::now() + period;
    let mut names = wire::arm_joint_names();
    names.push("head_pan".to_owned());
    let mut outbox: Vec<Datagram> = Vec::with_capacity(4);
    let mut seq: u32 = 0;
    loop {
        tokio::time::sleep_until(next_tick).await;
        let now = tokio::time::Instant::now();
        // As the UDP emulator: catch up on late timer ticks unless far behind.
        next_tick += period;
        if next_tick + period * 10 < now {
            next_tick = now + period;
        }
        outbox.clear();
        shared.with(|inner| {
            inner
                .core
                .poll(monotonic_ns(), now_timestamp(), &mut outbox)
        });
        for d in outbox.drain(..) {
            match d.body {
                Some(Body::JointState(j)) => {
                    seq = seq.wrapping_add(1);
                    let stamp = d
                        .sent
                        .and_then(|t| u64::try_from(t.wall_clock_ns).ok())
                        .map_or_else(ros_now, protocol::ros1::wire::Time::from_nanos);
                    pubs.joints.publish(&JointState {
                        header: Header {
                            seq,
                            stamp,
                            frame_id: String::new(),
                        },
                        name: names.clone(),
                        position: with_head(&j.position),
                        velocity: with_head(&j.velocity),
                        effort: with_head(&j.effort),
                    });
                }
                Some(Body::RobotState(s)) => {
                    pubs.state
                        .publish(&assembly_state(&RobotStatus::from_wire(&s)));
                }
                _ => {}
            }
        }
    }
}
