//! The run-time shell both experiments share: run options and report, the capture's start
//! (RunInfo first), Ctrl-C / SIGTERM handling, and the I/O runtime kept off the RT core.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context as _, Result, bail};

use super::record;
use crate::capture::{Capture, CaptureOptions, CaptureSummary, pb, wall_time};
use crate::config::{Config, LoadedConfig};
use crate::rt::{LoopSummary, monotonic_ns};
use crate::safety::StopReason;

/// Capacity of the log ring, in cycle records (≈ 160 s at 50 Hz).
pub const RING_CAPACITY: usize = 8192;

/// Size of each device's wire-tap ring (bytes; ≈ 30 s of RDT at 1 kHz).
pub const TAP_BYTES: usize = drivers::tap::DEFAULT_TAP_BYTES;

/// Exit code of a run ended by a safety fault.
pub const EXIT_SAFETY_STOP: u8 = 3;

/// Options of one run besides the configuration file.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Ramp down and end after this many seconds (default: until Ctrl-C).
    pub seconds: Option<f64>,
    /// Operator stop: set by Ctrl-C/SIGTERM, or by a test.
    pub stop: Arc<AtomicBool>,
    /// Install the Ctrl-C / SIGTERM handler.
    pub handle_signals: bool,
    /// Capture file or directory instead of `capture.path`.
    pub capture_path: Option<PathBuf>,
    /// The command line, for RunInfo.
    pub command_line: String,
}

impl RunOptions {
    /// Refuses options no run can honour (a `--seconds` that is not a positive number).
    pub fn check(&self) -> Result<()> {
        if let Some(s) = self.seconds
            && !(s.is_finite() && s > 0.0)
        {
            bail!("--seconds must be a positive number, got {s}");
        }
        Ok(())
    }
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            seconds: None,
            stop: Arc::new(AtomicBool::new(false)),
            handle_signals: true,
            capture_path: None,
            command_line: String::new(),
        }
    }
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// Cycles the RT loop ran.
    pub cycles: u64,
    /// RT timing.
    pub timing: LoopSummary,
    /// Why the run ended.
    pub stop_reason: Option<StopReason>,
    /// Monotonic time the stop was triggered (ns).
    pub stop_mono_ns: Option<u64>,
    /// Real-time requests the OS refused.
    pub rt_refusals: Vec<String>,
    /// The capture file.
    pub capture_path: PathBuf,
    /// Cycle records the capture thread wrote.
    pub captured_cycles: u64,
    /// Safety events recorded.
    pub safety_events: u64,
    /// Cycle records dropped because the ring was full.
    pub ring_drops: u64,
    /// Velocity commands the Sawyer task sent.
    pub commands_sent: u64,
    /// Raw frames recorded and dropped per device's wire tap.
    pub taps: Vec<record::TapReport>,
    /// The capture writer's summary.
    pub capture: CaptureSummary,
    /// The MTw station's serial-link counters (handover runs): frames, garbage bytes skipped
    /// while resynchronising, reconnects.
    pub serial_link: Option<drivers::xsens::driver::LinkStats>,
    /// The Net F/T CAN session's counters (runs with `transport = "can"`): samples and late
    /// ones, timeouts, given-up and held requests, the largest gap between samples.
    pub netft_can: Option<drivers::netft_can::session::CanSessionStats>,
}

impl RunReport {
    /// Process exit code: 0 after a planned or operator stop, [`EXIT_SAFETY_STOP`] after a fault.
    pub fn exit_code(&self) -> u8 {
        match self.stop_reason {
            Some(r) if r.is_fault() => EXIT_SAFETY_STOP,
            _ => 0,
        }
    }

    /// The short summary printed at the end.
    pub fn summary_text(&self) -> String {
        let t = &self.timing;
        let mut s = format!(
            "run finished: {}\n  cycles {} (captured {}, ring drops {}), deadline misses {}, missed periods {}\n  lateness p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs; compute p99 {:.1} µs\n  input age p50 {:.1} ms, max {:.1} ms\n  commands sent {}, safety events {}\n  capture {}",
            self.stop_reason.map_or_else(
                || "no stop recorded".to_owned(),
                |r| format!("{} ({})", r, r.code())
            ),
            self.cycles,
            self.captured_cycles,
            self.ring_drops,
            t.deadline_misses,
            t.missed_periods,
            t.lateness.p50_us,
            t.lateness.p99_us,
            t.lateness.p999_us,
            t.lateness.max_us,
            t.compute.p99_us,
            t.input_age.p50_us / 1000.0,
            t.input_age.max_us / 1000.0,
            self.commands_sent,
            self.safety_events,
            self.capture_path.display(),
        );
        for t in &self.taps {
            s.push_str(&format!(
                "\n  raw {}: rx {} tx {} frames, dropped {}{}",
                t.device,
                t.rx_frames,
                t.tx_frames,
                t.dropped,
                if t.truncated > 0 {
                    format!(", truncated {}", t.truncated)
                } else {
                    String::new()
                }
            ));
        }
        if let Some(c) = &self.netft_can {
            let g = &c.max_gap;
            s.push_str(&format!(
                "\n  netft can: samples {} ({} late), timeouts {}, expired {}, unsolicited {}, held {} ({:.1} ms in all), incomplete {}, slowest answer {:.1} ms\n  netft can: largest gap between samples {:.1} ms, request of one to arrival of the next (ended at {:.3} s: {} timeouts, {} late, {} expired, {} held for {:.1} ms)",
                c.samples,
                c.late_replies,
                c.timeouts,
                c.expired,
                c.unsolicited,
                c.held,
                c.held_ns as f64 / 1e6,
                c.incomplete,
                c.max_answer_ns as f64 / 1e6,
                g.ns as f64 / 1e6,
                g.end_ns as f64 / 1e9,
                g.timeouts,
                g.late_replies,
                g.expired,
                g.held,
                g.held_ns as f64 / 1e6,
            ));
        }
        if !self.rt_refusals.is_empty() {
            s.push_str("\n  REAL-TIME NOT GRANTED: ");
            s.push_str(&self.rt_refusals.join("; "));
        }
        s
    }
}

/// Keeps the calling (non-RT) thread off the RT core, so that drivers and capture never compete
/// with the loop. Best effort: does nothing when there is no other core or the OS refuses.
pub(crate) fn avoid_core(rt_cpu: Option<usize>) {
    let Some(rt_cpu) = rt_cpu else { return };
    let n = std::thread::available_parallelism().map_or(1, |n| n.get());
    if n < 2 || rt_cpu >= libc::CPU_SETSIZE as usize {
        return;
    }
    // SAFETY: cpu_set_t is plain data; CPU_SET/CPU_CLR stay below CPU_SETSIZE (checked above and
    // by the `min`); sched_setaffinity reads `set` only.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for cpu in 0..n.min(libc::CPU_SETSIZE as usize) {
            if cpu != rt_cpu {
                libc::CPU_SET(cpu, &mut set);
            }
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

/// Ctrl-C / SIGTERM set `stop` (the RT loop then stops the robot safely).
pub(crate) fn install_signal_handler(runtime: &tokio::runtime::Runtime, stop: Arc<AtomicBool>) {
    runtime.spawn(async move {
        let term = async {
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(mut s) => {
                    s.recv().await;
                }
                Err(_) => std::future::pending::<()>().await,
            }
        };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {},
            () = term => {},
        }
        eprintln!("stop requested: stopping the robot");
        stop.store(true, Ordering::SeqCst);
    });
}

pub(crate) fn wall_now_ns() -> u64 {
    drivers::clock::wall_ns()
}

pub(crate) fn capture_file(cfg: &Config, opts: &RunOptions) -> Result<PathBuf> {
    let p = opts.capture_path.as_ref().unwrap_or(&cfg.capture.path);
    let is_file = p.extension().is_some_and(|e| e == "mcap");
    let path = if is_file {
        p.clone()
    } else {
        p.join(format!("run-{}.mcap", wall_now_ns() / 1_000_000_000))
    };
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating capture directory {}", dir.display()))?;
    }
    Ok(path)
}

/// The runtime of the driver tasks, kept off the RT core.
pub(crate) fn io_runtime(rt_cpu: Option<usize>) -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("bridge-io")
        .on_thread_start(move || avoid_core(rt_cpu))
        .enable_all()
        .build()
        .context("starting the tokio runtime")
}

/// Warns about what the OS refused the RT thread, then opens the capture (RunInfo first) and
/// the recorder options for a loop of period `period_ns`. Returns the refusals too.
pub(crate) fn start_capture(
    loaded: &LoadedConfig,
    opts: &RunOptions,
    setup: &crate::rt::RtSetup,
    period_ns: u64,
) -> Result<(Vec<String>, PathBuf, Capture, record::RecorderOptions)> {
    let cfg = &loaded.config;
    let refusals = setup.refusals();
    for r in &refusals {
        tracing::warn!("REAL-TIME NOT GRANTED: {r}");
        eprintln!("WARNING: real-time not granted: {r}");
    }
    let capture_path = capture_file(cfg, opts)?;
    let run_info = pb::RunInfo {
        wall_time: Some(wall_time(wall_now_ns())),
        software_version: env!("CARGO_PKG_VERSION").to_owned(),
        config_toml: loaded.text.clone(),
        config_path: loaded.path.clone(),
        realtime_granted: setup.fully_granted(),
        realtime_refusals: refusals.clone(),
        command_line: opts.command_line.clone(),
        clock: "real".to_owned(),
        seed: 0,
    };
    let capture = Capture::create(
        &capture_path,
        &CaptureOptions {
            compress: cfg.capture.compress,
            ..CaptureOptions::default()
        },
        &run_info,
    )?;
    let rec_opts = record::RecorderOptions {
        channels: cfg.capture.channels.clone(),
        timing_every: Duration::from_secs_f64(cfg.capture.timing_every_s),
        wall_offset_ns: wall_now_ns() as i128 - monotonic_ns() as i128,
        period_ns,
    };
    Ok((refusals, capture_path, capture, rec_opts))
}
