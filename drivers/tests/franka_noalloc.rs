//! Proves that the client's per-cycle path (`recv_state` → `send_torques`) allocates nothing
//! after set-up: `assert_no_alloc` counts allocations made on the control thread
//! while 1000 cycles run against the emulator.

use assert_no_alloc::{AllocDisabler, assert_no_alloc, reset_violation_count, violation_count};
use drivers::franka::faults::FaultConfig;
use drivers::franka::{
    AcceptVersion, Client, ClientConfig, Emulator, EmulatorConfig, VersionChoice,
};

/// Counts (de)allocations made by the current thread inside `assert_no_alloc` regions.
#[global_allocator]
static GLOBAL: AllocDisabler = AllocDisabler;

fn run(version: VersionChoice) {
    let emu = Emulator::start(EmulatorConfig {
        port: 0,
        accept: AcceptVersion::Any,
        faults: FaultConfig::default(),
        ..EmulatorConfig::default()
    })
    .expect("emulator");
    let mut client = Client::connect(
        &emu.addr.to_string(),
        ClientConfig {
            version,
            ..ClientConfig::default()
        },
    )
    .expect("connect");
    let mut ctl = client.start_torque_control().expect("move");
    let mut tau = [0.0; 7];
    for _ in 0..50 {
        ctl.recv_state().expect("state");
        ctl.send_torques(&tau).expect("send");
    }
    // The counter works on this thread.
    reset_violation_count();
    assert_no_alloc(|| drop(std::hint::black_box(vec![1u8; 16])));
    assert!(violation_count() > 0, "the allocation counter is live");
    reset_violation_count();

    assert_no_alloc(|| {
        for i in 0..1000 {
            let s = ctl.recv_state().expect("state");
            tau[0] = 0.3 * (f64::from(i) * 0.01).sin() + 0.0 * s.q[0];
            ctl.send_torques(&tau).expect("send");
        }
    });
    let n = violation_count();
    ctl.recv_state().expect("state");
    ctl.finish().expect("finish");
    assert_eq!(n, 0, "{version:?}: the per-cycle path allocated {n} times");
}

#[test]
fn per_cycle_path_allocates_nothing_v5_and_v10() {
    run(VersionChoice::V5);
    run(VersionChoice::V10);
}
