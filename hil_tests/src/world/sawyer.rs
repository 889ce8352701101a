//! The simulated Sawyer: Intera-style joint control seen from outside. Joint velocities follow
//! the reference through a first-order lag of bandwidth f_RC (paper B §8.2 ii: "about 30 Hz"),
//! the reference is clamped to the URDF velocity limits and the joints stop at the position
//! limits; without a fresh command for the timeout (0.2 s, Intera's default) the robot falls
//! back to holding its current position. A load on the tool (mass at an offset from
//! `right_hand`) gives the wrist a gravity wrench, which the F/T emulator adds to its reading.
//!
//! Discretisation: at sub-steps of at most 1 ms the lag is integrated exactly for a held
//! reference (dq ← r + (dq − r)·e^(−ω·h), ω = 2π·f_RC), and q with it
//! (q ← q + r·h + (dq − r)·(1 − e^(−ω·h))/ω); the reference is re-evaluated every sub-step.
//!
//! **Imperfections** ([`ServoImperfections`], off by default): paper B eq. (4) reads
//! q̈ = q̈_c + d_c, "d_c represents inaccuracies due to disturbances". The world adds, per joint
//! and seeded: a bandwidth spread around f_RC and a velocity gain error (the servo tracks
//! g_j·r through a lag of its own f_j), a dead time of the command, a bounded disturbance
//! acceleration d_c (seeded sum of sinusoids, 0.3–6 Hz) and the tool load's inertial torque
//! that the servo does not compensate, −J_cᵀ·m·a_c − J_ωᵀ·(I·ω̇ + ω×I·ω), divided by an effective
//! joint inertia. With a constant d over a sub-step the lag stays exact:
//! q̈ = ω(g·r − q̇) + d is the lag towards r_eff = g·r + d/ω. |d_c| is clamped per joint to
//! `max_accel`.

use controllers::model::sawyer;
use controllers::model::{Jacobian, JointLimits, Joints};
use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};

use super::{Wrench, gravity_vector};

/// Settings of a [`SawyerWorld`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SawyerWorldConfig {
    /// Initial joint positions (rad); default paper B's q0 (§8.2 vi).
    pub q0: Joints,
    /// Bandwidth of the joint velocity servo f_RC (Hz).
    pub bandwidth_hz: f64,
    /// Command timeout (s); Intera clamps to [0, 1].
    pub command_timeout: f64,
    /// Proportional gain of position mode and hold (1/s): velocity reference = k·(q_target − q).
    pub position_gain: f64,
    /// Optional acceleration limit on the velocity reference (rad/s²), e.g.
    /// `sawyer::SIM_ACCELERATION_LIMITS`; `None` = the pure first-order lag.
    pub acceleration_limits: Option<Joints>,
    /// Longest integration sub-step (s).
    pub max_substep: f64,
    /// The velocity loop's imperfections and d_c of paper B eq. (4); default: none.
    #[serde(default)]
    pub imperfections: ServoImperfections,
    /// The tool load's wrench on the sensor includes its inertia, m·(g − a_c) and
    /// −(I·ω̇ + ω×I·ω) (a real wrist sensor reads both); default false: gravity only.
    #[serde(default)]
    pub inertial_load_wrench: bool,
}

/// The Sawyer velocity loop's imperfections and the joint disturbance d_c of paper B eq. (4).
/// All figures are per joint; the random ones are drawn once from `seed`. Not from a Rethink
/// datasheet (none publishes them): orders of magnitude of a harmonic-drive velocity servo,
/// stated in docs/world.md.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ServoImperfections {
    /// Relative spread of each joint's bandwidth around f_RC (uniform ±), e.g. 0.2.
    pub bandwidth_spread: f64,
    /// Relative velocity gain error of each joint (uniform ±), e.g. 0.03.
    pub gain_error: f64,
    /// Dead time of the velocity command (s).
    pub dead_time: f64,
    /// Amplitude (RMS) of the seeded disturbance acceleration per joint (rad/s²).
    pub disturbance_rms: f64,
    /// Effective joint inertia that the tool load's uncompensated inertial torque acts on
    /// (kg·m²), `right_j0..6`; `None`: the load's inertia does not disturb the joints.
    pub joint_inertia: Option<[f64; 7]>,
    /// Largest |d_c| per joint (rad/s²): the disturbance is bounded.
    pub max_accel: f64,
    /// Seed of the draws.
    pub seed: u64,
}

impl Default for ServoImperfections {
    /// No imperfection: the pure lag of f_RC.
    fn default() -> Self {
        Self {
            bandwidth_spread: 0.0,
            gain_error: 0.0,
            dead_time: 0.0,
            disturbance_rms: 0.0,
            joint_inertia: None,
            max_accel: 0.0,
            seed: 0,
        }
    }
}

impl ServoImperfections {
    /// The set the project uses for paper B's lab (docs/world.md): ±20 % bandwidth, ±3 % gain,
    /// 2 ms dead time, 0.05 rad/s² RMS disturbance, the tool's inertia on an effective joint
    /// inertia of 3.0, 3.0, 1.5, 1.5, 0.4, 0.4, 0.15 kg·m², |d_c| ≤ 0.5 rad/s².
    pub fn lab(seed: u64) -> Self {
        Self {
            bandwidth_spread: 0.2,
            gain_error: 0.03,
            dead_time: 0.002,
            disturbance_rms: 0.05,
            joint_inertia: Some([3.0, 3.0, 1.5, 1.5, 0.4, 0.4, 0.15]),
            max_accel: 0.5,
            seed,
        }
    }

    fn is_none(&self) -> bool {
        self.bandwidth_spread == 0.0
            && self.gain_error == 0.0
            && self.dead_time <= 0.0
            && self.disturbance_rms == 0.0
            && self.joint_inertia.is_none()
    }
}

/// The drawn per-joint figures of [`ServoImperfections`].
#[derive(Debug, Clone)]
struct Servo {
    bandwidth: [f64; 7],
    gain: [f64; 7],
    /// (amplitude, rad/s, phase) × 3 per joint.
    dist: [[(f64, f64, f64); 3]; 7],
    /// Delay line of velocity commands: (time it takes effect, command).
    pending: [(f64, Joints); DELAY_SLOTS],
    pending_len: usize,
    /// Previous sub-step's COM velocity and angular velocity of the load (for a_c, ω̇).
    prev_load_motion: Option<(Vector3<f64>, Vector3<f64>)>,
    /// d_c of the last sub-step (rad/s²).
    last_dc: Joints,
    /// The velocity command in effect after the dead time (`None`: none yet, the raw one).
    current: Option<Joints>,
}

/// Commands in flight during the dead time (more than a dead time of 2 ms at 1 kHz needs).
const DELAY_SLOTS: usize = 64;

/// Paper B §8.2 vi home configuration q0 (deg → rad).
pub fn paper_b_q0() -> Joints {
    Joints::from_column_slice(&[0.17, -67.15, -0.12, 124.73, 0.12, 32.32, 190.22])
        .map(f64::to_radians)
}

impl Default for SawyerWorldConfig {
    fn default() -> Self {
        Self {
            q0: paper_b_q0(),
            bandwidth_hz: 30.0,
            command_timeout: 0.2,
            position_gain: 10.0,
            acceleration_limits: None,
            max_substep: 0.001,
            imperfections: ServoImperfections::default(),
            inertial_load_wrench: false,
        }
    }
}

/// The control mode the robot is in.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum SawyerMode {
    /// Tracking a joint velocity command.
    Velocity,
    /// Tracking a joint position command (or holding).
    Position,
}

/// A mass rigidly attached to the tool: the F/T sensor, the joystick, the tray, a glass.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ToolLoad {
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass in `right_hand` (m).
    pub com: Vector3<f64>,
    /// Principal moments of inertia about the centre of mass, `right_hand` axes (kg·m²);
    /// zero = a point mass. The F/T sensor reads the inertial wrench of this load too.
    #[serde(default)]
    pub inertia: Vector3<f64>,
}

impl ToolLoad {
    /// A point mass.
    pub fn point(mass: f64, com: Vector3<f64>) -> Self {
        Self {
            mass,
            com,
            inertia: Vector3::zeros(),
        }
    }

    /// Paper B Fig. 7's tool: Nano-class sensor, joystick and a 190 × 95 × 3 mm plastic plate
    /// (≈ 0.35 kg together, not weighed in the paper), CoM 4 cm beyond the flange; the plate's
    /// box inertia about its CoM.
    pub fn paper_b_tool() -> Self {
        let (m, a, b, c) = (0.35, 0.19, 0.095, 0.03);
        Self {
            mass: m,
            com: Vector3::new(0.0, 0.0, 0.04),
            inertia: Vector3::new(
                m * (b * b + c * c) / 12.0,
                m * (a * a + c * c) / 12.0,
                m * (a * a + b * b) / 12.0,
            ),
        }
    }
}

/// Observable state, as Intera's `JointState` and endpoint state report it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SawyerState {
    /// Simulated time (s).
    pub time: f64,
    /// Joint positions (rad), `right_j0..6`.
    pub q: Joints,
    /// Joint velocities (rad/s).
    pub dq: Joints,
    /// Mode in force.
    pub mode: SawyerMode,
    /// The last command timed out and the robot is holding.
    pub timed_out: bool,
    /// Enabled (motors on).
    pub enabled: bool,
    /// Gravity torque of the tool load on the joints (N·m), for `effort`.
    pub load_torque: Joints,
}

/// The simulated Sawyer. See the module doc.
#[derive(Debug, Clone)]
pub struct SawyerWorld {
    cfg: SawyerWorldConfig,
    limits: JointLimits,
    time: f64,
    q: Joints,
    dq: Joints,
    mode: SawyerMode,
    velocity_cmd: Joints,
    position_cmd: Joints,
    last_command_time: f64,
    timed_out: bool,
    enabled: bool,
    load: Option<ToolLoad>,
    servo: Option<Box<Servo>>,
    /// The load's CoM twist at the end of the last step, and (a_c, ω̇) over that step.
    load_motion: Option<(nalgebra::SVector<f64, 6>, Vector3<f64>, Vector3<f64>)>,
}

impl SawyerWorld {
    /// A robot at rest at `cfg.q0`, enabled, holding position.
    pub fn new(cfg: SawyerWorldConfig) -> Self {
        let mut cfg = cfg;
        cfg.command_timeout = clamp_timeout(cfg.command_timeout);
        Self {
            limits: sawyer::limits(),
            time: 0.0,
            q: cfg.q0,
            dq: Joints::zeros(),
            mode: SawyerMode::Position,
            velocity_cmd: Joints::zeros(),
            position_cmd: cfg.q0,
            last_command_time: 0.0,
            timed_out: false,
            enabled: true,
            load: None,
            load_motion: None,
            servo: (!cfg.imperfections.is_none()).then(|| Box::new(Servo::draw(&cfg))),
            cfg,
        }
    }

    /// The disturbance acceleration d_c of the last sub-step (rad/s², paper B eq. 4); zero
    /// without imperfections.
    pub fn disturbance(&self) -> Joints {
        self.servo.as_ref().map_or(Joints::zeros(), |s| s.last_dc)
    }

    /// The configuration in use.
    pub fn config(&self) -> &SawyerWorldConfig {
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

    /// Set the command timeout (Intera's `joint_command_timeout` topic), clamped to [0, 1] s.
    pub fn set_command_timeout(&mut self, seconds: f64) {
        self.cfg.command_timeout = clamp_timeout(seconds);
    }

    /// Enable or disable the motors; disabled, the robot holds its position and ignores commands.
    pub fn set_enabled(&mut self, on: bool) {
        if !on {
            self.hold();
        }
        self.enabled = on;
    }

    /// Velocity-mode command (rad/s, `right_j0..6`); non-finite entries make it ignored.
    /// Returns whether it was accepted.
    pub fn command_velocity(&mut self, dq: &Joints) -> bool {
        if !self.enabled || dq.iter().any(|x| !x.is_finite()) {
            return false;
        }
        self.mode = SawyerMode::Velocity;
        self.velocity_cmd = *dq;
        if let Some(servo) = self.servo.as_mut() {
            servo.push(self.time + self.cfg.imperfections.dead_time, *dq);
        }
        self.last_command_time = self.time;
        self.timed_out = false;
        true
    }

    /// Position-mode command (rad), clamped into the position limits; non-finite entries make it
    /// ignored. Returns whether it was accepted.
    pub fn command_position(&mut self, q: &Joints) -> bool {
        if !self.enabled || q.iter().any(|x| !x.is_finite()) {
            return false;
        }
        self.mode = SawyerMode::Position;
        self.position_cmd = self.limits.clamp_position(q);
        self.last_command_time = self.time;
        self.timed_out = false;
        true
    }

    /// The brakes: the joints stop at once (velocity zero) and the robot holds where it is,
    /// as on a motor stop; commands are still accepted afterwards.
    pub fn brake(&mut self) {
        self.dq = Joints::zeros();
        self.hold();
    }

    /// Attach (`Some`) or remove a tool load.
    pub fn set_tool_load(&mut self, load: Option<ToolLoad>) {
        self.load = load;
        self.load_motion = None;
    }

    fn hold(&mut self) {
        self.mode = SawyerMode::Position;
        self.position_cmd = self.q;
        if let Some(servo) = self.servo.as_mut() {
            servo.current = None;
            servo.pending_len = 0;
        }
    }

    /// The velocity reference the servo tracks now, clamped to the velocity limits.
    fn reference(&self) -> Joints {
        let raw = match self.mode {
            SawyerMode::Velocity => self
                .servo
                .as_ref()
                // During the dead time of the first command after a hold: still at rest.
                .map_or(self.velocity_cmd, |s| {
                    s.current.unwrap_or_else(Joints::zeros)
                }),
            SawyerMode::Position => (self.position_cmd - self.q) * self.cfg.position_gain,
        };
        Joints::from_fn(|i, _| raw[i].clamp(-self.limits.dq_max[i], self.limits.dq_max[i]))
    }

    /// Advance by `dt` (s). Non-positive or non-finite `dt` does nothing.
    pub fn step(&mut self, dt: f64) {
        if !(dt > 0.0 && dt.is_finite()) {
            return;
        }
        if self.mode == SawyerMode::Velocity
            && self.time + dt - self.last_command_time > self.cfg.command_timeout
        {
            self.timed_out = true;
            self.hold();
        }
        let n = (dt / self.cfg.max_substep).ceil().clamp(1.0, 1e7) as usize;
        let h = dt / n as f64;
        let omega = std::f64::consts::TAU * self.cfg.bandwidth_hz;
        let decay = (-omega * h).exp();
        // ∫₀ʰ e^(−ωt) dt, the exact position increment factor of the lag's transient.
        let gain = if omega > 0.0 {
            (1.0 - decay) / omega
        } else {
            h
        };
        if self.servo.is_some() {
            self.step_imperfect(n, h);
            self.time += dt;
            self.track_load(dt);
            return;
        }
        for _ in 0..n {
            let mut r = self.reference();
            if let Some(a) = &self.cfg.acceleration_limits {
                for i in 0..7 {
                    r[i] = r[i].clamp(self.dq[i] - a[i] * h, self.dq[i] + a[i] * h);
                }
            }
            let dq_new = r + (self.dq - r) * decay;
            let mut q_new = self.q + r * h + (self.dq - r) * gain;
            let mut dq_new = dq_new;
            for i in 0..7 {
                if q_new[i] > self.limits.q_max[i] {
                    q_new[i] = self.limits.q_max[i];
                    dq_new[i] = dq_new[i].min(0.0);
                } else if q_new[i] < self.limits.q_min[i] {
                    q_new[i] = self.limits.q_min[i];
                    dq_new[i] = dq_new[i].max(0.0);
                }
            }
            self.q = q_new;
            self.dq = dq_new;
        }
        self.time += dt;
        self.track_load(dt);
    }

    /// Updates the load's CoM acceleration and angular acceleration over the last step.
    fn track_load(&mut self, dt: f64) {
        let Some(load) = &self.load else {
            self.load_motion = None;
            return;
        };
        let (_, jb, _) = sawyer::tool_kinematics(
            &self.q,
            &Isometry3::translation(load.com.x, load.com.y, load.com.z),
        );
        let tw = jb * self.dq;
        let (a, dw) = match &self.load_motion {
            Some((prev, _, _)) => {
                let d = (tw - prev) / dt;
                (
                    Vector3::new(d[0], d[1], d[2]),
                    Vector3::new(d[3], d[4], d[5]),
                )
            }
            None => (Vector3::zeros(), Vector3::zeros()),
        };
        self.load_motion = Some((tw, a, dw));
    }

    /// [`Self::step`] with [`ServoImperfections`]: `n` sub-steps of `h`, each joint its own lag
    /// towards r_eff = g·r + d_c/ω (exact for d_c held over the sub-step).
    fn step_imperfect(&mut self, n: usize, h: f64) {
        for k in 0..n {
            let t = self.time + k as f64 * h;
            if let Some(servo) = self.servo.as_mut() {
                servo.advance(t);
            }
            let mut r = self.reference();
            let dc = self.disturbance_now(t, h);
            let Some(servo) = self.servo.as_mut() else {
                return;
            };
            servo.last_dc = dc;
            let mut q_new = self.q;
            let mut dq_new = self.dq;
            for i in 0..7 {
                let omega = std::f64::consts::TAU * servo.bandwidth[i];
                if let Some(a) = &self.cfg.acceleration_limits {
                    r[i] = r[i].clamp(self.dq[i] - a[i] * h, self.dq[i] + a[i] * h);
                }
                let (decay, gain) = if omega > 0.0 {
                    let d = (-omega * h).exp();
                    (d, (1.0 - d) / omega)
                } else {
                    (1.0, h)
                };
                let r_eff = servo.gain[i] * r[i] + if omega > 0.0 { dc[i] / omega } else { 0.0 };
                dq_new[i] = r_eff + (self.dq[i] - r_eff) * decay;
                q_new[i] = self.q[i] + r_eff * h + (self.dq[i] - r_eff) * gain;
                if q_new[i] > self.limits.q_max[i] {
                    q_new[i] = self.limits.q_max[i];
                    dq_new[i] = dq_new[i].min(0.0);
                } else if q_new[i] < self.limits.q_min[i] {
                    q_new[i] = self.limits.q_min[i];
                    dq_new[i] = dq_new[i].max(0.0);
                }
            }
            self.q = q_new;
            self.dq = dq_new;
        }
    }

    /// d_c at `t` (paper B eq. 4): the seeded disturbance plus the tool load's uncompensated
    /// inertial torque over the effective joint inertia (accelerations from the previous
    /// sub-step's motion), clamped to `max_accel`.
    fn disturbance_now(&mut self, t: f64, h: f64) -> Joints {
        let imp = &self.cfg.imperfections;
        let mut d = Joints::zeros();
        let load_motion = match (&self.load, imp.joint_inertia) {
            (Some(load), Some(_)) => {
                let (pose, jb, _) = sawyer::tool_kinematics(
                    &self.q,
                    &Isometry3::translation(load.com.x, load.com.y, load.com.z),
                );
                let tw = jb * self.dq;
                Some((*load, pose, jb, tw))
            }
            _ => None,
        };
        let Some(servo) = self.servo.as_mut() else {
            return d;
        };
        for (i, comps) in servo.dist.iter().enumerate() {
            for &(a, w, ph) in comps {
                d[i] += a * (w * t + ph).sin();
            }
        }
        if let (Some((load, pose, jb, tw)), Some(inertia)) = (load_motion, imp.joint_inertia) {
            let v = Vector3::new(tw[0], tw[1], tw[2]);
            let w = Vector3::new(tw[3], tw[4], tw[5]);
            if let Some((v0, w0)) = servo.prev_load_motion {
                let a = (v - v0) / h;
                let dw = (w - w0) / h;
                let r = pose.rotation.to_rotation_matrix();
                let i_world = r.matrix()
                    * nalgebra::Matrix3::from_diagonal(&load.inertia)
                    * r.matrix().transpose();
                let f = a * load.mass;
                let m = i_world * dw + w.cross(&(i_world * w));
                let wrench = nalgebra::SVector::<f64, 6>::new(f.x, f.y, f.z, m.x, m.y, m.z);
                let tau = -(jb.transpose() * wrench);
                for i in 0..7 {
                    if inertia[i] > 0.0 {
                        d[i] += tau[i] / inertia[i];
                    }
                }
            }
            servo.prev_load_motion = Some((v, w));
        }
        let m = imp.max_accel.max(0.0);
        d.map(|x| x.clamp(-m, m))
    }

    /// `right_hand` pose in `base`.
    pub fn hand_pose(&self) -> Isometry3<f64> {
        sawyer::forward_kinematics(&self.q)
    }

    /// Pose, base-axes and own-axes Jacobian of a frame fixed to `right_hand` (e.g. the F/T
    /// sensor), given by its pose in `right_hand`.
    pub fn tool_kinematics(
        &self,
        hand_to_tool: &Isometry3<f64>,
    ) -> (Isometry3<f64>, Jacobian, Jacobian) {
        sawyer::tool_kinematics(&self.q, hand_to_tool)
    }

    /// Wrench of the tool load on a frame fixed to `right_hand` (given by its pose in
    /// `right_hand`), in that frame's axes, torque about its origin: what a wrist F/T sensor there
    /// reads from the load: its weight, and with `inertial_load_wrench` its inertia (a_c, ω̇ by
    /// difference over the last step). Zero without a load.
    pub fn load_wrench_in(&self, hand_to_sensor: &Isometry3<f64>) -> Wrench {
        let Some(load) = &self.load else {
            return Wrench::zeros();
        };
        let hand = self.hand_pose();
        let sensor = hand * hand_to_sensor;
        // The load pushes on the sensor with m·(g − a_c) and turns it with −(I·ω̇ + ω×I·ω).
        let (a, dw, w) = match self
            .load_motion
            .as_ref()
            .filter(|_| self.cfg.inertial_load_wrench)
        {
            Some((tw, a, dw)) => (*a, *dw, Vector3::new(tw[3], tw[4], tw[5])),
            None => (Vector3::zeros(), Vector3::zeros(), Vector3::zeros()),
        };
        let f = sensor.rotation.inverse() * ((gravity_vector() - a) * load.mass);
        let c = hand_to_sensor.inverse() * nalgebra::Point3::from(load.com);
        let r = hand.rotation.to_rotation_matrix();
        let i_world =
            r.matrix() * nalgebra::Matrix3::from_diagonal(&load.inertia) * r.matrix().transpose();
        let m_in = sensor.rotation.inverse() * -(i_world * dw + w.cross(&(i_world * w)));
        let t = c.coords.cross(&f) + m_in;
        Wrench::new(f.x, f.y, f.z, t.x, t.y, t.z)
    }

    /// Joint torques needed to hold the tool load against gravity (N·m): −J_cᵀ·m·g.
    pub fn load_gravity_torque(&self) -> Joints {
        let Some(load) = &self.load else {
            return Joints::zeros();
        };
        let (_, jb, _) = sawyer::tool_kinematics(
            &self.q,
            &Isometry3::translation(load.com.x, load.com.y, load.com.z),
        );
        -(jb.fixed_view::<3, 7>(0, 0).transpose() * (gravity_vector() * load.mass))
    }

    /// The full observable state.
    pub fn state(&self) -> SawyerState {
        SawyerState {
            time: self.time,
            q: self.q,
            dq: self.dq,
            mode: self.mode,
            timed_out: self.timed_out,
            enabled: self.enabled,
            load_torque: self.load_gravity_torque(),
        }
    }
}

impl Servo {
    fn draw(cfg: &SawyerWorldConfig) -> Self {
        let imp = &cfg.imperfections;
        let mut rng = super::rng::SimRng::new(imp.seed ^ 0x5A57_7E12);
        let spread = imp.bandwidth_spread.clamp(0.0, 0.9);
        let bandwidth =
            core::array::from_fn(|_| cfg.bandwidth_hz * (1.0 + rng.range(-spread, spread)));
        let gain = core::array::from_fn(|_| 1.0 + rng.range(-imp.gain_error, imp.gain_error));
        // Three equal sinusoids of amplitude A have RMS A·sqrt(3/2).
        let amp = imp.disturbance_rms / 1.5f64.sqrt();
        let dist = core::array::from_fn(|_| {
            core::array::from_fn(|_| {
                (
                    amp,
                    std::f64::consts::TAU * rng.range(0.3, 6.0),
                    rng.range(0.0, std::f64::consts::TAU),
                )
            })
        });
        Self {
            bandwidth,
            gain,
            dist,
            pending: [(0.0, Joints::zeros()); DELAY_SLOTS],
            pending_len: 0,
            prev_load_motion: None,
            last_dc: Joints::zeros(),
            current: None,
        }
    }

    /// A velocity command that takes effect at `at`.
    fn push(&mut self, at: f64, cmd: Joints) {
        if self.pending_len == DELAY_SLOTS {
            // Full (commands far faster than the dead time): the oldest takes effect now.
            self.current = Some(self.pending[0].1);
            self.pending.copy_within(1.., 0);
            self.pending_len -= 1;
        }
        self.pending[self.pending_len] = (at, cmd);
        self.pending_len += 1;
    }

    /// Lets the commands due by `t` take effect.
    fn advance(&mut self, t: f64) {
        let due = self.pending[..self.pending_len]
            .iter()
            .take_while(|(at, _)| *at <= t + 1e-12)
            .count();
        if due > 0 {
            self.current = Some(self.pending[due - 1].1);
            self.pending.copy_within(due..self.pending_len, 0);
            self.pending_len -= due;
        }
    }
}

fn clamp_timeout(t: f64) -> f64 {
    if t.is_nan() { 0.2 } else { t.clamp(0.0, 1.0) }
}
