//! The scripted human: MTw-like hand signals for the handover, the object exchange with the
//! Panda world, the spring-coupled transport hand, and the F/T sensor model.

use controllers::model::panda::{Frame, Panda};
use controllers::model::{Joints, rpy_from_rotation};
use hil_tests::world::Wrench;
use hil_tests::world::operator::{
    HandoverConfig, HandoverOperator, HandoverPhase, SensorModel, TransportConfig,
    TransportOperator,
};
use hil_tests::world::panda::{GraspCommand, PandaWorld, PandaWorldConfig, Q_READY};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Position-only damped least-squares IK of the TCP (test helper).
fn ik_tcp(target: &Vector3<f64>, q0: &Joints) -> Joints {
    let m = Panda::new(true);
    let mut q = *q0;
    for _ in 0..500 {
        let (pose, j) = m.pose_and_jacobian(&q, Frame::Tcp);
        let e = target - pose.translation.vector;
        if e.norm() < 1e-9 {
            break;
        }
        let jv = j.fixed_view::<3, 7>(0, 0).into_owned();
        let a = jv * jv.transpose() + Matrix3::identity() * 1e-4;
        let step = jv.transpose() * a.try_inverse().unwrap() * e;
        q += step;
    }
    q
}

#[test]
fn handover_hand_reports_mtw_signals_consistent_with_its_motion() {
    let cfg = HandoverConfig::default();
    let mut op = HandoverOperator::new(cfg.clone(), 7);
    let dt = 0.001;
    let mut samples = Vec::new();
    for _ in 0..6000 {
        samples.push(op.step(dt));
    }
    // At rest: the calibration frame, gravity read as +9.81 along the sensor's up axis.
    let s0 = &samples[500];
    assert_eq!(s0.phase, HandoverPhase::Resting);
    assert!(s0.euler.amax() < 0.02);
    // Averaged over the first second (the tremor averages out): gravity's reaction, read
    // along the sensor's −z because the sensor z points down at calibration.
    let mean: Vector3<f64> = samples[..1000]
        .iter()
        .map(|s| s.specific_force)
        .sum::<Vector3<f64>>()
        / 1000.0;
    assert!(
        (mean - Vector3::new(0.0, 0.0, -9.81)).amax() < 0.05,
        "{mean}"
    );
    // Reached p_h, turned, offering.
    let s = samples.last().unwrap();
    assert_eq!(s.phase, HandoverPhase::Offering);
    assert!((s.position - cfg.p_h).norm() < 0.005, "{}", s.position);
    let target = op.offer_euler(0).unwrap();
    assert!((s.euler - target).amax() < 0.02, "{} vs {target}", s.euler);
    assert!((target.z - 30f64.to_radians()).abs() <= cfg.euler_jitter);
    assert_eq!(s.holding, Some(0));

    for k in (1000..5999).step_by(137) {
        let (a, b, c) = (&samples[k - 1], &samples[k], &samples[k + 1]);
        // Eq. (18): R_h^b = R_calib·Rz(γ)Ry(β)Rx(α), and the MTw angles are recovered from it.
        let rel = cfg.r_calib.transpose() * b.orientation;
        let rpy = rpy_from_rotation(&rel);
        assert!((rpy - b.euler).amax() < 1e-12, "k={k}");
        let q = b.quaternion;
        let uq = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
        assert!((uq.to_rotation_matrix().into_inner() - rel).amax() < 1e-12);
        // Gyro: body rate from the finite difference of the orientation.
        let dr = (a.orientation.transpose() * c.orientation
            - c.orientation.transpose() * a.orientation)
            / (4.0 * dt);
        let w_fd = Vector3::new(dr[(2, 1)], dr[(0, 2)], dr[(1, 0)]);
        assert!(
            (w_fd - b.angular_rate).amax() < 2e-3,
            "k={k}: {w_fd} vs {}",
            b.angular_rate
        );
        // Accelerometer: Rᵀ(a − g) with a the second difference of the position.
        let acc = (a.position - b.position * 2.0 + c.position) / (dt * dt);
        let f_fd = b.orientation.transpose() * (acc - Vector3::new(0.0, 0.0, -9.81));
        assert!((f_fd - b.specific_force).amax() < 2e-3, "k={k}");
    }
    // The hand really turned during the turn phase (gyro above tremor level).
    let peak = samples
        .iter()
        .map(|s| s.angular_rate.norm())
        .fold(0.0, f64::max);
    assert!(peak > 0.2, "peak rate {peak}");
}

#[test]
fn handover_exchanges_all_objects_with_the_panda_world() {
    let cfg = HandoverConfig::default();
    let n = cfg.objects.len();
    let mut op = HandoverOperator::new(cfg.clone(), 3);
    let mut robot = PandaWorld::new(PandaWorldConfig::default());
    robot.set_brakes(true);
    let q_hand = ik_tcp(&cfg.p_h, &Joints::from_column_slice(&Q_READY));
    let q_place = ik_tcp(&cfg.p_take_back, &Joints::from_column_slice(&Q_READY));
    let dt = 0.001;
    let mut grasped = 0;
    let mut t = 0.0;
    while op.phase() != HandoverPhase::Done && t < 200.0 {
        let hand = op.step(dt);
        op.interact(&mut robot);
        // A kinematic "robot controller": go to the hand, grasp, go to the place, open.
        let g = robot.gripper();
        match hand.phase {
            HandoverPhase::Offering if !g.is_grasped => {
                robot.set_state(&q_hand, &Joints::zeros());
                if g.last_result.is_some()
                    || matches!(g.motion, hil_tests::world::panda::GripperMotion::Idle)
                {
                    if let Some(obj) = robot.object_between_fingers().cloned() {
                        if g.width > obj.width {
                            robot.gripper_grasp(GraspCommand {
                                width: obj.width,
                                speed: 0.1,
                                force: 30.0,
                                epsilon_inner: 0.005,
                                epsilon_outer: 0.005,
                            });
                        }
                    }
                }
            }
            HandoverPhase::WaitingAtPlace if g.is_grasped => {
                robot.set_state(&q_place, &Joints::zeros());
                grasped += 1;
                robot.gripper_move(0.08, 0.1);
            }
            _ => {}
        }
        robot.step(&Joints::zeros(), dt).unwrap();
        t += dt;
    }
    assert_eq!(
        op.phase(),
        HandoverPhase::Done,
        "script finished by t = {t}"
    );
    assert_eq!(grasped, n);
    assert_eq!(op.returned(), &[0, 1, 2, 3]);
    assert!(op.dropped().is_empty());
    assert!(!robot.gripper().is_grasped);
}

#[test]
fn handover_object_is_only_offered_within_reach() {
    let cfg = HandoverConfig::default();
    let mut op = HandoverOperator::new(cfg.clone(), 1);
    let mut robot = PandaWorld::new(PandaWorldConfig::default());
    robot.set_brakes(true);
    for _ in 0..6000 {
        op.step(0.001);
        op.interact(&mut robot);
    }
    assert_eq!(op.phase(), HandoverPhase::Offering);
    // The robot is at q_ready, ~0.2 m from the hand: nothing between the fingers.
    assert!(robot.object_between_fingers().is_none());
    robot.set_state(&ik_tcp(&cfg.p_h, robot.q()), &Joints::zeros());
    op.interact(&mut robot);
    assert_eq!(robot.object_between_fingers(), Some(&cfg.objects[0]));
    // Moving away takes it back out.
    robot.set_state(&Joints::from_column_slice(&Q_READY), &Joints::zeros());
    op.interact(&mut robot);
    assert!(robot.object_between_fingers().is_none());
}

fn start_pose() -> Isometry3<f64> {
    // A tool pointing down (roll 180°) at a Sawyer-like start.
    Isometry3::from_parts(
        Translation3::new(0.45, 0.16, 0.22),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_axis_angle(
            &Vector3::x_axis(),
            std::f64::consts::PI,
        )),
    )
}

#[test]
fn transport_spring_wrench_follows_eq_32() {
    let cfg = TransportConfig {
        tremor_position: 0.0,
        ..TransportConfig::default()
    };
    let p0 = start_pose();
    let op = TransportOperator::new(cfg.clone(), 5, &p0);
    assert!(
        op.wrench_at(&p0).amax() < 1e-12,
        "no deformation at the start"
    );
    // Tool displaced 1 cm along base +x: the hand pulls it back with 300 N/m · 1 cm = 3 N,
    // along sensor x (sensor x = base x for roll 180°).
    let moved = Isometry3::from_parts(Translation3::new(0.46, 0.16, 0.22), p0.rotation);
    let w = op.wrench_at(&moved);
    assert!((w[0] - -3.0).abs() < 1e-9, "{w}");
    assert!(w[1].abs() < 1e-9 && w[2].abs() < 1e-9);
    // The grip offset (0, 0, 0.05) gives the lever torque r × F about the sensor origin.
    assert!((w[4] - 0.05 * -3.0).abs() < 1e-9, "{w}");
    // Tool twisted by 0.1 rad about base z: a torsional spring of 2 N·m/rad twists it back.
    let twisted = Isometry3::from_parts(
        p0.translation,
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.1) * p0.rotation,
    );
    let w = op.wrench_at(&twisted);
    // Base +z is sensor −z here: restoring the base twist is +0.2 N·m about sensor z.
    assert!((w[5] - 0.2).abs() < 1e-9, "{w}");
    assert!(w.fixed_rows::<3>(0).norm() < 1e-9);
}

#[test]
fn transport_path_covers_the_paper_area_and_the_hand_lets_go() {
    let cfg = TransportConfig::default();
    let p0 = start_pose();
    let mut op = TransportOperator::new(cfg.clone(), 11, &p0);
    let grip = cfg.grip_offset;
    // A perfectly compliant tool that follows the hand (the spring stays relaxed).
    let mut pose = p0;
    let dt = 0.01;
    let (mut lo, mut hi) = (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN));
    let (mut yaw_max, mut yaw_min) = (0.0f64, 0.0f64);
    let mut let_go_at = None;
    let mut max_force: f64 = 0.0;
    for k in 0..13000 {
        let s = op.step(dt, &pose);
        max_force = max_force.max(s.wrench.fixed_rows::<3>(0).norm());
        lo = lo.inf(&s.hand_position);
        hi = hi.sup(&s.hand_position);
        yaw_max = yaw_max.max(s.hand_yaw);
        yaw_min = yaw_min.min(s.hand_yaw);
        if !s.holding && let_go_at.is_none() {
            let_go_at = Some(k as f64 * dt);
            assert_eq!(s.wrench, Wrench::zeros());
        }
        // Next tool pose: the hand's pose (grip point on the hand, twisted by its yaw).
        let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), s.hand_yaw) * p0.rotation;
        let origin = s.hand_position - (rot * grip);
        pose = Isometry3::from_parts(Translation3::from(origin), rot);
    }
    let span = hi - lo;
    assert!(
        (span.x - 1.0).abs() < 0.01 && (span.y - 1.0).abs() < 0.01,
        "span {span}"
    );
    assert!((span.z - 0.25).abs() < 0.01, "span {span}");
    assert!(
        yaw_max > 0.45 && yaw_min < -0.25,
        "yaw twist {yaw_min}..{yaw_max}"
    );
    // A follower one step behind feels only a small force and never makes the hand wait.
    assert!(max_force < 3.0, "max force {max_force}");
    let t = let_go_at.expect("the hand lets go");
    assert!((t - 122.0).abs() < 0.05, "let go at {t}");
}

#[test]
fn transport_hand_waits_for_a_stuck_tool() {
    let p0 = start_pose();
    let mut op = TransportOperator::new(TransportConfig::default(), 2, &p0);
    let mut last = None;
    for _ in 0..6000 {
        last = Some(op.step(0.01, &p0));
    }
    let s = last.unwrap();
    // The tool never moves: the pull grows to the patience force, then the path clock stops.
    let f = s.wrench.fixed_rows::<3>(0).norm();
    assert!(f > 15.0 && f < 21.0, "force {f}");
    assert!(s.path_time < 15.0, "path time {}", s.path_time);
    assert!(s.holding);
}

#[test]
fn sensor_model_filters_at_73_hz_and_is_seeded() {
    let mut quiet = SensorModel::new(1);
    quiet.noise_std = Wrench::zeros();
    let zero = Wrench::zeros();
    let step = Wrench::new(1.0, 0.0, 0.0, 0.0, 0.0, -0.5);
    quiet.sample(&zero, 0.001);
    let a = 1.0 - (-std::f64::consts::TAU * 73.0 * 0.001f64).exp();
    let mut expected = 0.0;
    for _ in 0..10 {
        let y = quiet.sample(&step, 0.001);
        expected += (1.0 - expected) * a;
        assert!((y[0] - expected).abs() < 1e-12);
        assert!((y[5] - -0.5 * expected).abs() < 1e-12);
    }
    // Time constant 1/(2π·73) ≈ 2.18 ms: after 10 ms the step is 99 % through.
    assert!(expected > 0.98);

    // Noise: unfiltered (huge cut-off) the standard deviation is the configured one.
    let mut noisy = SensorModel::new(42);
    noisy.cutoff_hz = 1e12;
    let n = 20000;
    let (mut sum, mut sum2) = (0.0, 0.0);
    for _ in 0..n {
        let y = noisy.sample(&zero, 0.001)[0];
        sum += y;
        sum2 += y * y;
    }
    let std = (sum2 / n as f64 - (sum / n as f64).powi(2)).sqrt();
    assert!((std - 0.02).abs() < 0.001, "std {std}");
    // Filtered at 73 Hz and sampled at 1 kHz, the noise shrinks.
    let mut filtered = SensorModel::new(42);
    let mut s2 = 0.0;
    for _ in 0..n {
        s2 += filtered.sample(&zero, 0.001)[0].powi(2);
    }
    assert!((s2 / n as f64).sqrt() < 0.015);

    // Same seed, same stream; another seed, another stream.
    let mut a1 = SensorModel::new(9);
    let mut a2 = SensorModel::new(9);
    let mut b = SensorModel::new(10);
    let (x1, x2, y) = (
        a1.sample(&step, 0.001),
        a2.sample(&step, 0.001),
        b.sample(&step, 0.001),
    );
    assert_eq!(x1, x2);
    assert_ne!(x1, y);
}

#[test]
fn an_admittance_controlled_sawyer_is_guided_along_the_whole_path() {
    use controllers::handover::pinv_apply;
    use hil_tests::world::sawyer::{SawyerWorld, SawyerWorldConfig, ToolLoad};

    // Sensor 2 cm above right_hand; 0.3 kg tray on it. The controller subtracts the known load
    // wrench (as a bias-zeroed sensor would) and moves the tool along the measured force.
    let hand_to_sensor = Isometry3::translation(0.0, 0.0, 0.02);
    let mut robot = SawyerWorld::new(SawyerWorldConfig::default());
    robot.set_tool_load(Some(ToolLoad::point(0.3, Vector3::new(0.0, 0.0, 0.05))));
    let (p0, _, _) = robot.tool_kinematics(&hand_to_sensor);
    let mut op = TransportOperator::new(TransportConfig::default(), 21, &p0);
    let mut sensor = SensorModel::new(21);
    let tare = robot.load_wrench_in(&hand_to_sensor);
    let dt = 0.01;
    let mut max_force: f64 = 0.0;
    let mut let_go = None;
    for k in 0..13000 {
        let (pose, jb, _) = robot.tool_kinematics(&hand_to_sensor);
        let s = op.step(dt, &pose);
        let measured = sensor.sample(&(s.wrench + robot.load_wrench_in(&hand_to_sensor)), dt);
        let f = measured - tare;
        max_force = max_force.max(s.wrench.fixed_rows::<3>(0).norm());
        if !s.holding && let_go.is_none() {
            let_go = Some(k as f64 * dt);
        }
        // Admittance: 0.05 (m/s)/N, 0.5 (rad/s)/(N·m) about the sensor z; roll and pitch held.
        let v = pose.rotation * (Vector3::new(f[0], f[1], f[2]) * 0.05);
        let r_err = (pose.rotation * p0.rotation.inverse()).scaled_axis();
        let w_z = pose.rotation * Vector3::new(0.0, 0.0, f[5] * 0.5);
        let omega =
            Vector3::new(-2.0 * r_err.x, -2.0 * r_err.y, 0.0) + Vector3::new(0.0, 0.0, w_z.z);
        let twist = nalgebra::Vector6::new(v.x, v.y, v.z, omega.x, omega.y, omega.z);
        let dq = pinv_apply(&jb, &twist, 0.01).unwrap();
        assert!(robot.command_velocity(&dq));
        robot.step(dt);
    }
    let t = let_go.expect("the hand reached the end of the path and let go");
    println!("transport: let go at {t:.2} s, peak spring force {max_force:.2} N");
    assert!(t < 122.5, "the hand never had to wait: let go at {t}");
    assert!(max_force < 5.0, "peak force {max_force}");
    let (end, _, _) = robot.tool_kinematics(&hand_to_sensor);
    assert!(
        (end.translation.vector - p0.translation.vector).norm() < 0.02,
        "back at the start"
    );
}
