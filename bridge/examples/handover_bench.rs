//! End-to-end benchmark of the 1 kHz Franka loop in the full set-up (issue 7): the release
//! `bridge` binary's emulators (`emulate franka --gripper`, `emulate mtw --mode station`) and
//! `bridge run` with the shipped handover config, as separate processes on this machine, under
//! a configurable CPU load — beside this machine's own wake-up floor, measured in the same
//! invocation under the same load (a 1 kHz `clock_nanosleep(TIMER_ABSTIME)` loop on the RT core,
//! SCHED_FIFO 80, like the bridge's RT thread). Capture throughput comes from the run's own
//! capture (every stream on: per-cycle records, timing, safety, the Franka and MTw wire taps).
//! Figures, not pass/fail.
//!
//!   cargo build --release -p bridge --examples
//!   target/release/examples/handover_bench [--seconds 20] [--load 2] [--emulators-normal]
//!       [--state-budget-cycles 3]   (the shipped safety budget; larger to measure past stalls)
//!
//! The emulators run under `chrt -f 70` (they stand for separate hardware) unless
//! `--emulators-normal`.
//!
//! Needs ports 1337/1338 free (the emulated robot and Hand listen there, as a real one does).

use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use bridge::capture::pb;
use bridge::rt::{LoopStats, Periodic, RtConfig};
use prost::Message as _;

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Kills the emulators when the benchmark ends, however it ends.
struct Procs(Vec<Child>);

impl Drop for Procs {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// `n` busy threads (arithmetic over an 8 MiB buffer each, normal scheduler, any core) until
/// `stop`.
fn start_load(n: usize, stop: &Arc<AtomicBool>) -> Vec<std::thread::JoinHandle<()>> {
    (0..n)
        .map(|i| {
            let stop = Arc::clone(stop);
            std::thread::spawn(move || {
                let mut buf = vec![i as u64; 1 << 20];
                let mut k = 0usize;
                while !stop.load(Ordering::Relaxed) {
                    for _ in 0..4096 {
                        k = (k.wrapping_mul(2_862_933_555_777_941_757).wrapping_add(3037))
                            % buf.len();
                        buf[k] = buf[k].wrapping_mul(31).wrapping_add(k as u64);
                    }
                }
                std::hint::black_box(&buf);
            })
        })
        .collect()
}

/// The wake-up floor: a 1 kHz absolute-deadline loop set up like the bridge's RT thread.
fn floor(seconds: f64) -> (bridge::rt::LoopSummary, Vec<String>) {
    let h = bridge::rt::spawn("bench-floor", RtConfig::default(), move |setup| {
        let mut stats = LoopStats::new(1_000_000);
        let mut timer = Periodic::new(Duration::from_millis(1));
        let n = (seconds * 1000.0) as u64;
        for _ in 0..n {
            let w = timer.wait();
            stats.record(w.lateness_ns, 0, 0, w.missed_periods);
        }
        (stats.summary(), setup.refusals())
    })
    .expect("spawning the floor thread");
    h.join().expect("the floor thread")
}

fn wait_for(what: &str, timeout: Duration, mut ok: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ok() {
        assert!(t0.elapsed() < timeout, "{what} did not come up");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// What the run's capture says about the loop and the capture itself.
#[derive(Debug, Default)]
struct CaptureFigures {
    cycles: u64,
    lost_states: u64,
    interval_late_us: [f64; 4],
    interval_us: [f64; 5],
    compute_us: [f64; 2],
    span_s: f64,
    bytes: u64,
    raw: Vec<pb::TapStats>,
    ring_drops: u64,
}

fn read_capture(path: &Path) -> CaptureFigures {
    let bytes = std::fs::read(path).expect("reading the capture");
    let mut f = CaptureFigures {
        bytes: bytes.len() as u64,
        ..CaptureFigures::default()
    };
    let (mut late, mut compute, mut interval) = (Vec::new(), Vec::new(), Vec::new());
    let (mut first, mut last) = (u64::MAX, 0u64);
    let mut taps = std::collections::BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let Ok(m) = m else { break };
        match m.channel.topic.as_str() {
            "/handover/cycle" => {
                let c = pb::HandoverCycle::decode(&m.data[..]).expect("a cycle");
                f.cycles += 1;
                if f.cycles > 1 {
                    f.lost_states += c.state_gap.saturating_sub(1);
                    late.push(c.interval_ns.saturating_sub(1_000_000) as f64 / 1e3);
                    interval.push(c.interval_ns as f64 / 1e3);
                }
                compute.push(c.compute_ns as f64 / 1e3);
                first = first.min(c.monotonic_ns);
                last = last.max(c.monotonic_ns);
            }
            "/raw/taps" => {
                let t = pb::TapStats::decode(&m.data[..]).expect("tap stats");
                taps.insert(t.device.clone(), t);
            }
            "/timing" => {
                let t = pb::LoopTiming::decode(&m.data[..]).expect("timing");
                f.ring_drops = f.ring_drops.max(t.capture_drops);
            }
            _ => {}
        }
    }
    f.raw = taps.into_values().collect();
    f.span_s = last.saturating_sub(first) as f64 * 1e-9;
    f.interval_late_us = [
        pct(&mut late, 0.5),
        pct(&mut late, 0.99),
        pct(&mut late, 0.999),
        pct(&mut late, 1.0),
    ];
    f.compute_us = [pct(&mut compute, 0.5), pct(&mut compute, 0.99)];
    f.interval_us = [
        pct(&mut interval, 0.0),
        pct(&mut interval, 0.5),
        pct(&mut interval, 0.99),
        pct(&mut interval, 0.999),
        pct(&mut interval, 1.0),
    ];
    f
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seconds: f64 = arg(&args, "--seconds", 20.0);
    let load: usize = arg(&args, "--load", 2);
    let max_age_cycles: f64 = arg(&args, "--state-budget-cycles", 3.0);
    let emulator_fifo = !args.iter().any(|a| a == "--emulators-normal");
    let exe = std::env::current_exe().expect("own path");
    let bridge: PathBuf = arg(
        &args,
        "--bridge",
        exe.parent()
            .and_then(Path::parent)
            .map(|d| d.join("bridge"))
            .unwrap_or_default(),
    );
    assert!(
        bridge.exists(),
        "{} not found: cargo build --release -p bridge",
        bridge.display()
    );
    let dir = std::env::temp_dir().join(format!("hrc-handover-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("bench directory");
    let link = dir.join("station");
    let capture = dir.join("run.mcap");
    let shipped = include_str!("../../configs/handover-panda-emulated.toml");
    let config_text = shipped
        .replace("/tmp/hrc-mtw-station", &link.display().to_string())
        .replace(
            "path = \"captures\"",
            &format!("path = \"{}\"", capture.display()),
        )
        .replace(
            "robot_state_max_age_cycles = 3.0",
            &format!("robot_state_max_age_cycles = {max_age_cycles:.1}"),
        );
    let config = dir.join("handover.toml");
    std::fs::write(&config, config_text).expect("writing the config");

    let quiet = || Stdio::null();
    // The emulated robot and station stand for separate hardware: run them SCHED_FIFO 70
    // (below the bridge's RT thread) so that the load does not stall the robot's own clock.
    let emulator = || {
        if emulator_fifo {
            let mut c = Command::new("chrt");
            c.args(["-f", "70"]).arg(&bridge);
            c
        } else {
            Command::new(&bridge)
        }
    };
    let mut procs = Procs(Vec::new());
    procs.0.push(
        emulator()
            .args(["emulate", "franka", "--gripper", "--gripper-object", "0.03"])
            .stdout(quiet())
            .stderr(quiet())
            .spawn()
            .expect("bridge emulate franka"),
    );
    procs.0.push(
        Command::new(&bridge)
            .args([
                "emulate", "mtw", "--mode", "station", "--mtws", "1", "--link",
            ])
            .arg(&link)
            .stdout(quiet())
            .stderr(quiet())
            .spawn()
            .expect("bridge emulate mtw"),
    );
    wait_for("the Franka emulator", Duration::from_secs(10), || {
        std::net::TcpStream::connect("127.0.0.1:1337").is_ok()
    });
    wait_for("the station emulator", Duration::from_secs(10), || {
        link.exists()
    });

    let stop = Arc::new(AtomicBool::new(false));
    let loaders = start_load(load, &stop);
    std::thread::sleep(Duration::from_millis(500));
    let (fl, refusals) = floor(seconds);
    let t0 = Instant::now();
    let mut run = Command::new(&bridge)
        .args(["run", "--config"])
        .arg(&config)
        .args(["--seconds", &format!("{}", seconds + 6.0)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("bridge run");
    let mut out = String::new();
    run.stdout
        .take()
        .expect("stdout")
        .read_to_string(&mut out)
        .expect("reading the run's output");
    let status = run.wait().expect("bridge run");
    let wall = t0.elapsed().as_secs_f64();
    stop.store(true, Ordering::Relaxed);
    for l in loaders {
        let _ = l.join();
    }
    drop(procs);
    let c = read_capture(&capture);

    println!(
        "# handover loop benchmark: {seconds} s, {load} load threads, emulators {}",
        if emulator_fifo {
            "SCHED_FIFO 70"
        } else {
            "SCHED_OTHER"
        }
    );
    if !refusals.is_empty() {
        println!("REAL-TIME NOT GRANTED to the floor thread: {refusals:?}");
    }
    println!(
        "wake-up floor (1 kHz clock_nanosleep, FIFO 80, core 1): lateness p50 {:.1} / p99 {:.1} / p99.9 {:.1} / max {:.1} µs, missed periods {}",
        fl.lateness.p50_us,
        fl.lateness.p99_us,
        fl.lateness.p999_us,
        fl.lateness.max_us,
        fl.missed_periods
    );
    println!(
        "bridge run (exit {:?}, {wall:.1} s wall incl. start-up and 1 s calibration): {} cycles over {:.1} s, robot states lost {} ({:.3} %)",
        status.code(),
        c.cycles,
        c.span_s,
        c.lost_states,
        100.0 * c.lost_states as f64 / (c.cycles + c.lost_states).max(1) as f64
    );
    println!(
        "  state interval beyond 1 ms: p50 {:.1} / p99 {:.1} / p99.9 {:.1} / max {:.1} µs; state-to-command compute p50 {:.1} / p99 {:.1} µs",
        c.interval_late_us[0],
        c.interval_late_us[1],
        c.interval_late_us[2],
        c.interval_late_us[3],
        c.compute_us[0],
        c.compute_us[1]
    );
    println!(
        "  state interval (robot's 1 kHz as the bridge answered it): min {:.1} / p50 {:.1} / p99 {:.1} / p99.9 {:.1} / max {:.1} µs",
        c.interval_us[0], c.interval_us[1], c.interval_us[2], c.interval_us[3], c.interval_us[4]
    );
    println!(
        "capture: {:.2} MB in {:.1} s = {:.2} MB/s compressed, log-ring drops {}",
        c.bytes as f64 / 1e6,
        c.span_s,
        c.bytes as f64 / 1e6 / c.span_s.max(1e-9),
        c.ring_drops
    );
    for t in &c.raw {
        println!(
            "  raw {}: rx {} tx {} frames ({:.0} frames/s), dropped {}, truncated {}",
            t.device,
            t.rx_frames,
            t.tx_frames,
            (t.rx_frames + t.tx_frames) as f64 / c.span_s.max(1e-9),
            t.dropped,
            t.truncated
        );
    }
    println!("--- bridge run summary\n{out}");
    let _ = std::fs::remove_dir_all(&dir);
}
