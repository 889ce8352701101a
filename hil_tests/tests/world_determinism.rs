//! Same seed → bit-identical trajectories, for every part of the world; and how fast the Panda
//! world runs (printed, not asserted: the machine is shared).

use std::time::Instant;

use controllers::model::Joints;
use hil_tests::world::Wrench;
use hil_tests::world::operator::{
    HandoverConfig, HandoverOperator, SensorModel, TransportConfig, TransportOperator,
};
use hil_tests::world::panda::{GraspCommand, GraspObject, PandaWorld, PandaWorldConfig};
use hil_tests::world::rng::SimRng;
use hil_tests::world::sawyer::{SawyerWorld, SawyerWorldConfig};

fn bits(out: &mut Vec<u64>, xs: impl IntoIterator<Item = f64>) {
    out.extend(xs.into_iter().map(f64::to_bits));
}

/// 3 s of the Panda under seeded random torques, grasping a 0.8 kg object at 1 s and letting
/// it go at 2 s.
fn panda_run(seed: u64) -> Vec<u64> {
    let mut rng = SimRng::new(seed);
    let mut w = PandaWorld::new(PandaWorldConfig::default());
    w.set_object_between_fingers(Some(GraspObject::bottle_800g()));
    let mut tau = Joints::zeros();
    let mut out = Vec::new();
    for k in 0..3000 {
        if k % 10 == 0 {
            tau = Joints::from_fn(|i, _| rng.range(-1.0, 1.0) * if i < 4 { 2.0 } else { 0.3 });
        }
        if k == 1000 {
            w.gripper_grasp(GraspCommand {
                width: 0.06,
                speed: 0.1,
                force: 30.0,
                epsilon_inner: 0.005,
                epsilon_outer: 0.005,
            });
        }
        if k == 2000 {
            w.gripper_move(0.08, 0.1);
        }
        w.step(&tau, 0.001).unwrap();
        let s = w.state();
        bits(
            &mut out,
            s.q.iter().chain(s.dq.iter()).chain(s.tau_j.iter()).copied(),
        );
        bits(&mut out, [s.gripper.width]);
    }
    assert!(
        w.take_released_object().is_some(),
        "the grasp happened and was released"
    );
    out
}

fn sawyer_run(seed: u64) -> Vec<u64> {
    let mut rng = SimRng::new(seed);
    let mut w = SawyerWorld::new(SawyerWorldConfig::default());
    let mut out = Vec::new();
    for k in 0..500 {
        // Commands every 20 ms, with a seeded 0.3 s gap that triggers the timeout.
        if k % 2 == 0 && !(200..230).contains(&k) {
            w.command_velocity(&Joints::from_fn(|_, _| rng.range(-0.3, 0.3)));
        }
        w.step(0.01);
        bits(&mut out, w.q().iter().chain(w.dq().iter()).copied());
    }
    out
}

fn operator_run(seed: u64) -> Vec<u64> {
    let mut out = Vec::new();
    let mut h = HandoverOperator::new(HandoverConfig::default(), seed);
    for _ in 0..8000 {
        let s = h.step(0.001);
        bits(
            &mut out,
            s.euler.iter().chain(s.angular_rate.iter()).copied(),
        );
        bits(
            &mut out,
            s.specific_force.iter().chain(s.position.iter()).copied(),
        );
    }
    let pose = nalgebra::Isometry3::translation(0.45, 0.16, 0.22);
    let mut t = TransportOperator::new(TransportConfig::default(), seed, &pose);
    let mut sensor = SensorModel::new(seed);
    for _ in 0..3000 {
        let s = t.step(0.01, &pose);
        let y: Wrench = sensor.sample(&s.wrench, 0.01);
        bits(&mut out, y.iter().chain(s.hand_position.iter()).copied());
    }
    out
}

#[test]
fn same_seed_gives_bit_identical_trajectories() {
    let a = panda_run(17);
    assert_eq!(a, panda_run(17));
    assert_ne!(a, panda_run(18));
    let s = sawyer_run(5);
    assert_eq!(s, sawyer_run(5));
    assert_ne!(s, sawyer_run(6));
    let o = operator_run(99);
    assert_eq!(o, operator_run(99));
    assert_ne!(o, operator_run(100));
}

#[test]
fn clones_continue_identically() {
    let mut w = PandaWorld::new(PandaWorldConfig::default());
    let mut tau = Joints::zeros();
    tau[1] = 1.5;
    for _ in 0..100 {
        w.step(&tau, 0.001).unwrap();
    }
    let mut c = w.clone();
    for _ in 0..100 {
        w.step(&tau, 0.001).unwrap();
        c.step(&tau, 0.001).unwrap();
    }
    assert_eq!(w.state(), c.state());
    assert!(w.dq()[1].abs() > 0.01);
}

#[test]
fn panda_world_speed() {
    let mut w = PandaWorld::new(PandaWorldConfig::default());
    let mut tau = Joints::zeros();
    tau[0] = 0.5;
    let sim_seconds = 2.0;
    let start = Instant::now();
    for _ in 0..2000 {
        w.step(&tau, 0.001).unwrap();
        std::hint::black_box(w.state());
    }
    let wall = start.elapsed().as_secs_f64();
    println!(
        "Panda world (1 kHz steps, 2 kHz RK4 sub-steps, state() every step): {:.1} simulated s per wall s",
        sim_seconds / wall
    );
    assert!((w.time() - sim_seconds).abs() < 1e-9);
}
