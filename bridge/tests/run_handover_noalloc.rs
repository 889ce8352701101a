//! One iteration of the `bridge run` handover loop (Franka supervisor, HandoverController,
//! gripper hand-over, log record) allocates nothing — counted with `assert_no_alloc` — while
//! following the hand, while holding on a stale hand orientation, and through the damping stop
//! to the finish.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use assert_no_alloc::{AllocDisabler, assert_no_alloc, reset_violation_count, violation_count};

use bridge::config::SafetyConfig;
use bridge::experiment::handover::cycle::{
    GripperCommand, HandSample, HandoverIo, HandoverLoop, MtwOrientation,
};
use bridge::rt::{latest_value, log_ring, monotonic_ns};
use bridge::safety::StopReason;
use bridge::safety::franka::{FrankaLimits, FrankaSupervisor};
use controllers::handover::{GripperFeedback, HandoverController, HandoverParams};
use protocol::fci::{ControllerMode, RobotMode, RobotState};

/// Counts (de)allocations made by the current thread inside `assert_no_alloc` regions.
#[global_allocator]
static GLOBAL: AllocDisabler = AllocDisabler;

use drivers::franka::physics::Q_READY;

/// Effective joint inertias of the emulator's `SimpleJointPhysics`, kg m².
const INERTIA: [f64; 7] = [0.53, 1.55, 0.98, 0.96, 0.2, 0.2, 0.05];

fn hand(t_ns: u64) -> HandSample {
    let m = MtwOrientation {
        device_id: 0x00B4_1000,
        frame: 1,
        t_ns,
        quaternion: [1.0, 0.0, 0.0, 0.0],
        euler_rad: [0.01, -0.02, 0.03],
    };
    let mut s = HandSample {
        hand: m,
        count: 1,
        ..HandSample::default()
    };
    s.mtws[0] = m;
    s
}

#[test]
fn handover_cycle_allocates_nothing_following_holding_and_stopping() {
    let (mut hand_w, hand_r) = latest_value::<HandSample>();
    let (gcmd_w, _gcmd_r) = latest_value::<GripperCommand>();
    let (_gres_w, gres_r) = latest_value::<GripperFeedback>();
    let (log_w, mut log_r) = log_ring(64);
    let stop = Arc::new(AtomicBool::new(false));
    let mut io = HandoverIo {
        hand: hand_r,
        gripper_command: gcmd_w,
        gripper_result: gres_r,
        log: log_w,
        operator_stop: Arc::clone(&stop),
    };
    let safety = SafetyConfig::default();
    let mut lp = HandoverLoop::new(
        HandoverController::new(HandoverParams::default()),
        FrankaSupervisor::new(FrankaLimits::from_config(&safety)),
        None,
    );
    let mut state = RobotState {
        q: Q_READY,
        robot_mode: RobotMode::Move,
        controller_mode: ControllerMode::ExternalController,
        ..RobotState::default()
    };
    // Warm up once outside the counted region (lazy statics of the clock etc.).
    state.message_id = 1;
    hand_w.publish(monotonic_ns(), hand(monotonic_ns()));
    io.cycle(&mut lp, &state, monotonic_ns());
    while log_r.pop().is_some() {}

    // The counter works on this thread.
    reset_violation_count();
    assert_no_alloc(|| drop(std::hint::black_box(vec![1u8; 16])));
    assert!(violation_count() > 0, "the allocation counter is live");
    reset_violation_count();
    let mut held = 0;
    let mut damped = 0;
    let mut finished = false;
    let mut last_hand = 0;
    assert_no_alloc(|| {
        for i in 0..1000u64 {
            state.message_id += 1;
            let now = monotonic_ns();
            if i < 200 {
                hand_w.publish(now, hand(now));
                last_hand = now;
            }
            // 200..: the hand orientation ages (its timestamp stays) — pretend 2 ms per cycle
            // pass so that the hold (100 ms) and then the stop (1 s) budgets are crossed.
            let t = if i < 200 {
                now
            } else {
                last_hand + (i - 199) * 6_000_000
            };
            if lp.supervisor().is_running() && i >= 200 {
                held += 1;
            }
            if !lp.supervisor().is_running() {
                damped += 1;
            }
            let step = io.cycle(&mut lp, &state, t);
            while log_r.pop().is_some() {}
            // The emulator's decoupled joints (gravity compensated by the robot), 1 ms.
            for (j, inertia) in INERTIA.iter().enumerate() {
                state.dq[j] += (step.tau[j] - 0.5 * state.dq[j]) / inertia * 1e-3;
                state.q[j] += state.dq[j] * 1e-3;
            }
            if step.finish {
                finished = true;
                break;
            }
        }
    });
    assert_eq!(violation_count(), 0, "allocations in the loop");
    assert!(
        held > 100,
        "held the reference on a stale IMU: {held}, stop {:?}",
        lp.stop_reason()
    );
    assert!(damped > 5, "damped before finishing: {damped}");
    assert!(finished, "the motion finished");
    assert!(matches!(
        lp.stop_reason(),
        Some(StopReason::StaleInput {
            input: bridge::safety::Input::HandOrientation,
            ..
        })
    ));
}
