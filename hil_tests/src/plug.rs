//! Adapters that plug the simulated world into the device emulators of `drivers`:
//!
//! - [`SawyerWorld`] implements [`SawyerPhysics`], so the Sawyer UDP emulator runs the world's
//!   servo model (30 Hz lag, limits, tool load) instead of its own `LagArm`;
//! - [`TransportWorld`] is the shared transport scene, a Sawyer, the spring-coupled guiding
//!   hand ([`TransportOperator`], paper B eq. 32) and the F/T signal chain ([`SensorModel`]):
//!   behind [`SharedTransportWorld`] (an `Arc<Mutex<_>>`) it is at once the Sawyer emulator's
//!   physics (stepped by that emulator's physics tick) and the Net F/T emulator's
//!   [`ForceSource`];
//! - [`PandaPhysics`] implements [`FrankaPhysics`] with the rigid-body [`PandaWorld`];
//! - [`HandoverWorld`] is the shared handover scene (paper A §VI), a Panda with the Hand and
//!   four payloads, the scripted handover partner and the gripper emulator coupled to it:
//!   behind [`SharedHandoverWorld`] it is at once the Franka emulator's physics and the hand
//!   MTw's orientation source.
//!
//! **Where the 73 Hz low-pass is applied.** Exactly once, in the world: [`SensorModel`] adds
//! the noise and the 73 Hz first-order low-pass (paper B §8.2 i) on every physics tick, in
//! world time. The Net F/T emulator must then pass the wrench through unchanged: configure it
//! with [`netft_passthrough_model`] (its own filter and noise off).

use std::sync::{Arc, Mutex, MutexGuard};

mod handover;
pub use handover::{
    FingerLink, HandoverTruth, HandoverWorld, HandoverWorldConfig, ObjectEvent, ObjectEventKind,
    SharedHandoverWorld, tcp_position,
};

use controllers::model::{Joints, rpy_from_rotation};
use drivers::franka::physics::{FrankaPhysics, Joints as FrankaJoints};
use drivers::netft::ForceSource;
use drivers::sawyer::{JointMeasurement, JointTarget, SawyerPhysics};
use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::world::Wrench;
pub use crate::world::operator::OperatorProfile;
use crate::world::operator::{SensorModel, TransportConfig, TransportOperator, Waypoint};
use crate::world::panda::{PandaWorld, PandaWorldConfig};
use crate::world::sawyer::{SawyerWorld, SawyerWorldConfig, ServoImperfections, ToolLoad};

fn joints(a: &[f64; 7]) -> Joints {
    Joints::from_column_slice(a)
}

fn array(j: &Joints) -> [f64; 7] {
    let mut a = [0.0; 7];
    a.copy_from_slice(j.as_slice());
    a
}

/// Applies one emulator target to the world: every target becomes a velocity reference the
/// world's servo tracks, so the emulator, not the world, owns Intera's modes and timeout.
fn apply_target(world: &mut SawyerWorld, target: &JointTarget) {
    let k = world.config().position_gain;
    let q = *world.q();
    match target {
        JointTarget::Velocity(v) => {
            world.command_velocity(&joints(v));
        }
        JointTarget::Position {
            position,
            max_velocity,
        } => {
            let v = Joints::from_fn(|i, _| {
                let m = max_velocity[i].abs();
                (k * (position[i] - q[i])).clamp(-m, m)
            });
            world.command_velocity(&v);
        }
        JointTarget::Trajectory { position, velocity } => {
            let v = Joints::from_fn(|i, _| velocity[i] + k * (position[i] - q[i]));
            world.command_velocity(&v);
        }
        // Torque mode is not modelled by the world: it holds, like the brakes.
        JointTarget::Torque(_) | JointTarget::Brake => world.brake(),
    }
}

/// The Sawyer emulator's physics is the world's Sawyer. The emulator turns every mode
/// (velocity, position with its speed bound, trajectory, the timeout hold) into a
/// [`JointTarget`]; the world tracks it through its first-order lag with its limits. The
/// world's own command timeout never fires here (the target is re-applied every tick): the
/// emulator's timeout is the one in force. Effort is the tool load's gravity torque.
impl SawyerPhysics for SawyerWorld {
    fn step(&mut self, dt: f64, target: &JointTarget) {
        apply_target(self, target);
        SawyerWorld::step(self, dt);
    }

    fn measure(&self) -> JointMeasurement {
        JointMeasurement {
            position: array(self.q()),
            velocity: array(self.dq()),
            effort: array(&self.load_gravity_torque()),
        }
    }
}

/// A Net F/T emulator sensor model that passes the world's wrench through: no filter, no
/// noise (the world's [`SensorModel`] applies both), the emulator's default counts and ratings.
pub fn netft_passthrough_model() -> drivers::netft::SensorModel {
    drivers::netft::SensorModel {
        filter_cutoff_hz: 0.0,
        noise_std: [0.0; 6],
        ..drivers::netft::SensorModel::default()
    }
}

/// Settings of a [`TransportWorld`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransportWorldConfig {
    /// The Sawyer (start configuration, servo bandwidth).
    pub sawyer: SawyerWorldConfig,
    /// The guiding hand's script and spring (paper B eq. 32).
    pub operator: TransportConfig,
    /// Load on the tool (sensor, joystick, tray): its weight reaches the F/T reading.
    pub tool_load: Option<ToolLoad>,
    /// Pose of the F/T sensor frame in `right_hand` (the controller's sensor mount must match).
    pub hand_to_sensor: Isometry3<f64>,
    /// The hand grips this long after the first velocity command (s): the run has connected,
    /// biased the sensor and started its loop by then.
    pub grip_delay: f64,
    /// Seed of the operator's tremor and the sensor noise.
    pub seed: u64,
    /// Period of the ground-truth trace (s of world time).
    pub trace_period: f64,
}

impl Default for TransportWorldConfig {
    /// Paper B's q0, the default 120 s path, a 0.3 kg load 4 cm beyond the flange, the sensor
    /// at `right_hand`, grip 1 s after the first command, trace at 50 Hz.
    fn default() -> Self {
        Self {
            sawyer: SawyerWorldConfig::default(),
            operator: reachable_transport_path(),
            tool_load: Some(ToolLoad::point(0.3, Vector3::new(0.0, 0.0, 0.04))),
            hand_to_sensor: Isometry3::identity(),
            grip_delay: 1.0,
            seed: 7,
            trace_period: 0.02,
        }
    }
}

/// The guiding hand's script for the Sawyer from paper B's q0 (tool at about
/// (0.45, 0.16, 0.21) m): 0.9 m in X, 1.05 m in Y, 0.25 m in Z and a +0.5 / −0.3 rad yaw twist
/// over 120 s with pauses, like paper B Fig. 13. Unlike [`TransportConfig::default`] (whose
/// first point, 0.45 m further out in X, stretches this Sawyer's elbow straight at the tool's
/// height: the arm reaches about 0.88 m there), every point stays at 0.45–0.77 m horizontal
/// distance from the base axis, away from the elbow singularity and the base.
pub fn reachable_transport_path() -> TransportConfig {
    let wp = |x: f64, y: f64, z: f64, yaw: f64, pause: f64| Waypoint {
        offset: Vector3::new(x, y, z),
        yaw,
        pause,
    };
    TransportConfig {
        waypoints: vec![
            wp(0.3, -0.3, 0.0, 0.0, 3.0),
            wp(0.0, -0.55, 0.15, 0.0, 4.0),
            wp(-0.05, 0.15, 0.25, 0.5, 4.0),
            wp(-0.6, 0.5, 0.2, 0.9, 3.0),
            wp(-0.1, 0.3, 0.05, 0.3, 4.0),
            wp(0.0, 0.0, 0.0, 0.0, 3.0),
        ],
        ..TransportConfig::default()
    }
}

/// Paper B experiment 2's path (§8.3: "around 0.5 m in X-axis, 1.1 m in Y-axis and 0.55 m in
/// Z-axis"), from the experiment-2 start (paper B's q0 turned to roll 210°, pitch 0, yaw 0,
/// tool near (0.45, 0.16, 0.21) m): offsets x −0.2…0.3, y −0.55…0.55, z −0.1…0.45 m, no yaw
/// twist (yaw is Level 1's in experiment 2), 120 s with pauses. Every waypoint stays 0.6–0.8 m
/// from the base axis horizontally; the closest pass is ≈ 0.39 m, above the shoulder.
pub fn experiment2_transport_path() -> TransportConfig {
    let wp = |x: f64, y: f64, z: f64, pause: f64| Waypoint {
        offset: Vector3::new(x, y, z),
        yaw: 0.0,
        pause,
    };
    TransportConfig {
        waypoints: vec![
            wp(0.3, -0.3, 0.1, 3.0),
            wp(0.05, -0.55, 0.35, 4.0),
            wp(-0.2, 0.45, 0.45, 4.0),
            wp(-0.15, 0.55, 0.15, 3.0),
            wp(0.1, 0.25, -0.1, 4.0),
            wp(0.0, 0.0, 0.0, 3.0),
        ],
        ..TransportConfig::default()
    }
}

/// A start configuration near `q0` whose sensor frame has the roll-pitch-yaw `rpy` (entries
/// `None` keep q0's angle) at q0's position: the "smooth continuous control" that paper B
/// §8.2 vii) uses to start inside the allowed region, here damped least squares on the pose.
/// Returns `None` if it does not converge to 1e-9 rad and 1e-6 m.
pub fn start_configuration(
    q0: &Joints,
    hand_to_sensor: &Isometry3<f64>,
    rpy: [Option<f64>; 3],
) -> Option<Joints> {
    let pose0 = controllers::model::sawyer::tool_kinematics(q0, hand_to_sensor).0;
    let now = rpy_from_rotation(pose0.rotation.to_rotation_matrix().matrix());
    let goal = nalgebra::Rotation3::from_euler_angles(
        rpy[0].unwrap_or(now.x),
        rpy[1].unwrap_or(now.y),
        rpy[2].unwrap_or(now.z),
    );
    let limits = controllers::model::sawyer::limits();
    // j6 turned by ±π reaches the same tool axis with the tool turned half a turn: the first
    // solution (q0's own j6 first) with 0.6 rad to every limit, else the farthest from them.
    let margin = |q: &Joints| {
        (0..7)
            .map(|j| (q[j] - limits.q_min[j]).min(limits.q_max[j] - q[j]))
            .fold(f64::INFINITY, f64::min)
    };
    let solutions: Vec<Joints> = [0.0, -std::f64::consts::PI, std::f64::consts::PI]
        .iter()
        .filter_map(|turn| {
            let mut seed = *q0;
            seed[6] += turn;
            (seed[6] >= limits.q_min[6] && seed[6] <= limits.q_max[6])
                .then(|| solve_pose(&seed, &pose0, &goal, hand_to_sensor))
                .flatten()
        })
        .collect();
    solutions
        .iter()
        .find(|q| margin(q) >= 0.6)
        .or_else(|| {
            solutions
                .iter()
                .max_by(|a, b| margin(a).total_cmp(&margin(b)))
        })
        .copied()
}

/// Damped least squares from `seed` to the sensor pose (`position`, `goal` rotation).
fn solve_pose(
    seed: &Joints,
    pose0: &Isometry3<f64>,
    goal: &nalgebra::Rotation3<f64>,
    hand_to_sensor: &Isometry3<f64>,
) -> Option<Joints> {
    let limits = controllers::model::sawyer::limits();
    let mut q = *seed;
    for _ in 0..500 {
        let (pose, jb, _) = controllers::model::sawyer::tool_kinematics(&q, hand_to_sensor);
        let dp = pose0.translation.vector - pose.translation.vector;
        let dr = (goal * pose.rotation.to_rotation_matrix().inverse()).scaled_axis();
        if dp.norm() < 1e-6 && dr.norm() < 1e-9 {
            return Some(q);
        }
        let e = nalgebra::SVector::<f64, 6>::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z);
        let jjt = jb * jb.transpose() + nalgebra::Matrix6::identity() * 1e-4;
        let step = jb.transpose() * jjt.try_inverse()? * e;
        // At most 0.2 rad per iteration keeps the linearisation honest.
        let scale = (0.2 / step.amax()).min(1.0);
        q = limits.clamp_position(&(q + step * scale));
    }
    None
}

impl TransportWorldConfig {
    /// The world a transport controller with `params` runs against: the sensor where the
    /// controller's mount says, and the Sawyer starting at the controller's `q0` turned to the
    /// references of the enabled Level 1 constraints (paper B §8.2 vii: "initialized in the
    /// allowed region"; [`start_configuration`]). `None` if no such configuration is found.
    pub fn for_controller(params: &controllers::transport::TransportParams) -> Option<Self> {
        let mut w = Self::default();
        let m = &params.sensor;
        w.hand_to_sensor = Isometry3::from_parts(
            nalgebra::Translation3::new(m.translation[0], m.translation[1], m.translation[2]),
            nalgebra::UnitQuaternion::from_euler_angles(
                m.rotation_rpy[0],
                m.rotation_rpy[1],
                m.rotation_rpy[2],
            ),
        );
        let pick = |c: &controllers::transport::AngleConstraint| c.enabled.then_some(c.reference);
        w.sawyer.q0 = start_configuration(
            &Joints::from(params.q0),
            &w.hand_to_sensor,
            [pick(&params.roll), pick(&params.pitch), pick(&params.yaw)],
        )?;
        Some(w)
    }
}

impl TransportWorldConfig {
    /// The world of paper B's experiment `experiment` (1 or 2) for a controller with `params`,
    /// with what the real experiment had: [`Self::for_controller`], then the experiment's
    /// path ([`reachable_transport_path`] or [`experiment2_transport_path`]), the tool of Fig. 7
    /// with its inertia, read by the sensor too ([`ToolLoad::paper_b_tool`]; experiment 1 adds
    /// the shot glass with liquid, 0.1 kg 6 cm above the plate), the Sawyer velocity loop's imperfections and d_c
    /// ([`ServoImperfections::lab`]), and the operator `profile`. `None` if no start
    /// configuration is found or `experiment` is not 1 or 2.
    pub fn for_experiment(
        params: &controllers::transport::TransportParams,
        experiment: u8,
        profile: OperatorProfile,
    ) -> Option<Self> {
        let mut w = Self::for_controller(params)?;
        let mut tool = ToolLoad::paper_b_tool();
        w.operator = match experiment {
            1 => {
                // The glass on the plate: the combined CoM and the glass's offset inertia.
                let (mg, zg) = (0.1, 0.10);
                let m = tool.mass + mg;
                let z = (tool.mass * tool.com.z + mg * zg) / m;
                let shift = |mass: f64, d: f64| mass * d * d;
                tool.inertia.x += shift(tool.mass, tool.com.z - z) + shift(mg, zg - z);
                tool.inertia.y += shift(tool.mass, tool.com.z - z) + shift(mg, zg - z);
                tool.mass = m;
                tool.com.z = z;
                reachable_transport_path()
            }
            2 => experiment2_transport_path(),
            _ => return None,
        };
        w.tool_load = Some(tool);
        w.operator.profile = profile;
        w.sawyer.imperfections = ServoImperfections::lab(w.seed);
        w.sawyer.inertial_load_wrench = true;
        Some(w)
    }

    /// Sets the seed of everything random in the scene: tremor, sensor noise, imperfections.
    pub fn reseed(&mut self, seed: u64) {
        self.seed = seed;
        self.sawyer.imperfections.seed = seed;
    }
}

/// One ground-truth sample of the transport scene (world time).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthSample {
    /// World time (s).
    pub time: f64,
    /// Time since the hand gripped (s; negative before).
    pub since_grip: f64,
    /// The grip point on the tool, base frame (m).
    pub grip: [f64; 3],
    /// Where the hand wants the grip point, base frame (m); equals `grip` before the grip.
    pub hand: [f64; 3],
    /// Roll-pitch-yaw of the sensor frame (rad), R = Rz(γ)·Ry(β)·Rx(α).
    pub rpy: [f64; 3],
    /// Norm of the true joint velocity (rad/s).
    pub dq_norm: f64,
    /// Norm of the true spring force of the hand (N).
    pub force: f64,
    /// The hand holds the tool.
    pub holding: bool,
}

/// Where the hand is in its script.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum GripPhase {
    /// No velocity command has arrived yet.
    Waiting,
    /// Commands arrive; the hand grips at this world time (s).
    GripsAt(f64),
    /// The hand holds the tool and walks its path, since this world time (s).
    Holding(f64),
    /// The hand let go at this world time (s).
    LetGo(f64),
}

/// The transport scene: Sawyer, guiding hand and F/T signal chain, stepped together.
#[derive(Debug, Clone)]
pub struct TransportWorld {
    cfg: TransportWorldConfig,
    sawyer: SawyerWorld,
    operator: Option<TransportOperator>,
    sensor: SensorModel,
    phase: GripPhase,
    gripped_at: Option<f64>,
    /// Latest filtered reading (what the sensor outputs), sensor axes.
    reading: Wrench,
    /// Latest true wrench on the sensor (hand + load), sensor axes.
    truth: Wrench,
    trace: Vec<TruthSample>,
    next_trace: f64,
}

/// Upper bound of the trace length (1 h at 50 Hz), so a long `emulate all` stays bounded.
const TRACE_CAPACITY: usize = 180_000;

impl TransportWorld {
    /// A scene at rest; the hand grips `grip_delay` after the first velocity command.
    pub fn new(cfg: TransportWorldConfig) -> Self {
        let mut sawyer = SawyerWorld::new(cfg.sawyer.clone());
        sawyer.set_tool_load(cfg.tool_load);
        let sensor = SensorModel::new(cfg.seed.wrapping_add(1));
        let mut w = Self {
            sawyer,
            operator: None,
            sensor,
            phase: GripPhase::Waiting,
            gripped_at: None,
            reading: Wrench::zeros(),
            truth: Wrench::zeros(),
            trace: Vec::new(),
            next_trace: 0.0,
            cfg,
        };
        w.truth = w.sawyer.load_wrench_in(&w.cfg.hand_to_sensor);
        w.reading = w.sensor.sample(&w.truth, 0.0);
        w
    }

    /// The configuration.
    pub fn config(&self) -> &TransportWorldConfig {
        &self.cfg
    }

    /// The Sawyer.
    pub fn sawyer(&self) -> &SawyerWorld {
        &self.sawyer
    }

    /// The hand, once it gripped.
    pub fn operator(&self) -> Option<&TransportOperator> {
        self.operator.as_ref()
    }

    /// Where the hand is in its script.
    pub fn phase(&self) -> GripPhase {
        self.phase
    }

    /// The sensor frame's pose in the base now.
    pub fn sensor_pose(&self) -> Isometry3<f64> {
        self.sawyer.hand_pose() * self.cfg.hand_to_sensor
    }

    /// The latest sensor output (noise and 73 Hz low-pass applied), sensor axes, N and N·m.
    pub fn reading(&self) -> Wrench {
        self.reading
    }

    /// The latest true wrench on the sensor (hand + tool load), sensor axes.
    pub fn true_wrench(&self) -> Wrench {
        self.truth
    }

    /// The ground-truth trace so far.
    pub fn trace(&self) -> &[TruthSample] {
        &self.trace
    }

    /// Advance by `dt` (s) with the emulator's `target`: Sawyer, then the hand against the new
    /// tool pose, then the sensor chain.
    pub fn step(&mut self, dt: f64, target: &JointTarget) {
        if !(dt > 0.0 && dt.is_finite()) {
            return;
        }
        if self.phase == GripPhase::Waiting && matches!(target, JointTarget::Velocity(_)) {
            self.phase = GripPhase::GripsAt(self.sawyer.time() + self.cfg.grip_delay);
        }
        SawyerPhysics::step(&mut self.sawyer, dt, target);
        let now = self.sawyer.time();
        let pose = self.sensor_pose();
        if let GripPhase::GripsAt(t) = self.phase
            && now >= t
        {
            self.operator = Some(TransportOperator::new(
                self.cfg.operator.clone(),
                self.cfg.seed,
                &pose,
            ));
            self.phase = GripPhase::Holding(now);
            self.gripped_at = Some(now);
        }
        let hand = match self.operator.as_mut() {
            Some(op) => {
                let s = op.step(dt, &pose);
                if !s.holding
                    && let GripPhase::Holding(_) = self.phase
                {
                    self.phase = GripPhase::LetGo(now);
                }
                s.wrench
            }
            None => Wrench::zeros(),
        };
        self.truth = hand + self.sawyer.load_wrench_in(&self.cfg.hand_to_sensor);
        self.reading = self.sensor.sample(&self.truth, dt);
        if now + 1e-9 >= self.next_trace && self.trace.len() < TRACE_CAPACITY {
            // After a long step, skip the missed samples rather than crowd them together.
            self.next_trace = (self.next_trace + self.cfg.trace_period.max(1e-3)).max(now);
            let sample = self.truth_sample(&pose, &hand);
            self.trace.push(sample);
        }
    }

    fn truth_sample(&self, pose: &Isometry3<f64>, hand_wrench: &Wrench) -> TruthSample {
        let now = self.sawyer.time();
        let grip_point = (pose * Point3::from(self.cfg.operator.grip_offset)).coords;
        let (hand, holding) = match &self.operator {
            Some(op) => (op.hand().0, matches!(self.phase, GripPhase::Holding(_))),
            None => (grip_point, false),
        };
        let rpy = rpy_from_rotation(pose.rotation.to_rotation_matrix().matrix());
        TruthSample {
            time: now,
            since_grip: self.gripped_at.map_or(-1.0, |t| now - t),
            grip: [grip_point.x, grip_point.y, grip_point.z],
            hand: [hand.x, hand.y, hand.z],
            rpy: [rpy.x, rpy.y, rpy.z],
            dq_norm: self.sawyer.dq().norm(),
            force: hand_wrench.fixed_rows::<3>(0).norm(),
            holding,
        }
    }
}

/// A [`TransportWorld`] shared by the Sawyer emulator (as its [`SawyerPhysics`], which steps
/// it) and the Net F/T emulator (as its [`ForceSource`], which reads it).
/// Every grip-phase change is stamped with [`drivers::netft::mono_ns`], the clock the drivers
/// stamp samples with, so that a run's records can be aligned with the world's script.
#[derive(Debug, Clone)]
pub struct SharedTransportWorld(Arc<Mutex<Stamped>>);

/// The scene and the monotonic times of its phase changes.
#[derive(Debug)]
pub struct Stamped {
    /// The scene.
    pub world: TransportWorld,
    /// When the hand gripped ([`drivers::netft::mono_ns`]).
    pub gripped_mono_ns: Option<u64>,
    /// When the hand let go.
    pub let_go_mono_ns: Option<u64>,
}

impl SharedTransportWorld {
    /// Wraps a new scene.
    pub fn new(cfg: TransportWorldConfig) -> Self {
        Self(Arc::new(Mutex::new(Stamped {
            world: TransportWorld::new(cfg),
            gripped_mono_ns: None,
            let_go_mono_ns: None,
        })))
    }

    /// Locks the scene (a poisoned lock is recovered: the world has no invariants a panic in a
    /// reader could break).
    pub fn lock(&self) -> MutexGuard<'_, Stamped> {
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// A copy of the ground-truth trace.
    pub fn trace(&self) -> Vec<TruthSample> {
        self.lock().world.trace().to_vec()
    }
}

impl SawyerPhysics for SharedTransportWorld {
    fn step(&mut self, dt: f64, target: &JointTarget) {
        let mut g = self.lock();
        g.world.step(dt, target);
        match g.world.phase() {
            GripPhase::Holding(_) if g.gripped_mono_ns.is_none() => {
                g.gripped_mono_ns = Some(drivers::netft::mono_ns());
            }
            GripPhase::LetGo(_) if g.let_go_mono_ns.is_none() => {
                g.let_go_mono_ns = Some(drivers::netft::mono_ns());
            }
            _ => {}
        }
    }

    fn measure(&self) -> JointMeasurement {
        SawyerPhysics::measure(&self.lock().world.sawyer)
    }
}

/// The Net F/T emulator reads the world's latest sensor output; the emulator's clock `t` is
/// ignored (the world advances with the Sawyer's physics tick).
impl ForceSource for SharedTransportWorld {
    fn wrench(&mut self, _t: f64) -> [f64; 6] {
        let w = self.lock().world.reading();
        [w[0], w[1], w[2], w[3], w[4], w[5]]
    }
}

/// The Franka emulator's physics is the rigid-body [`PandaWorld`]. The emulator hands over
/// τ_c = τ_d + τ_f + τ_g with τ_g from [`FrankaPhysics::gravity_compensation`] at the current
/// q; the adapter removes that τ_g again and lets the world add its own nominal gravity
/// compensation at every integration stage (more exact than one value held for 1 ms).
/// Friction compensation is the world's own Gaz model at the current dq. A step the world
/// refuses (non-finite torque, divergence) leaves the arm where it is and is counted.
#[derive(Debug, Clone)]
pub struct PandaPhysics {
    world: PandaWorld,
    refused_steps: u64,
}

impl PandaPhysics {
    /// A Panda world (gravity compensation on, as the robot does it).
    pub fn new(cfg: PandaWorldConfig) -> Self {
        Self {
            world: PandaWorld::new(PandaWorldConfig {
                gravity_compensation: true,
                ..cfg
            }),
            refused_steps: 0,
        }
    }

    /// The world.
    pub fn world(&self) -> &PandaWorld {
        &self.world
    }

    /// Steps the world refused so far.
    pub fn refused_steps(&self) -> u64 {
        self.refused_steps
    }
}

impl Default for PandaPhysics {
    fn default() -> Self {
        Self::new(PandaWorldConfig::default())
    }
}

fn franka_array(j: &Joints) -> FrankaJoints {
    array(j)
}

impl FrankaPhysics for PandaPhysics {
    fn reset(&mut self, q: FrankaJoints) {
        self.world.set_state(&joints(&q), &Joints::zeros());
    }

    fn step(&mut self, tau_motor: &FrankaJoints, dt: f64) {
        let tau_d = joints(tau_motor) - self.world.gravity_nominal();
        if self.world.step(&tau_d, dt).is_err() {
            self.refused_steps += 1;
        }
    }

    fn q(&self) -> FrankaJoints {
        franka_array(self.world.q())
    }

    fn dq(&self) -> FrankaJoints {
        franka_array(self.world.dq())
    }

    fn gravity_compensation(&self) -> FrankaJoints {
        franka_array(&self.world.gravity_nominal())
    }

    fn friction_compensation(&self) -> FrankaJoints {
        if self.world.config().friction {
            franka_array(&controllers::model::panda::Panda::friction(self.world.dq()))
        } else {
            [0.0; 7]
        }
    }
}
