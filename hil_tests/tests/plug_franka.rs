//! The Franka emulator running the rigid-body Panda world (`hil_tests::plug::PandaPhysics`)
//! behind its FCI wire: a client commanding zero torque for 2 s leaves the arm where it is,
//! held by the robot's own gravity compensation (the adapter swaps the emulator's held τ_g for
//! the world's own; a double or missing compensation would make the arm rise or fall at once).

use std::sync::Arc;
use std::time::Duration;

use drivers::franka::{AcceptVersion, Client, ClientConfig, Emulator, EmulatorConfig};
use hil_tests::plug::PandaPhysics;
use hil_tests::world::panda::{PandaWorldConfig, Q_READY};

fn zero_torque_drift(physics: fn() -> PandaPhysics, cycles: usize) -> (f64, f64) {
    let emu = Emulator::start(EmulatorConfig {
        port: 0,
        accept: AcceptVersion::Any,
        physics: Arc::new(move || Box::new(physics())),
        ..EmulatorConfig::default()
    })
    .expect("emulator starts");
    let mut c = Client::connect(
        &emu.addr.to_string(),
        ClientConfig {
            tcp_timeout: Duration::from_secs(3),
            ..ClientConfig::default()
        },
    )
    .expect("connects");
    let q0 = c.read_once().expect("state").q;
    let mut ctl = c.start_torque_control().expect("torque control");
    let mut max_dq = 0.0f64;
    for _ in 0..cycles {
        let s = ctl.recv_state().expect("state");
        max_dq = s.dq.iter().fold(max_dq, |m, v| m.max(v.abs()));
        ctl.send_torques(&[0.0; 7]).expect("send");
    }
    let q1 = ctl.recv_state().expect("state").q;
    ctl.finish().expect("finish");
    let drift = q0
        .iter()
        .zip(q1.iter())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    (drift, max_dq)
}

#[test]
fn a_zero_torque_client_leaves_the_rigid_body_panda_still_under_gravity_compensation() {
    let (drift, max_dq) = zero_torque_drift(PandaPhysics::default, 2000);
    println!("zero torque for 2 s: drift {drift:.2e} rad, max |dq| {max_dq:.2e} rad/s");
    assert!(drift < 1e-3, "the arm drifted {drift} rad");
    assert!(max_dq < 1e-2);
}

#[test]
fn the_emulated_panda_starts_at_q_ready_and_reports_the_worlds_state() {
    let p = PandaPhysics::new(PandaWorldConfig::default());
    let q = drivers::franka::physics::FrankaPhysics::q(&p);
    for (a, b) in q.iter().zip(Q_READY.iter()) {
        assert!((a - b).abs() < 1e-12);
    }
    let g = drivers::franka::physics::FrankaPhysics::gravity_compensation(&p);
    let expected = p.world().gravity_nominal();
    assert!(g.iter().zip(expected.iter()).all(|(a, b)| a == b));
    assert!(g[1].abs() > 1.0, "the shoulder carries the arm: {g:?}");
}
