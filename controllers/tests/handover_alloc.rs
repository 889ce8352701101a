//! `HandoverController::step` (and with it the DNN-AISM step, eqs. 9–25) allocates nothing
//! after construction, through every phase of the state machine and on faulty inputs.

#[path = "handover_sim/mod.rs"]
mod sim;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use controllers::aism::{Aism, AismInput, AismParams};
use controllers::handover::{
    GripperFeedback, GripperRequest, GripperResult, HandoverController, HandoverInput,
    HandoverParams, Phase,
};
use controllers::model::Joints;
use nalgebra::Vector3;
use sim::{Q_READY, SimPanda};

/// Counts allocations made by the current thread.
struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; only bumps a thread-local counter.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCS.with(|c| c.get())
}

#[test]
fn handover_step_allocates_nothing_in_any_phase() {
    // The counter works.
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 16]);
    assert!(allocations() > before);
    drop(v);
    let mut ctrl = HandoverController::new(HandoverParams::default());
    let mut robot = SimPanda::new(Joints::from(Q_READY));
    let dt = 1e-3;
    let mut feedback = GripperFeedback::default();
    let mut pending: Option<(u32, usize)> = None;
    let mut in_step = 0u64;
    let mut seen = [false; 4];
    for k in 0..12_000usize {
        let inp = HandoverInput {
            dt,
            q: robot.q,
            dq: robot.dq,
            imu_euler: Vector3::new(0.15, -0.1, 0.25),
            imu_age: if k % 997 == 0 { f64::NAN } else { 0.004 },
            hand_position: None,
            gripper: feedback,
        };
        let before = allocations();
        let out = ctrl.step(&inp);
        in_step += allocations() - before;
        seen[match out.diagnostics.phase {
            Phase::Reach => 0,
            Phase::Grasp => 1,
            Phase::Place => 2,
            Phase::Release => 3,
        }] = true;
        if out.gripper != GripperRequest::None {
            feedback = GripperFeedback {
                seq: out.gripper_seq,
                result: GripperResult::Pending,
            };
            pending = Some((out.gripper_seq, k + 300));
        }
        if let Some((seq, done_at)) = pending {
            if k >= done_at {
                feedback = GripperFeedback {
                    seq,
                    result: GripperResult::Success,
                };
                pending = None;
            }
        }
        robot.step(&out.tau, dt);
    }
    // A faulty input goes through the fault path.
    let mut bad = HandoverInput {
        dt,
        q: robot.q,
        dq: robot.dq,
        imu_euler: Vector3::zeros(),
        imu_age: 0.0,
        hand_position: Some(Vector3::new(f64::NAN, 0.0, 0.0)),
        gripper: feedback,
    };
    bad.q[0] = f64::INFINITY;
    let before = allocations();
    let out = ctrl.step(&bad);
    in_step += allocations() - before;
    assert!(out.fault.is_some());
    assert!(seen.iter().all(|s| *s), "all phases visited: {seen:?}");
    assert_eq!(in_step, 0, "allocations inside HandoverController::step");
}

#[test]
fn aism_step_allocates_nothing() {
    let mut ctrl = Aism::new(AismParams::default());
    let mut robot = SimPanda::new(Joints::from(Q_READY));
    robot.set_payload(Some(1.5));
    let q_ref = Joints::from(Q_READY) + Joints::from_element(0.1);
    let mut in_step = 0u64;
    for _ in 0..2000 {
        let inp = AismInput {
            dt: 1e-3,
            q: robot.q,
            dq: robot.dq,
            q_ref,
            dq_ref: Joints::zeros(),
            ddq_ref: Joints::zeros(),
            mass: robot.nominal.mass_matrix(&robot.q),
        };
        let before = allocations();
        let out = ctrl.step(&inp).unwrap();
        in_step += allocations() - before;
        robot.step(&out.tau, 1e-3);
    }
    assert_eq!(in_step, 0);
}
