//! Real-time thread set-up: pin to a core, SCHED_FIFO, `mlockall`, pre-fault the stack.

use serde::{Deserialize, Serialize};

/// How the real-time thread should be set up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RtConfig {
    /// Core to pin the thread to (`None`: leave the affinity alone).
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority 1–99 (`None`: keep the normal scheduler).
    pub priority: Option<i32>,
    /// Lock all current and future pages in RAM (`mlockall`).
    pub lock_memory: bool,
    /// Bytes of stack to touch once so that later cycles take no page faults.
    pub prefault_stack_bytes: usize,
}

impl Default for RtConfig {
    fn default() -> Self {
        Self {
            cpu: Some(1),
            priority: Some(80),
            lock_memory: true,
            prefault_stack_bytes: 256 * 1024,
        }
    }
}

/// What the OS granted. Each field is `Ok` with what took effect or `Err` with the OS's reason.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RtSetup {
    /// The core the thread is pinned to.
    pub pinned_cpu: Result<Option<usize>, String>,
    /// The SCHED_FIFO priority in force.
    pub fifo_priority: Result<Option<i32>, String>,
    /// Whether memory is locked.
    pub memory_locked: Result<bool, String>,
    /// Stack bytes pre-faulted.
    pub stack_prefaulted: usize,
}

impl RtSetup {
    /// True when everything that was asked for took effect.
    pub fn fully_granted(&self) -> bool {
        self.pinned_cpu.is_ok() && self.fifo_priority.is_ok() && self.memory_locked.is_ok()
    }

    /// One line per refusal, for the loud warning and the capture.
    pub fn refusals(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let Err(e) = &self.pinned_cpu {
            out.push(format!("core pinning refused: {e}"));
        }
        if let Err(e) = &self.fifo_priority {
            out.push(format!("SCHED_FIFO refused: {e}"));
        }
        if let Err(e) = &self.memory_locked {
            out.push(format!("mlockall refused: {e}"));
        }
        out
    }
}

/// Applies `cfg` to the calling thread. Never fails: refusals are reported in the result.
pub fn apply_to_current_thread(cfg: &RtConfig) -> RtSetup {
    let pinned_cpu = match cfg.cpu {
        None => Ok(None),
        Some(cpu) => pin(cpu).map(|()| Some(cpu)),
    };
    let fifo_priority = match cfg.priority {
        None => Ok(None),
        Some(p) => set_fifo(p).map(|()| Some(p)),
    };
    let memory_locked = if cfg.lock_memory {
        lock_memory().map(|()| true)
    } else {
        Ok(false)
    };
    prefault_stack(cfg.prefault_stack_bytes);
    RtSetup {
        pinned_cpu,
        fifo_priority,
        memory_locked,
        stack_prefaulted: cfg.prefault_stack_bytes,
    }
}

/// Spawns a named thread, applies `cfg` inside it, then runs `body` with the set-up report.
pub fn spawn<T, F>(
    name: &str,
    cfg: RtConfig,
    body: F,
) -> std::io::Result<std::thread::JoinHandle<T>>
where
    T: Send + 'static,
    F: FnOnce(RtSetup) -> T + Send + 'static,
{
    std::thread::Builder::new()
        .name(name.to_owned())
        .stack_size(cfg.prefault_stack_bytes.max(64 * 1024) + 512 * 1024)
        .spawn(move || {
            let setup = apply_to_current_thread(&cfg);
            body(setup)
        })
}

fn os_error() -> String {
    std::io::Error::last_os_error().to_string()
}

fn pin(cpu: usize) -> Result<(), String> {
    let ncpu = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(format!("core {cpu} is beyond CPU_SETSIZE"));
    }
    // SAFETY: cpu_set_t is plain data; CPU_ZERO/CPU_SET write within it (cpu < CPU_SETSIZE).
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_ZERO(&mut set);
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(format!("{} (this machine has {ncpu} cores)", os_error()))
    }
}

fn set_fifo(priority: i32) -> Result<(), String> {
    if !(1..=99).contains(&priority) {
        return Err(format!("priority {priority} is outside 1..=99"));
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 { Ok(()) } else { Err(os_error()) }
}

fn lock_memory() -> Result<(), String> {
    // SAFETY: mlockall has no memory-safety preconditions.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 { Ok(()) } else { Err(os_error()) }
}

/// Touches `bytes` of stack below the current frame so the pages are resident.
fn prefault_stack(bytes: usize) {
    const CHUNK: usize = 4096;
    fn touch(remaining: usize) {
        let mut page = [0u8; CHUNK];
        std::hint::black_box(&mut page);
        if remaining > CHUNK {
            touch(remaining - CHUNK);
        }
        std::hint::black_box(&page);
    }
    if bytes > 0 {
        touch(bytes);
    }
}

/// The scheduling policy of the calling thread (for tests and the capture).
pub fn current_policy() -> i32 {
    // SAFETY: no preconditions; pid 0 is the calling thread.
    unsafe { libc::sched_getscheduler(0) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn setup_takes_effect_or_says_why() {
        let cfg = RtConfig {
            cpu: Some(0),
            priority: Some(10),
            lock_memory: false,
            prefault_stack_bytes: 64 * 1024,
        };
        let report = spawn("rt-test", cfg, |setup| (setup, current_policy()))
            .unwrap()
            .join()
            .unwrap();
        let (setup, policy) = report;
        assert_eq!(setup.pinned_cpu, Ok(Some(0)));
        match &setup.fifo_priority {
            Ok(p) => {
                assert_eq!(*p, Some(10));
                assert_eq!(policy, libc::SCHED_FIFO);
            }
            Err(e) => {
                println!("SCHED_FIFO not granted here ({e}); the refusal is reported");
                assert_ne!(policy, libc::SCHED_FIFO);
                assert!(!setup.refusals().is_empty());
            }
        }
    }

    #[test]
    fn impossible_requests_are_refused_with_reasons() {
        let cfg = RtConfig {
            cpu: Some(1000),
            priority: Some(150),
            lock_memory: false,
            prefault_stack_bytes: 0,
        };
        let setup = apply_to_current_thread(&cfg);
        assert!(!setup.fully_granted());
        let refusals = setup.refusals();
        assert_eq!(refusals.len(), 2, "{refusals:?}");
        assert!(refusals[1].contains("outside 1..=99"));
    }
}
