//! The simulated Franka Panda: rigid-body dynamics from the Gaz et al. feasible parameters (with
//! the Franka Hand), Gaz friction, the robot's own gravity compensation computed from its nominal
//! model, a gripper whose grasp attaches a payload unknown to that nominal model, and the limit
//! checks the FCI emulator turns into reflexes.
//!
//! Integration: classical fourth-order Runge–Kutta on (q, dq) at sub-steps of at most
//! [`PandaWorldConfig::max_substep`] (default 0.5 ms, i.e. 2 kHz; commanded torque held over a
//! `step`). RK4 rather than semi-implicit Euler because the Panda's Hamiltonian is not separable
//! (M depends on q), so semi-implicit Euler loses its symplectic advantage and is only first
//! order, while RK4's error is fourth order: energy drift over seconds stays at the 1e-7 J level
//! (see `tests/world_panda.rs`). The stiffest term is Gaz friction near zero velocity
//! (slope φ1·φ2/4 ≈ 1.5 N·m·s/rad on joint 7 against ≈ 0.0067 kg·m²: time constant ≈ 4.6 ms),
//! well inside RK4's stability region at 0.5 ms.

use controllers::model::panda::{
    Frame, Panda, Payload, finger_inertia, hand_inertia, link_inertias,
};
use controllers::model::{Jacobian, JointLimits, JointMatrix, Joints, RigidBodyInertia};
use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};

use super::{Wrench, gravity_vector};

/// The FCI "ready" pose q = (0, −π/4, 0, −3π/4, 0, π/2, π/4).
pub const Q_READY: [f64; 7] = [
    0.0,
    -std::f64::consts::FRAC_PI_4,
    0.0,
    -3.0 * std::f64::consts::FRAC_PI_4,
    0.0,
    std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_4,
];

/// Largest finger opening of the Franka Hand (m).
pub const GRIPPER_MAX_WIDTH: f64 = 0.08;

/// Fastest finger speed of the Franka Hand (m/s, opening width rate).
pub const GRIPPER_MAX_SPEED: f64 = 0.1;

/// Largest `dt` one [`PandaWorld::step`] accepts (s).
pub const MAX_STEP_DT: f64 = 1.0;

/// Settings of a [`PandaWorld`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PandaWorldConfig {
    /// Initial joint positions (rad).
    pub q0: Joints,
    /// Longest integration sub-step (s); each `step` is split into equal sub-steps no longer.
    pub max_substep: f64,
    /// Gaz et al. joint friction on (`true`) or off.
    pub friction: bool,
    /// The robot adds its own gravity compensation (nominal model) to the commanded torque, as
    /// the real robot does in torque control. Off only for physics tests.
    pub gravity_compensation: bool,
    /// The Franka Hand is mounted (its mass is in both the true and the nominal model).
    pub with_hand: bool,
    /// The end-effector frame reported in [`PandaState::o_t_ee`].
    pub ee_frame: Frame,
}

impl Default for PandaWorldConfig {
    fn default() -> Self {
        Self {
            q0: Joints::from_column_slice(&Q_READY),
            max_substep: 0.0005,
            friction: true,
            gravity_compensation: true,
            with_hand: true,
            ee_frame: Frame::Tcp,
        }
    }
}

/// An object the operator can offer and the gripper can grasp: its width between the fingers
/// and its inertial parameters in the hand frame (`panda_hand`). Unknown to the robot's model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspObject {
    /// Short name for logs.
    pub name: String,
    /// Width of the object where the fingers close on it (m).
    pub width: f64,
    /// Mass, centre of mass and inertia about the CoM, in `panda_hand` axes and origin.
    pub body: RigidBodyInertia,
}

/// Inertia `[ixx, ixy, ixz, iyy, iyz, izz]` of a solid box of mass `m` and sides `a, b, c` (m).
fn box_inertia(m: f64, a: f64, b: f64, c: f64) -> [f64; 6] {
    let k = m / 12.0;
    [
        k * (b * b + c * c),
        0.0,
        0.0,
        k * (a * a + c * c),
        0.0,
        k * (a * a + b * b),
    ]
}

impl GraspObject {
    /// A solid box of sides `(x, y, z)` grasped across `y` (its width), with its centre `com`
    /// in the hand frame.
    pub fn solid_box(name: &str, mass: f64, sides: [f64; 3], com: [f64; 3]) -> Self {
        Self {
            name: name.to_owned(),
            width: sides[1],
            body: RigidBodyInertia::new(mass, com, box_inertia(mass, sides[0], sides[1], sides[2])),
        }
    }

    /// 10 g foam block, 30 mm wide, centred between the fingertips.
    pub fn foam_10g() -> Self {
        Self::solid_box("foam_10g", 0.01, [0.03, 0.03, 0.03], [0.0, 0.0, 0.1034])
    }

    /// 0.3 kg box, 50 mm wide, its centre 1 cm below the TCP.
    pub fn box_300g() -> Self {
        Self::solid_box("box_300g", 0.3, [0.06, 0.05, 0.08], [0.0, 0.0, 0.1134])
    }

    /// 0.8 kg bottle-like block, 60 mm wide, CoM 4 cm below the TCP and 1 cm off-axis.
    pub fn bottle_800g() -> Self {
        Self::solid_box("bottle_800g", 0.8, [0.06, 0.06, 0.2], [0.01, 0.0, 0.1434])
    }

    /// 1.5 kg block, 70 mm wide, CoM 5 cm below the TCP, 2 cm off-axis.
    pub fn block_1500g() -> Self {
        Self::solid_box("block_1500g", 1.5, [0.1, 0.07, 0.12], [0.02, 0.0, 0.1534])
    }

    /// The four presets (10 g, 0.3 kg, 0.8 kg, 1.5 kg), paper A §VI's "few grams up to 1.5 kg".
    pub fn presets() -> [Self; 4] {
        [
            Self::foam_10g(),
            Self::box_300g(),
            Self::bottle_800g(),
            Self::block_1500g(),
        ]
    }

    /// The object as a payload of the robot model.
    pub fn payload(&self) -> Payload {
        Payload {
            body: self.body,
            frame: Frame::Hand,
        }
    }
}

/// Parameters of a grasp command (libfranka `Gripper::grasp`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GraspCommand {
    /// Expected object width (m).
    pub width: f64,
    /// Closing speed (m/s).
    pub speed: f64,
    /// Grasp force (N); recorded, not simulated.
    pub force: f64,
    /// Accepted shortfall below `width` (m).
    pub epsilon_inner: f64,
    /// Accepted excess above `width` (m).
    pub epsilon_outer: f64,
}

/// What the fingers are doing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum GripperMotion {
    /// Standing still.
    Idle,
    /// Moving to `target` at `speed` (move or homing).
    Moving {
        /// Target width (m).
        target: f64,
        /// Speed (m/s).
        speed: f64,
    },
    /// Closing on an object.
    Grasping(GraspCommand),
}

/// The gripper's observable state (what the gripper protocol reports).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GripperState {
    /// Current finger opening (m).
    pub width: f64,
    /// Largest opening (m).
    pub max_width: f64,
    /// An object is held.
    pub is_grasped: bool,
    /// The current motion.
    pub motion: GripperMotion,
    /// Outcome of the last finished command (`true` = success), `None` while one runs.
    pub last_result: Option<bool>,
}

/// A joint limit the state has crossed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum LimitKind {
    /// Below `q_min`.
    PositionLower,
    /// Above `q_max`.
    PositionUpper,
    /// `|dq| > dq_max`.
    Velocity,
}

/// First limit found crossed, for the emulator's reflex (`joint_position_limits_violation`,
/// `joint_velocity_violation`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LimitViolation {
    /// Joint index 0..6.
    pub joint: usize,
    /// Which limit.
    pub kind: LimitKind,
    /// The offending value (rad or rad/s).
    pub value: f64,
    /// The limit crossed (rad or rad/s).
    pub limit: f64,
}

/// Errors of [`PandaWorld::step`]; the state is unchanged when one is returned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PandaWorldError {
    /// A commanded torque was NaN or infinite.
    #[error("commanded torque is not finite")]
    NonFiniteTorque,
    /// `dt` was not in (0, MAX_STEP_DT].
    #[error("step dt {0} s out of range")]
    BadDt(f64),
    /// The integration produced a non-finite state (M not positive definite).
    #[error("integration diverged")]
    Diverged,
}

/// Everything an FCI robot state needs, as the real robot would measure it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PandaState {
    /// Simulated time since start (s).
    pub time: f64,
    /// Joint positions (rad).
    pub q: Joints,
    /// Joint velocities (rad/s).
    pub dq: Joints,
    /// Joint accelerations (rad/s²) at the end of the last step.
    pub ddq: Joints,
    /// Measured link-side joint torques (N·m): motor torque minus friction; includes gravity.
    pub tau_j: Joints,
    /// Last commanded torque, without gravity (N·m).
    pub tau_j_d: Joints,
    /// Rate of `tau_j` over the last step (N·m/s).
    pub dtau_j: Joints,
    /// Gravity torque the robot thinks it compensates: nominal model (arm + hand), no payload.
    pub gravity: Joints,
    /// External torque estimate from the nominal model, M·ddq + c + g − τ_J (N·m): the torque
    /// the environment and any unknown payload exert on the joints (unfiltered).
    pub tau_ext_hat: Joints,
    /// End-effector pose in the base frame, column-major 4×4 (libfranka `O_T_EE`).
    pub o_t_ee: [f64; 16],
    /// The gripper.
    pub gripper: GripperState,
}

/// The simulated Panda. See the module doc for the physics.
#[derive(Debug, Clone)]
pub struct PandaWorld {
    cfg: PandaWorldConfig,
    /// The true dynamics: arm, hand, and the held object if any.
    truth: Panda,
    /// The robot's own model used for gravity compensation: arm and hand only.
    nominal: Panda,
    time: f64,
    q: Joints,
    dq: Joints,
    ddq: Joints,
    tau_j: Joints,
    dtau_j: Joints,
    tau_j_d: Joints,
    braked: bool,
    external_wrench: Option<Wrench>,
    gripper_width: f64,
    motion: GripperMotion,
    last_result: Option<bool>,
    between_fingers: Option<GraspObject>,
    held: Option<GraspObject>,
    released: Option<GraspObject>,
}

impl PandaWorld {
    /// A robot at rest at `cfg.q0`, fingers fully open, nothing held.
    pub fn new(cfg: PandaWorldConfig) -> Self {
        let truth = Panda::new(cfg.with_hand);
        let nominal = Panda::new(cfg.with_hand);
        let q = cfg.q0;
        let mut w = Self {
            truth,
            nominal,
            time: 0.0,
            q,
            dq: Joints::zeros(),
            ddq: Joints::zeros(),
            tau_j: Joints::zeros(),
            dtau_j: Joints::zeros(),
            tau_j_d: Joints::zeros(),
            braked: false,
            external_wrench: None,
            gripper_width: GRIPPER_MAX_WIDTH,
            motion: GripperMotion::Idle,
            last_result: None,
            between_fingers: None,
            held: None,
            released: None,
            cfg,
        };
        w.tau_j = w.motor_torque(&q, &Joints::zeros());
        w
    }

    /// The configuration in use.
    pub fn config(&self) -> &PandaWorldConfig {
        &self.cfg
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Joint positions (rad).
    pub fn q(&self) -> &Joints {
        &self.q
    }

    /// Joint velocities (rad/s).
    pub fn dq(&self) -> &Joints {
        &self.dq
    }

    /// Joint accelerations at the end of the last step (rad/s²).
    pub fn ddq(&self) -> &Joints {
        &self.ddq
    }

    /// Measured joint torques τ_J (N·m).
    pub fn tau_j(&self) -> &Joints {
        &self.tau_j
    }

    /// Place the robot at `q` with velocity `dq` (test set-up, emulator reset).
    pub fn set_state(&mut self, q: &Joints, dq: &Joints) {
        self.q = *q;
        self.dq = *dq;
        self.ddq = Joints::zeros();
        self.tau_j = self.motor_torque(q, dq);
        self.dtau_j = Joints::zeros();
    }

    /// Engage (`true`) or release the brakes. Braked, the joints do not move whatever the
    /// command (what the robot does after a reflex or when the user stop is pressed).
    pub fn set_brakes(&mut self, on: bool) {
        self.braked = on;
        if on {
            self.dq = Joints::zeros();
            self.ddq = Joints::zeros();
        }
    }

    /// Whether the brakes are engaged.
    pub fn braked(&self) -> bool {
        self.braked
    }

    /// Apply (`Some`) or remove an external wrench at the end-effector frame's origin, base
    /// axes `[fx fy fz tx ty tz]` (a push by the operator, a contact).
    pub fn set_external_wrench(&mut self, wrench: Option<Wrench>) {
        self.external_wrench = wrench;
    }

    /// The true joint-space inertia M(q) at the current q (with the held object).
    pub fn mass_matrix(&self) -> JointMatrix {
        self.truth.mass_matrix(&self.q)
    }

    /// The true gravity torque g(q) at the current q (with the held object).
    pub fn gravity_true(&self) -> Joints {
        self.truth.gravity(&self.q)
    }

    /// The gravity the robot compensates (nominal model: no unknown payload) at the current q.
    pub fn gravity_nominal(&self) -> Joints {
        self.nominal.gravity(&self.q)
    }

    /// The end-effector pose in the base frame.
    pub fn ee_pose(&self) -> Isometry3<f64> {
        self.truth.pose(&self.q, self.cfg.ee_frame)
    }

    /// Pose of any hand frame in the base frame.
    pub fn frame_pose(&self, frame: Frame) -> Isometry3<f64> {
        self.truth.pose(&self.q, frame)
    }

    /// Base-axes Jacobian of the end-effector frame at the current q.
    pub fn ee_jacobian(&self) -> Jacobian {
        self.truth.jacobian(&self.q, self.cfg.ee_frame)
    }

    /// FCI joint limits of the Panda.
    pub fn limits() -> JointLimits {
        Panda::limits()
    }

    /// Kinetic and potential energy (J) of the true system, potential zero at base height.
    pub fn energy(&self) -> (f64, f64) {
        let m = self.truth.mass_matrix(&self.q);
        let kinetic = 0.5 * self.dq.dot(&(m * self.dq));
        (kinetic, self.potential_energy())
    }

    fn potential_energy(&self) -> f64 {
        let g = gravity_vector();
        let poses = self.truth.link_poses(&self.q);
        let mut v = 0.0;
        let mut add = |pose: &Isometry3<f64>, b: &RigidBodyInertia| {
            let c = pose * nalgebra::Point3::from(b.com);
            v -= b.mass * g.dot(&c.coords);
        };
        for (pose, body) in poses.iter().zip(link_inertias().iter()) {
            add(pose, body);
        }
        let hand = self.truth.pose(&self.q, Frame::Hand);
        if self.cfg.with_hand {
            add(&hand, &hand_inertia());
            add(&hand, &finger_inertia());
            add(&hand, &finger_inertia());
        }
        if let Some(obj) = &self.held {
            add(&hand, &obj.body);
        }
        v
    }

    /// First joint position or velocity limit the current state crosses, joints in order,
    /// positions before velocities.
    pub fn limit_violation(&self) -> Option<LimitViolation> {
        let l = Panda::limits();
        for j in 0..7 {
            if self.q[j] < l.q_min[j] {
                return Some(LimitViolation {
                    joint: j,
                    kind: LimitKind::PositionLower,
                    value: self.q[j],
                    limit: l.q_min[j],
                });
            }
            if self.q[j] > l.q_max[j] {
                return Some(LimitViolation {
                    joint: j,
                    kind: LimitKind::PositionUpper,
                    value: self.q[j],
                    limit: l.q_max[j],
                });
            }
        }
        (0..7)
            .find(|&j| self.dq[j].abs() > l.dq_max[j])
            .map(|j| LimitViolation {
                joint: j,
                kind: LimitKind::Velocity,
                value: self.dq[j],
                limit: l.dq_max[j],
            })
    }

    /// Link-side torque the motors deliver for the current command, before friction.
    fn motor_torque(&self, q: &Joints, _dq: &Joints) -> Joints {
        if self.cfg.gravity_compensation {
            self.tau_j_d + self.nominal.gravity(q)
        } else {
            self.tau_j_d
        }
    }

    fn friction(&self, dq: &Joints) -> Joints {
        if self.cfg.friction {
            Panda::friction(dq)
        } else {
            Joints::zeros()
        }
    }

    fn external_torque(&self, q: &Joints) -> Joints {
        match &self.external_wrench {
            Some(w) => self.truth.jacobian(q, self.cfg.ee_frame).transpose() * w,
            None => Joints::zeros(),
        }
    }

    /// ddq = M⁻¹(τ_motor − τ_f + τ_ext − c − g), true model.
    fn acceleration(&self, q: &Joints, dq: &Joints) -> Option<Joints> {
        let tau = self.motor_torque(q, dq) - self.friction(dq) + self.external_torque(q);
        self.truth.forward_dynamics(q, dq, &tau)
    }

    fn rk4(&self, q: &Joints, dq: &Joints, h: f64) -> Option<(Joints, Joints)> {
        let a1 = self.acceleration(q, dq)?;
        let (q2, v2) = (q + dq * (0.5 * h), dq + a1 * (0.5 * h));
        let a2 = self.acceleration(&q2, &v2)?;
        let (q3, v3) = (q + v2 * (0.5 * h), dq + a2 * (0.5 * h));
        let a3 = self.acceleration(&q3, &v3)?;
        let (q4, v4) = (q + v3 * h, dq + a3 * h);
        let a4 = self.acceleration(&q4, &v4)?;
        let qn = q + (dq + v2 * 2.0 + v3 * 2.0 + v4) * (h / 6.0);
        let vn = dq + (a1 + a2 * 2.0 + a3 * 2.0 + a4) * (h / 6.0);
        Some((qn, vn))
    }

    /// Advance by `dt` with the commanded torque `tau_d` (user torque WITHOUT gravity, as in
    /// FCI torque control) held constant. The robot adds its nominal gravity compensation; the
    /// true dynamics include any held object. The gripper advances by the same `dt`.
    pub fn step(&mut self, tau_d: &Joints, dt: f64) -> Result<(), PandaWorldError> {
        if !(dt > 0.0 && dt <= MAX_STEP_DT) {
            return Err(PandaWorldError::BadDt(dt));
        }
        if tau_d.iter().any(|t| !t.is_finite()) {
            return Err(PandaWorldError::NonFiniteTorque);
        }
        let prev_cmd = self.tau_j_d;
        self.tau_j_d = *tau_d;
        let tau_j_prev = self.tau_j;
        if self.braked {
            // The brakes take whatever the link needs to stay put.
            self.tau_j = self.truth.gravity(&self.q) - self.external_torque(&self.q);
        } else {
            let n = (dt / self.cfg.max_substep).ceil().max(1.0) as usize;
            let h = dt / n as f64;
            let (mut q, mut dq) = (self.q, self.dq);
            for _ in 0..n {
                match self.rk4(&q, &dq, h) {
                    Some((qn, vn)) if qn.iter().chain(vn.iter()).all(|x| x.is_finite()) => {
                        q = qn;
                        dq = vn;
                    }
                    _ => {
                        self.tau_j_d = prev_cmd;
                        return Err(PandaWorldError::Diverged);
                    }
                }
            }
            let Some(ddq) = self.acceleration(&q, &dq) else {
                self.tau_j_d = prev_cmd;
                return Err(PandaWorldError::Diverged);
            };
            self.q = q;
            self.dq = dq;
            self.ddq = ddq;
            self.tau_j = self.motor_torque(&q, &dq) - self.friction(&dq);
        }
        self.dtau_j = (self.tau_j - tau_j_prev) / dt;
        self.time += dt;
        self.step_gripper(dt);
        Ok(())
    }

    /// The full measured state.
    pub fn state(&self) -> PandaState {
        let t = self.truth.pose_matrix(&self.q, self.cfg.ee_frame);
        let mut o_t_ee = [0.0; 16];
        o_t_ee.copy_from_slice(t.as_slice());
        let nominal_id = self.nominal.rnea(&self.q, &self.dq, &self.ddq);
        PandaState {
            time: self.time,
            q: self.q,
            dq: self.dq,
            ddq: self.ddq,
            tau_j: self.tau_j,
            tau_j_d: self.tau_j_d,
            dtau_j: self.dtau_j,
            gravity: self.nominal.gravity(&self.q),
            tau_ext_hat: nominal_id - self.tau_j,
            o_t_ee,
            gripper: self.gripper(),
        }
    }

    // ---------------------------------------------------------------- gripper

    /// The gripper's state.
    pub fn gripper(&self) -> GripperState {
        GripperState {
            width: self.gripper_width,
            max_width: GRIPPER_MAX_WIDTH,
            is_grasped: self.held.is_some(),
            motion: self.motion,
            last_result: self.last_result,
        }
    }

    /// Put an object between the open fingers (`None` takes it away again); the next grasp
    /// closes on it. Ignored while an object is held.
    pub fn set_object_between_fingers(&mut self, object: Option<GraspObject>) {
        if self.held.is_none() {
            self.between_fingers = object;
        }
    }

    /// The object between the fingers, not yet grasped.
    pub fn object_between_fingers(&self) -> Option<&GraspObject> {
        self.between_fingers.as_ref()
    }

    /// The held object, if a grasp succeeded.
    pub fn held_object(&self) -> Option<&GraspObject> {
        self.held.as_ref()
    }

    /// The object let go by the last release, once (the operator or the table takes it).
    pub fn take_released_object(&mut self) -> Option<GraspObject> {
        self.released.take()
    }

    /// The object between the fingers is grasped now, its opening taken as the finger width,
    /// and attached to the true dynamics (not to the nominal model): for a gripper simulated
    /// elsewhere (the gripper emulator) that reports a successful grasp. Returns whether an
    /// object was there to attach.
    pub fn attach_object_between_fingers(&mut self) -> bool {
        if self.held.is_some() {
            return false;
        }
        let Some(obj) = self.between_fingers.take() else {
            return false;
        };
        self.gripper_width = obj.width;
        self.motion = GripperMotion::Idle;
        self.last_result = Some(true);
        self.truth.set_payload(Some(obj.payload()));
        self.held = Some(obj);
        true
    }

    /// The held object leaves the fingers (a gripper simulated elsewhere opened): it leaves
    /// the dynamics and is offered to [`PandaWorld::take_released_object`].
    pub fn release_held_object(&mut self) {
        self.release();
    }

    /// Move the fingers to `width` at `speed` (libfranka `Gripper::move`). Opening releases a
    /// held object: it leaves the dynamics and `is_grasped` clears.
    pub fn gripper_move(&mut self, width: f64, speed: f64) {
        let target = clean(width, 0.0, GRIPPER_MAX_WIDTH);
        if let Some(obj) = &self.held {
            if target > obj.width {
                self.release();
            } else {
                // Squeezing the held object further: nothing moves.
                self.motion = GripperMotion::Idle;
                self.last_result = Some(false);
                return;
            }
        }
        self.motion = GripperMotion::Moving {
            target,
            speed: clean(speed, 0.0, GRIPPER_MAX_SPEED),
        };
        self.last_result = None;
    }

    /// Open fully at top speed (libfranka `Gripper::homing`; releases a held object).
    pub fn gripper_homing(&mut self) {
        self.gripper_move(GRIPPER_MAX_WIDTH, GRIPPER_MAX_SPEED);
    }

    /// Close on an object (libfranka `Gripper::grasp`): the fingers close at `speed` until they
    /// touch the object between them or close fully; the grasp succeeds iff the final opening d
    /// satisfies width − ε_inner ≤ d ≤ width + ε_outer, and a successful grasp attaches the
    /// object's mass to the true dynamics (not to the robot's nominal model).
    pub fn gripper_grasp(&mut self, cmd: GraspCommand) {
        if self.held.is_some() {
            // Already holding: the real gripper re-grasps in place; keep it held.
            self.last_result = Some(true);
            self.motion = GripperMotion::Idle;
            return;
        }
        let mut c = cmd;
        c.speed = clean(c.speed, 0.0, GRIPPER_MAX_SPEED);
        self.motion = GripperMotion::Grasping(c);
        self.last_result = None;
    }

    /// Stop the fingers where they are (libfranka `Gripper::stop`); a held object stays held.
    pub fn gripper_stop(&mut self) {
        self.motion = GripperMotion::Idle;
        self.last_result = Some(true);
    }

    fn release(&mut self) {
        if let Some(obj) = self.held.take() {
            self.truth.set_payload(None);
            self.released = Some(obj);
        }
    }

    fn step_gripper(&mut self, dt: f64) {
        match self.motion {
            GripperMotion::Idle => {}
            GripperMotion::Moving { target, speed } => {
                // A move that closes onto an object stops at it and fails.
                let stop = match &self.between_fingers {
                    Some(o) if target < o.width && self.gripper_width >= o.width => o.width,
                    _ => target,
                };
                self.gripper_width = approach(self.gripper_width, stop, speed * dt);
                if self.gripper_width == stop {
                    self.motion = GripperMotion::Idle;
                    self.last_result = Some(stop == target);
                }
            }
            GripperMotion::Grasping(c) => {
                let stop = match &self.between_fingers {
                    Some(o) if self.gripper_width >= o.width => o.width,
                    _ => 0.0,
                };
                self.gripper_width = approach(self.gripper_width, stop, c.speed * dt);
                if self.gripper_width == stop {
                    self.motion = GripperMotion::Idle;
                    let d = self.gripper_width;
                    let ok = d >= c.width - c.epsilon_inner && d <= c.width + c.epsilon_outer;
                    let ok = ok && self.between_fingers.is_some();
                    self.last_result = Some(ok);
                    if ok && let Some(obj) = self.between_fingers.take() {
                        self.truth.set_payload(Some(obj.payload()));
                        self.held = Some(obj);
                    }
                }
            }
        }
    }
}

/// `x` moved towards `target` by at most `step`.
fn approach(x: f64, target: f64, step: f64) -> f64 {
    if (target - x).abs() <= step {
        target
    } else {
        x + step.copysign(target - x)
    }
}

/// `x` clamped into `[lo, hi]`, NaN mapped to `lo`.
fn clean(x: f64, lo: f64, hi: f64) -> f64 {
    if x.is_nan() { lo } else { x.clamp(lo, hi) }
}

/// Gravity torque that a body `b` (in `frame`) adds at `q`: −J_cᵀ·m·g, for tests and
/// emulators that want the expected effect of a payload.
pub fn payload_gravity_torque(q: &Joints, b: &RigidBodyInertia, frame: Frame) -> Joints {
    let model = Panda::new(false);
    let flange_to_frame =
        model.pose(&Joints::zeros(), Frame::Flange).inverse() * model.pose(&Joints::zeros(), frame);
    let to_com = flange_to_frame * Isometry3::translation(b.com.x, b.com.y, b.com.z);
    let (_, jb, _) = model.tool_kinematics(q, &to_com);
    let f: Vector3<f64> = gravity_vector() * b.mass;
    -(jb.fixed_view::<3, 7>(0, 0).transpose() * f)
}
