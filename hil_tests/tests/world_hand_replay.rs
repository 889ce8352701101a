//! The handover operator replaying a recorded hand orientation (`world::hand_replay`): the
//! world's hand is R_calib · R(t₀)ᵀ R(t₀ + τ) at script time τ, between samples on the arc
//! from one to the next, its angular rate integrates to that orientation, the hand MTw senses
//! the same relative rotation, positions and phases keep the script, and after the last
//! sample the hand holds it.

use std::sync::{Arc, Mutex};

use drivers::franka::gripper_sim::{HandConfig, HandSim};
use drivers::franka::physics::FrankaPhysics;
use drivers::xsens::quat;
use hil_tests::plug::{HandoverWorldConfig, SharedHandoverWorld};
use hil_tests::world::hand_replay::HandOrientationReplay;
use hil_tests::world::panda::Q_READY;
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

const RATE_HZ: f64 = 100.0;
const RECORDED_S: f64 = 6.0;

/// A recorded MTw: an arbitrary absolute start (heading and tilt), a clock that starts at
/// 12.34 s, and a turn about a changing axis of up to ≈ 2.4 rad/s.
fn recording() -> Vec<(f64, [f64; 4])> {
    let start = UnitQuaternion::from_euler_angles(0.2, -0.35, 2.0);
    let n = (RECORDED_S * RATE_HZ) as usize;
    (0..=n)
        .map(|k| {
            let tau = k as f64 / RATE_HZ;
            let w = std::f64::consts::TAU;
            let motion = UnitQuaternion::from_euler_angles(
                0.6 * (w * 0.5 * tau).sin(),
                0.4 * (w * 0.3 * tau).sin(),
                0.8 * (w * 0.2 * tau).sin(),
            );
            let q = start * motion;
            (12.34 + tau, [q.w, q.i, q.j, q.k])
        })
        .collect()
}

fn unit(q: &[f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
}

/// The rotation angle between two rotation matrices, precise near zero (atan2 of the skew
/// part and the trace, not acos of the trace alone).
fn angle(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let d = a.transpose() * b;
    let s = 0.5
        * Vector3::new(
            d[(2, 1)] - d[(1, 2)],
            d[(0, 2)] - d[(2, 0)],
            d[(1, 0)] - d[(0, 1)],
        )
        .norm();
    s.atan2((d.trace() - 1.0) / 2.0)
}

fn world(replay: Option<Arc<HandOrientationReplay>>) -> SharedHandoverWorld {
    let mut cfg = HandoverWorldConfig::default();
    cfg.operator.hand_orientation = replay;
    let w = SharedHandoverWorld::new(cfg);
    let hand = Arc::new(Mutex::new(HandSim::new(HandConfig::default())));
    w.lock().set_fingers(Box::new(hand));
    let mut phys = w.clone();
    phys.reset(Q_READY);
    w
}

/// One 1 ms physics tick with a small commanded torque (it starts the script).
fn tick(w: &SharedHandoverWorld) {
    let mut phys = w.clone();
    let mut tau = phys.gravity_compensation();
    tau[6] += 1e-3;
    FrankaPhysics::step(&mut phys, &tau, 1e-3);
}

#[test]
fn the_world_hand_follows_the_recording_and_holds_its_last_sample() {
    let samples = recording();
    let replay = Arc::new(HandOrientationReplay::from_samples(&samples).unwrap());
    assert_eq!(replay.len(), samples.len());
    let q0_inv = unit(&samples[0].1).inverse();
    // The truth of the alignment, from the samples themselves: R(t₀)ᵀ R(t_k).
    let rel: Vec<Matrix3<f64>> = samples
        .iter()
        .map(|(_, q)| (q0_inv * unit(q)).to_rotation_matrix().into_inner())
        .collect();
    let w = world(Some(Arc::clone(&replay)));
    let scripted = world(None);
    let r_calib = w.lock().config().operator.r_calib;
    let mtw_calibration = w.hand_mtw().sample(0.0).orientation;

    // Bound of the rate integration (ours): a step that straddles a sample boundary in float
    // arithmetic takes the neighbouring segment's rate for ≤ 1 ms, so the integral may drift
    // by at most Σ‖ω_{k+1} − ω_k‖ · 1 ms over the recording.
    let rates: Vec<Vector3<f64>> = (1..samples.len())
        .map(|k| replay.at(k as f64 / RATE_HZ - 0.5 / RATE_HZ).1)
        .collect();
    let integration_bound: f64 = rates.windows(2).map(|r| (r[1] - r[0]).norm() * 1e-3).sum();

    let (mut at_samples, mut between) = (0usize, 0usize);
    let (mut worst_at_sample, mut worst_between_margin) = (0.0f64, f64::INFINITY);
    let mut integrated: Option<UnitQuaternion<f64>> = None;
    let mut prev_rate = Vector3::zeros();
    let mut max_rate = 0.0f64;
    for _ in 0..9000 {
        tick(&w);
        tick(&scripted);
        let (h, started) = {
            let g = w.lock();
            (
                g.hand().clone(),
                g.script_start().is_some_and(|s| g.time() >= s),
            )
        };
        let s = scripted.lock().hand().clone();
        // Positions and phases keep the script.
        assert_eq!(h.position, s.position);
        assert_eq!(h.phase, s.phase);
        if !started {
            assert!(angle(&h.orientation, &r_calib) < 1e-12, "calibration pose");
            continue;
        }
        let rel_world = r_calib.transpose() * h.orientation;
        // The rate integrated from the script's start: what the MTw's gyroscopes integrate.
        let q_rel = UnitQuaternion::from_matrix(&rel_world);
        let int = integrated.get_or_insert(q_rel);
        *int *= UnitQuaternion::from_scaled_axis(prev_rate * 1e-3);
        prev_rate = h.angular_rate;
        max_rate = max_rate.max(h.angular_rate.norm());
        let tau = h.time;
        if tau >= RECORDED_S {
            continue;
        }
        let k = (tau * RATE_HZ + 1e-6).floor() as usize;
        let off = tau * RATE_HZ - k as f64;
        if off.abs() < 1e-6 {
            at_samples += 1;
            worst_at_sample = worst_at_sample.max(angle(&rel_world, &rel[k]));
        } else {
            // On the arc from sample k to k + 1: no farther from k than k + 1 is.
            between += 1;
            let arc = angle(&rel[k], &rel[k + 1]);
            worst_between_margin = worst_between_margin.min(arc - angle(&rel_world, &rel[k]));
        }
    }
    println!(
        "{at_samples} steps on samples (worst {worst_at_sample:.2e} rad), {between} between \
         (smallest margin {worst_between_margin:.2e} rad), peak rate {max_rate:.2} rad/s"
    );
    assert!(
        at_samples >= 590 && between >= 5000,
        "{at_samples} {between}"
    );
    assert!(worst_at_sample < 1e-9, "{worst_at_sample}");
    assert!(worst_between_margin > -1e-9, "{worst_between_margin}");
    assert!(max_rate > 1.0, "the recording moves the hand: {max_rate}");

    // After the recording: the last sample, at rest, for the remaining 2.5 s.
    let g = w.lock();
    let h = g.hand();
    assert!(h.time > RECORDED_S + 2.0, "{}", h.time);
    let last = rel.last().unwrap();
    assert!(angle(&(r_calib.transpose() * h.orientation), last) < 1e-9);
    assert_eq!(h.angular_rate, Vector3::zeros());
    let int = integrated.unwrap().to_rotation_matrix().into_inner();
    let drift = angle(&int, last);
    println!("rate integral vs orientation: {drift:.2e} rad (bound {integration_bound:.2e})");
    assert!(
        drift <= integration_bound + 1e-9,
        "{drift} > {integration_bound}"
    );
    // The hand MTw senses the same rotation relative to its calibration sample.
    drop(g);
    let now = w.hand_mtw().sample(9.0).orientation;
    let sensed = quat::mul(quat::conj(mtw_calibration), now);
    let sensed = unit(&sensed).to_rotation_matrix().into_inner();
    assert!(angle(&sensed, last) < 1e-9, "{}", angle(&sensed, last));
}
