//! One iteration of the `bridge run` transport loop (supervisor, controller, command hand-over,
//! log record) allocates nothing — counted with `assert_no_alloc` — in normal running and
//! through a safe stop.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use assert_no_alloc::{AllocDisabler, assert_no_alloc, reset_violation_count, violation_count};

use bridge::config::SafetyConfig;
use bridge::experiment::transport::cycle::{
    CycleIo, RobotSample, TransportLoop, VelocityCommand, WrenchSample,
};
use bridge::rt::{Wake, latest_value, log_ring, monotonic_ns};
use bridge::safety::sawyer::{RobotFlags, SawyerLimits, SawyerSupervisor};
use controllers::transport::{TransportController, TransportParams};

/// Counts (de)allocations made by the current thread inside `assert_no_alloc` regions.
#[global_allocator]
static GLOBAL: AllocDisabler = AllocDisabler;

const PERIOD: u64 = 20_000_000;

#[test]
fn transport_cycle_allocates_nothing_running_and_stopping() {
    let (mut ft_w, ft_r) = latest_value::<WrenchSample>();
    let (mut robot_w, robot_r) = latest_value::<RobotSample>();
    let (cmd_w, mut cmd_r) = latest_value::<VelocityCommand>();
    let (log_w, mut log_r) = log_ring(64);
    let stop = Arc::new(AtomicBool::new(false));
    // A command sender thread, parked as in `bridge run`: the cycle wakes it every time.
    let woken = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let done = Arc::new(AtomicBool::new(false));
    let sender = {
        let (done, woken) = (Arc::clone(&done), Arc::clone(&woken));
        std::thread::spawn(move || {
            while !done.load(std::sync::atomic::Ordering::SeqCst) {
                std::thread::park();
                woken.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            }
        })
    };
    let mut io = CycleIo {
        netft: ft_r,
        robot: robot_r,
        command: cmd_w,
        command_ready: bridge::rt::Waker::new(sender.thread().clone()),
        log: log_w,
        operator_stop: Arc::clone(&stop),
    };
    let limits = SawyerLimits::from_config(&SafetyConfig::default(), PERIOD);
    let mut lp = TransportLoop::new(
        TransportController::new(TransportParams::default()),
        SawyerSupervisor::new(limits),
        PERIOD,
        None,
    );
    let flags = RobotFlags {
        enabled: true,
        stopped: false,
        error: false,
    };
    // The arm does not move in this test: stand at the home pose q0 and push below the force
    // threshold, so that the integrated command stays within the velocity limits.
    let home = TransportParams::default().q0;
    let mut deadline = monotonic_ns();
    // Warm up once outside the counted region (lazy statics of the clock etc.).
    ft_w.publish(monotonic_ns(), WrenchSample::default());
    robot_w.publish(
        monotonic_ns(),
        RobotSample {
            q: home,
            dq: [0.0; 7],
            flags,
        },
    );
    let wake = |d| Wake {
        deadline_ns: d,
        lateness_ns: 1_000,
        missed_periods: 0,
    };
    lp.step(&mut io, wake(deadline));
    while log_r.pop().is_some() {}

    // The counter works on this thread.
    reset_violation_count();
    assert_no_alloc(|| drop(std::hint::black_box(vec![1u8; 16])));
    assert!(violation_count() > 0, "the allocation counter is live");
    reset_violation_count();
    let mut sent = 0;
    assert_no_alloc(|| {
        for i in 0..150u64 {
            deadline += PERIOD;
            let now = monotonic_ns();
            ft_w.publish(
                now,
                WrenchSample {
                    wrench: [1.5, 0.0, 0.0, 0.0, 0.0, 0.1],
                    error_status: None,
                },
            );
            robot_w.publish(
                now,
                RobotSample {
                    q: home,
                    dq: [0.0; 7],
                    flags,
                },
            );
            if i == 100 {
                stop.store(true, Ordering::Relaxed);
            }
            if i >= 100 {
                // The ramp runs on the monotonic clock: let real time pass as in the loop.
                std::thread::sleep(std::time::Duration::from_millis(25));
            }
            let out = lp.step(&mut io, wake(deadline));
            if cmd_r.latest().seq > sent {
                sent = cmd_r.latest().seq;
            }
            while log_r.pop().is_some() {}
            if out.stopped {
                break;
            }
        }
    });
    assert_eq!(violation_count(), 0, "allocations in the loop");
    assert!(sent > 100, "commands were handed over: {sent}");
    done.store(true, Ordering::SeqCst);
    sender.thread().unpark();
    sender.join().expect("the sender thread");
    assert!(
        woken.load(Ordering::SeqCst) > 0,
        "the cycle woke the sender thread"
    );
    assert!(lp.supervisor().is_stopped(), "the operator stop completed");
    assert_eq!(
        lp.stop_reason(),
        Some(bridge::safety::StopReason::OperatorStop)
    );
}
