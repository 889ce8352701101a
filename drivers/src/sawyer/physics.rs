//! What the emulated arm does with a joint target: a trait a later world implements, and the
//! default first-order velocity-lag model with Intera's limits.

use protocol::sawyer::{JOINT_COUNT, POSITION_LOWER_RAD, POSITION_UPPER_RAD, VELOCITY_LIMIT_RAD_S};
use serde::{Deserialize, Serialize};

/// Seven joint values, `right_j0..right_j6`.
pub type Joints = [f64; JOINT_COUNT];

/// What the controller inside the robot asks the joints to do during one step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum JointTarget {
    /// Velocity mode: joint velocities (rad/s), already clamped to the velocity limits.
    Velocity(Joints),
    /// Position mode: move to `position` (rad) no faster than `max_velocity` (rad/s) per joint.
    /// Also the hold after a command timeout.
    Position {
        /// Target angles (rad).
        position: Joints,
        /// Speed bound per joint (rad/s).
        max_velocity: Joints,
    },
    /// Trajectory mode: position target with velocity feed-forward.
    Trajectory {
        /// Target angles (rad).
        position: Joints,
        /// Feed-forward velocities (rad/s).
        velocity: Joints,
    },
    /// Torque mode: joint torques (N·m).
    Torque(Joints),
    /// Motors off or stopped: the brakes hold the joints where they are.
    Brake,
}

/// Measured joint state.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct JointMeasurement {
    /// Angles (rad).
    pub position: Joints,
    /// Velocities (rad/s).
    pub velocity: Joints,
    /// Torques (N·m).
    pub effort: Joints,
}

/// The arm's dynamics behind the emulator; a later world (hil_tests) plugs in its own.
pub trait SawyerPhysics: Send {
    /// Advances by `dt` seconds following `target`.
    fn step(&mut self, dt: f64, target: &JointTarget);
    /// The current measured state.
    fn measure(&self) -> JointMeasurement;
}

/// Parameters of [`LagArm`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LagArmParams {
    /// Bandwidth of the velocity loop (Hz); paper B estimates 30 Hz for Sawyer.
    pub bandwidth_hz: f64,
    /// Proportional gain of position mode (1/s): velocity command = gain × position error.
    pub position_gain: f64,
    /// Lower joint limits (rad).
    pub position_lower: Joints,
    /// Upper joint limits (rad).
    pub position_upper: Joints,
    /// Velocity limits (rad/s).
    pub velocity_limit: Joints,
    /// Initial angles (rad).
    pub initial_position: Joints,
}

/// Intera's neutral pose (`named_poses.yaml`), rad.
pub const NEUTRAL_POSE: Joints = [0.0, -1.18, 0.0, 2.18, 0.0, 0.57, 3.3161];

impl Default for LagArmParams {
    /// 30 Hz, gain 10/s, the URDF limits, starting at the neutral pose.
    fn default() -> Self {
        Self {
            bandwidth_hz: 30.0,
            position_gain: 10.0,
            position_lower: POSITION_LOWER_RAD,
            position_upper: POSITION_UPPER_RAD,
            velocity_limit: VELOCITY_LIMIT_RAD_S,
            initial_position: NEUTRAL_POSE,
        }
    }
}

/// Joint velocity tracking through a first-order lag, exact for a step held over `dt`:
/// `dq += (1 − e^{−2π f_b dt}) (dq_cmd − dq)`, then velocity and position limits. Position mode
/// turns the position error into a velocity command. Torque mode is not modelled (it holds,
/// like [`JointTarget::Brake`]); effort is reported as zero.
#[derive(Debug, Clone)]
pub struct LagArm {
    params: LagArmParams,
    q: Joints,
    dq: Joints,
}

impl LagArm {
    /// An arm at `params.initial_position`, at rest.
    pub fn new(params: LagArmParams) -> Self {
        Self {
            q: params.initial_position,
            dq: [0.0; JOINT_COUNT],
            params,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &LagArmParams {
        &self.params
    }
}

impl SawyerPhysics for LagArm {
    // Joint-indexed math over several arrays reads best with an index.
    #[allow(clippy::needless_range_loop)]
    fn step(&mut self, dt: f64, target: &JointTarget) {
        let dt = dt.max(0.0);
        let p = &self.params;
        let mut command = [0.0; JOINT_COUNT];
        match target {
            JointTarget::Brake | JointTarget::Torque(_) => {
                self.dq = [0.0; JOINT_COUNT];
                return;
            }
            JointTarget::Velocity(v) => command = *v,
            JointTarget::Position {
                position,
                max_velocity,
            } => {
                for j in 0..JOINT_COUNT {
                    let m = max_velocity[j].abs();
                    command[j] = (p.position_gain * (position[j] - self.q[j])).clamp(-m, m);
                }
            }
            JointTarget::Trajectory { position, velocity } => {
                for j in 0..JOINT_COUNT {
                    command[j] = velocity[j] + p.position_gain * (position[j] - self.q[j]);
                }
            }
        }
        let a = 1.0 - (-std::f64::consts::TAU * p.bandwidth_hz.max(0.0) * dt).exp();
        for j in 0..JOINT_COUNT {
            let limit = p.velocity_limit[j].abs();
            let cmd = if command[j].is_finite() {
                command[j].clamp(-limit, limit)
            } else {
                0.0
            };
            self.dq[j] = (self.dq[j] + a * (cmd - self.dq[j])).clamp(-limit, limit);
            let q = self.q[j] + self.dq[j] * dt;
            let (lo, hi) = (p.position_lower[j], p.position_upper[j]);
            if q >= hi || q <= lo {
                self.q[j] = q.clamp(lo, hi);
                // At a limit the joint stops; motion away from it stays allowed.
                if (q >= hi && self.dq[j] > 0.0) || (q <= lo && self.dq[j] < 0.0) {
                    self.dq[j] = 0.0;
                }
            } else {
                self.q[j] = q;
            }
        }
    }

    fn measure(&self) -> JointMeasurement {
        JointMeasurement {
            position: self.q,
            velocity: self.dq,
            effort: [0.0; JOINT_COUNT],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn velocity_step_follows_the_first_order_lag() {
        let mut arm = LagArm::new(LagArmParams::default());
        let mut v = [0.0; JOINT_COUNT];
        v[0] = 0.5;
        let dt = 0.001;
        for _ in 0..10 {
            arm.step(dt, &JointTarget::Velocity(v));
        }
        let expected = 0.5 * (1.0 - (-std::f64::consts::TAU * 30.0 * 0.01).exp());
        assert!((arm.measure().velocity[0] - expected).abs() < 1e-12);
        for _ in 0..200 {
            arm.step(dt, &JointTarget::Velocity(v));
        }
        assert!((arm.measure().velocity[0] - 0.5).abs() < 1e-6);
    }

    #[test]
    fn limits_bound_velocity_and_position() {
        let mut arm = LagArm::new(LagArmParams::default());
        let mut v = [0.0; JOINT_COUNT];
        v[5] = 100.0;
        for _ in 0..2000 {
            arm.step(0.001, &JointTarget::Velocity(v));
            assert!(arm.measure().velocity[5] <= VELOCITY_LIMIT_RAD_S[5] + 1e-12);
        }
        let m = arm.measure();
        assert_eq!(m.position[5], POSITION_UPPER_RAD[5]);
        assert_eq!(m.velocity[5], 0.0);
        // j6 may exceed pi: it is never wrapped.
        assert!((m.position[6] - 3.3161).abs() < 1e-12);
    }

    #[test]
    fn position_mode_converges_and_brake_stops() {
        let mut arm = LagArm::new(LagArmParams::default());
        let mut target = NEUTRAL_POSE;
        target[1] += 0.2;
        let t = JointTarget::Position {
            position: target,
            max_velocity: VELOCITY_LIMIT_RAD_S,
        };
        for _ in 0..3000 {
            arm.step(0.001, &t);
        }
        assert!((arm.measure().position[1] - target[1]).abs() < 1e-6);
        arm.step(0.001, &JointTarget::Velocity([1.0; JOINT_COUNT]));
        arm.step(0.001, &JointTarget::Brake);
        assert_eq!(arm.measure().velocity, [0.0; JOINT_COUNT]);
    }
}
