//! The lock-step harness: the world, the device cores, seeded wires and the bridge's sessions
//! and cycle cores, all stepped by one thread on virtual time ([`drivers::clock::VirtualTime`]).
//! Every message crosses as bytes through the real `protocol` encoders and decoders, and the
//! bridge's raw frames go into the capture as on the wire, so a virtual capture has the
//! channels of a real one. The same seed gives the same capture, byte for byte.
//!
//! Only the sources differ from `bridge run`: sockets become [`drivers::link::VirtualLink`]s,
//! CLOCK_MONOTONIC becomes the virtual clock, and the emulators' tokio shells give way to their
//! sans-IO cores. A host stall ([`HostStall`]) pauses the bridge's side — its I/O and its RT
//! loop — for a window of virtual time, as this machine's scheduler does to real runs.

use drivers::link::Stall;

/// Which clock a demo runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ClockChoice {
    /// The real clock: emulators and `bridge run` over loopback sockets.
    Wall,
    /// Virtual time: the lock-step harness.
    Virtual,
}

/// Virtual monotonic time at which a harness run starts (1 s: a stamp of 0 means "never").
pub const START_NS: u64 = 1_000_000_000;

/// The virtual wall clock at monotonic 0: 2026-01-01T00:00:00Z, fixed so that captures of the
/// same seed are identical.
pub const WALL_AT_ZERO_NS: u64 = 1_767_225_600_000_000_000;

/// A pause of the whole bridge process (RT loop and I/O threads): nothing of the bridge runs
/// in `[start_ns, start_ns + duration_ns)` of virtual time; what arrives meanwhile waits.
pub type HostStall = Stall;

/// Whether `t_ns` falls inside one of `stalls`; the end of the (chained) stall if so.
pub fn stalled_until(stalls: &[HostStall], t_ns: u64) -> Option<u64> {
    let mut t = t_ns;
    let mut hit = false;
    while let Some(s) = stalls
        .iter()
        .find(|s| s.start_ns <= t && t < s.start_ns.saturating_add(s.duration_ns))
    {
        t = s.start_ns.saturating_add(s.duration_ns);
        hit = true;
    }
    hit.then_some(t)
}

/// What the RT timer reports when the thread runs at `now_ns` for the deadline `deadline_ns`
/// (as [`crate::rt::Periodic::wait`]: whole periods overrun are skipped and counted); the next
/// deadline.
pub fn wake_at(deadline_ns: u64, now_ns: u64, period_ns: u64) -> (crate::rt::Wake, u64) {
    let lateness = now_ns.saturating_sub(deadline_ns);
    let missed = lateness / period_ns.max(1);
    (
        crate::rt::Wake {
            deadline_ns,
            lateness_ns: lateness,
            missed_periods: missed,
        },
        deadline_ns + (missed + 1) * period_ns,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stalls_chain_and_wakes_skip_whole_periods() {
        let s = [
            Stall {
                start_ns: 10,
                duration_ns: 10,
            },
            Stall {
                start_ns: 15,
                duration_ns: 20,
            },
        ];
        assert_eq!(stalled_until(&s, 9), None);
        assert_eq!(stalled_until(&s, 12), Some(35));
        assert_eq!(stalled_until(&s, 35), None);
        let (w, next) = wake_at(100, 100, 20);
        assert_eq!((w.lateness_ns, w.missed_periods, next), (0, 0, 120));
        let (w, next) = wake_at(100, 147, 20);
        assert_eq!((w.lateness_ns, w.missed_periods, next), (47, 2, 160));
    }
}
