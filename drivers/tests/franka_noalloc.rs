//! Proves that the client's per-cycle path (`recv_state` → `send_torques`) allocates nothing
//! after set-up: a counting global allocator counts allocations made on the control thread
//! while 1000 cycles run against the emulator.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

use drivers::franka::faults::FaultConfig;
use drivers::franka::{
    AcceptVersion, Client, ClientConfig, Emulator, EmulatorConfig, VersionChoice,
};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ARMED.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if ARMED.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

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
    // Sanity check that the counter works on this thread.
    ARMED.with(|a| a.set(true));
    let probe = vec![1u8; 16];
    ARMED.with(|a| a.set(false));
    assert!(ALLOCATIONS.load(Ordering::Relaxed) >= 1, "counter is live");
    drop(probe);
    ALLOCATIONS.store(0, Ordering::Relaxed);

    ARMED.with(|a| a.set(true));
    for i in 0..1000 {
        let s = ctl.recv_state().expect("state");
        tau[0] = 0.3 * (f64::from(i) * 0.01).sin() + 0.0 * s.q[0];
        ctl.send_torques(&tau).expect("send");
    }
    ARMED.with(|a| a.set(false));
    let n = ALLOCATIONS.load(Ordering::Relaxed);
    ctl.recv_state().expect("state");
    ctl.finish().expect("finish");
    assert_eq!(n, 0, "{version:?}: the per-cycle path allocated {n} times");
}

#[test]
fn per_cycle_path_allocates_nothing_v5_and_v10() {
    run(VersionChoice::V5);
    run(VersionChoice::V10);
}
