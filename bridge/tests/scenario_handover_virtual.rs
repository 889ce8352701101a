//! Paper A's handover scenarios in lock-step virtual time (`bridge demo handover --clock
//! virtual`): the world, the Franka emulator's robot core, the Franka Hand and the Awinda
//! station core, seeded virtual wires, and the bridge's sessions and pure cycle core on one
//! thread. Every assertion is made on a deterministic run with the shipped safety budgets
//! (robot state 3 cycles, hand orientation hold 100 ms / stop 1 s unless a scenario says
//! otherwise): no rerun, no timing allowance. The same seed gives the same capture, byte for
//! byte (checked below).

#[path = "common/out_dir.rs"]
mod out_dir;

use out_dir::OutDir;

use bridge::experiment::handover::demo::{
    ClockChoice, HANDOVER_CONFIG, HandoverDemoOptions, HandoverDemoReport, HandoverFault, handover,
    handover_world_config,
};
use bridge::experiment::handover::lockstep::{
    VirtualFault, VirtualHandoverOptions, run_virtual_handover,
};
use bridge::safety::StopReason;

fn demo(name: &str, opts: HandoverDemoOptions) -> (HandoverDemoReport, OutDir) {
    let dir = OutDir::new(&format!("bridge-vt-handover-{name}"));
    let report = handover(&HandoverDemoOptions {
        out: dir.path().to_path_buf(),
        handle_signals: false,
        progress: false,
        clock: ClockChoice::Virtual,
        ..opts
    })
    .expect("the virtual demo must run");
    println!("{}\n{}", report.run_summary, report.table());
    println!("{}", serde_json::to_string_pretty(&report.figures).unwrap());
    println!(
        "virtual: {:.1} s in {:.2} s wall = {:.1}x real time",
        report.virtual_s, report.harness_wall_s, report.speed
    );
    (report, dir)
}

fn assert_passed(report: &HandoverDemoReport) {
    let failed: Vec<_> = report.outcomes.iter().filter(|o| !o.pass).collect();
    assert!(failed.is_empty(), "outcomes not met: {failed:#?}");
}

fn loaded() -> bridge::config::LoadedConfig {
    bridge::config::LoadedConfig {
        path: "configs/handover-panda-emulated.toml".into(),
        text: HANDOVER_CONFIG.into(),
        config: bridge::config::parse("handover.toml", HANDOVER_CONFIG).unwrap(),
    }
}

/// `/handover/cycle` of a capture: (state_gap, supervisor, robot_mode) per cycle.
fn cycles(path: &std::path::Path) -> Vec<bridge::capture::pb::HandoverCycle> {
    use prost::Message as _;
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == "/handover/cycle")
        .map(|m| bridge::capture::pb::HandoverCycle::decode(&m.data[..]).unwrap())
        .collect()
}

fn run_info(path: &std::path::Path) -> bridge::capture::pb::RunInfo {
    use prost::Message as _;
    let bytes = std::fs::read(path).unwrap();
    let m = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .find(|m| m.channel.topic == "/run_info")
        .unwrap();
    bridge::capture::pb::RunInfo::decode(&m.data[..]).unwrap()
}

#[test]
fn four_objects_from_10_g_to_1_5_kg_are_handed_over_placed_and_returned() {
    let (r, _out) = demo("nominal", HandoverDemoOptions::default());
    let f = &r.figures;
    assert_eq!(f.objects.len(), 4);
    let masses: Vec<f64> = f.objects.iter().map(|o| o.mass_kg).collect();
    assert_eq!(masses, [0.01, 0.3, 0.8, 1.5]);
    assert_eq!(f.reflexes, 0);
    assert_eq!(f.lost_states, 0);
    // The capture is a real run's: same channels, RunInfo says virtual, replay passes.
    let info = run_info(&r.capture);
    assert_eq!(info.clock, "virtual");
    let inspect = bridge::inspect::inspect_file(&r.capture).unwrap();
    println!("{inspect:?}");
    let replay = bridge::experiment::replay::replay_file(&r.capture).unwrap();
    println!("{}", replay.summary_text());
    assert!(replay.all_match(), "{}", replay.summary_text());
    for o in &f.objects {
        assert!(o.grasped && o.released && o.returned, "{o:?}");
    }
    assert_passed(&r);
    assert_eq!(r.exit_code, 0);
}

/// 5 % of the robot's states are lost, independently, under the shipped 3-cycle budget: the
/// bridge answers every state it gets (the robot never misses 20 commands), and the first run
/// of three lost states in a row (≈ 1.2 · 10⁻⁴ per state, ≈ 1.7 per 14 k states) is a gap of 4
/// cycles, over the budget: the supervisor safe-stops there (stale robot state), damps the
/// joints to rest and finishes the motion cleanly.
#[test]
fn five_percent_fci_loss_under_the_shipped_budget_stops_at_the_first_three_lost_in_a_row() {
    let (r, _out) = demo(
        "loss",
        HandoverDemoOptions {
            objects: 1,
            fault: Some(HandoverFault::PacketLoss(0.05)),
            seconds: 40.0,
            ..HandoverDemoOptions::default()
        },
    );
    let c = cycles(&r.capture);
    let lost: u64 = c.iter().skip(1).map(|x| x.state_gap - 1).sum();
    let rate = lost as f64 / (c.len() as f64 + lost as f64);
    println!(
        "{} cycles, {lost} states lost ({:.2} %)",
        c.len(),
        100.0 * rate
    );
    assert!((0.03..0.07).contains(&rate), "lost {lost} of {}", c.len());
    assert_eq!(r.figures.reflexes, 0);
    let first_over = c.iter().position(|x| x.state_gap > 3);
    match first_over {
        Some(i) => {
            println!(
                "first gap over the budget: cycle {} (gap {}), {:.3} s into the motion",
                c[i].cycle,
                c[i].state_gap,
                (c[i].monotonic_ns - c[0].monotonic_ns) as f64 / 1e9
            );
            // Running until then, damping from that cycle on.
            assert!(c[..i].iter().all(|x| x.supervisor == "running"));
            assert_ne!(c[i].supervisor, "running");
            assert!(r.stop_reason.contains("stale_input"), "{}", r.stop_reason);
            assert_eq!(r.exit_code, 3);
            assert!(
                c.last().unwrap().finish,
                "the motion is finished after damping"
            );
            // The damping ends exactly by the supervisor's rule (the check a wall-clock run
            // loosens to "at rest or timed out"): the finish is sent on the first cycle whose
            // measured |q̇| is below `stop_velocity_rad_s` on every joint, before the timeout,
            // and that is the last cycle.
            let cfg = loaded().config;
            let franka = &cfg.safety.franka;
            let at_rest = |x: &bridge::capture::pb::HandoverCycle| {
                x.dq.iter().all(|v| v.abs() < franka.stop_velocity_rad_s)
            };
            let first_rest = i + c[i..]
                .iter()
                .position(at_rest)
                .expect("the joints come to rest");
            assert_eq!(
                first_rest,
                c.len() - 1,
                "finished on the first cycle at rest"
            );
            assert!(c[i..first_rest].iter().all(|x| !x.finish));
            let damping_s = (c[first_rest].monotonic_ns - c[i].monotonic_ns) as f64 / 1e9;
            println!(
                "damped to rest in {damping_s:.3} s ({} cycles)",
                first_rest - i
            );
            assert!(
                damping_s < franka.stop_timeout_s,
                "{damping_s} s: timed out"
            );
        }
        None => {
            // No three in a row within the run: the handover completes.
            assert_passed(&r);
        }
    }
}

/// The bridge's side of the FCI stalls 30 ms, 1.5 s into the motion (the states of the window
/// arrive at its end in one burst): the robot counts 20 missed commands and reflexes
/// (communication_constraints_violation); the bridge reports it (exit 3, on /safety). A new
/// motion is refused until AutomaticErrorRecovery; then a new motion runs and finishes.
#[test]
fn a_30_ms_stall_is_a_reflex_and_after_recovery_a_new_motion_works() {
    let dir = OutDir::new("bridge-vt-handover-stall");
    let loaded = loaded();
    let params = loaded.config.handover().unwrap().clone();
    let run = run_virtual_handover(&VirtualHandoverOptions {
        loaded,
        world: handover_world_config(&params, 1, 11).unwrap(),
        seed: 11,
        capture_path: dir.path().join("stall.mcap"),
        seconds: 10.0,
        links: Default::default(),
        fault: Some(VirtualFault::CommandStall {
            after_ms: 1500,
            stall_ms: 30,
        }),
        recover_for_s: Some(2.0),
        progress: false,
    })
    .unwrap();
    println!("{}", run.report.summary_text());
    println!(
        "motion end: {}; recovery: {:?}",
        run.motion_end, run.recovery
    );
    assert!(
        matches!(run.report.stop_reason, Some(StopReason::RobotReflex { .. })),
        "{:?}",
        run.report.stop_reason
    );
    assert_eq!(run.report.exit_code(), 3);
    assert_eq!(run.reflexes, 1);
    assert_eq!(run.last_reflex, ["communication_constraints_violation"]);
    assert!(
        run.motion_end.contains("ReflexAborted"),
        "{}",
        run.motion_end
    );
    let inspect = bridge::inspect::inspect_file(&run.report.capture_path).unwrap();
    let reasons: Vec<&str> = inspect
        .safety_events
        .iter()
        .map(|e| e.reason.as_str())
        .collect();
    assert!(reasons.contains(&"reflex"), "{reasons:?}");
    let rv = run.recovery.expect("the recovery ran");
    assert!(rv.refused_move.contains("Move rejected"), "{rv:?}");
    assert!(rv.recovery.contains("Success"), "{rv:?}");
    assert!(rv.finished, "{rv:?}");
    assert_eq!(rv.stop_reason.as_deref(), Some("end_of_run"), "{rv:?}");
    assert!(rv.cycles >= 2000, "{rv:?}");
}

/// The station's serial port disappears while the hand rests in the calibration pose and
/// comes back 0.3 s later: the run holds its reference on the stale hand orientation, the
/// station session reconnects, the bridge recalibrates (eq. 18), and the handover resumes and
/// completes. The hold lasts beyond the shipped 1 s stop age (silence, backoff, the station's
/// handshake and join, 20 calibration samples), so the stop age is 3 s here, as in the
/// real-wire scenario.
#[test]
fn the_imu_port_disappears_and_comes_back_the_handover_holds_then_resumes() {
    let (r, _out) = demo(
        "unplug",
        HandoverDemoOptions {
            objects: 1,
            fault: Some(HandoverFault::ImuUnplug {
                at_s: 0.2,
                for_s: 0.3,
            }),
            seconds: 40.0,
            calibration_samples: Some(20),
            imu_stop_age_ms: Some(3000.0),
            ..HandoverDemoOptions::default()
        },
    );
    let f = &r.figures;
    assert!(f.imu_hold_cycles > 100, "held {} cycles", f.imu_hold_cycles);
    assert!(f.serial_reconnects >= 1, "{f:?}");
    let inspect = bridge::inspect::inspect_file(&r.capture).unwrap();
    let reasons: Vec<&str> = inspect
        .safety_events
        .iter()
        .map(|e| e.reason.as_str())
        .collect();
    assert!(reasons.contains(&"imu_stale_hold"), "{reasons:?}");
    assert!(reasons.contains(&"imu_resumed"), "{reasons:?}");
    let o = &f.objects[0];
    assert!(o.grasped && o.released && o.returned, "{o:?}");
    assert_passed(&r);
}

/// 200 bytes of line noise on the station's serial line while the hand turns: the station
/// session resynchronises on the next preamble and counts exactly the injected bytes as
/// skipped, and the handover completes.
#[test]
fn garbage_on_the_serial_line_is_resynchronised_and_counted() {
    let (r, _out) = demo(
        "garbage",
        HandoverDemoOptions {
            objects: 1,
            fault: Some(HandoverFault::SerialGarbage {
                at_s: 3.0,
                bytes: 200,
            }),
            seconds: 40.0,
            ..HandoverDemoOptions::default()
        },
    );
    let f = &r.figures;
    assert_eq!(f.serial_garbage_sent, 200);
    assert_eq!(f.serial_skipped_bytes, 200);
    assert_eq!(f.serial_reconnects, 0);
    let o = &f.objects[0];
    assert!(o.grasped && o.released && o.returned, "{o:?}");
    assert_passed(&r);
}

/// One scenario, one seed, twice: the two captures are the same file, byte for byte.
#[test]
fn the_same_seed_gives_a_byte_identical_capture() {
    let run = |name: &str| {
        let (r, dir) = demo(
            name,
            HandoverDemoOptions {
                objects: 1,
                fault: Some(HandoverFault::PacketLoss(0.01)),
                seconds: 8.0,
                ..HandoverDemoOptions::default()
            },
        );
        (std::fs::read(&r.capture).unwrap(), dir)
    };
    let (a, _da) = run("same-seed-a");
    let (b, _db) = run("same-seed-b");
    let hash = |x: &[u8]| {
        // FNV-1a 64: enough to name the file in the log.
        x.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3)
        })
    };
    println!(
        "capture a: {} bytes, fnv1a {:016x}; b: {} bytes, fnv1a {:016x}",
        a.len(),
        hash(&a),
        b.len(),
        hash(&b)
    );
    assert!(a.len() > 100_000, "{} bytes", a.len());
    assert_eq!(hash(&a), hash(&b));
    assert!(a == b, "the captures differ");
    // The capture replays bit for bit; cut at 60 % (a run killed mid-file), its completed
    // chunks replay and the report says the file ends early.
    let full = bridge::experiment::replay::replay_bytes(&a).expect("replay");
    println!("{}", full.summary_text());
    assert!(full.all_match() && full.cut_short.is_none(), "{full:?}");
    let cut = bridge::experiment::replay::replay_bytes(&a[..a.len() * 6 / 10]).expect("replay");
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
