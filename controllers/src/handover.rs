//! Ergonomic human-to-robot handover, paper A §IV: the hand-reaching reference (eqs. 18–20)
//! and the reach → grasp → place → release state machine, driving the DNN-AISM controller of
//! [`crate::aism`].
//!
//! Each [`HandoverController::step`]:
//! 1. forward kinematics, Jacobian and `M(q)` of the nominal Panda model (arm + hand);
//! 2. with a fresh IMU sample, `R_hᵇ = R_calib R_z(γ) R_y(β) R_x(α)` (eq. 18);
//! 3. the pose error `e = [p_ee − p_h; e_or]` (eq. 19);
//! 4. the phase transition, if its condition holds (at most one per step);
//! 5. the phase's reference: `q* = q − ν J⁺ e` while reaching (eq. 20, sign note in
//!    [`joint_reference`]), `q_place` while placing, the reference frozen at phase entry while
//!    grasping or releasing;
//! 6. one DNN-AISM step towards `q*`.
//!
//! The output torque excludes gravity: the Panda adds `g(q)` of the arm and its configured hand
//! load itself (FCI torque control), so it must not be sent twice.

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::aism::{Aism, AismError, AismInput, AismParams};
use crate::model::panda::{Frame, Panda};
use crate::model::{Jacobian, Joints};

/// A 6-vector `[position; orientation]` pose error.
pub type Vector6 = SVector<f64, 6>;

/// Paper A eq. (18): `R_hᵇ = R_calib R_z(γ) R_y(β) R_x(α)`, with `euler = (α, β, γ)` in rad
/// about the IMU's calibration-frame x, y, z axes (roll, pitch, yaw).
pub fn hand_rotation(r_calib: &Matrix3<f64>, euler: &Vector3<f64>) -> Matrix3<f64> {
    let rx = Rotation3::from_axis_angle(&Vector3::x_axis(), euler[0]);
    let ry = Rotation3::from_axis_angle(&Vector3::y_axis(), euler[1]);
    let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), euler[2]);
    r_calib * (rz * ry * rx).into_inner()
}

/// The rotation vector `θ ω` of `r ∈ SO(3)`, `θ ∈ [0, π]`: the `θ [W₃₂ W₁₃ W₂₁]ᵀ` of eq. (19),
/// computed through the unit quaternion so it stays accurate as `θ → 0` (where `W` is 0/0)
/// and as `θ → π` (where `R − Rᵀ → 0`).
pub fn rotation_vector(r: &Matrix3<f64>) -> Vector3<f64> {
    let rot = Rotation3::from_matrix_unchecked(*r);
    let quat = UnitQuaternion::from_rotation_matrix(&rot);
    let (mut w, mut v) = (quat.w, quat.imag());
    if w < 0.0 {
        w = -w;
        v = -v;
    }
    let s = v.norm();
    // θ = 2 atan2(‖v‖, w); θ/‖v‖ → 2/w (1 − ‖v‖²/(3w²)) as ‖v‖ → 0.
    let scale = if s > 1e-8 {
        2.0 * s.atan2(w) / s
    } else {
        2.0 / w * (1.0 - s * s / (3.0 * w * w))
    };
    v * scale
}

/// Paper A eq. (19): `e_or = −θ R_eeᵇ [W₃₂ W₁₃ W₂₁]ᵀ` with `R = (R_eeᵇ)ᵀ R_hᵇ`, in base axes.
/// It is "current minus desired": zero when the end-effector has the hand's orientation.
pub fn orientation_error(r_ee: &Matrix3<f64>, r_hand: &Matrix3<f64>) -> Vector3<f64> {
    let r = r_ee.transpose() * r_hand;
    -(r_ee * rotation_vector(&r))
}

/// Pose error `e = [p_ee − p_h; e_or]` of paper A §IV.
pub fn pose_error(
    p_ee: &Vector3<f64>,
    r_ee: &Matrix3<f64>,
    p_hand: &Vector3<f64>,
    r_hand: &Matrix3<f64>,
) -> Vector6 {
    let mut e = Vector6::zeros();
    e.fixed_rows_mut::<3>(0).copy_from(&(p_ee - p_hand));
    e.fixed_rows_mut::<3>(3)
        .copy_from(&orientation_error(r_ee, r_hand));
    e
}

/// Damped right pseudo-inverse product `J⁺ e = Jᵀ (J Jᵀ + λ² I)⁻¹ e` (eq. 20 with `λ = 0`
/// is the paper's `Jᵀ(JJᵀ)⁻¹`). `None` if `J Jᵀ + λ² I` has no Cholesky factor.
pub fn pinv_apply(jac: &Jacobian, e: &Vector6, damping: f64) -> Option<Joints> {
    let jjt = jac * jac.transpose() + SMatrix::<f64, 6, 6>::identity() * (damping * damping);
    let y = jjt.cholesky()?.solve(e);
    Some(jac.transpose() * y)
}

/// Paper A eq. (20), with the sign that reduces `e`: `q* = q − ν J(q)⁺ e`.
///
/// Eq. (20) is printed as `q + ν J⁺ e`, but `e` is "current minus desired" (position
/// `p_ee − p_h` and eq. 19), so `+` would move away from the hand (docs/paper-a.md).
/// The step `q* − q` is clamped to `max_step` per joint (rad).
pub fn joint_reference(
    q: &Joints,
    jac: &Jacobian,
    e: &Vector6,
    nu: f64,
    damping: f64,
    max_step: f64,
) -> Option<Joints> {
    let dq = pinv_apply(jac, e, damping)? * (-nu);
    Some(q + dq.map(|d| d.clamp(-max_step, max_step)))
}

/// The phase of the handover task (paper A §IV).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Phase {
    /// Track the operator's hand pose (eqs. 18–20).
    Reach,
    /// Hold still and close the gripper on the object.
    Grasp,
    /// Carry the object to `q_place`.
    Place,
    /// Hold still and open the gripper.
    Release,
}

/// A command for the gripper, emitted on the one step a phase starts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum GripperRequest {
    /// No new command this step.
    None,
    /// Grasp (Franka gripper `Grasp`): close to `width` (m) at `speed` (m/s) with `force` (N).
    Grasp {
        /// Expected object width, m.
        width: f64,
        /// Closing speed, m/s.
        speed: f64,
        /// Grasping force, N.
        force: f64,
        /// Accepted deviation of the final opening from `width`, each way, m (libfranka's
        /// `epsilon_inner` = `epsilon_outer`).
        epsilon: f64,
    },
    /// Open (Franka gripper `Move`) to `width` (m) at `speed` (m/s).
    Open {
        /// Opening width, m.
        width: f64,
        /// Opening speed, m/s.
        speed: f64,
    },
}

/// State of a gripper command as reported back by the bridge.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum GripperResult {
    /// Still executing (or not yet sent).
    Pending,
    /// Finished successfully (for a grasp: the object is held).
    Success,
    /// Finished unsuccessfully (for a grasp: nothing grasped).
    Failure,
}

/// The bridge's report on the most recent gripper command it received.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct GripperFeedback {
    /// Sequence number of the command this result belongs to (`HandoverOutput::gripper_seq`).
    pub seq: u32,
    /// Its state.
    pub result: GripperResult,
}

impl Default for GripperFeedback {
    fn default() -> Self {
        Self {
            seq: 0,
            result: GripperResult::Pending,
        }
    }
}

/// Parameters of the handover controller; defaults are paper A §VI where the paper gives one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HandoverParams {
    /// The DNN-AISM controller (eqs. 21–25).
    pub aism: AismParams,
    /// `ν` of eq. (20) (paper: 0.6).
    pub nu: f64,
    /// Damping `λ` of the pseudo-inverse in eq. (20), m or rad (paper: 0, i.e. `Jᵀ(JJᵀ)⁻¹`).
    pub pinv_damping: f64,
    /// Per-joint clamp of `q* − q` while reaching, rad.
    pub max_reference_step: f64,
    /// Hand position `p_h` in the base frame, m (paper: (0.47, 0.18, 0.47)).
    pub hand_position: [f64; 3],
    /// `R_calib` of eq. (18), row-major: the hand frame in the base frame at IMU calibration.
    pub r_calib: [[f64; 3]; 3],
    /// The frame that must reach the hand.
    pub ee_frame: Frame,
    /// Whether the nominal model includes the Franka Hand (as configured on the robot).
    pub with_hand: bool,
    /// Placement configuration `q_place`, rad.
    pub q_place: [f64; 7],
    /// Reach is done when `‖p_ee − p_h‖` is below this, m.
    pub position_tolerance: f64,
    /// ... and `‖e_or‖` below this, rad ...
    pub orientation_tolerance: f64,
    /// ... continuously for this long, s.
    pub reach_dwell: f64,
    /// Place is done when `‖q − q_place‖` is below this, rad ...
    pub joint_tolerance: f64,
    /// ... continuously for this long, s.
    pub place_dwell: f64,
    /// Grasp command.
    pub grasp_width: f64,
    /// Grasp closing speed, m/s.
    pub grasp_speed: f64,
    /// Grasp force, N.
    pub grasp_force: f64,
    /// A grasp holds if the final opening is within this of `grasp_width`, each way, m
    /// (libfranka's default 5 mm; objects of unknown width need a wide band).
    pub grasp_epsilon: f64,
    /// Opening width for release, m.
    pub open_width: f64,
    /// Opening speed, m/s.
    pub open_speed: f64,
    /// A gripper command without a result after this long counts as failed, s.
    pub gripper_timeout: f64,
    /// IMU samples older than this are ignored (the reference is held), s.
    pub imu_max_age: f64,
    /// Restart the integral sliding variable (`σ = 0`, new `t₀`) when the phase changes, so
    /// the jump of `q*` does not appear as a jump of `σ`.
    pub reset_sliding_on_phase_change: bool,
}

impl Default for HandoverParams {
    fn default() -> Self {
        Self {
            aism: AismParams::default(),
            nu: 0.6,
            pinv_damping: 0.01,
            max_reference_step: 0.3,
            hand_position: [0.47, 0.18, 0.47],
            // Hand frame = TCP pointing down, x forward (Rx(π)).
            r_calib: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
            ee_frame: Frame::Tcp,
            with_hand: true,
            q_place: [-0.9, 0.2, 0.0, -2.0, 0.0, 2.2, 0.785],
            position_tolerance: 0.01,
            orientation_tolerance: 0.05,
            reach_dwell: 0.5,
            joint_tolerance: 0.02,
            place_dwell: 0.5,
            grasp_width: 0.03,
            grasp_speed: 0.05,
            grasp_force: 20.0,
            grasp_epsilon: 0.005,
            open_width: 0.08,
            open_speed: 0.1,
            gripper_timeout: 5.0,
            imu_max_age: 0.05,
            reset_sliding_on_phase_change: true,
        }
    }
}

/// Measurements for one handover step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandoverInput {
    /// Time since the previous step, s.
    pub dt: f64,
    /// Joint positions, rad.
    pub q: Joints,
    /// Joint velocities, rad/s.
    pub dq: Joints,
    /// IMU Euler angles `(α, β, γ)` relative to the calibration frame, rad (eq. 18).
    pub imu_euler: Vector3<f64>,
    /// Age of the IMU sample, s. Non-finite, negative or above `imu_max_age` means invalid.
    pub imu_age: f64,
    /// Override of `p_h` for this step, m (`None`: the configured `hand_position`).
    pub hand_position: Option<Vector3<f64>>,
    /// The gripper's report on the last command.
    pub gripper: GripperFeedback,
}

/// Why the step produced zero torque.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error, Serialize, Deserialize)]
pub enum HandoverFault {
    /// `dt`, `q` or `q̇` is not finite (or `dt ≤ 0`).
    #[error("invalid input")]
    InvalidInput,
    /// The DNN-AISM step failed.
    #[error("controller: {0}")]
    Controller(AismError),
}

/// Internal signals of one step, for logging and plots (paper A Figs. 4–5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandoverDiagnostics {
    /// Phase after this step's transition.
    pub phase: Phase,
    /// Joint reference `q*` sent to DNN-AISM, rad.
    pub q_ref: Joints,
    /// Pose error `e = [p_ee − p_h; e_or]` (m, rad).
    pub pose_error: Vector6,
    /// `‖p_ee − p_h‖`, m.
    pub position_error_norm: f64,
    /// `‖e_or‖`, rad.
    pub orientation_error_norm: f64,
    /// `‖q − q*‖`, rad.
    pub joint_error_norm: f64,
    /// Whether this step's IMU sample was used.
    pub imu_valid: bool,
    /// Integral sliding variable `σ`.
    pub sigma: Joints,
    /// `‖σ‖`.
    pub sigma_norm: f64,
    /// Discontinuous gain `ρ̂`, N·m.
    pub rho_hat: f64,
    /// Transient variable `ẑ`.
    pub z_hat: Joints,
    /// `‖vec(V̂ⱼ)‖`, `j = 0, 1, 2`.
    pub weight_norms: [f64; 3],
    /// Network output `Φ̂`, N·m.
    pub phi_hat: Joints,
    /// Nominal torque `τ₀`, N·m.
    pub tau_nominal: Joints,
    /// Discontinuous torque `τ_r`, N·m.
    pub tau_robust: Joints,
}

/// Result of one handover step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandoverOutput {
    /// Joint torques for FCI torque control, N·m, **without** gravity (the robot adds `g(q)`).
    pub tau: Joints,
    /// A new gripper command, on the step it is issued.
    pub gripper: GripperRequest,
    /// Sequence number of the most recent gripper command (0: none yet).
    pub gripper_seq: u32,
    /// Set when `tau` is zero because the step could not be computed.
    pub fault: Option<HandoverFault>,
    /// Internal signals.
    pub diagnostics: HandoverDiagnostics,
}

/// The handover task controller: state machine plus DNN-AISM.
#[derive(Debug, Clone)]
pub struct HandoverController {
    params: HandoverParams,
    panda: Panda,
    aism: Aism,
    r_calib: Matrix3<f64>,
    q_place: Joints,
    phase: Phase,
    /// Time the current phase's completion condition has held, or time spent waiting on the
    /// gripper, s.
    timer: f64,
    /// Reference held while grasping or releasing, or while the IMU is stale.
    q_hold: Option<Joints>,
    /// Last valid hand orientation `R_hᵇ`.
    r_hand: Option<Matrix3<f64>>,
    gripper_seq: u32,
}

impl HandoverController {
    /// A controller in the `Reach` phase; `R_calib` is re-orthonormalised.
    pub fn new(params: HandoverParams) -> Self {
        let rc = params.r_calib;
        let m = Matrix3::new(
            rc[0][0], rc[0][1], rc[0][2], rc[1][0], rc[1][1], rc[1][2], rc[2][0], rc[2][1],
            rc[2][2],
        );
        let r_calib = UnitQuaternion::from_matrix(&m)
            .to_rotation_matrix()
            .into_inner();
        Self {
            panda: Panda::new(params.with_hand),
            aism: Aism::new(params.aism.clone()),
            r_calib,
            q_place: Joints::from(params.q_place),
            phase: Phase::Reach,
            timer: 0.0,
            q_hold: None,
            r_hand: None,
            gripper_seq: 0,
            params,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &HandoverParams {
        &self.params
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The DNN-AISM controller inside.
    pub fn aism(&self) -> &Aism {
        &self.aism
    }

    /// The nominal robot model used by the controller.
    pub fn model(&self) -> &Panda {
        &self.panda
    }

    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.timer = 0.0;
        if self.params.reset_sliding_on_phase_change {
            self.aism.reset_sliding();
        }
    }

    fn issue(&mut self, request: GripperRequest) -> GripperRequest {
        self.gripper_seq = self.gripper_seq.wrapping_add(1);
        request
    }

    /// One control step, see the module documentation.
    pub fn step(&mut self, input: &HandoverInput) -> HandoverOutput {
        let p = &self.params;
        let valid = input.dt.is_finite()
            && input.dt > 0.0
            && input.q.iter().all(|v| v.is_finite())
            && input.dq.iter().all(|v| v.is_finite());
        let (pose, jac) = if valid {
            self.panda.pose_and_jacobian(&input.q, p.ee_frame)
        } else {
            (Default::default(), Jacobian::zeros())
        };
        let p_ee = pose.translation.vector;
        let r_ee = pose.rotation.to_rotation_matrix().into_inner();

        // Eq. (18) with a fresh IMU sample.
        let imu_valid = input.imu_age.is_finite()
            && input.imu_age >= 0.0
            && input.imu_age <= p.imu_max_age
            && input.imu_euler.iter().all(|v| v.is_finite());
        if imu_valid {
            self.r_hand = Some(hand_rotation(&self.r_calib, &input.imu_euler));
        }
        let p_hand = match input.hand_position {
            Some(ph) if ph.iter().all(|v| v.is_finite()) => ph,
            _ => Vector3::from(p.hand_position),
        };
        // Eq. (19); before the first IMU sample the orientation error is zero.
        let r_hand = self.r_hand.unwrap_or(r_ee);
        let e = pose_error(&p_ee, &r_ee, &p_hand, &r_hand);
        let pos_err = e.fixed_rows::<3>(0).norm();
        let or_err = e.fixed_rows::<3>(3).norm();
        if !valid {
            let q_ref = self.q_hold.unwrap_or(Joints::zeros());
            return self.output_fault(HandoverFault::InvalidInput, e, q_ref, imu_valid);
        }
        let q_hold = *self.q_hold.get_or_insert(input.q);

        // Phase transitions (at most one per step).
        let dt = input.dt;
        let mut request = GripperRequest::None;
        let gripper_done =
            input.gripper.seq == self.gripper_seq && input.gripper.result != GripperResult::Pending;
        match self.phase {
            Phase::Reach => {
                let at_hand = imu_valid
                    && pos_err <= p.position_tolerance
                    && or_err <= p.orientation_tolerance;
                self.timer = if at_hand { self.timer + dt } else { 0.0 };
                if self.timer >= p.reach_dwell {
                    let req = GripperRequest::Grasp {
                        width: p.grasp_width,
                        speed: p.grasp_speed,
                        force: p.grasp_force,
                        epsilon: p.grasp_epsilon,
                    };
                    self.enter(Phase::Grasp);
                    request = self.issue(req);
                }
            }
            Phase::Grasp => {
                self.timer += dt;
                let success = gripper_done && input.gripper.result == GripperResult::Success;
                let failed = (gripper_done && !success) || self.timer >= p.gripper_timeout;
                if success {
                    self.enter(Phase::Place);
                } else if failed {
                    let req = GripperRequest::Open {
                        width: p.open_width,
                        speed: p.open_speed,
                    };
                    self.enter(Phase::Release);
                    request = self.issue(req);
                }
            }
            Phase::Place => {
                let at_place = (input.q - self.q_place).norm() <= p.joint_tolerance;
                self.timer = if at_place { self.timer + dt } else { 0.0 };
                if self.timer >= p.place_dwell {
                    let req = GripperRequest::Open {
                        width: p.open_width,
                        speed: p.open_speed,
                    };
                    self.enter(Phase::Release);
                    self.q_hold = Some(self.q_place);
                    request = self.issue(req);
                }
            }
            Phase::Release => {
                self.timer += dt;
                if gripper_done || self.timer >= self.params.gripper_timeout {
                    self.enter(Phase::Reach);
                }
            }
        }

        // The phase's reference.
        let p = &self.params;
        let q_ref = match self.phase {
            Phase::Reach => {
                let fresh = if imu_valid && self.r_hand.is_some() {
                    joint_reference(
                        &input.q,
                        &jac,
                        &e,
                        p.nu,
                        p.pinv_damping,
                        p.max_reference_step,
                    )
                } else {
                    None
                };
                let q_ref = fresh.unwrap_or(q_hold);
                self.q_hold = Some(q_ref);
                q_ref
            }
            Phase::Place => self.q_place,
            // The hold as of this step: entering Release holds q_place from its first cycle.
            Phase::Grasp | Phase::Release => self.q_hold.unwrap_or(q_hold),
        };

        let mass = self.panda.mass_matrix(&input.q);
        let aism_in = AismInput {
            dt,
            q: input.q,
            dq: input.dq,
            q_ref,
            dq_ref: Joints::zeros(),
            ddq_ref: Joints::zeros(),
            mass,
        };
        match self.aism.step(&aism_in) {
            Ok(out) => HandoverOutput {
                tau: out.tau,
                gripper: request,
                gripper_seq: self.gripper_seq,
                fault: None,
                diagnostics: HandoverDiagnostics {
                    phase: self.phase,
                    q_ref,
                    pose_error: e,
                    position_error_norm: pos_err,
                    orientation_error_norm: or_err,
                    joint_error_norm: (input.q - q_ref).norm(),
                    imu_valid,
                    sigma: out.sigma,
                    sigma_norm: out.sigma_norm,
                    rho_hat: out.rho_hat,
                    z_hat: out.z_hat,
                    weight_norms: out.weight_norms,
                    phi_hat: out.phi_hat,
                    tau_nominal: out.tau_nominal,
                    tau_robust: out.tau_robust,
                },
            },
            Err(err) => {
                let mut out =
                    self.output_fault(HandoverFault::Controller(err), e, q_ref, imu_valid);
                out.gripper = request;
                out
            }
        }
    }

    fn output_fault(
        &self,
        fault: HandoverFault,
        e: Vector6,
        q_ref: Joints,
        imu_valid: bool,
    ) -> HandoverOutput {
        HandoverOutput {
            tau: Joints::zeros(),
            gripper: GripperRequest::None,
            gripper_seq: self.gripper_seq,
            fault: Some(fault),
            diagnostics: HandoverDiagnostics {
                phase: self.phase,
                q_ref,
                pose_error: e,
                position_error_norm: e.fixed_rows::<3>(0).norm(),
                orientation_error_norm: e.fixed_rows::<3>(3).norm(),
                joint_error_norm: 0.0,
                imu_valid,
                sigma: Joints::zeros(),
                sigma_norm: 0.0,
                rho_hat: self.aism.rho_hat(),
                z_hat: *self.aism.z_hat(),
                weight_norms: self.aism.dnn().weight_norms(),
                phi_hat: Joints::zeros(),
                tau_nominal: Joints::zeros(),
                tau_robust: Joints::zeros(),
            },
        }
    }
}
