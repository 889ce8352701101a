//! The RT loop's building blocks allocate nothing per cycle: timer, timing statistics, input
//! slots and the log ring, proven with `assert_no_alloc`.

use std::time::Duration;

use assert_no_alloc::{AllocDisabler, assert_no_alloc, reset_violation_count, violation_count};
use bridge::rt::{LoopStats, Periodic, latest_value, log_ring, monotonic_ns};

/// Counts (de)allocations made by the current thread inside `assert_no_alloc` regions.
#[global_allocator]
static GLOBAL: AllocDisabler = AllocDisabler;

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

    // The counter works on this thread.
    reset_violation_count();
    assert_no_alloc(|| drop(std::hint::black_box(vec![1u8; 16])));
    assert!(violation_count() > 0, "the allocation counter is live");
    reset_violation_count();
    let mut last_cycle_seen = 0;
    let mut last_command = 0.0;
    assert_no_alloc(|| {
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
    });

    assert_eq!(violation_count(), 0, "the RT loop allocated");
    assert_eq!(stats.cycles(), 200);
    assert_eq!(last_cycle_seen, 192);
    assert!((last_command - 19.2).abs() < 1e-9);
    assert_eq!(ring_reader.dropped(), 0);
}
