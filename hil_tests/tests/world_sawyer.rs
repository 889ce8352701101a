//! The simulated Sawyer: first-order velocity lag, limits, command timeout, tool pose and load.

use controllers::model::Joints;
use controllers::model::sawyer;
use hil_tests::world::sawyer::{SawyerMode, SawyerWorld, SawyerWorldConfig, ToolLoad, paper_b_q0};
use nalgebra::{Isometry3, Vector3};

fn unit(j: usize, v: f64) -> Joints {
    let mut x = Joints::zeros();
    x[j] = v;
    x
}

#[test]
fn velocity_follows_a_first_order_lag_at_30_hz() {
    let mut w = SawyerWorld::new(SawyerWorldConfig::default());
    assert!(w.command_velocity(&unit(0, 0.5)));
    let omega = std::f64::consts::TAU * 30.0;
    let mut expected_q = paper_b_q0()[0];
    for k in 1..=20 {
        w.step(0.001);
        let t = k as f64 * 0.001;
        let expected = 0.5 * (1.0 - (-omega * t).exp());
        assert!((w.dq()[0] - expected).abs() < 1e-12, "t={t}: {}", w.dq()[0]);
        // q integrates dq exactly: ∫ 0.5(1 − e^(−ωt)) dt.
        expected_q = paper_b_q0()[0] + 0.5 * (t - (1.0 - (-omega * t).exp()) / omega);
    }
    assert!((w.q()[0] - expected_q).abs() < 1e-12);
    // The time constant 1/(2π·30) ≈ 5.3 ms: 63 % reached there.
    let mut w2 = SawyerWorld::new(SawyerWorldConfig::default());
    w2.command_velocity(&unit(1, 1.0));
    w2.step(1.0 / omega);
    assert!((w2.dq()[1] - (1.0 - (-1.0f64).exp())).abs() < 1e-12);
    // Other joints stay put.
    assert_eq!(w.dq()[3], 0.0);
}

#[test]
fn bandwidth_is_configurable() {
    let mut w = SawyerWorld::new(SawyerWorldConfig {
        bandwidth_hz: 5.0,
        ..SawyerWorldConfig::default()
    });
    w.command_velocity(&unit(2, 1.0));
    w.step(0.01);
    let expected = 1.0 - (-std::f64::consts::TAU * 5.0 * 0.01).exp();
    assert!((w.dq()[2] - expected).abs() < 1e-12);
}

#[test]
fn velocity_is_limited_and_joints_stop_at_position_limits() {
    let mut w = SawyerWorld::new(SawyerWorldConfig::default());
    for _ in 0..50 {
        w.command_velocity(&unit(0, 5.0));
        w.step(0.01);
    }
    assert!(
        (w.dq()[0] - 1.74).abs() < 1e-9,
        "clamped to dq_max: {}",
        w.dq()[0]
    );

    // Joint 3 (q_max 3.0439) starting 0.05 rad below its limit, driven up.
    let mut q0 = paper_b_q0();
    q0[3] = 3.0439 - 0.05;
    let mut w = SawyerWorld::new(SawyerWorldConfig {
        q0,
        ..SawyerWorldConfig::default()
    });
    for _ in 0..100 {
        w.command_velocity(&unit(3, 1.0));
        w.step(0.01);
    }
    assert_eq!(w.q()[3], 3.0439);
    assert_eq!(w.dq()[3], 0.0);
    // Driving back down leaves the limit.
    w.command_velocity(&unit(3, -1.0));
    w.step(0.05);
    assert!(w.q()[3] < 3.0439);
}

#[test]
fn command_timeout_falls_back_to_holding_position() {
    let mut w = SawyerWorld::new(SawyerWorldConfig::default());
    w.command_velocity(&unit(5, 0.8));
    for _ in 0..19 {
        w.step(0.01);
    }
    assert_eq!(w.state().mode, SawyerMode::Velocity);
    assert!(!w.state().timed_out);
    for _ in 0..2 {
        w.step(0.01);
    }
    let s = w.state();
    assert!(s.timed_out, "after 0.21 s without a command");
    assert_eq!(s.mode, SawyerMode::Position);
    let q_at_timeout = w.q()[5];
    for _ in 0..200 {
        w.step(0.01);
    }
    assert!(w.dq()[5].abs() < 1e-6, "stopped: {}", w.dq()[5]);
    // Holds near where the timeout happened (the lag coasts a few mrad further, then returns).
    assert!((w.q()[5] - q_at_timeout).abs() < 0.01);

    // A shorter timeout, and a fresh command restarts velocity mode.
    w.set_command_timeout(0.05);
    assert!(w.command_velocity(&unit(5, 0.3)));
    w.step(0.04);
    assert_eq!(w.state().mode, SawyerMode::Velocity);
    w.step(0.02);
    assert!(w.state().timed_out);
    // Out-of-range timeouts are clamped like Intera's simulator does.
    w.set_command_timeout(5.0);
    assert_eq!(w.config().command_timeout, 1.0);
    // Non-finite commands are refused.
    assert!(!w.command_velocity(&unit(0, f64::NAN)));
}

#[test]
fn position_mode_converges_and_disabled_robot_ignores_commands() {
    let mut w = SawyerWorld::new(SawyerWorldConfig::default());
    let mut target = paper_b_q0();
    target[0] += 0.2;
    w.command_position(&target);
    for _ in 0..300 {
        w.step(0.01);
    }
    assert!((w.q() - target).amax() < 1e-6);
    w.set_enabled(false);
    assert!(!w.command_velocity(&unit(0, 1.0)));
    w.step(0.5);
    assert!((w.q() - target).amax() < 1e-6);
}

#[test]
fn tool_pose_and_load_wrench_come_from_the_model() {
    let mut w = SawyerWorld::new(SawyerWorldConfig::default());
    w.command_velocity(&Joints::from_column_slice(&[
        0.1, -0.2, 0.3, 0.1, -0.4, 0.2, 0.5,
    ]));
    w.step(0.15);
    let q = *w.q();
    assert_eq!(w.hand_pose(), sawyer::forward_kinematics(&q));

    let load = ToolLoad::point(0.6, Vector3::new(0.03, -0.02, 0.08));
    // A sensor mounted 1 cm above right_hand, rotated 30° about z.
    let hand_to_sensor = Isometry3::new(
        Vector3::new(0.0, 0.0, 0.01),
        Vector3::new(0.0, 0.0, 30f64.to_radians()),
    );
    assert_eq!(
        w.load_wrench_in(&hand_to_sensor),
        hil_tests::world::Wrench::zeros()
    );
    w.set_tool_load(Some(load));
    let wr = w.load_wrench_in(&hand_to_sensor);
    assert!((wr.fixed_rows::<3>(0).norm() - 0.6 * 9.81).abs() < 1e-12);
    // In base axes the force is straight down.
    let sensor = w.hand_pose() * hand_to_sensor;
    let f_base = sensor.rotation * Vector3::new(wr[0], wr[1], wr[2]);
    assert!((f_base - Vector3::new(0.0, 0.0, -0.6 * 9.81)).norm() < 1e-12);
    // The joint torques of the load equal −Jᵀ of the load wrench moved to the sensor origin.
    let (_, jb, _) = w.tool_kinematics(&hand_to_sensor);
    let t_base = sensor.rotation * Vector3::new(wr[3], wr[4], wr[5]);
    let mut w_base = nalgebra::SVector::<f64, 6>::zeros();
    w_base.fixed_rows_mut::<3>(0).copy_from(&f_base);
    w_base.fixed_rows_mut::<3>(3).copy_from(&t_base);
    let tau = -(jb.transpose() * w_base);
    assert!((w.load_gravity_torque() - tau).amax() < 1e-12);
    assert!(w.load_gravity_torque().amax() > 0.1);
}
