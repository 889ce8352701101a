//! The transport step allocates nothing after construction (counting global allocator).

use assert_no_alloc::{AllocDisabler, assert_no_alloc, reset_violation_count, violation_count};

use controllers::model::Joints;
use controllers::transport::{TransportController, TransportInput, TransportParams};

/// Counts (de)allocations made by the current thread inside `assert_no_alloc` regions.
#[global_allocator]
static GLOBAL: AllocDisabler = AllocDisabler;

#[test]
fn transport_step_does_not_allocate() {
    let p = TransportParams::default();
    let mut c = TransportController::new(p);
    let mut q = Joints::from(p.q0);
    let mut dq = Joints::zeros();
    // Sanity: the counter sees allocations.
    reset_violation_count();
    assert_no_alloc(|| drop(std::hint::black_box(vec![1u8; 16])));
    assert!(violation_count() > 0);
    reset_violation_count();
    for k in 0..500 {
        let t = k as f64 * 0.02;
        let input = TransportInput {
            dt: 0.02,
            q,
            dq,
            wrench: [
                4.0 * t.sin(),
                3.0 * (0.5 * t).cos(),
                0.5,
                0.0,
                0.0,
                0.4 * t.cos(),
            ],
            wrench_seq: Some(k),
        };
        let out = assert_no_alloc(|| c.step(std::hint::black_box(&input)));
        dq = out.dq_command;
        q += dq * 0.02;
    }
    assert_eq!(violation_count(), 0, "(de)allocations inside step");
}
