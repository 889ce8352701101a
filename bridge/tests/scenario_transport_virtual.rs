//! Paper B's transport experiments (§8.3) in virtual time: the lock-step harness runs the world,
//! the Sawyer and Net F/T cores, seeded wires and the bridge's sessions and cycle core on one
//! clock, through the real codecs. Every scenario runs with the shipped safety budgets (F/T
//! 50 ms, robot state 3 cycles = 60 ms), once: no rerun, no timing allowance — a host stall of
//! this machine cannot reach virtual time, and the stalls that matter are injected on purpose.
//!
//! The angle bound asserted here is the one `bridge demo transport` prints: the ±1° band plus
//! paper B's reported deviation (0.2° exp. 1, 0.5° exp. 2). Issue 14 (fidelity) is to replace
//! it with the band itself; not in this file yet.

#[path = "common/out_dir.rs"]
mod out_dir;

#[path = "common/transport_outcomes.rs"]
mod transport_outcomes;

use std::hash::{DefaultHasher, Hash, Hasher};

use bridge::experiment::lockstep::HostStall;
use bridge::experiment::transport::demo::{DemoFault, DemoOptions, DemoReport, transport};
use bridge::experiment::transport::lockstep::TransportLinks;
use bridge::experiment::transport::lockstep::VirtualTransportOptions;
use drivers::link::{LinkModel, Stall};
use out_dir::OutDir;
use transport_outcomes::{assert_passed, assert_stall_stopped};

const MS: u64 = 1_000_000;

fn run(name: &str, opts: DemoOptions, v: VirtualTransportOptions) -> (DemoReport, OutDir) {
    let dir = OutDir::new(&format!("bridge-vt-{name}"));
    let report = transport(&DemoOptions {
        out: dir.path().to_path_buf(),
        handle_signals: false,
        progress: false,
        virtual_time: Some(v),
        ..opts
    })
    .expect("the virtual demo must run");
    println!("{}", report.table());
    println!("{}", report.run_summary);
    (report, dir)
}

fn exp(experiment: u8, seconds: Option<f64>) -> DemoOptions {
    DemoOptions {
        experiment,
        seconds,
        ..DemoOptions::default()
    }
}

fn file_hash(path: &std::path::Path) -> (u64, usize) {
    let bytes = std::fs::read(path).expect("the capture");
    let mut h = DefaultHasher::new();
    bytes.hash(&mut h);
    (h.finish(), bytes.len())
}

#[test]
fn experiment_1_over_the_120_s_path_in_virtual_time() {
    let (r, _out) = run("exp1", exp(1, None), VirtualTransportOptions::default());
    assert_passed(&r);
    let f = &r.figures;
    assert!(f.held_s > 118.0, "held only {} s", f.held_s);
    assert!(f.span_m[0] > 0.8 && f.span_m[1] > 0.9 && f.span_m[2] > 0.2);
    assert!(f.max_yaw_dev_deg.is_none(), "yaw is free in experiment 1");
    // Virtual time: the loop never woke late, never missed a period.
    assert_eq!(r.timing.missed_periods, 0);
    // (The timing histogram's resolution is 1 ns: "0" reads back as 0.001 µs.)
    assert!(r.timing.lateness.max_us < 0.01, "{:?}", r.timing.lateness);
}

#[test]
fn experiment_2_in_virtual_time() {
    let (r, _out) = run(
        "exp2",
        exp(2, Some(60.0)),
        VirtualTransportOptions::default(),
    );
    assert_passed(&r);
    assert!(r.figures.max_yaw_dev_deg.is_some(), "yaw is constrained");
    assert!(r.figures.held_s > 58.0);
}

#[test]
fn an_ft_stall_safe_stops_within_the_shipped_budget_plus_one_period() {
    let (r, _out) = run(
        "stall",
        DemoOptions {
            fault: Some(DemoFault::NetftStall(5.0)),
            ..exp(1, Some(60.0))
        },
        VirtualTransportOptions::default(),
    );
    assert_stall_stopped(&r);
    // The shipped 50 ms budget and the 20 ms loop: detected on the first cycle past 50 ms.
    let detected = r.figures.stall_detected_ms.unwrap();
    assert!(
        (50.0..=70.5).contains(&detected),
        "detected after {detected} ms"
    );
}

#[test]
fn the_same_seed_gives_the_same_capture_byte_for_byte() {
    let go = |name: &str, seed| {
        let (r, dir) = run(
            name,
            exp(1, Some(20.0)),
            VirtualTransportOptions {
                seed,
                links: TransportLinks {
                    netft_to_bridge: LinkModel {
                        loss: 0.02,
                        reorder: 0.01,
                        duplicate: 0.01,
                        ..LinkModel::default()
                    },
                    ..Default::default()
                },
                ..VirtualTransportOptions::default()
            },
        );
        (file_hash(&r.capture), r.capture.clone(), dir)
    };
    let (a, capture, _d1) = go("det-a", 3);
    let (b, _, _d2) = go("det-b", 3);
    let (c, _, _d3) = go("det-c", 4);
    println!("seed 3: {a:?} twice; seed 4: {c:?}");
    assert_eq!(a, b, "same seed, different captures");
    assert_ne!(a.0, c.0, "different seeds, same capture");
    // The whole capture replays bit for bit.
    let bytes = std::fs::read(&capture).expect("the capture");
    let full = bridge::experiment::replay::replay_bytes(&bytes).expect("replay");
    println!("{}", full.summary_text());
    assert!(full.all_match() && full.cut_short.is_none());
    // Cut at 60 % (a run killed mid-file): the completed chunks replay, and it says so.
    let cut =
        bridge::experiment::replay::replay_bytes(&bytes[..bytes.len() * 6 / 10]).expect("replay");
    println!("{}", cut.summary_text());
    assert!(cut.cut_short.is_some(), "{cut:?}");
    assert!(cut.all_match(), "{cut:?}");
    assert!(
        cut.cycles > 0 && cut.cycles < full.cycles,
        "{} of {} cycles",
        cut.cycles,
        full.cycles
    );
}

/// The bridge's I/O threads paused for `ms` at 10 s (the RT loop runs on): what the sensors
/// send meanwhile waits in the wires, as in a socket's queue.
fn io_pause(ms: u64) -> VirtualTransportOptions {
    let stall = Stall {
        start_ns: bridge::experiment::lockstep::START_NS + 10_000 * MS,
        duration_ns: ms * MS,
    };
    let paused = LinkModel {
        stalls: vec![stall],
        ..LinkModel::default()
    };
    VirtualTransportOptions {
        links: TransportLinks {
            netft_to_bridge: paused.clone(),
            sawyer_to_bridge: paused,
            ..TransportLinks::default()
        },
        ..VirtualTransportOptions::default()
    }
}

/// The I/O pauses this machine showed (27 ms and 72 ms, docs/experiments.md) reproduced on
/// purpose: within the 60 ms robot-state budget the run goes on and meets its outcomes (the
/// loop holds its last command on a repeated joint state); beyond it the supervisor stops the
/// robot on the stale input, as it must.
#[test]
fn io_pauses_of_27_ms_are_ridden_out_and_of_72_ms_stop_on_a_stale_input() {
    let (r, _out) = run("io27", exp(1, Some(30.0)), io_pause(27));
    assert_passed(&r);
    let (r, _out) = run("io72", exp(1, Some(30.0)), io_pause(72));
    assert!(
        r.stop_reason.contains("stale_input"),
        "stop: {}",
        r.stop_reason
    );
}

/// The whole bridge process held off for 45 ms (RT loop and I/O alike): the loop wakes late,
/// skips the periods it missed and counts them, and the run meets its outcomes.
#[test]
fn a_45_ms_host_stall_is_counted_as_missed_periods() {
    let (r, _out) = run(
        "host45",
        exp(1, Some(30.0)),
        VirtualTransportOptions {
            host_stalls: vec![HostStall {
                start_ns: bridge::experiment::lockstep::START_NS + 10_000 * MS,
                duration_ns: 45 * MS,
            }],
            ..VirtualTransportOptions::default()
        },
    );
    assert_passed(&r);
    // A 45 ms stall covers two or three 20 ms deadlines: the first runs 25–45 ms late.
    assert!((1..=2).contains(&r.timing.missed_periods), "{:?}", r.timing);
    assert!(r.timing.lateness.max_us >= 25_000.0, "{:?}", r.timing);
}

/// 5 % of the F/T datagrams lost, some duplicated and reordered: the RDT session counts them
/// and the run still meets its outcomes (at 1 kHz the 50 ms budget is 50 records deep).
#[test]
fn a_lossy_ft_wire_is_counted_and_tolerated() {
    let (r, _out) = run(
        "lossy",
        exp(1, Some(30.0)),
        VirtualTransportOptions {
            links: TransportLinks {
                netft_to_bridge: LinkModel {
                    loss: 0.05,
                    duplicate: 0.01,
                    reorder: 0.01,
                    ..LinkModel::default()
                },
                ..Default::default()
            },
            ..VirtualTransportOptions::default()
        },
    );
    assert_passed(&r);
}
