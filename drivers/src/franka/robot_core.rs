//! The emulated robot's controller logic, free of sockets and clocks: one [`RobotCore::tick`]
//! per millisecond, requests from the TCP channel via [`RobotCore::handle`].
//!
//! It implements the Move handshake of spec §2.5 (MotionStarted, mode switching in the state,
//! the finish flags, the second Move response, ReflexAborted, refusing Moves until
//! AutomaticErrorRecovery), the reflexes (20 missed commands → communication_constraints_violation,
//! torque rate above 1000 Nm/s → controller_torque_discontinuity, joint position/velocity and
//! torque-range limits), setter validation, and the robot's own compensation
//! τ_c = τ_d + τ_f + τ_g applied to [`FrankaPhysics`].

use protocol::fci::{
    AutomaticErrorRecoveryStatus, ControllerMode, ErrorFlag, Errors, MotionGeneratorMode,
    MoveControllerMode, MoveMotionGeneratorMode, MoveRequest, MoveStatus, Request, Response,
    RobotCommand, RobotMode, RobotState, SetterStatus, StopMoveStatus, Version,
};

use super::physics::{
    DQ_MAX, DTAU_MAX, FrankaPhysics, GRAVITY, JOINTS, Joints, Q_MAX, Q_MIN, TAU_MAX, Transform,
    end_effector_pose,
};

/// Control period, s.
pub const DT: f64 = 1e-3;
/// Consecutive cycles without a command that abort a motion (Franka docs: 20).
pub const MAX_MISSED_CYCLES: u32 = 20;
/// Window of `control_command_success_rate`, cycles.
pub const SUCCESS_WINDOW: usize = 100;
/// Cycles the robot spends in AutomaticErrorRecovery mode before it answers.
pub const RECOVERY_CYCLES: u32 = 5;
/// Slack on the per-cycle torque step before it counts as a discontinuity, Nm.
const TORQUE_STEP_TOLERANCE: f64 = 1e-6;

/// Franka Hand default `F_T_EE` (column-major): −π/4 about z, 0.1034 m along z.
pub const F_T_EE_HAND: [f64; 16] = [
    std::f64::consts::FRAC_1_SQRT_2,
    -std::f64::consts::FRAC_1_SQRT_2,
    0.0,
    0.0,
    std::f64::consts::FRAC_1_SQRT_2,
    std::f64::consts::FRAC_1_SQRT_2,
    0.0,
    0.0,
    0.0,
    0.0,
    1.0,
    0.0,
    0.0,
    0.0,
    0.1034,
    1.0,
];

const IDENTITY_CM: [f64; 16] = [
    1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
];

/// Counters of one motion, readable after it ended.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MotionCounters {
    /// Cycles the motion ran.
    pub cycles: u64,
    /// Cycles with a command on time.
    pub commands_received: u64,
    /// Cycles without a command (lost, late or never sent).
    pub commands_missed: u64,
    /// Longest run of consecutive missed cycles.
    pub max_consecutive_missed: u32,
}

/// What drives the joints during a motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Drive {
    /// External controller: the client's torques.
    Torque,
    /// Joint position generator + the robot's joint impedance controller.
    JointPosition,
    /// Joint velocity generator + the robot's joint impedance controller.
    JointVelocity,
}

#[derive(Debug, Clone, Copy)]
struct Motion {
    command_id: u32,
    request: MoveRequest,
    drive: Drive,
    commands_seen: u64,
    consecutive_missed: u32,
    counters: MotionCounters,
}

/// The robot's logic state between ticks.
pub struct RobotCore {
    version: Version,
    physics: Box<dyn FrankaPhysics>,
    state: RobotState,
    motion: Option<Motion>,
    last_motion: MotionCounters,
    /// A deferred response (the second Move response, or the AutomaticErrorRecovery reply).
    deferred: [Option<(u32, Response)>; 2],
    recovery: Option<(u32, u32)>,
    tau_d: Joints,
    prev_tau_j: Joints,
    window: [bool; SUCCESS_WINDOW],
    window_pos: usize,
    window_ok: usize,
    window_len: usize,
    f_t_ne: [f64; 16],
    ne_t_ee: [f64; 16],
    k_theta: Joints,
    q_d: Joints,
    dq_d: Joints,
    ddq_d: Joints,
}

/// Default joint stiffness of the robot's internal joint impedance controller, Nm/rad.
pub const DEFAULT_K_THETA: Joints = [3000.0, 3000.0, 3000.0, 2500.0, 2500.0, 2000.0, 2000.0];
/// Nominal joint inertias the internal controller uses for critical damping, kg m².
const NOMINAL_INERTIA: Joints = [0.53, 1.55, 0.98, 0.96, 0.2, 0.2, 0.05];
/// Largest distance between the first commanded and the measured position, rad.
const START_POSE_TOLERANCE: f64 = 1e-2;

impl std::fmt::Debug for RobotCore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotCore")
            .field("version", &self.version)
            .field("message_id", &self.state.message_id)
            .field("robot_mode", &self.state.robot_mode)
            .field("motion", &self.motion.is_some())
            .finish_non_exhaustive()
    }
}

fn cm_to_rm(m: &[f64; 16]) -> Transform {
    let mut t = [[0.0; 4]; 4];
    for (c, col) in m.chunks_exact(4).enumerate() {
        for (r, v) in col.iter().enumerate() {
            t[r][c] = *v;
        }
    }
    t
}

fn rm_to_cm(t: &Transform) -> [f64; 16] {
    let mut m = [0.0; 16];
    for c in 0..4 {
        for r in 0..4 {
            m[c * 4 + r] = t[r][c];
        }
    }
    m
}

fn mul_cm(a: &[f64; 16], b: &[f64; 16]) -> [f64; 16] {
    let (ta, tb) = (cm_to_rm(a), cm_to_rm(b));
    let mut t = [[0.0; 4]; 4];
    for (i, row) in t.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..4).map(|k| ta[i][k] * tb[k][j]).sum();
        }
    }
    rm_to_cm(&t)
}

/// True if the column-major `m` is a rigid transform (orthonormal rotation, last row 0 0 0 1).
pub fn is_homogeneous(m: &[f64; 16]) -> bool {
    if m.iter().any(|v| !v.is_finite()) {
        return false;
    }
    if m[3].abs() > 1e-9 || m[7].abs() > 1e-9 || m[11].abs() > 1e-9 || (m[15] - 1.0).abs() > 1e-9 {
        return false;
    }
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| m[i * 4 + k] * m[j * 4 + k]).sum();
            let expected = if i == j { 1.0 } else { 0.0 };
            if (dot - expected).abs() > 1e-4 {
                return false;
            }
        }
    }
    true
}

impl RobotCore {
    /// A robot speaking `version`, idle, with the arm of `physics` at rest.
    pub fn new(version: Version, physics: Box<dyn FrankaPhysics>) -> Self {
        let mut core = Self {
            version,
            physics,
            state: RobotState::default(),
            motion: None,
            last_motion: MotionCounters::default(),
            deferred: [None, None],
            recovery: None,
            tau_d: [0.0; JOINTS],
            prev_tau_j: [0.0; JOINTS],
            window: [false; SUCCESS_WINDOW],
            window_pos: 0,
            window_ok: 0,
            window_len: 0,
            f_t_ne: F_T_EE_HAND,
            ne_t_ee: IDENTITY_CM,
            k_theta: DEFAULT_K_THETA,
            q_d: [0.0; JOINTS],
            dq_d: [0.0; JOINTS],
            ddq_d: [0.0; JOINTS],
        };
        core.q_d = core.physics.q();
        let s = &mut core.state;
        s.robot_mode = RobotMode::Idle;
        s.motion_generator_mode = MotionGeneratorMode::Idle;
        s.controller_mode = ControllerMode::JointImpedance;
        s.ee_t_k = IDENTITY_CM;
        s.m_ee = 0.73;
        s.i_ee = [0.001, 0.0, 0.0, 0.0, 0.0025, 0.0, 0.0, 0.0, 0.0017];
        s.f_x_cee = [-0.01, 0.0, 0.03];
        s.o_ddp_o = GRAVITY;
        core.prev_tau_j = core.physics.gravity_compensation();
        core.fill_state();
        core
    }

    /// The protocol version of this connection.
    pub fn version(&self) -> Version {
        self.version
    }

    /// The state of the last tick (message_id is that tick's).
    pub fn state(&self) -> &RobotState {
        &self.state
    }

    /// True while a motion runs.
    pub fn in_motion(&self) -> bool {
        self.motion.is_some()
    }

    /// Milliseconds since the current motion started, if one runs.
    pub fn motion_ms(&self) -> Option<u64> {
        self.motion.map(|m| m.counters.cycles)
    }

    /// Counters of the motion that ran last (or runs now).
    pub fn motion_counters(&self) -> MotionCounters {
        self.motion.map(|m| m.counters).unwrap_or(self.last_motion)
    }

    /// Handles one TCP request. Returns the immediate response, if any (Move answers
    /// MotionStarted at once and its final status later from [`RobotCore::tick`]).
    /// GetRobotModel and LoadModelLibrary are answered by the caller.
    pub fn handle(&mut self, command_id: u32, request: &Request) -> Option<Response> {
        let busy = self.motion.is_some() || self.recovery.is_some();
        let setter = |ok: bool| {
            Some(if busy {
                SetterStatus::CommandNotPossibleRejected
            } else if ok {
                SetterStatus::Success
            } else {
                SetterStatus::InvalidArgumentRejected
            })
        };
        match request {
            Request::Move(m) => Some(Response::Move(self.start_motion(command_id, m)?)),
            Request::StopMove => {
                let status = match self.motion.take() {
                    Some(m) => {
                        self.end_motion(m);
                        self.push_deferred(m.command_id, Response::Move(MoveStatus::Preempted));
                        StopMoveStatus::Success
                    }
                    None => StopMoveStatus::Success,
                };
                Some(Response::StopMove(status))
            }
            Request::AutomaticErrorRecovery => {
                if self.motion.is_some() || self.recovery.is_some() {
                    return Some(Response::AutomaticErrorRecovery(
                        AutomaticErrorRecoveryStatus::CommandNotPossibleRejected,
                    ));
                }
                self.state.robot_mode = RobotMode::AutomaticErrorRecovery;
                self.recovery = Some((command_id, RECOVERY_CYCLES));
                None
            }
            Request::SetCollisionBehavior(c) => {
                let pairs_ok =
                    |lo: &[f64], hi: &[f64]| lo.iter().zip(hi).all(|(l, h)| *l >= 0.0 && l <= h);
                let ok = pairs_ok(
                    &c.lower_torque_thresholds_acceleration,
                    &c.upper_torque_thresholds_acceleration,
                ) && pairs_ok(
                    &c.lower_torque_thresholds_nominal,
                    &c.upper_torque_thresholds_nominal,
                ) && pairs_ok(
                    &c.lower_force_thresholds_acceleration,
                    &c.upper_force_thresholds_acceleration,
                ) && pairs_ok(
                    &c.lower_force_thresholds_nominal,
                    &c.upper_force_thresholds_nominal,
                );
                setter(ok).map(Response::SetCollisionBehavior)
            }
            Request::SetJointImpedance(k) => {
                let ok = k.iter().all(|v| (0.0..=14_250.0).contains(v));
                let r = setter(ok);
                if r == Some(SetterStatus::Success) {
                    self.k_theta = *k;
                }
                r.map(Response::SetJointImpedance)
            }
            Request::SetCartesianImpedance(k) => {
                let ok = k[..3].iter().all(|v| (0.0..=3000.0).contains(v))
                    && k[3..].iter().all(|v| (0.0..=300.0).contains(v));
                setter(ok).map(Response::SetCartesianImpedance)
            }
            Request::SetGuidingMode(_) => setter(true).map(Response::SetGuidingMode),
            Request::SetEeToK(t) => {
                let ok = is_homogeneous(t);
                let r = setter(ok);
                if r == Some(SetterStatus::Success) {
                    self.state.ee_t_k = *t;
                }
                r.map(Response::SetEeToK)
            }
            Request::SetNeToEe(t) => {
                let ok = is_homogeneous(t);
                let r = setter(ok);
                if r == Some(SetterStatus::Success) {
                    self.ne_t_ee = *t;
                }
                r.map(Response::SetNeToEe)
            }
            Request::SetLoad(l) => {
                let ok = (0.0..=3.0).contains(&l.m_load)
                    && l.f_x_cload.iter().all(|c| c.abs() <= 1.0)
                    && l.i_load.iter().all(|i| i.abs() <= 1.0);
                let r = setter(ok);
                if r == Some(SetterStatus::Success) {
                    self.state.m_load = l.m_load;
                    self.state.f_x_cload = l.f_x_cload;
                    self.state.i_load = l.i_load;
                }
                r.map(Response::SetLoad)
            }
            Request::SetFilters(f) => {
                let ok = [
                    f.joint_position_filter_frequency,
                    f.joint_velocity_filter_frequency,
                    f.cartesian_position_filter_frequency,
                    f.cartesian_velocity_filter_frequency,
                    f.controller_filter_frequency,
                ]
                .iter()
                .all(|v| *v > 0.0 && *v <= 1000.0);
                setter(ok).map(Response::SetFilters)
            }
            Request::GetCartesianLimit(_) => Some(Response::GetCartesianLimit(
                protocol::fci::GetCartesianLimitResponse {
                    status: SetterStatus::Success,
                    object_world_size: [0.0; 3],
                    object_frame: IDENTITY_CM,
                    object_activation: false,
                },
            )),
            // Answered by the connection task (they carry variable-length data), or invalid here.
            Request::Connect(_) | Request::LoadModelLibrary(_) | Request::GetRobotModel => None,
        }
    }

    fn push_deferred(&mut self, id: u32, r: Response) {
        if let Some(slot) = self.deferred.iter_mut().find(|s| s.is_none()) {
            *slot = Some((id, r));
        }
    }

    fn start_motion(&mut self, command_id: u32, m: &MoveRequest) -> Option<MoveStatus> {
        if self.motion.is_some()
            || self.recovery.is_some()
            || self.state.robot_mode != RobotMode::Idle
        {
            return Some(MoveStatus::CommandNotPossibleRejected);
        }
        // External torque control, or joint position/velocity generation with the robot's
        // joint impedance controller. Cartesian generators are not modelled.
        let torque_mg = match self.version {
            Version::V5 | Version::V6 => MoveMotionGeneratorMode::JointVelocity,
            _ => MoveMotionGeneratorMode::None,
        };
        let drive = match (m.controller_mode, m.motion_generator_mode) {
            (MoveControllerMode::ExternalController, mg)
                if mg == torque_mg || mg == MoveMotionGeneratorMode::JointVelocity =>
            {
                Drive::Torque
            }
            (MoveControllerMode::JointImpedance, MoveMotionGeneratorMode::JointPosition) => {
                Drive::JointPosition
            }
            (MoveControllerMode::JointImpedance, MoveMotionGeneratorMode::JointVelocity) => {
                Drive::JointVelocity
            }
            _ => return Some(MoveStatus::InvalidArgumentRejected),
        };
        if m.use_async_motion_generator {
            return Some(MoveStatus::InvalidArgumentRejected);
        }
        self.q_d = self.physics.q();
        self.dq_d = [0.0; JOINTS];
        self.ddq_d = [0.0; JOINTS];
        self.state.reflex_reason = Errors::empty();
        self.tau_d = [0.0; JOINTS];
        self.window_pos = 0;
        self.window_ok = 0;
        self.window_len = 0;
        self.motion = Some(Motion {
            command_id,
            request: *m,
            drive,
            commands_seen: 0,
            consecutive_missed: 0,
            counters: MotionCounters::default(),
        });
        Some(MoveStatus::MotionStarted)
    }

    fn end_motion(&mut self, m: Motion) {
        self.last_motion = m.counters;
        self.tau_d = [0.0; JOINTS];
        self.dq_d = [0.0; JOINTS];
        self.ddq_d = [0.0; JOINTS];
        self.state.robot_mode = RobotMode::Idle;
    }

    /// Starts in the error state a previous connection left (the robot keeps its reflex across
    /// reconnects): `robot_mode` Reflex with `errors`, Moves refused until an
    /// AutomaticErrorRecovery succeeds.
    pub fn latch_errors(&mut self, errors: Errors) {
        self.state.errors = errors;
        self.state.robot_mode = RobotMode::Reflex;
        self.fill_state();
    }

    fn reflex(&mut self, flag: ErrorFlag) {
        self.state.errors.set(flag, true);
        self.state.reflex_reason.set(flag, true);
        self.state.robot_mode = RobotMode::Reflex;
        self.tau_d = [0.0; JOINTS];
        if let Some(m) = self.motion.take() {
            self.last_motion = m.counters;
            self.push_deferred(m.command_id, Response::Move(MoveStatus::ReflexAborted));
        }
    }

    fn record(&mut self, ok: bool) {
        if self.window_len == SUCCESS_WINDOW && self.window[self.window_pos] {
            self.window_ok -= 1;
        }
        self.window[self.window_pos] = ok;
        if ok {
            self.window_ok += 1;
        }
        self.window_pos = (self.window_pos + 1) % SUCCESS_WINDOW;
        self.window_len = (self.window_len + 1).min(SUCCESS_WINDOW);
    }

    /// Counts `n` extra cycles without a command in the running motion (used when the host
    /// woke the emulator late while the last state stayed unanswered: robot time is wall
    /// time). The reflex itself fires on the next [`RobotCore::tick`].
    pub fn add_missed_cycles(&mut self, n: u32) {
        let Some(mut m) = self.motion else { return };
        m.consecutive_missed = m.consecutive_missed.saturating_add(n);
        m.counters.commands_missed += u64::from(n);
        m.counters.max_consecutive_missed =
            m.counters.max_consecutive_missed.max(m.consecutive_missed);
        self.motion = Some(m);
        for _ in 0..n.min(SUCCESS_WINDOW as u32) {
            self.record(false);
        }
    }

    /// One millisecond. `command` is the command that answered the previous state in time
    /// (`None`: nothing usable arrived). Returns a deferred TCP response that became due.
    pub fn tick(&mut self, command: Option<&RobotCommand>) -> Option<(u32, Response)> {
        self.state.message_id += 1;
        if let Some((id, left)) = self.recovery {
            if left == 0 {
                // Answer one tick after the first Idle state went out, so that a client reading
                // the state right after the reply sees Idle.
                self.recovery = None;
                self.push_deferred(
                    id,
                    Response::AutomaticErrorRecovery(AutomaticErrorRecoveryStatus::Success),
                );
            } else if left == 1 {
                self.recovery = Some((id, 0));
                self.state.errors = Errors::empty();
                self.state.robot_mode = RobotMode::Idle;
            } else {
                self.recovery = Some((id, left - 1));
            }
        }
        if let Some(mut m) = self.motion {
            m.counters.cycles += 1;
            self.state.robot_mode = RobotMode::Move;
            match command {
                Some(c) => {
                    m.consecutive_missed = 0;
                    m.counters.commands_received += 1;
                    self.motion = Some(m);
                    self.record(true);
                    self.apply_command(c);
                }
                None => {
                    if m.drive != Drive::Torque {
                        // A lost generator packet is extrapolated (constant velocity here).
                        for j in 0..JOINTS {
                            self.q_d[j] += self.dq_d[j] * DT;
                        }
                    }
                    m.consecutive_missed += 1;
                    m.counters.commands_missed += 1;
                    m.counters.max_consecutive_missed =
                        m.counters.max_consecutive_missed.max(m.consecutive_missed);
                    self.motion = Some(m);
                    self.record(false);
                    if m.consecutive_missed >= MAX_MISSED_CYCLES {
                        self.reflex(ErrorFlag::CommunicationConstraintsViolation);
                    }
                }
            }
        }
        if let Some(m) = self.motion
            && m.drive != Drive::Torque
        {
            // The robot's joint impedance controller: tau_d = K (q_d - q) - D dq,
            // critically damped on the nominal inertia.
            let (q, dq) = (self.physics.q(), self.physics.dq());
            for j in 0..JOINTS {
                let d = 2.0 * (self.k_theta[j] * NOMINAL_INERTIA[j]).sqrt();
                self.tau_d[j] = self.k_theta[j] * (self.q_d[j] - q[j]) - d * dq[j];
            }
        }
        // The robot's own compensation: tau_c = tau_d + tau_f + tau_g.
        let g = self.physics.gravity_compensation();
        let f = self.physics.friction_compensation();
        let mut tau_c = [0.0; JOINTS];
        for j in 0..JOINTS {
            tau_c[j] = self.tau_d[j] + f[j] + g[j];
        }
        self.physics.step(&tau_c, DT);
        if self.motion.is_some() {
            let (q, dq) = (self.physics.q(), self.physics.dq());
            if (0..JOINTS).any(|j| q[j] < Q_MIN[j] || q[j] > Q_MAX[j]) {
                self.reflex(ErrorFlag::JointPositionLimitsViolation);
            } else if (0..JOINTS).any(|j| dq[j].abs() > DQ_MAX[j]) {
                self.reflex(ErrorFlag::JointVelocityViolation);
            }
        }
        self.fill_state();
        self.deferred.iter_mut().find_map(Option::take)
    }

    fn apply_command(&mut self, c: &RobotCommand) {
        let Some(mut m) = self.motion else { return };
        m.commands_seen += 1;
        self.motion = Some(m);
        if m.drive != Drive::Torque {
            self.apply_motion_command(c, m);
            return;
        }
        let tau = c.control.tau_j_d;
        if tau.iter().any(|t| !t.is_finite()) {
            self.reflex(ErrorFlag::InstabilityDetected);
            return;
        }
        let max_step = DTAU_MAX * DT + TORQUE_STEP_TOLERANCE;
        if (0..JOINTS).any(|j| (tau[j] - self.tau_d[j]).abs() > max_step) {
            self.reflex(ErrorFlag::ControllerTorqueDiscontinuity);
            return;
        }
        if (0..JOINTS).any(|j| tau[j].abs() > TAU_MAX[j]) {
            self.reflex(ErrorFlag::TauJRangeViolation);
            return;
        }
        self.tau_d = tau;
        let finished = c.control.torque_command_finished || c.motion.motion_generation_finished;
        if finished && let Some(m) = self.motion.take() {
            self.end_motion(m);
            self.push_deferred(m.command_id, Response::Move(MoveStatus::Success));
        }
    }

    fn apply_motion_command(&mut self, c: &RobotCommand, m: Motion) {
        let q = self.physics.q();
        let q_c: Joints = std::array::from_fn(|j| match m.drive {
            Drive::JointVelocity => self.q_d[j] + c.motion.dq_c[j] * DT,
            _ => c.motion.q_c[j],
        });
        if q_c.iter().any(|v| !v.is_finite()) {
            self.reflex(ErrorFlag::InstabilityDetected);
            return;
        }
        if m.commands_seen == 1
            && m.drive == Drive::JointPosition
            && (0..JOINTS).any(|j| (q_c[j] - q[j]).abs() > START_POSE_TOLERANCE)
        {
            self.reflex(ErrorFlag::JointPositionMotionGeneratorStartPoseInvalid);
            return;
        }
        if (0..JOINTS).any(|j| q_c[j] < Q_MIN[j] || q_c[j] > Q_MAX[j]) {
            self.reflex(ErrorFlag::JointMotionGeneratorPositionLimitsViolation);
            return;
        }
        let dq_c: Joints = std::array::from_fn(|j| (q_c[j] - self.q_d[j]) / DT);
        if (0..JOINTS).any(|j| dq_c[j].abs() > DQ_MAX[j] + 1e-6) {
            self.reflex(ErrorFlag::JointMotionGeneratorVelocityLimitsViolation);
            return;
        }
        self.ddq_d = std::array::from_fn(|j| (dq_c[j] - self.dq_d[j]) / DT);
        self.q_d = q_c;
        self.dq_d = dq_c;
        if c.motion.motion_generation_finished
            && let Some(m) = self.motion.take()
        {
            self.end_motion(m);
            self.push_deferred(m.command_id, Response::Move(MoveStatus::Success));
        }
    }

    fn fill_state(&mut self) {
        let q = self.physics.q();
        let dq = self.physics.dq();
        let g = self.physics.gravity_compensation();
        let f_t_ee = mul_cm(&self.f_t_ne, &self.ne_t_ee);
        let o_t_ee = rm_to_cm(&end_effector_pose(&q, &cm_to_rm(&f_t_ee)));
        let s = &mut self.state;
        s.f_t_ne = self.f_t_ne;
        s.ne_t_ee = self.ne_t_ee;
        s.f_t_ee = f_t_ee;
        s.o_t_ee = o_t_ee;
        s.o_t_ee_d = o_t_ee;
        s.o_t_ee_c = o_t_ee;
        let generating = self.motion.is_some_and(|m| m.drive != Drive::Torque);
        if !generating {
            self.q_d = q;
        }
        s.q = q;
        s.q_d = self.q_d;
        s.dq = dq;
        s.dq_d = self.dq_d;
        s.ddq_d = self.ddq_d;
        s.theta = q;
        s.dtheta = dq;
        s.elbow = [q[2], if q[3] < 0.0 { -1.0 } else { 1.0 }];
        s.elbow_d = s.elbow;
        s.elbow_c = s.elbow;
        s.tau_j_d = self.tau_d;
        let mut tau_j = [0.0; JOINTS];
        for j in 0..JOINTS {
            tau_j[j] = self.tau_d[j] + g[j];
            s.dtau_j[j] = (tau_j[j] - self.prev_tau_j[j]) / DT;
        }
        s.tau_j = tau_j;
        self.prev_tau_j = tau_j;
        s.o_ddp_o = GRAVITY;
        match self.motion {
            Some(m) => {
                s.motion_generator_mode = m.request.motion_generator_mode.state_mode();
                s.controller_mode = m.request.controller_mode.state_mode();
                s.control_command_success_rate = if self.window_len == 0 {
                    0.0
                } else {
                    self.window_ok as f64 / SUCCESS_WINDOW as f64
                };
            }
            None => {
                s.motion_generator_mode = MotionGeneratorMode::Idle;
                s.controller_mode = ControllerMode::JointImpedance;
                s.control_command_success_rate = 0.0;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::franka::physics::SimpleJointPhysics;

    fn core(v: Version) -> RobotCore {
        RobotCore::new(v, Box::new(SimpleJointPhysics::default()))
    }

    fn cmd(id: u64, tau: Joints, finished: bool) -> RobotCommand {
        let mut c = RobotCommand::torques(id, tau);
        c.control.torque_command_finished = finished;
        c
    }

    #[test]
    fn move_handshake_and_finish() {
        let mut r = core(Version::V10);
        r.tick(None);
        let mv = MoveRequest::torque_control(Version::V10);
        assert_eq!(
            r.handle(3, &Request::Move(mv)),
            Some(Response::Move(MoveStatus::MotionStarted))
        );
        assert!(r.tick(None).is_none());
        assert_eq!(r.state().robot_mode, RobotMode::Move);
        assert_eq!(r.state().motion_generator_mode, MotionGeneratorMode::None);
        assert_eq!(
            r.state().controller_mode,
            ControllerMode::ExternalController
        );
        for i in 0..10 {
            let id = r.state().message_id;
            assert!(
                r.tick(Some(&cmd(id, [0.5 * f64::from(i).min(1.0); 7], false)))
                    .is_none()
            );
        }
        assert!((r.state().tau_j_d[0] - 0.5).abs() < 1e-12);
        assert!((r.state().control_command_success_rate - 0.10).abs() < 1e-12);
        let id = r.state().message_id;
        assert_eq!(
            r.tick(Some(&cmd(id, [0.5; 7], true))),
            Some((3, Response::Move(MoveStatus::Success)))
        );
        assert_eq!(r.state().robot_mode, RobotMode::Idle);
        assert_eq!(r.state().motion_generator_mode, MotionGeneratorMode::Idle);
        assert_eq!(r.state().control_command_success_rate, 0.0);
        assert_eq!(r.state().o_ddp_o, [0.0, 0.0, -9.81]);
    }

    #[test]
    fn twenty_missed_cycles_abort_and_moves_are_refused_until_recovery() {
        let mut r = core(Version::V5);
        let mv = MoveRequest::torque_control(Version::V5);
        r.handle(1, &Request::Move(mv));
        for _ in 0..19 {
            assert!(r.tick(None).is_none());
        }
        assert_eq!(
            r.tick(None),
            Some((1, Response::Move(MoveStatus::ReflexAborted)))
        );
        assert_eq!(r.state().robot_mode, RobotMode::Reflex);
        assert!(
            r.state()
                .reflex_reason
                .contains(ErrorFlag::CommunicationConstraintsViolation)
        );
        assert_eq!(
            r.handle(2, &Request::Move(mv)),
            Some(Response::Move(MoveStatus::CommandNotPossibleRejected))
        );
        assert_eq!(r.handle(3, &Request::AutomaticErrorRecovery), None);
        let mut got = None;
        for _ in 0..=RECOVERY_CYCLES {
            got = got.or(r.tick(None));
        }
        assert_eq!(
            got,
            Some((
                3,
                Response::AutomaticErrorRecovery(AutomaticErrorRecoveryStatus::Success)
            ))
        );
        assert_eq!(r.state().robot_mode, RobotMode::Idle);
        assert!(r.state().errors.is_empty());
        assert_eq!(
            r.handle(4, &Request::Move(mv)),
            Some(Response::Move(MoveStatus::MotionStarted))
        );
    }

    #[test]
    fn torque_step_is_a_discontinuity_and_setters_validate() {
        let mut r = core(Version::V10);
        r.handle(1, &Request::Move(MoveRequest::torque_control(Version::V10)));
        r.tick(None);
        let id = r.state().message_id;
        assert_eq!(
            r.tick(Some(&cmd(id, [1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], false))),
            Some((1, Response::Move(MoveStatus::ReflexAborted)))
        );
        assert!(
            r.state()
                .reflex_reason
                .contains(ErrorFlag::ControllerTorqueDiscontinuity)
        );
        let mut r = core(Version::V10);
        assert_eq!(
            r.handle(1, &Request::SetJointImpedance([-1.0; 7])),
            Some(Response::SetJointImpedance(
                SetterStatus::InvalidArgumentRejected
            ))
        );
        assert_eq!(
            r.handle(2, &Request::SetEeToK([2.0; 16])),
            Some(Response::SetEeToK(SetterStatus::InvalidArgumentRejected))
        );
        assert_eq!(
            r.handle(3, &Request::SetEeToK(IDENTITY_CM)),
            Some(Response::SetEeToK(SetterStatus::Success))
        );
    }

    #[test]
    fn joint_position_generator_is_tracked_by_the_internal_impedance_controller() {
        let mut r = core(Version::V5);
        r.tick(None);
        let mv = MoveRequest {
            controller_mode: MoveControllerMode::JointImpedance,
            motion_generator_mode: MoveMotionGeneratorMode::JointPosition,
            ..MoveRequest::torque_control(Version::V5)
        };
        assert_eq!(
            r.handle(1, &Request::Move(mv)),
            Some(Response::Move(MoveStatus::MotionStarted))
        );
        r.tick(None);
        assert_eq!(
            r.state().motion_generator_mode,
            MotionGeneratorMode::JointPosition
        );
        assert_eq!(r.state().controller_mode, ControllerMode::JointImpedance);
        let q0 = r.state().q;
        let n = 1000;
        let mut out = None;
        for i in 1..=n {
            // Cosine profile: +0.1 rad on joint 7 in 1 s.
            let t = f64::from(i) / f64::from(n);
            let mut c = RobotCommand::torques(r.state().message_id, [0.0; 7]);
            c.motion.q_c = q0;
            c.motion.q_c[6] += 0.05 * (1.0 - (std::f64::consts::PI * t).cos());
            c.motion.motion_generation_finished = i == n;
            out = r.tick(Some(&c));
            if i < n {
                assert!((r.state().q_d[6] - c.motion.q_c[6]).abs() < 1e-12);
            }
        }
        assert_eq!(out, Some((1, Response::Move(MoveStatus::Success))));
        for _ in 0..300 {
            r.tick(None);
        }
        assert!(
            (r.state().q[6] - (q0[6] + 0.1)).abs() < 5e-3,
            "{}",
            r.state().q[6]
        );

        // A first command far from the measured pose is refused by a reflex.
        r.handle(2, &Request::Move(mv));
        r.tick(None);
        let mut c = RobotCommand::torques(r.state().message_id, [0.0; 7]);
        c.motion.q_c = r.state().q;
        c.motion.q_c[0] += 0.2;
        assert_eq!(
            r.tick(Some(&c)),
            Some((2, Response::Move(MoveStatus::ReflexAborted)))
        );
        assert!(
            r.state()
                .reflex_reason
                .contains(ErrorFlag::JointPositionMotionGeneratorStartPoseInvalid)
        );
    }

    #[test]
    fn hand_pose_at_ready_is_plausible() {
        let mut r = core(Version::V5);
        r.tick(None);
        let t = r.state().o_t_ee;
        // Franka's ready pose puts the TCP about 0.31 m in front of the base, 0.49 m high.
        assert!((t[12] - 0.307).abs() < 0.01, "{}", t[12]);
        assert!((t[14] - 0.487).abs() < 0.01, "{}", t[14]);
    }
}
