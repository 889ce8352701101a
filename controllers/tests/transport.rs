//! Paper B §4/§7: the four-level transport controller.

use controllers::model::{Joints, sawyer};
use controllers::transport::{
    TransportController, TransportInput, TransportOutput, TransportParams,
};
use nalgebra::{Matrix3, Vector3};

const DEG: f64 = 180.0 / std::f64::consts::PI;

fn q0() -> Joints {
    Joints::from(TransportParams::default().q0)
}

fn input(q: Joints, dq: Joints, wrench: [f64; 6]) -> TransportInput {
    TransportInput {
        dt: 0.02,
        q,
        dq,
        wrench,
        wrench_seq: None,
    }
}

/// Wrapped distance of an angle from a reference (rad).
fn dev(a: f64, r: f64) -> f64 {
    let d = (a - r).rem_euclid(std::f64::consts::TAU);
    if d > std::f64::consts::PI {
        std::f64::consts::TAU - d
    } else {
        d
    }
}

#[test]
fn at_home_at_rest_without_force_nothing_moves() {
    let mut c = TransportController::new(TransportParams::default());
    let out = c.step(&input(q0(), Joints::zeros(), [0.0; 6]));
    let d = &out.diagnostics;
    // q0 of §8.2 is inside the experiment-1 region: roll ≈ 180°, pitch ≈ 0.
    assert!(
        dev(d.rpy[0], std::f64::consts::PI) * DEG < 0.2,
        "roll {}",
        d.rpy[0] * DEG
    );
    assert!(d.rpy[1].abs() * DEG < 0.2, "pitch {}", d.rpy[1] * DEG);
    assert_eq!(d.active1, [false; 3]);
    assert_eq!(d.active2, [false; 2]);
    assert!(
        d.phi2[0] == -2.0 && d.phi2[1] == -0.2,
        "φ₂ = −thresholds: {:?}",
        d.phi2
    );
    assert_eq!(out.ddq_command, Joints::zeros());
    assert_eq!(out.dq_command, Joints::zeros());
}

#[test]
fn level2_force_above_threshold_accelerates_the_tool_along_the_operator_force() {
    let p = TransportParams::default();
    let mut c = TransportController::new(p);
    // The operator pushes the tool with 5 N along tool +y (sensor = tool frame, ATI sign).
    let out = c.step(&input(
        q0(),
        Joints::zeros(),
        [0.0, 5.0, 0.0, 0.0, 0.0, 0.0],
    ));
    let d = &out.diagnostics;
    assert_eq!(d.active2, [true, false]);
    assert_eq!(d.force[1], -5.0, "paper F = −(force applied to the tool)");
    assert!(
        (d.phi2[0] - 3.0).abs() < 1e-12,
        "first step: Ḟ = 0, φ = F_l − F_l0"
    );
    // A₂ q̈ = b₂ (eq. 38) holds for the level-2 row: K₂ F̄ᵀ J_n,lin q̈ = −W̄₂ u₂⁺.
    let jn = sawyer::jacobian_tool(&q0());
    let acc_tool = jn * out.ddq_command;
    let f_bar = Vector3::new(0.0, -1.0, 0.0);
    let lhs = p.k2[0] * f_bar.dot(&acc_tool.fixed_rows::<3>(0));
    assert!((lhs + p.w2bar[0] * p.u2_plus).abs() < 1e-9, "lhs {lhs}");
    // So the tool accelerates along the operator's push (+y tool), at W̄₂ u₂⁺ / K₂ = 5 m/s².
    assert!((acc_tool[1] - 5.0).abs() < 1e-6, "a_y = {}", acc_tool[1]);
    assert!(
        d.level_ddq[1].iter().any(|x| x.abs() > 0.1),
        "level 2 contributes"
    );
    assert!(d.level_ddq[0].iter().all(|x| *x == 0.0), "level 1 inactive");
}

#[test]
fn level2_torque_constraint_turns_the_tool_about_its_z_axis() {
    let mut c = TransportController::new(TransportParams::default());
    let out = c.step(&input(
        q0(),
        Joints::zeros(),
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.5],
    ));
    assert_eq!(out.diagnostics.active2, [false, true]);
    let w = sawyer::jacobian_tool(&q0()) * out.ddq_command;
    // Eq. (38) row 2: K₂γ sign(F_γ) ω̇_z = −W̄₂γ u₂⁺ with F_γ = −0.5: ω̇_z = 4·0.05/0.05 = 4.
    assert!((w[5] - 4.0).abs() < 1e-6, "ω̇_z = {}", w[5]);
    // Experiment 2 switches the torque constraint off.
    let mut c2 = TransportController::new(TransportParams::experiment2());
    let out2 = c2.step(&input(
        q0(),
        Joints::zeros(),
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.5],
    ));
    assert_eq!(out2.diagnostics.active2, [false, false]);
}

#[test]
fn level1_activates_when_roll_rate_heads_out_of_the_band() {
    let p = TransportParams::default();
    // Find the joint that rolls the tool most at q0 (ṗ = J q̇ row α̇, pseudo-code line 3).
    let mut best = (0, 0.0_f64);
    for j in 0..7 {
        let mut dq = Joints::zeros();
        dq[j] = 1.0;
        let rate = TransportController::new(p)
            .step(&input(q0(), dq, [0.0; 6]))
            .diagnostics
            .pose_rate[3];
        if rate.abs() > best.1.abs() {
            best = (j, rate);
        }
    }
    let (joint, rate) = best;
    assert!(rate.abs() > 0.5, "some joint rolls the tool: {best:?}");
    // Move that joint until roll is 0.9° from 180° on the side where the rate points outward.
    let mut q = q0();
    let mut c = TransportController::new(p);
    let mut k = 0;
    let err = |c: &mut TransportController, q: Joints| {
        let r = c.step(&input(q, Joints::zeros(), [0.0; 6])).diagnostics.rpy[0];
        (r - std::f64::consts::PI + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI
    };
    let e0 = err(&mut c, q);
    let dir = if e0 < 0.0 { -1.0 } else { 1.0 } * rate.signum();
    while err(&mut c, q).abs() * DEG < 0.9 && k < 10_000 {
        q[joint] += 1e-5 * dir;
        k += 1;
    }
    assert!(k < 10_000);
    let e = err(&mut c, q);
    assert!(
        e.abs() * DEG > 0.85 && e.abs() * DEG < 1.0,
        "roll error {}°",
        e * DEG
    );
    let mut dq = Joints::zeros();
    dq[joint] = 0.5 * e.signum() * rate.signum(); // rolling further outward
    let mut c = TransportController::new(p);
    let out = c.step(&input(q, dq, [0.0; 6]));
    let d = &out.diagnostics;
    assert!(d.active1[0], "roll constraint active: φ₁ = {:?}", d.phi1);
    assert!(
        d.phi1[0] > 0.0 && d.sigma1[0] < 0.0,
        "active through the K₁σ̇ term (eq. 19)"
    );
    // Eq. (30) row 1: K₁ sign(e) α̈ = −W₁ u₁⁺ with α̈ from the analytic-Jacobian roll row.
    let before = Joints::from(d.level_ddq[0]);
    assert!(before.norm() > 0.0, "level 1 contributes");
    // Its roll acceleration opposes the outward motion.
    let mut probe = TransportController::new(p);
    let roll_acc = probe
        .step(&input(q, before, [0.0; 6]))
        .diagnostics
        .pose_rate[3];
    assert!(
        roll_acc * e.signum() < 0.0,
        "decelerates the roll: {roll_acc}"
    );
    assert!((p.k1[0] * e.signum() * roll_acc + p.w1[0] * p.u1_plus).abs() < 1e-9);
}

/// Kinematic plant + spring-coupled operator hand (paper B eq. 32): the hand moves along a
/// path; the wrist sensor reads K_s (p_hand − p_tool) (force applied to the tool) in tool axes;
/// q integrates q̇_c exactly. Returns (max roll dev°, max pitch dev°, final distance, travel).
fn guided_run(
    params: TransportParams,
    seconds: f64,
    yaw_torque: f64,
    disturbance: f64,
) -> (f64, f64, f64, f64, f64) {
    let ks = 300.0;
    let dt = params.ts;
    let mut c = TransportController::new(params);
    let mut q = q0();
    let mut dq = Joints::zeros();
    let start = sawyer::forward_kinematics(&q).translation.vector;
    let mut max_roll: f64 = 0.0;
    let mut max_pitch: f64 = 0.0;
    let mut active2 = 0;
    let steps = (seconds / dt) as usize;
    let mut last = start;
    let mut hand = start;
    for k in 0..steps {
        let t = k as f64 * dt;
        // Hand path: a smooth 0.3 m move in x, 0.2 m in y and −0.1 m in z over the first 2/3.
        let s = (t / (seconds * 2.0 / 3.0)).min(1.0);
        let blend = 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
        hand = start + Vector3::new(0.3, 0.2, -0.1) * blend;
        let pose = sawyer::forward_kinematics(&q);
        let r: Matrix3<f64> = *pose.rotation.to_rotation_matrix().matrix();
        let f_base = (hand - pose.translation.vector) * ks;
        let f_tool = r.transpose() * f_base;
        let tz = if t < 1.0 { yaw_torque } else { 0.0 };
        let out: TransportOutput =
            c.step(&input(q, dq, [f_tool.x, f_tool.y, f_tool.z, 0.0, 0.0, tz]));
        let d = &out.diagnostics;
        max_roll = max_roll.max(dev(d.rpy[0], params.roll.reference) * DEG);
        max_pitch = max_pitch.max(dev(d.rpy[1], params.pitch.reference) * DEG);
        if d.active2[0] {
            active2 += 1;
        }
        // Eq. (4): the low-level joint controllers track q̇_c up to a disturbance d_c.
        dq = out.dq_command;
        dq[4] += disturbance * (1.3 * t).sin();
        dq[5] += disturbance * (0.9 * t).cos();
        q += dq * dt;
        last = sawyer::forward_kinematics(&q).translation.vector;
    }
    let frac2 = active2 as f64 / steps as f64;
    (
        (max_roll),
        max_pitch,
        (hand - last).norm(),
        (last - start).norm(),
        frac2,
    )
}

#[test]
fn closed_loop_tool_follows_the_operator_and_orientation_stays_in_bounds() {
    // Paper B §8.2 parameters, a kinematic plant that tracks q̇_c exactly.
    let (roll, pitch, dist, travel, frac2) = guided_run(TransportParams::default(), 12.0, 0.0, 0.0);
    assert!(roll <= 1.0 && pitch <= 1.0, "roll {roll}°, pitch {pitch}°");
    assert!(travel > 0.3, "tool travelled {travel} m");
    assert!(dist < 0.02, "tool ends {dist} m from the hand");
    assert!(
        frac2 > 0.05 && frac2 < 0.9,
        "level 2 active part of the time: {frac2}"
    );
}

#[test]
fn closed_loop_orientation_constraint_rejects_a_joint_velocity_disturbance() {
    // Low-level tracking error d_c (eq. 4) on the wrist joints. Without Level 1 the tool's
    // roll/pitch leave a ±0.5° band; with it they stay inside. The switching gain must satisfy
    // Theorem 1 (eq. 11) for this disturbance: u₁⁺ = 0.02 (the paper's 0.005 lets the angle
    // overshoot by ~0.1°, see docs/paper-b.md).
    let band = 0.5;
    let mut on = TransportParams::default();
    on.roll.max_deviation = band / DEG;
    on.pitch.max_deviation = band / DEG;
    on.u1_plus = 0.02;
    let mut off = on;
    off.roll.enabled = false;
    off.pitch.enabled = false;
    let (roll_off, pitch_off, ..) = guided_run(off, 12.0, 0.0, 0.04);
    let (roll_on, pitch_on, dist, travel, _) = guided_run(on, 12.0, 0.0, 0.04);
    assert!(
        roll_off.max(pitch_off) > band + 0.3,
        "free: {roll_off}°, {pitch_off}°"
    );
    assert!(
        roll_on <= band && pitch_on <= band,
        "constrained: {roll_on}°, {pitch_on}°"
    );
    assert!(
        travel > 0.3 && dist < 0.02,
        "still follows: travel {travel}, distance {dist}"
    );
}

#[test]
fn closed_loop_yaw_torque_turns_the_tool() {
    // Experiment 1: yaw is free at Level 1 and guided by the operator's torque at Level 2.
    let p = TransportParams::default();
    let yaw0 = TransportController::new(p)
        .step(&input(q0(), Joints::zeros(), [0.0; 6]))
        .diagnostics
        .rpy[2];
    // A torsional spring (2 N·m/rad) to a hand turned 20° about the base z axis.
    let target = yaw0 + 20f64.to_radians();
    let mut c = TransportController::new(p);
    let mut q = q0();
    let mut dq = Joints::zeros();
    let mut worst: f64 = 0.0;
    for _ in 0..400 {
        let pose = sawyer::forward_kinematics(&q);
        let r: Matrix3<f64> = *pose.rotation.to_rotation_matrix().matrix();
        let mut probe = TransportController::new(p);
        let yaw = probe.step(&input(q, dq, [0.0; 6])).diagnostics.rpy[2];
        let tau_base = Vector3::new(0.0, 0.0, 2.0 * (target - yaw));
        let tau = r.transpose() * tau_base;
        let out = c.step(&input(q, dq, [0.0, 0.0, 0.0, tau.x, tau.y, tau.z]));
        let d = out.diagnostics;
        worst = worst
            .max(dev(d.rpy[0], std::f64::consts::PI))
            .max(d.rpy[1].abs());
        dq = out.dq_command;
        q += dq * p.ts;
    }
    let yaw = TransportController::new(p)
        .step(&input(q, dq, [0.0; 6]))
        .diagnostics
        .rpy[2];
    let turned = (yaw - yaw0).to_degrees();
    // The dead band is F_γ0 / 2 N·m/rad = 5.7°.
    assert!(turned > 20.0 - 6.5 && turned < 20.5, "yaw turned {turned}°");
    assert!(
        worst.to_degrees() <= 1.0,
        "roll/pitch deviation {}°",
        worst.to_degrees()
    );
}

#[test]
fn deterministic_bit_for_bit_and_serde_round_trip() {
    let run = || {
        let mut c = TransportController::new(TransportParams::default());
        let mut q = q0();
        let mut dq = Joints::zeros();
        let mut bits = Vec::new();
        for k in 0..300 {
            let t = k as f64 * 0.02;
            let w = [
                3.0 * (t).sin(),
                4.0 * (0.7 * t).cos(),
                1.0,
                0.0,
                0.0,
                0.3 * (t).sin(),
            ];
            let out = c.step(&input(q, dq, w));
            bits.extend(out.dq_command.iter().map(|x| x.to_bits()));
            bits.extend(out.ddq_command.iter().map(|x| x.to_bits()));
            bits.extend(out.diagnostics.phi1.iter().map(|x| x.to_bits()));
            bits.extend(out.diagnostics.w2bar.iter().map(|x| x.to_bits()));
            dq = out.dq_command;
            q += dq * 0.02;
        }
        bits
    };
    assert_eq!(run(), run());
    let i = input(q0(), Joints::zeros(), [1.0, 2.0, 3.0, 0.1, 0.2, 0.3]);
    let json = serde_json::to_string(&i).unwrap();
    let back: TransportInput = serde_json::from_str(&json).unwrap();
    assert_eq!(back, i);
    let out = TransportController::new(TransportParams::default()).step(&i);
    let v: serde_json::Value = serde_json::to_value(out).unwrap();
    assert!(v["diagnostics"]["level_ddq"].as_array().unwrap().len() == 4);
    let p: TransportParams = serde_json::from_str("{}").unwrap();
    assert_eq!(p, TransportParams::default(), "serde defaults are §8.2");
    assert!((p.q0[6] - 190.22_f64.to_radians()).abs() < 1e-15);
}

#[test]
fn pose_angles_and_rates_agree_with_the_model_rpy_jacobian() {
    // Independent cross-check of pseudo-code lines 2–3 against `model::rpy_jacobian`.
    let q = Joints::from([0.3, -0.8, 0.5, 1.5, -0.7, 1.0, 0.5]);
    let dq = Joints::from([0.1, -0.2, 0.3, 0.05, -0.1, 0.2, 0.4]);
    let out = TransportController::new(TransportParams::default()).step(&input(q, dq, [0.0; 6]));
    let (pose, jb, _) = sawyer::kinematics(&q);
    let rpy = controllers::model::rpy_from_rotation(pose.rotation.to_rotation_matrix().matrix());
    let ja = controllers::model::rpy_jacobian(&jb, &rpy).unwrap();
    let rate = ja * dq;
    for i in 0..3 {
        assert!((out.diagnostics.rpy[i] - rpy[i]).abs() < 1e-12);
    }
    for i in 0..6 {
        assert!(
            (out.diagnostics.pose_rate[i] - rate[i]).abs() < 1e-12,
            "row {i}"
        );
    }
}

#[test]
fn a_step_after_missed_periods_changes_the_command_by_one_nominal_step_at_most() {
    // Guided for 2 s, then one step 8 periods late (a 160 ms stall): the integrators take one
    // T_s, so with an unchanged wrench the late step commands what an on-time step would.
    let p = TransportParams::default();
    let mut c = TransportController::new(p);
    let (mut q, mut dq) = (q0(), Joints::zeros());
    let wrench = [0.0, 3.0, -1.0, 0.0, 0.0, 0.0];
    for _ in 0..100 {
        let out = c.step(&input(q, dq, wrench));
        dq = out.dq_command;
        q += dq * p.ts;
    }
    let (mut on_time, mut late) = (c.clone(), c.clone());
    let a = on_time.step(&input(q, dq, wrench));
    let b = late.step(&TransportInput {
        dt: 8.0 * p.ts,
        ..input(q, dq, wrench)
    });
    assert_eq!(a.dq_command, b.dq_command);
    let change = (b.dq_command - dq).norm();
    let one_step = b.ddq_command.norm() * p.ts;
    assert!(
        change <= one_step + 1e-12,
        "command changed {change} rad/s, one step is {one_step}"
    );
    assert!(change > 0.0, "the controller acted");
}

#[test]
fn force_rate_after_an_input_pause_is_over_the_time_since_the_last_new_sample() {
    // Line 4 with numbered samples: the I/O paused, so step 2 sees step 1's sample again and
    // step 3 a new one. Ḟ is held on the repeat and is ΔF over the two periods since step 1's
    // sample on the new one (over one period it would be twice as large: the spike seen
    // after a 72 ms pause).
    let p = TransportParams::default();
    let mut c = TransportController::new(p);
    let (q, dq) = (q0(), Joints::zeros());
    let numbered = |wrench, seq| TransportInput {
        wrench_seq: Some(seq),
        ..input(q, dq, wrench)
    };
    let w0 = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0];
    let w1 = [0.5, 1.5, -0.5, 0.0, 0.0, 0.1];
    let w2 = [1.0, 2.5, -1.0, 0.0, 0.0, 0.2];
    let w3 = [1.2, 2.7, -1.1, 0.0, 0.0, 0.2];
    let s0 = c.step(&numbered(w0, 20)).diagnostics;
    let s1 = c.step(&numbered(w1, 40)).diagnostics;
    let s2 = c.step(&numbered(w1, 40)).diagnostics;
    let s3 = c.step(&numbered(w2, 81)).diagnostics;
    let s4 = c.step(&numbered(w2, 81)).diagnostics;
    let s5 = c.step(&numbered(w3, 82)).diagnostics;
    let rate = |a: &[f64; 6], b: &[f64; 6], dt: f64| -> Vec<f64> {
        (0..6).map(|i| (b[i] - a[i]) / dt).collect()
    };
    let close = |x: &[f64], y: &[f64]| x.iter().zip(y).all(|(a, b)| (a - b).abs() < 1e-9);
    assert!(close(&s1.force_rate, &rate(&s0.force, &s1.force, 0.02)));
    assert_eq!(s2.force_rate, s1.force_rate, "the same sample keeps Ḟ");
    assert!(
        close(&s3.force_rate, &rate(&s1.force, &s3.force, 0.04)),
        "Ḟ over the 40 ms since the last new sample: {:?}",
        s3.force_rate
    );
    assert!(s3.force_rate.iter().any(|v| v.abs() > 1.0));
    assert_eq!(s4.force_rate, s3.force_rate);
    assert!(close(&s5.force_rate, &rate(&s3.force, &s5.force, 0.04)));
    // Unnumbered, every step is a new sample: Ḟ over the step's dt as before.
    let mut u = TransportController::new(p);
    u.step(&input(q, dq, w1));
    u.step(&input(q, dq, w1));
    let d = u.step(&input(q, dq, w2)).diagnostics;
    assert!(close(&d.force_rate, &rate(&s1.force, &s3.force, 0.02)));
}
