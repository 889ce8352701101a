//! The RT loop's building blocks allocate nothing per cycle: timer, timing statistics, input
//! slots and the log ring, proven with a counting global allocator.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use bridge::rt::{LoopStats, Periodic, latest_value, log_ring, monotonic_ns};

struct Counting;
static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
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
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[derive(Debug, Clone, Copy, Default)]
struct Wrench([f64; 6]);

#[derive(Debug, Clone, Copy)]
struct Record {
    cycle: u64,
    command: [f64; 7],
}

#[test]
fn loop_iteration_allocates_nothing() {
    let (mut ft_writer, mut ft_reader) = latest_value::<Wrench>();
    let (mut ring_writer, mut ring_reader) = log_ring::<Record>(64);
    let mut stats = LoopStats::new(900_000);
    let mut timer = Periodic::new(Duration::from_micros(500));
    ft_writer.publish(monotonic_ns(), Wrench([0.5; 6]));
    let _ = timer.wait();

    COUNTING.store(true, Ordering::SeqCst);
    let mut last_cycle_seen = 0;
    let mut last_command = 0.0;
    for cycle in 0..200u64 {
        let wake = timer.wait();
        ft_writer.publish(monotonic_ns(), Wrench([cycle as f64; 6]));
        let now = monotonic_ns();
        let input = *ft_reader.latest();
        let age = input.age_ns(now).unwrap_or(u64::MAX);
        let command = [input.value.0[0] * 0.1; 7];
        ring_writer.push(Record { cycle, command });
        if cycle % 16 == 0 {
            while let Some(r) = ring_reader.pop() {
                last_cycle_seen = r.cycle;
                last_command = r.command[6];
            }
        }
        stats.record(
            wake.lateness_ns,
            monotonic_ns() - now,
            age,
            wake.missed_periods,
        );
    }
    COUNTING.store(false, Ordering::SeqCst);

    assert_eq!(
        ALLOCATIONS.load(Ordering::SeqCst),
        0,
        "the RT loop allocated"
    );
    assert_eq!(stats.cycles(), 200);
    assert_eq!(last_cycle_seen, 192);
    assert!((last_command - 19.2).abs() < 1e-9);
    assert_eq!(ring_reader.dropped(), 0);
}
