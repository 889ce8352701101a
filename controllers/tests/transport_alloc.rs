//! The transport step allocates nothing after construction (counting global allocator).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use controllers::model::Joints;
use controllers::transport::{TransportController, TransportInput, TransportParams};

struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; only counts (per thread, no allocation itself).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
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
fn transport_step_does_not_allocate() {
    let p = TransportParams::default();
    let mut c = TransportController::new(p);
    let mut q = Joints::from(p.q0);
    let mut dq = Joints::zeros();
    // Sanity: the counter sees allocations.
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 16]);
    assert!(allocations() > before && v.len() == 16);
    let before = allocations();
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
        };
        let out = c.step(std::hint::black_box(&input));
        dq = out.dq_command;
        q += dq * 0.02;
    }
    assert_eq!(allocations() - before, 0, "allocations inside step");
}
