//! Paper B's world as the real experiment had it (issue 14 item 5): the Sawyer velocity loop's
//! imperfections and d_c of eq. (4), the tool load's inertia, the human-arm operator, and
//! experiment 2's path (item 6); closed in process with `closed_loop_transport`.

use controllers::model::{Joints, rpy_from_rotation, sawyer};
use controllers::transport::TransportParams;
use hil_tests::closed_loop_transport::{ClosedLoopConfig, run};
use hil_tests::plug::{OperatorProfile, TransportWorldConfig};
use hil_tests::world::sawyer::{SawyerWorld, SawyerWorldConfig, ServoImperfections, ToolLoad};
use nalgebra::Isometry3;

fn lab_world(seed: u64) -> SawyerWorld {
    let mut w = SawyerWorld::new(SawyerWorldConfig {
        imperfections: ServoImperfections::lab(seed),
        inertial_load_wrench: true,
        ..SawyerWorldConfig::default()
    });
    w.set_tool_load(Some(ToolLoad::paper_b_tool()));
    w
}

fn drive(w: &mut SawyerWorld, seconds: f64) -> (Vec<Joints>, f64) {
    let mut qs = Vec::new();
    let mut max_dc = 0.0f64;
    for k in 0..(seconds / 0.001) as usize {
        let t = k as f64 * 0.001;
        // A command that changes every 20 ms, as the transport controller's does.
        let step = (t / 0.02).floor() * 0.02;
        let v = Joints::from_fn(|i, _| 0.2 * (1.3 * step + i as f64).sin());
        w.command_velocity(&v);
        w.step(0.001);
        max_dc = max_dc.max(w.disturbance().amax());
        qs.push(*w.q());
    }
    (qs, max_dc)
}

#[test]
fn the_joint_disturbance_is_bounded_seeded_and_deterministic() {
    let (a, max_a) = drive(&mut lab_world(3), 3.0);
    let (b, _) = drive(&mut lab_world(3), 3.0);
    let (c, _) = drive(&mut lab_world(4), 3.0);
    let (ideal, _) = drive(&mut SawyerWorld::new(SawyerWorldConfig::default()), 3.0);
    assert_eq!(a, b, "same seed, same trajectory, bit for bit");
    assert_ne!(a, c, "another seed draws another servo");
    let bound = ServoImperfections::lab(3).max_accel;
    println!("largest |d_c| {max_a:.3} rad/s² (bound {bound})");
    assert!(max_a <= bound, "d_c {max_a} beyond its bound {bound}");
    assert!(max_a > 0.01, "no disturbance at all");
    // The imperfect servo tracks the same commands, a few per cent off the ideal lag.
    let drift = (a.last().unwrap() - ideal.last().unwrap()).amax();
    let travel = (ideal.last().unwrap() - ideal[0]).amax();
    println!("end-point difference to the ideal lag {drift:.4} rad over {travel:.3} rad");
    assert!(drift > 1e-5 && drift < 0.1 * travel.max(0.05));
}

#[test]
fn the_dead_time_delays_a_velocity_step() {
    let mut w = SawyerWorld::new(SawyerWorldConfig {
        imperfections: ServoImperfections {
            dead_time: 0.005,
            ..ServoImperfections::default()
        },
        ..SawyerWorldConfig::default()
    });
    w.command_velocity(&Joints::from_element(0.1));
    for _ in 0..4 {
        w.step(0.001);
    }
    assert_eq!(w.dq().amax(), 0.0, "moved before the 5 ms dead time");
    for _ in 0..3 {
        w.command_velocity(&Joints::from_element(0.1));
        w.step(0.001);
    }
    assert!(w.dq().amin() > 0.0, "did not move after the dead time");
}

#[test]
fn the_sensor_reads_the_tool_load_s_inertia() {
    let hand_to_sensor = Isometry3::identity();
    let mut w = lab_world(1);
    let m = ToolLoad::paper_b_tool().mass;
    // At rest: the weight only.
    w.step(0.001);
    let rest = w.load_wrench_in(&hand_to_sensor);
    assert!((rest.fixed_rows::<3>(0).norm() - m * 9.81).abs() < 0.01 * m * 9.81);
    // Accelerating hard (a step of 0.5 rad/s on the shoulder through the 30 Hz lag): the
    // reading departs from the weight by m·a.
    let mut worst = 0.0f64;
    for _ in 0..30 {
        w.command_velocity(&Joints::from_column_slice(&[
            0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        ]));
        w.step(0.001);
        let f = w
            .load_wrench_in(&hand_to_sensor)
            .fixed_rows::<3>(0)
            .into_owned();
        worst = worst.max(
            (f.norm() - m * 9.81)
                .abs()
                .max((f - rest.fixed_rows::<3>(0)).norm()),
        );
    }
    println!("inertial force on the sensor during the step: up to {worst:.3} N");
    assert!(worst > 0.05, "the load's inertia is not read");
    assert!(worst < m * 50.0, "implausible {worst} N");
    // Without `inertial_load_wrench` (the default world): the weight only, as before.
    let mut g = SawyerWorld::new(SawyerWorldConfig::default());
    g.set_tool_load(Some(ToolLoad::paper_b_tool()));
    for _ in 0..30 {
        g.command_velocity(&Joints::from_column_slice(&[
            0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        ]));
        g.step(0.001);
    }
    let f = g.load_wrench_in(&hand_to_sensor).fixed_rows::<3>(0).norm();
    assert!((f - m * 9.81).abs() < 1e-9);
}

fn short_run(
    experiment: u8,
    profile: OperatorProfile,
    seconds: f64,
    seed: u64,
) -> hil_tests::closed_loop_transport::ClosedLoopReport {
    let params = if experiment == 1 {
        TransportParams::experiment1()
    } else {
        TransportParams::experiment2()
    };
    let mut w = TransportWorldConfig::for_experiment(&params, experiment, profile).unwrap();
    w.reseed(seed);
    let k = seconds / w.operator.duration;
    for p in &mut w.operator.waypoints {
        p.pause *= k;
    }
    w.operator.duration = seconds;
    let mut cfg = ClosedLoopConfig::new(w, params);
    cfg.max_seconds = seconds + 20.0;
    run(&cfg)
}

#[test]
fn the_human_arm_pushes_above_f_l0_and_the_gentle_hand_rarely_does() {
    let paper = short_run(1, OperatorProfile::Paper, 40.0, 5);
    let gentle = short_run(1, OperatorProfile::Gentle, 40.0, 5);
    for (name, r) in [("paper", &paper), ("gentle", &gentle)] {
        println!(
            "{name}: level 2 active {:.0} % (force {:.0} %), F_l median {:.2} N p95 {:.2} N, W̄2l {:.2} → {:.2}, level 1 {:.0} %, max roll/pitch {:.3}/{:.3}° (true)",
            100.0 * r.level2_active,
            100.0 * r.level2_active_each[0],
            r.force_median,
            r.force_p95,
            r.w2bar_start[0],
            r.w2bar_end[0],
            100.0 * r.level1_active,
            r.max_dev_true_deg[0],
            r.max_dev_true_deg[1],
        );
    }
    assert!(paper.let_go && gentle.let_go);
    // Paper B §8.3: Level 2 active ≈ 65 % of the time, W̄₂ rising (Fig. 11).
    assert!(
        paper.level2_active_each[0] > 0.5,
        "the arm does not keep F_l above F_l0"
    );
    assert!(
        paper.force_p95 > 2.0,
        "the arm never pushes past F_l0 = 2 N"
    );
    assert!(
        paper.w2bar_end[0] > paper.w2bar_start[0],
        "W̄2l does not rise"
    );
    assert!(gentle.level2_active_each[0] < paper.level2_active_each[0]);
}

#[test]
fn experiment_2_walks_the_paper_s_extent_within_reach() {
    let r = short_run(2, OperatorProfile::Gentle, 120.0, 1);
    println!(
        "experiment 2 extent {:.2} / {:.2} / {:.2} m (paper ≈ 0.5 / 1.1 / 0.55), joint margin {:.2} rad, max |γ−γ_ref| {:.3}°",
        r.extent[0], r.extent[1], r.extent[2], r.joint_margin, r.max_dev_true_deg[2]
    );
    assert!(r.let_go);
    for (got, want) in r.extent.iter().zip([0.5, 1.1, 0.55]) {
        assert!(
            (got - want).abs() < 0.06,
            "extent {got} m against the paper's {want} m"
        );
    }
    assert!(
        r.joint_margin > 0.1,
        "a joint within {} rad of its limit",
        r.joint_margin
    );
}

#[test]
fn experiment_2_s_yaw_reference_turns_the_tool_from_q0_by_90_degrees() {
    // Paper B §8.2 vi q0 in the frame the project uses (base, right_hand, R = Rz Ry Rx).
    let p = TransportParams::experiment2();
    let q0 = Joints::from(p.q0);
    let rpy0 = rpy_from_rotation(
        sawyer::forward_kinematics(&q0)
            .rotation
            .to_rotation_matrix()
            .matrix(),
    );
    println!(
        "q0: roll {:.2}°, pitch {:.2}°, yaw {:.2}°",
        rpy0.x.to_degrees(),
        rpy0.y.to_degrees(),
        rpy0.z.to_degrees()
    );
    assert!(
        (rpy0.z.to_degrees() - 89.7).abs() < 0.5,
        "q0's yaw {}°",
        rpy0.z.to_degrees()
    );
    // γ_ref = 0: the world starts turned by ≈ 90° about z (§8.2 vii: "initialized in the
    // allowed region"), with the same tool position.
    let w = TransportWorldConfig::for_experiment(&p, 2, OperatorProfile::Paper).unwrap();
    let pose = sawyer::forward_kinematics(&w.sawyer.q0);
    let rpy = rpy_from_rotation(pose.rotation.to_rotation_matrix().matrix());
    assert!(rpy.z.abs() < 1e-6);
    let moved =
        (pose.translation.vector - sawyer::forward_kinematics(&q0).translation.vector).norm();
    assert!(moved < 1e-5, "the start moved the tool by {moved} m");
    let dj = (w.sawyer.q0 - q0).map(f64::to_degrees);
    println!("experiment 2 start − q0 (deg): {:.1?}", dj.as_slice());
}

#[test]
fn the_closed_loop_is_deterministic() {
    let a = short_run(1, OperatorProfile::Paper, 12.0, 9);
    let b = short_run(1, OperatorProfile::Paper, 12.0, 9);
    assert_eq!(a, b);
}
