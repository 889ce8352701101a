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
}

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
            cfg,
        }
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
    }

    fn hold(&mut self) {
        self.mode = SawyerMode::Position;
        self.position_cmd = self.q;
    }

    /// The velocity reference the servo tracks now, clamped to the velocity limits.
    fn reference(&self) -> Joints {
        let raw = match self.mode {
            SawyerMode::Velocity => self.velocity_cmd,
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

    /// Gravity wrench of the tool load on a frame fixed to `right_hand` (given by its pose in
    /// `right_hand`), in that frame's axes, torque about its origin: what a wrist F/T sensor there
    /// reads from the load. Zero without a load.
    pub fn load_wrench_in(&self, hand_to_sensor: &Isometry3<f64>) -> Wrench {
        let Some(load) = &self.load else {
            return Wrench::zeros();
        };
        let sensor = self.hand_pose() * hand_to_sensor;
        let f = sensor.rotation.inverse() * (gravity_vector() * load.mass);
        let c = hand_to_sensor.inverse() * nalgebra::Point3::from(load.com);
        let t = c.coords.cross(&f);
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

fn clamp_timeout(t: f64) -> f64 {
    if t.is_nan() { 0.2 } else { t.clamp(0.0, 1.0) }
}
