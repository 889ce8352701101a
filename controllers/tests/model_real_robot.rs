//! The Panda model against two states measured on real robots, printed as example output of
//! `echo_robot_state` in Franka's docs (`frankaemika/docs`: `source/getting_started.rst`, robot
//! configured with the Franka Hand, and the older `source/tutorial.rst`).
//! Values are printed to ~6 significant digits, hence the 2e-5 tolerance.

use controllers::model::Joints;
use controllers::model::panda::{Frame, Panda};
use nalgebra::Matrix4;

fn col_major(v: [f64; 16]) -> Matrix4<f64> {
    Matrix4::from_column_slice(&v)
}

#[test]
fn tcp_pose_reproduces_measured_o_t_ee_with_hand() {
    // F_T_EE = Rz(-pi/4), 0.1034 m along z: the Franka Hand TCP.
    let q = Joints::from_column_slice(&[
        0.0167305, -0.762614, -0.0207622, -2.34352, -0.0305686, 1.53975, 0.753872,
    ]);
    let o_t_ee = col_major([
        0.998578,
        0.0328747,
        -0.0417381,
        0.0,
        0.0335224,
        -0.999317,
        0.0149157,
        0.0,
        -0.04122,
        -0.016294,
        -0.999017,
        0.0,
        0.305468,
        -0.00814133,
        0.483198,
        1.0,
    ]);
    let p = Panda::new(true);
    let d = (p.pose_matrix(&q, Frame::Tcp) - o_t_ee).abs().max();
    assert!(d < 2e-5, "TCP pose off the measured O_T_EE by {d:e}");
}

#[test]
fn flange_pose_agrees_with_older_measured_state() {
    // That older state prints F_T_EE = identity, yet its O_T_EE is not the flange: it is the
    // flange rotated by -pi/4 about z and moved 0.157 m along z (that firmware's nominal hand
    // end effector, not reported in F_T_EE). The arm's kinematics up to the flange are checked
    // by requiring flange⁻¹·O_T_EE to be exactly such a z-rotation plus z-offset.
    let q = Joints::from_column_slice(&[
        0.0412189, -0.294853, -0.0658817, -2.30709, -0.175077, 2.04355, 0.931813,
    ]);
    let o_t_ee = col_major([
        0.99507, -0.087825, 0.0458691, 0.0, -0.0932286, -0.98667, 0.133307, 0.0, 0.0335506,
        -0.136928, -0.990013, 0.0, 0.466187, -0.0437226, 0.310521, 1.0,
    ]);
    let p = Panda::new(false);
    let flange = p.pose_matrix(&q, Frame::Flange);
    let x = flange.try_inverse().expect("rigid transform") * o_t_ee;
    let c = std::f64::consts::FRAC_1_SQRT_2;
    let want = Matrix4::new(
        c, c, 0.0, 0.0, -c, c, 0.0, 0.0, 0.0, 0.0, 1.0, 0.157, 0.0, 0.0, 0.0, 1.0,
    );
    let d = (x - want).abs().max();
    assert!(
        d < 2e-5,
        "flange⁻¹·O_T_EE off Rz(-pi/4)·Tz(0.157) by {d:e}\n{x}"
    );
}

#[test]
fn gravity_with_hand_is_close_to_measured_static_torques() {
    // Same state as the hand test; the robot is nearly still (|dq| < 0.014 rad/s), so tau_J is
    // mostly gravity. tau_J includes sensor offsets: only a 1 Nm agreement is asked, which the
    // arm-only model misses at joint 2 (it lacks the hand's ~2.3 Nm there).
    let q = Joints::from_column_slice(&[
        0.0167305, -0.762614, -0.0207622, -2.34352, -0.0305686, 1.53975, 0.753872,
    ]);
    let tau_j = Joints::from_column_slice(&[
        -0.00359774,
        -5.08582,
        0.105732,
        21.8135,
        0.63253,
        2.18121,
        -0.0481953,
    ]);
    let with_hand = Panda::new(true).gravity(&q);
    let d = (with_hand - tau_j).abs().max();
    assert!(d < 1.0, "arm+hand gravity vs tau_J: {d} Nm\n{with_hand}");
    let arm_only = Panda::new(false).gravity(&q);
    assert!((arm_only - tau_j).abs().max() > 1.0);
}
