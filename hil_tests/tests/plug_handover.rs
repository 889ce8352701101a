//! The shared handover scene: the operator's offer puts the object's width between the
//! emulated Hand's fingers, a held grasp attaches the payload (its own mass, CoM, inertia, not
//! in the robot's nominal model), an opening at the take-back place hands it back; the hand
//! MTw senses the eq. (18) angles; the scene is deterministic.

use std::sync::{Arc, Mutex};

use controllers::handover::{hand_rotation, joint_reference, pose_error};
use controllers::model::Joints;
use controllers::model::panda::{Frame, Panda};
use drivers::franka::gripper_sim::{Action, ActionOutcome, HandConfig, HandSim};
use drivers::franka::physics::FrankaPhysics;
use drivers::xsens::quat;
use hil_tests::plug::{
    HandoverWorld, HandoverWorldConfig, ObjectEventKind, SharedHandoverWorld, tcp_position,
};
use hil_tests::world::operator::HandoverPhase;
use hil_tests::world::panda::{GraspObject, Q_READY, payload_gravity_torque};

/// A small commanded torque on top of the robot's compensation: starts the operator's script.
fn motor_torque(w: &HandoverWorld) -> [f64; 7] {
    let g = FrankaPhysics::gravity_compensation(&shared_physics_of(w));
    let mut t = g;
    t[6] += 1e-3;
    t
}

/// The compensation the emulator adds, read through a throwaway scene at the same q.
fn shared_physics_of(w: &HandoverWorld) -> hil_tests::plug::PandaPhysics {
    let mut p = hil_tests::plug::PandaPhysics::default();
    let q = w.panda().q();
    p.reset([q[0], q[1], q[2], q[3], q[4], q[5], q[6]]);
    p
}

/// Damped least squares (eq. 20 iterated) to the TCP at `p` with orientation `r`.
fn reach(q0: &[f64; 7], p: &nalgebra::Vector3<f64>, r: &nalgebra::Matrix3<f64>) -> [f64; 7] {
    let panda = Panda::new(true);
    let mut q = Joints::from_column_slice(q0);
    for _ in 0..300 {
        let (pose, jac) = panda.pose_and_jacobian(&q, Frame::Tcp);
        let e = pose_error(
            &pose.translation.vector,
            &pose.rotation.to_rotation_matrix().into_inner(),
            p,
            r,
        );
        if e.norm() < 1e-10 {
            break;
        }
        q = joint_reference(&q, &jac, &e, 1.0, 1e-3, 0.2).unwrap();
    }
    let mut a = [0.0; 7];
    a.copy_from_slice(q.as_slice());
    a
}

fn step_until(
    w: &mut HandoverWorld,
    hand: &Arc<Mutex<HandSim>>,
    max_s: f64,
    done: impl Fn(&HandoverWorld) -> bool,
) {
    let n = (max_s * 1000.0) as usize;
    for _ in 0..n {
        let tau = motor_torque(w);
        hand.lock().unwrap().step(1e-3);
        w.step(&tau, 1e-3);
        if done(w) {
            return;
        }
    }
    panic!("not reached within {max_s} s: {w:?}");
}

fn kinds(w: &HandoverWorld) -> Vec<(usize, ObjectEventKind)> {
    w.events().iter().map(|e| (e.object, e.kind)).collect()
}

#[test]
fn an_offered_object_is_grasped_carried_with_its_payload_and_taken_back() {
    let cfg = HandoverWorldConfig::default();
    let p_h = cfg.operator.p_h;
    let q_place = controllers::handover::HandoverParams::default().q_place;
    assert!((tcp_position(&q_place) - cfg.operator.p_take_back).norm() < 1e-12);
    let mut w = HandoverWorld::new(cfg.clone());
    let hand = Arc::new(Mutex::new(HandSim::new(HandConfig::default())));
    w.set_fingers(Box::new(hand.clone()));

    // Nothing moves before a torque is commanded; then the script starts after its delay.
    for _ in 0..100 {
        let tau = shared_physics_of(&w).gravity_compensation();
        w.step(&tau, 1e-3);
    }
    assert_eq!(w.script_start(), None);
    step_until(&mut w, &hand, 10.0, |w| {
        w.operator().phase() == HandoverPhase::Offering
    });
    let start = w.script_start().unwrap();
    assert!((start - 0.1 - cfg.start_delay).abs() < 2e-3, "{start}");
    assert!(
        w.events().is_empty(),
        "the TCP is far from the hand: no offer"
    );
    assert!(!hand.lock().unwrap().state().is_grasped);

    // The arm at the hand with the hand's orientation: the object is offered.
    let h = w.hand().clone();
    let r_hand = hand_rotation(&cfg.operator.r_calib, &h.euler);
    let q_hand = reach(&Q_READY, &h.position, &r_hand);
    w.place_arm(&q_hand);
    step_until(&mut w, &hand, 0.01, |w| !w.events().is_empty());
    let offer = w.events()[0];
    assert_eq!((offer.object, offer.kind), (0, ObjectEventKind::Offered));
    assert!(
        offer.position_error < 1e-3 && offer.orientation_error < 0.01,
        "{offer:?}"
    );
    assert!((h.position - p_h).norm() < 0.005);

    // The Hand grasps it: stalls at the foam's 30 mm, holds, and the payload joins the truth.
    let foam = GraspObject::foam_10g();
    let done = hand.lock().unwrap().start(
        1,
        Action::Grasp {
            width: 0.05,
            epsilon_inner: 0.025,
            epsilon_outer: 0.025,
            speed: 0.05,
            force: 20.0,
        },
    );
    assert!(done.is_empty());
    let mut outcome = None;
    for _ in 0..2000 {
        if let Some(o) = hand.lock().unwrap().step(1e-3) {
            outcome = Some(o);
        }
        let tau = motor_torque(&w);
        w.step(&tau, 1e-3);
        if outcome.is_some() {
            break;
        }
    }
    assert_eq!(outcome, Some((1, ActionOutcome::Success)));
    assert!((hand.lock().unwrap().state().width - foam.width).abs() < 1e-9);
    assert_eq!(w.panda().held_object(), Some(&foam));
    assert!(kinds(&w).contains(&(0, ObjectEventKind::Grasped)));
    let extra = w.panda().gravity_true() - w.panda().gravity_nominal();
    let expected = payload_gravity_torque(w.panda().q(), &foam.body, Frame::Hand);
    assert!((extra - expected).norm() < 1e-9, "{extra} vs {expected}");

    // The operator withdraws to the take-back place; the arm is put there and opens.
    step_until(&mut w, &hand, 5.0, |w| {
        w.operator().phase() == HandoverPhase::WaitingAtPlace
    });
    w.place_arm(&q_place);
    hand.lock().unwrap().start(
        2,
        Action::Move {
            width: 0.08,
            speed: 0.1,
        },
    );
    step_until(&mut w, &hand, 2.0, |w| {
        w.operator().phase() == HandoverPhase::Returning
    });
    assert_eq!(w.panda().held_object(), None);
    assert!((w.panda().gravity_true() - w.panda().gravity_nominal()).norm() < 1e-12);
    assert_eq!(w.operator().returned(), &[0]);
    assert_eq!(
        kinds(&w),
        [
            (0, ObjectEventKind::Offered),
            (0, ObjectEventKind::Grasped),
            (0, ObjectEventKind::Released),
            (0, ObjectEventKind::Returned),
        ]
    );
    // The Hand no longer has anything between its fingers: a grasp closes on nothing.
    hand.lock().unwrap().start(
        3,
        Action::Grasp {
            width: 0.05,
            epsilon_inner: 0.025,
            epsilon_outer: 0.025,
            speed: 0.1,
            force: 20.0,
        },
    );
    let mut o = None;
    for _ in 0..2000 {
        o = o.or(hand.lock().unwrap().step(1e-3));
    }
    assert_eq!(o, Some((3, ActionOutcome::Unsuccessful)));
}

#[test]
fn a_release_away_from_the_hand_drops_the_object() {
    let cfg = HandoverWorldConfig::default();
    let mut w = HandoverWorld::new(cfg.clone());
    let hand = Arc::new(Mutex::new(HandSim::new(HandConfig::default())));
    w.set_fingers(Box::new(hand.clone()));
    step_until(&mut w, &hand, 10.0, |w| {
        w.operator().phase() == HandoverPhase::Offering
    });
    let h = w.hand().clone();
    let q = reach(
        &Q_READY,
        &h.position,
        &hand_rotation(&cfg.operator.r_calib, &h.euler),
    );
    w.place_arm(&q);
    hand.lock().unwrap().start(
        1,
        Action::Grasp {
            width: 0.03,
            epsilon_inner: 0.005,
            epsilon_outer: 0.005,
            speed: 0.1,
            force: 20.0,
        },
    );
    step_until(&mut w, &hand, 2.0, |w| w.panda().held_object().is_some());
    // Opened right there, not at the take-back place.
    hand.lock().unwrap().start(
        2,
        Action::Move {
            width: 0.08,
            speed: 0.1,
        },
    );
    step_until(&mut w, &hand, 1.0, |w| w.panda().held_object().is_none());
    step_until(&mut w, &hand, 0.01, |w| !w.operator().dropped().is_empty());
    assert_eq!(w.operator().dropped(), &[0]);
    assert!(kinds(&w).contains(&(0, ObjectEventKind::Dropped)));
}

#[test]
fn the_hand_mtw_senses_the_eq_18_angles_relative_to_calibration() {
    let w = SharedHandoverWorld::new(HandoverWorldConfig::default());
    let mut mtw = w.hand_mtw();
    let calib = mtw.sample(0.0);
    // The tremor is on from t = 0: the MTw orientation of the zero angles is the calibration
    // sample with its own small angles taken out.
    let e0 = w.lock().hand().euler;
    let zero = quat::mul(
        calib.orientation,
        quat::conj(quat::from_zyx(e0.x, e0.y, e0.z)),
    );
    // Before the script: gravity along the sensor's z (sensor z down: −9.81 on z) plus the
    // tremor's acceleration (0.2 mm RMS up to 8 Hz: ≲ 0.6 m/s²) and tilt (0.3° RMS).
    let f = calib.specific_force;
    assert!(
        (f[2] + 9.81).abs() < 0.6 && f[0].abs() < 0.6 && f[1].abs() < 0.6,
        "{f:?}"
    );
    let hand = Arc::new(Mutex::new(HandSim::new(HandConfig::default())));
    w.lock().set_fingers(Box::new(hand.clone()));
    // Step into the turn through the physics interface.
    let mut phys = w.clone();
    for _ in 0..6000 {
        let mut tau = phys.gravity_compensation();
        tau[6] += 1e-3;
        FrankaPhysics::step(&mut phys, &tau, 1e-3);
    }
    let now = mtw.sample(6.0);
    let rel = quat::mul(quat::conj(zero), now.orientation);
    let e = quat::to_zyx(rel);
    let truth = w.lock().hand().euler;
    assert!(truth.norm() > 0.1, "the hand turned: {truth}");
    for i in 0..3 {
        assert!((e[i] - truth[i]).abs() < 1e-9, "{e:?} vs {truth}");
    }
}

#[test]
fn the_scene_is_deterministic_and_seeded() {
    let run = |seed: u64| {
        let cfg = HandoverWorldConfig {
            seed,
            ..HandoverWorldConfig::default()
        };
        let w = SharedHandoverWorld::new(cfg);
        let hand = Arc::new(Mutex::new(HandSim::new(HandConfig::default())));
        w.lock().set_fingers(Box::new(hand));
        let mut phys = w.clone();
        phys.reset(Q_READY);
        for k in 0..3000 {
            let mut tau = phys.gravity_compensation();
            tau[0] += 0.5 * (k as f64 * 1e-3).sin();
            FrankaPhysics::step(&mut phys, &tau, 1e-3);
        }
        let g = w.lock();
        (g.trace().to_vec(), g.operator().offer_euler(0).unwrap())
    };
    let (a, ea) = run(3);
    let (b, eb) = run(3);
    let (_, ec) = run(4);
    assert_eq!(a, b);
    assert_eq!(ea, eb);
    assert_ne!(ea, ec);
    assert!(a.len() >= 299, "{}", a.len());
}

#[test]
fn a_reconnect_keeps_the_arm_where_it_is() {
    let w = SharedHandoverWorld::new(HandoverWorldConfig::default());
    let make = w.physics_factory();
    let mut first = make();
    first.reset(Q_READY);
    for _ in 0..500 {
        let mut tau = first.gravity_compensation();
        tau[0] += 2.0;
        first.step(&tau, 1e-3);
    }
    let q = first.q();
    assert!((q[0] - Q_READY[0]).abs() > 1e-3);
    let mut second = make();
    second.reset(Q_READY);
    assert_eq!(second.q(), q);
    assert_eq!(second.dq(), [0.0; 7]);
    assert_eq!(w.lock().connections(), 2);
}

#[test]
fn the_mtw_gyro_integration_follows_the_hand_in_lockstep() {
    use drivers::xsens::station_emulator::{MtwSensorModel, MtwSimulator};
    let w = SharedHandoverWorld::new(HandoverWorldConfig::default());
    let hand = Arc::new(Mutex::new(HandSim::new(HandConfig::default())));
    w.lock().set_fingers(Box::new(hand));
    let model = MtwSensorModel {
        gyro_bias: [0.0; 3],
        gyro_noise: 0.0,
        acc_noise: 0.0,
        mag_noise_counts: 0.0,
        ..MtwSensorModel::default()
    };
    let mut sim = MtwSimulator::new(1, model, w.hand_mtw(), 0, 1);
    let q_start = w.lock().mtw_sample().orientation;
    let mut phys = w.clone();
    let mut worst: f64 = 0.0;
    for k in 0..8000 {
        let mut tau = phys.gravity_compensation();
        tau[6] += 1e-3;
        FrankaPhysics::step(&mut phys, &tau, 1e-3);
        if k % 10 == 9 {
            let snap = sim.next_snapshot(100);
            let q_sim = snap.quaternion().unwrap();
            let q_true = quat::mul(quat::conj(q_start), w.lock().mtw_sample().orientation);
            worst = worst.max(quat::angle_between(q_sim, q_true));
        }
    }
    let e = w.lock().hand().euler;
    assert!(e.norm() > 0.2, "{e}");
    assert!(worst < 0.02, "gyro integration off by {worst} rad");
}
