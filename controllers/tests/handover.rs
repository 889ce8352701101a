//! Paper A §IV: eqs. (18)–(20) and the reach → grasp → place → release state machine, per
//! equation and in closed loop with a simulated Panda, gripper and IMU.

#[path = "handover_sim/mod.rs"]
mod sim;

use controllers::handover::{
    GripperFeedback, GripperRequest, GripperResult, HandoverController, HandoverInput,
    HandoverOutput, HandoverParams, Phase, hand_rotation, joint_reference, orientation_error,
    pinv_apply, pose_error, rotation_vector,
};
use controllers::model::Joints;
use controllers::model::panda::{Frame, Panda};
use nalgebra::{DMatrix, Matrix3, Rotation3, Unit, Vector3};
use sim::{Q_READY, SimPanda};
use std::f64::consts::PI;

fn rot(axis: Vector3<f64>, angle: f64) -> Matrix3<f64> {
    Rotation3::from_axis_angle(&Unit::new_normalize(axis), angle).into_inner()
}

// ---------------------------------------------------------------- eq. (18)

#[test]
fn eq18_composes_calibration_then_z_y_x() {
    let r_calib = rot(Vector3::new(1.0, 0.0, 0.0), PI);
    let (a, b, g): (f64, f64, f64) = (0.2, -0.4, 0.7);
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, a.cos(), -a.sin(), 0.0, a.sin(), a.cos());
    let ry = Matrix3::new(b.cos(), 0.0, b.sin(), 0.0, 1.0, 0.0, -b.sin(), 0.0, b.cos());
    let rz = Matrix3::new(g.cos(), -g.sin(), 0.0, g.sin(), g.cos(), 0.0, 0.0, 0.0, 1.0);
    let expected = r_calib * rz * ry * rx;
    let got = hand_rotation(&r_calib, &Vector3::new(a, b, g));
    assert!((got - expected).amax() < 1e-15);
    // Zero angles give R_calib; a pure yaw rotates about the calibration frame's z.
    assert!((hand_rotation(&r_calib, &Vector3::zeros()) - r_calib).amax() < 1e-15);
    let yaw = hand_rotation(&r_calib, &Vector3::new(0.0, 0.0, 0.5));
    assert!((yaw - r_calib * rot(Vector3::z(), 0.5)).amax() < 1e-15);
    // Order matters: not R_x R_y R_z.
    assert!((got - r_calib * rx * ry * rz).amax() > 1e-3);
}

// ---------------------------------------------------------------- eq. (19)

/// Eq. (19) exactly as printed (valid only for 0 < θ < π).
fn eq19_literal(r_ee: &Matrix3<f64>, r_h: &Matrix3<f64>) -> Vector3<f64> {
    let r = r_ee.transpose() * r_h;
    let theta = ((r.trace() - 1.0) / 2.0).acos();
    let w = (r - r.transpose()) / (2.0 * theta.sin());
    -theta * r_ee * Vector3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)])
}

#[test]
fn eq19_matches_the_printed_formula_for_moderate_angles() {
    let r_ee = rot(Vector3::new(0.3, -1.0, 0.5), 1.1);
    for (axis, angle) in [
        (Vector3::new(1.0, 2.0, 3.0), 0.4),
        (Vector3::new(-1.0, 0.0, 1.0), 2.0),
        (Vector3::new(0.0, 1.0, 0.0), 3.0),
    ] {
        let r_h = r_ee * rot(axis, angle);
        let e = orientation_error(&r_ee, &r_h);
        assert!((e - eq19_literal(&r_ee, &r_h)).amax() < 1e-12);
        assert!((e.norm() - angle).abs() < 1e-12);
        // e_or = −(rotation from ee to hand, in base axes).
        let expected = -(r_ee * Unit::new_normalize(axis).into_inner() * angle);
        assert!((e - expected).amax() < 1e-12);
    }
}

#[test]
fn eq19_is_accurate_as_theta_goes_to_zero() {
    let r_ee = rot(Vector3::new(0.0, 0.0, 1.0), 0.7);
    assert_eq!(orientation_error(&r_ee, &r_ee), Vector3::zeros());
    let axis = Vector3::new(0.2, -0.5, 1.0).normalize();
    for theta in [1e-12, 1e-9, 1e-7, 1e-5, 1e-3] {
        let r_h = r_ee * rot(axis, theta);
        let e = orientation_error(&r_ee, &r_h);
        let expected = -(r_ee * axis * theta);
        assert!(e.iter().all(|v| v.is_finite()));
        assert!(
            (e - expected).norm() <= 1e-9 * theta + 1e-15,
            "θ = {theta}: {e:?} vs {expected:?}"
        );
    }
}

#[test]
fn eq19_is_accurate_as_theta_goes_to_pi() {
    let r_ee = rot(Vector3::new(1.0, 1.0, 0.0), -0.4);
    let axis = Vector3::new(0.6, -0.3, 0.74).normalize();
    for gap in [0.0, 1e-12, 1e-9, 1e-6, 1e-3] {
        let theta = PI - gap;
        let r_h = r_ee * rot(axis, theta);
        let e = orientation_error(&r_ee, &r_h);
        assert!(e.iter().all(|v| v.is_finite()));
        assert!(
            (e.norm() - theta).abs() < 1e-7,
            "θ = π − {gap}: ‖e‖ = {}",
            e.norm()
        );
        // Direction ±axis (at exactly π both are the same rotation).
        let dir = r_ee.transpose() * (-e / e.norm());
        let err = if gap == 0.0 {
            (dir - axis).norm().min((dir + axis).norm())
        } else {
            (dir - axis).norm()
        };
        assert!(err < 1e-6, "θ = π − {gap}: axis error {err}");
    }
}

#[test]
fn rotation_vector_round_trips() {
    for (axis, angle) in [
        (Vector3::new(1.0, 0.0, 0.0), 0.1),
        (Vector3::new(1.0, -2.0, 0.5), 1.9),
        (Vector3::new(0.0, 0.3, -1.0), 3.1),
    ] {
        let v = rotation_vector(&rot(axis, angle));
        let back = Rotation3::new(v).into_inner();
        assert!((back - rot(axis, angle)).amax() < 1e-12);
    }
}

// ---------------------------------------------------------------- eq. (20)

#[test]
fn eq20_pseudo_inverse_matches_svd_and_the_step_reduces_the_error() {
    let panda = Panda::new(true);
    let q = Joints::from(Q_READY);
    let (pose, jac) = panda.pose_and_jacobian(&q, Frame::Tcp);
    let e = nalgebra::SVector::<f64, 6>::from_column_slice(&[0.02, -0.01, 0.03, 0.05, -0.02, 0.01]);
    // Undamped: Jᵀ(JJᵀ)⁻¹ e equals the SVD pseudo-inverse.
    let jd = DMatrix::from_column_slice(6, 7, jac.as_slice());
    let pinv = jd.pseudo_inverse(1e-12).unwrap();
    let ed = nalgebra::DVector::from_column_slice(e.as_slice());
    let expected = pinv * ed;
    let got = pinv_apply(&jac, &e, 0.0).unwrap();
    for i in 0..7 {
        assert!((got[i] - expected[i]).abs() < 1e-10);
    }
    // q* = q − νJ⁺e: moving a little towards q* reduces the pose error to the target.
    let target_p = pose.translation.vector + Vector3::new(-0.05, 0.04, -0.03);
    let target_r = pose.rotation.to_rotation_matrix().into_inner() * rot(Vector3::x(), 0.1);
    let r_ee = pose.rotation.to_rotation_matrix().into_inner();
    let e0 = pose_error(&pose.translation.vector, &r_ee, &target_p, &target_r);
    let q_star = joint_reference(&q, &jac, &e0, 0.6, 0.0, 1.0).unwrap();
    let q1 = q + (q_star - q) * 0.1;
    let p1 = panda.pose(&q1, Frame::Tcp);
    let e1 = pose_error(
        &p1.translation.vector,
        &p1.rotation.to_rotation_matrix().into_inner(),
        &target_p,
        &target_r,
    );
    assert!(
        e1.norm() < 0.95 * e0.norm(),
        "{} vs {}",
        e1.norm(),
        e0.norm()
    );
    // The printed sign (q + νJ⁺e) increases it.
    let q_bad = q - (q_star - q) * 0.1;
    let pb = panda.pose(&q_bad, Frame::Tcp);
    let eb = pose_error(
        &pb.translation.vector,
        &pb.rotation.to_rotation_matrix().into_inner(),
        &target_p,
        &target_r,
    );
    assert!(eb.norm() > e0.norm());
    // The per-joint step clamp.
    let clamped = joint_reference(&q, &jac, &(e0 * 100.0), 0.6, 0.0, 0.05).unwrap();
    assert!((clamped - q).amax() <= 0.05 + 1e-15);
}

// ---------------------------------------------------------------- state machine and closed loop

/// IMU angles of the scripted operator's hand, relative to the calibration frame.
const HAND_EULER: [f64; 3] = [0.15, -0.1, 0.25];

/// A scripted world: robot, operator (fixed hand pose), gripper with a latency, payload attached
/// on a successful grasp and removed on opening.
struct World {
    robot: SimPanda,
    payload: f64,
    grasp_succeeds: bool,
    gripper_latency: f64,
    /// (seq, time left, is_grasp) of the command in progress.
    pending: Option<(u32, f64, bool)>,
    feedback: GripperFeedback,
    imu_age: f64,
}

impl World {
    fn new(payload: f64) -> Self {
        Self {
            robot: SimPanda::new(Joints::from(Q_READY)),
            payload,
            grasp_succeeds: true,
            gripper_latency: 0.3,
            pending: None,
            feedback: GripperFeedback::default(),
            imu_age: 0.004,
        }
    }

    fn input(&self, dt: f64) -> HandoverInput {
        HandoverInput {
            dt,
            q: self.robot.q,
            dq: self.robot.dq,
            imu_euler: Vector3::from(HAND_EULER),
            imu_age: self.imu_age,
            hand_position: None,
            gripper: self.feedback,
        }
    }

    fn apply(&mut self, out: &HandoverOutput, dt: f64) {
        match out.gripper {
            GripperRequest::Grasp { .. } => {
                self.pending = Some((out.gripper_seq, self.gripper_latency, true));
                self.feedback = GripperFeedback {
                    seq: out.gripper_seq,
                    result: GripperResult::Pending,
                };
            }
            GripperRequest::Open { .. } => {
                self.pending = Some((out.gripper_seq, self.gripper_latency, false));
                self.feedback = GripperFeedback {
                    seq: out.gripper_seq,
                    result: GripperResult::Pending,
                };
            }
            GripperRequest::None => {}
        }
        if let Some((seq, left, is_grasp)) = self.pending {
            let left = left - dt;
            if left <= 0.0 {
                let ok = !is_grasp || self.grasp_succeeds;
                if is_grasp && ok {
                    self.robot.set_payload(Some(self.payload));
                }
                if !is_grasp {
                    self.robot.set_payload(None);
                }
                self.feedback = GripperFeedback {
                    seq,
                    result: if ok {
                        GripperResult::Success
                    } else {
                        GripperResult::Failure
                    },
                };
                self.pending = None;
            } else {
                self.pending = Some((seq, left, is_grasp));
            }
        }
        self.robot.step(&out.tau, dt);
    }
}

/// Paper A §VI parameters.
fn tuned_params() -> HandoverParams {
    HandoverParams::default()
}

#[derive(Debug, Default)]
struct PhaseLog {
    /// (phase, time entered)
    transitions: Vec<(Phase, f64)>,
    /// (‖p_ee − p_h‖, ‖e_or‖, ‖q − q_place‖) at each transition.
    errors_at_transition: Vec<(f64, f64, f64)>,
    requests: Vec<GripperRequest>,
    /// max ‖σ‖ in the last second before each transition.
    max_sigma_before: Vec<f64>,
    max_rho: f64,
    max_weight_norm: f64,
    /// max over time and joints of |τⱼ| / τ_max,ⱼ (Panda limits).
    max_torque_ratio: f64,
    final_out: Option<HandoverOutput>,
}

fn run(world: &mut World, ctrl: &mut HandoverController, seconds: f64) -> PhaseLog {
    let dt = 1e-3;
    let mut log = PhaseLog::default();
    let mut phase = ctrl.phase();
    let mut window: Vec<f64> = Vec::new();
    for k in 0..(seconds / dt) as usize {
        let out = ctrl.step(&world.input(dt));
        assert_eq!(out.fault, None);
        let d = &out.diagnostics;
        if d.phase != phase {
            log.transitions.push((d.phase, k as f64 * dt));
            let q_place = Joints::from(ctrl.params().q_place);
            log.errors_at_transition.push((
                d.position_error_norm,
                d.orientation_error_norm,
                (world.robot.q - q_place).norm(),
            ));
            log.max_sigma_before
                .push(window.iter().copied().fold(0.0, f64::max));
            window.clear();
            phase = d.phase;
        }
        window.push(d.sigma_norm);
        if window.len() > 1000 {
            window.remove(0);
        }
        if out.gripper != GripperRequest::None {
            log.requests.push(out.gripper);
        }
        log.max_rho = log.max_rho.max(d.rho_hat);
        let limits = Panda::limits();
        for j in 0..7 {
            log.max_torque_ratio = log
                .max_torque_ratio
                .max(out.tau[j].abs() / limits.tau_max[j]);
        }
        for n in d.weight_norms {
            log.max_weight_norm = log.max_weight_norm.max(n);
        }
        world.apply(&out, dt);
        log.final_out = Some(out);
    }
    log
}

#[test]
fn closed_loop_handover_cycle_with_unknown_payloads() {
    for payload in [0.3, 1.5] {
        let params = tuned_params();
        let mut ctrl = HandoverController::new(params.clone());
        let mut world = World::new(payload);
        let log = run(&mut world, &mut ctrl, 22.0);
        let phases: Vec<Phase> = log.transitions.iter().map(|t| t.0).collect();
        println!(
            "payload {payload} kg: transitions {:?}, max ‖σ‖ in the 1 s before each {:?}, max ρ̂ {:.3}, max ‖V̂‖ {:.3}, max |τ|/τ_max {:.3}",
            log.transitions,
            log.max_sigma_before,
            log.max_rho,
            log.max_weight_norm,
            log.max_torque_ratio
        );
        println!(
            "payload {payload} kg: errors at each transition {:.4?}",
            log.errors_at_transition
        );
        assert!(phases.len() >= 5, "payload {payload}: {phases:?}");
        assert_eq!(
            &phases[..5],
            &[
                Phase::Grasp,
                Phase::Place,
                Phase::Release,
                Phase::Reach,
                Phase::Grasp
            ],
            "payload {payload}: reach, grasp, place, release and reach again"
        );
        assert!(matches!(log.requests[0], GripperRequest::Grasp { .. }));
        assert!(matches!(log.requests[1], GripperRequest::Open { .. }));
        assert!(matches!(log.requests[2], GripperRequest::Grasp { .. }));
        // At each grasp the hand pose was reached within tolerance (dwell condition) ...
        for i in [0, 4] {
            let (pos, or, _) = log.errors_at_transition[i];
            assert!(pos <= params.position_tolerance && or <= params.orientation_tolerance);
        }
        // ... and q_place at the release.
        assert!(log.errors_at_transition[2].2 <= params.joint_tolerance);
        // Before the first grasp the arm was in the practical sliding layer.
        let sigma_bound = 1.1 * params.aism.eps_sigma;
        assert!(
            log.max_sigma_before[0] <= sigma_bound,
            "{:?}",
            log.max_sigma_before
        );
        assert!(
            log.max_sigma_before[4] <= sigma_bound,
            "{:?}",
            log.max_sigma_before
        );
        assert!(log.max_rho <= params.aism.rho_max);
        assert!(log.max_torque_ratio < 1.0, "within the Panda torque limits");
        assert!(log.max_weight_norm <= params.aism.dnn.weight_bound + 1e-12);
        let d = log.final_out.unwrap().diagnostics;
        println!(
            "payload {payload} kg: at the end phase {:?}, ‖σ‖ {:.3}, ρ̂ {:.3}",
            d.phase, d.sigma_norm, d.rho_hat
        );
    }
}

#[test]
fn failed_grasp_opens_and_reaches_again() {
    let mut ctrl = HandoverController::new(tuned_params());
    let mut world = World::new(0.3);
    world.grasp_succeeds = false;
    let log = run(&mut world, &mut ctrl, 7.0);
    let phases: Vec<Phase> = log.transitions.iter().map(|t| t.0).collect();
    assert_eq!(&phases[..3], &[Phase::Grasp, Phase::Release, Phase::Reach]);
    assert!(matches!(log.requests[1], GripperRequest::Open { .. }));
}

#[test]
fn gripper_timeout_counts_as_failure() {
    let mut params = tuned_params();
    params.gripper_timeout = 0.5;
    let mut ctrl = HandoverController::new(params);
    let mut world = World::new(0.3);
    world.gripper_latency = 100.0; // never answers
    let log = run(&mut world, &mut ctrl, 7.0);
    let (grasp_t, release_t) = (log.transitions[0].1, log.transitions[1].1);
    assert_eq!(log.transitions[0].0, Phase::Grasp);
    assert_eq!(log.transitions[1].0, Phase::Release);
    assert!((release_t - grasp_t - 0.5).abs() < 2e-3);
}

#[test]
fn stale_imu_holds_the_reference_and_blocks_the_grasp() {
    let mut ctrl = HandoverController::new(tuned_params());
    let mut world = World::new(0.3);
    // A few fresh samples, then the IMU goes stale.
    run(&mut world, &mut ctrl, 0.05);
    world.imu_age = 1.0;
    let held = ctrl.step(&world.input(1e-3));
    assert!(!held.diagnostics.imu_valid);
    let log = run(&mut world, &mut ctrl, 6.0);
    assert!(log.transitions.is_empty(), "no grasp without a valid IMU");
    let d = log.final_out.unwrap().diagnostics;
    assert_eq!(d.q_ref, held.diagnostics.q_ref, "reference held");
    assert!(
        d.joint_error_norm < 0.05,
        "and reached: {}",
        d.joint_error_norm
    );
}

#[test]
fn invalid_input_gives_zero_torque_and_a_fault() {
    let mut ctrl = HandoverController::new(HandoverParams::default());
    let world = World::new(0.3);
    let mut inp = world.input(1e-3);
    inp.q[2] = f64::NAN;
    let out = ctrl.step(&inp);
    assert_eq!(out.tau, Joints::zeros());
    assert!(out.fault.is_some());
    let mut inp = world.input(0.0);
    inp.dt = -1.0;
    assert!(ctrl.step(&inp).fault.is_some());
    // Valid steps afterwards work, also while the reference is held (stale IMU): the faulty
    // first input must not have become the held reference.
    let mut inp = world.input(1e-3);
    inp.imu_age = f64::INFINITY;
    for _ in 0..10 {
        let out = ctrl.step(&inp);
        assert_eq!(out.fault, None);
        assert_eq!(out.diagnostics.q_ref, world.robot.q);
    }
}

#[test]
fn runs_are_bit_for_bit_deterministic() {
    let trace = || {
        let mut ctrl = HandoverController::new(tuned_params());
        let mut world = World::new(1.5);
        let mut bits = Vec::new();
        for _ in 0..3000 {
            let out = ctrl.step(&world.input(1e-3));
            bits.extend(out.tau.iter().map(|v| v.to_bits()));
            bits.push(out.diagnostics.sigma_norm.to_bits());
            bits.push(out.diagnostics.rho_hat.to_bits());
            world.apply(&out, 1e-3);
        }
        bits
    };
    let a = trace();
    let b = trace();
    assert_eq!(a.len(), 3000 * 9);
    assert!(a == b, "two identical runs differ");
}

#[test]
fn params_and_messages_serialize() {
    let params = HandoverParams::default();
    let json = serde_json::to_string(&params).unwrap();
    let back: HandoverParams = serde_json::from_str(&json).unwrap();
    assert_eq!(back, params);
    // Defaults are paper A §VI.
    assert_eq!(params.aism.kp, [5.0; 7]);
    assert_eq!(params.aism.kd, [5.0; 7]);
    assert_eq!(params.aism.c1, [1.0; 7]);
    assert_eq!(params.aism.c2, [1.0; 7]);
    assert_eq!(params.aism.mu, 0.85);
    assert_eq!(params.aism.eps_sigma, 0.3);
    assert_eq!(params.aism.dnn.learning_rates, [1.0; 3]);
    assert_eq!(params.nu, 0.6);
    assert_eq!(params.hand_position, [0.47, 0.18, 0.47]);
    // A partial config takes the defaults for the rest.
    let partial: HandoverParams = serde_json::from_str(r#"{"nu": 0.3}"#).unwrap();
    assert_eq!(partial.nu, 0.3);
    assert_eq!(partial.aism, params.aism);
    let mut ctrl = HandoverController::new(params);
    let world = World::new(0.3);
    let inp = world.input(1e-3);
    let out = ctrl.step(&inp);
    let v: serde_json::Value = serde_json::to_value(&out).unwrap();
    assert_eq!(v["diagnostics"]["phase"], "Reach");
    assert!(v["diagnostics"]["sigma_norm"].is_number());
    let inp_json = serde_json::to_string(&inp).unwrap();
    let inp_back: HandoverInput = serde_json::from_str(&inp_json).unwrap();
    assert_eq!(inp_back, inp);
}
