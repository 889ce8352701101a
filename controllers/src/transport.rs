//! Paper B: cooperative transport with a four-level task-priority adaptive one-side SMC.
//!
//! [`TransportController::step`] is the pseudo-code of paper B §7 (lines 1–26), one block per
//! line, each block commented with its line number and equation, so it can be read side by side
//! with the paper:
//!
//! * Level 1 (eqs. 25–31): keep the tool's roll/pitch(/yaw) within `max_deviation` of the
//!   reference (one-side SMC on the orientation angles).
//! * Level 2 (eqs. 33–41): follow the operator's force (linear force magnitude above `F_l0`) and
//!   yaw torque (above `F_γ0`), the unknown contact stiffness folded into `W̄₂` (eq. 40).
//! * Level 3 (eq. 42): bring the tool speed to zero (continuous term + conventional SMC).
//! * Level 4 (eq. 43): pull the redundant arm towards the home configuration `q₀`.
//! * Eqs. (6)–(7) stack the levels; the acceleration is integrated to the velocity command.
//!
//! Frames and units (see docs/paper-b.md): angles in rad, forces in N, torques in N·m, SI
//! everywhere. The "tool" frame is the model's end frame (`right_hand` for Sawyer); the wrist
//! sensor may be mounted with a fixed rotation/offset ([`SensorMount`]). `J` (pseudo-code
//! lines 3, 9, 13) is the Jacobian of the pose `p = (x, y, z, α, β, γ)`: base-axes linear rows
//! and roll-pitch-yaw-rate rows; `J_n` (line 11) is the geometric Jacobian in tool axes.

use nalgebra::{Isometry3, Matrix3, SMatrix, SVector, Vector3};
use serde::{Deserialize, Serialize};

use crate::model::{Jacobian, Joints};
use crate::one_side_smc::{AdaptiveGain, AsgParams, one_side_equality, pos, sign};
use crate::task_priority::TaskPriority;

/// Kinematics the transport controller needs: pose of the tool frame in the base, geometric
/// Jacobian of its origin in base axes and in tool axes (paper B eqs. 1–2).
pub trait ArmKinematics {
    /// `(base→tool pose, J in base axes, J_n in tool axes)` at `q`.
    fn kinematics(&self, q: &Joints) -> (Isometry3<f64>, Jacobian, Jacobian);
}

/// The Rethink Sawyer of paper B §8 (`controllers::model::sawyer`, tool = `right_hand`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SawyerKinematics;

impl ArmKinematics for SawyerKinematics {
    fn kinematics(&self, q: &Joints) -> (Isometry3<f64>, Jacobian, Jacobian) {
        crate::model::sawyer::kinematics(q)
    }
}

/// One orientation inequality of Level 1, paper B eqs. (25)–(27):
/// `σ = |angle − reference| − max_deviation ≤ 0`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AngleConstraint {
    /// Whether the constraint is imposed (e.g. yaw is unconstrained in experiment 1).
    pub enabled: bool,
    /// Reference angle (rad).
    pub reference: f64,
    /// Largest allowed deviation from the reference (rad).
    pub max_deviation: f64,
}

/// Which way the sensor's force/torque points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WrenchConvention {
    /// The sensor reports the wrench the environment (the operator) applies to the tool (ATI
    /// convention). Paper B's `F` (eq. 32, `F = K_s Δs`, rising as the tool moves into the
    /// operator) is its negative.
    AppliedToTool,
    /// The sensor already reports paper B's `F`: the wrench the tool applies to the environment.
    AppliedByTool,
}

/// Pose of the force sensor frame in the tool frame, and its sign convention.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SensorMount {
    /// Orientation of the sensor frame in the tool frame as roll-pitch-yaw
    /// `R = Rz(yaw)·Ry(pitch)·Rx(roll)` (rad): `f_tool = R f_sensor`.
    pub rotation_rpy: [f64; 3],
    /// Origin of the sensor frame in tool axes (m); moves torques to the tool origin.
    pub translation: [f64; 3],
    /// Sign convention of the measured wrench.
    pub convention: WrenchConvention,
}

impl Default for SensorMount {
    fn default() -> Self {
        Self {
            rotation_rpy: [0.0; 3],
            translation: [0.0; 3],
            convention: WrenchConvention::AppliedToTool,
        }
    }
}

/// Parameters of the transport controller; the defaults are paper B §8.2 with the Level 1
/// references of the first experiment ([`TransportParams::experiment1`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TransportParams {
    /// Nominal control period `T_s` (s); §8.2 ii): 20 ms. Used when an input's `dt` is not a
    /// positive finite number, and the longest step the integrators take (line 24, eqs. 31, 41).
    pub ts: f64,
    /// Singular-value tolerance of every pseudoinverse (§2.3; not given in the paper).
    pub pinv_tolerance: f64,
    /// Level 1 roll constraint `α` (eq. 25); §8.2 iii): `α_ref = 180°`, `α_max = 1°`.
    pub roll: AngleConstraint,
    /// Level 1 pitch constraint `β` (eq. 26); §8.2 iii): `β_ref = 0`, `β_max = 1°`.
    pub pitch: AngleConstraint,
    /// Level 1 yaw constraint `γ` (eq. 27); experiment 1: unconstrained.
    pub yaw: AngleConstraint,
    /// Approach parameters `K₁` (diagonal, s); §8.2: 0.05.
    pub k1: [f64; 3],
    /// Initial switching-gain weights `W₁` (diagonal); §8.2: 1.
    pub w1: [f64; 3],
    /// Level 1 switching gain `u₁⁺` (rad/s²); §8.2: 0.005.
    pub u1_plus: f64,
    /// ASG of each `W₁` entry (eq. 31); §8.2: `μ₁ = 0` (no adaptation).
    pub asg1: [AsgParams; 3],
    /// Linear force threshold `F_l0` (N), eq. (33); §8.2: 2 N.
    pub f_l0: f64,
    /// Yaw torque threshold `F_γ0` (N·m), eq. (35); §8.2: 0.2 N·m.
    pub f_gamma0: f64,
    /// Whether the yaw-torque constraint (eq. 35) is used (experiment 1: yes).
    pub torque_constraint: bool,
    /// Approach parameters `K₂ = diag(K_2l, K_2γ)` (s); §8.2: 0.05.
    pub k2: [f64; 2],
    /// Initial weights `W̄₂ = diag(W̄_2l, W̄_2γ)` (eq. 40, stiffness folded in); §8.2: (5, 4).
    pub w2bar: [f64; 2],
    /// Level 2 switching gain `u₂⁺`; §8.2: 0.05.
    pub u2_plus: f64,
    /// ASG of each `W̄₂` entry (eq. 41); §8.2: `μ₂ = (0.04, 0.02)`.
    pub asg2: [AsgParams; 2],
    /// Level 3 velocity gain `K_3v` (1/s), eq. (42); §8.2: 5.
    pub k3v: f64,
    /// Level 3 switching gain `u₃⁺`, eq. (42); §8.2: 1.
    pub u3_plus: f64,
    /// Level 4 velocity gain `K_4v` (1/s), eq. (43); §8.2: 3.
    pub k4v: f64,
    /// Level 4 position gain `K_4p` (1/s²), eq. (43); §8.2: 1.
    pub k4p: f64,
    /// Home configuration `q₀` (rad), eq. (43); §8.2 vi).
    pub q0: [f64; 7],
    /// Force sensor mounting.
    pub sensor: SensorMount,
    /// Smallest `|cos β|` used when converting angular velocity to roll-pitch-yaw rates
    /// (guards the gimbal lock at `β = ±90°`, far outside the allowed region).
    pub min_cos_pitch: f64,
}

impl Default for TransportParams {
    fn default() -> Self {
        Self::experiment1()
    }
}

/// Degrees → radians.
fn deg(x: f64) -> f64 {
    x.to_radians()
}

impl TransportParams {
    /// Paper B §8.2 with experiment 1 (§8.3): roll 180° and pitch 0 within ±1°, yaw free and
    /// guided by the operator's torque.
    pub fn experiment1() -> Self {
        let fixed = AsgParams::default();
        Self {
            ts: 0.02,
            pinv_tolerance: 1e-3,
            roll: AngleConstraint {
                enabled: true,
                reference: deg(180.0),
                max_deviation: deg(1.0),
            },
            pitch: AngleConstraint {
                enabled: true,
                reference: 0.0,
                max_deviation: deg(1.0),
            },
            yaw: AngleConstraint {
                enabled: false,
                reference: 0.0,
                max_deviation: deg(1.0),
            },
            k1: [0.05; 3],
            w1: [1.0; 3],
            u1_plus: 0.005,
            asg1: [fixed; 3],
            f_l0: 2.0,
            f_gamma0: 0.2,
            torque_constraint: true,
            k2: [0.05; 2],
            w2bar: [5.0, 4.0],
            u2_plus: 0.05,
            asg2: [
                AsgParams { mu: 0.04, ..fixed },
                AsgParams { mu: 0.02, ..fixed },
            ],
            k3v: 5.0,
            u3_plus: 1.0,
            k4v: 3.0,
            k4p: 1.0,
            q0: [
                deg(0.17),
                deg(-67.15),
                deg(-0.12),
                deg(124.73),
                deg(0.12),
                deg(32.32),
                deg(190.22),
            ],
            sensor: SensorMount::default(),
            min_cos_pitch: 1e-3,
        }
    }

    /// Paper B experiment 2 (§8.3): roll `180° + 30°`, pitch 0 and yaw 0 constrained (the yaw
    /// deviation is not given; 1° like roll and pitch), only the linear forces guide the tool
    /// (the yaw degree of freedom belongs to Level 1, so the torque constraint is off).
    pub fn experiment2() -> Self {
        let mut p = Self::experiment1();
        p.roll.reference = deg(210.0);
        p.yaw = AngleConstraint {
            enabled: true,
            reference: 0.0,
            max_deviation: deg(1.0),
        };
        p.torque_constraint = false;
        p
    }
}

/// Measurements for one control period (pseudo-code line 1); logging these is enough to replay.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TransportInput {
    /// Time since the previous step (s): `T_s`, or a multiple after missed periods.
    pub dt: f64,
    /// Measured joint positions `q` (rad).
    pub q: Joints,
    /// Measured joint velocities `q̇` (rad/s).
    pub dq: Joints,
    /// Wrist wrench `[Fx Fy Fz Tx Ty Tz]` in the sensor frame (N, N·m), filtered by the sensor.
    pub wrench: [f64; 6],
    /// Which sample `wrench` is (any counter that changes with every new sample), if known. A
    /// step that sees the same sample again keeps the last Ḟ (line 4), and the next new sample's
    /// difference is divided by the time since the last new one: after an input pause, one
    /// difference over the whole pause instead of over one period. `None`: every step is new.
    pub wrench_seq: Option<u64>,
}

/// Internal signals of one step (what the paper plots in figs. 9–14).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TransportDiagnostics {
    /// The elapsed time since the previous step (s); the integrators step by `min(dt, T_s)`.
    pub dt: f64,
    /// Tool position in the base (m).
    pub position: [f64; 3],
    /// Tool roll-pitch-yaw `(α, β, γ)` (rad).
    pub rpy: [f64; 3],
    /// `ṗ = J q̇`: linear velocity (m/s) and roll-pitch-yaw rates (rad/s), line 3.
    pub pose_rate: [f64; 6],
    /// Paper B's `F` in tool axes (N, N·m).
    pub force: [f64; 6],
    /// `Ḟ` by backward difference (line 4).
    pub force_rate: [f64; 6],
    /// Level 1 original constraints `σ₁` (rad), eqs. (25)–(27).
    pub sigma1: [f64; 3],
    /// Level 1 modified constraints `φ₁` (rad), line 5.
    pub phi1: [f64; 3],
    /// Level 1 activations `pos(φ₁)` (false for disabled constraints).
    pub active1: [bool; 3],
    /// Level 1 weights `W₁` (line 7).
    pub w1: [f64; 3],
    /// Level 2 original constraints `σ₂ = (F_l − F_l0, |F_γ| − F_γ0)`, eqs. (33), (35).
    pub sigma2: [f64; 2],
    /// Level 2 modified constraints `φ₂`, line 6.
    pub phi2: [f64; 2],
    /// Level 2 activations `pos(φ₂)` (false for a disabled torque constraint).
    pub active2: [bool; 2],
    /// Level 2 weights `W̄₂` (line 8).
    pub w2bar: [f64; 2],
    /// Contribution of levels 1–4 to `q̈_c`: `q̈_{c,i} − q̈_{c,i−1}` (rad/s²), lines 17–23.
    pub level_ddq: [[f64; 7]; 4],
    /// Numerical rank of `A_i N_{i−1}` for levels 1–4.
    pub level_rank: [usize; 4],
}

/// Result of one control period.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TransportOutput {
    /// Joint velocity command `q̇_c` (rad/s), line 24: send to the joint controllers.
    pub dq_command: Joints,
    /// Commanded joint acceleration `q̈_{c,4}` (rad/s²), line 23.
    pub ddq_command: Joints,
    /// Internal signals.
    pub diagnostics: TransportDiagnostics,
}

/// Paper B's transport controller (§4, pseudo-code §7).
#[derive(Debug, Clone)]
pub struct TransportController<K: ArmKinematics = SawyerKinematics> {
    params: TransportParams,
    kinematics: K,
    /// Sensor → tool rotation and sensor origin in tool axes.
    sensor_rotation: Matrix3<f64>,
    sensor_origin: Vector3<f64>,
    /// Adaptive `W₁` entries (eq. 31) and `W̄₂` entries (eq. 41); they keep `φ_prev`.
    w1: [AdaptiveGain; 3],
    w2bar: [AdaptiveGain; 2],
    /// `q̇_{c,prev}` (None before the first step: start from the measured `q̇`).
    dq_command_prev: Option<Joints>,
    /// `F_prev` and its sample's sequence number (None before the first step: `Ḟ = 0`).
    force_prev: Option<(SVector<f64, 6>, Option<u64>)>,
    /// The last `Ḟ`, kept while the same sample is seen again.
    force_rate_prev: SVector<f64, 6>,
    /// Time since the step that took `F_prev` (s), over steps that saw it again.
    since_force_prev: f64,
}

impl TransportController<SawyerKinematics> {
    /// A controller for the Sawyer of paper B §8.
    pub fn new(params: TransportParams) -> Self {
        Self::with_kinematics(params, SawyerKinematics)
    }
}

/// Wraps an angle difference into `(−π, π]` (roll is near ±180°).
fn wrap_angle(x: f64) -> f64 {
    let two_pi = core::f64::consts::TAU;
    let mut y = x % two_pi;
    if y > core::f64::consts::PI {
        y -= two_pi;
    } else if y <= -core::f64::consts::PI {
        y += two_pi;
    }
    y
}

/// Roll-pitch-yaw `(α, β, γ)` of `R = Rz(γ)·Ry(β)·Rx(α)`.
fn roll_pitch_yaw(r: &Matrix3<f64>) -> [f64; 3] {
    let roll = r[(2, 1)].atan2(r[(2, 2)]);
    let pitch = (-r[(2, 0)]).atan2((r[(0, 0)] * r[(0, 0)] + r[(1, 0)] * r[(1, 0)]).sqrt());
    let yaw = r[(1, 0)].atan2(r[(0, 0)]);
    [roll, pitch, yaw]
}

/// Rotation `Rz(yaw)·Ry(pitch)·Rx(roll)`.
fn rotation_from_rpy(rpy: [f64; 3]) -> Matrix3<f64> {
    *nalgebra::Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).matrix()
}

impl<K: ArmKinematics> TransportController<K> {
    /// A controller on any arm model (the paper's method is not Sawyer-specific).
    pub fn with_kinematics(params: TransportParams, kinematics: K) -> Self {
        let w1 = core::array::from_fn(|i| AdaptiveGain::new(params.w1[i], params.asg1[i]));
        let w2bar = core::array::from_fn(|i| AdaptiveGain::new(params.w2bar[i], params.asg2[i]));
        Self {
            params,
            kinematics,
            sensor_rotation: rotation_from_rpy(params.sensor.rotation_rpy),
            sensor_origin: Vector3::from(params.sensor.translation),
            w1,
            w2bar,
            dq_command_prev: None,
            force_prev: None,
            force_rate_prev: SVector::<f64, 6>::zeros(),
            since_force_prev: 0.0,
        }
    }

    /// The parameters in use.
    pub fn params(&self) -> &TransportParams {
        &self.params
    }

    /// Paper B's `F` (tool axes) from the sensor wrench.
    fn tool_wrench(&self, w: &[f64; 6]) -> SVector<f64, 6> {
        let f_s = Vector3::new(w[0], w[1], w[2]);
        let t_s = Vector3::new(w[3], w[4], w[5]);
        let f = self.sensor_rotation * f_s;
        let t = self.sensor_rotation * t_s + self.sensor_origin.cross(&f);
        let s = match self.params.sensor.convention {
            WrenchConvention::AppliedToTool => -1.0,
            WrenchConvention::AppliedByTool => 1.0,
        };
        SVector::<f64, 6>::new(s * f.x, s * f.y, s * f.z, s * t.x, s * t.y, s * t.z)
    }

    /// One control period: pseudo-code lines 1–26 of paper B §7. Allocation-free.
    pub fn step(&mut self, input: &TransportInput) -> TransportOutput {
        let p = self.params;
        let ts = if input.dt.is_finite() && input.dt > 0.0 {
            input.dt
        } else {
            p.ts
        };
        // The integrators (q̇_c, line 24, and the adaptive gains, lines 7–8) advance by at most
        // one nominal period T_s. After missed periods the robot held its last command; a longer
        // step would multiply Level 3's switching term (eq. 42) into a jump of the velocity
        // command (seen: 0.16 s after a host stall → 1.9 rad/s on joint 2). Ḟ uses the
        // time since the last new wrench sample (line 4).
        let ts_step = ts.min(p.ts);

        // Line 1: [q, q̇, F] = GetRobotStateAndForce (F in tool axes, paper B's sign).
        let q = input.q;
        let dq = input.dq;
        let force = self.tool_wrench(&input.wrench);

        // Line 2: p = l(q), eq. (1): tool position and roll-pitch-yaw angles.
        let (pose, j_base, j_n) = self.kinematics.kinematics(&q);
        let rot = *pose.rotation.to_rotation_matrix().matrix();
        let rpy = roll_pitch_yaw(&rot);
        // J of p = (x, y, z, α, β, γ): angular rows mapped from ω to roll-pitch-yaw rates,
        // [α̇ β̇ γ̇]ᵀ = E⁻¹(α, β, γ) ω with ω = E [α̇ β̇ γ̇]ᵀ for R = Rz(γ)Ry(β)Rx(α).
        let (sb, cb0) = rpy[1].sin_cos();
        let cb = if cb0.abs() < p.min_cos_pitch {
            p.min_cos_pitch.copysign(cb0)
        } else {
            cb0
        };
        let (sg, cg) = rpy[2].sin_cos();
        let e_inv = Matrix3::new(
            cg / cb,
            sg / cb,
            0.0,
            -sg,
            cg,
            0.0,
            sb * cg / cb,
            sb * sg / cb,
            1.0,
        );
        let mut j: Jacobian = j_base;
        let j_rpy = e_inv * j_base.fixed_rows::<3>(3);
        j.fixed_rows_mut::<3>(3).copy_from(&j_rpy);

        // Line 3: ṗ = J q̇, eq. (2).
        let p_dot = j * dq;

        // Line 4: Ḟ = (F − F_prev) / T_s (backward Euler; 0 on the first step), T_s being the
        // time since F_prev's sample was new; the same sample again keeps the last Ḟ.
        let seq = input.wrench_seq;
        let same_sample =
            matches!(self.force_prev, Some((_, prev)) if seq.is_some() && seq == prev);
        let force_rate = match self.force_prev {
            Some(_) if same_sample => self.force_rate_prev,
            Some((prev, _)) => (force - prev) / (self.since_force_prev + ts),
            None => SVector::<f64, 6>::zeros(),
        };

        // Line 5: φ₁, eqs. (19), (25)–(27): |e| − e_max + K₁ sign(e) ė for e = angle − ref.
        let limits = [p.roll, p.pitch, p.yaw];
        let mut err1 = [0.0; 3];
        let mut sigma1 = [0.0; 3];
        let mut phi1 = SVector::<f64, 3>::zeros();
        for i in 0..3 {
            err1[i] = wrap_angle(rpy[i] - limits[i].reference);
            sigma1[i] = err1[i].abs() - limits[i].max_deviation;
            phi1[i] = sigma1[i] + p.k1[i] * sign(err1[i]) * p_dot[3 + i];
        }

        // Line 6: φ₂, eqs. (19), (33), (35).
        let f_lin = force.fixed_rows::<3>(0).into_owned();
        let f_l = f_lin.norm();
        let f_gamma = force[5];
        let sigma2 = [f_l - p.f_l0, f_gamma.abs() - p.f_gamma0];
        let f_l_dot = if f_l > 0.0 {
            f_lin.dot(&force_rate.fixed_rows::<3>(0)) / f_l
        } else {
            0.0
        };
        let phi2 = SVector::<f64, 2>::new(
            sigma2[0] + p.k2[0] * f_l_dot,
            sigma2[1] + p.k2[1] * sign(f_gamma) * force_rate[5],
        );
        // Disabled constraints never activate (their A row and b entry stay zero).
        let enabled1 = [p.roll.enabled, p.pitch.enabled, p.yaw.enabled];
        let enabled2 = [true, p.torque_constraint];
        let gate1 = SVector::<f64, 3>::from_fn(|i, _| {
            if enabled1[i] {
                phi1[i]
            } else {
                f64::NEG_INFINITY
            }
        });
        let gate2 = SVector::<f64, 2>::from_fn(|i, _| {
            if enabled2[i] {
                phi2[i]
            } else {
                f64::NEG_INFINITY
            }
        });

        // Line 7: W₁ = W₁,prev + T_s μ₁ f_ASG(φ₁, φ₁,prev), eq. (31).
        let w1 = SVector::<f64, 3>::from_fn(|i, _| self.w1[i].update(gate1[i], ts_step));
        // Line 8: W̄₂ = W̄₂,prev + T_s μ₂ f_ASG(φ₂, φ₂,prev), eq. (41).
        let w2bar = SVector::<f64, 2>::from_fn(|i, _| self.w2bar[i].update(gate2[i], ts_step));

        // Lines 9–10: A₁ = v2m(pos(φ₁)) K₁ H₁ J, b₁ = −W₁ pos(φ₁) u₁⁺, eqs. (28)–(30);
        // H₁ picks the roll/pitch/yaw-rate rows of J with sign(angle − ref), eq. (29).
        let k1_h1_j = SMatrix::<f64, 3, 7>::from_fn(|i, c| p.k1[i] * sign(err1[i]) * j[(3 + i, c)]);
        let (a1, b1) = one_side_equality(&k1_h1_j, &gate1, &w1, p.u1_plus);

        // Lines 11–12: A₂ = v2m(pos(φ₂)) K₂ H₂ J_n, b₂ = −W̄₂ pos(φ₂) u₂⁺, eqs. (38)–(40);
        // H₂ = [F̄x F̄y F̄z 0 0 0; 0 0 0 0 0 sign(F_γ)], F̄ = F / F_l, eq. (39).
        let f_bar = if f_l > 0.0 {
            f_lin / f_l
        } else {
            Vector3::zeros()
        };
        let h2_lin = j_n.fixed_rows::<3>(0).tr_mul(&f_bar).transpose(); // F̄ᵀ J_n,lin
        let mut k2_h2_jn = SMatrix::<f64, 2, 7>::zeros();
        k2_h2_jn.set_row(0, &(h2_lin * p.k2[0]));
        k2_h2_jn.set_row(1, &(j_n.row(5) * (p.k2[1] * sign(f_gamma))));
        let (a2, b2) = one_side_equality(&k2_h2_jn, &gate2, &w2bar, p.u2_plus);

        // Lines 13–14: A₃ = J, b₃ = −K₃v ṗ − sign(ṗ) u₃⁺, eq. (42).
        let a3 = j;
        let b3 = SVector::<f64, 6>::from_fn(|i, _| -p.k3v * p_dot[i] - sign(p_dot[i]) * p.u3_plus);

        // Lines 15–16: A₄ = I, b₄ = −K₄v q̇ + K₄p (q₀ − q), eq. (43).
        // (A₄ = I is used implicitly by `add_last_level_identity` below.)
        let b4 = -dq * p.k4v + (Joints::from(p.q0) - q) * p.k4p;

        // Lines 17–23: q̈_{c,i} and N_i, eqs. (6)–(7), i = 1..4 (q̈_{c,0} = 0, N₀ = I).
        let mut tp = TaskPriority::<7>::new(p.pinv_tolerance);
        let l1 = tp.add_level(&a1, &b1); // lines 17–18
        let l2 = tp.add_level(&a2, &b2); // lines 19–20
        let l3 = tp.add_level(&a3, &b3); // lines 21–22
        // Line 23 with A₄ = I: (A₄N₃)† = N₃† = N₃ exactly (N₃ is an orthogonal projector).
        let l4 = tp.add_last_level_identity(&b4); // line 23
        let ddq = *tp.solution();

        // Line 24: q̇_c = q̇_{c,prev} + T_s q̈_{c,4} (the first step starts from the measured q̇).
        let dq_prev = self.dq_command_prev.unwrap_or(dq);
        let dq_command = dq_prev + ddq * ts_step;

        // Line 25 (SendToJointControllers) is the caller's: it sends `dq_command`.
        // Line 26: keep q̇_c and F for the next period (φ_prev and W_prev live in the gains).
        self.dq_command_prev = Some(dq_command);
        if same_sample {
            self.since_force_prev += ts;
        } else {
            self.force_prev = Some((force, seq));
            self.since_force_prev = 0.0;
        }
        self.force_rate_prev = force_rate;

        let level_ddq = [
            l1.contribution.into(),
            l2.contribution.into(),
            l3.contribution.into(),
            l4.contribution.into(),
        ];
        TransportOutput {
            dq_command,
            ddq_command: ddq,
            diagnostics: TransportDiagnostics {
                dt: ts,
                position: pose.translation.vector.into(),
                rpy,
                pose_rate: p_dot.into(),
                force: force.into(),
                force_rate: force_rate.into(),
                sigma1,
                phi1: phi1.into(),
                active1: core::array::from_fn(|i| pos(gate1[i]) > 0.0),
                w1: w1.into(),
                sigma2,
                phi2: phi2.into(),
                active2: core::array::from_fn(|i| pos(gate2[i]) > 0.0),
                w2bar: w2bar.into(),
                level_ddq,
                level_rank: [l1.rank, l2.rank, l3.rank, l4.rank],
            },
        }
    }
}
