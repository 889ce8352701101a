//! Xbus throughput through the real pty path: our MTi emulator streams MTData2 (packet
//! counter, sample time fine, quaternion, Euler, acceleration, rate of turn, magnetic field,
//! status word; float32) as fast as its clock allows. A figure, not a test
//! (docs/benchmarks.md "Xbus").
//!
//! ```text
//! cargo run --release -p drivers --example xbus_bench [-- --rate 10000 --seconds 5]
//! ```
//!
//! 1. A plain blocking client reads the pty slave for `--seconds`, keeping every read as it
//!    came (bytes and read sizes): the wire rate the pty path sustains.
//! 2. Those exact reads are replayed into `protocol::xbus::Framer` (and then
//!    `MtData2::decode`) in a loop for ≥ 1 s: the framer's throughput on real read sizes.
//! 3. `MtiDriver` against a fresh emulator at the same rate for `--seconds`: samples, gaps and
//!    this process's CPU (driver and emulator share it).

mod bench_util;

use bench_util::{arg, cpu_times};
use std::io::{Read, Write};
use std::time::{Duration, Instant};

use drivers::xsens::driver::{MtiDriver, MtiDriverConfig, MtiEvent};
use drivers::xsens::emulator::{MtiEmulator, MtiEmulatorConfig};
use drivers::xsens::motion::ConstantRotation;
use drivers::xsens::quat;
use protocol::xbus::{Frame, Framer, MessageId, MtData2};

/// Process CPU seconds (user + system), all threads.
fn cpu_seconds() -> f64 {
    let (u, s) = cpu_times();
    u + s
}

fn source() -> Box<ConstantRotation> {
    Box::new(ConstantRotation {
        start: quat::from_zyx(0.2, -0.1, 0.4),
        rate: [0.3, -0.2, 0.5],
    })
}

fn emulator_config(_rate: u16) -> MtiEmulatorConfig {
    // Any rate up to the product's limits is served on its 2000 Hz clock.
    MtiEmulatorConfig::default()
}

fn driver_config(port: String, rate: u16) -> MtiDriverConfig {
    let mut c = MtiDriverConfig::new(port);
    c.rate_hz = rate;
    c
}

/// Reads the pty for `seconds` after configuring the device; returns every read.
fn raw_reads(path: std::path::PathBuf, rate: u16, seconds: f64) -> std::io::Result<Vec<Vec<u8>>> {
    let mut port = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)?;
    let outputs = driver_config(String::new(), rate).output_configuration();
    for f in [
        Frame::master(MessageId::WakeUpAck, Vec::new()),
        Frame::master(MessageId::GoToConfig, Vec::new()),
        Frame::master(MessageId::SetOutputConfiguration, outputs.to_bytes()),
        Frame::master(MessageId::GoToMeasurement, Vec::new()),
    ] {
        port.write_all(&f.to_bytes().map_err(std::io::Error::other)?)?;
        std::thread::sleep(Duration::from_millis(20));
    }
    // Skip the replies and the first frames while the stream settles (the recording then
    // starts mid-frame: the framer skips that partial frame).
    let mut buf = vec![0u8; 4096];
    let settle = Instant::now() + Duration::from_millis(300);
    while Instant::now() < settle {
        if port.read(&mut buf)? == 0 {
            break;
        }
    }
    let mut reads = Vec::new();
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    while Instant::now() < end {
        let n = port.read(&mut buf)?;
        reads.push(buf.get(..n).unwrap_or_default().to_vec());
    }
    Ok(reads)
}

fn percentile(sorted: &[usize], p: f64) -> usize {
    let i = ((sorted.len().saturating_sub(1)) as f64 * p).round() as usize;
    sorted.get(i).copied().unwrap_or(0)
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let rate: u16 = arg(&args, "--rate", 10_000);
    let seconds: f64 = arg(&args, "--seconds", 5.0);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| e.to_string())?;

    // 1. Raw reads off the pty.
    let emu = rt
        .block_on(async { MtiEmulator::spawn(emulator_config(rate), source(), None) })
        .map_err(|e| e.to_string())?;
    let path = emu.slave_path().to_path_buf();
    let reads = std::thread::spawn(move || raw_reads(path, rate, seconds))
        .join()
        .map_err(|_| "reader thread panicked".to_owned())?
        .map_err(|e| e.to_string())?;
    let emu_stats = emu.stats();
    drop(emu);
    let bytes: usize = reads.iter().map(Vec::len).sum();
    let mut framer = Framer::new();
    let mut frames = 0u64;
    let mut frame_len = 0;
    for r in &reads {
        framer.push_all(r, |f| {
            if f.message_id == MessageId::MtData2 {
                frames += 1;
                frame_len = f.encoded_len();
            }
        });
    }
    let mut sizes: Vec<usize> = reads.iter().map(Vec::len).collect();
    sizes.sort_unstable();
    println!("MTi emulator configured at {rate} Hz; {seconds} s of raw pty reads:");
    println!(
        "  {bytes} bytes in {} reads (size p50 {} / p90 {} / max {} B), {frames} MTData2 frames of {frame_len} B",
        reads.len(),
        percentile(&sizes, 0.5),
        percentile(&sizes, 0.9),
        sizes.last().copied().unwrap_or(0),
    );
    println!(
        "  pty path: {:.3} MB/s, {:.0} frames/s; emulator dropped writes {}, framer skipped {} B, bad checksums {}",
        bytes as f64 / seconds / 1e6,
        frames as f64 / seconds,
        emu_stats.dropped_writes,
        framer.stats().skipped_bytes,
        framer.stats().bad_checksums,
    );

    // 2. The framer on those reads, replayed.
    for decode in [false, true] {
        let mut framer = Framer::new();
        let (mut n, mut out_frames, mut items) = (0usize, 0u64, 0usize);
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(1) {
            for r in &reads {
                framer.push(r);
                while let Some(f) = framer.pop_ref() {
                    out_frames += 1;
                    if decode {
                        items += MtData2::decode(f.payload)
                            .map(|m| m.items.len())
                            .unwrap_or(0);
                    }
                }
            }
            n += bytes;
        }
        let dt = t0.elapsed().as_secs_f64();
        println!(
            "  replay into Framer{}: {:.1} MB/s ({:.2} M frames/s{})",
            if decode { " + MtData2::decode" } else { "" },
            n as f64 / dt / 1e6,
            out_frames as f64 / dt / 1e6,
            if decode {
                format!(", {items} items")
            } else {
                String::new()
            }
        );
    }

    // 3. The driver on the pty at the same rate.
    let emu = rt
        .block_on(async { MtiEmulator::spawn(emulator_config(rate), source(), None) })
        .map_err(|e| e.to_string())?;
    let port = emu.slave_path().to_string_lossy().into_owned();
    let (samples, missed, stats, cpu, wall) = rt.block_on(async move {
        let mut drv = MtiDriver::spawn(driver_config(port, rate));
        loop {
            match tokio::time::timeout(Duration::from_secs(5), drv.next()).await {
                Ok(Some(MtiEvent::Connected(_))) => break,
                Ok(Some(_)) => {}
                other => return Err(format!("driver did not connect: {other:?}")),
            }
        }
        // Settle, then measure.
        tokio::time::sleep(Duration::from_millis(300)).await;
        while let Ok(Some(_)) = tokio::time::timeout(Duration::ZERO, drv.next()).await {}
        let before = drv.stats();
        let (c0, t0) = (cpu_seconds(), Instant::now());
        let end = tokio::time::Instant::now() + Duration::from_secs_f64(seconds);
        let (mut samples, mut missed) = (0u64, 0u64);
        while let Ok(Some(e)) = tokio::time::timeout_at(end, drv.next()).await {
            if let MtiEvent::Sample(s) = e {
                samples += 1;
                missed += u64::from(s.missed_before);
            }
        }
        Ok((
            samples,
            missed,
            (before, drv.stats()),
            cpu_seconds() - c0,
            t0.elapsed().as_secs_f64(),
        ))
    })?;
    let emu_stats = emu.stats();
    drop(emu);
    println!(
        "MtiDriver at {rate} Hz for {wall:.2} s: {samples} samples ({:.0}/s, {:.3} MB/s of frames), {missed} missed by packet counter, garbage {} B, bad checksums {} (during connect: {} B, {}); emulator dropped writes {}; process CPU (driver + emulator) {:.1} % of one core",
        samples as f64 / wall,
        samples as f64 * frame_len as f64 / wall / 1e6,
        stats.1.garbage_bytes - stats.0.garbage_bytes,
        stats.1.bad_checksums - stats.0.bad_checksums,
        stats.0.garbage_bytes,
        stats.0.bad_checksums,
        emu_stats.dropped_writes,
        100.0 * cpu / wall
    );
    Ok(())
}
