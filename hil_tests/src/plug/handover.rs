//! The shared handover scene of paper A §VI: one [`PandaWorld`] (Franka Hand, payloads unknown
//! to the robot's model) that is the Franka emulator's physics, the scripted
//! [`HandoverOperator`] stepping with it, whose hand orientation the station emulator's hand
//! MTw senses, and the gripper emulator coupled to both:
//!
//! - while the operator offers an object and the TCP is within reach, the object's width is
//!   put between the emulated Hand's fingers ([`FingerLink::set_object`]), so a grasp stalls
//!   at it;
//! - a grasp the Hand reports as holding attaches the object's mass, CoM and inertia to the
//!   true dynamics ([`PandaWorld::attach_object_between_fingers`]);
//! - an opening releases it ([`PandaWorld::release_held_object`]); the operator takes it
//!   back if the TCP is at the take-back place, else it is counted as dropped.
//!
//! The operator's script starts `start_delay` after the first commanded torque (the run has
//! calibrated the MTw and started its motion by then), so the calibration pose of eq. (18) is
//! the hand at rest. Everything is stepped by the Franka emulator's 1 kHz physics tick in world
//! time; with the same seed and the same commands the scene is bit-identical.

use std::sync::{Arc, Mutex, MutexGuard};

use controllers::handover::HandoverParams;
use controllers::model::Joints;
use controllers::model::panda::{Frame, Panda};
use drivers::franka::gripper_server::GripperControl;
use drivers::franka::gripper_sim::HandSim;
use drivers::franka::physics::{FrankaPhysics, Joints as FrankaJoints};
use drivers::xsens::motion::OrientationSource;
use drivers::xsens::motion::{EARTH_FIELD_AU, GRAVITY as MTW_GRAVITY, MotionSample};
use drivers::xsens::quat::{self, Quat};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::{PandaPhysics, franka_array, joints};
use crate::world::operator::{HandSample, HandoverConfig, HandoverOperator, HandoverPhase};
use crate::world::panda::{GraspObject, PandaWorldConfig};

/// The emulated Franka Hand as the scene sees it: where it places an object between the
/// fingers and whether the Hand reports it held.
pub trait FingerLink: Send {
    /// Put an object of `width` m between the fingers, or take it away (`None`).
    fn set_object(&mut self, width: Option<f64>);
    /// The Hand holds an object (a grasp stalled on it within its width band).
    fn is_grasped(&self) -> bool;
}

/// The gripper emulator's control handle.
impl FingerLink for GripperControl {
    fn set_object(&mut self, width: Option<f64>) {
        GripperControl::set_object(self, width);
    }

    fn is_grasped(&self) -> bool {
        self.state().is_some_and(|s| s.is_grasped)
    }
}

/// A Hand model stepped by its owner (unit tests).
impl FingerLink for Arc<Mutex<HandSim>> {
    fn set_object(&mut self, width: Option<f64>) {
        self.lock()
            .unwrap_or_else(|p| p.into_inner())
            .set_object(width);
    }

    fn is_grasped(&self) -> bool {
        self.lock()
            .unwrap_or_else(|p| p.into_inner())
            .state()
            .is_grasped
    }
}

/// Settings of a [`HandoverWorld`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandoverWorldConfig {
    /// The Panda (start at the ready pose, Hand mounted, friction on).
    pub panda: PandaWorldConfig,
    /// The operator's script and the objects it offers.
    pub operator: HandoverConfig,
    /// Seed of the operator's tremor and offer jitter.
    pub seed: u64,
    /// The script starts this long after the first commanded torque (s).
    pub start_delay: f64,
    /// Heading of the hand MTw's calibration pose in the MTw's ENU frame (rad). The angles of
    /// eq. (18) are relative to the calibration pose, but the bridge's VQF starts at heading 0
    /// and converges to the magnetic heading with a ≈ 9 s time constant: with a 1 s
    /// calibration any other heading drifts the angles by up to its value afterwards.
    pub mtw_heading: f64,
    /// Period of the ground-truth trace (s of world time).
    pub trace_period: f64,
}

impl Default for HandoverWorldConfig {
    /// [`HandoverWorldConfig::for_controller`] with paper A §VI's defaults.
    fn default() -> Self {
        Self::for_controller(&HandoverParams::default())
    }
}

/// TCP position of the Panda (with Hand) at `q`.
pub fn tcp_position(q: &[f64; 7]) -> Vector3<f64> {
    Panda::new(true)
        .pose(&joints(q), Frame::Tcp)
        .translation
        .vector
}

impl HandoverWorldConfig {
    /// The scene a handover controller with `params` runs against: the hand waits at the
    /// controller's p_h, its calibration frame is the controller's R_calib (eq. 18), it takes
    /// the objects back where the TCP is at `q_place`, and offers the four objects of
    /// [`GraspObject::presets`] (10 g, 0.3 kg, 0.8 kg, 1.5 kg, each its own width, CoM and
    /// inertia, none known to the controller).
    pub fn for_controller(params: &HandoverParams) -> Self {
        let r = params.r_calib;
        let operator = HandoverConfig {
            p_h: Vector3::from(params.hand_position),
            p_take_back: tcp_position(&params.q_place),
            r_calib: Matrix3::new(
                r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
            ),
            objects: GraspObject::presets().to_vec(),
            ..HandoverConfig::default()
        };
        Self {
            panda: PandaWorldConfig::default(),
            operator,
            seed: 11,
            start_delay: 0.5,
            mtw_heading: 0.0,
            trace_period: 0.01,
        }
    }
}

/// What happened to an object, in world time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ObjectEventKind {
    /// The operator put it between the fingers (the TCP reached the hand).
    Offered,
    /// The Hand held it: its payload joined the dynamics.
    Grasped,
    /// The Hand opened: it left the dynamics.
    Released,
    /// The operator took it back at the take-back place.
    Returned,
    /// Released away from the operator's hand.
    Dropped,
}

/// One event of the scene.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObjectEvent {
    /// World time (s).
    pub time: f64,
    /// Index of the object in the script.
    pub object: usize,
    /// What happened.
    pub kind: ObjectEventKind,
    /// True ‖p_TCP − p_hand‖ at the event (m).
    pub position_error: f64,
    /// True angle between the TCP frame and the hand frame at the event (rad).
    pub orientation_error: f64,
}

/// One ground-truth sample of the scene.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HandoverTruth {
    /// World time (s).
    pub time: f64,
    /// Script time (s; 0 until the script starts).
    pub script_time: f64,
    /// Script phase.
    pub phase: HandoverPhase,
    /// TCP position, base frame (m).
    pub tcp: [f64; 3],
    /// Hand position, base frame (m).
    pub hand: [f64; 3],
    /// MTw angles (α, β, γ) relative to calibration (rad), eq. (18).
    pub euler: [f64; 3],
    /// True ‖p_TCP − p_hand‖ (m).
    pub position_error: f64,
    /// True angle between the TCP frame and the hand frame (rad).
    pub orientation_error: f64,
    /// The object the robot holds, if any.
    pub held: Option<usize>,
    /// ‖q̇‖ (rad/s).
    pub dq_norm: f64,
}

/// Upper bound of the trace length (1 h at 100 Hz), so a long `emulate all` stays bounded.
const TRACE_CAPACITY: usize = 360_000;
/// Upper bound of the event list.
const EVENT_CAPACITY: usize = 10_000;

/// The handover scene; see the module docs.
pub struct HandoverWorld {
    cfg: HandoverWorldConfig,
    physics: PandaPhysics,
    operator: HandoverOperator,
    fingers: Option<Box<dyn FingerLink>>,
    /// World time at which the script starts, once a torque was commanded.
    script_start: Option<f64>,
    hand: HandSample,
    held: Option<usize>,
    offered: Option<usize>,
    returned_seen: usize,
    dropped_seen: usize,
    /// The width last put between the fingers (to write the link only on a change).
    finger_object: Option<f64>,
    events: Vec<ObjectEvent>,
    trace: Vec<HandoverTruth>,
    next_trace: f64,
    connections: u64,
}

impl std::fmt::Debug for HandoverWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HandoverWorld")
            .field("time", &self.time())
            .field("phase", &self.hand.phase)
            .field("held", &self.held)
            .field("events", &self.events.len())
            .finish_non_exhaustive()
    }
}

/// The rotation angle between two rotation matrices (rad).
fn angle_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let c = ((a.transpose() * b).trace() - 1.0) / 2.0;
    c.clamp(-1.0, 1.0).acos()
}

impl HandoverWorld {
    /// A scene at rest: the arm at `panda.q0`, the hand at rest holding the first object.
    pub fn new(cfg: HandoverWorldConfig) -> Self {
        let physics = PandaPhysics::new(cfg.panda.clone());
        let operator = HandoverOperator::new(cfg.operator.clone(), cfg.seed);
        let hand = operator.sample();
        Self {
            physics,
            operator,
            fingers: None,
            script_start: None,
            hand,
            held: None,
            offered: None,
            returned_seen: 0,
            dropped_seen: 0,
            finger_object: None,
            events: Vec::new(),
            trace: Vec::new(),
            next_trace: 0.0,
            connections: 0,
            cfg,
        }
    }

    /// Places the arm at `q` at rest (test set-up: stands in for a controller's reach).
    pub fn place_arm(&mut self, q: &FrankaJoints) {
        self.physics.world.set_state(&joints(q), &Joints::zeros());
    }

    /// Couples the emulated Hand (the gripper emulator's control handle).
    pub fn set_fingers(&mut self, fingers: Box<dyn FingerLink>) {
        self.fingers = Some(fingers);
        self.finger_object = None;
        self.sync_finger_object();
    }

    /// The configuration.
    pub fn config(&self) -> &HandoverWorldConfig {
        &self.cfg
    }

    /// The Panda and its payloads.
    pub fn panda(&self) -> &crate::world::panda::PandaWorld {
        &self.physics.world
    }

    /// The operator.
    pub fn operator(&self) -> &HandoverOperator {
        &self.operator
    }

    /// The operator's hand now.
    pub fn hand(&self) -> &HandSample {
        &self.hand
    }

    /// World time (s).
    pub fn time(&self) -> f64 {
        self.physics.world.time()
    }

    /// When the script started (world time), if it did.
    pub fn script_start(&self) -> Option<f64> {
        self.script_start
    }

    /// Events so far.
    pub fn events(&self) -> &[ObjectEvent] {
        &self.events
    }

    /// The ground-truth trace so far.
    pub fn trace(&self) -> &[HandoverTruth] {
        &self.trace
    }

    /// Steps the world refused (non-finite torque, divergence).
    pub fn refused_steps(&self) -> u64 {
        self.physics.refused_steps()
    }

    /// Robot connections seen (each resets the emulator's physics once).
    pub fn connections(&self) -> u64 {
        self.connections
    }

    /// True position error and orientation angle between the TCP and the hand now.
    pub fn tcp_to_hand(&self) -> (f64, f64) {
        let tcp = self.physics.world.frame_pose(Frame::Tcp);
        let r_tcp = tcp.rotation.to_rotation_matrix().into_inner();
        (
            (tcp.translation.vector - self.hand.position).norm(),
            angle_between(&r_tcp, &self.hand.orientation),
        )
    }

    fn event(&mut self, object: usize, kind: ObjectEventKind) {
        if self.events.len() >= EVENT_CAPACITY {
            return;
        }
        let (position_error, orientation_error) = self.tcp_to_hand();
        self.events.push(ObjectEvent {
            time: self.time(),
            object,
            kind,
            position_error,
            orientation_error,
        });
    }

    /// The width the Hand should see between its fingers: the held object's, or the offered
    /// one's.
    fn sync_finger_object(&mut self) {
        let w = &self.physics.world;
        let width = w
            .held_object()
            .or(w.object_between_fingers())
            .map(|o| o.width);
        if width != self.finger_object
            && let Some(f) = self.fingers.as_mut()
        {
            f.set_object(width);
        }
        self.finger_object = width;
    }

    fn index_of(&self, obj: Option<&GraspObject>) -> Option<usize> {
        let obj = obj?;
        self.cfg.operator.objects.iter().position(|o| o == obj)
    }

    /// One physics tick: the arm under the motor torque (gravity compensation included, as
    /// the emulator hands it over), then the script, the Hand coupling and the exchange.
    pub fn step(&mut self, tau_motor: &FrankaJoints, dt: f64) {
        if !(dt > 0.0 && dt.is_finite()) {
            return;
        }
        if self.script_start.is_none() {
            // The robot adds τ_g + τ_f to the user's torque τ_d; any τ_d ≠ 0 is a motion.
            let g = self.physics.gravity_compensation();
            let f = self.physics.friction_compensation();
            let commanded = (0..7).any(|j| (tau_motor[j] - g[j] - f[j]).abs() > 1e-9);
            if commanded {
                self.script_start = Some(self.time() + self.cfg.start_delay.max(0.0));
            }
        }
        FrankaPhysics::step(&mut self.physics, tau_motor, dt);
        let running = self.script_start.is_some_and(|t| self.time() >= t);
        if running {
            self.hand = self.operator.step(dt);
        }
        // The Hand's report drives the payload: held → attached, opened → released.
        let grasped = self.fingers.as_ref().is_some_and(|f| f.is_grasped());
        let world = &mut self.physics.world;
        if grasped && world.held_object().is_none() && world.object_between_fingers().is_some() {
            world.attach_object_between_fingers();
        } else if !grasped && world.held_object().is_some() {
            world.release_held_object();
        }
        if running {
            self.operator.interact(&mut self.physics.world);
            self.hand = self.operator.sample();
        }
        self.sync_finger_object();
        self.record_events();
        let now = self.time();
        if now + 1e-9 >= self.next_trace && self.trace.len() < TRACE_CAPACITY {
            self.next_trace = (self.next_trace + self.cfg.trace_period.max(1e-3)).max(now);
            let sample = self.truth_sample();
            self.trace.push(sample);
        }
    }

    fn record_events(&mut self) {
        let offered = self.index_of(self.physics.world.object_between_fingers());
        if let Some(i) = offered
            && self.offered != Some(i)
        {
            self.event(i, ObjectEventKind::Offered);
        }
        self.offered = offered;
        let held = self.index_of(self.physics.world.held_object());
        if held != self.held {
            if let Some(i) = self.held {
                self.event(i, ObjectEventKind::Released);
            }
            if let Some(i) = held {
                self.event(i, ObjectEventKind::Grasped);
            }
            self.held = held;
        }
        while self.returned_seen < self.operator.returned().len() {
            let i = self.operator.returned()[self.returned_seen];
            self.returned_seen += 1;
            self.event(i, ObjectEventKind::Returned);
        }
        while self.dropped_seen < self.operator.dropped().len() {
            let i = self.operator.dropped()[self.dropped_seen];
            self.dropped_seen += 1;
            self.event(i, ObjectEventKind::Dropped);
        }
    }

    fn truth_sample(&self) -> HandoverTruth {
        let tcp = self.physics.world.frame_pose(Frame::Tcp).translation.vector;
        let (position_error, orientation_error) = self.tcp_to_hand();
        let h = &self.hand;
        HandoverTruth {
            time: self.time(),
            script_time: h.time,
            phase: h.phase,
            tcp: [tcp.x, tcp.y, tcp.z],
            hand: [h.position.x, h.position.y, h.position.z],
            euler: [h.euler.x, h.euler.y, h.euler.z],
            position_error,
            orientation_error,
            held: self.held,
            dq_norm: self.physics.world.dq().norm(),
        }
    }

    /// What the hand MTw senses now: orientation `Rz(heading)·R_calib·rel` in ENU (rel being
    /// the eq. (18) rotation Rz(γ)Ry(β)Rx(α) relative to calibration), the body angular rate,
    /// the specific force and the earth's field in sensor axes.
    pub fn mtw_sample(&self) -> MotionSample {
        let h = &self.hand;
        // Before the script runs the hand is frozen at its first sample: no rate, no
        // acceleration (the sample's tremor derivatives would make the gyro drift).
        let moving = self.script_start.is_some_and(|t| self.time() >= t);
        let (rate, acc) = if moving {
            (h.angular_rate, h.acceleration)
        } else {
            (Vector3::zeros(), Vector3::zeros())
        };
        let heading = quat::from_zyx(0.0, 0.0, self.cfg.mtw_heading);
        let rc = self.cfg.operator.r_calib;
        let calib = quat::from_matrix([
            [rc[(0, 0)], rc[(0, 1)], rc[(0, 2)]],
            [rc[(1, 0)], rc[(1, 1)], rc[(1, 2)]],
            [rc[(2, 0)], rc[(2, 1)], rc[(2, 2)]],
        ]);
        let rel: Quat = h.quaternion;
        let orientation = quat::normalize(quat::mul(quat::mul(heading, calib), rel));
        // The robot base frame is ENU turned by the heading about z (both z up).
        let a = quat::rotate(heading, [acc.x, acc.y, acc.z]);
        MotionSample {
            orientation,
            angular_rate: [rate.x, rate.y, rate.z],
            specific_force: quat::rotate_inv(orientation, [a[0], a[1], a[2] + MTW_GRAVITY]),
            magnetic_field: quat::rotate_inv(orientation, EARTH_FIELD_AU),
        }
    }
}

/// A [`HandoverWorld`] shared by the Franka emulator (its physics, which steps it), the
/// station emulator (the hand MTw's [`OrientationSource`], which reads it) and the demo.
#[derive(Debug, Clone)]
pub struct SharedHandoverWorld(Arc<Mutex<HandoverWorld>>);

impl SharedHandoverWorld {
    /// Wraps a new scene.
    pub fn new(cfg: HandoverWorldConfig) -> Self {
        Self(Arc::new(Mutex::new(HandoverWorld::new(cfg))))
    }

    /// Locks the scene (a poisoned lock is recovered: a panic in a reader breaks nothing).
    pub fn lock(&self) -> MutexGuard<'_, HandoverWorld> {
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The Franka emulator's physics factory: every connection gets this scene.
    pub fn physics_factory(&self) -> drivers::franka::emulator::PhysicsFactory {
        let w = self.clone();
        Arc::new(move || Box::new(w.clone()))
    }

    /// The hand MTw's orientation source.
    pub fn hand_mtw(&self) -> Box<dyn OrientationSource> {
        Box::new(self.clone())
    }
}

/// The emulator resets its physics on every connection. The scene is one robot: the first
/// reset places the arm, later ones (a reconnect after a reflex, `bridge recover`) leave it
/// where it is, at rest, as a real robot would be.
impl FrankaPhysics for SharedHandoverWorld {
    fn reset(&mut self, q: FrankaJoints) {
        let mut w = self.lock();
        w.connections += 1;
        if w.connections == 1 && w.time() == 0.0 {
            w.physics.reset(q);
        } else {
            let q_now = *w.physics.world.q();
            w.physics.world.set_state(&q_now, &Joints::zeros());
        }
    }

    fn step(&mut self, tau_motor: &FrankaJoints, dt: f64) {
        self.lock().step(tau_motor, dt);
    }

    fn q(&self) -> FrankaJoints {
        franka_array(self.lock().physics.world.q())
    }

    fn dq(&self) -> FrankaJoints {
        franka_array(self.lock().physics.world.dq())
    }

    fn gravity_compensation(&self) -> FrankaJoints {
        self.lock().physics.gravity_compensation()
    }

    fn friction_compensation(&self) -> FrankaJoints {
        self.lock().physics.friction_compensation()
    }
}

/// The hand MTw reads the scene's latest hand; the emulator's clock `t` is ignored (the scene
/// advances with the Franka's physics tick).
impl OrientationSource for SharedHandoverWorld {
    fn sample(&mut self, _t: f64) -> MotionSample {
        self.lock().mtw_sample()
    }
}
