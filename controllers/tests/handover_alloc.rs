//! `HandoverController::step` (and with it the DNN-AISM step, eqs. 9–25) allocates nothing
//! after construction, through every phase of the state machine and on faulty inputs.

#[path = "handover_sim/mod.rs"]
mod sim;

use assert_no_alloc::{AllocDisabler, assert_no_alloc, reset_violation_count, violation_count};

use controllers::aism::{Aism, AismInput, AismParams};
use controllers::handover::{
    GripperFeedback, GripperRequest, GripperResult, HandoverController, HandoverInput,
    HandoverParams, Phase,
};
use controllers::model::Joints;
use nalgebra::Vector3;
use sim::{Q_READY, SimPanda};

/// Counts (de)allocations made by the current thread inside `assert_no_alloc` regions.
#[global_allocator]
static GLOBAL: AllocDisabler = AllocDisabler;

#[test]
fn handover_step_allocates_nothing_in_any_phase() {
    // The counter works.
    reset_violation_count();
    assert_no_alloc(|| drop(std::hint::black_box(vec![1u8; 16])));
    assert!(violation_count() > 0);
    reset_violation_count();
    let mut ctrl = HandoverController::new(HandoverParams::default());
    let mut robot = SimPanda::new(Joints::from(Q_READY));
    let dt = 1e-3;
    let mut feedback = GripperFeedback::default();
    let mut pending: Option<(u32, usize)> = None;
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
        let out = assert_no_alloc(|| ctrl.step(&inp));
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
    let out = assert_no_alloc(|| ctrl.step(&bad));
    assert!(out.fault.is_some());
    assert!(seen.iter().all(|s| *s), "all phases visited: {seen:?}");
    assert_eq!(
        violation_count(),
        0,
        "(de)allocations inside HandoverController::step"
    );
}

#[test]
fn aism_step_allocates_nothing() {
    let mut ctrl = Aism::new(AismParams::default());
    let mut robot = SimPanda::new(Joints::from(Q_READY));
    robot.set_payload(Some(1.5));
    let q_ref = Joints::from(Q_READY) + Joints::from_element(0.1);
    reset_violation_count();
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
        let out = assert_no_alloc(|| ctrl.step(&inp)).unwrap();
        robot.step(&out.tau, 1e-3);
    }
    assert_eq!(violation_count(), 0);
}
