//! Real-time scheduling for the threads that stand in for hardware (the emulators' tick
//! threads): a real robot's clock does not share the PC's scheduler, so its stand-in asks for
//! `SCHED_FIFO` where the OS grants it and says so where not.

/// Priority of an emulator's tick thread (ours): just below the bridge's RT thread
/// (`realtime.priority = 80` in the shipped configs), so the stand-in for the robot preempts
/// everything but the loop it serves.
pub const EMULATOR_TICK_PRIORITY: i32 = 79;

/// Puts the calling thread under `SCHED_FIFO` at `priority` (1..=99). Returns why not when the
/// OS refuses (e.g. `EPERM` without `CAP_SYS_NICE` or an RT budget).
pub fn try_fifo(priority: i32) -> Result<(), String> {
    if !(1..=99).contains(&priority) {
        return Err(format!(
            "SCHED_FIFO priority must be 1..=99, got {priority}"
        ));
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(format!(
            "SCHED_FIFO {priority} refused: {}",
            std::io::Error::last_os_error()
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn out_of_range_priorities_are_refused_without_a_syscall() {
        assert!(try_fifo(0).unwrap_err().contains("1..=99"));
        assert!(try_fifo(100).unwrap_err().contains("1..=99"));
    }

    #[test]
    fn a_granted_or_refused_request_says_which() {
        let r = std::thread::spawn(|| {
            let r = try_fifo(EMULATOR_TICK_PRIORITY);
            // SAFETY: plain query of the calling thread's policy.
            let policy = unsafe { libc::sched_getscheduler(0) };
            (r, policy)
        })
        .join()
        .unwrap();
        match r {
            (Ok(()), policy) => assert_eq!(policy, libc::SCHED_FIFO),
            (Err(why), policy) => {
                assert!(why.contains("refused"), "{why}");
                assert_ne!(policy, libc::SCHED_FIFO);
            }
        }
    }
}
