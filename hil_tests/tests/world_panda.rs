//! The simulated Panda: energy conservation, golden M and g, free fall against the model's
//! forward dynamics, gravity compensation, payload attach/release through the gripper, limits.

use controllers::model::Joints;
use controllers::model::panda::{Frame, Panda};
use hil_tests::world::panda::{
    GraspCommand, GraspObject, LimitKind, PandaWorld, PandaWorldConfig, PandaWorldError, Q_READY,
    payload_gravity_torque,
};

fn q_ready() -> Joints {
    Joints::from_column_slice(&Q_READY)
}

fn passive() -> PandaWorldConfig {
    PandaWorldConfig {
        friction: false,
        gravity_compensation: false,
        ..PandaWorldConfig::default()
    }
}

fn grasp(width: f64) -> GraspCommand {
    GraspCommand {
        width,
        speed: 0.1,
        force: 20.0,
        epsilon_inner: 0.005,
        epsilon_outer: 0.005,
    }
}

/// Run the gripper until its command finishes (robot held still by the compensation).
fn run_gripper(w: &mut PandaWorld) -> bool {
    for _ in 0..2000 {
        w.step(&Joints::zeros(), 0.001).unwrap();
        if let Some(r) = w.gripper().last_result {
            return r;
        }
    }
    panic!("gripper command did not finish");
}

#[test]
fn energy_is_conserved_without_friction_and_torque() {
    let mut w = PandaWorld::new(passive());
    let (k0, v0) = w.energy();
    let e0 = k0 + v0;
    let mut max_drift: f64 = 0.0;
    let mut max_kinetic: f64 = 0.0;
    for _ in 0..2000 {
        w.step(&Joints::zeros(), 0.001).unwrap();
        let (k, v) = w.energy();
        max_drift = max_drift.max((k + v - e0).abs());
        max_kinetic = max_kinetic.max(k);
    }
    println!(
        "energy drift over 2 s free swing: max |ΔE| = {max_drift:.3e} J, peak kinetic {max_kinetic:.3} J"
    );
    // The arm really falls: several joules change hands between potential and kinetic energy.
    assert!(max_kinetic > 1.0, "peak kinetic energy {max_kinetic}");
    assert!(max_drift < 1e-5, "energy drift {max_drift} J");
}

#[test]
fn mass_matrix_and_gravity_match_golden_values_at_q_ready() {
    // shared/golden/panda.json, configs.q_ready, M_arm_hand and g_arm_hand (Pinocchio on the
    // franka_ros URDF with the Franka Hand and fingers locked closed).
    let g_golden = [
        0.0,
        -3.9878158574251565,
        -0.6440003196651104,
        22.021020590949522,
        0.633846185489833,
        2.278164530104095,
        0.0,
    ];
    let m_row0 = [
        0.5300504025633059,
        -0.022557068117886034,
        0.48385189657227823,
        0.0015738526061841018,
        0.053980237949709506,
        0.0016639413715455313,
        -0.006801153234627769,
    ];
    let m_diag = [
        0.5300504025633059,
        1.553530551123342,
        0.9844017336844305,
        0.9561124200124647,
        0.04338145114100408,
        0.05425724474504147,
        0.006684151967360946,
    ];
    let w = PandaWorld::new(PandaWorldConfig::default());
    let m = w.mass_matrix();
    let g = w.gravity_true();
    for i in 0..7 {
        assert!((g[i] - g_golden[i]).abs() < 1e-9, "g[{i}] = {}", g[i]);
        assert!(
            (m[(0, i)] - m_row0[i]).abs() < 1e-9,
            "M[0,{i}] = {}",
            m[(0, i)]
        );
        assert!(
            (m[(i, i)] - m_diag[i]).abs() < 1e-9,
            "M[{i},{i}] = {}",
            m[(i, i)]
        );
    }
    assert!((m[(1, 3)] - -0.6964003031912334).abs() < 1e-9);
    // Without a payload the robot's nominal gravity is the true one.
    assert_eq!(w.gravity_nominal(), g);
    // The state reports the TCP pose (golden T_panda_hand_tcp translation at q_ready).
    let s = w.state();
    assert!((s.o_t_ee[12] - 0.30689056659294117).abs() < 1e-9);
    assert!(s.o_t_ee[13].abs() < 1e-9);
    assert!((s.o_t_ee[14] - 0.4868820523028392).abs() < 1e-9);
    assert!((s.o_t_ee[10] - -1.0).abs() < 1e-9);
}

#[test]
fn free_fall_follows_the_model_forward_dynamics() {
    let model = Panda::new(true);
    let q0 = q_ready();
    let mut w = PandaWorld::new(passive());
    w.step(&Joints::zeros(), 0.001).unwrap();
    // After 1 ms from rest: q ≈ q0 + ½·ddq0·t², and the reported ddq is the model's at the
    // new state.
    let a0 = model
        .forward_dynamics(&q0, &Joints::zeros(), &Joints::zeros())
        .unwrap();
    let predicted = q0 + a0 * (0.5 * 1e-6);
    assert!(
        (w.q() - predicted).amax() < 1e-8,
        "q after 1 ms: {}",
        w.q() - predicted
    );
    let a_now = model
        .forward_dynamics(w.q(), w.dq(), &Joints::zeros())
        .unwrap();
    assert!((w.ddq() - a_now).amax() < 1e-12);
    assert!(a0.norm() > 1.0, "the unsupported arm accelerates: {a0}");

    // Over 0.3 s against an independent fine integration (semi-implicit Euler, 20 µs).
    for _ in 1..300 {
        w.step(&Joints::zeros(), 0.001).unwrap();
    }
    let (mut q, mut dq) = (q0, Joints::zeros());
    let h = 2e-5;
    for _ in 0..15000 {
        let a = model.forward_dynamics(&q, &dq, &Joints::zeros()).unwrap();
        dq += a * h;
        q += dq * h;
    }
    let err = (w.q() - q).amax();
    assert!(err < 2e-4, "world vs reference after 0.3 s: {err}");
    assert!((w.q() - q0).amax() > 0.05, "the arm moved");
}

#[test]
fn gravity_compensation_and_friction_hold_the_arm_still() {
    let mut w = PandaWorld::new(PandaWorldConfig::default());
    for _ in 0..1000 {
        w.step(&Joints::zeros(), 0.001).unwrap();
    }
    assert!((w.q() - q_ready()).amax() < 1e-12);
    let s = w.state();
    // τ_J carries the gravity the robot compensates; τ_J_d is the zero command.
    assert!((s.tau_j - s.gravity).amax() < 1e-12);
    assert_eq!(s.tau_j_d, Joints::zeros());
    assert!(s.tau_ext_hat.amax() < 1e-9);
    assert!((s.time - 1.0).abs() < 1e-9);
}

#[test]
fn a_grasped_payload_changes_gravity_by_its_weight_and_is_a_disturbance() {
    for obj in GraspObject::presets() {
        let mut w = PandaWorld::new(PandaWorldConfig::default());
        let q = *w.q();
        w.set_object_between_fingers(Some(obj.clone()));
        assert!(w.held_object().is_none());
        w.gripper_grasp(grasp(obj.width));
        assert!(run_gripper(&mut w), "grasp of {}", obj.name);
        let gs = w.gripper();
        assert!(gs.is_grasped);
        assert!((gs.width - obj.width).abs() < 1e-12);

        let expected = payload_gravity_torque(&q, &obj.body, Frame::Hand);
        // Independent check of the expected value: finite difference of m·g·z_com(q).
        let model = Panda::new(true);
        let pot = |q: &Joints| {
            let c = model.pose(q, Frame::Hand) * nalgebra::Point3::from(obj.body.com);
            obj.body.mass * 9.81 * c.z
        };
        for j in 0..7 {
            let mut dqj = Joints::zeros();
            dqj[j] = 1e-6;
            let fd = (pot(&(q + dqj)) - pot(&(q - dqj))) / 2e-6;
            assert!((expected[j] - fd).abs() < 1e-6, "{} joint {j}", obj.name);
        }
        let delta = w.gravity_true() - w.gravity_nominal();
        assert!(
            (delta - expected).amax() < 1e-9,
            "{}: {delta} vs {expected}",
            obj.name
        );
        // The robot keeps compensating the nominal model only.
        assert_eq!(w.gravity_nominal(), Panda::new(true).gravity(&q));

        // Held still for a moment, the arm sags under the unknown weight.
        let mut still = w.clone();
        still.set_state(&q, &Joints::zeros());
        still.step(&Joints::zeros(), 0.001).unwrap();
        let sag = (still.q() - q).amax();
        if obj.body.mass > 0.1 {
            assert!(sag > 1e-7, "{} sag {sag}", obj.name);
        }
        // Held by the brakes (ddq = 0), the nominal external-torque estimate sees exactly
        // the unknown weight.
        let mut braked = w.clone();
        braked.set_brakes(true);
        braked.step(&Joints::zeros(), 0.001).unwrap();
        let s = braked.state();
        assert!(
            (s.tau_ext_hat + expected).amax() < 1e-9,
            "{}: {} vs {}",
            obj.name,
            s.tau_ext_hat,
            -expected
        );

        // Release: opening lets go, gravity is nominal again, the object is handed out once.
        w.gripper_move(0.08, 0.05);
        assert!(!w.gripper().is_grasped);
        assert_eq!(w.gravity_true(), w.gravity_nominal());
        assert_eq!(w.take_released_object(), Some(obj.clone()));
        assert_eq!(w.take_released_object(), None);
        assert!(run_gripper(&mut w));
        assert!((w.gripper().width - 0.08).abs() < 1e-12);
    }
    // Heavier objects change the joint-4 gravity torque more: 1.5 kg vs 10 g.
    let q = q_ready();
    let light = payload_gravity_torque(&q, &GraspObject::foam_10g().body, Frame::Hand);
    let heavy = payload_gravity_torque(&q, &GraspObject::block_1500g().body, Frame::Hand);
    assert!(heavy[3].abs() > 100.0 * light[3].abs());
}

#[test]
fn grasp_fails_outside_the_epsilons_and_without_object() {
    let obj = GraspObject::box_300g(); // 50 mm wide
    let mut w = PandaWorld::new(PandaWorldConfig::default());
    w.set_object_between_fingers(Some(obj.clone()));
    w.gripper_grasp(grasp(0.03));
    assert!(!run_gripper(&mut w));
    assert!(!w.gripper().is_grasped);
    assert!(
        (w.gripper().width - 0.05).abs() < 1e-12,
        "stopped on the object"
    );
    assert_eq!(w.gravity_true(), w.gravity_nominal());

    // Within epsilon_outer: width 0.046 + 0.005 ≥ 0.05.
    w.gripper_move(0.08, 0.1);
    assert!(run_gripper(&mut w));
    w.gripper_grasp(grasp(0.046));
    assert!(run_gripper(&mut w));
    assert!(w.gripper().is_grasped);

    // Nothing between the fingers: they close fully and the grasp fails.
    let mut empty = PandaWorld::new(PandaWorldConfig::default());
    empty.gripper_grasp(grasp(0.02));
    assert!(!run_gripper(&mut empty));
    assert_eq!(empty.gripper().width, 0.0);

    // Finger speed: 0.08 → 0.05 at 0.02 m/s takes 1.5 s.
    let mut timed = PandaWorld::new(PandaWorldConfig::default());
    timed.set_object_between_fingers(Some(obj));
    timed.gripper_grasp(GraspCommand {
        speed: 0.02,
        ..grasp(0.05)
    });
    for _ in 0..1490 {
        timed.step(&Joints::zeros(), 0.001).unwrap();
    }
    assert_eq!(timed.gripper().last_result, None);
    for _ in 0..20 {
        timed.step(&Joints::zeros(), 0.001).unwrap();
    }
    assert_eq!(timed.gripper().last_result, Some(true));
}

#[test]
fn limit_violations_are_reported() {
    let mut w = PandaWorld::new(PandaWorldConfig::default());
    assert_eq!(w.limit_violation(), None);
    let mut q = q_ready();
    q[3] = -0.05; // above q4_max = -0.0698
    w.set_state(&q, &Joints::zeros());
    let v = w.limit_violation().unwrap();
    assert_eq!((v.joint, v.kind), (3, LimitKind::PositionUpper));
    assert_eq!(v.limit, -0.0698);
    q[3] = -2.0;
    q[5] = -0.02; // below q6_min = -0.0175
    w.set_state(&q, &Joints::zeros());
    let v = w.limit_violation().unwrap();
    assert_eq!((v.joint, v.kind), (5, LimitKind::PositionLower));
    let mut dq = Joints::zeros();
    dq[6] = -2.7; // |dq7| > 2.61
    w.set_state(&q_ready(), &dq);
    let v = w.limit_violation().unwrap();
    assert_eq!((v.joint, v.kind, v.value), (6, LimitKind::Velocity, -2.7));
}

#[test]
fn commanded_torque_moves_the_arm_and_bad_input_is_refused() {
    let mut w = PandaWorld::new(PandaWorldConfig::default());
    let mut tau = Joints::zeros();
    tau[0] = 2.0;
    for _ in 0..200 {
        w.step(&tau, 0.001).unwrap();
    }
    assert!(w.dq()[0] > 0.1, "joint 1 spins up: {}", w.dq()[0]);
    assert_eq!(w.state().tau_j_d, tau);
    let before = w.q()[0];
    let mut nan = tau;
    nan[2] = f64::NAN;
    assert_eq!(w.step(&nan, 0.001), Err(PandaWorldError::NonFiniteTorque));
    assert_eq!(w.step(&tau, 0.0), Err(PandaWorldError::BadDt(0.0)));
    assert_eq!(w.q()[0], before);
    // Brakes stop everything.
    w.set_brakes(true);
    w.step(&tau, 0.01).unwrap();
    assert_eq!(w.q()[0], before);
    assert_eq!(*w.dq(), Joints::zeros());
}

#[test]
fn joint_pd_settles_off_target_by_the_unknown_payload_weight() {
    // A user PD controller on top of the robot's own (nominal) gravity compensation: the
    // unknown 1.5 kg payload leaves a steady-state error K⁻¹·(g_true − g_nominal).
    let obj = GraspObject::block_1500g();
    let mut w = PandaWorld::new(PandaWorldConfig::default());
    w.set_object_between_fingers(Some(obj.clone()));
    w.gripper_grasp(grasp(obj.width));
    assert!(run_gripper(&mut w));
    let q_d = q_ready();
    w.set_state(&q_d, &Joints::zeros());
    let k = Joints::from_column_slice(&[600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0]);
    let d = Joints::from_column_slice(&[50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0]);
    for _ in 0..5000 {
        let tau = k.component_mul(&(q_d - w.q())) - d.component_mul(w.dq());
        w.step(&tau, 0.001).unwrap();
    }
    assert!(w.dq().amax() < 1e-6, "settled: {}", w.dq());
    let expected = (w.gravity_true() - w.gravity_nominal()).component_div(&k);
    let err = q_d - w.q();
    assert!((err - expected).amax() < 1e-6, "{err} vs {expected}");
    assert!(
        err.amax() > 1e-3,
        "the payload is a visible disturbance: {err}"
    );
    assert_eq!(w.limit_violation(), None);
}

#[test]
fn friction_only_dissipates_energy() {
    // Friction on, no compensation, τ = 0: the total energy never rises (beyond integration
    // round-off) and ends clearly below where it started.
    let mut w = PandaWorld::new(PandaWorldConfig {
        friction: true,
        ..passive()
    });
    let (k, v) = w.energy();
    let e0 = k + v;
    let mut prev = e0;
    for _ in 0..2000 {
        w.step(&Joints::zeros(), 0.001).unwrap();
        let (k, v) = w.energy();
        assert!(k + v <= prev + 1e-7, "energy rose: {} -> {}", prev, k + v);
        prev = k + v;
    }
    println!("friction dissipated {:.2} J in 2 s", e0 - prev);
    assert!(e0 - prev > 1.0, "friction dissipated only {} J", e0 - prev);
}
