//! Identities the models must satisfy at every configuration (property tests): Jacobians are the
//! derivatives of forward kinematics, M(q) is symmetric positive definite, RNEA is consistent
//! with M, C and g, Ṁ − 2C is skew along dq, payloads enter the dynamics as rigid bodies should.

use controllers::model::panda::{Frame, Panda, Payload};
use controllers::model::{Jacobian, JointMatrix, Joints, RigidBodyInertia, sawyer};
use nalgebra::{Isometry3, Matrix3, Rotation3, Vector3};
use proptest::prelude::*;

const FRAMES: [Frame; 3] = [Frame::Flange, Frame::Hand, Frame::Tcp];

fn joints_in(lo: [f64; 7], hi: [f64; 7]) -> impl Strategy<Value = Joints> {
    let s: Vec<_> = (0..7).map(|i| lo[i]..=hi[i]).collect();
    s.prop_map(|v| Joints::from_column_slice(&v))
}

fn panda_q() -> impl Strategy<Value = Joints> {
    let l = Panda::limits();
    joints_in(l.q_min.into(), l.q_max.into())
}

fn panda_dq() -> impl Strategy<Value = Joints> {
    let l = Panda::limits();
    joints_in((-l.dq_max).into(), l.dq_max.into())
}

fn accel() -> impl Strategy<Value = Joints> {
    joints_in([-10.0; 7], [10.0; 7])
}

fn sawyer_q() -> impl Strategy<Value = Joints> {
    let l = sawyer::limits();
    joints_in(l.q_min.into(), l.q_max.into())
}

/// Central-difference Jacobian of a pose function: linear rows from the origin, angular rows
/// from the rotation R(q+h)·R(q−h)ᵀ, both in base axes.
fn numeric_jacobian(f: impl Fn(&Joints) -> Isometry3<f64>, q: &Joints) -> Jacobian {
    let h = 1e-6;
    let mut j = Jacobian::zeros();
    for i in 0..7 {
        let mut qp = *q;
        let mut qm = *q;
        qp[i] += h;
        qm[i] -= h;
        let (tp, tm) = (f(&qp), f(&qm));
        let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
        let dr = (tp.rotation.to_rotation_matrix() * tm.rotation.to_rotation_matrix().inverse())
            .into_inner();
        // Small rotation: the skew part of dR is [θ]×, accurate where acos-based angles are not.
        let w = Vector3::new(
            dr[(2, 1)] - dr[(1, 2)],
            dr[(0, 2)] - dr[(2, 0)],
            dr[(1, 0)] - dr[(0, 1)],
        ) / (4.0 * h);
        j.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
        j.fixed_view_mut::<3, 1>(3, i).copy_from(&w);
    }
    j
}

fn rotate_jacobian(j: &Jacobian, rt: &Matrix3<f64>) -> Jacobian {
    let mut out = Jacobian::zeros();
    out.fixed_view_mut::<3, 7>(0, 0)
        .copy_from(&(rt * j.fixed_view::<3, 7>(0, 0)));
    out.fixed_view_mut::<3, 7>(3, 0)
        .copy_from(&(rt * j.fixed_view::<3, 7>(3, 0)));
    out
}

fn example_payload(frame: Frame) -> Payload {
    Payload {
        body: RigidBodyInertia::new(
            0.8,
            [0.02, -0.01, 0.05],
            [4e-3, 2e-4, -1e-4, 3e-3, 3e-4, 2e-3],
        ),
        frame,
    }
}

fn sym_err(m: &JointMatrix) -> f64 {
    (m - m.transpose()).abs().max()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn panda_jacobian_is_derivative_of_fk(q in panda_q()) {
        let p = Panda::new(true);
        for frame in FRAMES {
            let num = numeric_jacobian(|q| p.pose(q, frame), &q);
            let j = p.jacobian(&q, frame);
            let d = (j - num).abs().max();
            prop_assert!(d < 1e-7, "{frame:?}: |J - J_fd| = {d:e}");
            // Tool-axes Jacobian is the base one rotated into the frame's axes.
            let rt = p.pose(&q, frame).rotation.to_rotation_matrix().into_inner().transpose();
            let jt = p.jacobian_tool(&q, frame);
            prop_assert!((jt - rotate_jacobian(&j, &rt)).abs().max() < 1e-12);
        }
    }

    #[test]
    fn sawyer_jacobian_is_derivative_of_fk(q in sawyer_q()) {
        let num = numeric_jacobian(sawyer::forward_kinematics, &q);
        let j = sawyer::jacobian_base(&q);
        let d = (j - num).abs().max();
        prop_assert!(d < 1e-7, "|J - J_fd| = {d:e}");
        let rt = sawyer::forward_kinematics(&q).rotation.to_rotation_matrix().into_inner().transpose();
        prop_assert!((sawyer::jacobian_tool(&q) - rotate_jacobian(&j, &rt)).abs().max() < 1e-12);
        // The last link's rotation axis is right_hand's z axis (the hand is on the j6 axis).
        let jt = sawyer::jacobian_tool(&q);
        prop_assert!((jt.fixed_view::<6, 1>(0, 6) - nalgebra::Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, 1.0)).abs().max() < 1e-12);
    }

    #[test]
    fn panda_custom_tool_matches_named_frames_and_fd(q in panda_q(), z in 0.0..0.3_f64, yaw in -3.0..3.0_f64) {
        let p = Panda::new(true);
        // F_T_EE of the Franka Hand TCP reproduces Frame::Tcp.
        let f_t_ee = Isometry3::new(Vector3::new(0.0, 0.0, 0.1034), Vector3::new(0.0, 0.0, -std::f64::consts::FRAC_PI_4));
        let (t, jb, jt) = p.tool_kinematics(&q, &f_t_ee);
        prop_assert!((t.to_homogeneous() - p.pose_matrix(&q, Frame::Tcp)).abs().max() < 1e-12);
        prop_assert!((jb - p.jacobian(&q, Frame::Tcp)).abs().max() < 1e-12);
        prop_assert!((jt - p.jacobian_tool(&q, Frame::Tcp)).abs().max() < 1e-12);
        let off = Isometry3::new(Vector3::new(0.01, -0.02, z), Vector3::new(0.0, 0.2, yaw));
        let (_, jb, _) = p.tool_kinematics(&q, &off);
        let num = numeric_jacobian(|q| p.pose(q, Frame::Flange) * off, &q);
        prop_assert!((jb - num).abs().max() < 1e-7);
    }

    #[test]
    fn sawyer_tool_offset_kinematics(q in sawyer_q(), x in -0.1..0.1_f64, z in 0.0..0.2_f64, yaw in -3.0..3.0_f64) {
        let offset = Isometry3::new(Vector3::new(x, 0.02, z), Vector3::new(0.1, 0.0, yaw));
        let (t, jb, jt) = sawyer::tool_kinematics(&q, &offset);
        let want_t = sawyer::forward_kinematics(&q) * offset;
        prop_assert!((t.to_homogeneous() - want_t.to_homogeneous()).abs().max() < 1e-12);
        let num = numeric_jacobian(|q| sawyer::forward_kinematics(q) * offset, &q);
        prop_assert!((jb - num).abs().max() < 1e-7);
        let rt = t.rotation.to_rotation_matrix().into_inner().transpose();
        prop_assert!((jt - rotate_jacobian(&jb, &rt)).abs().max() < 1e-12);
        // The identity offset is right_hand itself.
        let (t0, jb0, jt0) = sawyer::tool_kinematics(&q, &Isometry3::identity());
        let (t1, jb1, jt1) = sawyer::kinematics(&q);
        prop_assert!((t0.to_homogeneous() - t1.to_homogeneous()).abs().max() < 1e-15);
        prop_assert!((jb0 - jb1).abs().max() < 1e-15 && (jt0 - jt1).abs().max() < 1e-15);
    }

    #[test]
    fn rpy_jacobian_is_derivative_of_rpy_angles(q in sawyer_q()) {
        let rpy_of = |q: &Joints| {
            controllers::model::rpy_from_rotation(sawyer::forward_kinematics(q).rotation.to_rotation_matrix().matrix())
        };
        let rpy = rpy_of(&q);
        // Round trip of the angle convention.
        let back = Rotation3::from_euler_angles(rpy.x, rpy.y, rpy.z);
        let r = sawyer::forward_kinematics(&q).rotation.to_rotation_matrix();
        prop_assert!((back.matrix() - r.matrix()).abs().max() < 1e-12);
        prop_assume!(rpy.y.cos() > 0.05);
        let ja = controllers::model::rpy_jacobian(&sawyer::jacobian_base(&q), &rpy).expect("regular");
        let h = 1e-6;
        for i in 0..7 {
            let mut qp = q;
            let mut qm = q;
            qp[i] += h;
            qm[i] -= h;
            let d = rpy_of(&qp) - rpy_of(&qm);
            // Unwrap across ±π.
            let d = d.map(|a| (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI) / (2.0 * h);
            let err = (ja.fixed_view::<3, 1>(3, i) - d).abs().max();
            prop_assert!(err < 1e-5 / rpy.y.cos(), "joint {i}: {err:e}");
        }
    }

    #[test]
    fn panda_mass_matrix_is_symmetric_positive_definite(q in panda_q()) {
        for p in [Panda::new(false), Panda::new(true), Panda::new(true).with_payload(example_payload(Frame::Tcp))] {
            let m = p.mass_matrix(&q);
            prop_assert!(sym_err(&m) == 0.0);
            let eig = m.symmetric_eigenvalues();
            prop_assert!(eig.min() > 1e-6, "min eigenvalue {}", eig.min());
        }
    }

    #[test]
    fn panda_rnea_equals_m_ddq_plus_c_plus_g(q in panda_q(), dq in panda_dq(), ddq in accel()) {
        for p in [Panda::new(false), Panda::new(true).with_payload(example_payload(Frame::Hand))] {
            let tau = p.rnea(&q, &dq, &ddq);
            let sum = p.mass_matrix(&q) * ddq + p.coriolis(&q, &dq) + p.gravity(&q);
            prop_assert!((tau - sum).abs().max() < 1e-10, "{}", (tau - sum).abs().max());
            // Forward dynamics inverts it.
            let back = p.forward_dynamics(&q, &dq, &tau).expect("M is SPD");
            prop_assert!((back - ddq).abs().max() < 1e-8);
        }
    }

    #[test]
    fn panda_coriolis_is_quadratic_and_mdot_minus_2c_is_skew(q in panda_q(), dq in panda_dq()) {
        let p = Panda::new(true);
        let c = p.coriolis(&q, &dq);
        // C(q, s·dq)·(s·dq) = s²·C(q, dq)·dq.
        prop_assert!((p.coriolis(&q, &(dq * 2.0)) - c * 4.0).abs().max() < 1e-10);
        // Ṁ along dq by central differences; dqᵀ(Ṁ − 2C)dq = 0 (energy balance).
        let h = 1e-6;
        let mdot = (p.mass_matrix(&(q + dq * h)) - p.mass_matrix(&(q - dq * h))) / (2.0 * h);
        let s = dq.dot(&(mdot * dq)) - 2.0 * dq.dot(&c);
        let scale = 1.0 + dq.dot(&(mdot * dq)).abs();
        prop_assert!(s.abs() < 1e-6 * scale, "dq'(Mdot-2C)dq = {s:e}");
    }

    #[test]
    fn panda_christoffel_coriolis_matrix_is_consistent(q in panda_q(), dq in panda_dq(), v in panda_dq()) {
        let p = Panda::new(true).with_payload(example_payload(Frame::Tcp));
        let c = p.coriolis_matrix(&q, &dq);
        // C(q, dq)·dq is the RNEA Coriolis vector.
        prop_assert!((c * dq - p.coriolis(&q, &dq)).abs().max() < 1e-10);
        prop_assert!((c * v - p.coriolis_product(&q, &dq, &v)).abs().max() < 1e-10);
        // Ṁ − 2C is skew-symmetric as a matrix (Ṁ by central differences along dq).
        let h = 1e-6;
        let mdot = (p.mass_matrix(&(q + dq * h)) - p.mass_matrix(&(q - dq * h))) / (2.0 * h);
        let n = mdot - c * 2.0;
        let asym = (n + n.transpose()).abs().max();
        prop_assert!(asym < 1e-6, "|N + N'| = {asym:e}");
        // Ṁ = C + Cᵀ for this factorisation.
        prop_assert!((mdot - c - c.transpose()).abs().max() < 1e-6);
    }

    #[test]
    fn panda_payload_adds_rigid_body_terms(q in panda_q()) {
        for frame in FRAMES {
            let pl = example_payload(frame);
            let bare = Panda::new(true);
            let mut loaded = bare.clone();
            loaded.set_payload(Some(pl));
            // Jacobian of the payload's CoM point and its world inertia.
            let t = bare.pose(&q, frame);
            let r = t.rotation.to_rotation_matrix().into_inner();
            let c_world = r * pl.body.com;
            let j = bare.jacobian(&q, frame);
            let jw = j.fixed_view::<3, 7>(3, 0).into_owned();
            let jc = j.fixed_view::<3, 7>(0, 0) - c_world.cross_matrix() * jw;
            let dm = jc.transpose() * jc * pl.body.mass + jw.transpose() * (r * pl.body.inertia * r.transpose()) * jw;
            let got = loaded.mass_matrix(&q) - bare.mass_matrix(&q);
            prop_assert!((got - dm).abs().max() < 1e-12, "{frame:?}: {}", (got - dm).abs().max());
            // Gravity: ∂(m·9.81·z_c)/∂q.
            let dg: Joints = jc.row(2).transpose() * (pl.body.mass * 9.81);
            let got_g = loaded.gravity(&q) - bare.gravity(&q);
            prop_assert!((got_g - dg).abs().max() < 1e-12);
            // Removing the payload restores the model exactly.
            loaded.set_payload(None);
            prop_assert_eq!(&loaded, &bare);
        }
    }

    #[test]
    fn panda_friction_is_increasing_and_bounded(dq in panda_dq(), e in 1e-3..0.5_f64) {
        let f0 = Panda::friction(&dq);
        let f1 = Panda::friction(&(dq + Joints::from_element(e)));
        for j in 0..7 {
            // Non-decreasing everywhere (the sigmoid saturates to rounding far from 0) ...
            prop_assert!(f1[j] >= f0[j]);
            // ... and strictly increasing across the Coulomb transition around dq = -φ3.
            let mid = Joints::from_element(-controllers::model::panda::FRICTION_PHI3[j]);
            let lo = Panda::friction(&(mid - Joints::from_element(e)));
            let hi = Panda::friction(&(mid + Joints::from_element(e)));
            prop_assert!(hi[j] > lo[j]);
            prop_assert!(f0[j].abs() <= controllers::model::panda::FRICTION_PHI1[j]);
        }
    }
}

#[test]
fn hand_frame_shares_flange_origin_and_tcp_is_on_hand_z() {
    let p = Panda::new(true);
    let q = Joints::from_column_slice(&[0.1, -0.5, 0.3, -2.0, 0.4, 1.8, -0.6]);
    let f = p.pose(&q, Frame::Flange);
    let h = p.pose(&q, Frame::Hand);
    let t = p.pose(&q, Frame::Tcp);
    assert!((f.translation.vector - h.translation.vector).norm() < 1e-15);
    let rel = f.inverse() * h;
    let want = Rotation3::from_axis_angle(&Vector3::z_axis(), -std::f64::consts::FRAC_PI_4);
    assert!(
        (rel.rotation.to_rotation_matrix().matrix() - want.matrix())
            .abs()
            .max()
            < 1e-15
    );
    let ht = h.inverse() * t;
    assert!((ht.translation.vector - Vector3::new(0.0, 0.0, 0.1034)).norm() < 1e-15);
}

#[test]
fn hand_mass_is_the_difference_between_the_two_models_at_rest() {
    // At q_ready the z-force of the hand load shows up in the gravity torques: the extra torque
    // equals (hand + fingers) weight times the z-row of their CoM Jacobians; its magnitude at
    // joint 2 is checked against the golden difference g_arm_hand - g_arm_only.
    let q = Joints::from_column_slice(&[
        0.0,
        -std::f64::consts::FRAC_PI_4,
        0.0,
        -3.0 * std::f64::consts::FRAC_PI_4,
        0.0,
        std::f64::consts::FRAC_PI_2,
        std::f64::consts::FRAC_PI_4,
    ]);
    let dg = Panda::new(true).gravity(&q) - Panda::new(false).gravity(&q);
    // Golden: -3.987816 - (-1.771376) at joint 2, 22.021021 - 18.573590 at joint 4.
    assert!((dg[1] - (-3.987816 + 1.771376)).abs() < 1e-5, "{dg}");
    assert!((dg[3] - (22.021021 - 18.573590)).abs() < 1e-5, "{dg}");
}

#[test]
#[allow(clippy::approx_constant)] // 1.570796 is the URDF's literal right_hand yaw.
fn link_poses_chain_to_the_end_frames() {
    let q = Joints::from_column_slice(&[0.1, -0.5, 0.3, -2.0, 0.4, 1.8, -0.6]);
    let p = Panda::new(true);
    let links = p.link_poses(&q);
    let flange = links[6] * nalgebra::Translation3::new(0.0, 0.0, 0.107);
    let d = (flange.to_homogeneous() - p.pose_matrix(&q, Frame::Flange))
        .abs()
        .max();
    assert!(d < 1e-14, "{d:e}");
    // Joint 1 only lifts link 1 by d1 = 0.333 m and turns it by q1.
    assert!((links[0].translation.vector - Vector3::new(0.0, 0.0, 0.333)).norm() < 1e-15);
    assert!((links[0].rotation.angle() - 0.1).abs() < 1e-12);
    let s = sawyer::link_poses(&q);
    let hand = s[6]
        * Isometry3::new(
            Vector3::new(0.0, 0.0, sawyer::HAND_OFFSET),
            Vector3::new(0.0, 0.0, 1.570796),
        );
    let d = (hand.to_homogeneous() - sawyer::forward_kinematics_matrix(&q))
        .abs()
        .max();
    assert!(d < 1e-14, "{d:e}");
}
