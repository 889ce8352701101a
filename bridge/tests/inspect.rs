//! `bridge inspect`: a closed-loop transport capture made against in-process emulators is
//! summarised with the right counts, rates, timing, the end-of-run safety event and the run
//! information; a truncated copy is still read up to the damage. The wall-clock capture's rate
//! window is wide (this host's scheduler); a virtual-time capture's rate and gap are exact.

mod common;

use std::process::Command;

use bridge::inspect::{inspect_bytes, inspect_file};
use bridge::safety::StopReason;

#[test]
fn inspect_lists_channels_timing_safety_events_and_run_info() {
    let dir = std::env::temp_dir().join(format!("bridge-inspect-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.mcap");
    let run = common::closed_loop_capture(&path, "inspect.toml");
    assert_eq!(run.stop_reason, Some(StopReason::EndOfRun));

    let report = inspect_file(&path).unwrap();
    println!("{}", report.text());
    assert_eq!(report.read_error, None);
    let channel = |t: &str| {
        report
            .channels
            .iter()
            .find(|c| c.topic == t)
            .unwrap_or_else(|| panic!("no channel {t}"))
    };
    let cycles = channel("/transport/cycle");
    assert_eq!(cycles.messages, run.cycles);
    assert_eq!(cycles.schema, "hrc.capture.v1.TransportCycle");
    // 20 ms period: 50 Hz, and no gap anywhere near a second.
    assert!(
        (35.0..=55.0).contains(&cycles.rate_hz),
        "rate {} Hz",
        cycles.rate_hz
    );
    assert!(
        cycles.largest_gap_ms >= 15.0 && cycles.largest_gap_ms < 200.0,
        "gap {} ms",
        cycles.largest_gap_ms
    );
    // Signals only while the controller ran (not during the end-of-run ramp).
    let signals = channel("/transport/signals");
    assert!(signals.messages < run.cycles && signals.messages + 15 >= run.cycles);
    assert_eq!(channel("/run_info").messages, 1);
    assert_eq!(channel("/safety").messages, 1);
    let total: u64 = report.channels.iter().map(|c| c.messages).sum();
    assert_eq!(total, report.messages);
    assert_eq!(report.missing_cycles, 0);

    let timing = report.timing.as_ref().expect("a /timing record");
    assert_eq!(
        timing.cycles, run.cycles,
        "the last record counts every cycle"
    );
    assert_eq!(timing.capture_drops, 0);
    assert!(timing.lateness_us.p50 <= timing.lateness_us.p99);
    assert!(timing.lateness_us.p99 <= timing.lateness_us.max);
    assert!(timing.compute_us.max > 0.0);

    assert_eq!(report.safety_events.len(), 1);
    let end = &report.safety_events[0];
    assert_eq!(end.reason, "end_of_run");
    assert!(end.action.starts_with("ramp_to_zero"), "{}", end.action);
    assert!(
        (1.0..2.0).contains(&end.at_s),
        "end of run at {} s",
        end.at_s
    );

    let info = report.run_info.as_ref().expect("run info");
    assert_eq!(info.software_version, env!("CARGO_PKG_VERSION"));
    assert_eq!(info.config_path, "inspect.toml");
    assert_eq!(info.realtime_granted, run.rt_refusals.is_empty());
    assert_eq!(info.realtime_refusals, run.rt_refusals);

    // The command line: table and JSON.
    let out = Command::new(env!("CARGO_BIN_EXE_bridge"))
        .arg("inspect")
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("/transport/cycle"), "{text}");
    assert!(text.contains("end_of_run"), "{text}");
    let out = Command::new(env!("CARGO_BIN_EXE_bridge"))
        .args(["inspect", "--json"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success());
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["safety_events"][0]["reason"], "end_of_run");
    assert_eq!(json["timing"]["cycles"], run.cycles);

    // Cut short (a crash before the summary): the run info still reads, the damage is named.
    let bytes = std::fs::read(&path).unwrap();
    let cut = inspect_bytes(&bytes[..bytes.len() / 2]).unwrap();
    assert!(cut.read_error.is_some(), "truncation must be reported");
    assert!(cut.run_info.is_some());
    assert!(cut.messages < report.messages);
    // Not an MCAP file at all: an error (exit 2).
    assert!(inspect_bytes(b"garbage").is_err());
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"garbage").unwrap();
    let code = Command::new(env!("CARGO_BIN_EXE_bridge"))
        .arg("inspect")
        .arg(&junk)
        .status()
        .unwrap()
        .code();
    assert_eq!(code, Some(2));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The same figures on a virtual-time capture are exact: the lock-step harness steps the 20 ms
/// loop on virtual time, so every cycle is logged exactly one period after the one before.
#[test]
fn inspect_of_a_virtual_capture_gives_the_exact_rates() {
    use bridge::experiment::transport::demo::{DemoOptions, transport};
    use bridge::experiment::transport::lockstep::VirtualTransportOptions;
    let dir = std::env::temp_dir().join(format!("bridge-inspect-vt-{}", std::process::id()));
    let r = transport(&DemoOptions {
        experiment: 1,
        seconds: Some(40.0),
        out: dir.clone(),
        handle_signals: false,
        virtual_time: Some(VirtualTransportOptions::default()),
        ..DemoOptions::default()
    })
    .expect("the virtual run");
    println!("{}", r.table());
    assert!(
        r.stop_reason.ends_with("(operator_stop)"),
        "the planned stop after the let-go: {}",
        r.stop_reason
    );
    let report = inspect_file(&r.capture).unwrap();
    println!("{}", report.text());
    assert_eq!(report.read_error, None);
    let info = report.run_info.as_ref().expect("run info");
    assert_eq!(info.clock, "virtual");
    let cycles = report
        .channels
        .iter()
        .find(|c| c.topic == "/transport/cycle")
        .expect("cycles");
    let timing = report.timing.as_ref().expect("a /timing record");
    // Every cycle the loop ran is in the capture (the controller's own, plus the stop ramp's).
    assert_eq!(cycles.messages, timing.cycles);
    assert!(cycles.messages > r.figures.cycles);
    // (n − 1) periods of exactly 20 ms between the first and the last record.
    assert!(
        (cycles.rate_hz - 50.0).abs() < 1e-9,
        "rate {} Hz",
        cycles.rate_hz
    );
    assert!(
        (cycles.largest_gap_ms - 20.0).abs() < 1e-9,
        "gap {} ms",
        cycles.largest_gap_ms
    );
    assert_eq!(report.missing_cycles, 0);
    assert_eq!(timing.capture_drops, 0);
    assert_eq!(timing.deadline_misses, 0);
    let _ = std::fs::remove_dir_all(&dir);
}
